"""`robofish export-firmware`: the N-CPG and a trained agent as a C99 library for the robot.

The library (docs/firmware.md) is made of

- ``ncpg_core.c``/``.h``: the N-CPG physics, the very files NCPG.fmu is compiled from
  (``fmu_src/ncpg``), compiled in float (``NCPG_FLOAT=1``);
- ``robofish_fw.c``/``.h`` (``firmware/``): the controller: N-CPG tick, Q network, the
  env's observation/action semantics and prior knowledge, the online output-layer update
  and the reset-to-best of `agents.online`;
- ``rf_link.c``/``.h`` (``firmware/``): the console link, the robot's side of the protocol
  `robofish console` speaks (docs/console_link.md);
- ``rf_agent.c``/``.h``, generated here: the Q network's weights as const float arrays,
  the observation normalisation and every setting the Python side uses (online learning,
  revert, task constants, the N-CPG's parameters from its model.toml), and the seed
  state of the online learner's PCG64 minibatch sampler;
- the example program (experiments/export/example.py): main.c, a Makefile for the host and
  the Cortex-M4F under QEMU, and the equivalence vectors it checks (rf_vectors.h).

Only an agent whose online learning updates the output layer ("head", the default of
`agents.online.OnlineConfig`) can be exported: the microcontroller keeps the hidden
layers in flash.
"""
from __future__ import annotations

import dataclasses
import math
import tempfile
import tomllib
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import InputError
from ...outputs import OutputFolder, write_bytes, write_text
from ...paths import source_checkout
from ...task.objective import DEFAULT_NEGATIVE_SPEED_PENALTY, DEFAULT_STEP_DEG, N_ACTIONS, NO_OP, OBS_HIGH, OBS_LOW
from ...task.paper import MAX_DEG, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG
from ...scenario.schema import DEFAULT_EVERY, DEFAULT_FIRST_DECISION
from .example import EXAMPLE_OUTPUTS, example_files

COPIED = ("ncpg_core.h", "ncpg_core.c", "robofish_fw.h", "robofish_fw.c", "rf_link.h", "rf_link.c", "rf_estimator.h",
          "rf_estimator.c")
GENERATED = ("rf_agent.h", "rf_agent.c")
FIRMWARE_OUTPUTS = COPIED + GENERATED + EXAMPLE_OUTPUTS
FMU_OUTPUTS = ("Controller.fmu",)  # with fmu=True (experiments/export/fmu.py)
MAX_SEED = 2 ** 32 - 1  # as every --seed of the command line
#: NCPG.fmu variables the firmware takes from model.toml: (C name, variable)
CPG_PARAMETERS = (("ALPHA", "alpha"), ("COUPLING", "coupling"), ("CF_C0", "cf_c0"), ("CF_C2", "cf_c2"),
                  ("OFFSET_BANDWIDTH", "offset_bandwidth"), ("R0", "r0"), ("FREQUENCY_HZ", "frequency"))


def sources() -> tuple[Path, Path]:
    """(fmu_src/ncpg, firmware): the hand-written C the library is made of."""
    root = source_checkout()
    if root is None or not (root / "firmware" / "robofish_fw.c").is_file():
        raise InputError("export-firmware needs a source checkout (fmu_src/ncpg and firmware/ beside the package)")
    return root / "fmu_src" / "ncpg", root / "firmware"


def c_float(v: float, where: str) -> str:
    """`v` as a C float literal that reads back as the same float32."""
    f = np.float32(v)
    if not np.isfinite(f):
        raise InputError(f"{where} = {v!r}: expected a finite float32")
    s = np.format_float_scientific(f, unique=True, trim="0") + "f"  # e.g. 1.0e-01f
    return f"({s})" if s.startswith("-") else s


def c_array(name: str, values, where: str, per_line: int = 8) -> str:
    vals = [c_float(v, f"{where}[{i}]") for i, v in enumerate(np.asarray(values, dtype=np.float64).ravel())]
    lines = [", ".join(vals[i:i + per_line]) for i in range(0, len(vals), per_line)]
    return f"const float {name}[{len(vals)}] = {{\n    " + ",\n    ".join(lines) + "\n};\n"


def cpg_defaults(ncpg_dir: Path) -> dict[str, Any]:
    """Start values of NCPG.fmu's variables (its model.toml), by name."""
    doc = tomllib.loads((ncpg_dir / "model.toml").read_text())
    return {v["name"]: v for v in doc["variable"]}


