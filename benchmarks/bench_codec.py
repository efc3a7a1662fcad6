"""Benchmark of the wire format: encode and decode throughput of the two evidence messages.

    python benchmarks/bench_codec.py                  # human-readable
    python benchmarks/bench_codec.py --json           # one JSON line

Two messages on a 100 x 100 grid: a sparse ``EVIDENCE`` update of the 61 x 61 = 3721 cells of a
scan's update window (cells in row-major order, as a sender builds them) and a ``KEYFRAME`` of
the whole grid. For each, ``--repeats`` timings of ``--number`` messages through
:func:`comms.encode`, through :meth:`comms.Decoder.decode` and through both in turn (a round
trip, the cost per message on one link); the medians as messages/s and MB/s (10^6 bytes of
encoded message per second).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np

from comms import Decoder, Message, encode

GRID = (100, 100)


def _rate(fn: Callable[[], object], number: int, repeats: int) -> float:
    """Median calls per second of ``fn`` over ``repeats`` timings of ``number`` calls."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        rates.append(number / (time.perf_counter() - start))
    return statistics.median(rates)


def measure(message: Message, number: int, repeats: int) -> dict[str, float]:
    """Encode, decode and round-trip throughput of ``message``."""
    data = encode(message)
    decoder = Decoder(message.shape)
    if decoder.decode(data) != message:
        raise RuntimeError("the benchmark message does not survive a round trip")
    rates = {
        "encode": _rate(lambda: encode(message), number, repeats),
        "decode": _rate(lambda: decoder.decode(data), number, repeats),
        "round_trip": _rate(lambda: decoder.decode(encode(message)), number, repeats),
    }
    out: dict[str, float] = {"bytes": len(data)}
    for name, rate in rates.items():
        out[f"{name}_messages_per_second"] = rate
        out[f"{name}_mb_per_second"] = rate * len(data) / 1e6
    return out


def messages(rng: np.random.Generator) -> dict[str, Message]:
    """The benchmarked messages: a 3721-cell sparse update and a full keyframe of ``GRID``."""
    rows, cols = np.meshgrid(np.arange(20, 81), np.arange(30, 91), indexing="ij")
    cells = np.ravel_multi_index((rows.ravel(), cols.ravel()), GRID)
    return {
        "sparse_3721": Message.evidence(
            mission=1, origin=0, seq=1, time=10.0, shape=GRID, cells=cells, values=rng.normal(size=cells.size)
        ),
        "keyframe_100x100": Message.keyframe(mission=1, origin=0, seq=2, time=10.0, evidence=rng.normal(size=GRID)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--number", type=int, default=2000, help="messages per timing (default: 2000)")
    parser.add_argument("--repeats", type=int, default=7, help="timings per measurement (default: 7)")
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    args = parser.parse_args()

    results = {name: measure(m, args.number, args.repeats) for name, m in messages(np.random.default_rng(0)).items()}
    if args.json:
        print(json.dumps({"benchmark": "codec", "number": args.number, "repeats": args.repeats, **results}))
        return
    for name, r in results.items():
        print(f"{name} ({int(r['bytes'])} bytes):")
        for step in ("encode", "decode", "round_trip"):
            print(
                f"  {step:<10} {r[f'{step}_messages_per_second']:>10.0f} messages/s"
                f"  {r[f'{step}_mb_per_second']:>8.1f} MB/s"
            )


if __name__ == "__main__":
    main()
