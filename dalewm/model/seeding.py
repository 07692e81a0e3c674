"""Independent random streams derived from one training seed (matched randomness across variants).

The backbone initialisation, each head's initialisation, the data order, the SIGReg directions and the
dropout masks each get their own stream, so adding or removing a head changes none of the others.
"""

from __future__ import annotations

import zlib

import numpy as np

STREAMS = ("backbone", "head/inverse", "head/goal", "head/reward", "head/value", "data", "sigreg", "dropout")


def stream_seed(seed: int, stream: str) -> int:
    """A 63-bit seed for ``stream`` of training seed ``seed``."""
    if stream not in STREAMS:
        raise ValueError(f"unknown random stream {stream!r}")
    state = np.random.SeedSequence([int(seed), zlib.crc32(stream.encode())]).generate_state(2, np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 63) - 1)
