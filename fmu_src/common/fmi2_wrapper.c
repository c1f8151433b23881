/* Shared FMI 2.0 co-simulation wrapper: every fmi2* entry point, the instance state
 * machine, argument checks, logging, variable access and FMU states.  A model supplies
 * only its physics (model.h).  No global mutable state: everything lives in the
 * ModelInstance that fmi2Instantiate returns. */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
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
/* The states an FMU state can be taken in, hence restored to. */
#define SNAPSHOT_STATES (S_INSTANTIATED | S_INITIALIZATION | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)
#define CAN_GET (S_INITIALIZATION | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)

/* The log categories of modelDescription.xml (fmu_build/model_xml.py), each used: events
 * (initialization, parameter changes, the model's own), warnings, discarded calls (a value
 * refused, the instance unchanged), errors, and all of them.  No call returns fmi2Fatal. */
enum { LOG_EVENTS, LOG_WARNING, LOG_DISCARD, LOG_ERROR, LOG_ALL, N_LOG_CATEGORIES };
static const char *const LOG_CATEGORY_NAMES[N_LOG_CATEGORIES] = {
    "logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError", "logAll"};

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
    uint32_t warned;          /* fmu_warn_once: kinds warned about since instantiation or reset */
};

/* What fmi2GetFMUstate hands out.  The header (magic, size, GUID) is laid out the same
 * for every model built from this wrapper, so a state of another model (or build) is
 * recognised from its first 48 bytes without reading past them.  Everything is plain
 * data; snapshots are calloc'd and copied with memcpy, so padding is zero and a state
 * serializes to the same bytes every time. */
#define SNAPSHOT_GUID_LEN 40
typedef struct {
    uint32_t magic;
    uint32_t size;                  /* sizeof(FmuSnapshot) of the model that made it */
    char guid[SNAPSHOT_GUID_LEN];   /* MODEL_GUID, zero padded */
    int32_t state;                  /* FmuState */
    int32_t initialized;
    ModelData d;
} FmuSnapshot;

typedef char snapshot_guid_fits[sizeof(MODEL_GUID) <= SNAPSHOT_GUID_LEN ? 1 : -1];

#define SNAPSHOT_MAGIC 0x52464d55u  /* "RFMU" */
/* Serialized: a 64-byte text header "RFMU2 <payload size> <GUID>" (zero padded), the
 * snapshot, and the FNV-1a 64 hash of everything before it (8 bytes, little endian):
 * any change of a single byte is refused, and the content is validated as well. */
#define SERIAL_HEADER_LEN 64
#define SERIAL_CHECKSUM_LEN 8
#define SERIAL_SIZE (SERIAL_HEADER_LEN + sizeof(FmuSnapshot) + SERIAL_CHECKSUM_LEN)

/* Largest number of internal steps since start_time: t = start_time + steps * dt stays
 * exact in the step count. */
#define MAX_TOTAL_STEPS (UINT64_C(1) << 53)
/* Largest sum of shorter last steps a state may hold (s): a bound for restored states,
 * far beyond any run (1e9 communication steps of 1 ms). */
#define MAX_PARTIAL_TIME 1e6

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
        int cat = status == fmi2Warning ? LOG_WARNING : status == fmi2Discard ? LOG_DISCARD : LOG_EVENTS;
        if (!comp->logging_on || !(comp->log_enabled[cat] || comp->log_enabled[LOG_ALL])) return;
    }
    va_list ap;
    va_start(ap, fmt);
    log_message(comp->logger, comp->env, comp->name, status, category, fmt, ap);
    va_end(ap);
}

fmi2Status fmu_warn_once(ModelInstance *comp, unsigned kind, const char *fmt, ...) {
    if (!comp || kind >= 32) return fmi2OK;
    uint32_t bit = UINT32_C(1) << kind;
    if (comp->warned & bit) return fmi2OK;
    comp->warned |= bit;
    if (comp->logger && comp->logging_on && (comp->log_enabled[LOG_WARNING] || comp->log_enabled[LOG_ALL])) {
        va_list ap;
        va_start(ap, fmt);
        log_message(comp->logger, comp->env, comp->name, fmi2Warning, "logStatusWarning", fmt, ap);
        va_end(ap);
    }
    return fmi2Warning;
}

