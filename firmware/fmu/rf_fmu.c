/* rf_fmu.c: the exported firmware (robofish_fw.h's RfController) as an FMI 2.0
 * co-simulation FMU, "Controller" (docs/firmware.md, "The firmware as an FMU").
 *
 * Inputs: what the robot's firmware reads, the head's forward speed u and lateral velocity
 * v (m/s, body frame), per communication step.  The FMU averages them itself over each
 * swimming period (round(1 / (f h)) steps, f the N-CPG's frequency, h the communication
 * step), as `robofish adapt` measures a period: mean u and max - min of v over the period's
 * step ends.  The value of an input at doStep(t, h) is the pike's output at t (Gauss-Seidel,
 * the controller stepped before the pike), so the samples of a period end with the doStep
 * that starts at the period's end; the decision (rf_decide) is made at the start of that
 * doStep, before its ticks, in the rhythm of `robofish adapt` (RF_FIRST_DECISION periods,
 * then every RF_EVERY).  Then h / RF_SERVO_PERIOD_S ticks of rf_cpg_tick (the 1 ms servo
 * tick), the outputs being the last tick's joint commands.
 *
 * The FMU state is the whole controller (N-CPG, weights, replay buffer, Adam, sampler,
 * best record) and the averaging; serialized with a magic, a format number, the GUID, the
 * size, and zlib's CRC-32 of all of it, and every field checked before it is taken.
 * No globals: everything is in the instance the environment's allocator gives. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "robofish_fw.h"
#include "rf_estimator.h"

#ifndef RF_FMU_GUID
#error "compile with -DRF_FMU_GUID=\"{...}\" (robofish export-firmware --fmu does)"
#endif

/* Value references (the exporter's modelDescription.xml lists the same). */
enum {
    VR_U = 0, VR_V = 1, VR_THETA = 2, VR_DTHETA = 6, VR_DDTHETA = 10, VR_REWARD = 14, VR_MEAN_U = 15,
    VR_V_RANGE = 16, VR_AMPLITUDE = 17, VR_LAG = 21, VR_LOSS = 24, VR_CPG_START = 25, VR_CPG_END = 32,
    VR_ACC_X = 32, VR_ACC_Y = 33, VR_GYRO_Z = 34,                  /* inputs of the IMU mode */
    VR_IMU_DT = 35, VR_MOUNT_X = 36, VR_MOUNT_Y = 37, VR_GYRO_LAG = 38, VR_CALIBRATION = 39,  /* its parameters */
    VR_U_ESTIMATE = 40, VR_V_ESTIMATE = 41, N_REAL = 42
};
enum { VR_DECISIONS = 0, VR_ACTION = 1, VR_UPDATES = 2, VR_REVERTED = 3, VR_INPUT_TIMING = 4, VR_SIGNALS = 5,
       VR_ONLINE = 6, N_INTEGER = 7 };

/* counters that a run increments (steps, periods, decisions, online updates, the best
 * record's decisions): a state holding one beyond this is refused, and fmi2DoStep refuses
 * a step that would take one beyond it, so an accepted state never leads to a refused one
 * and the increments never overflow */
#define COUNTER_MAX 0x40000000

typedef enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED, PHASE_ERROR } Phase;

/* Everything the FMU state holds: plain data, no pointers. */
typedef struct {
    RfController c;
    double time, step_size;       /* step_size: the first doStep's h, 0 before it */
    double u, v;                  /* inputs */
    double sum_u, v_min, v_max;   /* the period being measured */
    double mean_u_last, v_range_last;  /* what the last decision was given */
    int32_t samples, period_steps, steps, periods, decisions, ticks_per_step;
    float theta[RF_JOINTS], dtheta[RF_JOINTS], ddtheta[RF_JOINTS];
    RfDecision last;              /* the last decision (zero before the first) */
    float cpg_start[RF_PARAMS];   /* parameters: the N-CPG's start (deg, 4 amplitudes, 3 lags) */
    int32_t last_action;          /* its action, RF_ACTION_REVERT for a revert, -2 before any */
    int32_t input_timing;         /* parameter: 0 the inputs at doStep(t, h) are the pike's at t (the
                                     controller steps before the pike), 1 at t + h (after it) */
    /* the IMU mode (docs/firmware.md, "Speeds from the IMU") */
    int32_t signals;              /* parameter: 0 the inputs u, v; 1 the IMU's acc_x, acc_y, gyro_z and the estimator */
    int32_t online;               /* parameter: 1 learn online, 0 frozen (default: the export's RF_ONLINE_LEARNING) */
    double acc_x, acc_y, gyro_z;  /* inputs: the IMU's means over the step (m/s^2, rad/s) */
    double imu_dt, mount_x, mount_y, gyro_lag, calibration_time;  /* parameters */
    int32_t calibration_steps;    /* steps at rest for the bias calibration (set at the first doStep) */
    int32_t imu_block;            /* IMU samples per step (set at the first doStep) */
    int32_t swimming;             /* 0 while at rest for the calibration */
    int32_t prev_rest;            /* the previous step's ticks were at rest: its samples calibrate */
    RfEstimator est;
} SimState;

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
    int restored;                 /* a state was set before initialisation ended: ExitInitializationMode keeps it */
    Phase phase;
    SimState s;
} Instance;

#define STATE_MAGIC "RFFMUST1"
#define STATE_FORMAT 1u
#define GUID_BYTES 64u
#define HEADER_BYTES (8u + 4u + 4u + GUID_BYTES)
#define SERIAL_BYTES (HEADER_BYTES + sizeof(SimState) + 4u)

static void logf_(const Instance *in, fmi2Status st, const char *msg) {
    if (in == NULL || in->cb.logger == NULL) return;
    if (st == fmi2OK && !in->logging) return;
    in->cb.logger(in->cb.componentEnvironment, in->name ? in->name : "Controller", st,
                  st == fmi2OK ? "logAll" : "logStatusError", "%s", msg);
}

static fmi2Status fail(Instance *in, const char *msg) {
    logf_(in, fmi2Error, msg);
    return fmi2Error;
}

