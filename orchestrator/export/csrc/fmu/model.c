/* The planned controller as an FMU (issue 21): the exported C controller behind the shared
 * FMI glue of plant_fmu (fmi2.c, fmi3.c, instance.c), one communication step per control
 * period.
 *
 * At the communication point t_k = k Ts the importer sets the measured outputs y and
 * measurement_valid, then reads the command u of step k: the outputs depend directly on
 * those inputs (the update at a measurement step uses that measurement). They are
 * evaluated on the first read after the inputs changed, from the controller's state before
 * step k (onoff_step on a copy), so a read before the inputs are set and one after agree
 * with the inputs of the moment; fmi2DoStep / fmi3DoStep from t_k commits the step (the
 * estimate predicted with the command applied) and moves to k + 1. Past the horizon the
 * command is OFF.
 *
 * A measurement is taken only when measurement_valid is set (it starts false: an unconnected
 * input is no measurement); a y that is not finite or beyond the plan's gate is rejected by
 * the controller (`rejected`), and a y beyond the range of the controller's number type
 * (--precision single) reaches it as the largest onoff_real, rejected the same way. P is
 * P(k/k) of the schedule, or P(k/k-1) at a measurement step whose measurement was missed or
 * rejected (the estimate was not corrected there). */
#include <string.h>
#include <time.h>

#include "model.h"

/* Seconds on a monotonic clock where POSIX has one, else the processor time (host only:
 * the exported controller itself reads no clock). */
static double seconds(void) {
#if defined(CLOCK_MONOTONIC)
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) == 0) return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#endif
    return (double)clock() / CLOCKS_PER_SEC;
}

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    int i;
    d->valid = false;
    d->step_time = 0.0;
    for (i = 0; i < ONOFF_OUTPUTS; i++) d->y[i] = 0.0;
    exitInitialization(comp);
}

Status exitInitialization(ModelInstance *comp) {
    ModelData *d = &comp->data;
    if (onoff_init(&d->base, &ONOFF_PLAN) != 0) {
        logError(comp, "the plan exceeds the sizes this FMU was compiled for.");
        return Error;
    }
    d->evaluated = false;
    return OK;
}

/* A y of the importer as the controller's number type (beyond its range: its largest
 * magnitude, which no gate accepts; a NaN stays a NaN, rejected too). */
static onoff_real to_real(double v) {
    if (v > (double)ONOFF_REAL_MAX) return ONOFF_REAL_MAX;
    if (v < -(double)ONOFF_REAL_MAX) return -ONOFF_REAL_MAX;
    return (onoff_real)v;
}

/* Step k on a copy of the state before it, with the inputs of the moment. */
static Status evaluate(ModelInstance *comp) {
    ModelData *d = &comp->data;
    if (d->evaluated) return OK;
    memcpy(&d->cur, &d->base, sizeof d->cur);
    d->bit = 0;
    if (d->base.k < ONOFF_PLAN.horizon) {
        onoff_real y[ONOFF_OUTPUTS];
        unsigned char bit = 0;
        int i, status;
        double start;
        for (i = 0; i < ONOFF_OUTPUTS; i++) y[i] = to_real(d->y[i]);
        start = seconds();
        status = onoff_step(&d->cur, d->base.k, d->valid, y, &bit);
        d->step_time = seconds() - start;
        if (status != ONOFF_OK) {
            logError(comp, "onoff_step failed at step %d (status %d).", d->base.k, status);
            return Error;
        }
        d->bit = bit;
    }
    d->evaluated = true;
    return OK;
}

