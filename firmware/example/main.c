/* Example program of the exported library (`robofish export-firmware`, docs/firmware.md):
 * runs the equivalence vectors of rf_vectors.h -- observations, and the Q values torch gave
 * for them when the agent was exported -- through rf_q_values, and prints PASS or FAIL with
 * the count.  A vector passes when every Q value is within RF_VECTOR_TOL_ABS +
 * RF_VECTOR_TOL_REL |Q| of torch's and the greedy action is torch's.  Exit status 0 only
 * when all pass.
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

static int vector_passes(const float q[RF_N_ACTIONS], const float ref[RF_N_ACTIONS]) {
    int greedy = 0, ref_greedy = 0;
    for (int a = 0; a < RF_N_ACTIONS; a++) {
        if (!(fabsf(q[a] - ref[a]) <= RF_VECTOR_TOL_ABS + RF_VECTOR_TOL_REL * fabsf(ref[a]))) return 0;
        if (q[a] > q[greedy]) greedy = a;
        if (ref[a] > ref[ref_greedy]) ref_greedy = a;
    }
    return greedy == ref_greedy;
}

int main(void) {
    uint32_t passed = 0;
    int32_t first_failure = -1;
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
    put(passed == (uint32_t)RF_N_VECTORS ? "PASS: " : "FAIL: ");
    put_count(passed);
    put("/");
    put_count((uint32_t)RF_N_VECTORS);
    put(" equivalence vectors (Q values and greedy action as torch's)");
    if (first_failure >= 0) {
        put("; first failing: vector ");
        put_count((uint32_t)first_failure);
    }
    put("\n");
    return passed == (uint32_t)RF_N_VECTORS ? 0 : 1;
}
