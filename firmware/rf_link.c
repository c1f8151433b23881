/* RoboFish console link: framing (COBS, CRC-32), the parser and the dispatch onto the
 * controller (rf_link.h, docs/console_link.md). */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "rf_link.h"

#define UNKNOWN_TYPE 0xffu
#define UNKNOWN_SEQ 0xffffu
#define DEFAULT_TELEMETRY_EVERY 20u

/* what the frame layouts assume of the exported network (C99 has no static_assert) */
typedef char rf_link_decision_fits[(RF_LINK_DECISION_PAYLOAD <= RF_LINK_MAX_PAYLOAD) ? 1 : -1];
typedef char rf_link_offsets_fit[(RF_LINK_LAYER_VALUES <= 0xffffu) ? 1 : -1];
typedef char rf_link_actions_fit[(RF_N_ACTIONS <= 255) ? 1 : -1];

/* ---------------------------------------------------------------- little-endian fields */

static void put_u16(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)(v & 0xffu);
    p[1] = (uint8_t)((v >> 8) & 0xffu);
}

static void put_u32(uint8_t *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)((v >> (8 * i)) & 0xffu);
}

static void put_f32(uint8_t *p, float f) {
    union { float f; uint32_t u; } v;   /* C99 TC3 6.5.2.3: the float's bits */
    v.f = f;
    put_u32(p, v.u);
}

static uint32_t get_u16(const uint8_t *p) { return (uint32_t)p[0] | ((uint32_t)p[1] << 8); }

static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static float get_f32(const uint8_t *p) {
    union { float f; uint32_t u; } v;
    v.u = get_u32(p);
    return v.f;
}

/* ---------------------------------------------------------------- COBS */

/* COBS written a byte at a time (no copy of the frame: the servo interrupt's stack stays
 * small); the same bytes as the reference encoder, a full block at the very end included. */
typedef struct {
    uint8_t *out;
    size_t cap, w, code_at;
    uint8_t code;
    int pending;   /* a full block (code 0xff) was closed: the next byte opens a new one */
    int ok;
} CobsWriter;

static void cobs_start(CobsWriter *c, uint8_t *out, size_t cap) {
    c->out = out;
    c->cap = cap;
    c->code_at = 0;
    c->w = 1;
    c->code = 1;
    c->pending = 0;
    c->ok = cap >= 1;
}

static void cobs_put(CobsWriter *c, uint8_t b) {
    if (!c->ok) return;
    if (c->pending) {
        if (c->w >= c->cap) { c->ok = 0; return; }
        c->code_at = c->w++;
        c->code = 1;
        c->pending = 0;
    }
    if (c->w >= c->cap) { c->ok = 0; return; }
    if (b == 0) {
        c->out[c->code_at] = c->code;
        c->code_at = c->w++;
        c->code = 1;
    } else {
        c->out[c->w++] = b;
        if (++c->code == 0xff) {
            c->out[c->code_at] = 0xff;
            c->pending = 1;
        }
    }
}

static void cobs_put_all(CobsWriter *c, const uint8_t *p, size_t n) {
    for (size_t i = 0; i < n; i++) cobs_put(c, p[i]);
}

/* The encoded length, 0 if it did not fit. */
static size_t cobs_end(CobsWriter *c) {
    if (!c->ok) return 0;
    if (!c->pending) c->out[c->code_at] = c->code;
    return c->w;
}

/* The frame COBS-encoded in in[0..n-1] into out (cap bytes): its length, -1 when the
 * bytes are no COBS (a code running past the end), -2 when it does not fit. */
static long cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap) {
    size_t r = 0, w = 0;
    while (r < n) {
        uint8_t code = in[r++];
        if (code == 0 || r + (size_t)code - 1 > n) return -1;
        for (uint8_t k = 1; k < code; k++) {
            if (w >= cap) return -2;
            out[w++] = in[r++];
        }
        if (code != 0xff && r < n) {
            if (w >= cap) return -2;
            out[w++] = 0;
        }
    }
    return (long)w;
}

/* ---------------------------------------------------------------- frames out */

