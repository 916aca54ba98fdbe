"""Helpers shared by the firmware tests (MicroPython-compatible: no typing, no pytest).

``Screw`` is a deliberately small lead-screw lift for exercising the control core here; the
simulator's full motor-and-screw plant lives in hil_sim/mp/lift_plant.py and is tested there.
"""

import struct

from lift import control, params, protocol, ticks

PERIOD_MS = 5


def f32(x):
    """Round a number to the nearest float32, as the Pico stores it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


class Screw:
    """First-order DC lift: speed follows duty with a lag, self-locking below a friction duty."""

    def __init__(self, counts_per_m=20000, travel_m=0.64, start_m=0.1, full_speed_mps=0.06):
        self.cpm = counts_per_m
        self.travel = travel_m
        self.pos = start_m
        self.vel = 0.0
        self.full = full_speed_mps
        self.blocked = False
        self.offset = 12345

    def step(self, dt, duty_frac, enable):
        if not enable or abs(duty_frac) < 0.05 or self.blocked:
            target = 0.0
        else:
            target = duty_frac * self.full
        self.vel += (target - self.vel) * min(1.0, dt / 0.03)
        self.pos += self.vel * dt
        if self.pos < 0.0:
            self.pos = 0.0
            self.vel = 0.0
        if self.pos > self.travel:
            self.pos = self.travel
            self.vel = 0.0

    def counts(self):
        return int(self.pos * self.cpm) + self.offset


class Rig:
    """A LiftControl on a Screw, stepped on a simulated clock that can start near the wrap."""

    def __init__(self, start_ms=0, p=None, plant=None):
        self.p = p if p is not None else tuned_params()
        self.ctl = control.LiftControl(self.p)
        self.plant = plant if plant is not None else Screw()
        self.now = start_ms
        self.estop = False
        self.max_speed = 0.0
        self.duty = 0
        self.enable = False
        self.bottom = None  # a bottom limit switch: a function of the plant -> closed, or None

    def run(self, ms, until=None):
        t = 0
        while t < ms:
            self.plant.step(PERIOD_MS / 1000.0, self.duty / control.DUTY_FULL, self.enable)
            self.now = ticks.add(self.now, PERIOD_MS)
            if self.bottom is None:
                self.duty, self.enable = self.ctl.step(self.now, self.plant.counts(), self.estop)
            else:
                self.duty, self.enable = self.ctl.step(self.now, self.plant.counts(), self.estop,
                                                       self.bottom(self.plant))
            v = abs(self.plant.vel)
            if v > self.max_speed:
                self.max_speed = v
            t += PERIOD_MS
            if until is not None and until(self):
                return True
        return False

    def home(self):
        assert self.ctl.home(self.now) == 0
        assert self.run(60000, lambda r: r.ctl.state == control.IDLE)
        assert self.ctl.homed


def tuned_params():
    p = params.defaults()
    p["v_max_um_s"] = 35000
    p["v_cruise_um_s"] = 30000
    p["a_max_um_s2"] = 150000
    p["v_home_um_s"] = 12000
    p["kff_vel"] = f32(1.0 / 60.0)
    p["kp_vel"] = f32(0.01)
    p["ki_vel"] = f32(0.2)
    p["kp_pos_per_s"] = f32(4.0)
    return p


class Host:
    """Frames a host would send, with an increasing sequence number."""

    def __init__(self, seq=100):
        self.seq = seq

    def frame(self, msg_type, payload=b""):
        self.seq = (self.seq + 1) & 0xFFFF
        return protocol.encode_frame(msg_type, self.seq, payload)

    def hello(self):
        return self.frame(protocol.HELLO, struct.pack(protocol.HELLO_FMT, 7))

    def move(self, um):
        return self.frame(protocol.MOVE, struct.pack(protocol.MOVE_FMT, um))

    def velocity(self, um_s):
        return self.frame(protocol.VELOCITY, struct.pack(protocol.VELOCITY_FMT, um_s))


def parse(data):
    """All frames in a byte string, decoded: list of (type, seq, payload)."""
    return protocol.FrameReader().feed(data)


def acks(data):
    return [protocol.unpack_ack(p) for t, s, p in parse(data) if t == protocol.ACK]


def statuses(data):
    return [protocol.unpack_status(p) for t, s, p in parse(data) if t == protocol.STATUS]
