/*
 * track.c: replays a recorded drive-loop trace through a resotrack tracker, the way
 * a drive card's firmware would call it (one resotrack_tracker_step per sample).
 *
 * Input: raw little-endian float64 files (numpy: u.astype("<f8").tofile(...)):
 *   u.bin     u[t], the actuation applied at sample t (V)
 *   x.bin     x[t], the measurement at sample t (V)
 *   theta.bin the initial model (b1, b2, b3, f1, f2, f3), 6 doubles
 * Step t uses u[t-1] (0 for t = 0) and x[t], as Tracker.run in Python.
 *
 * Usage: track PRESET u.bin x.bin theta.bin TS OMEGA_START AMPLITUDE RAMP_S [xref.bin] [--f32]
 *
 * Prints one line per read-out: "readout SAMPLE STATUS OMEGA_HAT OMEGA_REF"
 * (STATUS 0 used, 1 refused, 2 held; as Tracker.run's "status"), then
 * "final OMEGA_REF OMEGA_HAT DAMPING GAIN SAMPLES", all with %.17g (exact
 * float64 round trip). With xref.bin, writes the per-sample x_ref there.
 * With --f32 (presets robust and pll) runs the float32 tracker instead and writes
 * x_ref as float64 values of its float32 outputs.
 *
 * Build, from the repository root (the workspace's target/ holds the static library;
 * tests/test_ffi.py runs exactly this line, and the README gives it too):
 *   cargo build --release -p resotrack-ffi && gcc -std=c99 -O2 -Wall -Wextra -I crates/resotrack-ffi/include crates/resotrack-ffi/examples/track.c target/release/libresotrack.a -lm -lpthread -ldl -o target/release/track
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "resotrack.h"

static double *read_doubles(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    double *buf;
    long bytes;
    if (!f) {
        perror(path);
        return NULL;
    }
    if (fseek(f, 0, SEEK_END) != 0 || (bytes = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        return NULL;
    }
    *n = (size_t)bytes / sizeof(double);
    buf = malloc(*n ? *n * sizeof(double) : 1);
    if (!buf || fread(buf, sizeof(double), *n, f) != *n) {
        fprintf(stderr, "%s: read failed\n", path);
        free(buf);
        fclose(f);
        return NULL;
    }
    fclose(f);
    return buf;
}

/* The state, allocated by the caller: here a static object of the header's size. */
static resotrack_tracker tracker;
static resotrack_tracker32 tracker32;

static int run_f64(const char *preset, const double *u, const double *x, size_t n, const double *theta,
                   double ts, double omega_start, double amplitude, double ramp_s, FILE *out) {
    size_t t;
    int rc = resotrack_tracker_init_preset(&tracker, preset, ts, omega_start, theta, amplitude, ramp_s);
    if (rc != RESOTRACK_OK) {
        fprintf(stderr, "init: %s (%s)\n", resotrack_error_message(rc), resotrack_tracker_error_field(&tracker));
        return 1;
    }
    for (t = 0; t < n; t++) {
        double x_ref = 0.0;
        int bits = resotrack_tracker_step(&tracker, t ? u[t - 1] : 0.0, x[t], &x_ref);
        if (bits < 0) {
            fprintf(stderr, "step %lu: %s (%s)\n", (unsigned long)t, resotrack_error_message(bits),
                    resotrack_tracker_error_field(&tracker));
            return 1;
        }
        if (out && fwrite(&x_ref, sizeof x_ref, 1, out) != 1) {
            return 1;
        }
        if (bits & RESOTRACK_STEP_READOUT) {
            int status = (bits & RESOTRACK_STEP_USED) ? 0 : (bits & RESOTRACK_STEP_HELD) ? 2 : 1;
            printf("readout %lu %d %.17g %.17g\n", (unsigned long)t, status, resotrack_tracker_last_reading(&tracker),
                   resotrack_tracker_omega_ref(&tracker));
        }
    }
    printf("final %.17g %.17g %.17g %.17g %llu\n", resotrack_tracker_omega_ref(&tracker),
           resotrack_tracker_omega_hat(&tracker), resotrack_tracker_damping(&tracker), resotrack_tracker_gain(&tracker),
           (unsigned long long)resotrack_tracker_samples(&tracker));
    return 0;
}

