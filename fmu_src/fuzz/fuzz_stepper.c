/* Fuzz driver for the master's compiled stepper (twist_fmi/_stepper/stepper.c, issue 10).
 *
 * From the fuzzer's bytes it builds a plan: 0-3 components (FMI 2 or 3, or neither; NULL instances or
 * functions), up to 16 operations of any kind (GET, SET, STEP or none of them) naming any component,
 * offset, count and columns, arrays of any length (each allocated with exactly the length the plan
 * states, so that ASan sees any access beyond it), a recording buffer of any shape, k0/op0/k1/k_final
 * in and out of range, and a script of the statuses the mock FMU functions return: OK, or Warning,
 * Discard, Error, Fatal, Pending or an FMI 3 terminateSimulation at any position. After a stop it
 * resumes at the next operation, as twist_fmi/stepper.py does.
 *
 * The oracle (a violation prints "twist-fuzz: FINDING ..." and aborts):
 *   - ASan/UBSan see no error;
 *   - tw_check accepts the plan exactly when the rules of stepper.h (checked here independently) hold,
 *     and a rejected plan makes no FMI call;
 *   - an accepted plan makes exactly the calls of the plan, in order (component, kind, step), each with
 *     the plan's value references and count, t_k = k * h and h, and no call after the first one that
 *     did not return OK; tw_stop names that step, operation and status (TW_DONE: every call was OK).
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"
#include "stepper.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void finding(const char *fmt, ...) {
    va_list ap;
    fprintf(stderr, "twist-fuzz: FINDING in the stepper: ");
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, "\n");
    abort();
}

typedef struct {
    const uint8_t *p;
    size_t n;
} Rd;
static uint8_t u8(Rd *r) {
    if (!r->n) return 0;
    r->n--;
    return *r->p++;
}

static void *xmalloc(size_t n) {
    void *p = malloc(n ? n : 1);
    if (!p) abort();
    return p;
}

/* --- the mock FMUs: they log each call and return the scripted status -------------------------- */
#define MAX_COMP 3
#define MAX_CALLS 4096
typedef struct {
    int comp, kind;
    const uint32_t *vrs;
    size_t n;
    double t, h;
} Call;

static struct {
    int id;
} g_mock[MAX_COMP];
static Call g_calls[MAX_CALLS];
static int g_ncalls;
static const uint8_t *g_script; /* status of call i: g_script[i], mapped by scripted() */
static size_t g_script_len;

static int scripted(int i, int *terminate) {
    const uint8_t b = i < (int)g_script_len ? g_script[i] : 0;
    *terminate = 0;
    if (b < 0xC0) return 0;
    if ((b & 7) == 6) { *terminate = 1; return 0; } /* OK, but terminateSimulation (FMI 3 doStep) */
    return b & 7 ? (b & 7) % 6 : 1;                 /* Warning .. Pending */
}

static int record(void *inst, int kind, const uint32_t *vrs, size_t n, double t, double h, int *term) {
    Call *c;
    if (g_ncalls >= MAX_CALLS) finding("more than %d calls", MAX_CALLS);
    c = &g_calls[g_ncalls];
    c->comp = ((int *)inst)[0];
    c->kind = kind;
    c->vrs = vrs;
    c->n = n;
    c->t = t;
    c->h = h;
    return scripted(g_ncalls++, term);
}

