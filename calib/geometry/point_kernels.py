"""Compiled per-point loops of stage 2 that give numpy's answers to the bit.

Stage 2 works on whole scans (~110k points a frame), and numpy spends much of its time there on passes
that make temporaries: ``np.linalg.norm(xyz, axis=1)`` alone took ~2.5 ms a scan, and a frame asked for
it about ten times (deskewing, the range image, the depth and intensity edges, the network's sampling,
the refinement's scene). Each function here returns exactly what the numpy expression it names returns
(tests/geometry/test_point_kernels.py holds them to it), so a run's answer does not change with them:

- row_norms: ``np.linalg.norm(x, axis=1)`` of an (N, 3) array sums the squares left to right, as here,
  in the array's own precision (float32 stays float32);
- first_per_key: ``np.unique(keys, return_index=True)[1]`` (each key's first position), unsorted keys;
- stable_ranks: ``ranks[np.argsort(x, kind="stable")] = arange(n)`` (each value's rank, ties in order).

The last two are numpy too: one plain sort of the values packed with their positions into one integer
(numpy's plain integer sort is several times faster than its stable argsort) gives the stable order.
"""

from __future__ import annotations

import numpy as np

from calib._jit import compiled


@compiled
def _row_norms(x, out):  # pragma: no cover (compiled)
    for i in range(x.shape[0]):
        s = x[i, 0] * x[i, 0]
        for k in range(1, x.shape[1]):
            s += x[i, k] * x[i, k]
        out[i] = np.sqrt(s)
    return out


def row_norms(x: np.ndarray) -> np.ndarray:
    """(N,) Euclidean norm of each row of a 2-D float array: ``np.linalg.norm(x, axis=1)``, bit for bit."""
    x = np.asarray(x)
    if x.ndim != 2 or x.dtype not in (np.float32, np.float64):
        return np.linalg.norm(x, axis=1)
    if x.shape[1] == 0:
        return np.zeros(x.shape[0], x.dtype)
    return _row_norms(x, np.empty(x.shape[0], x.dtype))


def _stable_order(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(the int64 keys sorted, each one's position), equal keys in position order: what a stable argsort
    gives, from one plain sort of each key packed with its position into one integer (numpy's plain integer
    sort is several times faster than its stable argsort). None where the packing would overflow int64."""
    n = keys.shape[0]
    shift = max(n - 1, 1).bit_length()
    limit = 1 << (62 - shift)
    if n == 0 or int(keys.min()) < -limit or int(keys.max()) >= limit:
        return None
    packed = np.sort((keys << shift) + np.arange(n))
    return packed >> shift, packed & ((1 << shift) - 1)


def first_per_key(keys: np.ndarray) -> np.ndarray:
    """Position of the first occurrence of each distinct int64 key, in ascending key order:
    ``np.unique(keys, return_index=True)[1]`` (through _stable_order where it fits: the stable argsort
    np.unique uses costs ~3x more; np.unique where it does not)."""
    keys = np.asarray(keys, np.int64).reshape(-1)
    if keys.shape[0] == 0:
        return np.zeros(0, np.int64)
    order = _stable_order(keys)
    if order is None:
        return np.unique(keys, return_index=True)[1]
    key, position = order
    return position[np.r_[True, key[1:] != key[:-1]]]


def stable_ranks(x: np.ndarray) -> np.ndarray:
    """(N,) int64: each value's position in the stable sort of the finite float array ``x`` (equal values
    keep their order): ``ranks[np.argsort(x, kind="stable")] = np.arange(n)``. Values that float32 holds
    exactly (a scan's intensities) are sorted as their float32 bits (_stable_order: the bits of a float, as
    an integer, order as the float does once negative ones are mirrored; -0 and 0 tie)."""
    x = np.asarray(x).reshape(-1)
    n = x.shape[0]
    ranks = np.empty(n, np.int64)
    x32 = x.astype(np.float32)
    order = None
    if np.array_equal(x32, x):
        bits = x32.view(np.int32).astype(np.int64)
        order = _stable_order(np.where(bits < 0, -(bits & 0x7FFFFFFF), bits))
    ranks[np.argsort(x, kind="stable") if order is None else order[1]] = np.arange(n)
    return ranks


__all__ = ["first_per_key", "row_norms", "stable_ranks"]
