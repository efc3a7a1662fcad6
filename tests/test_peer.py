"""One drone's message rules (comms.wire.peer.DronePeer), bytes in and bytes out, whatever carries them."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from comms.wire.bus import CommModel
from comms.wire.codec import HEADER_SIZE, TAG_SIZE, decode
from comms.wire.message import Kind, Message, Phase
from comms.wire.peer import DronePeer, Outgoing, intent_scans
from envs.policies import rollout
from envs.threat_search import ThreatSearchEnv
from swarm.fusion import centralised_logodds, same_batch
from swarm.params import SearchParams
from swarm.sensor import ScanReport, Sensor
from swarm.threatmap import ThreatMap

PARAMS = SearchParams(b=40)  # a = 3
B = PARAMS.b
SENSOR = Sensor(PARAMS)
TARGET = (25, 13)
MISSION = 7
KEY = bytes(range(32))
NO_CELLS = np.zeros((0, 2), dtype=np.int64)


def peer(i: int, params: SearchParams = PARAMS, **kwargs) -> DronePeer:
    kwargs.setdefault("mission", MISSION)
    return DronePeer(params, i, **kwargs)


def phase_size(k: int, key: bool = False) -> int:
    """A PHASE on the wire: a 30-byte header, x, y, scans (3 u16), 4 bytes per detection, a 16-byte tag."""
    return 30 + 6 + 4 * k + (16 if key else 0)


def cells(*xy: tuple[int, int]) -> np.ndarray:
    return np.asarray(xy, dtype=np.int64).reshape(-1, 2)


def scan(p: DronePeer, rng: np.random.Generator, now: float, cell: tuple[int, int], n: int) -> tuple[float, list]:
    """``n`` scans of ``p`` at ``cell`` from ``now``, integrated and noted; the new time and the messages."""
    report = SENSOR.sample(rng, cell, TARGET, n)
    done, _ = p.threat_map.integrate(cell, n, report)
    now += done * PARAMS.tau0
    return now, p.scanned(now, cell, done, report.cells[report.scan < done])


def read(out: Outgoing, params: SearchParams = PARAMS, key: bytes | None = None) -> Message:
    return decode(out.data, b=params.b, params=params.fingerprint(), key=key)


def deliver(outs: list[Outgoing], *receivers: DronePeer) -> None:
    for out in outs:
        for receiver in receivers:
            receiver.hear(out.data)


def test_header_size_is_30_bytes():
    assert HEADER_SIZE == 30 and TAG_SIZE == 16


# --- sending ----------------------------------------------------------------------------------------


def test_scans_at_one_cell_go_out_when_the_drone_leaves():
    p = peer(0)
    assert p.period == math.inf  # by default: only on leaving
    assert p.leaving(0.0) == [] and p.flush(0.0) == []
    assert p.scanned(1.0, (5, 5), 1, cells((5, 6))) == []
    assert p.scanned(3.0, (5, 5), 2, NO_CELLS) == []
    assert p.scanned(4.0, (5, 5), 1, cells((7, 5), (5, 6))) == []
    assert p.fusion.pending() == ((5, 5), 4, 1.0, 3)
    (out,) = p.leaving(4.0)
    assert (out.channel, out.kind) == ("evidence", Kind.PHASE)
    assert len(out.data) == phase_size(3)
    message = read(out)
    assert (message.kind, message.origin, message.sender, message.seq, message.time) == (Kind.PHASE, 0, 0, 0, 4.0)
    assert message.mission == MISSION and message.params == PARAMS.fingerprint()
    (sent,) = message.batches
    assert (sent.position, sent.scans) == ((5, 5), 4)
    np.testing.assert_array_equal(sent.detections, [[5, 6], [5, 6], [7, 5]])
    assert p.leaving(5.0) == []  # nothing pending any more
    # scans at another cell close the pending batch first
    assert p.scanned(6.0, (8, 8), 1, NO_CELLS) == []
    (moved,) = p.scanned(7.0, (9, 9), 2, NO_CELLS)
    assert read(moved).batches[0].position == (8, 8) and p.fusion.pending()[:3] == ((9, 9), 2, 7.0)


def test_a_finite_period_sends_once_the_oldest_pending_scan_is_that_old():
    p = peer(0, period=5.0)
    sent_at = []
    for t in range(1, 15):
        for out in p.scanned(float(t), (5, 5), 1, NO_CELLS):
            message = read(out)
            sent_at.append((t, message.batches[0].scans))
    # the first scan ends at t = 1: at t = 6 it is 5 old; the next batch starts at t = 7
    assert sent_at == [(6, 6), (12, 6)]
    assert p.fusion.pending() == ((5, 5), 2, 13.0, 0)
    every = peer(1, period=0.0)
    assert [len(every.scanned(float(t), (5, 5), 1, NO_CELLS)) for t in range(3)] == [1, 1, 1]


@pytest.mark.parametrize("period", [-1.0, math.nan, "5"])
def test_period_must_be_non_negative(period):
    with pytest.raises(ValueError, match="period"):
        peer(0, period=period)


@pytest.mark.parametrize("key", [None, KEY], ids=["plain", "keyed"])
@pytest.mark.parametrize("k", [0, 1, 5])
def test_the_size_of_evidence_messages(key, k):
    p = peer(0, key=key, keyframe_every=3)
    detections = cells(*[(1, j) for j in range(k)])
    p.scanned(1.0, (2, 2), 4, detections)
    (out,) = p.leaving(1.0)
    assert out.kind is Kind.PHASE and len(out.data) == phase_size(k, key is not None)
    p.scanned(2.0, (3, 3), 1, NO_CELLS)
    assert len(p.leaving(2.0)[0].data) == phase_size(0, key is not None)
    p.scanned(3.0, (4, 4), 2, cells((4, 5)))
    (log,) = p.leaving(3.0)  # the 3rd: the log, a count (u16), then per batch seq (u64), x, y, scans, k (4 u16)
    assert log.kind is Kind.LOG and len(read(log, key=key).batches) == 3
    assert len(log.data) == 30 + 2 + (16 + 4 * k) + 16 + (16 + 4) + (16 if key else 0)
    intent = p.intent(3.0, (9, 9))
    assert (intent.channel, intent.kind, len(intent.data)) == ("intent", Kind.INTENT, 30 + 6 + (16 if key else 0))
    pose = p.pose(3.0, (4, 4), Phase.SCAN)
    assert (pose.channel, pose.kind, len(pose.data)) == ("pose", Kind.POSE, 30 + 5 + (16 if key else 0))


# --- receiving ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("n", "keyframe_every"), [(2, 20), (3, 3)])
def test_peers_exchanging_their_bytes_reach_the_centralised_map(n, keyframe_every):
    rng = np.random.default_rng(21)
    peers = [peer(i, threat_map=ThreatMap(PARAMS), keyframe_every=keyframe_every, key=KEY) for i in range(n)]
    rngs = [np.random.default_rng([21, i]) for i in range(n)]
    now = 0.0
    kinds = set()
    for _ in range(6):
        outs: list[list[Outgoing]] = [[] for _ in peers]
        for i, p in enumerate(peers):
            if rng.random() < 0.5:
                cell = tuple(int(v) for v in np.clip(np.add(TARGET, rng.integers(-3, 4, size=2)), 0, B - 1))
            else:
                cell = (int(rng.integers(B)), int(rng.integers(B)))
            for _ in range(int(rng.integers(1, 3))):
                now, made = scan(p, rngs[i], now, cell, int(rng.integers(1, 12)))
                outs[i] += made
            outs[i] += p.leaving(now)
            kinds |= {out.kind for out in outs[i]}
        for i, made in enumerate(outs):
            deliver(made, *(q for j, q in enumerate(peers) if j != i))
        central = centralised_logodds(np.zeros((B, B)), [p.threat_map.own for p in peers])
        for p in peers:
            assert p.held == n - 1
            changed, relays = p.take_in(now + PARAMS.tau0)
            assert changed and relays == [] and p.held == 0
            np.testing.assert_allclose(p.threat_map.logodds, central, rtol=0, atol=1e-9)
            assert p.decoder.total_rejected == 0
    assert float(central.max()) > 1.0  # the maps moved: the agreement is not between untouched maps
    assert kinds == ({Kind.PHASE, Kind.LOG} if keyframe_every == 3 else {Kind.PHASE})


def test_take_in_holds_messages_from_the_future():
    a, b, c = peer(0), peer(1), peer(2)
    rng = np.random.default_rng(3)
    t, _ = scan(a, rng, 0.0, (10, 10), 3)
    first = a.leaving(t)
    t, _ = scan(a, rng, 7.0, (12, 10), 3)
    second = a.leaving(t)
    assert (read(first[0]).time, read(second[0]).time) == (3.0, 10.0)
    deliver(second + first, b, c)
    assert b.held == 2
    before = b.threat_map.logodds.copy()
    assert b.take_in(2.9) == (False, [])
    assert b.take_in(3.0) == (False, [])  # made at 3: taken in strictly after
    assert b.held == 2
    np.testing.assert_array_equal(b.threat_map.logodds, before)
    assert b.take_in(3.5) == (True, [])
    assert b.held == 1 and b.fusion.holds(0, 0) and not b.fusion.holds(0, 1)
    assert b.take_in(10.0) == (False, []) and b.held == 1
    assert b.take_in(10.5) == (True, []) and b.held == 0
    np.testing.assert_allclose(b.threat_map.logodds, a.threat_map.own, rtol=0, atol=1e-12)

    # heard newest first, taken in oldest first
    order = []
    receive = c.fusion.receive

    def recording(update):
        order.append((update.seq, update.time))
        return receive(update)

    c.fusion.receive = recording  # type: ignore[method-assign]
    assert c.take_in(100.0) == (True, [])
    assert order == [(0, 3.0), (1, 10.0)]


def test_messages_made_at_one_time_are_taken_in_by_origin_whatever_the_arrival():
    senders = [peer(i) for i in (3, 1, 2)]
    receiver = peer(0)
    order = []
    receive = receiver.fusion.receive

    def recording(update):
        order.append(update.origin)
        return receive(update)

    receiver.fusion.receive = recording  # type: ignore[method-assign]
    for s in senders:
        s.scanned(4.0, (s.id, s.id), 2, NO_CELLS)
        deliver(s.leaving(4.0), receiver)
    assert receiver.held == 3
    assert receiver.take_in(5.0) == (True, [])
    assert order == [1, 2, 3]


def test_the_newest_intent_of_each_drone_is_kept():
    a, b, c = peer(0), peer(1), peer(2)
    assert b.announced() == ()
    older = a.intent(1.0, (5, 5))
    newer = a.intent(2.0, (6, 6))
    assert read(newer).seq == read(older).seq + 1
    deliver([newer, older], b)
    b.take_in(2.5)
    scans = intent_scans(PARAMS)
    assert b.announced() == (((6, 6), scans),)
    assert b.intents[0] == (read(newer).seq, (6, 6), scans)
    deliver([c.intent(2.5, (1, 2))], b)
    deliver([a.intent(3.0, (7, 7))], b)
    deliver([older], b)  # an old copy again, arriving last
    b.take_in(5.0)
    assert b.announced() == (((7, 7), scans), ((1, 2), scans))  # by origin
    deliver([older, newer], b)  # old copies, taken in after the newest
    b.take_in(6.0)
    assert b.announced() == (((7, 7), scans), ((1, 2), scans))
    # a drone's own intent, relayed back, is not an announcement of another drone
    deliver([b.intent(6.0, (3, 3))], b)
    b.take_in(7.0)
    assert 1 not in b.intents and len(b.announced()) == 2


def test_intent_scans_are_one_diffusion_phase():
    assert intent_scans(PARAMS) == max(1, round(PARAMS.n)) == 11  # n = 11.15 on a 40-cell grid at a = 3
    few = PARAMS.with_(p_star=0.9)
    assert few.n < 0.5 and intent_scans(few) == 1


def test_poses_are_heard_but_not_held():
    a, b = peer(0), peer(1)
    message = b.hear(a.pose(1.0, (4, 4), Phase.FLY).data)
    assert message is not None and message.kind is Kind.POSE and message.value == Phase.FLY
    assert b.held == 0 and b.take_in(2.0) == (False, [])


# --- what is rejected ------------------------------------------------------------------------------


def test_a_keyed_peer_rejects_untagged_and_wrongly_tagged_bytes():
    rng = np.random.default_rng(4)
    senders = {"plain": peer(0), "other key": peer(0, key=b"\xff" * 32), "key": peer(0, key=KEY)}
    outs = {}
    for name, p in senders.items():
        t, _ = scan(p, np.random.default_rng(4), 0.0, (20, 20), 5)
        outs[name] = p.leaving(t)[0].data
    # the same message, tagged or not: only the flags byte and the tag differ
    assert outs["key"][1] == 1 and outs["plain"][1] == 0
    assert outs["plain"][:1] + outs["plain"][2:] == outs["key"][:1] + outs["key"][2:-TAG_SIZE]
    tampered = bytearray(outs["key"])
    tampered[HEADER_SIZE] ^= 1  # the batch's x
    receiver = peer(1, key=KEY, threat_map=ThreatMap(PARAMS, prior=rng.normal(size=(B, B))))
    before = receiver.threat_map.logodds.copy()
    for data in (outs["plain"], outs["other key"], bytes(tampered), outs["key"][:-1]):  # the last: a cut tag
        assert receiver.hear(data) is None
    assert dict(receiver.decoder.rejected) == {"untagged": 1, "bad_tag": 3}
    assert receiver.held == 0 and receiver.take_in(math.inf) == (False, [])
    np.testing.assert_array_equal(receiver.threat_map.logodds, before)
    assert receiver.decoder.accepted == 0
    assert receiver.hear(outs["key"]) is not None and receiver.take_in(6.0)[0]
    assert receiver.decoder.accepted == 1
    # and one without a key rejects tagged bytes
    plain = peer(2)
    assert plain.hear(outs["key"]) is None and plain.decoder.rejected["bad_flags"] == 1


def test_a_peer_with_other_parameters_rejects_the_messages():
    rng = np.random.default_rng(5)
    other = peer(0, params=PARAMS.with_(a=4.0))
    assert other.fingerprint != PARAMS.fingerprint()
    report = Sensor(other.params).sample(rng, (20, 20), TARGET, 4)
    other.threat_map.integrate((20, 20), 4, report)
    outs = other.scanned(4.0, (20, 20), 4, report.cells) + other.leaving(4.0) + [other.intent(4.0, (1, 1))]
    receiver = peer(1)
    before = receiver.threat_map.logodds.copy()
    deliver(outs, receiver)
    assert receiver.decoder.rejected["params_mismatch"] == 2 and receiver.decoder.accepted == 0
    assert receiver.held == 0 and receiver.take_in(10.0) == (False, [])
    np.testing.assert_array_equal(receiver.threat_map.logodds, before)
    assert receiver.announced() == ()


def test_messages_of_another_mission_are_dropped_and_counted():
    rng = np.random.default_rng(6)
    stranger = peer(0, mission=MISSION + 1)
    t, _ = scan(stranger, rng, 0.0, (20, 20), 4)
    outs = [*stranger.leaving(t), stranger.intent(t, (2, 2))]
    receiver = peer(1)
    before = receiver.threat_map.logodds.copy()
    deliver(outs, receiver)
    assert receiver.other_mission == 2 and receiver.decoder.accepted == 2  # valid, but not ours
    assert receiver.held == 0 and receiver.take_in(10.0) == (False, [])
    np.testing.assert_array_equal(receiver.threat_map.logodds, before)
    assert receiver.announced() == ()


# --- relaying ---------------------------------------------------------------------------------------


def test_a_relaying_peer_forwards_evidence_once_in_its_own_name():
    rng = np.random.default_rng(7)
    a, relay, quiet, far = peer(0, keyframe_every=2), peer(1, relay=True), peer(2), peer(3)
    t, _ = scan(a, rng, 0.0, (24, 12), 6)
    (out,) = a.leaving(t)
    relay.hear(out.data)
    t += PARAMS.tau0
    changed, relays = relay.take_in(t)
    assert changed
    (forward,) = relays
    assert (forward.channel, forward.kind) == ("evidence", Kind.PHASE)
    original, copy = read(out), read(forward)
    assert (copy.sender, copy.origin, copy.seq, copy.time) == (1, 0, original.seq, original.time)
    assert same_batch(copy.batches[0], original.batches[0])
    # the bytes are the origin's but for the sender field (u16 at offset 10)
    assert forward.data[:10] == out.data[:10] and forward.data[12:] == out.data[12:]
    assert struct.unpack_from("<H", forward.data, 10) == (1,)
    # a second copy is not forwarded again, and a peer without relay forwards nothing
    relay.hear(out.data)
    assert relay.take_in(t) == (False, [])
    quiet.hear(out.data)
    assert quiet.take_in(t) == (True, [])
    # the forwarded copy brings the evidence to a drone out of the origin's reach
    far.hear(forward.data)
    assert far.take_in(t) == (True, [])
    np.testing.assert_allclose(far.threat_map.logodds, a.threat_map.own, rtol=0, atol=1e-12)
    # the origin hears its own evidence back and ignores it
    before = a.threat_map.logodds.copy()
    assert a.hear(forward.data) is not None and a.held == 0
    np.testing.assert_array_equal(a.threat_map.logodds, before)
    # a LOG is forwarded as a LOG
    t, _ = scan(a, rng, t, (25, 12), 3)
    (log,) = a.leaving(t)
    assert log.kind is Kind.LOG
    relay.hear(log.data)
    changed, relays = relay.take_in(t + PARAMS.tau0)
    assert changed and [r.kind for r in relays] == [Kind.LOG] and read(relays[0]).sender == 1


# --- deciding, restarting -----------------------------------------------------------------------------


def test_should_declare_at_the_stop_log_odds():
    stop = PARAMS.stop_logodds
    assert stop == pytest.approx(math.log(999.0))
    below, at = np.zeros((B, B)), np.zeros((B, B))
    below[3, 4] = np.nextafter(stop, -math.inf)
    at[3, 4] = stop
    assert not peer(0, threat_map=ThreatMap(PARAMS, prior=below)).should_declare()
    assert peer(0, threat_map=ThreatMap(PARAMS, prior=at)).should_declare()
    # on another drone's evidence: a detection at r = 2 in every scan crosses after 3 scans (a = 3)
    a, b = peer(0), peer(1)
    rep_cells = np.array([[20, 22]] * 10)
    done, stopped = a.threat_map.integrate((20, 20), 10, ScanReport(np.arange(10), rep_cells), stop)
    assert (done, stopped) == (3, True) and a.should_declare()
    a.scanned(float(done), (20, 20), done, rep_cells[:done])
    deliver(a.leaving(float(done)), b)
    assert not b.should_declare()
    b.take_in(float(done))
    assert not b.should_declare()  # made at `done`: taken in at b's next point
    b.take_in(float(done) + PARAMS.tau0)
    assert b.should_declare()


def test_a_restarted_peer_takes_back_its_evidence_from_a_holder():
    rng = np.random.default_rng(8)
    a, holder = peer(0), peer(1)
    assert a.keyframe(0.0) is None and holder.copy_of(0, 0.0) is None
    t = 0.0
    for cell in [(5, 5), (24, 12), (30, 30)]:
        t, _ = scan(a, rng, t, cell, 4)
        deliver(a.leaving(t), holder)
    holder.take_in(t + PARAMS.tau0)
    log = a.keyframe(t)
    assert log is not None and read(Outgoing("evidence", log, Kind.LOG)).kind is Kind.LOG
    copy = holder.copy_of(0, t)
    assert copy is not None
    restarted = peer(0, first_seq=10**6)
    message = restarted.hear(copy)
    assert message is not None and message.origin == 0 and message.sender == 1 and message.kind is Kind.LOG
    assert restarted.held == 0  # its own origin: not applied as another drone's
    restarted.fusion.restore_own(message.update())
    np.testing.assert_allclose(restarted.threat_map.own, a.threat_map.own, rtol=0, atol=1e-12)
    # its next messages are numbered above the old run's; the holder applies only the new batch
    t, _ = scan(restarted, rng, t, (6, 6), 2)
    (out,) = restarted.leaving(t)
    assert read(out).seq == 10**6
    deliver([out], holder)
    assert holder.take_in(t + PARAMS.tau0) == (True, []) and holder.fusion.batches_of(0) == 4


# --- the environment's drones are peers ----------------------------------------------------------------


def test_the_env_drives_one_peer_per_drone():
    env = ThreatSearchEnv(n_drones=3, comm=CommModel())
    result = rollout(env, seed=3)
    assert result.declared
    mission = env.mission
    assert mission is not None and len(env.peers) == 3
    for i, (p, drone) in enumerate(zip(env.peers, mission.drones)):
        assert p.id == i and p.mission == env.mission_id
        assert p.threat_map is drone.threat_map
        assert p.fusion.sent > 0 and p.fusion.received > 0
    owns = [d.threat_map.own for d in mission.drones]
    central = centralised_logodds(mission.drones[0].threat_map.prior, owns)
    now = mission.time
    outs = [p.leaving(now) for p in env.peers]
    assert any(outs)  # the team stopped mid-phase: something was still pending
    for i, made in enumerate(outs):
        deliver(made, *(q for j, q in enumerate(env.peers) if j != i))
    for p in env.peers:
        p.take_in(math.inf)
        assert p.held == 0
        np.testing.assert_allclose(p.threat_map.logodds, central, rtol=0, atol=1e-9)
