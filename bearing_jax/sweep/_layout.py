"""How a sweep is cut into chunks: rectangular blocks of its shape, each one unit of work and
one Zarr chunk of every stored array."""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def block_shape(shape: tuple[int, ...], chunk_size: int) -> tuple[int, ...]:
    """The largest block of at most `chunk_size` configurations, filled from the last axis
    (speed) back: for a grid (n_w, n_d, n_r), whole rows of speeds first, then depths, then
    widths; for a list (n,), `chunk_size` consecutive configurations."""
    block, room = [], chunk_size
    for n in reversed(shape):
        b = max(1, min(n, room))
        block.append(b)
        room //= b
    return tuple(reversed(block))


@dataclasses.dataclass(frozen=True)
class Layout:
    """The sweep's `shape` cut into blocks of `block` (the last blocks along an axis may be
    smaller); block `k` runs in C order over the grid of blocks."""

    shape: tuple[int, ...]
    block: tuple[int, ...]

    @classmethod
    def of(cls, shape: tuple[int, ...], chunk_size: int) -> Layout:
        return cls(tuple(shape), block_shape(tuple(shape), chunk_size))

    @property
    def counts(self) -> tuple[int, ...]:
        return tuple(-(-n // b) for n, b in zip(self.shape, self.block, strict=True))

    @property
    def n_blocks(self) -> int:
        return math.prod(self.counts)

    @property
    def max_size(self) -> int:
        return math.prod(self.block)

    def slices(self, k: int) -> tuple[slice, ...]:
        """Block `k`'s index ranges along each axis of the sweep's shape."""
        at = np.unravel_index(k, self.counts)
        return tuple(
            slice(int(i) * b, min((int(i) + 1) * b, n))
            for i, b, n in zip(at, self.block, self.shape, strict=True)
        )

    def extent(self, k: int) -> tuple[int, ...]:
        """Block `k`'s shape."""
        return tuple(s.stop - s.start for s in self.slices(k))

    def indices(self, k: int) -> np.ndarray:
        """The configuration numbers of block `k`, in C order over the block."""
        ranges = np.meshgrid(*(np.arange(s.start, s.stop) for s in self.slices(k)), indexing="ij")
        return np.ravel_multi_index(tuple(ranges), self.shape).ravel()
