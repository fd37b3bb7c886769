"""The exported C controller's tail solver (``onoff_tail.c``, eq. 7) in Python, node for node.

The C solver may stop at a node budget (``ONOFF_NODE_BUDGET``) with the best tail found so
far, starting from the tail planned before the update; where it stops depends on the order
it visits nodes in, which is not the order of the host's own exact search
(:mod:`._tail_exact`: another table size, another tie rule). This module is that C code
written again over the same tables (:func:`device_tables`, which the export writes into
the plan): the same table scan, the same child order (the lesser slab bound first), the same
node count, the same incumbent. With the same estimate it visits the same nodes and stops
at the same tail, so the online controller with a node budget makes the exported
controller's decisions (software in the loop).

The problem, as in :mod:`._tail_exact`: for the weighted input columns G (one row per input)
and the weighted target r, the tail b in {0,1}^n minimising ||sum_i b_i G[i] - r||^2: a
depth-first search over the first n - m inputs in time order, at each leaf the nearest of the
2^m subset sums of the last m (a table sorted by its first coordinate, scanned outwards
until the first-coordinate gap alone reaches the best), a node pruned when its slab lower
bound (``lo``/``hi`` along ``dirs``) reaches the best. Stopped at the budget, the least bound
of the nodes left is a lower bound of the optimum: the tail is within ``cost - lower`` of it.
"""

from __future__ import annotations

import numpy as np

from . import _tail_exact
from ._jit import njit
from .model import DesignModel

__all__ = ["BLOCK", "DeviceTail", "device_tables", "principal_axes", "solve_device"]

#: Entries a bounding box of the table covers, entries scanned one by one before the boxes
#: are tried, entries a super-block's box covers (``onoff_tail.c``'s ONOFF_TAIL_BLOCK, _WIDE,
#: _SPAN; :mod:`._tail_exact`'s BLOCK, WIDE, BLOCK * SUPER).
BLOCK = _tail_exact.BLOCK
WIDE = 8 * BLOCK
SPAN = 32 * BLOCK


def principal_axes(rows: np.ndarray) -> np.ndarray:
    """An orthogonal Q whose first row is the widest axis of the subset sums of ``rows``.

    Distances do not change under Q, so the problem rotated by it has the same optimum; its
    table, sorted by the first coordinate, then holds the fewest entries in a window of the
    scan (the leg's weighted columns spread 7.5 times wider along their second axis: a scan
    along the first read some 29,000 of 2^20 entries a solve)."""
    if rows.shape[0] == 0:
        return np.eye(rows.shape[1])
    _, _, Vt = np.linalg.svd(rows)  # the sums' covariance is rows' rows / 4 (each input 0 or 1)
    return np.ascontiguousarray(Vt)


def device_tables(G: np.ndarray, table_bits: int) -> tuple:
    """The tables of the C solver for the weighted columns G of a tail (one row per input):
    G rotated onto the principal axes of its last inputs' sums, the bound directions, the
    zonotope supports lo, hi of inputs l.. along each, the table size m (at most
    ``table_bits``), the subset sums of the last m inputs sorted by their first coordinate,
    the bounding boxes of their blocks, their codes, and the rotation Q."""
    G = np.asarray(G, dtype=float)
    m = min(table_bits, G.shape[0])
    Q = principal_axes(G[G.shape[0] - m :])
    G = np.ascontiguousarray(G @ Q.T)  # rotated: the table sorts along its widest axis
    dirs = np.ascontiguousarray(_tail_exact.bound_directions(G), dtype=float)
    lo, hi = _tail_exact.zonotope_bounds(G, dirs)
    table = _tail_exact.build_table(G[G.shape[0] - m :])  # sorted, with its block boxes
    codes = np.ascontiguousarray(table.codes, dtype=np.uint32)
    return G, dirs, np.ascontiguousarray(lo), np.ascontiguousarray(hi), m, table.sums, table.bmin, table.bmax, codes, Q


#: The slab bound of the distance from q to the zonotope of inputs ``level..`` and the
#: squared distance from q to a table block's box: the Python solver's own, operation for
#: operation what onoff_tail.c computes.
_lower_bound_sq = _tail_exact._lower_bound_sq
_box_dist2 = _tail_exact._block_bound


@njit(fastmath=False)
def _entry_dist2(sums, j, q):
    dist = 0.0
    for c in range(q.shape[0]):
        dist += (sums[j, c] - q[c]) * (sums[j, c] - q[c])
    return dist


