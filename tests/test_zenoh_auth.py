"""Engine-level admission (:mod:`comms.net.auth`) over real Zenoh sessions on loopback.

Every session has multicast scouting off and explicit ``tcp/127.0.0.1`` endpoints; every wait has a
deadline. A refusal is shown by what does not happen in a quiet window, next to a control peer with the
key that, in the same window and over the same peer, gets everything the attacker does not.
"""

from __future__ import annotations

import contextlib
import json
import re
import stat
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from types import TracebackType

import pytest
import zenoh

from comms.net.auth import CONFIG_KEY, DOMAIN, apply, credentials
from comms.net.zenoh_bus import make_config
from comms.processes.launch import free_ports
from comms.wire.protocol import ALIVE, KEYFRAME, alive_key, drone_key, parse_key

pytestmark = pytest.mark.zenoh
"""Every test here opens real Zenoh sessions (or starts processes that do) on 127.0.0.1."""

DEADLINE = 5.0
"""Seconds any wait for something that must happen may take; on loopback it takes milliseconds."""
QUIET = 0.5
"""Seconds the attacker gets, after the control peer got everything, to get anything at all."""
MISSION = 4242
KEY = b"the mission's key: 32 bytes long"
OTHER_KEY = b"somebody else's key, as long too"


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def config(
    tmp_path: Path,
    name: str,
    key: bytes | None,
    mission: int = MISSION,
    listen: int | None = None,
    connect: Iterable[int] = (),
    mode: str = "peer",
) -> zenoh.Config:
    """A loopback configuration, with :func:`apply`'s credentials of ``key`` for ``mission`` (none if None)."""
    conf = make_config(
        mode=mode,
        listen=[] if listen is None else [endpoint(listen)],
        connect=[endpoint(port) for port in connect],
        multicast_scouting=False,
    )
    if key is not None:
        directory = tmp_path / name
        directory.mkdir()
        apply(conf, key, mission, directory)
    return conf


class Node:
    """A session that does what a drone does on mission :data:`MISSION`, and records what it gets.

    It subscribes to every drone's pose, watches the liveliness tokens, answers keyframe queries with
    its name, declares its own token, and at each :meth:`step` puts its name on its pose key.
    """

    def __init__(self, name: str, drone: int, conf: zenoh.Config) -> None:
        self.name = name
        self.drone = drone
        self.conf = conf
        self.heard: set[str] = set()
        """Names in the pose puts received from other sessions."""
        self.alive: set[int] = set()
        """Drones whose token appeared (other than this one)."""
        self.answers: set[str] = set()
        """Names in the replies to :meth:`ask`."""
        self.queries = 0
        """Keyframe queries received (and answered)."""
        self._stack = contextlib.ExitStack()
        self._replies: zenoh.handlers.Handler[zenoh.Reply] | None = None

    def __enter__(self) -> Node:
        stack = self._stack
        try:
            self.session = stack.enter_context(zenoh.open(self.conf))
            ring = zenoh.handlers.RingChannel
            self._samples = stack.enter_context(
                self.session.declare_subscriber(
                    drone_key(MISSION, "*", "pose"), ring(256), allowed_origin=zenoh.Locality.REMOTE
                )
            )
            self._tokens = stack.enter_context(
                self.session.liveliness().declare_subscriber(alive_key(MISSION, "*"), ring(256), history=True)
            )
            self._queryable = stack.enter_context(
                self.session.declare_queryable(drone_key(MISSION, self.drone, KEYFRAME), ring(256))
            )
            stack.enter_context(self.session.liveliness().declare_token(alive_key(MISSION, self.drone)))
        except BaseException:
            stack.close()
            raise
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self._stack.close()

    def ask(self) -> None:
        """Query every drone's keyframe (every queryable, every reply); replies are collected by :meth:`step`."""
        self._replies = self.session.get(
            drone_key(MISSION, "*", KEYFRAME),
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=DEADLINE,
            allowed_destination=zenoh.Locality.REMOTE,
        )

    def step(self) -> None:
        self.session.put(drone_key(MISSION, self.drone, "pose"), self.name)
        while (query := self._queryable.try_recv()) is not None:
            with query:
                query.reply(drone_key(MISSION, self.drone, KEYFRAME), self.name)
            self.queries += 1
        while (sample := self._samples.try_recv()) is not None:
            self.heard.add(sample.payload.to_string())
        while (token := self._tokens.try_recv()) is not None:
            key = parse_key(token.key_expr)
            assert key.channel == ALIVE
            if token.kind == zenoh.SampleKind.PUT and key.drone != self.drone:
                self.alive.add(key.drone)
        while self._replies is not None:
            try:
                reply = self._replies.try_recv()
            except zenoh.ZError:  # "channel is empty and closed": every queryable reached has finalized
                self._replies = None
                break
            if reply is None:
                break
            if reply.ok is not None:
                self.answers.add(reply.ok.payload.to_string())

    def peers(self) -> set[str]:
        """Zenoh ids of the sessions this one has a transport with."""
        return {str(zid) for zid in self.session.info.peers_zid()}


