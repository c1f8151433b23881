"""The execution layer under every batch of independent jobs (sweep points, tuning trials,
training seeds, optimiser evaluations): serially, on local worker processes or on Ray
(127.0.0.1 by default), with Ctrl-C counted and raised only where a run can stop cleanly."""
