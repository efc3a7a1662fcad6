"""The command-line options of the model, shared by every command that runs one (``run``, ``mc``,
``swarm-mc``, ``scaling``, ``world``, ``agent``, ``launch``, ``monitor``): one definition, so that every
parameter reaches every process.

Every field of :class:`~swarm.params.SearchParams` is an option (``--a 4``, ``--pfa-model literal``,
``--t-max 3000``, ``--target-D 0.05``) whose help text is the field's docstring, plus ``--preset`` and the
drifts as pairs (``--target-drift VX,VY``, ``--filter-drift VX,VY``); the policy is ``--policy``
with ``--policy-arg KEY=VALUE`` for its keyword arguments.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import itertools
import json
import math
import os
import tempfile
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path
from typing import Any, Final, NoReturn, get_args

import numpy as np
import psutil

from swarm.kernels import COMPILED
from swarm.params import PRESETS, SearchParams, preset
from swarm.policies import POLICIES, PolicyKwargs, make_policy

# --- errors: one line, exit status 2 ---------------------------------------------------------------


class CommandParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose errors are one line on stderr and exit status 2.

    The line is ``<prefix>: <option>: <why>``: ``prefix`` is ``error_prefix`` when given (``launch``,
    ``monitor``, ...), otherwise ``<prog>: error`` (``swarm-search run: error``); argparse's own
    ``argument --x: ...`` loses its ``argument``. Subparsers are of the same class.
    """

    def __init__(self, *args: Any, error_prefix: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.error_prefix = error_prefix

    def fail(self, message: str) -> NoReturn:
        """Print ``message`` as the one line and exit with status 2."""
        prefix = self.error_prefix if self.error_prefix is not None else f"{self.prog}: error"
        self.exit(2, f"{prefix}: {one_line(message)}\n")

    def error(self, message: str) -> NoReturn:
        self.fail(message.removeprefix("argument "))


def one_line(message: object) -> str:
    """``message`` as one line (newlines and runs of blanks become one space)."""
    return " ".join(str(message).split())


# --- option values (argparse ``type=`` converters) ---------------------------------------------------


def _number_text(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _bounds(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{_number_text(lo)}, {_number_text(hi)}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_number_text(lo)}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {_number_text(hi)}"
    return ""


def integer(lo: int | None = None, hi: int | None = None, what: str = "an integer") -> Callable[[str], int]:
    """A converter to an ``int`` in ``[lo, hi]`` (None: unbounded), or :class:`argparse.ArgumentTypeError`."""
    bounds = _bounds(lo, hi, False, False)
    need = f"must be {what}" + (f" {bounds}" if bounds else "")

    def convert(text: str) -> int:
        try:
            value = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{need}, got {text!r}") from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"{need}, got {text!r}")
        return value

    convert.__name__ = "integer"
    return convert


def real(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    inf: bool = False,
    unit: str = "",
) -> Callable[[str], float]:
    """A converter to a ``float`` within the bounds (``*_open``: the bound excluded); never NaN, and never
    infinite unless ``inf`` (then ``inf`` is allowed, e.g. for "no limit"). Raises
    :class:`argparse.ArgumentTypeError`."""
    bounds = _bounds(lo, hi, lo_open, hi_open)
    kind = "a number" if inf else "a finite number"
    need = f"must be {kind}{unit}" + (f" {bounds}" if bounds else "") + (" (inf: no limit)" if inf else "")

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{need}, got {text!r}") from None
        ok = not math.isnan(value) and (inf or math.isfinite(value))
        if ok and lo is not None:
            ok = value > lo if lo_open else value >= lo
        if ok and hi is not None:
            ok = value < hi if hi_open else value <= hi
        if not ok:
            raise argparse.ArgumentTypeError(f"{need}, got {text!r}")
        return value

    convert.__name__ = "real"
    return convert


SEED: Final = integer(0, what="an integer seed")
"""Seeds: NumPy's :class:`~numpy.random.SeedSequence` takes integers >= 0."""
COUNT: Final = integer(1)
"""Counts of runs, workers, drones: integers >= 1."""


def cell(text: str) -> tuple[int, int]:
    """``X,Y`` as a cell (the grid's bounds are checked with the parameters: :func:`check_cell`)."""
    try:
        x, y = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a cell as X,Y (e.g. 35,60)") from None
    return x, y


def velocity(text: str) -> tuple[float, float]:
    """``VX,VY`` as two finite numbers (a drift, cells per unit of time)."""
    try:
        vx, vy = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a drift as VX,VY (e.g. 0.01,-0.02)") from None
    if not (math.isfinite(vx) and math.isfinite(vy)):
        raise argparse.ArgumentTypeError(f"{text!r}: both components must be finite numbers")
    return vx, vy


DRIFT_OPTIONS: Final = {
    "target_drift": ("target_drift_x", "target_drift_y"),
    "filter_drift": ("filter_drift_x", "filter_drift_y"),
}
"""``--target-drift VX,VY`` and ``--filter-drift VX,VY``: the two fields of a drift in one option (the only
option of those fields)."""
PAIRED: Final = {name: whose for whose, axes in DRIFT_OPTIONS.items() for name in axes}
"""The option (of :data:`DRIFT_OPTIONS`) of each field that is one half of a pair."""


def check_targets(value: tuple[int, int] | Sequence[tuple[int, int]] | None, params: SearchParams) -> None:
    """ValueError naming ``--target`` unless ``value`` is None (drawn), one cell with one target, or
    ``--targets`` distinct cells of the grid."""
    if value is None:
        return
    cells = [value] if isinstance(value[0], int) else list(value)
    for cell in cells:
        check_cell("--target", cell, params)  # type: ignore[arg-type]
    if len(cells) != params.targets or len(set(cells)) != len(cells):
        raise ValueError(
            f"--target: {len(cells)} cells, {len(set(cells))} distinct: give --targets={params.targets} distinct "
            "cells X,Y;X,Y;..."
        )


def check_cell(option: str, value: tuple[int, int] | None, params: SearchParams) -> None:
    """ValueError naming ``option`` unless ``value`` (None: drawn) is a cell of the ``b x b`` grid."""
    if value is None:
        return
    x, y = value
    if not (0 <= x < params.b and 0 <= y < params.b):
        raise ValueError(
            f"{option}={x},{y}: is off the {params.b} x {params.b} grid (X and Y must be in [0, {params.b - 1}])"
        )


# --- files --------------------------------------------------------------------------------------------


MAX_KEY_BYTES: Final = 4096
"""Largest key file read (a key is a few dozen bytes; a bigger file is not a key)."""


def check_output_file(option: str, path: Path | str) -> None:
    """ValueError naming ``option`` unless file ``path`` can be written (its folder exists); nothing is left
    behind: an existing file is opened for appending, not changed, and a new one is created and removed."""
    path = Path(path)
    shown = f"{option}={path}"
    if path.is_dir():
        raise ValueError(f"{shown}: is a directory")
    folder = path.parent
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise ValueError(f"{shown}: its folder {folder} {what}")
    try:
        if path.exists():
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND | getattr(os, "O_NONBLOCK", 0)))
        else:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            path.unlink()
    except OSError as error:
        raise ValueError(f"{shown}: cannot write it: {error.strerror}") from None


