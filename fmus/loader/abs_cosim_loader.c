/*
 * abs_cosim_loader: the Linux binary of every abs-cosim FMU (binaries/linux64/<modelIdentifier>.so).
 *
 * pythonfmu's export library (kept in the FMU as binaries/linux64/pythonfmu_export.so) runs the FMU's
 * Python class in the Python interpreter of the importing process and is not linked to libpython, so
 * on its own it loads only into a process that already has Python. This loader exports every FMI 2.0
 * co-simulation function and forwards it to that library, after making sure a Python is there:
 *
 *  - If the process already has Python (Py_IsInitialized is found in the process and returns true:
 *    fmpy, libcosimpy, any Python program), it is used as it is and nothing else changes.
 *  - Otherwise, on the first fmi2Instantiate, it looks for a Python 3 with numpy, in this order:
 *      (a) the environment variable ABS_COSIM_PYTHON: an interpreter or a libpython*.so (when it is
 *          set, it is the only candidate);
 *      (b) the interpreter that built the FMU (resources/abs_cosim_python.txt), if it still exists;
 *      (c) python3 on PATH;
 *      (d) the usual libpython sonames (libpython3.14.so.1.0 ... libpython3.8.so.1.0).
 *    An interpreter candidate is asked (in a child process) for its shared libpython, and whether
 *    `import numpy` works; candidates without a shared libpython or without numpy are skipped. The
 *    chosen libpython is loaded with RTLD_GLOBAL and initialised with the candidate's interpreter as
 *    program name (so a venv's pyvenv.cfg and site-packages are honoured, as when that interpreter
 *    runs), without Python's signal handlers, in UTF-8 mode when the locale is C/POSIX (as the python
 *    executable does); the GIL is then released, which is the state
 *    pythonfmu expects of a Python it did not start (it takes the GIL with PyGILState_Ensure on
 *    every call). The interpreter is never finalised.
 *
 * What else it adds around pythonfmu 0.7.0:
 *  - When instantiation cannot succeed it says why through the host's logger (status fmi2Error,
 *    category logStatusError) and returns NULL: no Python found (with every candidate tried), numpy
 *    not importable (naming the interpreter and the pip command), or the Python exception of the
 *    FMU's script (pythonfmu's own message, which it drops unless logging is on, and the traceback
 *    of importing the script again).
 *  - Resource URIs: every valid local form (file:/p, file://localhost/p, file:///p, percent-encoded
 *    bytes including UTF-8) is decoded to a plain path before pythonfmu sees it (pythonfmu only cuts
 *    "file://" and turns "%20" into a space; anything else segfaults it or points it nowhere).
 *  - After a call returns fmi2Fatal, nothing reaches pythonfmu for that instance any more: calls
 *    return fmi2Error (logged), and fmi2FreeInstance only forgets the instance (pythonfmu already
 *    released its Python objects when it reported the fatal error; freeing it would release them a
 *    second time and corrupt the interpreter's heap). That leaks the instance: a few hundred bytes.
 *  - At process exit it resets pythonfmu's shared interpreter-state object (finalizePythonInterpreter)
 *    before the C++ runtime destroys it: pythonfmu's own unload hook runs after that destruction and
 *    releases the object a second time, which aborts some processes at exit ("corrupted
 *    double-linked list").
 *
 * Built by cosim/build.py (cc or `python -m ziglang cc`), with the FMI 2.0 headers fmpy ships.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"

#define EXPORT_LIBRARY "pythonfmu_export.so"
#define BUILD_PYTHON_FILE "abs_cosim_python.txt"
#define MESSAGE_SIZE 16384

/* ---- pythonfmu's library ------------------------------------------------------------------------ */
static struct {
    void *lib;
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
    void (*finalize)(void);
} real;

