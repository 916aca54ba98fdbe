"""The fault layer: serial byte-stream faults, the lift under them in lock-step, and FaultyBus."""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import can
import pytest
from yor_lift_fw import control, protocol

from hil_sim.faults import (
    SERIAL_FAULTS,
    SERIAL_FAULTS_BY_NAME,
    CanFaults,
    FaultSpec,
    FaultyBus,
    SerialFault,
    SerialFaultInjector,
    SerialFaultParams,
    clear_all,
    serial_injectors,
)
from hil_sim.lockstep import LiftLockstep, make_client
from yor_host.config import LiftConfig, load_config
from yor_host.hal.lift import LiftClient, LiftError

# ------------------------------------------------------------------------------------------------
# Serial injector
# ------------------------------------------------------------------------------------------------

FRAME = protocol.encode_frame(protocol.MOVE, 7, b"\x10\x27\x00\x00")
STREAM = [protocol.encode_frame(protocol.MOVE, i, i.to_bytes(4, "little")) for i in range(200)]

HEAVY = SerialFaultParams(garbage_rate=0.2, bit_flip_prob=0.2, truncate_prob=1.0, drop_prob=0.2,
                          duplicate_prob=1.0)


def _is_subsequence(small: bytes, big: bytes) -> bool:
    it = iter(big)
    return all(b in it for b in small)


def _run(kind: SerialFault, seed: int = 1) -> tuple[list[bytes], SerialFaultInjector]:
    inj = SerialFaultInjector(seed, SerialFaultParams(**vars(HEAVY)))
    inj.enable(kind)
    return [inj(w) for w in STREAM], inj


def test_a_clean_injector_passes_every_byte_unchanged() -> None:
    inj = SerialFaultInjector(3)
    assert [inj(w) for w in STREAM] == STREAM
    assert inj.stats.bytes_in == inj.stats.bytes_out == sum(map(len, STREAM))


@pytest.mark.parametrize("kind", list(SerialFault))
def test_each_fault_is_deterministic_for_a_seed_and_changes_the_stream(kind: SerialFault) -> None:
    out1, inj = _run(kind, seed=5)
    out2, _ = _run(kind, seed=5)
    assert out1 == out2
    assert out1 != STREAM
    st = inj.stats
    assert st.bytes_out == sum(map(len, out1))
    if kind is not SerialFault.DUPLICATE and kind is not SerialFault.TRUNCATE:
        out3, _ = _run(kind, seed=6)
        assert kind is SerialFault.STUCK or out3 != out1


def test_garbage_inserts_bytes_and_keeps_the_original_in_order() -> None:
    out, inj = _run(SerialFault.GARBAGE)
    for w, o in zip(STREAM, out, strict=True):
        assert _is_subsequence(w, o)
    assert sum(map(len, out)) - sum(map(len, STREAM)) == inj.stats.garbage_bytes > 0
    assert inj.stats.garbage_bursts > 0


def test_bit_flips_change_single_bits_and_keep_the_length() -> None:
    out, inj = _run(SerialFault.BIT_FLIP)
    flipped = 0
    for w, o in zip(STREAM, out, strict=True):
        assert len(w) == len(o)
        for a, b in zip(w, o, strict=True):
            d = (a ^ b).bit_count()
            assert d <= 1
            flipped += d
    assert flipped == inj.stats.flipped_bits > 0


def test_truncation_keeps_a_strict_prefix() -> None:
    out, inj = _run(SerialFault.TRUNCATE)
    for w, o in zip(STREAM, out, strict=True):
        assert len(o) < len(w) and w.startswith(o)
    assert inj.stats.truncated_writes == len(STREAM)
    assert inj.stats.truncated_bytes == sum(map(len, STREAM)) - sum(map(len, out))


def test_byte_drop_keeps_a_subsequence() -> None:
    out, inj = _run(SerialFault.DROP)
    for w, o in zip(STREAM, out, strict=True):
        assert _is_subsequence(o, w)
    assert inj.stats.dropped_bytes == sum(map(len, STREAM)) - sum(map(len, out)) > 0


