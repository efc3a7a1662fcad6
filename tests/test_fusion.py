"""Fusion by measurement sharing: every drone's map equals the centralised one, whatever the network does."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm.fusion import (
    MAX_SCANS,
    RELAY_WINDOW,
    EvidenceUpdate,
    Fusion,
    ScanBatch,
    centralised_logodds,
    same_batch,
)
from swarm.params import SearchParams
from swarm.scanmodel import scan_model
from swarm.sensor import ScanReport, Sensor
from swarm.threatmap import ThreatMap, entropy_nats, probability, scan_evidence

# update window 10a = 20 cells, half the grid: windows clip at the edges and some cells are beyond them
PARAMS = SearchParams(b=40, a=2.0)
B = PARAMS.b
C = PARAMS.C
MODEL = scan_model(PARAMS)
SENSOR = Sensor(PARAMS)
TARGET = (25, 13)
# A non-zero prior, so that a fused map that lost or doubled it would show.
PRIOR = np.linspace(-0.5, 0.5, C).reshape(B, B)
NO_CELLS = np.zeros((0, 2), dtype=np.int64)


def full(n: int) -> dict[int, list[int]]:
    return {i: [j for j in range(n) if j != i] for i in range(n)}


def chain(n: int) -> dict[int, list[int]]:
    return {i: [j for j in (i - 1, i + 1) if 0 <= j < n] for i in range(n)}


def report(scans, cells) -> ScanReport:
    return ScanReport(
        scan=np.asarray(scans, dtype=np.int64).reshape(-1), cells=np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    )


def hand_llr(offset: tuple[int, int]) -> tuple[float, float]:
    """``(miss, hit)`` of eqs. (2)-(3) for a cell at ``offset`` from the drone, by hand: ``Pd = exp(-r/a)``,
    ``Pfa = λ`` inside the 3a disc and 0 beyond (the "disc" model), both clamped to [1e-12, 1 - 1e-12]."""
    r = PARAMS.R0 * math.hypot(*offset)
    pd = min(max(math.exp(-r / PARAMS.a), 1e-12), 1 - 1e-12)
    pfa = PARAMS.lam if r <= PARAMS.sensing_radius + 1e-9 else 1e-12
    return math.log((1 - pd) / (1 - pfa)), math.log(pd / pfa)


def dense(batch: ScanBatch) -> np.ndarray:
    """What ``batch`` adds to a map, as a ``(b, b)`` array (via :func:`scan_evidence`)."""
    evidence = scan_evidence(MODEL, batch.position, batch.scans, batch.detections)
    out = np.zeros((B, B))
    out[evidence.region] += evidence.window
    if evidence.far_cells.size:
        out[evidence.far_cells[:, 0], evidence.far_cells[:, 1]] += evidence.far_values
    return out


def batch(seq: int, position, scans: int, detections=NO_CELLS) -> ScanBatch:
    cells = np.asarray(detections, dtype=np.int64).reshape(-1, 2)
    cells = cells[np.argsort(cells[:, 0] * B + cells[:, 1], kind="stable")]
    return ScanBatch(seq, tuple(position), scans, cells)


def phase(origin: int, seq: int, *batches: ScanBatch, keyframe: bool = False) -> EvidenceUpdate:
    return EvidenceUpdate(origin, seq, 0.0, tuple(batches), keyframe)


class Team:
    """``n`` drones each scanning on its own at random cells, one sensing phase per round.

    ``delta[(j, s)]`` is what drone ``j``'s scans of batch ``s`` did to its own evidence, measured on its
    map (``own`` after minus before): the evidence a receiver holding that batch must have of it.
    """

    def __init__(self, seed: int, n: int = 4, keyframe_every: int = 20) -> None:
        self.maps = [ThreatMap(PARAMS, prior=PRIOR) for _ in range(n)]
        self.fusions = [Fusion(i, m, keyframe_every) for i, m in enumerate(self.maps)]
        self.rngs = [np.random.default_rng([seed, i]) for i in range(n)]
        self.time = 0.0
        self.made: list[EvidenceUpdate] = []
        self.delta: dict[tuple[int, int], np.ndarray] = {}
        self._sent_own = [np.zeros((B, B)) for _ in range(n)]

    def scan(self, j: int) -> None:
        """Drone ``j`` scans a random number of times at a random cell (often near the target), in one or
        two integrations, and notes them."""
        m, rng = self.maps[j], self.rngs[j]
        if rng.random() < 0.4:
            position = tuple(int(v) for v in np.clip(np.add(TARGET, rng.integers(-3, 4, size=2)), 0, B - 1))
        else:
            position = (int(rng.integers(B)), int(rng.integers(B)))
        for _ in range(int(rng.integers(1, 3))):
            n = int(rng.integers(1, 16))
            scans = SENSOR.sample(rng, position, TARGET, n)
            done, _ = m.integrate(position, n, scans)
            assert done == n
            self.time += n * PARAMS.tau0
            self.fusions[j].note_scans(self.time, position, n, scans.cells)

    def updates(self) -> list[EvidenceUpdate]:
        """Every drone scans, then sends its outgoing update."""
        out = []
        for j, (m, f) in enumerate(zip(self.maps, self.fusions)):
            self.scan(j)
            update = f.outgoing(self.time)
            assert update is not None
            self.delta[(j, f.log[-1].seq)] = m.own - self._sent_own[j]
            self._sent_own[j] = m.own.copy()
            out.append(update)
        self.made.extend(out)
        return out

    def centralised(self) -> np.ndarray:
        return centralised_logodds(PRIOR, [m.own for m in self.maps])

    def expected(self, i: int, held: set[tuple[int, int]]) -> np.ndarray:
        """Drone ``i``'s map if it holds exactly the batches ``held`` of the others."""
        total = PRIOR + self.maps[i].own
        for key in held:
            if key[0] != i:
                total = total + self.delta[key]
        return total


