"""Benchmark of the wire: message sizes in seeded missions, fusion's exactness, and evidence latency.

    python benchmarks/bench_wire.py                        # human-readable
    python benchmarks/bench_wire.py --json                 # one JSON object
    python benchmarks/bench_wire.py --seeds 5 --messages 2000 --interval 0.001

1. ``sizes``: ``--seeds`` seeded missions of 4 and 8 drones (``--drones``) through ``ThreatSearchEnv``
   (random targets) with full fusion (``CommModel()``: every drone hears every other; a drone's scans at one cell go out
   as one PHASE message when it leaves the cell; every 20th evidence message is its whole LOG) and
   intents, run by the team policy as ``swarm-search scaling`` runs it. Every broadcast is recorded as
   the bytes the in-process bus carries and encoded again with a 32-byte mission key, so that the sizes
   include the 16-byte tag a keyed mission adds; the untagged totals are checked against the bus's
   counters. Per kind: messages, mean and max bytes, messages and bytes per drone per unit of simulated
   time. ``phase_message_bytes_mean`` / ``_max`` are the tagged PHASE messages' sizes, and
   ``evidence_bytes_per_phase`` every evidence byte (PHASE and LOG) over the sensing phases made (the
   batches in the drones' logs). ``keyframe_bytes_mean`` is the mean size of a drone's whole LOG at the
   end of its mission (tagged): the largest keyframe of the mission, and what a late joiner is served.
   ``v1_equivalent_bytes_mean`` is what the version-1 wire would have
   sent for the same phases: a 44-byte header, 12 bytes per map cell the phase changed, a 32-byte tag.
   ``signed_phase_message_bytes_mean`` is the same PHASE messages signed by their sender (a mission with
   identities, ``comms/wire/identity.py``: a 64-byte Ed25519 signature instead of the tag), and ``links`` what
   a PHASE costs on the ``acoustic`` and ``lora`` presets (``comms/wire/bus.py``), tagged and signed: its frames,
   its seconds on air, and on LoRa the seconds its 1 % duty cycle then keeps the radio silent (air / duty).
2. ``fusion_max_abs_error``: at the end of each mission every drone's pending scans are flushed and
   every message delivered to every drone; the largest difference between a drone's map and the
   centralised one (prior plus every drone's own evidence), over drones and missions.
3. ``latency``: two OS processes on loopback over Zenoh (peers, ``tcp/127.0.0.1``, multicast scouting
   off). Process A (this one) puts ``--messages`` tagged PHASE messages taken from a recorded mission,
   one every ``--interval`` seconds, stamping each (its ``time`` field) before encoding it; process B
   drains its :class:`~comms.net.zenoh_bus.ZenohBus` in a busy loop, checks and decodes each with a keyed
   :class:`~comms.wire.codec.Decoder`, fuses it into a :class:`~swarm.fusion.Fusion`, and replies with a tagged
   POSE of the same seq. CLOCK_MONOTONIC is one clock for all processes of a Linux machine, so B measures
   the one-way times itself: ``a_to_b_received`` (encode + tag + put + Zenoh + drain) and
   ``a_to_b_fused`` (the same plus tag check, decode and fusion: the evidence latency); A measures
   ``rtt_half``. Reported in microseconds: p50, p99, max. ``throughput``: the same messages back to
   back, messages/s from the first put to the reply to the last. Both processes busy-poll by default
   (``--poll-sleep 0``). Load on the machine (its 1-minute load average is reported) stretches the tails.

The wall time of missions as processes against the env is ``benchmarks/bench_launch.py``'s.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import secrets
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from comms.net.zenoh_bus import ZenohBus, make_config
from comms.processes.launch import free_ports
from comms.wire.bus import LINKS, CommModel
from comms.wire.codec import TAG_SIZE, Decoder, decode, encode
from comms.wire.identity import SIGNATURE_SIZE, issue
from comms.wire.message import Kind, Message, Phase
from envs import ThreatSearchEnv, rollout
from swarm import SearchParams
from swarm.fusion import Fusion, centralised_logodds
from swarm.policies import team_policy_kwargs
from swarm.scanmodel import scan_model
from swarm.threatmap import ThreatMap, scan_evidence

PARAMS = SearchParams()
FINGERPRINT = PARAMS.fingerprint()
V1_HEADER, V1_CELL, V1_TAG = 44, 12, 32
"""Sizes of the version-1 wire (cell values on the wire), for the comparison."""


def clock() -> float:
    """CLOCK_MONOTONIC in seconds: the same clock in every process of the machine."""
    return time.clock_gettime(time.CLOCK_MONOTONIC)


# --- 1. sizes and 2. exactness ----------------------------------------------------------------------


class RecordingEnv(ThreatSearchEnv):
    """``ThreatSearchEnv`` that keeps every broadcast's bytes: ``(sender, time, data)`` in :attr:`sent`."""

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        out = super().reset(seed=seed, options=options)
        self.sent: list[tuple[int, float, bytes]] = []
        broadcast = self.bus.broadcast

        def recording(sender: int, data: bytes, now: float, positions: list[tuple[int, int]], R0: float = 1.0) -> Any:
            self.sent.append((sender, now, data))
            return broadcast(sender, data, now, positions, R0)

        self.bus.broadcast = recording  # type: ignore[method-assign]
        return out


