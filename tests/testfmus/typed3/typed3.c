/* typed3: an FMI 3.0 co-simulation FMU for tests only, a variable of each type the
 * master handles, arrays among them (the FMI 3.0 sibling of typed/typed.c).
 *
 * Inputs  r_in (Float64, vr 1), i_in (Int32, vr 2), b_in (Boolean, vr 3), s_in (String,
 *         vr 4), x_in (Binary, vr 5), a_in (Float64[3], vr 6).
 * State   r_sum (Float64 output, vr 10) = integral of r_in; count (Int32 output, vr 12) =
 *         steps done; odd (Boolean output, vr 14) = count is odd.
 * Direct feedthrough: r_echo (vr 11) = 2 r_in + i_in; i_echo (vr 13) = i_in + count;
 *         b_echo (vr 15) = not b_in; s_echo (String, vr 16) = "<label>:<s_in>:<count>";
 *         x_echo (Binary, vr 17) = x_in reversed, then the byte count % 256;
 *         a_out (Float64[3], vr 18) = a_in[k] * (count + 1) + k; pair (Int32[2], vr 19) =
 *         {count, -i_in}.
 * Parameters label (String, vr 20, start "typed3"), discard_at (Float64, vr 21, start 1e300):
 *         a step that reaches discard_at integrates up to it and returns fmi3Discard with
 *         terminateSimulation = true and lastSuccessfulTime = discard_at (a step that ends
 *         exactly there is computed whole first).
 * Every call checks its instance, value references, counts and sizes: a wrong one returns
 * fmi3Error with a logged message and changes nothing.  FMU states can be taken, set,
 * serialized (a magic number and the size checked on the way back).  No global state. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define TOKEN "{b1c3e2a4-7d5f-4e8a-9c01-3f2e6d7a8b93}"
#define STR_MAX 128
#define BIN_MAX 64
#define MAGIC 0x54335950u

typedef struct {
    unsigned magic;
    double time, r_in, r_sum, discard_at, a_in[3];
    int i_in, b_in, count, terminated;
    char s_in[STR_MAX], label[STR_MAX];
    unsigned char x_in[BIN_MAX];
    size_t x_len;
} State;

typedef struct {
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    State s;
    char s_echo[3 * STR_MAX];
    unsigned char x_echo[BIN_MAX + 1];
    int initializing, initialized;
} Instance;

static fmi3Status error(Instance *m, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (m && m->logger) m->logger(m->env, fmi3Error, "logStatusError", buf);
    return fmi3Error;
}

#define INSTANCE(fn) Instance *m = instance; if (!m) return fmi3Error; (void)fn

static void defaults(State *s) {
    memset(s, 0, sizeof *s);
    s->magic = MAGIC;
    s->discard_at = 1e300;
    snprintf(s->label, sizeof s->label, "typed3");
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean on, size_t n, const fmi3String c[]) {
    INSTANCE("fmi3SetDebugLogging");
    (void)on; (void)n; (void)c;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging; (void)env; (void)log;
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                               fmi3Boolean logging, fmi3InstanceEnvironment env,
                                               fmi3LogMessageCallback log, fmi3ClockUpdateCallback cu,
                                               fmi3LockPreemptionCallback lp, fmi3UnlockPreemptionCallback up) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging; (void)env; (void)log; (void)cu; (void)lp; (void)up;
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean event_mode, fmi3Boolean early_return,
                                         const fmi3ValueReference req[], size_t n_req, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback update) {
    (void)name; (void)res; (void)visible; (void)logging; (void)early_return; (void)req; (void)update;
    if (!token || strcmp(token, TOKEN) != 0 || event_mode || n_req) return NULL;
    Instance *m = calloc(1, sizeof *m);
    if (!m) return NULL;
    m->logger = log;
    m->env = env;
    defaults(&m->s);
    return m;
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tol_defined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stop_defined, fmi3Float64 stop) {
    INSTANCE("fmi3EnterInitializationMode");
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    if (m->initialized || m->initializing) return error(m, "fmi3EnterInitializationMode: not allowed now");
    if (!isfinite(start)) return error(m, "fmi3EnterInitializationMode: startTime is not finite");
    m->s.time = start;
    m->initializing = 1;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    INSTANCE("fmi3ExitInitializationMode");
    if (!m->initializing) return error(m, "fmi3ExitInitializationMode: not in initialization mode");
    m->initializing = 0;
    m->initialized = 1;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) { INSTANCE("fmi3Terminate"); return fmi3OK; }

fmi3Status fmi3Reset(fmi3Instance instance) {
    INSTANCE("fmi3Reset");
    defaults(&m->s);
    m->initializing = m->initialized = 0;
    return fmi3OK;
}

/* ---------------------------------------------------------------- variables */

