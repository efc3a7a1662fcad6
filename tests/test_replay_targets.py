"""The monitor's and ``replay``'s drawing of an outcome with moving and several targets (issue 11)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from matplotlib.figure import Figure

from comms.cli.replay import MapDrawing, replay_main
from comms.wire.recording import MissionView, format_outcome
from swarm.params import SearchParams

PARAMS = SearchParams(b=10, targets=2, target_D=0.05, filter_D=0.05)
TRACKS = [[[0.0, 2.0, 3.0], [5.0, 2.4, 3.6], [9.0, 3.1, 4.0]], [[0.0, 7.0, 7.0], [9.0, 6.2, 7.5]]]
STATUS: dict[str, Any] = {
    "found": True,
    "correct": False,
    "within_one": True,
    "declared_by": 1,
    "search_time": 9.0,
    "declared_cell": [6, 8],
    "target": [3, 4],
    "targets": [
        {"cell": [3, 4], "found_time": 9.0, "found_by": 0},
        {"cell": [6, 7], "found_time": None, "found_by": None},
    ],
    "declarations": [
        {"time": 9.0, "drone": 0, "cell": [3, 4], "target": 0, "within_one": True},
        {"time": 9.0, "drone": 1, "cell": [6, 8], "target": None, "within_one": True},
    ],
    "false_declarations": 1,
    "repeated_declarations": 0,
    "target_tracks": TRACKS,
    "drones": [],
}


def _drawn(status: dict[str, Any]) -> dict[str, list[Any]]:
    view = MissionView(3, PARAMS)
    view.apply({"t": 1.0, "type": "status", "status": status})
    drawing = MapDrawing(Figure().add_subplot(), PARAMS.b)
    drawing.update(view)
    lines: dict[str, list[Any]] = {}
    for line in drawing.marks:
        lines.setdefault(line.get_marker() if line.get_linestyle() == "None" else "track", []).append(line)
    return lines


def test_the_tracks_the_targets_and_the_declarations_are_drawn():
    drawn = _drawn(STATUS)
    tracks = drawn["track"]
    assert [list(t.get_xdata()) for t in tracks] == [[2.0, 2.4, 3.1], [7.0, 6.2]]
    assert [list(t.get_ydata()) for t in tracks] == [[3.0, 3.6, 4.0], [7.0, 7.5]]
    stars = drawn["*"]
    assert [(s.get_xdata()[0], s.get_ydata()[0], s.get_color()) for s in stars] == [
        (3, 4, "tab:green"),  # found
        (6, 7, "tab:red"),  # still sought
    ]
    squares = drawn["s"]
    assert [(s.get_xdata()[0], s.get_ydata()[0]) for s in squares] == [(3, 4), (6, 8)]
    labels = [line.get_label() for lines in drawn.values() for line in lines if not line.get_label().startswith("_")]
    assert sorted(labels) == ["declared", "target", "target found", "target track"]  # one legend entry a kind


@pytest.mark.parametrize(
    "damage",
    [
        [[[0.0, 2.0, float("nan")]], TRACKS[1]],
        [[[0.0, 2.0, 30.0]], TRACKS[1]],  # off the grid
        [[[0.0, 2.0]], TRACKS[1]],
        ["a track", TRACKS[1]],
    ],
)
def test_a_damaged_track_is_not_drawn_and_the_others_are(damage: list[Any]):
    drawn = _drawn({**STATUS, "target_tracks": damage})
    assert [list(t.get_xdata()) for t in drawn["track"]] == [[7.0, 6.2]]
    assert len(drawn["*"]) == 2


def test_a_one_target_status_draws_as_before():
    one = {k: v for k, v in STATUS.items() if k not in ("targets", "declarations", "target_tracks")}
    drawn = _drawn(one)
    assert "track" not in drawn
    ((star,),) = [drawn["*"]]
    assert (star.get_xdata()[0], star.get_ydata()[0], star.get_color()) == (3, 4, "tab:red")
    ((square,),) = [drawn["s"]]
    assert (square.get_xdata()[0], square.get_ydata()[0]) == (6, 8)


def test_the_outcome_line_counts_the_targets_found_and_the_false_declarations():
    assert format_outcome(STATUS) == "outcome: 1 of 2 targets found by t = 9.0; 1 false declaration(s)"
    all_found = {**STATUS, "correct": True, "false_declarations": 0}
    all_found["targets"] = [{**t, "found_time": 9.0} for t in STATUS["targets"]]
    assert format_outcome(all_found) == "outcome: all 2 targets found by t = 9.0; 0 false declaration(s)"


def test_replay_draws_a_recording_of_moving_targets(tmp_path: Path):
    header = {"format": "swarm-search-recording", "version": 2, "mission": 3, "params": PARAMS.to_dict()}
    header["secure"] = True
    path = tmp_path / "recording.jsonl"
    path.write_text(json.dumps(header) + "\n" + json.dumps({"t": 1.0, "type": "status", "status": STATUS}) + "\n")
    assert replay_main([str(path), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "final.png").stat().st_size > 0
