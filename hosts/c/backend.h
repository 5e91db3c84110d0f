/*
 * backend.h: the FMI calls of fmu_host, one implementation per FMI version (fmi2_backend.c,
 * fmi3_backend.c). Each holds its one instance; statuses are FMI's (OK 0, Warning 1, Discard 2,
 * Error 3, Fatal 4, the same numbers in FMI 2.0 and 3.0); Booleans are passed as int 0/1.
 */
#ifndef FMU_HOST_BACKEND_H
#define FMU_HOST_BACKEND_H

#include <stddef.h>

typedef unsigned int ValueReference;

typedef struct {
    const char *prefix;   /* "fmi2" or "fmi3": the functions' names, the statuses' names */
    const char *platform; /* binaries/<platform>/<model>.so */
    int (*bind)(void *lib);  /* 0 (reported on stderr) when a function is missing */
    /* 1 when instantiated; root: the unzipped FMU; uri: the resource location to pass instead */
    int (*instantiate)(const char *name, const char *token, const char *root, const char *uri);
    int (*setup)(double stop);  /* FMI 2.0: fmi2SetupExperiment; FMI 3.0: kept for the next call */
    int (*enter_initialization)(void);
    int (*exit_initialization)(void);
    int (*get_real)(const ValueReference vr[], size_t n, double values[]);
    int (*get_integer)(const ValueReference vr[], size_t n, int values[]);
    int (*get_boolean)(const ValueReference vr[], size_t n, int values[]);
    int (*set_real)(const ValueReference vr[], size_t n, const double values[]);
    int (*set_integer)(const ValueReference vr[], size_t n, const int values[]);
    int (*set_boolean)(const ValueReference vr[], size_t n, const int values[]);
    int (*set_string)(const ValueReference vr[], size_t n, const char *const values[]);
    int (*do_step)(double time, double step);
    int (*terminate)(void);
    void (*free_instance)(void);
} Backend;

extern const Backend FMI2_BACKEND, FMI3_BACKEND;

/* The name of a status ("fmi2Error"), from a backend's prefix. */
const char *status_name(const Backend *backend, int status);
/* The worst status any FMU message was logged with. */
extern int worst_logged;
void note_logged(int status);

#endif
