"""The wire format of the swarm's evidence, pose and intent messages, and their transports.

:mod:`comms.message` defines :class:`Message`; :mod:`comms.codec` its versioned binary
encoding and a :class:`Decoder` that never raises on bytes from the network. The in-process
bus and the Zenoh transport come in modules of their own.
"""

from comms.codec import DecodeError, Decoder, decode, encode
from comms.message import Kind, Message

__all__ = ["DecodeError", "Decoder", "Kind", "Message", "decode", "encode"]
