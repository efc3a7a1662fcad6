"""Per-drone identities: an Ed25519 key pair for each drone and for the world, so that no key holder can speak
for another.

The mission's key (:mod:`comms.net.auth`, :func:`comms.wire.protocol.run_key`) admits a process and tags what it
says: any holder can speak as any drone and as the world. A lost and reprogrammed drone still holds it. With
identities each process also holds its own private key and everyone's public keys (the :class:`Roster`), and
signs what it puts on the wire; a receiver verifies each message against the key of the drone it says sent it
(the wire header's ``sender``, a control object's ``drone``), or the world's:

| what                                         | signed by  | verified against                                     |
|----------------------------------------------|------------|------------------------------------------------------|
| codec messages (evidence, pose, intent, LOG) | the sender | ``roster.drones[sender]`` (and ``sender == origin``) |
| a drone's queries, declarations, reports     | the drone  | ``roster.drones[drone]``, the drone of its key       |
| the world's replies, status, notices         | the world  | ``roster.world``                                     |

Signatures are Ed25519 (RFC 8032) from the ``cryptography`` package (OpenSSL): 64 bytes each. What a signature
covers starts with a domain string naming what is signed and the key it is tagged under (the run's key, or the
mission's for the start exchange), so that a signed message of one run or of one kind is not valid as another.

:func:`issue` makes a mission's identities (``launch`` does, or ``swarm-search identities`` for processes
started by hand): the roster (JSON, public) goes to every process, each private key (PKCS#8 PEM, mode 0600) to
its own process alone.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from swarm.files import read_small_file

SIGNATURE_SIZE: Final = 64
"""Bytes of an Ed25519 signature."""
PUBLIC_SIZE: Final = 32
"""Bytes of a raw Ed25519 public key."""
WORLD: Final = "world"
"""The world's name in a roster and in an identity file."""
ROSTER_FILE: Final = "roster.json"
MAX_FILE_BYTES: Final = 1 << 24
"""Largest roster or identity file read (a roster of 65536 drones is about 4.3 MB)."""


def identity_file(who: int | str) -> str:
    """The file name of ``who``'s private key in a directory :func:`write_identities` wrote (``drone-3.pem``,
    ``world.pem``)."""
    return f"{WORLD}.pem" if who == WORLD else f"drone-{who}.pem"


@dataclass(frozen=True)
class Roster:
    """The public keys of a mission: the world's and each drone's (raw, 32 bytes each), drone ``i`` at index ``i``."""

    world: bytes
    drones: tuple[bytes, ...]
    _keys: dict[int | str, Ed25519PublicKey] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        keys: dict[int | str, Ed25519PublicKey] = {}
        entries: list[tuple[int | str, bytes]] = [(WORLD, self.world), *enumerate(self.drones)]
        for who, raw in entries:
            if not isinstance(raw, bytes) or len(raw) != PUBLIC_SIZE:
                raise ValueError(f"{_named(who)}'s public key must be {PUBLIC_SIZE} bytes")
            keys[who] = Ed25519PublicKey.from_public_bytes(raw)
        object.__setattr__(self, "_keys", keys)

    def verify(self, who: int | str, signature: bytes | memoryview, data: bytes | memoryview) -> bool:
        """Whether ``signature`` is ``who``'s (a drone id or :data:`WORLD`) over ``data``; False for anyone the
        roster does not name. Total: never raises."""
        key = self._keys.get(who)
        if key is None or len(signature) != SIGNATURE_SIZE:
            return False
        try:
            key.verify(bytes(signature), bytes(data))
        except InvalidSignature:
            return False
        return True

    def names(self, who: int | str) -> bool:
        """Whether ``who`` is a drone of the roster or the world."""
        return who in self._keys

    def digest(self) -> str:
        """SHA-256 of the roster's keys, in hex: equal digests, equal rosters (a team's processes compare them)."""
        digest = hashlib.sha256(self.world)
        for raw in self.drones:
            digest.update(raw)
        return digest.hexdigest()

    def to_dict(self) -> dict[str, object]:
        """``{"world": hex, "drones": [hex, ...]}``: the roster as JSON has it."""
        return {WORLD: self.world.hex(), "drones": [raw.hex() for raw in self.drones]}

    def to_json(self) -> str:
        """The roster file's text (:meth:`to_dict`)."""
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_json(cls, text: str) -> Roster:
        """The roster of :meth:`to_json`'s text (ValueError saying what is wrong)."""
        try:
            obj = json.loads(text)
        except ValueError:
            obj = None
        return cls.from_dict(obj)

    @classmethod
    def from_dict(cls, obj: object) -> Roster:
        """The roster of :meth:`to_dict`'s object (ValueError saying what is wrong)."""
        try:
            assert isinstance(obj, dict)
            world, drones = obj[WORLD], obj["drones"]
            if not isinstance(world, str) or not isinstance(drones, list) or not drones:
                raise TypeError
            keys = bytes.fromhex(world), tuple(bytes.fromhex(raw) for raw in drones)
        except (ValueError, TypeError, KeyError, AttributeError, AssertionError):
            raise ValueError(
                'not a roster: it must be {"world": "<64 hex digits>", "drones": ["<64 hex digits>", ...]}'
            ) from None
        return cls(*keys)


