/* RoboFish firmware: see robofish_fw.h.  Each part mirrors one Python function, named
 * in its comment; tests/test_firmware.py holds them to it. */
#include <math.h>
#include <stddef.h>

#include "robofish_fw.h"

#define DEG_TO_RAD 0.017453292519943295f

/* ---------------------------------------------------------------- numpy's PCG64 */

/* (hi, lo) = a * b for 64-bit a, b, from 32-bit halves (no 128-bit type on Cortex-M). */
static void mul_64x64(uint64_t a, uint64_t b, uint64_t *hi, uint64_t *lo) {
    uint64_t a0 = a & 0xffffffffu, a1 = a >> 32, b0 = b & 0xffffffffu, b1 = b >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & 0xffffffffu) + (p10 & 0xffffffffu);
    *lo = (mid << 32) | (p00 & 0xffffffffu);
    *hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
}

/* numpy pcg64_random_r: state = state * MULT + inc (mod 2^128), then XSL-RR output. */
static uint64_t pcg64_next64(RfPcg64 *g) {
    const uint64_t mult_hi = 2549297995355413924ull, mult_lo = 4865540595714422341ull;
    uint64_t hi, lo;
    mul_64x64(g->state_lo, mult_lo, &hi, &lo);
    hi += g->state_hi * mult_lo + g->state_lo * mult_hi;
    uint64_t new_lo = lo + g->inc_lo;
    hi += g->inc_hi + (new_lo < lo);
    g->state_hi = hi;
    g->state_lo = new_lo;
    uint64_t x = hi ^ new_lo;
    unsigned rot = (unsigned)(hi >> 58);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

/* numpy pcg64_next32: the low half of a 64-bit draw, the high half kept for the next call. */
static uint32_t pcg64_next32(RfPcg64 *g) {
    if (g->has_uint32) {
        g->has_uint32 = 0;
        return g->uinteger;
    }
    uint64_t next = pcg64_next64(g);
    g->has_uint32 = 1;
    g->uinteger = (uint32_t)(next >> 32);
    return (uint32_t)(next & 0xffffffffu);
}

/* numpy Generator.integers(0, n) for 1 < n < 2^32 (buffered_bounded_lemire_uint32). */
static int32_t pcg64_below(RfPcg64 *g, uint32_t n) {
    uint32_t rng = n - 1u;
    if (rng == 0u) return 0;
    uint64_t m = (uint64_t)pcg64_next32(g) * n;
    uint32_t leftover = (uint32_t)(m & 0xffffffffu);
    if (leftover < n) {
        uint32_t threshold = (0xffffffffu - rng) % n;
        while (leftover < threshold) {
            m = (uint64_t)pcg64_next32(g) * n;
            leftover = (uint32_t)(m & 0xffffffffu);
        }
    }
    return (int32_t)(m >> 32);
}

/* ---------------------------------------------------------------- Q network (agents/dqn.py QNetwork) */

/* DQNAgent.normalize: (obs - offset) / scale. */
static void normalize(const float obs[RF_OBS_DIM], float out[RF_OBS_DIM]) {
    for (int i = 0; i < RF_OBS_DIM; i++) out[i] = (obs[i] - rf_obs_offset[i]) / rf_obs_scale[i];
}

/* w . x + bias with Kahan-compensated summation: float32 as torch is, but without the
 * accumulated rounding of a 64-term sum (Q values reach 40, where one ulp is 4e-6). */
static float dot(const float *w, const float *x, int n, float bias) {
    float s = bias, comp = 0.0f;
    for (int i = 0; i < n; i++) {
        float y = w[i] * x[i] - comp;
        float t = s + y;
        comp = (t - s) - y;
        s = t;
    }
    return s;
}

/* The hidden layers with ReLU: normalised observation -> the output layer's input. */
static void features(const float x[RF_OBS_DIM], float h[RF_FEATURES]) {
    float a[RF_MAX_WIDTH], b[RF_MAX_WIDTH];
    for (int i = 0; i < RF_OBS_DIM; i++) a[i] = x[i];
    for (int l = 0; l < RF_N_LAYERS - 1; l++) {
        const RfLayer *L = &rf_layers[l];
        for (int o = 0; o < L->out; o++) {
            float s = dot(L->w + (size_t)o * (size_t)L->in, a, L->in, L->b[o]);
            b[o] = s < 0.0f ? 0.0f : s;   /* ReLU; NaN stays NaN, as in torch */
        }
        for (int o = 0; o < L->out; o++) a[o] = b[o];
    }
    for (int i = 0; i < RF_FEATURES; i++) h[i] = a[i];
}

static float head_value(const float w[RF_FEATURES], float bias, const float h[RF_FEATURES]) {
    return dot(w, h, RF_FEATURES, bias);
}

/* obs is finite and inside the observation space (task/objective.py OBS_LOW, OBS_HIGH). */
static int in_observation_space(const float obs[RF_OBS_DIM]) {
    for (int i = 0; i < RF_OBS_DIM; i++)
        if (!(isfinite(obs[i]) && obs[i] >= rf_obs_low[i] && obs[i] <= rf_obs_high[i])) return 0;
    return 1;
}

RfStatus rf_q_values(const RfController *c, const float obs[RF_OBS_DIM], float q[RF_N_ACTIONS]) {
    if (c == NULL || obs == NULL || q == NULL || !in_observation_space(obs)) {
        if (q != NULL)
            for (int a = 0; a < RF_N_ACTIONS; a++) q[a] = NAN;
        return RF_BAD_ARGUMENT;
    }
    float x[RF_OBS_DIM], h[RF_FEATURES];
    normalize(obs, x);
    features(x, h);
    RfStatus status = RF_OK;
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        q[a] = head_value(c->learner.w[a], c->learner.b[a], h);
        if (!isfinite(q[a])) status = RF_NOT_FINITE;
    }
    return status;
}

