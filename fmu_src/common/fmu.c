/* The FMI-version-independent part of the glue: see fmu.h. */
#include "fmu.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* --- the variable table, expanded from config.h ------------------------------ */
enum { TYPE_Real, TYPE_Boolean };
enum { CAUS_independent, CAUS_parameter, CAUS_calculatedParameter, CAUS_input, CAUS_output, CAUS_local };
enum { VAR_constant, VAR_fixed, VAR_tunable, VAR_discrete, VAR_continuous };

typedef struct {
    const char *name;
    unsigned char type, causality, variability, strict;
    double start, min, max;
} VarInfo;

static const VarInfo VARS[N_VARIABLES] = {
    {"time", TYPE_Real, CAUS_independent, VAR_continuous, CLOSED, 0.0, -INF, INF},
#define TWIST_INFO(id, type, caus, var, start, unit, min, max, strict, deps, der, desc) \
    {#id, TYPE_##type, CAUS_##caus, VAR_##var, strict, (double)(start), (double)(min), (double)(max)},
    MODEL_VARIABLES(TWIST_INFO)
#undef TWIST_INFO
};

/* --- ranges: the min, max and strict columns ---------------------------------- */
/* The message for value x of variable v if it lies outside v's range, or NULL.
 * twist_fmi/ranges.py words it identically, from the modelDescription.xml. */
static const char *range_violation(const VarInfo *v, double x, char *buf, size_t size) {
    const bool lo = v->min > -INF, hi = v->max < INF;
    const bool lo_open = (v->strict & OPEN_MIN) != 0, hi_open = (v->strict & OPEN_MAX) != 0;
    const bool below = lo && (lo_open ? !(x > v->min) : !(x >= v->min));
    const bool above = hi && (hi_open ? !(x < v->max) : !(x <= v->max));
    if (!below && !above) return NULL;
    if (lo && hi)
        snprintf(buf, size, "%s must lie in %c%g, %g%c, got %g", v->name, lo_open ? '(' : '[', v->min, v->max,
                 hi_open ? ')' : ']', x);
    else if (lo)
        snprintf(buf, size, "%s must be %s %g, got %g", v->name, lo_open ? ">" : ">=", v->min, x);
    else
        snprintf(buf, size, "%s must be %s %g, got %g", v->name, hi_open ? "<" : "<=", v->max, x);
    return buf;
}

/* Every parameter within its range; Error naming the first that is not. */
static Status check_ranges(Instance *inst) {
    char buf[256];
    size_t i;
    for (i = 1; i < N_VARIABLES; i++) {
        if (VARS[i].causality != CAUS_parameter || VARS[i].type != TYPE_Real) continue;
        if (range_violation(&VARS[i], inst->s.v[i], buf, sizeof buf)) {
            fmu_error(inst, "%s", buf);
            return Error;
        }
    }
    return OK;
}

const char *fmu_var_name(size_t vr) { return vr < N_VARIABLES ? VARS[vr].name : "?"; }

const char *fmu_mode_name(Mode mode) {
    switch (mode) {
    case StartAndEnd: return "StartAndEnd";
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
    case EventMode: return "EventMode";
    case ContinuousTimeMode: return "ContinuousTimeMode";
    case StepMode: return "StepMode";
    case Terminated: return "Terminated";
    }
    return "?";
}

/* --- logging --------------------------------------------------------------- */
static const char *const LOG_NAMES[N_LOG_CATEGORIES] = {
#define TWIST_LOG_NAME(name, desc) #name,
    LOG_CATEGORIES(TWIST_LOG_NAME)
#undef TWIST_LOG_NAME
};

void fmu_log(Instance *inst, Status status, const char *fmt, ...) {
    char message[1024];
    va_list args;
    const int category = status >= Error ? LOG_logStatusError : (status == Warning ? LOG_logStatusWarning : LOG_logAll);
    if (!inst || !inst->log || !inst->logOn[category]) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->log(inst, status, LOG_NAMES[category], message);
}

Status fmu_set_debug_logging(Instance *inst, const char *fn, bool on, size_t n, const char *const categories[]) {
    size_t i;
    int k;
    if (n > 0 && !categories) {
        fmu_error(inst, "%s: categories is NULL for nCategories = %zu", fn, n);
        return Error;
    }
    for (i = 0; i < n; i++) { /* check every name first, so that a rejected call changes nothing */
        for (k = 0; k < N_LOG_CATEGORIES; k++)
            if (categories[i] && strcmp(categories[i], LOG_NAMES[k]) == 0) break;
        if (k == N_LOG_CATEGORIES) {
            fmu_error(inst, "%s: categories[%zu] = \"%s\" is not a log category of this FMU (expected one of "
                      "logStatusError, logStatusWarning, logAll)", fn, i, categories[i] ? categories[i] : "(null)");
            return Error;
        }
    }
    for (k = 0; k < N_LOG_CATEGORIES; k++)
        if (n == 0) inst->logOn[k] = on;
    for (i = 0; i < n; i++)
        for (k = 0; k < N_LOG_CATEGORIES; k++)
            if (strcmp(categories[i], LOG_NAMES[k]) == 0) inst->logOn[k] = on;
    return OK;
}

bool fmu_allowed(Instance *inst, const char *fn, int modes) {
    if (!inst) return false;
    if ((int)inst->mode & modes) return true;
    fmu_error(inst, "%s must not be called in %s (call out of sequence)", fn, fmu_mode_name(inst->mode));
    return false;
}

/* --- life cycle ------------------------------------------------------------ */
static void set_start_values(FmuState *s) {
    size_t i;
    memset(s, 0, sizeof *s);
    for (i = 0; i < N_VARIABLES; i++) s->v[i] = VARS[i].start;
    s->dirty = true;
}

Instance *fmu_instantiate(const char *name, InterfaceType type, int fmiVersion, bool loggingOn,
                          LogFn log, void *env) {
    Instance *inst;
    size_t n;
    int k;
    if (!name) name = "";
    inst = (Instance *)calloc(1, sizeof *inst);
    if (!inst) return NULL;
    n = strlen(name) + 1;
    inst->name = (char *)malloc(n);
    if (!inst->name) { free(inst); return NULL; }
    memcpy(inst->name, name, n);
    inst->type = type;
    inst->fmiVersion = fmiVersion;
    for (k = 0; k < N_LOG_CATEGORIES; k++) inst->logOn[k] = loggingOn;
    inst->logOn[LOG_logStatusError] = true; /* errors are reported unless the importer switches them off */
    inst->log = log;
    inst->env = env;
    inst->mode = Instantiated;
    set_start_values(&inst->s);
    return inst;
}

void fmu_free(Instance *inst) {
    if (!inst) return;
    free(inst->name);
    free(inst);
}

void fmu_reset(Instance *inst) {
    set_start_values(&inst->s);
    inst->mode = Instantiated;
}

/* --- get and set ----------------------------------------------------------- */
static bool valid_vrs(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, const void *values, int type) {
    size_t i;
    if (nvr > 0 && (!vr || !values)) {
        fmu_error(inst, "%s: NULL value-reference or value array for %zu variables", fn, nvr);
        return false;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_VARIABLES) {
            fmu_error(inst, "%s: unknown value reference %u", fn, (unsigned)vr[i]);
            return false;
        }
        if (VARS[vr[i]].type != type) {
            fmu_error(inst, "%s: variable %s (value reference %u) is not of type %s", fn, VARS[vr[i]].name,
                      (unsigned)vr[i], type == TYPE_Real ? (inst->fmiVersion == 2 ? "Real" : "Float64") : "Boolean");
            return false;
        }
    }
    return true;
}

