/* RoboFish firmware: the two signals the agent's decision uses (rf_decide's mean forward
 * speed and lateral-velocity range of the head over a swimming period) estimated from the
 * head's 6-axis IMU (docs/firmware.md, "Speeds from the IMU").  C99, float32, no heap, no
 * globals: everything is in the RfEstimator the caller owns.
 *
 * What an IMU can and cannot tell: it measures the specific force f and the yaw rate r at
 * its mounting point p (head frame, x forward, y to port).  The velocity of that point
 * follows from the strapdown equations in the head frame
 *     du_p/dt = f_x + r v_p,   dv_p/dt = f_y - r u_p
 * up to its initial value: a constant speed is not observable.  So
 *   - the biases are calibrated while the robot is held still before the start
 *     (rf_est_calibrate: the mean of the samples at rest, gravity being on z only);
 *   - the velocity is integrated from the known start at rest (rf_est_start), Kahan-summed;
 *     its error is the integral of the bias error left (calibration noise and the bias's
 *     drift since), which grows with time: docs/firmware.md gives it measured;
 *   - the head origin's velocity is u = u_p + r p_y, v = v_p - r p_x (the lever arm);
 *   - within a period, the lateral velocity is the integrated v with the straight line
 *     through its values at the period's start and end taken off (the period mean of
 *     dv/dt removed: in steady swimming v returns to itself after a period, and a bias or
 *     drift left is a line within it), so the range max - min does not drift.
 *
 * Call rhythm: rf_est_init once; rf_est_calibrate with the samples at rest (any number of
 * calls); rf_est_start when the robot is let go; rf_est_update with every sample (or every
 * block of n samples' means); rf_est_period at each period end (the moment rf_decide's
 * period ends), which gives the period's mean u and v range and starts the next period. */
#ifndef RF_ESTIMATOR_H
#define RF_ESTIMATOR_H

#include <stddef.h>
#include <stdint.h>

/* The samples (or blocks) of one period the estimator keeps for the v range: a period of
 * 1 s at 10 ms blocks uses 100; one with more keeps its first RF_EST_MAX_BLOCKS for the
 * range (the mean u uses all) and rf_est_period says so. */
#define RF_EST_MAX_BLOCKS 1024
/* Inputs beyond these are a sensor fault: the BMI088's largest ranges (24 g, 2000 deg/s). */
#define RF_EST_MAX_ACC 240.0f
#define RF_EST_MAX_RATE 35.0f
/* The most samples one call's means may stand for. */
#define RF_EST_MAX_BLOCK 1000000

typedef enum { RF_EST_OK = 0, RF_EST_BAD_ARGUMENT, RF_EST_NOT_STARTED, RF_EST_TRUNCATED } RfEstStatus;

typedef struct {
    float dt;                          /* IMU sample period (s) */
    float mount_x, mount_y;            /* the IMU's position in the head frame (m) */
    float gyro_lag;                    /* how much the gyro's filter lags the accelerometer's (s) */
    float cal_sum[3], cal_comp[3];     /* Kahan sums of f_x, f_y, r at rest */
    int32_t cal_samples;
    float bias[3];                     /* f_x, f_y, r biases (rf_est_start) */
    int32_t started;
    float up, up_comp, vp, vp_comp;    /* the mounting point's velocity (m/s), Kahan-summed */
    float r;                           /* the last bias-corrected, aligned yaw rate (rad/s) */
    float r_raw;                       /* the last bias-corrected yaw rate as sampled (rad/s) */
    float sum_u, sum_u_comp;           /* the period: sum of the head's u over its blocks */
    int32_t blocks;                    /* blocks in the period */
    float v_start;                     /* v_p at the period's start */
    float w[RF_EST_MAX_BLOCKS];        /* v_p - r p_x at each block's end */
} RfEstimator;

/* dt in (0, 1] s, |mount_x|, |mount_y| <= 1 m, |gyro_lag| <= 0.1 s (the gyro's group delay
 * minus the accelerometer's: the estimator advances the gyro by it); RF_EST_BAD_ARGUMENT
 * otherwise or for NULL. */
RfEstStatus rf_est_init(RfEstimator *e, float dt, float mount_x, float mount_y, float gyro_lag);

/* n samples (1 <= n <= RF_EST_MAX_BLOCK) at rest whose means are f_x, f_y (m/s^2) and r
 * (rad/s), each within +-RF_EST_MAX_ACC, +-RF_EST_MAX_RATE.  Before rf_est_start only
 * (RF_EST_BAD_ARGUMENT after it, for non-finite or out-of-range values or n out of range:
 * nothing changes). */
RfEstStatus rf_est_calibrate(RfEstimator *e, float fx, float fy, float r, int32_t n);

/* Let go: the biases are the calibration's means (zero without calibration samples), the
 * velocity zero, a period starts. */
RfEstStatus rf_est_start(RfEstimator *e);

/* n samples (a block of n dt, 1 <= n <= RF_EST_MAX_BLOCK) whose means are f_x, f_y, r: the
 * velocity integrated over them, the block's end counted in the period.  RF_EST_BAD_ARGUMENT
 * (nothing changes) as for rf_est_calibrate; RF_EST_NOT_STARTED before rf_est_start. */
RfEstStatus rf_est_update(RfEstimator *e, float fx, float fy, float r, int32_t n);

/* The period since the last call (or rf_est_start): the mean of the head's u at its blocks'
 * ends and the range of the detrended v; a new period starts.  RF_EST_BAD_ARGUMENT (nothing
 * changes) for NULL or a period of fewer than 2 blocks; RF_EST_TRUNCATED (values written)
 * when it had more than RF_EST_MAX_BLOCKS. */
RfEstStatus rf_est_period(RfEstimator *e, float *mean_u, float *v_range);

/* sizeof(RfEstimator), for callers that allocate it from another language. */
size_t rf_est_size(void);

/* The head's velocity estimate now (m/s). */
void rf_est_velocity(const RfEstimator *e, float *u, float *v);

#endif