static int32_t argmax(const float q[RF_N_ACTIONS]) {
    int32_t best = 0;
    for (int32_t a = 1; a < RF_N_ACTIONS; a++)
        if (q[a] > q[best]) best = a;
    return best;
}

/* ---------------------------------------------------------------- online learner (agents/online.py) */

static void learner_init(RfLearner *L) {
    const RfLayer *head = &rf_layers[RF_N_LAYERS - 1];
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        for (int i = 0; i < RF_FEATURES; i++) {
            L->w[a][i] = L->tw[a][i] = head->w[a * RF_FEATURES + i];
            L->mw[a][i] = L->vw[a][i] = 0.0f;
        }
        L->b[a] = L->tb[a] = head->b[a];
        L->mb[a] = L->vb[a] = 0.0f;
    }
    L->pos = L->size = 0;
    L->beta1_t = L->beta2_t = 1.0f;
    L->updates = 0;
    L->rng.state_hi = RF_PCG_STATE_HI;
    L->rng.state_lo = RF_PCG_STATE_LO;
    L->rng.inc_hi = RF_PCG_INC_HI;
    L->rng.inc_lo = RF_PCG_INC_LO;
    L->rng.has_uint32 = RF_PCG_HAS_UINT32;
    L->rng.uinteger = RF_PCG_UINTEGER;
}

/* torch F.smooth_l1_loss (beta = RF_HUBER_DELTA) of one element, and its derivative. */
static float huber(float d, float *grad) {
    float ad = fabsf(d);
    if (ad < RF_HUBER_DELTA) {
        *grad = d / RF_HUBER_DELTA;
        return 0.5f * d * d / RF_HUBER_DELTA;
    }
    *grad = d > 0.0f ? 1.0f : (d < 0.0f ? -1.0f : 0.0f);
    return ad - 0.5f * RF_HUBER_DELTA;
}

/* DQNAgent.gradient_step on the output layer: Huber TD loss over a minibatch, gradient
 * norm clipped to RF_MAX_GRAD_NORM (torch clip_grad_norm_), one Adam step (torch
 * defaults beta = 0.9, 0.999, eps = 1e-8).  Returns the loss. */