size_t rf_link_write_frame(uint8_t type, uint16_t seq, const uint8_t *payload, size_t n, uint8_t *out, size_t cap) {
    uint8_t header[RF_LINK_HEADER], crc[RF_LINK_CRC];
    if (out == NULL || n > RF_LINK_MAX_PAYLOAD || (n > 0 && payload == NULL) || cap < 3) return 0;
    header[0] = (uint8_t)RF_LINK_VERSION;
    header[1] = type;
    put_u16(header + 2, seq);
    put_u16(header + 4, (uint32_t)n);
    put_u32(crc, rf_crc32(rf_crc32(0u, header, RF_LINK_HEADER), payload, n));
    CobsWriter w;
    cobs_start(&w, out + 1, cap - 2);
    cobs_put_all(&w, header, RF_LINK_HEADER);
    cobs_put_all(&w, payload, n);
    cobs_put_all(&w, crc, RF_LINK_CRC);
    size_t len = cobs_end(&w);
    if (len == 0) return 0;
    out[0] = 0;
    out[1 + len] = 0;
    return len + 2;
}

static size_t status_frame(RfLink *l, RfLinkCode code, uint32_t type, uint32_t seq, uint32_t detail,
                           uint8_t *out, size_t cap) {
    uint8_t *p = l->payload;
    p[0] = (uint8_t)code;
    p[1] = (uint8_t)type;
    put_u16(p + 2, seq);
    put_u16(p + 4, detail);
    if (code == RF_LINK_OK) l->frames_ok++;
    else l->frames_refused++;
    return rf_link_write_frame(RF_TLM_STATUS, (uint16_t)seq, p, 6, out, cap);
}

/* ---------------------------------------------------------------- commands */

typedef struct {
    uint32_t type, seq, n;
    const uint8_t *payload;
} Frame;

static size_t reply(RfLink *l, const Frame *f, RfLinkCode code, uint32_t detail, uint8_t *out, size_t cap) {
    return status_frame(l, code, f->type, f->seq, detail, out, cap);
}

static size_t info(RfLink *l, RfController *c, const Frame *f, uint8_t *out, size_t cap) {
    uint8_t *p = l->payload;
    float a[RF_JOINTS], lag[RF_LAGS];
    rf_agent_parameters(c, a, lag);
    p[0] = (uint8_t)RF_LINK_VERSION;
    p[1] = (uint8_t)(l->swimming ? 1 : 0);
    put_u16(p + 2, RF_N_ACTIONS);
    put_u16(p + 4, RF_FEATURES);
    put_u16(p + 6, (uint32_t)l->telemetry_every);
    put_u32(p + 8, RF_NETWORK_ID);
    put_f32(p + 12, RF_JOINT_LIMIT_RAD);
    put_f32(p + 16, RF_JOINT_SPEED_LIMIT_RAD_S);
    put_f32(p + 20, RF_SERVO_PERIOD_S);
    put_f32(p + 24, c->command_ready ? c->next_settings.frequency : c->cpg_settings.frequency);
    for (int i = 0; i < RF_JOINTS; i++) put_f32(p + 28 + 4 * i, a[i]);
    for (int i = 0; i < RF_LAGS; i++) put_f32(p + 44 + 4 * i, lag[i]);
    put_u32(p + 56, l->ticks);
    put_u32(p + 60, l->decisions);
    l->frames_ok++;
    return rf_link_write_frame(RF_TLM_INFO, (uint16_t)f->seq, p, RF_LINK_INFO_PAYLOAD, out, cap);
}

static size_t set_cpg(RfLink *l, RfController *c, const Frame *f, uint8_t *out, size_t cap) {
    if (f->n != 4u * RF_PARAMS) return reply(l, f, RF_LINK_BAD_LENGTH, 4u * RF_PARAMS, out, cap);
    float p[RF_PARAMS];
    for (int i = 0; i < RF_PARAMS; i++) {
        p[i] = get_f32(f->payload + 4 * i);
        if (!(isfinite(p[i]) && p[i] >= 0.0f && p[i] <= RF_MAX_DEG))
            return reply(l, f, RF_LINK_OUT_OF_RANGE, (uint32_t)i, out, cap);
    }
    for (int i = 0; i + 1 < RF_JOINTS; i++)   /* the prior knowledge: amplitudes non-decreasing */
        if (!(p[i + 1] >= p[i])) return reply(l, f, RF_LINK_OUT_OF_RANGE, (uint32_t)(i + 1), out, cap);
    if (rf_set_agent_parameters(c, p, p + RF_JOINTS) != RF_OK)
        return reply(l, f, RF_LINK_OUT_OF_RANGE, RF_PARAMS, out, cap);
    if (l->swimming) (void)rf_cpg_swim(c, 1);
    return reply(l, f, RF_LINK_OK, 0, out, cap);
}

