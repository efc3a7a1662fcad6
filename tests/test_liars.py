"""A compromised drone against a real mission: one liar process holding the mission's key and its own identity
(``launch --byzantine 1``, :mod:`comms.processes.liar`) beside 4 honest drones on 127.0.0.1, one test for each
of its strategies (the rows of issue 25's table and the simulator's strategies).

Each mission must end found and correct, with no honest agent crashed, no traceback, and not by the liar's
declaration; and each test checks that the lie was tried and where it was stopped (the counter that moved).
``benchmarks/bench_liars.py`` runs the same missions at N = 4 and 8, several seeds each.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from attacker import (
    Launch,
    mission_id,
    port_block,
    summary,
    target_of,
)

from comms.processes.liar import SIMULATED, STRATEGIES
from envs.byzantine import STRATEGIES as SIMULATOR_STRATEGIES

pytestmark = pytest.mark.zenoh

HONEST = 4
LIAR = HONEST
SEED = 3


def with_liar(key_file: Path, strategy: str, *flags: str) -> dict[str, Any]:
    """The report of a mission of :data:`HONEST` honest drones and one liar of ``strategy`` (confirmation on)."""
    liar = ["--byzantine", "1", "--byzantine-strategy", strategy, "--declarers", "2", *flags]
    with Launch(key_file, mission_id(), SEED, *liar, drones=HONEST, base=port_block(HONEST + 2), timeout=90) as run:
        return run.wait()


def honest(report: dict[str, Any], name: str) -> int:
    """The honest drones' counter ``name``, summed."""
    return sum(int(drone.get(name) or 0) for drone in report["drones"][:HONEST])


def assert_unharmed(report: dict[str, Any]) -> None:
    """Found and correct, every process exited 0, no traceback, not decided by the liar, and the liar lied."""
    assert report["ok"] and report["found"] and report["correct"], summary(report)
    assert report["declared_cell"] == target_of(SEED, HONEST + 1), summary(report)
    assert report["exit_codes"] == [0] * (HONEST + 2), summary(report)
    assert all("Traceback" not in text for text in report["stderr"].values()), summary(report)
    assert report["declared_by"] != LIAR, summary(report)
    assert report["identities"] == "generated" and report["byzantine"]["count"] == 1
    liar = report["drones"][LIAR]
    assert liar["liar"] == report["byzantine"]["strategy"] and liar["forged"] > 0, liar


def excluded_by_all(report: dict[str, Any]) -> None:
    # what it signs in its own name checks, so the receivers' trust rules must stop it (swarm/trust.py)
    assert all(LIAR in drone["excluded"] for drone in report["drones"][:HONEST]), summary(report)


def excluded_where_contradicted(report: dict[str, Any]) -> None:
    # false misses are evidence the true sensor can make: a drone excludes their origin once its own scans
    # contradict them, so which honest drones have done so by the end depends on the processes' scheduling (all
    # of them on a quiet machine; under load, a mission once ended before the last did)
    assert any(LIAR in drone["excluded"] for drone in report["drones"][:HONEST]), summary(report)


def rejected_by_drones(report: dict[str, Any]) -> None:
    # what it says in the honest drones' names is tagged under the run's key but signed by nobody's key it holds
    assert honest(report, "rejected") > 0, summary(report)


def rejected_by_world(report: dict[str, Any]) -> None:
    # controls and queries in another drone's name do not verify against that drone's key
    assert report["rejected"] > 0, summary(report)


def replies_rejected(report: dict[str, Any]) -> None:
    # its answers on the world's keys do not verify against the world's key (off-grid ones not even parse)
    assert honest(report, "replies_rejected") > 0, summary(report)


def nothing_more(report: dict[str, Any]) -> None:
    """Authentic messages again (replay), or a declaration only the liar makes (false-declaration): the mission
    is its own; a suspect is never confirmed by one drone."""


CHECKS: dict[str, Callable[[dict[str, Any]], None]] = {
    "decoy": excluded_by_all,
    "impersonate": rejected_by_drones,
    "false-misses": excluded_where_contradicted,
    "false-declaration": rejected_by_world,
    "replay": nothing_more,
    "extreme": excluded_by_all,
    "false-done": rejected_by_world,
    "lockout": rejected_by_world,
    "false-world": replies_rejected,
    "off-grid": replies_rejected,
}


def test_every_strategy_is_tested_and_the_simulators_are_the_processes() -> None:
    assert set(CHECKS) == set(STRATEGIES)
    assert SIMULATED == SIMULATOR_STRATEGIES


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_one_liar_with_the_key_and_its_own_identity_cannot_decide_or_break_a_mission(
    key_file: Path, strategy: str
) -> None:
    report = with_liar(key_file, strategy)
    assert_unharmed(report)
    CHECKS[strategy](report)


def test_without_identities_a_key_holder_confirms_its_own_false_declaration_in_another_drones_name(
    key_file: Path,
) -> None:
    # the control: the same liar and confirmation rule, but the mission's key alone authenticates; its
    # declaration in drone 0's name is taken as drone 0's, the second declarer its lie needs
    report = with_liar(key_file, "false-declaration", "--no-identities")
    assert report["ok"] and report["found"] and not report["correct"], summary(report)
    assert report["identities"] == "none"
    assert report["search_time"] == 0.0, summary(report)
