"""`robofish export-firmware --fmu`: the exported firmware built as an FMI 2.0 co-simulation FMU.

The FMU, Controller.fmu, is the firmware library's own C files (robofish_fw.c,
ncpg_core.c, the generated rf_agent.c: float32, the agent's weights) and the FMI wrapper
``firmware/fmu/rf_fmu.c``, compiled with gcc against the FMI 2.0 headers fmpy ships, with a
generated modelDescription.xml, zipped and checked with ``fmpy.validation.validate_fmu``
(docs/firmware.md, "The firmware as an FMU").  Its inputs are the head's forward speed u
and lateral velocity v, per step (the FMU averages them over each swimming period
itself), or with ``signals = 1`` the IMU's specific forces and yaw rate, from which the
firmware's estimator (firmware/rf_estimator.c) makes them; its outputs the joint commands and the last decision; its FMU state the whole
controller.
"""
from __future__ import annotations

import hashlib
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import escape

from ...errors import InputError
from ...outputs import atomic_path

MODEL_NAME = "Controller"
FMU_NAME = f"{MODEL_NAME}.fmu"
C_SOURCES = ("robofish_fw.c", "ncpg_core.c", "rf_agent.c", "rf_estimator.c")
WRAPPER = "rf_fmu.c"
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wconversion",
          "-DNCPG_FLOAT=1", "-fPIC", "-shared", "-fvisibility=hidden"]
J = range(1, 5)
#: (name, value reference, causality, unit, description) of the Real variables; rf_fmu.c's VR_*
REALS = ([("u", 0, "input", "m/s", "forward speed of the head (body frame), the pike's u"),
          ("v", 1, "input", "m/s", "lateral velocity of the head (body frame), the pike's v")]
         + [(f"theta[{i}]", 1 + i, "output", "rad", f"joint {i} angle command") for i in J]
         + [(f"dtheta[{i}]", 5 + i, "output", "rad/s", f"joint {i} rate") for i in J]
         + [(f"ddtheta[{i}]", 9 + i, "output", "rad/s2", f"joint {i} acceleration (the N-CPG's)") for i in J]
         + [("reward", 14, "output", "1", "reward of the period the last decision measured (eq. 14)"),
            ("mean_u", 15, "output", "m/s", "mean forward speed the last decision was given"),
            ("v_range", 16, "output", "m/s", "lateral velocity range the last decision was given")]
         + [(f"amplitude_deg[{i}]", 16 + i, "output", "deg", f"agent's amplitude {i}") for i in J]
         + [(f"phase_lag_deg[{i}]", 20 + i, "output", "deg", f"agent's phase lag {i}") for i in range(1, 4)]
         + [("loss", 24, "output", "1", "mean TD loss of the last decision's online updates")]
         + [(f"cpg_amplitude_deg[{i}]", 24 + i, "parameter", "deg", f"N-CPG start amplitude {i} (then commanded "
             "to the agent's start)") for i in J]
         + [(f"cpg_phase_lag_deg[{i}]", 28 + i, "parameter", "deg", f"N-CPG start phase lag {i}") for i in range(1, 4)]
         + [("acc_x", 32, "input", "m/s2", "signals = 1: the IMU's forward specific force, mean over the step (Imu's "
             "acc_mean[1])"),
            ("acc_y", 33, "input", "m/s2", "signals = 1: the IMU's lateral specific force, mean over the step (Imu's "
             "acc_mean[2])"),
            ("gyro_z", 34, "input", "rad/s", "signals = 1: the IMU's yaw rate, mean over the step (Imu's gyro_mean[3])"),
            ("imu_dt", 35, "parameter", "s", "signals = 1: the IMU's sample period (a step is a whole number of them)"),
            ("imu_mount_x", 36, "parameter", "m", "signals = 1: the IMU's position ahead of the head origin"),
            ("imu_mount_y", 37, "parameter", "m", "signals = 1: the IMU's position to port of the head origin"),
            ("imu_gyro_lag", 38, "parameter", "s", "signals = 1: the gyro filter's group delay minus the "
             "accelerometer's (the estimator advances the gyro by it)"),
            ("calibration_time", 39, "parameter", "s", "signals = 1: the robot rests this long at the start, the "
             "estimator calibrating the biases, then swims (0: swims at once, uncalibrated)"),
            ("u_estimate", 40, "output", "m/s", "signals = 1: the estimator's forward speed of the head now"),
            ("v_estimate", 41, "output", "m/s", "signals = 1: the estimator's lateral velocity of the head now")])
