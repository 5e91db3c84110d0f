/*
 * fmi3.c: the FMI 3.0 co-simulation face of the loader, the Linux binary of every abs-cosim FMI 3.0 FMU
 * (binaries/x86_64-linux/<modelIdentifier>.so). It exports every FMI 3.0 function; those the FMUs
 * offer are forwarded to pythonfmu3's export library (binaries/x86_64-linux/pythonfmu3_export.so) after
 * interpreter.c made sure a Python runs in the process. What it adds around pythonfmu3 0.3.4
 * (docs/PYTHONFMU.md):
 *
 *  - Every function the FMUs do not offer (Model Exchange, Scheduled Execution, event mode, clocks,
 *    configuration mode, serialised states, the types without variables, derivatives) returns
 *    fmi3Error with a message: pythonfmu3 throws a C++ exception out of most of them, which aborts
 *    the host.
 *  - fmi3DoStep always writes eventHandlingNeeded, terminateSimulation and earlyReturn.
 *  - A get or set whose number of values is not the number of value references (every variable is a
 *    scalar) is refused: pythonfmu3 would read or write past the end of its lists.
 *  - When instantiation cannot succeed it says why through the host's logger (no Python found, numpy
 *    missing, or the Python exception of the FMU's script with its traceback), and returns NULL.
 *  - After a call returns fmi3Fatal, nothing reaches pythonfmu3 for that instance any more: calls
 *    return fmi3Error (logged), and fmi3FreeInstance only forgets the instance.
 *  - The FMI 3.0 call contract (contract.c): a call out of order, an unknown or mistyped value
 *    reference, an FMU state the instance did not issue or already freed are refused with fmi3Error
 *    and a message, and change nothing. fmi3FreeInstance frees the states the host left.
 *
 * Built by cosim/build.py with interpreter.c, contract.c and the FMI 3.0 headers fmpy ships.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "contract.h"
#include "fmi3Functions.h"
#include "interpreter.h"

#define EXPORT_LIBRARY "pythonfmu3_export.so"
#define PLATFORM_DIR "x86_64-linux"
#define MESSAGE_SIZE 16384

/* ---- pythonfmu3's library ----------------------------------------------------------------------- */
static struct {
    fmi3InstantiateCoSimulationTYPE *InstantiateCoSimulation;
    fmi3FreeInstanceTYPE *FreeInstance;
    fmi3SetDebugLoggingTYPE *SetDebugLogging;
    fmi3EnterInitializationModeTYPE *EnterInitializationMode;
    fmi3ExitInitializationModeTYPE *ExitInitializationMode;
    fmi3TerminateTYPE *Terminate;
    fmi3ResetTYPE *Reset;
    fmi3GetFloat64TYPE *GetFloat64;
    fmi3GetInt32TYPE *GetInt32;
    fmi3GetBooleanTYPE *GetBoolean;
    fmi3GetStringTYPE *GetString;
    fmi3SetFloat64TYPE *SetFloat64;
    fmi3SetInt32TYPE *SetInt32;
    fmi3SetBooleanTYPE *SetBoolean;
    fmi3SetStringTYPE *SetString;
    fmi3GetFMUStateTYPE *GetFMUState;
    fmi3SetFMUStateTYPE *SetFMUState;
    fmi3FreeFMUStateTYPE *FreeFMUState;
    fmi3DoStepTYPE *DoStep;
} real;

static int bind_pythonfmu3(void *lib, Text *why) {
#define BIND(field) (*(void **)&real.field = dlsym(lib, "fmi3" #field))
    BIND(InstantiateCoSimulation); BIND(FreeInstance); BIND(SetDebugLogging); BIND(EnterInitializationMode);
    BIND(ExitInitializationMode); BIND(Terminate); BIND(Reset);
    BIND(GetFloat64); BIND(GetInt32); BIND(GetBoolean); BIND(GetString);
    BIND(SetFloat64); BIND(SetInt32); BIND(SetBoolean); BIND(SetString);
    BIND(GetFMUState); BIND(SetFMUState); BIND(FreeFMUState); BIND(DoStep);
#undef BIND
    void **all = (void **)&real;
    for (size_t i = 0; i < sizeof real / sizeof(void *); i++) {
        if (!all[i]) {
            text_add(why, EXPORT_LIBRARY " is not pythonfmu3's export library (fmi3 functions missing)");
            return 0;
        }
    }
    return 1;
}