/* The instance, or NULL if c is NULL or in the error phase.  `allowed`: bit mask of phases. */
static Instance *check(fmi2Component c, unsigned allowed, const char *fn) {
    Instance *in = (Instance *)c;
    if (in == NULL) return NULL;
    if (!(allowed & (1u << in->phase))) {
        char msg[160];
        snprintf(msg, sizeof msg, "%s: not allowed in this state (phase %d)", fn, (int)in->phase);
        logf_(in, fmi2Error, msg);
        return NULL;
    }
    return in;
}
#define ANY ((1u << PHASE_INSTANTIATED) | (1u << PHASE_INIT) | (1u << PHASE_STEP) | (1u << PHASE_TERMINATED))
#define RUNNING ((1u << PHASE_INSTANTIATED) | (1u << PHASE_INIT) | (1u << PHASE_STEP))
#define ALWAYS (ANY | (1u << PHASE_ERROR))

static void refresh_outputs(SimState *s) {
    NcpgOutputs o;
    ncpg_outputs(&s->c.cpg, &s->c.cpg_settings, &s->c.cpg_params, &o);
    for (int i = 0; i < RF_JOINTS; i++) s->ddtheta[i] = o.ddtheta[i];
}

/* The controller at its start: the N-CPG started at s->cpg_start and, if that is not the
 * agent's start, commanded to it (as the co-simulation's AgentController.start does to
 * an N-CPG started at the scenario's [cpg]). */
static int start_controller(SimState *s) {
    const float *a = s->cpg_start, *p = s->cpg_start + RF_JOINTS;
    s->swimming = !(s->signals == 1 && s->calibration_time > 0.0);
    if (s->signals == 1 && rf_est_init(&s->est, (float)s->imu_dt, (float)s->mount_x, (float)s->mount_y,
                                       (float)s->gyro_lag) != RF_EST_OK) return 0;
    if (s->signals == 1 && s->swimming && rf_est_start(&s->est) != RF_EST_OK) return 0;
    if (!s->swimming) {  /* at rest, the tail straight, until the calibration is over (fmi2DoStep) */
        if (rf_init_at_rest(&s->c, NULL, NULL) != RF_OK) return 0;
        s->c.online_learning = s->online;
        for (int i = 0; i < RF_JOINTS; i++) s->theta[i] = s->c.theta[i], s->dtheta[i] = 0.0f;
        refresh_outputs(s);
        for (int i = 0; i < RF_JOINTS; i++) s->last.amplitudes_deg[i] = s->c.amplitudes_deg[i];
        for (int i = 0; i < RF_LAGS; i++) s->last.lags_deg[i] = s->c.lags_deg[i];
        return 1;
    }
    if (rf_init(&s->c, a, p) != RF_OK) return 0;
    s->c.online_learning = s->online;
    int same = 1;
    for (int i = 0; i < RF_JOINTS; i++) same &= a[i] == rf_start_amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) same &= p[i] == rf_start_lags_deg[i];
    if (!same && (rf_set_agent_parameters(&s->c, rf_start_amplitudes_deg, rf_start_lags_deg) != RF_OK ||
                  rf_cpg_swim(&s->c, 1) != RF_OK)) return 0;
    NcpgOutputs o;
    ncpg_outputs(&s->c.cpg, &s->c.cpg_settings, &s->c.cpg_params, &o);
    for (int i = 0; i < RF_JOINTS; i++) {
        s->theta[i] = s->c.theta[i];
        s->dtheta[i] = o.dtheta[i];
        s->ddtheta[i] = o.ddtheta[i];
    }
    for (int i = 0; i < RF_JOINTS; i++) s->last.amplitudes_deg[i] = s->c.amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) s->last.lags_deg[i] = s->c.lags_deg[i];
    return 1;
}

static int reset_state(SimState *s) {
    memset(s, 0, sizeof *s);
    for (int i = 0; i < RF_JOINTS; i++) s->cpg_start[i] = rf_start_amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) s->cpg_start[RF_JOINTS + i] = rf_start_lags_deg[i];
    s->last_action = -2;
    s->online = RF_ONLINE_LEARNING ? 1 : 0;
    s->imu_dt = 0.001;
    s->mount_x = 0.03;
    s->gyro_lag = 0.00038811;  /* the BMI088 of Imu.fmu: its gyro filter (116 Hz) lags its accelerometer's (145 Hz) */
    s->calibration_time = 5.0;
    s->swimming = 1;
    return start_controller(s);
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)location;
    (void)visible;
    if (cb == NULL || cb->allocateMemory == NULL || cb->freeMemory == NULL) return NULL;
    size_t name_len = 0;
    while (name != NULL && name_len <= 1024 && name[name_len] != '\0') name_len++;
    if (name_len == 0 || name_len > 1024) {
        if (cb->logger) cb->logger(cb->componentEnvironment, "Controller", fmi2Error, "logStatusError",
                                   "fmi2Instantiate: the instance name must be 1 to 1024 characters (%s)",
                                   name == NULL ? "NULL" : name[0] == '\0' ? "empty" : "too long");
        return NULL;
    }
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, RF_FMU_GUID) != 0) {
        if (cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                                   "fmi2Instantiate: %s", type != fmi2CoSimulation ? "only co-simulation"
                                   : "the GUID is not this FMU's");
        return NULL;
    }
    Instance *in = (Instance *)cb->allocateMemory(1, sizeof(Instance));
    if (in == NULL) return NULL;
    memset(in, 0, sizeof *in);
    in->cb = *cb;
    size_t n = strlen(name) + 1;
    in->name = (char *)cb->allocateMemory(n, 1);
    if (in->name == NULL) {
        cb->freeMemory(in);
        return NULL;
    }
    memcpy(in->name, name, n);
    in->logging = logging != fmi2False;
    if (!reset_state(&in->s)) {
        logf_(in, fmi2Error, "fmi2Instantiate: rf_init refused the exported start parameters");
        cb->freeMemory(in->name);
        cb->freeMemory(in);
        return NULL;
    }
    in->phase = PHASE_INSTANTIATED;
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (in == NULL) return;
    fmi2CallbackFreeMemory release = in->cb.freeMemory;
    release(in->name);
    memset(in, 0, sizeof *in);
    release(in);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    Instance *in = check(c, ANY, "fmi2SetDebugLogging");
    if (in == NULL) return fmi2Error;
    if (n > 0 && cats == NULL) return fail(in, "fmi2SetDebugLogging: categories NULL");
    in->logging = on != fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined;
    (void)tol;
    Instance *in = check(c, 1u << PHASE_INSTANTIATED, "fmi2SetupExperiment");
    if (in == NULL) return fmi2Error;
    if (!isfinite(start) || (stop_defined && !(isfinite(stop) && stop >= start)))
        return fail(in, "fmi2SetupExperiment: start and stop time must be finite, stop >= start");
    in->s.time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *in = check(c, 1u << PHASE_INSTANTIATED, "fmi2EnterInitializationMode");
    if (in == NULL) return fmi2Error;
    in->phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *in = check(c, 1u << PHASE_INIT, "fmi2ExitInitializationMode");
    if (in == NULL) return fmi2Error;
    if (!in->restored && !start_controller(&in->s))
        return fail(in, "fmi2ExitInitializationMode: cpg_amplitude_deg, cpg_phase_lag_deg break the prior "
                        "knowledge (values in [0, 60] deg, amplitudes non-decreasing)");
    in->phase = PHASE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *in = check(c, (1u << PHASE_STEP) | (1u << PHASE_INIT), "fmi2Terminate");
    if (in == NULL) return fmi2Error;
    in->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (in == NULL) return fmi2Error;
    if (!reset_state(&in->s)) return fail(in, "fmi2Reset: rf_init failed");
    in->restored = 0;
    in->phase = PHASE_INSTANTIATED;
    return fmi2OK;
}

