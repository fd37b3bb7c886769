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
 * The search starts from the caller's tail (always a valid answer) and may be bounded: after
 * `budget` head nodes (0: no bound) it stops with the best tail found so far, sets
 * `budget_hit` and `lower`, the least bound of the nodes it left (no tail is better), so
 * that the cost returned is within cost - lower of the optimum.
 *
 * All state lives in the caller's onoff_tail_work; its size is a compile-time constant. The
 * number type onoff_real and the sizes come from the export's onoff_config.h. */
#ifndef ONOFF_TAIL_H
#define ONOFF_TAIL_H

#include <stdint.h>

/* An export's sizes and number type (onoff_config.h) hold for every file of it, this one's
 * struct included; the solver built alone (checks, benchmarks) is given a config of its own. */
#include "onoff_config.h"

/* ONOFF_TAIL_SOLVER 0 (an export whose updates all read stored tails, --lut) compiles the
 * solver out: onoff_tail_solve is not defined, so it takes no ROM. */
#ifndef ONOFF_TAIL_SOLVER
#define ONOFF_TAIL_SOLVER 1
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
    onoff_real resid[ONOFF_TAIL_MAX_INPUTS + 1][ONOFF_TAIL_MAX_STATES]; /* residual after the fixed inputs */
    onoff_real bound[ONOFF_TAIL_MAX_INPUTS][2];                        /* each child's lower bound */
    unsigned char tried[ONOFF_TAIL_MAX_INPUTS + 1];                    /* children tried at each level */
    unsigned char first[ONOFF_TAIL_MAX_INPUTS];                        /* the child tried first (least bound) */
    unsigned char bits[ONOFF_TAIL_MAX_INPUTS];                         /* the inputs on the current path */
    unsigned long nodes;                                                /* nodes visited by the last solve */
    int budget_hit;                                                     /* the last solve stopped at its budget */
    onoff_real lower;                                                   /* then the least bound it left, else its cost */
} onoff_tail_work;

/* G: inputs x states (row-major); r: states; dirs: dirs_count x states; lo, hi:
 * (inputs + 1) x dirs_count, the support of the zonotope of inputs l.. along each direction;
 * sums: 2^table_bits x states, the subset sums of the last table_bits rows of G sorted by
 * their first coordinate; bmin, bmax: the bounding box of each block of 32 of them, then of
 * each super-block of 1024 (the last of each padded), (ceil(2^table_bits / 32) +
 * ceil(2^table_bits / 1024)) x states; codes: the sums' subsets (bit p: row
 * inputs - table_bits + p).
 * best_bits holds the starting tail (inputs values 0/1); the best tail found is written over
 * it and its cost returned (the optimum unless w->budget_hit); -1 if the sizes exceed the
 * compile-time maxima (best_bits is then unchanged). */
#if ONOFF_TAIL_SOLVER
onoff_real onoff_tail_solve(int inputs, int states, int dirs_count, const onoff_real *G, const onoff_real *r,
                            const onoff_real *dirs, const onoff_real *lo, const onoff_real *hi, int table_bits,
                            const onoff_real *sums, const onoff_real *bmin, const onoff_real *bmax,
                            const uint32_t *codes, unsigned long budget, onoff_tail_work *w,
                            unsigned char *best_bits);
#endif

#endif
