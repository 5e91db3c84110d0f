/*
 * interpreter.c: find and start the Python the FMU's class runs in, load the export library.
 *
 * pythonfmu's and pythonfmu3's export libraries are not linked to libpython: they use the Python
 * already in the process. So:
 *
 *  - If the process already has Python (Py_IsInitialized is found in the process and returns true:
 *    fmpy, libcosimpy, any Python program), it is used as it is and nothing else changes.
 *  - Otherwise, on the first instantiation, a Python 3 with numpy is looked for, in this order:
 *      (a) the environment variable ABS_COSIM_PYTHON: an interpreter or a libpython*.so (when it is
 *          set, it is the only candidate);
 *      (b) the interpreter that built the FMU (resources/abs_cosim_python.txt), if it still exists;
 *      (c) python3 on PATH;
 *      (d) the usual libpython sonames (libpython3.14.so.1.0 ... libpython3.8.so.1.0).
 *    An interpreter candidate is asked (in a child process of its own process group, for at most
 *    ABS_COSIM_PROBE_TIMEOUT seconds, default 60; on timeout the whole group is killed, so a wrapper
 *    script that does not exec leaves nothing running) for its shared libpython and whether
 *    `import numpy` works; candidates without either are skipped, and a failure names every candidate
 *    tried with its reason. The chosen libpython is loaded with RTLD_GLOBAL and initialised with the candidate's
 *    interpreter as program name (so a venv's pyvenv.cfg and site-packages are honoured), without
 *    Python's signal handlers, in UTF-8 mode when the locale is C/POSIX (as the python executable
 *    does); the GIL is then released, which is the state the export library expects of a Python it
 *    did not start (it takes the GIL with PyGILState_Ensure on every call). It is never finalised.
 *  - At process exit the export library's shared interpreter state is reset before the C++ runtime
 *    destroys it (docs/PYTHONFMU.md, "exit-time abort").
 *
 * Every function has one exit that releases what it took (goto cleanup, as in the Modelica
 * Reference-FMUs), and every allocation is checked: a failure becomes part of the returned message.
 */
#define _GNU_SOURCE
#include "interpreter.h"
#include "probe.h"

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

#define BUILD_PYTHON_FILE "abs_cosim_python.txt"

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
static void *export_lib = NULL;        /* the export library, loaded and bound: Python runs */
static char *sticky_failure = NULL;    /* a failure that no retry can cure (a Python is initialised) */
static char python_used[2 * PATH_MAX + 64] = "the host's Python";
static void (*finalize_export)(void);  /* the export library's finalizePythonInterpreter */

const char *python_in_use(void) { return python_used; }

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
    char *answer = NULL;
    PyObject *globals = py.Dict_New();
    if (!globals) goto cleanup;
    py.Dict_SetItemString(globals, "__builtins__", py.Eval_GetBuiltins());
    for (; vars && vars[0]; vars += 2) {
        PyObject *v = py.Unicode_FromString(vars[1]);
        if (!v) goto cleanup;
        py.Dict_SetItemString(globals, vars[0], v);
        py.DecRef(v);
    }
    PyObject *r = py.Run_StringFlags(code, PY_FILE_INPUT, globals, globals, NULL);
    if (!r) goto cleanup;
    py.DecRef(r);
    PyObject *result = py.Dict_GetItemString(globals, "result"); /* borrowed */
    const char *s = result ? py.Unicode_AsUTF8(result) : NULL;
    if (s) answer = strdup(s);
cleanup:
    py.Err_Clear();
    if (globals) py.DecRef(globals);
    return answer;
}

static const char CHECK_NUMPY[] =
    "import os, sys, sysconfig\n"
    "result = 'executable=' + sys.executable + '\\nprefix=' + sys.prefix + '\\n'\n"
    "result += 'managed=%d\\n' % os.path.isfile(os.path.join(sysconfig.get_path('stdlib'), 'EXTERNALLY-MANAGED'))\n"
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

/* What to do when numpy is missing in the Python `exe`: pip, unless the Python is externally managed
 * (PEP 668: Debian 12's /usr/bin/python3 refuses `pip install`), where the distribution's package or a
 * venv named by ABS_COSIM_PYTHON is what works. */
static void numpy_advice(Text *msg, const char *exe, int managed) {
    if (managed)
        text_add(msg, "; %s is externally managed (PEP 668), so pip refuses to install into it: install the "
                      "distribution's numpy (Debian, Ubuntu: `apt install python3-numpy`), or make a venv with numpy "
                      "(`python3 -m venv ~/abs-cosim-python && ~/abs-cosim-python/bin/pip install numpy`) and set "
                      "ABS_COSIM_PYTHON=~/abs-cosim-python/bin/python", exe);
    else
        text_add(msg, ": install it with `%s -m pip install numpy`, or set ABS_COSIM_PYTHON to a Python 3 "
                      "interpreter that has numpy", exe);
}