/* ---- the Python C API, looked up at run time (no Python headers, any Python 3.8+) -------------- */
typedef void PyObject;
static struct {
    int (*IsInitialized)(void);
    int (*GILState_Ensure)(void);
    void (*GILState_Release)(int);
    PyObject *(*Dict_New)(void);
    int (*Dict_SetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*Dict_GetItemString)(PyObject *, const char *);
    PyObject *(*Eval_GetBuiltins)(void);
    PyObject *(*Run_StringFlags)(const char *, int, PyObject *, PyObject *, void *);
    PyObject *(*Unicode_FromString)(const char *);
    const char *(*Unicode_AsUTF8)(PyObject *);
    void (*DecRef)(PyObject *);
    void (*Err_Clear)(void);
} py;
#define PY_FILE_INPUT 257

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static int loaded = 0;                 /* pythonfmu's library is loaded and Python runs */
static char *sticky_failure = NULL;    /* a failure that no retry can cure (a Python is initialised) */
static char loader_dir[PATH_MAX];      /* the folder of this library, resolved when it is loaded */
static char python_used[2 * PATH_MAX + 64] = "the host's Python"; /* for messages */

/* ---- one instance ------------------------------------------------------------------------------- */
#define MAGIC 0x41425343u /* "ABSC" */
typedef struct {
    unsigned magic;
    fmi2Component inner;               /* pythonfmu's component */
    int fatal;                         /* a call returned fmi2Fatal: nothing reaches pythonfmu any more */
    int capturing;                     /* inside fmi2Instantiate: pythonfmu's messages are held back */
    char *captured;                    /* what pythonfmu logged while capturing */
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
    if (!text || !escaped) {
        free(text);
        free(escaped);
        return;
    }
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
    if (cb && cb->logger)
        cb->logger(cb->componentEnvironment, name ? name : "", status, status_category(status), escaped);
    else
        fprintf(stderr, "[%s] %s\n", name ? name : "", text);
    free(text);
    free(escaped);
}

/* pythonfmu's messages: passed on unchanged (pythonfmu passes its text as the format, without
 * arguments, and so does this relay); held back while fmi2Instantiate runs. */
static void relay_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                         fmi2String message, ...) {
    Instance *in = (Instance *)env;
    if (in->capturing) {
        size_t old = in->captured ? strlen(in->captured) : 0, add = strlen(message ? message : "");
        char *grown = realloc(in->captured, old + add + 2);
        if (grown) {
            if (old) grown[old++] = '\n';
            memcpy(grown + old, message ? message : "", add + 1);
            in->captured = grown;
        }
        return;
    }
    if (in->host.logger) in->host.logger(in->host.componentEnvironment, name, status, category, message);
}

/* ---- small text helpers ------------------------------------------------------------------------- */
typedef struct {
    char *s;
    size_t n, cap;
} Text;

static void text_add(Text *t, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    char buf[4096];
    int k = vsnprintf(buf, sizeof buf, fmt, args);
    va_end(args);
    if (k < 0) return;
    size_t add = strlen(buf);
    if (t->n + add + 1 > t->cap) {
        size_t cap = (t->n + add + 1) * 2;
        char *s = realloc(t->s, cap);
        if (!s) return;
        t->s = s;
        t->cap = cap;
    }
    memcpy(t->s + t->n, buf, add + 1);
    t->n += add;
}

static const char *text_str(const Text *t) { return t->s ? t->s : ""; }

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* ---- the folder of this library ----------------------------------------------------------------- */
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

/* A local path from the resource location: file:/p, file://localhost/p, file:///p (percent-decoded)
 * or a plain absolute path. Returns a malloc'd path, or NULL with the reason in why. */
