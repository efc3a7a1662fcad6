"""Waiting for a state, not for a length of time.

A test that needs something to have happened (a sample in a ring, a process past its start) polls for it
with :func:`wait_until` under a deadline, instead of sleeping for a time that is usually long enough. The
deadline only bounds a failure: on success the wait ends as soon as the state is there, and on failure the
``AssertionError`` names what was waited for.
"""

from __future__ import annotations

import time
from collections.abc import Callable

INTERVAL = 0.01
"""Seconds between two polls."""


def wait_until(
    predicate: Callable[[], object],
    timeout: float,
    what: str,
    step: Callable[[], object] | None = None,
    interval: float = INTERVAL,
) -> None:
    """Poll ``predicate`` (calling ``step`` before each poll, e.g. a monitor's ``poll``) until it is true.

    Raises ``AssertionError`` naming ``what`` if it is still false after ``timeout`` seconds; the predicate
    is tried at least once, and once more at the deadline.
    """
    deadline = time.monotonic() + timeout
    while True:
        if step is not None:
            step()
        if predicate():
            return
        if time.monotonic() >= deadline:
            raise AssertionError(f"waited {timeout:g} s for {what}; it did not happen")
        time.sleep(min(interval, max(0.0, deadline - time.monotonic())))