class Network:
    """Carries updates over ``links``, each hop lost, duplicated and delayed at random; a drone that
    receives an update forwards it to all its neighbours when :meth:`Fusion.relay` says so."""

    def __init__(
        self,
        team: Team,
        links: dict[int, list[int]],
        seed: int,
        drop: float = 0.0,
        duplicate: float = 0.0,
        max_delay: int = 0,
    ) -> None:
        self.team, self.links = team, links
        self.rng = np.random.default_rng(seed)
        self.drop, self.duplicate, self.max_delay = drop, duplicate, max_delay
        self.round = 0
        self.in_flight: list[tuple[int, int, EvidenceUpdate]] = []
        self.held: list[set[tuple[int, int]]] = [set() for _ in team.maps]
        self.relayed = [0] * len(team.maps)
        self.dropped = 0

    def send(self, sender: int, update: EvidenceUpdate) -> None:
        for destination in self.links[sender]:
            # Logs are never lost here, so that a log round must repair everything.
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
                fusion = self.team.fusions[destination]
                fusion.receive(update)
                if update.origin != destination:
                    self.held[destination] |= {(update.origin, b.seq) for b in update.batches}
                if fusion.relay(update):
                    self.relayed[destination] += 1
                    self.send(destination, update)

    def run_round(self) -> None:
        for origin, update in enumerate(self.team.updates()):
            self.send(origin, update)
        self.deliver()
        self.round += 1


def assert_consistent(m: ThreatMap) -> None:
    """Probabilities and entropy follow the fused log-odds."""
    np.testing.assert_allclose(m.p, probability(m.logodds), rtol=1e-12, atol=1e-300)
    assert m.entropy() == pytest.approx(float(entropy_nats(m.logodds).sum()) / np.log(2) / C, rel=1e-12)


def max_error(team: Team) -> float:
    reference = team.centralised()
    return max(float(np.abs(m.logodds - reference).max()) for m in team.maps)


def snapshot(m: ThreatMap, f: Fusion) -> tuple:
    return (m.logodds.copy(), m.p.copy(), m.own.copy(), m.entropy(), f.others(), f.received, f.applied, f.log)


def assert_unchanged(m: ThreatMap, f: Fusion, before: tuple) -> None:
    logodds, p, own, entropy, others, received, applied, log = before
    np.testing.assert_array_equal(m.logodds, logodds)
    np.testing.assert_array_equal(m.p, p)
    np.testing.assert_array_equal(m.own, own)
    assert m.entropy() == entropy
    np.testing.assert_array_equal(f.others(), others)
    assert (f.received, f.applied, f.log) == (received, applied, log)


# --- a batch's evidence is what the scans did ----------------------------------------------------


