/* RoboFish firmware: the N-CPG and the trained DQN agent for the robot's microcontroller
 * (STM32F4, Cortex-M4F), written by `robofish export-firmware` (docs/firmware.md).
 *
 * Compile every file with -DNCPG_FLOAT=1.  C99, float32 throughout, no heap, no globals:
 * everything lives in the RfController the caller owns (rf_controller_size() bytes, 36 kB),
 * nothing of libc but math.h (and the memcpy/memset gcc emits for struct copies).  Not
 * reentrant per controller; two controllers are independent.
 *
 * Call rhythm
 * -----------
 *   rf_init(c, NULL, NULL)        once: the agent's start parameters, the oscillators at
 *                                 radius r0 on their phase pattern (the tail nearly straight).
 *   rf_cpg_tick(c, theta, dtheta) every servo period, RF_SERVO_PERIOD_S (the N-CPG's Euler
 *                                 step dt, 1 ms; about 40 us on a 168 MHz Cortex-M4F): writes
 *                                 the four joint angles theta[0..3] (rad, head to tail,
 *                                 positive = rear of the link to starboard) the servos are
 *                                 to hold until the next tick, within the servo's travel
 *                                 and speed (rf_joint_limits says when those limited them).
 *   rf_decide(c, u, v_range, &d)  once per measurement window, in the rhythm the agent was
 *                                 run with in the co-simulation (`robofish adapt`): the first
 *                                 call after RF_FIRST_DECISION swimming periods, then every
 *                                 RF_EVERY periods.  u: mean forward speed of the head over the
 *                                 last period (m/s, IMU, body frame); v_range: max - min of the
 *                                 head's lateral velocity over the same period (m/s).  It
 *                                 learns from the previous decision's outcome (online update of
 *                                 the output layer), picks the greedy action or the revert to
 *                                 the best parameters on record, and commands the N-CPG; the
 *                                 ticks that follow move the joints there continuously.
 *                                 2.5 ms without and 0.3 s with the online update on a
 *                                 168 MHz Cortex-M4F: call it from the main loop while the
 *                                 servo interrupt calls rf_cpg_tick.  Its command reaches the
 *                                 N-CPG through a hand-over the next tick takes (written
 *                                 whole, then flagged), so a tick interrupting rf_decide sees
 *                                 the old command or the new one, never half of one.
 *
 * Units: angles the CPG takes and gives in rad; the agent's parameters (observation,
 * RfDecision) in degrees as in the co-simulation's env; speeds in m/s; time in s. */
#ifndef ROBOFISH_FW_H
#define ROBOFISH_FW_H

#include <stddef.h>
#include <stdint.h>

#if !(defined(NCPG_FLOAT) && NCPG_FLOAT)
#error "compile the firmware (every file) with -DNCPG_FLOAT=1: the N-CPG in float32"
#endif
#include "ncpg_core.h"
#include "rf_agent.h"

#define RF_JOINTS NCPG_JOINTS
#define RF_LAGS (NCPG_JOINTS - 1)
#define RF_PARAMS (RF_JOINTS + RF_LAGS)   /* 4 amplitudes then 3 phase lags, deg */

typedef enum {
    RF_OK = 0,
    RF_BAD_ARGUMENT,       /* a NULL pointer, a non-finite or out-of-range value, a wrong size:
                              nothing changed */
    RF_CPG_DIVERGED,       /* an oscillator or the offset filter diverged: the oscillators are left
                              as before the tick (a command handed over to it is taken) */
    RF_NOT_FINITE,         /* a Q value came out NaN or inf (an output layer that overflows):
                              the values are written as they came out; rf_decide keeps the
                              parameters it had */
    RF_BAD_CHECKSUM,       /* rf_set_output_layer: the CRC does not match the data, the format or
                              the exported network: nothing changed */
} RfStatus;

/* Bits of rf_joint_limits(): which limit acted on which joint (0..3) in the last tick. */
#define RF_LIMIT_RANGE(joint) (1u << (joint))        /* clamped to +-RF_JOINT_LIMIT_RAD */
#define RF_LIMIT_SPEED(joint) (1u << (4 + (joint)))  /* moved by RF_JOINT_STEP_MAX_RAD only */

/* numpy's PCG64 (XSL-RR 128/64) with its buffered 32-bit draw: the online learner
 * samples its minibatches exactly as agents/online.py does with the same seed. */
