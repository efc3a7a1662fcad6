"""Checked intake: what Zenoh hands over is checked as it arrives, and only what passes is queued, per origin.

A subscriber or queryable declared with an :class:`Intake` as its handler runs :attr:`Intake.check` on each
sample or query, on zenoh-python's callback thread (a Python thread of its own, not Zenoh's network threads:
``zenoh.handlers.Callback``'s default ``indirect=True``). What the check refuses is counted by reason and
dropped there, before its owner spends anything on it; what it accepts is queued by the origin the check
names, in a bounded queue per origin. The owner takes the queues in turn (:meth:`Intake.drain`) on its own
thread, so its state is never touched concurrently.

This is the flood bound of the processes: a sender without the key makes only rejections, which displace
nothing; a key holder flooding under one drone's id fills that drone's queue, not the others'. A Zenoh ring
channel, by contrast, keeps the newest ``n`` samples whatever they are, so forged ones push real ones out.

A refused query is released (so finalized: its requester gets no reply) on the callback thread.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable, Hashable
from typing import Final, Generic, TypeVar

T = TypeVar("T")
Item = TypeVar("Item")

CAPACITY: Final = 4096
"""Default capacity of each origin's queue."""


class Refused(Exception):
    """Raised by a check to refuse an item, naming why (the reason is counted)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Intake(Generic[Item, T]):
    """A Zenoh handler (pass it where a channel would go) that checks each item and queues what passes.

    ``check(item)`` returns ``(origin, value)`` to queue ``value`` under ``origin``, or raises
    :class:`Refused` (any other exception is counted as ``"unexpected"``: an item from the network must cost
    one item, never the process). An origin's queue holds at most ``capacity`` values; an item arriving at a
    full queue is dropped and counted in :attr:`overflowed`, so the oldest authentic values are kept.
    """

    def __init__(self, check: Callable[[Item], tuple[Hashable, T]], capacity: int = CAPACITY) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity: must be an integer >= 1, got {capacity!r}")
        self.check = check
        self.capacity: int = capacity
        """Most values queued per origin."""
        self._lock = threading.Lock()
        self._queues: dict[Hashable, collections.deque[T]] = {}
        self._rejected: collections.Counter[str] = collections.Counter()
        self._overflowed = 0

    def __call__(self, item: Item) -> None:
        try:
            origin, value = self.check(item)
        except Refused as refused:
            with self._lock:
                self._rejected[refused.reason] += 1
            return
        except Exception:
            with self._lock:
                self._rejected["unexpected"] += 1
            return
        with self._lock:
            queue = self._queues.get(origin)
            if queue is None:
                queue = self._queues[origin] = collections.deque()
            if len(queue) >= self.capacity:
                self._overflowed += 1
                return
            queue.append(value)

    @property
    def rejected(self) -> collections.Counter[str]:
        """A copy of the counts of refused items, by reason."""
        with self._lock:
            return collections.Counter(self._rejected)

    @property
    def overflowed(self) -> int:
        """Accepted items dropped because their origin's queue was full."""
        with self._lock:
            return self._overflowed

    def drain(self, max_items: int | None = None) -> list[T]:
        """What is queued, in turn from each origin (none starves), oldest first per origin; at most
        ``max_items`` (None: all), the rest waiting for the next drain."""
        out: list[T] = []
        with self._lock:
            queues = [queue for queue in self._queues.values() if queue]
            while queues and (max_items is None or len(out) < max_items):
                for queue in queues:
                    if max_items is not None and len(out) >= max_items:
                        break
                    out.append(queue.popleft())
                queues = [queue for queue in queues if queue]
        return out

    def __len__(self) -> int:
        with self._lock:
            return sum(len(queue) for queue in self._queues.values())
