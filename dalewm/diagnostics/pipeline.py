"""Keep a few units of work in flight and hand their results back in submission order.

Why: through Ray, a chunk's model call and its simulator rollouts run on different actors, and several
chunks in flight let the model server merge requests while the simulation workers step; in-process
everything is eager and this reduces to a plain loop. Results come back in order, so numbers do not
depend on which call finished first.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

IN_FLIGHT = 3


def chunks(n: int, size: int) -> list[slice]:
    """Consecutive slices of at most ``size`` covering range(n)."""
    return [slice(i, min(n, i + size)) for i in range(0, n, size)]


def in_order(submits: Iterable[Callable[[], T]], window: int = IN_FLIGHT) -> Iterator[T]:
    """Call each ``submit`` (which starts work and returns a handle) keeping at most ``window`` pending."""
    if window < 1:
        raise ValueError(f"window must be positive, got {window}")
    queue: deque[T] = deque()
    for submit in submits:
        queue.append(submit())
        if len(queue) >= window:
            yield queue.popleft()
    while queue:
        yield queue.popleft()
