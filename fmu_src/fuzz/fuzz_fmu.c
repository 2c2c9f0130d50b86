/* Fuzz driver for the twist-fmi FMUs: the fuzzer's bytes become a sequence of FMI calls.
 *
 * Compiled together with fmu_src/common/{fmu,fmi2,fmi3}.c and one model's model.c (see
 * fmu_src/fuzz/fuzz.py), so one binary holds one model with both FMI versions. The entry point is
 * LLVMFuzzerTestOneInput: libFuzzer calls it under `make fuzz`, and replay_main.c calls it with the
 * committed corpus and with seeded random inputs in `make test` (gcc, no libFuzzer).
 *
 * An input is a sequence of operations, read byte by byte (zeros once the input is exhausted):
 *   [slot byte] [function byte] [arguments...]
 * The slot byte picks one of NSLOTS instances (so several live at once); an empty slot is filled by
 * an instantiation of FMI 2 or 3 (bit 2), ME or CS, with good or bad names, tokens and callbacks,
 * unless bit 3 asks for the function to be called with a NULL instance. The function byte picks any
 * exported function of that instance's FMI version, or a short composite (a whole initialization, a
 * run of steps, a state round trip). Arguments come from the input: value references in and out of
 * range, array sizes that do and do not match, NULL arrays, NaN, infinities, subnormals, huge values,
 * FMU states that are saved, overwritten, freed, serialized into buffers of wrong sizes, corrupted and
 * deserialized, and instances reused after terminate and reset.
 *
 * The oracle (each violation prints "twist-fuzz: FINDING ..." and aborts, so libFuzzer saves the input):
 *   - ASan/UBSan see no error (the sanitizers themselves);
 *   - every call finishes within CALL_BUDGET_S seconds of CPU time (measured around each call), and
 *     an input that never finishes is stopped by a watchdog naming the call that hung;
 *   - every status is one the standard allows for that function (Discard only where it may occur);
 *   - a call returning Error or Fatal logged a message at Error level, unless it had no way to
 *     (NULL instance, no logger); a call that logged an Error did not return OK or Warning;
 *   - every Error message names a call (an fmi2/fmi3 function) or a model variable, as a whole word;
 *   - restoring a saved, serialized and deserialized FMU state gives back every value bit for bit.
 */
#define _POSIX_C_SOURCE 200809L
#include <ctype.h>
#include <float.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#include "config.h" /* the model's MODEL_VARIABLES, MODEL_HAS_ME, N_STATES */
#include "guid.h"   /* MODEL_GUID */

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* --- the model's variables, from its table (value reference 0 is time, the rows follow) -------- */
#define IS_BOOL_Real 0
#define IS_BOOL_Float64 0
#define IS_BOOL_Boolean 1
#define NAME_ROW(id, ...) #id,
#define BOOL_ROW(id, type, ...) IS_BOOL_##type,
static const char *const VAR_NAMES[] = {"time", MODEL_VARIABLES(NAME_ROW)};
static const int VAR_IS_BOOL[] = {0, MODEL_VARIABLES(BOOL_ROW)};
#define NVARS ((uint32_t)(sizeof VAR_NAMES / sizeof VAR_NAMES[0]))

/* --- budget and findings --------------------------------------------------------------------- */
#ifndef CALL_BUDGET_S
#define CALL_BUDGET_S 1.0 /* CPU seconds one FMI call may take */
#endif
#define INPUT_WATCHDOG_S 20 /* CPU seconds an input may take before the watchdog names the hung call */

static volatile const char *g_call = "(none)"; /* the call in progress, for the watchdog */
static int g_nerr;                            /* Error-level messages logged during the current call */
static char g_lastmsg[1200];
static int g_verbose; /* TWIST_FUZZ_VERBOSE=1: print every call's status and every message */

/* Print the finding and abort, so that the fuzzer saves the input. TWIST_FUZZ_KEEP_GOING=1 (for
 * triage only) prints each kind of finding once and goes on. */
static void finding(const char *fmt, ...) {
    static char seen[64][160];
    static int nseen;
    char what[160];
    va_list ap;
    int i;
    snprintf(what, sizeof what, "%s: %s", (const char *)g_call, fmt);
    if (getenv("TWIST_FUZZ_KEEP_GOING")) {
        for (i = 0; i < nseen; i++)
            if (strcmp(seen[i], what) == 0) return;
        if (nseen < 64) strcpy(seen[nseen++], what);
    }
    fprintf(stderr, "twist-fuzz: FINDING in %s: ", (const char *)g_call);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, "\n");
    if (!getenv("TWIST_FUZZ_KEEP_GOING")) abort();
}

static void on_watchdog(int sig) {
    static const char head[] = "twist-fuzz: FINDING: hang, no return within the watchdog's CPU time from ";
    const char *c = (const char *)g_call;
    (void)sig;
    if (write(2, head, sizeof head - 1) < 0 || write(2, c, strlen(c)) < 0 || write(2, "\n", 1) < 0) abort();
    abort();
}

static double cpu_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* --- the log callbacks and the message oracle ------------------------------------------------ */
static int is_word_char(char ch) { return isalnum((unsigned char)ch) || ch == '_'; }

/* true when the message contains an fmi2/fmi3 function name or a variable name as a whole word */
static int names_call_or_variable(const char *m) {
    const char *p = m;
    while (*p) {
        const char *w;
        size_t n;
        uint32_t i;
        while (*p && !is_word_char(*p)) p++;
        w = p;
        while (*p && is_word_char(*p)) p++;
        n = (size_t)(p - w);
        if (n > 4 && (strncmp(w, "fmi2", 4) == 0 || strncmp(w, "fmi3", 4) == 0) && isupper((unsigned char)w[4]))
            return 1;
        for (i = 0; i < NVARS; i++)
            if (strlen(VAR_NAMES[i]) == n && strncmp(w, VAR_NAMES[i], n) == 0) return 1;
    }
    return 0;
}

static void check_message(int status, const char *category, const char *message) {
    if (!category || !message) finding("a log message with a NULL category or message");
    if (status < 0 || status > 4) finding("a log message with status %d", status);
    if (status >= 3) {
        g_nerr++;
        if (!names_call_or_variable(message)) finding("the Error message names no call or variable: \"%s\"", message);
    }
    snprintf(g_lastmsg, sizeof g_lastmsg, "%s", message);
    if (g_verbose) fprintf(stderr, "  [%s] %d %s: %s\n", (const char *)g_call, status, category, message);
}

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    char buf[1100];
    va_list ap;
    (void)env;
    if (!name) finding("fmi2 logger called with a NULL instanceName");
    if (!message) finding("fmi2 logger called with a NULL message");
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    check_message((int)status, category, buf);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    check_message((int)status, category, message);
}

/* --- reading the input ------------------------------------------------------------------------ */
typedef struct {
    const uint8_t *p;
    size_t n;
} Rd;

static uint8_t u8(Rd *r) {
    if (!r->n) return 0;
    r->n--;
    return *r->p++;
}
static uint32_t u32(Rd *r) {
    uint32_t v = 0;
    int i;
    for (i = 0; i < 4; i++) v = (v << 8) | u8(r);
    return v;
}
static double raw_double(Rd *r) {
    uint64_t b = 0;
    double d;
    int i;
    for (i = 0; i < 8; i++) b = (b << 8) | u8(r);
    memcpy(&d, &b, sizeof d);
    return d;
}

static const double SPECIAL[48] = {
    0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 10.0, 1e-3, 1e-4, 1e-2, 0.1, 1e-19,
    1e13, DBL_MAX, -DBL_MAX, DBL_MIN, DBL_MIN / 2.0, 4.9406564584124654e-324, -4.9406564584124654e-324, NAN,
    -NAN, INFINITY, -INFINITY, 1e300, -1e300, 1e-300, 9007199254740992.0, 9007199254740994.0, 1e8, 1e9, 1e-9,
    1e-12, 0.2, 3.1, 5.0, 0.9999999999999999, 1.0000000000000002, 6.63, 33.24, 1e15, 1e16, 1e-6, 1e6, 3.0, 1e308,
    1.0000000001e-3, 0.9999999e-3, 3.141592653589793};

