/* Shared FMI 2.0 co-simulation wrapper: every fmi2* entry point, the instance state
 * machine, argument checks, logging, variable access and FMU states.  A model supplies
 * only its physics (model.h).  No global mutable state: everything lives in the
 * ModelInstance that fmi2Instantiate returns. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

typedef enum {
    S_INSTANTIATED = 1 << 0,
    S_INITIALIZATION = 1 << 1,
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3,
    S_TERMINATED = 1 << 4,
    S_ERROR = 1 << 5,
    S_FATAL = 1 << 6
} FmuState;

#define ANY_STATE (S_INSTANTIATED | S_INITIALIZATION | S_STEP_COMPLETE | S_STEP_FAILED | \
                   S_TERMINATED | S_ERROR)
#define CAN_GET (S_INITIALIZATION | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)

enum { LOG_EVENTS, LOG_WARNING, LOG_ERROR, LOG_FATAL, LOG_ALL, N_LOG_CATEGORIES };
static const char *const LOG_CATEGORY_NAMES[N_LOG_CATEGORIES] = {
    "logEvents", "logStatusWarning", "logStatusError", "logStatusFatal", "logAll"};

struct ModelInstance {
    ModelData d;
    FmuState state;
    int initialized;          /* model_initialize ran since the last parameter change */
    int logging_on;
    int log_enabled[N_LOG_CATEGORIES];
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    double stop_time;
    int stop_time_defined;
};

/* What fmi2GetFMUstate hands out. */
typedef struct {
    uint32_t magic;
    FmuState state;
    int initialized;
    ModelData d;
} FmuSnapshot;

#define SNAPSHOT_MAGIC 0x52464d55u  /* "RFMU" */
#define SERIAL_HEADER_LEN 64        /* magic + size + GUID, zero padded */

/* Format, escape and pass one message to the importer's logger.  Importers bound from
 * languages without varargs (fmpy, libcosim's Python side) receive only the format
 * argument: the formatted text goes there, with '%' escaped. */
static void log_message(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *name,
                        fmi2Status status, const char *category, const char *fmt, va_list ap) {
    char buf[1024], escaped[2048];
    vsnprintf(buf, sizeof buf, fmt, ap);
    size_t j = 0;
    for (size_t i = 0; buf[i] && j + 2 < sizeof escaped; i++) {
        if (buf[i] == '%') escaped[j++] = '%';
        escaped[j++] = buf[i];
    }
    escaped[j] = '\0';
    logger(env, name, status, category, escaped);
}

static void log_instantiate_error(fmi2CallbackLogger logger, fmi2ComponentEnvironment env,
                                  const char *name, const char *fmt, ...) {
    if (!logger) return;
    va_list ap;
    va_start(ap, fmt);
    log_message(logger, env, name, fmi2Error, "logStatusError", fmt, ap);
    va_end(ap);
}

void fmu_log(ModelInstance *comp, fmi2Status status, const char *category, const char *fmt, ...) {
    if (!comp || !comp->logger) return;
    int always = status == fmi2Error || status == fmi2Fatal;
    if (!always) {
        int cat = status == fmi2Warning ? LOG_WARNING : LOG_EVENTS;
        if (!comp->logging_on || !(comp->log_enabled[cat] || comp->log_enabled[LOG_ALL])) return;
    }
    va_list ap;
    va_start(ap, fmt);
    log_message(comp->logger, comp->env, comp->name, status, category, fmt, ap);
    va_end(ap);
}

#define LOG_ERR(comp, ...) fmu_log((comp), fmi2Error, "logStatusError", __VA_ARGS__)

