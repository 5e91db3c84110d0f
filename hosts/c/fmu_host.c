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
    while (v && (line = strtok_r(NULL, "\r\n", &save)) != NULL) {
        if (rows == cap) {
            double *grown = realloc(v, sizeof(double) * (size_t)((cap *= 2) * width));
            if (!grown) free(v);
            v = grown;
            if (!v) break;
        }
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
    if (!v) {
        fprintf(stderr, "fmu_host: %s: out of memory\n", path);
        exit(1);
    }
    if (rows == 0) {
        fprintf(stderr, "fmu_host: %s has no rows\n", path);
        exit(1);
    }
    free(text);
    *values = v;
    return rows;
}

/* ---- the run ------------------------------------------------------------------------------------- */
typedef struct {
    const char *dir, *inputs_csv, *outputs_list, *instance_name, *resource_uri;
    const char *params[MAX_PARAMS];
    int n_params, table_mode;
    double step, stop, t_switch, tb0, tb1;
} Options;

typedef struct {
    char root[PATH_MAX], guid[128], model[128];
    char *xml;
    char in_names[MAX_IO][128], out_names[MAX_IO][128];
    int n_in, n_out, n_real, n_int, n_bool;
    Variable out_vars[MAX_IO], in_vars[MAX_IO], pvars[MAX_PARAMS];
    ValueReference in_vr[MAX_IO], real_vr[MAX_IO], int_vr[MAX_IO], bool_vr[MAX_IO], stopped_vr;
    double *table;
    long rows;
} Model;

static void parse_options(int argc, char **argv, Options *o) {
    *o = (Options){.dir = argv[1], .step = 1e-3, .stop = 3.0, .t_switch = 0.1, .tb0 = 0.0, .tb1 = 5.0};
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i];
        if (strcmp(a, "--probe-after-fatal") == 0) {
            probe_after_fatal = 1;
            continue;
        }
        if (i + 1 >= argc) usage();
        const char *value = argv[++i];
        if (strcmp(a, "--set") == 0) {
            if (o->n_params == MAX_PARAMS || !strchr(value, '=')) usage();
            o->params[o->n_params++] = value;
        } else if (strcmp(a, "--step") == 0) o->step = number(value, "step");
        else if (strcmp(a, "--stop") == 0) o->stop = number(value, "stop");
        else if (strcmp(a, "--switch") == 0) o->t_switch = number(value, "switch");
        else if (strcmp(a, "--torque-before") == 0) o->tb0 = number(value, "torque-before");
        else if (strcmp(a, "--torque-after") == 0) o->tb1 = number(value, "torque-after");
        else if (strcmp(a, "--inputs") == 0) o->inputs_csv = value;
        else if (strcmp(a, "--outputs") == 0) o->outputs_list = value;
        else if (strcmp(a, "--instance") == 0) o->instance_name = value;
        else if (strcmp(a, "--resource-uri") == 0) o->resource_uri = value;
        else usage();
    }
    if (!(o->step > 0) || !(o->stop > 0)) {
        fprintf(stderr, "fmu_host: step and stop must be > 0\n");
        exit(1);
    }
    if (!o->inputs_csv != !o->outputs_list) {
        fprintf(stderr, "fmu_host: --inputs and --outputs go together\n");
        exit(1);
    }
    o->table_mode = o->inputs_csv != NULL;
    if (!o->instance_name) o->instance_name = o->table_mode ? "fmu" : "plant";
}