static char *resource_path(const char *uri, Text *why) {
    const char *p;
    int decode = 1;
    if (strncasecmp(uri, "file:", 5) == 0) {
        p = uri + 5;
        if (p[0] == '/' && p[1] == '/') {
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
            p = end;
        } else if (p[0] != '/') {
            text_add(why, "resource location '%s' is not an absolute file URI", uri);
            return NULL;
        }
    } else if (uri[0] == '/') {
        p = uri;
        decode = 0;
    } else {
        text_add(why, "resource location '%s' is not a file URI (file:///path)", uri);
        return NULL;
    }
    size_t n = strlen(p);
    char *out = malloc(n + 1), *q = out;
    if (!out) return NULL;
    for (; *p; p++) {
        char c = *p;
        if (decode && c == '%') {
            int hi = hex((unsigned char)p[1]), lo = hi < 0 ? -1 : hex((unsigned char)p[2]);
            if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
                text_add(why, "resource location '%s' has an invalid percent escape", uri);
                free(out);
                return NULL;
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
        free(out);
        return NULL;
    }
    if (strstr(out, "%20")) {
        text_add(why, "resource folder '%s' contains the text \"%%20\", which pythonfmu 0.7.0 always turns into "
                      "a space: unpack the FMU elsewhere", out);
        free(out);
        return NULL;
    }
    return out;
}

/* ---- asking an interpreter about itself ---------------------------------------------------------- */
static const char QUERY[] =
    "import os, sys, sysconfig\n"
    "def lib():\n"
    "    d = sysconfig.get_config_var('LIBDIR') or ''\n"
    "    m = sysconfig.get_config_var('MULTIARCH') or ''\n"
    "    for n in (sysconfig.get_config_var('INSTSONAME'), sysconfig.get_config_var('LDLIBRARY')):\n"
    "        if n and '.so' in n:\n"
    "            for f in (d, os.path.join(d, m)):\n"
    "                if os.path.isfile(os.path.join(f, n)):\n"
    "                    return os.path.join(f, n)\n"
    "    return ''\n"
    "print('executable=' + sys.executable)\n"
    "print('version=%d.%d' % sys.version_info[:2])\n"
    "print('libpython=' + lib())\n"
    "try:\n"
    "    import numpy\n"
    "    print('numpy=' + numpy.__version__)\n"
    "except BaseException as e:\n"
    "    print('numpy_error=' + (type(e).__name__ + ': ' + str(e)).replace(chr(10), ' '))\n";

typedef struct {
    char executable[PATH_MAX];
    char version[16];
    char libpython[PATH_MAX];
    char numpy[256];
    char numpy_error[512];
} Interpreter;

static void take(const char *out, const char *key, char *dst, size_t size) {
    size_t k = strlen(key);
    for (const char *line = out; line && *line; line = strchr(line, '\n') ? strchr(line, '\n') + 1 : NULL) {
        if (strncmp(line, key, k) == 0 && line[k] == '=') {
            const char *v = line + k + 1, *e = strchr(v, '\n');
            size_t n = e ? (size_t)(e - v) : strlen(v);
            if (n >= size) n = size - 1;
            memcpy(dst, v, n);
            dst[n] = '\0';
            return;
        }
    }
    dst[0] = '\0';
}

/* Run `exe -c QUERY` (cwd /, stdin and stderr /dev/null, at most 60 s). 1 when it answered. */
static int ask(const char *exe, Interpreter *it, Text *why) {
    int fd[2];
    if (pipe(fd) != 0) return 0;
    pid_t pid = fork();
    if (pid < 0) {
        close(fd[0]);
        close(fd[1]);
        text_add(why, "cannot start it (%s)", strerror(errno));
        return 0;
    }
    if (pid == 0) {
        int null = open("/dev/null", O_RDWR);
        if (null >= 0) {
            dup2(null, 0);
            dup2(null, 2);
        }
        dup2(fd[1], 1);
        close(fd[0]);
        if (chdir("/") != 0) _exit(126);
        char *const argv[] = {(char *)exe, "-c", (char *)QUERY, NULL};
        execv(exe, argv);
        _exit(127);
    }
    close(fd[1]);
    char out[8192];
    size_t n = 0;
    struct timespec start;
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (;;) {
        struct pollfd p = {fd[0], POLLIN, 0};
        int r = poll(&p, 1, 1000);
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        if (now.tv_sec - start.tv_sec > 60) {
            kill(pid, SIGKILL);
            text_add(why, "no answer within 60 s");
            break;
        }
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) continue;
        ssize_t k = read(fd[0], out + n, sizeof out - 1 - n);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) break;
        n += (size_t)k;
        if (n == sizeof out - 1) break;
    }
    out[n] = '\0';
    close(fd[0]);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
    take(out, "executable", it->executable, sizeof it->executable);
    take(out, "version", it->version, sizeof it->version);
    take(out, "libpython", it->libpython, sizeof it->libpython);
    take(out, "numpy", it->numpy, sizeof it->numpy);
    take(out, "numpy_error", it->numpy_error, sizeof it->numpy_error);
    if (!it->version[0]) {
        if (!why->n) text_add(why, "did not run as Python (exit status %d)", WIFEXITED(status) ? WEXITSTATUS(status) : -1);
        return 0;
    }
    return 1;
}

