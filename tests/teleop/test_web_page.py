"""The WebXR page in headless Chromium (Debian's package) against the real robot side: the page
served by :class:`WebTeleopServer` over HTTPS (a certificate made by ``make_certificate``, trusted
by its key's hash only), a scripted XR device injected before the page's own scripts
(``data/webxr_scripted.js``), Chromium driven over its DevTools protocol on 127.0.0.1.

The page enters an ``immersive-vr`` session, streams both controllers over the WebSocket, and the
Quest mapping -> ``TeleopSession`` -> the real network interface -> the real supervisor -> the
lift's firmware and plant (tests/api/api_rig.py's LiftRobot) follow: both grips switch to lift
mode, the left grip raises the lift, the controllers' tracking lost stops it. The frames as they
arrived from the page, through the same mapper with a measured EE, give an EE target that moves
with the scripted controller while the clutch is engaged -- the same target the Quest app's text
gives for the same motion. A screenshot of the page goes to the notes' evidence."""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from yor_client.client import RobotClient
from yor_client.poses import pose_to_pq, pq_to_pose
from yor_client.teleop.mapping import QuestMapper, TeleopLimits, quat_down
from yor_client.teleop.quest import QuestFrame, format_quest, parse_quest
from yor_client.teleop.session import TeleopSession, run
from yor_client.teleop.web import StatusTap, WebTeleopServer, make_certificate

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "api"))
from api_rig import LiftRobot
from test_quest_live import REST
from test_quest_live import _enabled as _enabled_once

DATA = Path(__file__).resolve().parent / "data"
SCREENSHOT = Path("/work/notes/s7/webxr_page.png")
HEADSET = Path("/work/notes/s7/webxr_headset.png")

# The scripted operator, in WebXR's frame (-z forward), by frame index (72 Hz; a loaded machine
# stretches the script, never skips a step): both controllers at rest; the left X (button 4)
# pressed at frames 30-39 (the clutch); the left controller 5 cm forward and 3 cm up over frames
# 50-120, held; both grips (button 1) at 140-169 (lift mode); the left grip alone 185-274 (the
# lift up); the session blurred (a system menu) for frames 125-134 and from 275 the controllers
# untracked: the page sends nothing then (the dead-man).
SCRIPT = """
window.__yorXrScript = (t, n) => {
  const hand = (x) => ({pos: [x, 1.0, -0.3], quat: [0, 0, 0, 1],
                        pressed: [false, false, false, false, false, false, false],
                        values: [0, 0, 0, 0, 0, 0, 0], axes: [0, 0, 0, 0]});
  const l = hand(-0.2), r = hand(0.2);
  if (n >= 275) return {left: null, right: null};
  const k = Math.min(Math.max((n - 50) / 70, 0), 1);
  l.pos = [-0.2, 1.0 + 0.03 * k, -0.3 - 0.05 * k];
  if (n >= 30 && n < 40) { l.pressed[4] = true; l.values[4] = 1; }
  const grip = (h) => { h.pressed[1] = true; h.values[1] = 1; };
  if (n >= 140 && n < 170) { grip(l); grip(r); }
  if (n >= 185) grip(l);
  return {left: l, right: r, blurred: n >= 125 && n < 135};
};
"""


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        why = "Debian's chromium is not installed (apt-get install -y chromium)"
        if os.environ.get("CI"):
            pytest.fail(f"{why}: CI installs it")
        pytest.skip(why)
    return path