static size_t size_of(fmi3ValueReference vr) { return vr == 6 || vr == 18 ? 3 : vr == 19 ? 2 : 1; }

/* vr[] all of `kind` (Float64 1, Int32 2, Boolean 3, String 4, Binary 5) and nValues their sizes' sum. */
static int kind_of(fmi3ValueReference vr) {
    switch (vr) {
    case 0: case 1: case 6: case 10: case 11: case 18: case 21: return 1;
    case 2: case 12: case 13: case 19: return 2;
    case 3: case 14: case 15: return 3;
    case 4: case 16: case 20: return 4;
    case 5: case 17: return 5;
    default: return 0;
    }
}

static int refs_ok(Instance *m, const char *fn, const fmi3ValueReference vr[], size_t nvr, const void *values,
                   size_t n_values, int kind) {
    if (nvr && (!vr || !values)) { error(m, "%s: NULL arguments", fn); return 0; }
    size_t total = 0;
    for (size_t k = 0; k < nvr; k++) {
        if (kind_of(vr[k]) != kind) { error(m, "%s: %u is not a value reference of this type", fn, vr[k]); return 0; }
        total += size_of(vr[k]);
    }
    if (total != n_values) { error(m, "%s: %zu values expected, nValues = %zu", fn, total, n_values); return 0; }
    return 1;
}

static int can_get(Instance *m, const char *fn) {
    if (!m->initializing && !m->initialized) { error(m, "%s: before initialization", fn); return 0; }
    return 1;
}

