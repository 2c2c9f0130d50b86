/* A plain C co-simulation master for the platform tests (tests/test_dist.py): it runs
 * closed loops of FMU binaries, FMI 2 or FMI 3 Co-Simulation, with the Gauss-Seidel
 * exchange of benchmarks/c_master.c generalised to any number of components: per step
 * k, at t_k = k h, every link in the order given (get the source's output, set the
 * destination's input), then the recorded values, then doStep of every component in
 * the order given (skipped at t_n).
 *
 * It is cross-compiled with the same toolchain as the FMUs and runs where their
 * binaries run: natively, under wine (LoadLibrary) and under qemu-aarch64 (dlopen).
 * One process runs many loops, so wine starts once for all the Windows binaries.
 *
 * The plan comes on stdin, one statement a line, tokens separated by spaces:
 *   run FMI H N            a new loop: FMI 2 or 3, step H [s] (a C99 hex float), N steps
 *   comp TOKEN PATH        a component: its GUID / instantiationToken, its binary (rest of line)
 *   real VR VALUE          a start value of the last component (VALUE a C99 hex float)
 *   bool VR 0|1            a Boolean start value of the last component
 *   link I VR J VR         connect output VR of component I to input VR of component J (0-based)
 *   rec I VR               record VR of component I
 *   go                     run the loop
 * For each loop it prints "loop K" and N + 1 lines of the recorded values at t_0 .. t_N,
 * each as the 16 hex digits of its IEEE 754 bits, then "end K"; a failed call names
 * itself on stderr, and the program exits 1. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
#include <windows.h>
typedef HMODULE Lib;
#else
#include <dlfcn.h>
typedef void *Lib;
#endif

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#define MAX_COMPS 8
#define MAX_LINKS 32
#define MAX_RECS 32
#define MAX_PARAMS 64
#define LINE 4096

typedef void (*Fn)(void);

typedef struct {
    char token[256], path[LINE];
    int n_params;
    char kind[MAX_PARAMS];     /* 'r' real, 'b' Boolean */
    unsigned int vr[MAX_PARAMS];
    double value[MAX_PARAMS];
    Lib lib;
    void *inst;
    fmi2GetRealTYPE *get2; fmi2SetRealTYPE *set2; fmi2DoStepTYPE *step2;
    fmi2SetBooleanTYPE *setb2; fmi2TerminateTYPE *term2; fmi2FreeInstanceTYPE *free2;
    fmi3GetFloat64TYPE *get3; fmi3SetFloat64TYPE *set3; fmi3DoStepTYPE *step3;
    fmi3SetBooleanTYPE *setb3; fmi3TerminateTYPE *term3; fmi3FreeInstanceTYPE *free3;
} Comp;

typedef struct { int from; unsigned int from_vr; int to; unsigned int to_vr; } Link;
typedef struct { int comp; unsigned int vr; } Rec;

static int fmi, n_comps, n_links, n_recs;
static double h;
static long n_steps;
static Comp comps[MAX_COMPS];
static Link links[MAX_LINKS];
static Rec recs[MAX_RECS];