/* The model description: FMI version (the backend), token, model identifier. 0, or the exit code. */
static int read_model(const Options *o, Model *m) {
    char path[PATH_MAX + 256], version[16];
    if (!realpath(o->dir, m->root)) {
        fprintf(stderr, "fmu_host: %s: no such directory\n", o->dir);
        return 2;
    }
    snprintf(path, sizeof path, "%s/modelDescription.xml", m->root);
    if (!(m->xml = read_file(path))) {
        fprintf(stderr, "fmu_host: cannot read %s\n", path);
        return 2;
    }
    const char *md = strstr(m->xml, "<fmiModelDescription"), *cs = strstr(m->xml, "<CoSimulation");
    if (!md || !tag_attr(md, "fmiVersion", version, sizeof version) || (version[0] != '2' && version[0] != '3')) {
        fprintf(stderr, "fmu_host: %s: not an FMI 2.0 or 3.0 model description\n", path);
        return 2;
    }
    fmu = version[0] == '3' ? &FMI3_BACKEND : &FMI2_BACKEND;
    if (!tag_attr(md, version[0] == '3' ? "instantiationToken" : "guid", m->guid, sizeof m->guid) || !cs ||
        !tag_attr(cs, "modelIdentifier", m->model, sizeof m->model)) {
        fprintf(stderr, "fmu_host: %s: no guid or no CoSimulation modelIdentifier\n", path);
        return 2;
    }
    return 0;
}

/* The variables of the run: profile mode, the plant's outputs and its torque input; table mode, the
 * CSV's inputs and the listed outputs; and the parameters to set. 0, or the exit code. */
static int find_variables(const Options *o, Model *m) {
    static const char *plant_out[] = {"omega1", "omega2", "vehicle_speed", "slip", "distance"};
    Variable v;
    if (o->table_mode) {
        m->rows = read_table(o->inputs_csv, m->in_names, &m->n_in, &m->table);
        char list[4096];
        snprintf(list, sizeof list, "%s", o->outputs_list);
        for (char *save = NULL, *p = strtok_r(list, ",", &save); p; p = strtok_r(NULL, ",", &save)) {
            if (m->n_out == MAX_IO) usage();
            snprintf(m->out_names[m->n_out++], 128, "%s", p);
        }
    } else {
        for (int i = 0; i < 5; i++) snprintf(m->out_names[m->n_out++], 128, "%s", plant_out[i]);
        snprintf(m->in_names[m->n_in++], 128, "%s", "brake_torque");
    }
    for (int i = 0; i < m->n_out; i++) {
        Variable *out = &m->out_vars[i];
        if (!find_variable(m->xml, m->out_names[i], out) || strcmp(out->type, "String") == 0 ||
            (!o->table_mode && strcmp(out->type, "Real") != 0)) {
            fprintf(stderr, "fmu_host: the FMU has no %s variable %s\n",
                    o->table_mode ? "Real, Integer or Boolean" : "Real", m->out_names[i]);
            return 2;
        }
        if (strcmp(out->type, "Real") == 0) m->real_vr[m->n_real++] = out->vr;
        else if (strcmp(out->type, "Boolean") == 0) m->bool_vr[m->n_bool++] = out->vr;
        else m->int_vr[m->n_int++] = out->vr;
    }
    for (int i = 0; i < m->n_in; i++) {
        if (!find_variable(m->xml, m->in_names[i], &m->in_vars[i]) || strcmp(m->in_vars[i].type, "Real") != 0) {
            fprintf(stderr, "fmu_host: the FMU has no Real input %s\n", m->in_names[i]);
            return 2;
        }
        m->in_vr[i] = m->in_vars[i].vr;
    }
    if (!o->table_mode) {
        if (!find_variable(m->xml, "stopped", &v) || strcmp(v.type, "Boolean") != 0) {
            fprintf(stderr, "fmu_host: the FMU has no Boolean output stopped\n");
            return 2;
        }
        m->stopped_vr = v.vr;
    }
    for (int i = 0; i < o->n_params; i++) {
        char name[128];
        const char *eq = strchr(o->params[i], '=');
        snprintf(name, sizeof name, "%.*s", (int)(eq - o->params[i]), o->params[i]);
        if (!find_variable(m->xml, name, &m->pvars[i])) {
            fprintf(stderr, "fmu_host: the FMU has no variable %s\n", name);
            return 1;
        }
    }
    return 0;
}