static size_t load_begin(RfLink *l, const Frame *f, uint8_t *out, size_t cap) {
    if (f->n != 4) return reply(l, f, RF_LINK_BAD_LENGTH, 4, out, cap);
    uint32_t n_w = get_u16(f->payload), n_b = get_u16(f->payload + 2);
    if (n_w != (uint32_t)RF_OUTPUT_WEIGHTS) return reply(l, f, RF_LINK_BAD_SHAPE, RF_OUTPUT_WEIGHTS, out, cap);
    if (n_b != (uint32_t)RF_N_ACTIONS) return reply(l, f, RF_LINK_BAD_SHAPE, RF_N_ACTIONS, out, cap);
    l->loading = 1;
    l->staged_count = 0;
    return reply(l, f, RF_LINK_OK, 0, out, cap);
}

static size_t load_chunk(RfLink *l, const Frame *f, uint8_t *out, size_t cap) {
    if (f->n < 6 || (f->n - 2) % 4 != 0 || (f->n - 2) / 4 > RF_LINK_MAX_VALUES)
        return reply(l, f, RF_LINK_BAD_LENGTH, 2 + 4 * RF_LINK_MAX_VALUES, out, cap);
    if (!l->loading) return reply(l, f, RF_LINK_NOT_READY, 0, out, cap);
    uint32_t offset = get_u16(f->payload), k = (f->n - 2) / 4;
    if (offset + k > RF_LINK_LAYER_VALUES) return reply(l, f, RF_LINK_BAD_SHAPE, RF_LINK_LAYER_VALUES, out, cap);
    if (offset != l->staged_count) return reply(l, f, RF_LINK_NOT_READY, l->staged_count, out, cap);
    for (uint32_t i = 0; i < k; i++)
        if (!isfinite(get_f32(f->payload + 2 + 4 * i))) return reply(l, f, RF_LINK_OUT_OF_RANGE, offset + i, out, cap);
    for (uint32_t i = 0; i < k; i++) l->staged[offset + i] = get_f32(f->payload + 2 + 4 * i);
    l->staged_count = offset + k;
    return reply(l, f, RF_LINK_OK, 0, out, cap);
}

static size_t load_commit(RfLink *l, RfController *c, const Frame *f, uint8_t *out, size_t cap) {
    if (f->n != 4) return reply(l, f, RF_LINK_BAD_LENGTH, 4, out, cap);
    if (!l->loading || l->staged_count != RF_LINK_LAYER_VALUES)
        return reply(l, f, RF_LINK_NOT_READY, l->loading ? l->staged_count : 0, out, cap);
    RfStatus s = rf_set_output_layer(c, l->staged, RF_OUTPUT_WEIGHTS, l->staged + RF_OUTPUT_WEIGHTS, RF_N_ACTIONS,
                                     get_u32(f->payload));
    if (s == RF_BAD_CHECKSUM) return reply(l, f, RF_LINK_BAD_CHECK_VALUE, 0, out, cap);
    if (s != RF_OK) return reply(l, f, RF_LINK_OUT_OF_RANGE, 0, out, cap);
    l->loading = 0;
    l->staged_count = 0;
    return reply(l, f, RF_LINK_OK, 0, out, cap);
}

static size_t read_layer(RfLink *l, RfController *c, const Frame *f, uint8_t *out, size_t cap) {
    if (f->n != 4) return reply(l, f, RF_LINK_BAD_LENGTH, 4, out, cap);
    uint32_t offset = get_u16(f->payload), k = get_u16(f->payload + 2);
    if (k < 1 || k > RF_LINK_MAX_VALUES) return reply(l, f, RF_LINK_OUT_OF_RANGE, 1, out, cap);
    if (offset >= RF_LINK_LAYER_VALUES) return reply(l, f, RF_LINK_OUT_OF_RANGE, 0, out, cap);
    if (offset + k > RF_LINK_LAYER_VALUES) k = RF_LINK_LAYER_VALUES - offset;   /* the last chunk is short */
    uint32_t check = 0;
    (void)rf_output_layer_check(c, &check);
    uint8_t *p = l->payload;
    put_u16(p, offset);
    put_u16(p + 2, RF_LINK_LAYER_VALUES);
    put_u32(p + 4, check);
    const float *w = &c->learner.w[0][0];   /* RF_N_ACTIONS x RF_FEATURES, row-major */
    for (uint32_t i = 0; i < k; i++) {
        uint32_t j = offset + i;
        put_f32(p + 8 + 4 * i, j < (uint32_t)RF_OUTPUT_WEIGHTS ? w[j] : c->learner.b[j - RF_OUTPUT_WEIGHTS]);
    }
    l->frames_ok++;
    return rf_link_write_frame(RF_TLM_LAYER_DATA, (uint16_t)f->seq, p, 8 + 4 * k, out, cap);
}

