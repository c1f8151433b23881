"""Studies: the scripts that compute the numbers and figures of the pages in docs/.  Each runs
from the checkout's root as `python -m studies.NAME` (`--help` lists its options and runs
nothing) and names the page it writes in its docstring; docs/ keeps only pages, figures and data.

    results          docs/results.md, docs/data/results_seeds.csv, docs/results_convergence.png,
                     the shipped agent agents/trained/seed0
    adaptation       the tables of docs/adaptation.md
    imu_adaptation   docs/adaptation.md, "On estimated signals", and docs/firmware.md's estimator errors
    calibration      docs/calibration.md
    validation       docs/validation.md's figure and docs/validation_model.csv
    turning          docs/turning.md's figure and docs/turning_model.csv
    accuracy         docs/accuracy.md (communication step) and docs/accuracy.png
    pike_step        docs/accuracy.md, "The pike's internal step"
    servo_coupling   docs/accuracy.md, "Servo coupling", and docs/servo_coupling.png
    servo_loop       fmu_src/servo/doc.md, "Position loop on the joint's load", and docs/servo_loop.png
    servo_long_swim  fmu_src/servo/doc.md, "Presets": the paper gait swum for 20 minutes
    foxglove_layout  docs/foxglove_layout.json, the layout docs/foxglove.md describes
    scene_render     docs/foxglove_scene_render.png, the scene and plots of that layout drawn from a trace
"""
