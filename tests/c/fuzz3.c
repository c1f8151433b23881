/* Random FMI 3.0 call sequences against the FMI 3.0 twins (sanitizer builds), all four
 * in one process (tests/test_fmi3_fuzz.py): any order of calls, hostile values, steps,
 * foreign and mutated states.  Properties checked after every call:
 *   - a call that returns fmi3Error has logged an error message (never a silent refusal);
 *   - fmi3GetFloat64 that returns fmi3OK hands out finite numbers only;
 *   - a refused fmi3SetFloat64 changes nothing that fmi3GetFloat64 reads;
 * and the sanitizers see no memory error, leak or undefined behaviour.
 *
 *     fuzz3 SEED N (SO TOKEN META) x 4 (NCPG, Pike, Servo, Imu)
 *
 * META: one FMI 3.0 variable a line, "vr type size causality min max" (type F, I or B;
 * causality p parameter, i input, o output, x other).  Prints "fuzz3 OK: seed S, N
 * sequences, C calls, R resealed states refused" or "FAIL ..." with the sequence's seed. */
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#define FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3Terminate) X(fmi3Reset) X(fmi3DoStep) X(fmi3GetFloat64) X(fmi3SetFloat64) \
    X(fmi3GetInt32) X(fmi3SetInt32) X(fmi3GetBoolean) X(fmi3SetBoolean) X(fmi3SetDebugLogging) \
    X(fmi3GetFMUState) X(fmi3SetFMUState) X(fmi3FreeFMUState) X(fmi3SerializedFMUStateSize) \
    X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) X(fmi3EnterEventMode) X(fmi3EnterStepMode)

#define N_MODELS 4
#define MAX_VARS 128
#define MAX_VALUES 64
#define N_SLOTS 3

typedef struct {
#define FIELD(f) f##TYPE *f;
    FUNCTIONS(FIELD)
#undef FIELD
} Api;

typedef struct { unsigned vr; char type, causality; unsigned size; double min, max; } Var;

typedef struct {
    Api api;
    const char *token;
    Var vars[MAX_VARS];
    int n_vars;
} Model;

typedef struct { long errors; } Log;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)category; (void)message;
    if (status == fmi3Error) ((Log *)env)->errors++;
}

static uint64_t rng;
static uint64_t next(void) {   /* splitmix64 */
    uint64_t z = (rng += UINT64_C(0x9e3779b97f4a7c15));
    z = (z ^ (z >> 30)) * UINT64_C(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94d049bb133111eb);
    return z ^ (z >> 31);
}
static unsigned pick(unsigned n) { return (unsigned)(next() % n); }
static double uniform(void) { return (double)(next() >> 11) / 9007199254740992.0; }

static void reseal(fmi3Byte *p, size_t size) {
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    for (size_t i = 0; i + 8 < size; i++) { h ^= p[i]; h *= UINT64_C(0x100000001b3); }
    for (int k = 0; k < 8; k++) p[size - 8 + (size_t)k] = (fmi3Byte)((h >> (8 * k)) & 0xffu);
}

static int load(Model *m, const char *so, const char *token, const char *meta) {
    void *h = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("FAIL: dlopen %s: %s\n", so, dlerror()); return 0; }
#define LOAD(f) m->api.f = (f##TYPE *)dlsym(h, #f); if (!m->api.f) { printf("FAIL: %s missing\n", #f); return 0; }
    FUNCTIONS(LOAD)
#undef LOAD
    m->token = token;
    FILE *f = fopen(meta, "r");
    if (!f) { printf("FAIL: cannot read %s\n", meta); return 0; }
    m->n_vars = 0;
    Var v;
    char min[64], max[64];
    while (m->n_vars < MAX_VARS && fscanf(f, "%u %c %u %c %63s %63s", &v.vr, &v.type, &v.size, &v.causality, min, max) == 6) {
        v.min = strtod(min, NULL);
        v.max = strtod(max, NULL);
        if (v.size > MAX_VALUES) v.size = MAX_VALUES;
        m->vars[m->n_vars++] = v;
    }
    fclose(f);
    return m->n_vars > 0;
}

