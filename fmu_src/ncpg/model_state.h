#ifndef NCPG_MODEL_STATE_H
#define NCPG_MODEL_STATE_H

#define N_JOINTS 4

typedef struct {
    double x[N_JOINTS], y[N_JOINTS];    /* oscillator states */
    double dx[N_JOINTS], dy[N_JOINTS];  /* derivative applied in the last Euler step (eq. 9) */
    int have_previous;                  /* dx, dy hold a previous derivative */
    double amplitude[N_JOINTS];         /* amplitude the state is scaled for (eq. 11, 12) */
    double b[N_JOINTS], db[N_JOINTS];   /* filtered offsets and their rates */
} ModelState;

#endif