static fmi2Status get2(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    int term;
    size_t i;
    for (i = 0; i < n; i++) v[i] = (double)vr[i] + 0.5; /* writes all n: ASan checks the destination */
    return (fmi2Status)record(c, TW_GET, vr, n, 0, 0, &term);
}
static fmi2Status set2(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    int term;
    size_t i;
    volatile double sum = 0.0;
    for (i = 0; i < n; i++) sum += v[i]; /* reads all n */
    (void)sum;
    return (fmi2Status)record(c, TW_SET, vr, n, 0, 0, &term);
}
static fmi2Status step2(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    int term;
    (void)noSet;
    return (fmi2Status)record(c, TW_STEP, NULL, 0, t, h, &term);
}
static fmi3Status get3(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    int term;
    size_t i;
    if (nv != n) finding("fmi3GetFloat64 with nValues %zu != nValueReferences %zu", nv, n);
    for (i = 0; i < nv; i++) v[i] = (double)vr[i] + 0.25;
    return (fmi3Status)record(c, TW_GET, vr, n, 0, 0, &term);
}
static fmi3Status set3(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    int term;
    size_t i;
    volatile double sum = 0.0;
    if (nv != n) finding("fmi3SetFloat64 with nValues %zu != nValueReferences %zu", nv, n);
    for (i = 0; i < nv; i++) sum += v[i];
    (void)sum;
    return (fmi3Status)record(c, TW_SET, vr, n, 0, 0, &term);
}
static fmi3Status step3(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet, fmi3Boolean *event,
                        fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    int term;
    int st;
    (void)noSet;
    if (!event || !terminate || !early || !last) finding("fmi3DoStep with a NULL output pointer");
    st = record(c, TW_STEP, NULL, 0, t, h, &term);
    *terminate = term ? fmi3True : fmi3False;
    *event = fmi3False;
    *early = fmi3False;
    *last = t + h;
    return (fmi3Status)st;
}

/* --- the rules of stepper.h, checked independently of tw_check --------------------------------- */
static int plan_ok(const tw_plan *p, int64_t k0, int64_t op0, int64_t k1) {
    uint64_t j, i;
    uint32_t c;
    if (p->abi != TW_ABI) return 0;
    if (!p->components || !p->ops || !p->rec || (p->n_index && (!p->vrs || !p->cols)) || (p->n_scratch && !p->scratch))
        return 0;
    if (p->width == 0 || p->n_rows > SIZE_MAX / sizeof(double) / p->width) return 0;
    if (k0 < 0 || k1 < k0 || (uint64_t)k1 > p->n_rows || op0 < 0 || (uint64_t)op0 > p->n_ops) return 0;
    if (p->k_final < -1 || (p->k_final >= 0 && (uint64_t)p->k_final >= p->n_rows)) return 0;
    for (c = 0; c < p->n_components; c++) {
        const tw_component *m = &p->components[c];
        if ((m->fmi != 2 && m->fmi != 3) || !m->instance || !m->get || !m->set || !m->step) return 0;
    }
    for (j = 0; j < p->n_ops; j++) {
        const tw_op *o = &p->ops[j];
        if (o->kind != TW_GET && o->kind != TW_SET && o->kind != TW_STEP) return 0;
        if (o->comp < 0 || (uint32_t)o->comp >= p->n_components) return 0;
        if (o->kind == TW_STEP) continue;
        if (o->n == 0 || (uint64_t)o->off + o->n > p->n_index) return 0;
        for (i = 0; i < o->n; i++) {
            const int64_t col = p->cols[o->off + i];
            if (col < 0 || (uint64_t)col >= p->width) return 0;
            if (o->contiguous && col != p->cols[o->off] + (int64_t)i) return 0;
        }
        if (!o->contiguous && o->n > p->n_scratch) return 0;
    }
    return 1;
}

