"""A drone process whose sensor is your own code: the drone runtime's sensor port, over a real Zenoh mission.

A drone process normally asks the world's scan service for every scan (the world stands in for the sea and
the sonar). On a vehicle the scans come from its own sonar's driver instead: give :class:`Agent` a
:class:`swarm.drone.Sensor` and the drone's life (decide, fly or scan, take in evidence, check the time
budget, declare) runs the same, the world only judging its declarations. Here the "driver" is a small sonar
model written from scratch (detections with ``Pd = exp(-r/a)``, eq. 1, a little range noise, and false alarms
scattered over the sensing disc), standing for hardware that sees the true target.

    python examples/custom_sensor_agent.py --target 12,30 --seed 4

It starts a ``swarm-search world`` process on 127.0.0.1 with a fresh mission key, runs this drone in this
process against it until it declares, and prints the world's verdict as JSON (``found`` and ``correct``).
The drone's filter is the paper's reading, which can declare on one true detection from far beyond the
sensing disc, a cell or two off (``--seed 1`` or ``3``): that is the filter's, not the port's.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import secrets
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from comms.net.auth import admitted
from comms.net.zenoh_bus import NetworkConfig
from comms.processes.agent import Agent, AgentConfig, link_network
from comms.processes.config import MissionConfig
from comms.processes.launch import free_ports
from comms.wire.protocol import TeamConfig
from swarm.params import SearchParams
from swarm.sensor import Cell, ScanReport


class SonarReading:
    """What one batch of the sonar's scans saw (the :class:`swarm.drone.Reading` port)."""

    def __init__(self, report: ScanReport) -> None:
        self._report = report

    def report(self) -> ScanReport:
        return self._report

    def after_declaration(self, scans: int) -> ScanReport:
        return self._report


class Sonar:
    """A stand-in for a real sonar's driver (the :class:`swarm.drone.Sensor` port): it sees the true target.

    Each scan detects the target with probability ``exp(-r/a)`` at range ``r`` (cells ``R0`` apart), reports it
    with a range error of ``sigma_r``, and adds Poisson(``lam``) false alarms uniform over the cells within
    ``sensing_radius``.
    """

    def __init__(self, params: SearchParams, target: Cell, seed: int) -> None:
        self.params = params
        self.target = target
        self.rng = np.random.default_rng(seed)
        radius = params.sensing_radius / params.R0
        span = np.arange(-math.floor(radius), math.floor(radius) + 1)
        dx, dy = np.meshgrid(span, span, indexing="ij")
        inside = dx**2 + dy**2 <= radius**2
        self.disc = np.stack([dx[inside], dy[inside]], axis=1)

    def scan(self, drone: int, position: Cell, start: float, count: int) -> SonarReading:
        p = self.params
        scans: list[int] = []
        cells: list[tuple[int, int]] = []
        offset = np.subtract(self.target, position)
        distance = float(np.hypot(*offset)) * p.R0
        for k in range(count):
            if self.rng.random() < math.exp(-distance / p.a):
                seen = distance * (1.0 + p.sigma_r * self.rng.standard_normal())
                bearing = math.atan2(offset[1], offset[0])
                x = round(position[0] + seen * math.cos(bearing) / p.R0)
                y = round(position[1] + seen * math.sin(bearing) / p.R0)
                scans.append(k)
                cells.append((x, y))
            for dx, dy in self.disc[self.rng.integers(len(self.disc), size=self.rng.poisson(p.lam))]:
                scans.append(k)
                cells.append((position[0] + int(dx), position[1] + int(dy)))
        kept = [(k, c) for k, c in zip(scans, cells, strict=True) if 0 <= c[0] < p.b and 0 <= c[1] < p.b]
        unique = sorted(set(kept))
        scan = np.array([k for k, _ in unique], dtype=np.int64)
        found = np.array([c for _, c in unique], dtype=np.int64).reshape(-1, 2)
        return SonarReading(ScanReport(scan=scan, cells=found))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--target", default="12,30", help="the true target X,Y (the world judges against it)")
    parser.add_argument("--seed", type=int, default=4, help="the mission's seed (the drone's start, its policy)")
    parser.add_argument("--b", type=int, default=40, help="the sea's side in cells")
    parser.add_argument("--mission", type=int, default=secrets.randbelow(2**31), help="the mission id")
    args = parser.parse_args()
    target = tuple(int(v) for v in args.target.split(","))
    assert len(target) == 2
    params = SearchParams(b=args.b)
    world_port, own_port = free_ports(2)
    world_endpoint = f"tcp/127.0.0.1:{world_port}"
    with tempfile.TemporaryDirectory() as folder:
        key_file = Path(folder) / "mission.key"
        key = secrets.token_hex(32).encode()
        key_file.write_bytes(key)
        os.chmod(key_file, 0o600)
        world = subprocess.Popen(
            [
                *(str(Path(sys.executable).parent / "swarm-search"), "world"),
                *("--mission", str(args.mission), "--drones", "1", "--seed", str(args.seed)),
                *("--b", str(args.b), "--target", args.target, "--key-file", str(key_file)),
                *("--mode", "peer", "--no-multicast-scouting", "--listen", world_endpoint),
            ],
            stdout=subprocess.DEVNULL,
        )
        try:
            mission = MissionConfig(args.mission, 1, TeamConfig(args.seed, params))
            network = NetworkConfig(
                mode="peer",
                connect=(world_endpoint,),
                listen=(f"tcp/127.0.0.1:{own_port}",),
                multicast_scouting=False,
            )
            conf, link_conf = network.zenoh_config(), link_network(network).zenoh_config()
            agent = Agent(AgentConfig(mission, 0, key), sensor=Sonar(params, (target[0], target[1]), args.seed))
            with admitted(key, args.mission, conf, link_conf):
                progress = agent.run(conf, link_conf)
            world.wait(timeout=60)
        finally:
            if world.poll() is None:
                world.kill()
    status = progress.status or {}
    verdict = {
        "found": status.get("found"),
        "correct": status.get("correct"),
        "search_time": status.get("search_time"),
        "declared_cell": status.get("declared_cell"),
        "target": list(target),
        "scans": progress.scans,
        "world_exit": world.returncode,
    }
    print(json.dumps(verdict))
    return 0 if verdict["found"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
