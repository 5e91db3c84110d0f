/*
 * fmi2_backend.c: fmu_host's FMI 2.0 calls (backend.h), on the FMI 2.0 headers fmpy ships.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "backend.h"
#include "fmi2FunctionTypes.h"

static struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2DoStepTYPE *DoStep;
} fmu;
static fmi2Component instance = NULL;

static int bind(void *lib) {
    const char *names[] = {"fmi2Instantiate", "fmi2FreeInstance", "fmi2SetupExperiment",
                           "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
                           "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2SetReal", "fmi2SetInteger",
                           "fmi2SetBoolean", "fmi2SetString", "fmi2DoStep"};
    void **slots = (void **)&fmu;
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) {
        if (!(slots[i] = dlsym(lib, names[i]))) {
            fprintf(stderr, "fmu_host: %s not found in the FMU's library: %s\n", names[i], dlerror());
            return 0;
        }
    }
    return 1;
}

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    note_logged(status);
    fprintf(stderr, "[%s] [%s] [%s] ", name ? name : "?", status_name(&FMI2_BACKEND, status), category ? category : "");
    va_list args;
    va_start(args, message);
    vfprintf(stderr, message ? message : "", args);
    va_end(args);
    fputc('\n', stderr);
}

static int instantiate(const char *name, const char *token, const char *root, const char *uri) {
    static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    char resources[4096 + 32];
    snprintf(resources, sizeof resources, "file://%s/resources", root);
    instance = fmu.Instantiate(name, fmi2CoSimulation, token, uri ? uri : resources, &callbacks, fmi2False, fmi2True);
    return instance != NULL;
}

static int setup(double stop) { return fmu.SetupExperiment(instance, fmi2False, 0.0, 0.0, fmi2True, stop); }
static int enter_initialization(void) { return fmu.EnterInitializationMode(instance); }
static int exit_initialization(void) { return fmu.ExitInitializationMode(instance); }
static int terminate(void) { return fmu.Terminate(instance); }
static void free_instance(void) { fmu.FreeInstance(instance); instance = NULL; }

static int get_real(const ValueReference vr[], size_t n, double v[]) { return fmu.GetReal(instance, vr, n, v); }
static int get_integer(const ValueReference vr[], size_t n, int v[]) { return fmu.GetInteger(instance, vr, n, v); }
static int get_boolean(const ValueReference vr[], size_t n, int v[]) { return fmu.GetBoolean(instance, vr, n, v); }
static int set_real(const ValueReference vr[], size_t n, const double v[]) { return fmu.SetReal(instance, vr, n, v); }
static int set_integer(const ValueReference vr[], size_t n, const int v[]) {
    return fmu.SetInteger(instance, vr, n, v);
}
static int set_boolean(const ValueReference vr[], size_t n, const int v[]) {
    return fmu.SetBoolean(instance, vr, n, v);
}
static int set_string(const ValueReference vr[], size_t n, const char *const v[]) {
    return fmu.SetString(instance, vr, n, v);
}
static int do_step(double time, double step) { return fmu.DoStep(instance, time, step, fmi2True); }

const Backend FMI2_BACKEND = {"fmi2", "linux64", bind, instantiate, setup, enter_initialization,
                              exit_initialization, get_real, get_integer, get_boolean, set_real, set_integer,
                              set_boolean, set_string, do_step, terminate, free_instance};
