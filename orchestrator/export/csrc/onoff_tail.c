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

static void child(const onoff_tail_work *w, const double *G, int states, int level, int bit, double *out) {
    int c;
    for (c = 0; c < states; c++) out[c] = w->resid[level][c] - (bit ? G[level * states + c] : 0.0);
}

double onoff_tail_solve(int inputs, int states, int dirs_count, const double *G, const double *r,
                        const double *dirs, const double *lo, const double *hi, onoff_tail_work *w,
                        unsigned char *best_bits) {
    double best = DBL_MAX;
    int level = 0, c, i;
    if (inputs < 0 || inputs > ONOFF_TAIL_MAX_INPUTS || states < 1 || states > ONOFF_TAIL_MAX_STATES ||
        dirs_count < 0 || dirs_count > ONOFF_TAIL_MAX_DIRS)
        return -1.0;
    for (c = 0; c < states; c++) w->resid[0][c] = r[c];
    for (i = 0; i < inputs; i++) best_bits[i] = 0;
    w->tried[0] = 0;
    w->nodes = 0;
    while (level >= 0) {
        int bit;
        double b;
        w->nodes++;
        if (level == inputs) { /* a leaf: a whole tail */
            double cost = 0.0;
            for (c = 0; c < states; c++) cost += w->resid[inputs][c] * w->resid[inputs][c];
            if (cost < best) {
                best = cost;
                for (i = 0; i < inputs; i++) best_bits[i] = w->bits[i];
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
