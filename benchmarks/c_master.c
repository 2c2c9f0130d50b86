/* The physical limit of the stepper's design: a pure C master making the same FMI calls on
 * the same FMU binaries (dlopen'ed from the extracted FMUs), Gauss-Seidel as twist-fmi does:
 * per step k, at t_k = k h: get plant q, qd, omega; set controller q, qd; get controller
 * x1, x2, u, tau, V; set plant tau; doStep plant, doStep controller (skipped at t_n).
 * Built and driven by benchmarks/bench_step_loop.py.
 *
 *   c_master MODE FMI H N OUT CTRL_LIB CTRL_TOKEN CTRL_RES CTRL_PARAMS
 *            PLANT_LIB PLANT_TOKEN PLANT_RES PLANT_PARAMS VRS
 *
 * MODE   gs: the full loop;
 *        split: the full loop with the clock read before a step's exchange, between it and
 *        the doSteps, and after them; prints "exchange <s> steps <s>": the medians over the
 *        steps of each part (medians: a preempted step does not count), the clock's own cost
 *        (the median of empty intervals) taken off. For the per-step time split.
 * OUT    file for the (N+1) x 8 trajectory (q, qd, omega, x1, x2, u, tau, V as float64), or -
 * PARAMS start values "r<vr>=<value>,b<vr>=<0|1>,...", or -
 * VRS    pq,pqd,pomega,ptau,cq,cqd,cx1,cx2,cu,ctau,cV
 * Prints "seconds <wall time of the loop> cpu <CPU time of the process in it>" and exits 0, or
 * names the failed call and exits 1. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

typedef struct {
    int fmi;
    void *inst;
    fmi2GetRealTYPE *get2; fmi2SetRealTYPE *set2; fmi2DoStepTYPE *step2;
    fmi3GetFloat64TYPE *get3; fmi3SetFloat64TYPE *set3; fmi3DoStepTYPE *step3;
} Comp;

static void die(const char *what) {
    fprintf(stderr, "c_master: %s\n", what);
    exit(1);
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) die(name);
    return p;
}

#define LOAD(dst, lib, name) (*(void **)(&(dst)) = sym(lib, name))

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    va_list ap;
    (void)env; (void)category;
    va_start(ap, message);
    fprintf(stderr, "[%s %d] ", name, (int)status);
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env; (void)category;
    fprintf(stderr, "[%d] %s\n", (int)status, message);
}

static const fmi2CallbackFunctions callbacks2 = {logger2, calloc, free, NULL, NULL};

static void set_params(Comp *c, void *lib, const char *spec) {
    char *s, *tok, *save = NULL;
    if (strcmp(spec, "-") == 0) return;
    s = malloc(strlen(spec) + 1);
    if (!s) die("malloc");
    strcpy(s, spec);
    for (tok = strtok_r(s, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        unsigned int vr = (unsigned int)strtoul(tok + 1, NULL, 10);
        const char *eq = strchr(tok, '=');
        int st;
        if (!eq) die("bad parameter");
        if (tok[0] == 'r') {
            double v = strtod(eq + 1, NULL);
            st = c->fmi == 2 ? (int)c->set2(c->inst, &vr, 1, &v) : (int)c->set3(c->inst, &vr, 1, &v, 1);
        } else {
            int b = atoi(eq + 1);
            if (c->fmi == 2) {
                fmi2SetBooleanTYPE *f;
                LOAD(f, lib, "fmi2SetBoolean");
                st = (int)f(c->inst, &vr, 1, &b);
            } else {
                fmi3SetBooleanTYPE *f;
                fmi3Boolean v = b != 0;
                LOAD(f, lib, "fmi3SetBoolean");
                st = (int)f(c->inst, &vr, 1, &v, 1);
            }
        }
        if (st > 1) die("setting a parameter");
    }
    free(s);
}

static void open_comp(Comp *c, int fmi, const char *path, const char *name, const char *token, const char *res,
                      const char *params, double T) {
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die(dlerror());
    c->fmi = fmi;
    if (fmi == 2) {
        fmi2InstantiateTYPE *inst; fmi2SetupExperimentTYPE *setup;
        fmi2EnterInitializationModeTYPE *enter; fmi2ExitInitializationModeTYPE *exit_;
        LOAD(inst, lib, "fmi2Instantiate"); LOAD(setup, lib, "fmi2SetupExperiment");
        LOAD(enter, lib, "fmi2EnterInitializationMode"); LOAD(exit_, lib, "fmi2ExitInitializationMode");
        LOAD(c->get2, lib, "fmi2GetReal"); LOAD(c->set2, lib, "fmi2SetReal"); LOAD(c->step2, lib, "fmi2DoStep");
        c->inst = inst(name, fmi2CoSimulation, token, res, &callbacks2, fmi2False, fmi2False);
        if (!c->inst) die("fmi2Instantiate");
        set_params(c, lib, params);
        if (setup(c->inst, fmi2False, 0.0, 0.0, fmi2True, T) > fmi2Warning) die("fmi2SetupExperiment");
        if (enter(c->inst) > fmi2Warning || exit_(c->inst) > fmi2Warning) die("fmi2 initialization");
    } else {
        fmi3InstantiateCoSimulationTYPE *inst;
        fmi3EnterInitializationModeTYPE *enter; fmi3ExitInitializationModeTYPE *exit_;
        LOAD(inst, lib, "fmi3InstantiateCoSimulation");
        LOAD(enter, lib, "fmi3EnterInitializationMode"); LOAD(exit_, lib, "fmi3ExitInitializationMode");
        LOAD(c->get3, lib, "fmi3GetFloat64"); LOAD(c->set3, lib, "fmi3SetFloat64"); LOAD(c->step3, lib, "fmi3DoStep");
        c->inst = inst(name, token, res, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger3, NULL);
        if (!c->inst) die("fmi3InstantiateCoSimulation");
        set_params(c, lib, params);
        if (enter(c->inst, fmi3False, 0.0, 0.0, fmi3True, T) > fmi3Warning) die("fmi3EnterInitializationMode");
        if (exit_(c->inst) > fmi3Warning) die("fmi3ExitInitializationMode");
    }
}

static int get(const Comp *c, const unsigned int *vr, size_t n, double *v) {
    return c->fmi == 2 ? (int)c->get2(c->inst, vr, n, v) : (int)c->get3(c->inst, vr, n, v, n);
}

static int set(const Comp *c, const unsigned int *vr, size_t n, const double *v) {
    return c->fmi == 2 ? (int)c->set2(c->inst, vr, n, v) : (int)c->set3(c->inst, vr, n, v, n);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int step(const Comp *c, double t, double h) {
    if (c->fmi == 2) return (int)c->step2(c->inst, t, h, fmi2True);
    {
        fmi3Boolean ev, term, early;
        fmi3Float64 last;
        int st = (int)c->step3(c->inst, t, h, fmi3True, &ev, &term, &early, &last);
        return term ? 9 : st;
    }
}

static unsigned int p_out[3], c_in[2], c_out[5], p_tau[1];

/* The full Gauss-Seidel loop over steps k0..k1-1 (k1 = n + 1 includes the exchange at t_n). */
static void loop(const Comp *ctrl, const Comp *plant, double *rec, long k0, long k1, long n, double h) {
    long k;
    for (k = k0; k < k1; ++k) {
        double *r = rec + (size_t)k * 8;
        const double t = (double)k * h;
        if (get(plant, p_out, 3, r)) die("get plant");
        if (set(ctrl, c_in, 2, r)) die("set controller");
        if (get(ctrl, c_out, 5, r + 3)) die("get controller");
        if (set(plant, p_tau, 1, r + 6)) die("set plant");
        if (k == n) break;
        if (step(plant, t, h)) die("doStep plant");
        if (step(ctrl, t, h)) die("doStep controller");
    }
}