def test_a_stuck_line_drops_everything() -> None:
    out, inj = _run(SerialFault.STUCK)
    assert out == [b""] * len(STREAM)
    assert inj.stats.stuck_bytes == sum(map(len, STREAM))


def test_duplication_repeats_the_write() -> None:
    out, inj = _run(SerialFault.DUPLICATE)
    assert out == [w + w for w in STREAM]
    assert inj.stats.duplicated_writes == len(STREAM)


def test_clearing_restores_a_clean_stream() -> None:
    inj = SerialFaultInjector(9, SerialFaultParams(**vars(HEAVY)))
    for kind in SerialFault:
        inj.enable(kind)
    assert inj(FRAME) != FRAME
    inj.disable(SerialFault.STUCK)
    assert inj(FRAME) != FRAME and inj.enabled == frozenset(SerialFault) - {SerialFault.STUCK}
    inj.clear()
    assert [inj(w) for w in STREAM] == STREAM


def test_a_fault_window_follows_the_explicit_time() -> None:
    t = [0.0]
    inj = SerialFaultInjector(0, clock=lambda: t[0])
    inj.enable(SerialFault.STUCK, start_s=1.0, until_s=2.0)
    assert inj(FRAME) == FRAME
    t[0] = 1.0
    assert inj(FRAME) == b""
    assert inj.filter(FRAME, now=2.5) == FRAME  # an explicit now wins over the clock
    t[0] = 2.0
    assert inj(FRAME) == FRAME
    no_clock = SerialFaultInjector(0)
    no_clock.enable(SerialFault.STUCK, start_s=1.0)
    assert no_clock(FRAME) == FRAME  # windowed with no time known: inactive
    assert no_clock.filter(FRAME, now=1.5) == b""


def test_bad_fault_parameters_are_refused() -> None:
    inj = SerialFaultInjector(0)
    with pytest.raises(ValueError, match="garbage_rate"):
        inj.enable(SerialFault.GARBAGE, garbage_rate=1.5)
    with pytest.raises(ValueError, match="unknown"):
        inj.enable(SerialFault.GARBAGE, rate=0.1)
    with pytest.raises(ValueError, match="kind"):
        FaultSpec("x", "melt", {}, "lift.tx")
    with pytest.raises(ValueError, match="parameter"):
        FaultSpec("x", "garbage", {"nope": 1}, "lift.tx")


# ------------------------------------------------------------------------------------------------
# The lift in lock-step under serial faults
# ------------------------------------------------------------------------------------------------


@pytest.fixture
def cfg() -> LiftConfig:
    return load_config().lift


def _homed(cfg: LiftConfig) -> tuple[LiftLockstep, LiftClient]:
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
    client = make_client(cfg, sim)
    client.connect()
    drv = client.driver
    client.command(drv.home)
    client.wait_until(lambda: drv.telemetry is not None and drv.telemetry.homed
                      and drv.telemetry.state == "idle", 20.0, "homing")
    return sim, client


Frame = tuple[int, int, bytes]


def _frames(data: bytes) -> list[Frame]:
    return [(t, s, bytes(p)) for t, s, p in protocol.FrameReader().feed(data)]


@dataclass
class NoisyRun:
    sim: LiftLockstep
    client: LiftClient
    injectors: tuple[SerialFaultInjector, SerialFaultInjector]
    sent_to_board: list[Frame] = field(default_factory=list)
    sent_to_host: list[Frame] = field(default_factory=list)
    board_got: list[Frame] = field(default_factory=list)
    host_got: list[Frame] = field(default_factory=list)
    moves_sent: list[int] = field(default_factory=list)
    moves_acted: list[int] = field(default_factory=list)
    board_bad: int = 0


