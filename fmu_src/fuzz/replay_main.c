/* A main() for the fuzz driver where libFuzzer is not used (gcc in `make test`, the coverage build):
 *
 *   fuzz_replay [-seed S] [-runs N] [-max_len L] [PATH...]
 *
 * runs LLVMFuzzerTestOneInput on every file given (a directory: every file in it), then on N inputs
 * of 1..L bytes drawn from a xorshift64* generator seeded with S. A finding aborts (the driver prints
 * it, and the sanitizers print theirs); the exit status is 0 only when no input found anything.
 * With TWIST_FUZZ_SAVE=FILE each random input is written to FILE before it runs (for triage).
 */
#define _POSIX_C_SOURCE 200809L
#include <dirent.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static uint64_t rng_state;
static uint64_t rng(void) { /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ull;
}

static long run_file(const char *path) {
    FILE *f = fopen(path, "rb");
    uint8_t *buf;
    long n;
    if (!f) { fprintf(stderr, "fuzz_replay: cannot open %s\n", path); exit(2); }
    fseek(f, 0, SEEK_END);
    n = ftell(f);
    fseek(f, 0, SEEK_SET);
    buf = (uint8_t *)malloc(n > 0 ? (size_t)n : 1);
    if (!buf || (n > 0 && fread(buf, 1, (size_t)n, f) != (size_t)n)) { fprintf(stderr, "fuzz_replay: cannot read %s\n", path); exit(2); }
    fclose(f);
    if (getenv("TWIST_FUZZ_VERBOSE")) fprintf(stderr, "fuzz_replay: %s\n", path);
    LLVMFuzzerTestOneInput(buf, (size_t)n);
    free(buf);
    return 1;
}

static int cmp(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

static long run_path(const char *path) {
    struct stat st;
    DIR *d;
    struct dirent *e;
    char **names = NULL;
    size_t n = 0, cap = 0, i;
    long count = 0;
    if (stat(path, &st) != 0) { fprintf(stderr, "fuzz_replay: no such file or directory: %s\n", path); exit(2); }
    if (!S_ISDIR(st.st_mode)) return run_file(path);
    d = opendir(path);
    if (!d) { fprintf(stderr, "fuzz_replay: cannot list %s\n", path); exit(2); }
    while ((e = readdir(d)) != NULL) {
        char *full;
        if (e->d_name[0] == '.') continue;
        full = (char *)malloc(strlen(path) + strlen(e->d_name) + 2);
        if (!full) exit(2);
        sprintf(full, "%s/%s", path, e->d_name);
        if (stat(full, &st) != 0 || !S_ISREG(st.st_mode)) { free(full); continue; }
        if (n == cap) {
            cap = cap ? 2 * cap : 64;
            names = (char **)realloc(names, cap * sizeof *names);
            if (!names) exit(2);
        }
        names[n++] = full;
    }
    closedir(d);
    if (n) qsort(names, n, sizeof *names, cmp); /* the same order everywhere */
    for (i = 0; i < n; i++) {
        count += run_file(names[i]);
        free(names[i]);
    }
    free(names);
    return count;
}

int main(int argc, char **argv) {
    unsigned long long seed = 1, runs = 0, max_len = 256, r;
    const char *save = getenv("TWIST_FUZZ_SAVE");
    long files = 0;
    int i;
    uint8_t *buf;
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "-seed") == 0 && i + 1 < argc) seed = strtoull(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "-runs") == 0 && i + 1 < argc) runs = strtoull(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "-max_len") == 0 && i + 1 < argc) max_len = strtoull(argv[++i], NULL, 10);
        else files += run_path(argv[i]);
    }
    if (max_len == 0) max_len = 1;
    rng_state = seed ? seed : 1;
    buf = (uint8_t *)malloc(max_len);
    if (!buf) return 2;
    for (r = 0; r < runs; r++) {
        const size_t len = 1 + (size_t)(rng() % max_len);
        size_t j;
        for (j = 0; j < len; j++) buf[j] = (uint8_t)(rng() >> 56);
        if (save) { /* triage: the input about to run is in this file if it aborts */
            FILE *f = fopen(save, "wb");
            if (!f || fwrite(buf, 1, len, f) != len || fclose(f) != 0) { fprintf(stderr, "fuzz_replay: cannot write %s\n", save); return 2; }
        }
        LLVMFuzzerTestOneInput(buf, len);
    }
    free(buf);
    printf("fuzz_replay: %ld files and %llu random inputs (seed %llu): no finding\n", files, runs, seed);
    return 0;
}
