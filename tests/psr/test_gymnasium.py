"""psr.gymnasium's wrappers: the filter states of psr.filter_episodes, step by step, with resets and autoresets.

One small model, fitted on a few random CartPole-v1 episodes (`psr.collect`),
serves every test: the wrappers must reproduce `filter_episodes` on the
trajectories they stepped through, whatever the model's quality.
"""

import warnings

import gymnasium
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from rpsr_jax import psr
from rpsr_jax.psr.gymnasium import PSRObservation, PSRVectorObservation

CONFIG = psr.PSRConfig(
    p=5, K_h=6, K_o=6, K_a=2, K_fo=6, K_fa=2, K_efo=8, K_efa=4, K_oo=8, num_rff=40, past_len=2, fut_len=2
)
P = CONFIG.p
TOL = dict(rtol=1e-4, atol=1e-5)  # float32: a recursive scan against single jitted steps


@pytest.fixture(scope="module")
def model():
    obs, act, lengths = psr.collect(gymnasium.make("CartPole-v1"), 40, seed=0)
    return psr.fit(jax.random.key(0), obs, act, lengths, CONFIG)


def _states(model, episodes):
    """filter_episodes' states of [(obs [T, 4], actions [T] ints, a_0 unused)], one array [T, p] an episode."""
    t_max = max(len(o) for o, _ in episodes)
    obs = np.zeros((len(episodes), t_max, 4), np.float32)
    act = np.zeros((len(episodes), t_max, 2), np.float32)
    for n, (o, a) in enumerate(episodes):
        obs[n, : len(o)] = o
        act[n, 1 : len(o)] = np.eye(2)[a[1:]]
    lengths = np.array([len(o) for o, _ in episodes], np.int32)
    out = np.asarray(psr.filter_episodes(model, obs, act, lengths).states)
    return [out[n, : lengths[n]] for n in range(len(episodes))]


def test_single_env_states_equal_filter_episodes_and_reset_restarts(model):
    env = PSRObservation(gymnasium.make("CartPole-v1"), model, include_obs=True)
    assert env.observation_space.shape == (P + 4,) and env.observation_space.dtype == np.float32
    rng = np.random.default_rng(0)
    episodes, seen = [], []
    for n in range(4):
        x, _ = env.reset(seed=10 + n)
        rows, acts = [x], [0]
        for _ in range(rng.integers(5, 40)):  # some episodes end, the others are cut by a reset mid-episode
            a = int(rng.integers(2))
            x, _, term, trunc, _ = env.step(a)
            rows.append(x)
            acts.append(a)
            if term or trunc:
                break
        rows = np.array(rows)
        assert rows.dtype == np.float32 and rows.shape[1] == P + 4
        episodes.append((rows[:, P:], np.array(acts)))
        seen.append(rows[:, :P])
    for q, want in zip(seen, _states(model, episodes)):
        np.testing.assert_allclose(q, want, **TOL)
    # the first state is init(model, o_0), and a reset with the same seed starts the same way
    x0, _ = env.reset(seed=10)
    np.testing.assert_allclose(x0[:P], np.asarray(psr.init(model, x0[P:])), **TOL)
    np.testing.assert_array_equal(x0, np.concatenate([seen[0][0], episodes[0][0][0]]))


def test_collect_and_the_wrapper_see_the_same_episodes(model):
    """The wrapper stepped as collect steps (same seed, same sampler) gives filter_episodes on collect's arrays."""
    obs, act, lengths = psr.collect(gymnasium.make("CartPole-v1"), 3, seed=4)
    want = psr.filter_episodes(model, obs, act, lengths).states
    env = PSRObservation(gymnasium.make("CartPole-v1"), model, include_obs=True)
    sampler = gymnasium.make("CartPole-v1").action_space
    sampler.seed(4)
    for n in range(3):
        rows = [env.reset(seed=4)[0] if n == 0 else env.reset()[0]]
        done = False
        while not done:
            x, _, term, trunc, _ = env.step(sampler.sample())
            rows.append(x)
            done = term or trunc
        rows = np.array(rows)
        assert len(rows) == lengths[n]
        np.testing.assert_array_equal(rows[:, P:], obs[n, : lengths[n]])
        np.testing.assert_allclose(rows[:, :P], want[n, : lengths[n]], **TOL)


def test_one_compile_per_wrapper(model):
    env = PSRObservation(gymnasium.make("CartPole-v1"), model)
    env.reset(seed=0)
    env.step(0)
    env.step(1)
    env.reset()
    env.step(np.int64(1))
    assert env._step._cache_size() == 1 and env._start._cache_size() == 1
    venv = PSRVectorObservation(gymnasium.make_vec("CartPole-v1", num_envs=3), model)
    venv.reset(seed=0)
    for _ in range(30):  # autoresets included
        venv.step(venv.action_space.sample())
    assert venv._step._cache_size() == 1 and venv._start._cache_size() == 1


def test_check_env_passes(model):
    env = PSRObservation(gymnasium.make("CartPole-v1"), model, include_obs=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)  # rendering is CartPole's (pygame), not the wrapper's
    allowed = ("is different from the unwrapped version", "minimum value is -infinity", "maximum value is infinity")
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in allowed)]
    assert not unexpected, unexpected
    low, high = env.observation_space.low, env.observation_space.high
    assert np.all(np.isinf(low[:P])) and low[P] == -4.8 and high[P + 2] == pytest.approx(0.2095 * 2, rel=1e-3)


