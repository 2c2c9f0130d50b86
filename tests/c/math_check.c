/* Applies fmu_src/common/twist_math.h's tw_sin or tw_expm1 to the doubles of a file, for
 * tests/test_math.py:  math_check sin|expm1 IN OUT  (IN, OUT: raw little-endian doubles). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "twist_math.h"

int main(int argc, char **argv) {
    FILE *in, *out;
    double x, y;
    int is_sin;
    if (argc != 4 || (strcmp(argv[1], "sin") != 0 && strcmp(argv[1], "expm1") != 0)) {
        fprintf(stderr, "usage: math_check sin|expm1 IN OUT\n");
        return 2;
    }
    is_sin = strcmp(argv[1], "sin") == 0;
    in = fopen(argv[2], "rb");
    out = fopen(argv[3], "wb");
    if (!in || !out) {
        fprintf(stderr, "math_check: cannot open the files\n");
        return 1;
    }
    while (fread(&x, sizeof x, 1, in) == 1) {
        y = is_sin ? tw_sin(x) : tw_expm1(x);
        if (fwrite(&y, sizeof y, 1, out) != 1) return 1;
    }
    fclose(in);
    return fclose(out) == 0 ? 0 : 1;
}
