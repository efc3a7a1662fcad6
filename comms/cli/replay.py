"""``replay``: draw a recording of ``monitor --record`` (:mod:`comms.wire.recording`) with matplotlib, and
the map drawing the monitor's ``--plot`` window shares.

``replay FILE --out DIR`` draws ``DIR/final.png`` (the final fused map with the drones' tracks, last
intents, the declared cell and the target when the status told them, and the maximum probability over
time) and, with ``--gif``, ``DIR/replay.gif`` (the map and tracks as the monitor saw them, ``--frames``
frames at ``--fps``).

A damaged recording is drawn as far as it is valid. A missing file, a missing or malformed header, or a
recording whose first event is already malformed draws nothing: ``replay`` exits with status 2 and names
the line at fault. Past a valid header and at least one valid event, the first malformed line (a last
line cut short by a monitor killed while writing, garbage in the middle, an event that does not apply)
ends the recording: ``replay`` draws the events before it, writes the figures, says on stderr
``replay: FILE: line N: <what is wrong>: drew lines 1-(N-1) of M`` and exits with status 1 (the figures
are there, but they are not the whole mission).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from comms.wire.recording import (
    MissionView,
    Recording,
    RecordingError,
    cell_of,
    finite_number,
    format_outcome,
    load_recording,
)
from swarm.params import SearchParams
from swarm.sensor import Cell

_DRONE_MESSAGES: Final = frozenset({"pose", "intent", "evidence"})


def _drawable_cell(value: Any, b: int) -> Cell | None:
    """``value`` as a cell of the ``b x b`` grid, or None (a damaged status's target is not drawn)."""
    try:
        return cell_of(value, b)
    except (KeyError, TypeError, ValueError):
        return None


def _drawable_track(value: Any, b: int) -> tuple[list[float], list[float]] | None:
    """A status's target track ``[[t, x, y], ...]`` as its x and y, or None if it is not one of the ``b x b``
    grid (a damaged status's track is not drawn)."""
    if not isinstance(value, list) or not value:
        return None
    xs, ys = [], []
    for point in value:
        if not isinstance(point, list) or len(point) != 3:
            return None
        try:
            x, y = finite_number(point[1], "x"), finite_number(point[2], "y")
        except ValueError:
            return None
        if not (-0.5 <= x <= b - 0.5 and -0.5 <= y <= b - 0.5):
            return None
        xs.append(x)
        ys.append(y)
    return xs, ys


def _status_targets(status: dict[str, Any], b: int) -> list[tuple[Cell, bool]]:
    """The drawable targets of a status, each with whether it was found: every one of ``targets`` with
    several, else the one ``target``."""
    several = status.get("targets")
    if not isinstance(several, list):
        target = _drawable_cell(status.get("target"), b)
        return [] if target is None else [(target, bool(status.get("correct")))]
    out = []
    for entry in several:
        cell = _drawable_cell(entry.get("cell"), b) if isinstance(entry, dict) else None
        if cell is not None:
            out.append((cell, entry.get("found_time") is not None))
    return out


class MapDrawing:
    """The fused map with every drone's track, position and intent on ``ax``; :meth:`update` redraws them."""

    def __init__(self, ax: Any, b: int) -> None:
        from swarm.cli.plots import map_axes

        self.ax = ax
        # the title is set on every update
        self.image = map_axes(ax, np.full((b, b), 0.5), "")
        self.drones: dict[int, tuple[Any, Any, Any]] = {}
        self.marks: list[Any] = []

    def _legend(self) -> None:
        # below the map, where it hides no cell
        self.ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=4, frameon=False)

    def update(self, view: MissionView) -> None:
        # the map is indexed [x, y]: transposed, x runs along the horizontal axis
        self.image.set_data(view.threat_map.p.T)
        for drone, state in sorted(view.drones.items()):
            if drone not in self.drones:
                color = f"C{drone % 10}"
                (track,) = self.ax.plot([], [], "-", color=color, lw=1.0, alpha=0.8, label=f"drone {drone}")
                (here,) = self.ax.plot([], [], "o", color=color, ms=6, mec="white")
                (goal,) = self.ax.plot([], [], "x", color=color, ms=7, mew=2)
                self.drones[drone] = (track, here, goal)
                self._legend()
            track, here, goal = self.drones[drone]
            cells = [cell for _, cell in state.track]
            track.set_data([c[0] for c in cells], [c[1] for c in cells])
            here.set_data([cells[-1][0]] if cells else [], [cells[-1][1]] if cells else [])
            goal.set_data(*(([state.intent[0][0]], [state.intent[0][1]]) if state.intent else ([], [])))
        if view.status is not None and not self.marks:
            self._draw_outcome(view.status, view.b)
            self._legend()
        cell, p = view.max_probability()
        self.ax.set_title(f"t = {view.mission_time():.1f}   max P {p:.3f} at {cell}", fontsize=9)

    def _draw_outcome(self, status: dict[str, Any], b: int) -> None:
        """The targets (their tracks when they moved; found ones green with several) and the declared cells."""
        labels: set[str] = set()

        def once(label: str) -> str | None:  # one legend entry per kind
            if label in labels:
                return None
            labels.add(label)
            return label

        tracks = status.get("target_tracks")
        for track in tracks if isinstance(tracks, list) else []:
            drawn = _drawable_track(track, b)
            if drawn is not None:
                self.marks += self.ax.plot(*drawn, "--", color="tab:red", lw=1.0, alpha=0.8, label=once("target track"))
        several = isinstance(status.get("targets"), list)
        for target, found in _status_targets(status, b):
            color, label = ("tab:green", "target found") if several and found else ("tab:red", "target")
            self.marks += self.ax.plot(*target, "*", color=color, ms=14, mec="white", label=once(label))
        declarations = status.get("declarations")
        if isinstance(declarations, list):
            declared = [_drawable_cell(d.get("cell"), b) for d in declarations if isinstance(d, dict)]
        else:
            declared = [_drawable_cell(status.get("declared_cell"), b)]
        for cell in declared:
            if cell is not None:
                style = {"mfc": "none", "mec": "tab:orange", "ms": 12, "mew": 2}
                self.marks += self.ax.plot(*cell, "s", **style, label=once("declared"))


