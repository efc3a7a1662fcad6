"""The in-process bus: the simulated radio links between drones of one mission.

A broadcast from a drone reaches every other drone within ``radius`` of it (a disc comm graph),
each copy lost independently with probability ``loss``, after ``latency`` of simulated time.
A link may also have a rate: each drone has one transmitter that sends its messages one after
the other (FIFO), each as one or more frames of at most ``max_message`` bytes plus ``overhead``,
at ``bit_rate`` bits per second, resting after each message as its ``duty_cycle`` requires; a copy
reaches a receiver at the end of the transmission plus the propagation delay at ``sound_speed``
plus ``latency``. With the default model (:data:`LINKS` ``["ideal"]``) none of that costs time.
The bus carries bytes — the same bytes the Zenoh transport carries, made by the same codec —
and counts what each drone sent and received. It does not keep the clock: it tells its caller
who receives what and when, and the caller delivers at that time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)


@dataclass(frozen=True)
class CommModel:
    """Parameters of the simulated links.

    Units. Distances and times of the model are in the search's arbitrary units (a.u.); the link
    figures are physical (bits per second, bytes, metres per second). ``cell_size`` and
    ``time_unit`` convert: with the defaults one a.u. of distance is 10 m and one a.u. of time
    is 10 s, so the paper's speed V0 = 20 a.u. is 20 m/s, a scan (one a.u. of time) takes 10 s
    and the 100 x 100 grid of period R0 = 1 is 1 km square. ``radius``, ``latency`` and ``period``
    stay in a.u.

    The transmitter of each drone sends one message at a time, first come first served. A message
    of ``L`` bytes goes as ``k = ceil(L / max_message)`` frames (one if ``max_message`` is
    infinite), each carrying ``overhead`` more bytes: ``8 * (L + k * overhead) / bit_rate``
    seconds on air. The transmitter then stays silent ``air time * (1 / duty_cycle - 1)``.
    A copy reaches a receiver in range at the end of the transmission, plus ``distance *
    cell_size / sound_speed`` seconds of propagation, plus ``latency``; it is lost if any of its
    frames is (each with probability ``loss``, independently per receiver). Collisions between
    senders and half-duplex receivers are not modelled: every drone transmits on its own channel.
    """

    radius: float = math.inf
    """Comm radius ``R_comm`` in a.u.: a drone hears the drones within it."""
    loss: float = 0.0
    """Probability that one frame of a message is lost (for one receiver)."""
    latency: float = 0.0
    """Extra fixed delay of every delivery, in simulated time (a.u.)."""
    relay: bool = False
    """Drones forward evidence they receive (multi-hop), once per origin and sequence number."""
    keyframe_every: int = 20
    """Every this many evidence messages of a drone is a full keyframe."""
    period: float = 50.0
    """A drone publishes the scans it made at one cell when it leaves the cell or declares, and once the
    oldest of them is this much simulated time old (0: after every scan; inf: only on leaving). The
    default is longer than a diffusion phase (about 15 scans at the paper's values), so that a phase is
    one message, and short enough that a drone which keeps scanning one cell is still heard."""
    bit_rate: float = math.inf
    """Bits per second on air (``inf``: transmissions take no time)."""
    max_message: float = math.inf
    """Largest payload of one frame, in bytes (``inf``: any message is one frame)."""
    overhead: int = 0
    """Bytes added to every frame (headers, CRC, preamble equivalent)."""
    split: bool = True
    """A message larger than ``max_message`` is split into frames; if False it is refused (and
    counted in :attr:`LinkCounters.messages_refused`)."""
    duty_cycle: float = 1.0
    """Fraction of the time a transmitter may be on, in (0, 1]: after ``d`` seconds on air it stays
    silent ``d * (1 / duty_cycle - 1)``."""
    sound_speed: float = math.inf
    """Propagation speed in m/s (``inf``: no propagation delay; about 1500 under water)."""
    cell_size: float = 10.0
    """Metres per a.u. of distance."""
    time_unit: float = 10.0
    """Seconds of real time per a.u. of simulated time."""

    def __post_init__(self) -> None:
        if not (isinstance(self.radius, (int, float)) and self.radius > 0):
            raise ValueError(f"radius={self.radius!r} is out of range: radius must be > 0 (inf for no limit)")
        if not (isinstance(self.loss, (int, float)) and 0.0 <= self.loss < 1.0):
            raise ValueError(f"loss={self.loss!r} is out of range: loss must be in [0, 1)")
        if not (isinstance(self.latency, (int, float)) and math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"latency={self.latency!r} is out of range: latency must be finite and >= 0")
        if not (isinstance(self.period, (int, float)) and self.period >= 0):  # NaN fails the comparison
            raise ValueError(f"period={self.period!r} is out of range: period must be >= 0 (inf: only on leaving)")
        if isinstance(self.keyframe_every, bool) or not isinstance(self.keyframe_every, int) or self.keyframe_every < 1:
            raise ValueError(f"keyframe_every={self.keyframe_every!r} is out of range: it must be an integer >= 1")
        if not (_number(self.bit_rate) and self.bit_rate > 0):
            raise ValueError(
                f"bit_rate={self.bit_rate!r} is out of range: bit_rate must be > 0 bit/s (inf for no limit)"
            )
        if not (
            self.max_message == math.inf
            or (isinstance(self.max_message, int) and not isinstance(self.max_message, bool) and self.max_message >= 1)
        ):
            raise ValueError(
                f"max_message={self.max_message!r} is out of range: max_message must be an integer >= 1 byte "
                "(inf for no limit)"
            )
        if isinstance(self.overhead, bool) or not isinstance(self.overhead, int) or self.overhead < 0:
            raise ValueError(f"overhead={self.overhead!r} is out of range: overhead must be an integer >= 0 bytes")
        if not isinstance(self.split, bool):
            raise ValueError(f"split={self.split!r} is out of range: split must be True or False")
        if not (_number(self.duty_cycle) and 0.0 < self.duty_cycle <= 1.0):
            raise ValueError(f"duty_cycle={self.duty_cycle!r} is out of range: duty_cycle must be in (0, 1]")
        if not (_number(self.sound_speed) and self.sound_speed > 0):
            raise ValueError(
                f"sound_speed={self.sound_speed!r} is out of range: sound_speed must be > 0 m/s (inf for none)"
            )
        if not (_number(self.cell_size) and math.isfinite(self.cell_size) and self.cell_size > 0):
            raise ValueError(f"cell_size={self.cell_size!r} is out of range: cell_size must be finite and > 0 m")
        if not (_number(self.time_unit) and math.isfinite(self.time_unit) and self.time_unit > 0):
            raise ValueError(f"time_unit={self.time_unit!r} is out of range: time_unit must be finite and > 0 s")

    def frames(self, size: int) -> int:
        """How many frames a message of ``size`` bytes takes (when it may be split)."""
        if self.max_message == math.inf or size <= self.max_message:
            return 1
        return math.ceil(size / self.max_message)

    def air_time(self, size: int) -> float:
        """Simulated time a message of ``size`` bytes is on air (all its frames with their overhead)."""
        bits = 8 * (size + self.frames(size) * self.overhead)
        return bits / self.bit_rate / self.time_unit

    def propagation(self, distance: float) -> float:
        """Simulated time a signal takes over ``distance`` a.u."""
        return distance * self.cell_size / self.sound_speed / self.time_unit


LINK_FIELDS = ("bit_rate", "max_message", "overhead", "split", "duty_cycle", "sound_speed")
"""The fields of a link preset that replace a mode's (the physical layer of the link)."""

_LINK_SETTINGS: dict[str, dict[str, Any]] = {
    "ideal": {},
    "acoustic": {"bit_rate": 640.0, "max_message": 64, "overhead": 4, "sound_speed": 1500.0},
    "lora": {"bit_rate": 250.0, "max_message": 59, "overhead": 13, "duty_cycle": 0.01},
    "wifi": {"bit_rate": 6e6, "max_message": 1500, "overhead": 40},
}

LINKS: dict[str, CommModel] = {name: CommModel(**settings) for name, settings in _LINK_SETTINGS.items()}
"""Named link presets (use :func:`link` or :func:`with_link`).

``ideal``
    Today's default: infinite rate, no frame limit, no propagation delay.
``acoustic``
    An underwater acoustic modem like the Newcastle University Nanomodem: 640 bit/s raw, packets
    of at most 64 bytes, a few (4) bytes of framing per packet, sound at 1500 m/s. (For scale, the
    WHOI Micro-Modem runs 80–5400 bit/s.) A 64 B frame takes about 0.85 s on air; sound crosses
    the 1 km grid in 0.67 s.
``lora``
    LoRa(WAN) at SF12 / 125 kHz (EU868 DR0): 250 bit/s, at most 59 bytes of MAC payload per
    frame, 13 bytes of LoRaWAN header and MIC, a 1 % duty cycle (the EU868 sub-band limit): after
    each message the radio is silent 99 times its air time. Radio propagation is instantaneous at
    this scale.
``wifi``
    802.11 at its lowest OFDM rate, 6 Mbit/s, 1500 byte frames with about 40 bytes of MAC/IP
    headers.

The presets set only the physical layer (:data:`LINK_FIELDS`): radius and loss stay the mode's.
"""


def link(name: str, **changes: Any) -> CommModel:
    """The preset ``name`` of :data:`LINKS`, with ``changes`` to its fields."""
    if name not in LINKS:
        raise ValueError(f"link={name!r} is unknown: link must be one of {', '.join(LINKS)}")
    return replace(LINKS[name], **changes)


def with_link(comm: CommModel, name: str) -> CommModel:
    """``comm`` with the physical layer of preset ``name``: its rate, frames, duty cycle and
    propagation, and any other field the preset sets explicitly; the rest (radius, loss, ...) stays."""
    preset = link(name)
    fields = set(LINK_FIELDS) | set(_LINK_SETTINGS[name])
    return replace(comm, **{key: getattr(preset, key) for key in sorted(fields)})


@dataclass(frozen=True)
class Delivery:
    """One copy of a broadcast: who gets which bytes, when."""

    receiver: int
    time: float
    data: bytes


@dataclass
class LinkCounters:
    """What one drone put on and took from the bus."""

    messages_sent: int = 0
    bytes_sent: int = 0
    """Payload bytes of the messages sent (without frame overhead)."""
    messages_received: int = 0
    bytes_received: int = 0
    messages_lost: int = 0
    """Copies addressed to this drone that the link lost."""
    frames_sent: int = 0
    """Frames of the messages sent (a message larger than ``max_message`` takes several)."""
    frames_lost: int = 0
    """Frames of copies addressed to this drone that the link lost."""
    messages_refused: int = 0
    """Messages not sent: larger than ``max_message`` with ``split=False``."""
    air_time: float = 0.0
    """Total simulated time this drone's transmitter was on air."""
    queue_delay: float = 0.0
    """Total simulated time messages waited for this drone's transmitter (busy or duty-cycle silent)."""
    max_queue_delay: float = 0.0
    """Longest wait of one message for the transmitter."""


@dataclass
class InProcessBus:
    """Broadcast medium of ``n_drones`` drones under ``model``, lossy through ``rng``."""

    model: CommModel
    n_drones: int
    rng: np.random.Generator
    counters: list[LinkCounters] = field(init=False)
    free_at: list[float] = field(init=False)
    """When each drone's transmitter may start its next message (simulated time)."""

    def __post_init__(self) -> None:
        self.counters = [LinkCounters() for _ in range(self.n_drones)]
        self.free_at = [-math.inf] * self.n_drones

    def broadcast(
        self, sender: int, data: bytes, now: float, positions: list[tuple[int, int]], R0: float = 1.0
    ) -> list[Delivery]:
        """Send ``data`` from ``sender`` at ``now``; the copies that will arrive (in receiver order).

        ``positions`` are the drones' cells at ``now`` (grid period ``R0``) and set who is in range
        and how far the signal travels. The message waits for the sender's transmitter, goes on air
        for :meth:`CommModel.air_time`, and reaches each receiver after the propagation delay and
        ``latency``. A message too large for one frame with ``split=False`` is refused: no copies.
        """
        model = self.model
        out = self.counters[sender]
        size = len(data)
        if not model.split and size > model.max_message:
            out.messages_refused += 1
            return []
        frames = model.frames(size)
        out.messages_sent += 1
        out.bytes_sent += size
        out.frames_sent += frames
        # the transmitter: FIFO, one message at a time; a zero-length transmission does not hold it
        start = max(now, self.free_at[sender])
        air = model.air_time(size)
        end = start + air
        if air > 0:
            self.free_at[sender] = end + air * (1.0 / model.duty_cycle - 1.0)
            out.air_time += air
        waited = start - now
        out.queue_delay += waited
        out.max_queue_delay = max(out.max_queue_delay, waited)
        sx, sy = positions[sender]
        deliveries = []
        for receiver in range(self.n_drones):
            if receiver == sender:
                continue
            x, y = positions[receiver]
            distance = R0 * math.hypot(x - sx, y - sy)
            if distance > model.radius:
                continue
            if model.loss:
                if frames == 1:
                    lost = int(self.rng.random() < model.loss)
                else:
                    lost = int(np.count_nonzero(self.rng.random(frames) < model.loss))
                if lost:
                    self.counters[receiver].messages_lost += 1
                    self.counters[receiver].frames_lost += lost
                    continue
            deliveries.append(Delivery(receiver, end + model.propagation(distance) + model.latency, data))
        return deliveries

    def delivered(self, delivery: Delivery) -> None:
        """Count ``delivery`` as received (call when it is handed to its receiver)."""
        counters = self.counters[delivery.receiver]
        counters.messages_received += 1
        counters.bytes_received += len(delivery.data)