/* ---- one instance ------------------------------------------------------------------------------- */
#define MAGIC 0x41425333u /* "ABS3" */
typedef struct {
    unsigned magic;
    fmi3Instance inner;                /* pythonfmu3's instance */
    int fatal;                         /* a call returned fmi3Fatal: nothing reaches pythonfmu3 any more */
    int capturing;                     /* inside instantiation: pythonfmu3's messages are held back */
    Text captured;                     /* what pythonfmu3 logged while capturing */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback logger;     /* the host's */
    char *name;
    Contract contract;                 /* phase, value references, FMU states */
} Instance;

static const char *status_category(fmi3Status s) {
    switch (s) {
    case fmi3Warning: return "logStatusWarning";
    case fmi3Discard: return "logStatusDiscard";
    case fmi3Error: return "logStatusError";
    case fmi3Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

/* Log through the host's logger (FMI 3.0 passes the message as it is, without formatting). */
static void say(fmi3LogMessageCallback logger, fmi3InstanceEnvironment env, fmi3Status status, const char *fmt,
                ...) {
    char *text = malloc(MESSAGE_SIZE);
    const char *shown = "abs_cosim_loader: out of memory while writing a message";
    if (text) {
        va_list args;
        va_start(args, fmt);
        vsnprintf(text, MESSAGE_SIZE, fmt, args);
        va_end(args);
        shown = text;
    }
    if (logger) logger(env, status, status_category(status), shown);
    else fprintf(stderr, "%s\n", shown);
    free(text);
}

/* pythonfmu3's messages, passed on unchanged; held back while the instance is made. */
static void relay_logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    Instance *in = (Instance *)env;
    if (in->capturing) {
        text_add(&in->captured, "%s%s", in->captured.n ? "\n" : "", message ? message : "");
        return;
    }
    if (in->logger) in->logger(in->environment, status, category, message);
}

static Instance *new_instance(const char *name, fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                              Text *why) {
    Instance *in = calloc(1, sizeof *in);
    if (!in || !(in->name = strdup(name))) {
        text_add(why, "out of memory allocating the instance");
        free(in);
        return NULL;
    }
    in->magic = MAGIC;
    in->environment = env;
    in->logger = logger;
    return in;
}

static void delete_instance(Instance *in) {
    if (!in) return;
    in->magic = 0;
    contract_free(&in->contract);
    text_free(&in->captured);
    free(in->name);
    free(in);
}

/* ---- the FMI functions ---------------------------------------------------------------------------- */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment environment,
                                         fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    const char *name = instanceName ? instanceName : "";
    Text why = {0};
    char *resources = NULL, *traceback = NULL;
    Instance *in = NULL, *made = NULL;
    if (eventModeUsed) {
        text_add(&why, "event mode is not offered (hasEventMode = false)");
        goto cleanup;
    }
    if (!(resources = resource_folder(resourcePath, &why))) goto cleanup;
    if (!export_library(resources, PLATFORM_DIR, EXPORT_LIBRARY, bind_pythonfmu3, &why)) goto cleanup;
    if (!(in = new_instance(name, environment, logMessage, &why))) goto cleanup;
    in->capturing = 1;
    /* logging on while pythonfmu3 instantiates, so that it reports why it failed; set back after */
    in->inner = real.InstantiateCoSimulation(instanceName, instantiationToken, resources, visible, fmi3True,
                                             fmi3False, fmi3False, requiredIntermediateVariables,
                                             nRequiredIntermediateVariables, in, relay_logger, NULL);
    in->capturing = 0;
    if (!in->inner) {
        traceback = script_traceback(resources);
        text_add(&why, "the FMU's Python code raised an exception (Python: %s)\n%s%s%s", python_in_use(),
                 in->captured.n ? text_str(&in->captured) : "pythonfmu3 gave no message",
                 traceback ? "\nImporting the FMU's script again gives:\n" : "", traceback ? traceback : "");
        goto cleanup;
    }
    real.SetDebugLogging(in->inner, loggingOn, 0, NULL);
    in->contract.phase = INSTANTIATED;
    in->contract.variables = variables_of(resources);
    if (in->captured.n && loggingOn && logMessage) /* not expected on success; passed on as pythonfmu3 would */
        logMessage(environment, fmi3OK, "logAll", text_str(&in->captured));
    text_free(&in->captured);
    (void)earlyReturnAllowed; /* never returns early: no intermediate update */
    (void)intermediateUpdate;
    made = in;
    in = NULL;
cleanup:
    if (!made) say(logMessage, environment, fmi3Error, "fmi3InstantiateCoSimulation failed (%s): %s", name,
                   text_str(&why));
    delete_instance(in);
    free(traceback);
    free(resources);
    text_free(&why);
    return made;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    say(logMessage, instanceEnvironment, fmi3Error, "fmi3InstantiateModelExchange refused (%s): this FMU supports "
        "co-simulation only", instanceName ? instanceName : "");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    say(logMessage, instanceEnvironment, fmi3Error, "fmi3InstantiateScheduledExecution refused (%s): this FMU "
        "supports co-simulation only", instanceName ? instanceName : "");
    return NULL;
}

