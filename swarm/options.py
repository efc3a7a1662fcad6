"""The command-line options of the model, shared by every command that runs one (``run``, ``mc``,
``swarm-mc``, ``scaling``, ``world``, ``agent``, ``launch``, ``monitor``): one definition, so that every
parameter reaches every process.

Every field of :class:`~swarm.params.SearchParams` is an option (``--a 4``, ``--pfa-model literal``,
``--t-max 3000``) whose help text is the field's docstring, plus ``--preset``; the policy is ``--policy``
with ``--policy-arg KEY=VALUE`` for its keyword arguments.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import itertools
import json
import textwrap
from dataclasses import fields
from functools import lru_cache
from typing import Any, get_args

from swarm.params import PRESETS, SearchParams, preset
from swarm.policies import POLICIES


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
    """Add one option per :class:`SearchParams` field, plus ``--preset``."""
    group = parser.add_argument_group("model parameters (defaults: the paper's)")
    group.add_argument("--preset", choices=sorted(PRESETS), default="paper", help="named parameter set")
    docs = _field_docs()
    hints = inspect.get_annotations(SearchParams, eval_str=True)
    for f in fields(SearchParams):
        kind = hints[f.name]
        choices = get_args(kind) or None
        convert = int if kind is int else (str if choices else float)
        group.add_argument(
            option_name(f.name),
            dest=f"param_{f.name}",
            type=convert,
            choices=choices,
            default=None,
            metavar=None if choices else f.name.upper(),
            help=f"{docs.get(f.name, '')} (default: {f.default})",
        )


def params_from_args(args: argparse.Namespace) -> SearchParams:
    """The :class:`SearchParams` an argument namespace asks for (raises ``ValueError``)."""
    changes = {
        f.name: getattr(args, f"param_{f.name}")
        for f in fields(SearchParams)
        if getattr(args, f"param_{f.name}") is not None
    }
    return preset(args.preset, **changes)


def param_flags(params: SearchParams) -> list[str]:
    """The options that give ``params`` to another process (every field that differs from the default)."""
    default = SearchParams()
    flags = []
    for f in fields(SearchParams):
        value = getattr(params, f.name)
        if value != getattr(default, f.name):
            flags += [option_name(f.name), repr(value) if isinstance(value, float) else str(value)]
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
        default=[],
        metavar="KEY=VALUE",
        help="policy keyword argument, e.g. neighbours=4 (infotaxis), mu=2 (levy), spacing=10 (sweep)",
    )


def policy_kwargs_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The policy keyword arguments of ``--policy-arg`` options (values read as JSON when they parse)."""
    return parse_policy_args(args.policy_arg)


def parse_policy_args(items: list[str]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--policy-arg {item!r}: give KEY=VALUE (e.g. neighbours=4)")
        try:
            kwargs[key] = json.loads(value)
        except json.JSONDecodeError:
            kwargs[key] = value
    return kwargs
