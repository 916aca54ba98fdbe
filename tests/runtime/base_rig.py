"""A runtime with the base and navigation over an emulated base (eight emulated SPARKs on a
virtual CAN bus, the swerve plant), stepped in lock-step on one simulated clock: the runtime's
own steps called in order, as its loops would, without threads. Shared by the ``move_to`` and
mapping-worker tests."""

from __future__ import annotations

import itertools
import math

import can

from hil_sim.spark import EmulatedBase
from hil_sim.swerve_plant import SwervePlant, SwervePlantParams
from yor_host.config import RobotConfig
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.robot import NavSetup, RobotRuntime

_n = itertools.count()


class SimClock:
    """The runtime's clock: simulated time, advanced only by :meth:`BaseNavRig.tick`."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, dt_s: float) -> None:  # the runtime's stop() flush: time passes
        self.t += dt_s


class BaseNavRig:
    """The runtime (base and navigation only) on ``cfg``; :meth:`tick` is one base period."""

    def __init__(self, cfg: RobotConfig, name: str) -> None:
        self.cfg = cfg
        channel = f"{name}-{next(_n)}"
        self.device_bus = can.Bus(interface="virtual", channel=channel)
        self.host_bus = can.Bus(interface="virtual", channel=channel)
        # Encoders assembled at zero offset: the shipped base.toml's calibration (0.0) fits.
        self.plant = SwervePlant(SwervePlantParams(azimuth_encoder_offset_rad=(0.0,) * 4), seed=0)
        # The SPARKs' loop at 5 ms (REV: 1 ms), as the navigation demos do, to keep it fast.
        self.base = EmulatedBase(self.device_bus, self.plant, control_period_s=0.005)
        self.clock = SimClock()
        self.rt = RobotRuntime(cfg, clock=self.clock, subsystems=("base",),
                               can_buses={"base": self.host_bus}, verify_base=False,
                               nav=NavSetup.from_config(cfg),
                               endpoints=Endpoints(None, None, {}, None))
        self.period = cfg.base.control_period_s
        self.nav_every = round(1.0 / (cfg.nav.tracker.rate_hz * self.period))
        self.ticks = 0

    def tick(self) -> None:
        """One base period: the devices, the base's step (odometry), at the tracker's rate the
        navigation's step (:meth:`nav_step`); :meth:`on_output` gets the supervisor's speed."""
        with self.rt.lock:
            self.clock.t += self.period
        self.base.step(self.clock.t)
        self.rt._step_base(self.clock.t)
        if self.ticks % self.nav_every == 0:
            self.nav_step()
        self.ticks += 1
        out = self.rt.wiring.base.last_output  # type: ignore[union-attr]
        self.on_output(math.hypot(out.vx_mps, out.vy_mps))

    def nav_step(self) -> None:
        self.rt._step_nav(self.clock.t)

    def on_output(self, speed_mps: float) -> None:
        """The base's output speed after each tick (for the tests' own bookkeeping)."""

    def close(self) -> None:
        self.rt.stop()
        self.device_bus.shutdown()
        self.host_bus.shutdown()