def check_output_dir(option: str, path: Path | str) -> None:
    """ValueError naming ``option`` unless folder ``path`` exists and can be written in, or can be made
    (its nearest existing ancestor is a folder that can be written in); nothing is created."""
    path = Path(path)
    shown = f"{option}={path}"
    if path.exists() and not path.is_dir():
        raise ValueError(f"{shown}: exists and is not a folder")
    here = path.absolute()
    existing = next((p for p in (here, *here.parents) if p.exists()), None)
    if existing is None:  # pragma: no cover - the root exists
        raise ValueError(f"{shown}: no folder of it exists")
    if not existing.is_dir():
        raise ValueError(f"{shown}: {existing} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".swarm-search-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as error:
        raise ValueError(f"{shown}: cannot write in {existing}: {error.strerror}") from None


def check_plot_file(option: str, path: Path | str) -> None:
    """:func:`check_output_file`, and a file name whose extension matplotlib can write (none: PNG)."""
    check_output_file(option, path)
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix:
        from matplotlib.backend_bases import FigureCanvasBase

        formats = FigureCanvasBase.get_supported_filetypes()
        if suffix not in formats:
            raise ValueError(
                f"{option}={path}: matplotlib cannot write .{suffix} files (use {', '.join(sorted(formats))})"
            )


# --- memory -------------------------------------------------------------------------------------------


_FLOAT: Final = 8
ROW_BYTES: Final = 4096
"""Memory a Monte Carlo holds per run (its result row, its seed, its share of the chunks)."""
WORKER_BYTES: Final = 40 * 2**20
"""Memory of one more worker process of a pool (forked: most of the parent's pages are shared)."""
PROCESS_BYTES: Final = 100 * 2**20
"""Memory of one more interpreter started afresh (NumPy, Zenoh): a child of ``launch``."""


def format_bytes(n: float) -> str:
    """``n`` bytes as ``12.3 GB`` (powers of 1024)."""
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1024 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else (f"{n:.1f} {unit}" if n < 1024 else f"{n:.3g} {unit}")
        n /= 1024
    raise AssertionError  # pragma: no cover


@dataclass
class MemoryEstimate:
    """What a command's arrays need, in bytes, by the option that sets each part (see :func:`estimate_memory`)."""

    parts: dict[str, float]
    """Bytes by part: ``--b`` (the drones' maps), ``--A`` (the expected gain's candidates), the windows
    (``--update-window``, ``--gain-window``, ``--sensing-radius-factor``: kernels), ``--lam`` (the false
    alarms of a batch of scans), ``--policy-arg spacing`` (a sweep's route), ``--runs`` (the results
    held), ``--workers`` (the processes themselves)."""
    blame: dict[str, str]
    """For each part, the option (with its value) to name when the part is too large."""
    scaled: dict[str, tuple[float, str]]
    """For a part that is many copies (one per drone, per process): the bytes of one copy and the option
    to name instead when one copy fits (``--drones``, ``--workers``)."""

    @property
    def total(self) -> float:
        return sum(self.parts.values())

    def __add__(self, other: MemoryEstimate) -> MemoryEstimate:
        parts = {name: self.parts.get(name, 0.0) + other.parts.get(name, 0.0) for name in {*self.parts, *other.parts}}
        return MemoryEstimate(parts, {**other.blame, **self.blame}, {**other.scaled, **self.scaled})

    def culprit(self, available: float = math.inf) -> str:
        """The option (with its value) of the largest part: the count of copies when one copy fits in half
        of ``available`` bytes."""
        part = max(self.parts, key=lambda name: self.parts[name])
        if part in self.scaled and self.scaled[part][0] * 2 <= available:
            return self.scaled[part][1]
        return self.blame.get(part, part)


def _disc_cells(radius: float) -> float:
    """An upper bound on the cells of a disc of ``radius`` cells (``π (r + 1)²``)."""
    return math.pi * (radius + 1.0) ** 2


def estimate_memory(
    params: SearchParams,
    *,
    drones: int = 1,
    maps_per_drone: float = 1.0,
    processes: int = 1,
    policy: str = "intermittent",
    policy_kwargs: PolicyKwargs | None = None,
    runs: int = 0,
    process_bytes: int = WORKER_BYTES,
) -> MemoryEstimate:
    """An estimate (from above) of the memory ``processes`` processes need, each holding ``drones`` drones'
    maps (``maps_per_drone`` b x b maps each: a :class:`~swarm.threatmap.ThreatMap` is one), with policy
    ``policy``, plus ``runs`` result rows in the parent and ``process_bytes`` per process but the first.

    A map holds a ``(b + 2 pad)²`` padded array of probabilities and at most three ``b²`` float64 arrays (the
    log-odds, the record of its own evidence, the cells' entropies once asked for), and two more while it is
    made (the temporaries of its first probabilities; measured: ``tests/test_bad_input.py``), ``pad`` the gain
    window's reach; a moving filter's prediction three more per process (the maps share them);
    a decision among ``k`` candidates (``A`` plus a team's or ``global_candidates``) holds twelve float64
    values a candidate while they are drawn (measured: ten), and their expected gain six
    ``k x π (gain_window a / R0)²`` arrays more on the NumPy path (the compiled kernels of
    :mod:`swarm.kernels` stream the window); each window's kernel about eight ``(2 r + 1)²`` arrays.
    """
    kwargs = dict(policy_kwargs or {})
    p = params
    b = p.b
    reach = {
        "--update-window": p.update_window * p.a / p.R0,
        "--gain-window": p.gain_window * p.a / p.R0,
        "--sensing-radius-factor": p.sensing_radius / p.R0,
    }
    pad = math.floor(reach["--gain-window"])
    one_map = _FLOAT * ((b + 2.0 * pad) ** 2 + 5.0 * b * b)
    gain_cells = _disc_cells(reach["--gain-window"])
    candidates = 9.0 if policy == "infotaxis" else (float(p.A) if policy == "intermittent" else 1.0)
    extra = kwargs.get("global_candidates", 0)
    if policy == "intermittent" and isinstance(extra, int) and not isinstance(extra, bool) and extra > 0:
        candidates += extra
    per_drone: dict[str, float] = {"--b": maps_per_drone * one_map}
    # the false alarms of one batch of scans: a scan index, a cell and a disc index each, and copies
    batch = min(max(1.0, p.n), max(1.0, math.ceil(p.t_max / p.tau0)))
    per_drone["--lam"] = 0.0 if p.lam == 0 else 8.0 * _FLOAT * p.lam * batch
    spacing = kwargs.get("spacing")
    if policy == "sweep":
        step = 2.0 * p.L0 if spacing is None else _as_float(spacing)
        if step is not None and step > 0:
            lanes = b * p.R0 / step + 1.0
            per_drone["--policy-arg spacing"] = 2.0 * 200.0 * lanes * lanes  # two passes of Python tuples
    # one workspace per process (policies share it), one kernel of each window
    per_process = {name: drones * value for name, value in per_drone.items()}
    per_process["--A"] = _FLOAT * candidates * (12.0 + (0.0 if COMPILED else 6.0 * gain_cells))
    if p.filter_moves:
        per_process["--b"] += _FLOAT * 3.0 * b * b
    for option, radius in reach.items():
        per_process[option] = 8.0 * _FLOAT * (2.0 * math.floor(radius) + 1.0) ** 2
    parts = {name: processes * value for name, value in per_process.items()}
    parts["--runs"] = float(ROW_BYTES) * runs
    parts["--workers"] = float(process_bytes) * max(0, processes - 1)
    with_a = f"(with --a={p.a:g}, --R0={p.R0:g})"
    # the candidates' part is A (or global_candidates) times the gain window's cells: name the one
    # furthest from the paper's (16 candidates, 1963 cells)
    if gain_cells / _disc_cells(24.0) > candidates / 16.0:
        many = "--gain-window"
    else:
        many = f"--A={p.A}" if candidates <= p.A + 9 else f"--policy-arg global_candidates={extra}"
    blame = {
        "--b": f"--b={b}",
        "--A": many,
        "--update-window": f"--update-window={p.update_window:g} {with_a}",
        "--gain-window": f"--gain-window={p.gain_window:g} {with_a}",
        "--sensing-radius-factor": f"--sensing-radius-factor={p.sensing_radius_factor:g} {with_a}",
        "--lam": f"--lam={p.lam:g}",
        "--policy-arg spacing": f"--policy-arg spacing={spacing}",
        "--runs": f"--runs={runs}",
        "--workers": f"--workers={processes}",
    }
    if many == "--gain-window":
        blame["--A"] = blame["--gain-window"]
    scaled: dict[str, tuple[float, str]] = {}
    for name, value in per_process.items():
        one = per_drone.get(name, value)
        if drones > 1 and name in per_drone:
            scaled[name] = (one, f"--drones={drones} (with {blame[name]})")
        elif processes > 1:
            scaled[name] = (value, f"--workers={processes} (with {blame[name]})")
    return MemoryEstimate(parts, blame, scaled)


def _as_float(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def check_memory(estimate: MemoryEstimate, available: int | None = None) -> None:
    """ValueError naming the option most to blame when ``estimate`` exceeds ``available`` bytes (None: the
    memory this machine has available, ``psutil.virtual_memory().available``)."""
    if available is None:
        available = int(psutil.virtual_memory().available)
    if estimate.total <= available:
        return
    raise ValueError(
        f"{estimate.culprit(available)}: needs about {format_bytes(estimate.total)} of memory, more than the "
        f"{format_bytes(available)} available on this machine"
    )


# --- policies -----------------------------------------------------------------------------------------


def check_policy(policy: str, params: SearchParams, kwargs: PolicyKwargs, given: Sequence[str] = ()) -> None:
    """ValueError naming ``--policy-arg`` (or ``--policy``) unless ``policy`` takes ``kwargs`` with ``params``.

    Builds the policy once, as the runs will; also refuses a Lévy walk whose shortest jump cannot stay on
    the grid (every jump would be drawn again, for ever).
    """
    option = "--policy-arg " + " ".join(given) if given else f"--policy={policy}"
    l_min = _as_float(kwargs.get("l_min"))
    longest = (params.b - 1) * params.R0
    if policy == "levy" and l_min is not None and l_min >= longest:
        raise ValueError(
            f"--policy-arg l_min={kwargs['l_min']}: must be < (b-1)*R0 = {longest:g}, or no jump stays on the grid"
        )
    try:
        make_policy(policy, params, np.random.default_rng(0), **kwargs)
    except (ValueError, TypeError, OverflowError) as error:
        raise ValueError(f"{option}: {error}") from None


@lru_cache(maxsize=1)
def _field_docs() -> dict[str, str]:
    """Attribute docstrings of :class:`SearchParams`, read from its source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(SearchParams)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, following in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def option_name(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_param_options(parser: argparse.ArgumentParser) -> None:
    """Add one option per :class:`SearchParams` field (the two of a drift together: ``--target-drift VX,VY``,
    ``--filter-drift VX,VY``), plus ``--preset``."""
    group = parser.add_argument_group("model parameters (defaults: the paper's)")
    group.add_argument("--preset", choices=sorted(PRESETS), default="paper", help="named parameter set")
    docs = _field_docs()
    hints = inspect.get_annotations(SearchParams, eval_str=True)
    for f in fields(SearchParams):
        if f.name in PAIRED:
            continue
        kind = hints[f.name]
        choices = get_args(kind) or None
        # NaN and inf are refused here; each field's range is SearchParams' (params_from_args)
        convert = integer() if kind is int else (str if choices else real())
        group.add_argument(
            option_name(f.name),
            dest=f"param_{f.name}",
            type=convert,
            choices=choices,
            default=None,
            metavar=None if choices else f.name.upper(),
            help=f"{docs.get(f.name, '')} (default: {f.default})",
        )
    for whose, axes in DRIFT_OPTIONS.items():
        group.add_argument(
            option_name(whose),
            dest=f"param_{whose}",
            type=velocity,
            default=None,
            metavar="VX,VY",
            help=f"{docs.get(axes[0], '').replace(' along x', ' along x and y')} (default: 0.0,0.0; a negative VX "
            f"after '=': {option_name(whose)}=-0.1,0.2)",
        )


def params_from_args(args: argparse.Namespace) -> SearchParams:
    """The :class:`SearchParams` an argument namespace asks for (raises ``ValueError`` naming the option)."""
    changes = {
        f.name: getattr(args, f"param_{f.name}")
        for f in fields(SearchParams)
        if f.name not in PAIRED and getattr(args, f"param_{f.name}") is not None
    }
    for whose, axes in DRIFT_OPTIONS.items():
        pair = getattr(args, f"param_{whose}", None)
        if pair is not None:
            changes.update(zip(axes, pair))
    try:
        return preset(args.preset, **changes)
    except ValueError as error:
        # SearchParams' messages start with the field: "a=-1.0 is out of range: ..."
        name = str(error).split("=", 1)[0]
        if name in {f.name for f in fields(SearchParams)}:
            raise ValueError(f"{option_name(PAIRED.get(name, name))}: {error}") from None
        raise


TEAM_DECLARERS: Final = 2
"""``--declarers`` of a team that may hold a liar, unless the flag is given: the processes' teams (any drone may
be compromised) and the simulator's teams with ``--byzantine`` liars (design §7.1)."""


def team_declarers(args: argparse.Namespace, params: SearchParams, team: int) -> SearchParams:
    """``params`` with :data:`TEAM_DECLARERS` declarers for a team of ``team`` drones when ``--declarers`` is not
    given, for one static target. One drone's missions keep one (nobody else could confirm), and so do moving
    targets (a moving target's cell changes between two drones' declarations, which then rarely name the same
    cell) and several targets (there a mission of processes in lockstep is not yet the simulator's bit for bit
    with two declarers: design §7.1); ``--declarers 2`` still turns it on for them."""
    if getattr(args, "param_declarers", None) is not None or team < 2:
        return params
    if params.target_moves or params.targets > 1:
        return params
    return params.with_(declarers=TEAM_DECLARERS)


def param_flags(params: SearchParams) -> list[str]:
    """The options that give ``params`` to another process (every field that differs from the default)."""
    default = SearchParams()
    flags = []
    for f in fields(SearchParams):
        value = getattr(params, f.name)
        if value != getattr(default, f.name) and f.name not in PAIRED:
            flags += [option_name(f.name), repr(value) if isinstance(value, float) else str(value)]
    for whose, axes in DRIFT_OPTIONS.items():
        pair = [getattr(params, name) for name in axes]
        if pair != [getattr(default, name) for name in axes]:
            # one word, OPTION=VX,VY: a negative VX after a space would read as an option
            flags.append(f"{option_name(whose)}={','.join(repr(float(v)) for v in pair)}")
    return flags


def add_policy_options(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, default: str = "intermittent"
) -> None:
    """``--policy NAME`` and ``--policy-arg KEY=VALUE`` (repeatable), read by :func:`policy_kwargs_from_args`."""
    parser.add_argument(
        "--policy", choices=sorted(POLICIES), default=default, help=f"search policy (default: {default})"
    )
    parser.add_argument(
        "--policy-arg",
        action="append",
        type=policy_arg,
        default=[],
        metavar="KEY=VALUE",
        help="policy keyword argument, e.g. neighbours=4 (infotaxis), mu=2 (levy), spacing=10 (sweep)",
    )


def policy_kwargs_from_args(args: argparse.Namespace) -> PolicyKwargs:
    """The policy keyword arguments of ``--policy-arg`` options (values read as JSON when they parse)."""
    return parse_policy_args(args.policy_arg)


def policy_arg(text: str) -> str:
    """``--policy-arg``'s converter: ``KEY=VALUE`` with KEY a Python name (kept as the text)."""
    key, sep, _ = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"{text!r}: give KEY=VALUE (e.g. neighbours=4)")
    return text


def parse_policy_args(items: list[str]) -> PolicyKwargs:
    kwargs: PolicyKwargs = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--policy-arg {item!r}: give KEY=VALUE (e.g. neighbours=4)")
        try:
            kwargs[key] = json.loads(value)
        except ValueError:  # not JSON (or an integer too long to read): the text itself
            kwargs[key] = value
    return kwargs