/* Python 3.14+ (PEP 741: no struct layouts). 1 = initialised; 0 = the reason in why. */
static int initialise_from_config(void *lib, const char *program, const char *label, Text *why) {
    void *(*create)(void) = dlsym(lib, "PyInitConfig_Create");
    int (*set_str)(void *, const char *, const char *) = dlsym(lib, "PyInitConfig_SetStr");
    int (*set_int)(void *, const char *, int64_t) = dlsym(lib, "PyInitConfig_SetInt");
    int (*init)(void *) = dlsym(lib, "Py_InitializeFromInitConfig");
    int (*get_error)(void *, const char **) = dlsym(lib, "PyInitConfig_GetError");
    void (*config_free)(void *) = dlsym(lib, "PyInitConfig_Free");
    int ok = 0;
    void *config = create ? create() : NULL;
    if (!config || !set_str || !set_int || !init || !get_error || !config_free) {
        text_add(why, "%s: cannot create an initialisation config", label);
        goto cleanup;
    }
    int bad = (program && set_str(config, "program_name", program) < 0) ||
              (want_utf8_mode() && set_int(config, "utf8_mode", 1) < 0) ||
              set_int(config, "install_signal_handlers", 0) < 0 || init(config) < 0;
    if (bad) {
        const char *err = NULL;
        get_error(config, &err);
        text_add(why, "%s: Python initialisation failed: %s", label, err ? err : "unknown error");
        goto cleanup;
    }
    ok = 1;
cleanup:
    if (config && config_free) config_free(config);
    return ok;
}

/* Python 3.8-3.13. 1 = initialised; 0 = the reason in why. */
static int initialise_legacy(void *lib, const char *program, const char *label, Text *why) {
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
    return 1;
}

/* After the first start: numpy must import, else the failure is sticky (a Python cannot be
 * initialised twice). Releases the GIL. 1 = numpy is there. */
static int check_numpy(void *lib, const char *label, Text *why) {
    char numpy_error[512], executable[PATH_MAX], prefix[PATH_MAX], managed[4];
    char *check = run_python(CHECK_NUMPY, NULL);
    void *(*save_thread)(void) = dlsym(lib, "PyEval_SaveThread");
    if (save_thread) save_thread(); /* release the GIL: the export library takes it per call */
    answer_value(check ? check : "", "numpy_error", numpy_error, sizeof numpy_error);
    answer_value(check ? check : "", "executable", executable, sizeof executable);
    answer_value(check ? check : "", "prefix", prefix, sizeof prefix);
    answer_value(check ? check : "", "managed", managed, sizeof managed);
    int ok = check && !numpy_error[0];
    free(check);
    if (ok) return 1;
    /* sys.executable is empty when the library found no interpreter: name the prefix's */
    if (!executable[0] && prefix[0]) snprintf(executable, sizeof executable, "%.4000s/bin/python3", prefix);
    const char *exe = executable[0] ? executable : label;
    Text msg = {0};
    text_add(&msg, "numpy is not importable in the Python %s (%s, loaded from %s)", exe,
             numpy_error[0] ? numpy_error : "the check did not run", label);
    numpy_advice(&msg, exe, managed[0] == '1');
    text_add(why, "%s", text_str(&msg));
    sticky_failure = msg.failed ? strdup(text_str(&msg)) : msg.s;
    if (msg.failed) text_free(&msg);
    return 0;
}

/* Initialise the Python of `lib` (program name = `program`, or the library's default when NULL),
 * check numpy, release the GIL. 0 and the reason in why on failure. */
static int start_python(void *lib, const char *program, const char *label, Text *why) {
    if (!bind_python(lib)) {
        text_add(why, "%s: not a usable libpython (Python C API functions missing)", label);
        return 0;
    }
    if (py.IsInitialized()) return 1;
    int started = dlsym(lib, "PyInitConfig_Create") ? initialise_from_config(lib, program, label, why)
                                                    : initialise_legacy(lib, program, label, why);
    if (!started) return 0;
    if (!py.IsInitialized()) {
        text_add(why, "%s: Python did not initialise", label);
        return 0;
    }
    return check_numpy(lib, label, why);
}

