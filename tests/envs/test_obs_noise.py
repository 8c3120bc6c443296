"""Observation noise: none at sigma = 0, the stated scale at sigma > 0, deterministic per key."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import make_obs_scale
from rpsr_jax import envs
from rpsr_jax.envs.obs_scale import OBS_SCALE


def _rollout(env, key, steps=300):
    """A VectorEnv rollout of random actions: (obs, terminal_obs, full_obs, reward, done) per step."""
    venv = envs.VectorEnv(env, 4)
    k_reset, k_act = jax.random.split(key)

    def body(s, k):
        a = jax.random.randint(k, (4,), 0, env.n_actions, dtype=jnp.int32)
        s = venv.step(s, a)
        i = s.info
        return s, (s.obs, i["terminal_obs"], i["terminal_full_obs"], s.reward, s.done)

    return jax.jit(lambda: jax.lax.scan(body, venv.reset(k_reset), jax.random.split(k_act, steps))[1])()


def test_zero_noise_is_the_noiseless_env():
    env = envs.make("cartpole")
    quiet = envs.make("cartpole", obs_noise=0.0)
    zero = env.with_obs_noise(0.0)
    key = jax.random.PRNGKey(3)
    want = _rollout(env, key)
    for other in (quiet, zero):
        for a, b in zip(want, _rollout(other, key)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert "noise_key" not in other.reset(key).info


@pytest.mark.parametrize("sigma", [0.1, 0.3])
def test_noise_has_the_stated_scale_and_leaves_the_true_state(sigma):
    clean, noisy = envs.make("cartpole"), envs.make("cartpole", obs_noise=sigma)
    key = jax.random.PRNGKey(0)
    c_obs, c_term, c_full, c_rew, c_done = _rollout(clean, key, 2000)
    n_obs, n_term, n_full, n_rew, n_done = _rollout(noisy, key, 2000)
    # The physics, rewards and termination are the noiseless env's, step for step.
    np.testing.assert_array_equal(np.asarray(c_full), np.asarray(n_full))
    np.testing.assert_array_equal(np.asarray(c_rew), np.asarray(n_rew))
    np.testing.assert_array_equal(np.asarray(c_done), np.asarray(n_done))
    # What is observed is the true observation plus noise of sigma * scale per component.
    idx = list(noisy.obs_indices)
    noise = np.asarray(n_term - c_term, np.float64).reshape(-1, len(idx))
    want = sigma * np.asarray(OBS_SCALE["cartpole"])[idx]
    n = noise.shape[0]  # 8000 draws per component: the sample std is within 4 % of the true one
    np.testing.assert_allclose(noise.std(axis=0), want, rtol=0.04)
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=4 * want.max() / np.sqrt(n))
    # Reset observations are noisy too, and every step's draw is new.
    assert not np.array_equal(np.asarray(c_obs), np.asarray(n_obs))
    assert len(np.unique(noise[:, 0])) > 0.99 * n


def test_same_key_same_noise_and_keys_differ():
    env = envs.make("cartpole", obs_noise=0.3)
    a = _rollout(env, jax.random.PRNGKey(5))
    b = _rollout(env, jax.random.PRNGKey(5))
    c = _rollout(env, jax.random.PRNGKey(6))
    np.testing.assert_array_equal(np.asarray(a[1]), np.asarray(b[1]))
    assert not np.array_equal(np.asarray(a[1]), np.asarray(c[1]))


def test_exploration_sees_the_noise():
    key = jax.random.PRNGKey(1)
    clean = envs.random_episodes(envs.make("cartpole"), key, 8, 30)
    noisy = envs.random_episodes(envs.make("cartpole", obs_noise=0.1), key, 8, 30)
    np.testing.assert_array_equal(np.asarray(clean.lengths), np.asarray(noisy.lengths))
    valid = np.arange(30)[None, :] < np.asarray(clean.lengths)[:, None]
    diff = np.asarray(noisy.obs - clean.obs)[valid]
    assert np.all(np.abs(diff).sum(axis=-1) > 0)


def test_bad_noise_and_missing_key_are_refused():
    env = envs.make("cartpole")
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="obs_noise"):
            env.with_obs_noise(bad)
    noisy = env.with_obs_noise(0.1)
    with pytest.raises(ValueError, match="needs a key"):
        noisy.from_physics(jnp.zeros(4))
    s = noisy.from_physics(jnp.zeros(4), jax.random.PRNGKey(0))
    assert float(jnp.abs(s.obs).sum()) > 0


def test_obs_scale_is_current_for_cartpole():
    assert make_obs_scale.main(["--check", "cartpole"]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("task", ["swimmer", "reacher"])
def test_obs_scale_is_current_for_mujoco(task):
    assert make_obs_scale.main(["--check", task]) == 0