#: (start, min, max) of the Real variables that are not in [0, 60] deg (parameters) or +-10 m/s (inputs)
RANGES = {"acc_x": (0.0, -240.0, 240.0), "acc_y": (0.0, -240.0, 240.0), "gyro_z": (0.0, -35.0, 35.0),
          "imu_dt": (0.001, 1e-5, 0.1), "imu_mount_x": (0.03, -1.0, 1.0), "imu_mount_y": (0.0, -1.0, 1.0),
          "imu_gyro_lag": (0.00038811, -0.1, 0.1), "calibration_time": (5.0, 0.0, 3600.0)}
#: (name, value reference, description) of the Integer outputs; rf_fmu.c's VR_*
INTEGERS = [("decisions", 0, "decisions made so far"),
            ("action", 1, "the last decision's action (0..14), -1 a revert to the best, -2 none yet"),
            ("online_updates", 2, "online gradient steps so far"),
            ("reverted", 3, "1: the last decision was a revert to the best parameters")]
#: the Integer parameter (rf_fmu.c VR_INPUT_TIMING)
INPUT_TIMING = ("input_timing", 4, "0: the inputs at doStep(t, h) are the pike's at t (the controller steps before "
                "the pike), 1: at t + h (it steps after the pike)")
#: the Integer parameters of the IMU mode and of learning (rf_fmu.c VR_SIGNALS, VR_ONLINE)
SIGNALS = ("signals", 5, "0: the decisions on the inputs u, v; 1: on the estimator's from the IMU inputs acc_x, acc_y, "
           "gyro_z (docs/firmware.md, Speeds from the IMU)")
ONLINE = ("online_learning", 6, "1: the agent learns online, 0: frozen (default: the export's)")


def wrapper_source() -> Path:
    from ...paths import source_checkout
    root = source_checkout()
    p = None if root is None else root / "firmware" / "fmu" / WRAPPER
    if p is None or not p.is_file():
        raise InputError(f"export-firmware --fmu needs a source checkout (firmware/fmu/{WRAPPER})")
    return p


def fmi_headers() -> Path:
    import fmpy
    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise InputError(f"the installed fmpy ({fmpy.__file__}) ships no FMI 2.0 headers in {d}")
    return d