/* Load the library and instantiate (leaves with 2 or 3 when that fails). */
static void start(const Options *o, const Model *m) {
    char path[PATH_MAX + 256];
    snprintf(path, sizeof path, "%s/binaries/%s/%s.so", m->root, fmu->platform, m->model);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmu_host: dlopen(%s) failed: %s\n", path, dlerror());
        leave(2);
    }
    if (!fmu->bind(lib)) leave(2);
    if (!fmu->instantiate(o->instance_name, m->guid, m->root, o->resource_uri)) {
        fprintf(stderr, "fmu_host: %s returned NULL\n", call_name(fmu, "Instantiate"));
        leave(3);
    }
    alive = 1;
}

/* Setup, the parameters, Initialization Mode. */
static void initialize(const Options *o, const Model *m) {
    CHECK(SetupExperiment, setup, (o->stop), 0.0);
    for (int i = 0; i < o->n_params; i++) {
        const char *value = strchr(o->params[i], '=') + 1;
        const Variable *p = &m->pvars[i];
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
}

/* The loop: outputs at t_k, inputs of t_k held over [t_k, t_k + h). Returns the last k. */
static long run(const Options *o, const Model *m, int *stopped) {
    printf("time");
    for (int i = 0; i < m->n_out; i++) printf(",%s", m->out_names[i]);
    printf("\n");
    long n_steps = lround(o->stop / o->step), k = 0;
    if (o->table_mode && n_steps > m->rows - 1) n_steps = m->rows - 1;
    double y[MAX_IO], u[MAX_IO];
    int yi[MAX_IO], yb[MAX_IO];
    *stopped = 0;
    for (;; k++) {
        double t = k * o->step;
        if (m->n_real) CHECK(GetReal, get_real, (m->real_vr, (size_t)m->n_real, y), t);
        if (m->n_int) CHECK(GetInteger, get_integer, (m->int_vr, (size_t)m->n_int, yi), t);
        if (m->n_bool) CHECK(GetBoolean, get_boolean, (m->bool_vr, (size_t)m->n_bool, yb), t);
        if (!o->table_mode) CHECK(GetBoolean, get_boolean, (&m->stopped_vr, 1, stopped), t);
        printf("%.17g", t);
        for (int i = 0, r = 0, n = 0, b = 0; i < m->n_out; i++) {
            const char *type = m->out_vars[i].type;
            if (strcmp(type, "Real") == 0) printf(",%.17g", y[r++]);
            else if (strcmp(type, "Boolean") == 0) printf(",%d", yb[b++] ? 1 : 0);
            else printf(",%d", yi[n++]);
        }
        printf("\n");
        if (*stopped || k >= n_steps) break;
        if (o->table_mode)
            for (int i = 0; i < m->n_in; i++) u[i] = m->table[k * (m->n_in + 1) + 1 + i];
        else
            u[0] = t < o->t_switch ? o->tb0 : o->tb1;
        CHECK(SetReal, set_real, (m->in_vr, (size_t)m->n_in, u), t);
        CHECK(DoStep, do_step, (t, o->step), t);
    }
    return k;
}

int main(int argc, char **argv) {
    static Options o;
    static Model m;
    if (argc < 2) usage();
    parse_options(argc, argv, &o);
    int code = read_model(&o, &m);
    if (!code) code = find_variables(&o, &m);
    if (code) return code;
    start(&o, &m);
    initialize(&o, &m);
    int stopped;
    long k = run(&o, &m, &stopped);
    fflush(stdout);
    fprintf(stderr, "fmu_host: %ld steps, %s at t = %.9g s; worst status logged: %s\n", k,
            stopped ? "car at rest" : (o.table_mode ? "end of the inputs or stop time" : "stop time"), k * o.step,
            status_name(fmu, worst_logged));
    CHECK(Terminate, terminate, (), k * o.step);
    fmu->free_instance();
    alive = 0;
    free(m.xml);
    free(m.table);
    leave(0);
}