static double hostile_value(const Var *v) {
    double lo = isfinite(v->min) ? v->min : -10.0, hi = isfinite(v->max) ? v->max : 10.0;
    switch (pick(10)) {
    case 0: return NAN;
    case 1: return pick(2) ? INFINITY : -INFINITY;
    case 2: return hi + 1.0 + fabs(hi);
    case 3: return lo - 1.0 - fabs(lo);
    case 4: return lo;
    case 5: return hi;
    default: return lo + (hi - lo) * uniform();
    }
}

typedef struct {
    Model *m;
    fmi3Instance inst;
    Log log;
    fmi3FMUState slots[N_SLOTS];
    double t;
} Live;

static unsigned long long calls, resealed_refused, resealed_accepted;
static unsigned long long seq_seed;

#define FAILF(...) do { printf("FAIL (sequence seed %llu): ", seq_seed); printf(__VA_ARGS__); printf("\n"); return 0; } while (0)

/* the property every call must keep: an error is never silent */
#define CALL(live, expr, name) do {                                                     \
        long before_ = (live)->log.errors;                                              \
        st = (expr);                                                                    \
        calls++;                                                                        \
        if (st == fmi3Error && (live)->log.errors == before_) FAILF("%s returned fmi3Error without a logged message", name); \
    } while (0)

static const Var *random_var(const Model *m, char type) {
    for (int tries = 0; tries < 8; tries++) {
        const Var *v = &m->vars[pick((unsigned)m->n_vars)];
        if (v->type == type) return v;
    }
    return NULL;
}

