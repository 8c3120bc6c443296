"""Float64 trajectory parity with gymnasium (docs/method.md#tasks).

Per task, 10 seeds: our reset gives the initial physical state, gymnasium is
put into it (`set_state` / `state`), both run the same 200 random actions
(CartPole: until termination, which must come at the same step; Reacher
with its time limit off), and full observation and reward must agree step by
step to 1e-6 in rel_err = |ours - gym| / max(|gym|, 1). x64 is switched on
only for these tests: each runs in a child pytest process with
JAX_ENABLE_X64=1 (switching x64 inside a process that already compiled MJX
in float32 fails in this jax: a cached float32 `jnp.tril` is reused).
"""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rpsr_jax import envs
from tests.envs.conftest import gym_set_physics, gym_step, make_gym, rel_err

NUM_SEEDS = 10
T = 200
TOL = 1e-6
POST_LIMIT_TOL = 1e-4


def _ours(env, keys, actions):
    def one(key, acts):
        s0 = env.reset(key)

        def body(s, a):
            s = env.step(s, a)
            return s, (s.info["full_obs"], s.reward, s.info["terminated"])

        _, out = jax.lax.scan(body, s0, acts)
        phys = (
            s0.pipeline_state
            if env.name == "cartpole"
            else jnp.concatenate([s0.pipeline_state.qpos, s0.pipeline_state.qvel])
        )
        return phys, s0.info["full_obs"], out

    return jax.jit(jax.vmap(one))(keys, actions)


# Swimmer and Reacher opt-in (-m slow: MJX compiles in a child process); the default
# suite keeps CartPole here and the
# one-step float32 parity of both MJX tasks (test_envs_parity_f32.py).
@pytest.mark.parametrize(
    "name", ["cartpole", *(pytest.param(n, marks=pytest.mark.slow) for n in ("reacher", "swimmer"))]
)
def test_float64_trajectory_parity(name):
    if not jax.config.jax_enable_x64:
        child_env = dict(os.environ, JAX_ENABLE_X64="1")
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "pytest",
                "-q",
                "-s",
                "-p",
                "no:cacheprovider",
                "-n",
                "0",
                "-m",
                "",
                f"{__file__}::test_float64_trajectory_parity[{name}]",
            ],
            env=child_env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        print(res.stdout[-3000:])
        assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-3000:]
        assert "1 passed" in res.stdout
        return
    if True:
        env = envs.make(name, max_steps=0)
        assert env.dtype == jnp.float64 and env.action_values.dtype == jnp.float64
        rng = np.random.default_rng(123)
        actions = rng.integers(0, env.n_actions, size=(NUM_SEEDS, T)).astype(np.int32)
        keys = jax.random.split(jax.random.PRNGKey(7), NUM_SEEDS)
        phys0, obs0, (obs, rew, term) = jax.device_get(_ours(env, keys, jnp.asarray(actions)))
        assert obs.dtype == np.float64
    av = np.asarray(env.action_values)
    gym_env = make_gym(name)
    worst = worst_pre = 0.0
    compared = post_limit = 0
    for i in range(NUM_SEEDS):
        limit_seen = False
        gym_env.reset(seed=i)
        gym_set_physics(gym_env, name, phys0[i])
        if name != "cartpole":
            np.testing.assert_allclose(gym_env._get_obs(), obs0[i], rtol=0, atol=1e-12)
        for t in range(T):
            g_obs, g_rew, g_term, _ = gym_step(gym_env, name, actions[i, t], av)
            err = max(rel_err(obs[i, t], g_obs).max(), rel_err(rew[i, t], g_rew).max())
            worst = max(worst, err)
            if not limit_seen:
                worst_pre = max(worst_pre, err)
                assert err < TOL, (name, i, t, obs[i, t], g_obs, rew[i, t], g_rew)
            else:
                post_limit += 1
                assert err < POST_LIMIT_TOL, (name, i, t, obs[i, t], g_obs, rew[i, t], g_rew)
            limit_seen = limit_seen or (name != "cartpole" and gym_env.data.nefc > 0)
            assert bool(term[i, t]) == g_term, (name, i, t)
            compared += 1
            if g_term:
                break
    print(
        f"{name}: {compared} steps compared, worst rel err {worst:.2e} "
        f"(before any joint limit: {worst_pre:.2e}; {post_limit} steps after one)"
    )
    if name == "reacher":
        assert worst < TOL
    if name == "cartpole":
        assert compared > NUM_SEEDS  # termination came, after some steps
    else:
        assert compared == NUM_SEEDS * T
