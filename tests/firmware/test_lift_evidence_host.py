"""The host's side of the firmware's homing evidence and ceilings: named faults in telemetry, the
supervisor and ``yor lift status``; parameter refusals that name the field and the limit.

Lock-step (fast): the unchanged firmware core (``yor_lift_fw``) on hil_sim's motor-and-screw
plant, the host's LiftDriver over the simulated serial line, the supervisor.
"""

from __future__ import annotations

import struct
from dataclasses import replace

import pytest
from yor_lift_fw import control as fwcontrol
from yor_lift_fw import params as fwparams
from yor_lift_fw import protocol

from hil_sim.lift_demo import supervised
from hil_sim.lockstep import LiftLockstep
from yor_host.cli.lift import status_obj, status_text
from yor_host.commands import LiftCommand
from yor_host.config import load_config
from yor_host.hal.lift import LiftDriver, LiftError, firmware_params
from yor_host.safety.supervisor import State

CFG = load_config()


class _DeadEncoder:
    """Wraps a plant: the encoder cable is off, the column still moves."""

    def __init__(self, plant: object) -> None:
        self._plant = plant
        self._counts = plant.encoder_counts()  # type: ignore[attr-defined]

    def encoder_counts(self) -> int:
        return int(self._counts)

    def __getattr__(self, name: str) -> object:
        return getattr(self._plant, name)


def test_a_dead_encoder_homing_is_a_named_fault_in_telemetry_supervisor_and_status() -> None:
    sim = LiftLockstep({"initial_position_m": 0.2}, seed=4)
    sim.plant = _DeadEncoder(sim.plant)  # type: ignore[assignment]
    s = supervised(CFG, sim)
    s.connect()
    s.enable()
    s.run(LiftCommand.home())
    drv = s.driver
    s.wait_until(lambda: drv.telemetry is not None and drv.telemetry.state == "fault", 20.0,
                 "the homing fault")
    s.spin(0.1)
    tel = drv.telemetry
    assert tel is not None and not tel.homed
    assert (fwcontrol.F_HOME_NO_COUNTS, "homing_no_counts") in fwcontrol.FAULT_NAMES
    assert "homing_no_counts" in tel.faults
    assert s.supervisor.state("lift") is State.FAULT
    assert "homing_no_counts" in (s.supervisor.latched_reason("lift") or "")
    obj = status_obj(s)
    assert "homing_no_counts" in obj["faults"] and obj["homed"] is False
    assert "homing_no_counts" in status_text(obj)
    assert sim.max_abs_velocity_mps <= CFG.lift.speed_max_mps  # no runaway without feedback


def test_the_first_ascent_is_unverified_then_verified_in_telemetry() -> None:
    sim = LiftLockstep({"initial_position_m": 0.01}, seed=2)
    s = supervised(CFG, sim)
    s.connect()
    s.enable()
    s.run(LiftCommand.home())
    drv = s.driver
    s.wait_until(lambda: drv.telemetry is not None and drv.telemetry.homed
                 and drv.telemetry.state == "idle", 30.0, "homing")
    assert drv.telemetry is not None and not drv.telemetry.travel_verified
    assert status_obj(s)["travel_verified"] is False
    top = CFG.lift.operating_height_max_m
    s.run(LiftCommand.move_to(top))
    s.wait_until(lambda: s.telemetry_settled(top), 80.0, "the soft maximum")
    assert drv.telemetry.travel_verified  # type: ignore[union-attr]


def test_a_host_set_beyond_a_firmware_ceiling_is_refused_before_sending() -> None:
    lift = replace(CFG.lift, stall_duty_min=0.9)  # robot.toml's own range allows up to 1.0
    with pytest.raises(LiftError) as e:
        firmware_params(lift)
    text = str(e.value)
    assert "stall_duty = 0.9" in text and "lift.stall_duty_min" in text
    assert "ceiling 0.5" in text


def test_a_refusal_from_the_firmware_names_field_and_limit() -> None:
    """A board whose bounds are tighter than this host's module (another firmware version) says
    which field and which limit; the host reports it and never comes up."""
    sim = LiftLockstep({"initial_position_m": 0.01}, seed=1)
    driver = LiftDriver(CFG.lift, open_transport=sim.link.host_end)
    bad = dict(driver.expected_params)
    bad["stall_ms"] = fwparams.STALL_MS_CEIL + 100
    driver.expected_params = bad
    for _ in range(100):
        driver.service(sim.now())
        sim.sleep(0.01)
    assert not driver.ready
    assert driver.last_error.startswith("lift firmware refused: lift parameter stall_ms = 600")
    assert "lift.stall_time_ms" in driver.last_error
    assert f"ceiling {fwparams.STALL_MS_CEIL}" in driver.last_error
    assert sim.app.params == fwparams.defaults()


def test_a_parameter_set_refused_for_the_boards_state_is_not_called_a_bad_parameter() -> None:
    """A board busy moving (another host's session) refuses the parameter set with BAD_STATE:
    the host says so and handshakes again, instead of blaming the first parameter."""
    sim = LiftLockstep({"initial_position_m": 0.01}, seed=1)
    sim.app.ctl.state = fwcontrol.MOVING  # busy: the firmware refuses new parameters
    driver = LiftDriver(CFG.lift, open_transport=sim.link.host_end)
    for _ in range(30):
        driver.service(sim.now())
        sim.sleep(0.01)
        if driver.last_error:
            break
    assert not driver.ready
    assert "did not take the parameter set: not allowed in this state" in driver.last_error
    assert "rejected parameter" not in driver.last_error


def test_refusal_frames_are_part_of_the_one_wire_definition() -> None:
    assert protocol.SIZES[protocol.REFUSAL] == (protocol.REFUSAL_SIZE, protocol.REFUSAL_SIZE)
    assert struct.calcsize(protocol.REFUSAL_FMT) == protocol.REFUSAL_SIZE
    frame = protocol.encode_frame(protocol.REFUSAL, 9, protocol.pack_refusal(
        protocol.PARAMS, 7, fwparams.INDEX["travel_um"], fwparams.ABOVE_MAX,
        fwparams.TRAVEL_MAX_UM))
    (t, seq, payload), = protocol.FrameReader().feed(frame)
    assert (t, seq) == (protocol.REFUSAL, 9)
    assert protocol.unpack_refusal(payload) == (protocol.PARAMS, 7, fwparams.INDEX["travel_um"],
                                                fwparams.ABOVE_MAX, float(fwparams.TRAVEL_MAX_UM))
