/* See onoff_controller.h: the planned controller, one call per control period. */
#include "onoff_controller.h"

#include <float.h>

int onoff_init(onoff_controller *ctl, const onoff_plan *plan) {
    int i;
    if (plan->horizon < 1 || plan->horizon > ONOFF_HORIZON || plan->states < 1 || plan->states > ONOFF_STATES ||
        plan->outputs < 0 || plan->outputs > ONOFF_OUTPUTS)
        return ONOFF_ERR_PLAN;
    ctl->plan = plan;
    ctl->k = 0;
    for (i = 0; i < plan->states; i++) ctl->x[i] = ctl->xpost[i] = plan->x0[i];
    for (i = 0; i < plan->horizon; i++) ctl->bits[i] = plan->nominal[i];
    ctl->last_y = 0.0;
    ctl->have_y = 0;
    ctl->updated = 0;
    ctl->tail_cost = 0.0;
    ctl->nodes = 0;
    ctl->missed = 0;
    ctl->innovation = 0.0;
    ctl->have_innovation = 0;
    return 0;
}

/* xhat <- xhat + K (y - C xhat), eq. (4); returns the first output's innovation. */
static double correct(onoff_controller *ctl, int j, const double *y) {
    const onoff_plan *p = ctl->plan;
    const double *K = p->gains + (long)j * p->states * p->outputs;
    double innovation[ONOFF_OUTPUTS] = {0.0};
    int i, o;
    for (o = 0; o < p->outputs; o++) {
        double Cx = 0.0;
        for (i = 0; i < p->states; i++) Cx += p->C[o * p->states + i] * ctl->x[i];
        innovation[o] = y[o] - Cx;
    }
    for (i = 0; i < p->states; i++)
        for (o = 0; o < p->outputs; o++) ctl->x[i] += K[i * p->outputs + o] * innovation[o];
    return innovation[0];
}

/* The interim decision: the inputs its innovation's interval stores. */
static void interim(onoff_controller *ctl) {
    const onoff_plan *p = ctl->plan;
    int j, i;
    for (j = 0; j < p->interim_intervals - 1 && !(ctl->innovation < p->interim_edges[j]); j++) {
    }
    for (i = 0; i < p->interim_inputs; i++)
        ctl->bits[p->interim_first + i] = p->interim_choices[j * p->interim_inputs + i];
}

/* The weighted target r = M xhat + c of the tail from the update (in the tables' axes). */
static void target(const onoff_controller *ctl, const onoff_update *u, double *r) {
    int i, s, n = ctl->plan->states;
    for (i = 0; i < n; i++) {
        r[i] = u->c[i];
        for (s = 0; s < n; s++) r[i] += u->M[i * n + s] * ctl->x[s];
    }
}

/* ||sum_i b_i G[i] - r||^2 of the stored tail b, eq. (7). */
static double tail_cost(const onoff_update *u, int states, uint64_t tail, const double *r) {
    double cost = 0.0;
    int i, s;
    for (s = 0; s < states; s++) {
        double e = -r[s];
        for (i = 0; i < u->inputs; i++)
            if ((tail >> i) & 1u) e += u->G[i * states + s];
        cost += e * e;
    }
    return cost;
}

/* The stored tail for the estimate: of least predicted cost, or the one of y's interval. */
static int stored_tail(const onoff_controller *ctl, const onoff_update *u, const double *r, double *cost) {
    int best = 0, j;
    if (u->mode == ONOFF_INTERVAL && ctl->have_y) {
        for (j = 0; j < u->intervals - 1 && !(ctl->last_y < u->breakpoints[j]); j++) {
        }
        best = u->interval_tail[j];
        *cost = tail_cost(u, ctl->plan->states, u->tails[best], r);
        return best;
    }
    *cost = DBL_MAX;
    for (j = 0; j < u->stored; j++) {
        double c = tail_cost(u, ctl->plan->states, u->tails[j], r);
        if (c < *cost) *cost = c, best = j;
    }
    return best;
}

/* Re-plans the tail from the update's step (eq. 7); 0, or ONOFF_ERR_PLAN. */
static int update(onoff_controller *ctl, const onoff_update *u) {
    double r[ONOFF_STATES];
    int i, n = ctl->plan->states;
    target(ctl, u, r);
    if (u->mode == ONOFF_SOLVE) {
        double cost = onoff_tail_solve(u->inputs, n, u->dirs_count, u->G, r, u->dirs, u->lo, u->hi, u->table_bits,
                                       u->sums, u->bmin, u->bmax, u->codes, &ctl->work, ctl->bits + u->step);
        if (cost < 0.0) return ONOFF_ERR_PLAN;
        ctl->tail_cost = cost;
        ctl->nodes = ctl->work.nodes;
    } else {
        int s = stored_tail(ctl, u, r, &ctl->tail_cost);
        for (i = 0; i < u->inputs; i++) ctl->bits[u->step + i] = (unsigned char)((u->tails[s] >> i) & 1u);
    }
    return 0;
}

/* xhat <- A xhat + B u + offset, eqs. (3)/(5). */
static void predict(onoff_controller *ctl, double level) {
    const onoff_plan *p = ctl->plan;
    double next[ONOFF_STATES];
    int i, s;
    for (i = 0; i < p->states; i++) {
        next[i] = p->offset[i] + p->B[i] * level;
        for (s = 0; s < p->states; s++) next[i] += p->A[i * p->states + s] * ctl->x[s];
    }
    for (i = 0; i < p->states; i++) ctl->x[i] = next[i];
}

int onoff_step(onoff_controller *ctl, int k, int have_measurement, const double *y) {
    const onoff_plan *p = ctl->plan;
    int j, i, bit;
    if (k != ctl->k || k < 0 || k >= p->horizon) return ONOFF_ERR_STEP;
    j = p->measurement_index[k];
    if (j >= 0 && have_measurement) {
        double nu = correct(ctl, j, y);
        ctl->last_y = y[0];
        ctl->have_y = 1;
        if (p->interim_intervals > 0 && j == p->interim_measurement) ctl->innovation = nu, ctl->have_innovation = 1;
    } else if (j >= 0) {
        ctl->missed++;
    }
    if (p->interim_intervals > 0 && k == p->interim_first && ctl->have_innovation) interim(ctl);
    ctl->updated = 0;
    for (i = 0; i < p->updates; i++)
        if (p->update[i].step == k) {
            int status = update(ctl, &p->update[i]);
            if (status < 0) return status;
            ctl->updated = 1;
        }
    for (i = 0; i < p->states; i++) ctl->xpost[i] = ctl->x[i];
    bit = ctl->bits[k];
    predict(ctl, p->levels[bit]);
    ctl->k = k + 1;
    return bit;
}
