"""Decentralised fusion: every drone's map equals the centralised one, whatever the network does."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm.fusion import RELAY_WINDOW, EvidenceUpdate, Fusion, centralised_logodds
from swarm.params import SearchParams
from swarm.sensor import Sensor
from swarm.threatmap import ThreatMap, entropy_nats, probability

PARAMS = SearchParams(b=40, a=2.0)
C = PARAMS.C
N = 4
SCANS = 15
TARGET = (25, 13)
# A non-zero prior, so that a fused map that lost or doubled it would show.
PRIOR = np.linspace(-0.5, 0.5, C).reshape(PARAMS.b, PARAMS.b)
FULL = {i: [j for j in range(N) if j != i] for i in range(N)}
CHAIN = {0: [1], 1: [0, 2], 2: [1, 3], 3: [2]}


class Swarm:
    """``n`` drones each scanning on its own at random cells, one diffusion phase per round.

    ``snapshots[j][s]`` is drone ``j``'s own evidence when it made its update ``s``: the value any
    copy of that update carries, for an exact replay of what a receiver should hold.
    """

    def __init__(self, seed: int, keyframe_every: int = 20, n: int = N) -> None:
        self.maps = [ThreatMap(PARAMS, prior=PRIOR) for _ in range(n)]
        self.fusions = [Fusion(i, m, keyframe_every) for i, m in enumerate(self.maps)]
        self.sensor = Sensor(PARAMS)
        self.rngs = [np.random.default_rng([seed, i]) for i in range(n)]
        self.snapshots: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.made: list[EvidenceUpdate] = []
        self.time = 0.0

    def scan(self) -> None:
        for m, rng in zip(self.maps, self.rngs):
            position = (int(rng.integers(PARAMS.b)), int(rng.integers(PARAMS.b)))
            m.integrate(position, SCANS, self.sensor.sample(rng, position, TARGET, SCANS))
        self.time += SCANS * PARAMS.tau0

    def updates(self) -> list[EvidenceUpdate]:
        """Every drone's outgoing update (each drone has scanned, so there always is one)."""
        out = []
        for j, (m, f) in enumerate(zip(self.maps, self.fusions)):
            update = f.outgoing(self.time)
            assert update is not None
            assert update.seq == len(self.snapshots[j])
            self.snapshots[j].append(m.own.copy())
            out.append(update)
        self.made.extend(out)
        return out

    def centralised(self) -> np.ndarray:
        return centralised_logodds(PRIOR, [m.own for m in self.maps])

    def replay(self, i: int, delivered: list[EvidenceUpdate]) -> np.ndarray:
        """Drone ``i``'s map if each cell holds, per origin, the value of the newest delivered update
        that carried it: what latest-wins must give, whatever was lost, repeated or reordered."""
        expected = PRIOR + self.maps[i].own
        for j in range(len(self.maps)):
            if j == i:
                continue
            newest = np.full(C, -1)
            for u in delivered:
                if u.origin == j:
                    newest[u.cells] = np.maximum(newest[u.cells], u.seq)
            held = np.zeros(C)
            have = np.flatnonzero(newest >= 0)
            if have.size:
                held[have] = np.stack(self.snapshots[j])[newest[have], have // PARAMS.b, have % PARAMS.b]
            expected += held.reshape(PARAMS.b, PARAMS.b)
        return expected


class Network:
    """Carries updates over ``links``, each hop lost, duplicated and delayed at random; a drone that
    receives an update forwards it to all its neighbours when :meth:`Fusion.relay` says so."""

    def __init__(
        self,
        swarm: Swarm,
        links: dict[int, list[int]],
        seed: int,
        drop: float = 0.0,
        duplicate: float = 0.0,
        max_delay: int = 0,
    ) -> None:
        self.swarm, self.links = swarm, links
        self.rng = np.random.default_rng(seed)
        self.drop, self.duplicate, self.max_delay = drop, duplicate, max_delay
        self.round = 0
        self.in_flight: list[tuple[int, int, EvidenceUpdate]] = []
        self.delivered: list[list[EvidenceUpdate]] = [[] for _ in swarm.maps]
        self.relayed = [0] * len(swarm.maps)
        self.dropped = 0

    def send(self, sender: int, update: EvidenceUpdate) -> None:
        for destination in self.links[sender]:
            # Keyframes are never lost here, so that the keyframe round must repair everything.
            if not update.keyframe and self.rng.random() < self.drop:
                self.dropped += 1
                continue
            for _ in range(1 + int(self.rng.random() < self.duplicate)):
                due = self.round + int(self.rng.integers(self.max_delay + 1))
                self.in_flight.append((due, destination, update))

    def deliver(self, everything: bool = False) -> None:
        """Hand out the due messages in random order, and the forwarded copies due now after them."""
        while True:
            due = [m for m in self.in_flight if everything or m[0] <= self.round]
            if not due:
                return
            self.in_flight = [m for m in self.in_flight if not (everything or m[0] <= self.round)]
            for k in self.rng.permutation(len(due)):
                _, destination, update = due[k]
                self.swarm.fusions[destination].receive(update)
                self.delivered[destination].append(update)
                if self.swarm.fusions[destination].relay(update):
                    self.relayed[destination] += 1
                    self.send(destination, update)

    def run_round(self) -> None:
        self.swarm.scan()
        for origin, update in enumerate(self.swarm.updates()):
            self.send(origin, update)
        self.deliver()
        self.round += 1


def assert_consistent(m: ThreatMap) -> None:
    """Probabilities and entropy follow the fused log-odds."""
    np.testing.assert_allclose(m.p, probability(m.logodds), rtol=1e-12, atol=1e-300)
    assert m.entropy() == pytest.approx(float(entropy_nats(m.logodds).sum()) / np.log(2) / C, rel=1e-12)


def max_error(swarm: Swarm) -> float:
    reference = swarm.centralised()
    return max(float(np.abs(m.logodds - reference).max()) for m in swarm.maps)


# --- perfect networks -----------------------------------------------------------------------------


@pytest.mark.parametrize("links", [FULL, CHAIN], ids=["full", "chain"])
def test_lossless_network_agrees_with_centralised_every_round(links):
    swarm = Swarm(seed=1)
    network = Network(swarm, links, seed=2)
    for _ in range(8):
        network.run_round()
        reference = swarm.centralised()
        for i, (m, f) in enumerate(zip(swarm.maps, swarm.fusions)):
            np.testing.assert_allclose(m.logodds, reference, rtol=0, atol=1e-9)
            np.testing.assert_allclose(m.own + f.others(), reference - PRIOR, rtol=0, atol=1e-9)
            assert f.applied == (N - 1) * network.round, i
        assert_consistent(swarm.maps[0])
    # The search made progress, so the agreement is not between untouched maps.
    assert swarm.maps[0].max_probability() > 0.99
    # Every drone forwards every update of the others exactly once, wherever it sits on the chain.
    assert network.relayed == [(N - 1) * network.round] * N
    assert all(f.sent == network.round for f in swarm.fusions)


def test_centralised_logodds_is_prior_plus_owns():
    owns = [np.full((2, 2), 1.0), np.array([[0.5, -1.0], [2.0, 0.0]])]
    prior = np.zeros((2, 2))
    np.testing.assert_array_equal(centralised_logodds(prior, owns), [[1.5, 0.0], [3.0, 1.0]])
    np.testing.assert_array_equal(prior, 0.0)


# --- faulty networks ------------------------------------------------------------------------------


@pytest.mark.parametrize("links", [FULL, CHAIN], ids=["full", "chain"])
def test_faulty_network_never_double_counts_and_the_keyframe_repairs(links):
    """Duplicates, reordering across rounds and 30 % lost sparse updates, relayed or not."""
    keyframe_every = 5
    swarm = Swarm(seed=3, keyframe_every=keyframe_every)
    network = Network(swarm, links, seed=4, drop=0.3, duplicate=0.5, max_delay=2)
    worst = 0.0
    for _ in range(2 * keyframe_every):
        network.run_round()
        for i, m in enumerate(swarm.maps):
            # Each cell holds, per origin, exactly the newest value delivered: agreeing or older,
            # never counted twice.
            np.testing.assert_allclose(m.logodds, swarm.replay(i, network.delivered[i]), rtol=0, atol=1e-9)
        worst = max(worst, max_error(swarm))
    assert network.dropped > 0
    assert worst > 1e-3, "the faults never showed: the test would prove nothing"

    network.run_round()  # seq 10: a keyframe round
    assert all(u.keyframe for u in swarm.made[-N:])
    network.deliver(everything=True)
    assert max_error(swarm) < 1e-9
    for m in swarm.maps:
        assert_consistent(m)

    # Every message again, twice, in random order: nothing newer is left, nothing moves.
    before = [m.logodds.copy() for m in swarm.maps]
    rng = np.random.default_rng(5)
    copies = [(i, u) for i in range(N) for u in swarm.made] * 2
    for k in rng.permutation(len(copies)):
        i, u = copies[k]
        assert swarm.fusions[i].receive(u) is False
    for m, old in zip(swarm.maps, before):
        np.testing.assert_array_equal(m.logodds, old)


def test_redelivering_every_message_completes_the_map_then_changes_nothing():
    swarm = Swarm(seed=6)
    network = Network(swarm, FULL, seed=7, drop=0.3, duplicate=0.3, max_delay=1)
    for _ in range(6):
        network.run_round()
    network.deliver(everything=True)
    assert max_error(swarm) > 1e-3  # the losses are not repaired yet (no keyframe since seq 0)

    rng = np.random.default_rng(8)
    copies = [(i, u) for i in range(N) for u in swarm.made]
    for k in rng.permutation(len(copies)):
        i, u = copies[k]
        swarm.fusions[i].receive(u)
    assert max_error(swarm) < 1e-9

    before = [m.logodds.copy() for m in swarm.maps]
    applied = [f.applied for f in swarm.fusions]
    for k in rng.permutation(len(copies)):
        i, u = copies[k]
        assert swarm.fusions[i].receive(u) is False
    for m, old in zip(swarm.maps, before):
        np.testing.assert_array_equal(m.logodds, old)
    assert [f.applied for f in swarm.fusions] == applied


def test_latest_wins_per_cell_not_per_update():
    m = ThreatMap(PARAMS)
    f = Fusion(0, m)
    newer = EvidenceUpdate(1, 2, 0.0, np.array([0, 1]), np.array([1.0, 1.0]), False)
    older = EvidenceUpdate(1, 1, 0.0, np.array([1, 2]), np.array([5.0, 5.0]), False)
    assert f.receive(newer)
    # Arriving late, the older update still brings cell 2, which the newer one did not carry.
    assert f.receive(older)
    np.testing.assert_array_equal(m.logodds.reshape(-1)[:4], [1.0, 1.0, 5.0, 0.0])
    assert not f.receive(older)
    # A seq is taken once: a different payload reusing it (a sender bug) does not overwrite.
    assert not f.receive(EvidenceUpdate(1, 2, 0.0, np.array([0]), np.array([9.0]), False))
    # Another origin's evidence adds up with the first's.
    assert f.receive(EvidenceUpdate(2, 0, 0.0, np.array([1]), np.array([-0.25]), False))
    np.testing.assert_array_equal(f.others().reshape(-1)[:4], [1.0, 0.75, 5.0, 0.0])
    np.testing.assert_array_equal(m.logodds, f.others())
    assert (f.received, f.applied, f.ignored) == (5, 3, 2)


# --- own updates, malformed updates ---------------------------------------------------------------


def test_own_origin_updates_are_ignored():
    swarm = Swarm(seed=9, n=2)
    swarm.scan()
    mine, theirs = swarm.updates()
    f = swarm.fusions[0]
    before = swarm.maps[0].logodds.copy()
    assert f.receive(mine) is False
    assert f.relay(mine) is False
    np.testing.assert_array_equal(swarm.maps[0].logodds, before)
    np.testing.assert_array_equal(f.others(), 0.0)
    assert (f.received, f.applied, f.ignored) == (1, 0, 1)
    assert f.receive(theirs) is True
    assert (f.received, f.applied, f.ignored) == (2, 1, 1)


def _bad_variants(good: EvidenceUpdate) -> dict[str, EvidenceUpdate]:
    def cells(c):
        return dataclasses.replace(good, cells=np.asarray(c))

    def values(v):
        return dataclasses.replace(good, values=np.asarray(v))

    c, v = np.array(good.cells), np.array(good.values)
    nan, inf = v.copy(), v.copy()
    nan[3], inf[-1] = np.nan, -np.inf
    repeated = c.copy()
    repeated[1] = repeated[0]
    return {
        "short values": values(v[:-1]),
        "long values": values(np.append(v, 0.0)),
        "index too large": cells(np.append(c[:-1], C)),
        "negative index": cells(np.insert(c[1:], 0, -1)),
        "nan value": values(nan),
        "infinite value": values(inf),
        "unsorted cells": cells(c[::-1]),
        "repeated cell": cells(repeated),
        "2-D cells": cells(np.stack(np.divmod(c, PARAMS.b), axis=1)),
        "float cells": cells(c.astype(float)),
        "text values": values(v.astype(str)),
        "partial keyframe": dataclasses.replace(good, keyframe=True),
        "negative seq": dataclasses.replace(good, seq=-1),
        "float seq": dataclasses.replace(good, seq=1.0),
        "bool origin": dataclasses.replace(good, origin=True),
    }


@pytest.mark.parametrize("kind", list(_bad_variants(EvidenceUpdate(1, 1, 0.0, np.arange(5), np.ones(5), False))))
def test_malformed_update_raises_and_changes_nothing(kind):
    swarm = Swarm(seed=10, n=2)
    f, m = swarm.fusions[0], swarm.maps[0]
    swarm.scan()
    assert f.receive(swarm.updates()[1])  # seq 0, a keyframe
    swarm.scan()
    good = swarm.updates()[1]  # seq 1, sparse: the usual case
    assert not good.keyframe and good.cells.size > 5
    bad = _bad_variants(good)[kind]
    logodds, p, entropy, others = m.logodds.copy(), m.p.copy(), m.entropy(), f.others()
    with pytest.raises(ValueError, match=r"update|keyframe"):
        f.receive(bad)
    np.testing.assert_array_equal(m.logodds, logodds)
    np.testing.assert_array_equal(m.p, p)
    assert m.entropy() == entropy
    np.testing.assert_array_equal(f.others(), others)
    assert (f.received, f.applied) == (1, 1)
    # Nothing was half-taken: the well-formed update with the same seq still applies in full.
    assert f.receive(good)
    np.testing.assert_allclose(m.logodds, PRIOR + m.own + swarm.snapshots[1][1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("every", [0, -1, 2.5, True])
def test_keyframe_every_must_be_a_positive_integer(every):
    with pytest.raises(ValueError, match="keyframe_every"):
        Fusion(0, ThreatMap(PARAMS), keyframe_every=every)


@pytest.mark.parametrize("first", [-1, 2**62, 1.5, True])
def test_first_seq_must_be_a_non_negative_integer(first):
    with pytest.raises(ValueError, match="first_seq"):
        Fusion(0, ThreatMap(PARAMS), first_seq=first)


def test_a_restarted_drone_starting_above_its_old_numbers_is_heard_and_never_counted_twice():
    sender_map, receiver_map = ThreatMap(PARAMS), ThreatMap(PARAMS)
    sender, receiver = Fusion(1, sender_map, keyframe_every=4), Fusion(0, receiver_map)
    sensor, rng = Sensor(PARAMS), np.random.default_rng(3)

    def scan_and_send(fusion: Fusion, m: ThreatMap, cell: tuple[int, int]) -> EvidenceUpdate | None:
        m.integrate(cell, 5, sensor.sample(rng, cell, TARGET, 5))
        update = fusion.outgoing(0.0)
        if update is not None:
            receiver.receive(update)
        return update

    for cell in [(5, 5), (8, 9), (30, 30)]:
        scan_and_send(sender, sender_map, cell)
    # the process restarts: a new map, its numbers above the old run's (as an agent's wall-clock start is)
    restarted_map = ThreatMap(PARAMS)
    restarted = Fusion(1, restarted_map, keyframe_every=4, first_seq=10**6)
    first = scan_and_send(restarted, restarted_map, (20, 20))
    assert first is not None and first.keyframe and first.seq == 10**6 and restarted.sent == 1
    # the restarted run's keyframe replaces what the receiver held of drone 1: its map is the new run's
    # evidence alone, never the old and the new summed
    held = receiver.evidence_of(1)
    assert held is not None
    np.testing.assert_array_equal(np.reshape(held, -1), restarted_map.own.reshape(-1))
    np.testing.assert_allclose(receiver_map.logodds, restarted_map.own, rtol=0, atol=1e-12)
    second = scan_and_send(restarted, restarted_map, (22, 20))
    assert second is not None and not second.keyframe and second.seq == 10**6 + 1
    np.testing.assert_allclose(receiver_map.logodds, restarted_map.own, rtol=0, atol=1e-12)


def test_a_restarted_drone_takes_back_its_evidence_from_a_copy_another_drone_held():
    swarm = Swarm(seed=9, keyframe_every=5, n=2)
    for _ in range(3):
        swarm.scan()
        for update in swarm.updates():
            swarm.fusions[1 - update.origin].receive(update)
    before = swarm.maps[0].own.copy()
    holder = swarm.fusions[1]
    assert holder.copy_of(5, swarm.time) is None  # holds nothing of drone 5
    copy = holder.copy_of(0, swarm.time)
    assert copy is not None and copy.origin == 0 and copy.keyframe and copy.seq == 2
    # drone 0 restarts: a fresh map, numbers above its old run's
    restarted_map = ThreatMap(PARAMS, prior=PRIOR)
    restarted = Fusion(0, restarted_map, keyframe_every=5, first_seq=1000)
    with pytest.raises(ValueError, match="own evidence restores"):
        restarted.restore_own(dataclasses.replace(copy, origin=1))
    with pytest.raises(ValueError, match="first seq"):
        Fusion(0, ThreatMap(PARAMS), first_seq=2).restore_own(copy)
    restarted.restore_own(copy)
    np.testing.assert_array_equal(restarted_map.own, before)
    np.testing.assert_allclose(restarted_map.logodds, PRIOR + before, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="fresh map"):
        restarted.restore_own(copy)
    # its first update is a keyframe of the restored evidence: the holder's map does not move
    held = holder.threat_map.logodds.copy()
    update = restarted.outgoing(swarm.time)
    assert update is not None and update.keyframe and update.seq == 1000
    assert holder.receive(update) is False
    np.testing.assert_array_equal(holder.threat_map.logodds, held)


# --- what a drone sends -----------------------------------------------------------------------------


def test_outgoing_sends_changes_with_keyframes_on_cadence():
    swarm = Swarm(seed=11, keyframe_every=3, n=1)
    m, f = swarm.maps[0], swarm.fusions[0]
    last_sent = np.zeros_like(m.own)
    seqs = []

    def expect(kind: str) -> EvidenceUpdate | None:
        """The next outgoing update, checked to be ``kind``: none, keyframe or sparse."""
        nonlocal last_sent
        update = f.outgoing(swarm.time)
        if kind == "none":
            assert update is None
            return None
        assert update is not None
        assert update.origin == 0 and update.keyframe == (kind == "keyframe")
        assert update.cells.dtype == np.int64 and update.values.dtype == np.float64
        assert not update.cells.flags.writeable and not update.values.flags.writeable
        changed = np.arange(C) if kind == "keyframe" else np.flatnonzero(m.own != last_sent)
        np.testing.assert_array_equal(update.cells, changed)
        np.testing.assert_array_equal(update.values, m.own.reshape(-1)[changed])
        last_sent = m.own.copy()
        seqs.append(update.seq)
        return update

    expect("keyframe")  # the first update is a keyframe, even of nothing
    expect("none")
    swarm.scan()
    first_sparse = expect("sparse")
    expect("none")
    swarm.scan()
    expect("sparse")
    expect("keyframe")  # seq 3 is due, changes or not
    swarm.scan()
    assert f.keyframe(swarm.time).seq == 4  # for a late joiner; the cadence stays on multiples of 3
    last_sent = m.own.copy()
    expect("none")
    swarm.scan()
    expect("sparse")
    expect("keyframe")
    assert seqs == [0, 1, 2, 3, 5, 6]
    assert f.sent == 7
    # One diffusion phase changes the update disc around the drone, not the whole grid.
    assert first_sparse is not None and 0 < first_sparse.cells.size < C


def test_a_keyframe_for_one_receiver_keeps_the_others_baseline():
    swarm = Swarm(seed=5, keyframe_every=50, n=1)
    f, m = swarm.fusions[0], swarm.maps[0]
    f.outgoing(swarm.time)
    swarm.scan()
    served = f.keyframe(swarm.time, broadcast=False)
    np.testing.assert_array_equal(served.values, m.own.reshape(-1))
    update = f.outgoing(swarm.time)
    # what changed before the served keyframe still goes to everyone else
    assert update is not None and not update.keyframe and update.seq == served.seq + 1
    np.testing.assert_array_equal(update.cells, np.flatnonzero(m.own.reshape(-1)))
    assert f.keyframe(swarm.time).seq == update.seq + 1 and f.outgoing(swarm.time) is None


def test_a_late_joiner_catches_up_from_keyframes():
    swarm = Swarm(seed=12, n=3)
    network = Network(swarm, {i: [j for j in range(3) if j != i] for i in range(3)}, seed=13)
    for _ in range(3):
        network.run_round()
    late_map = ThreatMap(PARAMS, prior=PRIOR)
    late = Fusion(3, late_map)
    for j, f in enumerate(swarm.fusions):
        assert late.receive(f.keyframe(swarm.time))
        swarm.snapshots[j].append(swarm.maps[j].own.copy())
    np.testing.assert_allclose(late_map.logodds, swarm.centralised(), rtol=0, atol=1e-9)
    # The others never saw those keyframes: the gap in seqs costs them nothing.
    network.run_round()
    assert max_error(swarm) < 1e-9


# --- relaying -------------------------------------------------------------------------------------


def test_relay_forwards_each_origin_and_seq_once():
    f = Fusion(0, ThreatMap(PARAMS))

    def relay(origin: int, seq: int) -> bool:
        return f.relay(EvidenceUpdate(origin, seq, 0.0, np.zeros(0, dtype=np.int64), np.zeros(0), False))

    assert relay(1, 0) and not relay(1, 0)
    assert relay(1, 5) and not relay(1, 5)
    assert relay(1, 3) and not relay(1, 3)  # late but never seen: forwarded once
    assert relay(2, 3)  # origins are independent
    assert not relay(0, 7)  # never this drone's own
    assert relay(1, 5 + RELAY_WINDOW)
    assert not relay(1, 5)  # now beyond the window: not forwarded again
    assert relay(1, 6) and not relay(1, 6)  # just inside it
    assert relay(1, 10**15) and not relay(1, 10**15)  # a jump forgets the window without blowing up
    assert not relay(1, 10**15 - 1 - RELAY_WINDOW)
    assert relay(1, 10**15 - 1)
    with pytest.raises(ValueError, match="seq"):
        relay(1, -2)
