/* The FMI ceremony shared by every twist-fmi model, for FMI 2.0 and FMI 3.0.
 *
 * A model is a directory with two files (see fmu_src/controller, fmu_src/pendulum):
 *   config.h  its identity and its variable table, MODEL_VARIABLES(X), one row a
 *             variable. The rows are the one declaration of each variable: the C
 *             value references and range checks (fmu.c), and both
 *             modelDescription.xml files, which twist_fmi/build.py writes from the
 *             JSON that describe.c, compiled against the config.h, prints.
 *   model.c   its physics: the model_* functions declared at the end of this file.
 *
 * A config.h defines MODEL_NAME ("..."), MODEL_IDENTIFIER (a C identifier),
 * MODEL_DESCRIPTION ("..."), MODEL_HAS_ME (0/1), N_STATES, DEFAULT_STOP_TIME,
 * DEFAULT_STEP_SIZE, a ModelData struct and MODEL_VARIABLES(X), whose rows are
 *
 *   X(id, type, causality, variability, start, unit, min, max, strict, deps, derivative_of, description)
 *
 * (the columns are explained at the enum of value references below), e.g.
 *   X(J, Real, parameter, fixed, 3.11e-3, "kg.m2", 0.0, INF, OPEN_MIN, "", "", "Moment of inertia J")
 * for J > 0 (min 0, exclusive; no max), and -INF, INF, CLOSED for no range at all.
 *
 * fmi2.c and fmi3.c translate the standard's calls into the functions of fmu.c
 * (get/set by value reference, range checks, logging, the FMU state); each
 * starts with the one table of the modes its functions may be called in
 * (MODES_fmi2* / MODES_fmi3*), checked by CHECK(fn) at the top of every
 * function. No global state: every instance is independent.
 */
#ifndef TWIST_FMU_H
#define TWIST_FMU_H

#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "config.h"

/* Status values: the numbers of fmi2Status and fmi3Status agree for these. */
typedef enum { OK = 0, Warning = 1, Discard = 2, Error = 3, Fatal = 4 } Status;

/* Interface modes; each FMI call states the modes it may be called in. */
typedef enum {
    StartAndEnd        = 1 << 0,
    Instantiated       = 1 << 1,
    InitializationMode = 1 << 2,
    EventMode          = 1 << 3,
    ContinuousTimeMode = 1 << 4,
    StepMode           = 1 << 5,
    Terminated         = 1 << 6
} Mode;

#define ANY_MODE (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode | Terminated)

typedef enum { ModelExchange, CoSimulation } InterfaceType;

/* What happens after an Error: the policy these FMUs implement, stated in every
 * modelDescription.xml (appended to its description) and in README.md. */
#define ERROR_POLICY                                                                                          \
    "After Error the instance stays usable: the failed call logs why (category logStatusError) and changes "  \
    "nothing, so the instance keeps its mode and values, and a corrected parameter can be set and the call "  \
    "retried; as the FMI standard prescribes for importers, restoring a saved FMU state, Reset and "          \
    "FreeInstance work too"

/* The log categories, declared in both modelDescription.xml files (LogCategories):
 * X(name, description). Each message goes to the category of its status. An instance
 * starts with logStatusError on and the others on only with loggingOn;
 * fmi*SetDebugLogging switches the categories it lists (all of them when it lists none). */
#define LOG_CATEGORIES(X)                                                                                     \
    X(logStatusError, "Errors: the variable or call and the condition it broke")                             \
    X(logStatusWarning, "Warnings, e.g. an infinite settling-time estimate T2")                               \
    X(logAll, "Everything else: what initialization computed (gains in use, T2, b)")

enum {
#define TWIST_LOG_ENUM(name, desc) LOG_##name,
    LOG_CATEGORIES(TWIST_LOG_ENUM)
#undef TWIST_LOG_ENUM
    N_LOG_CATEGORIES
};

/* The strictness column of a row: which of its bounds exclude their value. */
typedef enum { CLOSED = 0, OPEN_MIN = 1, OPEN_MAX = 2, OPEN = 3 } Strictness;
/* No bound: min -INF or max INF. */
#define INF HUGE_VAL

/* Columns of a MODEL_VARIABLES row (the same order everywhere):
 *   X(id, type, causality, variability, start, unit, min, max, strict, deps, derivative_of, description)
 * type        Real | Boolean
 * causality   parameter | calculatedParameter | input | output | local
 * variability fixed | tunable | continuous | discrete
 * start       the start value. FMI forbids a start in the XML for calculated
 *             variables (outputs, calculatedParameters, derivatives); there it
 *             is the value before initialization, and `initial` is "calculated".
 * unit        the unit string ("" for Booleans)
 * min, max    the range of a parameter (-INF, INF: none; Booleans: -INF, INF).
 *             Checked on leaving initialization mode (and when a tunable one is
 *             set later), with Error "J must be > 0, got 0"; written as min/max
 *             into both XMLs; strictness as a
 *             twist-fmi annotation (VendorAnnotations / Annotations), which
 *             twist_fmi/ranges.py reads to give the same verdict and message.
 *             Conditions between variables (delta against R and beta) stay in
 *             model_initialize.
 * strict      CLOSED (min <= v <= max) | OPEN_MIN (min < v) | OPEN_MAX (v < max) | OPEN
 * deps        for outputs and derivatives: the knowns they depend on (inputs,
 *             continuous states, `time`), a space-separated list of names
 *             ("" none, "*" all knowns); an output that is a state lists itself
 * derivative_of  for a state derivative, the state's id; "" otherwise
 * Value reference 0 is the independent variable `time`; the rows follow from 1. */
