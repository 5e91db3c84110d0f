/*
 * fmu_host: a minimal FMI 2.0 and 3.0 co-simulation host in C for the abs-cosim FMUs (no Python in it).
 *
 * Loads the shared library of an unzipped FMU with dlopen, instantiates it, sets parameters,
 * initializes it and steps it at a fixed communication step, in one of two modes (the FMI version is
 * the model description's fmiVersion; the calls of each version: fmi2_backend.c, fmi3_backend.c):
 *
 *  - profile (the default; the AbsRig plant): a brake-torque step profile (torque_before until
 *    t_switch, then torque_after), until the FMU's Boolean output "stopped" is true or the stop time
 *    is reached. Prints  time,omega1,omega2,vehicle_speed,slip,distance
 *  - --inputs FILE.csv --outputs NAME,NAME,... (any of the six FMUs): the CSV's header is
 *    time,<input>,...; row k holds the inputs set at t_k and held over [t_k, t_k + h). Runs for
 *    min(stop / h, rows - 1) steps. Prints  time,<output>,...  (Real with %.17g, Integer and Boolean
 *    as integers).
 *
 * Sampling convention (that of cosim.master): the row at t_k holds the outputs at t_k; the inputs of
 * t_k are then set and held over [t_k, t_k + h). t_k = k * h (integer counter).
 *
 * Usage:
 *     fmu_host UNZIPPED_FMU_DIR [--set NAME=VALUE]... [--step H] [--stop T]
 *                               [--switch T] [--torque-before TB0] [--torque-after TB1]
 *                               [--inputs FILE.csv --outputs NAMES] [--instance NAME]
 *                               [--resource-uri URI] [--probe-after-fatal]
 *
 * Defaults: step 1e-3 s, stop 3 s, switch 0.1 s, torque 0 then 5 N.m, instance "plant" (profile) or
 * "fmu" (inputs), resource location file://<dir>/resources (FMI 3.0: the path <dir>/resources/).
 * --probe-after-fatal: when a call returns Fatal, call GetReal (FMI 3.0: GetFloat64), DoStep and
 * FreeInstance once more and print their statuses on stderr (what an FMU must survive from a careless
 * host). FMI 3.0: a step that leaves eventHandlingNeeded, terminateSimulation or earlyReturn true
 * fails (they start true, so an FMU that does not write them is caught).
 * Parameters may be Real, Integer, Boolean (true/false/1/0) or String: the type is read from the
 * FMU's modelDescription.xml (a deliberately small attribute scanner, enough for pythonfmu's files).
 *
 * Exit codes: 0 ok, 1 usage, 2 the FMU could not be loaded, 3 an FMI call failed.
 *
 * The abs-cosim FMUs' Linux binary is a loader that finds a Python with numpy by itself when the
 * process has none (see hosts/README.md): this host needs no environment variable and no libpython.
 *
 * The host leaves with _exit() once its output is flushed (stdout and stderr): pythonfmu FMUs not built
 * by abs-cosim can abort a process at exit (docs/PYTHONFMU.md#exit-abort).
 */
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "backend.h"

#define MAX_PARAMS 64
#define MAX_IO 64

const char *status_name(const Backend *backend, int status) {
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    static char text[32];
    if (status < 0 || status > 5) return "unknown status";
    snprintf(text, sizeof text, "%s%s", backend->prefix, names[status]);
    return text;
}

int worst_logged = 0;

void note_logged(int status) {
    if (status > worst_logged && status <= 5) worst_logged = status;
}

/* The name of a call in the FMU's version: GetReal -> fmi2GetReal or fmi3GetFloat64. */
static const char *call_name(const Backend *backend, const char *call) {
    static const char *renamed[][2] = {{"GetReal", "GetFloat64"}, {"GetInteger", "GetInt32"},
                                       {"SetReal", "SetFloat64"}, {"SetInteger", "SetInt32"},
                                       {"Instantiate", "InstantiateCoSimulation"}};
    static char text[64];
    const char *name = call;
    for (size_t i = 0; backend->prefix[3] == '3' && i < sizeof renamed / sizeof *renamed; i++)
        if (strcmp(call, renamed[i][0]) == 0) name = renamed[i][1];
    snprintf(text, sizeof text, "%s%s", backend->prefix, name);
    return text;
}

/* ---- the FMU's functions ---------------------------------------------------------------------- */
/* ---- modelDescription.xml: a small attribute scanner ----------------------------------------- */
static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *buf = malloc((size_t)n + 1);
    if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) { free(buf); buf = NULL; }
    if (buf) buf[n] = '\0';
    fclose(f);
    return buf;
}