/* ---- starting a Python -------------------------------------------------------------------------- */
static int bind_python(void *lib) {
#define BIND(field, name) (*(void **)&py.field = dlsym(lib, name))
    BIND(IsInitialized, "Py_IsInitialized");
    BIND(GILState_Ensure, "PyGILState_Ensure");
    BIND(GILState_Release, "PyGILState_Release");
    BIND(Dict_New, "PyDict_New");
    BIND(Dict_SetItemString, "PyDict_SetItemString");
    BIND(Dict_GetItemString, "PyDict_GetItemString");
    BIND(Eval_GetBuiltins, "PyEval_GetBuiltins");
    BIND(Run_StringFlags, "PyRun_StringFlags");
    BIND(Unicode_FromString, "PyUnicode_FromString");
    BIND(Unicode_AsUTF8, "PyUnicode_AsUTF8");
    BIND(DecRef, "Py_DecRef");
    BIND(Err_Clear, "PyErr_Clear");
#undef BIND
    return py.IsInitialized && py.GILState_Ensure && py.GILState_Release && py.Dict_New && py.Dict_SetItemString &&
           py.Dict_GetItemString && py.Eval_GetBuiltins && py.Run_StringFlags && py.Unicode_FromString &&
           py.Unicode_AsUTF8 && py.DecRef && py.Err_Clear;
}

/* Run Python code with the GIL held by the caller; the code leaves its answer in `result` (a str).
 * Variables: name -> value pairs, NULL-terminated. Returns a malloc'd copy of result, or NULL. */
static char *run_python(const char *code, const char *const *vars) {
    PyObject *globals = py.Dict_New();
    if (!globals) return NULL;
    py.Dict_SetItemString(globals, "__builtins__", py.Eval_GetBuiltins());
    for (; vars && vars[0]; vars += 2) {
        PyObject *v = py.Unicode_FromString(vars[1]);
        if (v) {
            py.Dict_SetItemString(globals, vars[0], v);
            py.DecRef(v);
        }
    }
    char *answer = NULL;
    PyObject *r = py.Run_StringFlags(code, PY_FILE_INPUT, globals, globals, NULL);
    if (r) {
        py.DecRef(r);
        PyObject *result = py.Dict_GetItemString(globals, "result"); /* borrowed */
        const char *s = result ? py.Unicode_AsUTF8(result) : NULL;
        if (s) answer = strdup(s);
    }
    py.Err_Clear();
    py.DecRef(globals);
    return answer;
}

static const char CHECK_NUMPY[] =
    "import sys\n"
    "result = 'executable=' + sys.executable + '\\nprefix=' + sys.prefix + '\\n'\n"
    "try:\n"
    "    import numpy\n"
    "    result += 'numpy=' + numpy.__version__\n"
    "except BaseException as e:\n"
    "    result += 'numpy_error=' + (type(e).__name__ + ': ' + str(e)).replace(chr(10), ' ')\n";

/* UTF-8 mode, as the python executable chooses it (PEP 540): when the environment's locale is C or
 * POSIX (or unset) and PYTHONUTF8 does not decide. An embedded interpreter would otherwise use ASCII
 * for file names, and an FMU unpacked under a non-ASCII folder could not import its script. */
static int want_utf8_mode(void) {
    if (getenv("PYTHONUTF8")) return 0;
    const char *names[] = {"LC_ALL", "LC_CTYPE", "LANG"};
    for (int i = 0; i < 3; i++) {
        const char *v = getenv(names[i]);
        if (v && *v) return strcmp(v, "C") == 0 || strcmp(v, "POSIX") == 0;
    }
    return 1;
}

/* Initialise the Python of `lib` (program name = `program`, or the library's default when NULL),
 * check numpy, release the GIL. 0 and the reason in why on failure. */