def test_scan_evidence_matches_a_hand_computation():
    position = (10, 10)
    near, far = (10, 12), (38, 38)  # r = 2 (inside the 3a disc); offset 28 > 20: beyond the update window
    rim = (10, 21)  # r = 11: in the window, outside the 3a disc (Pfa = 0)
    n = 5
    detections = batch(0, position, n, [near, far, near, far]).detections
    evidence = scan_evidence(MODEL, position, n, detections)
    np.testing.assert_array_equal(evidence.far_cells, [far])
    values = dense(batch(0, position, n, detections))
    miss0, _ = hand_llr((0, 0))
    miss2, hit2 = hand_llr((0, 2))
    miss_rim, _ = hand_llr((0, 11))
    _, hit_far = hand_llr((28, 28))
    assert values[position] == pytest.approx(n * miss0, rel=1e-12)
    assert values[near] == pytest.approx((n - 2) * miss2 + 2 * hit2, rel=1e-12)
    assert values[rim] == pytest.approx(n * miss_rim, rel=1e-12)
    # beyond the window a scan without detection changes nothing, a detection adds log(Pd / Pfa) each time
    assert values[far] == pytest.approx(2 * hit_far, rel=1e-12)
    assert hit_far == pytest.approx(math.log(math.exp(-math.hypot(28, 28) / 2.0) / 1e-12), rel=1e-12)
    assert values[37, 38] == 0.0 and values[31, 10] == 0.0
    # every cell of the update disc that is on the grid changed, and `far`, and nothing else
    x, y = np.meshgrid(np.arange(B), np.arange(B), indexing="ij")
    in_disc = np.hypot(x - position[0], y - position[1]) <= 10 * PARAMS.a + 1e-9
    assert np.count_nonzero(values) == np.count_nonzero(in_disc) + 1
    assert np.all(values[in_disc] != 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_scan_evidence_equals_what_integrate_added_to_own(seed):
    """Random batches, windows clipped at the edges, cells detected in several scans, detections beyond the
    window: a receiver rebuilds from (position, scans, detections) what the sender's integrate added."""
    rng = np.random.default_rng(seed)
    checked_far = checked_twice = 0
    for _ in range(25):
        m = ThreatMap(PARAMS, prior=PRIOR)
        m.integrate((int(rng.integers(B)), int(rng.integers(B))), 3, SENSOR.sample(rng, (5, 5), TARGET, 3))
        before = m.own.copy()
        position = (int(rng.integers(B)), int(rng.integers(B)))
        n = int(rng.integers(1, 20))
        scans, cells = [], []
        for k in range(n):
            found = {tuple(int(v) for v in np.clip(np.add(position, rng.integers(-6, 7, size=2)), 0, B - 1))}
            if rng.random() < 0.3:
                found.add((int(rng.integers(B)), int(rng.integers(B))))  # anywhere: often beyond the window
            if rng.random() < 0.3:
                found.add(position)
            for cell in sorted(found) if rng.random() < 0.5 else ():
                scans.append(k)
                cells.append(cell)
        rep = report(scans, cells)
        assert m.integrate(position, n, rep) == (n, False)
        evidence = dense(batch(0, position, n, rep.cells))
        np.testing.assert_allclose(m.own - before, evidence, rtol=0, atol=1e-12)
        offsets = np.abs(rep.cells - position).max(axis=1) if rep.cells.size else np.zeros(0)
        checked_far += int(np.any(offsets > MODEL.update_reach))
        checked_twice += int(len({tuple(c) for c in rep.cells.tolist()}) < len(rep.cells))
    assert checked_far > 0 and checked_twice > 0


def _stop_at_a_detected_cell() -> tuple[ThreatMap, tuple[int, int], int, ScanReport, int]:
    # a detection at r = 2 in every scan: log(Pd/Pfa) = 2.0 each, the threshold log(999) = 6.9 after 4 scans;
    # the detections after the stop must not be sent
    position, cell = (10, 10), (10, 12)
    rep = report([0, 1, 1, 2, 3, 4, 5, 6, 6], [cell, cell, (9, 9), cell, cell, cell, (11, 11), cell, (36, 36)])
    _, hit = hand_llr((0, 2))
    expected = math.ceil(PARAMS.stop_logodds / hit)
    assert expected == 4
    return ThreatMap(PARAMS), position, 7, rep, expected


def _stop_at_a_far_detection() -> tuple[ThreatMap, tuple[int, int], int, ScanReport, int]:
    # beyond the window Pfa = 0 (clamped to 1e-12): one detection there is enough to declare
    position, cell, far = (10, 10), (10, 12), (36, 36)
    assert hand_llr((26, 26))[1] > PARAMS.stop_logodds
    rep = report([0, 1, 2, 2, 4, 5], [cell, cell, cell, far, far, (11, 11)])
    return ThreatMap(PARAMS), position, 6, rep, 3


def _stop_at_the_rim() -> tuple[ThreatMap, tuple[int, int], int, ScanReport, int]:
    # at r = 3a, Pd = exp(-3) < Pfa: empty scans raise the rim cell, which crosses inside a run of them
    position, rim = (20, 20), (26, 20)
    rise, _ = hand_llr((6, 0))
    assert rise > 0
    prior = np.zeros((B, B))
    prior[rim] = PARAMS.stop_logodds - 2.5 * rise
    rep = report([1, 5, 8], [(22, 21), (21, 20), (22, 20)])
    return ThreatMap(PARAMS, prior=prior), position, 10, rep, 3


@pytest.mark.parametrize(
    "case", [_stop_at_a_detected_cell, _stop_at_a_far_detection, _stop_at_the_rim], ids=["detection", "far", "rim"]
)
def test_an_early_stop_is_noted_with_the_scans_done(case):
    m, position, n, rep, expected = case()
    done, stopped = m.integrate(position, n, rep, PARAMS.stop_logodds)
    assert (done, stopped) == (expected, True)
    assert np.any(rep.scan < done) and np.any(rep.scan >= done)  # detections on both sides of the stop
    f = Fusion(0, m)
    f.note_scans(float(done), position, done, rep.cells[rep.scan < done])
    update = f.outgoing(float(done))
    assert update is not None
    (sent,) = update.batches
    assert sent.scans == done
    np.testing.assert_array_equal(sent.detections, batch(0, position, done, rep.cells[rep.scan < done]).detections)
    np.testing.assert_allclose(m.own, dense(sent), rtol=0, atol=1e-12)
    receiver_map = ThreatMap(PARAMS, prior=m.prior)
    assert Fusion(1, receiver_map).receive(update)
    np.testing.assert_allclose(receiver_map.logodds, m.logodds, rtol=0, atol=1e-12)
    assert receiver_map.logodds.max() >= PARAMS.stop_logodds - 1e-12


def test_two_integrations_at_one_cell_are_one_batch():
    m = ThreatMap(PARAMS)
    f = Fusion(0, m)
    position = (3, 36)  # the window is clipped by two edges
    first = report([0, 2], [(4, 36), (30, 5)])
    second = report([0, 0, 1], [(4, 36), (3, 35), (4, 36)])
    m.integrate(position, 3, first)
    f.note_scans(3.0, position, 3, first.cells)
    m.integrate(position, 2, second)
    f.note_scans(5.0, position, 2, second.cells)
    assert f.pending() == (position, 5, 3.0, 5)
    update = f.outgoing(5.0)
    assert update is not None and f.pending() is None
    (sent,) = update.batches
    assert (sent.seq, sent.position, sent.scans) == (0, position, 5)
    # one row per detection, in ascending x * b + y
    np.testing.assert_array_equal(sent.detections, [[3, 35], [4, 36], [4, 36], [4, 36], [30, 5]])
    np.testing.assert_allclose(m.own, dense(sent), rtol=0, atol=1e-12)
    miss, hit = hand_llr((1, 0))
    assert dense(sent)[4, 36] == pytest.approx(2 * miss + 3 * hit, rel=1e-12)


def test_centralised_logodds_is_prior_plus_owns():
    owns = [np.full((2, 2), 1.0), np.array([[0.5, -1.0], [2.0, 0.0]])]
    prior = np.zeros((2, 2))
    np.testing.assert_array_equal(centralised_logodds(prior, owns), [[1.5, 0.0], [3.0, 1.0]])
    np.testing.assert_array_equal(prior, 0.0)


# --- perfect networks -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "links"), [(3, full(3)), (5, full(5)), (4, chain(4))], ids=["full-3", "full-5", "chain-4"]
)
def test_lossless_network_agrees_with_centralised_every_round(n, links):
    team = Team(seed=1, n=n)
    network = Network(team, links, seed=2)
    for _ in range(6):
        network.run_round()
        reference = team.centralised()
        for i, (m, f) in enumerate(zip(team.maps, team.fusions)):
            np.testing.assert_allclose(m.logodds, reference, rtol=0, atol=1e-9)
            np.testing.assert_allclose(m.own + f.others(), reference - PRIOR, rtol=0, atol=1e-9)
            assert f.applied == (n - 1) * network.round, i
            assert all(f.batches_of(j) == network.round for j in range(n) if j != i)
        assert_consistent(team.maps[0])
    # The search made progress, so the agreement is not between untouched maps.
    assert team.maps[0].max_probability() > 0.9
    # Every drone forwards every update of the others exactly once, wherever it sits on the chain.
    assert network.relayed == [(n - 1) * network.round] * n
    assert all(f.sent == network.round for f in team.fusions)


