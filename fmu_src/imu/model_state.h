/* Imu model state: plain data, no pointers (memcpy'd into FMU states). */
#ifndef IMU_MODEL_STATE_H
#define IMU_MODEL_STATE_H

#include <stdint.h>

#define IMU_AXES 6           /* accelerometer x, y, z, then gyroscope x, y, z */

typedef struct {
    double u_prev, v_prev, r_prev;   /* the inputs at the last communication point (m/s, m/s, rad/s) */
    double w[IMU_AXES][2];           /* the low-pass filters' states (transposed direct form II) */
    double bias[IMU_AXES];           /* the biases now: turn-on bias plus its random walk */
    uint64_t rng[4];                 /* xoshiro256** state, never all zero */
    double spare;                    /* Box-Muller's second normal deviate, when has_spare */
    int32_t has_spare;
    int32_t reserved;                /* zero: the struct has no padding bytes */
    uint64_t samples;                /* samples taken since the start */
} ModelState;

#endif