/* The instance behind c, or NULL when c is not one (reported on stderr: there is no logger to use). */
static Instance *instance_of(fmi3Instance c, const char *function) {
    Instance *in = (Instance *)c;
    if (!in || in->magic != MAGIC) {
        fprintf(stderr, "abs_cosim_loader: %s called with an invalid instance\n", function);
        return NULL;
    }
    return in;
}

/* The instance behind c, or NULL (logged) when c is not one or a call already returned fmi3Fatal. */
static Instance *usable(fmi3Instance c, const char *function) {
    Instance *in = instance_of(c, function);
    if (in && in->fatal) {
        say(in->logger, in->environment, fmi3Error, "%s refused (%s): an earlier call of this instance returned "
            "fmi3Fatal; FMI 3.0 allows no further call (the instance can only be freed)", function, in->name);
        return NULL;
    }
    return in;
}

/* fmi3Error with the reason, which the contract left in why. */
static fmi3Status refused(Instance *in, const char *function, Text *why) {
    say(in->logger, in->environment, fmi3Error, "%s refused (%s): %s", function, in->name, text_str(why));
    text_free(why);
    return fmi3Error;
}

/* The instance, if usable and in one of `phases` (else NULL, logged). */
static Instance *in_phase(fmi3Instance c, unsigned phases, const char *function) {
    Instance *in = usable(c, function);
    Text why = {0};
    if (in && !phase_allows(&in->contract, phases, function, &why)) {
        refused(in, function, &why);
        return NULL;
    }
    return in;
}

/* The status of a forwarded call; after fmi3Fatal nothing reaches pythonfmu3 any more, after success
 * the instance moves to phase `next` (0: stays). */
static fmi3Status seen(Instance *in, fmi3Status status, unsigned next) {
    if (status == fmi3Fatal) in->fatal = 1;
    else if (status <= fmi3Warning && next) in->contract.phase = next;
    return status;
}

/* fmi3Error with a message: the function is not offered by this FMU. */
static fmi3Status refuse(fmi3Instance c, const char *function, const char *why) {
    Instance *in = instance_of(c, function);
    if (in) say(in->logger, in->environment, fmi3Error, "%s is not supported by this FMU (%s): %s", function,
                in->name, why);
    return fmi3Error;
}

