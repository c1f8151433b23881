/* The console link's parser and dispatch fed a byte stream (stdin), for the sanitizer
 * build of tests/test_console_link.py: every reply and telemetry frame on stdout; one
 * servo tick every 8 bytes, each checked against the servo's travel and speed (exit 3
 * on a joint out of them). */
#include <math.h>
#include <stdio.h>

#include "rf_link.h"

int main(void) {
    RfController c;
    RfLink link;
    if (rf_init_at_rest(&c, NULL, NULL) != RF_OK) return 1;
    rf_link_init(&link);
    uint8_t out[RF_LINK_MAX_WIRE];
    float theta[RF_JOINTS], dtheta[RF_JOINTS], prev[RF_JOINTS];
    for (int i = 0; i < RF_JOINTS; i++) prev[i] = c.theta[i];
    long fed = 0;
    int ch;
    while ((ch = getchar()) != EOF) {
        size_t n = rf_link_receive(&link, &c, (uint8_t)ch, out, sizeof out);
        if (n) fwrite(out, 1, n, stdout);
        if (++fed % 8 != 0) continue;
        RfStatus s;
        n = rf_link_tick(&link, &c, theta, dtheta, &s, out, sizeof out);
        if (s != RF_OK) return 2;
        if (n) fwrite(out, 1, n, stdout);
        for (int i = 0; i < RF_JOINTS; i++) {
            if (!(fabsf(theta[i]) <= RF_JOINT_LIMIT_RAD) || !(fabsf(theta[i] - prev[i]) <= RF_JOINT_STEP_MAX_RAD * 1.0001f)) {
                fprintf(stderr, "tick %ld: joint %d at %.9g rad from %.9g\n", fed / 8, i, (double)theta[i], (double)prev[i]);
                return 3;
            }
            prev[i] = theta[i];
        }
    }
    fprintf(stderr, "fed %ld bytes: %u frames ok, %u refused\n", fed, (unsigned)link.frames_ok,
            (unsigned)link.frames_refused);
    return 0;
}