/* a double: mostly special or moderate values, sometimes any 64 bits */
static double dbl(Rd *r) {
    uint8_t t = u8(r);
    if (t < 48) return SPECIAL[t];
    if (t < 112) return pow(10.0, (double)(t - 48) / 4.0 - 8.0);     /* 1e-8 .. 1e8 */
    if (t < 144) return -pow(10.0, (double)(t - 112) / 2.0 - 8.0);   /* -1e-8 .. -1e8 */
    if (t < 240) return (double)((int)t - 176) * 0.25;               /* -8 .. 15.75 */
    return raw_double(r);
}

static uint32_t vref(Rd *r) {
    uint8_t t = u8(r);
    if (t < 0xF0) return t % (NVARS + 2u);
    switch (t & 7) {
    case 0: return 0xFFFFFFFFu;
    case 1: return 0x80000000u;
    case 2: return NVARS;
    default: return u32(r);
    }
}

/* two value references, read in order (an initializer list has no evaluation order) */
static void vrs2(Rd *r, uint32_t vr[2]) {
    vr[0] = vref(r);
    vr[1] = vref(r);
}

/* an array length: small, exactly right, or large */
static size_t count(Rd *r, size_t right) {
    uint8_t t = u8(r);
    if (t < 0x80) return right;
    if (t < 0xE0) return (size_t)(t & 0x1F);
    if (t < 0xF0) return right + 1 + (t & 3);
    return (size_t)(t & 0x0F) * 64u;
}

/* --- instances and FMU states --------------------------------------------------------------- */
#define NSLOTS 4
#define NSTATES 6

typedef struct {
    void *c;                /* fmi2Component or fmi3Instance, NULL when the slot is empty */
    int version;            /* 2 or 3 */
    int me;                 /* Model Exchange */
    int has_logger;         /* the instance can log, so an Error must come with a message ... */
    int errors_logged;      /* ... unless fmi*SetDebugLogging switched category logStatusError off */
    fmi2CallbackFunctions cb;
} Slot;

typedef struct {
    void *p;   /* an FMU state, NULL when empty */
    int owner; /* the slot that made it */
} StateSlot;

static Slot S[NSLOTS];
static StateSlot ST[NSTATES];
static uint8_t *g_blob; /* the last serialized state */
static size_t g_blob_size;

/* --- one checked call ------------------------------------------------------------------------- */
enum { MAY_DISCARD = 1, SILENT_OK = 2 /* may return Error without a message (NULL instance, no logger) */ };

static double g_t0;
static void begin(const char *name) {
    g_call = name;
    g_nerr = 0;
    g_t0 = cpu_now();
}

static int end(int status, int flags) {
    const double dt = cpu_now() - g_t0;
    if (dt > CALL_BUDGET_S) finding("the call took %.3f s of CPU time, over the budget of %.3f s", dt, CALL_BUDGET_S);
    if (status < 0 || status > 4) finding("returned status %d, not an FMI status", status);
    if (status == 2 && !(flags & MAY_DISCARD)) finding("returned Discard, which the standard does not allow here");
    if (status >= 3 && g_nerr == 0 && !(flags & SILENT_OK)) finding("returned %s without logging an Error message",
                                                                    status == 3 ? "Error" : "Fatal");
    if (g_nerr > 0 && status < 2) finding("logged an Error (\"%s\") but returned %s", g_lastmsg, status ? "Warning" : "OK");
    if (g_verbose) fprintf(stderr, "%s -> %d\n", (const char *)g_call, status);
    g_call = "(between calls)";
    return status;
}

#define CALL(name, flags, expr) (begin(name), end((int)(expr), (flags)))

static int silent(const Slot *s) { return (!s->c || !s->has_logger || !s->errors_logged) ? SILENT_OK : 0; }

/* After fmi*SetDebugLogging(on, n, cats) returned OK: all categories (n = 0) or the listed ones are on/off. */
static void debug_logging_set(Slot *s, int on, size_t n, const char *const cats[]) {
    size_t i;
    for (i = 0; i < n; i++)
        if (strcmp(cats[i], "logStatusError") == 0) s->errors_logged = on;
    if (n == 0) s->errors_logged = on;
}

static void *xmalloc(size_t n) {
    void *p = malloc(n ? n : 1);
    if (!p) abort();
    return p;
}

/* an array of n elements of size sz, filled from the input, or (rarely) NULL */
static void *values_array(Rd *r, size_t n, size_t sz, int fill_doubles, int fill_bools, int nullable) {
    uint8_t *a;
    size_t i;
    if (nullable && n > 0 && (u8(r) & 0x3F) == 0x3F) return NULL;
    a = (uint8_t *)xmalloc(n * sz);
    memset(a, 0xA5, n * sz);
    for (i = 0; i < n; i++) {
        if (fill_doubles) { double d = dbl(r); memcpy(a + i * sz, &d, sizeof d); }
        if (fill_bools) {
            const uint8_t b = u8(r);
            const int iv = (b & 0x80) ? (int)b - 0x100 : (b & 1); /* mostly 0 or 1, sometimes any int */
            if (sz == sizeof(int)) memcpy(a + i * sz, &iv, sizeof iv);
            else a[i * sz] = (uint8_t)iv;
        }
    }
    return a;
}

static uint32_t *vr_array(Rd *r, size_t n, int want_bool) {
    uint32_t *a;
    size_t i;
    if (n > 0 && (u8(r) & 0x3F) == 0x3F) return NULL;
    a = (uint32_t *)xmalloc(n * sizeof *a);
    for (i = 0; i < n; i++) {
        uint32_t v = vref(r);
        /* steer most references to a variable of the type asked for */
        if ((u8(r) & 3) && v < NVARS) {
            uint32_t k;
            for (k = 0; k < NVARS && VAR_IS_BOOL[(v + k) % NVARS] != want_bool; k++) {}
            if (k < NVARS) v = (v + k) % NVARS;
        }
        a[i] = v;
    }
    return a;
}

static const char *NAMES[] = {"inst", "", NULL, "b", "%s%n%x%s", "a very long instance name xxxxxxxxxxxxxxxxxxxxxxxxxx"
                              "xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx", "c"};
static const char *token(Rd *r) {
    switch (u8(r) % 16) {
    case 0: return NULL;
    case 1: return "";
    case 2: return "{00000000-0000-0000-0000-000000000000}";
    case 3: return MODEL_GUID "x";
    default: return MODEL_GUID;
    }
}

/* --- instantiation and freeing -------------------------------------------------------------- */
static void free_states_of(int k) {
    int j;
    for (j = 0; j < NSTATES; j++) {
        int st;
        if (!ST[j].p || ST[j].owner != k) continue;
        if (S[k].version == 2)
            st = CALL("fmi2FreeFMUstate", 0, fmi2FreeFMUstate(S[k].c, &ST[j].p));
        else
            st = CALL("fmi3FreeFMUState", 0, fmi3FreeFMUState(S[k].c, &ST[j].p));
        if (st != 0 || ST[j].p) finding("freeing an FMU state of a live instance failed (status %d)", st);
    }
}

static void free_slot(int k) {
    if (!S[k].c) return;
    free_states_of(k);
    if (S[k].version == 2) {
        begin("fmi2FreeInstance");
        fmi2FreeInstance(S[k].c);
    } else {
        begin("fmi3FreeInstance");
        fmi3FreeInstance(S[k].c);
    }
    end(0, 0);
    S[k].c = NULL;
}

