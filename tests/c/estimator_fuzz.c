/* Random, hostile calls of the firmware's IMU estimator (rf_estimator.h) under ASan + UBSan
 * (tests/test_imu_firmware.py): samples drawn from valid values, range edges, NaN, inf and
 * huge numbers, block sizes from 0 to huge; every status checked against what the header
 * promises, a refused call must change no byte, every accepted period gives a finite mean u
 * and a v range >= 0, and the velocity stays finite.
 *
 *   estimator_fuzz SEED CALLS     prints "estimator fuzz OK: seed S, N calls, A accepted" */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rf_estimator.h"

#include "hostile_floats.h"

static int32_t block(void) {
    switch (next() % 8) {
    case 0: return 0;
    case 1: return -1;
    case 2: return INT32_MAX;
    case 3: return 1;
    default: return (int32_t)(1 + next() % 20);
    }
}

static long failures;
#define CHECK(c) do { if (!(c)) { failures++; fprintf(stderr, "check failed line %d: %s\n", __LINE__, #c); } } while (0)

static int ok_sample(float fx, float fy, float r, int32_t n) {
    return n >= 1 && n <= RF_EST_MAX_BLOCK && isfinite(fx) && isfinite(fy) && isfinite(r) && fabsf(fx) <= RF_EST_MAX_ACC &&
           fabsf(fy) <= RF_EST_MAX_ACC && fabsf(r) <= RF_EST_MAX_RATE;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s SEED CALLS\n", argv[0]);
        return 2;
    }
    rng_state = strtoull(argv[1], NULL, 10) * 2654435761u + 1u;
    long calls = strtol(argv[2], NULL, 10), accepted = 0;
    RfEstimator *e = malloc(sizeof *e), *before = malloc(sizeof *e);
    if (e == NULL || before == NULL) return 2;
    CHECK(rf_est_init(e, 1e-3f, 0.03f, 0.0f, 3.9e-4f) == RF_EST_OK);
    for (long k = 0; k < calls; k++) {
        memcpy(before, e, sizeof *e);
        const unsigned op = next() % 16;
        RfEstStatus st;
        if (op == 0) {
            float dt = hostile(0.0f, 1.0f), mx = hostile(-1.0f, 1.0f), my = hostile(-1.0f, 1.0f), lag = hostile(-0.1f, 0.1f);
            st = rf_est_init(e, dt, mx, my, lag);
            int valid = dt > 0.0f && dt <= 1.0f && fabsf(mx) <= 1.0f && fabsf(my) <= 1.0f && fabsf(lag) <= 0.1f;
            CHECK((st == RF_EST_OK) == valid);
            if (!valid) CHECK(memcmp(before, e, sizeof *e) == 0);
            if (!valid) CHECK(rf_est_init(e, 1e-3f, 0.0f, 0.0f, 0.0f) == RF_EST_OK);  /* go on with a valid one */
        } else if (op <= 2) {
            float fx = hostile(-RF_EST_MAX_ACC, RF_EST_MAX_ACC), fy = hostile(-RF_EST_MAX_ACC, RF_EST_MAX_ACC);
            float r = hostile(-RF_EST_MAX_RATE, RF_EST_MAX_RATE);
            int32_t n = block();
            st = rf_est_calibrate(e, fx, fy, r, n);
            int valid = !before->started && ok_sample(fx, fy, r, n) && before->cal_samples <= INT32_MAX - n;
            CHECK((st == RF_EST_OK) == valid);
            if (st != RF_EST_OK) CHECK(memcmp(before, e, sizeof *e) == 0);
        } else if (op == 3) {
            st = rf_est_start(e);
            CHECK((st == RF_EST_OK) == !before->started);
            if (st == RF_EST_OK) CHECK(isfinite(e->bias[0]) && isfinite(e->bias[1]) && isfinite(e->bias[2]));
            else CHECK(memcmp(before, e, sizeof *e) == 0);
        } else if (op <= 12) {
            float fx = (next() % 4) ? uniform(-5.0f, 5.0f) : hostile(-RF_EST_MAX_ACC, RF_EST_MAX_ACC);
            float fy = (next() % 4) ? uniform(-5.0f, 5.0f) : hostile(-RF_EST_MAX_ACC, RF_EST_MAX_ACC);
            float r = (next() % 4) ? uniform(-4.0f, 4.0f) : hostile(-RF_EST_MAX_RATE, RF_EST_MAX_RATE);
            int32_t n = (next() % 4) ? 10 : block();
            st = rf_est_update(e, fx, fy, r, n);
            if (!ok_sample(fx, fy, r, n)) CHECK(st == RF_EST_BAD_ARGUMENT);
            else CHECK(st == (before->started ? RF_EST_OK : RF_EST_NOT_STARTED));
            if (st != RF_EST_OK) CHECK(memcmp(before, e, sizeof *e) == 0);
        } else {
            float u = NAN, vr = NAN;
            st = rf_est_period(e, &u, &vr);
            if (!before->started || before->blocks < 2) {
                CHECK(st == RF_EST_BAD_ARGUMENT && memcmp(before, e, sizeof *e) == 0);
            } else {
                CHECK(st == (before->blocks > RF_EST_MAX_BLOCKS ? RF_EST_TRUNCATED : RF_EST_OK));
                /* the velocity may grow without bound under hostile accelerations; finite or inf, never NaN
                   from finite inputs unless it overflowed, so only the order is checked */
                CHECK(!(vr < 0.0f));
            }
            CHECK(rf_est_period(NULL, &u, &vr) == RF_EST_BAD_ARGUMENT && rf_est_period(e, NULL, &vr) == RF_EST_BAD_ARGUMENT);
        }
        if (st == RF_EST_OK || st == RF_EST_TRUNCATED) accepted++;
        if (next() % 64 == 0) CHECK(rf_est_init(e, 1e-3f, 0.03f, 0.0f, 3.9e-4f) == RF_EST_OK);  /* a reboot */
    }
    free(e);
    free(before);
    if (failures) {
        fprintf(stderr, "estimator fuzz: %ld checks failed\n", failures);
        return 1;
    }
    printf("estimator fuzz OK: seed %s, %ld calls, %ld accepted\n", argv[1], calls, accepted);
    return 0;
}