static float gradient_step(RfLearner *L) {
    float loss = 0.0f;
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        for (int i = 0; i < RF_FEATURES; i++) L->gw[a][i] = 0.0f;
        L->gb[a] = 0.0f;
    }
    for (int k = 0; k < RF_BATCH_SIZE; k++) {
        int32_t j = pcg64_below(&L->rng, (uint32_t)L->size);
        float h[RF_FEATURES];
        features(L->obs[j], h);
        int32_t a = L->action[j];
        float q = head_value(L->w[a], L->b[a], h);
        float target = L->reward[j];
        if (RF_GAMMA != 0.0f) {   /* gamma = 0 (the online default): the reward alone */
            float hn[RF_FEATURES], next_q = -INFINITY;
            features(L->next_obs[j], hn);
            for (int b = 0; b < RF_N_ACTIONS; b++) {
                float v = head_value(L->tw[b], L->tb[b], hn);
                if (v > next_q) next_q = v;
            }
            target += RF_GAMMA * (1.0f - L->done[j]) * next_q;
        }
        float g;
        loss += huber(q - target, &g);
        g /= (float)RF_BATCH_SIZE;
        for (int i = 0; i < RF_FEATURES; i++) L->gw[a][i] += g * h[i];
        L->gb[a] += g;
    }
    loss /= (float)RF_BATCH_SIZE;
    /* torch.nn.utils.clip_grad_norm_: the norm of the per-tensor norms */
    float nw = 0.0f, nb = 0.0f;
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        for (int i = 0; i < RF_FEATURES; i++) nw += L->gw[a][i] * L->gw[a][i];
        nb += L->gb[a] * L->gb[a];
    }
    nw = sqrtf(nw);
    nb = sqrtf(nb);
    float total = sqrtf(nw * nw + nb * nb);
    float clip = RF_MAX_GRAD_NORM / (total + 1e-6f);
    if (clip > 1.0f) clip = 1.0f;
    /* Adam */
    L->beta1_t *= RF_BETA1;
    L->beta2_t *= RF_BETA2;
    float step_size = RF_LEARNING_RATE / (1.0f - L->beta1_t);
    float bc2_sqrt = sqrtf(1.0f - L->beta2_t);
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        for (int i = 0; i <= RF_FEATURES; i++) {
            float *p = i < RF_FEATURES ? &L->w[a][i] : &L->b[a];
            float *m = i < RF_FEATURES ? &L->mw[a][i] : &L->mb[a];
            float *v = i < RF_FEATURES ? &L->vw[a][i] : &L->vb[a];
            float g = (i < RF_FEATURES ? L->gw[a][i] : L->gb[a]) * clip;
            *m = RF_BETA1 * *m + (1.0f - RF_BETA1) * g;
            *v = RF_BETA2 * *v + (1.0f - RF_BETA2) * g * g;
            *p -= step_size * *m / (sqrtf(*v) / bc2_sqrt + RF_ADAM_EPS);
        }
    }
    return loss;
}

/* DQNAgent.update_target(tau): target <- (1 - tau) target + tau q, on the output layer
 * (the hidden layers of target and q are the same const arrays). */
static void update_target(RfLearner *L) {
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        for (int i = 0; i < RF_FEATURES; i++) L->tw[a][i] = L->tw[a][i] * RF_ONE_MINUS_TAU + RF_TAU * L->w[a][i];
        L->tb[a] = L->tb[a] * RF_ONE_MINUS_TAU + RF_TAU * L->b[a];
    }
}

/* OnlineDQNAgent.update. */
RfStatus rf_learn(RfController *c, const float obs[RF_OBS_DIM], int32_t action, float reward,
                  const float next_obs[RF_OBS_DIM], int terminated, int32_t *learned, float *loss) {
    if (c == NULL || obs == NULL || next_obs == NULL || action < 0 || action >= RF_N_ACTIONS || !isfinite(reward) ||
        !in_observation_space(obs) || !in_observation_space(next_obs))
        return RF_BAD_ARGUMENT;
    if (learned) *learned = 0;
    RfLearner *L = &c->learner;
    int32_t i = L->pos;
    normalize(obs, L->obs[i]);
    normalize(next_obs, L->next_obs[i]);
    L->action[i] = action;
    L->reward[i] = reward * RF_REWARD_SCALE;
    L->done[i] = terminated ? 1.0f : 0.0f;
    L->pos = (i + 1) % RF_BUFFER_SIZE;
    if (L->size < RF_BUFFER_SIZE) L->size++;
    if (L->size < RF_LEARNING_STARTS) return RF_OK;
    float sum = 0.0f;
    for (int k = 0; k < RF_GRADIENT_STEPS; k++) {
        sum += gradient_step(L);
        update_target(L);
        L->updates++;
    }
    if (loss) *loss = sum / (float)RF_GRADIENT_STEPS;
    if (learned) *learned = 1;
    return RF_OK;
}