# --- faulty networks ------------------------------------------------------------------------------


@pytest.mark.parametrize("links", [full(4), chain(4)], ids=["full", "chain"])
def test_faulty_network_never_double_counts_and_the_log_repairs(links):
    """Duplicates, reordering across rounds and 30 % lost phases, relayed or not."""
    keyframe_every = 5
    team = Team(seed=3, keyframe_every=keyframe_every)
    network = Network(team, links, seed=4, drop=0.3, duplicate=0.5, max_delay=2)
    worst = 0.0
    for _ in range(keyframe_every - 1):
        network.run_round()
        for i, (m, f) in enumerate(zip(team.maps, team.fusions)):
            # Each drone has exactly the evidence of the batches delivered to it, each counted once.
            np.testing.assert_allclose(m.logodds, team.expected(i, network.held[i]), rtol=0, atol=1e-9)
            for j, s in team.delta:
                assert f.holds(j, s) == (j == i or (j, s) in network.held[i])
        worst = max(worst, max_error(team))
    assert network.dropped > 0
    assert worst > 1e-3, "the faults never showed: the test would prove nothing"

    network.run_round()  # each drone's 5th message: its log
    assert all(u.keyframe and [b.seq for b in u.batches] == list(range(keyframe_every)) for u in team.made[-4:])
    network.deliver(everything=True)
    assert max_error(team) < 1e-9
    for m in team.maps:
        assert_consistent(m)

    # Every message again, twice, in random order: nothing is new, nothing moves.
    before = [m.logodds.copy() for m in team.maps]
    rng = np.random.default_rng(5)
    copies = [(i, u) for i in range(4) for u in team.made] * 2
    for k in rng.permutation(len(copies)):
        i, u = copies[k]
        assert team.fusions[i].receive(u) is False
    for m, old in zip(team.maps, before):
        np.testing.assert_array_equal(m.logodds, old)


