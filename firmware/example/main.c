/* Example program of the exported library (`robofish export-firmware`, docs/firmware.md):
 * runs the equivalence vectors of rf_vectors.h and prints PASS or FAIL with the counts; exit
 * status 0 only when all pass.
 *
 * - Q values: observations, and the Q values torch gave for them when the agent was
 *   exported, through rf_q_values.  A vector passes when every Q value is within
 *   RF_VECTOR_TOL_ABS + RF_VECTOR_TOL_REL |Q| of torch's and the greedy action is torch's.
 * - The online update: transitions through rf_learn, then the output layer
 *   (rf_get_output_layer) against the one agents/online.py's learner ended with, each
 *   weight and bias within the same tolerance.
 *
 *   make run-host    the host's C compiler (stdout)
 *   make run-qemu    the Cortex-M4F under QEMU's mps2-an386 (cortex_m/: start-up, linker
 *                    script and semihosting I/O, the harness of the project's own tests) */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "robofish_fw.h"
#include "rf_vectors.h"

#ifdef RF_SEMIHOSTING
#include "semihost.h"
static void put(const char *s) {
    static int fd = -1;
    size_t n = 0;
    if (fd < 0) fd = semihost_open_stdout();
    while (s[n]) n++;
    semihost_write(fd, s, n);
}
#else
#include <stdio.h>
static void put(const char *s) { fputs(s, stdout); }
#endif

static void put_count(uint32_t v) {
    char s[11];
    int i = 10;
    s[i] = 0;
    do {
        s[--i] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u && i > 0);
    put(s + i);
}

/* The controller: 36 kB, too large for a small stack; the library itself keeps no state. */
static RfController controller;

static int close_to(float x, float ref) {
    return fabsf(x - ref) <= RF_VECTOR_TOL_ABS + RF_VECTOR_TOL_REL * fabsf(ref);  /* false for NaN */
}

static int vector_passes(const float q[RF_N_ACTIONS], const float ref[RF_N_ACTIONS]) {
    int greedy = 0, ref_greedy = 0;
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        if (!close_to(q[a], ref[a])) return 0;
        if (q[a] > q[greedy]) greedy = a;
        if (ref[a] > ref[ref_greedy]) ref_greedy = a;
    }
    return greedy == ref_greedy;
}

/* The output layer after the transitions: how many of its values are as agents/online.py's
 * (0 when a call failed); *first: the index of the first that is not (weights, then biases). */
static uint32_t online_update_matches(int32_t *first) {
    static float w[RF_OUTPUT_WEIGHTS];
    float b[RF_N_ACTIONS];
    uint32_t matched = 0;
    *first = -1;
    if (rf_init(&controller, NULL, NULL) != RF_OK) return 0;
    for (int32_t n = 0; n < RF_N_TRANSITIONS; n++) {
        const RfVectorTransition *t = &rf_vector_transitions[n];
        if (rf_learn(&controller, t->obs, t->action, t->reward, t->next_obs, t->terminated, NULL, NULL) != RF_OK)
            return 0;
    }
    if (rf_get_output_layer(&controller, w, RF_OUTPUT_WEIGHTS, b, RF_N_ACTIONS, NULL) != RF_OK) return 0;
    for (int32_t i = 0; i < RF_OUTPUT_WEIGHTS + RF_N_ACTIONS; i++) {
        int ok = i < RF_OUTPUT_WEIGHTS ? close_to(w[i], rf_vector_head_w[i])
                                       : close_to(b[i - RF_OUTPUT_WEIGHTS], rf_vector_head_b[i - RF_OUTPUT_WEIGHTS]);
        if (ok) {
            matched++;
        } else if (*first < 0) {
            *first = i;
        }
    }
    return matched;
}

int main(void) {
    const uint32_t n_layer = (uint32_t)(RF_OUTPUT_WEIGHTS + RF_N_ACTIONS);
    uint32_t passed = 0, matched;
    int32_t first_failure = -1, first_value;
    if (rf_init(&controller, NULL, NULL) != RF_OK) {
        put("FAIL: rf_init refused the exported agent's settings\n");
        return 1;
    }
    for (int32_t n = 0; n < RF_N_VECTORS; n++) {
        float q[RF_N_ACTIONS];
        if (rf_q_values(&controller, rf_vector_obs[n], q) == RF_OK && vector_passes(q, rf_vector_q[n])) {
            passed++;
        } else if (first_failure < 0) {
            first_failure = n;
        }
    }
    matched = online_update_matches(&first_value);
    int all = passed == (uint32_t)RF_N_VECTORS && matched == n_layer;
    put(all ? "PASS: " : "FAIL: ");
    put_count(passed);
    put("/");
    put_count((uint32_t)RF_N_VECTORS);
    put(" Q-value vectors as torch's; ");
    put_count(matched);
    put("/");
    put_count(n_layer);
    put(" output-layer values as agents/online.py's after ");
    put_count((uint32_t)RF_N_TRANSITIONS);
    put(" transitions");
    if (first_failure >= 0) {
        put("; first failing vector ");
        put_count((uint32_t)first_failure);
    }
    if (first_value >= 0) {
        put("; first failing output-layer value ");
        put_count((uint32_t)first_value);
    }
    put("\n");
    return all ? 0 : 1;
}
