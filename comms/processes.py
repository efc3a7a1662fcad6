"""The deployable processes of a mission: ``world`` and ``agent`` (DESIGN.md, "Wire and processes").

- ``world`` simulates the sea, the target and every drone's sensor with :class:`swarm.world.Mission`'s seed
  layout, answers the drones' scan and start queries, judges the earliest declaration and publishes the
  outcome.
- ``agent`` is one drone: the paper's policy, its :class:`~swarm.threatmap.ThreatMap` and
  :class:`~swarm.fusion.Fusion`, with evidence, poses and intents on a :class:`~comms.zenoh_bus.ZenohBus`
  as :mod:`envs.threat_search` has them on the in-process bus.
- :mod:`comms.launch` starts a world and N agents on loopback, waits for the outcome and always stops them;
  :mod:`comms.monitor` watches a mission.

Keys (besides :mod:`comms.zenoh_bus`'s):

| key                                  | what                                                          |
|--------------------------------------|---------------------------------------------------------------|
| ``swarm/<M>/world/start/<id>``       | queryable: drone ``id``'s start cell                          |
| ``swarm/<M>/world/scan/<id>``        | queryable: the report of ``n`` scans of drone ``id``'s sensor |
| ``swarm/<M>/world/status``           | the outcome (put once, when the mission is over)              |
| ``swarm/<M>/world/alive``            | liveliness token: present while the world runs                |
| ``swarm/<M>/drone/<id>/declare``     | a drone's declaration (cell, time)                            |
| ``swarm/<M>/drone/<id>/report``      | a drone's clock and counters (with each pose; ``done`` at end) |

These control payloads, and the start and scan queries and their replies, are JSON objects naming their
mission and drone, followed by an HMAC-SHA256 tag under the mission's key when there is one, so that a
drone without the key can neither declare nor stop the others, nor replay one drone's message as
another's or an old mission's as this one's. A query also carries the drone's request number ``req``,
which must grow (the world drops a replayed query) and which the reply repeats (the drone drops a reply
that answers another request): nobody without the key can feed a drone false sensor reports.

Each drone's clock is its own: a scan takes ``tau0``, a flight or a surface move its length over the
speed, and ``--time-scale`` seconds of wall time pass per unit of simulated time (0: as fast as possible).
The world knows each drone's clock from its queries and reports. It holds the scan queries of a drone
whose clock is more than ``--max-lead`` ahead of the slowest drone's, so that the drones interleave about
as the simulator's events do however the processes are scheduled, and it judges the earliest declaration
once every live drone's clock has passed it (or after a grace period): a drone cannot win on wall time.
An agent holds what it receives until its own clock reaches the time the message was made, and only
then fuses it: as in the simulator, where a message is delivered at the time it is sent, a drone acts on
no evidence from its future, and a declaration made on another drone's evidence is no earlier than it.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import hashlib
import hmac
import json
import math
import os
import signal
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import zenoh

from comms.bus import CommModel
from comms.message import Kind, Phase
from comms.peer import DronePeer, Outgoing
from comms.zenoh_bus import (
    CONTROLS,
    ZenohBus,
    add_network_arguments,
    alive_key,
    config_from_args,
    drone_key,
    make_config,
    parse_key,
)
from swarm.actions import Action, Fly, Observation, Scan
from swarm.fusion import ScanBatch
from swarm.options import add_param_options, add_policy_options, params_from_args, policy_kwargs_from_args
from swarm.params import SearchParams
from swarm.policies import make_policy, team_policy_kwargs
from swarm.sensor import Cell, ScanReport
from swarm.threatmap import scan_evidence
from swarm.world import Mission, mission_seeds, scans_that_fit, travel_time, verdict

QUERY_TIMEOUT: Final = 30.0
"""Seconds an agent waits for the world to answer one query (the world holds the scans of a drone ahead)."""
JOIN_TIMEOUT: Final = 15.0
"""Seconds an agent waits for the world and its peers at start."""
JUDGE_GRACE: Final = 10.0
"""Wall seconds the world waits at most, after the first declaration, for slower drones' clocks to pass it
(a live drone's clock does pass it, with its next scan query: the wait only guards against a stuck drone)."""
# control messages are few and small, and a lost declaration or status would stall the mission
_BLOCK: Final = zenoh.CongestionControl.BLOCK
POLL: Final = 0.0002
"""Seconds between two looks at a pending query's replies."""
SEAL_TAG_SIZE: Final = 32
"""Bytes of HMAC-SHA256 after a sealed control object (not link-limited: the whole digest)."""


# ----------------------------------------------------------------------------------------- keys


def world_key(mission: int, *chunks: object) -> str:
    """``swarm/<mission>/world/<chunks...>``."""
    return "/".join(("swarm", str(mission), "world", *map(str, chunks)))


def control_key(mission: int, drone: int | Literal["*"], what: str) -> str:
    """A drone's control key: ``swarm/<mission>/drone/<drone>/<what>`` (one of :data:`CONTROLS`)."""
    if what not in CONTROLS:
        raise ValueError(f"what: must be one of {CONTROLS}, got {what!r}")
    return drone_key(mission, drone, what)


def seal(obj: dict[str, Any], key: bytes | None) -> bytes:
    """JSON of ``obj``, followed by its HMAC-SHA256 tag under ``key`` (none without a key)."""
    body = json.dumps(obj, separators=(",", ":")).encode()
    return body if key is None else body + hmac.new(key, body, hashlib.sha256).digest()


def unseal(data: bytes, key: bytes | None) -> dict[str, Any] | None:
    """The object :func:`seal` made, or None if the tag is wrong or the bytes are not a JSON object."""
    body = data
    if key is not None:
        body, tag = data[:-SEAL_TAG_SIZE], data[-SEAL_TAG_SIZE:]
        if len(data) < SEAL_TAG_SIZE or not hmac.compare_digest(hmac.new(key, body, hashlib.sha256).digest(), tag):
            return None
    try:
        obj = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        return None
    return obj if isinstance(obj, dict) else None


# ------------------------------------------------------------------------------------ arguments


def unseal_from(data: bytes, key: bytes | None, mission: int, drone: int | None) -> dict[str, Any] | None:
    """:func:`unseal`, and None unless the object names ``mission`` and ``drone`` (None: any drone or none)."""
    obj = unseal(data, key)
    if obj is None or obj.get("mission") != mission or (drone is not None and obj.get("drone") != drone):
        return None
    return obj


def _cell_arg(text: str) -> Cell:
    try:
        x, y = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a cell as X,Y (e.g. 35,60)") from None
    return x, y


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags every process shares: mission, team, seed, model parameters, time scale and key."""
    parser.add_argument("--mission", type=int, default=1, help="mission id (u32; default: 1)")
    parser.add_argument("--drones", type=int, default=2, help="number of drones in the team (default: 2)")
    parser.add_argument("--seed", type=int, default=0, help="mission seed (default: 0)")
    parser.add_argument("--target", type=_cell_arg, default=None, help="target cell X,Y (default: drawn)")
    add_policy_options(parser)
    add_param_options(parser)
    parser.add_argument(
        "--time-scale", type=float, default=0.0, help="wall seconds per unit of simulated time (0: as fast as possible)"
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="the world grants each drone's steps so that no drone acts at mission time t before it holds every "
        "message sent before t: the mission is then the simulator's, bit for bit (default: free-running)",
    )
    add_key_arguments(parser)


def add_key_arguments(parser: argparse.ArgumentParser) -> None:
    """``--key-file F | --key-env VAR | --insecure``, read by :func:`key_from_args`."""
    keys = parser.add_mutually_exclusive_group()
    keys.add_argument("--key-file", type=Path, help="file holding the mission's key (its bytes)")
    keys.add_argument("--key-env", metavar="VAR", help="environment variable holding the mission's key (UTF-8)")
    keys.add_argument("--insecure", action="store_true", help="run without a key: messages are not authenticated")


def team_of(args: argparse.Namespace, params: SearchParams) -> dict[str, Any]:
    """What every drone of the mission must share: the parameters, the policy and its options (JSON).

    The world compares an agent's with its own in the (authenticated) start exchange and refuses an
    agent that differs; the world's status echoes it.
    """
    return {
        "params": params.to_dict(),
        "policy": args.policy,
        "policy_kwargs": policy_kwargs_from_args(args),
        "lockstep": bool(getattr(args, "lockstep", False)),
    }


def team_difference(mine: dict[str, Any], theirs: Any) -> str | None:
    """None if two :func:`team_of` agree, else what differs, the mission's (``mine``) first (``a: mission 4.0,
    this drone 3.0``)."""
    if not isinstance(theirs, dict):
        return "no parameters given"
    differ = []
    for name in ("policy", "policy_kwargs", "lockstep"):
        if mine.get(name) != theirs.get(name):
            differ.append(f"{name}: mission {mine.get(name)!r}, this drone {theirs.get(name)!r}")
    ours, others = mine.get("params", {}), theirs.get("params")
    if not isinstance(others, dict):
        differ.append("params: missing")
    else:
        differ += [
            f"{name}: mission {ours.get(name)!r}, this drone {others.get(name)!r}"
            for name in sorted(set(ours) | set(others))
            if ours.get(name) != others.get(name)
        ]
    return "; ".join(differ) or None


def key_from_args(args: argparse.Namespace) -> bytes | None:
    """The mission's key, or None with ``--insecure``; ValueError when neither is given or the key is empty."""
    if args.key_file is not None:
        key = args.key_file.read_bytes()
    elif args.key_env is not None:
        key = os.environ.get(args.key_env, "").encode()
    elif args.insecure:
        return None
    else:
        raise ValueError("a mission needs a key: give --key-file FILE or --key-env VAR (or --insecure)")
    if not key:
        raise ValueError("the mission's key is empty")
    return key