@dataclass(frozen=True)
class Identity:
    """One process's identity: who it is (a drone id or :data:`WORLD`), its private key and the mission's
    :class:`Roster`, whose entry for ``who`` must be this key's public half."""

    who: int | str
    private: Ed25519PrivateKey = field(repr=False, compare=False)
    roster: Roster

    def __post_init__(self) -> None:
        if not self.roster.names(self.who):
            raise ValueError(f"the roster has no {_named(self.who)}")
        mine = self.private.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
        if mine != (self.roster.world if self.who == WORLD else self.roster.drones[int(self.who)]):
            raise ValueError(f"this private key is not {_named(self.who)}'s in the roster")

    def sign(self, data: bytes | memoryview) -> bytes:
        """This identity's Ed25519 signature of ``data`` (:data:`SIGNATURE_SIZE` bytes)."""
        return self.private.sign(bytes(data))


def _named(who: int | str) -> str:
    return "world" if who == WORLD else f"drone {who}"


def issue(drones: int) -> tuple[Roster, Identity, list[Identity]]:
    """Fresh identities for a mission of ``drones`` drones: the roster, the world's and each drone's."""
    if isinstance(drones, bool) or not isinstance(drones, int) or not 1 <= drones <= 2**16:
        raise ValueError(f"drones={drones!r}: must be an integer in [1, 65536]")
    world = Ed25519PrivateKey.generate()
    team = [Ed25519PrivateKey.generate() for _ in range(drones)]
    roster = Roster(_public(world), tuple(_public(key) for key in team))
    return roster, Identity(WORLD, world, roster), [Identity(i, key, roster) for i, key in enumerate(team)]


def _public(key: Ed25519PrivateKey) -> bytes:
    return key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def write_identities(directory: Path, roster: Roster, identities: Sequence[Identity]) -> Path:
    """Write ``roster`` (``roster.json``) and each of ``identities``' private key (``drone-K.pem``, ``world.pem``,
    mode 0600) into ``directory`` (made if missing); the roster's path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / ROSTER_FILE
    path.write_text(roster.to_json() + "\n")
    for identity in identities:
        pem = identity.private.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
        target = directory / identity_file(identity.who)
        # created 0600 at once: the key is never readable by others, not even for an instant
        descriptor = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "wb") as out:
            out.write(pem)
    return path


def read_roster(path: Path) -> Roster:
    """The roster in the file at ``path`` (ValueError naming ``--roster`` and saying why not)."""
    text = read_small_file("--roster", path, MAX_FILE_BYTES).decode("utf-8", errors="replace")
    try:
        return Roster.from_json(text)
    except ValueError as error:
        raise ValueError(f"--roster={path}: {error}") from None


def read_identity(path: Path, who: int | str, roster: Roster) -> Identity:
    """``who``'s identity: the private key in the PEM file at ``path`` and the mission's ``roster`` (ValueError
    naming ``--identity`` and saying why not: not a key, not an Ed25519 key, or not ``who``'s in the roster)."""
    data = read_small_file("--identity", path, MAX_FILE_BYTES)
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError):
        raise ValueError(f"--identity={path}: not an unencrypted PEM private key") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise ValueError(f"--identity={path}: not an Ed25519 key")
    try:
        return Identity(who, key, roster)
    except ValueError as error:
        raise ValueError(f"--identity={path}: {error} (--roster)") from None
