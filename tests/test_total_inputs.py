"""Every input path is total: ``benchmarks/bench_fuzz.py``'s fuzz, at a size CI runs in a few seconds.

2 * 10^4 inputs in all (the benchmark's default is 10^6): mutated codec messages through the decoder
(untagged and tagged) and the fusion, sealed control JSON through ``unseal`` and the world's methods,
recording events through ``MissionView.apply`` and damaged recordings through ``parse_recording``. No
input raises what its receiver does not catch, no accepted one leaves a map that is not finite, and each
path both accepts and rejects (the mutations reach past the first checks).

The tests of the 2 * 10^4 inputs are ``slow`` (a fuzz: about 3 s on 2 cores); the quick tier keeps the
harness's own tests, the fuzz of a few hundred inputs among them.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from comms.wire.recording import MissionView

ROOT = Path(__file__).resolve().parent.parent
INPUTS = 20_000


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_fuzz", ROOT / "benchmarks" / "bench_fuzz.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


bench = _bench()


@pytest.fixture(scope="module")
def results() -> dict[str, object]:
    return bench.fuzz(INPUTS, seed=12345)


@pytest.mark.slow
def test_the_fuzz_covers_every_path_with_the_inputs_asked(results: dict[str, object]) -> None:
    assert set(results) == set(bench.SHARES)
    assert sum(result.inputs for result in results.values()) == INPUTS
    for name, result in results.items():
        assert result.accepted + result.rejected + result.failures >= result.inputs, name


@pytest.mark.slow
@pytest.mark.parametrize("path", list(bench.SHARES))
def test_no_input_makes_a_path_fail(results: dict[str, object], path: str) -> None:
    result = results[path]
    assert result.failures == 0, "\n".join(result.failing)
    # the mutations get past the first checks and are mostly refused
    assert result.accepted > 0 and result.rejected > 0, (result.accepted, result.rejected)


@pytest.mark.slow
def test_the_decoders_reject_for_every_reason_a_mutation_can_reach(results: dict[str, object]) -> None:
    untagged = {k.removeprefix("rejected_") for k in results["codec"].counts if k.startswith("rejected_")}
    tagged = {k.removeprefix("rejected_") for k in results["codec_tagged"].counts if k.startswith("rejected_")}
    assert {"too_short", "bad_version", "bad_kind", "bad_flags", "length_mismatch", "off_grid"} <= untagged
    assert {"bad_tag", "untagged", "length_mismatch", "off_grid"} <= tagged
    assert "unexpected" not in untagged | tagged
    assert results["codec"].counts["fusion_applied"] > 0 and results["codec_tagged"].counts["fusion_applied"] > 0


@pytest.mark.slow
def test_the_world_and_the_recordings_are_reached_past_their_first_checks(results: dict[str, object]) -> None:
    control = results["control"].counts
    assert control["scan_refused"] and control["declare_refused"] and control["status_published"]
    assert results["recording_files"].counts["partial"] and results["recording_files"].counts["whole"]


def test_the_fuzz_is_reproducible_from_its_seed() -> None:
    first, second = bench.fuzz(500, seed=7), bench.fuzz(500, seed=7)
    for name in first:
        assert (first[name].accepted, first[name].rejected) == (second[name].accepted, second[name].rejected), name


def test_a_failure_is_caught_and_shown() -> None:
    # the harness itself: an apply that raises what a replay does not catch is a failure, with its input
    class Broken(MissionView):
        def apply(self, event: object) -> None:
            raise ZeroDivisionError("boom")

    original = bench.MissionView
    bench.MissionView = Broken
    try:
        result = bench.fuzz_recording_events(10, np.random.default_rng(0))
    finally:
        bench.MissionView = original
    assert result.failures == 10 and "ZeroDivisionError: boom" in result.failing[0]
    assert bench.main(["--inputs", "50", "--json"]) == 0