def joint_travel_rad(ncpg_dir: Path) -> float:
    """The servo travel (rad, +-): the range Pike.fmu declares for its joint angle inputs
    theta (fmu_src/pike/model.toml; the source, fmu_src/pike/doc.md: +-90 deg, beyond it
    adjacent links fold onto each other)."""
    pike = cpg_defaults(ncpg_dir.parent / "pike")["theta"]
    travel = min(-float(pike["min"]), float(pike["max"]))
    if not (math.isfinite(travel) and travel > 0):
        raise InputError(f"{ncpg_dir.parent / 'pike' / 'model.toml'}: theta min/max {pike['min']}, {pike['max']}: "
                         "expected a range around 0")
    return travel


def float32_inside(v: float) -> float:
    """The float32 nearest v on the side of 0 (a limit that is not exceeded once rounded)."""
    f = np.float32(v)
    return float(np.nextafter(f, np.float32(0)) if abs(float(f)) > abs(v) else f)


def default_joint_speed_limit() -> float:
    """The joints' speed limit (rad/s) unless given: the no-load speed of the standard
    servo preset (cosim/servo_system.py SERVO_PRESETS, sources in fmu_src/servo/doc.md),
    read at export time."""
    from ...cosim.servo_system import SERVO_PRESETS
    return float(SERVO_PRESETS["standard"]["no_load_speed"])


def network_id(layers, obs_scale, obs_offset) -> int:
    """RF_NETWORK_ID: CRC-32 of the hidden layers' float32 weights and biases and the
    observation scaling, what a saved output layer is only valid on (robofish_fw.h)."""
    crc = 0
    for m in layers[:-1]:
        for t in (m.weight, m.bias):
            crc = zlib.crc32(np.ascontiguousarray(t.detach().numpy(), dtype="<f4").tobytes(), crc)
    for v in (obs_scale, obs_offset):
        crc = zlib.crc32(np.ascontiguousarray(v, dtype="<f4").tobytes(), crc)
    return crc


def _online_settings(ckpt: dict[str, Any], agent_path: Path, seed: int):
    from agents.online import OnlineConfig, RevertSettings
    online = OnlineConfig(**ckpt["online"]) if ckpt.get("online") else OnlineConfig()
    online = dataclasses.replace(online, seed=seed)  # as `robofish adapt --seed` does
    if online.trainable != "head":
        raise InputError(f"{agent_path}: online trainable = {online.trainable!r}: the firmware learns the output "
                         "layer only; expected 'head'")
    return online, RevertSettings()


def start_parameters(agent_path: Path, start: str) -> tuple[list[float], list[float]]:
    """(amplitudes, lags) in deg the controller starts from: "optimised", the agent's
    best_params.json (as `robofish adapt` does by default), or "initial", the paper's."""
    if start == "initial":
        return list(PAPER_AMPLITUDES_DEG), list(PAPER_PHASE_LAGS_DEG)
    if start != "optimised":
        raise InputError(f"--start {start!r}: expected 'optimised' or 'initial'")
    from ...scenario import optimised_params

    def fail(expected: str):
        raise InputError(f"--start optimised: expected {expected.split(';')[0]} (or --start initial)")
    p = optimised_params(agent_path, fail)
    return p["amplitudes_deg"], p["phase_lags_deg"]