def _vector_run(model, venv_raw, steps, seed):
    """Step a PSRVectorObservation(include_obs=True); returns per step (x [n, p + 4], actions, ended)."""
    venv = PSRVectorObservation(venv_raw, model, include_obs=True)
    assert venv.single_observation_space.shape == (P + 4,)
    assert venv.observation_space.shape == (venv.num_envs, P + 4)
    x, _ = venv.reset(seed=seed)
    sampler = venv.action_space
    sampler.seed(seed)
    log = [(x, None, np.zeros(venv.num_envs, bool))]
    for _ in range(steps):
        a = sampler.sample()
        x, _, term, trunc, _ = venv.step(a)
        assert x.dtype == np.float32 and x.shape == (venv.num_envs, P + 4)
        log.append((x, a, term | trunc))
    return venv, log


def test_vector_env_states_equal_filter_episodes_across_autoresets(model):
    make = lambda: gymnasium.make("CartPole-v1", max_episode_steps=15)  # noqa: E731
    venv, log = _vector_run(model, SyncVectorEnv([make] * 3), 60, seed=2)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    restarts = 0
    for i in range(3):
        episodes, seen, rows, acts = [], [], [log[0][0][i]], [0]
        for t in range(1, len(log)):
            x, a, ended = log[t]
            if log[t - 1][2][i]:  # next-step autoreset: this step's observation starts a new episode
                episodes.append((np.array(rows)[:, P:], np.array(acts)))
                seen.append(np.array(rows)[:, :P])
                rows, acts = [x[i]], [0]
                restarts += 1
            else:
                rows.append(x[i])
                acts.append(int(a[i]))
        for q, want in zip(seen, _states(model, episodes)):
            np.testing.assert_allclose(q, want, **TOL)
    assert restarts >= 6  # episodes of at most 15 steps in 60


def test_an_autoreset_restarts_only_that_sub_envs_filter(model):
    make = lambda: gymnasium.make("CartPole-v1", max_episode_steps=15)  # noqa: E731
    _, log = _vector_run(model, SyncVectorEnv([make] * 4), 40, seed=3)
    init = jax.jit(lambda o: psr.init(model, o))
    update = jax.jit(lambda q, a, o: psr.update(model, q, a, o))
    checked = 0
    for t in range(1, len(log)):
        (x_prev, _, ended_prev), (x, a, _) = log[t - 1], log[t]
        for i in range(4):
            q_prev, q, o = x_prev[i, :P], x[i, :P], x[i, P:]
            if ended_prev[i]:
                want = init(o)
                checked += 1
            else:
                want = update(q_prev, np.eye(2, dtype=np.float32)[a[i]], o)
            np.testing.assert_allclose(q, np.asarray(want), **TOL)
    assert checked >= 4
    assert any(log[t][2].any() and not log[t][2].all() for t in range(len(log)))  # some steps end some sub-envs


def test_disabled_autoreset_reset_mask_restarts_only_the_masked(model):
    make = lambda: gymnasium.make("CartPole-v1")  # noqa: E731
    venv = PSRVectorObservation(SyncVectorEnv([make] * 3, autoreset_mode=AutoresetMode.DISABLED), model, True)
    venv.reset(seed=0)
    for a in ([0, 1, 0], [1, 1, 0]):
        x, *_ = venv.step(np.array(a))
    mask = np.array([False, True, False])
    options = {"reset_mask": mask}
    y, _ = venv.reset(options=options)
    assert "reset_mask" in options  # the caller's options are left alone
    np.testing.assert_array_equal(y[~mask], x[~mask])
    np.testing.assert_allclose(y[1, :P], np.asarray(psr.init(model, y[1, P:])), **TOL)
    assert not np.allclose(y[1], x[1])


def test_refusals(model):
    cartpole = gymnasium.make("CartPole-v1")
    with pytest.raises(TypeError, match=r"PSRObservation: env must be a gymnasium.Env \(a VectorEnv takes"):
        PSRObservation(gymnasium.make_vec("CartPole-v1", num_envs=2), model)
    with pytest.raises(TypeError, match=r"PSRVectorObservation: env must be a gymnasium.vector.VectorEnv"):
        PSRVectorObservation(cartpole, model)
    with pytest.raises(TypeError, match=r"PSRObservation: model must be an RPSRModel"):
        PSRObservation(cartpole, {"q0": 0})
    with pytest.raises(ValueError, match=r"PSRObservation: model was fitted on d_o = 4 .* env's are 3"):
        PSRObservation(gymnasium.make("Pendulum-v1"), model)
    with pytest.raises(ValueError, match=r"PSRObservation: model was fitted on d_a = 2 .* have 3 \(pass the"):
        PSRObservation(cartpole, model, action_table=np.eye(2, 3))
    with pytest.raises(
        ValueError, match=r"PSRVectorObservation: env.metadata\['autoreset_mode'\] is .*SAME_STEP; handled"
    ):
        PSRVectorObservation(SyncVectorEnv([lambda: gymnasium.make("CartPole-v1")], autoreset_mode="SameStep"), model)
    with pytest.raises(RuntimeError, match=r"PSRObservation: call reset before step"):
        PSRObservation(cartpole, model).step(0)
