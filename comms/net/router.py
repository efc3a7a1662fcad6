"""A Zenoh router that admits only one mission's processes (the session of ``swarm-search router``,
:mod:`comms.cli.router`).

Where the mission's processes cannot reach each other (other networks, a NAT), they connect as clients to a
router (``-m client -e tcp/<router>:7447``) which forwards between them. A router opened without
authentication admits anyone, and forwards what anyone puts to every client: the tags would still make
forged messages harmless (nothing unauthenticated changes any state), but the outsider could read, flood
and declare tokens and queryables in the mission. This router requires the mission's Zenoh credentials
(:func:`comms.net.auth.credentials`, derived from the key and the mission id) on every link, as every keyed
process of the mission does, so that an outsider's session is refused at the handshake::

    swarm-search router --mission 7 --key-file mission.key -l tcp/0.0.0.0:7447
    swarm-search world  --mission 7 --key-file mission.key -m client -e tcp/<router>:7447 ...
    swarm-search agent  --mission 7 --key-file mission.key -m client -e tcp/<router>:7447 --id 0 ...

The router holds the derived password, never the key: it cannot tag, so a compromised router can drop or
delay the mission's messages but not forge or change one. It runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from typing import Final

import zenoh

from comms.net.auth import admitted

DEFAULT_LISTEN: Final = "tcp/0.0.0.0:7447"
"""Where the router listens unless ``-l`` says otherwise (Zenoh's default port)."""


def serve_router(
    conf: zenoh.Config, mission: int, key: bytes, listen: Sequence[str], duration: float | None = None
) -> None:
    """Serve as mission ``mission``'s router on a session opened with ``conf`` (a router's, listening on
    ``listen``), admitting only the holders of ``key``, for ``duration`` seconds (None: until interrupted).

    Says on stderr where it listens once the session is open; :class:`zenoh.ZError` if Zenoh cannot open it.
    """
    stop = threading.Event()
    with admitted(key, mission, conf), zenoh.open(conf):
        print(
            f"router: mission {mission}: listening on {', '.join(listen)}; admits only the mission's processes",
            file=sys.stderr,
            flush=True,
        )
        stop.wait(duration)