static double real_value(const SimState *s, fmi2ValueReference vr) {
    switch (vr) {
    case VR_U: return s->u;
    case VR_V: return s->v;
    case VR_REWARD: return (double)s->last.reward;
    case VR_MEAN_U: return s->mean_u_last;
    case VR_V_RANGE: return s->v_range_last;
    case VR_LOSS: return (double)s->last.loss;
    case VR_ACC_X: return s->acc_x;
    case VR_ACC_Y: return s->acc_y;
    case VR_GYRO_Z: return s->gyro_z;
    case VR_IMU_DT: return s->imu_dt;
    case VR_MOUNT_X: return s->mount_x;
    case VR_MOUNT_Y: return s->mount_y;
    case VR_GYRO_LAG: return s->gyro_lag;
    case VR_CALIBRATION: return s->calibration_time;
    case VR_U_ESTIMATE:
    case VR_V_ESTIMATE: {
        float u = 0.0f, v = 0.0f;
        if (s->signals == 1) rf_est_velocity(&s->est, &u, &v);
        return (double)(vr == VR_U_ESTIMATE ? u : v);
    }
    default: break;
    }
    if (vr >= VR_THETA && vr < VR_THETA + 4) return (double)s->theta[vr - VR_THETA];
    if (vr >= VR_DTHETA && vr < VR_DTHETA + 4) return (double)s->dtheta[vr - VR_DTHETA];
    if (vr >= VR_DDTHETA && vr < VR_DDTHETA + 4) return (double)s->ddtheta[vr - VR_DDTHETA];
    if (vr >= VR_CPG_START) return (double)s->cpg_start[vr - VR_CPG_START];
    if (vr >= VR_AMPLITUDE && vr < VR_AMPLITUDE + 4) return (double)s->c.amplitudes_deg[vr - VR_AMPLITUDE];
    return (double)s->c.lags_deg[vr - VR_LAG];
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *in = check(c, ALWAYS, "fmi2GetReal");
    if (in == NULL) return fmi2Error;
    if (n > 0 && (vr == NULL || value == NULL)) return fail(in, "fmi2GetReal: NULL array");
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= N_REAL) return fail(in, "fmi2GetReal: unknown value reference");
    for (size_t i = 0; i < n; i++) value[i] = real_value(&in->s, vr[i]);
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Instance *in = check(c, ALWAYS, "fmi2GetInteger");
    if (in == NULL) return fmi2Error;
    if (n > 0 && (vr == NULL || value == NULL)) return fail(in, "fmi2GetInteger: NULL array");
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= N_INTEGER) return fail(in, "fmi2GetInteger: unknown value reference");
    for (size_t i = 0; i < n; i++) {
        const SimState *s = &in->s;
        value[i] = vr[i] == VR_DECISIONS ? s->decisions : vr[i] == VR_ACTION ? s->last_action
                 : vr[i] == VR_UPDATES ? s->c.learner.updates : vr[i] == VR_REVERTED ? s->last.reverted
                 : vr[i] == VR_SIGNALS ? s->signals : vr[i] == VR_ONLINE ? s->online : s->input_timing;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    Instance *in = check(c, ANY, "fmi2GetBoolean");
    if (in == NULL) return fmi2Error;
    return n == 0 ? fmi2OK : fail(in, "fmi2GetBoolean: the FMU has no Boolean variables");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)vr;
    (void)value;
    Instance *in = check(c, ANY, "fmi2GetString");
    if (in == NULL) return fmi2Error;
    return n == 0 ? fmi2OK : fail(in, "fmi2GetString: the FMU has no String variables");
}