/* Try one interpreter: ask it, then start its libpython. 1 = Python runs; 0 = skipped (reason in
 * tried); a Python without numpy is remembered in no_numpy. */
static int try_interpreter(const char *exe, const char *origin, Text *tried, Text *no_numpy) {
    Interpreter it;
    memset(&it, 0, sizeof it);
    Text why = {0};
    int ok = 0;
    if (access(exe, X_OK) != 0) {
        text_add(tried, "\n  %s %s: %s", origin, exe, strerror(errno));
        goto cleanup;
    }
    if (!ask(exe, &it, &why)) {
        text_add(tried, "\n  %s %s: %s", origin, exe, text_str(&why));
        goto cleanup;
    }
    if (!it.numpy[0]) {
        text_add(tried, "\n  %s %s (Python %s): numpy not importable (%s)", origin, exe, it.version, it.numpy_error);
        if (!no_numpy->n) {
            text_add(no_numpy, "numpy is not importable in the Python %s (%s)", exe, it.numpy_error);
            numpy_advice(no_numpy, exe, it.managed[0] == '1');
        }
        goto cleanup;
    }
    if (!it.libpython[0]) {
        text_add(tried, "\n  %s %s (Python %s): no shared libpython (an interpreter built without --enable-shared "
                        "cannot be loaded into another program)", origin, exe, it.version);
        goto cleanup;
    }
    void *lib = dlopen(it.libpython, RTLD_NOW | RTLD_GLOBAL);
    if (!lib) {
        text_add(tried, "\n  %s %s: dlopen(%s) failed: %s", origin, exe, it.libpython, dlerror());
        goto cleanup;
    }
    const char *program = it.executable[0] ? it.executable : exe;
    if (!start_python(lib, program, exe, &why)) {
        text_add(tried, "\n  %s %s: %s", origin, exe, text_str(&why));
        goto cleanup;
    }
    snprintf(python_used, sizeof python_used, "%s (Python %s, %s)", program, it.version, it.libpython);
    ok = 1;
cleanup:
    text_free(&why);
    return ok;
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
    Text why = {0};
    char program[PATH_MAX];
    int ok = 0;
    void *lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (!lib) {
        text_add(tried, "\n  %s %s: %s", origin, path, dlerror());
        goto cleanup;
    }
    if (!start_python(lib, interpreter_of(lib, program, sizeof program) ? program : NULL, path, &why)) {
        text_add(tried, "\n  %s %s: %s", origin, path, text_str(&why));
        goto cleanup;
    }
    snprintf(python_used, sizeof python_used, "%s", path);
    ok = 1;
cleanup:
    text_free(&why);
    return ok;
}

/* (a) ABS_COSIM_PYTHON, the only candidate when it is set. */
static int try_named_python(const char *env, Text *why) {
    Text tried = {0}, no_numpy = {0};
    const char *base = strrchr(env, '/') ? strrchr(env, '/') + 1 : env;
    int ok = strncmp(base, "libpython", 9) == 0 ? try_libpython(env, "ABS_COSIM_PYTHON", &tried)
                                                : try_interpreter(env, "ABS_COSIM_PYTHON", &tried, &no_numpy);
    if (!ok && sticky_failure) text_add(why, "%s (ABS_COSIM_PYTHON)", sticky_failure);
    else if (!ok && no_numpy.n) text_add(why, "%s (ABS_COSIM_PYTHON)", text_str(&no_numpy));
    else if (!ok)
        text_add(why, "no Python found: ABS_COSIM_PYTHON names no usable Python 3 with numpy; tried:%s",
                 text_str(&tried));
    text_free(&tried);
    text_free(&no_numpy);
    return ok;
}

/* (c) the first python3 on PATH, into exe ("" when there is none). */
static void python_on_path(char *exe, size_t size) {
    const char *path = getenv("PATH");
    exe[0] = '\0';
    for (const char *p = path ? path : ""; *p;) {
        const char *e = strchr(p, ':');
        size_t n = e ? (size_t)(e - p) : strlen(p);
        if (n) {
            snprintf(exe, size, "%.*s/python3", (int)n, p);
            if (access(exe, X_OK) == 0) return;
        }
        exe[0] = '\0';
        p += n + (e ? 1 : 0);
    }
}