#define LOG_ERR(comp, ...) fmu_log((comp), fmi2Error, "logStatusError", __VA_ARGS__)
/* A value refused by fmi2SetReal/fmi2SetInteger: fmi2Discard, which FMI 2.0 (section
 * 2.1.3, "Status Returned by Functions") allows for the fmi2SetXXX functions in
 * co-simulation, where fmi2Error would mean that the simulation cannot be continued with
 * this instance.  Nothing was stored: the instance goes on as before the call. */
#define LOG_DISCARD(comp, ...) fmu_log((comp), fmi2Discard, "logStatusDiscard", __VA_ARGS__)
#define LOG_EVENT(comp, ...) fmu_log((comp), fmi2OK, "logEvents", __VA_ARGS__)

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

/* No call returns fmi2OK with a value that is not finite: after the model computed its
 * outputs, every Real is checked. */
static int reals_finite(ModelInstance *comp, const char *fn, double t) {
    for (int i = 0; i < N_REAL; i++) {
        if (!isfinite(comp->d.real[i])) {
            LOG_ERR(comp, "%s: %s = %g at t = %.17g s is not finite (the model state became invalid)",
                    fn, VARIABLE_NAMES[REAL_VR_BASE + i], comp->d.real[i], t);
            return 0;
        }
    }
    return 1;
}

/* The FMU's time: whole internal steps since start_time, and the shorter last steps of
 * communication steps that were not whole multiples of dt. */
static double current_time(const ModelData *d) {
    return model_time(d);
}

/* Initialize the model if it is not; a failure leaves the ModelData as it was. */
static fmi2Status ensure_initialized(ModelInstance *comp, const char *fn) {
    if (comp->initialized) return fmi2OK;
    ModelData saved;
    memcpy(&saved, &comp->d, sizeof saved);
    fmi2Status s = model_initialize(comp, &comp->d);
    if (s <= fmi2Warning && !reals_finite(comp, fn, comp->d.start_time)) s = fmi2Error;
    if (s > fmi2Warning) {
        memcpy(&comp->d, &saved, sizeof saved);
        return s;
    }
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
    fmi2Status s = ensure_initialized(comp, "fmi2ExitInitializationMode");
    if (s > fmi2Warning) return fail(comp);
    comp->state = S_STEP_COMPLETE;
    LOG_EVENT(comp, "%s: initialized at t = %.17g s (internal step dt = %g s)", MODEL_IDENTIFIER, comp->d.start_time,
              R(&comp->d, dt));
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED)) return fmi2Error;
    comp->state = S_TERMINATED;
    return fmi2OK;
}

/* Allowed in every state but fatal, whatever the state field holds: a reset is how an
 * importer recovers. */
fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *comp = c;
    if (!comp) return fmi2Error;
    if (comp->state == S_FATAL) { LOG_ERR(comp, "fmi2Reset: not allowed in state 'fatal'"); return fmi2Error; }
    set_start_values(&comp->d);
    comp->initialized = 0;
    comp->stop_time_defined = 0;
    comp->warned = 0;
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
    if (comp->state == S_INITIALIZATION && ensure_initialized(comp, "fmi2GetReal") > fmi2Warning) return fail(comp);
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
        if (!isfinite(v)) { LOG_DISCARD(comp, "fmi2SetReal: %s = %g is not a finite number; nothing was set", vr_name(vr[k]), v); return fmi2Discard; }
        if (v < REAL_MIN[i] || v > REAL_MAX[i]) {
            LOG_DISCARD(comp, "fmi2SetReal: %s = %.17g is outside its range [%.17g, %.17g]; nothing was set", vr_name(vr[k]), v,
                        REAL_MIN[i], REAL_MAX[i]);
            return fmi2Discard;
        }
        const char *why = model_check_real(&comp->d, vr[k], v);
        if (why) { LOG_DISCARD(comp, "fmi2SetReal: %s = %.17g rejected: expected %s; nothing was set", vr_name(vr[k]), v, why); return fmi2Discard; }
    }
    for (size_t k = 0; k < nvr; k++) {
        long i = vr[k] - REAL_VR_BASE;
        if (VARIABLE_CAUSALITY[vr[k]] == CAUSALITY_PARAMETER && comp->d.real[i] != value[k])
            LOG_EVENT(comp, "%s: parameter %s = %.17g (was %.17g)", MODEL_IDENTIFIER, vr_name(vr[k]), value[k], comp->d.real[i]);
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
    if (comp->state == S_INITIALIZATION && ensure_initialized(comp, "fmi2GetInteger") > fmi2Warning) return fail(comp);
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
        long i = type_index(vr[k], INTEGER_VR_BASE, N_INTEGER);
        if (i < 0) { LOG_ERR(comp, "fmi2SetInteger: %u is not the value reference of an Integer variable", vr[k]); return fmi2Error; }
        if (!settable(comp, "fmi2SetInteger", vr[k])) return fmi2Error;
#if N_INTEGER > 0
        if (value[k] < INTEGER_MIN[i] || value[k] > INTEGER_MAX[i]) {
            LOG_DISCARD(comp, "fmi2SetInteger: %s = %d is outside its range [%d, %d]; nothing was set", vr_name(vr[k]),
                        (int)value[k], INTEGER_MIN[i], INTEGER_MAX[i]);
            return fmi2Discard;
        }
#endif
    }
    for (size_t k = 0; k < nvr; k++) {
        fmi2Integer *x = &comp->d.integer[vr[k] - INTEGER_VR_BASE];
        if (VARIABLE_CAUSALITY[vr[k]] == CAUSALITY_PARAMETER && *x != value[k])
            LOG_EVENT(comp, "%s: parameter %s = %d (was %d)", MODEL_IDENTIFIER, vr_name(vr[k]), (int)value[k], (int)*x);
    }
    for (size_t k = 0; k < nvr; k++) comp->d.integer[vr[k] - INTEGER_VR_BASE] = value[k];
    if (comp->state != S_STEP_COMPLETE) comp->initialized = 0;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetBoolean", CAN_GET)) return fmi2Error;
    CHECK_ARRAYS("fmi2GetBoolean");
    if (comp->state == S_INITIALIZATION && ensure_initialized(comp, "fmi2GetBoolean") > fmi2Warning) return fail(comp);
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
    for (size_t k = 0; k < nvr; k++) {
        fmi2Boolean *x = &comp->d.boolean[vr[k] - BOOLEAN_VR_BASE], b = value[k] ? fmi2True : fmi2False;
        if (VARIABLE_CAUSALITY[vr[k]] == CAUSALITY_PARAMETER && *x != b)
            LOG_EVENT(comp, "%s: parameter %s = %s", MODEL_IDENTIFIER, vr_name(vr[k]), b ? "true" : "false");
        *x = b;
    }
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

/* Why `snap` is not a state of this model and build, or NULL.  Reads only the header,
 * which every snapshot of this wrapper starts with. */
static const char *snapshot_identity_problem(const FmuSnapshot *snap) {
    if (snap->magic != SNAPSHOT_MAGIC) return "it is not an FMU state made by a RoboFish FMU";
    if (snap->size != sizeof *snap || memcmp(snap->guid, MODEL_GUID, sizeof MODEL_GUID) != 0)
        return "it is an FMU state of another model or build (its size or GUID differ)";
    return NULL;
}

static void snapshot_header(FmuSnapshot *snap) {
    snap->magic = SNAPSHOT_MAGIC;
    snap->size = (uint32_t)sizeof *snap;
    memset(snap->guid, 0, sizeof snap->guid);
    memcpy(snap->guid, MODEL_GUID, sizeof MODEL_GUID);
}

/* Why `value`, the derivative of order `order` of Real input `vr`, is refused, or NULL:
 * it must lie in the declared range of the variable the model names for it. */
static const char *input_derivative_problem(fmi2ValueReference vr, int order, double value) {
    long bound = model_input_derivative_bound(vr, order);
    if (bound < 0) return NULL;
    long j = type_index((fmi2ValueReference)bound, REAL_VR_BASE, N_REAL);
    if (j < 0 || (value >= REAL_MIN[j] && value <= REAL_MAX[j])) return NULL;
    return order == 1 ? "the order-1 derivative is outside the declared range of the rate variable"
                      : "the order-2 derivative is outside the declared range of the acceleration variable";
}

/* Check every field of a snapshot as the calls that made it would have: the state
 * machine's value, the time, every variable as fmi2SetReal/fmi2SetBoolean would, the
 * input derivatives, and (if initialized) the model's own state.  Writes what is wrong
 * into why and returns 0, or returns 1. */
