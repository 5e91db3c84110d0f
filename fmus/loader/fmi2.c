/*
 * fmi2.c: the FMI 2.0 co-simulation face of the loader, the Linux binary of every abs-cosim FMI 2.0
 * FMU (binaries/linux64/<modelIdentifier>.so). It exports every FMI 2.0 co-simulation function and
 * forwards it to pythonfmu's export library (binaries/linux64/pythonfmu_export.so), after
 * interpreter.c made sure a Python runs in the process. What it adds around pythonfmu 0.7.0:
 *
 *  - When instantiation cannot succeed it says why through the host's logger (status fmi2Error,
 *    category logStatusError) and returns NULL: no Python found (with every candidate tried), numpy
 *    not importable, or the Python exception of the FMU's script (pythonfmu's own message, which it
 *    drops unless logging is on, and the traceback of importing the script again).
 *  - Every local form of resource URI works (interpreter.c decodes it).
 *  - After a call returns fmi2Fatal, nothing reaches pythonfmu for that instance any more: calls
 *    return fmi2Error (logged), and fmi2FreeInstance only forgets the instance (docs/PYTHONFMU.md,
 *    "fatal errors").
 *  - The FMI 2.0 call contract (contract.c): a call out of order (fmi2DoStep before initialization), an
 *    unknown or mistyped value reference, an FMU state the instance did not issue or already freed,
 *    and the functions the FMUs do not offer (serialised states, derivatives, fmi2CancelStep) are
 *    refused with fmi2Error and a message, and change nothing; pythonfmu answered fmi2OK, or fmi2Fatal.
 *    fmi2FreeInstance frees the states the host left.
 *
 * Built by cosim/build.py (cc or `python -m ziglang cc`) with interpreter.c, contract.c and the FMI
 * 2.0 headers fmpy ships.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "contract.h"
#include "fmi2Functions.h"
#include "interpreter.h"

#define EXPORT_LIBRARY "pythonfmu_export.so"
#define PLATFORM_DIR "linux64"
#define MESSAGE_SIZE 16384

/* ---- pythonfmu's library ------------------------------------------------------------------------ */
static struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
} real;

static int bind_pythonfmu(void *lib, Text *why) {
#define BIND(field) (*(void **)&real.field = dlsym(lib, "fmi2" #field))
    BIND(Instantiate); BIND(FreeInstance); BIND(SetDebugLogging); BIND(SetupExperiment);
    BIND(EnterInitializationMode); BIND(ExitInitializationMode); BIND(Terminate); BIND(Reset);
    BIND(GetReal); BIND(GetInteger); BIND(GetBoolean); BIND(GetString);
    BIND(SetReal); BIND(SetInteger); BIND(SetBoolean); BIND(SetString);
    BIND(GetFMUstate); BIND(SetFMUstate); BIND(FreeFMUstate); BIND(SerializedFMUstateSize);
    BIND(SerializeFMUstate); BIND(DeSerializeFMUstate); BIND(GetDirectionalDerivative);
    BIND(SetRealInputDerivatives); BIND(GetRealOutputDerivatives); BIND(DoStep); BIND(CancelStep);
    BIND(GetStatus); BIND(GetRealStatus); BIND(GetIntegerStatus); BIND(GetBooleanStatus); BIND(GetStringStatus);
#undef BIND
    if (real.Instantiate && real.FreeInstance && real.DoStep && real.SetDebugLogging) return 1;
    text_add(why, EXPORT_LIBRARY " is not pythonfmu's export library (fmi2 functions missing)");
    return 0;
}

/* ---- one instance ------------------------------------------------------------------------------- */
#define MAGIC 0x41425343u /* "ABSC" */
typedef struct {
    unsigned magic;
    fmi2Component inner;               /* pythonfmu's component */
    int fatal;                         /* a call returned fmi2Fatal: nothing reaches pythonfmu any more */
    int capturing;                     /* inside fmi2Instantiate: pythonfmu's messages are held back */
    Text captured;                     /* what pythonfmu logged while capturing */
    fmi2CallbackFunctions host;        /* the host's callbacks */
    fmi2CallbackFunctions relay;       /* what pythonfmu gets: relay_logger, environment = this */
    char *name;
    Contract contract;                 /* phase, value references, FMU states */
} Instance;