static void instantiate(Rd *r, int k, int version) {
    const uint8_t how = u8(r), name_i = u8(r);
    const char *name = NAMES[name_i % (sizeof NAMES / sizeof NAMES[0])];
    const char *tok = token(r);
    const int logging = how & 1, me = (how >> 1) & 1;
    Slot *s = &S[k];
    free_slot(k);
    s->version = version;
    s->me = me;
    s->errors_logged = 1; /* an instance starts with logStatusError on */
    if (version == 2) {
        int type = me ? fmi2ModelExchange : fmi2CoSimulation;
        fmi2CallbackFunctions *cb = &s->cb;
        const fmi2CallbackFunctions *pass = cb;
        memset(cb, 0, sizeof *cb);
        cb->logger = logger2;
        cb->componentEnvironment = s;
        if ((how & 0x1C) == 0x1C) pass = NULL;
        else if ((how & 0x1C) == 0x18) cb->logger = NULL;
        if ((how & 0xE0) == 0xE0) type = (int)u8(r); /* not a valid fmi2Type, mostly */
        begin("fmi2Instantiate");
        s->c = fmi2Instantiate(name, (fmi2Type)type, tok, (how & 0x40) ? NULL : "file:///nowhere", pass,
                               (how >> 5) & 1, logging);
        s->has_logger = pass && pass->logger;
        s->me = type == fmi2ModelExchange;
        if (s->c && (!name || !*name || !tok || strcmp(tok, MODEL_GUID) != 0 || (s->me && !MODEL_HAS_ME) ||
                     (type != fmi2ModelExchange && type != fmi2CoSimulation)))
            finding("instantiated with an invalid name, GUID or fmuType %d", type);
        end(s->c ? 0 : 3, s->has_logger ? 0 : SILENT_OK); /* NULL counts as Error: it must be logged */
    } else {
        const int kind = me ? 0 : ((how & 0x1C) == 0x10 ? 2 : 1); /* ME, CS, or Scheduled Execution */
        const int no_logger = (how & 0x1C) == 0x1C;
        const int event_mode = (how & 0xE0) == 0xE0;
        const fmi3ValueReference req[2] = {1, 2};
        s->has_logger = !no_logger;
        if (kind == 0) {
            begin("fmi3InstantiateModelExchange");
            s->c = fmi3InstantiateModelExchange(name, tok, NULL, fmi3False, logging, s, no_logger ? NULL : logger3);
        } else if (kind == 1) {
            begin("fmi3InstantiateCoSimulation");
            s->c = fmi3InstantiateCoSimulation(name, tok, (how & 0x40) ? NULL : "/nowhere/", fmi3False, logging,
                                               event_mode, (how >> 5) & 1, req, (how >> 6) & 2, s,
                                               no_logger ? NULL : logger3, NULL);
        } else {
            begin("fmi3InstantiateScheduledExecution");
            s->c = fmi3InstantiateScheduledExecution(name, tok, NULL, fmi3False, logging, s,
                                                     no_logger ? NULL : logger3, NULL, NULL, NULL);
        }
        if (s->c && (!name || !*name || !tok || strcmp(tok, MODEL_GUID) != 0 || (me && !MODEL_HAS_ME) ||
                     kind == 2 || (kind == 1 && event_mode)))
            finding("instantiated with an invalid name, token, interface type or eventModeUsed");
        s->me = kind == 0;
        end(s->c ? 0 : 3, s->has_logger ? 0 : SILENT_OK);
    }
}

/* --- helpers for the composites ----------------------------------------------------------------- */
/* the FMU's current time, as the FMU itself reports it (0 when it cannot) */
static double fmu_time(Slot *s) {
    double t = 0.0;
    if (!s->c) return 0.0;
    if (s->version == 2) {
        if (CALL("fmi2GetRealStatus", MAY_DISCARD | silent(s),
                 fmi2GetRealStatus(s->c, fmi2LastSuccessfulTime, &t)) != 0) return 0.0;
    } else {
        const fmi3ValueReference vr = 0;
        if (CALL("fmi3GetFloat64", silent(s), fmi3GetFloat64(s->c, &vr, 1, &t, 1)) != 0) return 0.0;
    }
    return t;
}

static int do_step(Slot *s, double t, double h) {
    if (s->version == 2)
        return CALL("fmi2DoStep", MAY_DISCARD | silent(s), fmi2DoStep(s->c, t, h, fmi2True));
    else {
        fmi3Boolean ev = 0, term = 0, early = 0;
        double last = 0.0;
        return CALL("fmi3DoStep", MAY_DISCARD | silent(s),
                    fmi3DoStep(s->c, t, h, fmi3True, &ev, &term, &early, &last));
    }
}

static int get_all_reals(Slot *s, double out[]) {
    uint32_t vrs[64];
    uint32_t i, n = 0;
    for (i = 0; i < NVARS && n < 64; i++)
        if (!VAR_IS_BOOL[i]) vrs[n++] = i;
    if (s->version == 2) return CALL("fmi2GetReal", silent(s), fmi2GetReal(s->c, vrs, n, out));
    return CALL("fmi3GetFloat64", silent(s), fmi3GetFloat64(s->c, vrs, n, out, n));
}

static int get_state(Slot *s, void **p) {
    return s->version == 2 ? CALL("fmi2GetFMUstate", silent(s), fmi2GetFMUstate(s->c, p))
                           : CALL("fmi3GetFMUState", silent(s), fmi3GetFMUState(s->c, p));
}
static int set_state(Slot *s, void *p) {
    return s->version == 2 ? CALL("fmi2SetFMUstate", silent(s), fmi2SetFMUstate(s->c, p))
                           : CALL("fmi3SetFMUState", silent(s), fmi3SetFMUState(s->c, p));
}
static int free_state(Slot *s, void **p) {
    return s->version == 2 ? CALL("fmi2FreeFMUstate", silent(s), fmi2FreeFMUstate(s->c, p))
                           : CALL("fmi3FreeFMUState", silent(s), fmi3FreeFMUState(s->c, p));
}
static int state_size(Slot *s, void *p, size_t *n) {
    return s->version == 2 ? CALL("fmi2SerializedFMUstateSize", silent(s), fmi2SerializedFMUstateSize(s->c, p, n))
                           : CALL("fmi3SerializedFMUStateSize", silent(s), fmi3SerializedFMUStateSize(s->c, p, n));
}
static int serialize(Slot *s, void *p, uint8_t *buf, size_t n) {
    return s->version == 2
               ? CALL("fmi2SerializeFMUstate", silent(s), fmi2SerializeFMUstate(s->c, p, (fmi2Byte *)buf, n))
               : CALL("fmi3SerializeFMUState", silent(s), fmi3SerializeFMUState(s->c, p, buf, n));
}
static int deserialize(Slot *s, const uint8_t *buf, size_t n, void **p) {
    return s->version == 2
               ? CALL("fmi2DeSerializeFMUstate", silent(s),
                      fmi2DeSerializeFMUstate(s->c, (const fmi2Byte *)buf, n, p))
               : CALL("fmi3DeserializeFMUState", silent(s), fmi3DeserializeFMUState(s->c, buf, n, p));
}

/* Save, serialize and deserialize the state, disturb the instance, restore: every value comes back. */
static void round_trip(Rd *r, Slot *s) {
    double before[64], after[64];
    void *saved = NULL, *copy = NULL;
    size_t n = 0;
    uint8_t *buf;
    const uint8_t how = u8(r);
    if (get_all_reals(s, before) != 0) return;
    if (get_state(s, &saved) != 0) return;
    if (state_size(s, saved, &n) != 0) finding("no serialized size for a state just saved");
    buf = (uint8_t *)xmalloc(n);
    if (serialize(s, saved, buf, n) != 0) finding("could not serialize a state just saved");
    if (deserialize(s, buf, n, (how & 1) ? &saved : &copy) != 0) finding("could not deserialize a state just serialized");
    free(buf);
    if (how & 2) (void)do_step(s, fmu_time(s), dbl(r));
    if (how & 4) {
        const uint32_t vr = vref(r);
        const double v = dbl(r);
        if (s->version == 2) (void)CALL("fmi2SetReal", silent(s), fmi2SetReal(s->c, &vr, 1, &v));
        else (void)CALL("fmi3SetFloat64", silent(s), fmi3SetFloat64(s->c, &vr, 1, &v, 1));
    }
    if (set_state(s, copy ? copy : saved) != 0) finding("could not restore a state just deserialized");
    if (get_all_reals(s, after) != 0) finding("values unreadable after restoring a state they were read in");
    {
        uint32_t i, j = 0;
        for (i = 0; i < NVARS && j < 64; i++)
            if (!VAR_IS_BOOL[i]) {
                if (memcmp(&before[j], &after[j], sizeof(double)) != 0)
                    finding("restoring a state changed %s from %.17g to %.17g", VAR_NAMES[i], before[j], after[j]);
                j++;
            }
    }
    if (saved && free_state(s, &saved) != 0) finding("could not free a state");
    if (copy && free_state(s, &copy) != 0) finding("could not free a state");
}

