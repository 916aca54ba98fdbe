"""LiftApp: the firmware's protocol endpoint, link watchdog and control, as step functions.

main.py owns the clock and the board and calls, every control period:
    app.feed(board.usb_read(), now_ms)
    duty, enable = app.step(now_ms, board.read_counts(), board.estop_input())
    board.set_drive(duty, enable); board.usb_write(app.take_output())
Nothing here sleeps, reads a clock or touches hardware, so the same object runs on the Pico, under
the MicroPython unix port, in CPython tests and in the lock-step simulator.

Link rules: any valid frame keeps the link alive. The link comes up with HELLO; if no valid frame
arrives within link_timeout_ms the motor stops and motion commands are refused (NO_LINK) until the
host handshakes again. Within a session sequence numbers must increase (replays are refused).
"""

import struct

from . import FIRMWARE_VERSION, control, params, protocol, ticks

PERIOD_MS = 5  # main.py's control period: 200 Hz
# The RP2040 hardware watchdog (main.py starts it): a loop that stops feeding it for this long
# resets the board, which comes up with the motor off. 150 ms = 30 control periods; the loop's
# worst step on the MicroPython unix port is measured by tests/firmware/test_watchdog_hang.py
# (a few ms, well below it), and it stays below the link timeout (250 ms, at most 300), so a hung
# loop is cut off before the host's silence would be, at most 5.3 mm of travel at 35 mm/s.
WDT_TIMEOUT_MS = 150

FLAG_HOMED = 0x01
FLAG_ESTOP_IN = 0x02
FLAG_LINK_OK = 0x04
FLAG_PARAMS_SET = 0x08
FLAG_AT_TARGET = 0x10
FLAG_MAINT = 0x20
FLAG_TRAVEL_VERIFIED = 0x40  # homed on evidence of the whole operating range (see control.py)
FLAG_BOTTOM_SWITCH = 0x80  # a bottom limit switch is fitted and reads closed

_MOTION = (protocol.HOME, protocol.MOVE, protocol.VELOCITY)