def _spki_hash(cert: Path) -> str:
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    spki = x509.load_pem_x509_certificate(cert.read_bytes()).public_key().public_bytes(
        serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    return base64.b64encode(hashlib.sha256(spki).digest()).decode()


class DevTools:
    """One page of a headless Chromium over its DevTools protocol (a WebSocket on 127.0.0.1)."""

    def __init__(self, chromium: str, profile: Path, cert: Path) -> None:
        # Chromium's singleton socket lives in $TMPDIR/org.chromium.Chromium.*, left behind when
        # the test ends it: a directory of its own, removed in close(). Short (in /tmp): a
        # socket's path has at most 107 bytes, and Chromium aborts beyond (pytest's tmp_path
        # under xdist is too long).
        self._tmp = tempfile.TemporaryDirectory(prefix="yor-cr-")
        self.proc = subprocess.Popen(
            ["nice", "-n", "19", chromium, "--headless", "--no-sandbox", "--no-first-run",
             "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
             f"--user-data-dir={profile}", "--enable-unsafe-swiftshader",
             "--use-angle=swiftshader", f"--ignore-certificate-errors-spki-list="
             f"{_spki_hash(cert)}", "--window-size=900,1300", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env={**os.environ, "TMPDIR": self._tmp.name})
        port_file = profile / "DevToolsActivePort"
        end = time.monotonic() + 30.0
        while not (port_file.is_file() and port_file.read_text().count("\n") >= 1):
            if time.monotonic() > end or self.proc.poll() is not None:
                self.proc.kill()
                self.proc.wait()
                self._tmp.cleanup()
                raise AssertionError(f"chromium did not start (exit {self.proc.poll()})")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            targets = json.loads(r.read())
        page = next(t for t in targets if t["type"] == "page")
        from websockets.sync.client import connect

        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(
            connect(page["webSocketDebuggerUrl"], max_size=2 ** 26, open_timeout=10))
        self._id = 0

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=30))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise AssertionError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))

    def eval(self, expression: str) -> Any:
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                      awaitPromise=True, userGesture=True)
        if "exceptionDetails" in r:
            raise AssertionError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait(self, expression: str, timeout_s: float = 20.0) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            v = self.eval(expression)
            if v:
                return v
            time.sleep(0.05)
        raise AssertionError(f"not within {timeout_s} s: {expression} "
                             f"(page: {self.eval('JSON.stringify(window.yorTeleop)')})")

    def close(self) -> None:
        try:
            self._stack.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self._tmp.cleanup()


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[tuple[DevTools, Path, Path]]:
    chromium = _chromium()
    cert, key = make_certificate(tmp_path / "cert", ["localhost", "127.0.0.1"])
    profile = Path(tempfile.mkdtemp(prefix="yor-chromium-", dir=tmp_path))
    b = DevTools(chromium, profile, cert)
    try:
        yield b, cert, key
    finally:
        b.close()


@pytest.fixture(scope="module")
def robot() -> Iterator[LiftRobot]:
    with LiftRobot(lease_timeout_s=0.3).start(home=True) as r:
        yield r


class Recording(WebTeleopServer):
    """The server, every frame it accepted kept with its arrival (the teleop loop itself takes
    only the newest at each step)."""

    frames: list[tuple[QuestFrame, float]]

    def feed(self, text: str | bytes, arrival_s: float) -> dict[str, Any]:
        answer = super().feed(text, arrival_s)
        got = self.latest()
        if answer["type"] == "ack" and got is not None:
            self.frames = [*getattr(self, "frames", []), got]
        return answer


def _enabled(r: LiftRobot) -> None:
    """The lift enabled by an operator (again if a loaded machine got in the way: the runtime's
    lock held too long, or the operator's short lease expired between its requests)."""
    from yor_client.errors import RefusedError

    for attempt in range(3):
        try:
            _enabled_once(r)
            return
        except RefusedError as e:
            if not ("held its lock" in str(e) or "not a live lease" in str(e)) or attempt == 2:
                raise
            r.server.leases.clear()