/* Parameter set + initialization in one go, so that random inputs reach Step and Event Mode. */
static void init_sequence(Rd *r, Slot *s) {
    const uint8_t how = u8(r);
    const double t0 = (how & 1) ? dbl(r) : 0.0;
    int n = how >> 5, i;
    for (i = 0; i < n; i++) {
        const uint32_t vr = vref(r);
        const double v = dbl(r);
        if (s->version == 2) (void)CALL("fmi2SetReal", silent(s), fmi2SetReal(s->c, &vr, 1, &v));
        else (void)CALL("fmi3SetFloat64", silent(s), fmi3SetFloat64(s->c, &vr, 1, &v, 1));
    }
    if (s->version == 2) {
        (void)CALL("fmi2SetupExperiment", silent(s), fmi2SetupExperiment(s->c, how & 2, 1e-6, t0, how & 4, t0 + 2.0));
        (void)CALL("fmi2EnterInitializationMode", silent(s), fmi2EnterInitializationMode(s->c));
        if (!(how & 8)) (void)CALL("fmi2ExitInitializationMode", silent(s), fmi2ExitInitializationMode(s->c));
    } else {
        (void)CALL("fmi3EnterInitializationMode", silent(s),
                   fmi3EnterInitializationMode(s->c, how & 2, 1e-6, t0, how & 4, t0 + 2.0));
        if (!(how & 8)) (void)CALL("fmi3ExitInitializationMode", silent(s), fmi3ExitInitializationMode(s->c));
    }
}

/* k steps of size h from the FMU's own time, with fresh inputs before each */
static void step_run(Rd *r, Slot *s) {
    const uint8_t how = u8(r);
    const int k = 1 + (how & 0x07); /* few: a Pendulum step may take up to 1e6 RK4 substeps */
    const double h = dbl(r);
    int i;
    double t = fmu_time(s);
    for (i = 0; i < k; i++) {
        if (how & 0x20) {
            const uint32_t vr = 1 + (uint32_t)(i % 2);
            const double v = 0.01 * (double)(i % 7) - 0.03;
            if (s->version == 2) (void)CALL("fmi2SetReal", silent(s), fmi2SetReal(s->c, &vr, 1, &v));
            else (void)CALL("fmi3SetFloat64", silent(s), fmi3SetFloat64(s->c, &vr, 1, &v, 1));
        }
        if (do_step(s, t, h) != 0) break;
        t += h;
    }
}

/* Model Exchange: events, then a few explicit Euler steps through the continuous-time functions */
static void me_run(Rd *r, Slot *s) {
    const uint8_t how = u8(r);
    const int k = 1 + (how & 0x0F);
    const double h = (how & 0x10) ? dbl(r) : 1e-3;
    double x[N_STATES + 1], dx[N_STATES + 1], t = fmu_time(s);
    int i, j;
    if (s->version == 2) {
        fmi2EventInfo info;
        fmi2Boolean enter = 0, term = 0;
        (void)CALL("fmi2NewDiscreteStates", MAY_DISCARD | silent(s), fmi2NewDiscreteStates(s->c, &info));
        (void)CALL("fmi2EnterContinuousTimeMode", silent(s), fmi2EnterContinuousTimeMode(s->c));
        for (i = 0; i < k; i++) {
            if (CALL("fmi2GetContinuousStates", MAY_DISCARD | silent(s), fmi2GetContinuousStates(s->c, x, N_STATES))) break;
            if (CALL("fmi2GetDerivatives", MAY_DISCARD | silent(s), fmi2GetDerivatives(s->c, dx, N_STATES))) break;
            for (j = 0; j < N_STATES; j++) x[j] += h * dx[j];
            t += h;
            if (CALL("fmi2SetTime", silent(s), fmi2SetTime(s->c, t))) break;
            if (CALL("fmi2SetContinuousStates", silent(s), fmi2SetContinuousStates(s->c, x, N_STATES))) break;
            (void)CALL("fmi2CompletedIntegratorStep", MAY_DISCARD | silent(s),
                       fmi2CompletedIntegratorStep(s->c, fmi2True, &enter, &term));
        }
    } else {
        fmi3Boolean a = 0, b = 0, c = 0, d = 0, e = 0;
        double next = 0.0;
        (void)CALL("fmi3UpdateDiscreteStates", MAY_DISCARD | silent(s),
                   fmi3UpdateDiscreteStates(s->c, &a, &b, &c, &d, &e, &next));
        (void)CALL("fmi3EnterContinuousTimeMode", silent(s), fmi3EnterContinuousTimeMode(s->c));
        for (i = 0; i < k; i++) {
            if (CALL("fmi3GetContinuousStates", MAY_DISCARD | silent(s), fmi3GetContinuousStates(s->c, x, N_STATES))) break;
            if (CALL("fmi3GetContinuousStateDerivatives", MAY_DISCARD | silent(s),
                     fmi3GetContinuousStateDerivatives(s->c, dx, N_STATES))) break;
            for (j = 0; j < N_STATES; j++) x[j] += h * dx[j];
            t += h;
            if (CALL("fmi3SetTime", silent(s), fmi3SetTime(s->c, t))) break;
            if (CALL("fmi3SetContinuousStates", silent(s), fmi3SetContinuousStates(s->c, x, N_STATES))) break;
            (void)CALL("fmi3CompletedIntegratorStep", MAY_DISCARD | silent(s),
                       fmi3CompletedIntegratorStep(s->c, fmi3True, &a, &b));
        }
    }
}

/* the state slot an operation works on, and a pointer to pass (to a slot, or NULL) */
static StateSlot *state_slot(Rd *r) { return &ST[u8(r) % NSTATES]; }

/* a state argument: a live state, NULL, or (for set/serialize) whatever the slot holds */
static void *state_arg(Rd *r) {
    StateSlot *st = state_slot(r);
    return st->p;
}

/* a copy of the last serialized state, maybe corrupted, with a size that may be wrong */
static uint8_t *corrupted_blob(Rd *r, size_t *n) {
    const uint8_t how = u8(r);
    uint8_t *b;
    size_t i, len;
    if ((how & 3) == 3 || !g_blob) { /* from the input itself */
        len = (size_t)u8(r) * 4u + u8(r);
        if (!g_blob || (how & 4)) {
            b = (uint8_t *)xmalloc(len);
            for (i = 0; i < len; i++) b[i] = u8(r);
            *n = len;
            return b;
        }
    }
    len = g_blob_size;
    if (how & 0x10) len = count(r, g_blob_size);
    b = (uint8_t *)xmalloc(len);
    for (i = 0; i < len; i++) b[i] = i < g_blob_size ? g_blob[i] : u8(r);
    for (i = 0; i < (size_t)((how >> 5) & 7) && len; i++) { /* flip some bytes */
        const size_t at = ((size_t)u8(r) << 8 | u8(r)) % len;
        b[at] ^= (uint8_t)(u8(r) | 1);
    }
    *n = len;
    return b;
}

static void keep_blob(const uint8_t *b, size_t n) {
    free(g_blob);
    g_blob = (uint8_t *)xmalloc(n);
    memcpy(g_blob, b, n);
    g_blob_size = n;
}

/* --- FMI 2 ----------------------------------------------------------------------------------- */
enum {
    F2_VERSION, F2_DEBUG, F2_INSTANTIATE, F2_FREE, F2_SETUP, F2_ENTER_INIT, F2_EXIT_INIT, F2_TERMINATE, F2_RESET,
    F2_GET_REAL, F2_GET_INT, F2_GET_BOOL, F2_GET_STRING, F2_SET_REAL, F2_SET_INT, F2_SET_BOOL, F2_SET_STRING,
    F2_GET_STATE, F2_SET_STATE, F2_FREE_STATE, F2_STATE_SIZE, F2_SERIALIZE, F2_DESERIALIZE, F2_DIR_DER,
    F2_ENTER_EVENT, F2_NEW_DISCRETE, F2_ENTER_CT, F2_COMPLETED, F2_SET_TIME, F2_SET_X, F2_GET_DX, F2_GET_EI,
    F2_GET_X, F2_GET_NOMINALS, F2_SET_IN_DER, F2_GET_OUT_DER, F2_DO_STEP, F2_CANCEL, F2_GET_STATUS,
    F2_GET_REAL_STATUS, F2_GET_INT_STATUS, F2_GET_BOOL_STATUS, F2_GET_STRING_STATUS,
    F2_C_INIT, F2_C_STEPS, F2_C_ROUND_TRIP, F2_C_ME, F2_C_STEPS2, F2_C_INIT2, F2_N
};