def _stats(sizes: list[int], n_drones: int, sim_time: float) -> dict[str, float]:
    return {
        "messages": len(sizes),
        "mean_bytes": statistics.mean(sizes) if sizes else 0.0,
        "max_bytes": max(sizes, default=0),
        "messages_per_drone_second": len(sizes) / (n_drones * sim_time),
        "bytes_per_drone_second": sum(sizes) / (n_drones * sim_time),
    }


def _v1_bytes(message: Message) -> int:
    """The version-1 size of a PHASE's evidence: the map cells its batch changes, 12 bytes each."""
    (batch,) = message.batches
    evidence = scan_evidence(scan_model(PARAMS), batch.position, batch.scans, batch.detections)
    changed = int(np.count_nonzero(evidence.window)) + len(evidence.far_cells)
    return V1_HEADER + V1_CELL * changed + V1_TAG


def _fused_error(env: RecordingEnv) -> float:
    """Flush every drone, deliver everything to everyone; the largest |fused - centralised| over the drones."""
    peers = env.peers
    now = env.mission.time
    for i, peer in enumerate(peers):
        for outgoing in peer.flush(now):
            for j, other in enumerate(peers):
                if j != i:
                    other.hear(outgoing.data)
        for _, _, data in env.sent:
            peer.hear(data)
    for peer in peers:
        peer.take_in(float("inf"))
    drones = env.mission.drones
    central = centralised_logodds(drones[0].threat_map.prior, [d.threat_map.own for d in drones])
    return max(float(np.max(np.abs(d.threat_map.logodds - central))) for d in drones)


def missions(n_drones: int, seeds: int, key: bytes) -> dict[str, Any]:
    """Tagged message sizes, phases made and fusion's error over ``seeds`` seeded missions."""
    env = RecordingEnv(n_drones=n_drones, params=PARAMS, comm=CommModel(), intents=True)
    by_kind: dict[str, list[int]] = {kind.name.lower(): [] for kind in Kind}
    v1: list[int] = []
    sim_time = 0.0
    phases = 0
    error = 0.0
    final_logs: list[int] = []
    pool: list[Message] = []
    signed: list[int] = []
    _, _, team = issue(n_drones)
    for seed in range(seeds):
        rollout(env, seed=seed, **team_policy_kwargs(PARAMS))
        sim_time += env.mission.time
        if sum(len(data) for _, _, data in env.sent) != sum(c.bytes_sent for c in env.bus.counters):
            raise RuntimeError("the recorded broadcasts and the bus's counters disagree")
        for _, _, data in env.sent:
            message = decode(data, b=PARAMS.b, params=FINGERPRINT)
            by_kind[message.kind.name.lower()].append(len(encode(message, key)))
            if message.kind is Kind.PHASE:
                signed.append(len(encode(message, key, team[message.sender])))
                v1.append(_v1_bytes(message))
                pool.append(message)
        error = max(error, _fused_error(env))
        phases += sum(len(peer.fusion.log) for peer in env.peers)
        final_logs += [len(data) for data in (peer.keyframe(env.mission.time) for peer in env.peers) if data]
    evidence = by_kind["phase"] + by_kind["log"]
    return {
        "drones": n_drones,
        "seeds": seeds,
        "sim_time": sim_time,
        "phases": phases,
        **{kind: _stats(s, n_drones, sim_time) for kind, s in by_kind.items() if s},
        "evidence_bytes_per_phase": sum(evidence) / max(phases, 1),
        "v1_equivalent_bytes_mean": statistics.mean(v1) if v1 else 0.0,
        "signed_phase_sizes": signed,
        "phase_sizes": by_kind["phase"],
        "final_log_bytes_mean": statistics.mean(final_logs) + TAG_SIZE if final_logs else 0.0,
        "fusion_max_abs_error": error,
        "_pool": pool,
    }