static int settable(Instance *m, const char *fn, fmi3ValueReference vr) {
    if (vr >= 1 && vr <= 6) return 1;
    if ((vr == 20 || vr == 21) && !m->initialized) return 1;
    error(m, "%s: %u cannot be set now", fn, vr);
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[], size_t nv) {
    INSTANCE("fmi3GetFloat64");
    if (!can_get(m, "fmi3GetFloat64") || !refs_ok(m, "fmi3GetFloat64", vr, nvr, v, nv, 1)) return fmi3Error;
    size_t j = 0;
    for (size_t k = 0; k < nvr; k++) {
        switch (vr[k]) {
        case 0: v[j++] = m->s.time; break;
        case 1: v[j++] = m->s.r_in; break;
        case 6: for (int e = 0; e < 3; e++) v[j++] = m->s.a_in[e]; break;
        case 10: v[j++] = m->s.r_sum; break;
        case 11: v[j++] = 2.0 * m->s.r_in + m->s.i_in; break;
        case 18: for (int e = 0; e < 3; e++) v[j++] = m->s.a_in[e] * (m->s.count + 1) + e; break;
        default: v[j++] = m->s.discard_at; break;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[],
                          size_t nv) {
    INSTANCE("fmi3SetFloat64");
    if (!refs_ok(m, "fmi3SetFloat64", vr, nvr, v, nv, 1)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++)
        if (!settable(m, "fmi3SetFloat64", vr[k])) return fmi3Error;
    size_t j = 0;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == 1) m->s.r_in = v[j++];
        else if (vr[k] == 6) for (int e = 0; e < 3; e++) m->s.a_in[e] = v[j++];
        else m->s.discard_at = v[j++];
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 v[], size_t nv) {
    INSTANCE("fmi3GetInt32");
    if (!can_get(m, "fmi3GetInt32") || !refs_ok(m, "fmi3GetInt32", vr, nvr, v, nv, 2)) return fmi3Error;
    size_t j = 0;
    for (size_t k = 0; k < nvr; k++) {
        switch (vr[k]) {
        case 2: v[j++] = m->s.i_in; break;
        case 12: v[j++] = m->s.count; break;
        case 13: v[j++] = m->s.i_in + m->s.count; break;
        default: v[j++] = m->s.count; v[j++] = -m->s.i_in; break;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 v[], size_t nv) {
    INSTANCE("fmi3SetInt32");
    if (!refs_ok(m, "fmi3SetInt32", vr, nvr, v, nv, 2)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++)
        if (!settable(m, "fmi3SetInt32", vr[k])) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) m->s.i_in = v[k];
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean v[], size_t nv) {
    INSTANCE("fmi3GetBoolean");
    if (!can_get(m, "fmi3GetBoolean") || !refs_ok(m, "fmi3GetBoolean", vr, nvr, v, nv, 3)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++)
        v[k] = vr[k] == 3 ? m->s.b_in != 0 : vr[k] == 14 ? m->s.count % 2 == 1 : !m->s.b_in;
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean v[],
                          size_t nv) {
    INSTANCE("fmi3SetBoolean");
    if (!refs_ok(m, "fmi3SetBoolean", vr, nvr, v, nv, 3)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++)
        if (!settable(m, "fmi3SetBoolean", vr[k])) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) m->s.b_in = v[k] ? 1 : 0;
    return fmi3OK;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3String v[], size_t nv) {
    INSTANCE("fmi3GetString");
    if (!can_get(m, "fmi3GetString") || !refs_ok(m, "fmi3GetString", vr, nvr, v, nv, 4)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == 4) v[k] = m->s.s_in;
        else if (vr[k] == 20) v[k] = m->s.label;
        else {
            snprintf(m->s_echo, sizeof m->s_echo, "%s:%s:%d", m->s.label, m->s.s_in, m->s.count);
            v[k] = m->s_echo;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3String v[],
                         size_t nv) {
    INSTANCE("fmi3SetString");
    if (!refs_ok(m, "fmi3SetString", vr, nvr, v, nv, 4)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        if (!settable(m, "fmi3SetString", vr[k])) return fmi3Error;
        if (!v[k] || strlen(v[k]) >= STR_MAX) return error(m, "fmi3SetString: NULL or longer than %d bytes", STR_MAX - 1);
    }
    for (size_t k = 0; k < nvr; k++) snprintf(vr[k] == 4 ? m->s.s_in : m->s.label, STR_MAX, "%s", v[k]);
    return fmi3OK;
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                         fmi3Binary v[], size_t nv) {
    INSTANCE("fmi3GetBinary");
    if (!can_get(m, "fmi3GetBinary") || !refs_ok(m, "fmi3GetBinary", vr, nvr, v, nv, 5)) return fmi3Error;
    if (nvr && !sizes) return error(m, "fmi3GetBinary: valueSizes is NULL");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == 5) { v[k] = m->s.x_in; sizes[k] = m->s.x_len; continue; }
        for (size_t e = 0; e < m->s.x_len; e++) m->x_echo[e] = m->s.x_in[m->s.x_len - 1 - e];
        m->x_echo[m->s.x_len] = (unsigned char)(m->s.count % 256);
        v[k] = m->x_echo;
        sizes[k] = m->s.x_len + 1;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                         const fmi3Binary v[], size_t nv) {
    INSTANCE("fmi3SetBinary");
    if (!refs_ok(m, "fmi3SetBinary", vr, nvr, v, nv, 5)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        if (!settable(m, "fmi3SetBinary", vr[k])) return fmi3Error;
        if (!sizes || sizes[k] > BIN_MAX || (sizes[k] && !v[k]))
            return error(m, "fmi3SetBinary: no sizes, NULL data or longer than %d bytes", BIN_MAX);
    }
    for (size_t k = 0; k < nvr; k++) {
        if (sizes[k]) memcpy(m->s.x_in, v[k], sizes[k]);
        m->s.x_len = sizes[k];
    }
    return fmi3OK;
}

/* The types and calls this FMU has nothing for: fmi3Error, logged. */
#define NONE(fn, ...) fmi3Status fn(fmi3Instance instance, __VA_ARGS__) { \
        INSTANCE(#fn); return error(m, #fn ": not provided by typed3"); }
#define NONE_VALUES(fn, type) NONE(fn, const fmi3ValueReference vr[], size_t nvr, type values[], size_t nValues)
#define NONE0(fn) fmi3Status fn(fmi3Instance instance) { INSTANCE(#fn); return error(m, #fn ": not provided by typed3"); }
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
NONE_VALUES(fmi3GetFloat32, fmi3Float32)
NONE_VALUES(fmi3GetInt8, fmi3Int8)
NONE_VALUES(fmi3GetUInt8, fmi3UInt8)
NONE_VALUES(fmi3GetInt16, fmi3Int16)
NONE_VALUES(fmi3GetUInt16, fmi3UInt16)
NONE_VALUES(fmi3GetUInt32, fmi3UInt32)
NONE_VALUES(fmi3GetInt64, fmi3Int64)
NONE_VALUES(fmi3GetUInt64, fmi3UInt64)
NONE_VALUES(fmi3SetFloat32, const fmi3Float32)
NONE_VALUES(fmi3SetInt8, const fmi3Int8)
NONE_VALUES(fmi3SetUInt8, const fmi3UInt8)
NONE_VALUES(fmi3SetInt16, const fmi3Int16)
NONE_VALUES(fmi3SetUInt16, const fmi3UInt16)
NONE_VALUES(fmi3SetUInt32, const fmi3UInt32)
NONE_VALUES(fmi3SetInt64, const fmi3Int64)
NONE_VALUES(fmi3SetUInt64, const fmi3UInt64)
NONE(fmi3GetClock, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
NONE(fmi3SetClock, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
NONE(fmi3GetNumberOfVariableDependencies, fmi3ValueReference vr, size_t *n)
NONE(fmi3GetVariableDependencies, fmi3ValueReference d, size_t ed[], fmi3ValueReference i[], size_t ei[],
     fmi3DependencyKind k[], size_t n)
NONE(fmi3GetDirectionalDerivative, const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk,
     const fmi3Float64 s[], size_t ns, fmi3Float64 r[], size_t nr)
NONE(fmi3GetAdjointDerivative, const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk,
     const fmi3Float64 s[], size_t ns, fmi3Float64 r[], size_t nr)
NONE0(fmi3EnterConfigurationMode)
NONE0(fmi3ExitConfigurationMode)
NONE(fmi3GetIntervalDecimal, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 i[], fmi3IntervalQualifier q[])
NONE(fmi3GetIntervalFraction, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 c[], fmi3UInt64 r[],
     fmi3IntervalQualifier q[])
NONE(fmi3GetShiftDecimal, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 s[])
NONE(fmi3GetShiftFraction, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 c[], fmi3UInt64 r[])
NONE(fmi3SetIntervalDecimal, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 i[])
NONE(fmi3SetIntervalFraction, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 c[], const fmi3UInt64 r[])
NONE(fmi3SetShiftDecimal, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 s[])
NONE(fmi3SetShiftFraction, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 c[], const fmi3UInt64 r[])
NONE0(fmi3EvaluateDiscreteStates)
NONE(fmi3UpdateDiscreteStates, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *c, fmi3Boolean *d, fmi3Boolean *e,
     fmi3Float64 *f)
NONE0(fmi3EnterEventMode)
NONE0(fmi3EnterStepMode)
NONE(fmi3GetOutputDerivatives, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 o[], fmi3Float64 v[], size_t n)
NONE0(fmi3EnterContinuousTimeMode)
NONE(fmi3CompletedIntegratorStep, fmi3Boolean nsp, fmi3Boolean *e, fmi3Boolean *t)
NONE(fmi3SetTime, fmi3Float64 t)
NONE(fmi3SetContinuousStates, const fmi3Float64 x[], size_t n)
NONE(fmi3GetContinuousStateDerivatives, fmi3Float64 d[], size_t n)
NONE(fmi3GetEventIndicators, fmi3Float64 e[], size_t n)
NONE(fmi3GetContinuousStates, fmi3Float64 x[], size_t n)
NONE(fmi3GetNominalsOfContinuousStates, fmi3Float64 x[], size_t n)
NONE(fmi3GetNumberOfEventIndicators, size_t *n)
NONE(fmi3GetNumberOfContinuousStates, size_t *n)
NONE(fmi3ActivateModelPartition, fmi3ValueReference c, fmi3Float64 t)
#if defined(__GNUC__)
#pragma GCC diagnostic warning "-Wunused-parameter"
#endif

/* ---------------------------------------------------------------- FMU states */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    INSTANCE("fmi3GetFMUState");
    if (!state) return error(m, "fmi3GetFMUState: FMUState is NULL");
    if (!*state) *state = malloc(sizeof(State));
    if (!*state) return error(m, "fmi3GetFMUState: out of memory");
    memcpy(*state, &m->s, sizeof(State));
    return fmi3OK;
}

static int state_ok(Instance *m, const char *fn, const void *state) {
    if (!state || ((const State *)state)->magic != MAGIC) { error(m, "%s: not a typed3 FMU state", fn); return 0; }
    return 1;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    INSTANCE("fmi3SetFMUState");
    if (!state_ok(m, "fmi3SetFMUState", state)) return fmi3Error;
    memcpy(&m->s, state, sizeof(State));
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    INSTANCE("fmi3FreeFMUState");
    if (!state) return error(m, "fmi3FreeFMUState: FMUState is NULL");
    free(*state);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    INSTANCE("fmi3SerializedFMUStateSize");
    if (!size || !state_ok(m, "fmi3SerializedFMUStateSize", state)) return fmi3Error;
    *size = sizeof(State);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte out[], size_t size) {
    INSTANCE("fmi3SerializeFMUState");
    if (!out || size < sizeof(State) || !state_ok(m, "fmi3SerializeFMUState", state))
        return error(m, "fmi3SerializeFMUState: bad arguments");
    memcpy(out, state, sizeof(State));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte in[], size_t size, fmi3FMUState *state) {
    INSTANCE("fmi3DeserializeFMUState");
    State tmp;
    if (!in || !state || size != sizeof(State)) return error(m, "fmi3DeserializeFMUState: %zu bytes is no typed3 state", size);
    memcpy(&tmp, in, sizeof tmp);
    if (!state_ok(m, "fmi3DeserializeFMUState", &tmp) || tmp.x_len > BIN_MAX) return fmi3Error;
    tmp.s_in[STR_MAX - 1] = tmp.label[STR_MAX - 1] = '\0';
    if (!*state) *state = malloc(sizeof(State));
    if (!*state) return error(m, "fmi3DeserializeFMUState: out of memory");
    memcpy(*state, &tmp, sizeof tmp);
    return fmi3OK;
}

/* ---------------------------------------------------------------- stepping */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean nsp, fmi3Boolean *event,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    INSTANCE("fmi3DoStep");
    (void)nsp;
    if (!event || !terminate || !early || !last) return error(m, "fmi3DoStep: NULL output arguments");
    *event = *terminate = *early = fmi3False;
    *last = m->s.time;
    if (!m->initialized) return error(m, "fmi3DoStep: not initialized");
    if (m->s.terminated) return error(m, "fmi3DoStep: the FMU has terminated (it returned fmi3Discard)");
    if (!(h > 0)) return error(m, "fmi3DoStep: communicationStepSize must be > 0");
    if (fabs(t - m->s.time) > 1e-9 * fmax(1.0, fabs(t)))
        return error(m, "fmi3DoStep: currentCommunicationPoint = %.17g s, but the FMU is at %.17g s", t, m->s.time);
    double tol = 1e-9 * fmax(1.0, fabs(m->s.discard_at));
    if (t + h >= m->s.discard_at - tol) {
        int whole = fabs(t + h - m->s.discard_at) <= tol;
        double part = whole ? h : fmax(0.0, m->s.discard_at - t);
        m->s.r_sum += m->s.r_in * part;
        m->s.count += whole;
        m->s.time = whole ? t + h : t + part;
        m->s.terminated = 1;
        *terminate = fmi3True;
        *last = m->s.time;
        if (m->logger) m->logger(m->env, fmi3Discard, "logStatusDiscard", "typed3: reached discard_at");
        return fmi3Discard;
    }
    m->s.r_sum += m->s.r_in * h;
    m->s.count += 1;
    m->s.time = t + h;
    *last = m->s.time;
    return fmi3OK;
}
