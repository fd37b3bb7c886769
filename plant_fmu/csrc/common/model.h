/* Interface between the shared FMI glue (fmi2.c for FMI 2.0, fmi3.c for FMI 3.0)
 * and one model (model.c).
 *
 * Each model folder provides config.h (MODEL_IDENTIFIER, INSTANTIATION_TOKEN,
 * the ValueReference enum and the ModelData struct) and model.c (start values,
 * physics, get/set by value reference).  The glue is written once per FMI version
 * and the model does not depend on the version.
 */
#ifndef ONOFF_MODEL_H
#define ONOFF_MODEL_H

#include <stdbool.h>
#include <stddef.h>
#include "config.h"

typedef unsigned int ValueRef;

typedef enum { OK = 0, Warning = 1, Discard = 2, Error = 3, Fatal = 4 } Status;

/* The state machines of co-simulation (FMI 2.0.4 section 4.2.4; FMI 3.0 section 4.2:
 * StepComplete is FMI 2.0's name for FMI 3.0's Step Mode) and of model exchange
 * (FMI 2.0.4 section 3.2.3: Event Mode and Continuous-Time Mode). */
typedef enum {
    Instantiated = 1 << 0,
    InitializationMode = 1 << 1,
    StepComplete = 1 << 2,
    Terminated = 1 << 3,
    EventMode = 1 << 4,
    ContinuousTimeMode = 1 << 5
} ModelState;

struct ModelInstance;
/* Hands one formatted message to the importer's logger (set by the FMI 2.0 or 3.0 glue). */
typedef void (*EmitMessage)(const struct ModelInstance *comp, Status status, const char *category,
                            const char *message);

typedef struct ModelInstance {
    const char *instanceName;
    void *environment;     /* the importer's component / instance environment */
    void (*logger)(void);  /* the importer's logger, cast back by the glue's emit */
    EmitMessage emit;
    bool loggingOn;
    bool modelExchange; /* instantiated for model exchange (else co-simulation) */
    ModelState state;
    double time;
    double stopTime;      /* the experiment's end, as the importer defined it at set-up ... */
    bool stopTimeDefined; /* ... if it did (FMI 2.0 fmi2SetupExperiment, FMI 3.0 EnterInitializationMode) */
    ModelData data;
} ModelInstance;

/* Provided by instance.c, the version-independent part of the glue. */
void logError(ModelInstance *comp, const char *format, ...);
void logEvent(ModelInstance *comp, const char *format, ...);
/* Parameters may be set only before initialisation ends (causality parameter,
 * variability fixed). */
bool parametersSettable(const ModelInstance *comp);
/* Rejects NaN and +-Inf with a logged error naming the variable. */
Status requireFinite(ModelInstance *comp, const char *name, double value);
/* Writes a fixed parameter: only before initialisation ends, and only a finite value. */
Status setParameter(ModelInstance *comp, const char *name, double *target, double value);
/* True if the instance is in one of ``states``; else logs that ``function`` is not allowed now. */
bool stateAllowed(ModelInstance *comp, const char *function, int states);
/* A new instance in state Instantiated with the model's start values (NULL if out of memory). */
ModelInstance *createInstance(const char *instanceName, void *environment, void (*logger)(void),
                              EmitMessage emit, bool loggingOn);
void freeInstance(ModelInstance *comp);
/* Back to the start values (FMI Reset). */
void resetInstance(ModelInstance *comp);
/* One communication step from t by h, after checking both (FMI DoStep). */
Status stepInstance(ModelInstance *comp, const char *function, double t, double h);
/* FMU state: a copy of the model data, time and state machine. */
void *saveState(ModelInstance *comp, void *reuse);
void restoreState(ModelInstance *comp, const void *state);

/* Provided by model.c. */
void setStartValues(ModelInstance *comp);
Status exitInitialization(ModelInstance *comp);
/* Provided by model.c where config.h defines GET_REAL, SET_REAL, ..., else by instance.c
 * (an error for every value reference). */
Status getReal(ModelInstance *comp, ValueRef vr, double *value);
Status setReal(ModelInstance *comp, ValueRef vr, double value);
Status getInteger(ModelInstance *comp, ValueRef vr, int *value);
Status setInteger(ModelInstance *comp, ValueRef vr, int value);
Status getBoolean(ModelInstance *comp, ValueRef vr, bool *value);
Status setBoolean(ModelInstance *comp, ValueRef vr, bool value);
/* FMI 3.0's other numeric types (fmi3.c only): Float32; the signed integers Int8, Int16,
 * Int64 and Enumeration (which FMI 3.0 reads and writes as Int64); the unsigned UInt8 to
 * UInt64.  The glue widens each value on the way in and checks the range of the declared
 * type on the way out.  A model defines GET_FLOAT32, SET_INT64, ... for those it has. */
Status getFloat32(ModelInstance *comp, ValueRef vr, float *value);
Status setFloat32(ModelInstance *comp, ValueRef vr, float value);
Status getInt64(ModelInstance *comp, ValueRef vr, long long *value);
Status setInt64(ModelInstance *comp, ValueRef vr, long long value);
Status getUInt64(ModelInstance *comp, ValueRef vr, unsigned long long *value);
Status setUInt64(ModelInstance *comp, ValueRef vr, unsigned long long value);
/* Advance the physics by h > 0 with the inputs held (zero-order hold). */
Status doStepModel(ModelInstance *comp, double h);

#ifdef MODEL_EXCHANGE
/* Model exchange (fmi2.c), for a model whose config.h defines MODEL_EXCHANGE and
 * NUMBER_OF_STATES: the continuous states, their derivatives dx/dt at the current time,
 * states and inputs, and the discrete update at an event (FMI 2.0.4 section 3.1:
 * fmi2GetContinuousStates, fmi2GetDerivatives, fmi2NewDiscreteStates). */
void getContinuousStates(ModelInstance *comp, double x[]);
void setContinuousStates(ModelInstance *comp, const double x[]);
Status getDerivatives(ModelInstance *comp, double dx[]);
void eventUpdate(ModelInstance *comp);

/* Provided by instance.c: the version-independent half of model exchange, each checking
 * the state machine (``function`` names the FMI call in messages) and its arguments. */
Status meEnterEventMode(ModelInstance *comp, const char *function);
Status meUpdateDiscreteStates(ModelInstance *comp, const char *function);
Status meEnterContinuousTimeMode(ModelInstance *comp, const char *function);
Status meCompletedIntegratorStep(ModelInstance *comp, const char *function);
Status meSetTime(ModelInstance *comp, const char *function, double time);
Status meSetStates(ModelInstance *comp, const char *function, const double x[], size_t nx);
Status meGetStates(ModelInstance *comp, const char *function, double x[], size_t nx);
Status meGetDerivatives(ModelInstance *comp, const char *function, double dx[], size_t nx);
Status meGetNominals(ModelInstance *comp, const char *function, double x[], size_t nx);
#endif

#endif
