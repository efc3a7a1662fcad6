"""Benchmark of the wire: message sizes in seeded missions, and evidence latency between two processes.

    python benchmarks/bench_wire.py                        # human-readable
    python benchmarks/bench_wire.py --json                 # one JSON object
    python benchmarks/bench_wire.py --seeds 5 --messages 2000 --interval 0.001

1. ``sizes``: ``--seeds`` seeded missions of 4 and 8 drones (``--drones``) through ``ThreatSearchEnv``
   with full fusion (``CommModel()``: every drone hears every other, a keyframe every 20 evidence
   messages, at most one evidence message per 5 units of simulated time) and intents, run by the
   paper's policy as ``benchmarks/bench_env.py`` runs them. Every broadcast is recorded as the bytes
   the in-process bus carries (the codec's, untagged: a mission key adds 32 bytes to each) and decoded
   again to sort it by kind; the totals are checked against the bus's per-drone counters. Per kind:
   messages, mean and median bytes per message, and messages and bytes per drone per unit of simulated
   time (the summed bytes over drones times the summed mission times). ``naive`` is what sending the
   whole map (a keyframe) in place of every evidence message would cost, and ``sparse_over_naive``
   the ratio of the evidence bytes actually sent to that.
2. ``latency``: two OS processes on loopback over Zenoh (peers, ``tcp/127.0.0.1``, multicast
   scouting off). Process A (this one) puts ``--messages`` sparse evidence messages taken from a
   recorded mission, tagged with a mission key, one every ``--interval`` seconds, through
   :meth:`ZenohBus.publish <comms.zenoh_bus.ZenohBus.publish>`; process B drains its
   :class:`~comms.zenoh_bus.ZenohBus` in a busy loop, decodes each with a keyed
   :class:`~comms.codec.Decoder`, fuses it into a :class:`~swarm.fusion.Fusion` over a 100 x 100
   :class:`~swarm.threatmap.ThreatMap`, and replies with an 88-byte tagged pose message. The same
   for ``--keyframes`` keyframes (every ``--keyframe-interval`` seconds). CLOCK_MONOTONIC is one clock
   for all processes of a Linux machine, so besides RTT/2 the one-way times are measured directly: A
   stamps the message (its ``time`` field) before encoding it, B stamps when its drain returned it and
   when it is fused, and A when the reply is drained. Reported in microseconds: p50, p99 and max of
   ``rtt_half``, ``a_to_b_received`` (encode + tag + put + Zenoh + drain), ``a_to_b_fused`` (the same
   plus check of the tag, decode and fusion: the evidence latency) and ``b_fused_to_a`` (the reply's
   way back). ``throughput``: the same sparse messages put back to back; messages/s from the first put
   to the reply to the last (bounded by B's decode and fusion). Both processes busy-poll by default
   (``--poll-sleep 0``): the lowest medians; a short sleep on an empty drain (``--poll-sleep 1e-4``) adds
   about as much to the medians and, on a loaded machine, shortens the tails. Load on the machine (its
   1-minute load average is reported) stretches the tails most.

The wall time of 4-drone missions as processes against the env is ``benchmarks/bench_launch.py``'s.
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

from comms.bus import CommModel
from comms.codec import HEADER_SIZE, TAG_SIZE, Decoder, decode, encode
from comms.evidence import message_to_update
from comms.launch import free_ports
from comms.message import Kind, Message
from comms.zenoh_bus import ZenohBus, make_config
from envs import ThreatSearchEnv, rollout
from swarm import PAPER_TARGET, SearchParams
from swarm.fusion import Fusion
from swarm.policies import team_policy_kwargs
from swarm.threatmap import ThreatMap

PARAMS = SearchParams()
SHAPE = (PARAMS.b, PARAMS.b)
KEYFRAME_BYTES = HEADER_SIZE + 8 * PARAMS.C
"""Size of an untagged keyframe of the grid: the whole map."""


def clock() -> float:
    """CLOCK_MONOTONIC in seconds: the same clock in every process of the machine."""
    return time.clock_gettime(time.CLOCK_MONOTONIC)


# --- 1. sizes ----------------------------------------------------------------------------------------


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
        "median_bytes": statistics.median(sizes) if sizes else 0.0,
        "messages_per_drone_second": len(sizes) / (n_drones * sim_time),
        "bytes_per_drone_second": sum(sizes) / (n_drones * sim_time),
    }


def missions(n_drones: int, seeds: int) -> tuple[list[Message], float, int]:
    """The messages broadcast in ``seeds`` seeded missions, the summed mission time, and bytes by counters."""
    env = RecordingEnv(n_drones=n_drones, params=PARAMS, comm=CommModel(), intents=True, target=PAPER_TARGET)
    out: list[Message] = []
    sim_time = 0.0
    counted = 0
    for seed in range(seeds):
        rollout(env, seed=seed, **team_policy_kwargs(PARAMS))
        sim_time += env.mission.time
        counted += sum(c.bytes_sent for c in env.bus.counters)
        if sum(len(data) for _, _, data in env.sent) != sum(c.bytes_sent for c in env.bus.counters):
            raise RuntimeError("the recorded broadcasts and the bus's counters disagree")
        out += [decode(data, shape=SHAPE) for _, _, data in env.sent]
    return out, sim_time, counted


def sizes(n_drones: int, seeds: int) -> tuple[dict[str, Any], list[Message]]:
    """Size statistics of ``seeds`` missions of ``n_drones`` drones, and their messages."""
    messages, sim_time, counted = missions(n_drones, seeds)
    by_kind: dict[str, list[int]] = {kind.name.lower(): [] for kind in Kind}
    cells: list[int] = []
    for message in messages:
        by_kind[message.kind.name.lower()].append(HEADER_SIZE + 4 * message.cells.size + 8 * message.values.size)
        if message.kind is Kind.EVIDENCE:
            cells.append(message.cells.size)
    evidence = by_kind["evidence"] + by_kind["keyframe"]
    naive = len(evidence) * KEYFRAME_BYTES
    out: dict[str, Any] = {
        "drones": n_drones,
        "seeds": seeds,
        "sim_time": sim_time,
        "bytes_by_bus_counters": counted,
        **{kind: _stats(s, n_drones, sim_time) for kind, s in by_kind.items() if s},
        "sparse_cells_mean": statistics.mean(cells) if cells else 0.0,
        "sparse_cells_median": statistics.median(cells) if cells else 0.0,
        "evidence_and_keyframes": _stats(evidence, n_drones, sim_time),
        "all": _stats([len(encode(m)) for m in messages], n_drones, sim_time),
        "keyframe_bytes": KEYFRAME_BYTES,
        "naive_bytes_per_drone_second": naive / (n_drones * sim_time),
        "naive_every_period_bytes_per_drone_second": KEYFRAME_BYTES / CommModel().period,
        "sparse_over_naive": sum(evidence) / naive,
    }
    return out, messages


# --- 2. latency --------------------------------------------------------------------------------------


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


def echo(args: argparse.Namespace) -> None:
    """Process B: decode, fuse and answer every evidence message until A's bus goes away."""
    key = bytes.fromhex(args.key)
    decoder = Decoder(SHAPE, key=key)
    fusion = Fusion(1, ThreatMap(PARAMS))
    busy = 0.0
    with _bus(args.mission, 1, "evidence", connect=args.connect) as (bus, _):
        deadline = clock() + args.child_timeout
        seen = False
        while clock() < deadline:
            items = bus.drain()
            received = clock()
            for _, _, data in items:
                start = clock()
                message = decoder.decode(data)
                if message is None or message.kind not in (Kind.EVIDENCE, Kind.KEYFRAME):
                    continue
                fusion.receive(message_to_update(message))
                fused = clock()
                busy += fused - start
                reply = Message(Kind.POSE, args.mission, 1, 1, message.seq, fused, SHAPE, [0], [received])
                bus.publish("pose", encode(reply, key))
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
        self.decoder = Decoder(SHAPE, key=key)
        self.seq = 0
        self.sent: dict[int, float] = {}
        self.replies: dict[int, tuple[float, float, float]] = {}
        """seq -> (B's drain time, B's fused time, A's drain time of the reply)."""

    def poll(self) -> None:
        items = self.bus.drain()
        if not items and self.poll_sleep:
            time.sleep(self.poll_sleep)
        for _, _, data in items:
            back = clock()
            reply = self.decoder.decode(data)
            if reply is not None and reply.kind is Kind.POSE:
                self.replies[reply.seq] = (float(reply.values[0]), reply.time, back)

    def put(self, message: Message) -> int:
        """Put ``message`` with the next seq and the time stamp now; its seq."""
        seq, self.seq = self.seq, self.seq + 1
        stamp = clock()
        if message.kind is Kind.KEYFRAME:
            out = Message.keyframe(
                mission=self.mission, origin=0, seq=seq, time=stamp, evidence=message.values.reshape(SHAPE)
            )
        else:
            out = Message.evidence(
                mission=self.mission,
                origin=0,
                seq=seq,
                time=stamp,
                shape=SHAPE,
                cells=message.cells,
                values=message.values,
            )
        self.bus.publish("evidence", encode(out, self.key))
        self.sent[seq] = stamp
        return seq

    def wait(self, seqs: list[int], timeout: float) -> None:
        deadline = clock() + timeout
        while not all(s in self.replies for s in seqs) and clock() < deadline:
            self.poll()

    def series(self, pool: list[Message], n: int, interval: float) -> dict[str, Any]:
        """``n`` messages of ``pool`` (cyclically), one every ``interval`` seconds; one-way times."""
        seqs = []
        start = clock()
        for i in range(n):
            target = start + i * interval
            while clock() < target:
                self.poll()
            seqs.append(self.put(pool[i % len(pool)]))
        self.wait(seqs, timeout=10.0)
        done = [s for s in seqs if s in self.replies]
        if not done:
            raise RuntimeError("no replies: process B did not answer")
        out: dict[str, Any] = {"sent": n, "replied": len(done), "interval_s": interval}
        out["bytes_mean"] = statistics.mean(
            HEADER_SIZE + 4 * m.cells.size + 8 * m.values.size + TAG_SIZE
            for m in (pool[i % len(pool)] for i in range(n))
        )
        parts = {
            "rtt_half": [(self.replies[s][2] - self.sent[s]) / 2 for s in done],
            "a_to_b_received": [self.replies[s][0] - self.sent[s] for s in done],
            "a_to_b_fused": [self.replies[s][1] - self.sent[s] for s in done],
            "b_fused_to_a": [self.replies[s][2] - self.replies[s][1] for s in done],
        }
        out.update({name: _percentiles(values) for name, values in parts.items()})
        return out

    def throughput(self, pool: list[Message], n: int) -> dict[str, Any]:
        start = clock()
        seqs = [self.put(pool[i % len(pool)]) for i in range(n)]
        put = clock() - start
        self.wait(seqs, timeout=30.0)
        if seqs[-1] not in self.replies:
            raise RuntimeError("the last message of the throughput run got no reply")
        elapsed = self.replies[seqs[-1]][2] - start
        size = sum(
            HEADER_SIZE + 4 * m.cells.size + 8 * m.values.size + TAG_SIZE
            for m in (pool[i % len(pool)] for i in range(n))
        )
        return {
            "messages": n,
            "replied": sum(s in self.replies for s in seqs),
            "messages_per_second": n / elapsed,
            "mb_per_second": size / elapsed / 1e6,
            "put_messages_per_second": n / put,
        }


