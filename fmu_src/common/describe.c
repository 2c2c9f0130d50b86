/* Not compiled: twist_fmi/build.py runs this file through the C preprocessor
 * to read a model's identity and variable table from its config.h, so that
 * the modelDescription.xml files come from the same declaration as the C code. */
#include "config.h"

#define TWIST_ROW(id, type, caus, var, start, unit, deps, der, desc) \
    TWIST_VARIABLE id TWIST_SEP type TWIST_SEP caus TWIST_SEP var TWIST_SEP start TWIST_SEP unit TWIST_SEP deps TWIST_SEP der TWIST_SEP desc
MODEL_VARIABLES(TWIST_ROW)
TWIST_MODEL MODEL_NAME TWIST_SEP MODEL_IDENTIFIER TWIST_SEP MODEL_DESCRIPTION TWIST_SEP MODEL_HAS_ME TWIST_SEP N_STATES TWIST_SEP DEFAULT_STOP_TIME TWIST_SEP DEFAULT_STEP_SIZE
