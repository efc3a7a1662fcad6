"""Per-drone identities (comms/wire/identity.py): rosters, key files, signed seals, and what a drone's peer takes."""

from __future__ import annotations

import json
import re
import stat
from pathlib import Path

import numpy as np
import pytest

from comms.cli.identities import identities_main
from comms.wire.codec import decode, encode
from comms.wire.identity import (
    SIGNATURE_SIZE,
    WORLD,
    Identity,
    Roster,
    identity_file,
    issue,
    read_identity,
    read_roster,
    write_identities,
)
from comms.wire.message import Message
from comms.wire.peer import DronePeer
from comms.wire.protocol import SEAL_TAG_SIZE, Notice, read_notice, seal, unseal, unseal_from
from swarm.fusion import EvidenceUpdate, ScanBatch
from swarm.params import SearchParams

KEY = b"run key of the identity tests"
PARAMS = SearchParams(b=20, a=2.0)


def test_a_roster_verifies_each_signer_and_nobody_else() -> None:
    roster, world, team = issue(3)
    data = b"what is signed"
    for who, identity in [(WORLD, world), *enumerate(team)]:
        signature = identity.sign(data)
        assert len(signature) == SIGNATURE_SIZE
        assert roster.verify(who, signature, data)
        others = [other for other in (WORLD, 0, 1, 2) if other != who]
        assert not any(roster.verify(other, signature, data) for other in others)
        assert not roster.verify(who, signature, data + b"!")
    assert not roster.verify(3, team[0].sign(data), data)  # off the roster
    assert not roster.verify(0, b"short", data)  # never raises


def test_an_identity_must_be_its_rosters_entry() -> None:
    roster, _, team = issue(2)
    with pytest.raises(ValueError, match="not drone 1's in the roster"):
        Identity(1, team[0].private, roster)
    with pytest.raises(ValueError, match="the roster has no drone 2"):
        Identity(2, team[0].private, roster)
    other, _, _ = issue(2)
    with pytest.raises(ValueError, match="not drone 0's"):
        Identity(0, team[0].private, other)


def test_identity_files_round_trip_with_private_keys_unreadable_by_others(tmp_path: Path) -> None:
    roster, world, team = issue(2)
    path = write_identities(tmp_path / "ids", roster, [world, *team])
    assert read_roster(path) == roster
    for identity in (world, *team):
        file = tmp_path / "ids" / identity_file(identity.who)
        assert stat.S_IMODE(file.stat().st_mode) == 0o600
        again = read_identity(file, identity.who, roster)
        assert again.sign(b"x") == identity.sign(b"x")  # Ed25519 is deterministic: the same key
    with pytest.raises(ValueError, match=r"--identity=.*drone-0.pem: this private key is not drone 1's"):
        read_identity(tmp_path / "ids" / "drone-0.pem", 1, roster)


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("", "not a roster"),
        ("[]", "not a roster"),
        ('{"world": "00", "drones": []}', "not a roster"),
        ('{"world": "zz", "drones": ["00"]}', "not a roster"),
        (json.dumps({"world": "00" * 32, "drones": ["00" * 31]}), "drone 0's public key must be 32 bytes"),
    ],
)
def test_a_bad_roster_file_is_refused_naming_the_flag(tmp_path: Path, text: str, why: str) -> None:
    path = tmp_path / "roster.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=rf"--roster={re.escape(str(path))}: .*{why}"):
        read_roster(path)


def test_a_bad_identity_file_is_refused_naming_the_flag(tmp_path: Path) -> None:
    roster, _, _ = issue(1)
    path = tmp_path / "drone-0.pem"
    path.write_text("not a key")
    with pytest.raises(ValueError, match=r"--identity=.*not an unencrypted PEM private key"):
        read_identity(path, 0, roster)
    with pytest.raises(ValueError, match=r"--identity=.*no such file"):
        read_identity(tmp_path / "missing.pem", 0, roster)


def test_the_identities_command_writes_a_roster_and_refuses_to_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mission"
    assert identities_main(["--drones", "3", "--out", str(out)]) == 0
    line = json.loads(capsys.readouterr().out)
    roster = read_roster(out / "roster.json")
    assert line["digest"] == roster.digest() and len(roster.drones) == 3
    assert sorted(p.name for p in out.iterdir()) == [
        "drone-0.pem",
        "drone-1.pem",
        "drone-2.pem",
        "roster.json",
        "world.pem",
    ]
    assert identities_main(["--drones", "3", "--out", str(out)]) == 2
    assert "roster.json exists (give --force to replace it)" in capsys.readouterr().err
    assert identities_main(["--drones", "3", "--out", str(out), "--force"]) == 0
    assert read_roster(out / "roster.json") != roster


