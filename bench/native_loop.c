/* A co-simulation loop in plain C: the FMUs of a system the master has set up, loaded with
 * dlopen from the same binaries, started from the master's own state (each FMU's
 * serialized fmi2FMUstate and the master's signal values), then stepped with exactly the
 * master's calls per step (its plans: fmi2SetReal of the inputs from the signal array or
 * a gather buffer, fmi2DoStep, fmi2GetReal of the outputs into the array).  The lower
 * bound for any master of the system.  bench/cosim.py writes the plan on stdin:
 *
 *   n_fmus n_signals n_entries steps h t0
 *   per FMU:   library guid resource_uri instance_name state_bytes state_hex
 *   signals:   n_signals values (C99 hex floats, exact)
 *   per entry: fmu set_inputs stepping n_gather gather... n_in in_vr... gathered in_offset
 *              n_out out_vr... out_offset
 *   watch:     one signal position to print at the end
 *
 * prints: seconds, and the watched signal's final value (hex float) */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)c;
    if (s > fmi2Warning) { va_list ap; va_start(ap, m); fprintf(stderr, "%s: ", n); vfprintf(stderr, m, ap); fprintf(stderr, "\n"); va_end(ap); }
}

typedef struct {
    fmi2SetRealTYPE *set; fmi2GetRealTYPE *get; fmi2DoStepTYPE *step; fmi2Component c;
} Fmu;

typedef struct {
    int fmu, set_inputs, stepping, gathered;
    size_t n_gather, n_in, n_out, in_offset, out_offset;
    long *gather; double *gbuf; fmi2ValueReference *in_vr, *out_vr;
} Entry;

static void die(const char *what) { fprintf(stderr, "native_loop: %s\n", what); exit(1); }

static void *sym(void *h, const char *name) {
    void *p = dlsym(h, name);
    if (!p) die(name);
    return p;
}

int main(void) {
    size_t nf, ns, ne; long steps; double h, t0;
    if (scanf("%zu %zu %zu %ld %lf %lf", &nf, &ns, &ne, &steps, &h, &t0) != 6) die("header");
    Fmu *f = calloc(nf, sizeof *f);
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    for (size_t i = 0; i < nf; i++) {
        char lib[4096], guid[256], uri[4096], name[256]; size_t nbytes;
        if (scanf("%4095s %255s %4095s %255s %zu", lib, guid, uri, name, &nbytes) != 5) die("fmu");
        char *state = malloc(nbytes + 1), hex[3] = {0};
        for (size_t b = 0; b < nbytes; b++) {
            if (scanf(" %2c", hex) != 1) die("state");
            state[b] = (char)strtol(hex, NULL, 16);
        }
        void *so = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
        if (!so) die(dlerror());
        fmi2InstantiateTYPE *inst = sym(so, "fmi2Instantiate");
        f[i].set = sym(so, "fmi2SetReal"); f[i].get = sym(so, "fmi2GetReal"); f[i].step = sym(so, "fmi2DoStep");
        f[i].c = inst(name, fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2False);
        if (!f[i].c) die("fmi2Instantiate");
        fmi2SetupExperimentTYPE *setup = sym(so, "fmi2SetupExperiment");
        fmi2EnterInitializationModeTYPE *enter = sym(so, "fmi2EnterInitializationMode");
        fmi2ExitInitializationModeTYPE *leave = sym(so, "fmi2ExitInitializationMode");
        fmi2DeSerializeFMUstateTYPE *deser = sym(so, "fmi2DeSerializeFMUstate");
        fmi2SetFMUstateTYPE *set_state = sym(so, "fmi2SetFMUstate");
        fmi2FMUstate st = NULL;
        if (setup(f[i].c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning || enter(f[i].c) > fmi2Warning ||
            leave(f[i].c) > fmi2Warning || deser(f[i].c, state, nbytes, &st) > fmi2Warning ||
            set_state(f[i].c, st) > fmi2Warning)
            die("starting from the master's state");
        free(state);
    }
    double *sig = calloc(ns, sizeof *sig);
    for (size_t i = 0; i < ns; i++) {
        char tok[64];
        if (scanf("%63s", tok) != 1) die("signals");
        sig[i] = strtod(tok, NULL);
    }
    Entry *e = calloc(ne, sizeof *e);
    for (size_t i = 0; i < ne; i++) {
        Entry *p = &e[i];
        if (scanf("%d %d %d %zu", &p->fmu, &p->set_inputs, &p->stepping, &p->n_gather) != 4) die("entry");
        p->gather = calloc(p->n_gather + 1, sizeof *p->gather);
        p->gbuf = calloc(p->n_gather + 1, sizeof *p->gbuf);
        for (size_t j = 0; j < p->n_gather; j++) if (scanf("%ld", &p->gather[j]) != 1) die("gather");
        if (scanf("%zu", &p->n_in) != 1) die("n_in");
        p->in_vr = calloc(p->n_in + 1, sizeof *p->in_vr);
        for (size_t j = 0; j < p->n_in; j++) if (scanf("%u", &p->in_vr[j]) != 1) die("in_vr");
        if (scanf("%d %zu %zu", &p->gathered, &p->in_offset, &p->n_out) != 3) die("in");
        p->out_vr = calloc(p->n_out + 1, sizeof *p->out_vr);
        for (size_t j = 0; j < p->n_out; j++) if (scanf("%u", &p->out_vr[j]) != 1) die("out_vr");
        if (scanf("%zu", &p->out_offset) != 1) die("out_offset");
    }
    size_t watch;
    if (scanf("%zu", &watch) != 1 || watch >= ns) die("watch");
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long k = 0; k < steps; k++) {
        double t = t0 + (double)k * h;
        for (size_t i = 0; i < ne; i++) {
            Entry *p = &e[i];
            Fmu *m = &f[p->fmu];
            if (p->set_inputs) {
                for (size_t j = 0; j < p->n_gather; j++) p->gbuf[j] = sig[p->gather[j]];
                if (m->set(m->c, p->in_vr, p->n_in, p->gathered ? p->gbuf : sig + p->in_offset) > fmi2Warning) die("set");
            }
            if (p->stepping) {
                if (m->step(m->c, t, h, fmi2True) > fmi2Warning) die("doStep");
                if (m->get(m->c, p->out_vr, p->n_out, sig + p->out_offset) > fmi2Warning) die("get");
            }
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.9f %a\n", (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec), sig[watch]);
    return 0;
}