# --- 3. latency --------------------------------------------------------------------------------------


def _config(listen: int, connect: int | None = None) -> zenoh.Config:
    return make_config(
        listen=[f"tcp/127.0.0.1:{listen}"],
        connect=[] if connect is None else [f"tcp/127.0.0.1:{connect}"],
        multicast_scouting=False,
    )


@contextlib.contextmanager
def _bus(mission: int, drone: int, channel: str, connect: int | None = None) -> Iterator[tuple[ZenohBus, int]]:
    """An entered bus on a fresh port (retried if another process takes the port first)."""
    for _ in range(5):
        (port,) = free_ports(1)
        bus = ZenohBus(_config(port, connect), mission, drone, channels=(channel,), queue=16384)
        try:
            bus.__enter__()
        except zenoh.ZError as error:
            if "Address already in use" in str(error):
                continue
            raise
        try:
            yield bus, port
        finally:
            bus.__exit__(None, None, None)
        return
    raise RuntimeError("no free port in 5 tries")


def _pose(mission: int, seq: int, stamp: float) -> Message:
    return Message.pose(
        mission=mission, params=FINGERPRINT, origin=1, seq=seq, time=stamp, b=PARAMS.b, cell=(0, 0), phase=Phase.SCAN
    )


def echo(args: argparse.Namespace) -> None:
    """Process B: check, decode, fuse and answer every evidence message until A's bus goes away."""
    key = bytes.fromhex(args.key)
    decoder = Decoder(PARAMS.b, params=FINGERPRINT, key=key)
    fusion = Fusion(1, ThreatMap(PARAMS))
    busy = 0.0
    one_way: dict[int, tuple[float, float]] = {}
    with _bus(args.mission, 1, "evidence", connect=args.connect) as (bus, _):
        deadline = clock() + args.child_timeout
        seen = False
        while clock() < deadline:
            items = bus.drain()
            received = clock()
            for _, _, data in items:
                start = clock()
                message = decoder.decode(data)
                if message is None or message.kind not in (Kind.PHASE, Kind.LOG):
                    continue
                fusion.receive(message.update())
                fused = clock()
                busy += fused - start
                one_way[message.seq] = (received - message.time, fused - message.time)
                bus.publish("pose", encode(_pose(args.mission, message.seq, fused), key))
            if items:
                continue
            if args.poll_sleep:
                time.sleep(args.poll_sleep)
            peers = bus.peers()
            if 0 in peers:
                seen = True
            elif seen:
                break
    print(
        json.dumps(
            {
                "accepted": decoder.accepted,
                "rejected": decoder.total_rejected,
                "fused": fusion.received,
                "applied": fusion.applied,
                "decode_and_fuse_seconds_total": busy,
                "one_way": {str(seq): times for seq, times in one_way.items()},
            }
        )
    )


def _percentiles(values: list[float]) -> dict[str, float]:
    us = np.asarray(values) * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
    }


