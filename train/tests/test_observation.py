"""The observation layout's names, as the binding exports them from the Rust builder, checked
against what real observations hold: each name must point at the feature it says."""

import numpy as np

import reforest_train
from reforest_train import VecEnv, observation as ob
from reforest_train.observation import (AGL, BATTERY, CAMERA_PIXELS, CAMERA_SHAPE,
                                        CURRENT_FRAME, FEATURES, FRAME_FEATURES, FRAME_STACK,
                                        HAS_SEED, INBOX, VECTOR_LEN, current, current_slice)


def test_names_are_unique_and_cover_the_frame():
    assert ob.LAYOUT == reforest_train.OBSERVATION_LAYOUT == "paper-v1"
    assert sorted(FEATURES.values()) == list(range(FRAME_FEATURES))
    assert len(FEATURES) == FRAME_FEATURES  # a dict would hide a repeated name: count them
    assert (FRAME_FEATURES, FRAME_STACK, VECTOR_LEN) == (15, 2, 30)  # DESIGN.md's sizes
    assert VECTOR_LEN == FRAME_FEATURES * FRAME_STACK
    assert CURRENT_FRAME == VECTOR_LEN - FRAME_FEATURES
    assert CAMERA_SHAPE == (1, 16, 16) and np.prod(CAMERA_SHAPE) == CAMERA_PIXELS
    for part in ("position", "heading", "station", "inbox"):
        idx = [FEATURES[f"{part}_{axis}"] for axis in ("east", "north", "up")]
        assert idx == list(range(idx[0], idx[0] + 3)), part
    assert INBOX == current_slice("inbox_east", "inbox_up")
    assert (HAS_SEED, BATTERY, AGL) == (current("has_seed"), current("battery"), current("agl"))


def fly(env, steps, forward=1.0, climb=1.0, drop=0):
    c = np.tile(np.float32([forward, 0.0, climb]), (env.num_agents, 1))
    d = np.zeros((env.num_agents, 2), np.int64)
    d[:, 0] = drop
    out = None
    for _ in range(steps):
        out = env.step(c, d)
    return out[1]


def until_active(env, limit=400):
    """Hovers until every agent decides (bring-up and the autopilot's take-off done)."""
    for _ in range(limit):
        v = fly(env, 1, forward=0.0, climb=0.0)
        if env.active.all():
            return v
    raise AssertionError(f"not all agents flying after {limit} steps: {env.active}")


def test_names_point_at_their_features_in_real_observations():
    env = VecEnv(seeds=[5], worlds=1, drones=4, difficulty=3, communication=False,
                 episode_steps=1000)
    camera, v = env.reset()
    assert v.shape == (4, VECTOR_LEN) and not env.active.any(), "powered up, not flying yet"
    assert np.all(v == 0.0) and np.all(camera == 0.0), "an inactive agent sees zeros"
    v0 = until_active(env)
    assert np.all(v0[:, :CURRENT_FRAME] == 0.0), "the older frame is zeros in a new flight"
    assert np.all(v0[:, HAS_SEED] == 1.0), "every drone takes off with a seed"
    # Bring-up and take-off cost about a tenth of the charge (the vehicle drains from power-on).
    assert np.all((v0[:, BATTERY] > 0.8) & (v0[:, BATTERY] < 1.0)), "most of the battery left"
    assert np.allclose(v0[:, AGL] * ob.HEIGHT_SCALE_M, 20.0, atol=1.5), "the 20 m take-off"
    heading = v0[:, current("heading_east"):current("heading_up") + 1]
    assert np.allclose(np.linalg.norm(heading, axis=1), 1.0, atol=1e-5), "a unit vector"
    assert np.all(heading[:, 2] == 0.0), "level"
    station = v0[:, current_slice("station_east", "station_north")] * ob.POSITION_SCALE_M
    assert np.all(np.linalg.norm(station, axis=1) < 10.0), "took off next to the station"
    # The drones spawn on a ring facing outward: the station lies behind them.
    assert np.all((heading[:, :2] * station).sum(axis=1) < 0.0)

    v1 = fly(env, 30)
    v2 = fly(env, 1)
    assert np.array_equal(v2[:, :FRAME_FEATURES], v1[:, CURRENT_FRAME:]), "[t-1 | t]"
    assert np.all(v2[:, AGL] > v0[:, AGL] + 0.03), "climbed"
    assert np.all(v2[:, BATTERY] < v0[:, BATTERY]) and np.all(v2[:, BATTERY] > 0.0)
    assert np.all(v2[:, HAS_SEED] == 1.0)
    assert np.all(v2[:, INBOX] == 0.0), "no radio, empty inbox"
    away = np.linalg.norm(v2[:, current_slice("station_east", "station_north")], axis=1)
    assert np.all(away * ob.POSITION_SCALE_M > 10.0), "flown off the pad"

    drops_before = sum(c["drops"] for c in env.counters()[0])
    v3 = fly(env, 1, drop=1)
    assert set(np.unique(v3[:, HAS_SEED])) <= {0.0, 1.0}
    dropped = int((v3[:, HAS_SEED] == 0.0).sum())
    assert dropped == sum(c["drops"] for c in env.counters()[0]) - drops_before == 4
    assert np.array_equal(v3[:, FEATURES["has_seed"]], v2[:, HAS_SEED]), "older frame: had one"