static int one_call(Live *all, Live *L) {
    Model *m = L->m;
    const Api *a = &m->api;
    fmi3Status st;
    double values[MAX_VALUES + 1], check[MAX_VALUES + 1], again[MAX_VALUES + 1];
    switch (pick(14)) {
    case 0: {
        double start = pick(8) ? 0.0 : (pick(2) ? NAN : 1e6 * uniform());
        CALL(L, a->fmi3EnterInitializationMode(L->inst, fmi3False, 0.0, start, pick(2), start + 100.0 * uniform()),
             "fmi3EnterInitializationMode");
        if (st == fmi3OK) L->t = start;
        break;
    }
    case 1: CALL(L, a->fmi3ExitInitializationMode(L->inst), "fmi3ExitInitializationMode"); break;
    case 2: case 3: {
        const Var *v = random_var(m, 'F');
        if (!v) break;
        size_t n = v->size + (pick(10) == 0 ? 1 : 0);
        for (size_t i = 0; i < n; i++) values[i] = pick(3) ? hostile_value(v) : v->min + (v->max - v->min) * 0.5;
        fmi3ValueReference vr = pick(20) ? v->vr : 1000u + pick(5);
        int before_ok = a->fmi3GetFloat64(L->inst, &v->vr, 1, check, v->size) == fmi3OK;
        CALL(L, a->fmi3SetFloat64(L->inst, &vr, 1, values, n), "fmi3SetFloat64");
        if (st == fmi3Error && before_ok && a->fmi3GetFloat64(L->inst, &v->vr, 1, again, v->size) == fmi3OK &&
            memcmp(check, again, sizeof(double) * v->size) != 0)
            FAILF("a refused fmi3SetFloat64 of vr %u changed its values", v->vr);
        break;
    }
    case 4: {
        const Var *v = &m->vars[pick((unsigned)m->n_vars)];
        CALL(L, a->fmi3GetFloat64(L->inst, &v->vr, 1, values, v->type == 'F' ? v->size : 1), "fmi3GetFloat64");
        if (st == fmi3OK)
            for (unsigned i = 0; i < v->size; i++)
                if (!isfinite(values[i])) FAILF("fmi3GetFloat64 of vr %u returned fmi3OK with %g", v->vr, values[i]);
        break;
    }
    case 5: {
        const Var *v = &m->vars[pick((unsigned)m->n_vars)];
        fmi3Int32 iv[MAX_VALUES];
        fmi3Boolean bv[MAX_VALUES];
        for (unsigned i = 0; i < v->size; i++) { iv[i] = (fmi3Int32)(next() % 7) - 3; bv[i] = (fmi3Boolean)pick(2); }
        if (pick(2)) CALL(L, a->fmi3SetInt32(L->inst, &v->vr, 1, iv, v->size), "fmi3SetInt32");
        else CALL(L, a->fmi3SetBoolean(L->inst, &v->vr, 1, bv, v->size), "fmi3SetBoolean");
        if (pick(2)) CALL(L, a->fmi3GetInt32(L->inst, &v->vr, 1, iv, v->size), "fmi3GetInt32");
        else CALL(L, a->fmi3GetBoolean(L->inst, &v->vr, 1, bv, v->size), "fmi3GetBoolean");
        break;
    }
    case 6: case 7: {
        static const double steps[] = {0.01, 0.0137, 0.001, 0.05, -0.01, 0.0, 1e-15, 1e4};
        double h = pick(3) ? steps[pick(4)] : steps[pick(8)];
        fmi3ValueReference time_vr = 0;
        double t = L->t;
        if (a->fmi3GetFloat64(L->inst, &time_vr, 1, &t, 1) != fmi3OK) t = L->t;
        if (pick(15) == 0) t += 1.0;
        fmi3Boolean ev, term, early;
        fmi3Float64 last;
        CALL(L, a->fmi3DoStep(L->inst, t, h, fmi3False, &ev, &term, &early, &last), "fmi3DoStep");
        if (st <= fmi3Warning && (ev || term || early || !(last > t))) FAILF("fmi3DoStep's results are inconsistent");
        break;
    }
    case 8: {
        unsigned s = pick(N_SLOTS);
        CALL(L, a->fmi3GetFMUState(L->inst, &L->slots[s]), "fmi3GetFMUState");
        break;
    }
    case 9: {   /* a state of this model or of another one */
        Live *from = &all[pick(N_MODELS)];
        fmi3FMUState s = from->slots[pick(N_SLOTS)];
        if (s) CALL(L, a->fmi3SetFMUState(L->inst, s), "fmi3SetFMUState");
        break;
    }
    case 10: {   /* serialize a state, mutate it, deserialize it into a slot */
        Live *from = &all[pick(N_MODELS)];
        fmi3FMUState s = from->slots[pick(N_SLOTS)];
        size_t size = 0;
        if (!s || from->m->api.fmi3SerializedFMUStateSize(from->inst, s, &size) != fmi3OK) break;
        fmi3Byte *b = malloc(size);
        if (!b) FAILF("out of memory");
        if (from->m->api.fmi3SerializeFMUState(from->inst, s, b, size) != fmi3OK) { free(b); FAILF("serialize failed"); }
        size_t n = size;
        int mutated = 0, sealed = 0;
        switch (pick(5)) {
        case 0: break;
        case 1: b[pick((unsigned)size)] ^= (fmi3Byte)(1u << pick(8)); mutated = 1; break;
        case 2: n = pick((unsigned)size); mutated = 1; break;
        default:   /* content behind a valid checksum */
            if (size > 200) {   /* a double of the model data (after 64 + 56 header bytes) */
                size_t at = 64 + 56 + 8 * (size_t)pick((unsigned)((size - 64 - 56 - 8) / 8));
                double x = hostile_value(&m->vars[pick((unsigned)m->n_vars)]);
                memcpy(b + at, &x, sizeof x);
                reseal(b, size);
                mutated = sealed = 1;
            }
        }
        unsigned slot = pick(N_SLOTS);
        CALL(L, a->fmi3DeserializeFMUState(L->inst, b, n, &L->slots[slot]), "fmi3DeserializeFMUState");
        if (sealed && from == L) { if (st == fmi3OK) resealed_accepted++; else resealed_refused++; }
        if (!mutated && from != L && st == fmi3OK) { free(b); FAILF("another model's serialized state was accepted"); }
        free(b);
        break;
    }
    case 11: {
        unsigned s = pick(N_SLOTS);
        if (L->slots[s]) CALL(L, a->fmi3FreeFMUState(L->inst, &L->slots[s]), "fmi3FreeFMUState");
        break;
    }
    case 12:
        switch (pick(4)) {
        case 0: CALL(L, a->fmi3Reset(L->inst), "fmi3Reset"); L->t = 0.0; break;
        case 1: CALL(L, a->fmi3Terminate(L->inst), "fmi3Terminate"); break;
        case 2: CALL(L, a->fmi3EnterEventMode(L->inst), "fmi3EnterEventMode"); break;
        default: CALL(L, a->fmi3EnterStepMode(L->inst), "fmi3EnterStepMode"); break;
        }
        break;
    default: {
        static const char *const names[] = {"logEvents", "logStatusWarning", "logAll", "nonsense"};
        fmi3String cats[1] = {names[pick(4)]};
        CALL(L, a->fmi3SetDebugLogging(L->inst, (fmi3Boolean)pick(2), pick(2), cats), "fmi3SetDebugLogging");
    }
    }
    return 1;
}

