/* See onoff_controller.h: the planned controller, one call per control period. */
#include "onoff_controller.h"

/* Whether the plan fits the compile-time sizes, each update's tables included, and holds
 * the arrays its steps read. */
static int plan_fits(const onoff_plan *p) {
    int i;
    if (p->horizon < 1 || p->horizon > ONOFF_HORIZON || p->states < 1 || p->states > ONOFF_STATES ||
        p->outputs < 0 || p->outputs > ONOFF_OUTPUTS || p->updates < 0 || (p->updates > 0 && !p->update))
        return 0;
    if (!p->A || !p->B || !p->offset || !p->x0 || !p->nominal || !p->measurement_index) return 0;
    for (i = 0; i < p->horizon; i++)
        if (p->measurement_index[i] >= 0 && p->outputs > 0 && (!p->C || !p->gains || !p->gate_limit)) return 0;
    if (p->interim_intervals > 0 &&
        (!p->interim_choices || (p->interim_intervals > 1 && !p->interim_edges) || p->interim_first < 0 ||
         p->interim_inputs < 0 || p->interim_first + p->interim_inputs > p->horizon))
        return 0;
    for (i = 0; i < p->updates; i++) {
        const onoff_update *u = &p->update[i];
        if (u->step < 0 || u->step >= p->horizon || u->inputs != p->horizon - u->step) return 0;
        if (u->mode == ONOFF_SOLVE &&
            (u->inputs > ONOFF_TAIL_MAX_INPUTS || p->states > ONOFF_TAIL_MAX_STATES || u->dirs_count < 0 ||
             u->dirs_count > ONOFF_TAIL_MAX_DIRS || u->table_bits < 0 || u->table_bits > ONOFF_TAIL_MAX_TABLE_BITS ||
             u->table_bits > u->inputs))
            return 0;
#if !ONOFF_TAIL_SOLVER
        if (u->mode == ONOFF_SOLVE) return 0; /* the solver was compiled out (onoff_config.h) */
#endif
        if (u->mode != ONOFF_SOLVE && (u->inputs > 64 || u->stored < 1)) return 0;
        if (u->mode == ONOFF_INTERVAL && u->intervals < 1) return 0;
    }
    return 1;
}

int onoff_init(onoff_controller *ctl, const onoff_plan *plan) {
    int i;
    if (!ctl) return ONOFF_ERR_NULL;
    ctl->plan = 0; /* refuses every step until an init succeeds */
    if (!plan) return ONOFF_ERR_NULL;
    if (!plan_fits(plan)) return ONOFF_ERR_PLAN;
    ctl->k = 0;
    for (i = 0; i < plan->states; i++) ctl->x[i] = ctl->xpost[i] = plan->x0[i];
    for (i = 0; i < plan->horizon; i++) ctl->bits[i] = plan->nominal[i];
    ctl->last_y = ONOFF_R(0.0);
    ctl->have_y = 0;
    ctl->innovation = ONOFF_R(0.0);
    ctl->have_innovation = 0;
    ctl->corrected = 0;
    ctl->updated = 0;
    ctl->tail_cost = ONOFF_R(0.0);
    ctl->nodes = 0;
    ctl->budget_hit = 0;
    ctl->tail_gap = ONOFF_R(0.0);
    ctl->missed = 0;
    ctl->rejected = 0;
    ctl->plan = plan;
    return ONOFF_OK;
}

/* The innovations y - C xhat - d_y of measurement j (d_y the output offset); whether each is finite and within the gate
 * (a NaN or an infinity fails the comparisons, so it is rejected too). */
static int innovations(const onoff_controller *ctl, int j, const onoff_real *y, onoff_real *nu) {
    const onoff_plan *p = ctl->plan;
    int i, o, ok = 1;
    for (o = 0; o < p->outputs; o++) {
        onoff_real Cx = p->output_offset ? p->output_offset[o] : ONOFF_R(0.0), limit = p->gate_limit[j * p->outputs + o];
        for (i = 0; i < p->states; i++) Cx += p->C[o * p->states + i] * ctl->x[i];
        nu[o] = y[o] - Cx;
        if (!(nu[o] <= limit && nu[o] >= -limit)) ok = 0;
    }
    return ok;
}

