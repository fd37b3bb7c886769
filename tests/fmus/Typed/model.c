/* Typed physics: the paper's leg, dx/dt = Ac x + Bc polarity (20 u + w), through typed accessors. */
#include "model.h"

static const double Ac[2][2] = {{-23.730446519278395, 1.001057015685336}, {-2762927.583373343, -320.11281971861035}};
static const double Bc[2] = {-0.0005148819519519482, 25795.22158942};

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->u = 0;
    d->w = 0.0;
    d->polarity = 1;
    d->theta0 = d->omega0 = 0.0;
    exitInitialization(comp);
}

Status exitInitialization(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->x[0] = d->theta0;
    d->x[1] = d->omega0;
    d->u_prev = false;
    d->switches = 0;
    ltiInvalidate(&d->cache);
    return OK;
}

Status getReal(ModelInstance *comp, ValueRef vr, double *value) {
    ModelData *d = &comp->data;
    switch (vr) {
    case vr_time: *value = comp->time; return OK;
    case vr2_w: *value = d->w; return OK;
    case vr2_theta: *value = d->x[0]; return OK;
    case vr_omega: *value = d->x[1]; return OK;
    case vr_theta0: *value = d->theta0; return OK;
    case vr_omega0: *value = d->omega0; return OK;
    default: logError(comp, "getReal: value reference %u is not a Float64 (Real) variable.", vr); return Error;
    }
}

Status setReal(ModelInstance *comp, ValueRef vr, double value) {
    ModelData *d = &comp->data;
    switch (vr) {
    case vr2_w:
        if (requireFinite(comp, "w", value) != OK) return Error;
        d->w = value;
        return OK;
    case vr_theta0: return setParameter(comp, "theta0", &d->theta0, value);
    case vr_omega0: return setParameter(comp, "omega0", &d->omega0, value);
    default: logError(comp, "setReal: value reference %u is not a Float64 (Real) input or parameter.", vr); return Error;
    }
}

static Status setCommand(ModelInstance *comp, long long value) {
    if (value != 0 && value != 1) {
        logError(comp, "u must be Off (0) or On (1), got %lld.", value);
        return Error;
    }
    comp->data.u = value;
    return OK;
}

static Status setPolarity(ModelInstance *comp, long long value) {
    if (!parametersSettable(comp)) {
        logError(comp, "parameter polarity is fixed after initialization.");
        return Error;
    }
    comp->data.polarity = value;
    return OK;
}

Status getInteger(ModelInstance *comp, ValueRef vr, int *value) {
    ModelData *d = &comp->data;
    switch (vr) {
    case vr2_u: *value = (int)d->u; return OK;
    case vr2_switches: *value = (int)d->switches; return OK;
    case vr2_polarity: *value = (int)d->polarity; return OK;
    default: logError(comp, "getInteger: value reference %u is not an Integer or Enumeration variable.", vr); return Error;
    }
}

Status setInteger(ModelInstance *comp, ValueRef vr, int value) {
    if (vr == vr2_u) return setCommand(comp, value);
    if (vr == vr2_polarity) return setPolarity(comp, value);
    logError(comp, "setInteger: value reference %u is not an Integer input or parameter.", vr);
    return Error;
}

Status getFloat32(ModelInstance *comp, ValueRef vr, float *value) {
    ModelData *d = &comp->data;
    if (vr == vr3_w) { *value = (float)d->w; return OK; }
    if (vr == vr3_theta) { *value = (float)d->x[0]; return OK; }
    logError(comp, "getFloat32: value reference %u is not a Float32 variable.", vr);
    return Error;
}

Status setFloat32(ModelInstance *comp, ValueRef vr, float value) {
    if (vr != vr3_w) {
        logError(comp, "setFloat32: value reference %u is not a Float32 input.", vr);
        return Error;
    }
    if (requireFinite(comp, "w", value) != OK) return Error;
    comp->data.w = value;
    return OK;
}

Status getInt64(ModelInstance *comp, ValueRef vr, long long *value) {
    if (vr == vr3_u) { *value = comp->data.u; return OK; }
    if (vr == vr3_polarity) { *value = comp->data.polarity; return OK; }
    logError(comp, "getInt64: value reference %u is not an Int8 or Enumeration variable.", vr);
    return Error;
}

Status setInt64(ModelInstance *comp, ValueRef vr, long long value) {
    if (vr == vr3_u) return setCommand(comp, value);
    if (vr == vr3_polarity) return setPolarity(comp, value);
    logError(comp, "setInt64: value reference %u is not an Int8 or Enumeration input or parameter.", vr);
    return Error;
}

Status getUInt64(ModelInstance *comp, ValueRef vr, unsigned long long *value) {
    if (vr == vr3_switches) { *value = comp->data.switches; return OK; }
    logError(comp, "getUInt64: value reference %u is not a UInt64 variable.", vr);
    return Error;
}

Status doStepModel(ModelInstance *comp, double h) {
    ModelData *d = &comp->data;
    if (d->u && !d->u_prev) d->switches += 1;
    d->u_prev = d->u != 0;
    double v = (double)d->polarity * (20.0 * (double)d->u + d->w);
    if (!ltiStep(&d->cache, 2, 1, &Ac[0][0], Bc, h, d->x, &v)) {
        logError(comp, "doStep: the step size is not finite.");
        return Error;
    }
    return OK;
}