/* NULL if `value` is one the IMU parameter `vr` takes, else the message. */
static const char *imu_parameter_problem(fmi2ValueReference vr, double value) {
    switch (vr) {
    case VR_IMU_DT: return value >= 1e-5 && value <= 0.1 ? NULL : "fmi2SetReal: imu_dt must be in [1e-5, 0.1] s";
    case VR_MOUNT_X:
    case VR_MOUNT_Y: return fabs(value) <= 1.0 ? NULL : "fmi2SetReal: imu_mount_x and imu_mount_y must be within +-1 m";
    case VR_GYRO_LAG: return fabs(value) <= 0.1 ? NULL : "fmi2SetReal: imu_gyro_lag must be within +-0.1 s";
    default: return value >= 0.0 && value <= 3600.0 ? NULL : "fmi2SetReal: calibration_time must be in [0, 3600] s";
    }
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *in = check(c, RUNNING, "fmi2SetReal");
    if (in == NULL) return fmi2Error;
    if (n > 0 && (vr == NULL || value == NULL)) return fail(in, "fmi2SetReal: NULL array");
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= VR_CPG_START && vr[i] < VR_CPG_END) {
            if (in->phase == PHASE_STEP) return fail(in, "fmi2SetReal: the cpg_* parameters are set before initialisation");
            if (!(value[i] >= 0.0 && value[i] <= (double)RF_MAX_DEG))
                return fail(in, "fmi2SetReal: cpg_amplitude_deg and cpg_phase_lag_deg must be in [0, 60] deg");
            continue;
        }
        if (vr[i] >= VR_IMU_DT && vr[i] <= VR_CALIBRATION) {
            if (in->phase == PHASE_STEP) return fail(in, "fmi2SetReal: the IMU parameters are set before initialisation");
            const char *why = imu_parameter_problem(vr[i], value[i]);
            if (why != NULL) return fail(in, why);
            continue;
        }
        if (vr[i] == VR_ACC_X || vr[i] == VR_ACC_Y || vr[i] == VR_GYRO_Z) {
            const double lim = vr[i] == VR_GYRO_Z ? (double)RF_EST_MAX_RATE : (double)RF_EST_MAX_ACC;
            if (!(fabs(value[i]) <= lim))
                return fail(in, "fmi2SetReal: acc_x and acc_y must be finite and within +-240 m/s^2, gyro_z within "
                                "+-35 rad/s (RF_EST_MAX_ACC, RF_EST_MAX_RATE)");
            continue;
        }
        if (vr[i] != VR_U && vr[i] != VR_V)
            return fail(in, "fmi2SetReal: only the inputs u, v, acc_x, acc_y, gyro_z and the parameters can be set");
        if (!isfinite(value[i]) || fabs(value[i]) > (double)RF_MAX_SPEED_M_S)
            return fail(in, "fmi2SetReal: u and v must be finite and within +-RF_MAX_SPEED_M_S (10 m/s)");
    }
    for (size_t i = 0; i < n; i++) {
        SimState *s = &in->s;
        if (vr[i] >= VR_CPG_START && vr[i] < VR_CPG_END) s->cpg_start[vr[i] - VR_CPG_START] = (float)value[i];
        else if (vr[i] == VR_U) s->u = value[i];
        else if (vr[i] == VR_V) s->v = value[i];
        else if (vr[i] == VR_ACC_X) s->acc_x = value[i];
        else if (vr[i] == VR_ACC_Y) s->acc_y = value[i];
        else if (vr[i] == VR_GYRO_Z) s->gyro_z = value[i];
        else if (vr[i] == VR_IMU_DT) s->imu_dt = value[i];
        else if (vr[i] == VR_MOUNT_X) s->mount_x = value[i];
        else if (vr[i] == VR_MOUNT_Y) s->mount_y = value[i];
        else if (vr[i] == VR_GYRO_LAG) s->gyro_lag = value[i];
        else s->calibration_time = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Instance *in = check(c, (1u << PHASE_INSTANTIATED) | (1u << PHASE_INIT), "fmi2SetInteger");
    if (in == NULL) return fmi2Error;
    if (n > 0 && (vr == NULL || value == NULL)) return fail(in, "fmi2SetInteger: NULL array");
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_INPUT_TIMING && vr[i] != VR_SIGNALS && vr[i] != VR_ONLINE)
            return fail(in, "fmi2SetInteger: only input_timing, signals and online_learning can be set");
        if (value[i] != 0 && value[i] != 1)
            return fail(in, "fmi2SetInteger: input_timing, signals and online_learning must be 0 or 1");
    }
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_INPUT_TIMING) in->s.input_timing = value[i];
        else if (vr[i] == VR_SIGNALS) in->s.signals = value[i];
        else in->s.online = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    Instance *in = check(c, RUNNING, "fmi2SetBoolean");
    if (in == NULL) return fmi2Error;
    return n == 0 ? fmi2OK : fail(in, "fmi2SetBoolean: the FMU has no Boolean variables");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)vr;
    (void)value;
    Instance *in = check(c, RUNNING, "fmi2SetString");
    if (in == NULL) return fmi2Error;
    return n == 0 ? fmi2OK : fail(in, "fmi2SetString: the FMU has no String variables");
}

/* One measured period is complete: count it and decide in the rhythm of `robofish adapt`. */
static fmi2Status end_period(Instance *in) {
    SimState *s = &in->s;
    s->periods++;
    float mean_u = (float)(s->sum_u / (double)s->samples), v_range = (float)(s->v_max - s->v_min);
    if (s->signals == 1) {  /* the estimator's, clipped into what rf_decide takes (a drifted estimate) */
        if (rf_est_period(&s->est, &mean_u, &v_range) == RF_EST_BAD_ARGUMENT)
            return fail(in, "fmi2DoStep: the estimator needs at least 2 steps per swimming period");
        mean_u = fminf(fmaxf(mean_u, -RF_MAX_SPEED_M_S), RF_MAX_SPEED_M_S);
        v_range = fminf(fmaxf(v_range, 0.0f), RF_MAX_SPEED_M_S);
    }
    s->samples = 0;
    if (s->periods < RF_FIRST_DECISION || (s->periods - RF_FIRST_DECISION) % RF_EVERY) return fmi2OK;
    RfDecision d;
    RfStatus st = rf_decide(&s->c, mean_u, v_range, &d);
    if (st == RF_BAD_ARGUMENT) return fail(in, "fmi2DoStep: rf_decide refused the period's measurement");
    s->last = d;
    s->decisions++;
    s->mean_u_last = (double)mean_u;
    s->v_range_last = (double)v_range;
    s->last_action = d.reverted ? RF_ACTION_REVERT : d.greedy_action;
    if (st == RF_NOT_FINITE) logf_(in, fmi2Warning, "fmi2DoStep: a Q value is not finite: parameters kept");
    return st == RF_NOT_FINITE ? fmi2Warning : fmi2OK;
}