def test_every_delivery_gives_the_same_map():
    """In order, duplicated and shuffled, relayed through a third drone, or with losses followed by a LOG:
    a drone listening to the team ends with the centralised map."""
    team = Team(seed=6, n=3, keyframe_every=6)
    for _ in range(5):
        team.updates()
    phases = list(team.made)
    assert not any(u.keyframe for u in phases)
    logs = [f.keyframe(team.time) for f in team.fusions]
    rng = np.random.default_rng(7)
    central = centralised_logodds(PRIOR, [m.own for m in team.maps])

    def listener() -> tuple[ThreatMap, Fusion]:
        m = ThreatMap(PARAMS, prior=PRIOR)
        return m, Fusion(9, m)

    maps = {}
    m, f = listener()
    for u in phases:
        assert f.receive(u)
    maps["in order"] = m

    m, f = listener()
    copies = phases * 2
    results = [f.receive(copies[k]) for k in rng.permutation(len(copies))]
    assert sum(results) == len(phases) and (f.applied, f.ignored) == (len(phases), len(phases))
    maps["duplicated, shuffled"] = m

    m, f = listener()
    relay_map = ThreatMap(PARAMS, prior=PRIOR)
    relay = Fusion(8, relay_map)
    for k in rng.permutation(len(copies)):
        u = copies[k]
        relay.receive(u)
        if relay.relay(u):
            assert f.receive(u)
    np.testing.assert_array_equal(relay.others(), f.others())
    maps["relayed"] = m

    m, f = listener()
    lost = set(rng.choice(len(phases), size=6, replace=False).tolist())
    for k, u in enumerate(phases):
        if k not in lost:
            f.receive(u)
    assert np.abs(m.logodds - central).max() > 1e-3
    assert all(log is not None and log.keyframe for log in logs)
    assert any([f.receive(log) for log in logs])
    maps["lossy, then logs"] = m

    for name, m in maps.items():
        np.testing.assert_allclose(m.logodds, central, rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(m.logodds, maps["in order"].logodds, rtol=0, atol=1e-9, err_msg=name)
        assert_consistent(m)


def test_a_lost_batch_without_a_later_log_leaves_exactly_its_evidence_missing():
    team = Team(seed=8, n=3)
    lost = None
    for r in range(4):
        for update in team.updates():
            for i, f in enumerate(team.fusions):
                if i == update.origin:
                    continue
                if r == 2 and update.origin == 0 and i == 1:
                    lost = update
                    continue
                f.receive(update)
    assert lost is not None and not lost.keyframe
    (missing,) = lost.batches
    central = team.centralised()
    gap = central - team.maps[1].logodds
    np.testing.assert_allclose(gap, team.delta[(0, missing.seq)], rtol=0, atol=1e-9)
    np.testing.assert_allclose(gap, dense(missing), rtol=0, atol=1e-9)
    assert np.abs(gap).max() > 1e-3
    np.testing.assert_allclose(team.maps[2].logodds, central, rtol=0, atol=1e-9)
    np.testing.assert_allclose(team.maps[0].logodds, central, rtol=0, atol=1e-9)
    f = team.fusions[1]
    assert not f.holds(0, missing.seq) and team.fusions[2].holds(0, missing.seq)
    assert (f.batches_of(0), f.batches_of(2)) == (3, 4)
    # drone 0's log, on request, fills exactly the gap
    log = team.fusions[0].keyframe(team.time)
    assert log is not None and f.receive(log)
    np.testing.assert_allclose(team.maps[1].logodds, central, rtol=0, atol=1e-9)
    assert f.holds(0, missing.seq) and f.batches_of(0) == 4


def test_a_late_joiner_catches_up_from_logs():
    team = Team(seed=12, n=3)
    network = Network(team, full(3), seed=13)
    for _ in range(3):
        network.run_round()
    late_map = ThreatMap(PARAMS, prior=PRIOR)
    late = Fusion(3, late_map)
    for f in team.fusions:
        log = f.keyframe(team.time)
        assert log is not None and late.receive(log)
    np.testing.assert_allclose(late_map.logodds, team.centralised(), rtol=0, atol=1e-9)
    # The others never saw those logs: the cadence is unchanged and they lose nothing.
    assert all(f.sent == 3 for f in team.fusions)
    network.run_round()
    assert max_error(team) < 1e-9


# --- bookkeeping ------------------------------------------------------------------------------------


def test_a_batch_is_applied_once_and_the_counters_say_so():
    m = ThreatMap(PARAMS)
    f = Fusion(0, m)
    near = batch(0, (20, 20), 3, [(20, 22), (20, 22)])
    far = batch(1, (2, 2), 1, [(38, 38)])
    other = batch(0, (10, 10), 2)
    assert f.evidence_of(1) is None and f.batches_of(1) == 0 and not f.holds(1, 0)
    np.testing.assert_array_equal(f.others(), 0.0)

    assert f.receive(phase(1, 0, near)) is True
    assert f.receive(phase(1, 0, near)) is False  # the same batch again
    miss2, hit2 = hand_llr((0, 2))
    assert m.logodds[20, 22] == pytest.approx(miss2 + 2 * hit2, rel=1e-12)
    assert m.logodds[20, 20] == pytest.approx(3 * hand_llr((0, 0))[0], rel=1e-12)
    # a log holding it and a new one brings only the new one
    assert f.receive(phase(1, 1, near, far, keyframe=True)) is True
    _, hit_far = hand_llr((36, 36))
    assert m.logodds[38, 38] == pytest.approx(hit_far, rel=1e-12)
    # a seq is taken once: a different batch reusing it (a sender bug) is not applied
    assert f.receive(phase(1, 0, dataclasses.replace(near, scans=9))) is False
    # another origin's evidence adds up with the first's
    assert f.receive(phase(2, 0, other)) is True
    np.testing.assert_allclose(m.logodds, dense(near) + dense(far) + dense(other), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(m.logodds, f.others())
    np.testing.assert_array_equal(m.own, 0.0)
    assert (f.received, f.applied, f.ignored) == (5, 3, 2)

    held = f.evidence_of(1)
    assert held is not None and held.shape == (C,) and not held.flags.writeable
    np.testing.assert_allclose(held.reshape(B, B), dense(near) + dense(far), rtol=0, atol=1e-12)
    other_held = f.evidence_of(2)
    assert other_held is not None
    np.testing.assert_array_equal(f.others(), (held + other_held).reshape(B, B))
    assert (f.batches_of(1), f.batches_of(2), f.batches_of(3)) == (2, 1, 0)
    assert f.holds(1, 0) and f.holds(1, 1) and f.holds(2, 0) and not f.holds(2, 1) and not f.holds(3, 0)
    assert not f.holds(0, 0)  # its own: it made no batch


def test_own_origin_updates_are_ignored():
    team = Team(seed=9, n=2)
    mine, theirs = team.updates()
    f = team.fusions[0]
    before = team.maps[0].logodds.copy()
    assert f.receive(mine) is False
    assert f.relay(mine) is False
    np.testing.assert_array_equal(team.maps[0].logodds, before)
    np.testing.assert_array_equal(f.others(), 0.0)
    assert (f.received, f.applied, f.ignored) == (1, 0, 1)
    assert f.holds(0, 0) and f.batches_of(0) == 0 and f.evidence_of(0) is None
    assert f.receive(theirs) is True
    assert (f.received, f.applied, f.ignored) == (2, 1, 1)


# --- what a drone sends -----------------------------------------------------------------------------


def test_outgoing_sends_phases_with_a_log_on_cadence():
    m = ThreatMap(PARAMS)
    f = Fusion(0, m, keyframe_every=3)
    assert f.outgoing(0.0) is None and f.keyframe(0.0) is None and f.sent == 0
    kinds = []

    def scan_and_send(t: float, position: tuple[int, int], n: int, cells=NO_CELLS) -> EvidenceUpdate:
        f.note_scans(t, position, n, np.asarray(cells, dtype=np.int64).reshape(-1, 2))
        update = f.outgoing(t)
        assert update is not None and update.origin == 0 and update.time == t
        assert update.seq == f.log[-1].seq
        for sent in update.batches:
            assert sent.detections.dtype == np.int64 and not sent.detections.flags.writeable
        kinds.append(update.keyframe)
        return update

    first = scan_and_send(1.0, (5, 5), 2, [(7, 5), (5, 6)])
    assert first.seq == 0 and not first.keyframe and len(first.batches) == 1
    np.testing.assert_array_equal(first.batches[0].detections, [[5, 6], [7, 5]])
    assert f.outgoing(1.5) is None  # nothing pending
    f.note_scans(2.0, (6, 6), 1, NO_CELLS)
    with pytest.raises(ValueError, match="outgoing"):
        f.note_scans(3.0, (7, 7), 1, NO_CELLS)  # another cell without outgoing() in between
    assert f.pending() == ((6, 6), 1, 2.0, 0)
    second = f.outgoing(3.0)
    assert second is not None and not second.keyframe and second.seq == 1
    third = scan_and_send(4.0, (7, 7), 4)
    # the 3rd update is the whole log: every batch so far
    assert third.keyframe and third.seq == 2 and len(third.batches) == 3
    assert all(same_batch(x, y) for x, y in zip(third.batches, f.log))
    # a log served to one receiver changes nothing in the cadence
    served = f.keyframe(4.5)
    assert served is not None and served.keyframe and served.seq == 2 and len(served.batches) == 3
    assert f.sent == 3
    for t in (5.0, 6.0, 7.0):
        scan_and_send(t, (8, 8), 1)
    assert kinds == [False, True, False, False, True]  # the 2nd update was made outside scan_and_send
    assert [b.seq for b in f.log] == [0, 1, 2, 3, 4, 5]
    assert f.sent == 6

    # the log repairs what a receiver lost: only the 6th update arrives, and it holds everything
    receiver = Fusion(1, ThreatMap(PARAMS))
    last = f.keyframe(7.0)
    assert last is not None
    assert receiver.receive(last)
    assert receiver.batches_of(0) == 6
    np.testing.assert_allclose(receiver.threat_map.logodds, sum(dense(b) for b in f.log), rtol=0, atol=1e-12)


def test_a_log_made_on_cadence_repairs_losses():
    team = Team(seed=11, n=2, keyframe_every=4)
    receiver = team.fusions[1]
    for r in range(4):
        u0, u1 = team.updates()
        team.fusions[0].receive(u1)
        if r == 3:
            assert u0.keyframe and len(u0.batches) == 4
            receiver.receive(u0)
        else:
            assert not u0.keyframe  # lost
            assert receiver.batches_of(0) == 0
    assert max_error(team) < 1e-9


def test_note_scans_validates_the_count():
    f = Fusion(0, ThreatMap(PARAMS))
    for scans in (0, -1, MAX_SCANS + 1, 1.0, True):
        with pytest.raises(ValueError, match="scans"):
            f.note_scans(0.0, (1, 1), scans, NO_CELLS)
    assert f.pending() is None
    f.note_scans(0.0, (1, 1), MAX_SCANS, NO_CELLS)
    with pytest.raises(ValueError, match="outgoing"):
        f.note_scans(1.0, (1, 1), 1, NO_CELLS)  # a batch holds at most MAX_SCANS
    update = f.outgoing(1.0)
    assert update is not None and update.batches[0].scans == MAX_SCANS


@pytest.mark.parametrize("every", [0, -1, 2.5, True])
def test_keyframe_every_must_be_a_positive_integer(every):
    with pytest.raises(ValueError, match="keyframe_every"):
        Fusion(0, ThreatMap(PARAMS), keyframe_every=every)


@pytest.mark.parametrize("first", [-1, 2**62, 1.5, True])
def test_first_seq_must_be_a_non_negative_integer(first):
    with pytest.raises(ValueError, match="first_seq"):
        Fusion(0, ThreatMap(PARAMS), first_seq=first)


# --- a restarted drone ------------------------------------------------------------------------------


def test_a_restarted_drone_takes_back_its_batches_from_two_holders():
    team = Team(seed=14, n=4, keyframe_every=50)
    # holder 1 misses drone 0's batches 1 and 4, holder 2 its batch 2; holder 3 has them all
    misses = {1: {1, 4}, 2: {2}, 3: set()}
    for r in range(6):
        for update in team.updates():
            for i, f in enumerate(team.fusions):
                if i != update.origin and not (update.origin == 0 and r in misses.get(i, ())):
                    f.receive(update)
    old_map = team.maps[0]
    holders = team.fusions[1:]
    assert [h.batches_of(0) for h in holders] == [4, 5, 6]
    assert holders[0].copy_of(7, team.time) is None  # nothing of drone 7
    copies = [h.copy_of(0, team.time) for h in holders[:2]]
    for copy, seqs in zip(copies, ([0, 2, 3, 5], [0, 1, 3, 4, 5])):
        assert copy is not None and copy.origin == 0 and copy.keyframe and copy.seq == 5
        assert [b.seq for b in copy.batches] == seqs
        assert all(same_batch(b, team.fusions[0].log[b.seq]) for b in copy.batches)

    # drone 0 restarts: a fresh map, numbers above the old run's
    restarted_map = ThreatMap(PARAMS, prior=PRIOR)
    restarted = Fusion(0, restarted_map, keyframe_every=2, first_seq=1000)
    before = snapshot(restarted_map, restarted)
    with pytest.raises(ValueError, match="own evidence restores"):
        restarted.restore_own(holders[1].copy_of(1, team.time))
    with pytest.raises(ValueError, match="first seq"):
        Fusion(0, restarted_map, first_seq=3).restore_own(copies[0])  # holds seqs 3 and 5
    assert_unchanged(restarted_map, restarted, before)

    for copy in copies:
        restarted.restore_own(copy)
    assert [b.seq for b in restarted.log] == list(range(6))
    np.testing.assert_allclose(restarted_map.own, old_map.own, rtol=0, atol=1e-12)
    restarted.restore_own(copies[0])  # already taken back: skipped
    assert len(restarted.log) == 6
    np.testing.assert_allclose(restarted_map.own, old_map.own, rtol=0, atol=1e-12)
    assert restarted.received == 0 and restarted.others().max() == 0.0
    # with the others' logs it has the old run's map
    for j in (1, 2, 3):
        restarted.receive(team.fusions[j].keyframe(team.time))
    np.testing.assert_allclose(restarted_map.logodds, old_map.logodds, rtol=0, atol=1e-9)

    # its log holds the restored batches: a receiver holding them all does not change, one missing some
    # takes exactly those
    log = restarted.keyframe(team.time)
    assert log is not None and [b.seq for b in log.batches] == list(range(6))
    full_holder = holders[2]
    kept = snapshot(full_holder.threat_map, full_holder)
    assert full_holder.receive(log) is False
    assert_unchanged(full_holder.threat_map, full_holder, (*kept[:5], kept[5] + 1, kept[6], kept[7]))
    assert holders[0].receive(log) is True
    np.testing.assert_allclose(holders[0].threat_map.logodds, team.centralised(), rtol=0, atol=1e-9)

    # new scans are numbered from first_seq on, and the next log on cadence carries everything
    for t, cell in ((1.0, (9, 9)), (2.0, (10, 9))):
        scans = SENSOR.sample(team.rngs[0], cell, TARGET, 3)
        restarted_map.integrate(cell, 3, scans)
        restarted.note_scans(team.time + t, cell, 3, scans.cells)
        update = restarted.outgoing(team.time + t)
    first = restarted.log[6]
    assert first.seq == 1000
    assert update is not None and update.keyframe and [b.seq for b in update.batches] == [*range(6), 1000, 1001]
    assert full_holder.receive(update) is True and full_holder.batches_of(0) == 8


# --- relaying -------------------------------------------------------------------------------------


def test_relay_forwards_each_origin_seq_and_kind_once():
    f = Fusion(0, ThreatMap(PARAMS))
    one = (batch(0, (1, 1), 1),)

    def relay(origin: int, seq: int, keyframe: bool = False) -> bool:
        return f.relay(EvidenceUpdate(origin, seq, 0.0, one, keyframe))

    assert relay(1, 0) and not relay(1, 0)
    assert relay(1, 0, keyframe=True) and not relay(1, 0, keyframe=True)  # a log of the same seq is another message
    assert relay(1, 5) and not relay(1, 5)
    assert relay(1, 3) and not relay(1, 3)  # late but never seen: forwarded once
    assert relay(2, 3)  # origins are independent
    assert not relay(0, 7)  # never this drone's own
    assert relay(1, 5 + RELAY_WINDOW)
    assert not relay(1, 5)  # now beyond the window: not forwarded again
    assert not relay(1, 4)  # beyond it and never seen: not forwarded either (the next log carries it)
    assert relay(1, 6) and not relay(1, 6)  # just inside it
    assert not relay(1, 5 + RELAY_WINDOW)
    assert relay(1, 10**15) and not relay(1, 10**15)  # a jump forgets the window without blowing up
    assert not relay(1, 10**15 - RELAY_WINDOW)
    assert relay(1, 10**15 - RELAY_WINDOW + 1)
    assert relay(1, 10**15 - 1)
    assert relay(1, 6, keyframe=True)  # the log channel kept its own window
    with pytest.raises(ValueError, match="seq"):
        relay(1, -2)
    with pytest.raises(ValueError, match="seq"):
        relay(1, 2.0)  # type: ignore[arg-type]


# --- malformed updates ------------------------------------------------------------------------------


def _bad_variants(good: EvidenceUpdate) -> dict[str, EvidenceUpdate]:
    (b0,) = good.batches

    def with_batch(**changes) -> EvidenceUpdate:
        return dataclasses.replace(good, batches=(dataclasses.replace(b0, **changes),))

    d = np.array(b0.detections)
    assert len(d) >= 1
    off, negative = d.copy(), d.copy()
    off[0, 1] = B
    negative[-1, 0] = -1
    other = batch(b0.seq + 1, (3, 3), 2)
    return {
        "position off grid": with_batch(position=(B, 3)),
        "negative position": with_batch(position=(4, -1)),
        "no scans": with_batch(scans=0),
        "too many scans": with_batch(scans=MAX_SCANS + 1),
        "float scans": with_batch(scans=2.0),
        "bool scans": with_batch(scans=True),
        "detection off grid": with_batch(detections=off),
        "negative detection": with_batch(detections=negative),
        "detections (k, 3)": with_batch(detections=np.zeros((2, 3), dtype=np.int64)),
        "detections flat": with_batch(detections=d.reshape(-1)),
        "float detections": with_batch(detections=d.astype(float)),
        "float batch seq": with_batch(seq=float(b0.seq)),
        "negative batch seq": with_batch(seq=-1),
        "batch seq 2**63": with_batch(seq=2**63),
        "float seq": dataclasses.replace(good, seq=1.0),
        "negative seq": dataclasses.replace(good, seq=-1),
        "bool origin": dataclasses.replace(good, origin=True),
        "no batches": dataclasses.replace(good, batches=()),
        "batches in a list": dataclasses.replace(good, batches=[b0]),
        "not a batch": dataclasses.replace(good, batches=(b0, (1, 1, 1))),
        "a good batch, then a bad one": dataclasses.replace(
            good, batches=(other, dataclasses.replace(b0, scans=0)), keyframe=True
        ),
    }


def _good_update() -> tuple[Team, EvidenceUpdate]:
    team = Team(seed=10, n=2)
    for _ in range(10):
        update = team.updates()[1]
        if update.batches[0].detections.size:
            return team, update
        team.fusions[0].receive(update)
    raise AssertionError("no phase with detections")


@pytest.mark.parametrize("kind", list(_bad_variants(_good_update()[1])))
def test_malformed_update_raises_and_changes_nothing(kind):
    team, good = _good_update()
    f, m = team.fusions[0], team.maps[0]
    bad = _bad_variants(good)[kind]
    before = snapshot(m, f)
    with pytest.raises(ValueError, match=r"update|batch"):
        f.receive(bad)
    assert_unchanged(m, f, before)
    assert not f.holds(1, good.seq) and f.batches_of(1) == good.seq
    # Nothing was half-taken: the well-formed update with the same seq still applies in full.
    assert f.receive(good)
    np.testing.assert_allclose(m.logodds, before[0] + team.delta[(1, good.seq)], rtol=0, atol=1e-12)
    # a bad one is refused by restore_own as well, changing nothing
    restarted = Fusion(1, ThreatMap(PARAMS, prior=PRIOR), first_seq=1000)
    kept = snapshot(restarted.threat_map, restarted)
    with pytest.raises(ValueError):
        restarted.restore_own(bad)
    assert_unchanged(restarted.threat_map, restarted, kept)


def test_a_non_integer_position_is_refused_and_changes_nothing():
    m = ThreatMap(PARAMS, prior=PRIOR)
    f = Fusion(0, m)
    good = phase(1, 0, batch(0, (1, 2), 3))
    bad = phase(1, 0, dataclasses.replace(good.batches[0], position=(1.5, 2)))
    before = snapshot(m, f)
    with pytest.raises(ValueError):
        f.receive(bad)
    assert_unchanged(m, f, before)
    assert f.receive(good)
    np.testing.assert_allclose(m.logodds, before[0] + dense(good.batches[0]), rtol=0, atol=1e-12)


def test_a_batch_repeated_in_one_copy_is_restored_once():
    again = batch(0, (5, 5), 3, [(6, 5)])
    once, twice = ThreatMap(PARAMS), ThreatMap(PARAMS)
    Fusion(0, once, first_seq=100).restore_own(phase(0, 0, again, keyframe=True))
    restarted = Fusion(0, twice, first_seq=100)
    try:
        restarted.restore_own(phase(0, 0, again, again, keyframe=True))
    except ValueError:
        pass  # refusing the malformed copy is fine too
    else:
        np.testing.assert_array_equal(twice.own, once.own)
        assert [b.seq for b in restarted.log] == [0]
