/*
 * contract: the FMI call contract every instance is held to, for FMI 2.0 and 3.0 co-simulation alike
 * (fmi2.c and fmi3.c check it before a call reaches the export library, whose own checks are none):
 *
 *  - the phase a call needs (Instantiated, Initialization Mode, Step Mode, Terminated), and the phase
 *    a successful call leads to;
 *  - the value references a get or set may name: declared, of the call's type, and, for a set, of a
 *    variable that may be set in the current phase (an input; a fixed parameter before Step Mode;
 *    a tunable one always), from resources/abs_cosim_variables.txt, which cosim.build writes;
 *  - the FMU states an instance issued and has not freed.
 *
 * A refused call returns Error with the reason in `why` and changes nothing: the instance stays in its
 * phase and usable (pythonfmu and pythonfmu3 would answer Fatal, or OK and a Fatal one step later).
 * Every check is an integer comparison; only a refusal composes text.
 */
#ifndef ABS_COSIM_CONTRACT_H
#define ABS_COSIM_CONTRACT_H

#include <stddef.h>

#include "interpreter.h"

enum { INSTANTIATED = 1, INITIALIZATION = 2, STEPPING = 4, TERMINATED = 8, ANY_PHASE = 15 };
/* The phases a set may be made in (which variable, values_allowed says), and those of the FMU-state calls. */
#define SETTABLE (INSTANTIATED | INITIALIZATION | STEPPING)
#define STATE_PHASES (INITIALIZATION | STEPPING | TERMINATED)
enum { KIND_NONE = 0, KIND_REAL, KIND_INTEGER, KIND_BOOLEAN, KIND_STRING };

typedef struct {
    unsigned char kind;      /* KIND_* (FMI 3.0: Float64 = REAL, Int32 = INTEGER) */
    unsigned char settable;  /* the phases in which it may be set (0: never) */
} VariableRule;

typedef struct {
    VariableRule *rules;     /* indexed by value reference */
    size_t n;
} Variables;

typedef struct {
    unsigned phase;
    const Variables *variables; /* NULL: no table in the FMU, value references are not checked */
    void **states;              /* the FMU states issued and not freed */
    size_t n_states, cap_states;
} Contract;

/* The variable table of the FMU whose resources are in `resources` (read once per library; NULL
 * when the FMU has none). */
const Variables *variables_of(const char *resources);

/* 1 when the contract's phase is one of `phases`; else 0 and the reason in why. */
int phase_allows(const Contract *c, unsigned phases, const char *function, Text *why);

/* 1 when every value reference is a variable of `kind` that may be got (set = 0) or set (set = 1)
 * now; else 0 and the first offending one in why. */
int values_allowed(const Contract *c, int kind, int set, const unsigned vr[], size_t n, const char *function,
                   Text *why);

/* The FMU states of an instance. */
int state_known(const Contract *c, const void *state);
int state_add(Contract *c, void *state, Text *why);
void state_remove(Contract *c, const void *state);
void contract_free(Contract *c);

#endif