typedef struct {
    uint64_t state_hi, state_lo, inc_hi, inc_lo;
    uint32_t uinteger;
    int has_uint32;
} RfPcg64;

/* The online learner (agents/online.py, trainable = "head"): its replay buffer, the
 * output layer, its target copy and Adam's moments.  The hidden layers stay the
 * exported const arrays. */
typedef struct {
    float obs[RF_BUFFER_SIZE][RF_OBS_DIM], next_obs[RF_BUFFER_SIZE][RF_OBS_DIM];
    float reward[RF_BUFFER_SIZE], done[RF_BUFFER_SIZE];
    int32_t action[RF_BUFFER_SIZE];
    int32_t pos, size;
    float w[RF_N_ACTIONS][RF_FEATURES], b[RF_N_ACTIONS];          /* output layer */
    float tw[RF_N_ACTIONS][RF_FEATURES], tb[RF_N_ACTIONS];        /* its target copy */
    float mw[RF_N_ACTIONS][RF_FEATURES], mb[RF_N_ACTIONS];        /* Adam first moments */
    float vw[RF_N_ACTIONS][RF_FEATURES], vb[RF_N_ACTIONS];        /* Adam second moments */
    float gw[RF_N_ACTIONS][RF_FEATURES], gb[RF_N_ACTIONS];        /* gradient scratch */
    float beta1_t, beta2_t;                                       /* beta^t of Adam's bias correction */
    int32_t updates;                                              /* gradient steps done */
    RfPcg64 rng;
} RfLearner;

/* Reset-to-best (agents/online.py BestRecord): the best parameters measured in the last
 * RF_REVERT_MEMORY decisions, in the order they were first recorded. */
typedef struct {
    float params[RF_REVERT_MEMORY + 1][RF_PARAMS];
    float reward[RF_REVERT_MEMORY + 1];
    int32_t decision[RF_REVERT_MEMORY + 1];
    int32_t count, decisions;
} RfBestRecord;

typedef struct {
    NcpgSettings cpg_settings;    /* the N-CPG's commands (rad, Hz) and parameters */
    NcpgSettings next_settings;   /* a command for the next tick to take (rf_decide, rf_cpg_command) ... */
    volatile int32_t command_ready;   /* ... once this is 1 (written last, cleared by the tick) */
    NcpgParams cpg_params;        /* derived from cpg_settings at each change */
    NcpgState cpg;
    float theta[RF_JOINTS];       /* the joint angles the last tick wrote (limited), rad */
    uint32_t limits;              /* RF_LIMIT_* bits of the last tick */
    uint32_t limited_ticks;       /* ticks in which a limit acted (wraps at 2^32) */
    float amplitudes_deg[RF_JOINTS], lags_deg[RF_LAGS];   /* the agent's commanded parameters */
    RfLearner learner;
    RfBestRecord record;
    float last_obs[RF_OBS_DIM];   /* the previous decision's observation ... */
    int32_t last_action;          /* ... and action (-1: none, or it was a revert) */
    int32_t online_learning;      /* 1: rf_decide learns (RF_ONLINE_LEARNING at rf_init) */
} RfController;

#define RF_ACTION_REVERT (-1)

typedef struct {
    float reward;                 /* eq. 14 of the period just measured (or the penalty) */
    int32_t terminated;           /* mean speed negative: the env would end its episode */
    float observation[RF_OBS_DIM];
    float q[RF_N_ACTIONS];        /* Q(observation, .) after the online update */
    int32_t greedy_action;        /* argmax q, lowest index on ties (0..14) */
    int32_t reverted;             /* 1: the CPG went back to the best parameters instead */
    int32_t constraint_violated;  /* the greedy action would break the prior knowledge */
    float amplitudes_deg[RF_JOINTS], lags_deg[RF_LAGS];   /* commanded after the decision */
    float loss;                   /* mean TD loss of this decision's updates (NaN-free: 0 if none) */
    int32_t learned;              /* 1: this decision did online updates */
    int32_t updates;              /* online gradient steps so far */
} RfDecision;

/* sizeof(RfController), for callers that allocate it from another language. */
size_t rf_controller_size(void);

