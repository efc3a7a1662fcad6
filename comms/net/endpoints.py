"""The endpoints of a process's network flags, checked before a session opens: a TCP or UDP endpoint well
formed with its port in range, and a listener's port free now (other protocols are Zenoh's to check)."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Sequence
from typing import Final

LISTEN_PROTOCOLS: Final = ("tcp", "udp")
"""Protocols whose endpoints are checked (syntax, port in range; a listener's port free) before a session opens."""


def split_endpoint(
    option: str, endpoint: str, protocols: Sequence[str] = LISTEN_PROTOCOLS, any_port: bool = False
) -> tuple[str, str, int]:
    """``(protocol, host, port)`` of ``PROTO/HOST:PORT`` (IPv6 hosts in brackets; ``any_port``: port 0
    allowed, the system's pick); ValueError names ``option``."""
    protocol, slash, rest = endpoint.partition("/")
    address = rest.split("#", 1)[0].split("?", 1)[0]  # Zenoh's metadata and config suffixes
    host, colon, port_text = address.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not slash or protocol not in protocols or not colon or not host or not port_text.isdigit():
        forms = " or ".join(f"{p}/HOST:PORT" for p in protocols)
        raise ValueError(f"{option}={endpoint}: expected {forms} (e.g. tcp/127.0.0.1:7447)")
    port = int(port_text)
    if not (0 if any_port else 1) <= port <= 65535:
        raise ValueError(f"{option}={endpoint}: the port must be in [{0 if any_port else 1}, 65535]")
    return protocol, host, port


def probe_endpoint(stack: contextlib.ExitStack, option: str, protocol: str, host: str, port: int, what: str) -> None:
    """Bind ``host:port`` (kept bound on ``stack``, so that two of ours cannot collide); ValueError names ``option``."""
    kind = socket.SOCK_STREAM if protocol == "tcp" else socket.SOCK_DGRAM
    try:
        family, _, _, _, address = socket.getaddrinfo(host, port, type=kind)[0]
    except (OSError, UnicodeError) as error:
        raise ValueError(f"{option}: {what}: cannot resolve {host!r}: {error}") from None
    probe = stack.enter_context(socket.socket(family, kind))
    # as Zenoh's listener does: a port held only by connections in TIME_WAIT is free
    probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        probe.bind(address)
    except OSError as error:
        raise ValueError(f"{option}: {what}: {protocol} port {port} on {host} is not free ({error.strerror})") from None


def check_endpoints(listen: Sequence[str], connect: Sequence[str]) -> None:
    """The network flags' endpoints checked before a session opens: a TCP or UDP one well formed with its
    port in range, a listener's port free now (other protocols are Zenoh's to check). ValueError names
    ``-l/--listen`` or ``-e/--connect``."""
    with contextlib.ExitStack() as probes:
        for endpoint in dict.fromkeys(listen):
            if endpoint.partition("/")[0] in LISTEN_PROTOCOLS:
                protocol, host, port = split_endpoint("-l/--listen", endpoint, any_port=True)
                if port:
                    probe_endpoint(probes, f"-l/--listen={endpoint}", protocol, host, port, "cannot listen")
    for endpoint in connect:
        if endpoint.partition("/")[0] in LISTEN_PROTOCOLS:
            split_endpoint("-e/--connect", endpoint)
