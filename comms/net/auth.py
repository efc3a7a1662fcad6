"""Engine-level admission: only processes holding the mission's key can open a Zenoh session with it.

The codec's tags (:mod:`comms.wire.codec`) make a forged message useless, but anyone who can open a session
with a mission's processes can still declare liveliness tokens and queryables on its keys, put on them,
and subscribe to what the mission says. Zenoh's user-password authentication (``transport/auth/usrpwd``)
closes the session itself to them: :func:`apply` derives the credentials from the mission's key and puts
them into a configuration, so every process that has the key admits, and is admitted by, every other::

    conf = make_config(listen=["tcp/127.0.0.1:7447"], multicast_scouting=False)
    with tempfile.TemporaryDirectory() as secrets:
        apply(conf, key, mission=7, directory=Path(secrets))
        with ZenohBus(conf, mission=7, drone_id=0) as bus:
            ...

### Why a derived password

One secret sets up a mission: the key that tags the messages is also what admits a process, and nothing
else has to be generated, handed out or kept in step. The password is ``HMAC-SHA256(key, DOMAIN ||
mission as u32 little-endian)`` in hex; it tells nothing of the key. That matters because the password
is less guarded than the key: it sits in the configuration (Zenoh's DEBUG log prints the whole
configuration, password included: observed on 1.10.2) and in the dictionary file, and a peer that learns
it can join the session but still cannot tag a message. Each mission has its own user (``swarm-<mission>``)
and password, so a key shared by two missions does not admit one mission's processes into the other.
The derivation's input starts with ``DOMAIN`` (``"swarm-search zenoh usrpwd v1"``): it is neither a codec
message (whose first byte holds version 2; ``s`` would be version 7) nor a sealed JSON object, so a
password is never a valid tag and no tag is ever a password.

### What Zenoh does (eclipse-zenoh 1.10.2, observed on loopback; ``tests/test_zenoh_auth.py``)

Both sides of every link need the setting: the side that accepts a link checks the connecting side's
user and password against its dictionary file; the connecting side sends its ``user``/``password``.
A peer listens and connects, so it needs all three, which :func:`apply` sets; a client only connects,
a router mostly accepts, and the same three keys serve both. Nothing else is needed, in any mode:
gossip and scouting only tell peers where to connect, and each connection is authenticated.

| the other side                                  | what happens                                         |
|-------------------------------------------------|------------------------------------------------------|
| a peer with no ``usrpwd`` connects to us        | refused at its InitSyn; its ``zenoh.open`` returns (1) |
| a peer with a wrong password (another key)      | refused at its OpenSyn ("Invalid password"); as (1)  |
| a peer with our key but another mission's user  | refused at its OpenSyn ("Invalid user"); as (1)      |
| a peer with a dictionary but no user/password   | as with no ``usrpwd``: it offers no credentials      |
| a client with none of these credentials         | its ``zenoh.open`` raises (2)                        |
| we connect to it, it has none (or another dictionary) | no link either way (3)                         |

1. The refused peer's ``zenoh.open`` still returns a session, after the 0.5 s scouting delay (WARN
   "Scouting delay elapsed before start conditions are met"), and it retries the connection in the
   background for ever (after 1, 2, 4, 4 ... s), each try refused: a session that is open but reaches
   no one. The refusal is logged at DEBUG on our side ("UsrPwd extension - Recv InitSyn. Expected
   extension."), at ERROR on its side ("Received a close message ... in response to an InitSyn").
2. ``zenoh.ZError("Unable to connect to any of [...]")`` at once: a client gives up on failure. The
   same happens to a client of ours connecting to a router without ``usrpwd``.
3. Our side requires the other's challenge in its reply and its acceptance of our answer; a peer of
   ours keeps retrying as in (1).

In every refused case neither side gets a sample, a liveliness token, a query or a reply of the other:
there is no transport between them at all (``session.info.peers_zid()`` stays empty). A ``udp/...``
endpoint refuses an unauthenticated peer the same way. Zenoh reads the dictionary file once, when the
session opens (a missing file fails ``zenoh.open``; deleting it afterwards changes nothing), but a
configuration can be opened again, so keep the directory for as long as the configuration is used.

### What it does not do (from Zenoh's ``usrpwd.rs``, not testable with an unmodified Zenoh)

- It authenticates the connecting side only. The accepting side sends a random 64-bit nonce, the
  connecting side answers ``HMAC(nonce, password)``; the connecting side merely checks that the
  acceptance carries the extension. A modified Zenoh listening where our processes connect (a port it
  took first, or one announced by multicast scouting) can therefore accept them without the password,
  and then hear and speak to them: the codec's tags and the sealed control messages remain what makes
  its messages worthless. Explicit endpoints and ``scouting/multicast/enabled = false`` narrow it.
- It protects nothing after the handshake: the link is neither encrypted nor authenticated, so an
  attacker on the path can relay a handshake and then read and inject. TLS endpoints (``tls/...``,
  with client certificates) are Zenoh's answer to that.
- The nonce and the answer cross the link in the clear, so a weak key can be tried offline against
  them, as it can against any tagged message; generated keys (``launch``: 32 random bytes) make this moot.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Final

import zenoh

from comms.wire.protocol import MAX_MISSION, check_id

DOMAIN: Final = b"swarm-search zenoh usrpwd v1"
"""Prefix of the password's HMAC input: passwords derived from the key never collide with other uses of it."""
CONFIG_KEY: Final = "transport/auth/usrpwd"
"""Zenoh configuration key :func:`apply` sets."""