static int snapshot_valid(const FmuSnapshot *snap, char *why, size_t n) {
    const ModelData *d = &snap->d;
    int st = snap->state;
    if (st <= 0 || (st & (st - 1)) != 0 || !(st & SNAPSHOT_STATES)) {
        snprintf(why, n, "its FMU state-machine value %d is not one a state can be taken in", st);
        return 0;
    }
    if (snap->initialized != 0 && snap->initialized != 1) {
        snprintf(why, n, "its 'initialized' flag is %d, not 0 or 1", (int)snap->initialized);
        return 0;
    }
    if ((st == S_INSTANTIATED && snap->initialized) ||
        ((st & (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)) && !snap->initialized)) {
        snprintf(why, n, "its 'initialized' flag %d does not fit its state-machine value %d", (int)snap->initialized, st);
        return 0;
    }
    if (!isfinite(d->start_time) || d->steps > MAX_TOTAL_STEPS || !(d->partial_time >= 0.0) ||
        !(d->partial_time <= MAX_PARTIAL_TIME) ||
        ((st & (S_INSTANTIATED | S_INITIALIZATION)) && (d->steps != 0 || d->partial_time != 0.0))) {
        snprintf(why, n, "its time (start %g s, %llu internal steps, %g s of shorter steps) is not valid", d->start_time,
                 (unsigned long long)d->steps, d->partial_time);
        return 0;
    }
    for (int i = 0; i < N_REAL; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)(REAL_VR_BASE + i);
        double v = d->real[i], d1 = d->input_der1[i], d2 = d->input_der2[i];
        if (!isfinite(v)) { snprintf(why, n, "%s = %g is not finite", VARIABLE_NAMES[vr], v); return 0; }
        int caus = VARIABLE_CAUSALITY[vr];
        if (caus == CAUSALITY_INPUT || caus == CAUSALITY_PARAMETER) {
            if (v < REAL_MIN[i] || v > REAL_MAX[i]) {
                snprintf(why, n, "%s = %.17g is outside its range [%.17g, %.17g]", VARIABLE_NAMES[vr], v, REAL_MIN[i], REAL_MAX[i]);
                return 0;
            }
            const char *bad = model_check_real(d, vr, v);
            if (bad) { snprintf(why, n, "%s = %.17g: expected %s", VARIABLE_NAMES[vr], v, bad); return 0; }
        }
        else if (v < REAL_MIN[i] || v > REAL_MAX[i]) {   /* an output with a declared range */
            snprintf(why, n, "output %s = %.17g is outside its declared range [%.17g, %.17g]", VARIABLE_NAMES[vr], v,
                     REAL_MIN[i], REAL_MAX[i]);
            return 0;
        }
        int can_have_der = CAN_INTERPOLATE_INPUTS && caus == CAUSALITY_INPUT;
        if (!isfinite(d1) || !isfinite(d2) || (!can_have_der && (d1 != 0.0 || d2 != 0.0))) {
            snprintf(why, n, "the input derivatives of %s (%g, %g) are not valid", VARIABLE_NAMES[vr], d1, d2);
            return 0;
        }
        if (can_have_der) {
            const char *bad = input_derivative_problem(vr, 1, d1);
            if (!bad) bad = input_derivative_problem(vr, 2, d2);
            if (bad) { snprintf(why, n, "the input derivatives of %s (%g, %g): %s", VARIABLE_NAMES[vr], d1, d2, bad); return 0; }
        }
    }
#if N_INTEGER > 0
    for (int i = 0; i < N_INTEGER; i++) {
        if (d->integer[i] < INTEGER_MIN[i] || d->integer[i] > INTEGER_MAX[i]) {
            snprintf(why, n, "%s = %d is outside its range [%d, %d]", VARIABLE_NAMES[INTEGER_VR_BASE + i],
                     (int)d->integer[i], INTEGER_MIN[i], INTEGER_MAX[i]);
            return 0;
        }
    }
#endif
#if N_BOOLEAN > 0
    for (int i = 0; i < N_BOOLEAN; i++) {
        if (d->boolean[i] != fmi2False && d->boolean[i] != fmi2True) {
            snprintf(why, n, "%s = %d is not a Boolean", VARIABLE_NAMES[BOOLEAN_VR_BASE + i], (int)d->boolean[i]);
            return 0;
        }
    }