/* xhat <- xhat + K nu, eq. (4). */
static void correct(onoff_controller *ctl, int j, const onoff_real *nu) {
    const onoff_plan *p = ctl->plan;
    const onoff_real *K = p->gains + (long)j * p->states * p->outputs;
    int i, o;
    for (i = 0; i < p->states; i++)
        for (o = 0; o < p->outputs; o++) ctl->x[i] += K[i * p->outputs + o] * nu[o];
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
static void target(const onoff_controller *ctl, const onoff_update *u, onoff_real *r) {
    int i, s, n = ctl->plan->states;
    for (i = 0; i < n; i++) {
        r[i] = u->c[i];
        for (s = 0; s < n; s++) r[i] += u->M[i * n + s] * ctl->x[s];
    }
}

/* ||sum_i b_i G[i] - r||^2 of the stored tail b, eq. (7). Each state's sum runs over the
 * tail's inputs in time order, as a loop over states outside would; the inputs are read from
 * two 32-bit words, a shift of one bit each (a 64-bit shift by i is many instructions on a
 * 32-bit core), and only those set add their column. */
static onoff_real stored_cost(const onoff_update *u, int states, uint64_t tail, const onoff_real *r) {
    onoff_real e[ONOFF_STATES], cost = ONOFF_R(0.0);
    int i, s, half;
    for (s = 0; s < states; s++) e[s] = -r[s];
    for (half = 0; half < 2; half++) {
        uint32_t word = (uint32_t)(half ? tail >> 32 : tail & 0xFFFFFFFFu);
        for (i = 32 * half; word != 0u && i < u->inputs; i++) {
            if (word & 1u) {
                const onoff_real *g = u->G + i * states;
                for (s = 0; s < states; s++) e[s] += g[s];
            }
            word >>= 1;
        }
    }
    for (s = 0; s < states; s++) cost += e[s] * e[s];
    return cost;
}

/* The stored tail for the estimate: of least predicted cost, or the one of y's interval. */
static int stored_tail(const onoff_controller *ctl, const onoff_update *u, const onoff_real *r, onoff_real *cost) {
    int best = 0, j;
    if (u->mode == ONOFF_INTERVAL && ctl->have_y) {
        for (j = 0; j < u->intervals - 1 && !(ctl->last_y < u->breakpoints[j]); j++) {
        }
        best = u->interval_tail[j];
        *cost = stored_cost(u, ctl->plan->states, u->tails[best], r);
        return best;
    }
    *cost = ONOFF_REAL_MAX;
    for (j = 0; j < u->stored; j++) {
        onoff_real c = stored_cost(u, ctl->plan->states, u->tails[j], r);
        if (c < *cost) {
            *cost = c;
            best = j;
        }
    }
    return best;
}

/* Re-plans the tail from the update's step (eq. 7); the plan's sizes were checked by
 * onoff_init, so the solve cannot refuse them. */
static void update(onoff_controller *ctl, const onoff_update *u) {
    onoff_real r[ONOFF_STATES];
    int i;
    target(ctl, u, r);
    ctl->nodes = 0;
    ctl->budget_hit = 0;
    ctl->tail_gap = ONOFF_R(0.0);
#if ONOFF_TAIL_SOLVER
    if (u->mode == ONOFF_SOLVE) { /* from the tail planned so far: the best found is never worse */
        ctl->tail_cost = onoff_tail_solve(u->inputs, ctl->plan->states, u->dirs_count, u->G, r, u->dirs, u->lo,
                                          u->hi, u->table_bits, u->sums, u->bmin, u->bmax, u->codes,
                                          ONOFF_NODE_BUDGET, &ctl->work, ctl->bits + u->step);
        ctl->nodes = ctl->work.nodes;
        ctl->budget_hit = ctl->work.budget_hit;
        if (ctl->budget_hit) ctl->tail_gap = ctl->tail_cost - ctl->work.lower;
    } else
#endif
    {
        int s = stored_tail(ctl, u, r, &ctl->tail_cost);
        for (i = 0; i < u->inputs; i++) ctl->bits[u->step + i] = (unsigned char)((u->tails[s] >> i) & 1u);
    }
}

/* xhat <- A xhat + B u + offset, eqs. (3)/(5). */
static void predict(onoff_controller *ctl, onoff_real level) {
    const onoff_plan *p = ctl->plan;
    onoff_real next[ONOFF_STATES];
    int i, s;
    for (i = 0; i < p->states; i++) {
        next[i] = p->offset[i] + p->B[i] * level;
        for (s = 0; s < p->states; s++) next[i] += p->A[i * p->states + s] * ctl->x[s];
    }
    for (i = 0; i < p->states; i++) ctl->x[i] = next[i];
}

int onoff_step(onoff_controller *ctl, int k, int have_measurement, const onoff_real *y, unsigned char *bit) {
    const onoff_plan *p;
    onoff_real nu[ONOFF_OUTPUTS];
    int j, i, accepted = 0;
    if (bit) *bit = 0; /* OFF until the step has succeeded */
    if (!ctl || !bit || (have_measurement && !y)) return ONOFF_ERR_NULL;
    p = ctl->plan;
    if (!p) return ONOFF_ERR_PLAN;
    if (k >= p->horizon) return ONOFF_ERR_HORIZON;
    if (k != ctl->k) return ONOFF_ERR_STEP;
    /* nothing below fails: the state changes only from here on */
    j = p->measurement_index[k];
    ctl->corrected = 0;
    if (j >= 0 && have_measurement) {
        accepted = innovations(ctl, j, y, nu);
        if (!accepted) ctl->rejected++;
    } else if (j >= 0) {
        ctl->missed++;
    }
    if (accepted) {
        correct(ctl, j, nu);
        ctl->corrected = 1;
        ctl->last_y = y[0];
        ctl->have_y = 1;
        if (p->interim_intervals > 0 && j == p->interim_measurement) {
            ctl->innovation = nu[0];
            ctl->have_innovation = 1;
        }
    }
    if (p->interim_intervals > 0 && k == p->interim_first && ctl->have_innovation) interim(ctl);
    ctl->updated = 0;
    for (i = 0; i < p->updates; i++)
        if (p->update[i].step == k) {
            update(ctl, &p->update[i]);
            ctl->updated = 1;
        }
    for (i = 0; i < p->states; i++) ctl->xpost[i] = ctl->x[i];
    *bit = ctl->bits[k];
    predict(ctl, p->levels[*bit]);
    ctl->k = k + 1;
    return ONOFF_OK;
}

int onoff_resync(onoff_controller *ctl, int k) {
    const onoff_plan *p;
    int i;
    if (!ctl) return ONOFF_ERR_NULL;
    p = ctl->plan;
    if (!p) return ONOFF_ERR_PLAN;
    if (k > p->horizon) return ONOFF_ERR_HORIZON;
    if (k < ctl->k) return ONOFF_ERR_STEP;
    for (; ctl->k < k; ctl->k++) {
        if (p->measurement_index[ctl->k] >= 0) ctl->missed++;
        if (p->interim_intervals > 0 && ctl->k == p->interim_first && ctl->have_innovation) interim(ctl);
        for (i = 0; i < p->states; i++) ctl->xpost[i] = ctl->x[i];
        predict(ctl, p->levels[ctl->bits[ctl->k]]);
    }
    ctl->corrected = 0;
    ctl->updated = 0;
    return ONOFF_OK;
}