def agent_sources(agent_path: Path, ncpg_dir: Path, online_learning: bool = True, seed: int = 0,
                  start: tuple[list[float], list[float]] | None = None,
                  joint_speed_limit: float | None = None) -> dict[str, str]:
    """rf_agent.h and rf_agent.c for the agent at `agent_path` (start: the paper's
    initial parameters unless given; joint_speed_limit in rad/s, default
    `default_joint_speed_limit()`)."""
    import torch
    from agents.checkpoint import agent_from, read_checkpoint
    from agents.online import OnlineDQNAgent
    ckpt = read_checkpoint(agent_path)
    with agent_from(agent_path):
        agent = OnlineDQNAgent.from_checkpoint(ckpt)
    online, revert = _online_settings(ckpt, agent_path, seed)
    layers = [m for m in agent.q.net if isinstance(m, torch.nn.Linear)]
    if layers[-1].out_features != N_ACTIONS or layers[0].in_features != len(OBS_LOW):
        raise InputError(f"{agent_path}: a Q network of {layers[0].in_features} inputs and "
                         f"{layers[-1].out_features} outputs: expected {len(OBS_LOW)} and {N_ACTIONS}")
    gamma = agent.config.gamma if online.gamma is None else online.gamma
    state = np.random.default_rng(online.seed).bit_generator.state
    mask = (1 << 64) - 1
    cpg = cpg_defaults(ncpg_dir)
    amps, lags = start or (PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG)
    speed = default_joint_speed_limit() if joint_speed_limit is None else float(joint_speed_limit)
    if not (math.isfinite(speed) and speed > 0):
        raise InputError(f"joint speed limit = {joint_speed_limit!r} rad/s: expected a finite number > 0")
    f = lambda v, w: c_float(v, w)  # noqa: E731
    defines = {
        "RF_OBS_DIM": len(OBS_LOW), "RF_N_ACTIONS": N_ACTIONS, "RF_N_LAYERS": len(layers),
        "RF_FEATURES": layers[-1].in_features, "RF_MAX_WIDTH": max(max(m.in_features, m.out_features) for m in layers),
        "RF_NO_OP": NO_OP, "RF_MAX_DEG": f(MAX_DEG, "MAX_DEG"),
        "RF_AMPLITUDE_STEP_DEG": f(DEFAULT_STEP_DEG, "amplitude_step"), "RF_PHASE_STEP_DEG": f(DEFAULT_STEP_DEG, "phase_step"),
        "RF_REWARD_A": f(200.0, "reward_a"), "RF_REWARD_B": f(100.0, "reward_b"),
        "RF_NEGATIVE_SPEED_PENALTY": f(DEFAULT_NEGATIVE_SPEED_PENALTY, "negative_speed_penalty"),
        "RF_ONLINE_LEARNING": int(online_learning),
        "RF_LEARNING_RATE": f(online.learning_rate, "online.learning_rate"),
        "RF_BETA1": "0.9f", "RF_BETA2": "0.999f", "RF_ADAM_EPS": "1e-8f",
        "RF_BUFFER_SIZE": int(online.buffer_size), "RF_BATCH_SIZE": int(online.batch_size),
        "RF_LEARNING_STARTS": int(online.learning_starts), "RF_GRADIENT_STEPS": int(online.gradient_steps),
        "RF_TAU": f(online.tau, "online.tau"), "RF_ONE_MINUS_TAU": f(1.0 - online.tau, "1 - online.tau"),
        "RF_GAMMA": f(gamma, "online gamma"), "RF_REWARD_SCALE": f(agent.config.reward_scale, "reward_scale"),
        "RF_HUBER_DELTA": f(agent.config.huber_delta, "huber_delta"),
        "RF_MAX_GRAD_NORM": f(agent.config.max_grad_norm, "max_grad_norm"),
        "RF_PCG_STATE_HI": f"{state['state']['state'] >> 64}ull", "RF_PCG_STATE_LO": f"{state['state']['state'] & mask}ull",
        "RF_PCG_INC_HI": f"{state['state']['inc'] >> 64}ull", "RF_PCG_INC_LO": f"{state['state']['inc'] & mask}ull",
        "RF_PCG_HAS_UINT32": int(state["has_uint32"]), "RF_PCG_UINTEGER": f"{int(state['uinteger'])}u",
        "RF_REVERT_ENABLED": int(revert.enabled), "RF_REVERT_MARGIN": f(revert.margin, "revert.margin"),
        "RF_REVERT_MEMORY": int(revert.memory),
        "RF_EVERY": DEFAULT_EVERY, "RF_FIRST_DECISION": DEFAULT_FIRST_DECISION,
        "RF_SERVO_PERIOD_S": f(cpg["dt"]["start"], "NCPG dt"),
        "RF_SERVO_PERIOD_LO_S": f(cpg["dt"]["start"] - float(np.float32(cpg["dt"]["start"])), "NCPG dt remainder"),
        **{f"RF_CPG_{c}": f(cpg[v]["start"], f"NCPG {v}") for c, v in CPG_PARAMETERS},
        "RF_CPG_NORMALIZED": int(bool(cpg["normalized"]["start"])), "RF_CPG_CONSTRAIN": int(bool(cpg["constrain"]["start"])),
        "RF_CPG_FREQUENCY_MIN_HZ": f(cpg["frequency"]["min"], "NCPG frequency min"),
        "RF_CPG_FREQUENCY_MAX_HZ": f(cpg["frequency"]["max"], "NCPG frequency max"),
        "RF_CPG_OFFSET_MAX_RAD": f(cpg["offset"]["max"], "NCPG offset max"),
        "RF_JOINT_LIMIT_RAD": f(float32_inside(joint_travel_rad(ncpg_dir)), "Pike theta max"),
        "RF_JOINT_SPEED_LIMIT_RAD_S": f(speed, "joint speed limit"),
        "RF_JOINT_STEP_MAX_RAD": f(speed * cpg["dt"]["start"], "joint speed limit * NCPG dt"),
        "RF_NETWORK_ID": f"0x{network_id(layers, agent.obs_scale, agent.obs_offset):08x}u",
    }
    if online.buffer_size < 1 or online.batch_size < 1 or online.gradient_steps < 1 or revert.memory < 1:
        raise InputError(f"{agent_path}: online buffer_size, batch_size, gradient_steps and revert memory must be >= 1")
    header = [f"/* Generated by `robofish export-firmware --agent {agent_path.name}`: the agent's weights and",
              " * settings (robofish_cosim/experiments/export/firmware.py).  Do not edit. */",
              "#ifndef RF_AGENT_H", "#define RF_AGENT_H", "",
              *(f"#define {k} {v}" for k, v in defines.items()), "",
              "/* One nn.Linear of the Q network: out x in weights, row-major, and out biases. */",
              "typedef struct { int in, out; const float *w, *b; } RfLayer;",
              "extern const RfLayer rf_layers[RF_N_LAYERS];",
              "extern const float rf_obs_scale[RF_OBS_DIM], rf_obs_offset[RF_OBS_DIM];",
              "extern const float rf_obs_low[RF_OBS_DIM], rf_obs_high[RF_OBS_DIM];",
              "extern const float rf_start_amplitudes_deg[4], rf_start_lags_deg[3];", "", "#endif", ""]
    body = ["/* Generated by `robofish export-firmware`: the Q network's weights. Do not edit. */",
            '#include "rf_agent.h"', ""]
    for i, m in enumerate(layers):
        body.append(c_array(f"rf_w{i}", m.weight.detach().numpy(), f"layer {i} weight"))
        body.append(c_array(f"rf_b{i}", m.bias.detach().numpy(), f"layer {i} bias"))
    body.append("const RfLayer rf_layers[RF_N_LAYERS] = {\n" + ",\n".join(
        f"    {{{m.in_features}, {m.out_features}, rf_w{i}, rf_b{i}}}" for i, m in enumerate(layers)) + "\n};\n")
    body += [c_array("rf_obs_scale", agent.obs_scale, "obs_scale"), c_array("rf_obs_offset", agent.obs_offset, "obs_offset"),
             c_array("rf_obs_low", OBS_LOW, "OBS_LOW"), c_array("rf_obs_high", OBS_HIGH, "OBS_HIGH"),
             c_array("rf_start_amplitudes_deg", amps, "start amplitudes"), c_array("rf_start_lags_deg", lags, "start lags")]
    return {"rf_agent.h": "\n".join(header), "rf_agent.c": "\n".join(body)}


