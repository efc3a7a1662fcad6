"""``swarm-search agent``: the flags of one drone process, read into an
:class:`~comms.processes.agent.AgentConfig`, and the command that runs it (:mod:`comms.processes.agent`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Sequence

import zenoh

from comms.cli.options import (
    add_identity_arguments,
    add_late_drone_argument,
    add_mission_arguments,
    add_network_arguments,
    add_peer_arguments,
    exit_on_sigterm,
    identity_from_args,
    mission_from_args,
    network_from_args,
    parse_command,
)
from comms.net.auth import admitted
from comms.processes.agent import Agent, AgentConfig, MissionRefused, link_network
from comms.wire.protocol import MAX_DRONE
from swarm.cli.options import integer


def add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``agent``."""
    parser.add_argument(
        "--id", type=integer(0, MAX_DRONE, what="a drone id"), required=True, help="this drone's id, in [0, drones)"
    )
    add_peer_arguments(parser)
    add_late_drone_argument(parser)
    add_mission_arguments(parser)
    add_identity_arguments(parser)
    add_network_arguments(parser)


def agent_config(args: argparse.Namespace) -> AgentConfig:
    """The agent's configuration of flags parsed by :func:`add_agent_arguments` (ValueError naming the flag)."""
    mission, key = mission_from_args(args, "agent")
    identity = identity_from_args(args, args.id)
    return AgentConfig(mission, args.id, key, period=args.period, keyframe_every=args.keyframe_every, identity=identity)


def agent_main(argv: Sequence[str] | None = None) -> int:
    """``agent``: run one drone to the end of the mission; prints its counters as JSON (0: status seen)."""
    return agent_command(parse_command(add_agent_arguments, argv, "swarm-search agent"))


def agent_command(args: argparse.Namespace) -> int:
    """``agent`` on arguments parsed by a parser set up with :func:`add_agent_arguments` (e.g. a subcommand's)."""
    exit_on_sigterm()
    try:
        config = agent_config(args)
        network = network_from_args(args)
        conf = network.zenoh_config()
        link_conf = link_network(network).zenoh_config()
    except ValueError as error:
        print(f"agent: {error}", file=sys.stderr)
        return 2
    return run_agent(Agent(config), conf, link_conf, "agent")


def run_agent(agent: Agent, conf: zenoh.Config, link_conf: zenoh.Config, name: str) -> int:
    """Run ``agent`` (an :class:`Agent` or a liar) to the mission's end on its two sessions' configurations: 0 once it
    saw the world's status, 1 otherwise, 2 if the world refused it; its counters printed on every way out."""
    config = agent.config
    code = 1
    try:
        # nobody without the key opens a session with it
        with admitted(config.key, config.mission.id, conf, link_conf):
            progress = agent.run(conf, link_conf)
        code = 0 if progress.status is not None else 1
        if code:
            reason = "the world is gone (its token went)" if agent.world_gone else "the world's outcome never came"
            print(f"{name}: {reason} before the mission's outcome", file=sys.stderr)
    except MissionRefused as error:
        print(f"{name}: {error}", file=sys.stderr)
        code = 2
    except TimeoutError as error:
        print(f"{name}: {error}", file=sys.stderr)
        code = 1
    finally:
        # printed on every way out (SIGTERM included), so launch can read the counters
        with contextlib.suppress(Exception):
            print(json.dumps(agent.summary()), flush=True)
    return code