/* ---------------------------------------------------------------- saving the output layer */

/* CRC-32 (IEEE 802.3, reflected, zlib's crc32) of the 4 little-endian bytes of v, continued
 * from crc (the running value before the final inversion: start with 0xffffffff). */
static uint32_t crc32_byte(uint32_t crc, uint32_t byte) {
    crc ^= byte & 0xffu;
    for (int bit = 0; bit < 8; bit++) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
    return crc;
}

static uint32_t crc32_word(uint32_t crc, uint32_t v) {
    for (int byte = 0; byte < 4; byte++) crc = crc32_byte(crc, v >> (8 * byte));
    return crc;
}

uint32_t rf_crc32(uint32_t crc, const void *data, size_t n) {
    if (data == NULL || n == 0) return crc;
    const uint8_t *p = (const uint8_t *)data;
    crc ^= 0xffffffffu;
    for (size_t i = 0; i < n; i++) crc = crc32_byte(crc, p[i]);
    return crc ^ 0xffffffffu;
}

static uint32_t float_bits(float f) {
    union { float f; uint32_t u; } v;   /* C99 TC3 6.5.2.3: reads the bytes as uint32 */
    v.f = f;
    return v.u;
}

/* The check value of a layer (robofish_fw.h). */
static uint32_t layer_crc(const float *w, const float *b) {
    uint32_t crc = crc32_word(crc32_word(0xffffffffu, RF_LAYER_FORMAT), RF_NETWORK_ID);
    for (int i = 0; i < RF_OUTPUT_WEIGHTS; i++) crc = crc32_word(crc, float_bits(w[i]));
    for (int a = 0; a < RF_N_ACTIONS; a++) crc = crc32_word(crc, float_bits(b[a]));
    return crc ^ 0xffffffffu;
}

RfStatus rf_get_output_layer(const RfController *c, float *w, size_t n_w, float *b, size_t n_b, uint32_t *crc) {
    if (c == NULL || w == NULL || b == NULL || n_w != (size_t)RF_OUTPUT_WEIGHTS || n_b != (size_t)RF_N_ACTIONS)
        return RF_BAD_ARGUMENT;
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        for (int i = 0; i < RF_FEATURES; i++) w[a * RF_FEATURES + i] = c->learner.w[a][i];
        b[a] = c->learner.b[a];
    }
    if (crc) *crc = layer_crc(w, b);
    return RF_OK;
}

RfStatus rf_set_output_layer(RfController *c, const float *w, size_t n_w, const float *b, size_t n_b, uint32_t crc) {
    if (c == NULL || w == NULL || b == NULL || n_w != (size_t)RF_OUTPUT_WEIGHTS || n_b != (size_t)RF_N_ACTIONS)
        return RF_BAD_ARGUMENT;
    for (int i = 0; i < RF_OUTPUT_WEIGHTS; i++)
        if (!isfinite(w[i])) return RF_BAD_ARGUMENT;
    for (int a = 0; a < RF_N_ACTIONS; a++)
        if (!isfinite(b[a])) return RF_BAD_ARGUMENT;
    if (layer_crc(w, b) != crc) return RF_BAD_CHECKSUM;
    RfLearner *L = &c->learner;
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        for (int i = 0; i < RF_FEATURES; i++) {
            L->w[a][i] = L->tw[a][i] = w[a * RF_FEATURES + i];
            L->mw[a][i] = L->vw[a][i] = 0.0f;
        }
        L->b[a] = L->tb[a] = b[a];
        L->mb[a] = L->vb[a] = 0.0f;
    }
    L->pos = L->size = 0;
    L->beta1_t = L->beta2_t = 1.0f;
    return RF_OK;
}

