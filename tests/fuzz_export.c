/* A random-input driver for an exported controller (tests/test_export_safety.py builds it beside
 * an export, under AddressSanitizer and UndefinedBehaviorSanitizer, with malloc wrapped).
 *
 *     ./fuzz CALLS SEED PINNED_FILE
 *
 * Each call draws its input from one of five kinds: a state inside the model's ranges at a time
 * inside or around the horizon; a state with extreme entries (NaN, infinities, 1e308, 1e154,
 * denormals, just past the margins); a step's data with extreme entries; random bit patterns; null
 * pointers. It checks what every answer must hold: a status the header lists, zeros with a
 * negative one, finite torques with a non-negative one. Status-0 answers with a torque at or past
 * an effort limit (EFFORT, given at compile time) are written to PINNED_FILE (t, q, qd, u; at most
 * 200) for the test to compare with the Python controller. Prints one line: calls, answers by
 * status (0, 1, -1, -2, -3, other), broken invariants, pinned answers, allocations after init. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "softprio_controller.h"

void *__real_malloc(size_t);
void *__real_calloc(size_t, size_t);
long allocated = 0;
void *__wrap_malloc(size_t s) { allocated++; return __real_malloc(s); }
void *__wrap_calloc(size_t a, size_t b) { allocated++; return __real_calloc(a, b); }

static const double effort[SOFTPRIO_NV] = {EFFORT};
static uint64_t rng_state;

static uint64_t next_bits(void) { /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}

static double uniform(double lo, double hi) { return lo + (hi - lo) * (double)(next_bits() >> 11) * 0x1.0p-53; }

static double extreme(void) {
    static const double values[] = {NAN, INFINITY, -INFINITY, 1e308, -1e308, 1e154, -1e154, 4.9e-324,
                                    -0.0, 1e-310, SOFTPRIO_MAX_SPEED * 1.0000001, -SOFTPRIO_MAX_SPEED * 1.0000001};
    return values[next_bits() % (sizeof(values) / sizeof(values[0]))];
}

static double from_bits(void) {
    uint64_t bits = next_bits();
    double value;
    memcpy(&value, &bits, sizeof(value));
    return value;
}

static void inside(double *q, double *qd) {
    for (int i = 0; i < SOFTPRIO_NV; ++i) {
        double lo = softprio_q_lower[i], hi = softprio_q_upper[i];
        if (hi - lo > 100.0) lo = -3.2, hi = 3.2; /* a joint without a range */
        q[i] = uniform(lo - SOFTPRIO_Q_MARGIN, hi + SOFTPRIO_Q_MARGIN);
        qd[i] = uniform(-1.0, 1.0) * (next_bits() % 4 == 0 ? SOFTPRIO_MAX_SPEED : 2.0);
    }
}

int main(int argc, char **argv) {
    long calls = argc > 1 ? atol(argv[1]) : 1000, counts[6] = {0}, broken = 0, pinned = 0, before;
    FILE *out = fopen(argc > 3 ? argv[3] : "pinned.txt", "w");
    double q[SOFTPRIO_NV], qd[SOFTPRIO_NV], u[SOFTPRIO_NV], d[SOFTPRIO_N_DATA];
    rng_state = argc > 2 ? strtoull(argv[2], NULL, 10) * 2654435761ULL + 1 : 1;
    if (!out || softprio_init() != 0) return 2;
    before = allocated;
    for (long c = 0; c < calls; ++c) {
        int kind = (int)(next_bits() % 5), status, nulls = 0;
        double t = uniform(-1.0, SOFTPRIO_N_STEPS * SOFTPRIO_DT + 1.0);
        inside(q, qd);
        if (kind == 1 || kind == 2) {
            for (int n = 1 + (int)(next_bits() % 3); n > 0; --n) {
                double *x = next_bits() % 2 ? q : qd;
                x[next_bits() % SOFTPRIO_NV] = extreme();
            }
            if (next_bits() % 8 == 0) t = extreme();
        } else if (kind == 3) {
            for (int i = 0; i < SOFTPRIO_NV; ++i) q[i] = from_bits(), qd[i] = from_bits();
        }
        if (kind == 2 || kind == 4) {
            softprio_step_data(t, d);
            if (kind == 2) d[next_bits() % SOFTPRIO_N_DATA] = extreme();
            if (kind == 4) nulls = 1 + (int)(next_bits() % 3);
            status = softprio_control_data(nulls == 1 ? NULL : d, nulls == 2 ? NULL : q, nulls == 3 ? NULL : qd, u);
        } else {
            status = softprio_control(t, q, qd, u);
        }
        counts[status == 0 ? 0 : status == 1 ? 1 : status == -1 ? 2 : status == -2 ? 3 : status == -3 ? 4 : 5]++;
        for (int i = 0; i < SOFTPRIO_NV; ++i) {
            if (status < 0 ? u[i] != 0.0 : !isfinite(u[i])) broken++;
        }
        if (status == 0 && kind != 2 && kind != 4) {
            int at_limit = 0;
            for (int i = 0; i < SOFTPRIO_NV; ++i) at_limit |= fabs(u[i]) >= effort[i] * (1.0 - 1e-12);
            if (at_limit && pinned++ < 200) {
                fprintf(out, "%.17g", t);
                for (int i = 0; i < SOFTPRIO_NV; ++i) fprintf(out, " %.17g", q[i]);
                for (int i = 0; i < SOFTPRIO_NV; ++i) fprintf(out, " %.17g", qd[i]);
                for (int i = 0; i < SOFTPRIO_NV; ++i) fprintf(out, " %.17g", u[i]);
                fprintf(out, "\n");
            }
        }
    }
    fclose(out);
    printf("%ld %ld %ld %ld %ld %ld %ld %ld %ld %ld\n", calls, counts[0], counts[1], counts[2], counts[3], counts[4],
           counts[5], broken, pinned, allocated - before);
    softprio_release();
    return 0;
}
