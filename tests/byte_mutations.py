"""Files of changed bytes, for the tests that a reader takes any bytes (traces, trace parts)."""

from __future__ import annotations

import random
from typing import Iterator


def mutations(data: bytes, n: int, *, seed: int, tail: int = 4000) -> Iterator[bytes]:
    """`n` copies of `data`, each with a few random bytes changed: in turn in the last `tail` bytes
    (an MCAP file's summary and footer), anywhere after the magic, and in a copy cut at a random byte."""
    rng = random.Random(seed)
    for trial in range(n):
        d = bytearray(data[:rng.randrange(len(data))] if trial % 3 == 2 else data)
        for _ in range(rng.randint(1, 5)):
            if len(d) > 8:
                d[rng.randrange(max(8, len(d) - tail) if trial % 3 == 0 else 8, len(d))] = rng.randrange(256)
        yield bytes(d)