static const char *status_category(fmi2Status s) {
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

/* Log through the host's logger. The text is the format itself with every '%' doubled: a host that
 * formats it (FMI 2.0) prints the text, and one that cannot read variadic arguments (fmpy's ctypes
 * logger) still gets the words. */
static void say(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *fmt, ...) {
    char *text = malloc(MESSAGE_SIZE), *escaped = malloc(2 * MESSAGE_SIZE);
    const char *shown = "abs_cosim_loader: out of memory while writing a message";
    if (text && escaped) {
        va_list args;
        va_start(args, fmt);
        vsnprintf(text, MESSAGE_SIZE, fmt, args);
        va_end(args);
        char *q = escaped;
        for (const char *p = text; *p; p++) {
            if (*p == '%') *q++ = '%';
            *q++ = *p;
        }
        *q = '\0';
        shown = escaped;
    }
    if (cb && cb->logger)
        cb->logger(cb->componentEnvironment, name ? name : "", status, status_category(status), shown);
    else
        fprintf(stderr, "[%s] %s\n", name ? name : "", text && escaped ? text : shown);
    free(text);
    free(escaped);
}

/* pythonfmu's messages: passed on unchanged (pythonfmu passes its text as the format, without
 * arguments, and so does this relay); held back while fmi2Instantiate runs. */
static void relay_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                         fmi2String message, ...) {
    Instance *in = (Instance *)env;
    if (in->capturing) {
        text_add(&in->captured, "%s%s", in->captured.n ? "\n" : "", message ? message : "");
        return;
    }
    if (in->host.logger) in->host.logger(in->host.componentEnvironment, name, status, category, message);
}

/* ---- the FMI functions ---------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

static Instance *new_instance(const char *name, const fmi2CallbackFunctions *functions, Text *why) {
    Instance *in = calloc(1, sizeof *in);
    if (!in || !(in->name = strdup(name))) {
        text_add(why, "out of memory allocating the instance");
        free(in);
        return NULL;
    }
    in->magic = MAGIC;
    if (functions) in->host = *functions;
    in->relay = in->host;
    in->relay.logger = relay_logger;
    in->relay.componentEnvironment = in;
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

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
    Text why = {0}, uri = {0};
    char *resources = NULL, *traceback = NULL;
    Instance *in = NULL, *made = NULL;
    if (fmuType != fmi2CoSimulation) {
        text_add(&why, "this FMU supports co-simulation only");
        goto cleanup;
    }
    if (!(resources = resource_folder(fmuResourceLocation, &why))) goto cleanup;
    if (!export_library(resources, PLATFORM_DIR, EXPORT_LIBRARY, bind_pythonfmu, &why)) goto cleanup;
    if (!(in = new_instance(name, functions, &why))) goto cleanup;
    text_add(&uri, "file://%s", resources);
    if (uri.failed) {
        text_add(&why, "out of memory composing the resource URI");
        goto cleanup;
    }
    in->capturing = 1;
    /* logging on while pythonfmu instantiates, so that it reports why it failed; set back after */
    in->inner = real.Instantiate(instanceName, fmuType, fmuGUID, uri.s, &in->relay, visible, fmi2True);
    in->capturing = 0;
    if (!in->inner) {
        traceback = script_traceback(resources);
        text_add(&why, "the FMU's Python code raised an exception (Python: %s)\n%s%s%s", python_in_use(),
                 in->captured.n ? text_str(&in->captured) : "pythonfmu gave no message",
                 traceback ? "\nImporting the FMU's script again gives:\n" : "", traceback ? traceback : "");
        goto cleanup;
    }
    real.SetDebugLogging(in->inner, loggingOn, 0, NULL);
    in->contract.phase = INSTANTIATED;
    in->contract.variables = variables_of(resources);
    if (in->captured.n && loggingOn && in->host.logger) /* not expected on success; passed on as pythonfmu would */
        in->host.logger(in->host.componentEnvironment, name, fmi2OK, "logAll", text_str(&in->captured));
    text_free(&in->captured);
    made = in;
    in = NULL;
cleanup:
    if (!made) say(functions, name, fmi2Error, "fmi2Instantiate failed: %s", text_str(&why));
    delete_instance(in);
    free(traceback);
    free(resources);
    text_free(&uri);
    text_free(&why);
    return made;
}

/* The instance behind c, or NULL (logged) when c is not one or a call already returned fmi2Fatal. */
static Instance *usable(fmi2Component c, const char *function) {
    Instance *in = (Instance *)c;
    if (!in || in->magic != MAGIC) {
        fprintf(stderr, "abs_cosim_loader: %s called with an invalid instance\n", function);
        return NULL;
    }
    if (in->fatal) {
        say(&in->host, in->name, fmi2Error, "%s refused: an earlier call of this instance returned fmi2Fatal; "
            "FMI 2.0 allows no further call (the instance can only be freed)", function);
        return NULL;
    }
    return in;
}

