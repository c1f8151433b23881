/* The master's stepping loop in C: the uninterrupted stretch of communication steps
 * between hooks, calling each FMU's fmi2SetReal / fmi2SetRealInputDerivatives /
 * fmi2DoStep / fmi2GetReal through the entry points the master already holds, on its
 * `signals` array.  The same calls, in the same order, with the same arguments as the
 * Python loop of robofish_cosim/cosim/plan.py (`stepping_loop`), so that the signals are
 * bit-identical: t = t0 + (k0 + k) h is computed as Python does (no contraction into an
 * FMA: built with -ffp-contract=off).  It makes no other calls: a plan with non-Real
 * inputs or outputs steps in Python (native_kernel.py decides).
 *
 * Several systems in one call (`rf_step_systems`): a batched env steps N fish with one
 * call per stretch.  No global state: everything is in the caller's structs. */
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include "fmi2Functions.h"

#define RF_KERNEL_ABI 2

/* what failed (RfFailure.what) */
enum { RF_OK = 0, RF_SET_REAL = 1, RF_SET_DERIVATIVES = 2, RF_DO_STEP = 3, RF_GET_REAL = 4, RF_BAD_ARGUMENT = 5 };

/* One FMU in one phase of a step (Gauss-Seidel: one entry per FMU, set and step;
 * Jacobi: the set entries of every FMU, then the step entries), as plan.py's entries. */
typedef struct {
    int32_t fmu_index;
    int32_t set_inputs;              /* fmi2SetReal of the inputs before the step */
    int32_t set_derivatives;         /* fmi2SetRealInputDerivatives where der_active[fmu_index] */
    int32_t stepping;                /* fmi2DoStep, then fmi2GetReal of the outputs */
    void *component;
    fmi2SetRealTYPE *set_real;
    fmi2SetRealInputDerivativesTYPE *set_real_input_derivatives;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    const intptr_t *gather;          /* positions in signals copied into gather_buf (NULL: in place) */
    size_t n_gather;
    double *gather_buf;
    const fmi2ValueReference *in_vr;
    size_t n_in;
    const double *in_values;         /* into signals or gather_buf */
    const fmi2ValueReference *der_vr;
    size_t n_der;
    const fmi2Integer *der_order;
    const double *der_values;
    const fmi2ValueReference *out_vr;
    size_t n_out;
    double *out_values;              /* into signals */
} RfEntry;

/* One system's stretch of steps. */
typedef struct {
    const RfEntry *entries;
    size_t n_entries;
    const int32_t *der_active;       /* per FMU (indexed by fmu_index) */
    const double *signals;
    size_t n_signals;
    int64_t k0;                      /* step k (0 <= k < n) starts at t0 + (k0 + k) h */
    int64_t n;
    double t0;
    double h;
    double *record;                  /* NULL, or n rows of n_signals: signals after each step */
    int32_t no_set_prior;
    int64_t *completed;              /* NULL, or counted up after each complete step (the caller's tally) */
} RfStretch;

/* Where a stretch stopped: steps complete, and what failed (what = RF_OK: nothing). */
typedef struct {
    int64_t steps_done;
    int32_t fmu_index;
    int32_t what;
    int32_t status;
} RfFailure;

int rf_kernel_abi(void) { return RF_KERNEL_ABI; }

static int fail(RfFailure *f, int64_t k, int32_t fmu, int32_t what, int32_t status) {
    f->steps_done = k;
    f->fmu_index = fmu;
    f->what = what;
    f->status = status;
    return 1;
}

/* Steps one system; returns 0 when all n steps are done, 1 on a failed call (fail says
 * which step, FMU, call and status; the steps before it are complete). */
int rf_step(const RfStretch *s, RfFailure *failure) {
    if (!s || !failure)
        return 1;
    memset(failure, 0, sizeof *failure);
    if (s->n < 0 || (s->n > 0 && (!s->entries || !s->signals || !s->der_active)))
        return fail(failure, 0, -1, RF_BAD_ARGUMENT, 0);
    const fmi2Boolean no_set_prior = s->no_set_prior ? fmi2True : fmi2False;
    for (int64_t k = 0; k < s->n; k++) {
        const double t = s->t0 + (double)(s->k0 + k) * s->h;
        for (size_t e = 0; e < s->n_entries; e++) {
            const RfEntry *p = &s->entries[e];
            fmi2Status st;
            if (p->set_inputs) {
                for (size_t j = 0; j < p->n_gather; j++)
                    p->gather_buf[j] = s->signals[p->gather[j]];
                st = p->set_real(p->component, p->in_vr, p->n_in, p->in_values);
                if (st > fmi2Warning)
                    return fail(failure, k, p->fmu_index, RF_SET_REAL, st);
            }
            if (p->set_derivatives && s->der_active[p->fmu_index]) {
                st = p->set_real_input_derivatives(p->component, p->der_vr, p->n_der, p->der_order, p->der_values);
                if (st > fmi2Warning)
                    return fail(failure, k, p->fmu_index, RF_SET_DERIVATIVES, st);
            }
            if (p->stepping) {
                st = p->do_step(p->component, t, s->h, no_set_prior);
                if (st > fmi2Warning)
                    return fail(failure, k, p->fmu_index, RF_DO_STEP, st);
                st = p->get_real(p->component, p->out_vr, p->n_out, p->out_values);
                if (st > fmi2Warning)
                    return fail(failure, k, p->fmu_index, RF_GET_REAL, st);
            }
        }
        if (s->record)
            memcpy(s->record + (size_t)k * s->n_signals, s->signals, s->n_signals * sizeof(double));
        if (s->completed)
            (*s->completed)++;
    }
    failure->steps_done = s->n;
    return 0;
}

/* Steps each of `count` systems its stretch, one after the other; failures[i] says
 * where system i stopped.  Returns the number of systems that failed. */
int rf_step_systems(const RfStretch *stretches, size_t count, RfFailure *failures) {
    if (!stretches || !failures)
        return (int)count;
    int failed = 0;
    for (size_t i = 0; i < count; i++)
        failed += rf_step(&stretches[i], &failures[i]);
    return failed;
}

#ifndef RF_KERNEL_SOURCE_SHA256
#define RF_KERNEL_SOURCE_SHA256 "unknown"
#endif
/* The SHA-256 of this file as built (fmu_build/native_kernel.py): the master runs a
 * library only when it is the checkout's source. */
const char *rf_kernel_source_sha256(void) { return RF_KERNEL_SOURCE_SHA256; }