def _frame(figure: Any) -> Any:
    from PIL import Image

    figure.canvas.draw()
    rgba = np.asarray(figure.canvas.buffer_rgba())
    return Image.fromarray(rgba[..., :3]).quantize(colors=128)


def replay(recording: Recording, out: Path | str, gif: bool = False, fps: float = 10.0, frames: int = 60) -> list[Path]:
    """Draw ``recording`` into folder ``out``: ``final.png``, and ``replay.gif`` with ``gif``; the paths written.

    The GIF has ``frames`` frames evenly spaced in wall time from the first drone message recorded to the
    last, ``fps`` a second (consecutive equal frames are merged into a longer one). The events are
    :func:`load_recording`'s, the valid ones (a recording that stopped at a malformed line is drawn up
    to it); an event that does not apply (a :class:`Recording` built otherwise) raises
    :class:`RecordingError` before anything is written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if gif and not (frames >= 1 and fps > 0):
        raise ValueError(f"frames={frames}, fps={fps}: a GIF needs at least one frame and fps > 0")
    out = Path(out)
    view = recording.view()
    # the frames span the drones' messages: not the wait for the mission to start, nor the end's settling
    moments = [float(event["t"]) for _, event in recording.events if event.get("type") in _DRONE_MESSAGES]
    times = list(np.linspace(min(moments, default=0.0), max(moments, default=0.0), frames)) if gif else []
    movie = Figure(figsize=(5, 5), dpi=80, layout="constrained")
    FigureCanvasAgg(movie)  # the frames are read from its pixels
    drawing = MapDrawing(movie.add_subplot(), view.b)
    images = []
    timeline: list[tuple[float, float]] = []
    for line, event in recording.events:
        while times and float(event["t"]) > times[0]:
            times.pop(0)
            drawing.update(view)
            images.append(_frame(movie))
        recording.apply(view, line, event)
        if event.get("type") == "evidence":
            timeline.append((view.t, view.max_probability()[1]))
    for _ in times:
        drawing.update(view)
        images.append(_frame(movie))
    figure = Figure(figsize=(11, 4.8), layout="constrained")
    ax_map, ax_p = figure.subplots(1, 2, width_ratios=(1.1, 1))
    final = MapDrawing(ax_map, view.b)
    final.update(view)
    figure.colorbar(final.image, ax=ax_map, shrink=0.8, label="P (target present)")
    if timeline:
        ax_p.plot(*zip(*timeline), "-", color="tab:blue")
    ax_p.set_xlabel("monitor wall time (s)")
    ax_p.set_ylabel("max P of the fused map")
    ax_p.set_ylim(0.0, 1.02)
    ax_p.grid(alpha=0.3)
    outcome = format_outcome(view.status) if view.status is not None else "no status recorded"
    ax_p.set_title(outcome.removeprefix("outcome: "), fontsize=8, wrap=True)
    figure.suptitle(f"mission {view.mission}: {len(view.drones)} drone(s)", fontsize=10)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "final.png"]
    figure.savefig(written[0], dpi=100)
    if gif:
        written.append(out / "replay.gif")
        images[0].save(written[1], save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return written


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``replay`` (and its parser's description)."""
    from swarm.cli.options import integer, real

    parser.description = "Draw a recording of monitor --record."
    parser.add_argument("file", type=Path, help="a recording made by monitor --record")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the figures")
    parser.add_argument("--gif", action="store_true", help="also write an animated GIF (DIR/replay.gif)")
    parser.add_argument(
        "--fps", type=real(0, 100, lo_open=True), default=10.0, help="frames per second of the GIF (default: 10)"
    )
    parser.add_argument(
        "--frames", type=integer(1, 10_000), default=60, help="number of frames of the GIF (default: 60)"
    )