def credentials(key: bytes, mission: int) -> tuple[str, str]:
    """Zenoh user name and password of ``mission`` under ``key``: ``("swarm-<mission>", 64 hex digits)``.

    The password is ``HMAC-SHA256(key, DOMAIN + mission.to_bytes(4, "little"))`` in hex: it admits a
    process into the mission's sessions and reveals nothing of the key. Raises :class:`TypeError` for
    a key that is not bytes and :class:`ValueError` for an empty key or a mission out of range.
    """
    if not isinstance(key, (bytes, bytearray)):
        raise TypeError(f"key: must be bytes, got {type(key).__name__}")
    if not key:
        raise ValueError("key: must not be empty")
    check_id("mission", mission, MAX_MISSION)
    password = hmac.new(bytes(key), DOMAIN + mission.to_bytes(4, "little"), hashlib.sha256).hexdigest()
    return f"swarm-{mission}", password


def apply(conf: zenoh.Config, key: bytes, mission: int, directory: Path) -> Path:
    """Require the mission's credentials on every link of ``conf``'s sessions, and offer them.

    Writes a dictionary file (``user:password``, mode 0600, a new file with a unique name) into
    ``directory``, which must exist, and sets ``transport/auth/usrpwd`` of ``conf`` to the user, the
    password and that file, replacing any such setting ``conf`` had. Returns the file's path. The caller
    owns ``directory`` (a :class:`tempfile.TemporaryDirectory` for the process) and keeps it while
    ``conf`` may still be opened.
    """
    user, password = credentials(key, mission)
    # mkstemp creates the file with O_EXCL and mode 0600: no other user can read it, and a name planted
    # in the directory beforehand (a symlink) is never followed
    fd, name = tempfile.mkstemp(prefix=f"zenoh-usrpwd-{mission}-", suffix=".txt", dir=directory)
    path = Path(name).resolve()
    try:
        with os.fdopen(fd, "w", encoding="ascii") as file:
            file.write(f"{user}:{password}\n")
        settings = {"user": user, "password": password, "dictionary_file": str(path)}
        try:
            conf.insert_json5(CONFIG_KEY, json.dumps(settings))
        except zenoh.ZError as error:
            raise ValueError(f"zenoh config {CONFIG_KEY}: {error}") from None
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return path


@contextlib.contextmanager
def admitted(key: bytes | None, mission: int, *confs: zenoh.Config) -> Iterator[None]:
    """Within the block, ``confs`` carry the mission's credentials (:func:`apply`; nothing without a key).

    The dictionary file lives in a private temporary folder, removed when the block ends.
    """
    if key is None:
        yield
        return
    with tempfile.TemporaryDirectory(prefix="swarm-search-auth-") as folder:
        for conf in confs:
            apply(conf, key, mission, Path(folder))
        yield