def _noisy_run(cfg: LiftConfig) -> NoisyRun:
    """Homed lift; 10 s of MOVE commands under heavy garbage + bit flips; every frame logged."""
    sim, client = _homed(cfg)
    drv = client.driver
    run = NoisyRun(sim, client, serial_injectors(sim, seed=11))
    tx, rx = run.injectors
    # Tap both directions before the faults: what was really sent.
    run.sent_to_host.extend(_frames(bytes(sim.link.to_host)))  # output not yet read by the host

    def tap(inj: SerialFaultInjector, log: list[Frame]) -> Callable[[bytes], bytes]:
        def f(data: bytes) -> bytes:
            log.extend(_frames(data))
            return inj(data)
        return f

    sim.link.tx_filter = tap(tx, run.sent_to_board)
    sim.link.rx_filter = tap(rx, run.sent_to_host)
    # Record what each side accepted, and which MOVE targets the firmware acted on.
    reader = sim.app.reader
    orig_feed = reader.feed

    def board_feed(data: bytes) -> list[tuple[int, int, bytes]]:
        got: list[tuple[int, int, bytes]] = orig_feed(data)
        run.board_got.extend((t, s, bytes(p)) for t, s, p in got)
        return got

    reader.feed = board_feed
    orig_handle = drv._handle

    def host_handle(t: int, s: int, p: bytes, now: float) -> None:
        run.host_got.append((t, s, bytes(p)))
        orig_handle(t, s, p, now)

    drv._handle = host_handle  # type: ignore[method-assign, assignment]
    orig_move = sim.app.ctl.move_to

    def move_to(target_um: int, now_ms: int) -> int:
        run.moves_acted.append(target_um)
        result: int = orig_move(target_um, now_ms)
        return result

    sim.app.ctl.move_to = move_to
    # Host -> board: about half of all command frames are destroyed; board -> host: a tenth.
    tx.enable(SerialFault.GARBAGE, garbage_rate=0.02, garbage_max_len=12)
    tx.enable(SerialFault.BIT_FLIP, bit_flip_prob=0.01)
    rx.enable(SerialFault.GARBAGE, garbage_rate=0.002, garbage_max_len=12)
    rx.enable(SerialFault.BIT_FLIP, bit_flip_prob=0.001)
    bad_before = reader.bad
    for i in range(100):
        target_um = 200_000 + 1_000 * i + 7
        try:
            drv.move_to_travel(target_um / 1e6, sim.now())
            run.moves_sent.append(target_um)
        except LiftError:
            pass  # the session dropped under the noise; the driver handshakes again
        client.spin(0.1)
    run.board_bad = reader.bad - bad_before
    return run


def test_heavy_garbage_and_bit_flips_never_get_a_corrupt_frame_accepted(cfg: LiftConfig) -> None:
    run = _noisy_run(cfg)
    tx, rx = run.injectors
    assert run.board_bad > 30  # the noise really hit the firmware's receiver
    assert tx.stats.flipped_bits > 0 and rx.stats.garbage_bytes > 0
    # Nothing either side accepted was ever altered: every accepted frame was sent as is.
    assert set(run.board_got) <= set(run.sent_to_board)
    assert set(run.host_got) <= set(run.sent_to_host)
    assert len(run.board_got) < len(run.sent_to_board)  # some frames really were destroyed
    # MOVE frames acted on: only the exact targets the host sent, and fewer than were sent.
    assert set(run.moves_acted) <= set(run.moves_sent)
    assert 0 < len(run.moves_acted) < len(run.moves_sent)
    # Once the noise is cleared the firmware's receiver sees only clean frames.
    tx.clear()
    rx.clear()
    bad = run.sim.app.reader.bad
    run.client.spin(2.0)
    assert run.sim.app.reader.bad == bad


# Regression: a PARAMS frame (or its ACK) lost during the handshake used to be never resent; the
# session stayed not-ready, the host stopped sending and the link never recovered.


def test_the_link_recovers_after_heavy_noise_is_cleared(cfg: LiftConfig) -> None:
    run = _noisy_run(cfg)
    for inj in run.injectors:
        inj.clear()
    drv, sim, client = run.client.driver, run.sim, run.client
    client.wait_until(lambda: drv.ready and not drv.is_stale(sim.now()), 3.0, "recovery")
    client.command(lambda now: drv.move_to_travel(0.3, now))
    client.spin(0.5)
    assert drv.telemetry is not None and drv.telemetry.state == "moving"


