"""The error messages a builder met (issue 13): each names its cause and its fix, and comes when
the cause is known rather than after a time-out.

1. a lift port that is a directory, a regular file or /dev/null;
2. a SocketCAN bus on a kernel without SocketCAN (or without that interface);
3. a socketcand URL nothing listens on;
4. ``yor sim --config FILE`` (a missing file, and a file whose values the simulator uses);
5. the supervisor's routine transitions (enable, disable) logged below WARNING, stops at WARNING;
6. ``yor arms park`` when a fault latches before the arm is seated.
"""

from __future__ import annotations

import json
import logging
import os
import pty
import signal
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import can
import pytest

from hil_sim.lift_demo import supervised
from hil_sim.lockstep import LiftLockstep
from hil_sim.piper import EmulatedArms
from yor_host import cli
from yor_host.arm.session import park_arms
from yor_host.config import load_config
from yor_host.hal.canbus import BusOpenError, open_bus
from yor_host.hal.lift import LiftError, SerialTransport, not_a_serial_port
from yor_host.hal.socketcand_bus import SocketcandBus

REPO = Path(__file__).resolve().parent.parent
PORT_FIX = "set lift.port in robot.toml (or --port) to the Pico's device"
LINUX_DEV_CLASSES = os.path.exists("/sys/dev/char/1:3")  # /dev/null's entry in sysfs


def _free_port() -> int:
    with socket.socket() as s:  # bound, never listening: a connect to it is refused
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("yor: error: ")]
    assert len(lines) == 1, err
    return lines[0]


# -- 1. the lift port ------------------------------------------------------------------------

def test_a_directory_or_a_file_as_the_lift_port_says_so(tmp_path: Path) -> None:
    plain = tmp_path / "ttyACM0"
    plain.write_text("")
    for path, kind in ((tmp_path, "a directory"), (plain, "a regular file")):
        assert not_a_serial_port(str(path)) == kind
        with pytest.raises(LiftError) as e:
            SerialTransport(str(path))
        assert str(e.value).startswith(f"lift port {path} is {kind}, not a serial port: "
                                       f"{PORT_FIX}")


@pytest.mark.skipif(not LINUX_DEV_CLASSES, reason="needs Linux's /sys/dev/char")
def test_dev_null_as_the_lift_port_says_so_and_a_pty_passes() -> None:
    assert not_a_serial_port("/dev/null") == "a character device of class mem"
    with pytest.raises(LiftError, match=r"/dev/null is a character device of class mem, not a "
                                        r"serial port: set lift\.port"):
        SerialTransport("/dev/null")
    master, slave = pty.openpty()  # what the simulator's lift is: a terminal
    try:
        name = os.ttyname(slave)
        assert not_a_serial_port(name) == ""
        SerialTransport(name).close()
    finally:
        os.close(master)
        os.close(slave)
    assert not_a_serial_port("/nonexistent/ttyACM0") == ""  # missing: the open reports it


def test_yor_lift_reports_a_directory_port_at_once(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["lift", "status", "--port", str(tmp_path)])
    line = _error(capsys)
    assert rc == 1
    # Before: "timed out after 3.0 s waiting for the lift handshake and its parameter set (...)"
    assert line == (f"yor: error: lift port {tmp_path} is a directory, not a serial port: "
                    f"{PORT_FIX}, e.g. /dev/ttyACM0 (ls /dev/ttyACM*)")


