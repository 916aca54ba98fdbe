"""The host lift driver against the firmware core in lock-step: handshake, params, faults.

(The checks between command sources and the driver are the supervisor's: tests/safety.)
"""

from __future__ import annotations

import struct

import pytest
from yor_lift_fw import control, protocol

from hil_sim.lockstep import LiftLockstep, make_client
from yor_host.config import LiftConfig, load_config, with_overrides
from yor_host.hal.lift import LiftClient, LiftError, firmware_params


@pytest.fixture
def cfg() -> LiftConfig:
    return load_config().lift


def connected(cfg: LiftConfig, start_m: float = 0.03, **kw: object) -> tuple[LiftLockstep,
                                                                              LiftClient]:
    sim = LiftLockstep({"initial_position_m": start_m}, seed=kw.get("seed", 0))  # type: ignore[arg-type]
    client = make_client(cfg, sim)
    client.connect()
    return sim, client


def homed(cfg: LiftConfig) -> tuple[LiftLockstep, LiftClient]:
    sim, client = connected(cfg)
    drv = client.driver
    client.command(drv.home)
    client.wait_until(lambda: drv.telemetry is not None and drv.telemetry.homed
                      and drv.telemetry.state == "idle", 20.0, "homing")
    return sim, client


def test_handshake_reports_firmware_version_and_implementation(cfg: LiftConfig) -> None:
    _sim, client = connected(cfg)
    drv = client.driver
    assert drv.ready
    assert drv.firmware_version == "0.1.0"
    assert drv.implementation.startswith("cpython-lockstep")
    assert drv.telemetry is not None and drv.telemetry.params_set


def test_a_gain_changed_in_the_toml_is_used_by_the_emulated_pico() -> None:
    base = load_config()
    changed = with_overrides(base, {"lift.ki_vel_duty_per_mm": 0.037})
    sim, client = connected(changed.lift)
    expected = firmware_params(changed.lift)["ki_vel"]
    assert sim.app.ctl.p["ki_vel"] == expected
    assert expected == struct.unpack("<f", struct.pack("<f", 0.037))[0]
    tel = client.driver.telemetry
    assert tel is not None and tel.param_hash == client.driver.expected_hash
    # and the default set hashes differently
    assert firmware_params(base.lift)["ki_vel"] != expected


def test_host_silence_stops_the_motor_within_the_link_timeout(cfg: LiftConfig) -> None:
    sim, client = homed(cfg)
    drv = client.driver
    client.command(lambda now: drv.move_to_travel(0.4, now))
    client.spin(1.0)
    assert sim.duty != 0
    # The host process dies: nothing more is sent. Count how long the motor keeps driving.
    t_dead = sim.t_s
    last_rx = sim.t_s
    while sim.duty != 0 and sim.t_s - t_dead < 2.0:
        sim.step()
    assert sim.duty == 0
    assert sim.t_s - last_rx <= cfg.link_timeout_s + 0.01
    assert sim.app.ctl.faults & control.F_LINK
    # It stays stopped, and a new handshake (our driver reconnecting) restores the link.
    sim.sleep(1.0)
    assert sim.duty == 0
    client.spin(1.0)
    assert drv.ready and sim.app.link_ok


def test_board_reset_is_detected_and_cached_state_forgotten(cfg: LiftConfig) -> None:
    sim, client = homed(cfg)
    drv = client.driver
    assert drv.telemetry is not None and drv.telemetry.homed
    sim.reset_board()
    client.wait_until(lambda: drv.events.board_restarts == 1, 2.0, "restart detection")
    client.wait_until(lambda: drv.ready and drv.telemetry is not None, 3.0, "re-handshake")
    assert not drv.telemetry.homed
    with pytest.raises(LiftError, match="not homed"):
        client.command(lambda now: drv.move_to_travel(0.3, now))


def test_unplug_and_replug_reconnects(cfg: LiftConfig) -> None:
    sim, client = homed(cfg)
    drv = client.driver
    sim.link.unplugged = True
    client.spin(0.5)
    assert not drv.port_open and drv.telemetry is None
    assert drv.is_stale(sim.now())
    sim.link.unplugged = False
    client.wait_until(lambda: drv.ready, 3.0, "reconnect")
    assert drv.events.reconnects == 2


def test_commands_before_the_handshake_raise_a_clear_error(cfg: LiftConfig) -> None:
    sim = LiftLockstep()
    client = make_client(cfg, sim)
    with pytest.raises(LiftError, match="not connected"):
        client.driver.home(0.0)


def test_missing_port_is_a_clear_error_and_no_crash(cfg: LiftConfig) -> None:
    from dataclasses import replace

    from yor_host.core.clock import RealClock
    from yor_host.hal.lift import LiftDriver

    drv = LiftDriver(replace(cfg, port="/dev/does-not-exist-yor", handshake_timeout_s=0.2))
    client = LiftClient(drv, RealClock())
    with pytest.raises(LiftError, match="does-not-exist-yor"):
        client.connect(timeout_s=0.3)


def test_firmware_refusal_is_reported_with_its_reason(cfg: LiftConfig) -> None:
    _sim, client = connected(cfg)
    with pytest.raises(LiftError, match="not homed"):
        client.command(lambda now: client.driver.move_to_travel(0.3, now))
    assert protocol.RESULT_NAMES[protocol.NOT_HOMED] == "not homed"