#endif
    if (snap->initialized) {
        char buf[256];
        const char *bad = model_check_state(d, buf, sizeof buf);
        if (bad) { snprintf(why, n, "its model state is not valid: %s", bad); return 0; }
    }
    return 1;
}

/* The FNV-1a 64 hash of n bytes. */
static uint64_t fnv1a64(const fmi2Byte *p, size_t n) {
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    for (size_t i = 0; i < n; i++) {
        h ^= (unsigned char)p[i];
        h *= UINT64_C(0x100000001b3);
    }
    return h;
}

static void serial_header(char header[SERIAL_HEADER_LEN]) {
    memset(header, 0, SERIAL_HEADER_LEN);
    snprintf(header, SERIAL_HEADER_LEN, "RFMU2 %zu %s", sizeof(FmuSnapshot), MODEL_GUID);
}

/* *FMUstate, when not NULL, must be a state of this model before anything is written into it. */
static int existing_state_ok(ModelInstance *comp, const char *fn, fmi2FMUstate *FMUstate) {
    if (!*FMUstate) return 1;
    const char *why = snapshot_identity_problem(*FMUstate);
    if (!why) return 1;
    LOG_ERR(comp, "%s: *FMUstate is not an FMU state of this %s build: %s; it was left as it is", fn, MODEL_IDENTIFIER, why);
    return 0;
}

static int state_arg_ok(ModelInstance *comp, const char *fn, const FmuSnapshot *snap) {
    if (!snap) { LOG_ERR(comp, "%s: FMUstate is NULL", fn); return 0; }
    const char *why = snapshot_identity_problem(snap);
    if (!why) return 1;
    LOG_ERR(comp, "%s: FMUstate is not an FMU state of this %s build (GUID %s): %s", fn, MODEL_IDENTIFIER, MODEL_GUID, why);
    return 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2GetFMUstate", ANY_STATE & ~S_ERROR)) return fmi2Error;
    if (!FMUstate) { LOG_ERR(comp, "fmi2GetFMUstate: FMUstate is NULL"); return fmi2Error; }
    if (!existing_state_ok(comp, "fmi2GetFMUstate", FMUstate)) return fmi2Error;
    FmuSnapshot *snap = *FMUstate;
    if (!snap) {
        snap = calloc(1, sizeof *snap);
        if (!snap) { LOG_ERR(comp, "fmi2GetFMUstate: out of memory"); return fmi2Error; }
    }
    snapshot_header(snap);
    snap->state = (int32_t)comp->state;
    snap->initialized = comp->initialized;
    memcpy(&snap->d, &comp->d, sizeof snap->d);
    *FMUstate = snap;
    return fmi2OK;
}

/* Allowed in the error state too: FMI 2.0 names restoring a state taken before as the
 * way to continue after fmi2Error. */
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SetFMUstate", ANY_STATE)) return fmi2Error;
    const FmuSnapshot *snap = FMUstate;
    if (!state_arg_ok(comp, "fmi2SetFMUstate", snap)) return fmi2Error;
    char why[256];
    if (!snapshot_valid(snap, why, sizeof why)) {
        LOG_ERR(comp, "fmi2SetFMUstate: the FMU state is not valid (%s); nothing was changed", why);
        return fmi2Error;
    }
    memcpy(&comp->d, &snap->d, sizeof comp->d);
    comp->state = (FmuState)snap->state;
    comp->initialized = snap->initialized;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2FreeFMUstate", ANY_STATE)) return fmi2Error;
    if (!FMUstate) { LOG_ERR(comp, "fmi2FreeFMUstate: FMUstate is NULL"); return fmi2Error; }
    FmuSnapshot *snap = *FMUstate;
    if (snap && !state_arg_ok(comp, "fmi2FreeFMUstate", snap)) return fmi2Error;
    if (snap) snap->magic = 0;
    free(snap);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SerializedFMUstateSize", ANY_STATE)) return fmi2Error;
    if (!size) { LOG_ERR(comp, "fmi2SerializedFMUstateSize: size is NULL"); return fmi2Error; }
    if (!state_arg_ok(comp, "fmi2SerializedFMUstateSize", FMUstate)) return fmi2Error;
    *size = SERIAL_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2SerializeFMUstate", ANY_STATE)) return fmi2Error;
    if (!serializedState) { LOG_ERR(comp, "fmi2SerializeFMUstate: serializedState is NULL"); return fmi2Error; }
    if (!state_arg_ok(comp, "fmi2SerializeFMUstate", FMUstate)) return fmi2Error;
    if (size < SERIAL_SIZE) { LOG_ERR(comp, "fmi2SerializeFMUstate: buffer of %zu bytes is smaller than the %zu needed", size, (size_t)SERIAL_SIZE); return fmi2Error; }
    char header[SERIAL_HEADER_LEN];
    serial_header(header);
    memcpy(serializedState, header, SERIAL_HEADER_LEN);
    memcpy(serializedState + SERIAL_HEADER_LEN, FMUstate, sizeof(FmuSnapshot));
    uint64_t h = fnv1a64(serializedState, SERIAL_HEADER_LEN + sizeof(FmuSnapshot));
    for (int k = 0; k < SERIAL_CHECKSUM_LEN; k++)
        serializedState[SERIAL_HEADER_LEN + sizeof(FmuSnapshot) + k] = (fmi2Byte)((h >> (8 * k)) & 0xffu);
    return fmi2OK;
}

