/* A small FMI 3.0 co-simulation importer (tests/test_fmi3_importer.py): loads an FMU
 * binary with dlopen against the FMI 3.0 headers fmpy ships, instantiates it, steps it,
 * gets/sets and serializes its state, and checks that hostile calls and serialized states
 * are refused with fmi3Error and a logged message.
 *
 *     fmi3_importer SO TOKEN OTHER_SO OTHER_TOKEN IN_VR IN_N IN_MAX OUT_VR OUT_N
 *
 * IN_VR: a Float64 input array of IN_N elements whose declared max is IN_MAX; OUT_VR: a
 * Float64 output array of OUT_N elements; OTHER_SO: another model's FMI 3.0 binary.
 * Prints "ok: ..." per check and "PASS" at the end (exit 0), or "FAIL: ..." (exit 1).
 * Also cross-compiles with MinGW-w64 (LoadLibrary for dlopen) to run the win64 DLLs under wine. */
#ifdef _WIN32
#include <windows.h>
#define RTLD_NOW 0
#define RTLD_LOCAL 0
#define dlopen(path, flags) ((void *)LoadLibraryA(path))
#define dlsym(handle, name) ((void *)GetProcAddress((HMODULE)(handle), (name)))
static const char *dlerror(void) { return "LoadLibraryA failed"; }
#else
#include <dlfcn.h>
#endif
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#define FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3Terminate) X(fmi3DoStep) X(fmi3GetFloat64) X(fmi3SetFloat64) \
    X(fmi3GetFMUState) X(fmi3SetFMUState) X(fmi3FreeFMUState) X(fmi3SerializedFMUStateSize) \
    X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) X(fmi3EnterEventMode) X(fmi3GetVersion)

typedef struct {
#define FIELD(f) f##TYPE *f;
    FUNCTIONS(FIELD)
#undef FIELD
} Api;

typedef struct {
    int errors;          /* fmi3Error messages logged */
    char last[512];
} Log;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    Log *log = env;
    (void)category;
    if (status == fmi3Error) log->errors++;
    snprintf(log->last, sizeof log->last, "%s", message ? message : "");
}

/* FNV-1a 64, the wrappers' checksum: to forge a well-formed serialized state with bad content */
static void reseal(fmi3Byte *p, size_t size) {
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    for (size_t i = 0; i + 8 < size; i++) { h ^= p[i]; h *= UINT64_C(0x100000001b3); }
    for (int k = 0; k < 8; k++) p[size - 8 + (size_t)k] = (fmi3Byte)((h >> (8 * k)) & 0xffu);
}

static int fail(const char *what) {
    printf("FAIL: %s\n", what);
    return 1;
}

#define CHECK(cond, what) do {              \
        if (!(cond)) return fail(what);     \
        printf("ok: %s\n", what);           \
    } while (0)
/* a refused call: fmi3Error and one more logged error */
#define REFUSED(call, what) do {                                                \
        int before_ = log.errors;                                               \
        fmi3Status s_ = (call);                                                 \
        if (s_ != fmi3Error || log.errors != before_ + 1) return fail(what);    \
        printf("ok: %s (%s)\n", what, log.last);                                \
    } while (0)

static int load(const char *path, Api *api) {
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("FAIL: dlopen %s: %s\n", path, dlerror()); return 0; }
#define LOAD(f) api->f = (f##TYPE *)dlsym(h, #f); if (!api->f) { printf("FAIL: %s not exported\n", #f); return 0; }
    FUNCTIONS(LOAD)
#undef LOAD
    return 1;
}

