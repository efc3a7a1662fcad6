"""``launch``: a launched mission can be joined (known endpoints, a generated key handed over off the command line).

Real processes on 127.0.0.1, tiny missions (a 30 x 30 sea); every launch has its own ``--timeout`` and every
wait here a bound, so nothing can hang.
"""

from __future__ import annotations

import contextlib
import json
import queue
import random
import re
import socket
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

import pytest
from attacker import port_block

from comms.cli.launch import add_launch_arguments, launch_config, launch_main
from comms.cli.options import parse_command
from comms.net.auth import admitted
from comms.net.zenoh_bus import make_config
from comms.processes import launch as launch_module
from comms.processes.launch import KEY_ENV, plan_launch
from comms.processes.monitor import Monitor
from swarm.params import SearchParams

pytestmark = pytest.mark.zenoh
"""Every test here opens real Zenoh sessions (or starts processes that do) on 127.0.0.1."""

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = "import sys; from comms.cli.launch import launch_main; sys.exit(launch_main(sys.argv[1:]))"
TINY = ["--b", "30", "--a", "3", "--timeout", "45"]
TINY_PARAMS = SearchParams(b=30, a=3.0)
"""The parameters TINY gives the mission (a monitor needs them: the messages carry their fingerprint)."""


@contextlib.contextmanager
def listening(port: int) -> Iterator[socket.socket]:
    """A TCP socket listening on 127.0.0.1:``port`` while inside."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", port))
        sock.listen()
        yield sock


def run(*flags: str, timeout: float = 60.0, base: Sequence[str] = TINY) -> tuple[int, dict, str]:
    """``launch --json`` with ``base`` and ``flags`` in a subprocess: its exit code, its report, its stderr."""
    done = subprocess.run(
        [sys.executable, "-c", LAUNCH, *base, "--json", *flags],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
    assert done.stdout.strip(), done.stderr
    return done.returncode, json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def pipe_reader(pipe: IO[str]) -> queue.Queue[str | None]:
    """A queue of ``pipe``'s lines, filled by a thread until the end of the pipe (then None)."""
    lines: queue.Queue[str | None] = queue.Queue()

    def read() -> None:
        with contextlib.suppress(ValueError, OSError):  # the pipe closed under the thread
            for line in pipe:
                lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    return lines


def drain(lines: queue.Queue[str | None], timeout: float = 10.0) -> str:
    """What the reader put on ``lines``, up to the end of its pipe (at most ``timeout`` seconds more)."""
    text = []
    deadline = time.monotonic() + timeout
    while (line := lines.get(timeout=max(0.01, deadline - time.monotonic()))) is not None:
        text.append(line)
    return "".join(text)


