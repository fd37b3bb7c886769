/* The FMI 3.0 co-simulation API over the shared glue (instance.c) and the same
 * model interface as fmi2.c (model.h).  Float64, Int32 and Boolean variables map to the model's real,
 * integer and boolean accessors, Float32 and the other integer types to the typed ones
 * of model.h; model exchange where config.h defines MODEL_EXCHANGE.  Strings, Binaries, scheduled
 * execution, clocks and event mode are not offered by these models and return
 * fmi3Error with a logged message.  Every misuse returns fmi3Error and logs
 * through the importer's callback instead of crashing the host. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

#define ALL_STATES (Instantiated | InitializationMode | StepComplete | Terminated | EventMode | ContinuousTimeMode)
#define RUNNING (StepComplete | EventMode | ContinuousTimeMode)

static void emit3(const ModelInstance *comp, Status status, const char *category, const char *message) {
    ((fmi3LogMessageCallback)comp->logger)(comp->environment, (fmi3Status)status, category, message);
}

static fmi3Status unsupported(fmi3Instance instance, const char *function) {
    logError((ModelInstance *)instance, "%s is not supported by this FMU.", function);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3SetDebugLogging", ALL_STATES)) return fmi3Error;
    comp->loggingOn = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0 || eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       eventModeUsed ? "This FMU does not support event mode."
                                     : "The instantiation token does not match this FMU's modelDescription.xml.");
        return NULL;
    }
    return createInstance(instanceName, instanceEnvironment, (void (*)(void))logMessage, emit3, loggingOn);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
#ifdef MODEL_EXCHANGE
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "The instantiation token does not match this FMU's modelDescription.xml.");
        return NULL;
    }
    ModelInstance *comp =
        createInstance(instanceName, instanceEnvironment, (void (*)(void))logMessage, emit3, loggingOn);
    if (comp) comp->modelExchange = true;
    return comp;
#else
    (void)instanceName;
    (void)instantiationToken;
    (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", "This FMU supports co-simulation only.");
    return NULL;
#endif
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", "This FMU supports co-simulation only.");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { freeInstance((ModelInstance *)instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3EnterInitializationMode", Instantiated)) return fmi3Error;
    if (requireFinite(comp, "startTime", startTime) != OK) return fmi3Error;
    comp->time = startTime;
    comp->stopTimeDefined = stopTimeDefined;
    comp->stopTime = stopTime;
    comp->state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3ExitInitializationMode", InitializationMode)) return fmi3Error;
    if (exitInitialization(comp) != OK) return fmi3Error;
    comp->state = comp->modelExchange ? EventMode : StepComplete;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3EnterStepMode", StepComplete)) return fmi3Error;
    return fmi3OK;  /* without event mode the instance is in Step Mode after initialisation */
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3Terminate", RUNNING)) return fmi3Error;
    comp->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3Reset", ALL_STATES)) return fmi3Error;
    resetInstance(comp);
    return fmi3OK;
}

static bool checkArrays(ModelInstance *comp, const char *function, size_t nvr, size_t nValues, const void *vr,
                        const void *values) {
    if (nvr != nValues) {
        logError(comp, "%s: %zu values for %zu scalar variables.", function, nValues, nvr);
        return false;
    }
    if (nvr == 0 || (vr && values)) return true;
    logError(comp, "%s: the value reference and value arrays must not be NULL.", function);
    return false;
}

