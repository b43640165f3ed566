"""Batched env over numpy arrays: N = worlds x drones agents, agent k = world * drones + drone."""

from __future__ import annotations

import numpy as np

from . import _native
# The layout's sizes and indices, from the Rust builder (re-exported: ppo and the tests use them).
from .observation import CAMERA_SHAPE, HAS_SEED, INBOX, LAYOUT, VECTOR_LEN, vector_len  # noqa: F401

#: The paper's world: the station at least this far from any tree, m (where a curriculum ends).
STATION_TREE_CLEARANCE_M: float = _native.STATION_TREE_CLEARANCE_M
#: The paper's world: a seedless drone is serviced at most this high above the pad, m.
STATION_SERVICE_MAX_AGL_M: float = _native.STATION_SERVICE_MAX_AGL_M

#: How the Rust module was compiled, "release" or "debug" (`maturin develop` without
#: `--release`: the env steps two to three times slower).
BUILD_PROFILE: str = _native.BUILD_PROFILE

#: The shaping potentials ``VecEnv.potentials`` reports, in its columns' order (the Rust
#: ``Env::*_potential``): ``planting`` 1 next to a tree falling to 0 at 200 m; ``homing`` 0
#: with a seed, else 1 on the station falling to 0 at 300 m; ``energy`` the battery's charge;
#: ``homeward`` 0 with a seed, else -1 far away rising to 0 on the station; ``pad`` 1 in the
#: station's service zone falling to 0 at 30 m out or 20 m up, with or without a seed. All
#: are 0 for a drone down for good.
POTENTIALS: tuple[str, ...] = tuple(_native.POTENTIALS)


def _by_name(potentials):
    """[N, len(POTENTIALS)] -> {name: float32 [N]} (copies)."""
    return {name: potentials[:, j].copy() for j, name in enumerate(POTENTIALS)}


class VecEnv:
    """Many worlds of many drones, stepped in one call.

    Observations: ``camera`` float32 [N,1,16,16] (0..1, row 0 forward) and ``vector``
    float32 [N,30] (``layout="paper-v1"``) or [N,48] (``"paper-v2"``: each neighbour's
    message apart, observation.py). Actions: ``continuous`` float32 [N,3] (forward, yaw, climb
    in -1..1) and ``discrete`` int64 [N,2] (drop seed, save location).

    The flight path is SITL's: each action is the agent's GUIDED setpoint to its simulated
    ArduCopter. ``active`` bool [N], set by every ``reset`` and ``step``, says which agents
    decide on the observations just returned: an agent is inactive while it brings its vehicle
    up (streams, GUIDED, arm, take-off to 20 m), once it has landed (a station service, or the
    end of the autopilot's battery RTL) and once it is down for good; its observation is zeros,
    its action is ignored, and its rewards still count. While the autopilot flies it home on a
    low battery it still decides, as in SITL: the vehicle in RTL ignores its setpoints, but a
    drop or a save still goes out. A terminated agent (out of energy, crashed) is
    replaced by a fresh drone on the pad that its agent brings up again (``respawn=False``:
    it stays down until the world's episode ends, as in SITL); a truncated world has already
    started its next episode on the next seed: the observation returned is the new episode's
    first, and ``final_observations`` has the one it ended on.
    """

    def __init__(self, seeds=(0,), worlds=1, drones=10, difficulty=5, communication=True,
                 episode_steps=5000, respawn=True, layout=LAYOUT):
        self._env = _native.VecEnv(list(seeds), worlds, drones, difficulty, communication,
                                   episode_steps, respawn, layout)
        self.layout = layout
        self.num_agents = self._env.num_agents
        self.worlds, self.drones = worlds, drones
        n = self.num_agents
        self.camera = np.zeros((n, *CAMERA_SHAPE), np.float32)
        self.vector = np.zeros((n, vector_len(layout)), np.float32)
        self._active = np.zeros(n, np.uint8)
        self.active = np.zeros(n, bool)
        self.reward = np.zeros(n, np.float32)
        self.terminated = np.zeros(n, np.uint8)
        self.truncated = np.zeros(n, np.uint8)
        self._potentials = np.zeros((n, len(POTENTIALS)), np.float32)

    def reset(self):
        """Starts every world's next episode; returns (camera, vector) copies."""
        self._env.reset(self.camera, self.vector, self._active)
        self.active = self._active.astype(bool)
        return self.camera.copy(), self.vector.copy()

    def step(self, continuous, discrete):
        """Returns (camera, vector, reward, terminated, truncated), copies."""
        c = np.ascontiguousarray(continuous, dtype=np.float32)
        d = np.ascontiguousarray(discrete, dtype=np.int64)
        if c.shape != (self.num_agents, 3) or d.shape != (self.num_agents, 2):
            raise ValueError(
                f"actions: continuous {c.shape} and discrete {d.shape}, expected "
                f"({self.num_agents}, 3) and ({self.num_agents}, 2)")
        self._env.step(c, d, self.camera, self.vector, self._active, self.reward,
                       self.terminated, self.truncated)
        self.active = self._active.astype(bool)
        return (self.camera.copy(), self.vector.copy(), self.reward.copy(),
                self.terminated.astype(bool), self.truncated.astype(bool))

    def potentials(self):
        """The shaping potentials of the states the last ``reset`` or ``step`` returned, as
        {name: float32 [N]} (``POTENTIALS``). For potential-based shaping; the env's reward
        never includes them."""
        self._env.potentials(self._potentials)
        return _by_name(self._potentials)

    def final_observations(self):
        """The last observations of the episodes the last ``step`` truncated, as it would have
        returned them had those episodes gone on: (camera, vector, active, potentials as in
        ``potentials``), copies; zeros and inactive for the agents of the other worlds. A
        trainer bootstraps the value of a truncated episode's last state from them."""
        n = self.num_agents
        camera = np.zeros((n, *CAMERA_SHAPE), np.float32)
        vector = np.zeros((n, vector_len(self.layout)), np.float32)
        active = np.zeros(n, np.uint8)
        pots = np.zeros((n, len(POTENTIALS)), np.float32)
        self._env.final_observations(camera, vector, active, pots)
        return camera, vector, active.astype(bool), _by_name(pots)

    def scripted_actions(self):
        """The scripted baseline's (continuous [N,3], discrete [N,2]) for the current observations."""
        c = np.zeros((self.num_agents, 3), np.float32)
        d = np.zeros((self.num_agents, 2), np.int64)
        self._env.scripted_actions(c, d)
        return c, d

    def set_curriculum(self, difficulty, station_clearance_m,
                       service_max_agl_m=STATION_SERVICE_MAX_AGL_M):
        """The world of every episode that starts from now on: terrain difficulty (1..10), the
        station's least distance to any tree (0..300 m; the paper's world: 100) and how high
        above the pad a seedless drone is serviced (0..100 m; the paper's world: 3)."""
        self._env.set_curriculum(int(difficulty), float(station_clearance_m),
                                 float(service_max_agl_m))

    def drops_total(self):
        """Seeds released in every world since the env was made, over all episodes."""
        return self._env.drops_total()

    def seed_of(self, world):
        return self._env.seed_of(world)

    def counters(self):
        """Per world, per drone: the paper's counters since the world's episode began."""
        return self._env.counters()
