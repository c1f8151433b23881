/* Imu: a 6-axis IMU (accelerometer and gyroscope, Bosch BMI088 class) at its mounting point
 * on the head of the planar pike.
 *
 * From the head's body-frame velocities u, v and yaw rate r (the pike's outputs, linearly
 * interpolated across a communication step from the previous communication point, so du/dt,
 * dv/dt and dr/dt are the step's) the true specific force and angular rate at the mounting
 * point p = (mount_x, mount_y) in the head frame (x forward, y to port, z up):
 *     f_x = du/dt - r v - dr/dt p_y - r^2 p_x
 *     f_y = dv/dt + r u + dr/dt p_x - r^2 p_y
 *     f_z = g                      (the pike swims level: gravity only)
 *     w = (0, 0, r)
 * sampled once per internal step (dt, 1 ms), white noise of the datasheet's noise density
 * over the sample rate's Nyquist band added, a second-order Butterworth low-pass at the
 * sensor's bandwidth (bilinear, pre-warped: -3 dB at the bandwidth exactly), plus the bias
 * (a turn-on bias drawn at initialisation and a random walk), saturated at the full-scale
 * range and rounded to the LSB.  The noise comes from xoshiro256** seeded by splitmix64
 * from the `seed` parameter, held in the instance state, so an FMU state replays exactly.
 * Equations, numbers and sources: doc.md. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model.h"

#define NA IMU_AXES

/* Structured variables must be contiguous (we index them as arrays). */
#define CONTIGUOUS(a) ((VR_##a##_3) == (VR_##a##_1) + 2)
typedef char imu_vr_check[(CONTIGUOUS(acc) && CONTIGUOUS(gyro) && CONTIGUOUS(acc_mean) && CONTIGUOUS(gyro_mean) &&
                           CONTIGUOUS(true_acc) && CONTIGUOUS(true_gyro) && CONTIGUOUS(acc_bias) &&
                           CONTIGUOUS(gyro_bias)) ? 1 : -1];
typedef char imu_state_check[sizeof(ModelState) == 3 * 8 + NA * 2 * 8 + NA * 8 + 4 * 8 + 8 + 2 * 4 + 8 ? 1 : -1];

#define P(d, name, k) ((d)->real[VR_##name##_1 + (k) - REAL_VR_BASE])

/* The filter's input is limited to this many full-scale ranges: the output saturates long
 * before, and the filter state stays bounded whatever the inputs' rate of change (a
 * velocity step over a 1e-12 s communication step). */
#define INPUT_LIMIT_FS 100.0
/* A filter state beyond this many full-scale ranges is not one the model makes. */
#define STATE_LIMIT_FS 1000.0
/* The most samples an instance takes: 2^53, beyond any run (285 000 years at 1 kHz); the
 * wrapper's step count has the same bound. */
#define SAMPLES_MAX (UINT64_C(1) << 53)
/* Box-Muller's largest deviate: sqrt(-2 ln 2^-53) = 8.57. */
#define NORMAL_MAX 8.6

/* ---- the generator: xoshiro256** (Blackman and Vigna), seeded by splitmix64 ---- */

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t next_u64(uint64_t s[4]) {
    const uint64_t result = rotl(s[1] * 5u, 7) * 9u;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

static uint64_t splitmix64(uint64_t *x) {
    uint64_t z = (*x += UINT64_C(0x9e3779b97f4a7c15));
    z = (z ^ (z >> 30)) * UINT64_C(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94d049bb133111eb);
    return z ^ (z >> 31);
}

static void seed_rng(ModelState *s, int32_t seed) {
    uint64_t x = (uint64_t)(uint32_t)seed;
    for (int i = 0; i < 4; ++i) s->rng[i] = splitmix64(&x);  /* splitmix64 never gives four zeros in a row */
    s->has_spare = 0;
    s->spare = 0.0;
}

/* A standard normal deviate (Box-Muller; the second of each pair kept for the next call). */
static double normal(ModelState *s) {
    if (s->has_spare) {
        s->has_spare = 0;
        return s->spare;
    }
    const double u1 = (double)((next_u64(s->rng) >> 11) + 1u) * 0x1p-53;  /* (0, 1] */
    const double u2 = (double)(next_u64(s->rng) >> 11) * 0x1p-53;         /* [0, 1) */
    const double rad = sqrt(-2.0 * log(u1)), ang = 2.0 * 3.14159265358979323846 * u2;
    s->spare = rad * sin(ang);
    s->has_spare = 1;
    return rad * cos(ang);
}

/* ---- the sensor ---- */

typedef struct {
    double b0, b1, b2, a1, a2;
} Biquad;

/* Second-order Butterworth low-pass at fc for the sample period dt (bilinear transform,
 * pre-warped so that the gain at fc is 1/sqrt(2) exactly); needs fc dt < 1/2. */
static Biquad butterworth(double fc, double dt) {
    const double k = tan(3.14159265358979323846 * fc * dt), q = sqrt(2.0);
    const double norm = 1.0 / (1.0 + q * k + k * k);
    Biquad f;
    f.b0 = k * k * norm;
    f.b1 = 2.0 * f.b0;
    f.b2 = f.b0;
    f.a1 = 2.0 * (k * k - 1.0) * norm;
    f.a2 = (1.0 - q * k + k * k) * norm;
    return f;
}

static double filter(const Biquad *f, double w[2], double x) {
    const double y = f->b0 * x + w[0];
    w[0] = f->b1 * x - f->a1 * y + w[1];
    w[1] = f->b2 * x - f->a2 * y;
    return y;
}

/* The filter at rest on a constant input x (its DC gain is 1). */
static void filter_settle(const Biquad *f, double w[2], double x) {
    w[1] = (f->b2 - f->a2) * x;
    w[0] = (f->b1 - f->a1) * x + w[1];
}

typedef struct {
    Biquad filt[NA];
    double full_scale[NA], lsb[NA], sigma[NA], walk[NA];
} Sensor;

/* The per-axis settings from the parameters; sigma: the white noise of one sample ahead of
 * the filter, density * sqrt(Nyquist band 1 / (2 dt)). */
static Sensor sensor_of(const ModelData *d) {
    Sensor c;
    const double dt = R(d, dt);
    for (int k = 0; k < NA; ++k) {
        const int acc = k < 3;
        c.filt[k] = butterworth(acc ? R(d, acc_bandwidth) : R(d, gyro_bandwidth), dt);
        c.full_scale[k] = acc ? R(d, acc_full_scale) : R(d, gyro_full_scale);
        c.lsb[k] = acc ? R(d, acc_lsb) : R(d, gyro_lsb);
        c.sigma[k] = (acc ? R(d, acc_noise_density) : R(d, gyro_noise_density)) * sqrt(0.5 / dt);
        c.walk[k] = acc ? R(d, acc_bias_walk) : R(d, gyro_bias_walk);
    }
    return c;
}

static double clamp(double x, double lim) { return x > lim ? lim : (x < -lim ? -lim : x); }

/* The output register: saturated at the full-scale range, rounded to the LSB (the largest
 * code floor(full_scale / lsb), symmetric). */
static double quantise(double x, double full_scale, double lsb) {
    const double top = floor(full_scale / lsb);
    return lsb * clamp(nearbyint(clamp(x, full_scale) / lsb), top);
}

/* The true specific force (x, y, z) and angular rate (x, y, z) at the mounting point. */
static void true_signals(const ModelData *d, double u, double v, double r, double du, double dv, double dr,
                         double out[NA]) {
    const double px = R(d, mount_x), py = R(d, mount_y);
    out[0] = du - r * v - dr * py - r * r * px;
    out[1] = dv + r * u + dr * px - r * r * py;
    out[2] = R(d, gravity);
    out[3] = 0.0;
    out[4] = 0.0;
    out[5] = r;
}

/* Parameters that are valid one by one but not together. */
static const char *parameters_problem(const ModelData *d, char *buf, size_t n) {
    const double nyquist = 0.5 / R(d, dt);
    const struct { const char *name; double fc; } bw[] = {{"acc_bandwidth", R(d, acc_bandwidth)},
                                                          {"gyro_bandwidth", R(d, gyro_bandwidth)}};
    for (int i = 0; i < 2; ++i)
        if (!(bw[i].fc < 0.9 * nyquist)) {
            snprintf(buf, n, "%s = %g Hz must be below 0.9 times half the sample rate 1 / dt (%g Hz at dt = %g s)",
                     bw[i].name, bw[i].fc, 0.9 * nyquist, R(d, dt));
            return buf;
        }
    if (R(d, acc_lsb) > R(d, acc_full_scale) || R(d, gyro_lsb) > R(d, gyro_full_scale)) {
        snprintf(buf, n, "acc_lsb = %g, gyro_lsb = %g: one LSB must be at most the full-scale range (%g, %g)",
                 R(d, acc_lsb), R(d, gyro_lsb), R(d, acc_full_scale), R(d, gyro_full_scale));
        return buf;
    }
    return NULL;
}

static void set_bias_outputs(ModelData *d) {
    for (int k = 0; k < 3; ++k) {
        P(d, acc_bias, k) = d->s.bias[k];
        P(d, gyro_bias, k) = d->s.bias[3 + k];
    }
}

const char *model_check_real(const ModelData *d, fmi2ValueReference vr, fmi2Real value) {
    (void)d;
    (void)vr;
    (void)value;
    return NULL;  /* the declared ranges say it all; cross-parameter checks: parameters_problem */
}

fmi2Status model_initialize(ModelInstance *comp, ModelData *d) {
    char buf[256];
    const char *why = parameters_problem(d, buf, sizeof buf);
    if (why) {
        fmu_log(comp, fmi2Error, "logStatusError", "%s", why);
        return fmi2Error;
    }
    ModelState *s = &d->s;
    memset(s, 0, sizeof *s);
    seed_rng(s, I(d, seed));
    const Sensor c = sensor_of(d);
    for (int k = 0; k < NA; ++k) {
        const double sigma0 = k < 3 ? R(d, acc_bias_sigma) : R(d, gyro_bias_sigma);
        s->bias[k] = clamp(sigma0 * normal(s), c.full_scale[k]);  /* a bias beyond the range reads as saturation */
    }
    s->u_prev = R(d, u);
    s->v_prev = R(d, v);
    s->r_prev = R(d, r);
    /* switched on long before the start, at rest in the motion of the start (no acceleration) */
    double f[NA];
    true_signals(d, s->u_prev, s->v_prev, s->r_prev, 0.0, 0.0, 0.0, f);
    for (int k = 0; k < NA; ++k) {
        const double x = clamp(f[k], INPUT_LIMIT_FS * c.full_scale[k]);
        filter_settle(&c.filt[k], s->w[k], x);
        const double y = quantise(x + s->bias[k], c.full_scale[k], c.lsb[k]);
        if (k < 3) {
            P(d, acc, k) = y;
            P(d, acc_mean, k) = y;
            P(d, true_acc, k) = f[k];
        } else {
            P(d, gyro, k - 3) = y;
            P(d, gyro_mean, k - 3) = y;
            P(d, true_gyro, k - 3) = f[k];
        }
    }
    set_bias_outputs(d);
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *comp, ModelData *d, double t, uint64_t n, double dt, double dt_last) {
    ModelState *s = &d->s;
    const double h = step_length(n, dt, dt_last);
    if (s->samples > SAMPLES_MAX - n) {
        fmu_log(comp, fmi2Error, "logStatusError", "at t = %g s: the sample counter would pass 2^53; start a new instance",
                t);
        return fmi2Error;
    }
    const Sensor c = sensor_of(d);
    const double u0 = s->u_prev, v0 = s->v_prev, r0 = s->r_prev;
    const double u1 = R(d, u), v1 = R(d, v), r1 = R(d, r);
    const double du = (u1 - u0) / h, dv = (v1 - v0) / h, dr = (r1 - r0) / h;
    double sum[NA] = {0.0}, y[NA] = {0.0}, f[NA] = {0.0};
    double elapsed = 0.0;
    for (uint64_t i = 0; i < n; ++i) {
        const double len = internal_step(i, n, dt, dt_last);
        elapsed += len;
        const double a = i + 1 == n ? 1.0 : elapsed / h;  /* the sample at the end of internal step i */
        true_signals(d, u0 + a * (u1 - u0), v0 + a * (v1 - v0), r0 + a * (r1 - r0), du, dv, dr, f);
        for (int k = 0; k < NA; ++k) {
            const double x = clamp(f[k], INPUT_LIMIT_FS * c.full_scale[k]) + c.sigma[k] * normal(s);
            const double lp = filter(&c.filt[k], s->w[k], x);
            s->bias[k] = clamp(s->bias[k] + c.walk[k] * sqrt(len) * normal(s), c.full_scale[k]);
            y[k] = quantise(lp + s->bias[k], c.full_scale[k], c.lsb[k]);
            sum[k] += y[k];
        }
    }
    for (int k = 0; k < NA; ++k) {
        if (!(isfinite(s->w[k][0]) && isfinite(s->w[k][1]))) {
            fmu_log(comp, fmi2Error, "logStatusError", "at t = %g s: the low-pass filter of axis %d is not finite", t + h, k);
            return fmi2Error;
        }
    }
    for (int k = 0; k < 3; ++k) {
        P(d, acc, k) = y[k];
        P(d, gyro, k) = y[3 + k];
        P(d, acc_mean, k) = sum[k] / (double)n;
        P(d, gyro_mean, k) = sum[3 + k] / (double)n;
        P(d, true_acc, k) = f[k];
        P(d, true_gyro, k) = f[3 + k];
    }
    set_bias_outputs(d);
    s->samples += n;
    s->u_prev = u1;
    s->v_prev = v1;
    s->r_prev = r1;
    return fmi2OK;
}

/* A restored state: the previous inputs within the inputs' declared ranges, the filter
 * states finite and bounded by what a bounded input gives, the biases within the range,
 * the generator not all zero and its spare deviate one Box-Muller gives; the outputs that
 * copy the state equal it, the register outputs within the range and on the LSB grid, the
 * means within the range, the sample count at least the internal steps taken. */
const char *model_check_state(const ModelData *d, char *buf, size_t n) {
    const ModelState *s = &d->s;
    if (parameters_problem(d, buf, n)) return buf;
    const struct { const char *name; double value; fmi2ValueReference vr; } prev[] = {
        {"u_prev", s->u_prev, VR_u}, {"v_prev", s->v_prev, VR_v}, {"r_prev", s->r_prev, VR_r}};
    for (int i = 0; i < 3; ++i) {
        const int j = (int)(prev[i].vr - REAL_VR_BASE);
        if (!(prev[i].value >= REAL_MIN[j] && prev[i].value <= REAL_MAX[j])) {
            snprintf(buf, n, "the previous input %s = %.17g is outside the input's range", prev[i].name, prev[i].value);
            return buf;
        }
    }
    const Sensor c = sensor_of(d);
    for (int k = 0; k < NA; ++k) {
        const double fs = c.full_scale[k];
        if (!(fabs(s->w[k][0]) <= STATE_LIMIT_FS * fs && fabs(s->w[k][1]) <= STATE_LIMIT_FS * fs))
            return "a low-pass filter state is not finite or beyond what a bounded input gives";
        if (!(fabs(s->bias[k]) <= fs)) return "a bias is not finite or beyond the full-scale range";
    }
    if ((s->rng[0] | s->rng[1] | s->rng[2] | s->rng[3]) == 0u) return "the generator state is all zero";
    if ((s->has_spare != 0 && s->has_spare != 1) || !(fabs(s->spare) <= NORMAL_MAX) || s->reserved != 0)
        return "the generator's spare deviate is not valid";
    for (int k = 0; k < 3; ++k) {
        if (P(d, acc_bias, k) != s->bias[k] || P(d, gyro_bias, k) != s->bias[3 + k])
            return "an acc_bias or gyro_bias output does not match the state it copies";
    }
    for (int k = 0; k < NA; ++k) {
        const double reg = k < 3 ? P(d, acc, k) : P(d, gyro, k - 3);
        const double mean = k < 3 ? P(d, acc_mean, k) : P(d, gyro_mean, k - 3);
        const double code = reg / c.lsb[k];
        if (!(fabs(reg) <= c.full_scale[k]) || fabs(code - nearbyint(code)) > 1e-6 * fmax(1.0, fabs(code)))
            return "an acc or gyro output is beyond the full-scale range or not on the LSB grid";
        if (!(fabs(mean) <= c.full_scale[k])) return "an acc_mean or gyro_mean output is beyond the full-scale range";
    }
    if (P(d, true_acc, 2) != R(d, gravity) || P(d, true_gyro, 0) != 0.0 || P(d, true_gyro, 1) != 0.0)
        return "the true z specific force is not gravity or the true roll or pitch rate is not zero";
    if (s->samples < d->steps || s->samples > SAMPLES_MAX) return "the sample count is below the internal steps taken or past 2^53";
    return NULL;
}

long model_input_derivative_bound(fmi2ValueReference vr, int order) {
    (void)vr;
    (void)order;
    return -1;  /* canInterpolateInputs = false: never asked */
}
