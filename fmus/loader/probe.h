/*
 * probe: what a candidate interpreter says about itself (probe.c), for interpreter.c.
 */
#ifndef ABS_COSIM_PROBE_H
#define ABS_COSIM_PROBE_H

#include <limits.h>
#include <stddef.h>

#include "interpreter.h"

typedef struct {
    char executable[PATH_MAX];
    char version[16];
    char libpython[PATH_MAX];
    char numpy[256];
    char numpy_error[512];
    char managed[4];          /* "1": PEP 668, pip refuses to install into it */
} Interpreter;

/* Run `exe -c <query>` and parse its answer into it. 1 when it answered as a Python; 0 and the reason
 * in why (it could not start, did not answer in time, or is no Python). */
int ask(const char *exe, Interpreter *it, Text *why);

/* The value of `key=` in the lines of `out` into dst ("" when missing). */
void answer_value(const char *out, const char *key, char *dst, size_t size);

#endif