static fmi3Instance start(const Api *api, const char *token, Log *log) {
    fmi3Instance inst = api->fmi3InstantiateCoSimulation("importer", token, NULL, fmi3False, fmi3True, fmi3False, fmi3False,
                                                         NULL, 0, log, logger, NULL);
    if (!inst) return NULL;
    if (api->fmi3EnterInitializationMode(inst, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK ||
        api->fmi3ExitInitializationMode(inst) > fmi3Warning) {
        api->fmi3FreeInstance(inst);
        return NULL;
    }
    return inst;
}

static int steps(const Api *api, fmi3Instance inst, double *t, int n, double h, fmi3ValueReference in_vr, size_t in_n) {
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    double u[64];
    for (int k = 0; k < n; k++) {
        for (size_t i = 0; i < in_n; i++) u[i] = 0.3 + 0.1 * sin(6.283185307179586 * *t + (double)i);  /* inside every model's range */
        if (api->fmi3SetFloat64(inst, &in_vr, 1, u, in_n) != fmi3OK) return 0;
        if (api->fmi3DoStep(inst, *t, h, fmi3False, &event, &terminate, &early, &last) > fmi3Warning) return 0;
        if (event || terminate || early || fabs(last - (*t + h)) > 1e-9) return 0;
        *t += h;
    }
    return 1;
}

int main(int argc, char **argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);   /* every line out before a sanitizer report */
    if (argc != 10) return fail("usage: fmi3_importer SO TOKEN OTHER_SO OTHER_TOKEN IN_VR IN_N IN_MAX OUT_VR OUT_N");
    Api api, other;
    if (!load(argv[1], &api) || !load(argv[3], &other)) return 1;
    const char *token = argv[2], *other_token = argv[4];
    fmi3ValueReference in_vr = (fmi3ValueReference)strtoul(argv[5], NULL, 10);
    size_t in_n = strtoul(argv[6], NULL, 10);
    double in_max = strtod(argv[7], NULL);
    fmi3ValueReference out_vr = (fmi3ValueReference)strtoul(argv[8], NULL, 10);
    size_t out_n = strtoul(argv[9], NULL, 10);
    if (in_n < 1 || in_n > 64 || out_n < 1 || out_n > 64) return fail("array sizes 1..64");
    Log log = {0, ""};
    CHECK(strcmp(api.fmi3GetVersion(), "3.0") == 0, "fmi3GetVersion is 3.0");

    /* instantiation refused: another token, event mode, intermediate variables */
    CHECK(!api.fmi3InstantiateCoSimulation("importer", other_token, NULL, fmi3False, fmi3False, fmi3False, fmi3False,
                                           NULL, 0, &log, logger, NULL) && log.errors == 1, "another model's token refused");
    fmi3ValueReference one = 1;
    CHECK(!api.fmi3InstantiateCoSimulation("importer", token, NULL, fmi3False, fmi3False, fmi3True, fmi3False,
                                           NULL, 0, &log, logger, NULL) && log.errors == 2, "event mode refused");
    CHECK(!api.fmi3InstantiateCoSimulation("importer", token, NULL, fmi3False, fmi3False, fmi3False, fmi3False,
                                           &one, 1, &log, logger, NULL) && log.errors == 3, "intermediate variables refused");

    fmi3Instance inst = start(&api, token, &log);
    CHECK(inst != NULL, "instantiated and initialized");
    double t = 0.0;
    CHECK(steps(&api, inst, &t, 50, 0.01, in_vr, in_n), "50 steps of 10 ms");

    /* wrong calls: refused, nothing changed */
    double before[64], after[64], bad[64];
    CHECK(api.fmi3GetFloat64(inst, &out_vr, 1, before, out_n) == fmi3OK, "output array read");
    for (size_t i = 0; i < in_n; i++) bad[i] = 0.0;
    bad[in_n - 1] = in_max * 2.0 + 1.0;
    REFUSED(api.fmi3SetFloat64(inst, &in_vr, 1, bad, in_n), "a value above the declared max");
    bad[in_n - 1] = NAN;
    REFUSED(api.fmi3SetFloat64(inst, &in_vr, 1, bad, in_n), "NaN");
    REFUSED(api.fmi3SetFloat64(inst, &in_vr, 1, bad, in_n + 1), "nValues not the array's size");
    REFUSED(api.fmi3SetFloat64(inst, &out_vr, 1, before, out_n), "setting an output");
    REFUSED(api.fmi3GetFloat64(inst, &out_vr, 1, NULL, out_n), "values NULL");
    REFUSED(api.fmi3DoStep(inst, t, 0.01, fmi3False, NULL, NULL, NULL, NULL), "fmi3DoStep with NULL results");
    REFUSED(api.fmi3DoStep(inst, t + 1.0, 0.01, fmi3False, (fmi3Boolean[1]){0}, (fmi3Boolean[1]){0},
                           (fmi3Boolean[1]){0}, (fmi3Float64[1]){0}), "fmi3DoStep at a time not the FMU's");
    REFUSED(api.fmi3EnterEventMode(inst), "fmi3EnterEventMode (no event mode)");
    CHECK(api.fmi3GetFloat64(inst, &out_vr, 1, after, out_n) == fmi3OK &&
          memcmp(before, after, sizeof(double) * out_n) == 0, "the refused calls changed nothing");

    /* state: taken, stepped past, restored, the same steps again give the same bits */
    fmi3FMUState state = NULL;
    CHECK(api.fmi3GetFMUState(inst, &state) == fmi3OK && state, "fmi3GetFMUState");
    double t0 = t, ahead[64], again[64];
    CHECK(steps(&api, inst, &t, 30, 0.01, in_vr, in_n), "30 steps ahead");
    api.fmi3GetFloat64(inst, &out_vr, 1, ahead, out_n);
    CHECK(api.fmi3SetFMUState(inst, state) == fmi3OK, "fmi3SetFMUState");
    t = t0;
    CHECK(steps(&api, inst, &t, 30, 0.01, in_vr, in_n), "the same 30 steps again");
    api.fmi3GetFloat64(inst, &out_vr, 1, again, out_n);
    CHECK(memcmp(ahead, again, sizeof(double) * out_n) == 0, "restored state: bit-identical outputs");

    /* serialized: round trip, then hostile bytes */
    size_t size = 0;
    CHECK(api.fmi3SerializedFMUStateSize(inst, state, &size) == fmi3OK && size > 72, "serialized size");
    fmi3Byte *bytes = malloc(size), *evil = malloc(size);
    if (!bytes || !evil) return fail("out of memory");
    REFUSED(api.fmi3SerializeFMUState(inst, state, bytes, size - 1), "a buffer one byte short");
    CHECK(api.fmi3SerializeFMUState(inst, state, bytes, size) == fmi3OK, "fmi3SerializeFMUState");
    fmi3FMUState copy = NULL;
    CHECK(api.fmi3DeserializeFMUState(inst, bytes, size, &copy) == fmi3OK && copy, "fmi3DeserializeFMUState");
    CHECK(api.fmi3SetFMUState(inst, copy) == fmi3OK, "the deserialized state restored");
    t = t0;
    CHECK(steps(&api, inst, &t, 30, 0.01, in_vr, in_n), "the same 30 steps from it");
    api.fmi3GetFloat64(inst, &out_vr, 1, again, out_n);
    CHECK(memcmp(ahead, again, sizeof(double) * out_n) == 0, "deserialized state: bit-identical outputs");

    fmi3FMUState untouched = copy;
    memcpy(evil, bytes, size);
    evil[size / 2] ^= 0x40;
    REFUSED(api.fmi3DeserializeFMUState(inst, evil, size, &copy), "one flipped byte (checksum)");
    REFUSED(api.fmi3DeserializeFMUState(inst, bytes, size - 1, &copy), "truncated by one byte");
    REFUSED(api.fmi3DeserializeFMUState(inst, bytes, 64, &copy), "the header alone");
    memcpy(evil, bytes, size);
    evil[4] = '2';   /* "RFMU2": the FMI 2.0 build's format */
    REFUSED(api.fmi3DeserializeFMUState(inst, evil, size, &copy), "the FMI 2.0 format's header");
    /* checksum right, content not: the first Float64 of the model data (64-byte header,
     * 56-byte snapshot header, then steps, start_time, partial_time) made NaN, then 1e300 */
    double forged[2] = {NAN, 1e300};
    for (int k = 0; k < 2; k++) {
        memcpy(evil, bytes, size);
        memcpy(evil + 64 + 56 + 24, &forged[k], sizeof forged[k]);
        reseal(evil, size);
        REFUSED(api.fmi3DeserializeFMUState(inst, evil, size, &copy), k ? "a resealed state with a value out of range"
                                                                         : "a resealed state with a NaN");
    }
    memcpy(evil, bytes, size);
    memset(evil + 64 + 48, 0x7f, 4);   /* the state-machine value */
    reseal(evil, size);
    REFUSED(api.fmi3DeserializeFMUState(inst, evil, size, &copy), "a resealed state with a bad state-machine value");
    CHECK(copy == untouched, "a refused deserialization leaves *FMUState as it was");

    /* another model's state, live and serialized */
    Log other_log = {0, ""};
    fmi3Instance foreign = start(&other, other_token, &other_log);
    CHECK(foreign != NULL, "another model instantiated");
    fmi3FMUState foreign_state = NULL;
    CHECK(other.fmi3GetFMUState(foreign, &foreign_state) == fmi3OK, "its state taken");
    size_t fsize = 0;
    CHECK(other.fmi3SerializedFMUStateSize(foreign, foreign_state, &fsize) == fmi3OK, "its serialized size");
    fmi3Byte *fbytes = malloc(fsize);
    if (!fbytes) return fail("out of memory");
    CHECK(other.fmi3SerializeFMUState(foreign, foreign_state, fbytes, fsize) == fmi3OK, "its state serialized");
    REFUSED(api.fmi3DeserializeFMUState(inst, fbytes, fsize, &copy), "another model's serialized state");
    REFUSED(api.fmi3SetFMUState(inst, foreign_state), "another model's live state");
    CHECK(api.fmi3GetFloat64(inst, &out_vr, 1, after, out_n) == fmi3OK &&
          memcmp(after, ahead, sizeof(double) * out_n) == 0, "the instance is unchanged by the hostile states");
    CHECK(steps(&api, inst, &t, 5, 0.01, in_vr, in_n), "and still steps");

    other.fmi3FreeFMUState(foreign, &foreign_state);
    other.fmi3FreeInstance(foreign);
    CHECK(api.fmi3FreeFMUState(inst, &state) == fmi3OK && state == NULL, "fmi3FreeFMUState");
    api.fmi3FreeFMUState(inst, &copy);
    CHECK(api.fmi3Terminate(inst) == fmi3OK, "fmi3Terminate");
    api.fmi3FreeInstance(inst);
    free(bytes);
    free(evil);
    free(fbytes);
    printf("PASS\n");
    return 0;
}