/* Start: the agent's parameters (amplitudes_deg, lags_deg; NULL: RF_START_*), the
 * N-CPG's exported parameters, oscillators at radius r0, an empty learner and record.
 * RF_BAD_ARGUMENT if c is NULL or the parameters break the prior knowledge. */
RfStatus rf_init(RfController *c, const float *amplitudes_deg, const float *lags_deg);

/* rf_init, but resting: the N-CPG starts with zero amplitudes (the tail straight and
 * still) until rf_cpg_swim(c, 1) commands the agent's parameters.  The start of a robot
 * driven from the console (rf_link.h), whose joints move on START only. */
RfStatus rf_init_at_rest(RfController *c, const float *amplitudes_deg, const float *lags_deg);

/* One servo period: advance the N-CPG by RF_SERVO_PERIOD_S and write the joint angles
 * theta[0..3] (rad) after it; dtheta (rad/s), may be NULL, the joint speeds.  What it
 * writes is the N-CPG's output limited to what the servo can do: clamped to the servo
 * travel +-RF_JOINT_LIMIT_RAD and moved by at most RF_JOINT_STEP_MAX_RAD from the last
 * tick's angle (RF_JOINT_SPEED_LIMIT_RAD_S, the servo's no-load speed, times the period);
 * a limited joint's dtheta is its limited rate.  The N-CPG itself runs on unlimited, so
 * the joints rejoin its rhythm once it is back in reach.  At the paper's gait no limit
 * acts; rf_joint_limits says when one did. */
RfStatus rf_cpg_tick(RfController *c, float theta[RF_JOINTS], float dtheta[RF_JOINTS]);

/* The RF_LIMIT_* bits of the last rf_cpg_tick (0: it wrote the N-CPG's angles as they
 * were), and in *limited_ticks (may be NULL) the number of ticks in which a limit acted
 * since rf_init.  0 and nothing written for a NULL c. */
uint32_t rf_joint_limits(const RfController *c, uint32_t *limited_ticks);

/* Command the N-CPG directly (what rf_decide does with its parameters): amplitudes and
 * lags in deg (0..60, amplitudes non-decreasing not required here), frequency in Hz
 * (0.01..10), offsets in rad (-25..25 deg; NULL: unchanged).  Out of range: RF_BAD_ARGUMENT
 * and nothing changes.  The next rf_cpg_tick takes it, as rf_decide's.  The agent's own
 * parameters (rf_decide) are not touched. */
RfStatus rf_cpg_command(RfController *c, const float amplitudes_deg[RF_JOINTS], const float lags_deg[RF_LAGS],
                        float frequency_hz, const float *offsets_rad);

/* Set the agent's commanded parameters (deg: amplitudes[4], lags[3]), e.g. from the
 * console (rf_link.h): within the prior knowledge (every value in [0, 60] deg, amplitudes
 * non-decreasing head to tail), else RF_BAD_ARGUMENT and nothing changes.  The N-CPG is
 * not commanded here (rf_cpg_swim does that); the next rf_decide starts from them and has
 * no previous action to learn from (the parameters were not the agent's choice). */
RfStatus rf_set_agent_parameters(RfController *c, const float amplitudes_deg[RF_JOINTS], const float lags_deg[RF_LAGS]);

/* Swim or rest: on = 1 commands the N-CPG with the agent's parameters and zero offsets,
 * on = 0 commands zero amplitudes and offsets (the tail straightens), lags and frequency
 * kept.  Either way the amplitudes ramp as eq. 12 makes them and rf_cpg_tick limits the
 * joints to the servo, so neither jerks a joint.  RF_BAD_ARGUMENT for a NULL c. */
RfStatus rf_cpg_swim(RfController *c, int on);

/* CRC-32 as zlib's crc32(crc, data, n) (IEEE 802.3, reflected, 0xedb88320): start with 0,
 * continue with the value returned; crc unchanged for NULL data or n = 0. */
uint32_t rf_crc32(uint32_t crc, const void *data, size_t n);

/* Measurements beyond this are a sensor fault, not a swimming pike (the paper's pike
 * swims at 0.3 m/s): rf_decide refuses |u| or v_range above it, which also keeps the
 * float32 reward finite. */
#define RF_MAX_SPEED_M_S 10.0f

