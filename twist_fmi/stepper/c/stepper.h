/* twist-fmi compiled stepper: executes a co-simulation plan for a block of steps.
 *
 * Not an FMU: a host-side library of the master (twist_fmi/stepper.py binds it
 * with ctypes). A plan is a flat list of operations executed once per
 * communication step k, at t_k = k * h (a product, never accumulated):
 *
 *   TW_GET  fmi2GetReal / fmi3GetFloat64 of vrs[off .. off+n) into row k,
 *           columns cols[off .. off+n) of the recording buffer rec;
 *   TW_SET  fmi2SetReal / fmi3SetFloat64 of vrs[off .. off+n) from row k,
 *           columns cols[off .. off+n);
 *   TW_STEP fmi2DoStep(inst, t_k, h, fmi2True) /
 *           fmi3DoStep(inst, t_k, h, fmi3True, &event, &terminate, &early, &last);
 *           skipped in row k_final (the last communication point: exchange only).
 *
 * The FMU's status is returned at the first call that does not return OK (or
 * an FMI 3 doStep that asks to terminate), with the step and operation index,
 * so that the caller can log a Warning and resume at the next operation.
 * Every size is checked before the first call; a bad plan gets a negative
 * code (TW_E_*), never a memory access outside the arrays the plan names.
 */
#ifndef TWIST_STEPPER_H
#define TWIST_STEPPER_H

#include <stdint.h>

#define TW_ABI 1u

#if defined(_WIN32)
#define TW_EXPORT __declspec(dllexport)
#elif defined(__GNUC__)
#define TW_EXPORT __attribute__((visibility("default")))
#else
#define TW_EXPORT
#endif

enum { TW_GET = 0, TW_SET = 1, TW_STEP = 2 };

/* Return codes of tw_run (>= 0: the plan ran; < 0: rejected before any call). */
enum {
    TW_DONE = 0,            /* every step of [k0, k1) returned OK */
    TW_STOPPED = 1,         /* stopped: see tw_stop */
    TW_E_NULL = -1,         /* a NULL plan, array or stop record */
    TW_E_ABI = -2,          /* plan->abi != TW_ABI */
    TW_E_COMPONENT = -3,    /* fmi not 2 or 3, or a NULL instance or function */
    TW_E_KIND = -4,         /* an operation kind other than GET, SET, STEP */
    TW_E_COMP_INDEX = -5,   /* an operation's component index >= n_components */
    TW_E_INDEX_RANGE = -6,  /* off + n beyond the vrs/cols arrays */
    TW_E_COLUMN = -7,       /* a column outside [0, width) */
    TW_E_SCRATCH = -8,      /* a gathered exchange longer than the scratch array */
    TW_E_CONTIGUOUS = -9,   /* an operation flagged contiguous whose columns are not */
    TW_E_ROWS = -10,        /* k0, k1, op0 or k_final outside the buffer, or rows * width overflows */
    TW_E_COUNT = -11        /* a GET/SET with n = 0 */
};

/* Function pointers are stored as a generic function pointer type (casting
 * between function pointer types is defined; object <-> function is not). */
typedef void (*tw_fn)(void);

typedef struct {
    int32_t fmi;        /* 2 or 3 */
    int32_t reserved;
    void *instance;     /* fmi2Component / fmi3Instance */
    tw_fn get;          /* fmi2GetReal / fmi3GetFloat64 */
    tw_fn set;          /* fmi2SetReal / fmi3SetFloat64 */
    tw_fn step;         /* fmi2DoStep / fmi3DoStep */
} tw_component;

typedef struct {
    int32_t kind;       /* TW_GET, TW_SET, TW_STEP */
    int32_t comp;       /* index into components */
    uint32_t off;       /* first index into vrs / cols */
    uint32_t n;         /* number of values (0 for STEP) */
    int32_t contiguous; /* 1: cols[off+i] == cols[off] + i, exchanged in place in rec */
    int32_t reserved;
} tw_op;

typedef struct {
    uint32_t abi;
    uint32_t n_components;
    uint64_t n_ops;
    const tw_component *components;
    const tw_op *ops;
    const uint32_t *vrs;    /* n_index value references */
    const int64_t *cols;    /* n_index columns */
    uint64_t n_index;
    double *rec;            /* n_rows x width, C order */
    uint64_t n_rows;
    uint64_t width;
    double *scratch;        /* n_scratch doubles, for non-contiguous exchanges */
    uint64_t n_scratch;
    double h;               /* communication step [s] */
    int64_t k_final;        /* the row whose STEPs are skipped (n); -1: none */
} tw_plan;

typedef struct {
    int64_t k;          /* step reached: rows < k are complete (TW_DONE: k1) */
    int64_t op;         /* operation that stopped it (TW_E_*: the offending op, or -1) */
    int32_t status;     /* the FMU's status (0 OK .. 5 Pending) */
    int32_t terminate;  /* FMI 3 doStep set terminateSimulation */
} tw_stop;

/* Run steps k0 .. k1-1, starting in step k0 at operation op0. */
TW_EXPORT int tw_run(const tw_plan *plan, int64_t k0, int64_t op0, int64_t k1, tw_stop *stop);

/* Only the checks of tw_run (no FMI call): 0 or a TW_E_* code. */
TW_EXPORT int tw_check(const tw_plan *plan, int64_t k0, int64_t op0, int64_t k1, tw_stop *stop);

TW_EXPORT uint32_t tw_abi(void);

#endif