/* Find and start a Python with numpy (the order in the header). 1 = Python runs; 0 = message in why. */
static int find_python(const char *resources, Text *why) {
    const char *env = getenv("ABS_COSIM_PYTHON");
    if (env && *env) return try_named_python(env, why);
    Text tried = {0}, no_numpy = {0};
    int ok = 0;
    /* (b) the interpreter that built the FMU */
    char file[PATH_MAX + 64], built[PATH_MAX] = "", exe[PATH_MAX];
    snprintf(file, sizeof file, "%s/%s", resources, BUILD_PYTHON_FILE);
    FILE *f = fopen(file, "r");
    if (f) {
        if (fgets(built, sizeof built, f)) built[strcspn(built, "\r\n")] = '\0';
        fclose(f);
    }
    if (built[0]) ok = try_interpreter(built, "the interpreter that built the FMU", &tried, &no_numpy);
    /* (c) python3 on PATH */
    if (!ok && !sticky_failure) {
        python_on_path(exe, sizeof exe);
        if (!exe[0]) text_add(&tried, "\n  python3 on PATH: not found (PATH=%s)", getenv("PATH") ? getenv("PATH") : "");
        else if (!(built[0] && strcmp(exe, built) == 0))
            ok = try_interpreter(exe, "python3 on PATH:", &tried, &no_numpy);
    }
    /* (d) the usual sonames: only when no interpreter was found at all (numpy is checked after
     * initialisation, so a libpython without numpy ends the search) */
    for (int minor = 14; minor >= 8 && !ok && !sticky_failure && !no_numpy.n; minor--) {
        char soname[32];
        snprintf(soname, sizeof soname, "libpython3.%d.so.1.0", minor);
        ok = try_libpython(soname, "soname", &tried);
    }
    /* every candidate, each with its reason (the last one's failure alone hides where the others went) */
    if (!ok && sticky_failure) text_add(why, "%s; tried:%s", sticky_failure, text_str(&tried));
    else if (!ok && no_numpy.n) text_add(why, "%s; tried:%s", text_str(&no_numpy), text_str(&tried));
    else if (!ok)
        text_add(why, "no Python found: install Python 3 with numpy (and its shared libpython), or set "
                      "ABS_COSIM_PYTHON to its interpreter or libpython; tried:%s", text_str(&tried));
    text_free(&tried);
    text_free(&no_numpy);
    return ok;
}

/* A Python in this process, started if it is there but not running (a host linked with -lpython),
 * or found and started. 1 = Python runs. */
static int ensure_python(const char *resources, Text *why) {
    void *present = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!present) return find_python(resources, why);
    if (!((int (*)(void))present)() && !start_python(RTLD_DEFAULT, NULL, "the process's libpython", why)) return 0;
    if (!bind_python(RTLD_DEFAULT)) {
        text_add(why, "the process's Python lacks C API functions");
        return 0;
    }
    return 1;
}

/* ---- exit: reset the export library's shared state before the C++ runtime destroys it ------------ */
static void reset_export_state(void) {
    if (finalize_export) finalize_export();
}

/* This library stays loaded to the end (its exit hook must outlive every dlclose of the host), and
 * the hook is registered after the export library was loaded: exit handlers run in reverse order,
 * so it runs before the C++ runtime destroys the export library's state. */
static void hold_until_exit(void *lib) {
    *(void **)&finalize_export = dlsym(lib, "finalizePythonInterpreter");
    if (loader_folder()[0]) {
        Dl_info info;
        if (dladdr((void *)&reset_export_state, &info) && info.dli_fname)
            dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    }
    if (finalize_export) atexit(reset_export_state);
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int load_export_library(const char *resources, const char *platform_dir, const char *file,
                               int (*bind)(void *, Text *), Text *why) {
    if (export_lib) return 1;
    if (sticky_failure) {
        text_add(why, "%s", sticky_failure);
        return 0;
    }
    if (!ensure_python(resources, why)) return 0;
    char path[2 * PATH_MAX];
    snprintf(path, sizeof path, "%s/%s", loader_folder(), file);
    if (!loader_folder()[0] || !is_file(path))
        snprintf(path, sizeof path, "%.*s/../binaries/%s/%s", PATH_MAX, resources, platform_dir, file);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!lib) {
        text_add(why, "cannot load the export library %s: %s", path, dlerror());
        return 0;
    }
    if (!bind(lib, why)) return 0;
    hold_until_exit(lib);
    export_lib = lib;
    return 1;
}

int export_library(const char *resources, const char *platform_dir, const char *file,
                   int (*bind)(void *lib, Text *why), Text *why) {
    pthread_mutex_lock(&load_lock);
    int ok = load_export_library(resources, platform_dir, file, bind, why);
    pthread_mutex_unlock(&load_lock);
    return ok;
}

/* The traceback of importing the FMU's script (after the export library failed to instantiate). */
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

char *script_traceback(const char *resources) {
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