RfStatus rf_output_layer_check(const RfController *c, uint32_t *crc) {
    if (c == NULL || crc == NULL) return RF_BAD_ARGUMENT;
    *crc = layer_crc(&c->learner.w[0][0], c->learner.b);   /* w is RF_N_ACTIONS x RF_FEATURES, contiguous */
    return RF_OK;
}

int rf_features_count(void) { return RF_FEATURES; }

void rf_agent_parameters(const RfController *c, float amplitudes_deg[RF_JOINTS], float lags_deg[RF_LAGS]) {
    for (int i = 0; i < RF_JOINTS; i++) amplitudes_deg[i] = c->amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) lags_deg[i] = c->lags_deg[i];
}

/* ---------------------------------------------------------------- task (robofish_cosim/task/objective.py) */

/* feasible: everything in [0, 60] deg, amplitudes non-decreasing head to tail. */
static int feasible(const float p[RF_PARAMS]) {
    for (int i = 0; i < RF_PARAMS; i++)
        if (!(p[i] >= 0.0f && p[i] <= RF_MAX_DEG)) return 0;
    for (int i = 0; i + 1 < RF_JOINTS; i++)
        if (!(p[i + 1] - p[i] >= 0.0f)) return 0;
    return 1;
}

/* apply_action: returns 1 (and leaves p unchanged) when the action breaks the prior knowledge. */
static int apply_action(float p[RF_PARAMS], int32_t action) {
    float n[RF_PARAMS];
    for (int i = 0; i < RF_PARAMS; i++) n[i] = p[i];
    if (action < 8) n[action / 2] += RF_AMPLITUDE_STEP_DEG * (action % 2 == 0 ? 1.0f : -1.0f);
    else if (action < RF_NO_OP) n[RF_JOINTS + (action - 8) / 2] += RF_PHASE_STEP_DEG * (action % 2 == 0 ? 1.0f : -1.0f);
    if (!feasible(n)) return 1;
    for (int i = 0; i < RF_PARAMS; i++) p[i] = n[i];
    return 0;
}

