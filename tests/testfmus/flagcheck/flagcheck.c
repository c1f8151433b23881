/* flagcheck: a minimal FMI 2.0 co-simulation FMU for tests only.
 *
 * One Real input u (vr 0) and one Real output y (vr 1), y(t + h) = y(t) + u * h.  It
 * can get and set its state and holds the master to noSetFMUStatePriorToCurrentPoint:
 * fmi2SetFMUstate to a state older than the communication point of the last fmi2DoStep
 * called with that flag = fmi2True returns fmi2Error (with a logged message), as an FMU
 * that discards its history on that promise would have to.  fmi2Reset forgets the
 * promise (a new simulation run).  Integer, Boolean and String access works for zero
 * variables (there are none); serialization, directional and output derivatives are
 * not supported (fmi2Error). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

#define GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
#define VR_U 0
#define VR_Y 1

typedef struct {
    double time, u, y;
} State;

typedef struct {
    const fmi2CallbackFunctions *cb;
    char name[64];
    State s;
    double start_time;
    double no_set_before; /* fmi2SetFMUstate to a state older than this is refused */
    int initializing;
} Instance;

#include "fmi2_common.h"  /* error(), and the calls both test FMUs answer alike */

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible; (void)logging;
    if (!cb || !cb->allocateMemory || type != fmi2CoSimulation || !guid || strcmp(guid, GUID) != 0) return NULL;
    Instance *m = cb->allocateMemory(1, sizeof(Instance));
    if (!m) return NULL;
    m->cb = cb;
    snprintf(m->name, sizeof m->name, "%s", name ? name : "flagcheck");
    m->no_set_before = -INFINITY;
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *m = c;
    if (m) m->cb->freeMemory(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    Instance *m = c;
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    m->start_time = m->s.time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { ((Instance *)c)->initializing = 1; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { ((Instance *)c)->initializing = 0; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *m = c;
    memset(&m->s, 0, sizeof m->s);
    m->start_time = 0.0;
    m->no_set_before = -INFINITY;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_U) value[i] = m->s.u;
        else if (vr[i] == VR_Y) value[i] = m->s.y;
        else return error(m, "fmi2GetReal: unknown value reference");
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_U) m->s.u = value[i];
        else return error(m, "fmi2SetReal: only u (vr 0) can be set");
    }
    return fmi2OK;
}

#define NO_VARIABLES(fn, type, constness)                                                             \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n, constness type value[]) { \
        (void)vr; (void)value;                                                                       \
        return n == 0 ? fmi2OK : error(c, #fn ": no variable of this type");                         \
    }
NO_VARIABLES(fmi2GetInteger, fmi2Integer, )
NO_VARIABLES(fmi2GetBoolean, fmi2Boolean, )
NO_VARIABLES(fmi2GetString, fmi2String, )
NO_VARIABLES(fmi2SetInteger, fmi2Integer, const)
NO_VARIABLES(fmi2SetBoolean, fmi2Boolean, const)
NO_VARIABLES(fmi2SetString, fmi2String, const)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *m = c;
    if (!*state) *state = m->cb->allocateMemory(1, sizeof(State));
    if (!*state) return error(m, "fmi2GetFMUstate: out of memory");
    memcpy(*state, &m->s, sizeof(State));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *m = c;
    const State *s = state;
    if (!s) return error(m, "fmi2SetFMUstate: no state");
    if (s->time < m->no_set_before) {
        return error(m, "fmi2SetFMUstate: the state at t = %.17g s is older than t = %.17g s, where fmi2DoStep "
                     "was told noSetFMUStatePriorToCurrentPoint = fmi2True", s->time, m->no_set_before);
    }
    m->s = *s;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_fmu_state_prior) {
    Instance *m = c;
    if (m->initializing) return error(m, "fmi2DoStep: in initialization mode");
    if (!(h > 0)) return error(m, "fmi2DoStep: communicationStepSize must be > 0");
    if (fabs(t - m->s.time) > 1e-9 * fmax(1.0, fabs(t))) {
        return error(m, "fmi2DoStep: currentCommunicationPoint = %.17g s, but the FMU is at %.17g s", t, m->s.time);
    }
    if (no_set_fmu_state_prior && t > m->no_set_before) m->no_set_before = t;
    m->s.y += m->s.u * h;
    m->s.time = t + h;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *m = c;
    if (s != fmi2LastSuccessfulTime) return error(m, "fmi2GetRealStatus: only fmi2LastSuccessfulTime");
    *value = m->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s; (void)value;
    return error(c, "fmi2GetBooleanStatus: not supported");
}

