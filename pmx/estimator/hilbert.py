"""Hilbert space-filling curve over the cells of a pressure mat (numpy; built once, constants in jit).

The curve of order ``n`` visits every cell of a ``2^n x 2^n`` grid exactly once, and consecutive
cells on it are grid neighbours (share an edge). A mat of ``rows x cols`` cells is covered by the
smallest such grid (or a given ``order``); its cells are ranked by their position on the curve.
SPE serialises the active cells of a pressure map in that order, so points that are close on the
mat stay close in the 1-D sequence.

Coordinates: ``x`` is the row index, ``y`` the column index (cell (r, c) of ``MatGeometry``).
"""

from __future__ import annotations

import numpy as np


def min_order(rows: int, cols: int) -> int:
    """Smallest order whose ``2^order`` grid covers ``rows x cols``."""
    n = 0
    while (1 << n) < max(rows, cols):
        n += 1
    return n


def xy_to_index(x, y, order: int) -> np.ndarray:
    """Hilbert index in ``[0, 4^order)`` of grid cells ``(x, y)`` (integer arrays, same shape)."""
    x = np.asarray(x, dtype=np.int64).copy()
    y = np.asarray(y, dtype=np.int64).copy()
    side = 1 << order
    if np.any((x < 0) | (x >= side) | (y < 0) | (y >= side)):
        raise ValueError(f"cells outside the 2^{order} grid")
    d = np.zeros_like(x)
    s = side >> 1
    while s > 0:
        rx = ((x & s) > 0).astype(np.int64)
        ry = ((y & s) > 0).astype(np.int64)
        d += s * s * ((3 * rx) ^ ry)
        # rotate the quadrant so the sub-curve has the canonical orientation
        flip = (ry == 0) & (rx == 1)
        x = np.where(flip, side - 1 - x, x)
        y = np.where(flip, side - 1 - y, y)
        swap = ry == 0
        x, y = np.where(swap, y, x), np.where(swap, x, y)
        s >>= 1
    return d


def index_to_xy(d, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of ``xy_to_index``: grid cells ``(x, y)`` of Hilbert indices ``d``."""
    t = np.asarray(d, dtype=np.int64).copy()
    side = 1 << order
    if np.any((t < 0) | (t >= side * side)):
        raise ValueError(f"indices outside [0, 4^{order})")
    x = np.zeros_like(t)
    y = np.zeros_like(t)
    s = 1
    while s < side:
        rx = 1 & (t // 2)
        ry = 1 & (t ^ rx)
        flip = (ry == 0) & (rx == 1)
        x = np.where(flip, s - 1 - x, x)
        y = np.where(flip, s - 1 - y, y)
        swap = ry == 0
        x, y = np.where(swap, y, x), np.where(swap, x, y)
        x = x + s * rx
        y = y + s * ry
        t //= 4
        s *= 2
    return x, y


def mat_rank(rows: int, cols: int, order: int | None = None) -> np.ndarray:
    """(rows, cols) int32: each mat cell's rank (0 .. rows*cols-1) in the Hilbert order of the mat.

    Ranks (not raw indices) so they are dense and fit int32; the order is the curve's.
    """
    order = min_order(rows, cols) if order is None else int(order)
    if (1 << order) < max(rows, cols):
        raise ValueError(f"Hilbert order {order} covers {1 << order} cells per side, the mat is {rows} x {cols}")
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    idx = xy_to_index(r, c, order).ravel()
    rank = np.empty(rows * cols, dtype=np.int32)
    rank[np.argsort(idx, kind="stable")] = np.arange(rows * cols, dtype=np.int32)
    return rank.reshape(rows, cols)
