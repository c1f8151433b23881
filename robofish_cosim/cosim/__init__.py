"""The co-simulation core: FMU handle (`fmu`), master (`master`), the pike + N-CPG system (`fish`).

One FMU: `model_description` (the file checked, its model description read), `fmu_archive`
(extracted safely), `fmu` (the instance and its checked calls), `variables` (types and
values), `fmu_errors`, `fmu_log` (formatted log messages), `fmu_resources` (what it holds
outside Python), `raw_calls` (entry points for hot loops); `fmu3` (an FMI 3.0 FMU with the same
interface, `open_fmu` for either version) and `fmu3_access` (its array elements and calls).
The master: `master` (time, the stepping loop, hooks, snapshots), `wiring` (its set-up:
connections, layout, plans), `plan` (what it prepares and the loop it runs), `signal_access`
(values by name), `initialization`, `snapshot`, `run_end` (an FMU's fmi2Discard).
The systems: `system` (a system as data), `servo_system`, `fish`, `body`, `configurations`.
"""
