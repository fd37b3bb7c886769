/* The version-independent part of the FMI glue, shared by fmi2.c and fmi3.c:
 * logging, the parameter and state rules, instance life cycle, the checked
 * communication step and FMU-state snapshots.  See model.h. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

static void vlog(ModelInstance *comp, Status status, const char *category, const char *format, va_list args) {
    if (!comp || !comp->emit || !comp->logger) return;
    char message[1024];
    vsnprintf(message, sizeof(message), format, args);
    comp->emit(comp, status, category, message);
}

void logError(ModelInstance *comp, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vlog(comp, Error, "logStatusError", format, args);
    va_end(args);
}

void logEvent(ModelInstance *comp, const char *format, ...) {
    if (!comp || !comp->loggingOn) return;
    va_list args;
    va_start(args, format);
    vlog(comp, OK, "logEvents", format, args);
    va_end(args);
}

bool parametersSettable(const ModelInstance *comp) {
    return (comp->state & (Instantiated | InitializationMode)) != 0;
}

Status requireFinite(ModelInstance *comp, const char *name, double value) {
    if (isfinite(value)) return OK;
    logError(comp, "%s must be finite, got %g.", name, value);
    return Error;
}

Status setParameter(ModelInstance *comp, const char *name, double *target, double value) {
    if (!parametersSettable(comp)) {
        logError(comp, "parameter %s is fixed after initialization.", name);
        return Error;
    }
    if (requireFinite(comp, name, value) != OK) return Error;
    *target = value;
    return OK;
}

bool stateAllowed(ModelInstance *comp, const char *function, int states) {
    if (!comp) return false;
    if (comp->state & states) return true;
    logError(comp, "%s must not be called in the current state (%d).", function, (int)comp->state);
    return false;
}

ModelInstance *createInstance(const char *instanceName, void *environment, void (*logger)(void),
                              EmitMessage emit, bool loggingOn) {
    ModelInstance *comp = calloc(1, sizeof(ModelInstance));
    if (!comp) return NULL;
    size_t len = instanceName ? strlen(instanceName) : 0;
    char *name = malloc(len + 1);
    if (!name) {
        free(comp);
        return NULL;
    }
    if (len) memcpy(name, instanceName, len);
    name[len] = '\0';
    comp->instanceName = name;
    comp->environment = environment;
    comp->logger = logger;
    comp->emit = emit;
    comp->loggingOn = loggingOn;
    resetInstance(comp);
    return comp;
}

void freeInstance(ModelInstance *comp) {
    if (!comp) return;
    free((void *)comp->instanceName);
    free(comp);
}

void resetInstance(ModelInstance *comp) {
    comp->state = Instantiated;
    comp->time = 0.0;
    comp->stopTimeDefined = false;
    setStartValues(comp);
}

Status stepInstance(ModelInstance *comp, const char *function, double t, double h) {
    if (!isfinite(h) || h <= 0.0) {
        logError(comp, "%s: communicationStepSize must be finite and > 0, got %g.", function, h);
        return Error;
    }
    if (!isfinite(t) || fabs(t - comp->time) > 1e-9 * (1.0 + fabs(comp->time))) {
        logError(comp, "%s: currentCommunicationPoint %.17g does not match the FMU's time %.17g.", function, t,
                 comp->time);
        return Error;
    }
    Status status = doStepModel(comp, h);
    if ((int)status < 0) return status; /* a model's illegal status, passed on as it is (the tests' Faulty) */
    if (status != OK) return Error;
    comp->time = t + h;
    return OK;
}

typedef struct {
    ModelState state;
    double time;
    ModelData data;
} Snapshot;

void *saveState(ModelInstance *comp, void *reuse) {
    Snapshot *s = reuse ? (Snapshot *)reuse : malloc(sizeof(Snapshot));
    if (!s) return NULL;
    s->state = comp->state;
    s->time = comp->time;
    s->data = comp->data;
    return s;
}

void restoreState(ModelInstance *comp, const void *state) {
    const Snapshot *s = (const Snapshot *)state;
    comp->state = s->state;
    comp->time = s->time;
    comp->data = s->data;
}

/* Default accessors (the Reference-FMUs pattern): a model defines GET_REAL, SET_REAL,
 * GET_INTEGER, SET_INTEGER, GET_BOOLEAN, SET_BOOLEAN (and for FMI 3.0's other types
 * GET_FLOAT32, SET_FLOAT32, GET_INT64, SET_INT64, GET_UINT64, SET_UINT64) in its config.h
 * for each accessor that model.c implements; the others answer every value reference
 * with an error naming the call, so a model writes only the accessors it needs. */