/* Refuse a call in a state that does not allow it. */
static int allowed(ModelInstance *comp, const char *fn, int states) {
    if (!comp) return 0;
    if (comp->state & states) return 1;
    const char *name = "unknown";
    switch (comp->state) {
    case S_INSTANTIATED: name = "instantiated"; break;
    case S_INITIALIZATION: name = "initialization mode"; break;
    case S_STEP_COMPLETE: name = "step complete"; break;
    case S_STEP_FAILED: name = "step failed"; break;
    case S_TERMINATED: name = "terminated"; break;
    case S_ERROR: name = "error"; break;
    case S_FATAL: name = "fatal"; break;
    }
    LOG_ERR(comp, "%s: not allowed in state '%s'", fn, name);
    return 0;
}

static fmi2Status fail(ModelInstance *comp) {
    if (comp->state != S_FATAL) comp->state = S_ERROR;
    return fmi2Error;
}

static const char *vr_name(fmi2ValueReference vr) {
    return vr < N_VARIABLES ? VARIABLE_NAMES[vr] : "?";
}

static void set_start_values(ModelData *d) {
    memset(d, 0, sizeof *d);
    memcpy(d->real, REAL_START, sizeof d->real);
#if N_INTEGER > 0
    memcpy(d->integer, INTEGER_START, sizeof(fmi2Integer) * N_INTEGER);
#endif
#if N_BOOLEAN > 0
    memcpy(d->boolean, BOOLEAN_START, sizeof(fmi2Boolean) * N_BOOLEAN);
#endif
}

static fmi2Status ensure_initialized(ModelInstance *comp) {
    if (comp->initialized) return fmi2OK;
    fmi2Status s = model_initialize(comp, &comp->d);
    if (s > fmi2Warning) return s;
    comp->initialized = 1;
    return s;
}

/* ---------------------------------------------------------------- lifecycle */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    const char *iname = instanceName ? instanceName : "?";
#define INST_FAIL(...) do { log_instantiate_error(logger, env, iname, __VA_ARGS__); return NULL; } while (0)
    if (!instanceName || !*instanceName) INST_FAIL("fmi2Instantiate: instanceName must be a non-empty string");
    if (fmuType != fmi2CoSimulation) INST_FAIL("fmi2Instantiate: %s supports only fmi2CoSimulation", MODEL_IDENTIFIER);
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0)
        INST_FAIL("fmi2Instantiate: GUID '%s' does not match this binary's '%s'", fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
#undef INST_FAIL
    ModelInstance *comp = calloc(1, sizeof *comp);
    if (!comp) return NULL;
    comp->name = malloc(strlen(instanceName) + 1);
    if (!comp->name) { free(comp); return NULL; }
    strcpy(comp->name, instanceName);
    comp->logger = logger;
    comp->env = env;
    comp->logging_on = loggingOn ? 1 : 0;
    for (int i = 0; i < N_LOG_CATEGORIES; i++) comp->log_enabled[i] = 1;
    comp->log_enabled[LOG_ALL] = 0;
    set_start_values(&comp->d);
    comp->state = S_INSTANTIATED;
    return comp;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *comp = c;
    if (!comp) return;
    free(comp->name);
    free(comp);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SetDebugLogging", ANY_STATE)) return fmi2Error;
    if (nCategories > 0 && !categories) { LOG_ERR(comp, "fmi2SetDebugLogging: categories is NULL"); return fmi2Error; }
    comp->logging_on = loggingOn ? 1 : 0;
    if (nCategories == 0) {
        for (int i = 0; i < N_LOG_CATEGORIES; i++) comp->log_enabled[i] = loggingOn ? 1 : 0;
        return fmi2OK;
    }
    for (size_t k = 0; k < nCategories; k++) {
        int found = 0;
        for (int i = 0; i < N_LOG_CATEGORIES; i++) {
            if (categories[k] && strcmp(categories[k], LOG_CATEGORY_NAMES[i]) == 0) {
                comp->log_enabled[i] = loggingOn ? 1 : 0;
                found = 1;
            }
        }
        if (!found) {
            LOG_ERR(comp, "fmi2SetDebugLogging: unknown log category '%s'", categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *comp = c;
    (void)toleranceDefined;
    (void)tolerance;
    if (!allowed(comp, "fmi2SetupExperiment", S_INSTANTIATED)) return fmi2Error;
    if (!isfinite(startTime)) { LOG_ERR(comp, "fmi2SetupExperiment: startTime = %g is not finite", startTime); return fmi2Error; }
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        LOG_ERR(comp, "fmi2SetupExperiment: stopTime = %g must be finite and >= startTime = %g", stopTime, startTime);
        return fmi2Error;
    }
    comp->d.start_time = startTime;
    comp->stop_time = stopTime;
    comp->stop_time_defined = stopTimeDefined ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2EnterInitializationMode", S_INSTANTIATED)) return fmi2Error;
    comp->state = S_INITIALIZATION;
    comp->initialized = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2ExitInitializationMode", S_INITIALIZATION)) return fmi2Error;
    fmi2Status s = ensure_initialized(comp);
    if (s > fmi2Warning) return fail(comp);
    comp->state = S_STEP_COMPLETE;
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED)) return fmi2Error;
    comp->state = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2Reset", ANY_STATE)) return fmi2Error;
    set_start_values(&comp->d);
    comp->initialized = 0;
    comp->stop_time_defined = 0;
    comp->state = S_INSTANTIATED;
    return fmi2OK;
}

