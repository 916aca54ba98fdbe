"""Both emulated PiPERs on their buses and their shared world, with explicit time or in real time.

* :class:`EmulatedArms` — both arms and the world with explicit time: ``step(now_s)`` reads every
  pending frame of both buses (non-blocking), runs 1 ms ticks (both arms' torques, one physics
  step, feedback that fell due) up to ``now_s``.
* :class:`EmulatedArmsThread` — a real-time wrapper (``start()`` / ``stop()``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence

import can

from hil_sim.piper.arm import EmulatedPiper
from hil_sim.piper.world import ArmWorld, PiperEmulatorError, Push, check_arm
from hil_sim.realtime import RealTimeStepper
from yor_host.arm.model import Arm


class EmulatedArms:
    """Both emulated PiPERs and their world, with explicit time (see the module docstring).

    ``bus_left`` / ``bus_right`` may be None (that arm's controller is unpowered). Extra keyword
    arguments go to both :class:`EmulatedPiper` s.
    """

    def __init__(self, bus_left: can.BusABC | None, bus_right: can.BusABC | None,
                 world: ArmWorld | None = None, **piper_kwargs: object) -> None:
        self.world = world if world is not None else ArmWorld()
        self.lock = threading.RLock()
        self.arms: dict[Arm, EmulatedPiper] = {
            "left": EmulatedPiper(bus_left, self.world, "left", **piper_kwargs),  # type: ignore[arg-type]
            "right": EmulatedPiper(bus_right, self.world, "right", **piper_kwargs),  # type: ignore[arg-type]
        }
        self._requested_s = self.world.time_s
        self._t0 = self.world.time_s
        self.ticks = 0

    def __getitem__(self, arm: str) -> EmulatedPiper:
        return self.arms[check_arm(arm)]

    @property
    def time_s(self) -> float:
        return self.world.time_s

    def advance(self, dt: float) -> None:
        """Run ``dt`` seconds of simulated time (see :meth:`step`)."""
        self.step(self._requested_s + dt)

    def step(self, now_s: float) -> None:
        """Read pending frames of both buses, then run whole 1 ms ticks up to ``now_s``: both
        arms' torques, one physics step, each arm's feedback that fell due. Frames read are
        applied at the current emulator time (the start of the interval); a remainder shorter
        than a tick runs at the next call."""
        if not math.isfinite(now_s):
            raise PiperEmulatorError(f"now_s must be finite, got {now_s!r}")
        with self.lock:
            if now_s < self._requested_s - 1e-12:
                raise PiperEmulatorError(f"time went backwards: {now_s} < {self._requested_s}")
            self._requested_s = now_s
            for a in self.arms.values():
                a.receive_all()
            dt = self.world.timestep_s
            target = math.floor((now_s - self._t0) / dt + 1e-6)
            arms = tuple(self.arms.values())
            while self.ticks < target:
                for a in arms:
                    a.control(dt)
                self.world.step()
                self.ticks += 1
                t = self.world.time_s
                for a in arms:
                    a.publish(t)

    def push(self, arm: Arm, body_or_site: str, force_xyz: Sequence[float],
             duration_s: float) -> Push:
        """An external force from now on (see :meth:`ArmWorld.push`)."""
        with self.lock:
            return self.world.push(arm, body_or_site, force_xyz, duration_s)


class EmulatedArmsThread(RealTimeStepper):
    """Runs :class:`EmulatedArms` in real time on a daemon thread.

    Every ``period_s`` of ``clock`` it calls ``arms.step`` with the elapsed time. When a step
    falls behind by more than ``max_lag_s`` the simulated clock slips (counted in ``overruns``)
    instead of running an ever longer catch-up.
    """

    def __init__(self, arms: EmulatedArms, period_s: float = 0.001,
                 clock: Callable[[], float] = time.monotonic, max_lag_s: float = 0.05) -> None:
        super().__init__(arms, period_s, name="emulated-arms", clock=clock, max_lag_s=max_lag_s)
        self.arms = arms


__all__ = ["EmulatedArms", "EmulatedArmsThread"]
