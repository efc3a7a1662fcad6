"""``swarm-search monitor``: the flags of a monitor, its ``--plot`` window, and the command that joins a
mission and watches it (:class:`~comms.processes.monitor.Monitor`, :func:`~comms.processes.monitor.watch`)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any, Final

from comms.cli.options import (
    add_identity_arguments,
    add_key_arguments,
    add_mission_id_argument,
    add_network_arguments,
    key_from_args,
    network_from_args,
    roster_from_args,
)
from comms.cli.replay import MapDrawing
from comms.net.auth import admitted
from comms.processes.monitor import Monitor, watch
from comms.wire.recording import MissionView
from swarm.cli.options import (
    CommandParser,
    add_param_options,
    check_memory,
    check_output_file,
    estimate_memory,
    one_line,
    params_from_args,
    real,
)

MONITOR_MAPS: Final = 2.0
"""b x b maps of a monitor: the fused view and its drawing."""


def _has_display() -> bool:
    """Whether a window can open: on X11/Wayland systems a display must be named; elsewhere there is one."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


_NON_INTERACTIVE: Final = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})


class LivePlot:
    """A matplotlib window of a :class:`MissionView`; open one with :func:`open_live_plot`."""

    def __init__(self, plt: Any, view: MissionView) -> None:
        self.plt = plt
        self.figure = plt.figure(f"swarm-search mission {view.mission}", figsize=(6, 6))
        self.drawing = MapDrawing(self.figure.add_subplot(), view.b)
        plt.show(block=False)

    @property
    def open(self) -> bool:
        """Whether the window is still open (the user may close it; the monitor then goes on without it)."""
        return bool(self.plt.fignum_exists(self.figure.number))

    def draw(self, view: MissionView) -> None:
        """Redraw the window from ``view``."""
        self.drawing.update(view)
        self.figure.canvas.draw_idle()
        self.pump()

    def pump(self) -> None:
        """Let the window handle its events (resizing, closing) without blocking."""
        self.figure.canvas.flush_events()


def open_live_plot(view: MissionView, err: IO[str]) -> LivePlot | None:
    """A window of ``view``, or None, with a warning on ``err``, when no window can open here."""
    if not _has_display():
        print("monitor: --plot: no display (DISPLAY is not set): showing the terminal view only", file=err)
        return None
    try:
        import matplotlib.pyplot as plt

        backend = str(plt.get_backend()).lower()
        if backend in _NON_INTERACTIVE:
            print(f"monitor: --plot: matplotlib's backend {backend!r} cannot open a window: terminal only", file=err)
            return None
        return LivePlot(plt, view)
    except Exception as error:  # a broken GUI toolkit must not cost the monitor
        print(f"monitor: --plot: no window ({error}): showing the terminal view only", file=err)
        return None


def add_monitor_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``monitor``: the mission, its parameters and its key as the other processes have them, the
    network flags (and its parser's description)."""
    parser.description = "Watch (and record) a running mission."
    add_mission_id_argument(parser)
    add_param_options(parser)
    add_key_arguments(parser)
    add_identity_arguments(parser, own=False)
    parser.add_argument("--record", type=Path, metavar="FILE", help="record the mission to FILE (JSON lines)")
    parser.add_argument("--plot", action="store_true", help="also show the map in a matplotlib window")
    parser.add_argument(
        "--interval",
        type=real(0, lo_open=True, unit=" of seconds"),
        default=1.0,
        help="seconds between status blocks (default: 1)",
    )
    parser.add_argument(
        "--duration",
        type=real(0, lo_open=True, inf=True, unit=" of seconds"),
        default=None,
        help="stop after this many seconds (default: at the status)",
    )
    add_network_arguments(parser)


def monitor_main(argv: Sequence[str] | None = None) -> int:
    """``monitor``: 0 when the world's status was seen, 1 when it ended otherwise, 2 for bad flags,
    128 + the signal's number when stopped by SIGINT or SIGTERM."""
    parser = CommandParser(prog="swarm-search monitor", error_prefix="monitor")
    add_monitor_arguments(parser)
    return monitor_command(parser.parse_args(argv))


def monitor_command(args: argparse.Namespace) -> int:
    """``monitor`` on arguments parsed by a parser set up with :func:`add_monitor_arguments`.

    Every flag is checked before the session opens (2 and one line naming the flag): the parameters and
    the memory of their map, the key, the cadence, that ``--record`` can be written, the network flags.
    """
    try:
        params = params_from_args(args)
        check_memory(estimate_memory(params, maps_per_drone=MONITOR_MAPS))
        key = key_from_args(args)
        roster = roster_from_args(args)
        if not (math.isfinite(args.interval) and args.interval > 0):
            raise ValueError(f"--interval={args.interval}: must be a finite number of seconds > 0")
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration={args.duration}: must be a number of seconds > 0")
        if args.record is not None:
            check_output_file("--record", args.record)
        conf = network_from_args(args).zenoh_config()
    except (ValueError, OSError) as error:
        print(f"monitor: {one_line(error)}", file=sys.stderr)
        return 2
    with contextlib.ExitStack() as stack:
        try:
            record = None if args.record is None else stack.enter_context(args.record.open("w", encoding="utf-8"))
        except OSError as error:
            print(f"monitor: --record: {error}", file=sys.stderr)
            return 2
        stack.enter_context(admitted(key, args.mission, conf))  # the mission admits only its key's holders
        monitor = stack.enter_context(Monitor(conf, args.mission, params, key, record, roster))
        monitor.catch_up()
        plot = (lambda view: open_live_plot(view, sys.stderr)) if args.plot else None
        return watch(monitor, args.interval, args.duration, plot)