static int by_value(const void *a, const void *b) {
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, long n) {
    qsort(v, (size_t)n, sizeof *v, by_value);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* The full loop, timing each step's exchange and doSteps: their medians [s], clock cost off. */
static void timed_loop(const Comp *ctrl, const Comp *plant, double *rec, long n, double h, double *exchange,
                       double *steps) {
    long k;
    double *a = malloc((size_t)n * sizeof(double)), *b = malloc((size_t)n * sizeof(double)), empty;
    if (!a || !b) die("malloc");
    for (k = 0; k < n; ++k) {   /* the cost of reading the clock around nothing */
        const double t = now();
        a[k] = now() - t;
    }
    empty = median(a, n);
    for (k = 0; k < n; ++k) {
        double *r = rec + (size_t)k * 8;
        const double tk = (double)k * h, t0 = now();
        double t1;
        if (get(plant, p_out, 3, r)) die("get plant");
        if (set(ctrl, c_in, 2, r)) die("set controller");
        if (get(ctrl, c_out, 5, r + 3)) die("get controller");
        if (set(plant, p_tau, 1, r + 6)) die("set plant");
        t1 = now();
        if (step(plant, tk, h)) die("doStep plant");
        if (step(ctrl, tk, h)) die("doStep controller");
        a[k] = t1 - t0;
        b[k] = now() - t1;
    }
    *exchange = median(a, n) - empty;
    *steps = median(b, n) - empty;
    free(a);
    free(b);
}

int main(int argc, char **argv) {
    Comp ctrl, plant;
    unsigned int vr[11];
    double h, *rec, secs;
    long n;
    int fmi, split, i;
    struct timespec t0, t1, c0, c1;
    char *s;
    if (argc != 15) die("usage: c_master MODE FMI H N OUT CTRL_LIB CTRL_TOKEN CTRL_RES CTRL_PARAMS "
                        "PLANT_LIB PLANT_TOKEN PLANT_RES PLANT_PARAMS VRS");
    split = strcmp(argv[1], "split") == 0;
    fmi = atoi(argv[2]);
    h = strtod(argv[3], NULL);
    n = strtol(argv[4], NULL, 10);
    for (i = 0, s = argv[14]; i < 11; ++i) {
        vr[i] = (unsigned int)strtoul(s, &s, 10);
        if (*s == ',') ++s;
    }
    p_out[0] = vr[0]; p_out[1] = vr[1]; p_out[2] = vr[2]; p_tau[0] = vr[3];
    c_in[0] = vr[4]; c_in[1] = vr[5];
    for (i = 0; i < 5; ++i) c_out[i] = vr[6 + i];
    open_comp(&ctrl, fmi, argv[6], "controller", argv[7], argv[8], argv[9], (double)n * h);
    open_comp(&plant, fmi, argv[10], "plant", argv[11], argv[12], argv[13], (double)n * h);
    rec = calloc((size_t)(n + 1) * 8, sizeof(double));
    if (!rec) die("calloc");
    if (split) {
        double exchange, alone;
        timed_loop(&ctrl, &plant, rec, n, h, &exchange, &alone);
        printf("exchange %.9e steps %.9e\n", exchange, alone);
        free(rec);
        return 0;
    }
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    loop(&ctrl, &plant, rec, 0, n + 1, n, h);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
    secs = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    if (strcmp(argv[5], "-") != 0) {
        FILE *f = fopen(argv[5], "wb");
        if (!f || fwrite(rec, sizeof(double), (size_t)(n + 1) * 8, f) != (size_t)(n + 1) * 8) die("writing OUT");
        fclose(f);
    }
    printf("seconds %.9e cpu %.9e\n", secs,
           (double)(c1.tv_sec - c0.tv_sec) + 1e-9 * (double)(c1.tv_nsec - c0.tv_nsec));
    free(rec);
    return 0;
}
