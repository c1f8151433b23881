/* Random, hostile calls of the exported firmware (robofish_fw.h) under ASan + UBSan
 * (tests/test_firmware.py): commands and measurements drawn from valid values, range
 * edges, NaN, inf and huge numbers; every status checked against what the header
 * promises, a refused call must change no byte, every accepted tick gives finite angles
 * within the servo travel that moved at most the slew limit; Q values, the online update
 * and restoring the output layer get hostile observations and layers too.
 *
 *   firmware_fuzz SEED CALLS     prints "firmware fuzz OK: seed S, N calls, A accepted" */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "robofish_fw.h"

#include "hostile_floats.h"

static int fail(const char *what, long call) {
    printf("firmware fuzz FAILED at call %ld: %s (seed %llu)\n", call, what, (unsigned long long)rng_state);
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 3) return 2;
    rng_state = strtoull(argv[1], NULL, 10) | 1u;
    long calls = strtol(argv[2], NULL, 10), accepted = 0;
    static RfController controller, before;
    RfController *c = &controller, *copy = &before;
    if (rf_init(c, NULL, NULL) != RF_OK) return fail("rf_init", 0);
    static float w[RF_OUTPUT_WEIGHTS], w_saved[RF_OUTPUT_WEIGHTS];
    float b[RF_N_ACTIONS], b_saved[RF_N_ACTIONS];
    uint32_t crc_saved;
    if (rf_get_output_layer(c, w_saved, RF_OUTPUT_WEIGHTS, b_saved, RF_N_ACTIONS, &crc_saved) != RF_OK)
        return fail("rf_get_output_layer", 0);
    for (long k = 0; k < calls; k++) {
        memcpy(copy, c, sizeof *c);
        int kind = (int)(next() % 13), status;
        if (kind < 5) {
            float theta[RF_JOINTS], dtheta[RF_JOINTS];
            status = rf_cpg_tick(c, theta, (next() & 1) ? dtheta : NULL);
            if (status == RF_OK) {
                for (int i = 0; i < RF_JOINTS; i++)
                    if (!isfinite(theta[i]) || fabsf(theta[i]) > RF_JOINT_LIMIT_RAD ||
                        fabsf(theta[i] - copy->theta[i]) > RF_JOINT_STEP_MAX_RAD * 1.0001f)
                        return fail("tick gave a bad angle", k);
            } else if (status != RF_CPG_DIVERGED || memcmp(&copy->cpg, &c->cpg, sizeof c->cpg) != 0) {
                return fail("a failed tick changed the oscillators", k);
            }
        } else if (kind < 8) {
            float a[RF_JOINTS], p[RF_LAGS], o[RF_JOINTS];
            for (int i = 0; i < RF_JOINTS; i++) a[i] = hostile(0.0f, RF_MAX_DEG);
            for (int i = 0; i < RF_LAGS; i++) p[i] = hostile(0.0f, RF_MAX_DEG);
            for (int i = 0; i < RF_JOINTS; i++) o[i] = hostile(-RF_CPG_OFFSET_MAX_RAD, RF_CPG_OFFSET_MAX_RAD);
            float f = hostile(RF_CPG_FREQUENCY_MIN_HZ, 5.0f);
            if (kind < 7) {
                status = rf_cpg_command(c, a, p, f, (next() & 1) ? o : NULL);
            } else {   /* the console link's commands: the agent's parameters, then swim or rest */
                status = rf_set_agent_parameters(c, a, p);
                if (status == RF_OK) status = rf_cpg_swim(c, (int)(next() & 1));
            }
        } else if (kind < 10) {
            RfDecision d;
            status = rf_decide(c, hostile(-0.2f, 0.6f), hostile(0.0f, 0.5f), &d);
            if (status == RF_OK && (d.greedy_action < 0 || d.greedy_action >= RF_N_ACTIONS || !isfinite(d.reward)))
                return fail("a decision out of range", k);
        } else if (kind < 11) {
            float obs[RF_OBS_DIM], next_obs[RF_OBS_DIM], q[RF_N_ACTIONS], loss;
            int32_t learned;
            for (int i = 0; i < RF_OBS_DIM; i++) obs[i] = hostile(rf_obs_low[i], rf_obs_high[i]);
            for (int i = 0; i < RF_OBS_DIM; i++) next_obs[i] = hostile(rf_obs_low[i], rf_obs_high[i]);
            if (kind == 10) {
                status = rf_learn(c, obs, (int32_t)(next() % 17) - 1, hostile(-100.0f, 20.0f), next_obs,
                                  (int)(next() & 1), &learned, &loss);
            } else {
                status = rf_q_values(c, obs, q);
                if (status == RF_BAD_ARGUMENT)
                    for (int a = 0; a < RF_N_ACTIONS; a++)
                        if (!isnan(q[a])) return fail("a refused Q query gave a number", k);
                if (status == RF_NOT_FINITE) status = RF_OK;  /* an overflowing restored layer */
            }
        } else {
            /* restore the saved layer, a damaged copy of it, or one with a stale check value */
            memcpy(w, w_saved, sizeof w);
            memcpy(b, b_saved, sizeof b);
            uint32_t crc = crc_saved;
            switch (next() % 4) {
            case 0: break;
            case 1: w[next() % RF_OUTPUT_WEIGHTS] = hostile(-1.0f, 1.0f); break;
            case 2: b[next() % RF_N_ACTIONS] = hostile(-1.0f, 1.0f); crc ^= 1u << (next() % 32); break;
            default: crc ^= 1u << (next() % 32); break;
            }
            size_t n_w = (next() % 8) ? RF_OUTPUT_WEIGHTS : next() % (2 * RF_OUTPUT_WEIGHTS);
            status = rf_set_output_layer(c, w, n_w, b, RF_N_ACTIONS, crc);
            if (status == RF_BAD_CHECKSUM) {
                if (memcmp(copy, c, sizeof *c) != 0) return fail("a refused layer changed the controller", k);
                status = RF_BAD_ARGUMENT;
            }
        }
        if (status == RF_BAD_ARGUMENT && memcmp(copy, c, sizeof *c) != 0)
            return fail("a refused call changed the controller", k);
        if (status != RF_OK && status != RF_BAD_ARGUMENT && status != RF_CPG_DIVERGED) return fail("unknown status", k);
        accepted += status == RF_OK;
    }
    if (rf_decide(NULL, 0.1f, 0.1f, NULL) != RF_BAD_ARGUMENT || rf_cpg_tick(c, NULL, NULL) != RF_BAD_ARGUMENT ||
        rf_q_values(c, NULL, NULL) != RF_BAD_ARGUMENT ||
        rf_learn(c, NULL, 0, 0.0f, NULL, 0, NULL, NULL) != RF_BAD_ARGUMENT ||
        rf_set_output_layer(c, NULL, RF_OUTPUT_WEIGHTS, b, RF_N_ACTIONS, 0u) != RF_BAD_ARGUMENT ||
        rf_get_output_layer(NULL, w, RF_OUTPUT_WEIGHTS, b, RF_N_ACTIONS, NULL) != RF_BAD_ARGUMENT ||
        rf_set_agent_parameters(c, NULL, b) != RF_BAD_ARGUMENT || rf_cpg_swim(NULL, 1) != RF_BAD_ARGUMENT ||
        rf_output_layer_check(c, NULL) != RF_BAD_ARGUMENT || rf_init_at_rest(NULL, NULL, NULL) != RF_BAD_ARGUMENT)
        return fail("NULL accepted", calls);
    printf("firmware fuzz OK: seed %s, %ld calls, %ld accepted\n", argv[1], calls, accepted);
    return 0;
}
