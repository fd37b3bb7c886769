/* The FMI 1.0 API over the shared glue (instance.c): co-simulation (FMI 1.0 for
 * Co-Simulation, fmiInstantiateSlave ... fmiDoStep) and, for a model whose config.h defines
 * MODEL_EXCHANGE, model exchange (FMI 1.0 for Model Exchange, fmiInstantiateModel ...
 * fmiEventUpdate), in one binary: the model description says which one an importer uses.
 * FMI 1.0 prefixes every function with the model identifier (MODEL_IDENTIFIER_fmiDoStep);
 * the types are those of FMPy's fmi1Functions.h.  As in fmi2.c, every misuse returns
 * fmiError and logs through the importer's logger instead of crashing the host. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi1Functions.h"
#include "model.h"

#define FMI1_PASTE(a, b) a##b
#define FMI1_NAME(id, name) FMI1_PASTE(id, name)
/* The exported name of an FMI 1.0 function: the model identifier, "_", then its name. */
#define FMI1(name) FMI1_NAME(MODEL_IDENTIFIER, _##name)
/* Exported past -fvisibility=hidden (fmi1Functions.h declares only the function types). */
#define FMI1_EXPORT __attribute__((visibility("default")))

#define ALL_STATES (Instantiated | InitializationMode | StepComplete | Terminated | EventMode | ContinuousTimeMode)
#define RUNNING (StepComplete | EventMode | ContinuousTimeMode)

static void emit1(const ModelInstance *comp, Status status, const char *category, const char *message) {
    ((fmi1CallbackLogger)comp->logger)(comp->environment, comp->instanceName, (fmi1Status)status, category, "%s",
                                       message);
}

static bool checkArrays(ModelInstance *comp, const char *function, size_t n, const void *vr, const void *value) {
    if (n == 0) return true;
    if (vr && value) return true;
    logError(comp, "%s: the value reference and value arrays must not be NULL.", function);
    return false;
}

static fmi1Status unsupported(fmi1Component c, const char *function) {
    logError((ModelInstance *)c, "%s is not supported by this FMU.", function);
    return fmi1Error;
}

static ModelInstance *instantiate(fmi1String instanceName, fmi1String guid, fmi1CallbackFunctions functions,
                                  fmi1Boolean loggingOn, bool modelExchange) {
    if (!guid || strcmp(guid, INSTANTIATION_TOKEN) != 0) {
        if (functions.logger)
            functions.logger(NULL, instanceName, fmi1Error, "error",
                             "The GUID does not match this FMU's modelDescription.xml.");
        return NULL;
    }
    ModelInstance *comp =
        createInstance(instanceName, NULL, (void (*)(void))functions.logger, emit1, loggingOn != fmi1False);
    if (comp) {
        comp->environment = comp; /* FMI 1.0 passes the component itself to the logger */
        comp->modelExchange = modelExchange;
    }
    return comp;
}

FMI1_EXPORT const char *FMI1(fmiGetVersion)(void) { return "1.0"; }

FMI1_EXPORT fmi1Status FMI1(fmiSetDebugLogging)(fmi1Component c, fmi1Boolean loggingOn) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiSetDebugLogging", ALL_STATES)) return fmi1Error;
    comp->loggingOn = loggingOn != fmi1False;
    return fmi1OK;
}

