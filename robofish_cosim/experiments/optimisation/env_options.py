"""The env's keyword arguments of `robofish train` and `robofish optimize` from their options
(--scenario, --configuration, --protocol, --reward, --rest; default the bounded
configuration, as `robofish run`), checked before anything runs, and what an output records
of the env it optimised in."""
from __future__ import annotations

from typing import Any

from ...cosim.configurations import BOUNDED
from ...envs import ENV_ID_DEFAULT, ENV_ID_PAPER, PikeNCPGEnv
from ...errors import InputError


def env_kwargs(args) -> dict[str, Any]:
    """The env's keyword arguments of `train` / `optimize`: --scenario, or --configuration
    (default bounded; a scenario names its own configuration), --protocol and --reward
    where given (else the configuration's: PikeNCPGEnv.protocol, .reward)."""
    kw: dict[str, Any] = {}
    if getattr(args, "scenario", None):
        kw["scenario"] = str(args.scenario)
    configuration = getattr(args, "configuration", None)
    if configuration is not None:
        if "scenario" in kw:
            raise InputError(f"--configuration {configuration} with --scenario {args.scenario}: give the "
                             "configuration in the scenario (its top-level configuration key)")
        kw["configuration"] = configuration
    elif "scenario" not in kw:
        kw["configuration"] = BOUNDED
    for key in ("protocol", "reward"):
        if getattr(args, key, None) is not None:
            kw[key] = getattr(args, key)
    if getattr(args, "rest", None) is not None:
        kw["rest_seconds"] = float(args.rest)
    try:
        PikeNCPGEnv(**kw)  # the settings checked before anything runs; it builds no FMU
    except ValueError as e:
        raise InputError(f"{' '.join(_flags(kw))}: {e}") from None
    return kw


def _flags(kw: dict[str, Any]) -> list[str]:
    names = {"configuration": "--configuration", "protocol": "--protocol", "reward": "--reward",
             "rest_seconds": "--rest", "scenario": "--scenario"}
    return [f"{names[k]} {v}" for k, v in kw.items() if k in names]


def env_settings(kw: dict[str, Any]) -> dict[str, str]:
    """What an output records of the env it optimised in: configuration, protocol, reward name."""
    env = PikeNCPGEnv(**kw)  # its settings only: it builds no FMU
    return {"configuration": env.model_configuration, "protocol": env.protocol, "reward_name": env.reward}


def env_id_of(kw: dict[str, Any]) -> str:
    """The registered id of the env's keyword arguments: the bounded one, else the paper's
    (which also takes a scenario: it names its own configuration)."""
    return ENV_ID_DEFAULT if kw.get("configuration") == BOUNDED else ENV_ID_PAPER
