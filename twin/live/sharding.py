"""Which twin worker follows which car: rendezvous (highest-random-weight) hashing.

Every worker computes the same answer from the same two sets, the cars it has seen and
the workers alive, with no coordinator: car ``c`` belongs to the worker ``w`` whose
weight ``hash(w, c)`` is the largest. When a worker leaves, only its own cars move (each
to the worker of the next-largest weight); when one joins, it takes from each of the
others about ``1/(n+1)`` of their cars and nothing else moves (Thaler and Ravishankar,
"Using name-based mappings to increase hit rates", IEEE/ACM Trans. Networking 6(1),
1998). The hash is BLAKE2b, not Python's ``hash``, so that processes on different
machines agree.
"""

from __future__ import annotations

from collections.abc import Iterable
from hashlib import blake2b


def weight(worker: str, car: str) -> int:
    """The rendezvous weight of ``car`` on ``worker``: 64 bits of BLAKE2b."""
    digest = blake2b(f"{worker}\x00{car}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def owner_of(car: str, workers: Iterable[str]) -> str | None:
    """The worker that follows ``car``; None when no worker is alive. Ties (a 2**-64
    chance) go to the larger name, so the rule stays deterministic."""
    return max(workers, key=lambda w: (weight(w, car), w), default=None)


def assignment(cars: Iterable[str], workers: Iterable[str]) -> dict[str, set[str]]:
    """Every live worker's cars (an empty set for a worker that has none)."""
    workers = set(workers)
    share: dict[str, set[str]] = {w: set() for w in workers}
    for car in cars:
        owner = owner_of(car, workers)
        if owner is not None:
            share[owner].add(car)
    return share