#define GETTER(NAME, FMITYPE, CTYPE, MODELFN)                                                       \
    FMI1_EXPORT fmi1Status FMI1(NAME)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr, FMITYPE value[]) { \
        ModelInstance *comp = (ModelInstance *)c;                                                   \
        if (!stateAllowed(comp, #NAME, ALL_STATES)) return fmi1Error;                               \
        if (!checkArrays(comp, #NAME, nvr, vr, value)) return fmi1Error;                            \
        for (size_t i = 0; i < nvr; i++) {                                                          \
            CTYPE v;                                                                                \
            if (MODELFN(comp, vr[i], &v) != OK) return fmi1Error;                                   \
            value[i] = (FMITYPE)v;                                                                  \
        }                                                                                           \
        return fmi1OK;                                                                              \
    }

#define SETTER(NAME, FMITYPE, CTYPE, MODELFN)                                                       \
    FMI1_EXPORT fmi1Status FMI1(NAME)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr,               \
                          const FMITYPE value[]) {                                                  \
        ModelInstance *comp = (ModelInstance *)c;                                                   \
        if (!stateAllowed(comp, #NAME, Instantiated | InitializationMode | RUNNING)) return fmi1Error; \
        if (!checkArrays(comp, #NAME, nvr, vr, value)) return fmi1Error;                            \
        for (size_t i = 0; i < nvr; i++)                                                            \
            if (MODELFN(comp, vr[i], (CTYPE)value[i]) != OK) return fmi1Error;                      \
        return fmi1OK;                                                                              \
    }

GETTER(fmiGetReal, fmi1Real, double, getReal)
GETTER(fmiGetInteger, fmi1Integer, int, getInteger)
GETTER(fmiGetBoolean, fmi1Boolean, bool, getBoolean)
SETTER(fmiSetReal, fmi1Real, double, setReal)
SETTER(fmiSetInteger, fmi1Integer, int, setInteger)
SETTER(fmiSetBoolean, fmi1Boolean, bool, setBoolean)

FMI1_EXPORT fmi1Status FMI1(fmiGetString)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr, fmi1String value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi1OK : unsupported(c, "fmiGetString (the FMU has no String variables)");
}

FMI1_EXPORT fmi1Status FMI1(fmiSetString)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr, const fmi1String value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi1OK : unsupported(c, "fmiSetString (the FMU has no String variables)");
}

/* -- FMI 1.0 for Co-Simulation ------------------------------------------------------------ */

FMI1_EXPORT const char *FMI1(fmiGetTypesPlatform)(void) { return "standard32"; }

FMI1_EXPORT fmi1Component FMI1(fmiInstantiateSlave)(fmi1String instanceName, fmi1String fmuGUID, fmi1String fmuLocation,
                                        fmi1String mimeType, fmi1Real timeout, fmi1Boolean visible,
                                        fmi1Boolean interactive, fmi1CallbackFunctions functions,
                                        fmi1Boolean loggingOn) {
    (void)fmuLocation;
    (void)mimeType;
    (void)timeout;
    (void)visible;
    (void)interactive;
    return instantiate(instanceName, fmuGUID, functions, loggingOn, false);
}

/* Initialisation in one call (FMI 1.0 has no initialisation mode): the experiment's start
 * and, if defined, its end, then the model's initial equations. */
FMI1_EXPORT fmi1Status FMI1(fmiInitializeSlave)(fmi1Component c, fmi1Real tStart, fmi1Boolean StopTimeDefined, fmi1Real tStop) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiInitializeSlave", Instantiated)) return fmi1Error;
    if (requireFinite(comp, "tStart", tStart) != OK) return fmi1Error;
    comp->time = tStart;
    comp->stopTimeDefined = StopTimeDefined != fmi1False;
    comp->stopTime = tStop;
    comp->state = InitializationMode;
    if (exitInitialization(comp) != OK) return fmi1Error;
    comp->state = StepComplete;
    return fmi1OK;
}

FMI1_EXPORT fmi1Status FMI1(fmiTerminateSlave)(fmi1Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiTerminateSlave", RUNNING)) return fmi1Error;
    comp->state = Terminated;
    return fmi1OK;
}

FMI1_EXPORT fmi1Status FMI1(fmiResetSlave)(fmi1Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiResetSlave", ALL_STATES)) return fmi1Error;
    resetInstance(comp);
    return fmi1OK;
}

FMI1_EXPORT void FMI1(fmiFreeSlaveInstance)(fmi1Component c) { freeInstance((ModelInstance *)c); }

FMI1_EXPORT fmi1Status FMI1(fmiSetRealInputDerivatives)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr,
                                            const fmi1Integer order[], const fmi1Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmiSetRealInputDerivatives (inputs are held, not interpolated)");
}

FMI1_EXPORT fmi1Status FMI1(fmiGetRealOutputDerivatives)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr,
                                             const fmi1Integer order[], fmi1Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmiGetRealOutputDerivatives");
}

FMI1_EXPORT fmi1Status FMI1(fmiCancelStep)(fmi1Component c) { return unsupported(c, "fmiCancelStep (doStep is synchronous)"); }

FMI1_EXPORT fmi1Status FMI1(fmiDoStep)(fmi1Component c, fmi1Real currentCommunicationPoint, fmi1Real communicationStepSize,
                           fmi1Boolean newStep) {
    (void)newStep;
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiDoStep", StepComplete)) return fmi1Error;
    Status status = stepInstance(comp, "fmiDoStep", currentCommunicationPoint, communicationStepSize);
    return status == OK ? fmi1OK : (int)status < 0 ? (fmi1Status)status : fmi1Error;
}

FMI1_EXPORT fmi1Status FMI1(fmiGetStatus)(fmi1Component c, const fmi1StatusKind s, fmi1Status *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmiGetStatus");
}

FMI1_EXPORT fmi1Status FMI1(fmiGetRealStatus)(fmi1Component c, const fmi1StatusKind s, fmi1Real *value) {
    ModelInstance *comp = (ModelInstance *)c;
    if (s == fmi1LastSuccessfulTime && comp && value) {
        *value = comp->time;
        return fmi1OK;
    }
    return unsupported(c, "fmiGetRealStatus for this status kind");
}

FMI1_EXPORT fmi1Status FMI1(fmiGetIntegerStatus)(fmi1Component c, const fmi1StatusKind s, fmi1Integer *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmiGetIntegerStatus");
}

FMI1_EXPORT fmi1Status FMI1(fmiGetBooleanStatus)(fmi1Component c, const fmi1StatusKind s, fmi1Boolean *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmiGetBooleanStatus");
}

FMI1_EXPORT fmi1Status FMI1(fmiGetStringStatus)(fmi1Component c, const fmi1StatusKind s, fmi1String *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmiGetStringStatus");
}

#ifdef MODEL_EXCHANGE
/* -- FMI 1.0 for Model Exchange (over the shared half in instance.c) ------------------------
 * FMI 1.0 has no event and continuous-time modes: after fmiInitialize the instance is in
 * ContinuousTimeMode, and fmiEventUpdate runs the model's discrete update in place. */
#define ME_STATUS(call) ((call) == OK ? fmi1OK : fmi1Error)

FMI1_EXPORT const char *FMI1(fmiGetModelTypesPlatform)(void) { return "standard32"; }

FMI1_EXPORT fmi1Component FMI1(fmiInstantiateModel)(fmi1String instanceName, fmi1String GUID, fmi1CallbackFunctions functions,
                                        fmi1Boolean loggingOn) {
    return instantiate(instanceName, GUID, functions, loggingOn, true);
}

FMI1_EXPORT void FMI1(fmiFreeModelInstance)(fmi1Component c) { freeInstance((ModelInstance *)c); }

FMI1_EXPORT fmi1Status FMI1(fmiSetTime)(fmi1Component c, fmi1Real time) {
    ModelInstance *comp = (ModelInstance *)c;
    if (comp && comp->state == Instantiated) { /* before fmiInitialize: the start time */
        if (requireFinite(comp, "time", time) != OK) return fmi1Error;
        comp->time = time;
        return fmi1OK;
    }
    return ME_STATUS(meSetTime(comp, "fmiSetTime", time));
}

FMI1_EXPORT fmi1Status FMI1(fmiSetContinuousStates)(fmi1Component c, const fmi1Real x[], size_t nx) {
    return ME_STATUS(meSetStates((ModelInstance *)c, "fmiSetContinuousStates", x, nx));
}

FMI1_EXPORT fmi1Status FMI1(fmiCompletedIntegratorStep)(fmi1Component c, fmi1Boolean *callEventUpdate) {
    if (!callEventUpdate) return unsupported(c, "fmiCompletedIntegratorStep with a NULL output");
    if (meCompletedIntegratorStep((ModelInstance *)c, "fmiCompletedIntegratorStep") != OK) return fmi1Error;
    *callEventUpdate = fmi1False;
    return fmi1OK;
}

static void noEvents(fmi1EventInfo *eventInfo) {
    eventInfo->iterationConverged = fmi1True;
    eventInfo->stateValueReferencesChanged = fmi1False;
    eventInfo->stateValuesChanged = fmi1False;
    eventInfo->terminateSimulation = fmi1False;
    eventInfo->upcomingTimeEvent = fmi1False;
    eventInfo->nextEventTime = 0.0;
}

FMI1_EXPORT fmi1Status FMI1(fmiInitialize)(fmi1Component c, fmi1Boolean toleranceControlled, fmi1Real relativeTolerance,
                               fmi1EventInfo *eventInfo) {
    (void)toleranceControlled;
    (void)relativeTolerance;
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiInitialize", Instantiated)) return fmi1Error;
    if (!eventInfo) return unsupported(c, "fmiInitialize with a NULL event info");
    comp->state = InitializationMode;
    if (exitInitialization(comp) != OK) return fmi1Error;
    comp->state = ContinuousTimeMode;
    noEvents(eventInfo);
    return fmi1OK;
}

FMI1_EXPORT fmi1Status FMI1(fmiGetDerivatives)(fmi1Component c, fmi1Real derivatives[], size_t nx) {
    return ME_STATUS(meGetDerivatives((ModelInstance *)c, "fmiGetDerivatives", derivatives, nx));
}

FMI1_EXPORT fmi1Status FMI1(fmiGetEventIndicators)(fmi1Component c, fmi1Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    return ni == 0 ? fmi1OK : unsupported(c, "fmiGetEventIndicators (the model has no event indicators)");
}

FMI1_EXPORT fmi1Status FMI1(fmiEventUpdate)(fmi1Component c, fmi1Boolean intermediateResults, fmi1EventInfo *eventInfo) {
    (void)intermediateResults;
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiEventUpdate", ContinuousTimeMode)) return fmi1Error;
    if (!eventInfo) return unsupported(c, "fmiEventUpdate with a NULL event info");
    eventUpdate(comp);
    noEvents(eventInfo);
    return fmi1OK;
}

FMI1_EXPORT fmi1Status FMI1(fmiGetContinuousStates)(fmi1Component c, fmi1Real states[], size_t nx) {
    return ME_STATUS(meGetStates((ModelInstance *)c, "fmiGetContinuousStates", states, nx));
}

FMI1_EXPORT fmi1Status FMI1(fmiGetNominalContinuousStates)(fmi1Component c, fmi1Real x_nominal[], size_t nx) {
    return ME_STATUS(meGetNominals((ModelInstance *)c, "fmiGetNominalContinuousStates", x_nominal, nx));
}

FMI1_EXPORT fmi1Status FMI1(fmiGetStateValueReferences)(fmi1Component c, fmi1ValueReference vrx[], size_t nx) {
    (void)vrx;
    (void)nx;
    return unsupported(c, "fmiGetStateValueReferences");
}

FMI1_EXPORT fmi1Status FMI1(fmiTerminate)(fmi1Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmiTerminate", RUNNING)) return fmi1Error;
    comp->state = Terminated;
    return fmi1OK;
}
#endif