def test_a_lost_params_frame_is_resent(cfg: LiftConfig) -> None:
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
    lost: list[bytes] = []

    def lose_first_params(data: bytes) -> bytes:
        if not lost and any(t == protocol.PARAMS for t, _s, _p in _frames(data)):
            lost.append(data)
            return b""
        return data

    sim.link.tx_filter = lose_first_params
    client = make_client(cfg, sim)
    client.connect(timeout_s=cfg.handshake_timeout_s + 1.0)
    assert lost and client.driver.ready


def test_frozen_feedback_repeats_the_same_telemetry(cfg: LiftConfig) -> None:
    sim, client = _homed(cfg)
    drv = client.driver
    client.command(lambda now: drv.move_to_travel(0.4, now))
    client.spin(0.3)
    sim.link.freeze_rx = True
    client.spin(0.1)
    seen = []
    for _ in range(10):
        client.spin(0.05)
        tel = drv.telemetry
        assert tel is not None
        seen.append(tel)
    p0 = sim.plant.position_m
    client.spin(0.3)
    assert sim.plant.position_m > p0 + 0.005  # the lift still moves ...
    assert len({t.stamp_s for t in seen}) == len(seen)  # ... frames keep arriving ...
    assert len({(t.uptime_s, t.travel_m) for t in seen}) == 1  # ... with the same content
    sim.link.freeze_rx = False
    client.spin(0.1)
    tel = drv.telemetry
    assert tel is not None and tel.uptime_s > seen[-1].uptime_s + 0.3


def _encoder_offset(sim: LiftLockstep) -> int:
    cpm: float = sim.plant.params["encoder_counts_per_m"]
    position_m: float = sim.plant.position_m
    counts: int = sim.plant.encoder_counts()
    return counts - math.floor(position_m * cpm)


def test_every_lift_fault_spec_applies_and_clears_and_the_link_recovers(cfg: LiftConfig) -> None:
    assert {f.name for f in SERIAL_FAULTS} == {
        "serial_garbage", "serial_bit_flips", "serial_truncation", "serial_byte_drop",
        "disconnect", "silent_board", "frozen_feedback", "pico_reset", "encoder_glitch",
        "host_killed"}
    assert SERIAL_FAULTS_BY_NAME["pico_reset"].one_shot
    sim, client = _homed(cfg)
    drv = client.driver
    serial_injectors(sim, seed=2)
    for spec in SERIAL_FAULTS:
        if spec.name == "pico_reset":
            continue  # last: the lift is not homed afterwards
        client.command(lambda now: drv.move_to_travel(0.25 if sim.plant.position_m > 0.3
                                                      else 0.35, now))
        offset0 = _encoder_offset(sim)
        spec.apply(sim, sim.now())
        if spec.name == "host_killed":
            assert not sim.host_alive
            sim.sleep(0.5)  # the host is dead: nobody services the driver
        else:
            client.spin(0.5)
        if spec.name in ("disconnect",):
            assert not drv.port_open
        if spec.name in ("silent_board", "disconnect"):
            assert drv.is_stale(sim.now())
        if spec.name == "host_killed":
            assert sim.duty == 0 and sim.app.ctl.faults & control.F_LINK
        if spec.name == "encoder_glitch":
            assert _encoder_offset(sim) - offset0 == 200
            tel = drv.telemetry  # the firmware sees the jump and latches an encoder fault
            assert tel is not None and tel.state == "fault" and "encoder" in tel.faults
        spec.clear(sim, sim.now())
        client.wait_until(lambda: drv.ready and not drv.is_stale(sim.now()), 5.0,
                          f"recovery after {spec.name}")
        if spec.name == "encoder_glitch":
            client.command(drv.clear)
            client.spin(0.1)
            if drv.telemetry is not None and not drv.telemetry.homed:
                client.command(drv.home)
        # 40 s of simulated time: the first ascent after (re-)homing runs at homing speed above
        # the travel explored so far (the firmware's check that the travel matches the column).
        client.wait_until(lambda: drv.telemetry is not None and drv.telemetry.state == "idle",
                          40.0, f"idle after {spec.name}")
        client.spin(0.3)
    restarts = drv.events.board_restarts
    client.command(lambda now: drv.move_to_travel(0.3, now))
    SERIAL_FAULTS_BY_NAME["pico_reset"].apply(sim, sim.now())
    client.wait_until(lambda: drv.events.board_restarts == restarts + 1, 2.0, "reset detection")
    client.wait_until(lambda: drv.ready and drv.telemetry is not None, 3.0, "re-handshake")
    assert drv.telemetry is not None and not drv.telemetry.homed
    clear_all(sim, sim.now())
    tx, rx = serial_injectors(sim)
    assert not tx.enabled and not rx.enabled and not sim.link.unplugged