#define NO_ACCESSOR(NAME, CTYPE, WHAT)                                                        \
    Status NAME(ModelInstance *comp, ValueRef vr, CTYPE value) {                           \
        (void)value;                                                                       \
        logError(comp, #NAME ": value reference %u is not " WHAT " of this model.", vr); \
        return Error;                                                                      \
    }
#ifndef GET_FLOAT32
NO_ACCESSOR(getFloat32, float *, "a Float32 variable")
#endif
#ifndef SET_FLOAT32
NO_ACCESSOR(setFloat32, float, "a Float32 input or parameter")
#endif
#ifndef GET_INT64
NO_ACCESSOR(getInt64, long long *, "an Int8, Int16, Int64 or Enumeration variable")
#endif
#ifndef SET_INT64
NO_ACCESSOR(setInt64, long long, "an Int8, Int16, Int64 or Enumeration input or parameter")
#endif
#ifndef GET_UINT64
NO_ACCESSOR(getUInt64, unsigned long long *, "a UInt8, UInt16, UInt32 or UInt64 variable")
#endif
#ifndef SET_UINT64
NO_ACCESSOR(setUInt64, unsigned long long, "a UInt8, UInt16, UInt32 or UInt64 input or parameter")
#endif
#ifndef GET_REAL
NO_ACCESSOR(getReal, double *, "a Real variable")
#endif
#ifndef SET_REAL
NO_ACCESSOR(setReal, double, "a Real input or parameter")
#endif
#ifndef GET_INTEGER
NO_ACCESSOR(getInteger, int *, "an Integer variable")
#endif
#ifndef SET_INTEGER
NO_ACCESSOR(setInteger, int, "an Integer input")
#endif
#ifndef GET_BOOLEAN
NO_ACCESSOR(getBoolean, bool *, "a Boolean variable")
#endif
#ifndef SET_BOOLEAN
NO_ACCESSOR(setBoolean, bool, "a Boolean input")
#endif

#ifdef MODEL_EXCHANGE
/* Model exchange, for fmi2.c and fmi3.c (FMI 2.0.4 chapter 3, FMI 3.0 section 3): the
 * models have no state or time events of their own; a changed discrete input is counted
 * by the model's eventUpdate at the event the importer raises for it. */
#define ME_QUERY (InitializationMode | EventMode | ContinuousTimeMode | Terminated)

Status meEnterEventMode(ModelInstance *comp, const char *function) {
    if (!stateAllowed(comp, function, EventMode | ContinuousTimeMode)) return Error;
    comp->state = EventMode;
    return OK;
}

Status meUpdateDiscreteStates(ModelInstance *comp, const char *function) {
    if (!stateAllowed(comp, function, EventMode)) return Error;
    eventUpdate(comp);
    return OK;
}

Status meEnterContinuousTimeMode(ModelInstance *comp, const char *function) {
    if (!stateAllowed(comp, function, EventMode)) return Error;
    comp->state = ContinuousTimeMode;
    return OK;
}

Status meCompletedIntegratorStep(ModelInstance *comp, const char *function) {
    return stateAllowed(comp, function, ContinuousTimeMode) ? OK : Error;
}

Status meSetTime(ModelInstance *comp, const char *function, double time) {
    if (!stateAllowed(comp, function, EventMode | ContinuousTimeMode)) return Error;
    if (requireFinite(comp, "time", time) != OK) return Error;
    comp->time = time;
    return OK;
}

static bool stateCount(ModelInstance *comp, const char *function, const void *x, size_t nx) {
    if (nx == NUMBER_OF_STATES && x) return true;
    logError(comp, "%s: %zu states given, the model has %d.", function, x ? nx : 0, NUMBER_OF_STATES);
    return false;
}

Status meSetStates(ModelInstance *comp, const char *function, const double x[], size_t nx) {
    if (!stateAllowed(comp, function, ContinuousTimeMode) || !stateCount(comp, function, x, nx)) return Error;
    for (size_t i = 0; i < nx; i++)
        if (requireFinite(comp, "a continuous state", x[i]) != OK) return Error;
    setContinuousStates(comp, x);
    return OK;
}

Status meGetStates(ModelInstance *comp, const char *function, double x[], size_t nx) {
    if (!stateAllowed(comp, function, ME_QUERY) || !stateCount(comp, function, x, nx)) return Error;
    getContinuousStates(comp, x);
    return OK;
}

Status meGetDerivatives(ModelInstance *comp, const char *function, double dx[], size_t nx) {
    if (!stateAllowed(comp, function, ME_QUERY) || !stateCount(comp, function, dx, nx)) return Error;
    return getDerivatives(comp, dx);
}

Status meGetNominals(ModelInstance *comp, const char *function, double x[], size_t nx) {
    if (!stateCount(comp, function, x, nx)) return Error;
#ifdef STATE_NOMINAL /* a model's own nominals (the tests' Room reports 0, as some exports do) */
    for (size_t i = 0; i < nx; i++) x[i] = STATE_NOMINAL;
#else
    for (size_t i = 0; i < nx; i++) x[i] = 1.0;
#endif
    return OK;
}
#endif