/* One decision (see the call rhythm above).  RF_BAD_ARGUMENT (nothing changes) for a
 * non-finite u or |u| > RF_MAX_SPEED_M_S, or a v_range outside [0, RF_MAX_SPEED_M_S].
 * RF_NOT_FINITE when a Q value came out NaN or inf: the update and the record are done,
 * the parameters stay as they were (out->amplitudes_deg, lags_deg say so) and the next
 * decision has no action to learn from. */
RfStatus rf_decide(RfController *c, float mean_u, float v_range, RfDecision *out);

/* The observation space (task/objective.py OBS_LOW, OBS_HIGH, exported as rf_obs_low and
 * rf_obs_high): 7 parameters in [0, 60] deg, the mean speed in [-2, 2] m/s.  rf_decide
 * clips its observation into it, as the env does. */

/* Q(obs, .) for a raw observation (deg, deg, m/s), the forward pass rf_decide uses,
 * with the learner's current output layer, into q[0..RF_N_ACTIONS-1].  RF_BAD_ARGUMENT
 * for a NULL pointer or an observation that is non-finite or outside the observation
 * space (q, if not NULL, is then all NaN); RF_NOT_FINITE if a value came out NaN or inf
 * (written as it came: the hidden layers' ReLU propagates NaN, as torch's does). */
RfStatus rf_q_values(const RfController *c, const float obs[RF_OBS_DIM], float q[RF_N_ACTIONS]);

/* The online update of one transition (raw observations, the reward as measured):
 * store it, then RF_GRADIENT_STEPS TD steps once the buffer holds RF_LEARNING_STARTS.
 * RF_OK when stored: *learned (may be NULL) is 1 and *loss (may be NULL) the mean loss
 * when it also learned, else *learned is 0.  RF_BAD_ARGUMENT, nothing stored and nothing
 * written, for a NULL c, obs or next_obs, an action outside 0..RF_N_ACTIONS-1, a
 * non-finite reward or an observation that is non-finite or outside the observation
 * space.  rf_decide calls it. */
RfStatus rf_learn(RfController *c, const float obs[RF_OBS_DIM], int32_t action, float reward,
                  const float next_obs[RF_OBS_DIM], int terminated, int32_t *learned, float *loss);

/* The agent's commanded parameters (deg): amplitudes[4], lags[3]. */
void rf_agent_parameters(const RfController *c, float amplitudes_deg[RF_JOINTS], float lags_deg[RF_LAGS]);

/* Keeping the learned output layer across a reboot.  The layer is w[RF_OUTPUT_WEIGHTS]
 * (RF_N_ACTIONS rows of RF_FEATURES, row-major, as torch's nn.Linear weight) and
 * b[RF_N_ACTIONS]; its check value is the CRC-32 (zlib's crc32, IEEE 802.3) of the
 * format number RF_LAYER_FORMAT and the exported network's id RF_NETWORK_ID (a CRC-32 of
 * the hidden layers and the observation scaling, so that a layer is not restored onto
 * another agent's network), each as 4 little-endian bytes, then of every weight and bias
 * as the 4 little-endian bytes of its IEEE float32.
 *
 * rf_get_output_layer: the current layer and, in *crc (may be NULL), its check value.
 * RF_BAD_ARGUMENT (nothing written) for a NULL c, w or b, or n_w != RF_OUTPUT_WEIGHTS or
 * n_b != RF_N_ACTIONS.
 *
 * rf_set_output_layer: restore one.  Its target copy becomes the same layer; Adam's
 * moments and the replay buffer start empty, as after rf_init.  RF_BAD_ARGUMENT for what
 * rf_get_output_layer refuses and for a non-finite value, RF_BAD_CHECKSUM when crc is not
 * the layer's check value; either way nothing changes.  Not while rf_decide runs. */
#define RF_LAYER_FORMAT 1u
#define RF_OUTPUT_WEIGHTS (RF_N_ACTIONS * RF_FEATURES)
RfStatus rf_get_output_layer(const RfController *c, float *w, size_t n_w, float *b, size_t n_b, uint32_t *crc);
RfStatus rf_set_output_layer(RfController *c, const float *w, size_t n_w, const float *b, size_t n_b, uint32_t crc);
/* The current layer's check value alone, without copying it out (the console link reads
 * the layer in chunks).  RF_BAD_ARGUMENT for a NULL c or crc. */
RfStatus rf_output_layer_check(const RfController *c, uint32_t *crc);
int rf_features_count(void);

#endif