/* Run [k0, k1) from op0 and compare every call, and the result, with what the plan says. */
static void run_and_check(const tw_plan *p, int64_t k0, int64_t op0, int64_t k1, int *stopped_at_k, int64_t *next_op) {
    tw_stop stop;
    const int first = g_ncalls;
    const int ok = plan_ok(p, k0, op0, k1);
    const int rc = tw_run(p, k0, op0, k1, &stop);
    int64_t k, j;
    int i = first, expect_rc = TW_DONE;
    *stopped_at_k = -1;
    if (rc < 0) {
        if (ok) finding("tw_run rejected a valid plan with %d", rc);
        if (g_ncalls != first) finding("tw_run rejected a plan (%d) after %d FMI calls", rc, g_ncalls - first);
        if (rc < TW_E_COUNT) finding("tw_run returned %d, not a TW_E_* code", rc);
        if (tw_check(p, k0, op0, k1, &stop) != rc) finding("tw_check and tw_run disagree");
        return;
    }
    if (!ok) finding("tw_run accepted a plan that breaks the rules of stepper.h (returned %d)", rc);
    for (k = k0; k < k1 && expect_rc == TW_DONE; k++) {
        for (j = (k == k0) ? op0 : 0; j < (int64_t)p->n_ops; j++) {
            const tw_op *o = &p->ops[j];
            const Call *c = &g_calls[i];
            int term, st;
            if (o->kind == TW_STEP && k == p->k_final) continue;
            if (i >= g_ncalls) finding("step %lld op %lld: the call was not made", (long long)k, (long long)j);
            if (c->comp != o->comp || c->kind != o->kind)
                finding("step %lld op %lld: called component %d kind %d, the plan says %d/%d", (long long)k,
                        (long long)j, c->comp, c->kind, o->comp, o->kind);
            if (o->kind == TW_STEP) {
                const double t = (double)k * p->h;
                if (memcmp(&c->t, &t, sizeof t) != 0 || memcmp(&c->h, &p->h, sizeof c->h) != 0)
                    finding("step %lld: doStep(t = %.17g, h = %.17g), the plan says t = %.17g, h = %.17g",
                            (long long)k, c->t, c->h, t, p->h);
            } else if (c->vrs != p->vrs + o->off || c->n != o->n) {
                finding("step %lld op %lld: value references %p[%zu], the plan says %p[%u]", (long long)k,
                        (long long)j, (const void *)c->vrs, c->n, (const void *)(p->vrs + o->off), o->n);
            }
            st = scripted(i, &term);
            if (p->components[o->comp].fmi != 3 || o->kind != TW_STEP) term = 0;
            i++;
            if (st != 0 || term) {
                expect_rc = TW_STOPPED;
                if (stop.k != k || stop.op != j || stop.status != st || stop.terminate != term)
                    finding("stopped at step %lld op %lld status %d terminate %d, expected %lld/%lld/%d/%d",
                            (long long)stop.k, (long long)stop.op, stop.status, stop.terminate, (long long)k,
                            (long long)j, st, term);
                *stopped_at_k = (int)k;
                *next_op = j + 1;
                break;
            }
        }
    }
    if (rc != expect_rc) finding("tw_run returned %d, expected %d", rc, expect_rc);
    if (g_ncalls != i) finding("%d calls made, the plan has %d", g_ncalls - first, i - first);
    if (rc == TW_DONE && (stop.k != k1 || stop.status != 0)) finding("TW_DONE with stop.k %lld != k1", (long long)stop.k);
}

