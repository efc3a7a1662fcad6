"""Bad command lines: every command checks every option before any work.

Each line of :data:`CASES` runs the real CLI (``python -m swarm.cli ...``) in a subprocess of its own, in
an empty folder of its own, with a hard timeout (none may hang: FIFOs, ``/dev/zero``, busy ports). Each
must exit with status 2 and one line on stderr naming the option (or the file) at fault, without a
traceback, and leave no file behind. The lines run four at a time (they are mostly interpreter startup).

The memory estimate that refuses huge grids and candidate counts is unit-tested at the end.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import socket
import subprocess
import sys
import tracemalloc
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from comms.wire.identity import issue, write_identities
from swarm.cli.dispatch import load_commands
from swarm.cli.options import (
    CommandParser,
    check_memory,
    check_output_dir,
    check_output_file,
    estimate_memory,
    format_bytes,
    integer,
    real,
)
from swarm.files import read_small_file
from swarm.params import SearchParams
from swarm.threatmap import ThreatMap

pytestmark = pytest.mark.slow
"""A hundred command lines run as processes: about half a minute on 2 cores."""

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 20.0
"""Seconds a bad command line may take at most (it is refused before any work)."""
HUGE = str(10**7)
"""A grid side whose maps (about 10^14 float64) no machine holds."""
RAY = importlib.util.find_spec("ray") is not None
"""Whether Ray is installed (the extra ``ray``): see the cases of a listening port that is not a Ray head."""

HEADER = {"format": "swarm-search-recording", "version": 2, "mission": 3, "params": {"b": 10}}


@dataclass(frozen=True)
class Case:
    name: str
    argv: tuple[str, ...]
    names: str
    """What stderr must contain: the option (or the file) at fault."""


def case(name: str, command: str, names: str) -> Case:
    return Case(name, tuple(command.split()), names)


# {d}: the folder of prepared files (see `files`); {busy}: a TCP port held listening during the tests
CASES: list[Case] = [
    # reproduce
    case("reproduce-runs-0", "reproduce --runs 0", "--runs"),
    case("reproduce-sweep-runs-negative", "reproduce --sweep-runs -1", "--sweep-runs"),
    case("reproduce-seed-negative", "reproduce --seed -1", "--seed"),
    case("reproduce-workers-0", "reproduce --workers 0", "--workers"),
    case("reproduce-out-under-a-file", "reproduce --out {d}/plain.txt/sub", "--out"),
    # run
    case("run-a-nan", "run --a nan", "--a"),
    case("run-a-negative", "run --a -1", "--a"),
    case("run-t-max-inf", "run --t-max inf", "--t-max"),
    case("run-eps-out-of-range", "run --eps 0.7", "--eps"),
    case("run-hit-cap-negative", "run --hit-cap -1", "--hit-cap"),
    case("mc-hit-cap-inf", "mc --hit-cap inf", "--hit-cap"),
    case("run-pfa-model-unknown", "run --pfa-model nope", "--pfa-model"),
    case("run-b-not-an-integer", "run --b 50.5", "--b"),
    case("run-b-huge", f"run --b {HUGE}", "--b"),
    case("run-A-huge", "run --A 1000000000", "--A"),
    case("run-lam-huge", "run --lam 1e13", "--lam"),
    case("run-gain-window-huge", "run --gain-window 100000", "--gain-window"),
    case("run-drones-0", "run --drones 0", "--drones"),
    case("run-drones-huge", "run --drones 1000000", "--drones"),
    case("run-seed-negative", "run --seed -1", "--seed"),
    case("run-target-off-grid", "run --target 500,500", "--target"),
    case("run-target-malformed", "run --target 1,2,3", "target"),
    case("run-policy-arg-no-equals", "run --policy-arg foo", "--policy-arg"),
    case("run-policy-arg-unknown", "run --policy infotaxis --policy-arg foo=1", "--policy-arg"),
    case("run-policy-arg-out-of-range", "run --policy infotaxis --policy-arg neighbours=5", "--policy-arg"),
    case("run-policy-arg-levy-l-min", "run --policy levy --policy-arg l_min=1000", "l_min"),
    case("run-policy-arg-sweep-spacing", "run --policy sweep --policy-arg spacing=1e-9", "spacing"),
    case("run-plot-folder-missing", "run --plot {d}/missing/fig.png", "--plot"),
    case("run-plot-a-directory", "run --plot {d}/folder", "--plot"),
    case("run-plot-unknown-format", "run --plot fig.xyz", "--plot"),
    # reliability, phase-study, team-study
    case("reliability-horizon-nan", "reliability --horizon nan", "--horizon"),
    case("reliability-runs-0", "reliability --runs 0", "--runs"),
    case("reliability-out-under-a-file", "reliability --out {d}/plain.txt/table.json", "--out"),
    case("phase-study-a-negative", "phase-study --a-values -1", "--a-values"),
    case("phase-study-a-too-large", "phase-study --a-values 80", "--a-values"),
    case("phase-study-target-off-grid", "phase-study --target 500,500", "--target"),
    case("team-study-b-not-the-papers", "team-study --b 50", "--b"),
    case("team-study-mode-unknown", "team-study --modes nope", "--modes"),
    case("team-study-drones-0", "team-study --drones 0", "--drones"),
    case("mc-exact-with-flux", "mc --preset exact --phase-length flux", "--phase-length"),
    case("mc-exact-on-the-papers-sensor", "mc --pfa-model exact", "--sensor"),
    # mc
    case("mc-runs-0", "mc --runs 0", "--runs"),
    case("mc-runs-negative", "mc --runs -1", "--runs"),
    case("mc-runs-huge", "mc --runs 1000000000000", "--runs"),
    case("mc-workers-0", "mc --workers 0", "--workers"),
    case("mc-seed-negative", "mc --seed -1", "--seed"),
    case("mc-out-under-a-file", "mc --runs 2 --out {d}/plain.txt/out", "--out"),
    case("mc-policy-arg-nan", "mc --policy-arg suspect_radius=NaN", "--policy-arg"),
    case("mc-default-target-off-small-grid", "mc --b 40", "--target"),
    # swarm-mc
    case("swarm-mc-mode-unknown", "swarm-mc --mode telepathy", "telepathy"),
    case("swarm-mc-period-nan", "swarm-mc --period nan", "--period"),
    case("swarm-mc-period-negative", "swarm-mc --period -1", "--period"),
    case("swarm-mc-loss-1", "swarm-mc --loss 1", "--loss"),
    case("swarm-mc-comm-radius-0", "swarm-mc --comm-radius 0", "--comm-radius"),
    case("swarm-mc-latency-inf", "swarm-mc --latency inf", "--latency"),
    case("swarm-mc-drones-0", "swarm-mc --drones 0", "--drones"),
    case("swarm-mc-byzantine-negative", "swarm-mc --byzantine -1", "--byzantine"),
    case("swarm-mc-declarers-beyond-the-team", "swarm-mc --drones 1 --declarers 2", "--declarers"),
    case("mc-declarers-beyond-one-drone", "mc --declarers 2", "--declarers"),
    case("scaling-declarers-beyond-the-smallest-team", "scaling --drones 1 2 --declarers 2", "--declarers"),
    case("team-study-declarers-beyond-the-smallest-team", "team-study --drones 2 4 --declarers 3", "--declarers"),
    case("launch-declarers-beyond-the-team", "launch --drones 1 --declarers 2 --insecure", "--declarers"),
    case(
        "swarm-mc-byzantine-strategy-unknown", "swarm-mc --byzantine 1 --byzantine-strategy lie", "--byzantine-strategy"
    ),
    case("swarm-mc-byzantine-independent", "swarm-mc --byzantine 1 --mode independent", "--byzantine"),
    case("swarm-mc-drones-huge", "swarm-mc --drones 100000", "--drones"),
    case("swarm-mc-links-without-links", "swarm-mc --mode independent --loss 0.1", "--mode"),
    case("swarm-mc-link-unknown", "swarm-mc --link telegraph", "--link"),
    # scaling
    case("scaling-drones-0", "scaling --drones 1 0", "--drones"),
    case("scaling-modes-unknown", "scaling --modes fusion nope", "--modes"),
    case("scaling-runs-0", "scaling --runs 0", "--runs"),
    case("scaling-out-a-file", "scaling --out {d}/plain.txt", "--out"),
    # study
    case("study-d-negative", "study --D 0 -0.1", "--D"),
    case("study-counts-0", "study --counts 1 0", "--counts"),
    case("study-team-1", "study --team 1", "--team"),
    case("study-filter-unknown", "study --filters static psychic", "--filters"),
    case("study-experiment-unknown", "study --experiments weather", "--experiments"),
    case("study-out-a-file", "study --runs 2 --out {d}/plain.txt", "--out"),
    case("study-counts-too-many", "study --b 3 --a 1 --counts 10", "--counts"),
    # several targets
    case("mc-targets-0", "mc --targets 0", "--targets"),
    case("mc-targets-repeated-cells", "mc --targets 2 --target 3,4;3,4", "--target"),
    case("mc-filter-step-negative", "mc --filter-step -1", "--filter-step"),
    # world
    case("world-no-key", "world", "--key-file"),
    case("world-key-file-missing", "world --key-file {d}/missing.key", "--key-file"),
    case("world-key-file-directory", "world --key-file {d}/folder", "--key-file"),
    case("world-key-file-fifo", "world --key-file {d}/fifo", "--key-file"),
    case("world-key-file-dev-zero", "world --key-file /dev/zero", "--key-file"),
    case("world-key-file-too-large", "world --key-file {d}/big.key", "--key-file"),
    case("world-key-file-empty", "world --key-file {d}/empty.key", "--key-file"),
    case("world-key-env-unset", "world --key-env SWARM_SEARCH_TEST_UNSET", "--key-env"),
    case("world-mission-over-u32", "world --insecure --mission 4294967296", "--mission"),
    case("world-mission-negative", "world --insecure --mission -1", "--mission"),
    case("world-drones-over-1000", "world --insecure --drones 1001", "--drones"),
    case("world-seed-negative", "world --insecure --seed -1", "--seed"),
    case("world-config-malformed", "world --insecure -c {d}/bad.json5", "--config"),
    case("world-config-fifo", "world --insecure -c {d}/fifo", "--config"),
    case("world-config-missing", "world --insecure -c {d}/missing.json5", "--config"),
    case("world-listen-port-busy", "world --insecure -l tcp/127.0.0.1:{busy}", "--listen"),
    case("world-listen-port-out-of-range", "world --insecure -l tcp/127.0.0.1:70000", "--listen"),
    case("world-listen-malformed", "world --insecure -l nonsense", "--listen"),
    case("world-connect-port-0", "world --insecure -e tcp/127.0.0.1:0", "--connect"),
    case("world-cfg-malformed", "world --insecure --cfg nope", "--cfg"),
    case("world-cfg-unknown-key", "world --insecure --cfg no/such/key:1", "--cfg"),
    case("world-max-lead-nan", "world --insecure --max-lead nan", "--max-lead"),
    case("world-max-lead-negative", "world --insecure --max-lead -5", "--max-lead"),
    case("world-time-scale-negative", "world --insecure --time-scale -1", "--time-scale"),
    case("world-late-drone-out-of-range", "world --insecure --late-drone 2", "--late-drone"),
    case("world-target-off-grid", "world --insecure --target 500,500", "--target"),
    case("world-b-huge", f"world --insecure --b {HUGE}", "--b"),
    case("world-policy-arg-unknown", "world --insecure --policy-arg foo=1", "--policy-arg"),
    # agent
    case("agent-id-missing", "agent --insecure", "--id"),
    case("agent-id-not-in-team", "agent --insecure --id 2 --drones 2", "--id"),
    case("agent-id-negative", "agent --insecure --id -1", "--id"),
    case("agent-id-over-u16", "agent --insecure --id 70000", "--id"),
    case("agent-keyframe-every-0", "agent --insecure --id 0 --keyframe-every 0", "--keyframe-every"),
    case("agent-period-nan", "agent --insecure --id 0 --period nan", "--period"),
    case("agent-period-negative", "agent --insecure --id 0 --period -1", "--period"),
    case("agent-late-drone-out-of-range", "agent --insecure --id 0 --late-drone 9", "--late-drone"),
    case("agent-key-file-dev-zero", "agent --id 0 --key-file /dev/zero", "--key-file"),
    # identities
    case("identities-drones-0", "identities --drones 0 --out {d}/ids", "--drones"),
    case("identities-out-a-file", "identities --drones 2 --out {d}/plain.txt", "--out"),
    case("identities-out-missing", "identities --drones 2", "--out"),
    # identities of a process
    case(
        "world-roster-not-a-roster",
        "world --drones 2 --key-file {d}/good.key --identity {d}/plain.txt --roster {d}/plain.txt",
        "--roster",
    ),
    case(
        "world-identity-not-a-key",
        "world --drones 2 --key-file {d}/good.key --identity {d}/plain.txt --roster {d}/roster.json",
        "--identity",
    ),
    case(
        "agent-identity-without-roster",
        "agent --id 0 --drones 2 --key-file {d}/good.key --identity {d}/plain.txt",
        "--roster",
    ),
    case(
        "agent-roster-of-another-team",
        "agent --id 0 --drones 3 --key-file {d}/good.key --identity {d}/drone-0.pem --roster {d}/roster.json",
        "--roster",
    ),
    case(
        "agent-identity-of-another-drone",
        "agent --id 1 --drones 2 --key-file {d}/good.key --identity {d}/drone-0.pem --roster {d}/roster.json",
        "--identity",
    ),
    case(
        "agent-identity-insecure",
        "agent --id 0 --drones 2 --insecure --identity {d}/drone-0.pem --roster {d}/roster.json",
        "--identity",
    ),
    case("monitor-roster-missing", "monitor --mission 1 --key-file {d}/good.key --roster {d}/missing.json", "--roster"),
    # launch
    case("launch-identities-not-a-mission", "launch --drones 2 --identities {d}/folder", "--identities"),
    case("launch-identities-and-none", "launch --drones 2 --identities {d} --no-identities", "--no-identities"),
    case("launch-identities-insecure", "launch --drones 2 --identities {d} --insecure", "--identities"),
    case("launch-external-without-identities", "launch --drones 2 --external-drone 1", "--external-drone"),
    case("launch-external-out-of-range", "launch --drones 2 --external-drone 2 --identities {d}", "--external-drone"),
    case("launch-byzantine-strategy-unknown", "launch --byzantine 1 --byzantine-strategy nope", "--byzantine-strategy"),
    case("launch-byzantine-over-1000", "launch --drones 1000 --byzantine 1", "--byzantine"),
    case("launch-timeout-nan", "launch --timeout nan", "--timeout"),
    case("launch-timeout-0", "launch --timeout 0", "--timeout"),
    case("launch-kill-after-negative", "launch --kill-drone 0 --kill-after -1", "--kill-after"),
    case("launch-kill-at-clock-nan", "launch --kill-drone 0 --kill-at-clock nan", "--kill-at-clock"),
    case("launch-kill-at-clock-no-drone", "launch --kill-at-clock 5", "--kill-drone"),
    case("launch-late-at-clock-negative", "launch --late-drone 1 --late-at-clock -1", "--late-at-clock"),
    case("launch-kill-drone-out-of-range", "launch --kill-drone 5", "--kill-drone"),
    case("launch-late-drone-out-of-range", "launch --late-drone 5", "--late-drone"),
    case("launch-wrong-key-drone-out-of-range", "launch --wrong-key-drone 5", "--wrong-key-drone"),
    case("launch-listen-port-busy", "launch --listen tcp/127.0.0.1:{busy}", "--listen"),
    case("launch-listen-port-out-of-range", "launch --listen tcp/127.0.0.1:70000", "--listen"),
    case("launch-base-port-out-of-range", "launch --base-port 70000", "--base-port"),
    case("launch-drones-over-1000", "launch --drones 1001", "--drones"),
    case("launch-key-file-fifo", "launch --key-file {d}/fifo", "--key-file"),
    case("launch-key-out-folder-missing", "launch --key-out {d}/missing/k", "--key-out"),
    case("launch-b-huge", f"launch --b {HUGE}", "--b"),
    case("launch-max-lead-nan", "launch --max-lead nan", "--max-lead"),
    case("launch-period-negative", "launch --period -1", "--period"),
    # monitor
    case("monitor-interval-0", "monitor --insecure --interval 0", "--interval"),
    case("monitor-interval-nan", "monitor --insecure --interval nan", "--interval"),
    case("monitor-duration-negative", "monitor --insecure --duration -1", "--duration"),
    case("monitor-mission-over-u32", "monitor --insecure --mission 4294967296", "--mission"),
    case("monitor-record-folder-missing", "monitor --insecure --record {d}/missing/r.jsonl", "--record"),
    case("monitor-record-a-directory", "monitor --insecure --record {d}/folder", "--record"),
    case("monitor-key-file-directory", "monitor --key-file {d}/folder", "--key-file"),
    case("monitor-listen-port-busy", "monitor --insecure -l tcp/127.0.0.1:{busy}", "--listen"),
    case("monitor-b-huge", f"monitor --insecure --b {HUGE}", "--b"),
    # the Ray executor: its address is checked (well formed, accepting TCP connections) before ray is imported
    case("mc-executor-unknown", "mc --executor dask", "--executor"),
    case("mc-address-without-executor-ray", "mc --address 127.0.0.1:6379", "--address"),
    case("mc-address-malformed", "mc --executor ray --address nonsense", "--address"),
    case("mc-address-port-out-of-range", "mc --executor ray --address 127.0.0.1:70000", "--address"),
    case("mc-address-dashboard-url", "mc --executor ray --address http://127.0.0.1:8265", "--address"),
    case("mc-address-refused", "mc --executor ray --address 127.0.0.1:1", "--address"),
    case("swarm-mc-executor-unknown", "swarm-mc --executor dask", "--executor"),
    case("scaling-address-without-executor-ray", "scaling --address 127.0.0.1:6379", "--address"),
    # a port that accepts connections passes that check: without Ray, the command stops at `ray is not
    # installed`; with Ray, `ray.init` has CONNECT_SECONDS to find no Ray head there (tests/test_ray.py)
    *(
        []
        if RAY
        else [
            case("mc-address-silent", "mc --executor ray --address 127.0.0.1:{busy}", "--executor"),
            case("swarm-mc-address-silent", "swarm-mc --executor ray --address 127.0.0.1:{busy}", "--executor"),
            case("scaling-address-silent", "scaling --executor ray --address 127.0.0.1:{busy}", "--executor"),
        ]
    ),
    # router
    case("router-no-key", "router", "--key-file"),
    case("router-insecure", "router --insecure", "--insecure"),
    case("router-key-file-missing", "router --key-file {d}/missing.key", "--key-file"),
    case("router-key-file-dev-zero", "router --key-file /dev/zero", "--key-file"),
    case("router-mission-over-u32", "router --key-file {d}/good.key --mission 4294967296", "--mission"),
    case("router-mode-peer", "router --key-file {d}/good.key -m peer", "--mode"),
    case("router-duration-nan", "router --key-file {d}/good.key --duration nan", "--duration"),
    case("router-duration-0", "router --key-file {d}/good.key --duration 0", "--duration"),
    case("router-listen-port-busy", "router --key-file {d}/good.key -l tcp/127.0.0.1:{busy}", "--listen"),
    case("router-listen-malformed", "router --key-file {d}/good.key -l nonsense", "--listen"),
    case("router-cfg-malformed", "router --key-file {d}/good.key --cfg nope", "--cfg"),
    # replay
    case("replay-file-a-directory", "replay {d}/folder --out out", "{d}/folder"),
    case("replay-file-missing", "replay {d}/missing.jsonl --out out", "{d}/missing.jsonl"),
    case("replay-file-fifo", "replay {d}/fifo --out out", "{d}/fifo"),
    case("replay-file-dev-zero", "replay /dev/zero --out out", "/dev/zero"),
    case("replay-file-not-utf8", "replay {d}/latin1.jsonl --out out", "{d}/latin1.jsonl"),
    case("replay-file-truncated", "replay {d}/truncated.jsonl --out out", "{d}/truncated.jsonl"),
    case("replay-file-huge-grid", "replay {d}/huge.jsonl --out out", "{d}/huge.jsonl"),
    case("replay-out-under-a-file", "replay {d}/good.jsonl --out {d}/plain.txt/out", "--out"),
    case("replay-fps-0", "replay {d}/good.jsonl --out out --fps 0", "--fps"),
    case("replay-fps-nan", "replay {d}/good.jsonl --out out --fps nan", "--fps"),
    case("replay-frames-0", "replay {d}/good.jsonl --out out --frames 0", "--frames"),
    case("replay-out-missing", "replay {d}/good.jsonl", "--out"),
]


def _prepare(folder: Path) -> None:
    """The files the cases name."""
    (folder / "folder").mkdir()
    os.mkfifo(folder / "fifo")
    (folder / "plain.txt").write_text("a file, not a folder\n")
    (folder / "big.key").write_bytes(b"k" * 5000)
    (folder / "empty.key").write_bytes(b"")
    (folder / "good.key").write_bytes(b"a mission's key of 32 bytes long")
    roster, world, team = issue(2)
    write_identities(folder, roster, [world, *team])  # roster.json, world.pem, drone-0.pem, drone-1.pem
    (folder / "bad.json5").write_text("{ not json5 at all")
    good = json.dumps(HEADER) + "\n" + json.dumps({"t": 0.1, "type": "world", "up": True}) + "\n"
    (folder / "good.jsonl").write_text(good)
    (folder / "latin1.jsonl").write_bytes(
        json.dumps({**HEADER, "note": "é"}, ensure_ascii=False).encode("latin-1") + b"\n"
    )
    # cut in its first event: nothing to draw (cut later, replay draws what comes before: test_monitor.py)
    (folder / "truncated.jsonl").write_text(json.dumps(HEADER) + "\n" + '{"t": 0.2, "type": "wor')
    huge = {**HEADER, "params": {"b": 10**7}}
    (folder / "huge.jsonl").write_text(json.dumps(huge) + "\n")


def _tree(folder: Path) -> dict[str, int]:
    """Every entry under ``folder`` (FIFOs are not opened) and its size."""
    return {str(p.relative_to(folder)): (p.lstat().st_size if p.is_file() else -1) for p in folder.rglob("*")}


@dataclass(frozen=True)
class Outcome:
    returncode: int | None
    stderr: str
    stdout: str
    left: list[str]
    """What the command left in its (empty) working folder."""
    seconds: float


def _run(case: Case, files: Path, busy: int, work: Path, cache: Path) -> Outcome:
    """``case`` in a subprocess of its own, in a new folder under ``work``.

    Where the environment writes no bytecode (``PYTHONDONTWRITEBYTECODE``), every case would compile the
    project's modules again, a sixth of its start-up (a case is mostly start-up): the cases then share a
    bytecode cache under ``cache``, outside their folders and the sources."""
    import time

    cwd = work / case.name
    cwd.mkdir()
    argv = [arg.format(d=files, busy=busy) for arg in case.argv]
    env = {k: v for k, v in os.environ.items() if not k.startswith("SWARM_SEARCH")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, (str(ROOT), env.get("PYTHONPATH"))))
    if env.pop("PYTHONDONTWRITEBYTECODE", None):
        env["PYTHONPYCACHEPREFIX"] = str(cache)
    env["MPLBACKEND"] = "Agg"
    began = time.monotonic()
    try:
        done = subprocess.run(
            [sys.executable, "-m", "swarm.cli", *argv],
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            cwd=cwd,
            env=env,
            stdin=subprocess.DEVNULL,
        )
        code, out, err = done.returncode, done.stdout, done.stderr
    except subprocess.TimeoutExpired as expired:
        code, out, err = None, str(expired.stdout or ""), str(expired.stderr or "")
    return Outcome(code, err, out, sorted(p.name for p in cwd.iterdir()), time.monotonic() - began)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("inputs")
    _prepare(folder)
    return folder


@pytest.fixture(scope="module")
def busy_port() -> Iterator[int]:
    """A loopback TCP port held listening while the cases run."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