def cmdlines_with(marker: str) -> list[str]:
    """The command lines (NULs as spaces) of the processes whose command line holds ``marker``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):  # the process ended while we looked
                line = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                if marker in line:
                    found.append(line)
    return found


@pytest.mark.slow
def test_base_port_puts_the_world_and_the_agents_on_known_ports() -> None:
    """Also the mission of a drone with the wrong key (it was a test of tests/test_processes.py of its own: the
    same 3-drone launch, with a key file; the intruder's flags are the same with either key source). It is the
    slowest of the tiny missions: launch waits for the intruder, which gives up its start after JOIN_TIMEOUT."""
    base = port_block(4)
    # no key option: a fresh key; drone 2 gets another one and is shut out, as with a key file
    code, report, err = run("--drones", "3", "--seed", "0", "--base-port", str(base), "--wrong-key-drone", "2")
    assert code == 0, report
    assert report["ok"] and report["found"] and report["correct"]
    assert all(exit_code is not None for exit_code in report["exit_codes"])
    assert report["key_source"] == "generated" and report["key_out"] is None
    world = f"tcp/127.0.0.1:{base}"
    assert report["endpoints"] == {
        "world": [world],
        "agents": {str(k): [f"tcp/127.0.0.1:{base + 1 + k}"] for k in range(3)},
    }
    assert report["argv"]["world"][-2:] == ["--listen", world]
    assert report["argv"]["agents"]["1"][-6:] == [
        *("--listen", f"tcp/127.0.0.1:{base + 2}"),
        *("--connect", world, "--connect", f"tcp/127.0.0.1:{base + 1}"),
    ]
    assert [report["argv"]["agents"][str(k)].count(KEY_ENV) for k in range(3)] == [1, 1, 0]
    # the intruder never learns the run's key (the world answers no start it cannot authenticate), so it
    # accepts nothing of the team's; the world takes nothing of the intruder's, nor waits for it
    bad = report["drones"][2]
    assert bad["accepted"] == 0 and bad["replies_rejected"] == 0 and bad["status_seen"] is False
    assert [drone["trusted"] for drone in report["world_drones"]] == [True, True, False]
    assert report["declared_by"] in (0, 1) and not report["forced"]
    first = err.splitlines()[0]
    # the mission id is drawn at random (two launches on one network must not share one): the report names it
    assert first.startswith(f"launch: world listening on {world} (join with: swarm-search monitor --mission ")
    assert f"--mission {report['mission']} " in first
    assert "--key-out" in first  # the generated key was not saved: the line says how to save it


@pytest.mark.slow
def test_listen_sets_the_worlds_endpoint(tmp_path: Path) -> None:
    key_file = tmp_path / "mission.key"
    key_file.write_bytes(b"0123456789abcdef0123456789abcdef")
    port = port_block(1)
    code, report, err = run("--drones", "2", "--listen", f"tcp/127.0.0.1:{port}", "--key-file", str(key_file))
    assert code == 0 and report["ok"] and report["found"], report
    assert report["key_source"] == "file" and report["endpoints"]["world"] == [f"tcp/127.0.0.1:{port}"]
    assert f"-e tcp/127.0.0.1:{port} --key-file {key_file})" in err.splitlines()[0]


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to read the children's argv")
@pytest.mark.slow
def test_a_generated_key_stays_off_the_command_lines_and_key_out_lets_a_monitor_join(tmp_path: Path) -> None:
    began = time.monotonic()
    mission = str(random.randrange(10**6, 10**7))  # marks this launch's children in the process table
    key_out = tmp_path / "mission.key"
    base = port_block(3)
    # 0.3 s per unit of time and evidence every unit: ~5 s of mission, with a message every 0.3 s
    argv = [*TINY, "--json", "--mission", mission, "--drones", "2", "--time-scale", "0.3", "--period", "1"]
    argv += ["--base-port", str(base), "--key-out", str(key_out)]
    with subprocess.Popen(
        [sys.executable, "-c", LAUNCH, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    ) as process:
        # both pipes drained by threads: neither can fill up and block launch
        assert process.stdout is not None and process.stderr is not None
        out_lines, err_lines = pipe_reader(process.stdout), pipe_reader(process.stderr)
        try:
            first = err_lines.get(timeout=20)
            match = re.search(r" -e (\S+) --key-file (\S+)\)", first)
            assert first.startswith("launch: world listening on ") and match, first
            endpoint, file = match.groups()
            assert endpoint == f"tcp/127.0.0.1:{base}" and file == str(key_out)
            # written before the children started: 0600, the 64 hex characters the children read
            assert stat.S_IMODE(key_out.stat().st_mode) == 0o600
            key = key_out.read_bytes()
            assert re.fullmatch(rb"[0-9a-f]{64}", key)
            confs = [make_config(connect=[endpoint], multicast_scouting=False) for _ in range(3)]
            with (
                admitted(key, int(mission), confs[0], confs[2]),
                admitted(b"x" * 64, int(mission), confs[1]),
                Monitor(confs[0], int(mission), TINY_PARAMS, key) as monitor,
                Monitor(confs[1], int(mission), TINY_PARAMS, b"x" * 64) as other,
                Monitor(confs[2], int(mission), TINY_PARAMS.with_(a=4.0), key) as mismatched,
            ):
                deadline = time.monotonic() + 20
                seen = 0
                watchers = (monitor, other, mismatched)
                while time.monotonic() < deadline and (seen < 3 or not mismatched.rejections()):
                    for watcher in watchers:
                        watcher.poll()
                    seen = sum(state.messages for state in monitor.view.drones.values())
                    time.sleep(0.05)
                # the mission's key accepts all of it; another key's session is refused by Zenoh itself: it
                # hears nothing at all, not even the drones' tokens, and never learns the run
                assert seen >= 3 and monitor.rejections() == {}
                assert other.view.drones == {} and other.rejections() == {} and other.key == b""
                # the right key but other parameters: every message is refused on its parameter fingerprint
                assert sum(state.messages for state in mismatched.view.drones.values()) == 0
                assert set(mismatched.rejections()) == {"params_mismatch"}
                # the children run: the key is in none of their command lines (only the variable's name)
                children = cmdlines_with(f"--mission {mission}")
                assert len(children) == 4  # launch, the world, two agents
                assert not any(key.decode() in line for line in children)
                assert sum(f"--key-env {KEY_ENV}" in line for line in children) == 3  # the world and the agents
            process.wait(timeout=60)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        out, err = drain(out_lines), first + drain(err_lines)
    report = json.loads(out.strip().splitlines()[-1])
    assert process.returncode == 0 and report["ok"] and report["found"], report
    assert report["key_source"] == "generated" and report["key_out"] == str(key_out)
    assert key.decode() not in out and key.decode() not in err  # nor in the report nor on stderr
    assert cmdlines_with(f"--mission {mission}") == []
    print(f"join test wall time: {time.monotonic() - began:.2f} s (launch: {report['wall_seconds']:.2f} s)")


@pytest.mark.slow
def test_every_model_and_policy_option_reaches_the_world_and_the_agents() -> None:
    code, report, err = run(
        *("--drones", "2", "--lam", "0.1", "--a", "4", "--zeta", "0.8", "--policy", "levy", "--b", "40"),
        base=["--timeout", "45"],
    )
    assert code == 0 and report["ok"] and report["found"] and report["correct"], report
    assert report["exit_codes"] == [0, 0, 0] and not report["forced"]
    # the world's status echoes the team it ran: those parameters (the rest the paper's) and the policy
    params = SearchParams(b=40, a=4.0, lam=0.1, zeta=0.8, declarers=2)  # a team confirms by default
    team = report["team"]
    assert team["params"] == params.to_dict() and team["policy"] == "levy" and team["policy_kwargs"] == {}
    # no agent was refused: every one was given the same options as the world
    assert [drone["trusted"] for drone in report["world_drones"]] == [True, True]
    for argv in (report["argv"]["world"], *report["argv"]["agents"].values()):
        flags = " ".join(argv)
        assert all(f in flags for f in ("--b 40", "--a 4.0", "--lam 0.1", "--zeta 0.8", "--policy levy"))
    # the join hint gives a monitor the same parameters
    assert "--b 40 --a 4.0 --lam 0.1 --zeta 0.8" in err.splitlines()[0]


def test_each_launch_makes_its_own_key_and_hands_it_over_in_the_environment(tmp_path: Path) -> None:
    config = launch_config(parse_command(add_launch_arguments, ["--drones", "2"], "launch"))
    one, two = plan_launch(config), plan_launch(config)
    assert one.key_source == "generated" and one.key is not None and len(one.key) == 64
    assert one.key != two.key
    assert one.key_flags == ["--key-env", KEY_ENV] and one.env == {KEY_ENV: one.key.decode()}
    # --key-out into an existing, readable file: overwritten, narrowed to 0600
    key_out = tmp_path / "k"
    key_out.write_text("old")
    key_out.chmod(0o644)
    config = launch_config(parse_command(add_launch_arguments, ["--key-out", str(key_out)], "launch"))
    plan = plan_launch(config)
    assert key_out.read_bytes() == plan.key and stat.S_IMODE(key_out.stat().st_mode) == 0o600
    insecure = plan_launch(launch_config(parse_command(add_launch_arguments, ["--insecure"], "launch")))
    assert insecure.key is None and insecure.key_source == "insecure" and insecure.key_flags == ["--insecure"]


def _bad_flags(tmp_path: Path, busy: int) -> list[tuple[list[str], str]]:
    return [
        (["--base-port", "70000"], "--base-port"),
        (["--base-port", "0"], "--base-port"),
        (["--base-port", "65534", "--drones", "2"], "--base-port"),
        (["--base-port", str(busy)], "--base-port"),  # the world's port is taken
        (["--base-port", str(busy - 1)], "--base-port"),  # drone 0's port is taken
        (["--listen", f"tcp/127.0.0.1:{busy}"], "--listen"),
        (["--listen", "tcp/127.0.0.1:70000"], "--listen"),
        (["--listen", "127.0.0.1:7447"], "--listen"),
        (["--key-out", str(tmp_path / "missing" / "k")], "--key-out"),
        (["--key-out", str(tmp_path)], "--key-out"),  # a directory
        (["--insecure", "--key-out", str(tmp_path / "k")], "--key-out"),
    ]


def test_bad_ports_and_key_out_exit_2_with_one_line_and_start_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    started: list[str] = []
    monkeypatch.setattr(launch_module, "_spawn", lambda children, files, name, *rest: started.append(name))
    busy = port_block(2) + 1
    key_out = tmp_path / "written.key"
    with listening(busy):
        for flags, option in _bad_flags(tmp_path, busy):
            # a bad port is found before --key-out is written
            extra = [] if "--key-out" in flags or "--insecure" in flags else ["--key-out", str(key_out)]
            assert launch_main([*TINY, *flags, *extra]) == 2, flags
            out, err = capsys.readouterr()
            assert out == "" and err.count("\n") == 1 and err.startswith(f"launch: {option}"), (flags, err)
            assert "Traceback" not in err
    assert started == [] and not key_out.exists() and not (tmp_path / "k").exists()


def test_a_bad_port_on_the_command_line_exits_2_without_a_traceback() -> None:
    done = subprocess.run(
        [sys.executable, "-c", LAUNCH, *TINY, "--base-port", "70000"],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=ROOT,
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        "launch: --base-port=70000: must be in [1, 65533] (drone K is on P+1+K <= 65535)"
    ]
