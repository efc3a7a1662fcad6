"""Benchmark of the wire format (version 2): encode and decode throughput of its typical messages.

    python benchmarks/bench_codec.py                  # human-readable
    python benchmarks/bench_codec.py --json           # one JSON line
    python benchmarks/bench_codec.py --key-file F     # tagged under the key in F (HMAC-SHA256, 16 bytes)

Three messages on the default 100 x 100 grid, with the default parameters' fingerprint: a ``PHASE``
of 15 scans with 2 detections (a sensing phase as a drone sends it, 44 bytes), a ``LOG`` of 100 such
batches (a keyframe, about 2 kB) and a ``POSE`` (35 bytes). For each, ``--repeats`` timings of
``--number`` messages through :func:`comms.encode`, through :meth:`comms.Decoder.decode` (with the
receiver's grid, fingerprint and, if given, key) and through both in turn (a round trip, the cost per
message on one link); the medians as messages/s and MB/s (10^6 bytes of encoded message per second).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from comms import Decoder, Message, encode
from comms.wire.message import Kind, Phase
from swarm.fusion import ScanBatch
from swarm.params import SearchParams

PARAMS = SearchParams()
MISSION = 1


def _rate(fn: Callable[[], object], number: int, repeats: int) -> float:
    """Median calls per second of ``fn`` over ``repeats`` timings of ``number`` calls."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        rates.append(number / (time.perf_counter() - start))
    return statistics.median(rates)


def measure(message: Message, number: int, repeats: int, key: bytes | None = None) -> dict[str, float]:
    """Encode, decode and round-trip throughput of ``message`` (tagged under ``key`` if given)."""
    data = encode(message, key)
    decoder = Decoder(message.b, params=message.params, key=key)
    if decoder.decode(data) != message:
        raise RuntimeError("the benchmark message does not survive a round trip")
    rates = {
        "encode": _rate(lambda: encode(message, key), number, repeats),
        "decode": _rate(lambda: decoder.decode(data), number, repeats),
        "round_trip": _rate(lambda: decoder.decode(encode(message, key)), number, repeats),
    }
    if decoder.total_rejected:
        raise RuntimeError(f"the decoder rejected the benchmark message: {dict(decoder.rejected)}")
    out: dict[str, float] = {"bytes": len(data)}
    for name, rate in rates.items():
        out[f"{name}_messages_per_second"] = rate
        out[f"{name}_mb_per_second"] = rate * len(data) / 1e6
    return out


def _batch(rng: np.random.Generator, seq: int) -> ScanBatch:
    """15 scans from a random cell that detected twice, in ascending ``x*b + y`` as a sender sorts them."""
    b = PARAMS.b
    position = (int(rng.integers(b)), int(rng.integers(b)))
    detections = rng.integers(0, b, size=(2, 2))
    detections = detections[np.argsort(detections[:, 0] * b + detections[:, 1], kind="stable")]
    return ScanBatch(seq, position, 15, detections)


def messages(rng: np.random.Generator) -> dict[str, Message]:
    """The benchmarked messages: a 2-detection PHASE, a LOG of 100 batches and a POSE on ``PARAMS``' grid."""
    common = {"mission": MISSION, "params": PARAMS.fingerprint(), "sender": 0, "origin": 0, "time": 10.0, "b": PARAMS.b}
    one = _batch(rng, 100)
    log = tuple(_batch(rng, seq) for seq in range(1, 101))
    return {
        "phase_2_detections": Message(Kind.PHASE, seq=one.seq, batches=(one,), **common),
        "log_100_batches": Message(Kind.LOG, seq=log[-1].seq, batches=log, **common),
        "pose": Message.pose(
            mission=MISSION,
            params=PARAMS.fingerprint(),
            origin=0,
            seq=7,
            time=10.0,
            b=PARAMS.b,
            cell=(40, 61),
            phase=Phase.FLY,
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--number", type=int, default=2000, help="messages per timing (default: 2000)")
    parser.add_argument("--repeats", type=int, default=7, help="timings per measurement (default: 7)")
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument("--key-file", type=Path, help="tag the messages under the key in this file (default: untagged)")
    args = parser.parse_args()
    key = args.key_file.read_bytes() if args.key_file is not None else None

    results = {
        name: measure(m, args.number, args.repeats, key) for name, m in messages(np.random.default_rng(0)).items()
    }
    if args.json:
        line = {"benchmark": "codec", "number": args.number, "repeats": args.repeats, "tagged": key is not None}
        print(json.dumps({**line, **results}))
        return
    for name, r in results.items():
        print(f"{name} ({int(r['bytes'])} bytes{', tagged' if key is not None else ''}):")
        for step in ("encode", "decode", "round_trip"):
            print(
                f"  {step:<10} {r[f'{step}_messages_per_second']:>10.0f} messages/s"
                f"  {r[f'{step}_mb_per_second']:>8.1f} MB/s"
            )


if __name__ == "__main__":
    main()
