"""Gymnasium environments of RoboFish (registered on import of `robofish_cosim`).

| id | configuration | protocol, reward (defaults) |
|---|---|---|
| `RoboFish/PikeNCPG-bounded-v0` | "bounded" (the default everywhere) | "robot", "sustained" |
| `RoboFish/PikeNCPG-paper-v0` | "paper" (the paper reproduction) | "paper", "paper" (eq. 14) |
| `RoboFish/PikeNCPG-v1` | alias of `RoboFish/PikeNCPG-bounded-v0` | |
| `RoboFish/PikeNCPG-v0` | alias of `RoboFish/PikeNCPG-paper-v0` | |

The env is `pike_ncpg.PikeNCPGEnv` (its docstring: spaces, reward, reset, arguments); its parts:
the co-simulation it swims (`cosimulation`), its rewards and best record (`scoring`), its
`render()` (`rendering`, drawing with `frame`).  `vector.PikeNCPGVectorEnv`: N of them in one
process, their fish stepped together (`gymnasium.make_vec(id, num_envs)` makes it; the
same results as `vectorization_mode="sync"`, faster).
"""
from .pike_ncpg import PROTOCOLS, PikeNCPGEnv
from ..task.objective import REWARDS, action_meaning, apply_action, feasible, observation_of, reward_of, step_reward
from ..task.paper import ENV_ID, ENV_ID_BOUNDED, ENV_ID_DEFAULT, ENV_ID_PAPER, ENV_IDS

__all__ = ["ENV_ID", "ENV_ID_BOUNDED", "ENV_ID_DEFAULT", "ENV_ID_PAPER", "ENV_IDS", "PROTOCOLS", "PikeNCPGEnv",
           "REWARDS", "action_meaning", "apply_action", "feasible", "observation_of", "reward_of",
           "step_reward", "register"]


def register() -> None:
    import gymnasium
    for env_id, configuration in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            # the paper ids take no kwargs (a scenario may then be given: it names its own configuration)
            gymnasium.register(id=env_id, entry_point="robofish_cosim.envs:PikeNCPGEnv", max_episode_steps=30,
                               vector_entry_point="robofish_cosim.envs.vector:PikeNCPGVectorEnv",
                               kwargs={} if configuration == "paper" else {"configuration": configuration})
