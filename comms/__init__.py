"""The wire format of the swarm's evidence, pose and intent messages, and their transports.

:mod:`comms.wire.message` defines :class:`Message`; :mod:`comms.wire.codec` its versioned binary encoding and
a :class:`Decoder` that never raises on bytes from the network. The layers are the folders: :mod:`comms.wire`
(bytes, a drone's message rules, the simulated links: no Zenoh), :mod:`comms.net` (the Zenoh transport and
its admission), :mod:`comms.processes` (world, agent, launch, monitor) and :mod:`comms.cli` (their command
line).
"""

from comms.wire.codec import DecodeError, Decoder, decode, encode
from comms.wire.message import Kind, Message

__all__ = ["DecodeError", "Decoder", "Kind", "Message", "decode", "encode"]
