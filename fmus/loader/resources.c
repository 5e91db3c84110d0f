/*
 * resources.c: where the FMU is: the folder of this library and the FMU's resource folder from its
 * resource location (interpreter.h). pythonfmu and pythonfmu3 only cut "file://" and turn "%20" into a
 * space; every local form of URI is decoded here first (docs/PYTHONFMU.md#uri).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "interpreter.h"

/* ---- the folder of this library ----------------------------------------------------------------- */
static char loader_dir[PATH_MAX];

const char *loader_folder(void) { return loader_dir; }

__attribute__((constructor)) static void remember_location(void) {
    Dl_info info;
    char resolved[PATH_MAX];
    if (dladdr((void *)&remember_location, &info) && info.dli_fname && realpath(info.dli_fname, resolved)) {
        char *slash = strrchr(resolved, '/');
        if (slash) *slash = '\0';
        snprintf(loader_dir, sizeof loader_dir, "%s", resolved);
    }
}

/* ---- resource URIs -------------------------------------------------------------------------------- */
static int hex(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int valid_utf8(const unsigned char *s) {
    while (*s) {
        int n = *s < 0x80 ? 0 : (*s >> 5) == 0x6 ? 1 : (*s >> 4) == 0xE ? 2 : (*s >> 3) == 0x1E ? 3 : -1;
        if (n < 0) return 0;
        s++;
        for (int i = 0; i < n; i++, s++)
            if ((*s & 0xC0) != 0x80) return 0;
    }
    return 1;
}

/* Where the path of a URI starts (p), and whether it is percent-encoded; NULL with the reason. */
static const char *uri_path(const char *uri, int *decode, Text *why) {
    *decode = 1;
    if (uri[0] == '/') {
        *decode = 0;
        return uri;
    }
    if (strncasecmp(uri, "file:", 5) != 0) {
        text_add(why, "resource location '%s' is not a file URI (file:///path)", uri);
        return NULL;
    }
    const char *p = uri + 5;
    if (p[0] != '/') {
        text_add(why, "resource location '%s' is not an absolute file URI", uri);
        return NULL;
    }
    if (p[1] != '/') return p;
    const char *host = p + 2, *end = strchr(host, '/');
    if (!end) {
        text_add(why, "resource location '%s' has no path", uri);
        return NULL;
    }
    size_t len = (size_t)(end - host);
    if (len && !(len == 9 && strncasecmp(host, "localhost", 9) == 0)) {
        text_add(why, "resource location '%s' names the host '%.*s': only local files (file:///path, "
                      "file://localhost/path or file:/path) can be read", uri, (int)len, host);
        return NULL;
    }
    return end;
}

/* The decoded path of a resource URI (malloc'd), or NULL with the reason. */
static char *decoded_path(const char *uri, Text *why) {
    int decode;
    const char *p = uri_path(uri, &decode, why);
    char *out = NULL, *result = NULL;
    if (!p) goto cleanup;
    out = malloc(strlen(p) + 1);
    if (!out) {
        text_add(why, "out of memory decoding the resource location");
        goto cleanup;
    }
    char *q = out;
    for (; *p; p++) {
        char c = *p;
        if (decode && c == '%') {
            int hi = hex((unsigned char)p[1]), lo = hi < 0 ? -1 : hex((unsigned char)p[2]);
            if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
                text_add(why, "resource location '%s' has an invalid percent escape", uri);
                goto cleanup;
            }
            c = (char)(hi * 16 + lo);
            p += 2;
        }
        if (c == '/' && q > out && q[-1] == '/') continue; /* "//" -> "/" (pythonfmu looks for "file://") */
        *q++ = c;
    }
    *q = '\0';
    if (!valid_utf8((const unsigned char *)out)) {
        text_add(why, "resource location '%s' is not UTF-8 once decoded: pythonfmu passes it to Python as UTF-8",
                 uri);
        goto cleanup;
    }
    if (strstr(out, "%20")) {
        text_add(why, "resource folder '%s' contains the text \"%%20\", which pythonfmu always turns into "
                      "a space: unpack the FMU elsewhere", out);
        goto cleanup;
    }
    result = out;
    out = NULL;
cleanup:
    free(out);
    return result;
}

char *resource_folder(const char *uri, Text *why) {
    if (uri && *uri) return decoded_path(uri, why);
    if (!loader_dir[0]) {
        text_add(why, "no resource location given");
        return NULL;
    }
    char path[PATH_MAX + 32], resolved[PATH_MAX];
    snprintf(path, sizeof path, "%s/../../resources", loader_dir);
    char *folder = strdup(realpath(path, resolved) ? resolved : path);
    if (!folder) text_add(why, "out of memory copying the resource folder");
    return folder;
}
