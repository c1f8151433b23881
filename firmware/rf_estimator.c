/* rf_estimator.c: forward speed and lateral-velocity range of the head from its IMU
 * (rf_estimator.h says what and why).  C99, float32, no heap, no globals. */
#include "rf_estimator.h"

#include <math.h>
#include <string.h>

/* Kahan: *sum += x, *comp carrying what the float sum lost. */
static void kahan_add(float *sum, float *comp, float x) {
    const float y = x - *comp;
    const float t = *sum + y;
    *comp = (t - *sum) - y;
    *sum = t;
}

static int sample_ok(float fx, float fy, float r, int32_t n) {
    return n >= 1 && n <= RF_EST_MAX_BLOCK && isfinite(fx) && isfinite(fy) && isfinite(r) && fabsf(fx) <= RF_EST_MAX_ACC &&
           fabsf(fy) <= RF_EST_MAX_ACC && fabsf(r) <= RF_EST_MAX_RATE;
}

RfEstStatus rf_est_init(RfEstimator *e, float dt, float mount_x, float mount_y, float gyro_lag) {
    if (e == NULL || !(dt > 0.0f && dt <= 1.0f) || !(fabsf(mount_x) <= 1.0f) || !(fabsf(mount_y) <= 1.0f) ||
        !(fabsf(gyro_lag) <= 0.1f))
        return RF_EST_BAD_ARGUMENT;
    memset(e, 0, sizeof *e);
    e->dt = dt;
    e->mount_x = mount_x;
    e->mount_y = mount_y;
    e->gyro_lag = gyro_lag;
    return RF_EST_OK;
}

RfEstStatus rf_est_calibrate(RfEstimator *e, float fx, float fy, float r, int32_t n) {
    if (e == NULL || e->started || !sample_ok(fx, fy, r, n) || e->cal_samples > INT32_MAX - n) return RF_EST_BAD_ARGUMENT;
    const float x[3] = {fx, fy, r};
    for (int i = 0; i < 3; i++) kahan_add(&e->cal_sum[i], &e->cal_comp[i], x[i] * (float)n);
    e->cal_samples += n;
    return RF_EST_OK;
}

RfEstStatus rf_est_start(RfEstimator *e) {
    if (e == NULL || e->started) return RF_EST_BAD_ARGUMENT;
    for (int i = 0; i < 3; i++) e->bias[i] = e->cal_samples > 0 ? e->cal_sum[i] / (float)e->cal_samples : 0.0f;
    e->up = e->up_comp = e->vp = e->vp_comp = 0.0f;
    e->r = e->r_raw = 0.0f;
    e->sum_u = e->sum_u_comp = 0.0f;
    e->blocks = 0;
    e->v_start = 0.0f;
    e->started = 1;
    return RF_EST_OK;
}

RfEstStatus rf_est_update(RfEstimator *e, float fx, float fy, float r, int32_t n) {
    if (e == NULL || !sample_ok(fx, fy, r, n)) return RF_EST_BAD_ARGUMENT;
    if (!e->started) return RF_EST_NOT_STARTED;
    const float h = e->dt * (float)n;
    const float ax = fx - e->bias[0], ay = fy - e->bias[1], w_raw = r - e->bias[2];
    /* the gyro's low-pass lags the accelerometer's by gyro_lag: advance it by as much (its rate
     * from the last block); unaligned, r v drifts the speed by gyro_lag <dr/dt v> per second */
    const float w = w_raw + e->gyro_lag * (w_raw - e->r_raw) / h;
    e->r_raw = w_raw;
    /* du/dt = a_x + r v, dv/dt = a_y - r u over the block, the products at the time the
     * block's means stand for: n samples at the ends of their sample periods average to the
     * signal at c = (n + 1) / (2n) of the block (the middle for many samples, the end for
     * one).  A product taken at the block's start instead drifts by c h <r dv/dt> per second. */
    const float c = ((float)n + 1.0f) / (2.0f * (float)n);
    const float dv_c = (ay - w * e->up) * (c * h);
    const float du = (ax + w * (e->vp + dv_c)) * h;
    const float u_c = e->up + c * du;
    kahan_add(&e->up, &e->up_comp, du);
    kahan_add(&e->vp, &e->vp_comp, (ay - w * u_c) * h);
    e->r = w;
    float u, v;
    rf_est_velocity(e, &u, &v);
    kahan_add(&e->sum_u, &e->sum_u_comp, u);
    if (e->blocks < RF_EST_MAX_BLOCKS) e->w[e->blocks] = v;
    if (e->blocks < INT32_MAX) e->blocks++;
    return RF_EST_OK;
}

RfEstStatus rf_est_period(RfEstimator *e, float *mean_u, float *v_range) {
    if (e == NULL || mean_u == NULL || v_range == NULL || !e->started || e->blocks < 2) return RF_EST_BAD_ARGUMENT;
    const int32_t kept = e->blocks < RF_EST_MAX_BLOCKS ? e->blocks : RF_EST_MAX_BLOCKS;
    /* the line through v_p at the period's start and at its end, taken off v (= v_p - r p_x) */
    const float slope = (e->vp - e->v_start) / (float)e->blocks;
    float lo = 0.0f, hi = 0.0f;
    for (int32_t k = 0; k < kept; k++) {
        const float d = e->w[k] - (e->v_start + slope * (float)(k + 1));
        if (k == 0 || d < lo) lo = d;
        if (k == 0 || d > hi) hi = d;
    }
    *mean_u = e->sum_u / (float)e->blocks;
    *v_range = hi - lo;
    const RfEstStatus st = e->blocks > RF_EST_MAX_BLOCKS ? RF_EST_TRUNCATED : RF_EST_OK;
    e->sum_u = e->sum_u_comp = 0.0f;
    e->blocks = 0;
    e->v_start = e->vp;
    return st;
}

void rf_est_velocity(const RfEstimator *e, float *u, float *v) {
    if (e == NULL) return;
    if (u != NULL) *u = e->up + e->r * e->mount_y;
    if (v != NULL) *v = e->vp - e->r * e->mount_x;
}

size_t rf_est_size(void) { return sizeof(RfEstimator); }
