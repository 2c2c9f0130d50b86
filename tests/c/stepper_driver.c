/* Drives twist_fmi/_stepper/stepper.c over mock FMI 2 and FMI 3 components, for the
 * sanitizer test (tests/test_stepper.py builds this with -fsanitize=address,undefined).
 * Plant: x' = u (explicit Euler per doStep); controller: u = -2 x (direct feedthrough).
 * Prints "ok" and exits 0 when every check holds; otherwise names the failed check. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"
#include "stepper.h"

typedef struct { double x, u, t; /* t: steps taken */ int calls, fail_at, fail_status, term_at; } Mock;

static int fails(Mock *m) {
    m->calls++;
    return m->calls == m->fail_at ? m->fail_status : 0;
}
/* vr 0: x (get, set); vr 1: u (get, set); the controller gets vr 0 as u = -2 x */
static fmi2Status g2(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Mock *m = (Mock *)c; size_t i;
    for (i = 0; i < n; ++i) v[i] = vr[i] == 0 ? m->x : m->u;
    return (fmi2Status)fails(m);
}
static fmi2Status s2(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Mock *m = (Mock *)c; size_t i;
    for (i = 0; i < n; ++i) { if (vr[i] == 1) m->u = v[i]; else m->x = v[i]; }
    return (fmi2Status)fails(m);
}
static fmi2Status d2(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean ns) {
    Mock *m = (Mock *)c;
    if (!ns || t != m->t * h) return fmi2Fatal;  /* t_k = k h, never accumulated */
    m->x += h * m->u; m->t += 1.0;
    return (fmi2Status)fails(m);
}
static fmi3Status g3(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    if (n != nv) return fmi3Fatal;
    return (fmi3Status)g2(c, vr, n, v);
}
static fmi3Status s3(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    if (n != nv) return fmi3Fatal;
    return (fmi3Status)s2(c, vr, n, v);
}
static fmi3Status d3(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean ns, fmi3Boolean *ev,
                     fmi3Boolean *term, fmi3Boolean *early, fmi3Float64 *last) {
    Mock *m = (Mock *)c;
    fmi3Status st = (fmi3Status)d2(c, t, h, ns);
    *ev = fmi3False; *early = fmi3False; *last = t + h;
    *term = m->calls == m->term_at;
    return st;
}
/* controller: output u = -2 x on get of vr 0 */
static fmi2Status gc2(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Mock *m = (Mock *)c; size_t i;
    for (i = 0; i < n; ++i) v[i] = vr[i] == 0 ? -2.0 * m->x : m->x;
    return (fmi2Status)fails(m);
}
static fmi3Status gc3(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    if (n != nv) return fmi3Fatal;
    return (fmi3Status)gc2(c, vr, n, v);
}

#define N 50
#define W 4
static int failures = 0;
#define CHECK(cond) do { if (!(cond)) { printf("FAILED line %d: %s\n", __LINE__, #cond); if (++failures > 20) exit(1); } } while (0)

static uint32_t vrs[] = {0, 0, 0, 1, 0};
static int64_t cols[] = {0, 0, 1, 1, 2};  /* plant x -> col 0; ctrl x <- col 0; ctrl u -> col 1; plant u <- col 1 */

static void plan_for(tw_plan *p, tw_component *comps, tw_op *ops, double *rec, double *scratch, int fmi) {
    comps[0].fmi = fmi; comps[1].fmi = fmi;
    comps[0].get = fmi == 2 ? (tw_fn)g2 : (tw_fn)g3;
    comps[1].get = fmi == 2 ? (tw_fn)gc2 : (tw_fn)gc3;
    comps[0].set = comps[1].set = fmi == 2 ? (tw_fn)s2 : (tw_fn)s3;
    comps[0].step = comps[1].step = fmi == 2 ? (tw_fn)d2 : (tw_fn)d3;
    ops[0] = (tw_op){TW_GET, 0, 0, 1, 1, 0};   /* plant x */
    ops[1] = (tw_op){TW_SET, 1, 1, 1, 1, 0};   /* controller x */
    ops[2] = (tw_op){TW_GET, 1, 2, 1, 0, 0};   /* controller u (gathered via scratch) */
    ops[3] = (tw_op){TW_SET, 0, 3, 1, 0, 0};   /* plant u */
    ops[4] = (tw_op){TW_STEP, 1, 0, 0, 0, 0};
    ops[5] = (tw_op){TW_STEP, 0, 0, 0, 0, 0};
    memset(p, 0, sizeof *p);
    p->abi = TW_ABI; p->n_components = 2; p->n_ops = 6; p->components = comps; p->ops = ops;
    p->vrs = vrs; p->cols = cols; p->n_index = 4; p->rec = rec; p->n_rows = N + 1; p->width = W;
    p->scratch = scratch; p->n_scratch = 1; p->h = 0.01; p->k_final = N;
}

