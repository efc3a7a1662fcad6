"""``router``: a mission whose processes reach each other only through a router that admits only them.

The world and two agents run as Zenoh clients of the router (no listener of their own). An outsider without
the mission's credentials cannot open a client session with the router at all; a client with them, opened
just before, hears the mission's samples.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from attacker import AGENT, SMALL, WORLD, Child, last_json, port_block

from comms.net.auth import admitted
from comms.net.zenoh_bus import make_config

pytestmark = pytest.mark.zenoh

ROUTER = "import sys; from comms.cli.router import router_main; sys.exit(router_main(sys.argv[1:]))"
KEY = b"the router test's key, 32 bytes."
MISSION = 5150
DEADLINE = 30.0


def client(port: int) -> list[str]:
    return ["--mode", "client", "--no-multicast-scouting", "--connect", f"tcp/127.0.0.1:{port}"]


def wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"waited {timeout} s for {what}"
        time.sleep(0.02)


@pytest.mark.slow
def test_a_mission_through_a_router_that_admits_only_its_processes(tmp_path: Path) -> None:
    key_file = tmp_path / "mission.key"
    key_file.write_bytes(KEY)
    port = port_block(1)
    endpoint = f"tcp/127.0.0.1:{port}"
    heard: list[str] = []
    lock = threading.Lock()

    def record(sample: zenoh.Sample) -> None:
        with lock:
            heard.append(str(sample.key_expr))

    with contextlib.ExitStack() as children:
        flags = ["--mission", str(MISSION), "--key-file", str(key_file), "--listen", endpoint]
        router = Child([sys.executable, "-c", ROUTER, *flags, "--no-multicast-scouting"])
        children.callback(router.close)
        wait_for(lambda: "listening on" in router.stderr(), 10.0, "the router to listen")
        insider_conf = make_config(mode="client", connect=[endpoint], multicast_scouting=False)
        outsider_conf = make_config(mode="client", connect=[endpoint], multicast_scouting=False)
        with admitted(KEY, MISSION, insider_conf), zenoh.open(insider_conf) as insider:
            insider.declare_subscriber(f"swarm/{MISSION}/**", zenoh.handlers.Callback(record))
            # no credentials: the router refuses the handshake, so a client session cannot even open
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                zenoh.open(outsider_conf)
            shared = ["--mission", str(MISSION), "--drones", "2", "--seed", "0", *SMALL, "--key-file", str(key_file)]
            world = Child([sys.executable, "-c", WORLD, *shared, *client(port)])
            children.callback(world.close)
            agents = [Child([sys.executable, "-c", AGENT, "--id", str(i), *shared, *client(port)]) for i in (0, 1)]
            for agent in agents:
                children.callback(agent.close)
            codes = [child.wait(DEADLINE) for child in (world, *agents)]
            errors = [child.stderr()[-500:] for child in (world, *agents)]
            status = last_json(world.stdout())
        with lock:
            seen = list(heard)
        router.process.terminate()
        assert router.wait(10.0) == 128 + 15
    assert codes == [0, 0, 0], (codes, errors)
    assert status is not None and status["found"] and status["correct"], status
    assert all(drone["trusted"] for drone in status["drones"])
    # everything went through the router: the admitted client heard evidence, reports and the status
    assert {key.rsplit("/", 1)[-1] for key in seen} >= {"evidence", "report", "status"}, sorted(set(seen))


def test_the_router_refuses_to_run_without_a_key() -> None:
    done = subprocess.run(
        [sys.executable, "-c", ROUTER, "--mission", "3", "--insecure", "--listen", "tcp/127.0.0.1:0"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 2
    assert done.stderr.startswith("swarm-search router: error: --insecure: a router without the key admits anyone")
    assert "Traceback" not in done.stderr
