/* See onoff_tail.h: the exact binary tail, eq. (7), by branch and bound with slab bounds. */
#include "onoff_tail.h"

#if ONOFF_TAIL_SOLVER

/* The squared slab lower bound of the distance from q to the zonotope of inputs level.. */
static onoff_real lower_bound_sq(const onoff_real *q, int states, int dirs_count, const onoff_real *dirs, const onoff_real *lo,
                             const onoff_real *hi, int level) {
    onoff_real bound = ONOFF_R(0.0);
    int k, c;
    for (k = 0; k < dirs_count; k++) {
        onoff_real proj = ONOFF_R(0.0), gap;
        for (c = 0; c < states; c++) proj += dirs[k * states + c] * q[c];
        gap = proj - hi[level * dirs_count + k];
        if (lo[level * dirs_count + k] - proj > gap) gap = lo[level * dirs_count + k] - proj;
        if (gap > bound) bound = gap;
    }
    return bound * bound;
}

#define ONOFF_TAIL_BLOCK 32 /* entries a bounding box covers (as _tail_exact.BLOCK) */
#define ONOFF_TAIL_WIDE (8 * ONOFF_TAIL_BLOCK) /* entries scanned one by one before boxes are tried */
#define ONOFF_TAIL_SPAN (32 * ONOFF_TAIL_BLOCK) /* entries a super-block's box covers (_tail_exact.SUPER) */

/* Squared distance from q to the bounding box of table block b: no entry of it is nearer. */
static onoff_real box_dist2(const onoff_real *bmin, const onoff_real *bmax, int states, long b, const onoff_real *q) {
    onoff_real out = ONOFF_R(0.0);
    int c;
    for (c = 0; c < states; c++) {
        onoff_real g = bmin[b * states + c] - q[c];
        if (q[c] - bmax[b * states + c] > g) g = q[c] - bmax[b * states + c];
        if (g > ONOFF_R(0.0)) out += g * g;
    }
    return out;
}

static onoff_real entry_dist2(const onoff_real *sums, int states, long j, const onoff_real *q) {
    onoff_real dist = ONOFF_R(0.0);
    int c;
    for (c = 0; c < states; c++) dist += (sums[j * states + c] - q[c]) * (sums[j * states + c] - q[c]);
    return dist;
}

/* The nearest table entry to q better than *best: its index, or -1 (see onoff_tail.h).
 * Outwards from q's place in the first coordinate, each way stopping once the first-coordinate
 * gap alone reaches the best; past ONOFF_TAIL_WIDE entries a super-block of 1024 entries or
 * a block of 32 whose bounding box is no nearer than the best is skipped whole (a thin
 * table, a target outside it). The super-blocks' boxes follow the blocks' in bmin/bmax. */
static long nearest_sum(const onoff_real *sums, const onoff_real *bmin, const onoff_real *bmax, long entries, int states,
                        const onoff_real *q, onoff_real *best) {
    long lo = 0, hi = entries, j, found = -1, supers = (entries + ONOFF_TAIL_BLOCK - 1) / ONOFF_TAIL_BLOCK;
    while (lo < hi) { /* the first entry whose first coordinate is >= q[0] */
        long mid = (lo + hi) / 2;
        if (sums[mid * states] < q[0])
            lo = mid + 1;
        else
            hi = mid;
    }
    for (j = lo; j < entries;) {
        onoff_real gap = sums[j * states] - q[0], dist;
        if (gap > ONOFF_R(0.0) && gap * gap >= *best) break;
        if (j - lo >= ONOFF_TAIL_WIDE && j % ONOFF_TAIL_SPAN == 0 &&
            box_dist2(bmin, bmax, states, supers + j / ONOFF_TAIL_SPAN, q) >= *best) {
            j += ONOFF_TAIL_SPAN;
            continue;
        }
        if (j - lo >= ONOFF_TAIL_WIDE && j % ONOFF_TAIL_BLOCK == 0 &&
            box_dist2(bmin, bmax, states, j / ONOFF_TAIL_BLOCK, q) >= *best) {
            j += ONOFF_TAIL_BLOCK;
            continue;
        }
        dist = entry_dist2(sums, states, j, q);
        if (dist < *best) {
            *best = dist;
            found = j;
        }
        j++;
    }
    for (j = lo - 1; j >= 0;) {
        onoff_real gap = q[0] - sums[j * states], dist;
        if (gap > ONOFF_R(0.0) && gap * gap >= *best) break;
        if (lo - j > ONOFF_TAIL_WIDE && j % ONOFF_TAIL_SPAN == ONOFF_TAIL_SPAN - 1 &&
            box_dist2(bmin, bmax, states, supers + j / ONOFF_TAIL_SPAN, q) >= *best) {
            j -= ONOFF_TAIL_SPAN;
            continue;
        }
        if (lo - j > ONOFF_TAIL_WIDE && j % ONOFF_TAIL_BLOCK == ONOFF_TAIL_BLOCK - 1 &&
            box_dist2(bmin, bmax, states, j / ONOFF_TAIL_BLOCK, q) >= *best) {
            j -= ONOFF_TAIL_BLOCK;
            continue;
        }
        dist = entry_dist2(sums, states, j, q);
        if (dist < *best) {
            *best = dist;
            found = j;
        }
        j--;
    }
    return found;
}