#if RF_LINK_SIMULATION
/* ---------------------------------------------------------------- simulation mode */

static double get_f64(const uint8_t *p) {
    union { double d; uint64_t u; } v;
    v.u = (uint64_t)get_u32(p) | ((uint64_t)get_u32(p + 4) << 32);
    return v.d;
}

/* The SIM_JOINTS reply to f: the counters, theta and dtheta as given, the N-CPG's ddtheta. */
static size_t sim_joints(RfLink *l, RfController *c, const Frame *f, const float *theta, const float *dtheta,
                         uint8_t *out, size_t cap) {
    NcpgOutputs o;
    ncpg_outputs(&c->cpg, &c->cpg_settings, &c->cpg_params, &o);
    uint8_t *p = l->payload;
    put_u32(p, l->ticks);
    put_u32(p + 4, l->decisions);
    put_u32(p + 8, (uint32_t)c->learner.updates);
    for (int i = 0; i < RF_JOINTS; i++) {
        put_f32(p + 12 + 4 * i, theta[i]);
        put_f32(p + 28 + 4 * i, dtheta[i]);
        put_f32(p + 44 + 4 * i, o.ddtheta[i]);
    }
    l->frames_ok++;
    return rf_link_write_frame(RF_TLM_SIM_JOINTS, (uint16_t)f->seq, p, RF_LINK_SIM_JOINTS_PAYLOAD, out, cap);
}

/* SIM_RESET: the controller as Controller.fmu starts it (rf_fmu.c, start_controller): the
 * N-CPG started at the payload's parameters (none: the agent's start) and, if those are not
 * the agent's start, commanded to it; swimming; the measurement and the counters afresh.
 * The reply is SIM_JOINTS with the command at tick 0 (what drives a plant that steps
 * before its controller, as the servo system's pike does, across its first step). */
static size_t sim_reset(RfLink *l, RfController *c, const Frame *f, uint8_t *out, size_t cap) {
    float p[RF_PARAMS];
    if (f->n == 0) {
        for (int i = 0; i < RF_JOINTS; i++) p[i] = rf_start_amplitudes_deg[i];
        for (int i = 0; i < RF_LAGS; i++) p[RF_JOINTS + i] = rf_start_lags_deg[i];
    } else if (f->n == RF_LINK_SIM_RESET_PAYLOAD) {
        for (int i = 0; i < RF_PARAMS; i++) p[i] = get_f32(f->payload + 4 * i);
    } else {
        return reply(l, f, RF_LINK_BAD_LENGTH, RF_LINK_SIM_RESET_PAYLOAD, out, cap);
    }
    for (int i = 0; i < RF_PARAMS; i++)
        if (!(isfinite(p[i]) && p[i] >= 0.0f && p[i] <= RF_MAX_DEG))
            return reply(l, f, RF_LINK_OUT_OF_RANGE, (uint32_t)i, out, cap);
    for (int i = 0; i + 1 < RF_JOINTS; i++)
        if (!(p[i + 1] >= p[i])) return reply(l, f, RF_LINK_OUT_OF_RANGE, (uint32_t)(i + 1), out, cap);
    if (rf_init(c, p, p + RF_JOINTS) != RF_OK) return reply(l, f, RF_LINK_OUT_OF_RANGE, RF_PARAMS, out, cap);
    int same = 1;
    for (int i = 0; i < RF_JOINTS; i++) same &= p[i] == rf_start_amplitudes_deg[i];
    for (int i = 0; i < RF_LAGS; i++) same &= p[RF_JOINTS + i] == rf_start_lags_deg[i];
    if (!same) {
        (void)rf_set_agent_parameters(c, rf_start_amplitudes_deg, rf_start_lags_deg);
        (void)rf_cpg_swim(c, 1);
    }
    RfSim fresh = {0.0, 0.0, 0.0, 1, 0, 0, 0, 0, 0};
    l->sim = fresh;
    l->swimming = 1;
    l->ticks = l->decisions = 0;
    l->loading = 0;
    l->staged_count = 0;
    NcpgOutputs o;   /* the command at tick 0, as Controller.fmu's outputs after its initialisation */
    ncpg_outputs(&c->cpg, &c->cpg_settings, &c->cpg_params, &o);
    return sim_joints(l, c, f, c->theta, o.dtheta, out, cap);
}