class LiftApp:
    def __init__(self, boot_id, implementation="", wdt_reset=False):
        self.boot_id = boot_id & 0xFFFFFFFF
        self.implementation = implementation
        self.params = params.defaults()
        self.param_hash = params.param_hash(self.params)
        self.params_set = False
        self.ctl = control.LiftControl(self.params)
        if wdt_reset:
            self.ctl.faults |= control.F_WDT_RESET
        self.reader = protocol.FrameReader()
        self.link_ok = False
        self.last_rx_ms = None
        self.last_seq = 0
        self.maintenance_requested = False
        self._out = []
        self._tx_seq = 0
        self._estop_in = False
        self._last_telem_ms = None
        self._prev_ms = None
        self.uptime_ms = 0

    # -- I/O -----------------------------------------------------------------------------------
    def take_output(self):
        if not self._out:
            return b""
        data = b"".join(self._out)
        self._out = []
        return data

    def _send(self, msg_type, payload):
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        self._out.append(protocol.encode_frame(msg_type, self._tx_seq, payload))
        if len(self._out) > 32:  # host not reading: keep memory bounded, newest wins
            self._out.pop(0)

    def _ack(self, msg_type, seq, result, detail=0):
        self._send(protocol.ACK, protocol.pack_ack(msg_type, seq, result, detail))

    def feed(self, data, now_ms):
        if not data:
            return
        for msg_type, seq, payload in self.reader.feed(data):
            self._handle(msg_type, seq, payload, now_ms)

    # -- frames --------------------------------------------------------------------------------
    def _handle(self, msg_type, seq, payload, now_ms):
        if msg_type == protocol.HELLO:
            self.link_ok = True
            self.last_rx_ms = now_ms
            self.last_seq = seq
            self.ctl.faults &= ~control.F_LINK
            self._send(protocol.HELLO_REPLY, protocol.pack_hello_reply(
                self.boot_id, self.param_hash, FIRMWARE_VERSION, self.implementation))
            return
        if msg_type == protocol.STATUS_REQ:
            if self.link_ok and protocol.seq_newer(seq, self.last_seq):
                self.last_rx_ms = now_ms
                self.last_seq = seq
            self._send_status(now_ms)
            return
        if msg_type == protocol.MAINT:
            (magic,) = struct.unpack(protocol.MAINT_FMT, payload)
            if magic != protocol.MAINT_MAGIC:
                self._ack(msg_type, seq, protocol.BAD_PAYLOAD)
                return
            self.ctl.stop()
            self.maintenance_requested = True
            self._ack(msg_type, seq, protocol.OK)
            return
        if msg_type >= 0x80:
            return  # a lift -> host type echoed back: ignore
        if not self.link_ok:
            self._ack(msg_type, seq, protocol.NO_LINK)
            return
        if not protocol.seq_newer(seq, self.last_seq):
            self._ack(msg_type, seq, protocol.BAD_SEQ)
            return
        self.last_seq = seq
        self.last_rx_ms = now_ms
        ctl = self.ctl
        if msg_type == protocol.PARAMS:
            self._handle_params(seq, payload)
        elif msg_type == protocol.HOME:
            self._ack(msg_type, seq, ctl.home(now_ms))
        elif msg_type == protocol.MOVE:
            (target,) = struct.unpack(protocol.MOVE_FMT, payload)
            self._ack(msg_type, seq, ctl.move_to(target, now_ms))
        elif msg_type == protocol.VELOCITY:
            (v,) = struct.unpack(protocol.VELOCITY_FMT, payload)
            self._ack(msg_type, seq, ctl.set_velocity(v, now_ms))
        elif msg_type == protocol.STOP:
            ctl.stop()
            self._ack(msg_type, seq, protocol.OK)
        elif msg_type == protocol.CLEAR:
            self._ack(msg_type, seq, ctl.clear(self._estop_in))

    def _handle_params(self, seq, payload):
        if len(payload) != params.SIZE:
            self._ack(protocol.PARAMS, seq, protocol.BAD_PARAM, 0xFF)
            return
        if self.ctl.state in (control.HOMING, control.MOVING, control.VELOCITY):
            self._ack(protocol.PARAMS, seq, protocol.BAD_STATE)
            return
        p = params.unpack(payload)
        bad = params.validate(p)
        if bad is not None:
            # The field, the kind of bound and the limit first, then the ACK that refuses.
            self._send(protocol.REFUSAL, protocol.pack_refusal(protocol.PARAMS, seq, bad[0],
                                                               bad[2], bad[3]))
            self._ack(protocol.PARAMS, seq, protocol.BAD_PARAM, bad[0])
            return
        self.params = p
        self.param_hash = params.param_hash(p)
        self.params_set = True
        self.ctl.set_params(p)
        self._ack(protocol.PARAMS, seq, protocol.OK)

    # -- periodic ------------------------------------------------------------------------------
    def step(self, now_ms, counts, estop_in, bottom_in=None):
        """bottom_in: the bottom limit switch (True = closed), None when none is fitted."""
        if self._prev_ms is not None:
            self.uptime_ms += max(0, ticks.diff(now_ms, self._prev_ms))
        self._prev_ms = now_ms
        self._estop_in = estop_in
        if self.link_ok and ticks.diff(now_ms, self.last_rx_ms) > self.params["link_timeout_ms"]:
            self.link_ok = False
            self.ctl.faults |= control.F_LINK
            self.ctl.stop()
        if self.maintenance_requested:
            self.ctl.stop()
        duty, enable = self.ctl.step(now_ms, counts, estop_in, bottom_in)
        if not self.link_ok and self.ctl.state in (control.HOMING, control.MOVING,
                                                  control.VELOCITY):
            self.ctl.stop()
            duty = 0
        if self.link_ok:
            if (self._last_telem_ms is None
                    or ticks.diff(now_ms, self._last_telem_ms) >= self.params["telem_ms"]):
                self._send_status(now_ms)
        return duty, enable

    def flags(self):
        f = 0
        if self.ctl.homed:
            f |= FLAG_HOMED
        if self._estop_in:
            f |= FLAG_ESTOP_IN
        if self.link_ok:
            f |= FLAG_LINK_OK
        if self.params_set:
            f |= FLAG_PARAMS_SET
        if self.ctl.at_target:
            f |= FLAG_AT_TARGET
        if self.maintenance_requested:
            f |= FLAG_MAINT
        if self.ctl.homed and self.ctl.travel_verified:
            f |= FLAG_TRAVEL_VERIFIED
        if self.ctl.bottom_in:
            f |= FLAG_BOTTOM_SWITCH
        return f

    def _send_status(self, now_ms):
        self._last_telem_ms = now_ms
        c = self.ctl
        self._send(protocol.STATUS, protocol.pack_status(
            c.state, self.flags(), c.faults, c.travel_um, c.velocity_um_s, c.target_um, c.duty,
            self.param_hash, self.boot_id, self.uptime_ms, self.reader.bad, self.last_seq))