static float clampf(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* ---------------------------------------------------------------- reset-to-best (agents/online.py BestRecord) */

static int same_params(const float a[RF_PARAMS], const float b[RF_PARAMS]) {
    for (int i = 0; i < RF_PARAMS; i++)
        if (a[i] != b[i]) return 0;
    return 1;
}

static void record_add(RfBestRecord *r, const float p[RF_PARAMS], float reward) {
    r->decisions++;
    int32_t k = 0;
    while (k < r->count && !same_params(r->params[k], p)) k++;
    if (k == r->count) {  /* a new key goes last; a known one keeps its place */
        for (int i = 0; i < RF_PARAMS; i++) r->params[k][i] = p[i];
        r->count++;
    }
    r->reward[k] = reward;
    r->decision[k] = r->decisions;
    int32_t oldest = r->decisions - RF_REVERT_MEMORY, kept = 0;
    for (int32_t j = 0; j < r->count; j++) {
        if (r->decision[j] <= oldest) continue;
        if (kept != j) {
            for (int i = 0; i < RF_PARAMS; i++) r->params[kept][i] = r->params[j][i];
            r->reward[kept] = r->reward[j];
            r->decision[kept] = r->decision[j];
        }
        kept++;
    }
    r->count = kept;
}

/* The first entry with the highest reward (Python's max over the record), -1 if empty. */
static int32_t record_best(const RfBestRecord *r) {
    int32_t best = r->count > 0 ? 0 : -1;
    for (int32_t j = 1; j < r->count; j++)
        if (r->reward[j] > r->reward[best]) best = j;
    return best;
}

/* ---------------------------------------------------------------- the controller */

static int finite_in(float v, float lo, float hi) { return isfinite(v) && v >= lo && v <= hi; }

/* The settings a new command starts from: the one waiting for the next tick, if any. */
static NcpgSettings latest_settings(const RfController *c) {
    return c->command_ready ? c->next_settings : c->cpg_settings;
}

/* Hand a command to the next tick: written whole, then flagged (the tick runs in an
 * interrupt that may preempt this, never the other way round). */
static void hand_over(RfController *c, const NcpgSettings *s) {
    c->command_ready = 0;
    c->next_settings = *s;
    c->command_ready = 1;
}

static void set_cpg_from_agent(RfController *c) {
    NcpgSettings s = latest_settings(c);
    for (int i = 0; i < RF_JOINTS; i++) s.amplitude[i] = c->amplitudes_deg[i] * DEG_TO_RAD;
    for (int i = 0; i < RF_LAGS; i++) s.phase_lag[i] = c->lags_deg[i] * DEG_TO_RAD;
    hand_over(c, &s);
}

size_t rf_controller_size(void) { return sizeof(RfController); }

RfStatus rf_init(RfController *c, const float *amplitudes_deg, const float *lags_deg) {
    if (c == NULL) return RF_BAD_ARGUMENT;
    float p[RF_PARAMS];
    for (int i = 0; i < RF_JOINTS; i++) p[i] = amplitudes_deg ? amplitudes_deg[i] : rf_start_amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) p[RF_JOINTS + i] = lags_deg ? lags_deg[i] : rf_start_lags_deg[i];
    if (!feasible(p)) return RF_BAD_ARGUMENT;
    for (int i = 0; i < RF_JOINTS; i++) c->amplitudes_deg[i] = p[i];
    for (int i = 0; i < RF_LAGS; i++) c->lags_deg[i] = p[RF_JOINTS + i];
    NcpgSettings *s = &c->cpg_settings;
    s->frequency = RF_CPG_FREQUENCY_HZ;
    for (int i = 0; i < RF_JOINTS; i++) s->offset[i] = 0.0f;
    s->alpha = RF_CPG_ALPHA;
    s->coupling = RF_CPG_COUPLING;
    s->cf_c0 = RF_CPG_CF_C0;
    s->cf_c2 = RF_CPG_CF_C2;
    s->offset_bandwidth = RF_CPG_OFFSET_BANDWIDTH;
    s->r0 = RF_CPG_R0;
    s->dt = RF_SERVO_PERIOD_S;
    s->dt_lo = RF_SERVO_PERIOD_LO_S;
    s->normalized = RF_CPG_NORMALIZED;
    s->constrain = RF_CPG_CONSTRAIN;
    for (int i = 0; i < RF_JOINTS; i++) s->amplitude[i] = c->amplitudes_deg[i] * DEG_TO_RAD;
    for (int i = 0; i < RF_LAGS; i++) s->phase_lag[i] = c->lags_deg[i] * DEG_TO_RAD;
    ncpg_params(s, &c->cpg_params);
    c->next_settings = *s;
    c->command_ready = 0;
    ncpg_init(&c->cpg, s);
    NcpgOutputs o;
    ncpg_outputs(&c->cpg, s, &c->cpg_params, &o);
    for (int i = 0; i < RF_JOINTS; i++) c->theta[i] = o.theta[i];   /* where the limited output starts */
    c->limits = c->limited_ticks = 0u;
    learner_init(&c->learner);
    c->record.count = c->record.decisions = 0;
    for (int i = 0; i < RF_OBS_DIM; i++) c->last_obs[i] = 0.0f;
    c->last_action = -1;
    c->online_learning = RF_ONLINE_LEARNING;
    return RF_OK;
}

RfStatus rf_init_at_rest(RfController *c, const float *amplitudes_deg, const float *lags_deg) {
    RfStatus s = rf_init(c, amplitudes_deg, lags_deg);
    if (s != RF_OK) return s;
    NcpgSettings *set = &c->cpg_settings;
    for (int i = 0; i < RF_JOINTS; i++) set->amplitude[i] = 0.0f;
    ncpg_params(set, &c->cpg_params);
    c->next_settings = *set;
    ncpg_init(&c->cpg, set);
    NcpgOutputs o;
    ncpg_outputs(&c->cpg, set, &c->cpg_params, &o);
    for (int i = 0; i < RF_JOINTS; i++) c->theta[i] = o.theta[i];
    return RF_OK;
}