# ------------------------------------------------------------------------------------------------
# FaultyBus
# ------------------------------------------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


_channel_ids = itertools.count()


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    return f"yor-faults-{request.node.name}-{next(_channel_ids)}"


@pytest.fixture
def peer(channel: str) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="virtual", channel=channel)
    yield bus
    bus.shutdown()


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def faulty(channel: str, clock: FakeClock) -> Iterator[FaultyBus]:
    bus = FaultyBus(can.Bus(interface="virtual", channel=channel), seed=4, clock=clock)
    yield bus
    bus.shutdown()


def _msg(i: int, can_id: int = 0x123) -> can.Message:
    return can.Message(arbitration_id=can_id, data=i.to_bytes(4, "little"), is_extended_id=False)


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0)) is not None:
        out.append(m)
    return out


def _ids(msgs: list[can.Message]) -> list[int]:
    return [int.from_bytes(m.data, "little") for m in msgs]


def test_the_virtual_bus_does_not_echo_own_frames(channel: str, peer: can.BusABC) -> None:
    with can.Bus(interface="virtual", channel=channel) as a:
        a.send(_msg(1))
        assert a.recv(0) is None
        assert _ids(_drain(peer)) == [1]
    with can.Bus(interface="virtual", channel=channel, receive_own_messages=True) as b:
        b.send(_msg(2))
        echo = b.recv(0)
        assert echo is not None and not echo.is_rx


def test_without_faults_frames_pass_unchanged(faulty: FaultyBus, peer: can.BusABC) -> None:
    for i in range(10):
        faulty.send(_msg(i))
        peer.send(_msg(100 + i, 0x321))
    assert _ids(_drain(peer)) == list(range(10))
    got = _drain(faulty)
    assert _ids(got) == [100 + i for i in range(10)] and {m.arbitration_id for m in got} == {0x321}
    assert faulty.stats.tx.delivered == faulty.stats.rx.delivered == 10
    assert faulty.state == can.BusState.ACTIVE


@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_loss_rate_matches_the_configured_probability(channel: str, peer: can.BusABC,
                                                      direction: str) -> None:
    n, p = 2000, 0.3

    def run(seed: int) -> list[int]:
        faults = CanFaults(loss_prob=p)
        bus = FaultyBus(can.Bus(interface="virtual", channel=channel), seed=seed,
                        **{direction: faults})  # type: ignore[arg-type]
        try:
            for i in range(n):
                if direction == "tx":
                    bus.send(_msg(i))
                else:
                    peer.send(_msg(i))
            got = _ids(_drain(peer if direction == "tx" else bus))
            stats = getattr(bus.stats, direction)
            assert stats.lost == n - len(got) and stats.frames_in == n
            return got
        finally:
            bus.shutdown()

    got = run(1)
    sigma = math.sqrt(n * p * (1 - p))
    assert abs((n - len(got)) - n * p) < 4 * sigma
    assert got == sorted(got)
    assert run(1) == got  # seeded: the same frames are lost
    assert run(2) != got