/* SIM_STEP: one communication step of Controller.fmu's fmi2DoStep (input_timing 0): the
 * sample of u, v (the plant at the step's start; none at the first step), the decision of
 * the period that ended (its DECISION frame first in out), then the step's ticks, and the
 * SIM_JOINTS reply.  Refused (a STATUS, nothing changed, no tick): without a SIM_RESET, a
 * payload of another length, u or v not finite or beyond RF_MAX_SPEED_M_S (detail 0, 1),
 * ticks outside 1..RF_LINK_SIM_MAX_TICKS or not the first step's (2), a period rf_decide
 * refuses (3). */
static size_t sim_step(RfLink *l, RfController *c, const Frame *f, uint8_t *out, size_t cap) {
    RfSim *s = &l->sim;
    if (f->n != RF_LINK_SIM_STEP_PAYLOAD) return reply(l, f, RF_LINK_BAD_LENGTH, RF_LINK_SIM_STEP_PAYLOAD, out, cap);
    if (!s->ready) return reply(l, f, RF_LINK_NOT_READY, 0, out, cap);
    double u = get_f64(f->payload), v = get_f64(f->payload + 8);
    uint32_t k = get_u16(f->payload + 16);
    if (!(isfinite(u) && fabs(u) <= (double)RF_MAX_SPEED_M_S)) return reply(l, f, RF_LINK_OUT_OF_RANGE, 0, out, cap);
    if (!(isfinite(v) && fabs(v) <= (double)RF_MAX_SPEED_M_S)) return reply(l, f, RF_LINK_OUT_OF_RANGE, 1, out, cap);
    if (k < 1 || k > RF_LINK_SIM_MAX_TICKS || (s->ticks_per_step != 0 && k != (uint32_t)s->ticks_per_step))
        return reply(l, f, RF_LINK_OUT_OF_RANGE, 2, out, cap);
    RfSim before = *s;
    if (s->ticks_per_step == 0) {   /* the period in steps, as rf_fmu.c counts it */
        double h = (double)k * ((double)RF_SERVO_PERIOD_S + (double)RF_SERVO_PERIOD_LO_S);
        double n = floor(1.0 / (double)c->cpg_settings.frequency / h + 0.5);
        s->ticks_per_step = (int32_t)k;
        s->period_steps = n < 1.0 ? 1 : n > 1e9 ? 1000000000 : (int32_t)n;
    }
    size_t used = 0;
    if (s->steps > 0) {
        if (s->samples == 0) s->sum_u = 0.0, s->v_min = s->v_max = v;
        s->sum_u += u;
        if (v < s->v_min) s->v_min = v;
        if (v > s->v_max) s->v_max = v;
        s->samples++;
        if (s->samples >= s->period_steps) {
            s->periods++;
            float mean_u = (float)(s->sum_u / (double)s->samples), v_range = (float)(s->v_max - s->v_min);
            s->samples = 0;
            if (s->periods >= RF_FIRST_DECISION && (s->periods - RF_FIRST_DECISION) % RF_EVERY == 0) {
                RfStatus st;
                used = rf_link_decide(l, c, mean_u, v_range, NULL, &st, out, cap);
                if (st == RF_BAD_ARGUMENT) {
                    *s = before;
                    return reply(l, f, RF_LINK_OUT_OF_RANGE, 3, out, cap);
                }
            }
        }
    }
    float theta[RF_JOINTS], dtheta[RF_JOINTS];
    for (uint32_t i = 0; i < k; i++) {
        if (rf_cpg_tick(c, theta, dtheta) != RF_OK) {   /* the N-CPG diverged: a SIM_RESET is needed */
            s->ready = 0;
            return used + reply(l, f, RF_LINK_NOT_READY, 1, out + used, cap - used);
        }
        l->ticks++;
    }
    s->steps++;
    return used + sim_joints(l, c, f, theta, dtheta, out + used, cap - used);
}
#endif