static int sequence(Model *models) {
    Live all[N_MODELS];
    memset(all, 0, sizeof all);
    for (int k = 0; k < N_MODELS; k++) {
        Live *L = &all[k];
        L->m = &models[k];
        /* a bad instantiation first, now and then: NULL and a logged error */
        if (pick(4) == 0) {
            int how = (int)pick(3);
            fmi3ValueReference one = 1;
            fmi3Instance bad = L->m->api.fmi3InstantiateCoSimulation(
                how == 0 ? "" : "fuzz", how == 1 ? models[(k + 1) % N_MODELS].token : L->m->token, NULL, fmi3False,
                fmi3False, how == 2, fmi3False, &one, 0, &L->log, logger, NULL);
            calls++;
            if (bad || L->log.errors != 1) FAILF("a bad fmi3InstantiateCoSimulation (case %d) was not refused with a message", how);
            L->log.errors = 0;
        }
        L->inst = L->m->api.fmi3InstantiateCoSimulation("fuzz", L->m->token, NULL, fmi3False, (fmi3Boolean)pick(2),
                                                        fmi3False, (fmi3Boolean)pick(2), NULL, 0, &L->log, logger, NULL);
        calls++;
        if (!L->inst) FAILF("fmi3InstantiateCoSimulation failed");
    }
    unsigned n = 10 + pick(40);
    for (unsigned i = 0; i < n; i++)
        if (!one_call(all, &all[pick(N_MODELS)])) return 0;
    for (int k = 0; k < N_MODELS; k++) {
        Live *L = &all[k];
        for (int s = 0; s < N_SLOTS; s++)
            if (L->slots[s] && L->m->api.fmi3FreeFMUState(L->inst, &L->slots[s]) != fmi3OK) FAILF("fmi3FreeFMUState of its own state failed");
        L->m->api.fmi3FreeInstance(L->inst);
    }
    return 1;
}

int main(int argc, char **argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc != 3 + 3 * N_MODELS) { printf("FAIL: usage: fuzz3 SEED N (SO TOKEN META) x 4\n"); return 2; }
    unsigned long long seed = strtoull(argv[1], NULL, 10), n = strtoull(argv[2], NULL, 10);
    Model models[N_MODELS];
    for (int k = 0; k < N_MODELS; k++)
        if (!load(&models[k], argv[3 + 3 * k], argv[4 + 3 * k], argv[5 + 3 * k])) return 1;
    for (unsigned long long i = 0; i < n; i++) {
        seq_seed = seed * 1000003ull + i;
        rng = seq_seed;
        if (!sequence(models)) return 1;
    }
    printf("fuzz3 OK: seed %llu, %llu sequences, %llu calls, %llu resealed states refused, %llu accepted\n", seed, n, calls,
           resealed_refused, resealed_accepted);
    return 0;
}
