"""Shared helpers for the env tests: gymnasium references and the error metric."""

import math

import gymnasium
import numpy as np
import pytest

GYM_IDS = {"cartpole": "CartPole-v1", "swimmer": "Swimmer-v5", "reacher": "Reacher-v5"}


def rel_err(a, b):
    """Elementwise |a - b| / max(|b|, 1): relative for large values, absolute near 0."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.abs(a - b) / np.maximum(np.abs(b), 1.0)


def make_gym(name):
    """The unwrapped gymnasium env (no time limit), CartPole at the paper's 15 degrees."""
    env = gymnasium.make(GYM_IDS[name]).unwrapped
    if name == "cartpole":
        env.theta_threshold_radians = 15 * 2 * math.pi / 360
    return env


def gym_set_physics(gym_env, name, physics):
    physics = np.asarray(physics, np.float64)
    if name == "cartpole":
        gym_env.state = physics.copy()
        gym_env.steps_beyond_terminated = None
    else:
        nq = gym_env.model.nq
        gym_env.set_state(physics[:nq].copy(), physics[nq:].copy())


def gym_physics(gym_env, name):
    if name == "cartpole":
        return np.array(gym_env.state, np.float64)
    return gym_env.state_vector().copy()


def gym_step(gym_env, name, action_index, action_values):
    """Steps gymnasium with our action index; returns (full obs float64, reward, terminated, info)."""
    if name == "cartpole":
        obs, r, term, _, info = gym_env.step(int(action_index))
        # gymnasium returns a float32 copy of its float64 state: compare the state itself.
        return np.array(gym_env.state, np.float64), float(r), bool(term), info
    obs, r, term, _, info = gym_env.step(np.asarray(action_values[action_index], np.float64))
    return np.asarray(obs, np.float64), float(r), bool(term), info


@pytest.fixture(scope="session")
def np_rng():
    return np.random.default_rng(0)