def test_a_sealed_object_verifies_against_its_signer_under_its_key_only() -> None:
    roster, world, team = issue(2)
    sealed = seal({"kind": "declare", "mission": 7, "drone": 1, "x": 3}, KEY, team[1])
    assert len(sealed) == len(seal({"kind": "declare", "mission": 7, "drone": 1, "x": 3}, KEY)) + SIGNATURE_SIZE
    assert unseal_from(sealed, KEY, 7, 1, "declare", roster, 1) == {"kind": "declare", "mission": 7, "drone": 1, "x": 3}
    assert unseal(sealed, KEY, roster, 0) is None  # drone 1's, not drone 0's
    assert unseal(sealed, KEY, roster, WORLD) is None
    assert unseal(sealed, KEY) is None  # a receiver without identities does not read it as JSON
    # a key holder re-tags another drone's signed object under another run's key: the signature covers the key
    import hashlib
    import hmac

    body = sealed[:-SEAL_TAG_SIZE]
    other = b"another run"
    assert unseal(body + hmac.new(other, body, hashlib.sha256).digest(), other, roster, 1) is None
    # nor can it sign in another's name: drone 0 signing an object that names drone 1
    forged = seal({"kind": "declare", "mission": 7, "drone": 1, "x": 3}, KEY, team[0])
    assert unseal_from(forged, KEY, 7, 1, "declare", roster, 1) is None
    notice = Notice(0, 1, (3, 4), 5.0)
    assert read_notice(notice.sealed(7, KEY, world), KEY, 7, 10, 2, roster) == notice
    assert read_notice(notice.sealed(7, KEY, team[0]), KEY, 7, 10, 2, roster) is None


def _phase(origin: int, sender: int, seq: int = 5) -> Message:
    batch = ScanBatch(seq, (3, 4), 10, np.array([[3, 4]]))
    update = EvidenceUpdate(origin, seq, 2.0, (batch,), False)
    return Message.evidence(update, mission=7, params=PARAMS.fingerprint(), b=PARAMS.b, sender=sender)


def test_a_peer_with_an_identity_takes_evidence_only_signed_by_its_origin() -> None:
    _, _, team = issue(3)
    peer = DronePeer(PARAMS, 0, mission=7, key=KEY, identity=team[0])
    assert peer.hear(encode(_phase(1, 1), KEY, team[1])) is not None  # drone 1's own, signed by it
    assert peer.hear(encode(_phase(1, 1, seq=6), KEY)) is None  # tagged with the key, not signed
    assert peer.decoder.rejected == {"bad_flags": 1}
    assert peer.hear(encode(_phase(1, 2, seq=7), KEY, team[2])) is None  # drone 2 relaying drone 1's: not taken
    assert peer.not_from_origin == 1
    changed, _ = peer.take_in(10.0)
    assert changed and peer.fusion.batches_of(1) == 1


def test_a_peer_with_an_identity_signs_what_it_sends_and_cannot_relay() -> None:
    roster, _, team = issue(2)
    peer = DronePeer(PARAMS, 1, mission=7, key=KEY, identity=team[1])
    out = peer.scanned(1.0, (3, 4), 2, np.array([[3, 4]])) + peer.flush(1.0)
    assert out and all(decode(o.data, b=PARAMS.b, key=KEY, roster=roster).sender == 1 for o in out)
    with pytest.raises(ValueError, match="relay: a relayed message cannot carry its origin's signature"):
        DronePeer(PARAMS, 1, mission=7, key=KEY, identity=team[1], relay=True)
    with pytest.raises(ValueError, match="identity: it is 1's, not drone 0's"):
        DronePeer(PARAMS, 0, mission=7, key=KEY, identity=team[1])


def test_roster_json_is_public_keys_only(tmp_path: Path) -> None:
    roster, world, team = issue(2)
    path = write_identities(tmp_path, roster, [world, *team])
    text = path.read_text()
    assert Roster.from_json(text) == roster
    assert "PRIVATE" not in text and set(json.loads(text)) == {"world", "drones"}


def test_a_restarted_drone_takes_back_only_batches_two_holders_hold_alike() -> None:
    from comms.processes.agent import _vouched

    def copy(*batches: ScanBatch) -> EvidenceUpdate:
        return EvidenceUpdate(0, batches[-1].seq, 9.0, batches, True)

    mine = [ScanBatch(seq, (seq, 1), 3, np.zeros((0, 2), dtype=np.int64)) for seq in (1, 2, 3)]
    forged = ScanBatch(2, (2, 1), 3, np.array([[5, 5]]))  # seq 2, other detections: one liar's alone
    honest, partial, liar = copy(*mine), copy(mine[0], mine[2]), copy(mine[0], forged, mine[2])
    assert [b.seq for b in _vouched(honest, [partial, liar]).batches] == [1, 3]  # 2 held alike by one only
    assert [b.seq for b in _vouched(liar, [honest, partial]).batches] == [1, 3]  # its forgery vouched by none
    assert _vouched(honest, []).batches == ()  # one holder alone vouches for nothing