/* fmi2Error with the reason, which the contract left in why. */
static fmi2Status refused(Instance *in, const char *function, Text *why) {
    say(&in->host, in->name, fmi2Error, "%s refused: %s", function, text_str(why));
    text_free(why);
    return fmi2Error;
}

/* The instance, if usable and in one of `phases` (else NULL, logged). */
static Instance *in_phase(fmi2Component c, unsigned phases, const char *function) {
    Instance *in = usable(c, function);
    Text why = {0};
    if (in && !phase_allows(&in->contract, phases, function, &why)) {
        refused(in, function, &why);
        return NULL;
    }
    return in;
}

/* The status of a forwarded call; after fmi2Fatal nothing reaches pythonfmu any more, after success
 * the instance moves to phase `next` (0: stays). */
static fmi2Status seen(Instance *in, fmi2Status status, unsigned next) {
    if (status == fmi2Fatal) in->fatal = 1;
    else if (status <= fmi2Warning && next) in->contract.phase = next;
    return status;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in || in->magic != MAGIC) return;
    if (in->fatal) return; /* deliberately leaked: pythonfmu already released its objects (docs/PYTHONFMU.md) */
    while (in->contract.n_states) { /* the states the host did not free (pythonfmu would keep them) */
        fmi2FMUstate state = in->contract.states[0];
        real.FreeFMUstate(in->inner, &state);
        state_remove(&in->contract, in->contract.states[0]);
    }
    real.FreeInstance(in->inner);
    delete_instance(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *in = usable(c, "fmi2SetDebugLogging");
    return in ? seen(in, real.SetDebugLogging(in->inner, loggingOn, nCategories, categories), 0) : fmi2Error;
}

/* A call allowed in `phases` that leads to `next` (0: the phase stays). */
#define FORWARD(function, phases, next, params, args)                                   \
    fmi2Status fmi2##function params {                                                   \
        Instance *in = in_phase(c, phases, "fmi2" #function);                            \
        return in ? seen(in, real.function args, next) : fmi2Error;                      \
    }

FORWARD(SetupExperiment, INSTANTIATED, 0,
        (fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
         fmi2Boolean stopTimeDefined, fmi2Real stopTime),
        (in->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))
FORWARD(EnterInitializationMode, INSTANTIATED, INITIALIZATION, (fmi2Component c), (in->inner))
FORWARD(ExitInitializationMode, INITIALIZATION, STEPPING, (fmi2Component c), (in->inner))
FORWARD(Terminate, STEPPING, TERMINATED, (fmi2Component c), (in->inner))
FORWARD(Reset, ANY_PHASE, INSTANTIATED, (fmi2Component c), (in->inner))
FORWARD(DoStep, STEPPING, 0, (fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                              fmi2Boolean noSetFMUStatePriorToCurrentPoint),
        (in->inner, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint))
FORWARD(GetStatus, STEPPING, 0, (fmi2Component c, const fmi2StatusKind s, fmi2Status *value), (in->inner, s, value))
FORWARD(GetRealStatus, STEPPING, 0, (fmi2Component c, const fmi2StatusKind s, fmi2Real *value), (in->inner, s, value))
FORWARD(GetIntegerStatus, STEPPING, 0, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *value),
        (in->inner, s, value))
FORWARD(GetBooleanStatus, STEPPING, 0, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value),
        (in->inner, s, value))
FORWARD(GetStringStatus, STEPPING, 0, (fmi2Component c, const fmi2StatusKind s, fmi2String *value),
        (in->inner, s, value))