def test_the_page_streams_the_scripted_controllers_and_the_robot_follows(
        browser: tuple[DevTools, Path, Path], robot: LiftRobot) -> None:
    b, cert, key = browser
    r = robot
    _enabled(r)
    heights: list[tuple[float, float]] = []
    said: list[str] = []
    tap = StatusTap(QuestMapper())
    token = "scripted-operator-key-0123"
    with Recording(cert, key, "127.0.0.1", 0, token=token, status=tap.status) as web, \
            RobotClient(**r.client_kwargs()) as c:
        # The lease's own dead-man is tests/teleop/test_quest_live.py's; 1 s here so a loaded
        # machine's scheduling does not end it mid-script.
        session = TeleopSession(c, "quest", ["lift"], say=said.append, lease_timeout_s=1.0)
        session.start()
        stop = threading.Event()

        def done() -> bool:
            heights.append((time.monotonic(), r.sim.plant.position_m))
            return stop.is_set()

        failed: list[BaseException] = []

        def teleop() -> None:  # the loop of yor teleop web (_drive), in a thread
            try:
                run(session, web.latest, tap, rate_hz=60.0, should_stop=done,
                    wait_newer=web.wait_newer)
            except BaseException as e:
                failed.append(e)
                raise

        loop = threading.Thread(target=teleop, daemon=True)
        loop.start()
        try:
            b.call("Page.enable")
            b.call("Page.addScriptToEvaluateOnNewDocument",
                   source=(DATA / "webxr_scripted.js").read_text() + SCRIPT)
            b.call("Page.navigate", url=f"https://127.0.0.1:{web.port}/#k={token}")
            b.wait("window.yorTeleop && window.yorTeleop.state === 'connected' && "
                   "window.yorTeleop.rttMs !== null")  # a ping answered before the session
            b.wait("!document.getElementById('enter-vr').disabled")
            b.eval("document.getElementById('enter-vr').click()")
            b.wait("window.__yorXr.sessions === 1")
            b.wait("window.yorTeleop.robot && window.yorTeleop.robot.mode === 'lift' || "
                   "window.__yorXr.frames > 320", 60.0)
            assert not failed, failed
            assert b.eval("window.yorTeleop.robot.mode") == "lift", (said, session.refusals)
            png = b.call("Page.captureScreenshot", format="png")["data"]
            SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
            SCREENSHOT.write_bytes(base64.b64decode(png))
            view = b.wait("window.__yorXr.view", 60.0)  # the headset's view at frame 160
            HEADSET.write_bytes(base64.b64decode(view.split(",", 1)[1]))
            b.wait("window.__yorXr.frames > 275 && !window.yorTeleop.sending", 60.0)
            page = b.eval("JSON.stringify(window.yorTeleop)")
            time.sleep(2.0)  # stale 0.1 s after the last pose; the lift stopped
        finally:
            stop.set()
            loop.join(timeout=5.0)
    state = json.loads(page)
    frames = web.frames
    assert state["refused"] == 0 and state["rttMs"] is not None, state
    assert state["lastError"] == "", state  # the headset's panel drew, among others
    assert web.errors == 0 and web.connections == 1
    assert state["sent"] == 265 and web.received >= 265, (state, web.received)  # + pings
    # The robot followed: lift mode, the lift up under the left grip, stopped without poses.
    assert "teleop: mode lift" in said, said
    assert "teleop: input stale: arms hold, base and lift stop" in said, said
    lift_mode = [i for i, (f, _) in enumerate(frames)
                 if f.left.hand_trigger == 1.0 and f.right.hand_trigger == 1.0]
    assert lift_mode, "no frame with both grips arrived"
    up = [a for f, a in frames[lift_mode[-1]:] if f.left.hand_trigger == 1.0
          and f.right.hand_trigger == 0.0]
    assert len(up) > 40, len(up)

    def height(at: float) -> float:
        return next(h for t, h in heights if t >= at)

    gaps = np.diff([a for _, a in frames])
    assert height(up[-1]) - height(up[0]) > 0.005, (  # 12-35 mm/s from the grip
        said, session.refusals, f"largest gap between poses {gaps.max():.3f} s")
    # Stale 0.1 s after the last pose and the lift stopped; on a loaded machine whose teleop loop
    # is starved, by the lease's 1 s at the latest. Nothing after.
    after = [h for t, h in heights if t > up[-1] + 1.5]
    assert after and max(after) - min(after) < 0.001, (len(after), after[:3], after[-3:])
    assert abs(r.sim.plant.velocity_mps) < 1e-3, (
        r.sim.plant.velocity_mps, r.sim.plant.position_m, heights[-3:], up[-1], said)
    assert not r.server.leases
    # The frames as they arrived, through the mapper with the left EE measured at its home: the
    # target follows the controller while the clutch is engaged, as the app's text would.
    home = TeleopLimits().home_pos_m["left"]
    ee = {"left": (np.array(home), np.array(quat_down("left"))), "right": None}
    page_mapper, app_mapper = QuestMapper(), QuestMapper()
    targets: list[tuple[np.ndarray, np.ndarray]] = []
    for frame, stamp in frames:
        a = page_mapper.step(frame, stamp, stamp, ee).arms["left"]
        b_ = app_mapper.step(parse_quest(format_quest(frame)), stamp, stamp, ee).arms["left"]
        assert a == b_
        if a.mode == "track":
            targets.append((np.array(a.pos), np.array(a.quat)))
    assert len(targets) > 100
    moved = targets[-1][0] - targets[0][0]
    # 5 cm forward (WebXR -z) and 3 cm up: the Quest app's +z 5 cm and +y 3 cm, re-expressed in
    # the EE frame (retarget's H); 5.8 cm, the orientation kept.
    assert abs(np.linalg.norm(moved) - np.hypot(0.05, 0.03)) < 0.003, moved
    assert np.allclose(targets[-1][1], targets[0][1], atol=1e-6)
    want = _app_target(home)
    assert np.linalg.norm(targets[-1][0] - want) < 0.003, (targets[-1][0], want)


def _app_target(home: tuple[float, float, float]) -> np.ndarray:
    """The EE target the Quest app's text gives for the same motion (Unity: +z forward)."""
    mapper = QuestMapper()
    ee = {"left": (np.array(home), np.array(quat_down("left"))), "right": None}

    def frame(primary: bool, dz: float, dy: float) -> QuestFrame:
        left = dataclasses.replace(REST, primary=primary, position_m=(-0.2, 1.0 + dy, 0.3 + dz))
        return QuestFrame(left=left, right=REST)

    mapper.step(frame(False, 0.0, 0.0), 0.0, 0.0, ee)
    mapper.step(frame(True, 0.0, 0.0), 0.01, 0.01, ee)
    arm = mapper.step(frame(False, 0.05, 0.03), 0.02, 0.02, ee).arms["left"]
    assert arm.mode == "track"
    pos, _ = pose_to_pq(pq_to_pose(arm.pos, arm.quat))
    return np.asarray(pos)
