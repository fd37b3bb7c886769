/* PiezoLegRC physics (see readme.md):
 *   d(angle)/dt   = rate
 *   d(rate)/dt    = -omega_n^2 angle - 2 zeta omega_n rate + gain v_piezo
 *   d(v_piezo)/dt = (v_supply - v_piezo) / tau,   v_supply = drive + supply_ripple
 * Linear, so each communication step is exact (lti.c).  The supply energy over a
 * step with v_supply held is v_supply * C_piezo * (v_piezo(t+h) - v_piezo(t)). */
#include <math.h>
#include "model.h"

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->drive = 0.0;
    d->supply_ripple = 0.0;
    d->omega_n = 1662.2;
    d->zeta = 0.0963;
    d->gain = 25795.0;
    d->tau = 5e-6;
    d->C_piezo = 1e-9;
    d->angle_start = 0.0;
    d->rate_start = 0.0;
    d->v_piezo_start = 0.0;
    d->angle_stop = 1.0;
    d->x[0] = d->x[1] = d->x[2] = 0.0;
    d->supply_energy = 0.0;
    d->dirty = true;
    ltiInvalidate(&d->cache);
}

static void buildMatrices(ModelData *d) {
    double w = d->omega_n;
    double A[3][3] = {{0.0, 1.0, 0.0}, {-w * w, -2.0 * d->zeta * w, d->gain}, {0.0, 0.0, -1.0 / d->tau}};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) d->Ac[i][j] = A[i][j];
    d->Bc[0] = 0.0;
    d->Bc[1] = 0.0;
    d->Bc[2] = 1.0 / d->tau;
    d->dirty = false;
    ltiInvalidate(&d->cache);
}

Status exitInitialization(ModelInstance *comp) {
    ModelData *d = &comp->data;
    if (d->tau <= 0.0 || d->omega_n <= 0.0 || d->C_piezo < 0.0 || d->angle_stop <= 0.0) {
        logError(comp, "tau, omega_n and angle_stop must be > 0 and C_piezo >= 0.");
        return Error;
    }
    d->x[0] = d->angle_start;
    d->x[1] = d->rate_start;
    d->x[2] = d->v_piezo_start;
    d->supply_energy = 0.0;
    buildMatrices(d);
    return OK;
}

static double *parameter(ModelData *d, ValueRef vr, const char **name) {
    switch (vr) {
    case vr_omega_n: *name = "omega_n"; return &d->omega_n;
    case vr_zeta: *name = "zeta"; return &d->zeta;
    case vr_gain: *name = "gain"; return &d->gain;
    case vr_tau: *name = "tau"; return &d->tau;
    case vr_C_piezo: *name = "C_piezo"; return &d->C_piezo;
    case vr_angle_start: *name = "angle_start"; return &d->angle_start;
    case vr_rate_start: *name = "rate_start"; return &d->rate_start;
    case vr_angle_stop: *name = "angle_stop"; return &d->angle_stop;
    case vr_v_piezo_start: *name = "v_piezo_start"; return &d->v_piezo_start;
    default: return NULL;
    }
}

Status getReal(ModelInstance *comp, ValueRef vr, double *value) {
    ModelData *d = &comp->data;
    const char *name;
    double *p = parameter(d, vr, &name);
    if (p) {
        *value = *p;
        return OK;
    }
    switch (vr) {
    case vr_time: *value = comp->time; return OK;
    case vr_drive: *value = d->drive; return OK;
    case vr_supply_ripple: *value = d->supply_ripple; return OK;
    case vr_angle: *value = d->x[0]; return OK;
    case vr_rate: *value = d->x[1]; return OK;
    case vr_v_piezo: *value = d->x[2]; return OK;
    case vr_supply_energy: *value = d->supply_energy; return OK;
    default:
        logError(comp, "getReal: unknown value reference %u.", vr);
        return Error;
    }
}

Status setReal(ModelInstance *comp, ValueRef vr, double value) {
    ModelData *d = &comp->data;
    if (vr == vr_drive || vr == vr_supply_ripple) {
        if (requireFinite(comp, vr == vr_drive ? "drive" : "supply_ripple", value) != OK) return Error;
        if (vr == vr_drive) d->drive = value; else d->supply_ripple = value;
        return OK;
    }
    const char *name = NULL;
    double *p = parameter(d, vr, &name);
    if (!p) {
        logError(comp, "setReal: value reference %u is not an input or parameter.", vr);
        return Error;
    }
    if (setParameter(comp, name, p, value) != OK) return Error;
    d->dirty = true;
    return OK;
}

Status doStepModel(ModelInstance *comp, double h) {
    ModelData *d = &comp->data;
    if (d->dirty) buildMatrices(d);
    double v = d->drive + d->supply_ripple;
    double vp_before = d->x[2];
    if (!ltiStep(&d->cache, 3, 1, &d->Ac[0][0], d->Bc, h, d->x, &v)) {
        logError(comp, "doStep: the dynamics or step size are not finite.");
        return Error;
    }
    d->supply_energy += v * d->C_piezo * (d->x[2] - vp_before);
    if (fabs(d->x[0]) > d->angle_stop) {
        logError(comp, "doStep: the joint hit its mechanical stop (|angle| = %g rad > angle_stop = %g rad) "
                       "at t = %g s.", fabs(d->x[0]), d->angle_stop, comp->time + h);
        return Error;
    }
    return OK;
}
