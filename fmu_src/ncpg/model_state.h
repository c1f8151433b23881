#ifndef NCPG_MODEL_STATE_H
#define NCPG_MODEL_STATE_H

#define N_JOINTS 4

typedef struct {
    double x[N_JOINTS], y[N_JOINTS];    /* oscillator states */
    double vr[N_JOINTS], vt[N_JOINTS];  /* last applied derivative, radial and tangential (eq. 9) */
    int have_previous;                  /* dx, dy hold a previous derivative */
    double amplitude[N_JOINTS];         /* amplitude the state is scaled for (eq. 11, 12) */
    double b[N_JOINTS], db[N_JOINTS];   /* filtered offsets and their rates */
} ModelState;

#endif