static void run_version(int fmi) {
    Mock plant = {1.0, 0, 0, 0, 0, 0, 0}, ctrl = {0, 0, 0, 0, 0, 0, 0};
    tw_component comps[2] = {{0, 0, &plant, 0, 0, 0}, {0, 0, &ctrl, 0, 0, 0}};
    tw_op ops[6];
    tw_plan p, bad;
    tw_stop s;
    double *rec = calloc((N + 1) * W, sizeof(double)), scratch[1];
    double x = 1.0;
    int k, rc;
    plan_for(&p, comps, ops, rec, scratch, fmi);
    /* a warning on the plant's 7th call (step 1, op 3: set u), then an error on its 20th */
    plant.fail_at = 7; plant.fail_status = 1;
    rc = tw_run(&p, 0, 0, 30, &s);
    CHECK(rc == TW_STOPPED && s.k == 2 && s.op == 0 && s.status == 1);
    rc = tw_run(&p, s.k, s.op + 1, 30, &s);           /* resume after the warning */
    CHECK(rc == TW_DONE && s.k == 30);
    rc = tw_run(&p, 30, 0, N + 1, &s);
    CHECK(rc == TW_DONE && s.k == N + 1);
    for (k = 0; k <= N; ++k) {                        /* the reference loop */
        CHECK(rec[k * W] == x);
        CHECK(rec[k * W + 1] == -2.0 * x);
        x += 0.01 * (-2.0 * x);
    }
    CHECK(plant.t == N && ctrl.t == N);              /* the final row did not step */
    CHECK(plant.calls == 3 * N + 2);
    /* an error stops at the failing call */
    plant.calls = 0; plant.fail_at = 3; plant.fail_status = 3; plant.x = 1.0; plant.t = 0.0; ctrl.t = 0.0;
    rc = tw_run(&p, 0, 0, N + 1, &s);
    CHECK(rc == TW_STOPPED && s.k == 0 && s.op == 5 && s.status == 3);
    if (fmi == 3) {                                   /* terminateSimulation */
        plant.calls = 0; plant.fail_at = 0; plant.term_at = 9; plant.t = 0.0; ctrl.t = 0.0; ctrl.calls = 0;
        rc = tw_run(&p, 0, 0, N + 1, &s);
        CHECK(rc == TW_STOPPED && s.k == 2 && s.op == 5 && s.status == 0 && s.terminate == 1);
    }
    /* bad plans: each is rejected with its code before any call */
    plant.calls = 0;
#define BAD(code, stmt) do { bad = p; { stmt; } rc = tw_run(&bad, 0, 0, N + 1, &s); \
        CHECK(rc == (code)); } while (0)
    BAD(TW_E_ABI, bad.abi = 99);
    BAD(TW_E_NULL, bad.rec = NULL);
    BAD(TW_E_ROWS, bad.width = 0);
    BAD(TW_E_ROWS, bad.k_final = N + 1);
    BAD(TW_E_INDEX_RANGE, bad.n_index = 3);
    BAD(TW_E_SCRATCH, bad.n_scratch = 0);
    BAD(TW_E_COLUMN, bad.width = 1);
    BAD(TW_E_COMP_INDEX, bad.n_components = 1);
    CHECK(tw_run(&p, 0, 0, N + 2, &s) == TW_E_ROWS);
    CHECK(tw_run(&p, 0, 7, N, &s) == TW_E_ROWS);
    CHECK(tw_run(&p, 5, 0, 4, &s) == TW_E_ROWS);
    CHECK(tw_run(NULL, 0, 0, 1, &s) == TW_E_NULL);
    CHECK(tw_run(&p, 0, 0, 1, NULL) == TW_E_NULL);
    ops[0].kind = 7; CHECK(tw_run(&p, 0, 0, 1, &s) == TW_E_KIND && s.op == 0); ops[0].kind = TW_GET;
    ops[2].contiguous = 1; cols[2] = 1; ops[2].n = 2; ops[2].off = 2; cols[3] = 3;
    CHECK(tw_run(&p, 0, 0, 1, &s) == TW_E_CONTIGUOUS && s.op == 2);
    cols[3] = 1; ops[2].n = 1; ops[2].contiguous = 0;
    ops[1].n = 0; CHECK(tw_run(&p, 0, 0, 1, &s) == TW_E_COUNT && s.op == 1); ops[1].n = 1;
    comps[1].fmi = 4; CHECK(tw_run(&p, 0, 0, 1, &s) == TW_E_COMPONENT); comps[1].fmi = fmi;
    comps[1].step = NULL; CHECK(tw_run(&p, 0, 0, 1, &s) == TW_E_COMPONENT);
    CHECK(plant.calls == 0 && ctrl.calls >= 0);
    free(rec);
}

int main(void) {
    run_version(2);
    run_version(3);
    if (failures) return 1;
    printf("ok\n");
    return 0;
}