def test_set_faults_switches_named_fields_in_place_and_refuses_unknown_or_bad_ones(
        faulty: FaultyBus, peer: can.BusABC) -> None:
    tx, rx = faulty.tx, faulty.rx
    faulty.set_faults(tx={"loss_prob": 1.0}, rx={"delay_s": 0.05})
    assert faulty.tx is tx and faulty.rx is rx  # in place: references stay valid
    assert (tx.loss_prob, tx.delay_s, rx.loss_prob, rx.delay_s) == (1.0, 0.0, 0.0, 0.05)
    faulty.send(_msg(1))
    assert _drain(peer) == [] and faulty.stats.tx.lost == 1
    with pytest.raises(ValueError, match="loss_rate"):
        faulty.set_faults(tx={"loss_rate": 0.1})
    with pytest.raises(ValueError, match="loss_prob"):
        faulty.set_faults(tx={"loss_prob": 0.0}, rx={"loss_prob": 2.0})
    assert tx.loss_prob == 1.0 and rx.loss_prob == 0.0  # a refused call changes nothing
    faulty.clear()
    faulty.send(_msg(2))
    assert _ids(_drain(peer)) == [2]


def test_delay_delivers_after_the_delay(faulty: FaultyBus, peer: can.BusABC,
                                        clock: FakeClock) -> None:
    faulty.tx.delay_s = 0.05
    faulty.send(_msg(1))
    assert _drain(peer) == [] and faulty.pending == (1, 0)
    clock.t = 0.049
    faulty.poll()
    assert _drain(peer) == []
    clock.t = 0.05
    faulty.send(_msg(2))  # delivers the due frame; the new one waits its own delay
    assert _ids(_drain(peer)) == [1]
    clock.t = 0.1
    assert faulty.recv(0) is None  # recv also delivers what is due in the send direction
    assert _ids(_drain(peer)) == [2]
    assert faulty.stats.tx.delayed == 2
    # the receive direction
    faulty.tx.delay_s = 0.0
    faulty.rx.delay_s = 0.02
    peer.send(_msg(3))
    assert faulty.recv(0) is None
    clock.t = 0.11
    assert faulty.recv(0) is None
    clock.t = 0.13
    assert _ids(_drain(faulty)) == [3]


def test_duplication_and_reordering_are_visible(faulty: FaultyBus, peer: can.BusABC,
                                                clock: FakeClock) -> None:
    faulty.tx.duplicate_prob = 1.0
    for i in range(3):
        faulty.send(_msg(i))
    assert _ids(_drain(peer)) == [0, 0, 1, 1, 2, 2]
    assert faulty.stats.tx.duplicated == 3
    faulty.tx.duplicate_prob = 0.0
    faulty.rx.reorder_prob = 1.0
    for i in range(6):
        peer.send(_msg(i))
    assert _ids(_drain(faulty)) == [1, 0, 3, 2, 5, 4]  # adjacent pairs swapped
    # a held frame with no successor is released after reorder_hold_s
    peer.send(_msg(9))
    assert _drain(faulty) == []
    clock.t = faulty.rx.reorder_hold_s
    assert _ids(_drain(faulty)) == [9]


def test_a_blocking_recv_wakes_for_a_held_frame(channel: str, peer: can.BusABC) -> None:
    with FaultyBus(can.Bus(interface="virtual", channel=channel),
                   rx=CanFaults(reorder_prob=1.0, reorder_hold_s=0.02)) as bus:
        peer.send(_msg(5))
        t0 = time.monotonic()
        got = bus.recv(timeout=2.0)
        assert got is not None and _ids([got]) == [5]
        assert time.monotonic() - t0 < 1.0


def test_corruption_flips_one_data_bit_and_is_off_by_default(faulty: FaultyBus,
                                                             peer: can.BusABC) -> None:
    original = can.Message(arbitration_id=0x55, data=bytes(8), is_extended_id=False)
    faulty.send(original)
    assert bytes(_drain(peer)[0].data) == bytes(8)
    faulty.tx.corrupt_prob = 1.0
    for _ in range(20):
        faulty.send(original)
    got = _drain(peer)
    assert len(got) == 20 and bytes(original.data) == bytes(8)  # the caller's frame is untouched
    for m in got:
        assert m.arbitration_id == 0x55 and sum(b.bit_count() for b in m.data) == 1
    assert len({bytes(m.data) for m in got}) > 1


