/* Faulty physics: the paper's leg (dx/dt = Ac x + Bc (20 u + w)), then the chosen fault. */
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "model.h"

static const double Ac[2][2] = {{-23.730446519278395, 1.001057015685336}, {-2762927.583373343, -320.11281971861035}};
static const double Bc[2] = {-0.0005148819519519482, 25795.22158942};

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->starts += 1;
    d->u = false;
    d->w = 0.0;
    d->theta0 = d->omega0 = 0.0;
    d->fault = 0;
    d->fault_time = 0.0;
    d->fault_above = -1e300;
    exitInitialization(comp);
}

Status exitInitialization(ModelInstance *comp) {
    ModelData *d = &comp->data;
    if (!d->phi_set) d->x[0] = d->theta0;
    if (!d->dphi_set) d->x[1] = d->omega0;
    d->phi_set = d->dphi_set = false;
    ltiInvalidate(&d->cache);
    return OK;
}

static bool faulty(const ModelInstance *comp, int fault) {
    const ModelData *d = &comp->data;
    return d->fault == fault && comp->time >= d->fault_time && d->theta0 > d->fault_above;
}

Status getReal(ModelInstance *comp, ValueRef vr, double *value) {
    ModelData *d = &comp->data;
    switch (vr) {
    case vr_time: *value = comp->time; return OK;
    case vr_w: *value = d->w; return OK;
    case vr_theta: *value = faulty(comp, 1) ? NAN : faulty(comp, 9) ? 1e200 : d->x[0]; return OK;
    case vr_omega: *value = d->x[1]; return OK;
    case vr_theta0: *value = d->theta0; return OK;
    case vr_omega0: *value = d->omega0; return OK;
    case vr_fault_time: *value = d->fault_time; return OK;
    case vr_fault_above: *value = d->fault_above; return OK;
    case vr_phi: *value = d->x[0]; return OK;
    case vr_dphi: *value = d->x[1]; return OK;
    case vr_theta_neg: *value = -d->x[0]; return OK;
    default: logError(comp, "getReal: unknown value reference %u.", vr); return Error;
    }
}

Status setReal(ModelInstance *comp, ValueRef vr, double value) {
    ModelData *d = &comp->data;
    if (vr == vr_phi || vr == vr_dphi) { /* a start value: only before initialisation ends */
        if (!parametersSettable(comp)) {
            logError(comp, "setReal: the start of a state can be set only before initialisation ends.");
            return Error;
        }
        d->x[vr == vr_phi ? 0 : 1] = value;
        if (vr == vr_phi) d->phi_set = true; else d->dphi_set = true;
        return OK;
    }
    if (vr == vr_w) {
        if (faulty(comp, 8)) {
            logError(comp, "setReal: the supply input w is not accepted at t = %g s.", comp->time);
            return Error;
        }
        d->w = value;
        return OK;
    }
    double *p = vr == vr_theta0      ? &d->theta0
              : vr == vr_omega0      ? &d->omega0
              : vr == vr_fault_time  ? &d->fault_time
              : vr == vr_fault_above ? &d->fault_above
                                     : NULL;
    if (!p) {
        logError(comp, "setReal: value reference %u is not an input or parameter.", vr);
        return Error;
    }
    return setParameter(comp, "parameter", p, value);
}

Status getInteger(ModelInstance *comp, ValueRef vr, int *value) {
    if (vr != vr_fault) return Error;
    *value = comp->data.fault;
    return OK;
}

Status setInteger(ModelInstance *comp, ValueRef vr, int value) {
    if (vr != vr_fault || !parametersSettable(comp)) return Error;
    comp->data.fault = value;
    return OK;
}

Status getBoolean(ModelInstance *comp, ValueRef vr, bool *value) {
    if (vr != vr_u) return Error;
    *value = comp->data.u;
    return OK;
}

Status setBoolean(ModelInstance *comp, ValueRef vr, bool value) {
    if (vr != vr_u) return Error;
    comp->data.u = value;
    return OK;
}

Status doStepModel(ModelInstance *comp, double h) {
    ModelData *d = &comp->data;
    if (d->fault == 7 && d->starts > 1) return OK; /* a broken reset: the state is frozen */
    if (faulty(comp, 2))
        for (;;) pause(); /* never returns */
    if (faulty(comp, 3)) abort();
    if (faulty(comp, 4)) raise(SIGSEGV);
    if (faulty(comp, 6)) {
        printf("*** Faulty FMU, licensed to nobody ***\n");
        fflush(stdout);
    }
    if (faulty(comp, 10)) return (Status)-1; /* a status FMI does not define: the plant does not move */
    if (d->fault == 14) { /* as a 20-sim export: its default experiment's end unless the importer sets one */
        double stop = comp->stopTimeDefined ? comp->stopTime : 2.5e-3;
        if (comp->time + h > stop * (1.0 + 1e-12)) {
            logError(comp, "Exceeded model finish time (t = %g s, stop time %g s).", comp->time + h, stop);
            return Error;
        }
    }
    if (faulty(comp, 11) && !d->forked) { /* a helper process that outlives the step, holding stdout/stderr */
        d->forked = true;
        if (fork() == 0)
            for (;;) pause();
    }
    if (faulty(comp, 12) || faulty(comp, 13)) { /* 64 MiB more a step, used (a leak) */
        size_t size = (size_t)64 << 20;
        char *block = malloc(size);
        if (block == NULL && d->fault == 12) {
            logError(comp, "doStep: out of memory at t = %g s.", comp->time);
            return Error;
        }
        for (size_t i = 0; i < size; i += 4096) block[i] = 1; /* fault 13: no check, a crash on NULL */
    }
    if (faulty(comp, 5)) {
        logError(comp, "doStep: the model reports a fault at t = %g s.", comp->time);
        return Error;
    }
    double v = (d->u ? 20.0 : 0.0) + d->w;
    if (!ltiStep(&d->cache, 2, 1, &Ac[0][0], Bc, h, d->x, &v)) return Error;
    return OK;
}