RfStatus rf_cpg_tick(RfController *c, float theta[RF_JOINTS], float dtheta[RF_JOINTS]) {
    if (c == NULL || theta == NULL) return RF_BAD_ARGUMENT;
    if (c->command_ready) {  /* take the command rf_decide or rf_cpg_command handed over */
        c->cpg_settings = c->next_settings;
        ncpg_params(&c->cpg_settings, &c->cpg_params);
        c->command_ready = 0;
    }
    NcpgState before = c->cpg;
    int joint;
    float radius;
    if (ncpg_step(&c->cpg, &c->cpg_settings, &c->cpg_params, &joint, &radius) != NCPG_OK) {
        c->cpg = before;
        return RF_CPG_DIVERGED;
    }
    NcpgOutputs o;
    ncpg_outputs(&c->cpg, &c->cpg_settings, &c->cpg_params, &o);
    uint32_t limits = 0u;
    for (int i = 0; i < RF_JOINTS; i++) {
        float target = o.theta[i], rate = o.dtheta[i];
        if (!(fabsf(target) <= RF_JOINT_LIMIT_RAD)) {
            target = clampf(target, -RF_JOINT_LIMIT_RAD, RF_JOINT_LIMIT_RAD);
            limits |= RF_LIMIT_RANGE(i);
        }
        float move = target - c->theta[i];
        if (!(fabsf(move) <= RF_JOINT_STEP_MAX_RAD)) {
            move = clampf(move, -RF_JOINT_STEP_MAX_RAD, RF_JOINT_STEP_MAX_RAD);
            target = c->theta[i] + move;
            limits |= RF_LIMIT_SPEED(i);
        }
        if (limits & (RF_LIMIT_RANGE(i) | RF_LIMIT_SPEED(i))) rate = move / RF_SERVO_PERIOD_S;
        c->theta[i] = theta[i] = target;
        if (dtheta) dtheta[i] = rate;
    }
    c->limits = limits;
    if (limits) c->limited_ticks++;
    return RF_OK;
}

uint32_t rf_joint_limits(const RfController *c, uint32_t *limited_ticks) {
    if (c == NULL) return 0u;
    if (limited_ticks) *limited_ticks = c->limited_ticks;
    return c->limits;
}

RfStatus rf_cpg_command(RfController *c, const float amplitudes_deg[RF_JOINTS], const float lags_deg[RF_LAGS],
                        float frequency_hz, const float *offsets_rad) {
    if (c == NULL || amplitudes_deg == NULL || lags_deg == NULL) return RF_BAD_ARGUMENT;
    for (int i = 0; i < RF_JOINTS; i++)
        if (!finite_in(amplitudes_deg[i], 0.0f, RF_MAX_DEG)) return RF_BAD_ARGUMENT;
    for (int i = 0; i < RF_LAGS; i++)
        if (!finite_in(lags_deg[i], 0.0f, RF_MAX_DEG)) return RF_BAD_ARGUMENT;
    if (!finite_in(frequency_hz, RF_CPG_FREQUENCY_MIN_HZ, RF_CPG_FREQUENCY_MAX_HZ)) return RF_BAD_ARGUMENT;
    if (offsets_rad)
        for (int i = 0; i < RF_JOINTS; i++)
            if (!finite_in(offsets_rad[i], -RF_CPG_OFFSET_MAX_RAD, RF_CPG_OFFSET_MAX_RAD)) return RF_BAD_ARGUMENT;
    NcpgSettings s = latest_settings(c);
    for (int i = 0; i < RF_JOINTS; i++) s.amplitude[i] = amplitudes_deg[i] * DEG_TO_RAD;
    for (int i = 0; i < RF_LAGS; i++) s.phase_lag[i] = lags_deg[i] * DEG_TO_RAD;
    s.frequency = frequency_hz;
    if (offsets_rad)
        for (int i = 0; i < RF_JOINTS; i++) s.offset[i] = offsets_rad[i];
    hand_over(c, &s);
    return RF_OK;
}