static int start_python(void *lib, const char *program, const char *label, Text *why) {
    if (!bind_python(lib)) {
        text_add(why, "%s: not a usable libpython (Python C API functions missing)", label);
        return 0;
    }
    if (!py.IsInitialized()) {
        void *(*init_config_create)(void) = dlsym(lib, "PyInitConfig_Create");
        if (init_config_create) { /* Python 3.14+: PEP 741, no struct layouts */
            int (*set_str)(void *, const char *, const char *) = dlsym(lib, "PyInitConfig_SetStr");
            int (*set_int)(void *, const char *, int64_t) = dlsym(lib, "PyInitConfig_SetInt");
            int (*init)(void *) = dlsym(lib, "Py_InitializeFromInitConfig");
            int (*get_error)(void *, const char **) = dlsym(lib, "PyInitConfig_GetError");
            void (*config_free)(void *) = dlsym(lib, "PyInitConfig_Free");
            void *config = init_config_create();
            if (!config || !set_str || !set_int || !init || !get_error || !config_free) {
                text_add(why, "%s: cannot create an initialisation config", label);
                return 0;
            }
            int bad = (program && set_str(config, "program_name", program) < 0) ||
                      (want_utf8_mode() && set_int(config, "utf8_mode", 1) < 0) ||
                      set_int(config, "install_signal_handlers", 0) < 0 || init(config) < 0;
            if (bad) {
                const char *err = NULL;
                get_error(config, &err);
                text_add(why, "%s: Python initialisation failed: %s", label, err ? err : "unknown error");
                config_free(config);
                return 0;
            }
            config_free(config);
        } else {
            wchar_t *(*decode)(const char *, size_t *) = dlsym(lib, "Py_DecodeLocale");
            void (*set_program_name)(const wchar_t *) = dlsym(lib, "Py_SetProgramName");
            void (*initialize)(int) = dlsym(lib, "Py_InitializeEx");
            if (!initialize) {
                text_add(why, "%s: Py_InitializeEx missing", label);
                return 0;
            }
            int *utf8_mode = dlsym(lib, "Py_UTF8Mode");
            if (utf8_mode && want_utf8_mode()) *utf8_mode = 1;
            if (program && decode && set_program_name) {
                wchar_t *w = decode(program, NULL); /* kept: Python keeps the pointer */
                if (w) set_program_name(w);
            }
            initialize(0); /* 0: the host keeps its signal handlers */
        }
        if (!py.IsInitialized()) {
            text_add(why, "%s: Python did not initialise", label);
            return 0;
        }
        char *check = run_python(CHECK_NUMPY, NULL);
        void *(*save_thread)(void) = dlsym(lib, "PyEval_SaveThread");
        if (save_thread) save_thread(); /* release the GIL: pythonfmu takes it per call */
        char numpy_error[512], executable[PATH_MAX], prefix[PATH_MAX];
        take(check ? check : "", "numpy_error", numpy_error, sizeof numpy_error);
        take(check ? check : "", "executable", executable, sizeof executable);
        take(check ? check : "", "prefix", prefix, sizeof prefix);
        free(check);
        if (numpy_error[0] || !check) {
            /* sys.executable is empty when the library found no interpreter: name the prefix's */
            if (!executable[0] && prefix[0]) snprintf(executable, sizeof executable, "%.4000s/bin/python3", prefix);
            const char *exe = executable[0] ? executable : label;
            Text msg = {0};
            text_add(&msg, "numpy is not importable in the Python %s (%s, loaded from %s): install it with `%s -m "
                           "pip install numpy`, or set ABS_COSIM_PYTHON to a Python 3 interpreter that has numpy",
                     exe, numpy_error[0] ? numpy_error : "the check did not run", label, exe);
            sticky_failure = msg.s;
            text_add(why, "%s", text_str(&msg));
            return 0;
        }
    }
    return 1;
}

/* Try one interpreter: ask it, then start its libpython. 1 = Python runs; 0 = skipped (reason in
 * tried); a Python without numpy is remembered in no_numpy. */