static void die(const char *what, const char *detail) {
    fprintf(stderr, "closed_loop: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    exit(1);
}

static Lib open_lib(const char *path) {
#ifdef _WIN32
    Lib lib = LoadLibraryA(path);
    if (!lib) die("LoadLibrary failed", path);
#else
    Lib lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die("dlopen failed", dlerror());
#endif
    return lib;
}

/* The function `name` of `lib`, by its plain (undecorated) exported name. */
static Fn sym(Lib lib, const char *name) {
    Fn f;
#ifdef _WIN32
    FARPROC p = GetProcAddress(lib, name);
#else
    void *p = dlsym(lib, name);
#endif
    if (!p) die("missing exported function", name);
    memcpy(&f, &p, sizeof f);
    return f;
}

#define LOAD(dst, lib, name) do { Fn f_ = sym(lib, name); memcpy(&(dst), &f_, sizeof f_); } while (0)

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

static void start(Comp *c, int index, double T) {
    char name[32];
    int i, st = 0;
    snprintf(name, sizeof name, "c%d", index);
    c->lib = open_lib(c->path);
    if (fmi == 2) {
        fmi2InstantiateTYPE *inst; fmi2SetupExperimentTYPE *setup;
        fmi2EnterInitializationModeTYPE *enter; fmi2ExitInitializationModeTYPE *exit_;
        LOAD(inst, c->lib, "fmi2Instantiate"); LOAD(setup, c->lib, "fmi2SetupExperiment");
        LOAD(enter, c->lib, "fmi2EnterInitializationMode"); LOAD(exit_, c->lib, "fmi2ExitInitializationMode");
        LOAD(c->get2, c->lib, "fmi2GetReal"); LOAD(c->set2, c->lib, "fmi2SetReal");
        LOAD(c->step2, c->lib, "fmi2DoStep"); LOAD(c->setb2, c->lib, "fmi2SetBoolean");
        LOAD(c->term2, c->lib, "fmi2Terminate"); LOAD(c->free2, c->lib, "fmi2FreeInstance");
        c->inst = inst(name, fmi2CoSimulation, c->token, "file:///", &callbacks2, fmi2False, fmi2False);
        if (!c->inst) die("fmi2Instantiate", c->path);
        for (i = 0; i < c->n_params && st <= fmi2Warning; ++i) {
            if (c->kind[i] == 'r') {
                st = (int)c->set2(c->inst, &c->vr[i], 1, &c->value[i]);
            } else {
                fmi2Boolean b = c->value[i] != 0.0;
                st = (int)c->setb2(c->inst, &c->vr[i], 1, &b);
            }
        }
        if (st > fmi2Warning) die("setting a start value", c->path);
        if (setup(c->inst, fmi2False, 0.0, 0.0, fmi2True, T) > fmi2Warning) die("fmi2SetupExperiment", c->path);
        if (enter(c->inst) > fmi2Warning || exit_(c->inst) > fmi2Warning) die("fmi2 initialization", c->path);
    } else {
        fmi3InstantiateCoSimulationTYPE *inst;
        fmi3EnterInitializationModeTYPE *enter; fmi3ExitInitializationModeTYPE *exit_;
        LOAD(inst, c->lib, "fmi3InstantiateCoSimulation");
        LOAD(enter, c->lib, "fmi3EnterInitializationMode"); LOAD(exit_, c->lib, "fmi3ExitInitializationMode");
        LOAD(c->get3, c->lib, "fmi3GetFloat64"); LOAD(c->set3, c->lib, "fmi3SetFloat64");
        LOAD(c->step3, c->lib, "fmi3DoStep"); LOAD(c->setb3, c->lib, "fmi3SetBoolean");
        LOAD(c->term3, c->lib, "fmi3Terminate"); LOAD(c->free3, c->lib, "fmi3FreeInstance");
        c->inst = inst(name, c->token, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger3,
                       NULL);
        if (!c->inst) die("fmi3InstantiateCoSimulation", c->path);
        for (i = 0; i < c->n_params && st <= fmi3Warning; ++i) {
            if (c->kind[i] == 'r') {
                st = (int)c->set3(c->inst, &c->vr[i], 1, &c->value[i], 1);
            } else {
                fmi3Boolean b = c->value[i] != 0.0;
                st = (int)c->setb3(c->inst, &c->vr[i], 1, &b, 1);
            }
        }
        if (st > fmi3Warning) die("setting a start value", c->path);
        if (enter(c->inst, fmi3False, 0.0, 0.0, fmi3True, T) > fmi3Warning) die("fmi3EnterInitializationMode", c->path);
        if (exit_(c->inst) > fmi3Warning) die("fmi3ExitInitializationMode", c->path);
    }
}

static void stop(Comp *c) {
    if (fmi == 2) {
        if (c->term2(c->inst) > fmi2Warning) die("fmi2Terminate", c->path);
        c->free2(c->inst);
    } else {
        if (c->term3(c->inst) > fmi3Warning) die("fmi3Terminate", c->path);
        c->free3(c->inst);
    }
#ifdef _WIN32
    FreeLibrary(c->lib);
#else
    dlclose(c->lib);
#endif
}

static double get(const Comp *c, unsigned int vr) {
    double v;
    int st = fmi == 2 ? (int)c->get2(c->inst, &vr, 1, &v) : (int)c->get3(c->inst, &vr, 1, &v, 1);
    if (st > 1) die("get", c->path);
    return v;
}

static void set(const Comp *c, unsigned int vr, double v) {
    int st = fmi == 2 ? (int)c->set2(c->inst, &vr, 1, &v) : (int)c->set3(c->inst, &vr, 1, &v, 1);
    if (st > 1) die("set", c->path);
}

static void step(const Comp *c, double t) {
    int st;
    if (fmi == 2) {
        st = (int)c->step2(c->inst, t, h, fmi2True);
    } else {
        fmi3Boolean ev, term, early;
        fmi3Float64 last;
        st = (int)c->step3(c->inst, t, h, fmi3True, &ev, &term, &early, &last);
        if (term) die("doStep: the FMU asked to terminate", c->path);
    }
    if (st > 1) die("doStep", c->path);
}

/* The 16 hex digits of v's bits, most significant first: exact, and the same text on every C runtime. */
static void put_bits(double v, char *out) {
    static const char digits[] = "0123456789abcdef";
    unsigned char b[8];
    int i;
    memcpy(b, &v, 8);   /* little endian on every platform tested here */
    for (i = 0; i < 8; ++i) {
        out[2 * i] = digits[b[7 - i] >> 4];
        out[2 * i + 1] = digits[b[7 - i] & 15];
    }
}

static void run_loop(int index) {
    long k;
    int i;
    char line[MAX_RECS * 17 + 2];
    for (i = 0; i < n_comps; ++i) start(&comps[i], i, (double)n_steps * h);
    printf("loop %d\n", index);
    for (k = 0; k <= n_steps; ++k) {
        const double t = (double)k * h;
        char *p = line;
        for (i = 0; i < n_links; ++i)
            set(&comps[links[i].to], links[i].to_vr, get(&comps[links[i].from], links[i].from_vr));
        for (i = 0; i < n_recs; ++i) {
            put_bits(get(&comps[recs[i].comp], recs[i].vr), p);
            p[16] = i + 1 < n_recs ? ' ' : '\n';
            p += 17;
        }
        *p = '\0';
        fputs(line, stdout);
        if (k == n_steps) break;
        for (i = 0; i < n_comps; ++i) step(&comps[i], t);
    }
    for (i = 0; i < n_comps; ++i) stop(&comps[i]);
    printf("end %d\n", index);
}

static int index_of(const char *s) {
    int i = atoi(s);
    if (i < 0 || i >= n_comps) die("no such component", s);
    return i;
}

int main(void) {
    char line[LINE];
    int loops = 0;
    while (fgets(line, sizeof line, stdin)) {
        char a[LINE], b[LINE], c[LINE], d[LINE], e[LINE];
        size_t len = strlen(line);
        while (len && (line[len - 1] == '\n' || line[len - 1] == '\r')) line[--len] = '\0';
        if (len == 0) continue;
        if (sscanf(line, "%4095s", a) != 1) continue;
        if (strcmp(a, "run") == 0) {
            if (sscanf(line, "%*s %4095s %4095s %4095s", b, c, d) != 3) die("bad line", line);
            fmi = atoi(b);
            h = strtod(c, NULL);
            n_steps = strtol(d, NULL, 10);
            if ((fmi != 2 && fmi != 3) || !(h > 0.0) || n_steps < 1) die("bad run", line);
            n_comps = n_links = n_recs = 0;
        } else if (strcmp(a, "comp") == 0) {
            Comp *cp;
            int skip = 0;
            if (n_comps == MAX_COMPS) die("too many components", line);
            if (sscanf(line, "%*s %255s %n", b, &skip) != 1 || skip == 0) die("bad line", line);
            cp = &comps[n_comps++];
            memset(cp, 0, sizeof *cp);
            strcpy(cp->token, b);
            strcpy(cp->path, line + skip);
        } else if (strcmp(a, "real") == 0 || strcmp(a, "bool") == 0) {
            Comp *cp;
            if (n_comps == 0 || comps[n_comps - 1].n_params == MAX_PARAMS) die("start value without a component", line);
            cp = &comps[n_comps - 1];
            if (sscanf(line, "%*s %4095s %4095s", b, c) != 2) die("bad line", line);
            cp->kind[cp->n_params] = a[0] == 'r' ? 'r' : 'b';
            cp->vr[cp->n_params] = (unsigned int)strtoul(b, NULL, 10);
            cp->value[cp->n_params] = strtod(c, NULL);
            cp->n_params++;
        } else if (strcmp(a, "link") == 0) {
            if (n_links == MAX_LINKS) die("too many links", line);
            if (sscanf(line, "%*s %4095s %4095s %4095s %4095s", b, c, d, e) != 4) die("bad line", line);
            links[n_links].from = index_of(b);
            links[n_links].from_vr = (unsigned int)strtoul(c, NULL, 10);
            links[n_links].to = index_of(d);
            links[n_links].to_vr = (unsigned int)strtoul(e, NULL, 10);
            n_links++;
        } else if (strcmp(a, "rec") == 0) {
            if (n_recs == MAX_RECS) die("too many recorded values", line);
            if (sscanf(line, "%*s %4095s %4095s", b, c) != 2) die("bad line", line);
            recs[n_recs].comp = index_of(b);
            recs[n_recs].vr = (unsigned int)strtoul(c, NULL, 10);
            n_recs++;
        } else if (strcmp(a, "go") == 0) {
            if (n_comps == 0 || n_recs == 0) die("a loop needs components and recorded values", NULL);
            run_loop(loops++);
        } else {
            die("unknown statement", line);
        }
    }
    fflush(stdout);
    return 0;
}