def add_world_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``world``."""
    add_mission_arguments(parser)
    add_max_lead_argument(parser)
    _add_late_drone(parser)
    add_network_arguments(parser)


def add_max_lead_argument(parser: argparse.ArgumentParser) -> None:
    """``--max-lead``: how far a drone's clock may run ahead of the slowest drone's."""
    parser.add_argument(
        "--max-lead",
        type=float,
        default=1.0,
        help="hold a drone's scans while its clock is more than this much simulated time ahead of the slowest "
        "drone's (default: 1; inf: never), so that drones interleave as in the simulator whatever their CPU",
    )


def _add_late_drone(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--late-drone",
        type=int,
        default=None,
        metavar="K",
        help="drone K may join after the mission started: the others start without it (default: none)",
    )


def add_peer_arguments(parser: argparse.ArgumentParser) -> None:
    """``--period`` and ``--keyframe-every``: a drone's publishing cadence (:class:`~comms.peer.DronePeer`),
    with :class:`~comms.bus.CommModel`'s defaults, so that processes publish as the simulator's drones do."""
    parser.add_argument(
        "--period",
        type=float,
        default=CommModel.period,
        help="publish scans made at one cell once the oldest is this old (default: %(default)s; they go out "
        "anyway when the drone leaves the cell or declares)",
    )
    parser.add_argument(
        "--keyframe-every",
        type=int,
        default=CommModel.keyframe_every,
        help="every this many evidence messages is the drone's whole log (default: %(default)s)",
    )


def peer_flags(args: argparse.Namespace) -> list[str]:
    """The options of :func:`add_peer_arguments` as given, for a child process."""
    return ["--period", repr(args.period), "--keyframe-every", str(args.keyframe_every)]


def add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``agent``."""
    parser.add_argument("--id", type=int, required=True, help="this drone's id, in [0, drones)")
    add_peer_arguments(parser)
    _add_late_drone(parser)
    add_mission_arguments(parser)
    add_network_arguments(parser)


def mission_from_args(args: argparse.Namespace) -> tuple[SearchParams, bytes | None]:
    """The parameters and the key of the mission flags, checked (ValueError names the flag at fault)."""
    params = params_from_args(args)
    make_policy(args.policy, params, np.random.default_rng(0), **policy_kwargs_from_args(args))
    key = key_from_args(args)
    if not 1 <= args.drones <= 1000:
        raise ValueError(f"--drones={args.drones}: must be in [1, 1000]")
    late = getattr(args, "late_drone", None)
    if late is not None and not 0 <= late < args.drones:
        raise ValueError(f"--late-drone={late}: must be in [0, {args.drones})")
    if late is not None and args.lockstep:
        raise ValueError("--late-drone: a late drone cannot join a mission in --lockstep (it would miss its steps)")
    return params, key


