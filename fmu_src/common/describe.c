/* Not part of any FMU: twist_fmi/build.py compiles this file against a model's
 * config.h into a small program and runs it. It prints the model's identity,
 * the log categories, the error policy and the variable table as JSON, from
 * which build.py writes both modelDescription.xml files: the XML comes from the
 * same MODEL_VARIABLES declaration as the C code. */
#include <math.h>
#include <stdio.h>

#include "fmu.h"

static void json_string(const char *s) {
    putchar('"');
    for (; *s; s++) {
        const unsigned char c = (unsigned char)*s;
        if (c == '"' || c == '\\') printf("\\%c", c);
        else if (c < 0x20) printf("\\u%04x", c);
        else putchar(c);
    }
    putchar('"');
}

static void json_number(double x) { /* a bound of +-INF: null */
    if (isfinite(x)) printf("%.17g", x);
    else printf("null");
}

#define TWIST_STR_(x) #x
#define TWIST_STR(x) TWIST_STR_(x)

static const char *const STRICT[] = {"", "min", "max", "min max"};

int main(void) {
    const char *sep = "";
    printf("{\"name\": ");
    json_string(MODEL_NAME);
    printf(", \"identifier\": ");
    json_string(TWIST_STR(MODEL_IDENTIFIER));
    printf(", \"description\": ");
    json_string(MODEL_DESCRIPTION);
    printf(", \"error_policy\": ");
    json_string(ERROR_POLICY);
    printf(", \"has_me\": %s, \"n_states\": %d, \"stop_time\": ", MODEL_HAS_ME ? "true" : "false", N_STATES);
    json_number(DEFAULT_STOP_TIME);
    printf(", \"step_size\": ");
    json_number(DEFAULT_STEP_SIZE);
    printf(",\n \"log_categories\": [");
#define TWIST_LOG_JSON(name, desc)                                                                               \
    printf("%s\n  {\"name\": ", sep); json_string(#name); printf(", \"description\": "); json_string(desc); \
    printf("}"); sep = ",";
    LOG_CATEGORIES(TWIST_LOG_JSON)
#undef TWIST_LOG_JSON
    printf("],\n \"variables\": [");
    sep = "";
#define TWIST_ROW_JSON(id, type, caus, var, start, unit, min, max, strict, deps, der, desc)                      \
    printf("%s\n  {\"id\": \"%s\", \"type\": \"%s\", \"causality\": \"%s\", \"variability\": \"%s\", \"start\": ", \
           sep, #id, #type, #caus, #var);                                                                        \
    json_number((double)(start)); printf(", \"unit\": "); json_string(unit);                                    \
    printf(", \"min\": "); json_number((double)(min)); printf(", \"max\": "); json_number((double)(max));       \
    printf(", \"strict\": \"%s\", \"deps\": ", STRICT[(strict) & 3]); json_string(deps);                      \
    printf(", \"derivative_of\": "); json_string(der); printf(", \"description\": "); json_string(desc);        \
    printf("}"); sep = ",";
    MODEL_VARIABLES(TWIST_ROW_JSON)
#undef TWIST_ROW_JSON
    printf("]}\n");
    return 0;
}
