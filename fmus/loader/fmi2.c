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
 *
 * Built by cosim/build.py (cc or `python -m ziglang cc`) with interpreter.c and the FMI 2.0 headers
 * fmpy ships.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

static fmi2Status seen(Instance *in, fmi2Status status) {
    if (status == fmi2Fatal) in->fatal = 1;
    return status;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in || in->magic != MAGIC) return;
    if (in->fatal) return; /* deliberately leaked: pythonfmu already released its objects (docs/PYTHONFMU.md) */
    real.FreeInstance(in->inner);
    delete_instance(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *in = usable(c, "fmi2SetDebugLogging");
    return in ? seen(in, real.SetDebugLogging(in->inner, loggingOn, nCategories, categories)) : fmi2Error;
}

#define FORWARD(function, params, args)                                                  \
    fmi2Status fmi2##function params {                                                   \
        Instance *in = usable(c, "fmi2" #function);                                      \
        return in ? seen(in, real.function args) : fmi2Error;                            \
    }

FORWARD(SetupExperiment, (fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                          fmi2Boolean stopTimeDefined, fmi2Real stopTime),
        (in->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))
FORWARD(EnterInitializationMode, (fmi2Component c), (in->inner))
FORWARD(ExitInitializationMode, (fmi2Component c), (in->inner))
FORWARD(Terminate, (fmi2Component c), (in->inner))
FORWARD(Reset, (fmi2Component c), (in->inner))
FORWARD(GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]),
        (in->inner, vr, nvr, value))
FORWARD(GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]),
        (in->inner, vr, nvr, value))
FORWARD(GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]),
        (in->inner, vr, nvr, value))
FORWARD(GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]),
        (in->inner, vr, nvr, value))
FORWARD(SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]),
        (in->inner, vr, nvr, value))
FORWARD(SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]),
        (in->inner, vr, nvr, value))
FORWARD(SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]),
        (in->inner, vr, nvr, value))
FORWARD(SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]),
        (in->inner, vr, nvr, value))
FORWARD(GetFMUstate, (fmi2Component c, fmi2FMUstate *state), (in->inner, state))
FORWARD(SetFMUstate, (fmi2Component c, fmi2FMUstate state), (in->inner, state))
FORWARD(FreeFMUstate, (fmi2Component c, fmi2FMUstate *state), (in->inner, state))
FORWARD(SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, size_t *size), (in->inner, state, size))
FORWARD(SerializeFMUstate, (fmi2Component c, fmi2FMUstate state, fmi2Byte serializedState[], size_t size),
        (in->inner, state, serializedState, size))
FORWARD(DeSerializeFMUstate, (fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *state),
        (in->inner, serializedState, size, state))
FORWARD(GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
         const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]),
        (in->inner, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown))
FORWARD(SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], const fmi2Real value[]),
        (in->inner, vr, nvr, order, value))
FORWARD(GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], fmi2Real value[]),
        (in->inner, vr, nvr, order, value))
FORWARD(DoStep, (fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                 fmi2Boolean noSetFMUStatePriorToCurrentPoint),
        (in->inner, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint))
FORWARD(CancelStep, (fmi2Component c), (in->inner))
FORWARD(GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *value), (in->inner, s, value))
FORWARD(GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *value), (in->inner, s, value))
FORWARD(GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *value), (in->inner, s, value))
FORWARD(GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value), (in->inner, s, value))
FORWARD(GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *value), (in->inner, s, value))