static int try_interpreter(const char *exe, const char *origin, Text *tried, Text *no_numpy) {
    Interpreter it;
    memset(&it, 0, sizeof it);
    Text why = {0};
    if (access(exe, X_OK) != 0) {
        text_add(tried, "\n  %s %s: %s", origin, exe, strerror(errno));
        return 0;
    }
    if (!ask(exe, &it, &why)) {
        text_add(tried, "\n  %s %s: %s", origin, exe, text_str(&why));
        free(why.s);
        return 0;
    }
    if (!it.numpy[0]) {
        text_add(tried, "\n  %s %s (Python %s): numpy not importable (%s)", origin, exe, it.version, it.numpy_error);
        if (!no_numpy->n)
            text_add(no_numpy, "numpy is not importable in the Python %s (%s): install it with `%s -m pip install "
                               "numpy`, or set ABS_COSIM_PYTHON to a Python 3 interpreter that has numpy",
                     exe, it.numpy_error, exe);
        return 0;
    }
    if (!it.libpython[0]) {
        text_add(tried, "\n  %s %s (Python %s): no shared libpython (an interpreter built without --enable-shared "
                        "cannot be loaded into another program)", origin, exe, it.version);
        return 0;
    }
    void *lib = dlopen(it.libpython, RTLD_NOW | RTLD_GLOBAL);
    if (!lib) {
        text_add(tried, "\n  %s %s: dlopen(%s) failed: %s", origin, exe, it.libpython, dlerror());
        return 0;
    }
    const char *program = it.executable[0] ? it.executable : exe;
    if (!start_python(lib, program, exe, &why)) {
        text_add(tried, "\n  %s %s: %s", origin, exe, text_str(&why));
        free(why.s);
        return 0;
    }
    snprintf(python_used, sizeof python_used, "%s (Python %s, %s)", program, it.version, it.libpython);
    return 1;
}

/* The interpreter next to a libpython (<prefix>/lib[/<multiarch>]/libpython3.X.so... ->
 * <prefix>/bin/python3.X), used as program name so that Python finds its own prefix. */
static int interpreter_of(void *lib, char *out, size_t size) {
    Dl_info info;
    void *symbol = dlsym(lib, "Py_IsInitialized");
    char real_path[PATH_MAX];
    if (!symbol || !dladdr(symbol, &info) || !info.dli_fname || !realpath(info.dli_fname, real_path)) return 0;
    char *base = strrchr(real_path, '/'), *so;
    if (!base || strncmp(base + 1, "libpython", 9) != 0 || !(so = strstr(base, ".so"))) return 0;
    char version[32];
    snprintf(version, sizeof version, "%.*s", (int)(so - (base + 10)), base + 10); /* "3.11" */
    *base = '\0';
    for (int up = 1; up <= 2; up++) {
        char dir[PATH_MAX];
        snprintf(dir, sizeof dir, "%s", real_path);
        for (int i = 0; i < up; i++) {
            char *slash = strrchr(dir, '/');
            if (slash) *slash = '\0';
        }
        snprintf(out, size, "%.3000s/bin/python%s", dir, version);
        if (access(out, X_OK) == 0) return 1;
    }
    return 0;
}

static int try_libpython(const char *path, const char *origin, Text *tried) {
    void *lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (!lib) {
        text_add(tried, "\n  %s %s: %s", origin, path, dlerror());
        return 0;
    }
    Text why = {0};
    char program[PATH_MAX];
    if (!start_python(lib, interpreter_of(lib, program, sizeof program) ? program : NULL, path, &why)) {
        text_add(tried, "\n  %s %s: %s", origin, path, text_str(&why));
        free(why.s);
        return 0;
    }
    snprintf(python_used, sizeof python_used, "%s", path);
    return 1;
}

