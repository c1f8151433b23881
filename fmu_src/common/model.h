/* The contract between the shared FMI 2.0 co-simulation wrapper (fmi2_wrapper.c)
 * and one model.  A model folder provides:
 *   model.toml     its variables and model description data (read by build_fmus.py,
 *                  which generates variables.h: value-reference enums, start values,
 *                  ranges, causality tables, MODEL_GUID, MODEL_IDENTIFIER);
 *   model_state.h  `typedef struct {...} ModelState;` plain data, no pointers: it is
 *                  copied byte for byte into FMU states and serialized;
 *   model.c        its physics: the four functions declared at the end of this file.
 * Every model has a Real parameter `dt` (its internal step, s). */
#ifndef ROBOFISH_MODEL_H
#define ROBOFISH_MODEL_H

#include <stdint.h>
#include "fmi2Functions.h"
#include "variables.h"
#include "model_state.h"

/* Everything that makes up an FMU state: plain data, memcpy-able. */
typedef struct {
    uint64_t steps;                        /* internal steps taken since start_time */
    double start_time;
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

/* ---- implemented by each model (model.c) ---- */

/* Set up the model's internal state from parameters, start values and inputs, and
 * compute the outputs at start_time.  Called when initialization mode is left (and
 * lazily when outputs are read during initialization); must be idempotent.
 * Returns fmi2Error (after fmu_log naming what is wrong) on invalid parameters. */
fmi2Status model_initialize(ModelInstance *comp, ModelData *d);

/* Advance `n` internal steps of length dt from time t (= start_time + steps*dt).
 * The wrapper has checked that the communication step is n*dt and increments
 * d->steps afterwards.  Outputs must be up to date on return.  Returns fmi2Error
 * (after fmu_log) when the state becomes invalid (NaN, divergence). */
fmi2Status model_do_step(ModelInstance *comp, ModelData *d, double t, uint64_t n, double dt);

/* Model-specific check of a Real value about to be set, beyond what the wrapper checks
 * generically (finite, inside min/max of model.toml).  Return NULL when acceptable,
 * else a message saying what was expected (e.g. "frequency > 0 Hz"). */
const char *model_check_real(const ModelData *d, fmi2ValueReference vr, fmi2Real value);

#endif