@pytest.fixture(scope="module")
def outcomes(files: Path, busy_port: int, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    """Every case's outcome, four subprocesses at a time; the prepared files are left as they were."""
    work = tmp_path_factory.mktemp("work")
    cache = tmp_path_factory.mktemp("pycache")
    before = _tree(files)
    with ThreadPoolExecutor(max_workers=4) as pool:
        ran = pool.map(lambda c: _run(c, files, busy_port, work, cache), CASES)
        results = dict(zip((c.name for c in CASES), ran))
    assert _tree(files) == before, "a bad command line changed or created files"
    return results


def test_the_table_covers_every_command_and_enough_lines() -> None:
    assert len(CASES) >= 60 and len({c.name for c in CASES}) == len(CASES)
    # every command the dispatcher knows, and no other
    assert {c.argv[0] for c in CASES} == set(load_commands())


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_a_bad_command_line_exits_2_with_one_line_naming_the_option(
    case: Case, outcomes: dict[str, Outcome], files: Path, busy_port: int
) -> None:
    outcome = outcomes[case.name]
    assert outcome.returncode is not None, f"hung for {TIMEOUT} s: {outcome.stderr[-500:]}"
    assert outcome.returncode == 2, (outcome.returncode, outcome.stderr[-2000:])
    assert "Traceback" not in outcome.stderr, outcome.stderr
    lines = outcome.stderr.strip().splitlines()
    assert len(lines) == 1, outcome.stderr
    assert case.names.format(d=files, busy=busy_port) in lines[0], lines[0]
    assert outcome.stdout == ""
    assert outcome.left == [], f"left {outcome.left}"


def test_the_bad_command_lines_are_quick(outcomes: dict[str, Outcome]) -> None:
    slowest = max(outcomes.items(), key=lambda item: item[1].seconds)
    assert slowest[1].seconds < TIMEOUT / 2, slowest


# --- the pieces, in process --------------------------------------------------------------------------


def test_converters_refuse_nan_and_out_of_range_values() -> None:
    assert real(0, inf=True)("inf") == math.inf and real(0)("0") == 0.0
    for text in ("nan", "-1", "inf", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            real(0)(text)
    with pytest.raises(argparse.ArgumentTypeError, match=r"in \(0, 100\]"):
        real(0, 100, lo_open=True)("0")
    assert integer(1)("7") == 7
    for text in ("0", "1.5", "", "9" * 5000):
        with pytest.raises(argparse.ArgumentTypeError):
            integer(1, 10)(text)


def test_command_parser_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    parser = CommandParser(prog="swarm-search thing")
    parser.add_argument("--n", type=integer(1), default=1)
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--n", "0"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err == "swarm-search thing: error: --n: must be an integer >= 1, got '0'\n"
    launch = CommandParser(prog="swarm-search launch", error_prefix="launch")
    with pytest.raises(SystemExit):
        launch.parse_args(["--nope"])
    assert capsys.readouterr().err == "launch: unrecognized arguments: --nope\n"


def test_file_checks(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    (tmp_path / "k").write_bytes(b"key")
    assert read_small_file("--key-file", tmp_path / "k", 4096) == b"key"
    for path, why in ((fifo, "not a regular file"), (tmp_path, "is a directory"), (tmp_path / "no", "no such")):
        with pytest.raises(ValueError, match=why):
            read_small_file("--key-file", path, 4096)
    with pytest.raises(ValueError, match="larger than 2 bytes"):
        read_small_file("--key-file", tmp_path / "k", 2)
    check_output_file("--plot", tmp_path / "new.png")
    check_output_dir("--out", tmp_path / "a" / "b" / "c")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "k"]  # the checks leave nothing
    with pytest.raises(ValueError, match=r"--out=.*is not a folder"):
        check_output_dir("--out", tmp_path / "k" / "sub")
    with pytest.raises(ValueError, match=r"--plot=.*does not exist"):
        check_output_file("--plot", tmp_path / "no" / "x.png")
    with pytest.raises(ValueError, match=r"--record=.*cannot write"):
        check_output_file("--record", fifo)  # a FIFO without a reader: refused, not waited on


# --- the memory estimate -----------------------------------------------------------------------------


def _peak(build: object) -> int:
    tracemalloc.start()
    try:
        build()  # type: ignore[operator]
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("b", [200, 600])
def test_the_estimate_of_a_map_bounds_what_a_threat_map_takes(b: int) -> None:
    params = SearchParams(b=b)

    def build() -> None:
        threat_map = ThreatMap(params)
        threat_map.entropy()

    measured = _peak(build)
    estimate = estimate_memory(params, policy="random").parts["--b"]
    assert measured <= estimate <= 3 * measured


def test_the_estimate_of_the_candidates_bounds_the_expected_gain() -> None:
    import numpy as np

    from swarm.gain import best_gain_candidate
    from swarm.policies import exponential_lengths, jump_candidates

    params = SearchParams(b=100, A=3000)
    threat_map = ThreatMap(params)
    rng = np.random.default_rng(0)

    def decide() -> int:  # what a decision among A candidates does: draw them, choose by eq. (4)
        return best_gain_candidate(
            threat_map, jump_candidates(rng, params, (50, 50), exponential_lengths(params), params.A)
        )

    measured = _peak(decide)
    estimate = estimate_memory(params).parts["--A"]
    assert measured <= estimate <= 3 * measured


def test_the_estimate_scales_with_drones_processes_and_runs() -> None:
    params = SearchParams()
    one = estimate_memory(params)
    many = estimate_memory(params, drones=4, processes=3, runs=1000)
    assert many.parts["--b"] == pytest.approx(12 * one.parts["--b"])
    assert many.parts["--A"] == pytest.approx(3 * one.parts["--A"])
    assert many.parts["--runs"] > 0 and many.parts["--workers"] > 0
    team = estimate_memory(params, policy_kwargs={"global_candidates": 84})
    assert team.parts["--A"] == pytest.approx(one.parts["--A"] * (16 + 84) / 16)


def test_check_memory_names_the_option_most_to_blame() -> None:
    paper = SearchParams()
    check_memory(estimate_memory(paper), available=2**30)  # the paper's search fits in 1 GB
    check_memory(estimate_memory(paper, drones=10**9), available=2**62)
    cases = [
        (estimate_memory(SearchParams(b=20_000)), "--b=20000"),
        (estimate_memory(SearchParams(A=10**8)), "--A=100000000"),
        (estimate_memory(paper, drones=100_000), "--drones=100000"),
        (estimate_memory(paper, processes=10_000), "--workers=10000"),
        (estimate_memory(paper, runs=10**9), "--runs=1000000000"),
        (estimate_memory(paper, policy_kwargs={"global_candidates": 10**8}), "global_candidates"),
        (estimate_memory(SearchParams(gain_window=3000.0)), "--gain-window=3000"),
    ]
    for estimate, option in cases:
        with pytest.raises(ValueError, match=option) as error:
            check_memory(estimate, available=2**30)
        assert "1.0 GB available" in str(error.value) and format_bytes(estimate.total) in str(error.value)
    check_memory(estimate_memory(SearchParams(b=20_000)), available=2**50)
    assert format_bytes(1536) == "1.5 KB" and format_bytes(3 * 2**30) == "3.0 GB"


def test_the_memory_available_is_psutils(monkeypatch: pytest.MonkeyPatch) -> None:
    import psutil

    paper = estimate_memory(SearchParams())
    check_memory(paper)  # this machine's memory (psutil): the paper's mission fits
    available = psutil.virtual_memory().available
    assert 0 < paper.total < available < 2**60

    class Small:  # less than the paper's one map
        available = 2**18

    monkeypatch.setattr(psutil, "virtual_memory", lambda: Small())
    with pytest.raises(ValueError, match=r"^--b=100: needs about .* more than the .* available"):
        check_memory(paper)