/* Find and start a Python with numpy (the order in the header). 1 = Python runs; 0 = message in why. */
static int find_python(const char *resources, Text *why) {
    Text tried = {0}, no_numpy = {0};
    int ok = 0;
    const char *env = getenv("ABS_COSIM_PYTHON");
    if (env && *env) {
        const char *base = strrchr(env, '/') ? strrchr(env, '/') + 1 : env;
        if (strncmp(base, "libpython", 9) == 0)
            ok = try_libpython(env, "ABS_COSIM_PYTHON", &tried);
        else
            ok = try_interpreter(env, "ABS_COSIM_PYTHON", &tried, &no_numpy);
        if (!ok && sticky_failure) text_add(why, "%s", sticky_failure);
        else if (!ok && no_numpy.n) text_add(why, "%s (ABS_COSIM_PYTHON)", text_str(&no_numpy));
        else if (!ok)
            text_add(why, "no Python found: ABS_COSIM_PYTHON names no usable Python 3 with numpy; tried:%s",
                     text_str(&tried));
        free(tried.s);
        free(no_numpy.s);
        return ok;
    }
    /* (b) the interpreter that built the FMU */
    char file[PATH_MAX + 64], built[PATH_MAX] = "";
    snprintf(file, sizeof file, "%s/%s", resources, BUILD_PYTHON_FILE);
    FILE *f = fopen(file, "r");
    if (f) {
        if (fgets(built, sizeof built, f)) built[strcspn(built, "\r\n")] = '\0';
        fclose(f);
    }
    if (built[0]) ok = try_interpreter(built, "the interpreter that built the FMU", &tried, &no_numpy);
    /* (c) python3 on PATH */
    if (!ok && !sticky_failure) {
        const char *path = getenv("PATH");
        char exe[PATH_MAX] = "";
        if (path) {
            const char *p = path;
            while (*p) {
                const char *e = strchr(p, ':');
                size_t n = e ? (size_t)(e - p) : strlen(p);
                if (n) {
                    snprintf(exe, sizeof exe, "%.*s/python3", (int)n, p);
                    if (access(exe, X_OK) == 0) break;
                }
                exe[0] = '\0';
                p += n + (e ? 1 : 0);
            }
        }
        if (!exe[0]) text_add(&tried, "\n  python3 on PATH: not found (PATH=%s)", path ? path : "");
        else if (built[0] && strcmp(exe, built) == 0) {}
        else ok = try_interpreter(exe, "python3 on PATH:", &tried, &no_numpy);
    }
    /* (d) the usual sonames: only when no interpreter was found at all (numpy is checked after
     * initialisation, so a libpython without numpy ends the search) */
    if (!ok && !sticky_failure && !no_numpy.n) {
        for (int minor = 14; minor >= 8 && !ok && !sticky_failure; minor--) {
            char soname[32];
            snprintf(soname, sizeof soname, "libpython3.%d.so.1.0", minor);
            ok = try_libpython(soname, "soname", &tried);
        }
    }
    if (!ok) {
        if (sticky_failure) text_add(why, "%s", sticky_failure);
        else if (no_numpy.n) text_add(why, "%s; tried:%s", text_str(&no_numpy), text_str(&tried));
        else
            text_add(why, "no Python found: install Python 3 with numpy (and its shared libpython), or set "
                          "ABS_COSIM_PYTHON to its interpreter or libpython; tried:%s", text_str(&tried));
    }
    free(tried.s);
    free(no_numpy.s);
    return ok;
}

/* ---- exit: reset pythonfmu's shared state before the C++ runtime destroys it --------------------- */
static void reset_pythonfmu_state(void) {
    if (real.finalize) real.finalize();
}

/* Load pythonfmu's library (once). 1 = ready; 0 = the reason in why. */
static int load(const char *resources, Text *why) {
    if (loaded) return 1;
    if (sticky_failure) {
        text_add(why, "%s", sticky_failure);
        return 0;
    }
    void *present = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (present) {
        if (!((int (*)(void))present)()) {
            /* libpython is in the process but not started (e.g. a host linked with -lpython) */
            if (!start_python(RTLD_DEFAULT, NULL, "the process's libpython", why)) return 0;
        }
        if (!bind_python(RTLD_DEFAULT)) {
            text_add(why, "the process's Python lacks C API functions");
            return 0;
        }
    } else if (!find_python(resources, why)) {
        return 0;
    }
    char path[PATH_MAX + 64];
    snprintf(path, sizeof path, "%s/%s", loader_dir, EXPORT_LIBRARY);
    if (!loader_dir[0] || !is_file(path)) snprintf(path, sizeof path, "%s/../binaries/linux64/%s", resources, EXPORT_LIBRARY);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!lib) {
        text_add(why, "cannot load pythonfmu's library %s: %s", path, dlerror());
        return 0;
    }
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
    *(void **)&real.finalize = dlsym(lib, "finalizePythonInterpreter");
    if (!real.Instantiate || !real.FreeInstance || !real.DoStep || !real.SetDebugLogging) {
        text_add(why, "%s is not pythonfmu's export library (fmi2 functions missing)", path);
        return 0;
    }
    /* This library stays loaded to the end (its exit hook must outlive every dlclose of the host), and
     * the hook is registered after pythonfmu's library was loaded: exit handlers run in reverse order,
     * so it runs before the C++ runtime destroys pythonfmu's state. */
    if (loader_dir[0]) {
        Dl_info info;
        if (dladdr((void *)&reset_pythonfmu_state, &info) && info.dli_fname)
            dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    }
    if (real.finalize) atexit(reset_pythonfmu_state);
    real.lib = lib;
    loaded = 1;
    return 1;
}