def guid_of(files: list[Path]) -> str:
    """A GUID that is a hash of every file the FMU is made of (a state saved by one build
    is refused by another)."""
    h = hashlib.sha256()
    for f in sorted(files, key=lambda p: p.name):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def model_description(guid: str, agent: str, seed: int, start: list[float], step: float = 0.01,
                      online: bool = True) -> str:
    """modelDescription.xml; `start`: the agent's start parameters (4 amplitudes, 3 lags, deg),
    the cpg_* parameters' start values."""
    rows = []
    for name, vr, causality, unit, doc in REALS:
        if name in RANGES:
            start_value = ' start="{!r}" min="{!r}" max="{!r}"'.format(*RANGES[name])
        elif causality == "parameter":
            start_value = f' start="{start[vr - 25]!r}" min="0" max="60"'
        else:
            start_value = ' start="0" min="-10" max="10"' if causality == "input" else ""  # RF_MAX_SPEED_M_S
        var = "continuous" if causality == "input" or name.startswith(("theta", "dtheta", "ddtheta")) else "discrete"
        var = "fixed" if causality == "parameter" else var
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
                    f'variability="{var}" description="{escape(doc)}"><Real unit="{unit}"{start_value}/></ScalarVariable>')
    for name, vr, doc in INTEGERS:
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="output" '
                    f'variability="discrete" description="{escape(doc)}"><Integer/></ScalarVariable>')
    name, vr, doc = INPUT_TIMING
    rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="parameter" '
                f'variability="fixed" description="{escape(doc)}"><Integer start="0" min="0" max="1"/></ScalarVariable>')
    for (name, vr, doc), value in ((SIGNALS, 0), (ONLINE, int(online))):
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="parameter" variability="fixed" '
                    f'description="{escape(doc)}"><Integer start="{value}" min="0" max="1"/></ScalarVariable>')
    outputs = [i + 1 for i, r in enumerate(REALS) if r[2] == "output"] + \
        [len(REALS) + i + 1 for i in range(len(INTEGERS))]
    units = sorted({r[3] for r in REALS})
    unit_defs = "\n".join(f'    <Unit name="{u}"/>' for u in units)
    out_rows = "\n".join(f'      <Unknown index="{i}" dependencies=""/>' for i in outputs)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_NAME}" guid="{guid}"
  description="{escape(f'robofish firmware (N-CPG and the agent {agent}, online seed {seed}), float32, as an FMU')}"
  generationTool="robofish export-firmware --fmu" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_NAME}" canHandleVariableCommunicationStepSize="false"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="false"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0"/>
  <UnitDefinitions>
{unit_defs}
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="{step:g}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{out_rows}
    </Outputs>
    <InitialUnknowns>
{out_rows}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def gcc_error(stderr: str, returncode: int) -> str:
    """The line of gcc's output that says what is wrong: the first with "error:", else the first."""
    lines = [line.strip() for line in (stderr or "").splitlines() if line.strip()]
    errors = [line for line in lines if "error:" in line]
    return (errors or lines or [f"exit status {returncode}"])[0]


def build_fmu(firmware_dir: Path, out: Path, agent: str, seed: int, start: list[float],
              extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile the firmware library in `firmware_dir` (export_firmware's output) with the
    FMI wrapper into `out` (a .fmu), validate it with fmpy; returns `out`.  `extra_flags`:
    more gcc flags (the tests' sanitizer build)."""
    import fmpy.validation
    wrapper = wrapper_source()
    srcs = [firmware_dir / n for n in C_SOURCES]
    headers = [firmware_dir / n for n in ("robofish_fw.h", "ncpg_core.h", "rf_agent.h", "rf_estimator.h")]
    guid = guid_of([wrapper, *srcs, *headers])
    with tempfile.TemporaryDirectory(prefix="rf_fmu_") as tmp:
        lib = Path(tmp) / f"{MODEL_NAME}.so"
        cmd = ["gcc", *CFLAGS, *extra_flags, f"-I{fmi_headers()}", f"-I{firmware_dir}", f'-DRF_FMU_GUID="{guid}"',
               str(wrapper), *map(str, srcs), "-lm", "-o", str(lib)]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True)
        except FileNotFoundError:
            raise InputError("export-firmware --fmu: gcc not found: expected a C compiler on PATH") from None
        if r.returncode != 0:
            raise InputError(f"export-firmware --fmu: gcc failed: {gcc_error(r.stderr, r.returncode)}")
        with atomic_path(out) as staged:  # the project's temporary name, removed on failure
            with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
                online = "#define RF_ONLINE_LEARNING 1\n" in (firmware_dir / "rf_agent.h").read_text()
                z.writestr("modelDescription.xml", model_description(guid, agent, seed, start, online=online))
                z.write(lib, f"binaries/linux64/{MODEL_NAME}.so")
                for f in (wrapper, *srcs, *headers):
                    z.write(f, f"sources/{f.name}")
            problems = fmpy.validation.validate_fmu(str(staged))
            if problems:
                raise InputError(f"export-firmware --fmu: fmpy refused {out.name}: {problems[0]}")
    return out