class _Link:
    """Process A's side: puts evidence, collects the replies."""

    def __init__(self, bus: ZenohBus, mission: int, key: bytes, poll_sleep: float) -> None:
        self.bus, self.mission, self.key, self.poll_sleep = bus, mission, key, poll_sleep
        self.decoder = Decoder(PARAMS.b, params=FINGERPRINT, key=key)
        self.seq = 0
        self.sent: dict[int, float] = {}
        self.sizes: dict[int, int] = {}
        self.replies: dict[int, float] = {}
        """seq -> A's drain time of the reply."""

    def poll(self) -> None:
        items = self.bus.drain()
        if not items and self.poll_sleep:
            time.sleep(self.poll_sleep)
        for _, _, data in items:
            back = clock()
            reply = self.decoder.decode(data)
            if reply is not None and reply.kind is Kind.POSE:
                self.replies[reply.seq] = back

    def put(self, message: Message) -> int:
        """Put ``message``'s batch with the next seq and the time stamp now; its seq."""
        seq, self.seq = self.seq, self.seq + 1
        (batch,) = message.batches
        renumbered = type(batch)(seq, batch.position, batch.scans, batch.detections)
        stamp = clock()
        out = Message(Kind.PHASE, self.mission, FINGERPRINT, 0, 0, seq, stamp, PARAMS.b, (renumbered,))
        data = encode(out, self.key)
        self.bus.publish("evidence", data)
        self.sent[seq] = stamp
        self.sizes[seq] = len(data)
        return seq

    def wait(self, seqs: list[int], timeout: float) -> None:
        deadline = clock() + timeout
        while not all(s in self.replies for s in seqs) and clock() < deadline:
            self.poll()

    def series(self, pool: list[Message], n: int, interval: float) -> list[int]:
        """``n`` messages of ``pool`` (cyclically), one every ``interval`` seconds; their seqs."""
        seqs = []
        start = clock()
        for i in range(n):
            target = start + i * interval
            while clock() < target:
                self.poll()
            seqs.append(self.put(pool[i % len(pool)]))
        self.wait(seqs, timeout=10.0)
        if not any(s in self.replies for s in seqs):
            raise RuntimeError("no replies: process B did not answer")
        return seqs

    def throughput(self, pool: list[Message], n: int) -> dict[str, Any]:
        start = clock()
        seqs = [self.put(pool[i % len(pool)]) for i in range(n)]
        put = clock() - start
        self.wait(seqs, timeout=30.0)
        if seqs[-1] not in self.replies:
            raise RuntimeError("the last message of the throughput run got no reply")
        elapsed = self.replies[seqs[-1]] - start
        return {
            "messages": n,
            "replied": sum(s in self.replies for s in seqs),
            "messages_per_second": n / elapsed,
            "put_messages_per_second": n / put,
        }


