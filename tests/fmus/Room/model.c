/* Room physics: dT_air/dt = (T_wall - T_air) / 600 + 0.01 (heater + draft),
 *               dT_wall/dt = (T_air - T_wall) / 1800 + (T_out - T_wall) / 3600  (seconds, kW). */
#include "model.h"

static const double Ac[2][2] = {{-1.0 / 600.0, 1.0 / 600.0}, {1.0 / 1800.0, -1.0 / 1800.0 - 1.0 / 3600.0}};
static const double Bc[2][2] = {{0.01, 0.0}, {0.0, 1.0 / 3600.0}};

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->heater = d->draft = 0.0;
    d->T_out = 16.0;
    d->T_air0 = d->T_wall0 = 16.0;
    exitInitialization(comp);
}

Status exitInitialization(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->x[0] = d->T_air0;
    d->x[1] = d->T_wall0;
    d->heater_at_start = d->heater;
    ltiInvalidate(&d->cache);
    return OK;
}

Status getReal(ModelInstance *comp, ValueRef vr, double *value) {
    ModelData *d = &comp->data;
    switch (vr) {
    case vr_time: *value = comp->time; return OK;
    case vr_heater: *value = d->heater; return OK;
    case vr_draft: *value = d->draft; return OK;
    case vr_T_out: *value = d->T_out; return OK;
    case vr_T_air: *value = d->x[0]; return OK;
    case vr_T_wall: *value = d->x[1]; return OK;
    case vr_T_air0: *value = d->T_air0; return OK;
    case vr_T_wall0: *value = d->T_wall0; return OK;
    case vr_heater_at_start: *value = d->heater_at_start; return OK;
    case vr_der_T_air:
    case vr_der_T_wall: {
        double dx[2];
        if (getDerivatives(comp, dx) != OK) return Error;
        *value = dx[vr == vr_der_T_air ? 0 : 1];
        return OK;
    }
    default: logError(comp, "getReal: unknown value reference %u.", vr); return Error;
    }
}

Status setReal(ModelInstance *comp, ValueRef vr, double value) {
    ModelData *d = &comp->data;
    switch (vr) {
    case vr_heater: d->heater = value; return OK;
    case vr_draft: d->draft = value; return OK;
    case vr_T_out: d->T_out = value; return OK;
    case vr_T_air0: return setParameter(comp, "parameter", &d->T_air0, value);
    case vr_T_wall0: return setParameter(comp, "parameter", &d->T_wall0, value);
    default: logError(comp, "setReal: value reference %u is not an input or parameter.", vr); return Error;
    }
}

Status doStepModel(ModelInstance *comp, double h) {
    ModelData *d = &comp->data;
    double v[2] = {d->heater + d->draft, d->T_out};
    if (!ltiStep(&d->cache, 2, 2, &Ac[0][0], &Bc[0][0], h, d->x, v)) return Error;
    return OK;
}

/* Model exchange: the same ODE, integrated by the importer. */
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
    double v[2] = {d->heater + d->draft, d->T_out};
    for (int i = 0; i < 2; i++) dx[i] = Ac[i][0] * d->x[0] + Ac[i][1] * d->x[1] + Bc[i][0] * v[0] + Bc[i][1] * v[1];
    return OK;
}

void eventUpdate(ModelInstance *comp) { (void)comp; }