static int run_f32(const char *preset, const double *u, const double *x, size_t n, const double *theta,
                   double ts, double omega_start, double amplitude, double ramp_s, FILE *out) {
    size_t t;
    int rc = resotrack_tracker32_init_preset(&tracker32, preset, ts, omega_start, theta, amplitude, ramp_s);
    if (rc != RESOTRACK_OK) {
        fprintf(stderr, "init32: %s\n", resotrack_error_message(rc));
        return 1;
    }
    for (t = 0; t < n; t++) {
        float x_ref = 0.0f;
        double x_ref64;
        int bits = resotrack_tracker32_step(&tracker32, t ? (float)u[t - 1] : 0.0f, (float)x[t], &x_ref);
        if (bits < 0) {
            fprintf(stderr, "step32 %lu: %s\n", (unsigned long)t, resotrack_error_message(bits));
            return 1;
        }
        x_ref64 = (double)x_ref;
        if (out && fwrite(&x_ref64, sizeof x_ref64, 1, out) != 1) {
            return 1;
        }
        if (bits & RESOTRACK_STEP_READOUT) {
            int status = (bits & RESOTRACK_STEP_USED) ? 0 : (bits & RESOTRACK_STEP_HELD) ? 2 : 1;
            printf("readout %lu %d %.17g %.17g\n", (unsigned long)t, status,
                   resotrack_tracker32_last_reading(&tracker32), resotrack_tracker32_omega_ref(&tracker32));
        }
    }
    printf("final %.17g %.17g %.17g %.17g %llu\n", resotrack_tracker32_omega_ref(&tracker32),
           resotrack_tracker32_omega_hat(&tracker32), (double)resotrack_tracker32_damping(&tracker32),
           (double)resotrack_tracker32_gain(&tracker32), (unsigned long long)resotrack_tracker32_samples(&tracker32));
    return 0;
}

int main(int argc, char **argv) {
    size_t n, nx, nth;
    double *u, *x, *theta;
    FILE *out = NULL;
    int rc, f32 = 0, argn = argc;
    if (argc > 1 && strcmp(argv[argc - 1], "--f32") == 0) {
        f32 = 1;
        argn--;
    }
    if (argn < 9) {
        fprintf(stderr, "usage: %s PRESET u.bin x.bin theta.bin TS OMEGA_START AMPLITUDE RAMP_S [xref.bin] [--f32]\n",
                argv[0]);
        return 2;
    }
    u = read_doubles(argv[2], &n);
    x = read_doubles(argv[3], &nx);
    theta = read_doubles(argv[4], &nth);
    if (!u || !x || !theta || n != nx || nth != 6) {
        fprintf(stderr, "bad input files (u %lu, x %lu samples, theta %lu values)\n", (unsigned long)n,
                (unsigned long)nx, (unsigned long)nth);
        return 2;
    }
    if (argn > 9 && !(out = fopen(argv[9], "wb"))) {
        perror(argv[9]);
        return 2;
    }
    printf("state %lu bytes (used %lu), f32 %lu bytes (used %lu), align %lu\n", (unsigned long)resotrack_tracker_size(),
           (unsigned long)resotrack_tracker_used_size(), (unsigned long)resotrack_tracker32_size(),
           (unsigned long)resotrack_tracker32_used_size(), (unsigned long)resotrack_tracker_align());
    rc = (f32 ? run_f32 : run_f64)(argv[1], u, x, n, theta, strtod(argv[5], NULL), strtod(argv[6], NULL),
                                  strtod(argv[7], NULL), strtod(argv[8], NULL), out);
    if (out) {
        fclose(out);
    }
    free(u);
    free(x);
    free(theta);
    return rc;
}
