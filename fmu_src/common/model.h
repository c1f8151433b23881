/* The contract between the shared co-simulation wrappers (fmi2_wrapper.c for FMI 2.0,
 * fmi3_wrapper.c for FMI 3.0) and one model.  A model folder provides:
 *   model.toml     its variables and model description data (read by build_fmus.py,
 *                  which generates variables.h: value-reference enums, start values,
 *                  ranges, causality tables, MODEL_GUID, MODEL_IDENTIFIER);
 *   model_state.h  `typedef struct {...} ModelState;` plain data, no pointers: it is
 *                  copied byte for byte into FMU states and serialized;
 *   model.c        its physics: the functions declared at the end of this file.
 * Every model has a Real parameter `dt` (its internal step, s). */
#ifndef ROBOFISH_MODEL_H
#define ROBOFISH_MODEL_H

#include <stdint.h>
/* The contract's types are FMI 2.0's (fmi2Status, fmi2Real, fmi2Integer, fmi2Boolean,
 * fmi2ValueReference) from its type-only header, which declares no function: the model
 * code is the same under either wrapper, and fmi3_wrapper.c maps FMI 3.0's types onto
 * them (the status codes OK..Fatal are numbered alike; Float64 is double, Int32 int,
 * Boolean stored as fmi2True/fmi2False).  Each wrapper includes its own fmiXFunctions.h. */
#include "fmi2FunctionTypes.h"
#include "variables.h"
#include "model_state.h"

/* The functions the wrapper and a model share are the only external symbols of an FMU
 * besides the fmi2 (or fmi3) functions.  Their names carry the model identifier (fmu_log is
 * Pike_fmu_log in the pike, NCPG_fmu_log in the N-CPG, ...), so that the sources/ of
 * several FMUs compile into one program (each with its FMI2_FUNCTION_PREFIX) without a
 * clash, and a binary built without -fvisibility=hidden never binds another FMU's
 * physics.  Code keeps writing the short names. */
#define ROBOFISH_JOIN_(model, name) model##_##name
#define ROBOFISH_JOIN(model, name) ROBOFISH_JOIN_(model, name)
#define fmu_log ROBOFISH_JOIN(MODEL_C_NAME, fmu_log)
#define fmu_warn_once ROBOFISH_JOIN(MODEL_C_NAME, fmu_warn_once)
#define model_initialize ROBOFISH_JOIN(MODEL_C_NAME, model_initialize)
#define model_do_step ROBOFISH_JOIN(MODEL_C_NAME, model_do_step)
#define model_check_real ROBOFISH_JOIN(MODEL_C_NAME, model_check_real)
#define model_check_state ROBOFISH_JOIN(MODEL_C_NAME, model_check_state)
#define model_input_derivative_bound ROBOFISH_JOIN(MODEL_C_NAME, model_input_derivative_bound)

/* Everything that makes up an FMU state: plain data, memcpy-able. */
typedef struct {
    uint64_t steps;                        /* whole internal steps (of dt) taken since start_time */
    double start_time;
    double partial_time;                   /* sum of the shorter last internal steps (s) */
    fmi2Real real[N_REAL];
    fmi2Integer integer[N_INTEGER + 1];    /* +1: a model may have none */
    fmi2Boolean boolean[N_BOOLEAN + 1];
    fmi2Real input_der1[N_REAL];           /* fmi2SetRealInputDerivatives, order 1 */
    fmi2Real input_der2[N_REAL];           /* order 2 */
    ModelState s;                          /* the model's own state */
} ModelData;

typedef struct ModelInstance ModelInstance;

/* Access to variables by name: R(d, amplitude_1), B(d, normalized), I(d, mode). */
#define R(d, name) ((d)->real[VR_##name])
#define B(d, name) ((d)->boolean[VR_##name - BOOLEAN_VR_BASE])
#define I(d, name) ((d)->integer[VR_##name - INTEGER_VR_BASE])

/* Log through the importer's callback.  Messages with status fmi2Error/fmi2Fatal are
 * always passed on; others only when their category is enabled. */
void fmu_log(ModelInstance *comp, fmi2Status status, const char *category,
             const char *fmt, ...)