/* ---------------------------------------------------------------- variables */

#define CHECK_ARRAYS(fn)                                                                  \
    do {                                                                                  \
        if (nvr > 0 && (!vr || !value)) {                                                 \
            LOG_ERR(comp, fn ": vr or value is NULL for nvr = %zu", nvr);                 \
            return fmi2Error;                                                             \
        }                                                                                 \
    } while (0)

/* Index of a value reference inside its type's array, or -1. */
static long type_index(fmi2ValueReference vr, unsigned base, unsigned n) {
    return (vr >= base && vr < base + n) ? (long)(vr - base) : -1;
}

static int settable(ModelInstance *comp, const char *fn, fmi2ValueReference vr) {
    int causality = VARIABLE_CAUSALITY[vr], variability = VARIABLE_VARIABILITY[vr];
    if (causality == CAUSALITY_INPUT) return 1;
    if (causality == CAUSALITY_PARAMETER) {
        if (variability == VARIABILITY_TUNABLE) return 1;
        if (variability == VARIABILITY_FIXED && (comp->state & (S_INSTANTIATED | S_INITIALIZATION))) return 1;
        LOG_ERR(comp, "%s: parameter '%s' (vr %u) is fixed and can only be set before initialization ends", fn, vr_name(vr), vr);
        return 0;
    }
    LOG_ERR(comp, "%s: variable '%s' (vr %u) is not an input or parameter and cannot be set", fn, vr_name(vr), vr);
    return 0;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetReal", CAN_GET)) return fmi2Error;
    CHECK_ARRAYS("fmi2GetReal");
    if (comp->state == S_INITIALIZATION && ensure_initialized(comp) > fmi2Warning) return fail(comp);
    for (size_t k = 0; k < nvr; k++) {
        long i = type_index(vr[k], REAL_VR_BASE, N_REAL);
        if (i < 0) { LOG_ERR(comp, "fmi2GetReal: %u is not the value reference of a Real variable", vr[k]); return fmi2Error; }
        value[k] = comp->d.real[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SetReal", S_INSTANTIATED | S_INITIALIZATION | S_STEP_COMPLETE)) return fmi2Error;
    CHECK_ARRAYS("fmi2SetReal");
    /* Check everything before storing anything: a refused call changes nothing. */
    for (size_t k = 0; k < nvr; k++) {
        long i = type_index(vr[k], REAL_VR_BASE, N_REAL);
        if (i < 0) { LOG_ERR(comp, "fmi2SetReal: %u is not the value reference of a Real variable", vr[k]); return fmi2Error; }
        if (!settable(comp, "fmi2SetReal", vr[k])) return fmi2Error;
        double v = value[k];
        if (!isfinite(v)) { LOG_ERR(comp, "fmi2SetReal: %s = %g is not a finite number", vr_name(vr[k]), v); return fmi2Error; }
        if (v < REAL_MIN[i] || v > REAL_MAX[i]) {
            LOG_ERR(comp, "fmi2SetReal: %s = %.17g is outside its range [%.17g, %.17g]", vr_name(vr[k]), v, REAL_MIN[i], REAL_MAX[i]);
            return fmi2Error;
        }
        const char *why = model_check_real(&comp->d, vr[k], v);
        if (why) { LOG_ERR(comp, "fmi2SetReal: %s = %.17g rejected: expected %s", vr_name(vr[k]), v, why); return fmi2Error; }
    }
    for (size_t k = 0; k < nvr; k++) {
        long i = vr[k] - REAL_VR_BASE;
        comp->d.real[i] = value[k];
        if (VARIABLE_CAUSALITY[vr[k]] == CAUSALITY_PARAMETER && comp->state != S_STEP_COMPLETE) comp->initialized = 0;
    }
    if (comp->state == S_INITIALIZATION) comp->initialized = 0;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetInteger", CAN_GET)) return fmi2Error;
    CHECK_ARRAYS("fmi2GetInteger");
    if (comp->state == S_INITIALIZATION && ensure_initialized(comp) > fmi2Warning) return fail(comp);
    for (size_t k = 0; k < nvr; k++) {
        long i = type_index(vr[k], INTEGER_VR_BASE, N_INTEGER);
        if (i < 0) { LOG_ERR(comp, "fmi2GetInteger: %u is not the value reference of an Integer variable", vr[k]); return fmi2Error; }
        value[k] = comp->d.integer[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SetInteger", S_INSTANTIATED | S_INITIALIZATION | S_STEP_COMPLETE)) return fmi2Error;
    CHECK_ARRAYS("fmi2SetInteger");
    for (size_t k = 0; k < nvr; k++) {
        if (type_index(vr[k], INTEGER_VR_BASE, N_INTEGER) < 0) { LOG_ERR(comp, "fmi2SetInteger: %u is not the value reference of an Integer variable", vr[k]); return fmi2Error; }
        if (!settable(comp, "fmi2SetInteger", vr[k])) return fmi2Error;
    }
    for (size_t k = 0; k < nvr; k++) comp->d.integer[vr[k] - INTEGER_VR_BASE] = value[k];
    if (comp->state != S_STEP_COMPLETE) comp->initialized = 0;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetBoolean", CAN_GET)) return fmi2Error;
    CHECK_ARRAYS("fmi2GetBoolean");
    if (comp->state == S_INITIALIZATION && ensure_initialized(comp) > fmi2Warning) return fail(comp);
    for (size_t k = 0; k < nvr; k++) {
        long i = type_index(vr[k], BOOLEAN_VR_BASE, N_BOOLEAN);
        if (i < 0) { LOG_ERR(comp, "fmi2GetBoolean: %u is not the value reference of a Boolean variable", vr[k]); return fmi2Error; }
        value[k] = comp->d.boolean[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SetBoolean", S_INSTANTIATED | S_INITIALIZATION | S_STEP_COMPLETE)) return fmi2Error;
    CHECK_ARRAYS("fmi2SetBoolean");
    for (size_t k = 0; k < nvr; k++) {
        if (type_index(vr[k], BOOLEAN_VR_BASE, N_BOOLEAN) < 0) { LOG_ERR(comp, "fmi2SetBoolean: %u is not the value reference of a Boolean variable", vr[k]); return fmi2Error; }
        if (!settable(comp, "fmi2SetBoolean", vr[k])) return fmi2Error;
    }
    for (size_t k = 0; k < nvr; k++) comp->d.boolean[vr[k] - BOOLEAN_VR_BASE] = value[k] ? fmi2True : fmi2False;
    if (comp->state != S_STEP_COMPLETE) comp->initialized = 0;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ModelInstance *comp = c;
    (void)value;
    if (!allowed(comp, "fmi2GetString", CAN_GET)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERR(comp, "fmi2GetString: %s has no String variables (vr %u)", MODEL_IDENTIFIER, vr ? vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ModelInstance *comp = c;
    (void)value;
    if (!allowed(comp, "fmi2SetString", S_INSTANTIATED | S_INITIALIZATION | S_STEP_COMPLETE)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERR(comp, "fmi2SetString: %s has no String variables (vr %u)", MODEL_IDENTIFIER, vr ? vr[0] : 0u);
    return fmi2Error;
}

/* ---------------------------------------------------------------- FMU states */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetFMUstate", ANY_STATE & ~S_ERROR)) return fmi2Error;
    if (!FMUstate) { LOG_ERR(comp, "fmi2GetFMUstate: FMUstate is NULL"); return fmi2Error; }
    FmuSnapshot *snap = *FMUstate;
    if (!snap) {
        snap = malloc(sizeof *snap);
        if (!snap) { LOG_ERR(comp, "fmi2GetFMUstate: out of memory"); return fmi2Error; }
    } else if (snap->magic != SNAPSHOT_MAGIC) {
        LOG_ERR(comp, "fmi2GetFMUstate: *FMUstate is not an FMU state of %s", MODEL_IDENTIFIER);
        return fmi2Error;
    }
    snap->magic = SNAPSHOT_MAGIC;
    snap->state = comp->state;
    snap->initialized = comp->initialized;
    snap->d = comp->d;
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SetFMUstate", ANY_STATE & ~S_ERROR)) return fmi2Error;
    const FmuSnapshot *snap = FMUstate;
    if (!snap || snap->magic != SNAPSHOT_MAGIC) { LOG_ERR(comp, "fmi2SetFMUstate: not an FMU state of %s", MODEL_IDENTIFIER); return fmi2Error; }
    comp->d = snap->d;
    comp->state = snap->state;
    comp->initialized = snap->initialized;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2FreeFMUstate", ANY_STATE)) return fmi2Error;
    if (!FMUstate) { LOG_ERR(comp, "fmi2FreeFMUstate: FMUstate is NULL"); return fmi2Error; }
    FmuSnapshot *snap = *FMUstate;
    if (snap && snap->magic != SNAPSHOT_MAGIC) { LOG_ERR(comp, "fmi2FreeFMUstate: not an FMU state of %s", MODEL_IDENTIFIER); return fmi2Error; }
    if (snap) snap->magic = 0;
    free(snap);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SerializedFMUstateSize", ANY_STATE)) return fmi2Error;
    const FmuSnapshot *snap = FMUstate;
    if (!snap || snap->magic != SNAPSHOT_MAGIC || !size) { LOG_ERR(comp, "fmi2SerializedFMUstateSize: invalid FMU state or size pointer"); return fmi2Error; }
    *size = SERIAL_HEADER_LEN + sizeof(FmuSnapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SerializeFMUstate", ANY_STATE)) return fmi2Error;
    const FmuSnapshot *snap = FMUstate;
    if (!snap || snap->magic != SNAPSHOT_MAGIC || !serializedState) { LOG_ERR(comp, "fmi2SerializeFMUstate: invalid FMU state or buffer"); return fmi2Error; }
    size_t need = SERIAL_HEADER_LEN + sizeof(FmuSnapshot);
    if (size < need) { LOG_ERR(comp, "fmi2SerializeFMUstate: buffer of %zu bytes is smaller than the %zu needed", size, need); return fmi2Error; }
    char header[SERIAL_HEADER_LEN] = {0};
    snprintf(header, sizeof header, "RFMU %zu %s", sizeof(FmuSnapshot), MODEL_GUID);
    memcpy(serializedState, header, SERIAL_HEADER_LEN);
    memcpy(serializedState + SERIAL_HEADER_LEN, snap, sizeof *snap);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2DeSerializeFMUstate", ANY_STATE)) return fmi2Error;
    if (!serializedState || !FMUstate) { LOG_ERR(comp, "fmi2DeSerializeFMUstate: serializedState or FMUstate is NULL"); return fmi2Error; }
    char header[SERIAL_HEADER_LEN] = {0};
    snprintf(header, sizeof header, "RFMU %zu %s", sizeof(FmuSnapshot), MODEL_GUID);
    if (size != SERIAL_HEADER_LEN + sizeof(FmuSnapshot) || memcmp(serializedState, header, SERIAL_HEADER_LEN) != 0) {
        LOG_ERR(comp, "fmi2DeSerializeFMUstate: the %zu bytes are not a serialized state of this %s build (GUID %s)", size, MODEL_IDENTIFIER, MODEL_GUID);
        return fmi2Error;
    }
    FmuSnapshot *snap = *FMUstate;
    if (snap && snap->magic != SNAPSHOT_MAGIC) { LOG_ERR(comp, "fmi2DeSerializeFMUstate: *FMUstate is not an FMU state of %s", MODEL_IDENTIFIER); return fmi2Error; }
    if (!snap) {
        snap = malloc(sizeof *snap);
        if (!snap) { LOG_ERR(comp, "fmi2DeSerializeFMUstate: out of memory"); return fmi2Error; }
    }
    memcpy(snap, serializedState + SERIAL_HEADER_LEN, sizeof *snap);
    if (snap->magic != SNAPSHOT_MAGIC) {
        free(snap);
        LOG_ERR(comp, "fmi2DeSerializeFMUstate: corrupt state");
        return fmi2Error;
    }
    *FMUstate = snap;
    return fmi2OK;
}

/* ---------------------------------------------------------------- derivatives */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    ModelInstance *comp = c;
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    if (!allowed(comp, "fmi2GetDirectionalDerivative", ANY_STATE)) return fmi2Error;
    LOG_ERR(comp, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SetRealInputDerivatives", S_INSTANTIATED | S_INITIALIZATION | S_STEP_COMPLETE)) return fmi2Error;
    if (nvr > 0 && (!vr || !order || !value)) { LOG_ERR(comp, "fmi2SetRealInputDerivatives: NULL argument for nvr = %zu", nvr); return fmi2Error; }
    if (!CAN_INTERPOLATE_INPUTS && nvr > 0) {
        LOG_ERR(comp, "fmi2SetRealInputDerivatives: %s does not interpolate inputs (canInterpolateInputs = false)", MODEL_IDENTIFIER);
        return fmi2Error;
    }
    for (size_t k = 0; k < nvr; k++) {
        long i = type_index(vr[k], REAL_VR_BASE, N_REAL);
        if (i < 0 || VARIABLE_CAUSALITY[vr[k]] != CAUSALITY_INPUT) { LOG_ERR(comp, "fmi2SetRealInputDerivatives: vr %u ('%s') is not a Real input", vr[k], vr_name(vr[k])); return fmi2Error; }
        if (order[k] < 1 || order[k] > 2) { LOG_ERR(comp, "fmi2SetRealInputDerivatives: order %d of '%s' is not 1 or 2", (int)order[k], vr_name(vr[k])); return fmi2Error; }
        if (!isfinite(value[k])) { LOG_ERR(comp, "fmi2SetRealInputDerivatives: derivative of '%s' = %g is not finite", vr_name(vr[k]), value[k]); return fmi2Error; }
    }
    for (size_t k = 0; k < nvr; k++) {
        long i = vr[k] - REAL_VR_BASE;
        if (order[k] == 1) comp->d.input_der1[i] = value[k]; else comp->d.input_der2[i] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ModelInstance *comp = c;
    (void)vr; (void)order; (void)value;
    if (!allowed(comp, "fmi2GetRealOutputDerivatives", CAN_GET)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERR(comp, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

/* ---------------------------------------------------------------- stepping */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *comp = c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(comp, "fmi2DoStep", S_STEP_COMPLETE)) return fmi2Error;
    double dt = R(&comp->d, dt);
    double h = communicationStepSize;
    double t = comp->d.start_time + (double)comp->d.steps * dt;
    if (!(isfinite(h) && h > 0)) { LOG_ERR(comp, "fmi2DoStep: communicationStepSize = %g must be > 0", h); return fmi2Error; }
    double nd = h / dt;
    double n_round = floor(nd + 0.5);
    if (n_round < 1 || fabs(nd - n_round) > 1e-6 * n_round) {
        LOG_ERR(comp, "fmi2DoStep: communicationStepSize = %.17g s is not a whole multiple of the internal step dt = %.17g s", h, dt);
        return fmi2Error;
    }
    if (!isfinite(currentCommunicationPoint) || fabs(currentCommunicationPoint - t) > 1e-9 * fmax(1.0, fabs(t)) + 1e-3 * dt) {
        LOG_ERR(comp, "fmi2DoStep: currentCommunicationPoint = %.17g s does not match the FMU's time %.17g s", currentCommunicationPoint, t);
        return fmi2Error;
    }
    if (comp->stop_time_defined && t + h > comp->stop_time + 1e-3 * dt) {
        LOG_ERR(comp, "fmi2DoStep: step to %.17g s goes past stopTime = %.17g s", t + h, comp->stop_time);
        return fmi2Error;
    }
    uint64_t n = (uint64_t)n_round;
    fmi2Status s = model_do_step(comp, &comp->d, t, n, dt);
    if (s > fmi2Warning) {
        comp->state = S_STEP_FAILED;
        return fmi2Error;
    }
    comp->d.steps += n;
    return s;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2CancelStep", ANY_STATE)) return fmi2Error;
    LOG_ERR(comp, "fmi2CancelStep: steps run synchronously and cannot be cancelled");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetStatus", S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)) return fmi2Error;
    if (!value) { LOG_ERR(comp, "fmi2GetStatus: value is NULL"); return fmi2Error; }
    if (s == fmi2DoStepStatus) {
        *value = comp->state == S_STEP_FAILED ? fmi2Error : fmi2OK;
        return fmi2OK;
    }
    LOG_ERR(comp, "fmi2GetStatus: status kind %d is not available for fmi2Status", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetRealStatus", S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)) return fmi2Error;
    if (!value) { LOG_ERR(comp, "fmi2GetRealStatus: value is NULL"); return fmi2Error; }
    if (s == fmi2LastSuccessfulTime) {
        *value = comp->d.start_time + (double)comp->d.steps * R(&comp->d, dt);
        return fmi2OK;
    }
    LOG_ERR(comp, "fmi2GetRealStatus: status kind %d is not a Real status", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    ModelInstance *comp = c;
    (void)value;
    if (!allowed(comp, "fmi2GetIntegerStatus", S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)) return fmi2Error;
    LOG_ERR(comp, "fmi2GetIntegerStatus: status kind %d is not an Integer status", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetBooleanStatus", S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)) return fmi2Error;
    if (!value) { LOG_ERR(comp, "fmi2GetBooleanStatus: value is NULL"); return fmi2Error; }
    if (s == fmi2Terminated) {
        *value = comp->state == S_TERMINATED ? fmi2True : fmi2False;
        return fmi2OK;
    }
    LOG_ERR(comp, "fmi2GetBooleanStatus: status kind %d is not a Boolean status", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetStringStatus", S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)) return fmi2Error;
    if (!value) { LOG_ERR(comp, "fmi2GetStringStatus: value is NULL"); return fmi2Error; }
    if (s == fmi2PendingStatus) {
        *value = "no asynchronous step is pending";
        return fmi2OK;
    }
    LOG_ERR(comp, "fmi2GetStringStatus: status kind %d is not a String status", (int)s);
    return fmi2Discard;
}

/* ---------------------------------------------------------------- inquiry */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* Model-exchange entry points are not provided (the FMU is co-simulation only);
 * fmpy and libcosim resolve only what the model description asks for. */