static void fmi2_op(Rd *r, Slot *s, int k, int f) {
    fmi2Component c = s->c;
    const int q = silent(s);
    switch (f) {
    case F2_VERSION:
        begin("fmi2GetVersion");
        if (strcmp(fmi2GetVersion(), "2.0") != 0 || strcmp(fmi2GetTypesPlatform(), "default") != 0)
            finding("wrong version or types platform");
        end(0, 0);
        break;
    case F2_DEBUG: {
        static const char *cats[] = {"logStatusError", "logStatusWarning", "logAll", "nonsense", ""};
        const uint8_t how = u8(r);
        const size_t n = (size_t)((how >> 1) % 6);
        if (CALL("fmi2SetDebugLogging", q, fmi2SetDebugLogging(c, how & 1, n, (how & 0x80) ? NULL : cats)) == 0) debug_logging_set(s, how & 1, n, cats);
        break;
    }
    case F2_INSTANTIATE: instantiate(r, k, 2); break;
    case F2_FREE: free_slot(k); break;
    case F2_SETUP: {
        const uint8_t how = u8(r);
        const double tol = dbl(r), t0 = dbl(r), t1 = dbl(r);
        (void)CALL("fmi2SetupExperiment", q, fmi2SetupExperiment(c, how & 1, tol, t0, (how >> 1) & 1, t1));
        break;
    }
    case F2_ENTER_INIT: (void)CALL("fmi2EnterInitializationMode", q, fmi2EnterInitializationMode(c)); break;
    case F2_EXIT_INIT: (void)CALL("fmi2ExitInitializationMode", q, fmi2ExitInitializationMode(c)); break;
    case F2_TERMINATE: (void)CALL("fmi2Terminate", q, fmi2Terminate(c)); break;
    case F2_RESET: (void)CALL("fmi2Reset", q, fmi2Reset(c)); break;
    case F2_GET_REAL: case F2_SET_REAL: case F2_GET_BOOL: case F2_SET_BOOL:
    case F2_GET_INT: case F2_SET_INT: case F2_GET_STRING: case F2_SET_STRING: {
        const int is_bool = f == F2_GET_BOOL || f == F2_SET_BOOL;
        const size_t n = count(r, 1 + (u8(r) % 3));
        uint32_t *vr = vr_array(r, n, is_bool);
        void *v;
        if (f == F2_GET_REAL || f == F2_SET_REAL) {
            v = values_array(r, n, sizeof(fmi2Real), f == F2_SET_REAL, 0, 1);
            if (f == F2_GET_REAL) (void)CALL("fmi2GetReal", q, fmi2GetReal(c, vr, n, (fmi2Real *)v));
            else (void)CALL("fmi2SetReal", q, fmi2SetReal(c, vr, n, (const fmi2Real *)v));
        } else if (is_bool || f == F2_GET_INT || f == F2_SET_INT) {
            v = values_array(r, n, sizeof(fmi2Integer), 0, f == F2_SET_BOOL || f == F2_SET_INT, 1);
            if (f == F2_GET_BOOL) (void)CALL("fmi2GetBoolean", q, fmi2GetBoolean(c, vr, n, (fmi2Boolean *)v));
            else if (f == F2_SET_BOOL) (void)CALL("fmi2SetBoolean", q, fmi2SetBoolean(c, vr, n, (const fmi2Boolean *)v));
            else if (f == F2_GET_INT) (void)CALL("fmi2GetInteger", q, fmi2GetInteger(c, vr, n, (fmi2Integer *)v));
            else (void)CALL("fmi2SetInteger", q, fmi2SetInteger(c, vr, n, (const fmi2Integer *)v));
        } else {
            size_t i;
            v = values_array(r, n, sizeof(fmi2String), 0, 0, 1);
            if (v) for (i = 0; i < n; i++) ((fmi2String *)v)[i] = "s";
            if (f == F2_GET_STRING) (void)CALL("fmi2GetString", q, fmi2GetString(c, vr, n, (fmi2String *)v));
            else (void)CALL("fmi2SetString", q, fmi2SetString(c, vr, n, (const fmi2String *)v));
        }
        free(vr);
        free(v);
        break;
    }
    case F2_GET_STATE: {
        StateSlot *st = state_slot(r);
        const uint8_t how = u8(r);
        if (how & 1) { (void)CALL("fmi2GetFMUstate", q, fmi2GetFMUstate(c, NULL)); break; }
        if (!st->p) st->owner = k;
        (void)CALL("fmi2GetFMUstate", q, fmi2GetFMUstate(c, &st->p)); /* overwrites a state in place */
        break;
    }
    case F2_SET_STATE: (void)CALL("fmi2SetFMUstate", q, fmi2SetFMUstate(c, state_arg(r))); break;
    case F2_FREE_STATE: {
        StateSlot *st = state_slot(r);
        if (u8(r) & 1) { (void)CALL("fmi2FreeFMUstate", q, fmi2FreeFMUstate(c, NULL)); break; }
        (void)CALL("fmi2FreeFMUstate", q, fmi2FreeFMUstate(c, &st->p));
        break;
    }
    case F2_STATE_SIZE: {
        size_t n = 0;
        void *p = state_arg(r);
        (void)CALL("fmi2SerializedFMUstateSize", q, fmi2SerializedFMUstateSize(c, p, (u8(r) & 1) ? NULL : &n));
        break;
    }
    case F2_SERIALIZE: {
        void *p = state_arg(r);
        size_t size = 0;
        uint8_t *buf;
        if (c && p) (void)CALL("fmi2SerializedFMUstateSize", q, fmi2SerializedFMUstateSize(c, p, &size));
        size = count(r, size);
        buf = (uint8_t *)xmalloc(size);
        if (CALL("fmi2SerializeFMUstate", q, fmi2SerializeFMUstate(c, p, (fmi2Byte *)buf, size)) == 0)
            keep_blob(buf, size);
        free(buf);
        break;
    }
    case F2_DESERIALIZE: {
        size_t n;
        uint8_t *b = corrupted_blob(r, &n);
        StateSlot *st = state_slot(r);
        if (!st->p) st->owner = k;
        (void)CALL("fmi2DeSerializeFMUstate", q, fmi2DeSerializeFMUstate(c, (const fmi2Byte *)b, n, &st->p));
        free(b);
        break;
    }
    case F2_DIR_DER: {
        const fmi2ValueReference u[1] = {vref(r)}, kn[1] = {vref(r)};
        const fmi2Real dv[1] = {dbl(r)};
        fmi2Real out[1];
        (void)CALL("fmi2GetDirectionalDerivative", q, fmi2GetDirectionalDerivative(c, u, 1, kn, 1, dv, out));
        break;
    }
    case F2_ENTER_EVENT: (void)CALL("fmi2EnterEventMode", q, fmi2EnterEventMode(c)); break;
    case F2_NEW_DISCRETE: {
        fmi2EventInfo info;
        (void)CALL("fmi2NewDiscreteStates", MAY_DISCARD | q, fmi2NewDiscreteStates(c, (u8(r) & 7) == 7 ? NULL : &info));
        break;
    }
    case F2_ENTER_CT: (void)CALL("fmi2EnterContinuousTimeMode", q, fmi2EnterContinuousTimeMode(c)); break;
    case F2_COMPLETED: {
        fmi2Boolean a = 0, b = 0;
        const uint8_t how = u8(r);
        (void)CALL("fmi2CompletedIntegratorStep", MAY_DISCARD | q,
                   fmi2CompletedIntegratorStep(c, how & 1, (how & 2) ? NULL : &a, (how & 4) ? NULL : &b));
        break;
    }
    case F2_SET_TIME: (void)CALL("fmi2SetTime", q, fmi2SetTime(c, dbl(r))); break;
    case F2_SET_X: case F2_GET_DX: case F2_GET_X: case F2_GET_NOMINALS: case F2_GET_EI: {
        const size_t n = count(r, f == F2_GET_EI ? 0 : N_STATES);
        double *x = (double *)values_array(r, n, sizeof(double), f == F2_SET_X, 0, 1);
        if (f == F2_SET_X) (void)CALL("fmi2SetContinuousStates", q, fmi2SetContinuousStates(c, x, n));
        else if (f == F2_GET_DX) (void)CALL("fmi2GetDerivatives", MAY_DISCARD | q, fmi2GetDerivatives(c, x, n));
        else if (f == F2_GET_X) (void)CALL("fmi2GetContinuousStates", MAY_DISCARD | q, fmi2GetContinuousStates(c, x, n));
        else if (f == F2_GET_EI) (void)CALL("fmi2GetEventIndicators", MAY_DISCARD | q, fmi2GetEventIndicators(c, x, n));
        else (void)CALL("fmi2GetNominalsOfContinuousStates", q, fmi2GetNominalsOfContinuousStates(c, x, n));
        free(x);
        break;
    }
    case F2_SET_IN_DER: case F2_GET_OUT_DER: {
        const size_t n = count(r, 1) % 4;
        fmi2ValueReference vr[4];
        int i;
        for (i = 0; i < 4; i++) vr[i] = vref(r);
        fmi2Integer order[4] = {1, 2, 0, -1};
        fmi2Real v[4] = {1.0, 2.0, 3.0, 4.0};
        if (f == F2_SET_IN_DER) (void)CALL("fmi2SetRealInputDerivatives", q, fmi2SetRealInputDerivatives(c, vr, n, order, v));
        else (void)CALL("fmi2GetRealOutputDerivatives", q, fmi2GetRealOutputDerivatives(c, vr, n, order, v));
        break;
    }
    case F2_DO_STEP: {
        const uint8_t how = u8(r);
        const double t = (how & 3) == 3 ? dbl(r) : fmu_time(s);
        (void)CALL("fmi2DoStep", MAY_DISCARD | q, fmi2DoStep(c, t, dbl(r), how & 4));
        break;
    }
    case F2_CANCEL: (void)CALL("fmi2CancelStep", q, fmi2CancelStep(c)); break;
    case F2_GET_STATUS: case F2_GET_REAL_STATUS: case F2_GET_INT_STATUS: case F2_GET_BOOL_STATUS:
    case F2_GET_STRING_STATUS: {
        const uint8_t how = u8(r);
        const fmi2StatusKind kind = (fmi2StatusKind)(how % 5);
        const int nul = (how & 0x80) != 0;
        fmi2Status st = fmi2OK;
        fmi2Real rv = 0.0;
        fmi2Integer iv = 0;
        fmi2Boolean bv = 0;
        fmi2String sv = NULL;
        if (f == F2_GET_STATUS) (void)CALL("fmi2GetStatus", MAY_DISCARD | q, fmi2GetStatus(c, kind, nul ? NULL : &st));
        else if (f == F2_GET_REAL_STATUS) (void)CALL("fmi2GetRealStatus", MAY_DISCARD | q, fmi2GetRealStatus(c, kind, nul ? NULL : &rv));
        else if (f == F2_GET_INT_STATUS) (void)CALL("fmi2GetIntegerStatus", MAY_DISCARD | q, fmi2GetIntegerStatus(c, kind, nul ? NULL : &iv));
        else if (f == F2_GET_BOOL_STATUS) (void)CALL("fmi2GetBooleanStatus", MAY_DISCARD | q, fmi2GetBooleanStatus(c, kind, nul ? NULL : &bv));
        else (void)CALL("fmi2GetStringStatus", MAY_DISCARD | q, fmi2GetStringStatus(c, kind, nul ? NULL : &sv));
        break;
    }
    case F2_C_INIT: case F2_C_INIT2: if (c) init_sequence(r, s); break;
    case F2_C_STEPS: case F2_C_STEPS2: if (c) step_run(r, s); break;
    case F2_C_ROUND_TRIP: if (c) round_trip(r, s); break;
    case F2_C_ME: if (c) me_run(r, s); break;
    default: break;
    }
}