static size_t dispatch(RfLink *l, RfController *c, const Frame *f, uint8_t *out, size_t cap) {
    switch (f->type) {
    case RF_CMD_PING:
        return f->n == 0 ? info(l, c, f, out, cap) : reply(l, f, RF_LINK_BAD_LENGTH, 0, out, cap);
    case RF_CMD_START:
    case RF_CMD_STOP: {
        if (f->n != 0) return reply(l, f, RF_LINK_BAD_LENGTH, 0, out, cap);
        int on = f->type == RF_CMD_START;
        (void)rf_cpg_swim(c, on);
        l->swimming = on;
        return reply(l, f, RF_LINK_OK, 0, out, cap);
    }
    case RF_CMD_SET_CPG:
        return set_cpg(l, c, f, out, cap);
    case RF_CMD_LOAD_BEGIN:
        return load_begin(l, f, out, cap);
    case RF_CMD_LOAD_CHUNK:
        return load_chunk(l, f, out, cap);
    case RF_CMD_LOAD_COMMIT:
        return load_commit(l, c, f, out, cap);
    case RF_CMD_READ_LAYER:
        return read_layer(l, c, f, out, cap);
    case RF_CMD_SET_TELEMETRY: {
        if (f->n != 2) return reply(l, f, RF_LINK_BAD_LENGTH, 2, out, cap);
        uint32_t every = get_u16(f->payload);
        if (every > RF_LINK_MAX_TELEMETRY_EVERY) return reply(l, f, RF_LINK_OUT_OF_RANGE, 0, out, cap);
        l->telemetry_every = every;
        return reply(l, f, RF_LINK_OK, 0, out, cap);
    }
#if RF_LINK_SIMULATION
    case RF_CMD_SIM_RESET:
        return sim_reset(l, c, f, out, cap);
    case RF_CMD_SIM_STEP:
        return sim_step(l, c, f, out, cap);
#endif
    default:
        return reply(l, f, RF_LINK_UNKNOWN_COMMAND, 0, out, cap);
    }
}

/* The frame in l->rx: decoded, checked, dispatched; the reply's length. */
static size_t frame_received(RfLink *l, RfController *c, uint8_t *out, size_t cap) {
    long n = cobs_decode(l->rx, l->rx_len, l->frame, sizeof l->frame);
    if (n == -2) return status_frame(l, RF_LINK_BAD_LENGTH, UNKNOWN_TYPE, UNKNOWN_SEQ, 0, out, cap);
    if (n < 0) return status_frame(l, RF_LINK_BAD_CRC, UNKNOWN_TYPE, UNKNOWN_SEQ, 0, out, cap);
    size_t len = (size_t)n;
    if (len < RF_LINK_HEADER + RF_LINK_CRC)
        return status_frame(l, RF_LINK_BAD_LENGTH, UNKNOWN_TYPE, UNKNOWN_SEQ, 0, out, cap);
    const uint8_t *fr = l->frame;
    if (rf_crc32(0u, fr, len - RF_LINK_CRC) != get_u32(fr + len - RF_LINK_CRC))
        return status_frame(l, RF_LINK_BAD_CRC, UNKNOWN_TYPE, UNKNOWN_SEQ, 0, out, cap);
    Frame f = {fr[1], get_u16(fr + 2), get_u16(fr + 4), fr + RF_LINK_HEADER};
    if (fr[0] != RF_LINK_VERSION) return reply(l, &f, RF_LINK_WRONG_VERSION, RF_LINK_VERSION, out, cap);
    if (f.n != len - RF_LINK_HEADER - RF_LINK_CRC)
        return reply(l, &f, RF_LINK_BAD_LENGTH, (uint32_t)(len - RF_LINK_HEADER - RF_LINK_CRC), out, cap);
    return dispatch(l, c, &f, out, cap);
}

/* ---------------------------------------------------------------- the link */

size_t rf_link_size(void) { return sizeof(RfLink); }

void rf_link_init(RfLink *l) {
    if (l == NULL) return;
    l->rx_len = 0;
    l->rx_overflow = 0;
    l->swimming = 0;
    l->telemetry_every = DEFAULT_TELEMETRY_EVERY;
    l->ticks = l->decisions = 0;
    l->joints_seq = l->decision_seq = 0;
    l->loading = 0;
    l->staged_count = 0;
    l->frames_ok = l->frames_refused = 0;
#if RF_LINK_SIMULATION
    RfSim none = {0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0};
    l->sim = none;
#endif
}