def export_firmware(agent: str | Path, out_dir: str | Path, online_learning: bool = True, seed: int = 0,
                    start: str = "optimised", joint_speed_limit: float | None = None,
                    fmu: bool = False) -> list[Path]:
    """Write the firmware library for `agent` into `out_dir`; returns the files.  `fmu`:
    also build it as Controller.fmu (experiments/export/fmu.py).  `seed`
    seeds the online minibatch sampling (`robofish adapt --seed`); `start`: see
    `start_parameters`; `joint_speed_limit` (rad/s): the fastest the joint commands may
    move (default: the standard servo's no-load speed, `default_joint_speed_limit`)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise InputError(f"--seed {seed!r}: expected a whole number in [0, {MAX_SEED}]")
    agent_path = Path(agent)
    ncpg_dir, fw_dir = sources()
    from agents.checkpoint import read_checkpoint
    ckpt = read_checkpoint(agent_path)  # not an agent: AgentFileError naming the file, before anything else
    amps, lags = start_parameters(agent_path, start)
    from ...task.objective import feasible
    if not feasible(amps, lags):
        raise InputError(f"start parameters {amps}, {lags} deg ({start}): expected the prior knowledge: values in "
                         "[0, 60] deg, amplitudes non-decreasing")
    generated = agent_sources(agent_path, ncpg_dir, online_learning, seed, (amps, lags), joint_speed_limit)
    generated.update(example_files(agent_path, fw_dir, _online_settings(ckpt, agent_path, seed)[0]))
    sources_out = {name: ((ncpg_dir if name.startswith("ncpg") else fw_dir) / name).read_text() for name in COPIED}
    sources_out.update(generated)
    files = []
    with tempfile.TemporaryDirectory(prefix="rf_fw_") as tmp:
        fmu_built = None
        if fmu:  # compiled before the output folder is touched: a failing gcc changes nothing there
            from .fmu import FMU_NAME, build_fmu
            for name, text in sources_out.items():
                (Path(tmp) / name).parent.mkdir(parents=True, exist_ok=True)
                (Path(tmp) / name).write_text(text)
            fmu_built = build_fmu(Path(tmp), Path(tmp) / FMU_NAME, agent_path.name, seed,
                                  [float(v) for v in (*amps, *lags)])
        with OutputFolder(out_dir, FIRMWARE_OUTPUTS + (FMU_OUTPUTS if fmu else ())) as folder:
            for name, text in sources_out.items():
                (folder.path / name).parent.mkdir(exist_ok=True)
                files.append(write_text(folder.path / name, text))
            if fmu_built is not None:
                files.append(write_bytes(folder.path / fmu_built.name, fmu_built.read_bytes()))
    return files