/* --- FMI 3 ----------------------------------------------------------------------------------- */
enum {
    F3_VERSION, F3_DEBUG, F3_INSTANTIATE, F3_FREE, F3_ENTER_INIT, F3_EXIT_INIT, F3_ENTER_EVENT, F3_TERMINATE,
    F3_RESET, F3_GET_F64, F3_SET_F64, F3_GET_BOOL, F3_SET_BOOL, F3_GET_OTHER, F3_SET_OTHER, F3_GET_STRING,
    F3_SET_STRING, F3_GET_BINARY, F3_SET_BINARY, F3_GET_CLOCK, F3_SET_CLOCK, F3_N_DEPS, F3_DEPS, F3_GET_STATE,
    F3_SET_STATE, F3_FREE_STATE, F3_STATE_SIZE, F3_SERIALIZE, F3_DESERIALIZE, F3_DIR_DER, F3_ADJ_DER,
    F3_ENTER_CONFIG, F3_EXIT_CONFIG, F3_CLOCKS, F3_EVALUATE, F3_UPDATE, F3_ENTER_CT, F3_COMPLETED, F3_SET_TIME,
    F3_SET_X, F3_GET_DX, F3_GET_EI, F3_GET_X, F3_GET_NOMINALS, F3_N_EI, F3_N_X, F3_ENTER_STEP, F3_GET_OUT_DER,
    F3_DO_STEP, F3_ACTIVATE, F3_C_INIT, F3_C_STEPS, F3_C_ROUND_TRIP, F3_C_ME, F3_C_STEPS2, F3_C_INIT2, F3_N
};

