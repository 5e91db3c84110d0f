/*
 * contract.c: the FMI call contract of every instance (contract.h).
 */
#define _GNU_SOURCE
#include "contract.h"

#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define VARIABLES_FILE "abs_cosim_variables.txt"
#define MAX_VALUE_REFERENCE 65535

static pthread_mutex_t variables_lock = PTHREAD_MUTEX_INITIALIZER;
static int variables_read = 0;
static Variables variables = {NULL, 0};

static unsigned char kind_of(const char *type) {
    if (!strcmp(type, "Real") || !strcmp(type, "Float64")) return KIND_REAL;
    if (!strcmp(type, "Integer") || !strcmp(type, "Int32") || !strcmp(type, "Enumeration")) return KIND_INTEGER;
    if (!strcmp(type, "Boolean")) return KIND_BOOLEAN;
    if (!strcmp(type, "String")) return KIND_STRING;
    return KIND_NONE;
}

/* FMI 2.0 2.2.7 / FMI 3.0 2.4.7: an input may be set before initialization, in it and between steps;
 * a fixed parameter until initialization ends, a tunable one also between steps; nothing else. */
static unsigned char settable(const char *causality, const char *variability) {
    if (!strcmp(causality, "input")) return SETTABLE;
    if (!strcmp(causality, "parameter"))
        return INSTANTIATED | INITIALIZATION | (!strcmp(variability, "tunable") ? STEPPING : 0);
    return 0;
}

/* Read the table (lines "<vr> <type> <causality> <variability>"); 0 when there is none. */
static int read_variables(const char *resources, Variables *out) {
    char path[PATH_MAX + 64], type[32], causality[32], variability[32];
    unsigned vr;
    int ok = 0;
    snprintf(path, sizeof path, "%s/%s", resources, VARIABLES_FILE);
    FILE *f = fopen(path, "r");
    if (!f) goto cleanup;
    size_t n = 0;
    while (fscanf(f, "%u %31s %31s %31s", &vr, type, causality, variability) == 4)
        if (vr <= MAX_VALUE_REFERENCE && vr + 1 > n) n = vr + 1;
    if (!n || !(out->rules = calloc(n, sizeof *out->rules))) goto cleanup;
    out->n = n;
    rewind(f);
    while (fscanf(f, "%u %31s %31s %31s", &vr, type, causality, variability) == 4) {
        if (vr >= n) continue;
        out->rules[vr].kind = kind_of(type);
        out->rules[vr].settable = settable(causality, variability);
    }
    ok = 1;
cleanup:
    if (f) fclose(f);
    return ok;
}

const Variables *variables_of(const char *resources) {
    pthread_mutex_lock(&variables_lock);
    if (!variables_read) variables_read = 1 + read_variables(resources, &variables);
    pthread_mutex_unlock(&variables_lock);
    return variables_read == 2 ? &variables : NULL;
}

static const char *phase_name(unsigned phase) {
    switch (phase) {
    case INSTANTIATED: return "Instantiated (before EnterInitializationMode)";
    case INITIALIZATION: return "Initialization Mode";
    case STEPPING: return "Step Mode";
    case TERMINATED: return "Terminated";
    default: return "an unknown phase";
    }
}

/* "Instantiated or Initialization Mode": the phases of a mask, for a message. */
static void phase_list(unsigned phases, Text *out) {
    const unsigned all[] = {INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED};
    const char *names[] = {"Instantiated", "Initialization Mode", "Step Mode", "Terminated"};
    int first = 1;
    for (int i = 0; i < 4; i++) {
        if (!(phases & all[i])) continue;
        text_add(out, "%s%s", first ? "" : " or ", names[i]);
        first = 0;
    }
}

int phase_allows(const Contract *c, unsigned phases, const char *function, Text *why) {
    if (c->phase & phases) return 1;
    text_add(why, "%s is not allowed in %s: it needs ", function, phase_name(c->phase));
    phase_list(phases, why);
    return 0;
}

int values_allowed(const Contract *c, int kind, int set, const unsigned vr[], size_t n, const char *function,
                   Text *why) {
    const Variables *v = c->variables;
    if (!v) return 1;
    if (n && !vr) {
        text_add(why, "%s: %zu value references, but no array of them", function, n);
        return 0;
    }
    for (size_t i = 0; i < n; i++) {
        unsigned r = vr[i];
        const VariableRule *rule = r < v->n ? &v->rules[r] : NULL;
        if (!rule || rule->kind == KIND_NONE) {
            text_add(why, "%s: value reference %u is not a variable of this FMU", function, r);
            return 0;
        }
        if (rule->kind != kind) {
            text_add(why, "%s: value reference %u is a variable of another type", function, r);
            return 0;
        }
        if (set && !(rule->settable & c->phase)) {
            text_add(why, "%s: value reference %u cannot be set in %s (%s)", function, r, phase_name(c->phase),
                     rule->settable ? "a fixed parameter is set before Step Mode" : "not an input or parameter");
            return 0;
        }
    }
    return 1;
}

int state_known(const Contract *c, const void *state) {
    for (size_t i = 0; state && i < c->n_states; i++)
        if (c->states[i] == state) return 1;
    return 0;
}

int state_add(Contract *c, void *state, Text *why) {
    if (c->n_states == c->cap_states) {
        size_t cap = c->cap_states ? 2 * c->cap_states : 8;
        void **grown = realloc(c->states, cap * sizeof *grown);
        if (!grown) {
            text_add(why, "out of memory recording an FMU state");
            return 0;
        }
        c->states = grown;
        c->cap_states = cap;
    }
    c->states[c->n_states++] = state;
    return 1;
}

void state_remove(Contract *c, const void *state) {
    for (size_t i = 0; i < c->n_states; i++) {
        if (c->states[i] == state) {
            c->states[i] = c->states[--c->n_states];
            return;
        }
    }
}

void contract_free(Contract *c) {
    free(c->states);
    c->states = NULL;
    c->n_states = c->cap_states = 0;
}