def exit_on_sigterm() -> None:
    """Turn SIGTERM into ``SystemExit(128 + 15)`` in the main thread, so that with-blocks unwind."""

    # SIGTERM (launch stopping a child) must unwind the with-blocks: an unclosed Zenoh session can hang
    # the interpreter at exit, and the agent's counters are printed on the way out.
    def stop(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    with contextlib.suppress(ValueError):  # not in the main thread: leave the handler alone
        signal.signal(signal.SIGTERM, stop)


def parse_command(
    add: Callable[[argparse.ArgumentParser], None], argv: Sequence[str] | None, prog: str
) -> argparse.Namespace:
    """``argv`` parsed by a parser named ``prog`` that ``add`` set up."""
    parser = argparse.ArgumentParser(prog=prog)
    add(parser)
    return parser.parse_args(argv)


# ---------------------------------------------------------------------------------------- world


def _report_json(report: ScanReport) -> dict[str, Any]:
    return {"scan": report.scan.tolist(), "cells": report.cells.tolist()}


def _report_from_json(obj: dict[str, Any]) -> ScanReport:
    scan = np.asarray(obj["scan"], dtype=np.int64).reshape(-1)
    cells = np.asarray(obj["cells"], dtype=np.int64).reshape(-1, 2)
    return ScanReport(scan=scan, cells=cells)


@dataclass
class _DroneView:
    """What the world knows of one drone."""

    clock: float = 0.0
    cell: Cell | None = None
    """Where its latest scan request was made (None before its first)."""
    done: bool = False
    published: int = 0
    """Evidence and intent messages it says it has published (its latest query or report)."""
    report: dict[str, Any] = field(default_factory=dict)


class WorldService:
    """The world's state: the scenario (Mission's seed layout), the drones' clocks and the declarations."""

    def __init__(
        self,
        params: SearchParams,
        seed: int,
        n_drones: int,
        target: Cell | None,
        max_lead: float = math.inf,
        late: Sequence[int] = (),
        team: dict[str, Any] | None = None,
        lockstep: bool = False,
    ) -> None:
        self.params = params
        self.lockstep = lockstep
        """Grant steps by conservative synchronisation (:meth:`lockstep_bound`) instead of ``max_lead``."""
        self.team = team if team is not None else {"params": params.to_dict()}
        """What the drones must share (:func:`team_of`): an agent that differs is refused at its start."""
        self.max_lead = max_lead
        """How far (simulated time) a drone's clock may run ahead of the slowest awaited drone's."""
        # Mission draws the target, the starts and each drone's sensor streams exactly as the simulator does
        self.mission = Mission(params, seed=seed, n_drones=n_drones, target=target, record=False)
        self.drones = [_DroneView() for _ in range(n_drones)]
        self.declarations: list[tuple[float, int, Cell]] = []
        self.rejected = 0
        """Control messages and queries dropped (bad tag, bad payload, unknown drone)."""
        self.authentic: set[int] = set()
        """Drones that sent a message (query or control) the key authenticates."""
        self.forged: set[int] = set()
        """Drones in whose name a message came that the key does not authenticate."""
        self.last_request = [-1] * n_drones
        """Per drone, the ``req`` of its latest accepted start or scan query."""
        self.refused: set[int] = set()
        """Drones whose parameters or policy differed from the mission's: not awaited."""
        self.late: set[int] = set(late)
        """Drones that may join late: the mission starts without them, and they are awaited once seen."""
        self.joining: set[int] = set()
        """Late drones seen but not yet scanning: they are catching up on the others' keyframes, which the
        others serve in their own loops, so the others' scans are not held for them meanwhile."""

    def start(self, drone: int, request: dict[str, Any]) -> dict[str, Any]:
        """Where and when ``drone`` starts: at its start cell at 0, or, if it has scanned before (its
        process was restarted), where it scanned last at its clock; a late drone at its joining time.
        A drone whose parameters or policy (the request's ``team``) differ from the mission's is refused."""
        difference = team_difference(self.team, request.get("team"))
        if difference is not None:
            self.refused.add(drone)
            return {"refused": f"its parameters differ from the mission's ({difference})"}
        view = self.drones[drone]
        x, y = self.mission.drones[drone].position if view.cell is None else view.cell
        start: dict[str, Any] = {"x": x, "y": y, "b": self.params.b}
        if drone in self.late or view.cell is not None:
            # it joins the mission at its current time (see :meth:`joined`), not at 0
            start["time"] = view.clock
        if view.cell is not None:
            self.joining.add(drone)
        return start

    def joined(self, drone: int, live: set[int], seen: set[int]) -> None:
        """A late drone's token is first seen: its clock starts at the slowest searching drone's.

        Otherwise its clock, 0 until its first scan query, would hold every other drone's scans.
        """
        clocks = [self.drones[i].clock for i in self._awaited(live, seen) if i != drone and not self.drones[i].done]
        view = self.drones[drone]
        view.clock = max(view.clock, min(clocks, default=0.0))
        self.joining.add(drone)

    def request(self, drone: int, data: bytes, key: bytes | None, mission: int) -> dict[str, Any] | None:
        """The start or scan query ``data`` of ``drone``, if authentic and newer than the last; else None.

        A rejected query is counted in :attr:`rejected`.
        """
        obj = unseal_from(data, key, mission, drone)
        req = None if obj is None else obj.get("req")
        if not isinstance(req, int) or isinstance(req, bool) or req <= self.last_request[drone]:
            self.rejected += 1
            self.forged.add(drone)
            return None
        self.last_request[drone] = req
        self.authentic.add(drone)
        return obj

    def check_step(self, drone: int, what: str, request: Any) -> tuple[float, float]:
        """``(start, end)`` of a valid scan or sync request (and the drone's clock is at least its start),
        else ValueError. A sync request (lockstep: the drone has reached ``time``) starts and ends there."""
        now = float(request["time"])
        published = request.get("published", 0)
        if not math.isfinite(now) or isinstance(published, bool) or not isinstance(published, int) or published < 0:
            raise ValueError(f"bad {what} request {request!r}")
        if what == "scan":
            x, y, n = int(request["x"]), int(request["y"]), int(request["n"])
            if not (0 <= x < self.params.b and 0 <= y < self.params.b) or not 1 <= n <= 10_000:
                raise ValueError(f"bad scan request {request!r}")
            end = now + n * self.params.tau0
            self.drones[drone].cell = (x, y)
        elif what == "sync" and self.lockstep:
            end = now
        else:
            raise ValueError(f"a {what} request outside lockstep")
        view = self.drones[drone]
        view.clock = max(view.clock, now)
        view.published = max(view.published, published)
        self.joining.discard(drone)
        return now, end

    def lockstep_bound(self, drone: int, pending: dict[int, float], live: set[int], seen: set[int]) -> float:
        """The latest end a step of ``drone`` may have to be granted in lockstep.

        Every other drone still searching has published all it will ever send before the end of its own
        pending step (or, with none pending, before its clock): a step ending no later than the earliest
        of those can be granted, knowing every message made before its end (conservative
        synchronisation). The drones whose steps end earliest are always granted: it never deadlocks.
        """
        others = [i for i in self._awaited(live, seen) if i != drone and not self.drones[i].done]
        return min((pending.get(i, self.drones[i].clock) for i in others), default=math.inf)

    def declared_by(self) -> float:
        """The time of the earliest declaration (inf before any): in lockstep no step ends after it, as no
        event of the simulator's does."""
        return min(self.declarations)[0] if self.declarations else math.inf

    def step(self, drone: int, what: str, request: dict[str, Any]) -> dict[str, Any]:
        """The reply to a granted scan or sync request; in lockstep with ``need``: per other drone, how many
        messages it had published (the drone waits to have heard them all before its step's end)."""
        answer = self.scan(drone, request) if what == "scan" else {}
        if what == "sync":
            view = self.drones[drone]
            view.clock = max(view.clock, float(request["time"]))
        if self.lockstep:
            answer["need"] = {str(i): view.published for i, view in enumerate(self.drones) if i != drone}
        return answer

    def horizon(self, live: set[int], seen: set[int]) -> float:
        """Latest request time served now: ``max_lead`` past the clock of the slowest drone still searching.

        The slowest drone's own request is always within it, so holding the others never deadlocks.
        """
        searching = [i for i in self._awaited(live, seen) if not self.drones[i].done and i not in self.joining]
        return min((self.drones[i].clock for i in searching), default=math.inf) + self.max_lead

    def scan(self, drone: int, request: dict[str, Any]) -> dict[str, Any]:
        """The report of the scans ``request`` (checked by :meth:`check_scan`) asks of ``drone``'s sensor."""
        position = (int(request["x"]), int(request["y"]))
        n = int(request["n"])
        view = self.drones[drone]
        view.clock = max(view.clock, float(request["time"]) + n * self.params.tau0)
        state = self.mission.drones[drone]
        return _report_json(self.mission.sensor.sample(state.sensor_streams, position, self.mission.target, n))

    def declare(self, drone: int, obj: dict[str, Any]) -> None:
        cell = (int(obj["x"]), int(obj["y"]))
        self.declarations.append((float(obj["time"]), drone, cell))
        self.drones[drone].clock = max(self.drones[drone].clock, float(obj["time"]))

    def report(self, drone: int, obj: dict[str, Any]) -> None:
        view = self.drones[drone]
        view.clock = max(view.clock, float(obj.get("time", 0.0)))
        view.done = view.done or bool(obj.get("done", False))
        published = obj.get("published", 0)
        if isinstance(published, int) and not isinstance(published, bool) and published >= 0:
            view.published = max(view.published, published)
        view.report = {k: obj[k] for k in ("sent", "received", "rejected", "accepted", "full_rings") if k in obj}

    def outcome(
        self, live: set[int], seen: set[int], force: bool, pending: dict[int, float] | None = None
    ) -> dict[str, Any] | None:
        """The status once the mission is decided, else None; ``force`` decides with what is known.

        ``pending`` gives the end of each drone's step held by the world (lockstep): such a drone can
        declare no earlier than that.

        ``live`` are the drones whose token is up, ``seen`` those whose token ever was: a drone not yet
        seen is still awaited, a drone seen and gone (e.g. its process killed: on loopback its token goes
        at once) can change nothing any more and is not waited for, and neither is one whose messages the
        key rejects. The status reports the gone drones (``gone`` per drone).
        """
        p = self.params
        waiting = [i for i in self._awaited(live, seen) if not self.drones[i].done]
        if self.declarations:
            first = min(self.declarations)
            ahead = pending or {}
            if not force and any(max(self.drones[i].clock, ahead.get(i, -math.inf)) < first[0] for i in waiting):
                return None
            now, by, cell = first
            correct, within_one = verdict(cell, self.mission.target)
            found = {"found": True, "correct": correct, "within_one": within_one, "declared_by": by}
            return self._status(live, seen, search_time=now, declared_cell=list(cell), **found)
        if waiting and not force:
            return None
        return self._status(
            live, seen, found=False, correct=False, within_one=False, declared_by=None, search_time=p.t_max
        )

    @property
    def untrusted(self) -> set[int]:
        """Drones not waited for: in their name only messages the key rejects came (an intruder, or a
        drone whose key is wrong); a forged message in the name of a drone that authenticated does not
        make it untrusted, so that nobody without the key can stop the world waiting for a drone."""
        return (self.forged - self.authentic) | self.refused

    def _awaited(self, live: set[int], seen: set[int]) -> list[int]:
        return [
            i
            for i in range(len(self.drones))
            if (i in live or (i not in seen and i not in self.late)) and i not in self.untrusted
        ]

    def ready(self, seen: set[int]) -> bool:
        """Whether the start queries are served: every drone not allowed to be late has been seen."""
        return set(range(len(self.drones))) - self.late <= seen

    def _status(self, live: set[int], seen: set[int], **fields: Any) -> dict[str, Any]:
        # ``gone``: the drone's token was up and went before the mission was decided (its process died or
        # was cut off); ``alive``: its token is up now
        return {
            **fields,
            "declared_cell": fields.get("declared_cell"),
            "target": list(self.mission.target),
            "drones": [
                dict(
                    view.report,
                    clock=view.clock,
                    done=view.done,
                    trusted=i not in self.untrusted,
                    alive=i in live,
                    gone=i in seen and i not in live,
                )
                for i, view in enumerate(self.drones)
            ],
            "rejected": self.rejected,
            "team": self.team,
        }


def world_main(argv: Sequence[str] | None = None) -> int:
    """``world``: serve the scenario, judge the mission, publish and print its status (0: decided, 2: bad flags)."""
    return world_command(parse_command(add_world_arguments, argv, "swarm-search world"))


def world_command(args: argparse.Namespace) -> int:
    """``world`` on arguments parsed by a parser set up with :func:`add_world_arguments` (e.g. a subcommand's)."""
    exit_on_sigterm()
    try:
        params, key = mission_from_args(args)
        late = () if args.late_drone is None else (args.late_drone,)
        service = WorldService(
            params,
            args.seed,
            args.drones,
            args.target,
            max_lead=args.max_lead,
            late=late,
            team=team_of(args, params),
            lockstep=args.lockstep,
        )
        conf = config_from_args(args)
    except ValueError as error:
        print(f"world: {error}", file=sys.stderr)
        return 2
    status = run_world(service, conf, args.mission, key)
    print(json.dumps(status), flush=True)
    return 0


def run_world(service: WorldService, conf: zenoh.Config, mission: int, key: bytes | None) -> dict[str, Any]:
    """Serve ``service`` on a session opened with ``conf`` until the mission is decided; its status."""
    ring = zenoh.handlers.RingChannel
    n = len(service.drones)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(zenoh.open(conf))
        starts = [
            stack.enter_context(session.declare_queryable(world_key(mission, "start", i), ring(64))) for i in range(n)
        ]
        steps = {
            what: [
                stack.enter_context(session.declare_queryable(world_key(mission, what, i), ring(64))) for i in range(n)
            ]
            for what in ("scan", "sync")
        }
        controls = {
            what: stack.enter_context(session.declare_subscriber(control_key(mission, "*", what), ring(4096)))
            for what in ("declare", "report")
        }
        alive = stack.enter_context(
            session.liveliness().declare_subscriber(alive_key(mission, "*"), ring(1024), history=True)
        )
        stack.enter_context(session.liveliness().declare_token(world_key(mission, "alive")))
        live: set[int] = set()
        seen: set[int] = set()
        judge_by: float | None = None
        status: dict[str, Any] | None = None
        # scan and sync queries not granted yet, by drone, oldest first: (start, end, what, request, query)
        held: list[collections.deque[tuple[float, float, str, dict[str, Any], zenoh.Query]]] = [
            collections.deque() for _ in range(n)
        ]
        while status is None:
            busy = False
            # starts are the barrier: no drone begins before the whole team is up (and so subscribed), but
            # for a drone allowed to be late, which catches up on the others' keyframes when it joins
            # a query left without a reply is finalized: its requester stops waiting
            for i, queryable in enumerate(starts if service.ready(seen) else ()):
                while (query := queryable.try_recv()) is not None:
                    busy = True
                    with query:
                        request = service.request(i, _query_bytes(query), key, mission)
                        if request is not None:
                            reply = _reply(mission, i, request, service.start(i, request))
                            query.reply(world_key(mission, "start", i), seal(reply, key))
            for what, queryables in steps.items():
                for i, queryable in enumerate(queryables):
                    while (query := queryable.try_recv()) is not None:
                        busy = True
                        request = service.request(i, _query_bytes(query), key, mission)  # counts a rejection
                        try:
                            if request is not None:
                                held[i].append((*service.check_step(i, what, request), what, request, query))
                                continue
                        except (ValueError, KeyError, TypeError):
                            service.rejected += 1
                        with query:
                            pass
            horizon = service.horizon(live, seen)
            pending = {i: queue[0][1] for i, queue in enumerate(held) if queue}
            for i, queue in enumerate(held):
                while queue and (
                    queue[0][1] <= min(service.lockstep_bound(i, pending, live, seen), service.declared_by())
                    if service.lockstep
                    else queue[0][0] <= horizon
                ):
                    busy = True
                    _, _, what, request, query = queue.popleft()
                    with query:
                        reply = _reply(mission, i, request, service.step(i, what, request))
                        query.reply(world_key(mission, what, i), seal(reply, key))
            for what, subscriber in controls.items():
                while (sample := subscriber.try_recv()) is not None:
                    busy = True
                    drone = _drone_of(str(sample.key_expr), n)
                    obj = None if drone is None else unseal_from(sample.payload.to_bytes(), key, mission, drone)
                    try:
                        if drone is not None:
                            (service.forged if obj is None else service.authentic).add(drone)
                        if drone is None or obj is None:
                            raise ValueError("not a control message of this mission")
                        (service.declare if what == "declare" else service.report)(drone, obj)
                    except (ValueError, KeyError, TypeError):
                        service.rejected += 1
            while (sample := alive.try_recv()) is not None:
                drone = _drone_of(str(sample.key_expr), n)
                if drone is not None:
                    if drone in service.late and drone not in seen and sample.kind == zenoh.SampleKind.PUT:
                        service.joined(drone, live, seen)
                    (live.add if sample.kind == zenoh.SampleKind.PUT else live.discard)(drone)
                    seen.add(drone)
            if service.declarations and judge_by is None:
                judge_by = time.monotonic() + JUDGE_GRACE
            # every drone that joined has gone: nobody is left to declare
            gone = bool(seen) and not live
            force = gone or (judge_by is not None and time.monotonic() > judge_by)
            status = service.outcome(live, seen, force, {i: queue[0][1] for i, queue in enumerate(held) if queue})
            if not busy:
                time.sleep(0.0005)
        for queue in held:
            for *_, query in queue:
                with query:  # the mission is over: release the drones still waiting
                    pass
        status.update(forced=force, mission=mission)
        session.put(world_key(mission, "status"), seal(status, key), congestion_control=_BLOCK)
        # the put is asynchronous: give it time to leave before the session closes
        time.sleep(0.2)
    return status


def _query_bytes(query: zenoh.Query) -> bytes:
    return query.payload.to_bytes() if query.payload is not None else b""


def _reply(mission: int, drone: int, request: dict[str, Any], answer: dict[str, Any]) -> dict[str, Any]:
    """The reply to ``request``: ``answer``, naming mission, drone and the request's ``req``."""
    return {**answer, "mission": mission, "drone": drone, "req": request["req"]}


def _drone_of(key: str, n: int) -> int | None:
    """The drone id of a ``swarm/<M>/drone/<id>/...`` or ``swarm/<M>/alive/<id>`` key, if in [0, n)."""
    try:
        drone = parse_key(key).drone
    except ValueError:
        return None
    return drone if drone < n else None


# ---------------------------------------------------------------------------------------- agent


def batches_digest(batches: Sequence[ScanBatch]) -> str:
    """SHA-256 of scan batches (seq, cell, scans, detections, in seq order): equal digests, equal evidence."""
    digest = hashlib.sha256()
    for batch in sorted(batches, key=lambda batch: batch.seq):
        digest.update(struct.pack("<QHHH", batch.seq, *batch.position, batch.scans))
        digest.update(np.ascontiguousarray(batch.detections, dtype="<i8").tobytes())
        digest.update(b";")
    return digest.hexdigest()


class MissionRefused(Exception):
    """The world will not have this drone in its mission (its parameters or policy differ)."""


@dataclass
class AgentStats:
    """What an agent prints when it exits."""

    drone: int
    clock: float = 0.0
    scans: int = 0
    declared: bool = False
    status: dict[str, Any] | None = None


class Agent:
    """One drone as a process: its :class:`~comms.peer.DronePeer` and policy, over a :class:`ZenohBus` and a
    world link (the peer holds the map, fusion and message rules the environment's drones have)."""

    def __init__(self, args: argparse.Namespace, params: SearchParams, key: bytes | None) -> None:
        self.args = args
        self.params = params
        self.key = key
        self.id: int = args.id
        self.mission: int = args.mission
        # every counter this drone puts on the wire starts at the wall-clock microsecond: the receivers keep
        # what they hold by number, so a restarted drone must start above its previous run's
        first = time.time_ns() // 1000
        self.peer = DronePeer(
            params,
            self.id,
            mission=self.mission,
            key=key,
            keyframe_every=args.keyframe_every,
            period=args.period,
            first_seq=first,
        )
        self.threat_map = self.peer.threat_map
        _, seeds = mission_seeds(args.seed, args.drones)
        rng = np.random.default_rng(seeds[self.id][1])
        self.team = team_of(args, params)
        kwargs = {**team_policy_kwargs(params, args.policy), **self.team["policy_kwargs"]}
        self.policy = make_policy(args.policy, params, rng, **kwargs)
        self.query_seq = first
        self.published = 0
        """Evidence and intent messages this drone has published (the world counts them for lockstep)."""
        self.stats = AgentStats(self.id)
        self.position: Cell = (0, 0)
        self.last_action: Action | None = None
        self.last_flight: float | None = None
        self.world_gone = False
        self.status_rejected = 0
        self.replies_rejected = 0
        """World replies dropped: not authentic, or answering another request."""
        self.peers_seen: set[int] = set()
        self.peers_gone: set[int] = set()
        """Peers whose liveliness token was up and went while this drone still ran (e.g. a killed drone)."""
        self.late: bool = args.late_drone == self.id
        """Whether this drone joins after the others started: it then catches up on their logs."""
        self.keyframes_served: list[dict[str, Any]] = []
        """The logs this drone served on request: seq, time and :func:`batches_digest` of each."""
        self.caught_up: dict[str, dict[str, Any]] = {}
        """Late or restarted drone only: per other origin, the log it fused on joining and what it then held."""
        self.resumed = False
        """Whether the world started this drone where an earlier run of it left off (a restarted process)."""
        self.copies_served: list[dict[str, Any]] = []
        """The copies of other drones' batches this drone served on request: origin, seq and digest of each."""
        self.restored: dict[str, Any] | None = None
        """Restarted drone only: the batches of its earlier run it took back (seq, digest, holders)."""

    # ---- wiring

    def run(self, conf: zenoh.Config, link_conf: zenoh.Config) -> AgentStats:
        """Join, search and wait for the status; ``link_conf`` opens the world link's session."""
        with contextlib.ExitStack() as stack:
            self.bus = stack.enter_context(ZenohBus(conf, self.mission, self.id))
            self.bus.set_keyframe_provider(self._keyframe)
            self.bus.set_copy_provider(self._copy)
            # the world link: a session of its own, since ZenohBus keeps its session to itself
            self.link = stack.enter_context(zenoh.open(link_conf))
            ring = zenoh.handlers.RingChannel
            self.status_sub = stack.enter_context(
                self.link.declare_subscriber(world_key(self.mission, "status"), ring(16))
            )
            self.world_alive = stack.enter_context(
                self.link.liveliness().declare_subscriber(world_key(self.mission, "alive"), ring(16), history=True)
            )
            if self._join():
                self._search()
            self._wait_status()
        return self.stats

    def _join(self) -> bool:
        """Take the start from the world and wait for the team; False if the mission ended first."""
        deadline = time.monotonic() + JOIN_TIMEOUT
        start = None
        while start is None:
            # what arrives meanwhile is drained (and the world may end the mission before answering:
            # it never answers a drone whose key it does not know)
            if self._receive():
                return False
            if time.monotonic() > deadline:
                raise TimeoutError("the world did not answer the start query")
            start = self._query("start", {"team": self.team}, timeout=1.0)
            if start is None:
                time.sleep(0.1)
        if "refused" in start:
            raise MissionRefused(f"the world refused this drone: {start['refused']}")
        self.position = (int(start["x"]), int(start["y"]))
        self.stats.clock = float(start.get("time", 0.0))
        # the world knows where this drone scanned last: an earlier run of it searched, then stopped
        self.resumed = not self.late and self.stats.clock > 0
        # wait for the whole team, so that no early evidence goes to a peer not yet subscribed (a late
        # drone is not waited for: it catches up on the logs when it joins)
        others = set(range(self.args.drones)) - {self.id, self.args.late_drone}
        while not others <= self.bus.peers() and time.monotonic() < deadline:
            self._receive()
            time.sleep(0.01)
        if self.resumed:
            self._take_back()
        if self.late or self.resumed:
            self._catch_up()
        return True

    def _take_back(self) -> None:
        """Ask the others for their copies of this drone's own batches and take back all they hold.

        A restarted process starts with an empty map; the others hold the batches its earlier run sent,
        and each holder may miss some: the union of their copies is taken back.
        """
        holders = []
        for holder, data in sorted(self.bus.request_keyframes(timeout=5.0, origin=self.id).items()):
            message = self.peer.decoder.decode(data)
            if message is None or message.mission != self.mission or message.kind is not Kind.LOG:
                continue
            if message.origin != self.id:
                continue
            try:
                self.peer.fusion.restore_own(message.update())
            except ValueError:
                continue
            holders.append(holder)
        if holders:
            log = self.peer.fusion.log
            self.restored = {"seq": log[-1].seq, "batches": len(log), "digest": batches_digest(log), "holders": holders}

    def _catch_up(self) -> None:
        """Request the others' logs and fuse them now: the map a late drone starts from.

        Its clock moves to the latest log's time (it joins the mission now, and the logs are the others'
        present evidence). What it holds of each origin right after is recorded (``caught_up``) with the
        digest of the log, which the origin records too (``keyframes_served``).
        """
        messages = []
        for sender, data in sorted(self.bus.request_keyframes(timeout=5.0).items()):
            message = self.peer.decoder.decode(data)
            if message is None or message.mission != self.mission or message.kind is not Kind.LOG:
                continue
            if message.origin == sender and message.origin != self.id:
                messages.append(message)
        if messages:
            self.stats.clock = max(self.stats.clock, max(message.time for message in messages))
        for message in messages:
            self.peer.fusion.receive(message.update())
            held = self.peer.fusion.evidence_of(message.origin)
            assert held is not None
            logged = np.zeros(self.params.C)
            for batch in message.batches:
                evidence = scan_evidence(self.threat_map.model, batch.position, batch.scans, batch.detections)
                logged.reshape(self.params.b, self.params.b)[evidence.region] += evidence.window
                logged.reshape(self.params.b, self.params.b)[tuple(evidence.far_cells.T)] += evidence.far_values
            self.caught_up[str(message.origin)] = {
                "seq": message.seq,
                "time": message.time,
                "digest": batches_digest(message.batches),
                "batches": len(message.batches),
                "held_batches": self.peer.fusion.batches_of(message.origin),
                "max_abs_diff": float(np.max(np.abs(held - logged))),
            }
        self._maybe_declare()

    def _query(self, what: str, payload: dict[str, Any], timeout: float = QUERY_TIMEOUT) -> dict[str, Any] | None:
        """The world's authentic reply to the ``what`` query ``payload`` (None if none came in ``timeout``)."""
        self.query_seq += 1
        req = self.query_seq
        replies = self.link.get(
            world_key(self.mission, what, self.id),
            payload=seal({**payload, **self._signature(), "req": req}, self.key),
            timeout=timeout,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        while True:
            try:
                reply = replies.try_recv()
            except zenoh.ZError:  # the stream has ended (every reply in, or the timeout)
                return None
            if reply is None:
                # the world may hold this query a while: keep answering keyframe queries meanwhile
                self.bus.serve()
                time.sleep(POLL)
                continue
            if reply.ok is None:
                continue
            obj = unseal_from(reply.ok.payload.to_bytes(), self.key, self.mission, self.id)
            if obj is not None and obj.get("req") == req:
                return obj
            self.replies_rejected += 1

    def _copy(self, origin: int) -> bytes | None:
        update = self.peer.fusion.copy_of(origin, self.stats.clock)
        if update is None:
            return None
        self.copies_served.append({"origin": origin, "seq": update.seq, "digest": batches_digest(update.batches)})
        return self.peer.copy_of(origin, self.stats.clock)

    def _keyframe(self) -> bytes | None:
        data = self.peer.keyframe(self.stats.clock)
        if data is not None:
            log = self.peer.fusion.log
            served = {"seq": log[-1].seq, "time": self.stats.clock, "digest": batches_digest(log)}
            self.keyframes_served.append(served)
        return data

    # ---- receiving

    def _receive(self) -> bool:
        """Drain the bus (what arrives is held by the peer) and the world link; whether the mission is over."""
        for _channel, _sender, data in self.bus.drain():
            self.peer.hear(data)
        while (sample := self.status_sub.try_recv()) is not None:
            status = unseal_from(sample.payload.to_bytes(), self.key, self.mission, None)
            if status is None:
                self.status_rejected += 1
            else:
                self.stats.status = status
        while (sample := self.world_alive.try_recv()) is not None:
            self.world_gone = sample.kind == zenoh.SampleKind.DELETE
        peers = self.bus.peers()
        self.peers_gone |= self.peers_seen - peers
        self.peers_seen |= peers
        return self.stats.status is not None or self.world_gone

    def _point(self, need: Any = None) -> None:
        """One of this drone's event points (the end of a scan or of a move), at its clock: take in what
        the others sent before it, as :class:`~comms.peer.DronePeer` and the simulator do.

        ``need`` (lockstep: the world's grant) is, per other drone, how many messages it had published when
        the grant was made: they are waited for, so that every message made before this point is held.
        """
        self._receive()
        if need:
            wanted = {int(drone): int(count) for drone, count in need.items()}
            deadline = time.monotonic() + QUERY_TIMEOUT
            while any(self.peer.heard.get(drone, 0) < count for drone, count in wanted.items()):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"lockstep: the messages the world counted ({wanted}) did not all arrive")
                time.sleep(POLL)
                self._receive()
        changed, relays = self.peer.take_in(self.stats.clock)
        self._send(relays)
        if changed:
            self._maybe_declare()

    def _send(self, messages: list[Outgoing]) -> None:
        for message in messages:
            self.bus.publish(message.channel, message.data)
            if message.kind is not Kind.POSE:
                self.published += 1
            if message.kind in (Kind.PHASE, Kind.LOG):
                self._publish_pose(Phase.SCAN)

    def _publish_pose(self, phase: Phase) -> None:
        """Where this drone is and what it does, to a monitor; its clock and counters, to the world."""
        self._send([self.peer.pose(self.stats.clock, self.position, phase)])
        self._report(done=False)

    # ---- acting

    def _search(self) -> None:
        p = self.params
        while not self._receive() and not self.stats.declared:
            obs = Observation(
                position=self.position,
                time=self.stats.clock,
                threat_map=self.threat_map,
                last_action=self.last_action,
                last_flight_length=self.last_flight,
                intents=self.peer.announced(),
            )
            action = self.policy.act(obs)
            if isinstance(action, Scan):
                if not self._scan(action):
                    return
                continue
            duration = travel_time(p, self.position, action)
            if self.stats.clock + duration > p.t_max:
                return
            if action.cell != self.position:
                self._send(self.peer.leaving(self.stats.clock))
            if isinstance(action, Fly):
                self.last_flight = p.R0 * math.dist(self.position, action.cell)
            self._send([self.peer.intent(self.stats.clock, action.cell)])
            self._advance(duration)
            self.position = action.cell
            self.last_action = action
            grant = None
            if self.args.lockstep:
                grant = self._query("sync", {"time": self.stats.clock, "published": self.published})
                if grant is None:
                    if self._world_ended(timeout=2.0):
                        return
                    raise TimeoutError("the world did not answer a sync query")
            self._point(None if grant is None else grant.get("need"))
            self._publish_pose(Phase.FLY if isinstance(action, Fly) else Phase.MOVE)

    def _scan(self, action: Scan) -> bool:
        """Scan ``action.count`` times, one query each; False when the time budget is spent."""
        p = self.params
        for _ in range(action.count):
            if scans_that_fit(p, self.stats.clock, p.t_max) < 1:
                return False
            request = {"x": self.position[0], "y": self.position[1], "n": 1, "time": self.stats.clock}
            reply = self._query("scan", {**request, "published": self.published})
            if reply is None:
                # no answer is normal when the world has just ended the mission (its token goes with it)
                if self._world_ended(timeout=2.0):
                    return False
                raise TimeoutError("the world did not answer a scan query")
            report = _report_from_json(reply)
            self._advance(p.tau0)
            self._point(reply.get("need"))
            if self.stats.declared:  # on what it received: the scan is not made
                return True
            done, stopped = self.threat_map.integrate(self.position, 1, report, self.peer.stop_logodds)
            self.stats.scans += 1
            self._send(self.peer.scanned(self.stats.clock, self.position, done, report.cells[report.scan < done]))
            if stopped:
                self._maybe_declare()
            # between scans, take in what the others sent: they may declare, or their evidence may
            if self._receive() or self.stats.declared:
                return True
        self.last_action = action
        return True

    def _world_ended(self, timeout: float) -> bool:
        """Whether the status arrives or the world's token goes within ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not self._receive():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def _advance(self, duration: float) -> None:
        if self.args.time_scale > 0:
            # in slices, answering keyframe queries between them: a flight in real time can last minutes
            until = time.monotonic() + self.args.time_scale * duration
            while (left := until - time.monotonic()) > 0:
                time.sleep(min(left, 0.05))
                self.bus.serve()
        self.stats.clock += duration

    def _maybe_declare(self) -> None:
        if self.stats.declared or not self.peer.should_declare():
            return
        x, y = self.threat_map.argmax()
        self.stats.declared = True
        self._send(self.peer.declaring(self.stats.clock))
        self.link.put(
            control_key(self.mission, self.id, "declare"),
            seal({**self._signature(), "x": x, "y": y, "time": self.stats.clock}, self.key),
            congestion_control=_BLOCK,
        )

    def counters(self) -> dict[str, int]:
        decoder = self.peer.decoder
        return {
            "sent": self.bus.counters.messages_sent,
            "received": self.bus.counters.messages_received,
            "accepted": decoder.accepted,
            "rejected": decoder.total_rejected + sum(self.bus.rejected.values()),
            "full_rings": self.bus.full_rings,
        }

    def _signature(self) -> dict[str, int]:
        return {"mission": self.mission, "drone": self.id}

    def _report(self, done: bool) -> None:
        body = {**self._signature(), "time": self.stats.clock, "done": done, "published": self.published}
        body.update(self.counters())
        self.link.put(control_key(self.mission, self.id, "report"), seal(body, self.key), congestion_control=_BLOCK)

    def _wait_status(self) -> None:
        """Tell the world this drone is done, then keep serving until the status comes or the world goes."""
        self._report(done=True)
        self._world_ended(timeout=60.0)


def _any_port(endpoint: str) -> str:
    """``endpoint`` on a port the system picks (``tcp/127.0.0.1:7447`` -> ``tcp/127.0.0.1:0``).

    The world link's session listens on the bus's interface but cannot share its port.
    """
    address, sep, port = endpoint.rpartition(":")
    return f"{address}:0" if sep and port.isdigit() else endpoint


def agent_main(argv: Sequence[str] | None = None) -> int:
    """``agent``: run one drone to the end of the mission; prints its counters as JSON (0: status seen)."""
    return agent_command(parse_command(add_agent_arguments, argv, "swarm-search agent"))


def agent_command(args: argparse.Namespace) -> int:
    """``agent`` on arguments parsed by a parser set up with :func:`add_agent_arguments` (e.g. a subcommand's)."""
    exit_on_sigterm()
    try:
        params, key = mission_from_args(args)
        if not 0 <= args.id < args.drones:
            raise ValueError(f"--id={args.id}: must be in [0, {args.drones})")
        conf = config_from_args(args)
        link_conf = make_config(
            mode=args.mode,
            connect=args.connect,
            listen=[_any_port(endpoint) for endpoint in args.listen],
            config_file=args.config,
            multicast_scouting=not args.no_multicast_scouting,
            extra=args.cfg,
        )
    except ValueError as error:
        print(f"agent: {error}", file=sys.stderr)
        return 2
    agent = Agent(args, params, key)
    code = 1
    try:
        stats = agent.run(conf, link_conf)
        code = 0 if stats.status is not None or agent.world_gone else 1
    except MissionRefused as error:
        print(f"agent: {error}", file=sys.stderr)
        code = 2
    finally:
        # printed on every way out (SIGTERM included), so launch can read the counters
        with contextlib.suppress(Exception):
            line = {"drone": agent.id, "clock": agent.stats.clock, "scans": agent.stats.scans}
            line.update(published=agent.published)
            line.update(declared=agent.stats.declared, status_seen=agent.stats.status is not None)
            line.update(peers_gone=sorted(agent.peers_gone))
            line.update(status_rejected=agent.status_rejected, replies_rejected=agent.replies_rejected)
            line.update(keyframes_served=agent.keyframes_served)
            if agent.late:
                line.update(late=True, caught_up=agent.caught_up)
            if agent.resumed:
                line.update(resumed=True, restored=agent.restored, caught_up=agent.caught_up)
            line.update(copies_served=agent.copies_served)
            line.update(agent.counters())
            print(json.dumps(line), flush=True)
    return code
