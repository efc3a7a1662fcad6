"""Between the model's evidence updates (:class:`swarm.fusion.EvidenceUpdate`) and messages."""

from __future__ import annotations

import numpy as np

from comms.message import Kind, Message
from swarm.fusion import EvidenceUpdate


def update_to_message(update: EvidenceUpdate, *, mission: int, sender: int, shape: tuple[int, int]) -> Message:
    """The message that carries ``update`` (a keyframe carries values only)."""
    if update.keyframe:
        return Message.keyframe(
            mission=mission,
            origin=update.origin,
            seq=update.seq,
            time=update.time,
            evidence=np.asarray(update.values).reshape(shape),
            sender=sender,
        )
    return Message.evidence(
        mission=mission,
        origin=update.origin,
        seq=update.seq,
        time=update.time,
        shape=shape,
        cells=update.cells,
        values=update.values,
        sender=sender,
    )


def message_to_update(message: Message) -> EvidenceUpdate:
    """The evidence update a EVIDENCE or KEYFRAME message carries."""
    if message.kind is Kind.KEYFRAME:
        cells = np.arange(message.values.size, dtype=np.int64)
        return EvidenceUpdate(message.origin, message.seq, message.time, cells, message.values, True)
    if message.kind is Kind.EVIDENCE:
        return EvidenceUpdate(message.origin, message.seq, message.time, message.cells, message.values, False)
    raise ValueError(f"kind: a {message.kind.name} message carries no evidence")