enum {
    vr_time = 0,
#define TWIST_VR(id, type, caus, var, start, unit, min, max, strict, deps, der, desc) vr_##id,
    MODEL_VARIABLES(TWIST_VR)
#undef TWIST_VR
    N_VARIABLES
};

/* Everything that makes up the FMU state: copied as a whole by get/set FMU
 * state and serialization, so it holds no pointers. */
typedef struct {
    double time;
    double v[N_VARIABLES];   /* every variable's value, by value reference */
    ModelData data;          /* model-specific internal state (config.h) */
    bool dirty;              /* inputs or parameters changed since the last model_calculate */
} FmuState;

typedef void (*LogFn)(void *instance, Status status, const char *category, const char *message);

typedef struct Instance {
    FmuState s;
    Mode mode;
    InterfaceType type;
    int fmiVersion;          /* 2 or 3 */
    bool logOn[N_LOG_CATEGORIES]; /* by LOG_ category: is it enabled? */
    char *name;
    LogFn log;               /* set by fmi2.c / fmi3.c */
    void *env;               /* the importer's environment pointer */
    const void *callbacks;   /* FMI 2: the fmi2CallbackFunctions */
    void (*logMessage)(void); /* FMI 3: the fmi3LogMessageCallback (a function pointer, cast back) */
} Instance;

/* --- fmu.c: shared by fmi2.c and fmi3.c ------------------------------------ */
Instance *fmu_instantiate(const char *name, InterfaceType type, int fmiVersion, bool loggingOn,
                          LogFn log, void *env);
void fmu_free(Instance *inst);
void fmu_reset(Instance *inst);
void fmu_log(Instance *inst, Status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
#define fmu_error(inst, ...) fmu_log((inst), Error, __VA_ARGS__)

/* fmi*SetDebugLogging: switch the listed categories (all when n == 0); Error on an unknown name */
Status fmu_set_debug_logging(Instance *inst, const char *fn, bool on, size_t n, const char *const categories[]);

/* true when `mode` allows the call; otherwise logs that `fn` is out of sequence */
bool fmu_allowed(Instance *inst, const char *fn, int modes);
const char *fmu_mode_name(Mode mode);
const char *fmu_var_name(size_t vr);

Status fmu_get_real(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, double value[]);
Status fmu_set_real(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, const double value[]);
Status fmu_get_bool(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, bool value[]);
Status fmu_set_bool(Instance *inst, const char *fn, const uint32_t vr[], size_t nvr, const bool value[]);
Status fmu_no_variables(Instance *inst, const char *fn, const char *type, size_t nvr);

Status fmu_enter_initialization(Instance *inst, double startTime);
Status fmu_exit_initialization(Instance *inst);
Status fmu_do_step(Instance *inst, const char *fn, double currentCommunicationPoint, double h);

Status fmu_get_state(Instance *inst, const char *fn, void **state);
Status fmu_set_state(Instance *inst, const char *fn, const void *state);
Status fmu_serialize(Instance *inst, const char *fn, const void *state, uint8_t out[], size_t size);
Status fmu_deserialize(Instance *inst, const char *fn, const uint8_t in[], size_t size, void **state);
size_t fmu_serialized_size(void);

/* Model Exchange */
Status fmu_set_time(Instance *inst, const char *fn, double time);
Status fmu_get_states(Instance *inst, const char *fn, double x[], size_t nx);
Status fmu_set_states(Instance *inst, const char *fn, const double x[], size_t nx);
Status fmu_get_derivatives(Instance *inst, const char *fn, double dx[], size_t nx);
Status fmu_get_nominals(Instance *inst, const char *fn, double nominals[], size_t nx);

/* --- helpers for model.c, which has an `Instance *inst` in scope ------------- */
/* The most RK4 substeps a Co-Simulation step may take (the Pendulum, the DoubleIntegrator): about 60 ms
 * of CPU time at about 60 ns a substep, so that no call keeps the importer waiting for seconds (the
 * per-call budget of fmu_src/fuzz/fuzz_fmu.c). A longer step is an Error naming max_step. */
#define MAX_SUBSTEPS 1e6

/* The value of variable `name` (a MODEL_VARIABLES id), read or written. */
#define V(name) (inst->s.v[vr_##name])
/* Unless `cond` holds: log an Error with the printf-style message and return Error. */
#define REQUIRE(cond, ...) \
    do { if (!(cond)) { fmu_error(inst, __VA_ARGS__); return Error; } } while (0)

/* --- model.c: the physics ------------------------------------------------- */
/* Check the parameters and compute the calculated parameters and initial state
 * (on leaving initialization mode). Return Error with a message naming the
 * variable and the condition it broke. */
Status model_initialize(Instance *inst);
/* Compute outputs (and derivatives) from the current inputs and state. */
void model_calculate(Instance *inst);
/* Advance a Co-Simulation step of size h from s.time. */
Status model_do_step(Instance *inst, double h);
/* Model Exchange: the continuous states (N_STATES of them). */
void model_get_states(const Instance *inst, double x[]);
void model_set_states(Instance *inst, const double x[]);
void model_get_derivatives(Instance *inst, double dx[]);

#endif
