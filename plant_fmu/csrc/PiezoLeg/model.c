/* PiezoLeg physics: dx/dt = Ac x + Bc V(t), V(t) = u(t) V_on + w(t), with
 * x = (theta, omega).  Inputs are held over each communication step, and the
 * step is exact for the linear ODE (lti.c).  The default Ac, Bc are the matrix
 * logarithm of the paper's discrete (A, B) at Ts = 1e-4 s, so sampling this
 * FMU with zero-order hold reproduces Section V's model. */
#include <math.h>

#include "model.h"

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->u = false;
    d->w = 0.0;
    d->V_on = 20.0;
    d->C_act = 1e-9;
    d->theta0 = 0.0;
    d->omega0 = 0.0;
    d->Ac[0][0] = -23.730446519278395;
    d->Ac[0][1] = 1.001057015685336;
    d->Ac[1][0] = -2762927.583373343;
    d->Ac[1][1] = -320.11281971861035;
    d->Bc[0] = -0.0005148819519519482;
    d->Bc[1] = 25795.22158942;
    exitInitialization(comp);
}

/* The state starts at (theta0, omega0), the counters at zero. */
Status exitInitialization(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->x[0] = d->theta0;
    d->x[1] = d->omega0;
    d->u_prev = false;
    d->switches = 0;
    d->E_act = 0.0;
    ltiInvalidate(&d->cache);
    return OK;
}

static double appliedVoltage(const ModelData *d) { return (d->u ? d->V_on : 0.0) + d->w; }

static double *parameter(ModelData *d, ValueRef vr, const char **name) {
    switch (vr) {
    case vr_V_on: *name = "V_on"; return &d->V_on;
    case vr_C_act: *name = "C_act"; return &d->C_act;
    case vr_theta0: *name = "theta0"; return &d->theta0;
    case vr_omega0: *name = "omega0"; return &d->omega0;
    case vr_Ac11: *name = "Ac11"; return &d->Ac[0][0];
    case vr_Ac12: *name = "Ac12"; return &d->Ac[0][1];
    case vr_Ac21: *name = "Ac21"; return &d->Ac[1][0];
    case vr_Ac22: *name = "Ac22"; return &d->Ac[1][1];
    case vr_Bc1: *name = "Bc1"; return &d->Bc[0];
    case vr_Bc2: *name = "Bc2"; return &d->Bc[1];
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
    case vr_w: *value = d->w; return OK;
    case vr_theta: *value = d->x[0]; return OK;
    case vr_omega: *value = d->x[1]; return OK;
    case vr_V: *value = appliedVoltage(d); return OK;
    case vr_E_act: *value = d->E_act; return OK;
    case vr_der_theta:
    case vr_der_omega: {
        double dx[2];
        if (getDerivatives(comp, dx) != OK) return Error;
        *value = dx[vr == vr_der_theta ? 0 : 1];
        return OK;
    }
    default:
        logError(comp, "getReal: unknown value reference %u.", vr);
        return Error;
    }
}

Status setReal(ModelInstance *comp, ValueRef vr, double value) {
    ModelData *d = &comp->data;
    if (vr == vr_w) {
        if (requireFinite(comp, "w", value) != OK) return Error;
        d->w = value;
        return OK;
    }
    const char *name = NULL;
    double *p = parameter(d, vr, &name);
    if (!p) {
        logError(comp, "setReal: value reference %u is not an input or parameter.", vr);
        return Error;
    }
    if (vr == vr_C_act && value < 0.0) {
        logError(comp, "C_act must be >= 0, got %g.", value);
        return Error;
    }
    if (setParameter(comp, name, p, value) != OK) return Error;
    ltiInvalidate(&d->cache);
    return OK;
}

Status getInteger(ModelInstance *comp, ValueRef vr, int *value) {
    if (vr == vr_switches) {
        *value = comp->data.switches;
        return OK;
    }
    logError(comp, "getInteger: unknown value reference %u.", vr);
    return Error;
}

Status getBoolean(ModelInstance *comp, ValueRef vr, bool *value) {
    if (vr == vr_u) {
        *value = comp->data.u;
        return OK;
    }
    logError(comp, "getBoolean: unknown value reference %u.", vr);
    return Error;
}

Status setBoolean(ModelInstance *comp, ValueRef vr, bool value) {
    if (vr == vr_u) {
        comp->data.u = value;
        return OK;
    }
    logError(comp, "setBoolean: value reference %u is not a Boolean input.", vr);
    return Error;
}

/* An OFF-to-ON transition of the command charges the actuator: 1/2 C_act V_on^2. */
static void countSwitch(ModelData *d) {
    if (d->u && !d->u_prev) {
        d->switches += 1;
        d->E_act += 0.5 * d->C_act * d->V_on * d->V_on;
    }
    d->u_prev = d->u;
}

Status doStepModel(ModelInstance *comp, double h) {
    ModelData *d = &comp->data;
    countSwitch(d);
    double v = appliedVoltage(d);
    if (!ltiStep(&d->cache, 2, 1, &d->Ac[0][0], d->Bc, h, d->x, &v)) {
        logError(comp, "doStep: the dynamics (Ac, Bc) or step size are not finite.");
        return Error;
    }
    return OK;
}

/* Model exchange: the same ODE, integrated by the importer; the command is a discrete
 * input, so its transitions are counted at the event that sets it. */
void getContinuousStates(ModelInstance *comp, double x[]) {
    x[0] = comp->data.x[0];
    x[1] = comp->data.x[1];
}

void setContinuousStates(ModelInstance *comp, const double x[]) {
    comp->data.x[0] = x[0];
    comp->data.x[1] = x[1];
}

Status getDerivatives(ModelInstance *comp, double dx[]) {
    const ModelData *d = &comp->data;
    double v = appliedVoltage(d);
    for (int i = 0; i < 2; i++) {
        dx[i] = d->Ac[i][0] * d->x[0] + d->Ac[i][1] * d->x[1] + d->Bc[i] * v;
        if (!isfinite(dx[i])) {
            logError(comp, "getDerivatives: d(%s)/dt is not finite.", i == 0 ? "theta" : "omega");
            return Error;
        }
    }
    return OK;
}

void eventUpdate(ModelInstance *comp) { countSwitch(&comp->data); }
