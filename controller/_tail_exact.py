"""Exact nearest-subset-sum search for binary tails (the ``method="exact"`` backend).

Problem: given columns g_1..g_n in R^d (already weighted so that the metric is
Euclidean) and a target r, find b in {0,1}^n minimising ||sum_i b_i g_i - r||^2.

Why the answer is a proven optimum
----------------------------------
1. Rotating all columns and the target by the same orthogonal matrix changes no
   distance. We rotate onto the principal axes of the subset sums, so the first
   axis carries the most spread.
2. The sums of the last m <= 20 columns are enumerated completely (2^m of them)
   and sorted by their first coordinate. For a residual q, every sum s obeys
   ||s - q||^2 >= (s_0 - q_0)^2, so scanning outwards from q_0's position in the
   sorted list and stopping in each direction once (s_0 - q_0)^2 >= best skips
   only sums that cannot beat the best found: the scan is exact.
3. For n > m the first n - m columns are fixed by a depth-first search. A node
   whose residual q is farther than the incumbent from the zonotope
   Z = {sum b_i g_i : b_i in [0, 1]} of the still-free columns is pruned. The
   distance to Z is bounded below by its distance to any enclosing slab: for a
   unit direction d, Z lies in [lo_d, hi_d] with lo_d = sum min(0, d.g_i) and
   hi_d = sum max(0, d.g_i), so dist(q, Z) >= max(0, d.q - hi_d, lo_d - d.q).
   In 2-D the directions include every column's normal, which makes the slabs
   cut out Z itself (:func:`bound_directions`).
   Every binary completion lies in Z, so pruning never discards the optimum.
Leaves run the exact scan of 2., so the search as a whole is exact.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from time import perf_counter

import numpy as np

from ._jit import njit
from .model import ModelError

__all__ = [
    "Certificate",
    "Relaxation",
    "SubsetSumTable",
    "build_table",
    "checked",
    "bound_directions",
    "directions",
    "enumerate_sums",
    "solve_batch",
    "solve_one",
    "zonotope_bounds",
]

#: Largest number of columns enumerated into a sorted table.
M_MAX = 20

#: Entries per bounding box of the sorted table, and how far a scan goes before it looks
#: at the boxes (a narrow window, the usual case, never pays for them); see :func:`_scan`.
BLOCK = 32
WIDE = 8 * BLOCK
#: Blocks per super-block: the table's boxes come in two levels, so that a window that is wide
#: in the first coordinate but far from q across it (a target outside a thin zonotope) is
#: crossed SUPER blocks at a time.
SUPER = 32

#: Largest magnitude of an input entry: squared distances of larger numbers overflow.
LIMIT = 1e100


def checked(name: str, value, *, ndim: int, width: int | None = None) -> np.ndarray:
    """``value`` as a writable C-contiguous float64 array of ``ndim`` dimensions (last of
    ``width``), finite and below :data:`LIMIT` in magnitude, or a :class:`ModelError` naming it.
    Writable, because numba compiles (or loads from its cache) one specialisation per array
    flag: a read-only estimate (a model's x0) made a run's first timed solve load a second one
    (26 ms for a 12 us solve).

    Every compiled entry point calls this first: the kernels index tables with numbers
    computed from their inputs, so a NaN there is a crash, not a wrong answer.
    """
    if type(value) is np.ndarray and value.ndim == 1 == ndim and value.dtype == np.float64 and value.size <= 8:
        # the hot path (one estimate per tail): plain floats are checked faster than ufuncs
        flags = value.flags
        if (width is None or value.shape[0] == width) and value.size and flags.c_contiguous and flags.writeable:
            if all(math.isfinite(v) and abs(v) <= LIMIT for v in value.tolist()):
                return value
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelError(name, f"must be numeric, got {type(value).__name__}") from None
    if arr.ndim != ndim or (width is not None and arr.shape[-1] != width) or 0 in arr.shape[1:]:
        if width is None:
            want = f"be {ndim}-D with no empty axis but the first"
        else:
            want = f"have {width} entries" if ndim == 1 else f"have {width} columns"
        raise ModelError(name, f"must {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(name, "must be finite (found NaN or infinity)")
    if arr.size and np.abs(arr).max() > LIMIT:
        raise ModelError(name, f"entries of magnitude {np.abs(arr).max():.3g} are out of range (at most {LIMIT:g})")
    return arr if arr.flags.writeable else arr.copy()


def directions(d: int, count: int = 24) -> np.ndarray:
    """Fixed unit directions for the zonotope bound (half circle in 2-D)."""
    if d == 1:
        return np.ones((1, 1))
    if d == 2:
        ang = np.pi * np.arange(count) / count
        return np.column_stack([np.cos(ang), np.sin(ang)])
    rng = np.random.default_rng(12345)
    extra = rng.normal(size=(count, d))
    return np.vstack([np.eye(d), extra / np.linalg.norm(extra, axis=1, keepdims=True)])


def bound_directions(G: np.ndarray, count: int = 24) -> np.ndarray:
    """The directions of the slab bound for the zonotope of the rows of G (n x d).

    In 2-D the zonotope of any subset of the rows is the polygon cut out by the slabs
    normal to its own generators, so with each row's normal among the directions the slab
    bound of every level of the search is the exact distance to that level's polygon along
    its edges (24 fixed directions alone leave a thin zonotope, a slow pole's, loose by far
    more than the integrality gap). Normals closer than 1e-12 rad to one another count once.
    Other dimensions take :func:`directions`.
    """
    fixed = directions(G.shape[1], count)
    if G.shape[1] != 2 or G.shape[0] == 0:
        return fixed
    norms = np.hypot(G[:, 0], G[:, 1])
    rows = G[norms > 0]
    angle = np.mod(np.arctan2(rows[:, 0], -rows[:, 1]), np.pi)  # each row's normal, on the half circle
    angle = np.unique(np.round(angle, 12))
    return np.vstack([fixed, np.column_stack([np.cos(angle), np.sin(angle)])])


def zonotope_bounds(G: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """lo[l, k], hi[l, k]: support of the zonotope of columns l.. along dirs[k]."""
    proj = G @ dirs.T  # (n, K)
    lo = np.zeros((G.shape[0] + 1, dirs.shape[0]))
    hi = np.zeros_like(lo)
    for lvl in range(G.shape[0] - 1, -1, -1):
        lo[lvl] = lo[lvl + 1] + np.minimum(proj[lvl], 0.0)
        hi[lvl] = hi[lvl + 1] + np.maximum(proj[lvl], 0.0)
    return lo, hi


class SubsetSumTable:
    """All 2^m sums of m columns, sorted by the first coordinate."""

    __slots__ = ("sums", "codes", "first", "buckets", "grid", "bmin", "bmax")

    def __init__(self, sums: np.ndarray, codes: np.ndarray):
        order = np.argsort(sums[:, 0], kind="stable")
        self.sums = np.ascontiguousarray(sums[order])
        self.codes = np.ascontiguousarray(codes[order])
        self.first = np.ascontiguousarray(self.sums[:, 0])
        # Bucket index over the first coordinate: the binary search of a leaf then
        # starts in a range of a few entries instead of the whole table.
        n_buckets = max(1, len(self.first) // 16)
        f0, f1 = float(self.first[0]), float(self.first[-1])
        width = (f1 - f0) / n_buckets if f1 > f0 else 1.0
        if not np.isfinite(1.0 / width):  # a subnormal width: its inverse overflows
            width = 1.0
        edges = f0 + width * np.arange(n_buckets + 1)
        self.buckets = np.searchsorted(self.first, edges).astype(np.int64)
        self.buckets[-1] = len(self.first)
        self.grid = np.array([f0, 1.0 / width, float(n_buckets)])
        # Bounding boxes of consecutive blocks of BLOCK entries (the last one padded), then
        # those of super-blocks of SUPER blocks, in the same arrays (see _scan).
        bmin, bmax = _boxes(self.sums, BLOCK)
        smin, smax = _boxes(self.sums, BLOCK * SUPER)
        self.bmin = np.ascontiguousarray(np.vstack([bmin, smin]))
        self.bmax = np.ascontiguousarray(np.vstack([bmax, smax]))


def _boxes(sums: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounding boxes of consecutive runs of ``size`` entries (the last one padded)."""
    n_runs = -(-len(sums) // size)
    pad = n_runs * size - len(sums)
    padded = np.vstack([sums, np.repeat(sums[-1:], pad, axis=0)]).reshape(n_runs, size, -1)
    return padded.min(axis=1), padded.max(axis=1)


def enumerate_sums(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All 2^m subset sums of the rows of G (m x d) by doubling, and their codes (bit p = row p)."""
    sums = np.zeros((1, G.shape[1]))
    codes = np.zeros(1, dtype=np.int64)
    for p in range(G.shape[0]):
        sums = np.concatenate([sums, sums + G[p]])
        codes = np.concatenate([codes, codes | (np.int64(1) << p)])
    return sums, codes


def build_table(G: np.ndarray) -> SubsetSumTable:
    """The sorted table of all subset sums of the rows of G (m x d)."""
    return SubsetSumTable(*enumerate_sums(G))


@njit(fastmath=False)
def _block_bound(bmin, bmax, blk, q):
    """Squared distance from q to the bounding box of table block ``blk``: no entry of the
    block is nearer."""
    out = 0.0
    for c in range(q.shape[0]):
        g = bmin[blk, c] - q[c]
        if q[c] - bmax[blk, c] > g:
            g = q[c] - bmax[blk, c]
        if g > 0.0:
            out += g * g
    return out


@njit(fastmath=False, inline="always")
def _dist2(sums, j, q):
    """Squared distance from table entry j to q."""
    dist = 0.0
    for c in range(q.shape[0]):
        diff = sums[j, c] - q[c]
        dist += diff * diff
    return dist


@njit(fastmath=False, inline="always")
def _first_at_least(first, buckets, grid, q0):
    """The first table index whose first coordinate is >= q0 (bucket lookup, then bisection)."""
    n_entries = first.shape[0]
    pos = (q0 - grid[0]) * grid[1]
    if pos < 0.0:
        lo, hi = 0, 0
    elif pos >= grid[2]:
        lo, hi = n_entries, n_entries
    elif pos >= 0.0:
        b = int(pos)
        lo, hi = buckets[b], buckets[b + 1]
    else:  # NaN (0 times an infinite bucket scale): no bucket to start from, bisect it all
        lo, hi = 0, n_entries
    while lo < hi:
        mid = (lo + hi) >> 1
        if first[mid] < q0:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(fastmath=False)
def _scan(first, sums, codes, buckets, grid, bmin, bmax, q, best, best_code):
    """Exact nearest table entry to q, improving on (best, best_code).

    Outwards from q's place in the first coordinate, each direction stopping once the
    first-coordinate gap alone reaches the best. Past :data:`WIDE` entries, a super-block
    of :data:`SUPER` blocks, or a block of :data:`BLOCK` consecutive entries, whose
    bounding box is no nearer than the best is skipped whole: what keeps a wide window
    cheap when the table is thin across the first axis (long tails at a fine control
    period, or a target outside a thin zonotope). The super-block boxes follow the block
    boxes in ``bmin``/``bmax``.
    """
    n_entries = first.shape[0]
    span = BLOCK * SUPER
    supers = (n_entries + BLOCK - 1) // BLOCK  # where the super-block boxes start in bmin/bmax
    q0 = q[0]
    lo = _first_at_least(first, buckets, grid, q0)
    # Stop a direction only once the gap has the right sign, so the scan stays
    # exact even if rounding put the start an entry or two off.
    j = lo
    while j < n_entries:
        gap = first[j] - q0
        if gap > 0.0 and gap * gap >= best:
            break
        if j - lo >= WIDE and j % span == 0 and _block_bound(bmin, bmax, supers + j // span, q) >= best:
            j += span
            continue
        if j - lo >= WIDE and j % BLOCK == 0 and _block_bound(bmin, bmax, j // BLOCK, q) >= best:
            j += BLOCK
            continue
        dist = _dist2(sums, j, q)
        if dist < best:
            best = dist
            best_code = codes[j]
        j += 1
    j = lo - 1
    while j >= 0:
        gap = q0 - first[j]
        if gap > 0.0 and gap * gap >= best:
            break
        if lo - j > WIDE and j % span == span - 1 and _block_bound(bmin, bmax, supers + j // span, q) >= best:
            j = (j // span) * span - 1
            continue
        if lo - j > WIDE and j % BLOCK == BLOCK - 1 and _block_bound(bmin, bmax, j // BLOCK, q) >= best:
            j = (j // BLOCK) * BLOCK - 1
            continue
        dist = _dist2(sums, j, q)
        if dist < best:
            best = dist
            best_code = codes[j]
        j -= 1
    return best, best_code


@njit(fastmath=False)
def _lower_bound_sq(q, dirs, lo, hi, level):
    bound = 0.0
    for k in range(dirs.shape[0]):
        proj = 0.0
        for c in range(q.shape[0]):
            proj += dirs[k, c] * q[c]
        gap = proj - hi[level, k]
        if lo[level, k] - proj > gap:
            gap = lo[level, k] - proj
        if gap > bound:
            bound = gap
    return bound * bound


@njit(fastmath=False)
def _start(n_head, target):
    """A fresh search state for one target: (resid, state, order, bits, best_bits, f, i).

    ``resid[l]`` is the residual after fixing head columns 0..l-1, ``state[l]`` how many
    children of level l were tried (0, 1, 2), ``order[l]`` which bit is tried first,
    ``bits`` the head bits on the current path and ``best_bits`` those of the incumbent.
    ``f = [best, gap_lb]`` (incumbent squared distance; least bound of a node pruned by the
    gap) and ``i = [level, best table code, leaves, done]``.
    """
    d = target.shape[0]
    resid = np.empty((n_head + 1, d))
    for c in range(d):  # loops, not slice assignment (its error path costs seconds to compile)
        resid[0, c] = target[c]
    state = np.zeros(n_head + 1, dtype=np.int64)
    order = np.zeros(n_head + 1, dtype=np.int64)
    bits = np.zeros(n_head, dtype=np.int8)
    best_bits = np.zeros(n_head, dtype=np.int8)
    f = np.array([np.inf, np.inf])
    i = np.zeros(4, dtype=np.int64)
    return resid, state, order, bits, best_bits, f, i


@njit(fastmath=False)
def _search(head, centers, first, sums, codes, buckets, grid, bmin, bmax, dirs, lo, hi, gap, budget,
            resid, state, order, bits, best_bits, f, i):  # fmt: skip
    """Resumable search: DFS over the head columns, the exact sorted scan at each leaf.

    Runs at most ``budget`` node steps from the state of :func:`_start` (updated in
    place) and returns True once the tree is exhausted. A node is pruned when its bound
    reaches the incumbent (exact), or ``best - gap`` (then its bound is kept in
    ``f[1]``): the result is within ``gap`` of the optimum, which is at least
    ``min(best, f[1])``, and with ``gap = 0`` it is the optimum.
    A numba kernel whose explicit stack (residual, child state and order per level) reads
    best in one piece: 59 lines of code, at the edge of the layout's 60.
    """
    n_head = head.shape[0]
    d = resid.shape[1]
    best, gap_lb = f[0], f[1]
    level, best_table, leaves = i[0], i[1], i[2]
    done = False
    steps = 0
    while steps < budget:
        steps += 1
        if level == n_head:
            leaves += 1
            before = best
            best, tcode = _scan(first, sums, codes, buckets, grid, bmin, bmax, resid[level], best, best_table)
            if best < before:
                best_table = tcode
                for c in range(bits.shape[0]):
                    best_bits[c] = bits[c]
            if level == 0:
                done = True
                break
            level -= 1
            continue
        if state[level] == 0:
            # prefer the child with the lower bound (then the one whose residual is nearer
            # the remaining zonotope's centre): outside a thin zonotope the centre says little
            s0 = 0.0
            s1 = 0.0
            for c in range(d):
                a = resid[level, c] - centers[level + 1, c]
                b = a - head[level, c]
                s0 += a * a
                s1 += b * b
            for c in range(d):
                resid[level + 1, c] = resid[level, c] - head[level, c]
            b1 = _lower_bound_sq(resid[level + 1], dirs, lo, hi, level + 1)
            b0 = _lower_bound_sq(resid[level], dirs, lo, hi, level + 1)
            order[level] = 1 if (b1 < b0 or (b1 == b0 and s1 < s0)) else 0
        if state[level] >= 2:
            state[level] = 0
            if level == 0:
                done = True
                break
            level -= 1
            continue
        bit = order[level] if state[level] == 0 else 1 - order[level]
        state[level] += 1
        for c in range(d):
            resid[level + 1, c] = resid[level, c] - bit * head[level, c]
        bound = _lower_bound_sq(resid[level + 1], dirs, lo, hi, level + 1)
        if bound >= best:
            continue
        if bound >= best - gap:
            if bound < gap_lb:
                gap_lb = bound
            continue
        bits[level] = bit
        level += 1
    f[0], f[1] = best, gap_lb
    i[0], i[1], i[2], i[3] = level, best_table, leaves, 1 if done else 0
    return done


@njit(fastmath=False)
def _open_bound(head, dirs, lo, hi, resid, state, order, level):
    """The least bound over the nodes a stopped search has not explored yet: the untried
    children on its stack (and the leaf it stands on). With the incumbent and the gap
    bound it bounds the optimum from below."""
    n_head = head.shape[0]
    d = resid.shape[1]
    out = np.inf
    q = np.empty(d)
    if level == n_head:
        out = _lower_bound_sq(resid[level], dirs, lo, hi, level)
        level -= 1
    for lvl in range(level, -1, -1):
        if state[lvl] == 0:  # not entered: the node itself
            b = _lower_bound_sq(resid[lvl], dirs, lo, hi, lvl)
            if b < out:
                out = b
            continue
        if state[lvl] == 1:  # its second child is untried
            bit = 1 - order[lvl]
            for c in range(d):
                q[c] = resid[lvl, c] - bit * head[lvl, c]
            b = _lower_bound_sq(q, dirs, lo, hi, lvl + 1)
            if b < out:
                out = b
    return out


@njit(fastmath=False)
def _solve(head, centers, first, sums, codes, buckets, grid, bmin, bmax, dirs, lo, hi, target, gap):
    """Search one target to the end: (best squared distance, head bits, table code, leaves);
    exact with ``gap = 0``, else within ``gap`` of the optimum."""
    resid, state, order, bits, best_bits, f, i = _start(head.shape[0], target)
    _search(head, centers, first, sums, codes, buckets, grid, bmin, bmax, dirs, lo, hi, gap, np.int64(1) << 62,
            resid, state, order, bits, best_bits, f, i)  # fmt: skip
    return f[0], best_bits, i[1], i[2]


@njit(fastmath=False)
def _solve_bits(Mr, cr, head, centers, first, sums, codes, buckets, grid, bmin, bmax, dirs, lo, hi, n_head, m, x):
    """Map x to the rotated target (r = Mr x + cr), solve, unpack the bits: one compiled call."""
    d = cr.shape[0]
    r = cr.copy()
    for j in range(d):
        for k in range(x.shape[0]):
            r[j] += Mr[j, k] * x[k]
    cost, hbits, tcode, nodes = _solve(head, centers, first, sums, codes, buckets, grid, bmin, bmax, dirs, lo, hi,
                                       r, 0.0)  # fmt: skip
    bits = np.zeros(n_head + m, dtype=np.int8)
    for p in range(n_head):
        bits[p] = hbits[p]
    for p in range(m):
        bits[n_head + p] = (tcode >> p) & 1
    return bits, cost, nodes


@njit(fastmath=False, nogil=True)
def _solve_range(head, centers, first, sums, codes, buckets, grid, bmin, bmax, dirs, lo, hi, targets, gap, budget,
                 out_cost, out_head, out_table, out_done):  # fmt: skip
    """Each target's search, for at most ``budget`` node steps; ``out_done[s]`` says whether
    target s finished (a caller searches the others again, in slices). Without the GIL, so
    that :func:`_solve_many` runs it on every core from threads."""
    for s in range(targets.shape[0]):
        resid, state, order, bits, best_bits, f, i = _start(head.shape[0], targets[s])
        out_done[s] = _search(head, centers, first, sums, codes, buckets, grid, bmin, bmax, dirs, lo, hi, gap, budget,
                              resid, state, order, bits, best_bits, f, i)  # fmt: skip
        out_cost[s] = f[0]
        for p in range(best_bits.shape[0]):
            out_head[s, p] = best_bits[p]
        out_table[s] = i[1]


_THREADS: list = []  # the pool of _solve_many, made on first use


def _forget_threads() -> None:
    """In a forked child the parent's pool has no threads: the child makes its own."""
    _THREADS.clear()


os.register_at_fork(after_in_child=_forget_threads)


def split_rows(n: int, job, *, least: int = 64) -> None:
    """``job(a, b)`` over rows a..b-1 of n, split between threads, one a core (at most 8),
    for compiled ``nogil`` kernels (numba's ``parallel=True`` did this with a prange, at some
    5 s more to compile in a fresh process); fewer than ``least`` rows run here."""
    from concurrent.futures import ThreadPoolExecutor

    workers = min(os.cpu_count() or 1, 8)
    if n < least or workers == 1:
        job(0, n)
        return
    if not _THREADS:
        _THREADS.append(ThreadPoolExecutor(max_workers=workers, thread_name_prefix="onoff-tails"))
    cuts = np.linspace(0, n, workers + 1).astype(np.int64)
    jobs = [_THREADS[0].submit(job, a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]
    for done in jobs:
        done.result()


def _solve_many(*args) -> None:
    """:func:`_solve_range` over the targets, split between threads (:func:`split_rows`)."""
    core, targets, rest, outs = args[:12], args[12], args[13:15], args[15:]
    split_rows(targets.shape[0], lambda a, b: _solve_range(*core, targets[a:b], *rest, *(o[a:b] for o in outs)))


@njit(fastmath=False)
def _relaxed_many(dirs, lo, hi, targets, out):
    """The slab bound of each (rotated) target at the root: no binary tail is nearer."""
    for s in range(targets.shape[0]):
        out[s] = _lower_bound_sq(targets[s], dirs, lo, hi, 0)


#: Tails up to this many inputs are solved in one parallel call (microseconds a target).
QUICK_TAIL_LENGTH = 24
#: Seconds one compiled call of :meth:`ExactTailKernel.solve_rows` aims at for longer tails.
BATCH_SECONDS = 0.05
#: Node steps a target may take in a parallel batch before it is searched alone, in slices.
BATCH_BUDGET = 50_000

#: Node steps of one compiled slice of :meth:`ExactTailKernel.search` (a few ms).
SLICE_STEPS = 50_000


def _check_gap(gap) -> float:
    if not (isinstance(gap, (int, float)) and math.isfinite(gap) and gap >= 0):
        raise ModelError("gap", f"must be a finite number >= 0, got {gap!r}")
    return float(gap)


#: Seconds each planning search may take by default (``[planning] time_limit``): the open
#: loop, the measurement times and long tails stop there with their incumbent and bound.
SEARCH_TIME_LIMIT = 30.0


def run_in_slices(run_slice, f: np.ndarray, *, time_limit: float, open_bound) -> tuple[float, str]:
    """Drive a resumable compiled search whose ``f = [incumbent, least gap-cut bound]``.

    ``run_slice()`` runs one slice and returns True once the tree is exhausted; between
    slices Python takes Ctrl-C (a ``KeyboardInterrupt``) and the clock, and the search
    stops at ``time_limit`` seconds once it has an incumbent. Returns (proven lower bound,
    status): ``open_bound()`` adds the unexplored nodes of a stopped search, and the
    status is ``"optimal"`` (exhausted with no gap cut), ``"within gap"`` or ``"time limit"``.
    """
    t0 = perf_counter()
    done = False
    while not done:
        done = run_slice()
        if not done and f[0] < math.inf and perf_counter() - t0 > time_limit:
            break
    bound = min(f[0], f[1]) if done else min(f[0], f[1], open_bound())
    status = ("optimal" if f[1] == math.inf else "within gap") if done else "time limit"
    return max(0.0, float(bound)), status


@dataclass(frozen=True)
class Certificate:
    """A search's answer with its proof: ``cost`` is achieved by ``bits``, and no binary
    sequence does better than ``lower_bound``. ``status``: ``"optimal"`` (exhausted with
    no gap pruning: cost is the optimum), ``"within gap"`` (cost - lower_bound <= gap), or
    ``"time limit"`` (stopped; the gap reached is :attr:`gap_reached`)."""

    bits: np.ndarray
    cost: float
    lower_bound: float
    leaves: int
    elapsed: float
    status: str
    gap: float

    @property
    def gap_reached(self) -> float:
        return max(0.0, self.cost - self.lower_bound)

    @property
    def proven(self) -> bool:
        """Whether the cost is within the requested gap of the optimum."""
        return self.status != "time limit" or self.gap_reached <= self.gap


class Relaxation:
    r"""The slab bound of the zonotope of the rows of G (n x d), alone: for each target r a
    lower bound :math:`\max_d \operatorname{dist}(r, \text{slab}_d)^2 \le \operatorname{dist}(r, Z)^2
    \le \min_b \|G^T b - r\|^2` (in 2-D the distance to the polygon Z along its edges, see
    :func:`bound_directions`), microseconds a target, with no table to build."""

    def __init__(self, G: np.ndarray):
        G = checked("columns", G, ndim=2)
        self.dirs = np.ascontiguousarray(bound_directions(G))
        lo, hi = zonotope_bounds(G, self.dirs)
        self.lo, self.hi = np.ascontiguousarray(lo[:1]), np.ascontiguousarray(hi[:1])

    def rows(self, targets: np.ndarray) -> np.ndarray:
        """The bound of each row of ``targets`` (S, d), in parallel."""
        r = np.ascontiguousarray(targets, dtype=np.float64)
        out = np.empty(r.shape[0])
        _relaxed_many(self.dirs, self.lo, self.hi, r, out)
        return out


class ExactTailKernel:
    """The tables and bounds for one set of columns (one tail length of one model).

    ``G`` is (n, d): row i is the weighted column of the i-th input of the tail.
    """

    def __init__(
        self,
        G: np.ndarray,
        *,
        table: SubsetSumTable | None = None,
        rotation: np.ndarray | None = None,
        table_columns: int = M_MAX,
    ):
        """``table_columns``: how many of the last columns go into the sorted table (at most
        :data:`M_MAX`; fewer makes the search tree deeper, as the tests want)."""
        G = checked("columns", G, ndim=2)
        self.n, self.d = G.shape
        self.m = min(self.n, M_MAX, int(table_columns))
        self.n_head = self.n - self.m
        tail = G[self.n_head :]
        if rotation is None:
            _, vecs = np.linalg.eigh(tail.T @ tail + 1e-300 * np.eye(self.d))
            rotation = vecs[:, ::-1]
        self.rotation = np.ascontiguousarray(rotation)
        Gr = G @ self.rotation
        self.head = np.ascontiguousarray(Gr[: self.n_head])
        self.table = table if table is not None else build_table(Gr[self.n_head :])
        self.dirs = np.ascontiguousarray(bound_directions(Gr))
        lo, hi = zonotope_bounds(Gr, self.dirs)
        self.lo, self.hi = np.ascontiguousarray(lo), np.ascontiguousarray(hi)
        half = 0.5 * Gr
        centers = np.zeros((self.n + 1, self.d))
        for lvl in range(self.n - 1, -1, -1):
            centers[lvl] = centers[lvl + 1] + half[lvl]
        self.centers = np.ascontiguousarray(centers)

    def solve(self, target: np.ndarray) -> tuple[np.ndarray, float, int]:
        """Bits, squared distance and DFS leaves for one target (unrotated coordinates)."""
        return self.solve_affine(np.eye(self.d), np.zeros(self.d), target)

    def _core(self) -> tuple:
        """The arrays every compiled solve takes, in its argument order."""
        t = self.table
        return (self.head, self.centers, t.first, t.sums, t.codes, t.buckets, t.grid, t.bmin, t.bmax,
                self.dirs, self.lo, self.hi)  # fmt: skip

    def affine_args(self, M: np.ndarray, c: np.ndarray) -> tuple:
        """Arguments of the compiled solve for targets ``M @ x + c``; append x and call
        :func:`solve_prepared`. Prepared once per (kernel, target map)."""
        rot_M = np.ascontiguousarray(self.rotation.T @ M)
        rot_c = np.ascontiguousarray(self.rotation.T @ c)
        return (rot_M, rot_c, *self._core(), self.n_head, self.m)

    def solve_affine(self, M: np.ndarray, c: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float, int]:
        """As :meth:`solve` for the target ``M @ x + c``."""
        return solve_prepared(self.affine_args(M, c), x)

    def solve_many(self, targets: np.ndarray, *, gap: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Bits (S, n) and squared distances (S,) for many targets, in parallel (each within
        ``gap`` of its optimum; exact with 0)."""
        return self.solve_rows(checked("targets", targets, ndim=2, width=self.d), gap=gap)

    def search(
        self, target: np.ndarray, *, gap: float = 0.0, time_limit: float = math.inf, slice_steps: int = 0
    ) -> Certificate:
        """One target (unrotated) with a certificate: the search runs in compiled slices
        of :data:`SLICE_STEPS` node steps, so that Ctrl-C (a ``KeyboardInterrupt`` between
        slices) stops it within a fraction of a second, and stops once the incumbent is
        within ``gap`` of the optimum (proven) or at ``time_limit`` seconds (the gap
        reached is reported)."""
        gap = _check_gap(gap)
        t0 = perf_counter()
        r = np.ascontiguousarray(checked("target", target, ndim=1, width=self.d) @ self.rotation)
        st = _start(self.n_head, r)
        resid, state, order, _, best_bits, f, i = st
        core = self._core()
        bound, status = run_in_slices(
            lambda: _search(*core, gap, slice_steps or SLICE_STEPS, *st),
            f,
            time_limit=time_limit,
            open_bound=lambda: _open_bound(self.head, self.dirs, self.lo, self.hi, resid, state, order, int(i[0])),
        )
        bits = np.zeros(self.n, dtype=np.int8)
        bits[: self.n_head] = best_bits
        bits[self.n_head :] = (int(i[1]) >> np.arange(self.m, dtype=np.int64)) & 1
        return Certificate(bits, float(f[0]), bound, int(i[2]), perf_counter() - t0, status, gap)

    def _search_alone(self, core: tuple, r: np.ndarray, gap: float) -> tuple[float, np.ndarray, int]:
        """One rotated target searched to the end (``gap``) in slices: (cost, head bits, table code)."""
        st = _start(self.n_head, r)
        run_in_slices(lambda: _search(*core, gap, SLICE_STEPS, *st), st[5], time_limit=math.inf, open_bound=lambda: 0.0)
        return float(st[5][0]), st[4], int(st[6][1])

    def _solve_in_calls(self, core, r, gap, cost, head, tcode, done) -> None:
        """Long tails in compiled calls of about BATCH_SECONDS each (the count adapts to how
        long a target takes), so that Ctrl-C (a KeyboardInterrupt between calls) is answered;
        a target that needs more than BATCH_BUDGET node steps is searched again alone, in
        slices of SLICE_STEPS (a long tail near the edge of its reachable set can take
        seconds), to the same gap."""
        S, lo, count = r.shape[0], 0, 8
        while lo < S:
            hi = min(S, lo + count)
            t0 = perf_counter()
            _solve_many(*core, r[lo:hi], gap, BATCH_BUDGET, cost[lo:hi], head[lo:hi], tcode[lo:hi], done[lo:hi])
            count = max(1, int((hi - lo) * BATCH_SECONDS / max(perf_counter() - t0, 1e-9)))
            lo = hi
        for s in np.flatnonzero(~done):
            cost[s], head[s], tcode[s] = self._search_alone(core, r[s], gap)

    def solve_blocks(self, blocks) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`solve_rows` (exact) of each block of targets, in one parallel call for all of
        them (a tail of at most :data:`QUICK_TAIL_LENGTH` inputs): each block rotated as
        :meth:`solve_rows` rotates it, the rows searched each on its own, so the answers are
        those of a call per block."""
        if self.n > QUICK_TAIL_LENGTH:
            raise ModelError("tail", f"{self.n} inputs: solve_blocks takes tails of at most {QUICK_TAIL_LENGTH}")
        rotated = []
        for targets in blocks:
            if not np.all(np.isfinite(targets)):
                raise ModelError("xhat", "estimates this large put the tail target out of floating-point range")
            rotated.append(np.ascontiguousarray(np.asarray(targets, dtype=np.float64) @ self.rotation))
        r = np.ascontiguousarray(np.concatenate(rotated)) if rotated else np.zeros((0, self.d))
        S = r.shape[0]
        cost, tcode = np.empty(S), np.empty(S, dtype=np.int64)
        head = np.zeros((S, self.n_head), dtype=np.int8)
        done = np.zeros(S, dtype=np.bool_)
        _solve_many(*self._core(), r, 0.0, np.int64(1) << 62, cost, head, tcode, done)
        bits = np.zeros((S, self.n), dtype=np.int8)
        bits[:, : self.n_head] = head
        bits[:, self.n_head :] = (tcode[:, None] >> np.arange(self.m, dtype=np.int64)) & 1
        cuts = np.cumsum([0] + [len(b) for b in rotated])
        return [(bits[a:b], cost[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]

    def solve_rows(self, targets: np.ndarray, *, gap: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`solve_many` for targets the caller derived from checked input.

        :class:`~.tails.TailSolver` maps estimates within :data:`LIMIT` through the
        model, so its targets may exceed :data:`LIMIT` by the model's gain, exactly as
        in the one-estimate path (which maps inside the kernel); they only have to be
        finite, which keeps the bucket lookup of :func:`_scan` defined.
        """
        if not np.all(np.isfinite(targets)):
            raise ModelError("xhat", "estimates this large put the tail target out of floating-point range")
        r = np.ascontiguousarray(np.asarray(targets, dtype=np.float64) @ self.rotation)
        S = r.shape[0]
        cost = np.empty(S)
        head = np.zeros((S, self.n_head), dtype=np.int8)
        tcode = np.empty(S, dtype=np.int64)
        gap = _check_gap(gap)
        done = np.zeros(S, dtype=np.bool_)
        core = self._core()
        if gap == 0.0 and self.n <= QUICK_TAIL_LENGTH:  # microseconds a target: one parallel call, no budget
            _solve_many(*core, r, gap, np.int64(1) << 62, cost, head, tcode, done)
        else:
            self._solve_in_calls(core, r, gap, cost, head, tcode, done)
        bits = np.zeros((S, self.n), dtype=np.int8)
        bits[:, : self.n_head] = head
        bits[:, self.n_head :] = (tcode[:, None] >> np.arange(self.m, dtype=np.int64)) & 1
        return bits, cost


def solve_prepared(args: tuple, x: np.ndarray) -> tuple[np.ndarray, float, int]:
    """Bits, squared distance and leaves for prepared arguments and an estimate x."""
    return _solve_bits(*args, checked("xhat", x, ndim=1, width=args[0].shape[1]))


def solve_one(G: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """Exact nearest subset sum for columns G (n, d) and a target (d,)."""
    kernel = ExactTailKernel(G)
    bits, cost, _ = kernel.solve(checked("target", target, ndim=1, width=kernel.d))
    return bits, cost


def solve_batch(G: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact nearest subset sums for columns G (n, d) and targets (S, d)."""
    return ExactTailKernel(G).solve_many(targets)
