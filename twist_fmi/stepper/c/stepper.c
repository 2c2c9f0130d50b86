/* twist-fmi compiled stepper: see stepper.h. C99, no allocation, no globals. */
#include <stddef.h>
#include <stdint.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"
#include "stepper.h"

TW_EXPORT uint32_t tw_abi(void) { return TW_ABI; }

static int fail(tw_stop *stop, int code, int64_t op) {
    stop->k = -1;
    stop->op = op;
    stop->status = 0;
    stop->terminate = 0;
    return code;
}

TW_EXPORT int tw_check(const tw_plan *p, int64_t k0, int64_t op0, int64_t k1, tw_stop *stop) {
    uint64_t j, i;
    uint32_t c;
    if (!stop) return TW_E_NULL;
    if (!p) return fail(stop, TW_E_NULL, -1);
    if (p->abi != TW_ABI) return fail(stop, TW_E_ABI, -1);
    if (!p->components || !p->ops || !p->rec || (p->n_index && (!p->vrs || !p->cols)) ||
        (p->n_scratch && !p->scratch))
        return fail(stop, TW_E_NULL, -1);
    if (p->width == 0 || p->n_rows > SIZE_MAX / sizeof(double) / p->width)
        return fail(stop, TW_E_ROWS, -1);
    if (k0 < 0 || k1 < k0 || (uint64_t)k1 > p->n_rows || op0 < 0 || (uint64_t)op0 > p->n_ops ||
        p->k_final < -1 || (p->k_final >= 0 && (uint64_t)p->k_final >= p->n_rows) ||
        p->n_ops > (uint64_t)INT64_MAX)
        return fail(stop, TW_E_ROWS, -1);
    for (c = 0; c < p->n_components; ++c) {
        const tw_component *m = &p->components[c];
        if ((m->fmi != 2 && m->fmi != 3) || !m->instance || !m->get || !m->set || !m->step)
            return fail(stop, TW_E_COMPONENT, -1);
    }
    for (j = 0; j < p->n_ops; ++j) {
        const tw_op *o = &p->ops[j];
        if (o->kind != TW_GET && o->kind != TW_SET && o->kind != TW_STEP) return fail(stop, TW_E_KIND, (int64_t)j);
        if (o->comp < 0 || (uint32_t)o->comp >= p->n_components) return fail(stop, TW_E_COMP_INDEX, (int64_t)j);
        if (o->kind == TW_STEP) continue;
        if (o->n == 0) return fail(stop, TW_E_COUNT, (int64_t)j);
        if ((uint64_t)o->off + o->n > p->n_index) return fail(stop, TW_E_INDEX_RANGE, (int64_t)j);
        for (i = 0; i < o->n; ++i) {
            int64_t col = p->cols[o->off + i];
            if (col < 0 || (uint64_t)col >= p->width) return fail(stop, TW_E_COLUMN, (int64_t)j);
            if (o->contiguous && col != p->cols[o->off] + (int64_t)i) return fail(stop, TW_E_CONTIGUOUS, (int64_t)j);
        }
        if (!o->contiguous && o->n > p->n_scratch) return fail(stop, TW_E_SCRATCH, (int64_t)j);
    }
    return 0;
}

TW_EXPORT int tw_run(const tw_plan *p, int64_t k0, int64_t op0, int64_t k1, tw_stop *stop) {
    const tw_op *ops;
    const tw_component *comps;
    const uint32_t *vrs;
    const int64_t *cols;
    double *rec, *scratch;
    size_t width;
    uint64_t n_ops, j;
    int64_t k, k_final;
    double h;
    int rc = tw_check(p, k0, op0, k1, stop);
    if (rc) return rc;
    ops = p->ops;
    comps = p->components;
    vrs = p->vrs;
    cols = p->cols;
    rec = p->rec;
    scratch = p->scratch;
    width = (size_t)p->width;
    n_ops = p->n_ops;
    k_final = p->k_final;
    h = p->h;
    for (k = k0; k < k1; ++k) {
        double *row = rec + (size_t)k * width;
        const double t = (double)k * h;
        for (j = (k == k0) ? (uint64_t)op0 : 0; j < n_ops; ++j) {
            const tw_op *o = &ops[j];
            const tw_component *m = &comps[o->comp];
            const uint32_t *v = vrs + o->off;
            const size_t n = o->n;
            int st = 0, term = 0;
            size_t i;
            switch (o->kind) {
            case TW_GET:
                if (o->contiguous) {
                    double *dst = row + cols[o->off];
                    st = m->fmi == 2 ? (int)((fmi2GetRealTYPE *)m->get)(m->instance, v, n, dst)
                                     : (int)((fmi3GetFloat64TYPE *)m->get)(m->instance, v, n, dst, n);
                } else {
                    st = m->fmi == 2 ? (int)((fmi2GetRealTYPE *)m->get)(m->instance, v, n, scratch)
                                     : (int)((fmi3GetFloat64TYPE *)m->get)(m->instance, v, n, scratch, n);
                    for (i = 0; i < n; ++i) row[cols[o->off + i]] = scratch[i];
                }
                break;
            case TW_SET: {
                const double *src = row + cols[o->off];
                if (!o->contiguous) {
                    for (i = 0; i < n; ++i) scratch[i] = row[cols[o->off + i]];
                    src = scratch;
                }
                st = m->fmi == 2 ? (int)((fmi2SetRealTYPE *)m->set)(m->instance, v, n, src)
                                 : (int)((fmi3SetFloat64TYPE *)m->set)(m->instance, v, n, src, n);
                break;
            }
            default: /* TW_STEP */
                if (k == k_final) continue;
                if (m->fmi == 2) {
                    st = (int)((fmi2DoStepTYPE *)m->step)(m->instance, t, h, fmi2True);
                } else {
                    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
                    fmi3Float64 last = t;
                    st = (int)((fmi3DoStepTYPE *)m->step)(m->instance, t, h, fmi3True, &event, &terminate,
                                                          &early, &last);
                    term = terminate ? 1 : 0;
                }
                break;
            }
            if (st != 0 || term) {
                stop->k = k;
                stop->op = (int64_t)j;
                stop->status = st;
                stop->terminate = term;
                return TW_STOPPED;
            }
        }
    }
    stop->k = k1;
    stop->op = 0;
    stop->status = 0;
    stop->terminate = 0;
    return TW_DONE;
}