RfStatus rf_set_agent_parameters(RfController *c, const float amplitudes_deg[RF_JOINTS], const float lags_deg[RF_LAGS]) {
    if (c == NULL || amplitudes_deg == NULL || lags_deg == NULL) return RF_BAD_ARGUMENT;
    float p[RF_PARAMS];
    for (int i = 0; i < RF_JOINTS; i++) p[i] = amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) p[RF_JOINTS + i] = lags_deg[i];
    if (!feasible(p)) return RF_BAD_ARGUMENT;
    for (int i = 0; i < RF_JOINTS; i++) c->amplitudes_deg[i] = p[i];
    for (int i = 0; i < RF_LAGS; i++) c->lags_deg[i] = p[RF_JOINTS + i];
    c->last_action = -1;
    return RF_OK;
}

RfStatus rf_cpg_swim(RfController *c, int on) {
    if (c == NULL) return RF_BAD_ARGUMENT;
    NcpgSettings s = latest_settings(c);
    for (int i = 0; i < RF_JOINTS; i++) {
        s.amplitude[i] = on ? c->amplitudes_deg[i] * DEG_TO_RAD : 0.0f;
        s.offset[i] = 0.0f;
    }
    for (int i = 0; i < RF_LAGS; i++) s.phase_lag[i] = c->lags_deg[i] * DEG_TO_RAD;
    hand_over(c, &s);
    return RF_OK;
}

/* robofish_cosim/experiments/single_run/controllers.py AgentController.act. */
RfStatus rf_decide(RfController *c, float mean_u, float v_range, RfDecision *out) {
    if (c == NULL || out == NULL || !finite_in(mean_u, -RF_MAX_SPEED_M_S, RF_MAX_SPEED_M_S) ||
        !finite_in(v_range, 0.0f, RF_MAX_SPEED_M_S))
        return RF_BAD_ARGUMENT;
    /* step_reward, observation_of */
    int terminated = mean_u < 0.0f;
    float reward = terminated ? RF_NEGATIVE_SPEED_PENALTY : RF_REWARD_A * mean_u * mean_u - RF_REWARD_B * v_range;
    float p[RF_PARAMS], obs[RF_OBS_DIM];
    for (int i = 0; i < RF_JOINTS; i++) p[i] = c->amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) p[RF_JOINTS + i] = c->lags_deg[i];
    for (int i = 0; i < RF_PARAMS; i++) obs[i] = p[i];
    obs[RF_PARAMS] = mean_u;
    for (int i = 0; i < RF_OBS_DIM; i++) obs[i] = clampf(obs[i], rf_obs_low[i], rf_obs_high[i]);
    out->learned = 0;
    out->loss = 0.0f;
    if (c->online_learning && c->last_action >= 0)
        (void)rf_learn(c, c->last_obs, c->last_action, reward, obs, terminated, &out->learned, &out->loss);
    record_add(&c->record, p, reward);
    /* obs is inside the observation space: RF_OK, or RF_NOT_FINITE from the output layer */
    RfStatus q_status = rf_q_values(c, obs, out->q);
    int32_t action = argmax(out->q);
    /* BestRecord.revert_target */
    int32_t best = record_best(&c->record);
    int revert = RF_REVERT_ENABLED && best >= 0 && !same_params(c->record.params[best], p) &&
                 !(reward >= c->record.reward[best] - RF_REVERT_MARGIN);
    out->constraint_violated = 0;
    if (q_status != RF_OK) {   /* no trustworthy action: keep the parameters */
        revert = 0;
    } else if (revert) {
        for (int i = 0; i < RF_PARAMS; i++) p[i] = c->record.params[best][i];
    } else {
        out->constraint_violated = apply_action(p, action);
    }
    for (int i = 0; i < RF_JOINTS; i++) c->amplitudes_deg[i] = out->amplitudes_deg[i] = p[i];
    for (int i = 0; i < RF_LAGS; i++) c->lags_deg[i] = out->lags_deg[i] = p[RF_JOINTS + i];
    set_cpg_from_agent(c);
    for (int i = 0; i < RF_OBS_DIM; i++) c->last_obs[i] = out->observation[i] = obs[i];
    c->last_action = revert ? -1 : action;
    out->reward = reward;
    out->terminated = terminated;
    out->greedy_action = action;
    out->reverted = revert;
    out->updates = c->learner.updates;
    if (q_status != RF_OK) c->last_action = -1;
    return q_status;
}