void fmi3FreeInstance(fmi3Instance c) {
    Instance *in = (Instance *)c;
    if (!in || in->magic != MAGIC) return;
    if (in->fatal) return; /* deliberately leaked: pythonfmu3 already released its objects (docs/PYTHONFMU.md) */
    while (in->contract.n_states) { /* the states the host did not free (pythonfmu3 would keep them) */
        fmi3FMUState state = in->contract.states[0];
        real.FreeFMUState(in->inner, &state);
        state_remove(&in->contract, in->contract.states[0]);
    }
    real.FreeInstance(in->inner);
    delete_instance(in);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    Instance *in = usable(c, "fmi3SetDebugLogging");
    return in ? seen(in, real.SetDebugLogging(in->inner, loggingOn, nCategories, categories), 0) : fmi3Error;
}

/* A call allowed in `phases` that leads to `next` (0: the phase stays). */
#define FORWARD(function, phases, next, params, args)                                   \
    fmi3Status fmi3##function params {                                                   \
        Instance *in = in_phase(c, phases, "fmi3" #function);                            \
        return in ? seen(in, real.function args, next) : fmi3Error;                      \
    }

FORWARD(EnterInitializationMode, INSTANTIATED, INITIALIZATION,
        (fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance, fmi3Float64 startTime,
         fmi3Boolean stopTimeDefined, fmi3Float64 stopTime),
        (in->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))
FORWARD(ExitInitializationMode, INITIALIZATION, STEPPING, (fmi3Instance c), (in->inner))
FORWARD(Terminate, STEPPING, TERMINATED, (fmi3Instance c), (in->inner))
FORWARD(Reset, ANY_PHASE, INSTANTIATED, (fmi3Instance c), (in->inner))

/* ---- FMU states: only those this instance issued and has not freed ------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    Instance *in = in_phase(c, STATE_PHASES, "fmi3GetFMUState");
    Text why = {0};
    if (!in) return fmi3Error;
    if (!state) text_add(&why, "the state argument is NULL");
    else if (*state && !state_known(&in->contract, *state))
        text_add(&why, "*FMUState is not NULL and not a state of this instance (FMI 3.0: it may only name one to "
                       "update)");
    if (why.n || why.failed) return refused(in, "fmi3GetFMUState", &why);
    fmi3FMUState old = *state, fresh = NULL;
    fmi3Status status = seen(in, real.GetFMUState(in->inner, &fresh), 0);
    if (status > fmi3Warning) return status;
    if (old) { /* pythonfmu3 makes a new one: the old one is released, as FMI 3.0 lets an FMU reuse it */
        real.FreeFMUState(in->inner, &old);
        state_remove(&in->contract, *state);
    }
    *state = fresh;
    if (!state_add(&in->contract, fresh, &why)) return refused(in, "fmi3GetFMUState", &why);
    return status;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    Instance *in = in_phase(c, STATE_PHASES, "fmi3SetFMUState");
    Text why = {0};
    if (!in) return fmi3Error;
    if (!state_known(&in->contract, state)) {
        text_add(&why, "the state is not one this instance issued and has not freed (another instance's, or a "
                       "freed one)");
        return refused(in, "fmi3SetFMUState", &why);
    }
    return seen(in, real.SetFMUState(in->inner, state), 0);
}

/* pythonfmu3 releases the state but leaves the pointer dangling: set to NULL here, as FMI 3.0 says */
fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    Instance *in = usable(c, "fmi3FreeFMUState");
    Text why = {0};
    if (!in) return fmi3Error;
    if (!state || !*state) return fmi3OK; /* FMI 3.0: a NULL state is ignored */
    if (!state_known(&in->contract, *state)) {
        text_add(&why, "the state is not one this instance issued, or it was freed already");
        return refused(in, "fmi3FreeFMUState", &why);
    }
    fmi3Status status = seen(in, real.FreeFMUState(in->inner, state), 0);
    if (status <= fmi3Warning) {
        state_remove(&in->contract, *state);
        *state = NULL;
    }
    return status;
}

/* Every variable is a scalar: as many values as value references, or pythonfmu3 reads past its lists;
 * gets in any phase, sets where the variable may be set; every value reference declared, of the type. */
