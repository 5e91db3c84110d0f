/*
 * text.c: the growing messages of the loader (interpreter.h); a failed allocation marks the message,
 * which then says so instead of disappearing.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "interpreter.h"

/* ---- messages ------------------------------------------------------------------------------------ */
void text_add(Text *t, const char *fmt, ...) {
    va_list args, again;
    va_start(args, fmt);
    va_copy(again, args);
    int k = vsnprintf(NULL, 0, fmt, args);
    if (k < 0) goto cleanup;
    if (t->n + (size_t)k + 1 > t->cap) {
        size_t cap = (t->n + (size_t)k + 1) * 2;
        char *s = realloc(t->s, cap);
        if (!s) {
            t->failed = 1;
            goto cleanup;
        }
        t->s = s;
        t->cap = cap;
    }
    vsnprintf(t->s + t->n, (size_t)k + 1, fmt, again);
    t->n += (size_t)k;
cleanup:
    va_end(again);
    va_end(args);
}

const char *text_str(const Text *t) {
    if (t->failed) return "(out of memory while composing this message; it is incomplete)";
    return t->s ? t->s : "";
}

void text_free(Text *t) {
    free(t->s);
    t->s = NULL;
    t->n = t->cap = 0;
}
