/*
 * fmi3_backend.c: fmu_host's FMI 3.0 calls (backend.h), on the FMI 3.0 headers fmpy ships. FMI 3.0 has
 * no SetupExperiment (the stop time goes to fmi3EnterInitializationMode), passes the resource folder
 * as a path, and its Boolean is a C bool.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "backend.h"
#include "fmi3FunctionTypes.h"

#define MAX_VALUES 256

static struct {
    fmi3InstantiateCoSimulationTYPE *InstantiateCoSimulation;
    fmi3FreeInstanceTYPE *FreeInstance;
    fmi3EnterInitializationModeTYPE *EnterInitializationMode;
    fmi3ExitInitializationModeTYPE *ExitInitializationMode;
    fmi3TerminateTYPE *Terminate;
    fmi3GetFloat64TYPE *GetFloat64;
    fmi3GetInt32TYPE *GetInt32;
    fmi3GetBooleanTYPE *GetBoolean;
    fmi3SetFloat64TYPE *SetFloat64;
    fmi3SetInt32TYPE *SetInt32;
    fmi3SetBooleanTYPE *SetBoolean;
    fmi3SetStringTYPE *SetString;
    fmi3DoStepTYPE *DoStep;
} fmu;
static fmi3Instance instance = NULL;
static double stop_time = 0.0;
static char instance_name[128] = "?";

static int bind(void *lib) {
    const char *names[] = {"fmi3InstantiateCoSimulation", "fmi3FreeInstance", "fmi3EnterInitializationMode",
                           "fmi3ExitInitializationMode", "fmi3Terminate", "fmi3GetFloat64", "fmi3GetInt32",
                           "fmi3GetBoolean", "fmi3SetFloat64", "fmi3SetInt32", "fmi3SetBoolean", "fmi3SetString",
                           "fmi3DoStep"};
    void **slots = (void **)&fmu;
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) {
        if (!(slots[i] = dlsym(lib, names[i]))) {
            fprintf(stderr, "fmu_host: %s not found in the FMU's library: %s\n", names[i], dlerror());
            return 0;
        }
    }
    return 1;
}

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    note_logged(status);
    fprintf(stderr, "[%s] [%s] [%s] %s\n", instance_name, status_name(&FMI3_BACKEND, status), category ? category : "",
            message ? message : "");
}

static int instantiate(const char *name, const char *token, const char *root, const char *uri) {
    char resources[4096 + 32];
    snprintf(resources, sizeof resources, "%s/resources/", root);
    snprintf(instance_name, sizeof instance_name, "%s", name);
    instance = fmu.InstantiateCoSimulation(name, token, uri ? uri : resources, fmi3False, fmi3True, fmi3False,
                                           fmi3False, NULL, 0, NULL, logger, NULL);
    return instance != NULL;
}

static int setup(double stop) {
    stop_time = stop;
    return fmi3OK;
}
static int enter_initialization(void) {
    return fmu.EnterInitializationMode(instance, fmi3False, 0.0, 0.0, fmi3True, stop_time);
}
static int exit_initialization(void) { return fmu.ExitInitializationMode(instance); }
static int terminate(void) { return fmu.Terminate(instance); }
static void free_instance(void) { fmu.FreeInstance(instance); instance = NULL; }

static int get_real(const ValueReference vr[], size_t n, double v[]) { return fmu.GetFloat64(instance, vr, n, v, n); }
static int get_integer(const ValueReference vr[], size_t n, int v[]) { return fmu.GetInt32(instance, vr, n, v, n); }
static int get_boolean(const ValueReference vr[], size_t n, int v[]) {
    fmi3Boolean b[MAX_VALUES];
    if (n > MAX_VALUES) return fmi3Error;
    int status = fmu.GetBoolean(instance, vr, n, b, n);
    for (size_t i = 0; i < n; i++) v[i] = b[i] ? 1 : 0;
    return status;
}
static int set_real(const ValueReference vr[], size_t n, const double v[]) {
    return fmu.SetFloat64(instance, vr, n, v, n);
}
static int set_integer(const ValueReference vr[], size_t n, const int v[]) {
    return fmu.SetInt32(instance, vr, n, v, n);
}
static int set_boolean(const ValueReference vr[], size_t n, const int v[]) {
    fmi3Boolean b[MAX_VALUES];
    if (n > MAX_VALUES) return fmi3Error;
    for (size_t i = 0; i < n; i++) b[i] = v[i] != 0;
    return fmu.SetBoolean(instance, vr, n, b, n);
}
static int set_string(const ValueReference vr[], size_t n, const char *const v[]) {
    return fmu.SetString(instance, vr, n, v, n);
}

/* The three flags start true: the FMU must write them (the loader does; pythonfmu3 alone does not). */
static int do_step(double time, double step) {
    fmi3Boolean event = fmi3True, terminate_ = fmi3True, early = fmi3True;
    fmi3Float64 last = -1.0;
    int status = fmu.DoStep(instance, time, step, fmi3True, &event, &terminate_, &early, &last);
    if (status <= fmi3Warning && (event || terminate_ || early)) {
        fprintf(stderr, "fmu_host: fmi3DoStep at t = %.9g s left eventHandlingNeeded=%d terminateSimulation=%d "
                        "earlyReturn=%d\n", time, event, terminate_, early);
        return fmi3Error;
    }
    return status;
}

const Backend FMI3_BACKEND = {"fmi3", "x86_64-linux", bind, instantiate, setup, enter_initialization,
                              exit_initialization, get_real, get_integer, get_boolean, set_real, set_integer,
                              set_boolean, set_string, do_step, terminate, free_instance};
