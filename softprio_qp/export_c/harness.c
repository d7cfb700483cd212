/* softprio_qp: replays a run's logged states through the exported controller and checks its
 * torques against the run's (states.txt, written from rollout.npz by softprio export), then
 * times the call.
 *
 *     ./harness [states.txt] [tolerance N.m, 1e-9] [timed calls, 100000] [states expected]
 *
 * The file holds a count and the configuration's size (SOFTPRIO_NQ: the joints' count, or a floating
 * base's nv + 1), then one row per state (t q qd u); the count must be
 * the number of states expected (by default SOFTPRIO_N_LOGGED, every state the run logged: a
 * file cut short is refused, not passed), at most SOFTPRIO_MAX_STATES. Prints one JSON line:
 * states replayed, largest torque difference [N.m], QP failures, and the per-call cost over the
 * timed calls (median, mean, 99.9th percentile, worst) [us]. Exits 0 when every torque is
 * within the tolerance, 1 when one is not, 2 on a bad file or argument. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "softprio_controller.h"

#define NV SOFTPRIO_NV
#define NQ SOFTPRIO_NQ
/* The most states a file may hold: a bound that keeps the allocation small and its size exact. */
#define SOFTPRIO_MAX_STATES 10000000L

typedef struct {
    double t, q[NQ], qd[NV], u[NV];
} state_t;

static int compare(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static state_t *read_states(const char *path, long expected, long *count) {
    FILE *file = fopen(path, "r");
    long n = 0, nq = 0;
    state_t *states;
    if (!file) return NULL;
    /* the count is checked before it sizes anything: positive, the one expected, bounded */
    if (fscanf(file, "%ld %ld", &n, &nq) != 2 || n <= 0 || n != expected || n > SOFTPRIO_MAX_STATES || nq != NQ) {
        fclose(file);
        return NULL;
    }
    states = calloc((size_t)n, sizeof(state_t)); /* calloc checks n * size for overflow too */
    for (long k = 0; states && k < n; ++k) {
        int ok = fscanf(file, "%lf", &states[k].t) == 1;
        for (int i = 0; ok && i < NQ; ++i) ok = fscanf(file, "%lf", &states[k].q[i]) == 1;
        for (int i = 0; ok && i < NV; ++i) ok = fscanf(file, "%lf", &states[k].qd[i]) == 1;
        for (int i = 0; ok && i < NV; ++i) ok = fscanf(file, "%lf", &states[k].u[i]) == 1;
        if (!ok) {
            free(states);
            states = NULL;
        }
    }
    fclose(file);
    *count = n;
    return states;
}

static double now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
}

static int read_number(const char *text, double *value) {
    char *end = NULL;
    *value = strtod(text, &end);
    return end != text && *end == '\0' && isfinite(*value);
}

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "states.txt";
    double tolerance = 1e-9, calls_value = 100000, expected_value = SOFTPRIO_N_LOGGED;
    long n = 0, failures = 0, calls, expected;
    double worst = 0.0, u[NV], *cost;
    state_t *states;
    if ((argc > 2 && !read_number(argv[2], &tolerance)) || (argc > 3 && !read_number(argv[3], &calls_value)) ||
        (argc > 4 && !read_number(argv[4], &expected_value)) || !(tolerance >= 0.0) || !(calls_value >= 1.0) ||
        calls_value > 1e8 || !(expected_value >= 1.0) || expected_value > SOFTPRIO_MAX_STATES) {
        fprintf(stderr, "harness: usage: harness [states.txt] [tolerance >= 0] [calls 1..1e8] [states expected]\n");
        return 2;
    }
    calls = (long)calls_value;
    expected = (long)expected_value;
    states = read_states(path, expected, &n);
    if (!states || softprio_init() != 0) {
        fprintf(stderr, "harness: cannot read %s (expected the count %ld, %d, then %ld rows of t q qd u)\n", path,
                expected, NQ, expected);
        return 2;
    }
    for (long k = 0; k < n; ++k) {
        int status = softprio_control(states[k].t, states[k].q, states[k].qd, u);
        if (status < 0) {
            fprintf(stderr, "harness: the controller failed at state %ld\n", k);
            return 2;
        }
        failures += status;
        for (int i = 0; i < NV; ++i) {
            double gap = fabs(u[i] - states[k].u[i]);
            if (!(gap <= worst)) worst = gap; /* NaN counts as the worst */
        }
    }
    cost = malloc(sizeof(double) * (size_t)calls);
    if (!cost) return 2;
    for (long c = 0; c < calls; ++c) {
        const state_t *s = &states[c % n];
        double start = now_us();
        softprio_control(s->t, s->q, s->qd, u);
        cost[c] = now_us() - start;
    }
    double mean = 0.0;
    for (long c = 0; c < calls; ++c) mean += cost[c] / calls;
    qsort(cost, (size_t)calls, sizeof(double), compare);
    printf("{\"states\": %ld, \"max_abs_error_Nm\": %.3e, \"qp_failed\": %ld, \"calls\": %ld, "
           "\"median_us\": %.3f, \"mean_us\": %.3f, \"p999_us\": %.3f, \"max_us\": %.3f}\n",
           n, worst, failures, calls, cost[calls / 2], mean, cost[(long)(calls * 0.999)], cost[calls - 1]);
    softprio_release();
    free(cost);
    free(states);
    return worst <= tolerance ? 0 : 1;
}
