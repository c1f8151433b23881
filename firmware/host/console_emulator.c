/* A robot on a serial line, for `robofish console` without one (docs/console_link.md): the
 * exported firmware (RfController) and its console link (RfLink) behind a tty or a pty,
 * its 1 ms servo tick and its decisions run on the host's clock.
 *
 *   console_emulator DEVICE [SPEED] [MAX_SECONDS]
 *
 * DEVICE: a tty path, fd:N for a file descriptor it inherits (a pty's master side), or
 * pty: a new pseudo-terminal, whose path for the console it prints on stdout (one line);
 * SPEED: simulated seconds per wall second (default 1); MAX_SECONDS: wall time after which
 * it ends (default 600).  It also ends when the line hangs up (the other side closed; not
 * with pty, which keeps its terminal open for consoles to come and go).
 *
 * The plant is a stand-in, not physics: the mean forward speed and the lateral range the
 * decisions get are simple functions of the commanded amplitudes, so that decisions,
 * rewards and online updates happen.  A host program, POSIX; not part of the firmware. */
#define _XOPEN_SOURCE 600   /* posix_openpt, grantpt, unlockpt, ptsname */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "rf_link.h"

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* A frame out; a full line drops it, as a radio would. */
static void send_frame(int fd, const uint8_t *p, size_t n) {
    while (n > 0) {
        ssize_t w = write(fd, p, n);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return;
        p += w;
        n -= (size_t)w;
    }
}

/* A new pty, raw both ways (no echo of the robot's frames back to it); its master side,
 * and in *slave the terminal held open for the console. */
static int open_pty(int *slave) {
    int fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (fd < 0 || grantpt(fd) != 0 || unlockpt(fd) != 0) return -1;
    const char *name = ptsname(fd);
    *slave = name ? open(name, O_RDWR | O_NOCTTY) : -1;
    struct termios tio;
    if (*slave < 0 || tcgetattr(*slave, &tio) != 0) return -1;
    tio.c_iflag &= ~(tcflag_t)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON);
    tio.c_oflag &= ~(tcflag_t)OPOST;
    tio.c_lflag &= ~(tcflag_t)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    tio.c_cflag &= ~(tcflag_t)(CSIZE | PARENB);
    tio.c_cflag |= CS8;
    if (tcsetattr(*slave, TCSANOW, &tio) != 0) return -1;
    printf("%s\n", name);
    fflush(stdout);
    return fd;
}

static void toy_plant(const RfController *c, float *mean_u, float *v_range) {
    float a[RF_JOINTS], lags[RF_LAGS], mean = 0.0f;
    rf_agent_parameters(c, a, lags);
    for (int i = 0; i < RF_JOINTS; i++) mean += a[i] / (float)RF_JOINTS;
    *mean_u = 0.05f + 0.004f * mean;
    *v_range = 0.002f * a[RF_JOINTS - 1];
}

int main(int argc, char **argv) {
    if (argc < 2 || argc > 4) {
        fprintf(stderr, "usage: %s DEVICE|fd:N [SPEED] [MAX_SECONDS]\n", argv[0]);
        return 2;
    }
    double speed = argc > 2 ? strtod(argv[2], NULL) : 1.0, max_s = argc > 3 ? strtod(argv[3], NULL) : 600.0;
    if (!(speed > 0.0 && speed <= 1000.0) || !(max_s > 0.0)) {
        fprintf(stderr, "%s: SPEED %s, MAX_SECONDS %s: expected 0 < SPEED <= 1000, MAX_SECONDS > 0\n", argv[0],
                argc > 2 ? argv[2] : "1", argc > 3 ? argv[3] : "600");
        return 2;
    }
    int slave = -1;
    int fd = strcmp(argv[1], "pty") == 0 ? open_pty(&slave)
             : strncmp(argv[1], "fd:", 3) == 0 ? atoi(argv[1] + 3) : open(argv[1], O_RDWR | O_NOCTTY);
    if (fd < 0 || fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK) != 0) {
        fprintf(stderr, "%s: cannot open %s: %s\n", argv[0], argv[1], strerror(errno));
        return 2;
    }
    RfController c;   /* 41 kB of main's stack with the link */
    RfLink link;
    if (rf_init_at_rest(&c, NULL, NULL) != RF_OK) return 1;   /* the joints move on START only */
    rf_link_init(&link);
    uint8_t out[RF_LINK_MAX_WIRE], in[512];
    float theta[RF_JOINTS], dtheta[RF_JOINTS];
    const double t0 = now_s();
    uint64_t ticks = 0, swim_ticks = 0, next_decision = 0;
    for (;;) {
        struct pollfd p = {fd, POLLIN, 0};
        int ready = poll(&p, 1, 1);
        if (ready > 0 && (p.revents & POLLIN)) {
            ssize_t n = read(fd, in, sizeof in);
            if (n == 0 || (n < 0 && errno != EAGAIN && errno != EINTR)) break;   /* hung up */
            for (ssize_t i = 0; i < n; i++) {
                size_t m = rf_link_receive(&link, &c, in[i], out, sizeof out);
                if (m) send_frame(fd, out, m);
            }
        } else if (ready > 0 && (p.revents & (POLLHUP | POLLERR))) {
            break;
        }
        double elapsed = now_s() - t0;
        if (elapsed > max_s) break;
        uint64_t due = (uint64_t)(elapsed * speed / (double)RF_SERVO_PERIOD_S);
        for (int k = 0; ticks < due && k < 2000; k++, ticks++) {
            RfStatus s;
            size_t m = rf_link_tick(&link, &c, theta, dtheta, &s, out, sizeof out);
            if (s != RF_OK) {
                fprintf(stderr, "%s: rf_cpg_tick: status %d\n", argv[0], (int)s);
                return 1;
            }
            if (m) send_frame(fd, out, m);
            if (!link.swimming) {
                swim_ticks = 0;
                continue;
            }
            /* the rhythm of `robofish adapt`: after RF_FIRST_DECISION periods, then every RF_EVERY */
            uint64_t period = (uint64_t)(1.0f / (c.cpg_settings.frequency * RF_SERVO_PERIOD_S) + 0.5f);
            if (swim_ticks++ == 0) next_decision = period * RF_FIRST_DECISION;
            if (swim_ticks == next_decision) {
                float u, v;
                toy_plant(&c, &u, &v);
                m = rf_link_decide(&link, &c, u, v, NULL, &s, out, sizeof out);
                if (m) send_frame(fd, out, m);
                next_decision += period * RF_EVERY;
            }
        }
    }
    return 0;
}
