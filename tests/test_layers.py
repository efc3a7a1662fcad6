"""The layers of docs/design.md: the model imports neither PettingZoo nor Zenoh; the wire needs no Zenoh."""

from __future__ import annotations

import subprocess
import sys


def test_swarm_imports_neither_pettingzoo_nor_zenoh():
    code = (
        "import sys, swarm, swarm.cli, swarm.reproduce, swarm.fusion, swarm.world;"
        "bad = [m for m in ('pettingzoo', 'gymnasium', 'zenoh', 'envs', 'comms') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_wire_the_peer_and_recordings_need_no_zenoh():
    # a drone's logic, its bytes and a recording's replay run where Zenoh is not installed
    code = (
        "import sys, comms.message, comms.codec, comms.peer, comms.bus, comms.protocol, comms.recording;"
        "bad = [m for m in ('zenoh', 'pettingzoo', 'gymnasium', 'envs') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