#define VALUES(direction, type, kind, set, phases, ctype)                                                    \
    fmi3Status fmi3##direction##type(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, ctype values[],  \
                                     size_t nValues) {                                                        \
        Instance *in = in_phase(c, phases, "fmi3" #direction #type);                                         \
        Text why = {0};                                                                                       \
        if (!in) return fmi3Error;                                                                            \
        if (nValues != nvr)                                                                                   \
            text_add(&why, "%zu values for %zu value references (every variable of this FMU is a scalar)",    \
                     nValues, nvr);                                                                           \
        else values_allowed(&in->contract, kind, set, vr, nvr, "fmi3" #direction #type, &why);              \
        if (why.n || why.failed) return refused(in, "fmi3" #direction #type, &why);                          \
        return seen(in, real.direction##type(in->inner, vr, nvr, values, nValues), 0);                       \
    }

VALUES(Get, Float64, KIND_REAL, 0, ANY_PHASE, fmi3Float64)
VALUES(Get, Int32, KIND_INTEGER, 0, ANY_PHASE, fmi3Int32)
VALUES(Get, Boolean, KIND_BOOLEAN, 0, ANY_PHASE, fmi3Boolean)
VALUES(Get, String, KIND_STRING, 0, ANY_PHASE, fmi3String)
VALUES(Set, Float64, KIND_REAL, 1, SETTABLE, const fmi3Float64)
VALUES(Set, Int32, KIND_INTEGER, 1, SETTABLE, const fmi3Int32)
VALUES(Set, Boolean, KIND_BOOLEAN, 1, SETTABLE, const fmi3Boolean)
VALUES(Set, String, KIND_STRING, 1, SETTABLE, const fmi3String)

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance *in = in_phase(c, STEPPING, "fmi3DoStep");
    Text why = {0};
    if (!in) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        text_add(&why, "an output argument is NULL");
        return refused(in, "fmi3DoStep", &why);
    }
    /* pythonfmu3 writes terminateSimulation only sometimes, the other two never */
    *eventHandlingNeeded = *terminateSimulation = *earlyReturn = fmi3False;
    *lastSuccessfulTime = currentCommunicationPoint;
    return seen(in, real.DoStep(in->inner, currentCommunicationPoint, communicationStepSize,
                                noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded, terminateSimulation, earlyReturn,
                                lastSuccessfulTime), 0);
}

/* ---- what the FMUs do not offer: fmi3Error with a message ---------------------------------------- */
#define NO_MODE "the FMU has no event mode, clocks, configuration mode or Model Exchange interface"
#define NO_TYPE "the FMU has no variable of this type"
#define REFUSE(function, why, ...) \
    fmi3Status fmi3##function(fmi3Instance instance, __VA_ARGS__) { return refuse(instance, "fmi3" #function, why); }
#define REFUSE0(function, why) \
    fmi3Status fmi3##function(fmi3Instance instance) { return refuse(instance, "fmi3" #function, why); }
#define REFUSE_VALUES(type, ctype)                                                                          \
    REFUSE(Get##type, NO_TYPE, const fmi3ValueReference vr[], size_t nvr, ctype values[], size_t nValues)    \
    REFUSE(Set##type, NO_TYPE, const fmi3ValueReference vr[], size_t nvr, const ctype values[], size_t nValues)

REFUSE_VALUES(Float32, fmi3Float32)
REFUSE_VALUES(Int8, fmi3Int8)
REFUSE_VALUES(UInt8, fmi3UInt8)
REFUSE_VALUES(Int16, fmi3Int16)
REFUSE_VALUES(UInt16, fmi3UInt16)
REFUSE_VALUES(UInt32, fmi3UInt32)
REFUSE_VALUES(Int64, fmi3Int64)
REFUSE_VALUES(UInt64, fmi3UInt64)
REFUSE(GetBinary, NO_TYPE, const fmi3ValueReference vr[], size_t nvr, size_t sizes[], fmi3Binary values[],
       size_t nValues)
REFUSE(SetBinary, NO_TYPE, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
       const fmi3Binary values[], size_t nValues)
REFUSE(GetClock, NO_MODE, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
REFUSE(SetClock, NO_MODE, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
REFUSE(GetNumberOfVariableDependencies, "variable dependencies are not provided", fmi3ValueReference vr,
       size_t *n)
REFUSE(GetVariableDependencies, "variable dependencies are not provided", fmi3ValueReference dependent,
       size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
REFUSE(SerializedFMUStateSize, "canSerializeFMUState = false", fmi3FMUState state, size_t *size)
REFUSE(SerializeFMUState, "canSerializeFMUState = false", fmi3FMUState state, fmi3Byte bytes[], size_t size)
REFUSE(DeserializeFMUState, "canSerializeFMUState = false", const fmi3Byte bytes[], size_t size,
       fmi3FMUState *state)
REFUSE(GetDirectionalDerivative, "no derivatives are provided", const fmi3ValueReference unknowns[],
       size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
       fmi3Float64 sensitivity[], size_t nSensitivity)
REFUSE(GetAdjointDerivative, "no derivatives are provided", const fmi3ValueReference unknowns[], size_t nUnknowns,
       const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
       fmi3Float64 sensitivity[], size_t nSensitivity)
REFUSE(GetOutputDerivatives, "no derivatives are provided", const fmi3ValueReference vr[], size_t nvr,
       const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
REFUSE0(EnterEventMode, NO_MODE)
REFUSE0(EnterStepMode, NO_MODE)
REFUSE0(EnterConfigurationMode, NO_MODE)
REFUSE0(ExitConfigurationMode, NO_MODE)
REFUSE0(EvaluateDiscreteStates, NO_MODE)
REFUSE0(EnterContinuousTimeMode, NO_MODE)
REFUSE(GetIntervalDecimal, NO_MODE, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 intervals[],
       fmi3IntervalQualifier qualifiers[])
REFUSE(GetIntervalFraction, NO_MODE, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
       fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
REFUSE(GetShiftDecimal, NO_MODE, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[])
REFUSE(GetShiftFraction, NO_MODE, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
       fmi3UInt64 resolutions[])
REFUSE(SetIntervalDecimal, NO_MODE, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 intervals[])
REFUSE(SetIntervalFraction, NO_MODE, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 counters[],
       const fmi3UInt64 resolutions[])
REFUSE(SetShiftDecimal, NO_MODE, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 shifts[])
REFUSE(SetShiftFraction, NO_MODE, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 counters[],
       const fmi3UInt64 resolutions[])
REFUSE(UpdateDiscreteStates, NO_MODE, fmi3Boolean *discreteStatesNeedUpdate, fmi3Boolean *terminateSimulation,
       fmi3Boolean *nominalsOfContinuousStatesChanged, fmi3Boolean *valuesOfContinuousStatesChanged,
       fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
REFUSE(CompletedIntegratorStep, NO_MODE, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *enterEventMode,
       fmi3Boolean *terminateSimulation)
REFUSE(SetTime, NO_MODE, fmi3Float64 time)
REFUSE(SetContinuousStates, NO_MODE, const fmi3Float64 continuousStates[], size_t n)
REFUSE(GetContinuousStateDerivatives, NO_MODE, fmi3Float64 derivatives[], size_t n)
REFUSE(GetEventIndicators, NO_MODE, fmi3Float64 eventIndicators[], size_t n)
REFUSE(GetContinuousStates, NO_MODE, fmi3Float64 continuousStates[], size_t n)
REFUSE(GetNominalsOfContinuousStates, NO_MODE, fmi3Float64 nominals[], size_t n)
REFUSE(GetNumberOfEventIndicators, NO_MODE, size_t *n)
REFUSE(GetNumberOfContinuousStates, NO_MODE, size_t *n)
REFUSE(ActivateModelPartition, NO_MODE, fmi3ValueReference clockReference, fmi3Float64 activationTime)
