"""Vectorised grid helpers shared by the experts (docs/original.md#grid-and-actions, #experts).

All arrays are numpy, batched over envs on the leading axis. Positions are ``[..., 2]`` integer arrays
holding ``(x, y)``; maps are ``[B, N, N]`` indexed ``[b, y, x]``.
"""

from __future__ import annotations

import numpy as np

#: Unit steps of actions 0..3 as ``(dx, dy)``: up, right, down, left (docs/original.md#grid-and-actions).
CARDINALS = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]], dtype=np.int64)
STAY = 4
ACT = 5


def decode_pos(pos: np.ndarray, map_size: int) -> np.ndarray:
    """``(p_x, p_y)`` in [-1, 1] -> integer ``(x, y)``: ``round((p + 1)(N - 1) / 2)``."""
    return np.rint((np.asarray(pos, dtype=np.float64) + 1.0) * (map_size - 1) / 2.0).astype(np.int64)


def direction_to(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Action id of ``Position.direction_to`` (docs/original.md#grid-and-actions): horizontal if
    ``|dx| >= |dy|`` (x wins ties), vertical otherwise; 4 (stay) when ``src == dst``. Works elementwise on
    ``[..., 2]`` arrays."""
    dx = dst[..., 0] - src[..., 0]
    dy = dst[..., 1] - src[..., 1]
    horiz = np.abs(dx) >= np.abs(dy)
    out = np.where(dy > 0, 2, 0)
    out = np.where(horiz, np.where(dx > 0, 1, np.where(dx < 0, 3, STAY)), out)
    return out.astype(np.int64)


def manhattan(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a[..., 0] - b[..., 0]) + np.abs(a[..., 1] - b[..., 1])


def in_bounds(p: np.ndarray, n: int) -> np.ndarray:
    return (p[..., 0] >= 0) & (p[..., 0] < n) & (p[..., 1] >= 0) & (p[..., 1] < n)


def nearest_cell(pos: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Manhattan-nearest ``True`` cell of ``mask [B, N, N]`` for each ``pos [B, n, 2]``; ties go to the first
    cell in row-major order (the order of ``np.nonzero``). Rows of ``mask`` must have a ``True`` cell."""
    B, N, _ = mask.shape
    ys, xs = np.divmod(np.arange(N * N), N)
    d = np.abs(pos[..., 0:1] - xs) + np.abs(pos[..., 1:2] - ys)  # [B, n, N*N]
    d = np.where(mask.reshape(B, 1, N * N), d, np.iinfo(np.int64).max)
    flat = d.argmin(-1)
    return np.stack([flat % N, flat // N], axis=-1)


def window_offsets(radius: int) -> np.ndarray:
    """``(dx, dy)`` offsets of the ``(2r+1)^2`` window, row-major over (dy, dx)."""
    r = np.arange(-radius, radius + 1)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    return np.stack([dx.ravel(), dy.ravel()], axis=-1)


def box_count(a: np.ndarray, radius: int) -> np.ndarray:
    """Sum of ``a [B, N, N]`` over the in-grid cells of the ``(2r+1)^2`` window around every cell."""
    if radius == 0:
        return a.astype(np.int64)
    N = a.shape[-1]
    p = np.pad(a.astype(np.int64), ((0, 0), (radius, radius), (radius, radius)))
    out = np.zeros(a.shape, dtype=np.int64)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            out += p[:, dy:dy + N, dx:dx + N]
    return out


def neighbour_count(a: np.ndarray) -> np.ndarray:
    """Number of ``True`` 4-neighbours (in grid) of every cell of ``a [B, N, N]``."""
    a = a.astype(np.int64)
    out = np.zeros_like(a)
    out[:, 1:] += a[:, :-1]
    out[:, :-1] += a[:, 1:]
    out[:, :, 1:] += a[:, :, :-1]
    out[:, :, :-1] += a[:, :, 1:]
    return out


def mark_windows(grid: np.ndarray, pos: np.ndarray, radius: int, values: np.ndarray | None = None) -> None:
    """In place: for every env ``b`` and agent ``i`` set the in-grid cells of the window of radius ``radius``
    centred on ``pos[b, i]`` to ``True`` (or, with ``values [B, n, 2r+1, 2r+1]``, to the matching crop
    entries, row = y, column = x)."""
    B, N, _ = grid.shape
    off = window_offsets(radius)  # [W2, 2]
    cells = pos[:, :, None, :] + off  # [B, n, W2, 2]
    ok = in_bounds(cells, N)
    b = np.broadcast_to(np.arange(B)[:, None, None], ok.shape)
    if values is None:
        grid[b[ok], cells[..., 1][ok], cells[..., 0][ok]] = True
    else:
        vals = values.reshape(values.shape[0], values.shape[1], -1)
        grid[b[ok], cells[..., 1][ok], cells[..., 0][ok]] = vals[ok]