/* Copy the value of attribute `attr` of the tag starting at `tag` (up to its '>') into out. */
static int tag_attr(const char *tag, const char *attr, char *out, size_t size) {
    const char *end = strchr(tag, '>');
    char key[128];
    snprintf(key, sizeof key, " %s=\"", attr);
    const char *p = strstr(tag, key);
    if (!p || (end && p > end)) return 0;
    p += strlen(key);
    const char *q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= size) return 0;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 1;
}

typedef struct {
    char name[128];
    ValueReference vr;
    char type[16];   /* FMI 2.0 names: Real, Integer, Boolean, String, Enumeration */
} Variable;

/* The FMI 2.0 type name of the element at elem ("<Real", "<Float64", ...), or NULL. */
static const char *type_of(const char *elem) {
    static const char *types[][2] = {{"Real", "Real"}, {"Integer", "Integer"}, {"Boolean", "Boolean"},
                                     {"String", "String"}, {"Enumeration", "Enumeration"}, {"Float64", "Real"},
                                     {"Int32", "Integer"}};
    for (size_t i = 0; i < sizeof types / sizeof *types; i++) {
        size_t n = strlen(types[i][0]);
        if (strncmp(elem + 1, types[i][0], n) == 0 && strchr(" />", elem[1 + n])) return types[i][1];
    }
    return NULL;
}

/* Find the variable `name`: its value reference and type (FMI 2.0: a ScalarVariable with a type
 * element inside; FMI 3.0: an element named by its type). */
static int find_variable(const char *xml, const char *name, Variable *v) {
    char buf[256], vr[32], key[160];
    snprintf(key, sizeof key, " name=\"%s\"", name);
    for (const char *p = strstr(xml, key); p; p = strstr(p + 1, key)) {
        const char *tag = p;
        while (tag > xml && *tag != '<') tag--;
        if (!tag_attr(tag, "name", buf, sizeof buf) || strcmp(buf, name) != 0) continue;
        if (!tag_attr(tag, "valueReference", vr, sizeof vr)) return 0;
        const char *type = NULL;
        if (strncmp(tag, "<ScalarVariable", 15) == 0) {
            const char *body = strchr(tag, '>'), *elem = body ? strchr(body, '<') : NULL;
            type = elem ? type_of(elem) : NULL;
        } else {
            type = type_of(tag);
        }
        if (!type) return 0;
        snprintf(v->name, sizeof v->name, "%s", name);
        v->vr = (ValueReference)strtoul(vr, NULL, 10);
        snprintf(v->type, sizeof v->type, "%s", type);
        return 1;
    }
    return 0;
}

/* ---- status checks ----------------------------------------------------------------------------- */
static const Backend *fmu = NULL;
static int alive = 0;   /* instantiated and not freed */

/* After Error the instance may only be freed (or reset); after Fatal no FMI function may be called
 * at all (FMI 2.0, 2.1.3; FMI 3.0, 2.3.3; docs/PYTHONFMU.md#fatal). */
static void leave(int code) {
    fflush(stdout);
    fflush(stderr);
    _exit(code);   /* see the header: no exit handlers, no pythonfmu library destructor */
}

static int probe_after_fatal = 0;

static void fail(const char *call, int status, double time) {
    fprintf(stderr, "fmu_host: %s returned %s at t = %.9g s\n", call_name(fmu, call), status_name(fmu, status), time);
    if (alive && status == 4 && probe_after_fatal) {
        ValueReference vr = 0;
        double x = 0;
        char fatal[32];   /* status_name and call_name return static buffers */
        snprintf(fatal, sizeof fatal, "%s", status_name(fmu, 4));
        int got = fmu->get_real(&vr, 1, &x);   /* the FMU logs before the line below is written */
        fprintf(stderr, "fmu_host: after %s: %s -> ", fatal, call_name(fmu, "GetReal"));
        fprintf(stderr, "%s\n", status_name(fmu, got));
        int stepped = fmu->do_step(time, 1e-3);
        fprintf(stderr, "fmu_host: after %s: %s -> ", fatal, call_name(fmu, "DoStep"));
        fprintf(stderr, "%s\n", status_name(fmu, stepped));
        fmu->free_instance();
        fprintf(stderr, "fmu_host: after %s: %s returned\n", fatal, call_name(fmu, "FreeInstance"));
    } else if (alive && status != 4) {
        fmu->free_instance();
    }
    leave(3);
}