static void child(const onoff_tail_work *w, const onoff_real *G, int states, int level, int bit, onoff_real *out) {
    int c;
    for (c = 0; c < states; c++) out[c] = w->resid[level][c] - (bit ? G[level * states + c] : ONOFF_R(0.0));
}

/* ||sum_i b_i G[i] - r||^2 of the tail b (eq. 7). */
static onoff_real tail_cost(int inputs, int states, const onoff_real *G, const onoff_real *r,
                            const unsigned char *bits) {
    onoff_real cost = ONOFF_R(0.0);
    int i, s;
    for (s = 0; s < states; s++) {
        onoff_real e = -r[s];
        for (i = 0; i < inputs; i++)
            if (bits[i]) e += G[i * states + s];
        cost += e * e;
    }
    return cost;
}

/* The least bound of the nodes a stopped search left: the node it stands on (not yet
 * entered, or its second child), and the second child of each level above it untried. */
static onoff_real open_bound(const onoff_tail_work *w, int states, int dirs_count, const onoff_real *dirs,
                             const onoff_real *lo, const onoff_real *hi, int level, int head, onoff_real best) {
    onoff_real out = best;
    int l;
    for (l = level; l >= 0; l--) {
        onoff_real b;
        if (l == level && (l == head || w->tried[l] == 0)) {
            b = lower_bound_sq(w->resid[l], states, dirs_count, dirs, lo, hi, l);
        } else if (w->tried[l] == 1) {
            b = w->bound[l][!w->first[l]];
        } else {
            continue;
        }
        if (b < out) out = b;
    }
    return out;
}

onoff_real onoff_tail_solve(int inputs, int states, int dirs_count, const onoff_real *G, const onoff_real *r,
                            const onoff_real *dirs, const onoff_real *lo, const onoff_real *hi, int table_bits,
                            const onoff_real *sums, const onoff_real *bmin, const onoff_real *bmax,
                            const uint32_t *codes, unsigned long budget, onoff_tail_work *w,
                            unsigned char *best_bits) {
    onoff_real best;
    int level = 0, c, i, head = inputs - table_bits;
    long entries;
    if (inputs < 0 || inputs > ONOFF_TAIL_MAX_INPUTS || states < 1 || states > ONOFF_TAIL_MAX_STATES ||
        dirs_count < 0 || dirs_count > ONOFF_TAIL_MAX_DIRS || table_bits < 0 ||
        table_bits > ONOFF_TAIL_MAX_TABLE_BITS || head < 0)
        return ONOFF_R(-1.0);
    entries = 1L << table_bits;
    for (c = 0; c < states; c++) w->resid[0][c] = r[c];
    best = tail_cost(inputs, states, G, r, best_bits); /* the starting tail: always an answer */
    w->tried[0] = 0;
    w->nodes = 0;
    w->budget_hit = 0;
    while (level >= 0) {
        int bit;
        onoff_real b;
        if (budget > 0 && w->nodes >= budget) { /* the budget is spent: the best so far, and its bound */
            w->budget_hit = 1;
            w->lower = open_bound(w, states, dirs_count, dirs, lo, hi, level, head, best);
            return best;
        }
        w->nodes++;
        if (level == head) { /* a leaf of the head: the nearest sum of the table's inputs */
            long j = nearest_sum(sums, bmin, bmax, entries, states, w->resid[head], &best);
            if (j >= 0) {
                for (i = 0; i < head; i++) best_bits[i] = w->bits[i];
                for (i = 0; i < table_bits; i++) best_bits[head + i] = (unsigned char)((codes[j] >> i) & 1u);
            }
            level--;
            continue;
        }
        if (w->tried[level] == 0) { /* both children's bounds; the lesser first */
            for (bit = 0; bit < 2; bit++) {
                child(w, G, states, level, bit, w->resid[level + 1]);
                w->bound[level][bit] = lower_bound_sq(w->resid[level + 1], states, dirs_count, dirs, lo, hi, level + 1);
            }
            w->first[level] = w->bound[level][1] < w->bound[level][0];
        }
        if (w->tried[level] >= 2) {
            level--;
            continue;
        }
        bit = w->tried[level] == 0 ? w->first[level] : !w->first[level];
        w->tried[level]++;
        b = w->bound[level][bit];
        if (b >= best) continue;
        child(w, G, states, level, bit, w->resid[level + 1]);
        w->bits[level] = (unsigned char)bit;
        level++;
        w->tried[level] = 0;
    }
    w->lower = best;
    return best;
}
#else
typedef int onoff_tail_compiled_out; /* ISO C: a translation unit declares something */
#endif
