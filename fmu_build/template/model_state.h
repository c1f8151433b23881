/* @NAME@'s own state: plain data, no pointers.  The shared wrapper copies it byte for byte
 * into FMU states (fmi2GetFMUstate) and serializes it with a checksum; before it restores
 * one it checks every variable and then calls model_check_state (model.c) on this. */
#ifndef @GUARD@_MODEL_STATE_H
#define @GUARD@_MODEL_STATE_H

typedef struct {
    double angle;      /* the lagged joint angle (rad) */
    double command;    /* the command at the end of the last step (rad): the next step's ramp starts there */
    double slope;      /* the command's slope over the last step (rad/s): the acceleration output's */
} ModelState;

#endif