#ifdef __GNUC__
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* A run has left the envelope the model was validated for.  The first time per
 * instance (until fmi2Reset) for each `kind` (0..31, the model's own numbering) the
 * message is logged with status fmi2Warning, category logStatusWarning, and fmi2Warning
 * is returned; afterwards nothing is logged and fmi2OK is returned.  The message should
 * stand on its own: the quantity, its value, the validated range, the time. */
fmi2Status fmu_warn_once(ModelInstance *comp, unsigned kind, const char *fmt, ...)
#ifdef __GNUC__
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* ---- implemented by each model (model.c) ---- */

/* Set up the model's internal state from parameters, start values and inputs, and
 * compute the outputs at start_time.  Called when initialization mode is left (and
 * lazily when outputs are read during initialization); must be idempotent.
 * Returns fmi2Error (after fmu_log naming what is wrong) on invalid parameters. */
fmi2Status model_initialize(ModelInstance *comp, ModelData *d);

/* Advance `n` internal steps from time t: the first n - 1 of length dt, the last of
 * length dt_last (0 < dt_last <= dt; dt_last == dt exactly when the communication step is
 * a whole multiple of dt), in all step_length(n, dt, dt_last) (1 <= n <=
 * MAX_INTERNAL_STEPS).  The wrapper advances its time afterwards.  Outputs must be up to
 * date on return.  Returns fmi2Error (after fmu_log) as soon as the state becomes invalid
 * (NaN, divergence): the wrapper then restores the ModelData from before the call.
 * Returns fmi2Warning when fmu_warn_once warned. */
fmi2Status model_do_step(ModelInstance *comp, ModelData *d, double t, uint64_t n, double dt, double dt_last);

/* The shortest communication step fmi2DoStep accepts, as a fraction of dt (1e-12 s at
 * dt = 1 ms). */
#define MIN_STEP_FRACTION 1e-9

/* The FMU's current time: start_time, the whole internal steps and the shorter ones. */
static inline double model_time(const ModelData *d) {
    return d->start_time + (double)d->steps * R(d, dt) + d->partial_time;
}

/* The communication step model_do_step takes: n * dt for whole steps (bit for bit what
 * it always was), else (n - 1) dt + dt_last. */
static inline double step_length(uint64_t n, double dt, double dt_last) {
    return dt_last == dt ? (double)n * dt : (double)(n - 1) * dt + dt_last;
}

/* The length of internal step i (0 <= i < n) of such a call. */
static inline double internal_step(uint64_t i, uint64_t n, double dt, double dt_last) {
    return i + 1 == n ? dt_last : dt;
}

/* Most internal steps one fmi2DoStep call takes (a longer communication step is
 * refused): 1e5 steps is about 0.1 s of CPU for the pike, h = 100 s at dt = 1 ms. */
#define MAX_INTERNAL_STEPS 100000u

/* Model-specific check of a Real value about to be set, beyond what the wrapper checks
 * generically (finite, inside min/max of model.toml).  Return NULL when acceptable,
 * else a message saying what was expected (e.g. "frequency > 0 Hz"). */
const char *model_check_real(const ModelData *d, fmi2ValueReference vr, fmi2Real value);

/* Check the model's own state d->s, and the outputs, of an FMU state that is about to be
 * restored (fmi2SetFMUstate, fmi2DeSerializeFMUstate), after the wrapper has checked
 * every variable as fmi2SetReal would (and every output against its declared range, if
 * any).  Called only for initialized states.  Everything the model itself can produce
 * must pass (after any sequence of calls: a tunable parameter or an input set since the
 * last step included); anything else that could make a later call misbehave or that
 * fmi2GetReal would hand out must not: non-finite values, values past the model's
 * divergence limits, outputs that copy or are a function of the state only and do not
 * match it, outputs outside what the declared parameter ranges allow, quantities derived
 * from the parameters that do not match them.  Return NULL when acceptable, else what is
 * wrong, naming the variable (the text may be written into buf, n bytes). */
const char *model_check_state(const ModelData *d, char *buf, size_t n);

/* The value reference of the Real variable whose declared range bounds the derivative
 * of order `order` (1 or 2) of Real input `vr` (fmi2SetRealInputDerivatives; the Pike's
 * theta[i] has dtheta[i] and ddtheta[i]), or -1 when no range is declared for it (the
 * wrapper then checks only that it is finite).  Called only with canInterpolateInputs. */
long model_input_derivative_bound(fmi2ValueReference vr, int order);

#endif
