/* @NAME@: a first-order lag on one joint angle,
 *
 *     time_constant d angle/dt = command - angle,
 *
 * solved exactly over each communication step of length h for the command interpolated
 * linearly from its value at the start of the step (the previous step's) to the one just
 * set, slope s = (command - previous) / h:
 *
 *     angle(t + h) = command - s T + (angle(t) - previous + s T) exp(-h / T),   T = time_constant.
 *
 * So any step length is stable, the angle and its rate are continuous from step to step,
 * and the angle stays between the commands it followed.  The outputs rate and acceleration
 * are its derivatives at the end of the step.  Equations, numbers and sources: doc.md.
 *
 * The FMI 2.0 functions, argument checks, ranges, logging and FMU states are the shared
 * wrapper's (fmu_src/common/fmi2_wrapper.c); this file implements the functions declared
 * at the end of fmu_src/common/model.h.  Variables are reached by name: R(d, command). */
#include <math.h>
#include <stdio.h>

#include "model.h"

/* The outputs from the state: the angle, and its derivatives at the end of the last step. */
static void set_outputs(ModelData *d)
{
    const double tau = R(d, time_constant);
    R(d, angle) = d->s.angle;
    R(d, rate) = (d->s.command - d->s.angle) / tau;
    R(d, acceleration) = (d->s.slope - R(d, rate)) / tau;
}

static double clamp(double x, double lo, double hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

/* Start at rest at the command: no jump at t = 0 whatever the first command is. */
fmi2Status model_initialize(ModelInstance *comp, ModelData *d)
{
    (void)comp;
    d->s.angle = R(d, command);
    d->s.command = R(d, command);
    d->s.slope = 0.0;
    set_outputs(d);
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *comp, ModelData *d, double t, uint64_t n, double dt, double dt_last)
{
    ModelState *s = &d->s;
    const double h = step_length(n, dt, dt_last), tau = R(d, time_constant);
    const double u0 = s->command, u1 = R(d, command), slope = (u1 - u0) / h;
    const double angle = u1 - slope * tau + (s->angle - u0 + slope * tau) * exp(-h / tau);
    /* exactly, the angle stays between the angle and the commands it started from; the
     * clamp keeps rounding from taking it past them (and out of the command's range) */
    const double lo = fmin(s->angle, fmin(u0, u1)), hi = fmax(s->angle, fmax(u0, u1));
    if (!isfinite(angle) || !isfinite(slope)) {
        /* cannot happen for inputs and parameters inside their ranges; a model whose state
         * can diverge says so like this: the wrapper then restores the state of before */
        fmu_log(comp, fmi2Error, "logStatusError", "the lag diverged at t = %g s (angle %g rad, slope %g rad/s)",
                t + h, angle, slope);
        return fmi2Error;
    }
    s->angle = clamp(angle, lo, hi);
    s->command = u1;
    s->slope = slope;
    set_outputs(d);
    return fmi2OK;
}

const char *model_check_real(const ModelData *d, fmi2ValueReference vr, fmi2Real value)
{
    (void)d;
    (void)vr;
    (void)value;
    return NULL;   /* the ranges of model.toml say it all (the wrapper checks them) */
}

/* A state about to be restored (the wrapper has checked every variable against its range):
 * the command and the angle inside the command's range (the lag never leaves the range of
 * the commands it followed), the slope finite, the outputs the functions of the state that
 * set_outputs computes, bit for bit. */
const char *model_check_state(const ModelData *d, char *buf, size_t n)
{
    const ModelState *s = &d->s;
    const double lo = REAL_MIN[VR_command - REAL_VR_BASE], hi = REAL_MAX[VR_command - REAL_VR_BASE];
    if (!(s->command >= lo && s->command <= hi && s->angle >= lo && s->angle <= hi)) {
        snprintf(buf, n, "command %.17g rad or angle %.17g rad is outside the command's range [%.17g, %.17g]",
                 s->command, s->angle, lo, hi);
        return buf;
    }
    if (!isfinite(s->slope)) return "the command's slope is not finite";
    const double tau = R(d, time_constant), rate = (s->command - s->angle) / tau;
    const struct { fmi2ValueReference vr; double expected; } outputs[] = {
        {VR_angle, s->angle}, {VR_rate, rate}, {VR_acceleration, (s->slope - rate) / tau}};
    for (size_t k = 0; k < sizeof outputs / sizeof outputs[0]; ++k) {
        const double got = d->real[outputs[k].vr - REAL_VR_BASE];
        if (got != outputs[k].expected) {
            snprintf(buf, n, "output %s = %.17g does not match the state it is computed from (%.17g)",
                     VARIABLE_NAMES[outputs[k].vr], got, outputs[k].expected);
            return buf;
        }
    }
    return NULL;
}

long model_input_derivative_bound(fmi2ValueReference vr, int order)
{
    (void)vr;
    (void)order;
    return -1;   /* can_interpolate_inputs = false: never asked */
}
