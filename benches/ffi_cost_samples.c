/*
 * ffi_cost_samples.c: one callgrind dump per sample, for benches/ffi_cost.py's
 * per-sample cost (the worst sample of a read-out period, measured).
 *
 * Replays a recording (raw little-endian float64 u.bin, x.bin, theta.bin, as
 * crates/resotrack-ffi/examples/track.c) through the C ABI's tracker, float64 or
 * (--f32) float32. Samples FIRST .. FIRST+COUNT-1 are collected one at a time:
 * CALLGRIND_TOGGLE_COLLECT around the step call, CALLGRIND_DUMP_STATS after it,
 * so that each dump holds that sample's instructions alone; run it under
 * valgrind --tool=callgrind --collect-atstart=no. Prints "readout T" for every
 * collected sample that ended a read-out (RESOTRACK_STEP_READOUT).
 *
 * Usage: ffi_cost_samples PRESET u.bin x.bin theta.bin TS OMEGA_START AMPLITUDE RAMP_S FIRST COUNT [--f32]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <valgrind/callgrind.h>

#include "resotrack.h"

static double *read_doubles(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    double *buf;
    long bytes;
    if (!f || fseek(f, 0, SEEK_END) != 0 || (bytes = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        perror(path);
        return NULL;
    }
    *n = (size_t)bytes / sizeof(double);
    buf = malloc(*n ? *n * sizeof(double) : 1);
    if (!buf || fread(buf, sizeof(double), *n, f) != *n) {
        fclose(f);
        return NULL;
    }
    fclose(f);
    return buf;
}

static resotrack_tracker tracker;
static resotrack_tracker32 tracker32;

int main(int argc, char **argv) {
    size_t n, nx, nth, t, first, count;
    double *u, *x, *theta, ts, omega_start, amplitude, ramp_s;
    int f32 = argc > 11 && strcmp(argv[11], "--f32") == 0, rc;
    if (argc < 11) {
        fprintf(stderr, "usage: %s PRESET u.bin x.bin theta.bin TS OMEGA_START AMPLITUDE RAMP_S FIRST COUNT [--f32]\n",
                argv[0]);
        return 2;
    }
    u = read_doubles(argv[2], &n);
    x = read_doubles(argv[3], &nx);
    theta = read_doubles(argv[4], &nth);
    if (!u || !x || !theta || n != nx || nth != 6) {
        fprintf(stderr, "bad input files\n");
        return 2;
    }
    ts = strtod(argv[5], NULL);
    omega_start = strtod(argv[6], NULL);
    amplitude = strtod(argv[7], NULL);
    ramp_s = strtod(argv[8], NULL);
    first = strtoul(argv[9], NULL, 10);
    count = strtoul(argv[10], NULL, 10);
    if (first + count > n) {
        fprintf(stderr, "FIRST + COUNT > %lu samples\n", (unsigned long)n);
        return 2;
    }
    rc = f32 ? resotrack_tracker32_init_preset(&tracker32, argv[1], ts, omega_start, theta, amplitude, ramp_s)
             : resotrack_tracker_init_preset(&tracker, argv[1], ts, omega_start, theta, amplitude, ramp_s);
    if (rc != RESOTRACK_OK) {
        fprintf(stderr, "init: %s\n", resotrack_error_message(rc));
        return 1;
    }
    for (t = 0; t < first + count; t++) {
        double up = t ? u[t - 1] : 0.0, x_ref = 0.0;
        float x_ref32 = 0.0f;
        int bits, collect = t >= first;
        if (collect) {
            CALLGRIND_TOGGLE_COLLECT;
        }
        bits = f32 ? resotrack_tracker32_step(&tracker32, (float)up, (float)x[t], &x_ref32)
                   : resotrack_tracker_step(&tracker, up, x[t], &x_ref);
        if (collect) {
            CALLGRIND_TOGGLE_COLLECT;
            CALLGRIND_DUMP_STATS;
        }
        if (bits < 0) {
            fprintf(stderr, "step %lu: %s\n", (unsigned long)t, resotrack_error_message(bits));
            return 1;
        }
        if (collect && (bits & RESOTRACK_STEP_READOUT)) {
            printf("readout %lu\n", (unsigned long)t);
        }
    }
    free(u);
    free(x);
    free(theta);
    return 0;
}