RECORDING_BYTES_PER_BYTE: Final = 12
"""Memory per byte of a recording while it is read: its text, its lines and their parsed objects."""
FRAME_BYTES: Final = 400 * 400 * 4
"""Memory of one GIF frame held (a 400 x 400 picture, with its RGBA copy while it is made)."""
_HEADER_LIMIT: Final = 1 << 20


def _header_params(path: Path) -> SearchParams | None:
    """The parameters of the recording's header line (None if it cannot be read: :func:`load_recording`
    then says why)."""
    try:
        with path.open(encoding="utf-8") as file:
            line = ""
            while not line.strip():
                line = file.readline(_HEADER_LIMIT)
                if not line:
                    return None
        header = json.loads(line)
        return SearchParams(**header["params"])
    except Exception:  # any damage is load_recording's to report
        return None


def check_replay(args: argparse.Namespace) -> None:
    """``replay``'s checks before anything is read or drawn: the recording a regular file, ``--out`` a folder
    that can be written, the memory of the recording, its maps and the GIF's frames; ValueError naming
    the file or the option."""
    from swarm.cli.options import check_memory, check_output_dir, estimate_memory
    from swarm.files import check_input_file

    if not (math.isfinite(args.fps) and 0 < args.fps <= 100):
        raise ValueError(f"--fps={args.fps}: must be in (0, 100]")
    if not 1 <= args.frames <= 10_000:
        raise ValueError(f"--frames={args.frames}: must be in [1, 10000]")
    size = check_input_file("", args.file)
    check_output_dir("--out", args.out)
    params = _header_params(args.file)
    estimate = estimate_memory(params if params is not None else SearchParams(), maps_per_drone=3.0)
    if params is None:
        estimate.parts = {"--workers": 0.0}
    estimate.parts[str(args.file)] = float(RECORDING_BYTES_PER_BYTE) * size
    estimate.parts["--frames"] = float(FRAME_BYTES) * args.frames if args.gif else 0.0
    estimate.blame["--b"] = f"{args.file}: line 1: params b={estimate.blame['--b'].split('=')[-1]}"
    estimate.blame["--frames"] = f"--frames={args.frames}"
    estimate.blame[str(args.file)] = f"{args.file}: {size} bytes"
    check_memory(estimate)


def replay_main(argv: Sequence[str] | None = None) -> int:
    """``replay`` on ``argv``: see :func:`replay_command`."""
    from swarm.cli.options import CommandParser

    parser = CommandParser(prog="swarm-search replay", error_prefix="replay")
    add_replay_arguments(parser)
    return replay_command(parser.parse_args(argv))


def replay_command(args: argparse.Namespace) -> int:
    """``replay`` on arguments parsed by a parser set up with :func:`add_replay_arguments`: draw a recording;
    0 when drawn whole, 1 when drawn up to a malformed line (named on stderr), 2 for bad flags, a missing
    file, a malformed header or no valid event (nothing written)."""
    from swarm.cli.options import one_line

    try:
        check_replay(args)
        recording = load_recording(args.file)
        written = replay(recording, args.out, gif=args.gif, fps=args.fps, frames=args.frames)
    except (RecordingError, ValueError) as error:
        print(f"replay: {one_line(error)}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"replay: {args.file}: out of memory reading or drawing it", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    stop = recording.stopped_at
    if stop is None:
        return 0
    print(
        f"replay: {recording.path}: line {stop.line}: {one_line(stop.problem)}: "
        f"drew lines 1-{stop.line - 1} of {recording.lines}",
        file=sys.stderr,
    )
    return 1
