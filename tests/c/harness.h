/* Shared by the C test drivers (state_safety.c, fuzz.c): load one FMU binary with
 * dlopen and describe its variables from a metadata file written by the pytest side
 * (tests/test_fmu_safety.py), one variable per line:
 *     vr type causality variability min max start name
 * type: R (Real), I (Integer) or B (Boolean); causality: parameter | input | output | other;
 * min/max: numbers, or -inf/inf when undeclared.
 * Header-only (static functions): each driver is one translation unit. */
#ifndef ROBOFISH_TEST_HARNESS_H
#define ROBOFISH_TEST_HARNESS_H

#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define H_MAX_VARS 256

/* every FMI 2.0 co-simulation function, for the table of pointers and its loading */
#define H_FMI2_FUNCTIONS(X) \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) X(fmi2EnterInitializationMode) \
    X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2DoStep) X(fmi2CancelStep) \
    X(fmi2SetDebugLogging) X(fmi2GetReal) X(fmi2SetReal) X(fmi2GetInteger) X(fmi2SetInteger) \
    X(fmi2GetBoolean) X(fmi2SetBoolean) X(fmi2GetString) X(fmi2SetString) X(fmi2GetFMUstate) \
    X(fmi2SetFMUstate) X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) \
    X(fmi2GetRealOutputDerivatives) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

typedef struct {
    unsigned vr;
    char type;          /* 'R', 'I' or 'B' */
    char causality;     /* 'p' parameter, 'i' input, 'o' output, '-' other */
    char variability;   /* 'f' fixed, 't' tunable, 'c' continuous, '-' other */
    double min, max, start;
    char name[64];
} HVar;

typedef struct {
    const char *label;  /* "NCPG", "Pike" */
    void *lib;
    char guid[64];
    HVar var[H_MAX_VARS];
    int n_var, n_real;
    unsigned dt_vr;
    double dt_start;
#define H_FN(f) f##TYPE *f;
    H_FMI2_FUNCTIONS(H_FN)
#undef H_FN
} HFmu;

/* Logger: counts messages by status; prints them when HARNESS_VERBOSE is set.  The
 * environment pointer is an HLog the driver owns. */
typedef struct {
    int n[6];
    char last[1024];
    char last_warning[1024];
} HLog;

static void h_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                     fmi2String category, fmi2String message, ...) {
    HLog *log = env;
    if (log && status >= 0 && status <= 5) log->n[status]++;
    if (log && message) {
        snprintf(log->last, sizeof log->last, "%s", message);
        if (status == fmi2Warning) snprintf(log->last_warning, sizeof log->last_warning, "%s", message);
    }
    if (getenv("HARNESS_VERBOSE"))
        fprintf(stderr, "  [%s %d %s] %s\n", name ? name : "?", (int)status, category ? category : "?",
                message ? message : "(null)");
}

static int h_load(HFmu *f, const char *label, const char *lib_path, const char *meta_path) {
    memset(f, 0, sizeof *f);
    f->label = label;
    f->lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) { fprintf(stderr, "dlopen %s: %s\n", lib_path, dlerror()); return 0; }
#define H_LOAD(fn) f->fn = (fn##TYPE *)dlsym(f->lib, #fn); \
    if (!f->fn) { fprintf(stderr, "%s: missing %s\n", lib_path, #fn); return 0; }
    H_FMI2_FUNCTIONS(H_LOAD)
#undef H_LOAD
    FILE *m = fopen(meta_path, "r");
    if (!m) { fprintf(stderr, "cannot open %s\n", meta_path); return 0; }
    char line[512];
    if (!fgets(line, sizeof line, m) || sscanf(line, "guid %63s", f->guid) != 1) {
        fprintf(stderr, "%s: first line must be 'guid {...}'\n", meta_path);
        fclose(m);
        return 0;
    }
    while (fgets(line, sizeof line, m) && f->n_var < H_MAX_VARS) {
        HVar *v = &f->var[f->n_var];
        char type[8], caus[16], var[16], smin[32], smax[32], sstart[32];
        if (sscanf(line, "%u %7s %15s %15s %31s %31s %31s %63s", &v->vr, type, caus, var, smin, smax,
                   sstart, v->name) != 8) continue;
        v->type = type[0];
        v->causality = caus[0] == 'p' ? 'p' : caus[0] == 'i' ? 'i' : caus[0] == 'o' ? 'o' : '-';
        v->variability = var[0] == 'f' ? 'f' : var[0] == 't' ? 't' : var[0] == 'c' ? 'c' : '-';
        v->min = strtod(smin, NULL);
        v->max = strtod(smax, NULL);
        v->start = strtod(sstart, NULL);
        if (v->type == 'R') f->n_real++;
        if (strcmp(v->name, "dt") == 0) { f->dt_vr = v->vr; f->dt_start = v->start; }
        f->n_var++;
    }
    fclose(m);
    return f->n_var > 0 && f->dt_start > 0.0;
}

static fmi2Component h_instantiate(const HFmu *f, const char *name, HLog *log, fmi2CallbackFunctions *cb) {
    cb->logger = h_logger;
    cb->allocateMemory = calloc;
    cb->freeMemory = free;
    cb->stepFinished = NULL;
    cb->componentEnvironment = log;
    return f->fmi2Instantiate(name, fmi2CoSimulation, f->guid, "", cb, fmi2False, fmi2True);
}

/* Instantiate, set up and initialize with the default values. */
static fmi2Component h_ready(const HFmu *f, const char *name, HLog *log, fmi2CallbackFunctions *cb) {
    fmi2Component c = h_instantiate(f, name, log, cb);
    if (!c) return NULL;
    if (f->fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        f->fmi2EnterInitializationMode(c) != fmi2OK || f->fmi2ExitInitializationMode(c) != fmi2OK) {
        f->fmi2FreeInstance(c);
        return NULL;
    }
    return c;
}

/* Serialize a state into a fresh malloc'd buffer; NULL (and *size 0) when refused. */
static fmi2Byte *h_serialize(const HFmu *f, fmi2Component c, fmi2FMUstate s, size_t *size) {
    *size = 0;
    size_t n = 0;
    if (f->fmi2SerializedFMUstateSize(c, s, &n) != fmi2OK || n == 0 || n > (1u << 24)) return NULL;
    fmi2Byte *buf = malloc(n);
    if (!buf) return NULL;
    if (f->fmi2SerializeFMUstate(c, s, buf, n) != fmi2OK) { free(buf); return NULL; }
    *size = n;
    return buf;
}

#endif