def latency(messages: list[Message], args: argparse.Namespace) -> dict[str, Any]:
    """Process A's measurements against a process B started here (and always stopped)."""
    sparse = [m for m in messages if m.kind is Kind.EVIDENCE and m.cells.size]
    keyframes = [m for m in messages if m.kind is Kind.KEYFRAME]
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
                warm.append(link.put(sparse[len(warm) % len(sparse)]))
                link.wait(warm, timeout=0.05)
            link.series(sparse, 200, args.interval)  # warm-up, not reported
            out = {
                "sparse": link.series(sparse, args.messages, args.interval),
                "keyframe": link.series(keyframes, args.keyframes, args.keyframe_interval),
                "throughput_sparse": link.throughput(sparse, args.messages),
                "throughput_keyframe": link.throughput(keyframes, args.keyframes),
                "poll_sleep_s": args.poll_sleep,
            }
        # A's bus is closed: its liveliness token is gone, B sees it, prints its counts and exits
        stdout, _ = child.communicate(timeout=10)
    finally:
        if child is not None and child.poll() is None:
            child.kill()
            child.wait()
    out["process_b"] = json.loads(stdout.strip().splitlines()[-1]) if stdout.strip() else None
    return out


# --- main --------------------------------------------------------------------------------------------


def _print(results: dict[str, Any]) -> None:
    for n, r in results["sizes"].items():
        print(f"{n} drones, {r['seeds']} missions, {r['sim_time']:.0f} units of simulated time in all:")
        for kind in ("evidence", "keyframe", "intent", "pose"):
            if kind in r:
                k = r[kind]
                print(
                    f"  {kind:<9} {k['messages']:>6} msgs  mean {k['mean_bytes']:>8.0f} B  median"
                    f" {k['median_bytes']:>8.0f} B  {k['messages_per_drone_second']:.3f} msg/drone/s"
                    f"  {k['bytes_per_drone_second']:>7.0f} B/drone/s"
                )
        print(
            f"  sparse messages carry {r['sparse_cells_mean']:.0f} cells on average (median"
            f" {r['sparse_cells_median']:.0f}); a keyframe is {r['keyframe_bytes']} B"
        )
        e = r["evidence_and_keyframes"]
        print(
            f"  evidence + keyframes {e['bytes_per_drone_second']:.0f} B/drone/s; the whole map instead of each:"
            f" {r['naive_bytes_per_drone_second']:.0f} B/drone/s (every period:"
            f" {r['naive_every_period_bytes_per_drone_second']:.0f}); sparse/naive = {r['sparse_over_naive']:.3f}"
        )
    if "latency" in results:
        lat = results["latency"]
        for name in ("sparse", "keyframe"):
            s = lat[name]
            print(
                f"{name}: {s['replied']}/{s['sent']} messages of {s['bytes_mean']:.0f} B (tagged), one every"
                f" {1e3 * s['interval_s']:.1f} ms; microseconds p50 / p99 / max:"
            )
            for part in ("rtt_half", "a_to_b_received", "a_to_b_fused", "b_fused_to_a"):
                p = s[part]
                print(f"  {part:<16} {p['p50_us']:>8.0f} {p['p99_us']:>8.0f} {p['max_us']:>8.0f}")
        for name in ("sparse", "keyframe"):
            t = lat[f"throughput_{name}"]
            print(
                f"throughput ({name}, back to back): {t['messages_per_second']:.0f} messages/s,"
                f" {t['mb_per_second']:.1f} MB/s fused at B ({t['replied']}/{t['messages']} replies);"
                f" puts at A {t['put_messages_per_second']:.0f}/s"
            )
        b = lat["process_b"]
        if b:
            print(
                f"process B: {b['accepted']} accepted, {b['rejected']} rejected, {b['applied']} changed its map;"
                f" tag check, decode and fusion {1e6 * b['decode_and_fuse_seconds_total'] / max(b['accepted'], 1):.0f}"
                " us per message (mean)"
            )
    print(f"{results['cpus']} CPUs, load average {results['load_average_1min']:.2f} (1 min, at the end)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5, help="missions per swarm size (default: 5)")
    parser.add_argument("--drones", type=int, nargs="+", default=[4, 8], help="swarm sizes (default: 4 8)")
    parser.add_argument("--messages", type=int, default=2000, help="sparse messages timed (default: 2000)")
    parser.add_argument("--interval", type=float, default=1e-3, help="seconds between sparse messages (1e-3)")
    parser.add_argument("--keyframes", type=int, default=500, help="keyframes timed (default: 500)")
    parser.add_argument("--keyframe-interval", type=float, default=2e-3, help="seconds between keyframes (2e-3)")
    parser.add_argument(
        "--poll-sleep", type=float, default=0.0, help="seconds both processes sleep on an empty drain (0: busy poll)"
    )
    parser.add_argument("--no-latency", action="store_true", help="only the sizes")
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
    recorded: list[Message] = []
    for n in args.drones:
        results["sizes"][n], messages = sizes(n, args.seeds)
        recorded = recorded or messages
    if not args.no_latency:
        results["latency"] = latency(recorded, args)
    results["load_average_1min"] = os.getloadavg()[0]  # other processes on the machine stretch the tails
    if args.json:
        print(json.dumps(results))
        return
    _print(results)


if __name__ == "__main__":
    main()