/* May variable `vr` be set in the instance's current mode? */
static bool settable(Instance *inst, const char *fn, uint32_t vr) {
    const VarInfo *v = &VARS[vr];
    const char *why = NULL;
    switch (v->causality) {
    case CAUS_input:
        return true;
    case CAUS_parameter:
        if (v->variability == VAR_tunable && (inst->mode & (Instantiated | InitializationMode | StepMode | EventMode)))
            return true;
        if (inst->mode & (Instantiated | InitializationMode)) return true;
        why = "a fixed parameter can only be set before initialization ends";
        break;
    case CAUS_calculatedParameter: why = "it is a calculated parameter"; break;
    case CAUS_output: why = "it is an output"; break;
    case CAUS_independent: why = "it is the independent variable"; break;
    default:
        /* locals: only the continuous states, through fmi*SetContinuousStates */
        why = "it is a local variable";
        break;
    }
    fmu_error(inst, "%s: cannot set %s in %s: %s", fn, v->name, fmu_mode_name(inst->mode), why);
    return false;
}

static void calculate_if_dirty(Instance *inst) {
    if (inst->s.dirty && inst->mode != Instantiated) {
        model_calculate(inst);
        inst->s.dirty = false;
    }
}

Status fmu_get_real(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, double value[]) {
    size_t i;
    if (!valid_vrs(inst, fn, vr, nvr, value, TYPE_Real)) return Error;
    calculate_if_dirty(inst);
    inst->s.v[vr_time] = inst->s.time;
    for (i = 0; i < nvr; i++) value[i] = inst->s.v[vr[i]];
    return OK;
}