Status getReal(ModelInstance *comp, ValueRef vr, double *value) {
    ModelData *d = &comp->data;
    if (vr == VR_TIME) {
        *value = comp->time;
        return OK;
    }
    if (vr >= VR_Y && vr < VR_Y + ONOFF_OUTPUTS) {
        *value = d->y[vr - VR_Y];
        return OK;
    }
    if (evaluate(comp) != OK) return Error;
    if (vr == VR_LEVEL) {
        *value = ONOFF_PLAN.levels[d->bit];
    } else if (vr == VR_TAIL_COST) {
        *value = d->cur.tail_cost;
    } else if (vr == VR_TAIL_GAP) {
        *value = d->base.k < ONOFF_PLAN.horizon && d->cur.updated ? d->cur.tail_gap : 0.0;
    } else if (vr == VR_STEP_TIME) {
        *value = d->step_time;
    } else if (vr >= VR_XHAT && vr < VR_XHAT + ONOFF_STATES) {
        *value = d->cur.xpost[vr - VR_XHAT];
    } else if (vr >= VR_P && vr < VR_P + ONOFF_STATES * ONOFF_STATES) {
        int k = d->base.k < ONOFF_PLAN.horizon ? d->base.k : ONOFF_PLAN.horizon - 1;
        long at = (long)k * ONOFF_STATES * ONOFF_STATES + (vr - VR_P);
        bool skipped = ONOFF_PLAN.measurement_index[k] >= 0 && !d->cur.corrected && d->base.k < ONOFF_PLAN.horizon;
        *value = skipped ? PRIOR_COVARIANCE[at] : ONOFF_PLAN.covariance[at];
    } else {
        logError(comp, "getReal: value reference %u is not a Float64 variable.", vr);
        return Error;
    }
    return OK;
}

Status setReal(ModelInstance *comp, ValueRef vr, double value) {
    ModelData *d = &comp->data;
    if (vr < VR_Y || vr >= VR_Y + ONOFF_OUTPUTS) {
        logError(comp, "setReal: value reference %u is not an input.", vr);
        return Error;
    }
    /* not finite: set all the same, the controller rejects it (`rejected`) */
    if (!(d->y[vr - VR_Y] == value)) d->evaluated = false;
    d->y[vr - VR_Y] = value;
    return OK;
}

Status getInteger(ModelInstance *comp, ValueRef vr, int *value) {
    ModelData *d = &comp->data;
    if (evaluate(comp) != OK) return Error;
    if (vr == VR_STEP) {
        *value = d->base.k;
    } else if (vr == VR_MISSED) {
        *value = d->cur.missed;
    } else if (vr == VR_REJECTED) {
        *value = d->cur.rejected;
    } else if (vr == VR_NODES) {
        *value = d->cur.updated ? (int)d->cur.nodes : 0;
    } else {
        logError(comp, "getInteger: value reference %u is not an Int32 variable.", vr);
        return Error;
    }
    return OK;
}

Status getBoolean(ModelInstance *comp, ValueRef vr, bool *value) {
    ModelData *d = &comp->data;
    if (vr == VR_VALID) {
        *value = d->valid;
        return OK;
    }
    if (evaluate(comp) != OK) return Error;
    if (vr == VR_U) {
        *value = d->bit == 1;
    } else if (vr == VR_UPDATED) {
        *value = d->base.k < ONOFF_PLAN.horizon && d->cur.updated;
    } else if (vr == VR_BUDGET_HIT) {
        *value = d->base.k < ONOFF_PLAN.horizon && d->cur.updated && d->cur.budget_hit;
    } else {
        logError(comp, "getBoolean: value reference %u is not a Boolean variable.", vr);
        return Error;
    }
    return OK;
}

Status setBoolean(ModelInstance *comp, ValueRef vr, bool value) {
    ModelData *d = &comp->data;
    if (vr != VR_VALID) {
        logError(comp, "setBoolean: value reference %u is not a Boolean input.", vr);
        return Error;
    }
    if (d->valid != value) d->evaluated = false;
    d->valid = value;
    return OK;
}

/* One control period: the step at the current point is committed (evaluated first if no
 * output was read), then the next one is due. */
Status doStepModel(ModelInstance *comp, double h) {
    ModelData *d = &comp->data;
    if (h < CONTROL_PERIOD * (1.0 - 1e-9) || h > CONTROL_PERIOD * (1.0 + 1e-9)) {
        logError(comp, "doStep: the controller steps once per control period Ts = %.17g s, not by %.17g s.",
                 CONTROL_PERIOD, h);
        return Error;
    }
    if (evaluate(comp) != OK) return Error;
    if (d->base.k < ONOFF_PLAN.horizon) memcpy(&d->base, &d->cur, sizeof d->base);
    d->evaluated = false;
    return OK;
}
