"""PettingZoo parallel API over one world of the batched env."""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .observation import LAYOUT, vector_len
from .vec_env import CAMERA_SHAPE, VecEnv


def parallel_env(**kwargs):
    return ReforestParallelEnv(**kwargs)


class ReforestParallelEnv(ParallelEnv):
    """One world, one agent per drone (``drone_0`` ...).

    Observation: ``{"camera": float32[1,16,16], "vector": float32[30]}`` (``layout``
    "paper-v1"; "paper-v2": float32[48]); action:
    ``{"continuous": float32[3] in -1..1, "discrete": int64[2]}`` (drop seed, save location).
    Each action is the agent's GUIDED setpoint to its simulated ArduCopter, as in SITL;
    ``infos[agent]["active"]`` says whether the agent decides on its observation (false while
    it brings the vehicle up or the autopilot flies it home and lands; its observation is
    zeros and its action ignored). An agent whose drone runs out of energy or crashes is
    terminated and leaves the episode (the drone stays down); the episode is truncated after
    ``episode_steps`` steps.
    """

    metadata = {"name": "reforest_v0", "render_modes": []}

    def __init__(self, seed=0, drones=10, difficulty=5, communication=True, episode_steps=5000,
                 layout=LAYOUT):
        self._seed = seed
        # A terminated agent leaves the episode: its drone stays down (no respawn).
        self._cfg = dict(drones=drones, difficulty=difficulty, communication=communication,
                         episode_steps=episode_steps, respawn=False, layout=layout)
        self._vec = VecEnv(seeds=[seed], worlds=1, **self._cfg)
        self.possible_agents = [f"drone_{i}" for i in range(drones)]
        self.agents = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return spaces.Dict({
            "camera": spaces.Box(0.0, 1.0, CAMERA_SHAPE, np.float32),
            "vector": spaces.Box(-np.inf, np.inf, (vector_len(self._cfg["layout"]),), np.float32),
        })

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return spaces.Dict({
            "continuous": spaces.Box(-1.0, 1.0, (3,), np.float32),
            "discrete": spaces.MultiDiscrete([2, 2]),
        })

    def _obs(self, camera, vector, agents):
        return {a: {"camera": camera[self._index[a]], "vector": vector[self._index[a]]}
                for a in agents}

    def reset(self, seed=None, options=None):
        if seed is not None and seed != self._seed:
            self._seed = seed
            self._vec = VecEnv(seeds=[seed], worlds=1, **self._cfg)
        camera, vector = self._vec.reset()
        self.agents = list(self.possible_agents)
        return self._obs(camera, vector, self.agents), self._infos(self.agents)

    def _infos(self, agents):
        # "active": whether this agent decides on its observation (the agent core lets the
        # policy fly); the actions of inactive agents are ignored.
        return {a: {"active": bool(self._vec.active[self._index[a]])} for a in agents}

    def step(self, actions):
        n = len(self.possible_agents)
        cont = np.zeros((n, 3), np.float32)
        disc = np.zeros((n, 2), np.int64)
        for a, act in actions.items():
            i = self._index[a]
            cont[i] = act["continuous"]
            disc[i] = act["discrete"]
        camera, vector, reward, terminated, truncated = self._vec.step(cont, disc)
        live = list(self.agents)
        obs = self._obs(camera, vector, live)
        rewards = {a: float(reward[self._index[a]]) for a in live}
        terms = {a: bool(terminated[self._index[a]]) for a in live}
        truncs = {a: bool(truncated[self._index[a]]) for a in live}
        infos = self._infos(live)
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos
