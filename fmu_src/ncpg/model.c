/* N-CPG physics: four Hopf oscillators in a chain (paper section 3).
 * Normalised mode, eq. 8-12: unit limit cycle, theta = A y + b, derivative changes
 * bounded by CF(omega) (eq. 9), amplitude changes that keep theta continuous (eq. 12).
 * Original mode, eq. 5-7: limit cycle of radius sqrt(mu) with mu = A^2, theta = y + b. */
#include <math.h>
#include <stddef.h>

#define PI 3.14159265358979323846

#include "model.h"

/* Eq. 12 as a continuity-preserving rescale of the state by A_old/A_new.  An increase
 * is taken at once: the state shrinks and the normalised dynamics let it grow back.
 * A large decrease taken at once would put the state far outside the unit circle,
 * where explicit Euler turns unstable (3 k^2 alpha dt > 2 near k ~ 6 at alpha = 20) and
 * the cubic pull-back is itself a spike.  A decrease is therefore spread over
 * per-step rescales of at most 1 + DECREASE_RATE omega dt (a factor 0.39 per period),
 * small enough that the rescaled previous derivative stays within CF of eq. 9.
 * From A_old = 0 the state is scaled by RESCALE_FROM_ZERO and grows back at rate
 * alpha; a decrease to 0 ends with a jump of at most AMPLITUDE_SNAP. */
#define DECREASE_RATE 0.15
#define DECREASE_MIN_OMEGA 1.2566370614359172  /* 0.2 Hz: decreases finish at low frequency too */
#define RESCALE_RADIUS 1.15
#define RESCALE_FROM_ZERO 1e-6
#define AMPLITUDE_SNAP 1e-3   /* rad */
#define DIVERGED 1e6

typedef struct {
    double alpha, h, omega, cf;
    double lag[N_JOINTS - 1];
    double mu[N_JOINTS];       /* squared target radius */
    int normalized, constrain;
} Params;

static Params params(const ModelData *d) {
    Params p;
    const double *A = &R(d, amplitude_1);
    p.alpha = R(d, alpha);
    p.h = R(d, coupling);
    p.omega = 2.0 * PI * R(d, frequency);
    p.normalized = B(d, normalized) != 0;
    p.constrain = p.normalized && B(d, constrain) != 0;
    p.cf = (R(d, cf_c0) + R(d, cf_c2) * p.omega * p.omega) * R(d, dt);
    for (int i = 0; i < N_JOINTS - 1; i++) p.lag[i] = (&R(d, phase_lag_1))[i];
    for (int i = 0; i < N_JOINTS; i++) p.mu[i] = p.normalized ? 1.0 : A[i] * A[i];
    return p;
}

/* Right-hand side of eq. 8 (or eq. 5): the rotated neighbour states pull each
 * oscillator to its phase; h is shared among the neighbours so every joint has the
 * same steady radius sqrt(mu + h/alpha). */
static void rhs(const Params *p, const double *x, const double *y, double *fx, double *fy) {
    for (int i = 0; i < N_JOINTS; i++) {
        double g = p->alpha * (p->mu[i] - (x[i] * x[i] + y[i] * y[i]));
        fx[i] = g * x[i] - p->omega * y[i];
        fy[i] = g * y[i] + p->omega * x[i];
        int n = (i > 0) + (i < N_JOINTS - 1);
        double c = p->h / n;
        for (int j = i - 1; j <= i + 1; j += 2) {
            if (j < 0 || j >= N_JOINTS) continue;
            double phi = j > i ? p->lag[i] : -p->lag[j];
            double cs = cos(phi), sn = sin(phi);
            fx[i] += c * (cs * x[j] - sn * y[j]);
            fy[i] += c * (sn * x[j] + cs * y[j]);
        }
    }
}

/* Time derivative of the right-hand side along the flow (dx, dy): the oscillator's
 * acceleration, for ddtheta. */
static void rhs_rate(const Params *p, const double *x, const double *y, const double *dx,
                     const double *dy, double *ax, double *ay) {
    for (int i = 0; i < N_JOINTS; i++) {
        double g = p->alpha * (p->mu[i] - (x[i] * x[i] + y[i] * y[i]));
        double dg = -2.0 * p->alpha * (x[i] * dx[i] + y[i] * dy[i]);
        ax[i] = g * dx[i] + dg * x[i] - p->omega * dy[i];
        ay[i] = g * dy[i] + dg * y[i] + p->omega * dx[i];
        int n = (i > 0) + (i < N_JOINTS - 1);
        double c = p->h / n;
        for (int j = i - 1; j <= i + 1; j += 2) {
            if (j < 0 || j >= N_JOINTS) continue;
            double phi = j > i ? p->lag[i] : -p->lag[j];
            double cs = cos(phi), sn = sin(phi);
            ax[i] += c * (cs * dx[j] - sn * dy[j]);
            ay[i] += c * (sn * dx[j] + cs * dy[j]);
        }
    }
}

static double clampd(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* The derivative the next Euler step applies: eq. 8, bounded by eq. 9. */
static void derivative(const Params *p, const ModelState *s, double *fx, double *fy) {
    rhs(p, s->x, s->y, fx, fy);
    if (!p->constrain || !s->have_previous) return;
    for (int i = 0; i < N_JOINTS; i++) {
        fx[i] = clampd(fx[i], s->dx[i] - p->cf, s->dx[i] + p->cf);
        fy[i] = clampd(fy[i], s->dy[i] - p->cf, s->dy[i] + p->cf);
    }
}

static void rescale(ModelState *s, int i, double k) {
    s->x[i] *= k;
    s->y[i] *= k;
    s->dx[i] *= k;
    s->dy[i] *= k;
}

/* Eq. 12: follow the commanded amplitudes without a jump in theta. */
static void apply_amplitudes(const ModelData *d, ModelState *s, const Params *p, double dt) {
    const double *A = &R(d, amplitude_1);
    double k_step = 1.0 + DECREASE_RATE * (p->omega > DECREASE_MIN_OMEGA ? p->omega : DECREASE_MIN_OMEGA) * dt;
    for (int i = 0; i < N_JOINTS; i++) {
        double a_old = s->amplitude[i], a_new = A[i];
        if (a_new == a_old) continue;
        if (!p->normalized) {
            s->amplitude[i] = a_new;
        } else if (a_old == 0.0) {
            rescale(s, i, RESCALE_FROM_ZERO);
            s->amplitude[i] = a_new;
        } else if (a_new > a_old) {
            rescale(s, i, a_old / a_new);
            s->amplitude[i] = a_new;
        } else if (a_new == 0.0 && a_old < AMPLITUDE_SNAP) {
            s->amplitude[i] = 0.0;
        } else if (s->x[i] * s->x[i] + s->y[i] * s->y[i] < RESCALE_RADIUS * RESCALE_RADIUS) {
            double a = a_old / k_step > a_new ? a_old / k_step : a_new;
            rescale(s, i, a_old / a);
            s->amplitude[i] = a;
        }
    }
}

static void update_outputs(ModelData *d, const Params *p) {
    ModelState *s = &d->s;
    double fx[N_JOINTS], fy[N_JOINTS], ax[N_JOINTS], ay[N_JOINTS];
    derivative(p, s, fx, fy);
    rhs_rate(p, s->x, s->y, fx, fy, ax, ay);
    double wb = R(d, offset_bandwidth);
    for (int i = 0; i < N_JOINTS; i++) {
        double gain = p->normalized ? s->amplitude[i] : 1.0;
        double ddb = wb * wb * ((&R(d, offset_1))[i] - s->b[i]) - 2.0 * wb * s->db[i];
        double ay_i = p->constrain ? clampd(ay[i], -p->cf / R(d, dt), p->cf / R(d, dt)) : ay[i];
        (&R(d, theta_1))[i] = gain * s->y[i] + s->b[i];
        (&R(d, dtheta_1))[i] = gain * fy[i] + s->db[i];
        (&R(d, ddtheta_1))[i] = gain * ay_i + ddb;
        (&R(d, x_1))[i] = s->x[i];
        (&R(d, y_1))[i] = s->y[i];
    }
}

fmi2Status model_initialize(ModelInstance *comp, ModelData *d) {
    (void)comp;
    Params p = params(d);
    ModelState *s = &d->s;
    double phase = 0.0;
    for (int i = 0; i < N_JOINTS; i++) {
        double a = (&R(d, amplitude_1))[i];
        double radius = R(d, r0) * (p.normalized ? 1.0 : a);
        if (i > 0) phase -= p.lag[i - 1];
        s->x[i] = radius * cos(phase);
        s->y[i] = radius * sin(phase);
        s->dx[i] = s->dy[i] = 0.0;
        s->amplitude[i] = a;
        s->b[i] = (&R(d, offset_1))[i];
        s->db[i] = 0.0;
    }
    s->have_previous = 0;
    update_outputs(d, &p);
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *comp, ModelData *d, double t, uint64_t n, double dt) {
    Params p = params(d);
    ModelState *s = &d->s;
    double wb = R(d, offset_bandwidth);
    const double *b_cmd = &R(d, offset_1);
    for (uint64_t k = 0; k < n; k++) {
        apply_amplitudes(d, s, &p, dt);
        double fx[N_JOINTS], fy[N_JOINTS];
        derivative(&p, s, fx, fy);
        for (int i = 0; i < N_JOINTS; i++) {
            s->x[i] += fx[i] * dt;
            s->y[i] += fy[i] * dt;
            s->dx[i] = fx[i];
            s->dy[i] = fy[i];
            /* critically damped offset filter, semi-implicit Euler */
            s->db[i] += (wb * wb * (b_cmd[i] - s->b[i]) - 2.0 * wb * s->db[i]) * dt;
            s->b[i] += s->db[i] * dt;
            double r2 = s->x[i] * s->x[i] + s->y[i] * s->y[i];
            if (!(r2 < DIVERGED)) {
                fmu_log(comp, fmi2Error, "logStatusError",
                        "oscillator %d diverged at t = %.6f s (radius %g): in original mode alpha*A^2*dt = %g must stay well below 1",
                        i + 1, t + (double)(k + 1) * dt, sqrt(r2), p.alpha * p.mu[i] * dt);
                return fmi2Error;
            }
        }
        s->have_previous = 1;
    }
    update_outputs(d, &p);
    return fmi2OK;
}

const char *model_check_real(const ModelData *d, fmi2ValueReference vr, fmi2Real value) {
    (void)d;
    if (vr == VR_frequency && !(value > 0.0)) return "frequency > 0 Hz";
    if (vr == VR_dt && !(value > 0.0)) return "dt > 0 s";
    return NULL;
}
