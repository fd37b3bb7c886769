/* The planned ON-OFF controller of Edamana & Oldham for a microcontroller: C99, no heap, no
 * I/O, no global state, no libm.
 *
 * Once per control period k = 0 .. N-1 the firmware calls
 *     status = onoff_step(&ctl, k, have_measurement, y, &bit);
 * and applies the input level of `bit` (0: OFF, 1: ON) over the period; `bit` is written on
 * every call, 0 (OFF) whenever the status is not ONOFF_OK. The step
 *   - checks the measurement: a y whose innovation y - C xhat is not finite or lies beyond
 *     the plan's gate (gate_limit: a number of standard deviations of its predicted spread
 *     sqrt(C P(k/k-1) C' + R)) is rejected, counted in `rejected` and treated as a missed
 *     measurement: never corrected with, never planned on;
 *   - corrects the estimate with an accepted y at the plan's measurement times, eq. (4):
 *         xhat <- xhat + K_k (y - C xhat)
 *     with the gain K_k precomputed for the schedule (the covariances do not depend on the
 *     measurements, eqs. 20-21; the plan holds them too). A missed or rejected measurement
 *     leaves the estimate uncorrected; the later gains stay the schedule's;
 *   - at the plan's update times re-plans the rest of the horizon, the binary tail of
 *     eq. (7): the solver of onoff_tail.h on the plan's tables (at most ONOFF_NODE_BUDGET
 *     head nodes, 0: no bound, starting from the tail planned so far: the best found is
 *     applied, `budget_hit` and `tail_gap` say whether it stopped early and how far from
 *     its bound), or, in lookup-table mode, the stored tail of least predicted cost (or the
 *     one the measured value's interval selects: the paper's table of Section V-B4);
 *   - where the plan has an interim decision (two measurements, one update), sets the inputs
 *     between them from the first measurement's innovation y - C xhat: the interval of the
 *     plan's edges it falls in selects the stored inputs (onoff_cosim.controller.interim);
 *   - predicts the estimate with the applied input, eqs. (3)/(5):
 *         xhat <- A xhat + B u + offset.
 * A scheduled measurement the firmware could not take (have_measurement = 0) counts in
 * `missed`; a measurement at a step the plan does not measure is ignored (the plan holds no
 * gain for it). A step that fails changes nothing: the same call may be made again. After a
 * control period the firmware could not serve, onoff_resync(&ctl, k) predicts the skipped
 * steps with their planned inputs, and step k follows.
 *
 * The sizes (ONOFF_HORIZON, ONOFF_STATES, ONOFF_OUTPUTS and the tail solver's maxima), the
 * number type onoff_real (ONOFF_PRECISION_SINGLE: float, ONOFF_PRECISION_DOUBLE) and the
 * node budget come from onoff_config.h, which the export writes for its plan:
 * sizeof(onoff_controller) is then a compile-time constant, the controller's whole RAM. */
#ifndef ONOFF_CONTROLLER_H
#define ONOFF_CONTROLLER_H

#include <stdint.h>

#include "onoff_config.h"
#include "onoff_tail.h"

#define ONOFF_SOLVE 0         /* the update solves its tail (onoff_tail_solve) */
#define ONOFF_LEAST_COST 1    /* the stored tail of least predicted cost for the estimate */
#define ONOFF_INTERVAL 2      /* the stored tail of the last measured value's interval */

#define ONOFF_OK 0
#define ONOFF_ERR_STEP (-1)    /* k is not the next step of the horizon (onoff_resync: before it) */
#define ONOFF_ERR_PLAN (-2)    /* no plan, or one that exceeds the compile-time sizes */
#define ONOFF_ERR_HORIZON (-3) /* k >= N: past the plan's horizon */
#define ONOFF_ERR_NULL (-4)    /* a NULL controller, plan, bit, or y with a measurement flagged */

/* One update time of the plan and what it re-plans with. */
typedef struct {
    int step;              /* the update time Tu */
    int inputs;            /* N - Tu, the tail's length */
    int mode;              /* ONOFF_SOLVE, ONOFF_LEAST_COST or ONOFF_INTERVAL */
    const onoff_real *M;   /* states x states: the (rotated) weighted target r = M xhat + c */
    const onoff_real *c;   /* states */
    /* ONOFF_SOLVE: the tables of onoff_tail_solve (its G, dirs, lo, hi and table) */
    const onoff_real *G;   /* inputs x states, the weighted input columns */
    int dirs_count;
    const onoff_real *dirs, *lo, *hi;
    int table_bits;
    const onoff_real *sums, *bmin, *bmax;
    const uint32_t *codes;
    /* lookup-table modes: stored tails, bit i the input at Tu + i */
    int stored;
    const uint64_t *tails;
    int intervals;                     /* ONOFF_INTERVAL: interval j of y selects tails[interval_tail[j]] */
    const onoff_real *breakpoints;     /* intervals - 1, ascending: j is the first with y < breakpoints[j] */
    const uint16_t *interval_tail;
} onoff_update;