def latency(pool: list[Message], args: argparse.Namespace) -> dict[str, Any]:
    """Process A's and B's measurements, B started here (and always stopped)."""
    key = secrets.token_bytes(32)
    mission = secrets.randbelow(2**32)
    child: subprocess.Popen[str] | None = None
    try:
        with _bus(mission, 0, "pose") as (bus, port):
            command = [sys.executable, str(Path(__file__).resolve()), "--echo", "--mission", str(mission)]
            command += ["--connect", str(port), "--key", key.hex(), "--timeout", str(args.child_timeout)]
            command += ["--poll-sleep", str(args.poll_sleep)]
            child = subprocess.Popen(command, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
            link = _Link(bus, mission, key, args.poll_sleep)
            deadline = clock() + 10.0
            while bus.peers() != {1}:
                if clock() > deadline or child.poll() is not None:
                    raise RuntimeError("process B did not come up")
                time.sleep(0.01)
            # until the first reply: the subscriptions have matched and both sides are warm
            warm: list[int] = []
            while not any(s in link.replies for s in warm):
                if clock() > deadline:
                    raise RuntimeError("process B does not answer")
                warm.append(link.put(pool[len(warm) % len(pool)]))
                link.wait(warm, timeout=0.05)
            link.series(pool, 200, args.interval)  # warm-up, not reported
            timed = link.series(pool, args.messages, args.interval)
            throughput = link.throughput(pool, args.messages)
        # A's bus is closed: its liveliness token is gone, B sees it, prints its counts and exits
        stdout, _ = child.communicate(timeout=10)
    finally:
        if child is not None and child.poll() is None:
            child.kill()
            child.wait()
    b = json.loads(stdout.strip().splitlines()[-1]) if stdout.strip() else {}
    one_way = {int(seq): times for seq, times in b.pop("one_way", {}).items()}
    done = [s for s in timed if s in link.replies and s in one_way]
    if not done:
        raise RuntimeError("process B reported no timed message")
    return {
        "sent": len(timed),
        "replied": len(done),
        "interval_s": args.interval,
        "bytes_mean": statistics.mean(link.sizes[s] for s in timed),
        "rtt_half": _percentiles([(link.replies[s] - link.sent[s]) / 2 for s in done]),
        "a_to_b_received": _percentiles([one_way[s][0] for s in done]),
        "a_to_b_fused": _percentiles([one_way[s][1] for s in done]),
        "throughput": throughput,
        "poll_sleep_s": args.poll_sleep,
        "process_b": b,
    }


# --- main --------------------------------------------------------------------------------------------


def on_links(tagged: list[int], signed: list[int]) -> dict[str, Any]:
    """What one PHASE costs on the ``acoustic`` and ``lora`` presets, tagged and signed (means over messages)."""
    out: dict[str, Any] = {}
    for name in ("acoustic", "lora"):
        model = LINKS[name]
        out[name] = {}
        for how, sizes in (("tagged", tagged), ("signed", signed)):
            seconds = [8 * (size + model.frames(size) * model.overhead) / model.bit_rate for size in sizes]
            row = {
                "frames_mean": statistics.mean(model.frames(size) for size in sizes),
                "one_frame_share": sum(model.frames(size) == 1 for size in sizes) / len(sizes),
                "air_seconds_mean": statistics.mean(seconds),
            }
            if model.duty_cycle < 1:
                row["radio_busy_seconds_mean"] = row["air_seconds_mean"] / model.duty_cycle
            out[name][how] = row
    return out


def summary(sizes: dict[int, dict[str, Any]], latency: dict[str, Any] | None) -> dict[str, Any]:
    """The headline figures over every swarm size (the keys the README and the issue quote)."""
    phases = [r["phase"] for r in sizes.values() if "phase" in r]
    signed = [size for r in sizes.values() for size in r.pop("signed_phase_sizes")]
    tagged_phases = [size for r in sizes.values() for size in r.pop("phase_sizes")]
    count = sum(p["messages"] for p in phases)
    out = {
        "phase_message_bytes_mean": sum(p["mean_bytes"] * p["messages"] for p in phases) / max(count, 1),
        "phase_message_bytes_max": max((p["max_bytes"] for p in phases), default=0),
        "keyframe_bytes_mean": statistics.mean(r["final_log_bytes_mean"] for r in sizes.values()),
        "evidence_bytes_per_phase": sum(r["evidence_bytes_per_phase"] * r["phases"] for r in sizes.values())
        / max(sum(r["phases"] for r in sizes.values()), 1),
        "v1_equivalent_bytes_mean": sum(r["v1_equivalent_bytes_mean"] * r["phase"]["messages"] for r in sizes.values())
        / max(count, 1),
        "fusion_max_abs_error": max(r["fusion_max_abs_error"] for r in sizes.values()),
        "tag_bytes": TAG_SIZE,
        "signed_phase_message_bytes_mean": statistics.mean(signed),
        "signed_phase_message_bytes_max": max(signed),
        "signature_bytes": SIGNATURE_SIZE,
        "links": on_links(tagged_phases, signed),
    }
    out["v1_over_v2"] = out["v1_equivalent_bytes_mean"] / out["phase_message_bytes_mean"]
    if latency is not None:
        out["evidence_latency_p50_us"] = latency["a_to_b_fused"]["p50_us"]
        out["evidence_latency_p99_us"] = latency["a_to_b_fused"]["p99_us"]
    return out


def _print(results: dict[str, Any]) -> None:
    for n, r in results["sizes"].items():
        print(f"{n} drones, {r['seeds']} missions, {r['sim_time']:.0f} units of simulated time, {r['phases']} phases:")
        for kind in ("phase", "log", "intent", "pose"):
            if kind in r:
                k = r[kind]
                print(
                    f"  {kind:<7} {k['messages']:>6} msgs  mean {k['mean_bytes']:>7.1f} B  max {k['max_bytes']:>6} B"
                    f"  {k['messages_per_drone_second']:.3f} msg/drone/s  {k['bytes_per_drone_second']:>7.1f} B/drone/s"
                )
        print(
            f"  evidence (PHASE + LOG) {r['evidence_bytes_per_phase']:.1f} B per phase; the v1 wire:"
            f" {r['v1_equivalent_bytes_mean']:.0f} B per PHASE; fusion error {r['fusion_max_abs_error']:.2e}"
        )
    s = results["summary"]
    print(
        f"PHASE mean {s['phase_message_bytes_mean']:.1f} B (max {s['phase_message_bytes_max']}), LOG mean"
        f" {s['keyframe_bytes_mean']:.0f} B, tag {s['tag_bytes']} B included; v1/v2 = {s['v1_over_v2']:.0f}x;"
        f" fused vs centralised max |error| {s['fusion_max_abs_error']:.2e}"
    )
    print(
        f"signed by its sender (identities): PHASE mean {s['signed_phase_message_bytes_mean']:.1f} B "
        f"(max {s['signed_phase_message_bytes_max']}), a {s['signature_bytes']} B signature instead of the tag"
    )
    for name, row in s["links"].items():
        for how, cost in row.items():
            busy = f", radio busy {cost['radio_busy_seconds_mean']:.1f} s" if "radio_busy_seconds_mean" in cost else ""
            print(
                f"  {name:<8} {how}: {cost['frames_mean']:.2f} frames ({100 * cost['one_frame_share']:.0f} % in one),"
                f" {cost['air_seconds_mean']:.2f} s on air{busy}"
            )
    if "latency" in results:
        lat = results["latency"]
        print(
            f"latency: {lat['replied']}/{lat['sent']} PHASE messages of {lat['bytes_mean']:.0f} B (tagged), one every"
            f" {1e3 * lat['interval_s']:.1f} ms; microseconds p50 / p99 / max:"
        )
        for part in ("rtt_half", "a_to_b_received", "a_to_b_fused"):
            p = lat[part]
            print(f"  {part:<16} {p['p50_us']:>8.0f} {p['p99_us']:>8.0f} {p['max_us']:>8.0f}")
        t = lat["throughput"]
        print(f"throughput (back to back): {t['messages_per_second']:.0f} messages/s fused at B")
    print(f"{results['cpus']} CPUs, load average {results['load_average_1min']:.2f} (1 min, at the end)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5, help="missions per swarm size (default: 5)")
    parser.add_argument("--drones", type=int, nargs="+", default=[4, 8], help="swarm sizes (default: 4 8)")
    parser.add_argument("--messages", type=int, default=2000, help="PHASE messages timed (default: 2000)")
    parser.add_argument("--interval", type=float, default=1e-3, help="seconds between timed messages (1e-3)")
    parser.add_argument(
        "--poll-sleep", type=float, default=0.0, help="seconds both processes sleep on an empty drain (0: busy poll)"
    )
    parser.add_argument("--no-latency", action="store_true", help="only the sizes and exactness")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--mission", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--connect", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--key", help=argparse.SUPPRESS)
    parser.add_argument("--child-timeout", "--timeout", type=float, default=300.0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.echo:
        echo(args)
        return

    results: dict[str, Any] = {"benchmark": "wire", "cpus": os.cpu_count(), "sizes": {}}
    key = secrets.token_bytes(32)
    pool: list[Message] = []
    for n in args.drones:
        results["sizes"][n] = missions(n, args.seeds, key)
        pool = pool or results["sizes"][n]["_pool"]
        del results["sizes"][n]["_pool"]
    lat = None if args.no_latency else latency(pool, args)
    if lat is not None:
        results["latency"] = lat
    results["summary"] = summary(results["sizes"], lat)
    results.update(results["summary"])
    results["load_average_1min"] = os.getloadavg()[0]  # other processes on the machine stretch the tails
    if args.json:
        print(json.dumps(results))
        return
    _print(results)


if __name__ == "__main__":
    main()
