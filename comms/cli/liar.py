"""The flags of a liar process (:mod:`comms.processes.liar`): an agent's, and its strategy. ``launch --byzantine K``
starts these; they are not a ``swarm-search`` command (a tool of attack tests, not of missions)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from comms.cli.agent import add_agent_arguments, agent_config, run_agent
from comms.cli.options import exit_on_sigterm, network_from_args, parse_command
from comms.processes.agent import link_network
from comms.processes.liar import STRATEGIES, LiarConfig, LyingAgent
from swarm.cli.options import integer, real


def add_liar_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of a liar: an agent's, ``--byzantine-strategy``, ``--honest`` and ``--lie-period``."""
    add_agent_arguments(parser)
    parser.add_argument("--byzantine-strategy", choices=STRATEGIES, required=True, help="how it lies")
    parser.add_argument(
        "--honest", type=integer(1, 2**16, what="a team size"), required=True, help="the honest drones, 0 .. N-1"
    )
    parser.add_argument(
        "--lie-period", type=real(0, lo_open=True), default=10.0, help="mission time between two lies (default: 10)"
    )


def liar_main(argv: Sequence[str] | None = None) -> int:
    """A liar process: 0 once it saw the world's status, 1 otherwise, 2 for bad flags."""
    args = parse_command(add_liar_arguments, argv, "liar")
    exit_on_sigterm()
    try:
        config = LiarConfig(agent_config(args), args.byzantine_strategy, args.honest, args.lie_period)
        network = network_from_args(args)
        conf, link_conf = network.zenoh_config(), link_network(network).zenoh_config()
    except ValueError as error:
        print(f"liar: {error}", file=sys.stderr)
        return 2
    return run_agent(LyingAgent(config), conf, link_conf, "liar")
