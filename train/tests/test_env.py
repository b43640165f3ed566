"""The binding as the trainer uses it: PettingZoo's API test, batched stepping, determinism."""

import numpy as np
from pettingzoo.test import parallel_api_test

import reforest_train
from reforest_train import VecEnv, parallel_env
from reforest_train.observation import CAMERA_SHAPE, VECTOR_LEN


def test_layout_is_paper_v1():
    assert reforest_train.OBSERVATION_LAYOUT == "paper-v1"


def test_pettingzoo_parallel_api():
    env = parallel_env(seed=3, drones=3, difficulty=3, episode_steps=60)
    parallel_api_test(env, num_cycles=100)


def test_batched_steps_are_deterministic_and_shaped():
    def rollout():
        env = VecEnv(seeds=[3, 4], worlds=2, drones=3, difficulty=3, episode_steps=50)
        camera, vector = env.reset()
        assert camera.shape == (6, *CAMERA_SHAPE) and vector.shape == (6, VECTOR_LEN)
        rng = np.random.default_rng(0)
        total = 0.0
        for _ in range(60):
            c = rng.uniform(-1, 1, (6, 3)).astype(np.float32)
            c[:, 2] = 1.0
            d = rng.integers(0, 2, (6, 2))
            camera, vector, reward, term, trunc = env.step(c, d)
            total += float(reward.sum())
        return camera, vector, total

    a, b = rollout(), rollout()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_bad_action_shapes_are_refused():
    env = VecEnv(seeds=[3], worlds=1, drones=2, difficulty=3, episode_steps=10)
    env.reset()
    try:
        env.step(np.zeros((3, 3)), np.zeros((2, 2)))
    except ValueError as e:
        assert "expected (2, 3)" in str(e)
    else:
        raise AssertionError("a wrong shape was accepted")


def test_a_truncated_episode_hands_back_the_observation_it_ended_on():
    def env_of(episode_steps):
        env = VecEnv(seeds=[3, 4], worlds=1, drones=2, difficulty=3, episode_steps=episode_steps)
        env.reset()
        return env

    short, long = env_of(150), env_of(400)
    action = (np.tile([[0.6, 0.2, 0.3]], (2, 1)).astype(np.float32), np.zeros((2, 2), np.int64))
    for _ in range(150):
        _, _, _, _, trunc = short.step(*action)
        camera, vector, _, _, _ = long.step(*action)
    assert trunc.all()
    f_camera, f_vector, f_active, f_pots = short.final_observations()
    assert f_active.all() and np.array_equal(f_active, long.active)
    assert np.array_equal(f_camera, camera) and np.array_equal(f_vector, vector)
    assert np.array_equal(f_pots["planting"], long.potentials()["planting"])
    short.step(*action)
    f_camera, f_vector, f_active, _ = short.final_observations()
    assert not f_active.any() and not f_vector.any() and not f_camera.any()