#define GETTER(NAME, FMITYPE, CTYPE, MODELFN)                                                                 \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, FMITYPE values[],      \
                    size_t nValues) {                                                                         \
        ModelInstance *comp = (ModelInstance *)instance;                                                      \
        if (!stateAllowed(comp, #NAME, ALL_STATES)) return fmi3Error;                                              \
        if (!checkArrays(comp, #NAME, nvr, nValues, vr, values)) return fmi3Error;                            \
        for (size_t i = 0; i < nvr; i++) {                                                                    \
            CTYPE v;                                                                                          \
            if (MODELFN(comp, vr[i], &v) != OK) return fmi3Error;                                             \
            values[i] = (FMITYPE)v;                                                                           \
        }                                                                                                     \
        return fmi3OK;                                                                                        \
    }

#define SETTER(NAME, FMITYPE, CTYPE, MODELFN)                                                                 \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const FMITYPE values[], \
                    size_t nValues) {                                                                         \
        ModelInstance *comp = (ModelInstance *)instance;                                                      \
        if (!stateAllowed(comp, #NAME, Instantiated | InitializationMode | RUNNING)) return fmi3Error;             \
        if (!checkArrays(comp, #NAME, nvr, nValues, vr, values)) return fmi3Error;                            \
        for (size_t i = 0; i < nvr; i++)                                                                      \
            if (MODELFN(comp, vr[i], (CTYPE)values[i]) != OK) return fmi3Error;                               \
        return fmi3OK;                                                                                        \
    }

GETTER(fmi3GetFloat64, fmi3Float64, double, getReal)
GETTER(fmi3GetInt32, fmi3Int32, int, getInteger)
GETTER(fmi3GetBoolean, fmi3Boolean, bool, getBoolean)
SETTER(fmi3SetFloat64, fmi3Float64, double, setReal)
SETTER(fmi3SetInt32, fmi3Int32, int, setInteger)
SETTER(fmi3SetBoolean, fmi3Boolean, bool, setBoolean)

/* Types these models do not use: an empty call is fine, anything else an error. */
#define NO_GETTER(NAME, FMITYPE)                                                                              \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, FMITYPE values[],      \
                    size_t nValues) {                                                                         \
        (void)vr;                                                                                             \
        (void)values;                                                                                         \
        (void)nValues;                                                                                        \
        return nvr == 0 ? fmi3OK : unsupported(instance, #NAME " (the FMU has no variables of this type)");  \
    }
#define NO_SETTER(NAME, FMITYPE)                                                                              \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const FMITYPE values[], \
                    size_t nValues) {                                                                         \
        (void)vr;                                                                                             \
        (void)values;                                                                                         \
        (void)nValues;                                                                                        \
        return nvr == 0 ? fmi3OK : unsupported(instance, #NAME " (the FMU has no variables of this type)");  \
    }

NO_GETTER(fmi3GetString, fmi3String)
NO_SETTER(fmi3SetString, fmi3String)

/* The other numeric types go through the model's widest accessor of their kind; a value
 * the model holds outside the declared type's range is an error, never a wrapped number. */
#define RANGED_GETTER(NAME, FMITYPE, CTYPE, MODELFN, LO, HI, FORMAT)                                          \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, FMITYPE values[],      \
                    size_t nValues) {                                                                         \
        ModelInstance *comp = (ModelInstance *)instance;                                                      \
        if (!stateAllowed(comp, #NAME, ALL_STATES)) return fmi3Error;                                         \
        if (!checkArrays(comp, #NAME, nvr, nValues, vr, values)) return fmi3Error;                            \
        for (size_t i = 0; i < nvr; i++) {                                                                    \
            CTYPE v;                                                                                          \
            if (MODELFN(comp, vr[i], &v) != OK) return fmi3Error;                                             \
            if (!(v >= LO && v <= HI)) {                                                                      \
                logError(comp, #NAME ": value reference %u holds " FORMAT ", out of the type's range.", vr[i], \
                         v);                                                                                  \
                return fmi3Error;                                                                             \
            }                                                                                                 \
            values[i] = (FMITYPE)v;                                                                           \
        }                                                                                                     \
        return fmi3OK;                                                                                        \
    }

GETTER(fmi3GetFloat32, fmi3Float32, float, getFloat32)
RANGED_GETTER(fmi3GetInt8, fmi3Int8, long long, getInt64, INT8_MIN, INT8_MAX, "%lld")
RANGED_GETTER(fmi3GetInt16, fmi3Int16, long long, getInt64, INT16_MIN, INT16_MAX, "%lld")
GETTER(fmi3GetInt64, fmi3Int64, long long, getInt64)
RANGED_GETTER(fmi3GetUInt8, fmi3UInt8, unsigned long long, getUInt64, 0u, UINT8_MAX, "%llu")
RANGED_GETTER(fmi3GetUInt16, fmi3UInt16, unsigned long long, getUInt64, 0u, UINT16_MAX, "%llu")
RANGED_GETTER(fmi3GetUInt32, fmi3UInt32, unsigned long long, getUInt64, 0u, UINT32_MAX, "%llu")
GETTER(fmi3GetUInt64, fmi3UInt64, unsigned long long, getUInt64)
SETTER(fmi3SetFloat32, fmi3Float32, float, setFloat32)
SETTER(fmi3SetInt8, fmi3Int8, long long, setInt64)
SETTER(fmi3SetInt16, fmi3Int16, long long, setInt64)
SETTER(fmi3SetInt64, fmi3Int64, long long, setInt64)
SETTER(fmi3SetUInt8, fmi3UInt8, unsigned long long, setUInt64)
SETTER(fmi3SetUInt16, fmi3UInt16, unsigned long long, setUInt64)
SETTER(fmi3SetUInt32, fmi3UInt32, unsigned long long, setUInt64)
SETTER(fmi3SetUInt64, fmi3UInt64, unsigned long long, setUInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return nvr == 0 ? fmi3OK : unsupported(instance, "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)vr;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return nvr == 0 ? fmi3OK : unsupported(instance, "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)vr;
    (void)values;
    return nvr == 0 ? fmi3OK : unsupported(instance, "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)vr;
    (void)values;
    return nvr == 0 ? fmi3OK : unsupported(instance, "fmi3SetClock");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3GetFMUState", ALL_STATES)) return fmi3Error;
    if (!FMUState) return unsupported(instance, "fmi3GetFMUState with a NULL pointer");
    void *s = saveState(comp, *FMUState);
    if (!s) return fmi3Error;
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3SetFMUState", ALL_STATES)) return fmi3Error;
    if (!FMUState) return unsupported(instance, "fmi3SetFMUState with a NULL state");
    restoreState(comp, FMUState);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)instance;
    if (FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ModelInstance *comp = (ModelInstance *)instance;
    if (!stateAllowed(comp, "fmi3DoStep", StepComplete)) return fmi3Error;
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (earlyReturn) *earlyReturn = false;
    Status status = stepInstance(comp, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (lastSuccessfulTime) *lastSuccessfulTime = comp->time;
    /* a negative status (only the tests' Faulty model returns one) is passed on as it is */
    return status == OK ? fmi3OK : (int)status < 0 ? (fmi3Status)status : fmi3Error;
}

/* The rest of the FMI 3.0 API: interfaces and features these models do not offer. */
#define UNSUPPORTED1(NAME)                                                                                    \
    fmi3Status NAME(fmi3Instance instance) { return unsupported(instance, #NAME); }

UNSUPPORTED1(fmi3EnterConfigurationMode)
UNSUPPORTED1(fmi3ExitConfigurationMode)
UNSUPPORTED1(fmi3EvaluateDiscreteStates)

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    (void)size;
    return unsupported(instance, "fmi3SerializedFMUStateSize");
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    (void)FMUState;
    (void)serializedState;
    (void)size;
    return unsupported(instance, "fmi3SerializeFMUState");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    (void)serializedState;
    (void)size;
    (void)FMUState;
    return unsupported(instance, "fmi3DeserializeFMUState");
}

#define UNSUPPORTED_DERIVATIVE(NAME)                                                                          \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,            \
                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, \
                    fmi3Float64 sensitivity[], size_t nSensitivity) {                                         \
        (void)unknowns;                                                                                       \
        (void)nUnknowns;                                                                                      \
        (void)knowns;                                                                                         \
        (void)nKnowns;                                                                                        \
        (void)seed;                                                                                           \
        (void)nSeed;                                                                                          \
        (void)sensitivity;                                                                                    \
        (void)nSensitivity;                                                                                   \
        return unsupported(instance, #NAME);                                                                  \
    }

UNSUPPORTED_DERIVATIVE(fmi3GetDirectionalDerivative)
UNSUPPORTED_DERIVATIVE(fmi3GetAdjointDerivative)

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)nvr;
    (void)intervals;
    (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr;
    (void)nvr;
    (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr;
    (void)nvr;
    (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr;
    (void)nvr;
    (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

#ifdef MODEL_EXCHANGE
/* Model exchange (FMI 3.0 section 3) over the shared half in instance.c. */
#define ME_STATUS(call) ((call) == OK ? fmi3OK : fmi3Error)

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return ME_STATUS(meEnterEventMode((ModelInstance *)instance, "fmi3EnterEventMode"));
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    if (meUpdateDiscreteStates((ModelInstance *)instance, "fmi3UpdateDiscreteStates") != OK) return fmi3Error;
    fmi3Boolean *flags[] = {discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged,
                            valuesOfContinuousStatesChanged, nextEventTimeDefined};
    for (size_t i = 0; i < sizeof(flags) / sizeof(flags[0]); i++)
        if (flags[i]) *flags[i] = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return ME_STATUS(meEnterContinuousTimeMode((ModelInstance *)instance, "fmi3EnterContinuousTimeMode"));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (meCompletedIntegratorStep((ModelInstance *)instance, "fmi3CompletedIntegratorStep") != OK) return fmi3Error;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    return ME_STATUS(meSetTime((ModelInstance *)instance, "fmi3SetTime", time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    return ME_STATUS(meSetStates((ModelInstance *)instance, "fmi3SetContinuousStates", x, nx));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nx) {
    return ME_STATUS(meGetDerivatives((ModelInstance *)instance, "fmi3GetContinuousStateDerivatives", derivatives, nx));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    return ME_STATUS(meGetStates((ModelInstance *)instance, "fmi3GetContinuousStates", x, nx));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    return ME_STATUS(meGetNominals((ModelInstance *)instance, "fmi3GetNominalsOfContinuousStates", nominals, nx));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t ni) {
    (void)eventIndicators;
    return ni == 0 ? fmi3OK : unsupported(instance, "fmi3GetEventIndicators (the model has no event indicators)");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)instance;
    if (nEventIndicators) *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)instance;
    if (nContinuousStates) *nContinuousStates = NUMBER_OF_STATES;
    return fmi3OK;
}
#else
UNSUPPORTED1(fmi3EnterEventMode)
UNSUPPORTED1(fmi3EnterContinuousTimeMode)

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates (no event mode)");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep (model exchange)");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return unsupported(instance, "fmi3SetTime (model exchange)");
}

#define UNSUPPORTED_ME_ARRAY(NAME, QUAL)                                                                      \
    fmi3Status NAME(fmi3Instance instance, QUAL fmi3Float64 values[], size_t n) {                             \
        (void)values;                                                                                         \
        (void)n;                                                                                              \
        return unsupported(instance, #NAME " (model exchange)");                                              \
    }

UNSUPPORTED_ME_ARRAY(fmi3SetContinuousStates, const)
UNSUPPORTED_ME_ARRAY(fmi3GetContinuousStateDerivatives, )
UNSUPPORTED_ME_ARRAY(fmi3GetEventIndicators, )
UNSUPPORTED_ME_ARRAY(fmi3GetContinuousStates, )
UNSUPPORTED_ME_ARRAY(fmi3GetNominalsOfContinuousStates, )

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators (model exchange)");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates (model exchange)");
}

#endif

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr;
    (void)nvr;
    (void)orders;
    (void)values;
    (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition (scheduled execution)");
}