/* The plan: the design model, the schedule and the data precomputed for it (const: ROM). */
typedef struct {
    int horizon, states, outputs;
    const onoff_real *A;         /* states x states */
    const onoff_real *B;         /* states: the input column per unit of the command (volt, watt, ...) */
    const onoff_real *offset;    /* states: the affine term of the model */
    const onoff_real *C;         /* outputs x states */
    onoff_real levels[2];        /* OFF, ON levels, in the command's unit */
    const onoff_real *x0;        /* states: the initial estimate */
    const unsigned char *nominal;          /* horizon: the open-loop binary sequence */
    const signed char *measurement_index;  /* horizon: j if step k is measurement j, else -1 */
    const onoff_real *gains;               /* measurements x states x outputs: K of each */
    const onoff_real *gate_limit;          /* measurements x outputs: the largest |innovation| accepted */
    const onoff_real *covariance;          /* horizon x states x states: P(k/k), after step k's correction */
    int updates;
    const onoff_update *update;
    /* The interim decision (none: interim_intervals = 0): the inputs interim_first ..
     * interim_first + interim_inputs - 1, chosen by the innovation of measurement
     * interim_measurement (an index of measurement_index): interval j, the first with
     * innovation < interim_edges[j] (intervals - 1 edges, ascending), applies
     * interim_choices[j * interim_inputs ..]. */
    int interim_measurement, interim_first, interim_inputs, interim_intervals;
    const onoff_real *interim_edges;
    const unsigned char *interim_choices;
    const onoff_real *output_offset; /* outputs: d_y of y = C x + d_y + v (NULL: zero) */
} onoff_plan;

/* The controller's state: all of its RAM. */
typedef struct {
    const onoff_plan *plan;                 /* NULL until onoff_init succeeds */
    int k;                                  /* the next step */
    onoff_real x[ONOFF_STATES];             /* the estimate before step k's correction */
    onoff_real xpost[ONOFF_STATES];         /* the estimate after the last step's correction */
    unsigned char bits[ONOFF_HORIZON];      /* the planned inputs */
    onoff_real last_y;                      /* the first output of the last accepted measurement */
    int have_y;
    onoff_real innovation;                  /* the interim decision's innovation, once measured */
    int have_innovation;
    /* the last step's results */
    int corrected;                          /* it corrected the estimate with an accepted y */
    int updated;                            /* it updated the tail */
    onoff_real tail_cost;                   /* the predicted cost of the last update's tail, eq. (7) */
    unsigned long nodes;                    /* head nodes the last tail solve visited */
    int budget_hit;                         /* the last solve stopped at ONOFF_NODE_BUDGET nodes */
    onoff_real tail_gap;                    /* then its cost less its lower bound (else 0) */
    /* counts over the run */
    int missed;                             /* scheduled measurements not given (or skipped by a resync) */
    int rejected;                           /* measurements given but not finite or beyond the gate */
    onoff_tail_work work;
} onoff_controller;

/* Starts a run at the plan's initial estimate with its nominal sequence: ONOFF_OK,
 * ONOFF_ERR_NULL, or ONOFF_ERR_PLAN if the plan exceeds the compile-time sizes (the
 * controller then refuses every step until an init succeeds). */
int onoff_init(onoff_controller *ctl, const onoff_plan *plan);

/* Step k (0, 1, ... in order; y: `outputs` values, read only when have_measurement): ONOFF_OK
 * or a negative status; *bit is always written: the input (0 or 1) to apply over the period,
 * 0 (OFF) on any error. A failed step leaves the controller as it was. */
int onoff_step(onoff_controller *ctl, int k, int have_measurement, const onoff_real *y, unsigned char *bit);

/* A missed control period: predicts steps ctl->k .. k-1 with their planned inputs (their
 * measurements count as missed, their updates are not made), then step k may follow.
 * ONOFF_OK, ONOFF_ERR_NULL, ONOFF_ERR_PLAN, ONOFF_ERR_STEP (k before the next step) or
 * ONOFF_ERR_HORIZON (k > N); a failed resync changes nothing. */
int onoff_resync(onoff_controller *ctl, int k);

#endif