static void fmi3_other_types(Rd *r, fmi3Instance c, int q, int set) {
    const uint8_t which = u8(r) % 9;
    const size_t n = count(r, 1) % 8, nv = (u8(r) & 1) ? n : count(r, n) % 8;
    fmi3ValueReference vr[8];
    uint64_t buf[8];
    size_t i;
    for (i = 0; i < 8; i++) vr[i] = vref(r);
    memset(buf, 0, sizeof buf);
#define GS(T, Name)                                                                                          \
    if (set) (void)CALL("fmi3Set" #Name, q, fmi3Set##Name(c, vr, n, (const T *)buf, nv));                  \
    else (void)CALL("fmi3Get" #Name, q, fmi3Get##Name(c, vr, n, (T *)buf, nv));                            \
    break;
    switch (which) {
    case 0: GS(fmi3Float32, Float32)
    case 1: GS(fmi3Int8, Int8)
    case 2: GS(fmi3UInt8, UInt8)
    case 3: GS(fmi3Int16, Int16)
    case 4: GS(fmi3UInt16, UInt16)
    case 5: GS(fmi3Int32, Int32)
    case 6: GS(fmi3UInt32, UInt32)
    case 7: GS(fmi3Int64, Int64)
    default: GS(fmi3UInt64, UInt64)
    }
#undef GS
}

static void fmi3_clocks(Rd *r, fmi3Instance c, int q) {
    fmi3ValueReference vr[2];
        vrs2(r, vr);
    fmi3Float64 d[2] = {1.0, 2.0};
    fmi3UInt64 u[2] = {1, 2}, w[2] = {3, 4};
    fmi3IntervalQualifier qual[2];
    const size_t n = u8(r) % 3;
    switch (u8(r) % 8) {
    case 0: (void)CALL("fmi3GetIntervalDecimal", q, fmi3GetIntervalDecimal(c, vr, n, d, qual)); break;
    case 1: (void)CALL("fmi3GetIntervalFraction", q, fmi3GetIntervalFraction(c, vr, n, u, w, qual)); break;
    case 2: (void)CALL("fmi3GetShiftDecimal", q, fmi3GetShiftDecimal(c, vr, n, d)); break;
    case 3: (void)CALL("fmi3GetShiftFraction", q, fmi3GetShiftFraction(c, vr, n, u, w)); break;
    case 4: (void)CALL("fmi3SetIntervalDecimal", q, fmi3SetIntervalDecimal(c, vr, n, d)); break;
    case 5: (void)CALL("fmi3SetIntervalFraction", q, fmi3SetIntervalFraction(c, vr, n, u, w)); break;
    case 6: (void)CALL("fmi3SetShiftDecimal", q, fmi3SetShiftDecimal(c, vr, n, d)); break;
    default: (void)CALL("fmi3SetShiftFraction", q, fmi3SetShiftFraction(c, vr, n, u, w)); break;
    }
}

static void fmi3_op(Rd *r, Slot *s, int k, int f) {
    fmi3Instance c = s->c;
    const int q = silent(s);
    switch (f) {
    case F3_VERSION:
        begin("fmi3GetVersion");
        if (strcmp(fmi3GetVersion(), "3.0") != 0) finding("wrong version");
        end(0, 0);
        break;
    case F3_DEBUG: {
        static const char *cats[] = {"logStatusError", "logStatusWarning", "logAll", "nonsense", ""};
        const uint8_t how = u8(r);
        const size_t n = (size_t)((how >> 1) % 6);
        if (CALL("fmi3SetDebugLogging", q, fmi3SetDebugLogging(c, how & 1, n, (how & 0x80) ? NULL : cats)) == 0) debug_logging_set(s, how & 1, n, cats);
        break;
    }
    case F3_INSTANTIATE: instantiate(r, k, 3); break;
    case F3_FREE: free_slot(k); break;
    case F3_ENTER_INIT: {
        const uint8_t how = u8(r);
        const double tol = dbl(r), t0 = dbl(r), t1 = dbl(r);
        (void)CALL("fmi3EnterInitializationMode", q, fmi3EnterInitializationMode(c, how & 1, tol, t0, (how >> 1) & 1, t1));
        break;
    }
    case F3_EXIT_INIT: (void)CALL("fmi3ExitInitializationMode", q, fmi3ExitInitializationMode(c)); break;
    case F3_ENTER_EVENT: (void)CALL("fmi3EnterEventMode", q, fmi3EnterEventMode(c)); break;
    case F3_TERMINATE: (void)CALL("fmi3Terminate", q, fmi3Terminate(c)); break;
    case F3_RESET: (void)CALL("fmi3Reset", q, fmi3Reset(c)); break;
    case F3_GET_F64: case F3_SET_F64: case F3_GET_BOOL: case F3_SET_BOOL: {
        const int is_bool = f == F3_GET_BOOL || f == F3_SET_BOOL;
        const size_t n = count(r, 1 + (u8(r) % 3));
        const size_t nv = (u8(r) & 7) ? n : count(r, n);
        uint32_t *vr = vr_array(r, n, is_bool);
        void *v;
        if (!is_bool) {
            v = values_array(r, nv, sizeof(fmi3Float64), f == F3_SET_F64, 0, 1);
            if (f == F3_GET_F64) (void)CALL("fmi3GetFloat64", q, fmi3GetFloat64(c, vr, n, (fmi3Float64 *)v, nv));
            else (void)CALL("fmi3SetFloat64", q, fmi3SetFloat64(c, vr, n, (const fmi3Float64 *)v, nv));
        } else {
            v = values_array(r, nv, sizeof(fmi3Boolean), 0, f == F3_SET_BOOL, 1);
            if (v) { size_t i; for (i = 0; i < nv; i++) ((uint8_t *)v)[i] &= 1; } /* C99 bool: 0 or 1 only */
            if (f == F3_GET_BOOL) (void)CALL("fmi3GetBoolean", q, fmi3GetBoolean(c, vr, n, (fmi3Boolean *)v, nv));
            else (void)CALL("fmi3SetBoolean", q, fmi3SetBoolean(c, vr, n, (const fmi3Boolean *)v, nv));
        }
        free(vr);
        free(v);
        break;
    }
    case F3_GET_OTHER: fmi3_other_types(r, c, q, 0); break;
    case F3_SET_OTHER: fmi3_other_types(r, c, q, 1); break;
    case F3_GET_STRING: case F3_SET_STRING: {
        fmi3ValueReference vr[2];
        vrs2(r, vr);
        fmi3String v[2] = {"a", "b"};
        const size_t n = u8(r) % 3;
        if (f == F3_GET_STRING) (void)CALL("fmi3GetString", q, fmi3GetString(c, vr, n, v, n));
        else (void)CALL("fmi3SetString", q, fmi3SetString(c, vr, n, v, n));
        break;
    }
    case F3_GET_BINARY: case F3_SET_BINARY: {
        fmi3ValueReference vr[2];
        vrs2(r, vr);
        size_t sizes[2] = {1, 1};
        static const fmi3Byte byte = 0;
        fmi3Binary v[2] = {&byte, &byte};
        const size_t n = u8(r) % 3;
        if (f == F3_GET_BINARY) (void)CALL("fmi3GetBinary", q, fmi3GetBinary(c, vr, n, sizes, v, n));
        else (void)CALL("fmi3SetBinary", q, fmi3SetBinary(c, vr, n, sizes, v, n));
        break;
    }
    case F3_GET_CLOCK: case F3_SET_CLOCK: {
        fmi3ValueReference vr[2];
        vrs2(r, vr);
        fmi3Clock v[2] = {0, 1};
        const size_t n = u8(r) % 3;
        if (f == F3_GET_CLOCK) (void)CALL("fmi3GetClock", q, fmi3GetClock(c, vr, n, v));
        else (void)CALL("fmi3SetClock", q, fmi3SetClock(c, vr, n, v));
        break;
    }
    case F3_N_DEPS: {
        size_t n = 0;
        (void)CALL("fmi3GetNumberOfVariableDependencies", q, fmi3GetNumberOfVariableDependencies(c, vref(r), &n));
        break;
    }
    case F3_DEPS: {
        size_t e1[2], e2[2];
        fmi3ValueReference ind[2];
        fmi3DependencyKind kinds[2];
        const fmi3ValueReference dep = vref(r);
        const size_t n = u8(r) % 3;
        (void)CALL("fmi3GetVariableDependencies", q, fmi3GetVariableDependencies(c, dep, e1, ind, e2, kinds, n));
        break;
    }
    case F3_GET_STATE: {
        StateSlot *st = state_slot(r);
        if (u8(r) & 1) { (void)CALL("fmi3GetFMUState", q, fmi3GetFMUState(c, NULL)); break; }
        if (!st->p) st->owner = k;
        (void)CALL("fmi3GetFMUState", q, fmi3GetFMUState(c, &st->p));
        break;
    }
    case F3_SET_STATE: (void)CALL("fmi3SetFMUState", q, fmi3SetFMUState(c, state_arg(r))); break;
    case F3_FREE_STATE: {
        StateSlot *st = state_slot(r);
        if (u8(r) & 1) { (void)CALL("fmi3FreeFMUState", q, fmi3FreeFMUState(c, NULL)); break; }
        (void)CALL("fmi3FreeFMUState", q, fmi3FreeFMUState(c, &st->p));
        break;
    }
    case F3_STATE_SIZE: {
        size_t n = 0;
        void *p = state_arg(r);
        (void)CALL("fmi3SerializedFMUStateSize", q, fmi3SerializedFMUStateSize(c, p, (u8(r) & 1) ? NULL : &n));
        break;
    }
    case F3_SERIALIZE: {
        void *p = state_arg(r);
        size_t size = 0;
        uint8_t *buf;
        if (c && p) (void)CALL("fmi3SerializedFMUStateSize", q, fmi3SerializedFMUStateSize(c, p, &size));
        size = count(r, size);
        buf = (uint8_t *)xmalloc(size);
        if (CALL("fmi3SerializeFMUState", q, fmi3SerializeFMUState(c, p, buf, size)) == 0) keep_blob(buf, size);
        free(buf);
        break;
    }
    case F3_DESERIALIZE: {
        size_t n;
        uint8_t *b = corrupted_blob(r, &n);
        StateSlot *st = state_slot(r);
        if (!st->p) st->owner = k;
        (void)CALL("fmi3DeserializeFMUState", q, fmi3DeserializeFMUState(c, b, n, &st->p));
        free(b);
        break;
    }
    case F3_DIR_DER: case F3_ADJ_DER: {
        const fmi3ValueReference u[1] = {vref(r)}, kn[1] = {vref(r)};
        const fmi3Float64 seed[1] = {dbl(r)};
        fmi3Float64 out[1];
        if (f == F3_DIR_DER) (void)CALL("fmi3GetDirectionalDerivative", q, fmi3GetDirectionalDerivative(c, u, 1, kn, 1, seed, 1, out, 1));
        else (void)CALL("fmi3GetAdjointDerivative", q, fmi3GetAdjointDerivative(c, u, 1, kn, 1, seed, 1, out, 1));
        break;
    }
    case F3_ENTER_CONFIG: (void)CALL("fmi3EnterConfigurationMode", q, fmi3EnterConfigurationMode(c)); break;
    case F3_EXIT_CONFIG: (void)CALL("fmi3ExitConfigurationMode", q, fmi3ExitConfigurationMode(c)); break;
    case F3_CLOCKS: fmi3_clocks(r, c, q); break;
    case F3_EVALUATE: (void)CALL("fmi3EvaluateDiscreteStates", MAY_DISCARD | q, fmi3EvaluateDiscreteStates(c)); break;
    case F3_UPDATE: {
        fmi3Boolean a, b, d, e, g;
        fmi3Float64 next;
        const uint8_t how = u8(r);
        (void)CALL("fmi3UpdateDiscreteStates", MAY_DISCARD | q,
                   fmi3UpdateDiscreteStates(c, (how & 1) ? NULL : &a, (how & 2) ? NULL : &b, (how & 4) ? NULL : &d,
                                            (how & 8) ? NULL : &e, (how & 16) ? NULL : &g, (how & 32) ? NULL : &next));
        break;
    }
    case F3_ENTER_CT: (void)CALL("fmi3EnterContinuousTimeMode", q, fmi3EnterContinuousTimeMode(c)); break;
    case F3_COMPLETED: {
        fmi3Boolean a = 0, b = 0;
        const uint8_t how = u8(r);
        (void)CALL("fmi3CompletedIntegratorStep", MAY_DISCARD | q,
                   fmi3CompletedIntegratorStep(c, how & 1, (how & 2) ? NULL : &a, (how & 4) ? NULL : &b));
        break;
    }
    case F3_SET_TIME: (void)CALL("fmi3SetTime", q, fmi3SetTime(c, dbl(r))); break;
    case F3_SET_X: case F3_GET_DX: case F3_GET_X: case F3_GET_NOMINALS: case F3_GET_EI: {
        const size_t n = count(r, f == F3_GET_EI ? 0 : N_STATES);
        double *x = (double *)values_array(r, n, sizeof(double), f == F3_SET_X, 0, 1);
        if (f == F3_SET_X) (void)CALL("fmi3SetContinuousStates", q, fmi3SetContinuousStates(c, x, n));
        else if (f == F3_GET_DX) (void)CALL("fmi3GetContinuousStateDerivatives", MAY_DISCARD | q, fmi3GetContinuousStateDerivatives(c, x, n));
        else if (f == F3_GET_X) (void)CALL("fmi3GetContinuousStates", MAY_DISCARD | q, fmi3GetContinuousStates(c, x, n));
        else if (f == F3_GET_EI) (void)CALL("fmi3GetEventIndicators", MAY_DISCARD | q, fmi3GetEventIndicators(c, x, n));
        else (void)CALL("fmi3GetNominalsOfContinuousStates", q, fmi3GetNominalsOfContinuousStates(c, x, n));
        free(x);
        break;
    }
    case F3_N_EI: case F3_N_X: {
        size_t n = 0;
        size_t *p = (u8(r) & 7) == 7 ? NULL : &n;
        if (f == F3_N_EI) (void)CALL("fmi3GetNumberOfEventIndicators", q, fmi3GetNumberOfEventIndicators(c, p));
        else {
            if (CALL("fmi3GetNumberOfContinuousStates", q, fmi3GetNumberOfContinuousStates(c, p)) == 0 && p &&
                n != (size_t)N_STATES)
                finding("reports %zu continuous states, the model has %d", n, N_STATES);
        }
        break;
    }
    case F3_ENTER_STEP: (void)CALL("fmi3EnterStepMode", q, fmi3EnterStepMode(c)); break;
    case F3_GET_OUT_DER: {
        fmi3ValueReference vr[2];
        vrs2(r, vr);
        fmi3Int32 orders[2] = {1, 2};
        fmi3Float64 v[2];
        const size_t n = u8(r) % 3;
        (void)CALL("fmi3GetOutputDerivatives", q, fmi3GetOutputDerivatives(c, vr, n, orders, v, n));
        break;
    }
    case F3_DO_STEP: {
        const uint8_t how = u8(r);
        const double t = (how & 3) == 3 ? dbl(r) : fmu_time(s);
        const double h = dbl(r);
        fmi3Boolean ev = 0, term = 0, early = 0;
        double last = 0.0;
        const int nul = (how & 0xF0) == 0xF0;
        (void)CALL("fmi3DoStep", MAY_DISCARD | q,
                   fmi3DoStep(c, t, h, how & 4, nul ? NULL : &ev, nul ? NULL : &term, nul ? NULL : &early,
                              nul ? NULL : &last));
        break;
    }
    case F3_ACTIVATE: {
        const fmi3ValueReference clock = vref(r);
        const double t = dbl(r);
        (void)CALL("fmi3ActivateModelPartition", q, fmi3ActivateModelPartition(c, clock, t));
        break;
    }
    case F3_C_INIT: case F3_C_INIT2: if (c) init_sequence(r, s); break;
    case F3_C_STEPS: case F3_C_STEPS2: if (c) step_run(r, s); break;
    case F3_C_ROUND_TRIP: if (c) round_trip(r, s); break;
    case F3_C_ME: if (c) me_run(r, s); break;
    default: break;
    }
}

/* --- the entry point ------------------------------------------------------------------------- */
#define MAX_OPS 256

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    static int installed;
    struct itimerval watchdog;
    Rd r;
    int ops, k, j;
    if (!installed) {
        struct sigaction sa;
        memset(&sa, 0, sizeof sa);
        sa.sa_handler = on_watchdog;
        sigaction(SIGPROF, &sa, NULL);
        g_verbose = getenv("TWIST_FUZZ_VERBOSE") != NULL;
        installed = 1;
    }
    memset(&watchdog, 0, sizeof watchdog);
    watchdog.it_value.tv_sec = INPUT_WATCHDOG_S;
    setitimer(ITIMER_PROF, &watchdog, NULL);

    r.p = data;
    r.n = size;
    for (ops = 0; r.n > 0 && ops < MAX_OPS; ops++) {
        const uint8_t sb = u8(&r), fb = u8(&r);
        Slot *s;
        k = sb % NSLOTS;
        s = &S[k];
        if (!s->c && !(sb & 8)) {
            instantiate(&r, k, (sb & 4) ? 3 : 2);
            continue;
        }
        if (!s->c) { /* call with a NULL instance */
            s->version = (sb & 4) ? 3 : 2;
            s->has_logger = 0;
        }
        if (s->version == 2) fmi2_op(&r, s, k, fb % F2_N);
        else fmi3_op(&r, s, k, fb % F3_N);
    }

    /* free whatever is left: states with a live instance of theirs, then the instances */
    for (j = 0; j < NSTATES; j++) {
        if (ST[j].p && !S[ST[j].owner].c) { /* its owner is gone: any live instance frees it, else plain free */
            for (k = 0; k < NSLOTS && !S[k].c; k++) {}
            if (k < NSLOTS) ST[j].owner = k;
            else { free(ST[j].p); ST[j].p = NULL; }
        }
    }
    for (k = 0; k < NSLOTS; k++) free_slot(k);
    for (j = 0; j < NSTATES; j++) ST[j].p = NULL;
    free(g_blob);
    g_blob = NULL;
    g_blob_size = 0;
    memset(&watchdog, 0, sizeof watchdog);
    setitimer(ITIMER_PROF, &watchdog, NULL);
    g_call = "(none)";
    return 0;
}
