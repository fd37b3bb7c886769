/* The exact binary tail of Edamana & Oldham, eq. (7), for a microcontroller: C99, no heap,
 * no I/O, no global state.
 *
 * With the weighted input columns G (one row per tail input, `states` entries each) and the
 * weighted target r of an estimate, the tail b in {0,1}^inputs minimising
 *     || sum_i b_i G[i] - r ||^2
 * is found by meet in the middle: depth-first branch and bound over the first
 * inputs - table_bits inputs in time order, and at each leaf of that head the nearest of the
 * 2^table_bits subset sums of the last inputs (a table sorted by its first coordinate, scanned
 * outwards from the residual's place until the first-coordinate gap alone reaches the best).
 * A head node is pruned when the squared distance from its residual to the zonotope of the
 * inputs still free, bounded below along `dirs_count` directions (the slab bound: lo/hi, one
 * row per level, precomputed by the export), reaches the best tail found. Nothing that could
 * be better is skipped, so the tail returned is optimal (ties aside: the first found is kept).
 *
 * All state lives in the caller's onoff_tail_work; its size is a compile-time constant. */
#ifndef ONOFF_TAIL_H
#define ONOFF_TAIL_H

#include <stdint.h>

/* An export's sizes (onoff_config.h) hold for every file of it, this one's struct included;
 * the solver built alone (checks, benchmarks) defines ONOFF_TAIL_STANDALONE instead. */
#ifndef ONOFF_TAIL_STANDALONE
#include "onoff_config.h"
#endif

#ifndef ONOFF_TAIL_MAX_INPUTS
#define ONOFF_TAIL_MAX_INPUTS 64
#endif
#ifndef ONOFF_TAIL_MAX_STATES
#define ONOFF_TAIL_MAX_STATES 8
#endif
#ifndef ONOFF_TAIL_MAX_DIRS
#define ONOFF_TAIL_MAX_DIRS 128
#endif
#ifndef ONOFF_TAIL_MAX_TABLE_BITS
#define ONOFF_TAIL_MAX_TABLE_BITS 12 /* at most 31: a subset's code is a uint32_t */
#endif

typedef struct {
    double resid[ONOFF_TAIL_MAX_INPUTS + 1][ONOFF_TAIL_MAX_STATES]; /* residual after the fixed inputs */
    double bound[ONOFF_TAIL_MAX_INPUTS][2];                        /* each child's lower bound */
    unsigned char tried[ONOFF_TAIL_MAX_INPUTS + 1];                /* children tried at each level */
    unsigned char first[ONOFF_TAIL_MAX_INPUTS];                    /* the child tried first (least bound) */
    unsigned char bits[ONOFF_TAIL_MAX_INPUTS];                     /* the inputs on the current path */
    unsigned long nodes;                                            /* nodes visited by the last solve */
} onoff_tail_work;

/* G: inputs x states (row-major); r: states; dirs: dirs_count x states; lo, hi:
 * (inputs + 1) x dirs_count, the support of the zonotope of inputs l.. along each direction;
 * sums: 2^table_bits x states, the subset sums of the last table_bits rows of G sorted by
 * their first coordinate; bmin, bmax: the bounding box of each block of 32 of them, then of
 * each super-block of 1024 (the last of each padded), (ceil(2^table_bits / 32) +
 * ceil(2^table_bits / 1024)) x states; codes: the sums' subsets (bit p: row
 * inputs - table_bits + p).
 * Writes the optimal tail to best_bits and returns its cost; -1 if the sizes exceed the
 * compile-time maxima. */
double onoff_tail_solve(int inputs, int states, int dirs_count, const double *G, const double *r,
                        const double *dirs, const double *lo, const double *hi, int table_bits,
                        const double *sums, const double *bmin, const double *bmax, const uint32_t *codes,
                        onoff_tail_work *w, unsigned char *best_bits);

#endif