/* One sample of the inputs into the period being measured. */
static int add_sample(SimState *s) {
    if (s->signals == 1) {  /* the IMU's means over the step: the calibration at rest, else the estimate */
        RfEstStatus st = s->prev_rest ? rf_est_calibrate(&s->est, (float)s->acc_x, (float)s->acc_y, (float)s->gyro_z,
                                                         s->imu_block)
                                      : rf_est_update(&s->est, (float)s->acc_x, (float)s->acc_y, (float)s->gyro_z,
                                                      s->imu_block);
        if (st != RF_EST_OK) return 0;
        if (s->prev_rest) return 1;
    }
    if (s->samples == 0) s->sum_u = 0.0, s->v_min = s->v_max = s->v;
    s->sum_u += s->u;
    if (s->v < s->v_min) s->v_min = s->v;
    if (s->v > s->v_max) s->v_max = s->v;
    s->samples++;
    return 1;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Instance *in = check(c, 1u << PHASE_STEP, "fmi2DoStep");
    if (in == NULL) return fmi2Error;
    SimState *s = &in->s;
    if (!isfinite(t) || !isfinite(h) || h <= 0.0) return fail(in, "fmi2DoStep: t and h must be finite, h > 0");
    if (fabs(t - s->time) > 1e-9 * (1.0 + fabs(t))) return fail(in, "fmi2DoStep: t is not the FMU's time");
    double dt = (double)RF_SERVO_PERIOD_S + (double)RF_SERVO_PERIOD_LO_S;
    double k = floor(h / dt + 0.5);
    if (k < 1.0 || k > 1e6 || fabs(k * dt - h) > 1e-9 * h)
        return fail(in, "fmi2DoStep: h must be a whole number of servo periods (1 ms), at most 1e6 of them");
    if (s->step_size != 0.0 && fabs(h - s->step_size) > 1e-12 * h)
        return fail(in, "fmi2DoStep: h must stay the first step's (the period is counted in steps)");
    SimState before = *s;  /* a failing step changes nothing (36 kB with the shipped agent) */
    if (s->step_size == 0.0) {
        s->step_size = h;
        s->ticks_per_step = (int32_t)k;
        double f = (double)s->c.cpg_settings.frequency;
        double p = floor(1.0 / f / h + 0.5);
        s->period_steps = p < 1.0 ? 1 : p > 1e9 ? 1000000000 : (int32_t)p;
        if (s->signals == 1) {
            double b = floor(h / s->imu_dt + 0.5), cal = floor(s->calibration_time / h + 0.5);
            if (b < 1.0 || b > 1e6 || fabs(b * s->imu_dt - h) > 1e-9 * h) {
                *s = before;
                return fail(in, "fmi2DoStep: in the IMU mode h must be a whole number of imu_dt");
            }
            s->imu_block = (int32_t)b;
            s->calibration_steps = s->swimming ? 0 : cal < 1.0 ? 1 : cal > (double)COUNTER_MAX ? COUNTER_MAX : (int32_t)cal;
            s->prev_rest = !s->swimming;  /* the outputs before the first step were at rest */
        }
    }
    fmi2Status status = fmi2OK;
    const int commanded_rest = s->prev_rest;  /* input_timing 1: this step's samples were commanded before it */
    if (s->input_timing == 0 && s->steps > 0) {  /* u, v: the pike at t, the end of the previous step */
        if (!add_sample(s)) status = fail(in, "fmi2DoStep: the estimator refused the IMU's inputs");
        else if (s->samples >= s->period_steps) status = end_period(in);
    } else if (s->input_timing == 1 && s->samples >= s->period_steps) {  /* completed in the previous step */
        status = end_period(in);
    }
    if (status == fmi2Error) {
        *s = before;
        return status;
    }
    if (!s->swimming && s->steps >= s->calibration_steps) {  /* calibrated: let go and swim */
        /* input_timing 1: this step's samples, read at its end, are still of the rest */
        if ((s->input_timing == 0 && rf_est_start(&s->est) != RF_EST_OK) || rf_cpg_swim(&s->c, 1) != RF_OK) {
            *s = before;
            return fail(in, "fmi2DoStep: the estimator or the N-CPG refused the start");
        }
        s->swimming = 1;
    }
    for (int32_t i = 0; i < s->ticks_per_step; i++) {
        float dth[RF_JOINTS];
        if (rf_cpg_tick(&s->c, s->theta, dth) != RF_OK) {
            *s = before;
            in->phase = PHASE_ERROR;
            return fail(in, "fmi2DoStep: the N-CPG diverged");
        }
        for (int j = 0; j < RF_JOINTS; j++) s->dtheta[j] = dth[j];
    }
    refresh_outputs(s);
    s->prev_rest = s->signals == 1 && !s->swimming;
    if (s->input_timing == 1) {  /* u, v: the pike at t + h; the period's decision in the next step */
        const int rest_now = s->prev_rest;
        s->prev_rest = commanded_rest;
        int ok = add_sample(s);
        s->prev_rest = rest_now;
        if (ok && commanded_rest && s->swimming) ok = rf_est_start(&s->est) == RF_EST_OK;  /* the last rest sample */
        if (!ok) {
            *s = before;
            return fail(in, "fmi2DoStep: the estimator refused the IMU's inputs");
        }
    }
    if (s->steps >= COUNTER_MAX || s->periods > COUNTER_MAX || s->decisions > COUNTER_MAX ||
        s->c.learner.updates > COUNTER_MAX || s->c.record.decisions > COUNTER_MAX) {
        *s = before;
        in->phase = PHASE_ERROR;
        return fail(in, "fmi2DoStep: refused, a step counter would pass 2^30 (the bound of a valid FMU state)");
    }
    s->steps++;
    s->time = t + h;
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *in = check(c, 1u << PHASE_STEP, "fmi2CancelStep");
    if (in == NULL) return fmi2Error;
    return fail(in, "fmi2CancelStep: doStep is synchronous, nothing to cancel");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    Instance *in = check(c, RUNNING, "fmi2SetRealInputDerivatives");
    if (in == NULL) return fmi2Error;
    return n == 0 ? fmi2OK : fail(in, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    Instance *in = check(c, ANY, "fmi2GetRealOutputDerivatives");
    if (in == NULL) return fmi2Error;
    return n == 0 ? fmi2OK : fail(in, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    Instance *in = check(c, ANY, "fmi2GetStatus");
    if (in == NULL) return fmi2Error;
    if (v == NULL || k != fmi2DoStepStatus) return fail(in, "fmi2GetStatus: only fmi2DoStepStatus, non-NULL");
    *v = fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    Instance *in = check(c, ANY, "fmi2GetRealStatus");
    if (in == NULL) return fmi2Error;
    if (v == NULL || k != fmi2LastSuccessfulTime) return fail(in, "fmi2GetRealStatus: only fmi2LastSuccessfulTime");
    *v = in->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k;
    (void)v;
    Instance *in = check(c, ANY, "fmi2GetIntegerStatus");
    return in == NULL ? fmi2Error : fail(in, "fmi2GetIntegerStatus: no integer status");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    Instance *in = check(c, ANY, "fmi2GetBooleanStatus");
    if (in == NULL) return fmi2Error;
    if (v == NULL || k != fmi2Terminated) return fail(in, "fmi2GetBooleanStatus: only fmi2Terminated");
    *v = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k;
    (void)v;
    Instance *in = check(c, ANY, "fmi2GetStringStatus");
    return in == NULL ? fmi2Error : fail(in, "fmi2GetStringStatus: no string status");
}

/* ---- FMU state ---------------------------------------------------------------------- */

static int finite_all(const float *v, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

static int feasible_params(const float *p) {
    for (int i = 0; i < RF_PARAMS; i++)
        if (!(p[i] >= 0.0f && p[i] <= RF_MAX_DEG)) return 0;
    for (int i = 0; i + 1 < RF_JOINTS; i++)
        if (!(p[i + 1] >= p[i])) return 0;
    return 1;
}


static int in_space(const float *obs) {
    for (int i = 0; i < RF_OBS_DIM; i++)
        if (!(obs[i] >= rf_obs_low[i] && obs[i] <= rf_obs_high[i])) return 0;
    return 1;
}

/* NULL if the IMU mode's part of `s` is one the FMU can leave behind. */
static const char *imu_state_problem(const SimState *s) {
    if (s->signals != 0 && s->signals != 1) return "signals";
    if (s->online != 0 && s->online != 1) return "online_learning";
    if (!(fabs(s->acc_x) <= (double)RF_EST_MAX_ACC && fabs(s->acc_y) <= (double)RF_EST_MAX_ACC &&
          fabs(s->gyro_z) <= (double)RF_EST_MAX_RATE)) return "IMU inputs";
    const fmi2ValueReference vrs[] = {VR_IMU_DT, VR_MOUNT_X, VR_MOUNT_Y, VR_GYRO_LAG, VR_CALIBRATION};
    const double vals[] = {s->imu_dt, s->mount_x, s->mount_y, s->gyro_lag, s->calibration_time};
    for (int i = 0; i < 5; i++)
        if (imu_parameter_problem(vrs[i], vals[i]) != NULL) return "IMU parameters";
    if ((s->swimming != 0 && s->swimming != 1) || (s->prev_rest != 0 && s->prev_rest != 1) ||
        (s->prev_rest && s->signals != 1) ||
        (!s->swimming && s->signals != 1)) return "rest flags";
    if (s->calibration_steps < 0 || s->calibration_steps > COUNTER_MAX || s->imu_block < 0 || s->imu_block > 1000000 ||
        (s->step_size == 0.0 && (s->imu_block != 0 || s->calibration_steps != 0)) ||
        (s->signals == 1 && s->step_size > 0.0 && s->imu_block < 1) ||
        (!s->swimming && s->steps > s->calibration_steps)) return "IMU step counts";
    if (!s->swimming && (s->samples != 0 || s->periods != 0)) return "period counters at rest";
    static const RfEstimator unset;  /* const: the estimator before fmi2ExitInitializationMode set it up */
    const RfEstimator *e = &s->est;
    if (s->signals == 0 || memcmp(e, &unset, sizeof unset) == 0) return NULL;
    if (!(e->dt > 0.0f && e->dt <= 1.0f) || !(fabsf(e->mount_x) <= 1.0f) || !(fabsf(e->mount_y) <= 1.0f) ||
        !(fabsf(e->gyro_lag) <= 0.1f) || e->dt != (float)s->imu_dt || e->mount_x != (float)s->mount_x ||
        e->mount_y != (float)s->mount_y || e->gyro_lag != (float)s->gyro_lag) return "estimator settings";
    if ((e->started != 0 && e->started != 1) || e->started != s->swimming || e->cal_samples < 0 ||
        e->blocks < 0 || e->blocks > COUNTER_MAX) return "estimator counters";
    const float *f[] = {e->cal_sum, e->cal_comp, e->bias};
    for (int k = 0; k < 3; k++)
        for (int i = 0; i < 3; i++)
            if (!(fabsf(f[k][i]) <= 1e12f)) return "estimator calibration";
    for (int i = 0; i < 3; i++)
        if (!(fabsf(e->bias[i]) <= (i == 2 ? RF_EST_MAX_RATE : RF_EST_MAX_ACC))) return "estimator biases";
    const float g[] = {e->up, e->up_comp, e->vp, e->vp_comp, e->r, e->r_raw, e->sum_u, e->sum_u_comp, e->v_start};
    for (int i = 0; i < 9; i++)
        if (!(fabsf(g[i]) <= 1e9f)) return "estimator velocity";
    const int32_t kept = e->blocks < RF_EST_MAX_BLOCKS ? e->blocks : RF_EST_MAX_BLOCKS;
    for (int32_t i = 0; i < kept; i++)
        if (!(fabsf(e->w[i]) <= 1e9f)) return "estimator period";
    return NULL;
}

/* NULL if `s` is a state this FMU can leave behind, else what is wrong with it. */
static const char *state_problem(const SimState *s) {
    const RfController *c = &s->c;
    const RfLearner *l = &c->learner;
    if (!isfinite(s->time) || !(s->step_size >= 0.0) || !isfinite(s->step_size)) return "time or step size";
    if (!isfinite(s->u) || !isfinite(s->v) || fabs(s->u) > (double)RF_MAX_SPEED_M_S ||
        fabs(s->v) > (double)RF_MAX_SPEED_M_S) return "inputs";
    if (s->step_size == 0.0 ? (s->period_steps != 0 || s->ticks_per_step != 0 || s->steps != 0)
                            : (s->period_steps < 1 || s->ticks_per_step < 1 || s->ticks_per_step > 1000000))
        return "step counts";
    if (s->input_timing != 0 && s->input_timing != 1) return "input timing";
    if (s->samples < 0 || (s->step_size > 0.0 && s->samples > s->period_steps - (s->input_timing == 0)) ||
        s->steps < 0 ||
        s->periods < 0 || s->decisions < 0 || s->decisions > s->periods || s->steps > COUNTER_MAX ||
        s->periods > COUNTER_MAX || (s->step_size == 0.0 && (s->samples != 0 || s->periods != 0)))
        return "period counters";
    if (!isfinite(s->sum_u) || !isfinite(s->v_min) || !isfinite(s->v_max) || s->v_min > s->v_max ||
        !isfinite(s->mean_u_last) || !isfinite(s->v_range_last)) return "period measurement";
    if (s->last_action < -2 || s->last_action >= RF_N_ACTIONS) return "last action";
    for (int i = 0; i < RF_PARAMS; i++)
        if (!(s->cpg_start[i] >= 0.0f && s->cpg_start[i] <= RF_MAX_DEG)) return "cpg start parameters";
    if (!finite_all(s->theta, RF_JOINTS) || !finite_all(s->dtheta, RF_JOINTS) || !finite_all(s->ddtheta, RF_JOINTS))
        return "joint outputs";
    for (int i = 0; i < RF_JOINTS; i++)
        if (fabsf(s->theta[i]) > RF_JOINT_LIMIT_RAD || fabsf(c->theta[i]) > RF_JOINT_LIMIT_RAD) return "joint angles";
    /* the controller: the agent's parameters within the prior knowledge, and the N-CPG */
    float amps[RF_JOINTS], lags[RF_LAGS];
    rf_agent_parameters(c, amps, lags);
    for (int i = 0; i < RF_JOINTS; i++)
        if (!(amps[i] >= 0.0f && amps[i] <= RF_MAX_DEG) || (i > 0 && amps[i] < amps[i - 1])) return "agent amplitudes";
    for (int i = 0; i < RF_LAGS; i++)
        if (!(lags[i] >= 0.0f && lags[i] <= RF_MAX_DEG)) return "agent phase lags";
    if (c->command_ready != 0 && c->command_ready != 1) return "command hand-over flag";
    const NcpgSettings *cs[2] = {&c->cpg_settings, &c->next_settings};
    for (int k = 0; k < 2; k++) {
        if (!(cs[k]->frequency >= RF_CPG_FREQUENCY_MIN_HZ && cs[k]->frequency <= RF_CPG_FREQUENCY_MAX_HZ) ||
            !ncpg_settings_stable(cs[k])) return "N-CPG settings";
        for (int i = 0; i < RF_JOINTS; i++)
            if (!(cs[k]->amplitude[i] >= 0.0f && cs[k]->amplitude[i] <= RF_MAX_DEG * 0.017453293f * 1.0001f) ||
                !(fabsf(cs[k]->offset[i]) <= RF_CPG_OFFSET_MAX_RAD)) return "N-CPG command";
    }
    /* the derived parameters must be those of the settings */
    NcpgParams p;
    ncpg_params(&c->cpg_settings, &p);
    if (memcmp(&p, &c->cpg_params, sizeof p) != 0) return "N-CPG derived parameters";
    float amax[RF_JOINTS];
    for (int i = 0; i < RF_JOINTS; i++) amax[i] = RF_MAX_DEG * 0.017453293f * 1.0001f;
    for (int i = 0; i < RF_JOINTS; i++)
        if (!(fabsf(c->cpg.b[i]) <= RF_CPG_OFFSET_MAX_RAD * 1.01f) || !(fabsf(c->cpg.db[i]) <= 1e3f))
            return "N-CPG filtered offsets";
    const char *why = ncpg_state_problem(&c->cpg, amax);
    if (why != NULL) return why;
    /* the learner */
    if (l->size < 0 || l->size > RF_BUFFER_SIZE || l->pos < 0 || l->pos >= RF_BUFFER_SIZE ||
        (l->size < RF_BUFFER_SIZE && l->pos != l->size) || l->updates < 0 || l->updates > COUNTER_MAX)
        return "replay buffer counters";
    for (int32_t i = 0; i < l->size; i++)
        if (!in_space(l->obs[i]) || !in_space(l->next_obs[i]) || l->action[i] < 0 || l->action[i] >= RF_N_ACTIONS ||
            !isfinite(l->reward[i]) || (l->done[i] != 0.0f && l->done[i] != 1.0f)) return "replay buffer entry";
    const size_t nw = (size_t)RF_N_ACTIONS * RF_FEATURES;
    if (!finite_all(&l->w[0][0], nw) || !finite_all(l->b, RF_N_ACTIONS) || !finite_all(&l->tw[0][0], nw) ||
        !finite_all(l->tb, RF_N_ACTIONS) || !finite_all(&l->mw[0][0], nw) || !finite_all(l->mb, RF_N_ACTIONS) ||
        !finite_all(&l->vw[0][0], nw) || !finite_all(l->vb, RF_N_ACTIONS)) return "output layer or Adam moments";
    for (size_t i = 0; i < nw; i++)
        if ((&l->vw[0][0])[i] < 0.0f) return "Adam second moments";
    if (!(l->beta1_t >= 0.0f && l->beta1_t <= 1.0f && l->beta2_t >= 0.0f && l->beta2_t <= 1.0f)) return "Adam beta^t";
    if (l->rng.has_uint32 != 0 && l->rng.has_uint32 != 1) return "sampler state";
    if ((l->rng.inc_lo & 1u) == 0u) return "sampler increment (must be odd)";
    /* the best record and the last decision */
    const RfBestRecord *r = &c->record;
    if (r->count < 0 || r->count > RF_REVERT_MEMORY + 1 || r->decisions < 0 || r->decisions > COUNTER_MAX)
        return "best record counters";
    for (int32_t i = 0; i < r->count; i++)
        if (!feasible_params(r->params[i]) || !isfinite(r->reward[i]) || r->decision[i] < 0 ||
            r->decision[i] > r->decisions) return "best record entry";
    if (!in_space(c->last_obs) && c->last_action >= 0) return "last observation";
    if (c->last_action < -1 || c->last_action >= RF_N_ACTIONS) return "last action of the learner";
    if (c->online_learning != 0 && c->online_learning != 1) return "online learning flag";
    const char *imu = imu_state_problem(s);
    if (imu != NULL) return imu;
    const RfDecision *d = &s->last;  /* q may hold a non-finite value: the FMU keeps it after a warning */
    if (!isfinite(d->reward) || !isfinite(d->loss) || !finite_all(d->observation, RF_OBS_DIM) ||
        !finite_all(d->amplitudes_deg, RF_JOINTS) || !finite_all(d->lags_deg, RF_LAGS) ||
        (d->reverted != 0 && d->reverted != 1) || (d->terminated != 0 && d->terminated != 1) ||
        (d->learned != 0 && d->learned != 1) || (d->constraint_violated != 0 && d->constraint_violated != 1) ||
        d->greedy_action < 0 || d->greedy_action >= RF_N_ACTIONS || d->updates < 0)
        return "last decision";
    return NULL;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = check(c, ALWAYS, "fmi2GetFMUstate");
    if (in == NULL) return fmi2Error;
    if (state == NULL) return fail(in, "fmi2GetFMUstate: state NULL");
    SimState *copy = (SimState *)(*state != NULL ? *state : in->cb.allocateMemory(1, sizeof(SimState)));
    if (copy == NULL) return fail(in, "fmi2GetFMUstate: out of memory");
    *copy = in->s;
    *state = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *in = check(c, ANY, "fmi2SetFMUstate");
    if (in == NULL) return fmi2Error;
    if (state == NULL) return fail(in, "fmi2SetFMUstate: state NULL");
    const char *why = state_problem((const SimState *)state);
    if (why != NULL) {
        char msg[200];
        snprintf(msg, sizeof msg, "fmi2SetFMUstate: refused, bad %s", why);
        return fail(in, msg);
    }
    in->s = *(const SimState *)state;
    if (in->phase == PHASE_INSTANTIATED || in->phase == PHASE_INIT) in->restored = 1;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = check(c, ALWAYS, "fmi2FreeFMUstate");
    if (in == NULL) return fmi2Error;
    if (state == NULL) return fail(in, "fmi2FreeFMUstate: state NULL");
    in->cb.freeMemory(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    Instance *in = check(c, ALWAYS, "fmi2SerializedFMUstateSize");
    if (in == NULL) return fmi2Error;
    if (state == NULL || size == NULL) return fail(in, "fmi2SerializedFMUstateSize: NULL argument");
    *size = SERIAL_BYTES;
    return fmi2OK;
}

static void put_u32(unsigned char *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static uint32_t get_u32(const unsigned char *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    Instance *in = check(c, ALWAYS, "fmi2SerializeFMUstate");
    if (in == NULL) return fmi2Error;
    if (state == NULL || bytes == NULL) return fail(in, "fmi2SerializeFMUstate: NULL argument");
    if (size != SERIAL_BYTES) return fail(in, "fmi2SerializeFMUstate: size is not fmi2SerializedFMUstateSize's");
    unsigned char *p = (unsigned char *)bytes;
    memset(p, 0, SERIAL_BYTES);
    memcpy(p, STATE_MAGIC, 8);
    put_u32(p + 8, STATE_FORMAT);
    put_u32(p + 12, (uint32_t)sizeof(SimState));
    strncpy((char *)p + 16, RF_FMU_GUID, GUID_BYTES - 1);
    memcpy(p + HEADER_BYTES, state, sizeof(SimState));
    put_u32(p + HEADER_BYTES + sizeof(SimState), rf_crc32(0u, p, HEADER_BYTES + sizeof(SimState)));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    Instance *in = check(c, ALWAYS, "fmi2DeSerializeFMUstate");
    if (in == NULL) return fmi2Error;
    if (bytes == NULL || state == NULL) return fail(in, "fmi2DeSerializeFMUstate: NULL argument");
    const unsigned char *p = (const unsigned char *)bytes;
    char guid[GUID_BYTES] = {0};
    strncpy(guid, RF_FMU_GUID, GUID_BYTES - 1);
    if (size != SERIAL_BYTES) return fail(in, "fmi2DeSerializeFMUstate: refused, wrong size");
    if (memcmp(p, STATE_MAGIC, 8) != 0 || get_u32(p + 8) != STATE_FORMAT || get_u32(p + 12) != sizeof(SimState))
        return fail(in, "fmi2DeSerializeFMUstate: refused, not a state of this format");
    if (memcmp(p + 16, guid, GUID_BYTES) != 0) return fail(in, "fmi2DeSerializeFMUstate: refused, another FMU's state");
    if (get_u32(p + HEADER_BYTES + sizeof(SimState)) != rf_crc32(0u, p, HEADER_BYTES + sizeof(SimState)))
        return fail(in, "fmi2DeSerializeFMUstate: refused, wrong checksum");
    SimState tmp;
    memcpy(&tmp, p + HEADER_BYTES, sizeof tmp);
    const char *why = state_problem(&tmp);
    if (why != NULL) {
        char msg[200];
        snprintf(msg, sizeof msg, "fmi2DeSerializeFMUstate: refused, bad %s", why);
        return fail(in, msg);
    }
    SimState *copy = (SimState *)(*state != NULL ? *state : in->cb.allocateMemory(1, sizeof(SimState)));
    if (copy == NULL) return fail(in, "fmi2DeSerializeFMUstate: out of memory");
    *copy = tmp;
    *state = copy;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)dv;
    (void)dz;
    Instance *in = check(c, ANY, "fmi2GetDirectionalDerivative");
    return in == NULL ? fmi2Error : fail(in, "fmi2GetDirectionalDerivative: not provided");
}
