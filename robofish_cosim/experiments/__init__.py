"""Experiments on top of the co-simulation, one subpackage per job a user has:

    execution/             the execution layer under every batch: serially, local worker processes or
                           Ray; Ctrl-C counted and raised where a run can stop cleanly
    single_run/            one scenario co-simulated (`robofish run`) and what acts during it:
                           controllers, warnings, reusing a built system
    adaptation/            online adaptation with a trained agent (`adapt`) and the four-controller
                           comparison (`compare`)
    batch/                 many independent runs on the execution layer (local workers or Ray):
                           sweep files and sweeps (`sweep`), tune files and tuning (`tune`)
    optimisation/          DQN training and PSO / CMA-ES / TPE (`train`, `optimize`), the stored
                           optima of each model configuration, calibration (`calibrate`), provenance
    cpg_tools/             the N-CPG FMU alone: the paper's Fig. 3-5 (`plot cpg`), the CF fit (`cpg fit-cf`)
    servo_identification/  a servo's parameters from a bench log (`identify servo`), the simulated bench
    export/                the controller as firmware for the robot (`export-firmware`)
"""