/* Everything is checked on a copy first; *FMUstate is written only when all is well, so
 * a refused call leaves the caller's state (and pointer) exactly as they were. */
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = c;
    if (!allowed(comp, "fmi2DeSerializeFMUstate", ANY_STATE)) return fmi2Error;
    if (!serializedState || !FMUstate) { LOG_ERR(comp, "fmi2DeSerializeFMUstate: serializedState or FMUstate is NULL"); return fmi2Error; }
    if (!existing_state_ok(comp, "fmi2DeSerializeFMUstate", FMUstate)) return fmi2Error;
    char header[SERIAL_HEADER_LEN];
    serial_header(header);
    if (size != SERIAL_SIZE || memcmp(serializedState, header, SERIAL_HEADER_LEN) != 0) {
        LOG_ERR(comp, "fmi2DeSerializeFMUstate: the %zu bytes are not a serialized state of this %s build (GUID %s, %zu bytes)",
                size, MODEL_IDENTIFIER, MODEL_GUID, (size_t)SERIAL_SIZE);
        return fmi2Error;
    }
    uint64_t h = 0;
    for (int k = SERIAL_CHECKSUM_LEN - 1; k >= 0; k--)
        h = (h << 8) | (unsigned char)serializedState[SERIAL_HEADER_LEN + sizeof(FmuSnapshot) + (size_t)k];
    if (h != fnv1a64(serializedState, SERIAL_HEADER_LEN + sizeof(FmuSnapshot))) {
        LOG_ERR(comp, "fmi2DeSerializeFMUstate: the serialized state is corrupt (checksum mismatch)");
        return fmi2Error;
    }
    FmuSnapshot *tmp = malloc(sizeof *tmp);
    if (!tmp) { LOG_ERR(comp, "fmi2DeSerializeFMUstate: out of memory"); return fmi2Error; }
    memcpy(tmp, serializedState + SERIAL_HEADER_LEN, sizeof *tmp);
    char why[256];
    const char *bad = snapshot_identity_problem(tmp);
    if (bad || !snapshot_valid(tmp, why, sizeof why)) {
        LOG_ERR(comp, "fmi2DeSerializeFMUstate: the serialized state is not valid (%s)", bad ? bad : why);
        free(tmp);
        return fmi2Error;
    }
    if (*FMUstate) {
        memcpy(*FMUstate, tmp, sizeof *tmp);
        free(tmp);
    } else {
        *FMUstate = tmp;
    }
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
    }
    /* A value refused, as by fmi2SetReal: fmi2Discard, nothing set (checked after the
     * arguments, so that a wrong call is still an error). */
    for (size_t k = 0; k < nvr; k++) {
        if (!isfinite(value[k])) {
            LOG_DISCARD(comp, "fmi2SetRealInputDerivatives: the order-%d derivative of %s = %g is not a finite number; "
                        "nothing was set", (int)order[k], vr_name(vr[k]), value[k]);
            return fmi2Discard;
        }
        long bound = model_input_derivative_bound(vr[k], (int)order[k]);
        long j = bound < 0 ? -1 : type_index((fmi2ValueReference)bound, REAL_VR_BASE, N_REAL);
        if (j >= 0 && (value[k] < REAL_MIN[j] || value[k] > REAL_MAX[j])) {
            LOG_DISCARD(comp, "fmi2SetRealInputDerivatives: the order-%d derivative of %s = %.17g is outside [%.17g, %.17g], "
                        "the declared range of %s; nothing was set", (int)order[k], vr_name(vr[k]), value[k], REAL_MIN[j],
                        REAL_MAX[j], vr_name((fmi2ValueReference)bound));
            return fmi2Discard;
        }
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
    if (!(isfinite(dt) && dt > 0)) { LOG_ERR(comp, "fmi2DoStep: the internal step dt = %g s is not a positive number", dt); return fmi2Error; }
    double t = current_time(&comp->d);
    if (!(isfinite(h) && h > 0)) { LOG_ERR(comp, "fmi2DoStep: communicationStepSize = %g must be > 0", h); return fmi2Error; }
    /* Shorter steps are rounding residue of the importer's time arithmetic, not steps. */
    if (!(t + h > t) || h < MIN_STEP_FRACTION * dt) {
        LOG_ERR(comp, "fmi2DoStep: communicationStepSize = %g s is shorter than %g of the internal step dt = %g s or "
                "does not advance the time %.17g s", h, MIN_STEP_FRACTION, dt, t);
        return fmi2Error;
    }
    double nd = h / dt;
    /* compare as double first: converting a count that does not fit is undefined */
    if (!(nd < (double)MAX_INTERNAL_STEPS + 0.5)) {
        LOG_ERR(comp, "fmi2DoStep: communicationStepSize = %.17g s is %.6g internal steps of dt = %g s; at most %u internal steps "
                "(%.17g s) are taken per call: split the step", h, nd, dt, MAX_INTERNAL_STEPS, (double)MAX_INTERNAL_STEPS * dt);
        return fmi2Error;
    }
    /* A whole multiple of dt (to 1e-6 of a step: 0.01 / 0.001 is not exactly 10) takes n
     * steps of dt; any other step takes floor(h / dt) steps of dt and a shorter last one,
     * so that the step ends exactly at t + h (canHandleVariableCommunicationStepSize). */
    double n_round = floor(nd + 0.5);
    int whole = n_round >= 1 && fabs(nd - n_round) <= 1e-6 * n_round;
    double n_full = whole ? n_round : floor(nd);
    double dt_last = whole ? dt : h - n_full * dt;
    if (!whole && !(dt_last > 0.0 && dt_last < dt)) {   /* rounding at the edge of a whole multiple */
        n_full = floor(nd + 0.5);
        dt_last = dt;
        whole = 1;
    }
    if (!isfinite(currentCommunicationPoint) || fabs(currentCommunicationPoint - t) > 1e-9 * fmax(1.0, fabs(t)) + 1e-3 * dt) {
        LOG_ERR(comp, "fmi2DoStep: currentCommunicationPoint = %.17g s does not match the FMU's time %.17g s", currentCommunicationPoint, t);
        return fmi2Error;
    }
    uint64_t n = (uint64_t)n_full + (whole ? 0u : 1u);   /* internal steps, the last one dt_last long */
    /* time must stay resolved to a thousandth of dt (and the step count exact) */
    if (comp->d.steps > MAX_TOTAL_STEPS - n || fabs(t + h) * DBL_EPSILON > 1e-3 * dt) {
        LOG_ERR(comp, "fmi2DoStep: at t = %.17g s the time no longer resolves internal steps of dt = %g s", t, dt);
        return fmi2Error;
    }
    if (comp->stop_time_defined && t + h > comp->stop_time + 1e-3 * dt) {
        LOG_ERR(comp, "fmi2DoStep: step to %.17g s goes past stopTime = %.17g s", t + h, comp->stop_time);
        return fmi2Error;
    }
    /* a failed step leaves the variables and the model state as they were before it */
    ModelData saved;
    memcpy(&saved, &comp->d, sizeof saved);
    fmi2Status s = model_do_step(comp, &comp->d, t, n, dt, dt_last);
    if (s <= fmi2Warning && !reals_finite(comp, "fmi2DoStep", t + h)) s = fmi2Error;
    if (s > fmi2Warning) {
        memcpy(&comp->d, &saved, sizeof saved);
        comp->state = S_STEP_FAILED;
        return fmi2Error;
    }
    if (whole) {
        comp->d.steps += n;
    } else {
        comp->d.steps += n - 1;
        comp->d.partial_time += dt_last;
    }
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
        *value = current_time(&comp->d);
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
