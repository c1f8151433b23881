/* Random FMI 2.0 call sequences against the three models' sanitizer builds, loaded into
 * one process.  Seeded and reproducible: sequence k of seed S always makes the same calls.
 *     fuzz NCPG_LIB NCPG_META PIKE_LIB PIKE_META SERVO_LIB SERVO_META SEED N_SEQUENCES [ONLY_K]
 * Each sequence starts from nothing, makes up to MAX_CALLS random calls on up to six
 * instances (two per model), a pool of FMU states and a pool of serialized states, and
 * ends by freeing everything it owns.  Calls include wrong-state calls, NaN/inf/extreme
 * values, huge/zero/negative/non-multiple steps, states and buffers of another model,
 * corrupted, truncated and extended buffers, deserialization into existing states.
 * Besides ASan/UBSan (any report aborts the run) it checks invariants of the FMI
 * contract and the FMUs' own checks; on a violation it prints the sequence's call log and how to
 * replay it, and exits 1.  The work per sequence is bounded: valid steps take at most
 * 20 internal steps, and steps beyond the FMU's limit must be refused at once. */
#include <float.h>
#include <stdbool.h>

#include "harness.h"

#define MAX_CALLS 64
#define N_MODELS 4
#define N_INST (2 * N_MODELS)   /* instances 0, 1: NCPG; 2, 3: Pike; 4, 5: Servo; 6, 7: Imu */
#define N_STATES 6
#define N_BUFS 4
#define MAX_INTERNAL_STEPS 100000.0   /* per fmi2DoStep (doc.md) */

