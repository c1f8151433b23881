/* The console link's simulation build (RF_LINK_SIMULATION) fed a byte stream (stdin), for
 * the sanitizer build of tests/test_pil.py: every reply and telemetry frame on stdout; the
 * robot ticks only on SIM_STEP, and after each byte its joints are checked against the
 * servo's travel and, over the ticks that byte made, its speed (exit 3 on a joint out of them). */
#include <math.h>
#include <stdio.h>

#include "rf_link.h"

int main(void) {
    RfController c;
    RfLink link;
    if (rf_init_at_rest(&c, NULL, NULL) != RF_OK) return 1;
    rf_link_init(&link);
    uint8_t out[RF_LINK_MAX_WIRE];
    float prev[RF_JOINTS];
    for (int i = 0; i < RF_JOINTS; i++) prev[i] = c.theta[i];
    uint32_t ticks = 0;
    int ch;
    while ((ch = getchar()) != EOF) {
        size_t n = rf_link_receive(&link, &c, (uint8_t)ch, out, sizeof out);
        if (n) fwrite(out, 1, n, stdout);
        if (link.ticks < ticks) ticks = 0;   /* a SIM_RESET: the N-CPG and the count start afresh */
        float most = (float)(link.ticks - ticks) * RF_JOINT_STEP_MAX_RAD * 1.0001f;
        for (int i = 0; i < RF_JOINTS; i++) {
            if (!(fabsf(c.theta[i]) <= RF_JOINT_LIMIT_RAD) || (link.ticks != ticks && !(fabsf(c.theta[i] - prev[i]) <= most))) {
                fprintf(stderr, "tick %u: joint %d at %.9g rad from %.9g\n", (unsigned)link.ticks, i, (double)c.theta[i],
                        (double)prev[i]);
                return 3;
            }
            prev[i] = c.theta[i];
        }
        ticks = link.ticks;
    }
    fprintf(stderr, "%u ticks: %u frames ok, %u refused\n", (unsigned)link.ticks, (unsigned)link.frames_ok,
            (unsigned)link.frames_refused);
    return 0;
}