/* The traceback of importing the FMU's script (after pythonfmu returned NULL). */
static const char DIAGNOSE[] =
    "import importlib, sys, traceback\n"
    "result = ''\n"
    "try:\n"
    "    if resources not in sys.path:\n"
    "        sys.path.insert(0, resources)\n"
    "    with open(resources + '/slavemodule.txt', encoding='utf-8') as f:\n"
    "        name = f.readline().strip()\n"
    "    if name not in sys.modules:\n"
    "        importlib.import_module(name)\n"
    "except BaseException:\n"
    "    result = traceback.format_exc()\n";

static char *diagnose(const char *resources) {
    if (!py.GILState_Ensure) return NULL;
    int gil = py.GILState_Ensure();
    const char *vars[] = {"resources", resources, NULL};
    char *text = run_python(DIAGNOSE, vars);
    py.GILState_Release(gil);
    if (text && !text[0]) {
        free(text);
        text = NULL;
    }
    return text;
}

/* ---- the FMI functions ---------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
    if (fmuType != fmi2CoSimulation) {
        say(functions, name, fmi2Error, "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    Text why = {0};
    char *resources = NULL;
    if (fmuResourceLocation && *fmuResourceLocation) {
        resources = resource_path(fmuResourceLocation, &why);
    } else if (loader_dir[0]) {
        char path[PATH_MAX + 32];
        snprintf(path, sizeof path, "%s/../../resources", loader_dir);
        char resolved[PATH_MAX];
        resources = strdup(realpath(path, resolved) ? resolved : path);
    } else {
        text_add(&why, "no resource location given");
    }
    if (!resources) {
        say(functions, name, fmi2Error, "fmi2Instantiate failed: %s", text_str(&why));
        free(why.s);
        return NULL;
    }
    pthread_mutex_lock(&load_lock);
    int ok = load(resources, &why);
    pthread_mutex_unlock(&load_lock);
    if (!ok) {
        say(functions, name, fmi2Error, "fmi2Instantiate failed: %s", text_str(&why));
        free(why.s);
        free(resources);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    char *uri = malloc(strlen(resources) + 8);
    if (!in || !uri) {
        free(in);
        free(uri);
        free(resources);
        return NULL;
    }
    sprintf(uri, "file://%s", resources);
    in->magic = MAGIC;
    in->name = strdup(name);
    if (functions) in->host = *functions;
    in->relay = in->host;
    in->relay.logger = relay_logger;
    in->relay.componentEnvironment = in;
    in->capturing = 1;
    /* logging on while pythonfmu instantiates, so that it reports why it failed; set back after */
    in->inner = real.Instantiate(instanceName, fmuType, fmuGUID, uri, &in->relay, visible, fmi2True);
    in->capturing = 0;
    if (!in->inner) {
        char *traceback = diagnose(resources);
        say(functions, name, fmi2Error, "fmi2Instantiate failed: the FMU's Python code raised an exception "
            "(Python: %s)\n%s%s%s", python_used,
            in->captured ? in->captured : "pythonfmu gave no message",
            traceback ? "\nImporting the FMU's script again gives:\n" : "", traceback ? traceback : "");
        free(traceback);
        free(in->captured);
        free(in->name);
        free(in);
        free(uri);
        free(resources);
        return NULL;
    }
    real.SetDebugLogging(in->inner, loggingOn, 0, NULL);
    if (in->captured && loggingOn && in->host.logger) /* not expected on success; passed on as pythonfmu would */
        in->host.logger(in->host.componentEnvironment, name, fmi2OK, "logAll", in->captured);
    free(in->captured);
    in->captured = NULL;
    free(uri);
    free(resources);
    return in;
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
    if (in->fatal) return; /* deliberately leaked: pythonfmu already released its objects (see header) */
    real.FreeInstance(in->inner);
    in->magic = 0;
    free(in->name);
    free(in);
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