def test_bus_off_refuses_sends_and_receives_nothing_until_cleared(faulty: FaultyBus,
                                                                  peer: can.BusABC) -> None:
    faulty.bus_off = True
    assert faulty.state == can.BusState.ERROR
    with pytest.raises(can.CanOperationError):
        faulty.send(_msg(1))
    peer.send(_msg(2))
    assert faulty.recv(0) is None and faulty.recv(0.01) is None
    assert _drain(peer) == []
    assert faulty.stats.bus_off_send_errors == 1 and faulty.stats.rx.bus_off_dropped == 1
    faulty.clear()
    assert faulty.state is not can.BusState.ERROR
    faulty.send(_msg(3))
    peer.send(_msg(4))
    assert _ids(_drain(peer)) == [3] and _ids(_drain(faulty)) == [4]


def test_bus_off_discards_frames_waiting_to_be_sent(faulty: FaultyBus, peer: can.BusABC,
                                                    clock: FakeClock) -> None:
    faulty.tx.delay_s = 0.01
    faulty.send(_msg(1))
    faulty.bus_off = True
    faulty.bus_off = False
    clock.t = 1.0
    faulty.poll()
    assert _drain(peer) == [] and faulty.stats.tx.bus_off_dropped == 1


def test_silencing_an_id_drops_only_that_id(faulty: FaultyBus, peer: can.BusABC) -> None:
    ids = [0x101, 0x102, 0x201, 0x102 | 0x1000]

    def round_trip() -> list[int]:
        for can_id in ids:
            peer.send(can.Message(arbitration_id=can_id, data=b"\x01",
                                  is_extended_id=can_id > 0x7FF))
        return [m.arbitration_id for m in _drain(faulty)]

    s = faulty.silence(0x102, 0x7FF, extended=False)
    assert round_trip() == [0x101, 0x201, 0x1102]
    faulty.unsilence(s)
    faulty.silence(0x100, mask=0x700)  # a whole device group (any ID type)
    assert round_trip() == [0x201]
    assert faulty.stats.rx.silenced == 1 + 3
    faulty.unsilence()
    assert round_trip() == ids


def test_filters_pass_through_to_the_wrapped_bus(channel: str, peer: can.BusABC) -> None:
    flt: list[can.typechecking.CanFilter] = [
        {"can_id": 0x101, "can_mask": 0x7FF, "extended": False}]
    with FaultyBus(can.Bus(interface="virtual", channel=channel), can_filters=flt) as bus:
        assert bus.inner.filters == flt
        for can_id in (0x100, 0x101, 0x102):
            peer.send(can.Message(arbitration_id=can_id, is_extended_id=False))
        assert [m.arbitration_id for m in _drain(bus)] == [0x101]
        bus.set_filters(None)
        assert bus.inner.filters is None
    assert bus.inner._is_shutdown  # shutdown reaches the wrapped bus


def test_a_notifier_survives_every_fault(channel: str, peer: can.BusABC) -> None:
    bus = FaultyBus(can.Bus(interface="virtual", channel=channel), seed=1,
                    rx=CanFaults(loss_prob=0.2, duplicate_prob=0.2, reorder_prob=0.2,
                                 delay_s=0.002, corrupt_prob=0.2))
    reader = can.BufferedReader()
    errors: list[Exception] = []

    class Listener(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            pass

        def on_error(self, exc: Exception) -> None:
            errors.append(exc)

    notifier = can.Notifier(bus, [reader, Listener()], timeout=0.01)
    try:
        threads = [t for t in notifier._readers if isinstance(t, threading.Thread)]
        assert threads
        for i in range(50):
            peer.send(_msg(i))
        bus.silence(0x123)
        peer.send(_msg(50))
        bus.bus_off = True
        for i in range(20):
            peer.send(_msg(100 + i))
        time.sleep(0.05)
        bus.clear()
        time.sleep(0.02)
        while reader.get_message(0) is not None:
            pass
        peer.send(_msg(999))
        deadline = time.monotonic() + 2.0
        got = None
        while got is None and time.monotonic() < deadline:
            got = reader.get_message(0.05)
        assert got is not None and _ids([got]) == [999]
        assert all(t.is_alive() for t in threads)
        assert notifier.exception is None and not errors
    finally:
        notifier.stop()
        bus.shutdown()