@njit(fastmath=False)
def _nearest_sum(sums, bmin, bmax, q, best):
    """``nearest_sum``: (the nearest entry better than best or -1, the new best)."""
    entries = sums.shape[0]
    lo, hi, found = 0, entries, -1
    supers = (entries + BLOCK - 1) // BLOCK
    while lo < hi:
        mid = (lo + hi) // 2
        if sums[mid, 0] < q[0]:
            lo = mid + 1
        else:
            hi = mid
    j = lo
    while j < entries:
        gap = sums[j, 0] - q[0]
        if gap > 0.0 and gap * gap >= best:
            break
        if j - lo >= WIDE and j % SPAN == 0 and _box_dist2(bmin, bmax, supers + j // SPAN, q) >= best:
            j += SPAN
            continue
        if j - lo >= WIDE and j % BLOCK == 0 and _box_dist2(bmin, bmax, j // BLOCK, q) >= best:
            j += BLOCK
            continue
        dist = _entry_dist2(sums, j, q)
        if dist < best:
            best = dist
            found = j
        j += 1
    j = lo - 1
    while j >= 0:
        gap = q[0] - sums[j, 0]
        if gap > 0.0 and gap * gap >= best:
            break
        if lo - j > WIDE and j % SPAN == SPAN - 1 and _box_dist2(bmin, bmax, supers + j // SPAN, q) >= best:
            j -= SPAN
            continue
        if lo - j > WIDE and j % BLOCK == BLOCK - 1 and _box_dist2(bmin, bmax, j // BLOCK, q) >= best:
            j -= BLOCK
            continue
        dist = _entry_dist2(sums, j, q)
        if dist < best:
            best = dist
            found = j
        j -= 1
    return found, best


@njit(fastmath=False)
def _open_bound(resid, bound, tried, first, dirs, lo, hi, level, head, best):
    """``open_bound``: the least bound of the nodes a stopped search left (the node it stands
    on, not yet entered, or its second child; the untried second child of each level above)."""
    out = best
    for lv in range(level, -1, -1):
        if lv == level and (lv == head or tried[lv] == 0):
            b = _lower_bound_sq(resid[lv], dirs, lo, hi, lv)
        elif tried[lv] == 1:
            b = bound[lv, 1 - first[lv]]
        else:
            continue
        if b < out:
            out = b
    return out


@njit(fastmath=False)
def solve_device(M, c, x, G, dirs, lo, hi, m, sums, bmin, bmax, codes, budget, bits):
    """``target`` then ``onoff_tail_solve``: the target r = M x + c (the tables' axes), the
    search from the tail in ``bits`` (overwritten with the best found) for at most ``budget``
    head nodes (0: no bound). Returns (cost, nodes, budget hit, lower bound)."""
    inputs, states = G.shape
    head = inputs - m
    r = np.empty(states)
    for i in range(states):
        r[i] = c[i]
        for s in range(states):
            r[i] += M[i, s] * x[s]
    resid = np.empty((inputs + 1, states))
    bound = np.zeros((max(inputs, 1), 2))
    tried = np.zeros(inputs + 1, dtype=np.int64)
    first = np.zeros(max(inputs, 1), dtype=np.int64)
    path = np.zeros(max(inputs, 1), dtype=np.uint8)
    for s in range(states):
        resid[0, s] = r[s]
    best = 0.0  # tail_cost of the starting tail
    for s in range(states):
        e = -r[s]
        for i in range(inputs):
            if bits[i]:
                e += G[i, s]
        best += e * e
    level, nodes = 0, 0
    while level >= 0:
        if budget > 0 and nodes >= budget:
            return best, nodes, True, _open_bound(resid, bound, tried, first, dirs, lo, hi, level, head, best)
        nodes += 1
        if level == head:
            j, best = _nearest_sum(sums, bmin, bmax, resid[head], best)
            if j >= 0:
                for i in range(head):
                    bits[i] = path[i]
                for i in range(m):
                    bits[head + i] = (codes[j] >> i) & 1
            level -= 1
            continue
        if tried[level] == 0:
            for bit in range(2):
                for s in range(states):
                    resid[level + 1, s] = resid[level, s] - (G[level, s] if bit else 0.0)
                bound[level, bit] = _lower_bound_sq(resid[level + 1], dirs, lo, hi, level + 1)
            first[level] = 1 if bound[level, 1] < bound[level, 0] else 0
        if tried[level] >= 2:
            level -= 1
            continue
        bit = first[level] if tried[level] == 0 else 1 - first[level]
        tried[level] += 1
        if bound[level, bit] >= best:
            continue
        for s in range(states):
            resid[level + 1, s] = resid[level, s] - (G[level, s] if bit else 0.0)
        path[level] = bit
        level += 1
        tried[level] = 0
    return best, nodes, False, best


class DeviceTail:
    """The C solver's tables of one update (the tail from ``Tu``, aimed at x_d + ``aim``)
    and its solve from an estimate: what the exported controller's update at Tu computes."""

    def __init__(self, model: DesignModel, Tu: int, table_bits: int, aim=None):
        from .tails import tail_solver

        solver = tail_solver(model)
        M, c = solver.target_map(Tu, aim)
        G, dirs, lo, hi, m, sums, bmin, bmax, codes, Q = device_tables(solver.columns(Tu), table_bits)
        self.M, self.c = np.ascontiguousarray(Q @ M), np.ascontiguousarray(Q @ c)  # as the export writes them
        self.args = (G, dirs, lo, hi, m, sums, bmin, bmax, codes)

    def solve(self, xhat, bits, budget: int) -> tuple[np.ndarray, float, int, bool, float]:
        """The tail from the estimate, starting from ``bits`` (the tail planned so far):
        (bits, cost, nodes, budget hit, lower bound)."""
        out = np.ascontiguousarray(bits, dtype=np.uint8).copy()
        x = np.ascontiguousarray(xhat, dtype=np.float64)
        cost, nodes, hit, lower = solve_device(self.M, self.c, x, *self.args, np.int64(budget), out)
        return out.astype(np.int8), float(cost), int(nodes), bool(hit), float(lower)
