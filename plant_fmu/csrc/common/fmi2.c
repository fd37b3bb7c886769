/* The FMI 2.0 co-simulation API over the shared glue (instance.c), and model exchange
 * for a model whose config.h defines MODEL_EXCHANGE: the state machines and get/set
 * dispatch.  Written once; a model adds only config.h and model.c (see model.h).  Every
 * misuse returns fmi2Error and logs through the importer's logger instead of crashing
 * the host. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

#define ALL_STATES (Instantiated | InitializationMode | StepComplete | Terminated | EventMode | ContinuousTimeMode)
#define RUNNING (StepComplete | EventMode | ContinuousTimeMode)

static void emit2(const ModelInstance *comp, Status status, const char *category, const char *message) {
    ((fmi2CallbackLogger)comp->logger)(comp->environment, comp->instanceName, (fmi2Status)status, category, "%s",
                                       message);
}

static bool checkArrays(ModelInstance *comp, const char *function, size_t n, const void *vr, const void *value) {
    if (n == 0) return true;
    if (vr && value) return true;
    logError(comp, "%s: the value reference and value arrays must not be NULL.", function);
    return false;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
#ifdef MODEL_EXCHANGE
    bool typeOffered = fmuType == fmi2CoSimulation || fmuType == fmi2ModelExchange;
#else
    bool typeOffered = fmuType == fmi2CoSimulation;
#endif
    if (!typeOffered || !fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        if (logger)
            logger(functions->componentEnvironment, instanceName, fmi2Error,
                   "logStatusError",
                   !typeOffered
                       ? "This FMU supports co-simulation only."
                       : "The GUID does not match this FMU's modelDescription.xml.");
        return NULL;
    }
    ModelInstance *comp = createInstance(instanceName, functions ? functions->componentEnvironment : NULL,
                                         (void (*)(void))logger, emit2, loggingOn);
    if (comp) comp->modelExchange = fmuType == fmi2ModelExchange;
    return comp;
}

void fmi2FreeInstance(fmi2Component c) { freeInstance((ModelInstance *)c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2SetDebugLogging", ALL_STATES)) return fmi2Error;
    comp->loggingOn = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2SetupExperiment", Instantiated)) return fmi2Error;
    if (requireFinite(comp, "startTime", startTime) != OK) return fmi2Error;
    comp->time = startTime;
    comp->stopTimeDefined = stopTimeDefined != fmi2False;
    comp->stopTime = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2EnterInitializationMode", Instantiated)) return fmi2Error;
    comp->state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2ExitInitializationMode", InitializationMode))
        return fmi2Error;
    if (exitInitialization(comp) != OK) return fmi2Error;
    comp->state = comp->modelExchange ? EventMode : StepComplete;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2Terminate", RUNNING)) return fmi2Error;
    comp->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2Reset", ALL_STATES)) return fmi2Error;
    resetInstance(comp);
    return fmi2OK;
}

#define GETTER(NAME, FMITYPE, CTYPE, MODELFN)                                      \
    fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                    FMITYPE value[]) {                                             \
        ModelInstance *comp = (ModelInstance *)c;                                  \
        if (!stateAllowed(comp, #NAME, ALL_STATES)) return fmi2Error;                   \
        if (!checkArrays(comp, #NAME, nvr, vr, value)) return fmi2Error;           \
        for (size_t i = 0; i < nvr; i++) {                                         \
            CTYPE v;                                                               \
            if (MODELFN(comp, vr[i], &v) != OK) return fmi2Error;                  \
            value[i] = (FMITYPE)v;                                                 \
        }                                                                          \
        return fmi2OK;                                                             \
    }

#define SETTER(NAME, FMITYPE, CTYPE, MODELFN)                                      \
    fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                    const FMITYPE value[]) {                                       \
        ModelInstance *comp = (ModelInstance *)c;                                  \
        if (!stateAllowed(comp, #NAME, Instantiated | InitializationMode | RUNNING)) \
            return fmi2Error;                                                      \
        if (!checkArrays(comp, #NAME, nvr, vr, value)) return fmi2Error;           \
        for (size_t i = 0; i < nvr; i++)                                           \
            if (MODELFN(comp, vr[i], (CTYPE)value[i]) != OK) return fmi2Error;     \
        return fmi2OK;                                                             \
    }

GETTER(fmi2GetReal, fmi2Real, double, getReal)
GETTER(fmi2GetInteger, fmi2Integer, int, getInteger)
GETTER(fmi2GetBoolean, fmi2Boolean, bool, getBoolean)
SETTER(fmi2SetReal, fmi2Real, double, setReal)
SETTER(fmi2SetInteger, fmi2Integer, int, setInteger)
SETTER(fmi2SetBoolean, fmi2Boolean, bool, setBoolean)

static fmi2Status unsupported(fmi2Component c, const char *function) {
    logError((ModelInstance *)c, "%s is not supported by this FMU.", function);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return unsupported(c, "fmi2GetString (the FMU has no String variables)");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return unsupported(c, "fmi2SetString (the FMU has no String variables)");
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2GetFMUstate", ALL_STATES)) return fmi2Error;
    if (!FMUstate) return unsupported(c, "fmi2GetFMUstate with a NULL pointer");
    void *s = saveState(comp, *FMUstate);
    if (!s) return fmi2Error;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2SetFMUstate", ALL_STATES)) return fmi2Error;
    if (!FMUstate) return unsupported(c, "fmi2SetFMUstate with a NULL state");
    restoreState(comp, FMUstate);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)c;
    if (FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate,
                                      size_t *size) {
    (void)FMUstate;
    (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                        const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives (inputs are held, not "
                          "interpolated)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ModelInstance *comp = (ModelInstance *)c;
    if (!stateAllowed(comp, "fmi2DoStep", StepComplete)) return fmi2Error;
    Status status = stepInstance(comp, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
    return status == OK ? fmi2OK : (int)status < 0 ? (fmi2Status)status : fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return unsupported(c, "fmi2CancelStep (doStep is synchronous)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *comp = (ModelInstance *)c;
    if (s == fmi2LastSuccessfulTime && comp && value) {
        *value = comp->time;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus for this status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s,
                                fmi2Integer *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s,
                                fmi2Boolean *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s,
                               fmi2String *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}

#ifdef MODEL_EXCHANGE
/* Model exchange (FMI 2.0.4 chapter 3) over the shared half in instance.c. */
#define ME_STATUS(call) ((call) == OK ? fmi2OK : fmi2Error)

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return ME_STATUS(meEnterEventMode((ModelInstance *)c, "fmi2EnterEventMode"));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    if (!eventInfo) return unsupported(c, "fmi2NewDiscreteStates with a NULL event info");
    if (meUpdateDiscreteStates((ModelInstance *)c, "fmi2NewDiscreteStates") != OK) return fmi2Error;
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return ME_STATUS(meEnterContinuousTimeMode((ModelInstance *)c, "fmi2EnterContinuousTimeMode"));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation) return unsupported(c, "fmi2CompletedIntegratorStep with NULL outputs");
    if (meCompletedIntegratorStep((ModelInstance *)c, "fmi2CompletedIntegratorStep") != OK) return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    return ME_STATUS(meSetTime((ModelInstance *)c, "fmi2SetTime", time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return ME_STATUS(meSetStates((ModelInstance *)c, "fmi2SetContinuousStates", x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    return ME_STATUS(meGetDerivatives((ModelInstance *)c, "fmi2GetDerivatives", derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    return ni == 0 ? fmi2OK : unsupported(c, "fmi2GetEventIndicators (the model has no event indicators)");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return ME_STATUS(meGetStates((ModelInstance *)c, "fmi2GetContinuousStates", x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    return ME_STATUS(meGetNominals((ModelInstance *)c, "fmi2GetNominalsOfContinuousStates", x_nominal, nx));
}
#endif
