/* See onoff_tail.h: the exact binary tail, eq. (7), by branch and bound with slab bounds. */
#include "onoff_tail.h"

#include <float.h>

/* The squared slab lower bound of the distance from q to the zonotope of inputs level.. */
static double lower_bound_sq(const double *q, int states, int dirs_count, const double *dirs, const double *lo,
                             const double *hi, int level) {
    double bound = 0.0;
    int k, c;
    for (k = 0; k < dirs_count; k++) {
        double proj = 0.0, gap;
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
static double box_dist2(const double *bmin, const double *bmax, int states, long b, const double *q) {
    double out = 0.0;
    int c;
    for (c = 0; c < states; c++) {
        double g = bmin[b * states + c] - q[c];
        if (q[c] - bmax[b * states + c] > g) g = q[c] - bmax[b * states + c];
        if (g > 0.0) out += g * g;
    }
    return out;
}

static double entry_dist2(const double *sums, int states, long j, const double *q) {
    double dist = 0.0;
    int c;
    for (c = 0; c < states; c++) dist += (sums[j * states + c] - q[c]) * (sums[j * states + c] - q[c]);
    return dist;
}

/* The nearest table entry to q better than *best: its index, or -1 (see onoff_tail.h).
 * Outwards from q's place in the first coordinate, each way stopping once the first-coordinate
 * gap alone reaches the best; past ONOFF_TAIL_WIDE entries a super-block of 1024 entries or
 * a block of 32 whose bounding box is no nearer than the best is skipped whole (a thin
 * table, a target outside it). The super-blocks' boxes follow the blocks' in bmin/bmax. */
static long nearest_sum(const double *sums, const double *bmin, const double *bmax, long entries, int states,
                        const double *q, double *best) {
    long lo = 0, hi = entries, j, found = -1, supers = (entries + ONOFF_TAIL_BLOCK - 1) / ONOFF_TAIL_BLOCK;
    while (lo < hi) { /* the first entry whose first coordinate is >= q[0] */
        long mid = (lo + hi) / 2;
        if (sums[mid * states] < q[0])
            lo = mid + 1;
        else
            hi = mid;
    }
    for (j = lo; j < entries;) {
        double gap = sums[j * states] - q[0], dist;
        if (gap > 0.0 && gap * gap >= *best) break;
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
        if (dist < *best) *best = dist, found = j;
        j++;
    }
    for (j = lo - 1; j >= 0;) {
        double gap = q[0] - sums[j * states], dist;
        if (gap > 0.0 && gap * gap >= *best) break;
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
        if (dist < *best) *best = dist, found = j;
        j--;
    }
    return found;
}

static void child(const onoff_tail_work *w, const double *G, int states, int level, int bit, double *out) {
    int c;
    for (c = 0; c < states; c++) out[c] = w->resid[level][c] - (bit ? G[level * states + c] : 0.0);
}

double onoff_tail_solve(int inputs, int states, int dirs_count, const double *G, const double *r,
                        const double *dirs, const double *lo, const double *hi, int table_bits,
                        const double *sums, const double *bmin, const double *bmax, const uint32_t *codes,
                        onoff_tail_work *w, unsigned char *best_bits) {
    double best = DBL_MAX;
    int level = 0, c, i, head = inputs - table_bits;
    long entries = 1L << table_bits;
    if (inputs < 0 || inputs > ONOFF_TAIL_MAX_INPUTS || states < 1 || states > ONOFF_TAIL_MAX_STATES ||
        dirs_count < 0 || dirs_count > ONOFF_TAIL_MAX_DIRS || table_bits < 0 ||
        table_bits > ONOFF_TAIL_MAX_TABLE_BITS || head < 0)
        return -1.0;
    for (c = 0; c < states; c++) w->resid[0][c] = r[c];
    for (i = 0; i < inputs; i++) best_bits[i] = 0;
    w->tried[0] = 0;
    w->nodes = 0;
    while (level >= 0) {
        int bit;
        double b;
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
    return best;
}
