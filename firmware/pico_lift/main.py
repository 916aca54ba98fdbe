"""YOR lift firmware entry point: wiring only (board + core + loop). The logic is in lib/lift/.

Maintenance escapes, so a board can never be stuck in a reboot loop or locked out of mpremote:
- the MAINT pin (GP9) held low at boot;
- a MAINT frame at run time: stop, write MAINT_FLAG, reset; the next boot stays in maintenance;
- three consecutive boots that ended in a crash or a watchdog reset.
Maintenance means: motor off, no watchdog, Ctrl-C enabled again, main.py returns to the REPL.
"""

import os
import sys
import time

from board_rp2 import Board
from lift.app import PERIOD_MS, WDT_TIMEOUT_MS, LiftApp

# PERIOD_MS (5 ms, 200 Hz) and WDT_TIMEOUT_MS (150 ms, the loop's budget) are in lib/lift/app.py,
# where the host and the simulator read the same numbers.
MAINT_FLAG = "maint.flag"
CRASH_FILE = "crash.count"
CRASH_LIMIT = 3  # consecutive bad boots before staying in maintenance
HEALTHY_MS = 10000  # a boot that ran this long clears the crash count


def _exists(path):
    try:
        os.stat(path)
        return True
    except OSError:
        return False


def _read_count():
    try:
        with open(CRASH_FILE) as f:
            return int(f.read().strip() or "0")
    except (OSError, ValueError):
        return 0


def _write_count(n):
    try:
        with open(CRASH_FILE, "w") as f:
            f.write(str(n))
    except OSError:
        pass


def _implementation():
    impl = sys.implementation
    version = ".".join(str(v) for v in impl.version[:3])
    machine_name = getattr(impl, "_machine", sys.platform)
    return "%s %s %s" % (impl.name, version, machine_name)


def _boot_id():
    try:
        b = os.urandom(4)
        return b[0] | (b[1] << 8) | (b[2] << 16) | (b[3] << 24)
    except Exception:
        return time.ticks_us() & 0xFFFFFFFF


def maintenance(board, why):
    board.set_drive(0, False)
    board.unlock_repl()
    print("YOR lift: maintenance mode (%s): motor off, no watchdog, REPL available" % why)


def run(board, wdt_reset):
    app = LiftApp(_boot_id(), _implementation(), wdt_reset)
    board.lock_repl()  # from here a 0x03 byte in a frame is data, not KeyboardInterrupt
    board.start_watchdog(WDT_TIMEOUT_MS)
    start = time.ticks_ms()
    healthy = False
    deadline = start
    while True:
        now = time.ticks_ms()
        app.feed(board.usb_read(), now)
        duty, enable = app.step(now, board.read_counts(), board.estop_input(),
                                board.bottom_switch())
        board.set_drive(duty, enable)
        out = app.take_output()
        if out:
            board.usb_write(out)
        board.feed_watchdog()
        # A flash write can take tens of ms: only while the motor is not driven, fed around it.
        if not healthy and duty == 0 and time.ticks_diff(now, start) > HEALTHY_MS:
            healthy = True
            board.feed_watchdog()
            _write_count(0)
            board.feed_watchdog()
        if app.maintenance_requested:
            board.set_drive(0, False)
            with open(MAINT_FLAG, "w") as f:
                f.write("1")
            time.sleep_ms(50)  # let the ACK leave
            board.reset()
        deadline = time.ticks_add(deadline, PERIOD_MS)
        wait = time.ticks_diff(deadline, time.ticks_ms())
        if wait > 0:
            time.sleep_ms(wait)
        elif wait < -10 * PERIOD_MS:
            deadline = time.ticks_ms()  # fell far behind: do not try to catch up in a burst


def main():
    board = Board()
    board.set_drive(0, False)
    if board.maintenance_pin_held():
        maintenance(board, "MAINT pin held at boot")
        return
    if _exists(MAINT_FLAG):
        os.remove(MAINT_FLAG)
        maintenance(board, "requested by the host")
        return
    wdt_reset = board.reset_was_watchdog()
    bad_boots = _read_count()
    if bad_boots >= CRASH_LIMIT:
        _write_count(0)
        maintenance(board, "%d consecutive crashed or watchdog boots" % bad_boots)
        return
    # Counted as bad until it has run HEALTHY_MS; a crash or hang before then counts.
    _write_count(bad_boots + 1)
    try:
        run(board, wdt_reset)
    except Exception as e:  # never leave the motor driven after a crash
        board.set_drive(0, False)
        sys.print_exception(e)
        board.reset()


main()