def run(nodes: Iterable[Node], until: Callable[[], bool], timeout: float) -> bool:
    """Step every node until ``until()`` holds (True) or ``timeout`` seconds have passed (False)."""
    nodes = list(nodes)
    deadline = time.monotonic() + timeout
    while True:
        for node in nodes:
            node.step()
        if until():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)


def test_sessions_with_the_key_exchange_everything(tmp_path: Path) -> None:
    port_a, port_b = free_ports(2)
    with (
        Node("alpha", 1, config(tmp_path, "a", KEY, listen=port_a)) as a,
        Node("bravo", 2, config(tmp_path, "b", KEY, listen=port_b, connect=[port_a])) as b,
    ):
        assert run([a, b], lambda: a.alive == {2} and b.alive == {1}, DEADLINE), (a.alive, b.alive)
        a.ask()
        done = run([a, b], lambda: a.heard == {"bravo"} and b.heard == {"alpha"} and a.answers == {"bravo"}, DEADLINE)
        assert done, (a.heard, b.heard, a.answers)
        assert a.peers() == {str(b.session.zid())}


# what the attacker holds: no usrpwd at all, our user with another key's password, our key's
# credentials of another mission (it still speaks on our mission's keys)
ATTACKERS = {
    "no-credentials": (None, MISSION),
    "wrong-password": (OTHER_KEY, MISSION),
    "other-mission": (KEY, MISSION + 1),
}


@pytest.mark.parametrize("direction", ["attacker-connects", "attacker-listens"])
@pytest.mark.parametrize("attacker", list(ATTACKERS))
def test_a_session_without_the_credentials_is_not_admitted(tmp_path: Path, attacker: str, direction: str) -> None:
    """Alpha and bravo hold the key, xray does not; xray connects to both (or both connect to xray)."""
    xray_key, xray_mission = ATTACKERS[attacker]
    port_a, port_b, port_x = free_ports(3)
    xray_first = direction == "attacker-listens"
    to_xray = [port_x] if xray_first else []
    xray_conf = config(
        tmp_path, "x", xray_key, mission=xray_mission, listen=port_x, connect=[] if xray_first else [port_a, port_b]
    )
    with contextlib.ExitStack() as stack:
        if xray_first:
            x = stack.enter_context(Node("xray", 9, xray_conf))
        a = stack.enter_context(Node("alpha", 1, config(tmp_path, "a", KEY, listen=port_a, connect=to_xray)))
        b = stack.enter_context(Node("bravo", 2, config(tmp_path, "b", KEY, listen=port_b, connect=[port_a, *to_xray])))
        if not xray_first:
            x = stack.enter_context(Node("xray", 9, xray_conf))
        nodes = [a, b, x]
        # the control: bravo's token, and so its queryable declared before it, reached alpha
        assert run(nodes, lambda: 2 in a.alive and 1 in b.alive, DEADLINE), (a.alive, b.alive)
        a.ask()
        assert run(nodes, lambda: "bravo" in a.answers and "bravo" in a.heard and "alpha" in b.heard, DEADLINE)
        run(nodes, lambda: False, QUIET)

        assert a.heard == {"bravo"} and b.heard == {"alpha"}, "xray's puts arrived"
        assert a.alive == {2} and b.alive == {1}, "xray's token was seen"
        assert a.answers == {"bravo"}, "xray's queryable answered"
        assert x.heard == set() and x.alive == set() and x.queries == 0, "xray got something of ours"
        assert x.answers == set()
        # no transport at all, not a filtered one
        xray_id = str(x.session.zid())
        assert xray_id not in a.peers() and xray_id not in b.peers()
        assert x.peers() == set()


