"""The world's replies a drone parses are read totally (:func:`read_report`, :func:`read_grant`, :func:`read_start`):
what the world sends is taken as sent, anything else is None, never an exception. A key holder who answers a
drone's scan query with a cell off the grid crashed every agent before (``IndexError`` in the map update)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from comms.wire.protocol import (
    NO_GRANT,
    Grant,
    Start,
    read_grant,
    read_report,
    read_start,
    report_json,
)
from swarm.params import SearchParams
from swarm.sea import Sea

B = 100


def test_a_world_report_is_read_as_it_was_sent() -> None:
    params = SearchParams()
    sea = Sea(params, 3, n_drones=1, target=(50, 50))
    for start in range(0, 40, 10):
        report = sea.scan(0, (50, 52), float(start), 10).report()
        read = read_report(json.loads(json.dumps(report_json(report))), B, 10)
        assert read is not None
        assert np.array_equal(read.scan, report.scan) and np.array_equal(read.cells, report.cells)
    empty = read_report({"scan": [], "cells": []}, B, 3)
    assert empty is not None and empty.empty


@pytest.mark.parametrize(
    "reply",
    [
        {"scan": [0], "cells": [[70000, 3]]},  # off the grid (the crash)
        {"scan": [0], "cells": [[-1, 3]]},
        {"scan": [0], "cells": [[B, 0]]},
        {"scan": [3], "cells": [[1, 1]]},  # a scan that was not asked for
        {"scan": [2**62], "cells": [[1, 1]]},
        {"scan": [2**70], "cells": [[1, 1]]},
        {"scan": [True], "cells": [[1, 1]]},
        {"scan": [0.0], "cells": [[1, 1]]},
        {"scan": [0], "cells": [[1.5, 1]]},
        {"scan": [0], "cells": [["1", 1]]},
        {"scan": [0], "cells": [[1, 1, 1]]},
        {"scan": [0], "cells": [1, 1]},
        {"scan": [0, 1], "cells": [[1, 1]]},  # lengths differ
        {"scan": [1, 0], "cells": [[1, 1], [2, 2]]},  # not ascending
        {"scan": [0, 0], "cells": [[1, 1], [1, 1]]},  # a cell twice in one scan
        {"scan": 0, "cells": [[1, 1]]},
        {"cells": [[1, 1]]},
        {"scan": [0]},
        {},
    ],
)
def test_a_report_that_is_not_one_of_the_asked_scans_on_this_grid_is_not_taken(reply: dict[str, Any]) -> None:
    assert read_report(reply, B, 3) is None


def test_the_same_cell_in_two_scans_is_a_report() -> None:
    read = read_report({"scan": [0, 2], "cells": [[4, 5], [4, 5]]}, B, 3)
    assert read is not None and read.scan.tolist() == [0, 2] and read.cells.tolist() == [[4, 5], [4, 5]]


def test_a_grant_names_only_the_other_drones_of_the_team_with_counts() -> None:
    assert read_grant({}, 4, 0) == NO_GRANT
    assert read_grant({"need": {"1": 3, "3": 0}, "notices": 2}, 4, 0) == Grant({1: 3, 3: 0}, 2)
    for need in ({"0": 1}, {"4": 1}, {"01": 1}, {"-1": 1}, {"1": -1}, {"1": 2**60}, {"1": True}, {"1": 1.0}, [1]):
        assert read_grant({"need": need}, 4, 0) is None, need
    for notices in (-1, 2**60, 1.5, "1", None, False):
        assert read_grant({"notices": notices}, 4, 0) is None, notices


def test_a_start_is_a_cell_on_the_grid_a_run_nonce_and_a_time() -> None:
    run = "0123456789abcdef" * 2
    assert read_start({"x": 3, "y": 99, "run": run}, B) == Start((3, 99), bytes.fromhex(run), 0.0)
    assert read_start({"x": 3, "y": 4, "run": run, "time": 12.5}, B) == Start((3, 4), bytes.fromhex(run), 12.5)
    assert read_start({"refused": "its parameters differ"}, B) == "its parameters differ"
    bad: list[dict[str, Any]] = [
        {"x": 100, "y": 4, "run": run},
        {"x": -1, "y": 4, "run": run},
        {"x": 3.0, "y": 4, "run": run},
        {"y": 4, "run": run},
        {"x": 3, "y": 4, "run": run[:-2]},
        {"x": 3, "y": 4, "run": run.upper()},
        {"x": 3, "y": 4, "run": None},
        {"x": 3, "y": 4, "run": run, "time": float("nan")},
        {"x": 3, "y": 4, "run": run, "time": -1.0},
        {"x": 3, "y": 4, "run": run, "time": "0"},
    ]
    for reply in bad:
        assert read_start(reply, B) is None, reply


def test_the_readers_are_total_on_random_json() -> None:
    """Random JSON trees in every field: each reader returns its value or None, never raises."""
    rng = np.random.default_rng(0)

    def value(depth: int = 0) -> Any:
        kind = int(rng.integers(0, 8 if depth < 3 else 5))
        if kind == 0:
            return int(rng.integers(-5, 105))
        if kind == 1:
            return int(rng.choice([2**31, 2**63, 2**80, -(2**70)]))
        if kind == 2:
            return float(rng.choice([0.5, -0.0, float("inf"), float("nan"), 1e308]))
        if kind == 3:
            return rng.choice(["", "1", "ab" * 16, "x"])
        if kind == 4:
            return bool(rng.integers(0, 2)) if rng.random() < 0.5 else None
        if kind == 5:
            return [value(depth + 1) for _ in range(int(rng.integers(0, 4)))]
        if kind == 6:
            return [[int(rng.integers(-2, 102)), int(rng.integers(-2, 102))] for _ in range(int(rng.integers(0, 4)))]
        return {str(rng.integers(0, 5)): value(depth + 1) for _ in range(int(rng.integers(0, 3)))}

    valid: dict[str, Any] = {
        "scan": [0, 2],
        "cells": [[1, 2], [3, 4]],
        "need": {"1": 2},
        "notices": 1,
        "x": 3,
        "y": 4,
        "run": "ab" * 16,
        "time": 1.0,
    }
    taken = {"report": 0, "grant": 0, "start": 0}
    for _ in range(3000):
        # each field valid, missing or random: the random ones reach every check past the valid ones
        obj: dict[str, Any] = {}
        for name, good in valid.items():
            draw = rng.random()
            if draw < 0.6:
                obj[name] = good
            elif draw < 0.9:
                obj[name] = value()
        taken["report"] += read_report(obj, B, 3) is not None
        taken["grant"] += read_grant(obj, 4, 0) is not None
        taken["start"] += read_start(obj, B) is not None
    # the random trees reach past the first checks: each reader also takes some
    assert all(count > 0 for count in taken.values()), taken