/* CHECK(SetupExperiment, setup, (stop), t): call fmu->setup and stop on a status above Warning,
 * naming the FMI function (fmi2SetupExperiment) in the message */
#define CHECK(call, function, args, time)                  \
    do {                                                   \
        int status_ = fmu->function args;                  \
        if (status_ > 1) fail(#call, status_, (time));     \
    } while (0)

static void usage(void) {
    fprintf(stderr,
            "usage: fmu_host UNZIPPED_FMU_DIR [--set NAME=VALUE]... [--step H] [--stop T]\n"
            "                [--switch T] [--torque-before TB0] [--torque-after TB1]\n"
            "                [--inputs FILE.csv --outputs NAME,...] [--instance NAME]\n"
            "                [--resource-uri URI] [--probe-after-fatal]\n");
    exit(1);
}

static double number(const char *text, const char *what) {
    char *end;
    double x = strtod(text, &end);
    if (*text == '\0' || *end != '\0' || !isfinite(x)) {
        fprintf(stderr, "fmu_host: %s = '%s' is not a finite number\n", what, text);
        exit(1);
    }
    return x;
}

/* The input table: header time,<name>,...; rows of numbers. Returns the number of rows (>= 1). */
static long read_table(const char *path, char names[][128], int *n_names, double **values) {
    char *text = read_file(path);
    if (!text) {
        fprintf(stderr, "fmu_host: cannot read %s\n", path);
        exit(1);
    }
    char *save = NULL, *line = strtok_r(text, "\r\n", &save);
    if (!line || strncmp(line, "time", 4) != 0 || (line[4] != ',' && line[4] != '\0')) {
        fprintf(stderr, "fmu_host: %s: the first line must be time,<input>,...\n", path);
        exit(1);
    }
    *n_names = 0;
    for (char *p = line[4] ? line + 5 : NULL; p;) {
        char *comma = strchr(p, ',');
        if (comma) *comma = '\0';
        if (*n_names == MAX_IO) {
            fprintf(stderr, "fmu_host: %s: more than %d inputs\n", path, MAX_IO);
            exit(1);
        }
        snprintf(names[(*n_names)++], 128, "%s", p);
        p = comma ? comma + 1 : NULL;
    }
    long rows = 0, cap = 1024;
    int width = *n_names + 1;
    double *v = malloc(sizeof(double) * (size_t)(cap * width));
    while ((line = strtok_r(NULL, "\r\n", &save)) != NULL) {
        if (rows == cap) v = realloc(v, sizeof(double) * (size_t)((cap *= 2) * width));
        char *p = line;
        for (int j = 0; j < width; j++) {
            char *end;
            v[rows * width + j] = strtod(p, &end);
            if (end == p || (j < width - 1 && *end != ',') || (j == width - 1 && *end != '\0')) {
                fprintf(stderr, "fmu_host: %s line %ld: expected %d numbers\n", path, rows + 2, width);
                exit(1);
            }
            p = end + 1;
        }
        rows++;
    }
    if (rows == 0) {
        fprintf(stderr, "fmu_host: %s has no rows\n", path);
        exit(1);
    }
    free(text);
    *values = v;
    return rows;
}

int main(int argc, char **argv) {
    if (argc < 2) usage();
    const char *dir = argv[1];
    double step = 1e-3, stop = 3.0, t_switch = 0.1, tb0 = 0.0, tb1 = 5.0;
    const char *params[MAX_PARAMS];
    const char *inputs_csv = NULL, *outputs_list = NULL, *instance_name = NULL, *resource_uri = NULL;
    int n_params = 0;
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i];
        if (strcmp(a, "--probe-after-fatal") == 0) {
            probe_after_fatal = 1;
            continue;
        }
        if (i + 1 >= argc) usage();
        const char *value = argv[++i];
        if (strcmp(a, "--set") == 0) {
            if (n_params == MAX_PARAMS || !strchr(value, '=')) usage();
            params[n_params++] = value;
        } else if (strcmp(a, "--step") == 0) step = number(value, "step");
        else if (strcmp(a, "--stop") == 0) stop = number(value, "stop");
        else if (strcmp(a, "--switch") == 0) t_switch = number(value, "switch");
        else if (strcmp(a, "--torque-before") == 0) tb0 = number(value, "torque-before");
        else if (strcmp(a, "--torque-after") == 0) tb1 = number(value, "torque-after");
        else if (strcmp(a, "--inputs") == 0) inputs_csv = value;
        else if (strcmp(a, "--outputs") == 0) outputs_list = value;
        else if (strcmp(a, "--instance") == 0) instance_name = value;
        else if (strcmp(a, "--resource-uri") == 0) resource_uri = value;
        else usage();
    }
    if (!(step > 0) || !(stop > 0)) {
        fprintf(stderr, "fmu_host: step and stop must be > 0\n");
        return 1;
    }
    if (!inputs_csv != !outputs_list) {
        fprintf(stderr, "fmu_host: --inputs and --outputs go together\n");
        return 1;
    }
    int table_mode = inputs_csv != NULL;
    if (!instance_name) instance_name = table_mode ? "fmu" : "plant";

    /* the model description: GUID, model identifier, value references */
    char root[PATH_MAX], path[PATH_MAX + 256];
    if (!realpath(dir, root)) {
        fprintf(stderr, "fmu_host: %s: no such directory\n", dir);
        return 2;
    }
    snprintf(path, sizeof path, "%s/modelDescription.xml", root);
    char *xml = read_file(path);
    if (!xml) {
        fprintf(stderr, "fmu_host: cannot read %s\n", path);
        return 2;
    }
    char guid[128], model[128], version[16];
    const char *md = strstr(xml, "<fmiModelDescription");
    const char *cs = strstr(xml, "<CoSimulation");
    if (!md || !tag_attr(md, "fmiVersion", version, sizeof version) || (version[0] != '2' && version[0] != '3')) {
        fprintf(stderr, "fmu_host: %s: not an FMI 2.0 or 3.0 model description\n", path);
        return 2;
    }
    fmu = version[0] == '3' ? &FMI3_BACKEND : &FMI2_BACKEND;
    if (!tag_attr(md, version[0] == '3' ? "instantiationToken" : "guid", guid, sizeof guid) || !cs ||
        !tag_attr(cs, "modelIdentifier", model, sizeof model)) {
        fprintf(stderr, "fmu_host: %s: no guid or no CoSimulation modelIdentifier\n", path);
        return 2;
    }
    /* profile mode: the plant's outputs and its torque input; table mode: the CSV's inputs and the
     * listed outputs */
    const char *plant_out[] = {"omega1", "omega2", "vehicle_speed", "slip", "distance"};
    char in_names[MAX_IO][128], out_names[MAX_IO][128];
    int n_in = 0, n_out = 0;
    double *table = NULL;
    long rows = 0;
    if (table_mode) {
        rows = read_table(inputs_csv, in_names, &n_in, &table);
        char list[4096];
        snprintf(list, sizeof list, "%s", outputs_list);
        for (char *save = NULL, *p = strtok_r(list, ",", &save); p; p = strtok_r(NULL, ",", &save)) {
            if (n_out == MAX_IO) usage();
            snprintf(out_names[n_out++], 128, "%s", p);
        }
    } else {
        for (int i = 0; i < 5; i++) snprintf(out_names[n_out++], 128, "%s", plant_out[i]);
        snprintf(in_names[n_in++], 128, "%s", "brake_torque");
    }
    Variable out_vars[MAX_IO], in_vars[MAX_IO], v;
    ValueReference in_vr[MAX_IO], out_real_vr[MAX_IO], out_int_vr[MAX_IO], out_bool_vr[MAX_IO], stopped_vr = 0;
    int n_real = 0, n_int = 0, n_bool = 0;
    for (int i = 0; i < n_out; i++) {
        if (!find_variable(xml, out_names[i], &out_vars[i]) || strcmp(out_vars[i].type, "String") == 0 ||
            (!table_mode && strcmp(out_vars[i].type, "Real") != 0)) {
            fprintf(stderr, "fmu_host: the FMU has no %s variable %s\n", table_mode ? "Real, Integer or Boolean" : "Real",
                    out_names[i]);
            return 2;
        }
        const char *t = out_vars[i].type;
        if (strcmp(t, "Real") == 0) out_real_vr[n_real++] = out_vars[i].vr;
        else if (strcmp(t, "Boolean") == 0) out_bool_vr[n_bool++] = out_vars[i].vr;
        else out_int_vr[n_int++] = out_vars[i].vr;
    }
    for (int i = 0; i < n_in; i++) {
        if (!find_variable(xml, in_names[i], &in_vars[i]) || strcmp(in_vars[i].type, "Real") != 0) {
            fprintf(stderr, "fmu_host: the FMU has no Real input %s\n", in_names[i]);
            return 2;
        }
        in_vr[i] = in_vars[i].vr;
    }
    if (!table_mode) {
        if (!find_variable(xml, "stopped", &v) || strcmp(v.type, "Boolean") != 0) {
            fprintf(stderr, "fmu_host: the FMU has no Boolean output stopped\n");
            return 2;
        }
        stopped_vr = v.vr;
    }
    Variable pvars[MAX_PARAMS];
    for (int i = 0; i < n_params; i++) {
        char name[128];
        const char *eq = strchr(params[i], '=');
        snprintf(name, sizeof name, "%.*s", (int)(eq - params[i]), params[i]);
        if (!find_variable(xml, name, &pvars[i])) {
            fprintf(stderr, "fmu_host: the FMU has no variable %s\n", name);
            return 1;
        }
    }

    /* load the library */
    snprintf(path, sizeof path, "%s/binaries/%s/%s.so", root, fmu->platform, model);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmu_host: dlopen(%s) failed: %s\n", path, dlerror());
        return 2;
    }
    if (!fmu->bind(lib)) return 2;
    if (!fmu->instantiate(instance_name, guid, root, resource_uri)) {
        fprintf(stderr, "fmu_host: %s returned NULL\n", call_name(fmu, "Instantiate"));
        leave(3);
    }
    alive = 1;
    CHECK(SetupExperiment, setup, (stop), 0.0);
    for (int i = 0; i < n_params; i++) {
        const char *value = strchr(params[i], '=') + 1;
        Variable *p = &pvars[i];
        if (strcmp(p->type, "Real") == 0) {
            double x = number(value, p->name);
            CHECK(SetReal, set_real, (&p->vr, 1, &x), 0.0);
        } else if (strcmp(p->type, "Integer") == 0 || strcmp(p->type, "Enumeration") == 0) {
            int x = (int)number(value, p->name);
            CHECK(SetInteger, set_integer, (&p->vr, 1, &x), 0.0);
        } else if (strcmp(p->type, "Boolean") == 0) {
            int x = strcmp(value, "true") == 0 || strcmp(value, "1") == 0;
            CHECK(SetBoolean, set_boolean, (&p->vr, 1, &x), 0.0);
        } else {
            const char *x = value;
            CHECK(SetString, set_string, (&p->vr, 1, &x), 0.0);
        }
    }
    CHECK(EnterInitializationMode, enter_initialization, (), 0.0);
    CHECK(ExitInitializationMode, exit_initialization, (), 0.0);

    /* the loop: outputs at t_k, inputs of t_k held over [t_k, t_k + h) */
    printf("time");
    for (int i = 0; i < n_out; i++) printf(",%s", out_names[i]);
    printf("\n");
    long n_steps = lround(stop / step);
    if (table_mode && n_steps > rows - 1) n_steps = rows - 1;
    double y[MAX_IO], u[MAX_IO];
    int yi[MAX_IO], yb[MAX_IO], stopped = 0;
    long k = 0;
    for (;; k++) {
        double t = k * step;
        if (n_real) CHECK(GetReal, get_real, (out_real_vr, (size_t)n_real, y), t);
        if (n_int) CHECK(GetInteger, get_integer, (out_int_vr, (size_t)n_int, yi), t);
        if (n_bool) CHECK(GetBoolean, get_boolean, (out_bool_vr, (size_t)n_bool, yb), t);
        if (!table_mode) CHECK(GetBoolean, get_boolean, (&stopped_vr, 1, &stopped), t);
        printf("%.17g", t);
        for (int i = 0, r = 0, n = 0, b = 0; i < n_out; i++) {
            const char *type = out_vars[i].type;
            if (strcmp(type, "Real") == 0) printf(",%.17g", y[r++]);
            else if (strcmp(type, "Boolean") == 0) printf(",%d", yb[b++] ? 1 : 0);
            else printf(",%d", (int)yi[n++]);
        }
        printf("\n");
        if (stopped || k >= n_steps) break;
        if (table_mode)
            for (int i = 0; i < n_in; i++) u[i] = table[k * (n_in + 1) + 1 + i];
        else
            u[0] = t < t_switch ? tb0 : tb1;
        CHECK(SetReal, set_real, (in_vr, (size_t)n_in, u), t);
        CHECK(DoStep, do_step, (t, step), t);
    }
    fflush(stdout);
    fprintf(stderr, "fmu_host: %ld steps, %s at t = %.9g s; worst status logged: %s\n", k,
            stopped ? "car at rest" : (table_mode ? "end of the inputs or stop time" : "stop time"), k * step,
            status_name(fmu, worst_logged));
    CHECK(Terminate, terminate, (), k * step);
    fmu->free_instance();
    alive = 0;
    free(xml);
    free(table);
    leave(0);
}
