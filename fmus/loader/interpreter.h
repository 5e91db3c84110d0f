/*
 * interpreter: the Python an abs-cosim FMU runs in, shared by the FMI 2.0 and FMI 3.0 forwarding
 * (fmi2.c, fmi3.c). It finds and starts a Python 3 with numpy when the host process has none, loads
 * the export library of pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) that sits next to the loader, and
 * decodes the FMU's resource location. It never logs by itself: every failure is returned as text for
 * the forwarding file to pass to the host's logger, whose signature differs between FMI versions.
 *
 * Why a loader at all, and what pythonfmu does wrong: docs/PYTHONFMU.md.
 */
#ifndef ABS_COSIM_INTERPRETER_H
#define ABS_COSIM_INTERPRETER_H

#include <stddef.h>

/* A growing message. A failed allocation sets `failed`; text_str then says so instead of nothing. */
typedef struct {
    char *s;
    size_t n, cap;
    int failed;
} Text;

void text_add(Text *t, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
const char *text_str(const Text *t);
void text_free(Text *t);

/* The FMU's resource folder as a plain path (malloc'd), from its URI (file:/p, file://localhost/p,
 * file:///p, percent-encoded) or, when uri is NULL or empty, from where this library lies
 * (<fmu>/binaries/<platform>/../../resources). NULL with the reason in why. */
char *resource_folder(const char *uri, Text *why);

/* Make sure a Python with numpy runs in this process (found and started if needed), then load the
 * export library `file` (beside this library, else <resources>/../binaries/<platform_dir>/) once and
 * call bind(lib, why) on it once. Thread-safe. 1 = ready; 0 = the reason in why. */
int export_library(const char *resources, const char *platform_dir, const char *file,
                   int (*bind)(void *lib, Text *why), Text *why);

/* The folder of this library ("" when unknown). */
const char *loader_folder(void);

/* The traceback of importing the FMU's script again (malloc'd), or NULL when the import works. */
char *script_traceback(const char *resources);

/* Which Python runs the FMUs, for messages. */
const char *python_in_use(void);

#endif
