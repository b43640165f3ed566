"""Reforest swarm training binding.

`VecEnv` steps many worlds x drones per call on numpy arrays (no per-drone Python loop);
`ReforestParallelEnv` is the PettingZoo parallel API over one world. Both run the Rust world
and the agent's own `paper-v1` observation builder (the function the drone runs in SITL).
`observation` names the layout's indices and sizes, as the Rust builder defines them.
"""

from ._native import OBSERVATION_FEATURES, OBSERVATION_LAYOUT
from . import observation
from .vec_env import VecEnv
from .pettingzoo_env import ReforestParallelEnv, parallel_env

__all__ = ["OBSERVATION_FEATURES", "OBSERVATION_LAYOUT", "observation", "VecEnv",
           "ReforestParallelEnv", "parallel_env"]