/* Gets in any phase, sets where the variable may be set; every value reference declared, of the type. */
#define VALUES(function, kind, set, phases, ctype)                                                       \
    fmi2Status fmi2##function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, ctype value[]) { \
        Instance *in = in_phase(c, phases, "fmi2" #function);                                             \
        Text why = {0};                                                                                   \
        if (!in) return fmi2Error;                                                                        \
        if (!values_allowed(&in->contract, kind, set, vr, nvr, "fmi2" #function, &why))                  \
            return refused(in, "fmi2" #function, &why);                                                   \
        return seen(in, real.function(in->inner, vr, nvr, value), 0);                                    \
    }

VALUES(GetReal, KIND_REAL, 0, ANY_PHASE, fmi2Real)
VALUES(GetInteger, KIND_INTEGER, 0, ANY_PHASE, fmi2Integer)
VALUES(GetBoolean, KIND_BOOLEAN, 0, ANY_PHASE, fmi2Boolean)
VALUES(GetString, KIND_STRING, 0, ANY_PHASE, fmi2String)
VALUES(SetReal, KIND_REAL, 1, SETTABLE, const fmi2Real)
VALUES(SetInteger, KIND_INTEGER, 1, SETTABLE, const fmi2Integer)
VALUES(SetBoolean, KIND_BOOLEAN, 1, SETTABLE, const fmi2Boolean)
VALUES(SetString, KIND_STRING, 1, SETTABLE, const fmi2String)

/* ---- FMU states: only those this instance issued and has not freed ------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = in_phase(c, STATE_PHASES, "fmi2GetFMUstate");
    Text why = {0};
    if (!in) return fmi2Error;
    if (!state) text_add(&why, "the state argument is NULL");
    else if (*state && !state_known(&in->contract, *state))
        text_add(&why, "*FMUstate is not NULL and not a state of this instance (FMI 2.0: it may only name one to "
                       "update)");
    if (why.n || why.failed) return refused(in, "fmi2GetFMUstate", &why);
    fmi2FMUstate old = *state, fresh = NULL;
    fmi2Status status = seen(in, real.GetFMUstate(in->inner, &fresh), 0);
    if (status > fmi2Warning) return status;
    if (old) { /* pythonfmu makes a new one: the old one is released, as FMI 2.0 lets an FMU reuse it */
        real.FreeFMUstate(in->inner, &old);
        state_remove(&in->contract, *state);
    }
    *state = fresh;
    if (!state_add(&in->contract, fresh, &why)) return refused(in, "fmi2GetFMUstate", &why);
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *in = in_phase(c, STATE_PHASES, "fmi2SetFMUstate");
    Text why = {0};
    if (!in) return fmi2Error;
    if (!state_known(&in->contract, state)) {
        text_add(&why, "the state is not one this instance issued and has not freed (another instance's, or a "
                       "freed one)");
        return refused(in, "fmi2SetFMUstate", &why);
    }
    return seen(in, real.SetFMUstate(in->inner, state), 0);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = usable(c, "fmi2FreeFMUstate");
    Text why = {0};
    if (!in) return fmi2Error;
    if (!state || !*state) return fmi2OK; /* FMI 2.0: a NULL state is ignored */
    if (!state_known(&in->contract, *state)) {
        text_add(&why, "the state is not one this instance issued, or it was freed already");
        return refused(in, "fmi2FreeFMUstate", &why);
    }
    fmi2Status status = seen(in, real.FreeFMUstate(in->inner, state), 0);
    if (status <= fmi2Warning) {
        state_remove(&in->contract, *state);
        *state = NULL;
    }
    return status;
}

/* ---- what the FMUs do not offer: fmi2Error with a message ----------------------------------------- */
static fmi2Status refuse(fmi2Component c, const char *function, const char *reason) {
    Instance *in = usable(c, function);
    Text why = {0};
    if (!in) return fmi2Error;
    text_add(&why, "%s", reason);
    return refused(in, function, &why);
}

#define REFUSE(function, reason, ...) \
    fmi2Status fmi2##function(fmi2Component c, __VA_ARGS__) { return refuse(c, "fmi2" #function, reason); }

REFUSE(SerializedFMUstateSize, "not supported (canSerializeFMUstate = false)", fmi2FMUstate state, size_t *size)
REFUSE(SerializeFMUstate, "not supported (canSerializeFMUstate = false)", fmi2FMUstate state,
       fmi2Byte serializedState[], size_t size)
REFUSE(DeSerializeFMUstate, "not supported (canSerializeFMUstate = false)", const fmi2Byte serializedState[],
       size_t size, fmi2FMUstate *state)
REFUSE(GetDirectionalDerivative, "not supported (providesDirectionalDerivative = false)",
       const fmi2ValueReference vUnknown_ref[], size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
       const fmi2Real dvKnown[], fmi2Real dvUnknown[])
REFUSE(SetRealInputDerivatives, "not supported (canInterpolateInputs = false)", const fmi2ValueReference vr[],
       size_t nvr, const fmi2Integer order[], const fmi2Real value[])
REFUSE(GetRealOutputDerivatives, "not supported (maxOutputDerivativeOrder = 0)", const fmi2ValueReference vr[],
       size_t nvr, const fmi2Integer order[], fmi2Real value[])
fmi2Status fmi2CancelStep(fmi2Component c) {
    return refuse(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending here (canRunAsynchronuously = false)");
}