@pytest.mark.parametrize("mode", ["peer", "router"])
@pytest.mark.parametrize("attacker", list(ATTACKERS))
def test_a_client_without_the_credentials_cannot_open_a_session(tmp_path: Path, attacker: str, mode: str) -> None:
    xray_key, xray_mission = ATTACKERS[attacker]
    (port,) = free_ports(1)
    with Node("alpha", 1, config(tmp_path, "a", KEY, listen=port, mode=mode)) as a:
        client = config(tmp_path, "x", xray_key, mission=xray_mission, connect=[port], mode="client")
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(client).close()
        # the control: a client with the key is admitted, and its token reaches alpha
        with Node("bravo", 2, config(tmp_path, "b", KEY, connect=[port], mode="client")) as b:
            assert run([a, b], lambda: a.alive == {2} and b.alive == {1}, DEADLINE), (a.alive, b.alive)


def test_credentials_differ_per_mission_and_key() -> None:
    user, password = credentials(KEY, MISSION)
    assert user == f"swarm-{MISSION}"
    assert re.fullmatch("[0-9a-f]{64}", password), password  # a SHA-256 in lower-case hex
    assert credentials(KEY, MISSION) == (user, password)
    others = {credentials(KEY, MISSION + 1)[1], credentials(OTHER_KEY, MISSION)[1], credentials(KEY, 0)[1]}
    assert len(others | {password}) == 4
    assert credentials(KEY, MISSION + 1)[0] != user
    assert credentials(bytearray(KEY), MISSION) == (user, password)
    # pinned: processes of different versions must derive the same password (checked with openssl:
    # printf 'swarm-search zenoh usrpwd v1\x07\x00\x00\x00' | openssl dgst -sha256 -hmac 'swarm-search test key')
    assert DOMAIN == b"swarm-search zenoh usrpwd v1"
    assert credentials(b"swarm-search test key", 7) == (
        "swarm-7",
        "536af15f19fb993a65871a2e14662f4914cfbf3308ad8b7dc79b0b999c669be8",
    )


@pytest.mark.parametrize(
    ("key", "mission", "error"),
    [
        (b"", 1, ValueError),
        ("text", 1, TypeError),
        (None, 1, TypeError),
        (KEY, -1, ValueError),
        (KEY, 2**32, ValueError),
    ],
)
def test_credentials_refuse_bad_arguments(key: object, mission: int, error: type[Exception]) -> None:
    with pytest.raises(error):
        credentials(key, mission)  # type: ignore[arg-type]


def test_apply_writes_a_private_dictionary_and_sets_usrpwd(tmp_path: Path) -> None:
    conf = zenoh.Config()
    path = apply(conf, KEY, MISSION, tmp_path)
    user, password = credentials(KEY, MISSION)
    assert path.parent == tmp_path.resolve() and path.is_absolute()
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert path.read_text() == f"{user}:{password}\n"
    assert json.loads(conf.get_json(CONFIG_KEY)) == {"user": user, "password": password, "dictionary_file": str(path)}
    # a second configuration in the same directory gets its own file: neither overwrites the other
    second = apply(zenoh.Config(), OTHER_KEY, MISSION, tmp_path)
    assert second != path and path.read_text() == f"{user}:{password}\n"
    with pytest.raises(FileNotFoundError):
        apply(zenoh.Config(), KEY, MISSION, tmp_path / "missing")