typedef struct { uint64_t s; } Rng;
static uint64_t next(Rng *r) {      /* splitmix64 */
    uint64_t z = (r->s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
static unsigned rnd(Rng *r, unsigned n) { return (unsigned)(next(r) % n); }
static double unif(Rng *r) { return (double)(next(r) >> 11) * (1.0 / 9007199254740992.0); }

enum { P_UNKNOWN, P_INSTANTIATED, P_INIT, P_STEP_COMPLETE, P_TERMINATED };

typedef struct {
    fmi2Component c;
    int phase;
    HLog log;
    fmi2CallbackFunctions cb;
} Inst;

typedef struct { fmi2FMUstate p; int model; } State;
typedef struct { fmi2Byte *b; size_t n; int model; } Buf;

static HFmu fmu[N_MODELS];
static Inst inst[N_INST];
static State st[N_STATES];
static Buf buf[N_BUFS];
static long calls_total;
static int n_calls_seq;

/* call log of the current sequence */
static char logbuf[MAX_CALLS * 4][160];
static int n_log;
static unsigned long long g_seed;
static long g_seq;
static const char *g_argv[2 * N_MODELS + 2];

static uint64_t digest;   /* FNV-1a of every call noted in the sequence */

static void note(const char *fmt, ...) {
    char line[sizeof logbuf[0]];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    for (const char *p = line; *p; p++) digest = (digest ^ (unsigned char)*p) * 0x100000001B3ull;
    if (n_log < (int)(sizeof logbuf / sizeof logbuf[0])) memcpy(logbuf[n_log++], line, sizeof line);
}

static long violations;

static void fail(int line, const char *what) {
    /* FUZZ_KEEP_GOING=1: report and go on, to see what the sanitizers find next */
    if (getenv("FUZZ_KEEP_GOING")) {
        if (violations++ < 20)
            fprintf(stderr, "fuzz: invariant violated (fuzz.c:%d): %s (seed %llu, sequence %ld, call %d)\n",
                    line, what, g_seed, g_seq, n_calls_seq);
        return;
    }
    fprintf(stderr, "fuzz: invariant violated (fuzz.c:%d): %s\n  seed %llu, sequence %ld, call %d\n",
            line, what, g_seed, g_seq, n_calls_seq);
    for (int i = 0; i < n_log; i++) fprintf(stderr, "    %s\n", logbuf[i]);
    fprintf(stderr, "  replay: fuzz");
    for (int a = 1; a <= 2 * N_MODELS; a++) fprintf(stderr, " %s", g_argv[a]);
    fprintf(stderr, " %llu %ld %ld\n", g_seed, g_seq + 1, g_seq);
    exit(1);
}
#define CHECK(cond) do { if (!(cond)) fail(__LINE__, #cond); } while (0)

static int model_of(int i) { return i / 2; }
/* A model other than m, at random. */
static int other_model(Rng *r, int m) { return (m + 1 + (int)rnd(r, N_MODELS - 1)) % N_MODELS; }
/* fmi2Discard: a value refused by fmi2SetReal/fmi2SetInteger (checked there to come from nothing else) */
static bool known_status(fmi2Status s) { return s == fmi2OK || s == fmi2Warning || s == fmi2Discard || s == fmi2Error; }

static void count(void) { calls_total++; }

/* coverage: how often the interesting outcomes happened */
static long n_resealed_ok, n_resealed_refused;   /* content changes behind a valid checksum */
static long n_steps_ok, n_internal_steps, n_steps_refused, n_deser_ok, n_deser_refused, n_deser_existing_kept,
    n_set_state_ok, n_cross_refused, n_set_ok, n_set_refused;

/* ---------------------------------------------------------------- values */

static double pick_value(Rng *r, const HVar *v) {
    double lo = v->min, hi = v->max;
    switch (rnd(r, 20)) {
    case 0: return NAN;
    case 1: return INFINITY;
    case 2: return -INFINITY;
    case 3: return DBL_MAX;
    case 4: return -DBL_MAX;
    case 5: return 1e300;
    case 6: return 0.0;
    case 7: return -1.0;
    case 8: return isfinite(lo) ? lo : -1e300;
    case 9: return isfinite(hi) ? hi : 1e300;
    case 10: return nextafter(lo, -INFINITY);
    case 11: return nextafter(hi, INFINITY);
    case 12: return 4.9e-324;
    case 13: return v->start * (1.0 + 1e-3 * (unif(r) - 0.5));
    default:
        if (isfinite(lo) && isfinite(hi)) return lo + (hi - lo) * unif(r);
        return v->start + (unif(r) - 0.5) * 10.0;
    }
}

static bool settable_in(const HVar *v, int phase) {
    if (v->causality == 'i') return phase == P_INSTANTIATED || phase == P_INIT || phase == P_STEP_COMPLETE;
    if (v->causality == 'p' && v->variability == 'f') return phase == P_INSTANTIATED || phase == P_INIT;
    if (v->causality == 'p' && v->variability == 't') return phase == P_INSTANTIATED || phase == P_INIT || phase == P_STEP_COMPLETE;
    return false;
}

/* ---------------------------------------------------------------- helpers */

static double now(int i) {
    const HFmu *f = &fmu[model_of(i)];
    double t = 0.0;
    count();
    if (f->fmi2GetRealStatus(inst[i].c, fmi2LastSuccessfulTime, &t) != fmi2OK) return NAN;
    return t;
}

static void check_outputs_finite(int i) {
    const HFmu *f = &fmu[model_of(i)];
    fmi2ValueReference vr[H_MAX_VARS];
    double val[H_MAX_VARS];
    int n = 0;
    for (int k = 0; k < f->n_var; k++) if (f->var[k].type == 'R') vr[n++] = f->var[k].vr;
    count();
    fmi2Status s = f->fmi2GetReal(inst[i].c, vr, (size_t)n, val);
    CHECK(known_status(s));
    /* outputs computed from refused parameters (the N-CPG's unstable dt in initialization
     * mode) end in fmi2Error and the FMU's error state: what may be set is unknown now */
    if (s == fmi2Error) inst[i].phase = P_UNKNOWN;
    if (s == fmi2OK)
        for (int k = 0; k < n; k++)
            if (!isfinite(val[k])) {
                char msg[160];
                snprintf(msg, sizeof msg, "fmi2GetReal returned fmi2OK with %s = %g", f->var[k].name, val[k]);
                fail(__LINE__, msg);
            }
}

static void free_state_slot(int k) {
    if (!st[k].p) return;
    const HFmu *f = &fmu[st[k].model];
    /* any live instance of the state's model frees it */
    int owner = -1;
    for (int i = 0; i < N_INST; i++) if (inst[i].c && model_of(i) == st[k].model) owner = i;
    if (owner < 0) return;   /* kept until an instance exists (freed at sequence end) */
    count();
    fmi2Status s = f->fmi2FreeFMUstate(inst[owner].c, &st[k].p);
    CHECK(s == fmi2OK && st[k].p == NULL);
}

static void free_buf(int k) {
    free(buf[k].b);
    buf[k].b = NULL;
    buf[k].n = 0;
}

/* ---------------------------------------------------------------- operations */

static void op_instantiate(Rng *r) {
    int i = (int)rnd(r, N_INST), m = model_of(i);
    const HFmu *f = &fmu[m];
    if (inst[i].c) return;
    unsigned how = rnd(r, 8);
    const char *guid = how == 1 ? "{00000000-0000-0000-0000-000000000000}" : how == 2 ? fmu[(m + 1) % N_MODELS].guid : f->guid;
    const char *name = how == 3 ? NULL : how == 4 ? "" : "fuzz";
    fmi2Type type = how == 5 ? fmi2ModelExchange : fmi2CoSimulation;
    inst[i].cb.logger = h_logger;
    inst[i].cb.allocateMemory = calloc;
    inst[i].cb.freeMemory = free;
    inst[i].cb.stepFinished = NULL;
    inst[i].cb.componentEnvironment = &inst[i].log;
    note("inst%d = %s.fmi2Instantiate(how %u)", i, f->label, how);
    count();
    fmi2Component c = f->fmi2Instantiate(name, type, guid, "", how == 6 ? NULL : &inst[i].cb, fmi2False,
                                         rnd(r, 2) ? fmi2True : fmi2False);
    if (how >= 1 && how <= 5) { CHECK(c == NULL); return; }
    CHECK(c != NULL);
    inst[i].c = c;
    inst[i].phase = P_INSTANTIATED;
}

static void op_free_instance(Rng *r) {
    int i = (int)rnd(r, N_INST);
    if (!inst[i].c || rnd(r, 3)) return;   /* rarely: instances are needed for everything else */
    note("%s.fmi2FreeInstance(inst%d)", fmu[model_of(i)].label, i);
    count();
    fmu[model_of(i)].fmi2FreeInstance(inst[i].c);
    inst[i].c = NULL;
}

static void op_lifecycle(Rng *r, int i) {
    const HFmu *f = &fmu[model_of(i)];
    fmi2Component c = inst[i].c;
    int ph = inst[i].phase;
    fmi2Status s;
    switch (rnd(r, 6)) {
    case 0: {
        double t0 = rnd(r, 4) == 0 ? (rnd(r, 2) ? NAN : 1e300) : (rnd(r, 3) == 0 ? -5.0 : 0.0);
        double t1 = rnd(r, 3) == 0 ? t0 - 1.0 : t0 + 10.0;
        int stop = (int)rnd(r, 2);
        note("%s.fmi2SetupExperiment(inst%d, start %g, stop %d %g)", f->label, i, t0, stop, t1);
        count();
        s = f->fmi2SetupExperiment(c, fmi2False, 0.0, t0, stop, t1);
        CHECK(known_status(s));
        if (ph != P_INSTANTIATED && ph != P_UNKNOWN) CHECK(s == fmi2Error);
        if (!isfinite(t0)) CHECK(s == fmi2Error);
        break;
    }
    case 1:
        note("%s.fmi2EnterInitializationMode(inst%d)", f->label, i);
        count();
        s = f->fmi2EnterInitializationMode(c);
        CHECK(known_status(s));
        if (ph == P_INSTANTIATED) CHECK(s == fmi2OK);
        else if (ph != P_UNKNOWN) CHECK(s == fmi2Error);
        if (s == fmi2OK) inst[i].phase = P_INIT;
        break;
    case 2:
        note("%s.fmi2ExitInitializationMode(inst%d)", f->label, i);
        count();
        s = f->fmi2ExitInitializationMode(c);
        CHECK(known_status(s));
        if (ph != P_INIT && ph != P_UNKNOWN) CHECK(s == fmi2Error);
        if (s <= fmi2Warning) inst[i].phase = P_STEP_COMPLETE;
        else if (ph == P_INIT) inst[i].phase = P_UNKNOWN;
        if (s <= fmi2Warning) check_outputs_finite(i);
        break;
    case 3:
        note("%s.fmi2Terminate(inst%d)", f->label, i);
        count();
        s = f->fmi2Terminate(c);
        CHECK(known_status(s));
        if (ph == P_STEP_COMPLETE) CHECK(s == fmi2OK);
        if (s == fmi2OK) inst[i].phase = P_TERMINATED;
        break;
    case 4:
        note("%s.fmi2Reset(inst%d)", f->label, i);
        count();
        s = f->fmi2Reset(c);
        CHECK(s == fmi2OK);                 /* in every state, whatever was restored before */
        inst[i].phase = P_INSTANTIATED;
        break;
    default: {
        const fmi2String cats[] = {"logEvents", "logStatusWarning", "nonsense", "logAll"};
        size_t n = rnd(r, 3);
        note("%s.fmi2SetDebugLogging(inst%d, %zu)", f->label, i, n);
        count();
        s = f->fmi2SetDebugLogging(c, rnd(r, 2) ? fmi2True : fmi2False, n, n ? &cats[rnd(r, 3)] : NULL);
        CHECK(known_status(s));
        break;
    }
    }
}

static void op_set(Rng *r, int i) {
    const HFmu *f = &fmu[model_of(i)];
    const HVar *v = &f->var[rnd(r, (unsigned)f->n_var)];
    fmi2Status s;
    if (rnd(r, 12) == 0) {       /* a value reference that does not exist */
        fmi2ValueReference bad = rnd(r, 2) ? 100000u : 0xFFFFFFFFu;
        double x = 1.0;
        note("%s.fmi2SetReal(inst%d, vr %u)", f->label, i, bad);
        count();
        CHECK(f->fmi2SetReal(inst[i].c, &bad, 1, &x) == fmi2Error);
        return;
    }
    if (v->type == 'I') {         /* declared range: accepted inside, fmi2Discard just outside */
        fmi2Integer x = (fmi2Integer)v->min - 2 + (fmi2Integer)rnd(r, (unsigned)(v->max - v->min) + 5);
        note("%s.fmi2SetInteger(inst%d, %s = %d)", f->label, i, v->name, (int)x);
        count();
        s = f->fmi2SetInteger(inst[i].c, &v->vr, 1, &x);
        CHECK(known_status(s));
        bool in_range = x >= v->min && x <= v->max;
        if (s == fmi2Discard) CHECK(!in_range);
        if (inst[i].phase != P_UNKNOWN) {
            CHECK((s == fmi2OK) == (in_range && settable_in(v, inst[i].phase)));
            if (!in_range && settable_in(v, inst[i].phase)) CHECK(s == fmi2Discard);
        }
        return;
    }
    if (v->type == 'B') {
        fmi2Boolean b = (fmi2Boolean)(rnd(r, 3) == 0 ? 7 : (int)rnd(r, 2));
        note("%s.fmi2SetBoolean(inst%d, %s = %d)", f->label, i, v->name, b);
        count();
        s = f->fmi2SetBoolean(inst[i].c, &v->vr, 1, &b);
        CHECK(known_status(s));
        if (inst[i].phase != P_UNKNOWN) CHECK((s == fmi2OK) == settable_in(v, inst[i].phase));
        return;
    }
    double x = pick_value(r, v);
    note("%s.fmi2SetReal(inst%d, %s = %.17g)", f->label, i, v->name, x);
    count();
    s = f->fmi2SetReal(inst[i].c, &v->vr, 1, &x);
    CHECK(known_status(s));
    bool valid = isfinite(x) && x >= v->min && x <= v->max;
    /* a value refused: fmi2Discard where the variable may be set now, else the call's fmi2Error */
    if (!valid) CHECK(s == fmi2Discard || s == fmi2Error);
    if (s == fmi2Discard) CHECK(!valid);
    if (!valid && inst[i].phase != P_UNKNOWN && settable_in(v, inst[i].phase)) CHECK(s == fmi2Discard);
    if (s == fmi2OK) n_set_ok++; else n_set_refused++;
    /* the declared range is what the binary accepts */
    if (inst[i].phase != P_UNKNOWN) CHECK((s == fmi2OK) == (valid && settable_in(v, inst[i].phase)));
}

/* Reset, set up, set a few variables (any values), initialize: instances spend most of
 * a sequence able to step. */
static void op_bring_up(Rng *r, int i) {
    const HFmu *f = &fmu[model_of(i)];
    note("%s: bring up inst%d", f->label, i);
    count();
    CHECK(f->fmi2Reset(inst[i].c) == fmi2OK);
    inst[i].phase = P_INSTANTIATED;
    count();
    CHECK(f->fmi2SetupExperiment(inst[i].c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK);
    for (unsigned j = rnd(r, 4); j > 0; j--) op_set(r, i);
    count();
    CHECK(f->fmi2EnterInitializationMode(inst[i].c) == fmi2OK);
    inst[i].phase = P_INIT;
    for (unsigned j = rnd(r, 2); j > 0; j--) op_set(r, i);
    count();
    fmi2Status s = f->fmi2ExitInitializationMode(inst[i].c);
    CHECK(known_status(s));
    inst[i].phase = s <= fmi2Warning ? P_STEP_COMPLETE : P_UNKNOWN;
    if (s <= fmi2Warning) check_outputs_finite(i);
}

static void op_get(Rng *r, int i) {
    const HFmu *f = &fmu[model_of(i)];
    if (rnd(r, 4) == 0) {
        fmi2ValueReference vr[3] = {0, 100000u, 1};
        double val[3];
        note("%s.fmi2GetReal(inst%d, bad vr)", f->label, i);
        count();
        CHECK(f->fmi2GetReal(inst[i].c, vr, 3, val) == fmi2Error);
        return;
    }
    if (rnd(r, 4) == 0) {
        fmi2ValueReference vr = 0;
        note("%s.fmi2GetReal(inst%d, NULL value)", f->label, i);
        count();
        CHECK(f->fmi2GetReal(inst[i].c, &vr, 1, NULL) == fmi2Error);
        return;
    }
    note("%s.fmi2GetReal(inst%d, all)", f->label, i);
    check_outputs_finite(i);
}

static void op_step(Rng *r, int i) {
    const HFmu *f = &fmu[model_of(i)];
    double dt = f->dt_start;            /* dt may have been changed: then most steps are refused */
    double t = now(i);
    if (!isfinite(t)) t = 0.0;
    double h;
    bool must_refuse = false;
    switch (rnd(r, 32)) {
    case 0: h = 0.0; must_refuse = true; break;
    case 1: h = -dt; must_refuse = true; break;
    case 2: h = NAN; must_refuse = true; break;
    case 3: h = INFINITY; must_refuse = true; break;
    case 4: h = 1e300; must_refuse = true; break;
    case 5: h = ldexp(1.0, 64) * 0.1; must_refuse = true; break;   /* >= 2^64 steps of any dt <= 0.1 */
    case 6:                                                         /* >= 1e7 steps of any dt <= 0.1 */
        if (getenv("FUZZ_KEEP_GOING")) return;   /* an unfixed build would run it for minutes */
        h = 1e6; must_refuse = true; break;
    case 7: h = dt * 1.5; break;
    case 8: t += rnd(r, 2) ? 1.0 : -dt; h = dt; break;             /* wrong communication point */
    case 9: h = 4.9e-324; must_refuse = true; break;
    default: h = dt * (double)(1 + rnd(r, 20)); break;
    }
    double before = now(i);
    note("%s.fmi2DoStep(inst%d, t %.17g, h %.17g)", f->label, i, t, h);
    count();
    fmi2Status s = f->fmi2DoStep(inst[i].c, t, h, fmi2True);
    CHECK(known_status(s));
    if (must_refuse) CHECK(s == fmi2Error);
    double after = now(i);
    if (s == fmi2Error) {
        n_steps_refused++;
        CHECK((isnan(before) && isnan(after)) || before == after);   /* time did not move */
        if (inst[i].phase == P_STEP_COMPLETE) inst[i].phase = P_UNKNOWN;
    } else {
        CHECK(inst[i].phase == P_STEP_COMPLETE || inst[i].phase == P_UNKNOWN);
        CHECK(isfinite(after) && after > before);
        CHECK(fabs(after - before - h) <= 1e-9 * fmax(1.0, fabs(after)) + 1e-3 * dt);
        inst[i].phase = P_STEP_COMPLETE;
        n_steps_ok++;
        n_internal_steps += (long)floor(h / dt + 0.5);
        check_outputs_finite(i);
    }
}

static void op_misc(Rng *r, int i) {
    const HFmu *f = &fmu[model_of(i)];
    fmi2Component c = inst[i].c;
    fmi2Status s = fmi2OK, v = fmi2OK;
    switch (rnd(r, 6)) {
    case 0: note("%s.fmi2GetStatus(inst%d)", f->label, i); count();
        s = f->fmi2GetStatus(c, (fmi2StatusKind)rnd(r, 5), &v); break;
    case 1: { double x; note("%s.fmi2GetRealStatus(inst%d)", f->label, i); count();
        s = f->fmi2GetRealStatus(c, (fmi2StatusKind)rnd(r, 5), &x); if (s == fmi2OK) CHECK(isfinite(x)); break; }
    case 2: { fmi2Boolean b; note("%s.fmi2GetBooleanStatus(inst%d)", f->label, i); count();
        s = f->fmi2GetBooleanStatus(c, (fmi2StatusKind)rnd(r, 5), &b); break; }
    case 3: note("%s.fmi2CancelStep(inst%d)", f->label, i); count();
        CHECK(f->fmi2CancelStep(c) == fmi2Error); return;
    case 4: { const HVar *var = &f->var[rnd(r, (unsigned)f->n_var)];
        fmi2Integer order = (fmi2Integer)rnd(r, 4);
        double d = rnd(r, 4) == 0 ? NAN : (unif(r) - 0.5) * (rnd(r, 2) ? 1.0 : 1e6);
        note("%s.fmi2SetRealInputDerivatives(inst%d, %s, order %d, %g)", f->label, i, var->name, (int)order, d);
        count();
        s = f->fmi2SetRealInputDerivatives(c, &var->vr, 1, &order, &d);
        if (order < 1 || order > 2 || var->causality != 'i' || var->type != 'R') CHECK(s == fmi2Error);
        else if (isnan(d)) CHECK(s == fmi2Discard || s == fmi2Error);   /* a refused value, or a refused call */
        break; }
    default: { fmi2ValueReference vr = 0; double x = 0, dx = 1;
        note("%s.fmi2GetDirectionalDerivative(inst%d)", f->label, i); count();
        CHECK(f->fmi2GetDirectionalDerivative(c, &vr, 1, &vr, 1, &dx, &x) == fmi2Error); return; }
    }
    CHECK(s == fmi2OK || s == fmi2Error || s == fmi2Discard);
}

/* ---------------------------------------------------------------- FMU states */

static int slot_of_model(Rng *r, int m, bool want_full) {
    int cand[N_STATES], n = 0;
    for (int k = 0; k < N_STATES; k++)
        if ((want_full ? st[k].p != NULL && st[k].model == m : st[k].p == NULL)) cand[n++] = k;
    return n ? cand[rnd(r, (unsigned)n)] : -1;
}

/* Bytes of a state as its own model serializes it (NULL if no instance of it lives). */
static fmi2Byte *bytes_of(int k, size_t *n) {
    int m = st[k].model;
    for (int i = 0; i < N_INST; i++)
        if (inst[i].c && model_of(i) == m) { calls_total += 2; return h_serialize(&fmu[m], inst[i].c, st[k].p, n); }
    *n = 0;
    return NULL;
}

static void op_get_state(Rng *r, int i) {
    int m = model_of(i);
    const HFmu *f = &fmu[m];
    bool into_existing = rnd(r, 2), foreign = rnd(r, 4) == 0;
    int k = into_existing ? slot_of_model(r, foreign ? other_model(r, m) : m, true) : slot_of_model(r, m, false);
    if (k < 0) return;
    fmi2FMUstate before = st[k].p;
    note("%s.fmi2GetFMUstate(inst%d, slot %d of %s)", f->label, i, k, before ? fmu[st[k].model].label : "NULL");
    count();
    fmi2Status s = f->fmi2GetFMUstate(inst[i].c, &st[k].p);
    CHECK(known_status(s));
    if (before && st[k].model != m) { CHECK(s == fmi2Error && st[k].p == before); return; }
    if (s == fmi2OK) { CHECK(st[k].p != NULL); st[k].model = m; if (before) CHECK(st[k].p == before); }
    else CHECK(st[k].p == before);
}

static void op_set_state(Rng *r, int i) {
    int m = model_of(i);
    const HFmu *f = &fmu[m];
    bool foreign = rnd(r, 4) == 0;
    int k = slot_of_model(r, foreign ? other_model(r, m) : m, true);
    if (k < 0) {
        note("%s.fmi2SetFMUstate(inst%d, NULL)", f->label, i);
        count();
        CHECK(f->fmi2SetFMUstate(inst[i].c, NULL) == fmi2Error);
        return;
    }
    note("%s.fmi2SetFMUstate(inst%d, slot %d of %s)", f->label, i, k, fmu[st[k].model].label);
    count();
    fmi2Status s = f->fmi2SetFMUstate(inst[i].c, st[k].p);
    CHECK(known_status(s));
    if (st[k].model != m) { CHECK(s == fmi2Error); n_cross_refused++; }
    else CHECK(s == fmi2OK);              /* a state this model made is always restorable */
    if (s == fmi2OK) { inst[i].phase = P_UNKNOWN; n_set_state_ok++; }
}

static void op_free_state(Rng *r, int i) {
    int m = model_of(i);
    const HFmu *f = &fmu[m];
    bool foreign = rnd(r, 4) == 0;
    int k = slot_of_model(r, foreign ? other_model(r, m) : m, true);
    if (k < 0) {
        fmi2FMUstate none = NULL;
        note("%s.fmi2FreeFMUstate(inst%d, &NULL)", f->label, i);
        count();
        CHECK(known_status(f->fmi2FreeFMUstate(inst[i].c, &none)) && none == NULL);
        return;
    }
    fmi2FMUstate before = st[k].p;
    note("%s.fmi2FreeFMUstate(inst%d, slot %d of %s)", f->label, i, k, fmu[st[k].model].label);
    count();
    fmi2Status s = f->fmi2FreeFMUstate(inst[i].c, &st[k].p);
    if (st[k].model != m) CHECK(s == fmi2Error && st[k].p == before);
    else CHECK(s == fmi2OK && st[k].p == NULL);
}

static void op_serialize(Rng *r, int i) {
    int m = model_of(i);
    const HFmu *f = &fmu[m];
    bool foreign = rnd(r, 4) == 0;
    int k = slot_of_model(r, foreign ? other_model(r, m) : m, true);
    int b = (int)rnd(r, N_BUFS);
    if (k < 0) {
        k = slot_of_model(r, m, false);
        if (k < 0) return;
        note("%s.fmi2GetFMUstate(inst%d, slot %d of NULL)", f->label, i, k);
        count();
        if (f->fmi2GetFMUstate(inst[i].c, &st[k].p) != fmi2OK) { CHECK(st[k].p == NULL); return; }
        st[k].model = m;
    }
    size_t n = 0;
    note("%s.fmi2SerializedFMUstateSize/Serialize(inst%d, slot %d of %s) -> buf %d", f->label, i, k,
         fmu[st[k].model].label, b);
    count();
    fmi2Status s = f->fmi2SerializedFMUstateSize(inst[i].c, st[k].p, &n);
    if (st[k].model != m) {
        CHECK(s == fmi2Error);
        fmi2Byte tiny[16];
        count();
        CHECK(f->fmi2SerializeFMUstate(inst[i].c, st[k].p, tiny, sizeof tiny) == fmi2Error);
        return;
    }
    CHECK(s == fmi2OK && n > 64 && n < (1u << 20));
    fmi2Byte *bytes = malloc(n);
    count();
    CHECK(f->fmi2SerializeFMUstate(inst[i].c, st[k].p, bytes, n - 1) == fmi2Error);   /* too small */
    count();
    CHECK(f->fmi2SerializeFMUstate(inst[i].c, st[k].p, bytes, n) == fmi2OK);
    free_buf(b);
    buf[b].b = bytes;
    buf[b].n = n;
    buf[b].model = m;
}

/* Make the 8-byte trailer of a serialized state (little-endian FNV-1a 64 of everything
 * before it, fmi2_wrapper.c) right again after a change of its content. */
static void reseal(fmi2Byte *bytes, size_t n) {
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    for (size_t i = 0; i + 8 < n; i++) {
        h ^= (unsigned char)bytes[i];
        h *= UINT64_C(0x100000001b3);
    }
    for (int i = 0; i < 8; i++) bytes[n - 8 + i] = (fmi2Byte)(h >> (8 * i));
}

/* Deserialize a buffer (pristine or mutated, this model's or the other's) into a new or
 * an existing state of this model (or, sometimes, of the other model). */
static void op_deserialize(Rng *r, int i) {
    int m = model_of(i);
    const HFmu *f = &fmu[m];
    int b = (int)rnd(r, N_BUFS);
    for (int j = 0; j < N_BUFS && !buf[b].b; j++) b = (b + 1) % N_BUFS;
    if (!buf[b].b) { op_serialize(r, i); return; }
    size_t n = buf[b].n;
    fmi2Byte *bytes = malloc(n + 16);
    memcpy(bytes, buf[b].b, n);
    unsigned how = rnd(r, 9);
    size_t at = 0;
    switch (how) {
    case 0: case 1: case 2: break;                                   /* pristine */
    case 3: at = rnd(r, (unsigned)n); bytes[at] ^= (fmi2Byte)(1 + rnd(r, 255)); break;   /* one byte */
    case 4: at = 64 + rnd(r, (unsigned)(n - 64)); bytes[at] ^= (fmi2Byte)(1 + rnd(r, 255)); break;
    case 5: n -= 1 + rnd(r, 8); break;                               /* truncated */
    case 6: memset(bytes + n, 0, 16); n += 1 + rnd(r, 16); break;    /* extended */
    case 7:   /* one content byte changed and the checksum made right: the content checks alone decide */
        at = 64 + rnd(r, (unsigned)(n - 64 - 8));
        bytes[at] ^= (fmi2Byte)(1 + rnd(r, 255));
        reseal(bytes, n);
        break;
    default: for (size_t j = 64; j < n; j++) bytes[j] = (fmi2Byte)next(r); break;   /* garbage payload */
    }
    bool pristine = how <= 2;
    bool own = buf[b].model == m;
    bool into_existing = rnd(r, 2), foreign_target = rnd(r, 5) == 0;
    int k = into_existing ? slot_of_model(r, foreign_target ? other_model(r, m) : m, true) : slot_of_model(r, m, false);
    if (k < 0) { free(bytes); return; }
    fmi2FMUstate before = st[k].p;
    int target_model = before ? st[k].model : m;
    size_t n_old = 0;
    fmi2Byte *old = before ? bytes_of(k, &n_old) : NULL;
    note("%s.fmi2DeSerializeFMUstate(inst%d, buf %d of %s how %u at %zu, %zu bytes, into slot %d of %s)",
         f->label, i, b, fmu[buf[b].model].label, how, at, n, k, before ? fmu[target_model].label : "NULL");
    count();
    fmi2Status s = f->fmi2DeSerializeFMUstate(inst[i].c, bytes, n, &st[k].p);
    CHECK(known_status(s));
    if (!own || target_model != m || how == 3 || how == 4 || how == 5 || how == 6) CHECK(s == fmi2Error);
    if (pristine && own && target_model == m) CHECK(s == fmi2OK);
    if (!own || target_model != m) n_cross_refused += s == fmi2Error;
    if (how == 7) { n_resealed_ok += s == fmi2OK; n_resealed_refused += s == fmi2Error; }
    if (s == fmi2OK) {
        n_deser_ok++;
        CHECK(st[k].p != NULL);
        st[k].model = m;
        size_t n2 = 0;
        fmi2Byte *again = bytes_of(k, &n2);      /* a round trip gives the same bytes */
        if (pristine) CHECK(again && n2 == buf[b].n && memcmp(again, buf[b].b, n2) == 0);
        free(again);
    } else {
        n_deser_refused++;
        CHECK(st[k].p == before);                /* the caller's state is untouched ... */
        if (old) {
            n_deser_existing_kept++;
            size_t n2 = 0;
            fmi2Byte *again = bytes_of(k, &n2);  /* ... to the byte, and still alive */
            CHECK(again && n2 == n_old && memcmp(again, old, n_old) == 0);
            free(again);
        }
    }
    free(old);
    free(bytes);
}

static void op_null_instance(Rng *r) {
    const HFmu *f = &fmu[rnd(r, N_MODELS)];
    note("%s.* on a NULL instance", f->label);
    double x;
    fmi2FMUstate s = NULL;
    calls_total += 4;
    CHECK(f->fmi2DoStep(NULL, 0.0, 0.01, fmi2True) == fmi2Error);
    CHECK(f->fmi2GetReal(NULL, NULL, 0, &x) == fmi2Error);
    CHECK(f->fmi2GetFMUstate(NULL, &s) == fmi2Error && s == NULL);
    f->fmi2FreeInstance(NULL);
}

/* ---------------------------------------------------------------- sequences */

static void run_sequence(uint64_t seed, long k) {
    Rng r = {seed ^ (0xD1B54A32D192ED03ull * (uint64_t)(k + 1))};
    n_log = 0;
    digest = 0xCBF29CE484222325ull;
    memset(inst, 0, sizeof inst);
    memset(st, 0, sizeof st);
    memset(buf, 0, sizeof buf);
    /* start with one ready instance of each model, most of the time */
    for (int m = 0; m < N_MODELS; m++) {
        if (rnd(&r, 5) == 0) continue;
        int i = 2 * m;
        inst[i].c = h_ready(&fmu[m], "fuzz", &inst[i].log, &inst[i].cb);
        calls_total += 4;
        CHECK(inst[i].c != NULL);
        inst[i].phase = P_STEP_COMPLETE;
        note("inst%d = ready %s", i, fmu[m].label);
    }
    int n_calls = (int)(8 + rnd(&r, MAX_CALLS - 8));
    for (n_calls_seq = 0; n_calls_seq < n_calls; n_calls_seq++) {
        unsigned op = rnd(&r, 100);
        if (op < 4) { op_instantiate(&r); continue; }
        if (op < 6) { op_free_instance(&r); continue; }
        if (op < 7) { op_null_instance(&r); continue; }
        int i = (int)rnd(&r, N_INST);
        if (!inst[i].c) { op_instantiate(&r); continue; }
        if (op < 14) op_lifecycle(&r, i);
        else if (op < 20) op_bring_up(&r, i);
        else if (op < 32) op_set(&r, i);
        else if (op < 36) op_get(&r, i);
        else if (op < 56) op_step(&r, i);
        else if (op < 59) op_misc(&r, i);
        else if (op < 66) op_get_state(&r, i);
        else if (op < 72) op_set_state(&r, i);
        else if (op < 75) op_free_state(&r, i);
        else if (op < 83) op_serialize(&r, i);
        else op_deserialize(&r, i);
    }
    /* free what the sequence owns: states (by an instance of their model), buffers, instances */
    for (int m = 0; m < N_MODELS; m++) {
        bool have = false;
        for (int i = 0; i < N_INST; i++) have |= inst[i].c && model_of(i) == m;
        if (!have) {
            int i = 2 * m;
            inst[i].c = h_instantiate(&fmu[m], "cleanup", &inst[i].log, &inst[i].cb);
            count();
            CHECK(inst[i].c != NULL);
        }
    }
    for (int k2 = 0; k2 < N_STATES; k2++) free_state_slot(k2);
    for (int b = 0; b < N_BUFS; b++) free_buf(b);
    for (int i = 0; i < N_INST; i++)
        if (inst[i].c) {
            count();
            CHECK(fmu[model_of(i)].fmi2Reset(inst[i].c) == fmi2OK);
            count();
            fmu[model_of(i)].fmi2FreeInstance(inst[i].c);
            inst[i].c = NULL;
        }
}

int main(int argc, char **argv) {
    const int na = 2 * N_MODELS;   /* library and metadata of each model */
    if (argc != na + 3 && argc != na + 4) {
        fprintf(stderr, "usage: %s NCPG_LIB NCPG_META PIKE_LIB PIKE_META SERVO_LIB SERVO_META IMU_LIB IMU_META SEED N_SEQUENCES "
                "[ONLY_K]\n", argv[0]);
        return 2;
    }
    for (int a = 0; a <= na + 1; a++) g_argv[a] = argv[a];
    static const char *const labels[N_MODELS] = {"NCPG", "Pike", "Servo", "Imu"};
    for (int m = 0; m < N_MODELS; m++)
        if (!h_load(&fmu[m], labels[m], argv[1 + 2 * m], argv[2 + 2 * m])) return 2;
    g_seed = strtoull(argv[na + 1], NULL, 10);
    long n_seq = strtol(argv[na + 2], NULL, 10);
    long only = argc == na + 4 ? strtol(argv[na + 3], NULL, 10) : -1;
    for (g_seq = only >= 0 ? only : 0; g_seq < n_seq; g_seq++) {
        run_sequence(g_seed, g_seq);
        if (getenv("FUZZ_DIGESTS") || only >= 0) printf("sequence %ld digest %016llx\n", g_seq, (unsigned long long)digest);
        if (only >= 0) break;
    }
    if (violations) {
        fprintf(stderr, "fuzz: %ld invariant violations\n", violations);
        return 1;
    }
    printf("fuzz OK: seed %llu, %ld sequences, %ld calls\n", g_seed, only >= 0 ? 1L : n_seq, calls_total);
    printf("  doStep: %ld OK (%ld internal steps), %ld refused; fmi2SetReal/Boolean: %ld OK, %ld refused\n",
           n_steps_ok, n_internal_steps, n_steps_refused, n_set_ok, n_set_refused);
    printf("  deserialize: %ld OK, %ld refused (%ld of them into an existing state, left intact); "
           "setFMUstate: %ld OK; other model's state or bytes refused: %ld\n",
           n_deser_ok, n_deser_refused, n_deser_existing_kept, n_set_state_ok, n_cross_refused);
    printf("  a content byte changed behind a valid checksum: %ld accepted, %ld refused\n", n_resealed_ok,
           n_resealed_refused);
    for (int m = 0; m < N_MODELS; m++) dlclose(fmu[m].lib);
    return 0;
}
