/* The planned ON-OFF controller of Edamana & Oldham for a microcontroller: C99, no heap, no
 * I/O, no global state, no libm.
 *
 * Once per control period k = 0 .. N-1 the firmware calls
 *     bit = onoff_step(&ctl, k, have_measurement, y);
 * and applies the input level of `bit` (0: OFF, 1: ON) over the period. The step
 *   - corrects the estimate with y at the plan's measurement times, eq. (4):
 *         xhat <- xhat + K_k (y - C xhat)
 *     with the gain K_k precomputed for the schedule (the covariances do not depend on the
 *     measurements, eqs. 20-21; the plan holds them too, `onoff_covariance`);
 *   - at the plan's update times re-plans the rest of the horizon, the binary tail of
 *     eq. (7): the exact solver of onoff_tail.h on the plan's tables, or, in lookup-table
 *     mode, the stored tail of least predicted cost (or the one the measured value's interval
 *     selects: the paper's table of Section V-B4);
 *   - where the plan has an interim decision (two measurements, one update), sets the inputs
 *     between them from the first measurement's innovation y - C xhat: the interval of the
 *     plan's edges it falls in selects the stored inputs (onoff_cosim.controller.interim);
 *   - predicts the estimate with the applied input, eqs. (3)/(5):
 *         xhat <- A xhat + B u + offset.
 * A scheduled measurement the firmware could not take (have_measurement = 0) leaves the
 * estimate uncorrected (counted in `missed`); a measurement at a step the plan does not
 * measure is ignored (the plan holds no gain for it).
 *
 * The sizes (ONOFF_HORIZON, ONOFF_STATES, ONOFF_OUTPUTS and the tail solver's maxima) come
 * from onoff_config.h, which the export writes for its plan: sizeof(onoff_controller) is then
 * a compile-time constant, the controller's whole RAM. */
#ifndef ONOFF_CONTROLLER_H
#define ONOFF_CONTROLLER_H

#include <stdint.h>

#include "onoff_config.h"
#include "onoff_tail.h"

#define ONOFF_SOLVE 0         /* the update solves its tail exactly (onoff_tail_solve) */
#define ONOFF_LEAST_COST 1    /* the stored tail of least predicted cost for the estimate */
#define ONOFF_INTERVAL 2      /* the stored tail of the last measured value's interval */

#define ONOFF_ERR_STEP (-1)   /* k is not the next step of the horizon */
#define ONOFF_ERR_PLAN (-2)   /* the plan exceeds the compile-time sizes */

/* One update time of the plan and what it re-plans with. */
typedef struct {
    int step;              /* the update time Tu */
    int inputs;            /* N - Tu, the tail's length */
    int mode;              /* ONOFF_SOLVE, ONOFF_LEAST_COST or ONOFF_INTERVAL */
    const double *M;       /* states x states: the (rotated) weighted target r = M xhat + c */
    const double *c;       /* states */
    /* ONOFF_SOLVE: the tables of onoff_tail_solve (its G, dirs, lo, hi and table) */
    const double *G;       /* inputs x states, the weighted input columns */
    int dirs_count;
    const double *dirs, *lo, *hi;
    int table_bits;
    const double *sums, *bmin, *bmax;
    const uint32_t *codes;
    /* lookup-table modes: stored tails, bit i the input at Tu + i */
    int stored;
    const uint64_t *tails;
    int intervals;                 /* ONOFF_INTERVAL: interval j of y selects tails[interval_tail[j]] */
    const double *breakpoints;     /* intervals - 1, ascending: j is the first with y < breakpoints[j] */
    const uint16_t *interval_tail;
} onoff_update;

/* The plan: the design model, the schedule and the data precomputed for it (const: ROM). */
typedef struct {
    int horizon, states, outputs;
    const double *A;             /* states x states */
    const double *B;             /* states: the input column per volt */
    const double *offset;        /* states: the affine term of the model */
    const double *C;             /* outputs x states */
    double levels[2];            /* OFF, ON volts */
    const double *x0;            /* states: the initial estimate */
    const unsigned char *nominal;          /* horizon: the open-loop binary sequence */
    const signed char *measurement_index;  /* horizon: j if step k is measurement j, else -1 */
    const double *gains;                   /* measurements x states x outputs: K of each */
    const double *covariance;              /* horizon x states x states: P(k/k), after step k's correction */
    int updates;
    const onoff_update *update;
    /* The interim decision (none: interim_intervals = 0): the inputs interim_first ..
     * interim_first + interim_inputs - 1, chosen by the innovation of measurement
     * interim_measurement (an index of measurement_index): interval j, the first with
     * innovation < interim_edges[j] (intervals - 1 edges, ascending), applies
     * interim_choices[j * interim_inputs ..]. */
    int interim_measurement, interim_first, interim_inputs, interim_intervals;
    const double *interim_edges;
    const unsigned char *interim_choices;
} onoff_plan;

/* The controller's state: all of its RAM. */
typedef struct {
    const onoff_plan *plan;
    int k;                              /* the next step */
    double x[ONOFF_STATES];             /* the estimate before step k's correction */
    double xpost[ONOFF_STATES];         /* the estimate after the last step's correction */
    unsigned char bits[ONOFF_HORIZON];  /* the planned inputs */
    double last_y;                      /* the first output of the last measurement */
    int have_y;
    int updated;                        /* whether the last step updated the tail */
    double tail_cost;                   /* the predicted cost of the last update's tail, eq. (7) */
    unsigned long nodes;                /* head nodes the last exact tail solve visited */
    int missed;                         /* scheduled measurements not given */
    double innovation;                  /* the interim decision's innovation, once measured */
    int have_innovation;
    onoff_tail_work work;
} onoff_controller;

/* Starts a run at the plan's initial estimate with its nominal sequence: 0, or
 * ONOFF_ERR_PLAN if the plan exceeds the compile-time sizes. */
int onoff_init(onoff_controller *ctl, const onoff_plan *plan);

/* Step k (0, 1, ... in order; y: `outputs` values, read only when have_measurement): the bit
 * (0 or 1) to apply over the period, or ONOFF_ERR_STEP / ONOFF_ERR_PLAN. */
int onoff_step(onoff_controller *ctl, int k, int have_measurement, const double *y);

#endif