Status fmu_set_real(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, const double value[]) {
    size_t i;
    if (!valid_vrs(inst, fn, vr, nvr, value, TYPE_Real)) return Error;
    /* check everything first, so that a rejected call changes nothing */
    for (i = 0; i < nvr; i++) {
        char buf[256];
        if (!settable(inst, fn, vr[i])) return Error;
        if (!isfinite(value[i])) {
            fmu_error(inst, "%s: %s must be finite, got %g", fn, VARS[vr[i]].name, value[i]);
            return Error;
        }
        /* a (tunable) parameter set after initialization gets the range check of its row now */
        if (!(inst->mode & (Instantiated | InitializationMode)) && VARS[vr[i]].causality == CAUS_parameter &&
            range_violation(&VARS[vr[i]], value[i], buf, sizeof buf)) {
            fmu_error(inst, "%s: %s", fn, buf);
            return Error;
        }
    }
    for (i = 0; i < nvr; i++) inst->s.v[vr[i]] = value[i];
    if (nvr) inst->s.dirty = true;
    return OK;
}

Status fmu_get_bool(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, bool value[]) {
    size_t i;
    if (!valid_vrs(inst, fn, vr, nvr, value, TYPE_Boolean)) return Error;
    for (i = 0; i < nvr; i++) value[i] = inst->s.v[vr[i]] != 0.0;
    return OK;
}

Status fmu_set_bool(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, const bool value[]) {
    size_t i;
    if (!valid_vrs(inst, fn, vr, nvr, value, TYPE_Boolean)) return Error;
    for (i = 0; i < nvr; i++)
        if (!settable(inst, fn, vr[i])) return Error;
    for (i = 0; i < nvr; i++) inst->s.v[vr[i]] = value[i] ? 1.0 : 0.0;
    if (nvr) inst->s.dirty = true;
    return OK;
}

Status fmu_no_variables(Instance *inst, const char *fn, const char *type, size_t nvr) {
    if (nvr == 0) return OK;
    fmu_error(inst, "%s: this FMU has no variables of type %s", fn, type);
    return Error;
}

/* --- initialization and stepping -------------------------------------------- */
Status fmu_enter_initialization(Instance *inst, double startTime) {
    if (!isfinite(startTime)) {
        fmu_error(inst, "fmi%dEnterInitializationMode: startTime must be finite, got %g", inst->fmiVersion, startTime);
        return Error;
    }
    inst->s.time = startTime;
    inst->mode = InitializationMode;
    inst->s.dirty = true;
    return OK;
}

Status fmu_exit_initialization(Instance *inst) {
    Status status = check_ranges(inst);
    if (status >= Error) return status;
    status = model_initialize(inst);
    if (status >= Error) return status;
    inst->s.dirty = true;
    calculate_if_dirty(inst);
    inst->mode = inst->type == CoSimulation ? StepMode : EventMode;
    return status;
}

Status fmu_do_step(Instance *inst, const char *fn, double t, double h) {
    double tol, t_before;
    Status status;
    if (!(h > 0.0) || !isfinite(h)) {
        fmu_error(inst, "%s: communicationStepSize must be finite and > 0, got %g", fn, h);
        return Error;
    }
    tol = 1e-9 * fmax(1.0, fabs(t));
    if (!isfinite(t) || fabs(t - inst->s.time) > tol) {
        fmu_error(inst, "%s: currentCommunicationPoint %.17g does not match the FMU's time %.17g", fn, t,
                  inst->s.time);
        return Error;
    }
    calculate_if_dirty(inst);
    t_before = inst->s.time;
    inst->s.time = t;
    status = model_do_step(inst, h);
    if (status >= Error) { inst->s.time = t_before; return status; } /* a failed step changes nothing */
    inst->s.time = t + h;  /* land exactly on the communication point */
    inst->s.dirty = true;
    return status;
}

/* --- FMU state -------------------------------------------------------------- */
#define STATE_MAGIC 0x54574953u /* "TWIS" */

typedef struct {
    uint32_t magic;
    uint32_t size;
    int mode;        /* the interface mode is part of the state */
    FmuState s;
} SavedState;