size_t rf_link_receive(RfLink *l, RfController *c, uint8_t byte, uint8_t *out, size_t cap) {
    if (l == NULL || c == NULL || out == NULL || cap < RF_LINK_MAX_WIRE) return 0;
    if (byte != 0) {
        if (l->rx_len < RF_LINK_MAX_ENCODED) l->rx[l->rx_len++] = byte;
        else l->rx_overflow = 1;
        return 0;
    }
    size_t n = 0;
    if (l->rx_overflow) n = status_frame(l, RF_LINK_BAD_LENGTH, UNKNOWN_TYPE, UNKNOWN_SEQ, 0, out, cap);
    else if (l->rx_len > 0) n = frame_received(l, c, out, cap);   /* 0x00 0x00: no frame between */
    l->rx_len = 0;
    l->rx_overflow = 0;
    return n;
}

size_t rf_link_tick(RfLink *l, RfController *c, float theta[RF_JOINTS], float dtheta[RF_JOINTS],
                    RfStatus *status, uint8_t *out, size_t cap) {
    float rate[RF_JOINTS];
    RfStatus s = (l == NULL) ? RF_BAD_ARGUMENT : rf_cpg_tick(c, theta, rate);
    if (status) *status = s;
    if (s != RF_OK) return 0;
    if (dtheta)
        for (int i = 0; i < RF_JOINTS; i++) dtheta[i] = rate[i];
    l->ticks++;
    if (l->telemetry_every == 0 || l->ticks % l->telemetry_every != 0 || out == NULL || cap < RF_LINK_MAX_WIRE) return 0;
    uint8_t *p = l->joints_payload;
    put_u32(p, l->ticks);
    for (int i = 0; i < RF_JOINTS; i++) {
        put_f32(p + 4 + 4 * i, theta[i]);
        put_f32(p + 20 + 4 * i, rate[i]);
    }
    p[36] = (uint8_t)(rf_joint_limits(c, NULL) & 0xffu);
    p[37] = (uint8_t)(l->swimming ? 1 : 0);
    return rf_link_write_frame(RF_TLM_JOINTS, l->joints_seq++, p, RF_LINK_JOINTS_PAYLOAD, out, cap);
}

size_t rf_link_decide(RfLink *l, RfController *c, float mean_u, float v_range, RfDecision *d,
                      RfStatus *status, uint8_t *out, size_t cap) {
    if (l == NULL || c == NULL) {
        if (status) *status = RF_BAD_ARGUMENT;
        return 0;
    }
    if (status) *status = RF_OK;
    if (!l->swimming) return 0;
    RfDecision local;
    RfDecision *dd = d ? d : &local;
    RfStatus s = rf_decide(c, mean_u, v_range, dd);
    if (status) *status = s;
    if (s != RF_OK && s != RF_NOT_FINITE) return 0;
    l->decisions++;
    if (out == NULL || cap < RF_LINK_MAX_WIRE) return 0;
    uint8_t *p = l->payload;
    put_u32(p, l->ticks);
    put_u32(p + 4, l->decisions);
    put_f32(p + 8, mean_u);
    put_f32(p + 12, v_range);
    put_f32(p + 16, dd->reward);
    put_f32(p + 20, dd->loss);
    put_u32(p + 24, (uint32_t)dd->updates);
    p[28] = (uint8_t)dd->greedy_action;
    p[29] = (uint8_t)((dd->reverted ? RF_DECISION_REVERTED : 0u) | (dd->constraint_violated ? RF_DECISION_CONSTRAINT : 0u) |
                      (dd->terminated ? RF_DECISION_TERMINATED : 0u) | (dd->learned ? RF_DECISION_LEARNED : 0u) |
                      (s == RF_NOT_FINITE ? RF_DECISION_NOT_FINITE : 0u));
    for (int i = 0; i < RF_JOINTS; i++) put_f32(p + 30 + 4 * i, dd->amplitudes_deg[i]);
    for (int i = 0; i < RF_LAGS; i++) put_f32(p + 46 + 4 * i, dd->lags_deg[i]);
    for (int a = 0; a < RF_N_ACTIONS; a++) put_f32(p + 58 + 4 * a, dd->q[a]);
    return rf_link_write_frame(RF_TLM_DECISION, l->decision_seq++, p, RF_LINK_DECISION_PAYLOAD, out, cap);
}
