"""The in-process bus with rated links: frames, FIFO transmitters, duty cycle, propagation, loss."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comms.wire.bus import LINK_FIELDS, LINKS, CommModel, Delivery, InProcessBus, link, with_link


def old_broadcast(model, n_drones, rng, sender, data, now, positions, R0=1.0):
    """The bus before links had a rate (reference for the default model)."""
    sx, sy = positions[sender]
    deliveries = []
    arrival = now + model.latency
    for receiver in range(n_drones):
        if receiver == sender:
            continue
        x, y = positions[receiver]
        if R0 * math.hypot(x - sx, y - sy) > model.radius:
            continue
        if model.loss and rng.random() < model.loss:
            continue
        deliveries.append(Delivery(receiver, arrival, data))
    return deliveries


def bus(model: CommModel, n: int = 2, seed: int = 0) -> InProcessBus:
    return InProcessBus(model, n, np.random.default_rng(seed))


HERE = [(0, 0), (0, 0)]  # two drones in one cell: no propagation delay


@pytest.mark.parametrize(
    "model",
    [
        CommModel(),
        CommModel(latency=0.37),
        CommModel(radius=25.0, loss=0.2),
        CommModel(radius=15.0, loss=0.3, latency=0.5),
    ],
)
def test_default_link_is_the_old_bus_bit_for_bit(model):
    n = 6
    new, old = bus(model, n, seed=4), np.random.default_rng(4)
    where = np.random.default_rng(9)
    now = 0.0
    for step in range(200):
        now += float(where.exponential(0.7))
        positions = [tuple(int(v) for v in where.integers(0, 60, 2)) for _ in range(n)]
        sender, data = step % n, bytes(int(where.integers(1, 9000)))
        got = new.broadcast(sender, data, now, positions, R0=1.5)
        assert got == old_broadcast(model, n, old, sender, data, now, positions, R0=1.5)
        assert all(d.time == now + model.latency for d in got)  # exactly, not approximately
    assert new.rng.random() == old.random()  # the same random numbers were drawn
    assert sum(c.queue_delay for c in new.counters) == 0.0
    assert sum(c.frames_sent for c in new.counters) == sum(c.messages_sent for c in new.counters) == 200


def test_64_bytes_at_640_bps_take_0_8_seconds():
    model = CommModel(bit_rate=640, max_message=64)
    b = bus(model)
    (got,) = b.broadcast(0, bytes(64), 3.0, HERE)
    assert got.time == pytest.approx(3.0 + 0.08)  # 0.8 s at 10 s per a.u.
    assert b.counters[0].frames_sent == 1 and b.counters[0].air_time == pytest.approx(0.08)
    slow = bus(CommModel(bit_rate=640, time_unit=1.0))
    assert slow.broadcast(0, bytes(64), 3.0, HERE)[0].time == pytest.approx(3.8)


def test_a_long_acoustic_message_goes_as_four_frames():
    model = link("acoustic", sound_speed=math.inf)
    b = bus(model)
    (got,) = b.broadcast(0, bytes(200), 1.0, HERE)
    assert b.counters[0].frames_sent == 4 and b.counters[0].bytes_sent == 200
    air = 8 * (200 + 4 * model.overhead) / 640 / 10
    assert got.time == pytest.approx(1.0 + air)
    frames = [64, 64, 64, 8]  # payloads, each with its overhead
    assert got.time == pytest.approx(1.0 + sum(8 * (f + model.overhead) / 640 / 10 for f in frames))
    assert got.time > 1.0 + 3 * 8 * (64 + model.overhead) / 640 / 10  # after the fourth frame too


def test_without_split_a_long_message_is_refused_and_counted():
    b = bus(link("acoustic", split=False, loss=0.5), seed=1)
    assert b.broadcast(0, bytes(200), 1.0, HERE) == []
    sender = b.counters[0]
    assert sender.messages_refused == 1 and sender.messages_sent == 0 and sender.frames_sent == 0
    assert b.rng.random() == np.random.default_rng(1).random()  # nothing drawn for it
    # the refused message did not hold the transmitter: one that fits goes at once
    b.broadcast(0, bytes(64), 1.0, HERE)
    assert sender.messages_sent == 1 and sender.frames_sent == 1 and sender.queue_delay == 0.0


def test_messages_of_one_sender_queue_fifo():
    model = CommModel(bit_rate=640, max_message=64)
    b = bus(model)
    air = 8 * 64 / 640 / 10
    first = b.broadcast(0, bytes(64), 2.0, HERE)[0]
    second = b.broadcast(0, bytes(64), 2.0, HERE)[0]
    third = b.broadcast(0, bytes(64), 2.0 + air / 2, HERE)[0]
    assert first.time == pytest.approx(2.0 + air)
    assert second.time == pytest.approx(2.0 + 2 * air)  # starts when the first ends
    assert third.time == pytest.approx(2.0 + 3 * air)
    counters = b.counters[0]
    assert counters.queue_delay == pytest.approx(air + 1.5 * air)
    assert counters.max_queue_delay == pytest.approx(1.5 * air)
    # another sender has its own transmitter; a free transmitter does not wait
    assert b.broadcast(1, bytes(64), 2.0, HERE)[0].time == pytest.approx(2.0 + air)
    late = b.broadcast(0, bytes(64), 10.0, HERE)[0]
    assert late.time == pytest.approx(10.0 + air) and counters.queue_delay == pytest.approx(2.5 * air)


def test_lora_duty_cycle_spaces_transmissions_by_100_times_their_air_time():
    model = LINKS["lora"]
    b = bus(model)
    air = 8 * (59 + 13) / 250 / 10  # one full frame: 2.304 s
    assert model.air_time(59) == pytest.approx(air)
    times = [b.broadcast(0, bytes(59), 0.0, HERE)[0].time for _ in range(3)]
    assert np.diff(times) == pytest.approx([100 * air, 100 * air])
    # a message sent during the silence waits for its end
    b2 = bus(model)
    b2.broadcast(0, bytes(59), 0.0, HERE)
    waiting = b2.broadcast(0, bytes(59), 1.0, HERE)[0]
    assert waiting.time == pytest.approx(100 * air + air)
    assert b2.counters[0].queue_delay == pytest.approx(100 * air - 1.0)


def test_propagation_delay_is_distance_over_sound_speed():
    model = CommModel(sound_speed=1500.0, latency=0.25)
    b = bus(model, n=3)
    positions = [(0, 0), (30, 40), (3, 4)]  # 50 and 5 cells away
    near, far = sorted(b.broadcast(0, b"x", 1.0, positions, R0=2.0), key=lambda d: d.time)
    # 100 a.u. = 1000 m at 1500 m/s = 2/3 s = 1/15 a.u.; 10 a.u. = 100 m = 1/150 a.u.
    assert far.receiver == 1 and far.time == pytest.approx(1.0 + 1 / 15 + 0.25)
    assert near.receiver == 2 and near.time == pytest.approx(1.0 + 1 / 150 + 0.25)
    acoustic = bus(LINKS["acoustic"], n=3)
    got = {d.receiver: d.time for d in acoustic.broadcast(0, bytes(10), 0.0, positions)}
    air = 8 * (10 + 4) / 640 / 10
    assert got[1] == pytest.approx(air + 500 / 1500 / 10)


def test_loss_is_per_frame_and_per_receiver():
    loss, n = 0.3, 5
    model = CommModel(loss=loss, max_message=50)
    b = bus(model, n=n, seed=3)
    mirror = np.random.default_rng(3)
    positions = [(0, 0)] * n
    arrived = sent = 0
    for _ in range(400):
        got = {d.receiver for d in b.broadcast(0, bytes(200), 0.0, positions)}  # 4 frames
        survive = {r for r in range(1, n) if (mirror.random(4) >= loss).all()}
        assert got == survive
        arrived += len(got)
        sent += n - 1
    assert b.counters[0].frames_sent == 4 * 400
    assert sum(c.messages_lost for c in b.counters) == sent - arrived
    assert sum(c.frames_lost for c in b.counters) >= sent - arrived
    assert arrived / sent == pytest.approx((1 - loss) ** 4, abs=0.04)  # 0.24, not 0.7


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("bit_rate", 0),
        ("bit_rate", -5.0),
        ("bit_rate", math.nan),
        ("max_message", 0),
        ("max_message", 64.5),
        ("overhead", -1),
        ("overhead", 2.5),
        ("split", "yes"),
        ("duty_cycle", 0.0),
        ("duty_cycle", 1.5),
        ("sound_speed", 0.0),
        ("cell_size", math.inf),
        ("cell_size", -1.0),
        ("time_unit", 0),
    ],
)
def test_validation_names_the_field(name, value):
    with pytest.raises(ValueError, match=rf"^{name}=.*out of range: {name} must"):
        CommModel(**{name: value})


def test_presets_and_with_link():
    assert set(LINKS) >= {"ideal", "acoustic", "lora", "wifi"}
    assert LINKS["ideal"] == CommModel()
    acoustic = LINKS["acoustic"]
    assert (acoustic.bit_rate, acoustic.max_message, acoustic.sound_speed) == (640.0, 64, 1500.0)
    lora = LINKS["lora"]
    assert (lora.bit_rate, lora.max_message, lora.duty_cycle, lora.sound_speed) == (250.0, 59, 0.01, math.inf)
    assert LINKS["wifi"].bit_rate == 6e6 and LINKS["wifi"].max_message == 1500
    limited = CommModel(radius=25.0, loss=0.2, latency=0.1, period=2.0)
    mixed = with_link(limited, "lora")
    assert (mixed.radius, mixed.loss, mixed.latency, mixed.period) == (25.0, 0.2, 0.1, 2.0)
    assert all(getattr(mixed, f) == getattr(lora, f) for f in LINK_FIELDS)
    assert with_link(mixed, "ideal") == limited
    with pytest.raises(ValueError, match="link='tin-can'"):
        link("tin-can")


def test_scenario_and_cli_take_a_link():
    from envs.cli.experiments import SwarmScenario
    from swarm.cli.dispatch import build_parser

    scenario = SwarmScenario(n_drones=3, mode="limited", link="acoustic")
    comm, _ = scenario.links()
    assert (comm.radius, comm.loss, comm.bit_rate) == (25.0, 0.2, 640.0)
    assert scenario.describe()["link"] == "acoustic"
    assert SwarmScenario(mode="independent", link="lora").links() == (None, False)
    with pytest.raises(ValueError, match="link="):
        SwarmScenario(link="smoke-signals")
    parser = build_parser()
    assert parser.parse_args(["swarm-mc", "--link", "lora"]).link == "lora"
    assert parser.parse_args(["scaling", "--link", "wifi"]).link == "wifi"
    assert parser.parse_args(["swarm-mc"]).link is None
    with pytest.raises(SystemExit):
        parser.parse_args(["scaling", "--link", "smoke-signals"])