size_t fmu_serialized_size(void) { return sizeof(SavedState); }

Status fmu_get_state(Instance *inst, const char *fn, void **state) {
    SavedState *saved;
    if (!state) { fmu_error(inst, "%s: FMUstate pointer is NULL", fn); return Error; }
    saved = (SavedState *)*state;
    if (!saved) {
        saved = (SavedState *)calloc(1, sizeof *saved);
        if (!saved) { fmu_error(inst, "%s: out of memory", fn); return Error; }
    }
    saved->magic = STATE_MAGIC;
    saved->size = (uint32_t)sizeof *saved;
    saved->mode = (int)inst->mode;
    saved->s = inst->s;
    *state = saved;
    return OK;
}

static bool valid_state(Instance *inst, const char *fn, const SavedState *saved) {
    if (!saved || saved->magic != STATE_MAGIC || saved->size != sizeof *saved ||
        !(saved->mode & ANY_MODE) || (saved->mode & (saved->mode - 1))) { /* exactly one known mode */
        fmu_error(inst, "%s: not an FMU state of this model", fn);
        return false;
    }
    return true;
}

Status fmu_set_state(Instance *inst, const char *fn, const void *state) {
    const SavedState *saved = (const SavedState *)state;
    if (!valid_state(inst, fn, saved)) return Error;
    inst->s = saved->s;
    inst->mode = (Mode)saved->mode;
    return OK;
}

Status fmu_serialize(Instance *inst, const char *fn, const void *state, uint8_t out[], size_t size) {
    const SavedState *saved = (const SavedState *)state;
    if (!valid_state(inst, fn, saved)) return Error;
    if (!out || size != sizeof *saved) {
        fmu_error(inst, "%s: serialized state buffer has %zu bytes, expected %zu", fn, size, sizeof *saved);
        return Error;
    }
    memcpy(out, saved, sizeof *saved);
    return OK;
}

Status fmu_deserialize(Instance *inst, const char *fn, const uint8_t in[], size_t size, void **state) {
    SavedState tmp;
    if (!in || !state || size != sizeof tmp) {
        fmu_error(inst, "%s: serialized state has %zu bytes, expected %zu", fn, size, sizeof tmp);
        return Error;
    }
    memcpy(&tmp, in, sizeof tmp);
    if (!valid_state(inst, fn, &tmp)) return Error;
    if (!*state) {
        *state = calloc(1, sizeof tmp);
        if (!*state) { fmu_error(inst, "%s: out of memory", fn); return Error; }
    }
    memcpy(*state, &tmp, sizeof tmp);
    return OK;
}

/* --- Model Exchange --------------------------------------------------------- */
static bool check_nx(Instance *inst, const char *fn, const void *x, size_t nx) {
    if (nx != N_STATES || (nx > 0 && !x)) {
        fmu_error(inst, "%s: expected %d continuous states, got %zu", fn, N_STATES, nx);
        return false;
    }
    return true;
}

Status fmu_set_time(Instance *inst, const char *fn, double time) {
    if (!isfinite(time)) { fmu_error(inst, "%s: time must be finite, got %g", fn, time); return Error; }
    inst->s.time = time;
    inst->s.dirty = true;
    return OK;
}

Status fmu_get_states(Instance *inst, const char *fn, double x[], size_t nx) {
    if (!check_nx(inst, fn, x, nx)) return Error;
    calculate_if_dirty(inst);
    model_get_states(inst, x);
    return OK;
}

Status fmu_set_states(Instance *inst, const char *fn, const double x[], size_t nx) {
    size_t i;
    if (!check_nx(inst, fn, x, nx)) return Error;
    for (i = 0; i < nx; i++)
        if (!isfinite(x[i])) {
            fmu_error(inst, "%s: continuous state %zu must be finite, got %g", fn, i, x[i]);
            return Error;
        }
    model_set_states(inst, x);
    inst->s.dirty = true;
    return OK;
}

Status fmu_get_derivatives(Instance *inst, const char *fn, double dx[], size_t nx) {
    if (!check_nx(inst, fn, dx, nx)) return Error;
    calculate_if_dirty(inst);
    model_get_derivatives(inst, dx);
    return OK;
}

Status fmu_get_nominals(Instance *inst, const char *fn, double nominals[], size_t nx) {
    size_t i;
    if (!check_nx(inst, fn, nominals, nx)) return Error;
    for (i = 0; i < nx; i++) nominals[i] = 1.0;
    return OK;
}