@pytest.mark.skipif(not LINUX_DEV_CLASSES, reason="needs Linux's /sys/dev/char")
def test_yor_doctor_names_dev_null_and_the_fix(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["doctor", "--only", "lift", "--port", "/dev/null", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1
    # Before: "/dev/null does not open: Could not configure port: (25, 'Inappropriate ioctl for
    # device')", fix "unplug and replug the Pico; check dmesg for USB errors"
    assert out["problems"] == [{
        "check": "port_present", "device": "lift",
        "message": "/dev/null is a character device of class mem, not a serial port",
        "fix": f"{PORT_FIX}, e.g. /dev/ttyACM0 (ls /dev/ttyACM*)"}]


# -- 2. SocketCAN ----------------------------------------------------------------------------

def _have_socketcan() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError):
        return False
    return True


def test_a_socketcan_bus_that_cannot_open_says_why_and_what_to_do() -> None:
    """Without SocketCAN in the kernel (this machine, a container, a laptop): load it or use the
    simulator; with it, an interface that does not exist: bring the adapter up."""
    with pytest.raises(BusOpenError) as e:
        open_bus("socketcan:yornosuch0")
    text = str(e.value)
    assert text.startswith("cannot open CAN bus 'socketcan:yornosuch0' (socketcan): [Errno ")
    if _have_socketcan():
        assert text.endswith("; no network interface 'yornosuch0': plug in its USB-CAN adapter "
                             "and bring it up (sudo scripts/can-up.sh yornosuch0; ip -br link; "
                             "docs/can.md)")
    else:  # before: "... (socketcan): [Errno 97] Address family not supported by protocol"
        assert text.endswith("; this kernel has no SocketCAN: on the robot load it (sudo "
                             "modprobe can_raw; docs/can.md); off the robot run yor sim and use "
                             "the bus URL it prints (socketcand://127.0.0.1:PORT/yornosuch0)")


# -- 3. socketcand: nothing listening ----------------------------------------------------------

def test_a_socketcand_port_nothing_listens_on_fails_at_once() -> None:
    """With the default connect time-out (10 s): a refused connection is not waited out."""
    port = _free_port()
    with pytest.raises(can.CanInitializationError) as e:
        SocketcandBus("swerve", "127.0.0.1", port)
    # Before, after 10 s of retries: "...: cannot connect within 10 s: [Errno 111] Connection
    # refused"
    assert str(e.value) == (
        f"socketcand server 127.0.0.1:{port} (channel 'swerve'): cannot connect: nothing "
        "listens on that port ([Errno 111] Connection refused): is yor sim running? use the "
        "URL it prints (the port changes per run)")


def test_yor_swerve_verify_on_a_dead_socketcand_url(capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    rc = cli.main(["swerve", "verify", "--json", "--bus", f"socketcand://127.0.0.1:{port}/swerve"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and not out["ok"]
    assert "nothing listens on that port" in out["error"]
    assert out["error"].endswith("is yor sim running? use the URL it prints (the port changes "
                                 "per run)")


# -- 4. yor sim --config -----------------------------------------------------------------------

def test_yor_sim_refuses_a_missing_config_file(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "robot.toml"
    rc = cli.main(["sim", "--no-sensors", "--config", str(missing)])
    assert rc == 2
    assert _error(capsys) == (f"yor: error: configuration: {missing}: cannot read "
                              "configuration: No such file or directory")


def test_yor_sim_uses_the_config_file_it_is_given(tmp_path: Path) -> None:
    """The gripper IDs of the file given reach the emulated Dynamixel bus (the shipped file has
    1 and 2)."""
    text = (REPO / "config" / "robot.toml").read_text(encoding="utf-8")
    assert "\nleft_gripper_id = 1\n" in text
    cfg = tmp_path / "robot.toml"
    cfg.write_text(text.replace("\nleft_gripper_id = 1\n", "\nleft_gripper_id = 7\n"),
                   encoding="utf-8")
    env = dict(os.environ, YOR_SIM_ENDPOINTS=str(tmp_path / "sim.json"))
    proc = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--json",
                             "--no-sensors", "--config", str(cfg)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _out, err = proc.communicate()
    assert first, err
    grippers = json.loads(first)["devices"]["grippers"]["emulates"]
    assert "(IDs 7 left, 2 right)" in grippers, grippers


# -- 5. the supervisor's log levels --------------------------------------------------------------

def test_enable_and_disable_are_info_a_stop_is_a_warning(
        caplog: pytest.LogCaptureFixture) -> None:
    cfg = load_config()
    session = supervised(cfg, LiftLockstep({"initial_position_m": 0.03}, seed=0))
    session.connect()
    caplog.set_level(logging.INFO, logger="yor_host.safety.supervisor")
    sup, now = session.supervisor, session.clock.now
    session.enable()
    sup.disable("lift", now())
    session.enable()
    sup.request_estop("the operator's test", now())
    seen = [(r.levelno, r.getMessage()) for r in caplog.records
            if r.name == "yor_host.safety.supervisor"]
    assert seen == [
        (logging.INFO, "lift: disabled -> enabled (enabled by request)"),
        (logging.INFO, "lift: enabled -> disabled (disabled by request)"),
        (logging.INFO, "lift: disabled -> enabled (enabled by request)"),
        (logging.WARNING, "lift: enabled -> estopped (software e-stop: the operator's test)"),
    ]


# -- 6. yor arms park with a latched fault ---------------------------------------------------------

def test_park_names_the_latched_fault_that_stopped_it() -> None:
    """Lock-step: the emulated left arm loses joint 2's link as the park starts; its feedback
    goes stale and the supervisor latches a fault. The park ends then, naming that fault; before,
    it ran out its whole time and reported "not seated on its rest within 3.0 s: left arm is
    approach, not seated on its park rest: ..."."""
    ch = f"yor-test-park-fault-{uuid.uuid4().hex}"
    emu = can.Bus(interface="virtual", channel=ch)
    host = can.Bus(interface="virtual", channel=ch)
    arms = EmulatedArms(emu, None)
    said: list[str] = []

    def say(text: str) -> None:
        said.append(text)
        if text == "parking: left":
            arms["left"].inject_comm_error(2)

    try:
        t0 = arms.time_s
        [out] = park_arms(load_config(), {"left": host}, timeout_s=3.0, say=say,
                          clock=lambda: arms.time_s, sleep=arms.advance)
        took_s = arms.time_s - t0
    finally:
        host.shutdown()
        emu.shutdown()
    assert "parking: left" in said
    assert not out.seated and not out.disabled
    assert out.error.startswith("stopped before it was seated: left_piper feedback stale ("), out
    assert out.error.endswith("; the arm holds: remove the cause, then run yor arms park again")
    assert took_s < 3.0  # simulated time: the park did not run out its time-out