static int64_t small_int(Rd *r, int64_t hi) {
    const uint8_t b = u8(r);
    if (b < 0xF0) return (int64_t)(b % (uint8_t)(hi + 3)) - 1; /* -1 .. hi + 1 */
    switch (b & 3) {
    case 0: return INT64_MAX;
    case 1: return INT64_MIN;
    case 2: return (int64_t)0x100000000ll;
    default: return -2;
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    Rd r;
    tw_plan p;
    tw_component comps[MAX_COMP];
    tw_op *ops;
    uint32_t *vrs;
    int64_t *cols;
    double *rec, *scratch;
    uint64_t i, n_ops, n_index, n_rows, width, n_scratch;
    uint32_t c, n_comp;
    int64_t k0, op0, k1;
    uint8_t flags, sl;
    int resumes;

    if (size < 1) return 0;
    sl = data[0]; /* the status script: the last (data[0] % 64) bytes of the input */
    g_script_len = (size_t)(sl % 64) < size - 1 ? (size_t)(sl % 64) : size - 1;
    g_script = data + size - g_script_len;
    r.p = data + 1;
    r.n = size - 1 - g_script_len;
    g_ncalls = 0;

    flags = u8(&r);
    n_comp = u8(&r) % (MAX_COMP + 1);
    for (c = 0; c < MAX_COMP; c++) {
        const uint8_t b = u8(&r);
        const int fmi = (b & 0xF0) == 0xF0 ? (int)(b & 7) : 2 + (b & 1);
        g_mock[c].id = (int)c;
        comps[c].fmi = fmi;
        comps[c].reserved = 0;
        comps[c].instance = (b & 0xF8) == 0xE8 ? NULL : &g_mock[c];
        comps[c].get = (b & 0xFC) == 0xE0 ? NULL : (fmi == 3 ? (tw_fn)get3 : (tw_fn)get2);
        comps[c].set = (b & 0xFC) == 0xE4 ? NULL : (fmi == 3 ? (tw_fn)set3 : (tw_fn)set2);
        comps[c].step = (b & 0xFE) == 0xDE ? NULL : (fmi == 3 ? (tw_fn)step3 : (tw_fn)step2);
    }
    n_ops = u8(&r) % 17;
    n_index = u8(&r) % 13;
    width = u8(&r) % 9;
    n_rows = u8(&r) % 9;
    n_scratch = u8(&r) % 9;

    ops = (tw_op *)xmalloc(n_ops * sizeof *ops);
    for (i = 0; i < n_ops; i++) {
        const uint8_t kb = u8(&r), cb = u8(&r), ob = u8(&r), nb = u8(&r);
        ops[i].kind = kb < 0xF0 ? (int32_t)(kb % 3) : (int32_t)(kb & 7) - 2; /* -2 .. 5 */
        ops[i].comp = cb < 0xF0 ? (int32_t)(cb % (n_comp + 1)) : (int32_t)(cb & 3) - 2;
        ops[i].off = ob < 0xF0 ? (uint32_t)(ob % (n_index + 2)) : 0xFFFFFFF0u + (ob & 15);
        ops[i].n = nb < 0xF0 ? (uint32_t)(nb % 6) : 0xFFFFFFF0u + (nb & 15);
        ops[i].contiguous = kb & 0x80 ? 0 : 1;
        ops[i].reserved = 0;
    }
    vrs = (uint32_t *)xmalloc(n_index * sizeof *vrs);
    cols = (int64_t *)xmalloc(n_index * sizeof *cols);
    for (i = 0; i < n_index; i++) {
        const uint8_t b = u8(&r);
        vrs[i] = (uint32_t)u8(&r);
        if (b < 0xE0) /* mostly runs of consecutive columns, which contiguous operations need */
            cols[i] = (b & 0x40) && i > 0 && cols[i - 1] >= 0 && cols[i - 1] < 64 ? cols[i - 1] + 1
                                                                                 : (int64_t)(b % (width + 1));
        else cols[i] = small_int(&r, (int64_t)width);
    }
    rec = (double *)xmalloc(n_rows * width * sizeof *rec);
    for (i = 0; i < n_rows * width; i++) rec[i] = (double)i;
    scratch = (double *)xmalloc(n_scratch * sizeof *scratch);

    memset(&p, 0, sizeof p);
    p.abi = (flags & 0x0F) == 0x0F ? TW_ABI + 1 : TW_ABI;
    p.n_components = n_comp;
    p.n_ops = n_ops;
    p.components = (flags & 0x30) == 0x30 ? NULL : comps;
    p.ops = ops;
    p.vrs = vrs;
    p.cols = cols;
    p.n_index = n_index;
    p.rec = rec;
    p.n_rows = n_rows;
    p.width = width;
    p.scratch = scratch;
    p.n_scratch = n_scratch;
    {
        const uint8_t hb = u8(&r);
        static const double H[8] = {1e-3, 0.0, -1e-3, NAN, INFINITY, 1e300, 5e-324, 0.1};
        p.h = H[hb & 7];
    }
    p.k_final = small_int(&r, (int64_t)n_rows);
    if ((flags & 0xC0) == 0xC0 && width > 0) p.n_rows = SIZE_MAX / sizeof(double) / width + 1; /* must overflow */
    k0 = small_int(&r, (int64_t)n_rows);
    op0 = small_int(&r, (int64_t)n_ops);
    k1 = small_int(&r, (int64_t)n_rows);

    /* run, and after each stop resume at the next operation (what the Python side does with a Warning) */
    for (resumes = 0; resumes < 16; resumes++) {
        int stopped_k;
        int64_t next_op = 0;
        run_and_check(&p, k0, op0, k1, &stopped_k, &next_op);
        if (stopped_k < 0) break;
        k0 = stopped_k;
        op0 = next_op;
        if (op0 >= (int64_t)p.n_ops) { k0++; op0 = 0; }
        if (k0 > k1) break;
    }

    free(ops);
    free(vrs);
    free(cols);
    free(rec);
    free(scratch);
    return 0;
}
