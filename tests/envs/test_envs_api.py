"""make(), the action interface, keys, dtypes, brax wrappers, VectorEnv, random_episodes."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_training

from rpsr_jax import envs
from rpsr_jax.envs import VectorEnv, random_episode_sets, random_episodes
from rpsr_jax.envs.wrappers import auto_reset_init, auto_reset_step

# MJX programs take 15-40 s each to compile on 2 CPU cores: the generic
# stepping tests run on CartPole and Reacher (which share every MJX code path
# with Swimmer); Swimmer's variants are opt-in (-m slow). Swimmer's physics is
# covered by the parity tests.
STEP_ENVS = ["cartpole", "reacher", pytest.param("swimmer", marks=pytest.mark.slow)]


# ---------------------------------------------------------------- make() ---


def test_make_static_attributes():
    expect = {
        "cartpole": (2, 1, (0, 2), 4, 200),
        "swimmer": (225, 2, (0, 1, 2), 8, 1000),
        "reacher": (225, 2, (0, 1, 2, 3, 8, 9), 10, 50),
    }
    assert envs.PAPER_TASKS == ("cartpole", "swimmer", "reacher")
    assert envs.ENV_NAMES == envs.PAPER_TASKS + ("popgym",)
    for name, (n, d, idx, full, T) in expect.items():
        env = envs.make(name)
        assert (env.name, env.n_actions, env.act_dim, env.obs_indices, env.full_obs_size, env.max_steps) == (
            name,
            n,
            d,
            idx,
            full,
            T,
        )
        assert env.action_values.shape == (n, d) and env.action_values.dtype == jnp.float32
        assert env.obs_size == len(idx) == env.observation_size
    grid = np.asarray(envs.make("reacher").action_values)
    np.testing.assert_allclose(np.unique(grid), np.arange(-7, 8) * 0.2, atol=1e-6)
    np.testing.assert_allclose(grid[15 * 3 + 5], [-0.8, -0.4], atol=1e-6)  # actuator 0 major


def test_make_authors_presets():
    sw = np.asarray(envs.make("swimmer", actions="authors").action_values)
    assert sw.shape == (64, 2)
    np.testing.assert_allclose(np.unique(sw), 1.2 - 0.4 * np.arange(8)[::-1], atol=1e-6)
    np.testing.assert_allclose(sw[0b101_011], [1.2 - 0.4 * 3, 1.2 - 0.4 * 5], atol=1e-6)
    re = np.asarray(envs.make("reacher", actions="authors").action_values)
    assert re.shape == (64, 2) and (re >= 0).all() and len(np.unique(re)) == 8
    np.testing.assert_allclose(np.asarray(envs.make("cartpole", actions="authors").action_values), [[-1], [1]])


def test_make_obs_mask_and_max_steps():
    assert envs.make("reacher", obs_mask="full").obs_indices == tuple(range(10))
    assert envs.make("swimmer", obs_mask=[7, 0]).obs_indices == (7, 0)
    assert envs.make("cartpole", max_steps=0).max_steps == 0
    assert envs.make("cartpole", max_steps=None).max_steps == 200
    env = envs.make("cartpole", theta_threshold_degrees=12.0, x_threshold=1.0)
    assert env.theta_threshold_radians == 12 * 2 * math.pi / 360 and env.x_threshold == 1.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(name="pendulum"), "valid names: cartpole, swimmer, reacher"),
        (dict(name="cartpole", obs_mask="partial"), "obs_mask must be"),
        (dict(name="cartpole", obs_mask=[0, 4]), r"out of range.*0\.\.3"),
        (dict(name="cartpole", obs_mask=[]), "non-empty"),
        (dict(name="cartpole", obs_mask=[0.5]), "int indices"),
        (dict(name="cartpole", obs_mask=[1, 1]), "repeated"),
        (dict(name="reacher", actions="continuous"), "actions must be one of"),
        (dict(name="reacher", max_steps=-1), "max_steps"),
        (dict(name="reacher", max_steps=2.5), "max_steps"),
    ],
)
def test_make_errors(kwargs, match):
    name = kwargs.pop("name")
    with pytest.raises(ValueError, match=match):
        envs.make(name, **kwargs)


def test_make_unknown_task_kwarg():
    with pytest.raises(TypeError, match="unexpected keyword argument 'gravity'"):
        envs.make("reacher", gravity=3.0)


# --------------------------------------------------------------- actions ---


def test_action_errors_at_trace_time():
    env = envs.make("cartpole")
    s = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(TypeError, match="integer action INDEX"):
        jax.jit(env.step)(s, jnp.float32(1.0))
    with pytest.raises(ValueError, match="scalar action index"):
        jax.jit(env.step)(s, jnp.array([0, 1], jnp.int32))
    with pytest.raises(TypeError, match="integer action INDEX"):
        envs.make("reacher").control(jnp.array([0.3, 0.2]))


def test_out_of_range_indices_are_clipped():
    env = envs.make("reacher")
    av = np.asarray(env.action_values)
    np.testing.assert_array_equal(env.control(jnp.int32(225)), av[-1])
    np.testing.assert_array_equal(env.control(jnp.int32(10_000)), av[-1])
    np.testing.assert_array_equal(env.control(jnp.int32(-4)), av[0])
    np.testing.assert_array_equal(jax.jit(env.control)(jnp.int32(17)), av[17])


# ------------------------------------------------------- keys and states ---


# The MuJoCo tasks' are opt-in for test time; the parity tests reset and step them in the default suite.
@pytest.mark.parametrize(
    "name", ["cartpole"] + [pytest.param(n, marks=pytest.mark.slow) for n in envs.PAPER_TASKS if n != "cartpole"]
)
def test_reset_keys_and_dtypes(name):
    env = envs.make(name)
    reset = jax.jit(jax.vmap(env.reset))
    # Reacher's target statistics below need 4000 states: one batch (one MJX compile), its
    # first 8 for the checks of every task.
    keys = jax.random.split(jax.random.PRNGKey(3), 4000 if name == "reacher" else 8)
    a, b = reset(keys), reset(keys)
    many = a
    a, b = jax.tree.map(lambda x: x[:8], a), jax.tree.map(lambda x: x[:8], b)
    chex_equal = jax.tree.map(lambda x, y: np.testing.assert_array_equal(x, y), a, b)
    del chex_equal
    full = np.asarray(a.info["full_obs"])
    assert full.dtype == np.float32 and a.obs.dtype == np.float32
    assert len({tuple(r) for r in full.round(7)}) == 8  # different keys, different states
    assert a.obs.shape == (8, env.obs_size) and full.shape == (8, env.full_obs_size)
    np.testing.assert_array_equal(a.obs, full[:, list(env.obs_indices)])
    np.testing.assert_array_equal(a.info["steps"], 0)
    for k in ("terminated", "truncation"):
        np.testing.assert_array_equal(a.info[k], 0.0)
    if name == "reacher":  # target uniform in the disk of radius 0.2, zero velocity
        s = many
        tgt = np.asarray(s.pipeline_state.qpos[:, 2:])
        r = np.linalg.norm(tgt, axis=1)
        assert r.max() < 0.2 and abs(np.mean(r < 0.1) - 0.25) < 0.03  # area fraction
        np.testing.assert_array_equal(s.pipeline_state.qvel[:, 2:], 0.0)
        assert np.abs(np.asarray(s.pipeline_state.qpos[:, :2])).max() <= 0.1
    if name == "cartpole":
        assert np.abs(full).max() <= 0.05


# --------------------------------------------------------- brax wrappers ---


# Reacher opt-in (-m slow) for test time (four MJX compiles); CartPole runs by default.
@pytest.mark.parametrize(
    "name",
    ["cartpole", pytest.param("reacher", marks=pytest.mark.slow), pytest.param("swimmer", marks=pytest.mark.slow)],
)
def test_brax_training_wrappers(name):
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    acts = lambda t: jnp.full((3,), t % 2, jnp.int32)
    # Our env has its own time limit: brax's VmapWrapper + AutoResetWrapper suffice.
    env = envs.make(name, max_steps=4)
    w = brax_training.AutoResetWrapper(brax_training.VmapWrapper(env))
    s0 = jax.jit(w.reset)(keys)
    step = jax.jit(w.step)
    s, dones = s0, []
    for t in range(5):
        s = step(s, acts(t))
        dones.append(np.asarray(s.done))
    assert s.obs.shape == (3, env.obs_size)
    if name != "cartpole":
        np.testing.assert_array_equal(np.stack(dones)[:, 0], [0, 0, 0, 1, 0])
        np.testing.assert_array_equal(s.info["truncation"], 0.0)
    # the full brax training stack (EpisodeWrapper, VmapWrapper, AutoResetWrapper) runs;
    # EpisodeWrapper adds to the env's own info['steps'], so use max_steps=0 under it
    # and read the time limit off the wrapper (see rpsr_jax/envs/base.py).
    env0 = envs.make(name, max_steps=0)
    wrapped = brax_training.wrap(env0, episode_length=6, action_repeat=1)
    s = jax.jit(wrapped.reset)(keys)
    step = jax.jit(wrapped.step)
    dones = []
    for t in range(6):
        s = step(s, acts(t))
        dones.append(np.asarray(s.done))
    assert np.stack(dones)[:, 0].sum() >= 1 and np.isfinite(np.asarray(s.obs)).all()
    assert s.obs.shape == (3, env.obs_size)


# ------------------------------------------------------------- VectorEnv ---


def _single_rollout(env, key, actions):
    init = jax.jit(lambda k: auto_reset_init(env, k))
    step = jax.jit(lambda s, a: auto_reset_step(env, s, a))
    s = init(key)
    out = [s]
    for a in actions:
        s = step(s, a)
        out.append(s)
    return out


# Reacher and Swimmer opt-in (-m slow) for test time (three MJX compiles, ~100 s cold); the default
# suite auto-resets CartPole here, through the VectorEnv every task shares.
@pytest.mark.parametrize(
    "name",
    ["cartpole", pytest.param("reacher", marks=pytest.mark.slow), pytest.param("swimmer", marks=pytest.mark.slow)],
)
def test_vector_env_auto_reset(name):
    # short time limit so every env resets; CartPole also terminates
    max_steps = 25 if name == "cartpole" else 3
    env = envs.make(name, max_steps=max_steps)
    n, T = 4, (40 if name == "cartpole" else 9)
    venv = VectorEnv(env, n)
    assert venv.n_actions == env.n_actions
    actions = jax.random.randint(jax.random.PRNGKey(1), (T, n), 0, env.n_actions, jnp.int32)
    if name == "cartpole":
        actions = jnp.ones((T, n), jnp.int32).at[:, 0].set(0)  # always push: terminates early
    key = jax.random.PRNGKey(5)

    @jax.jit
    def run(key, actions):
        s0 = venv.reset(key)
        return s0, jax.lax.scan(lambda s, a: (venv.step(s, a),) * 2, s0, actions)[1]

    s0, traj = jax.device_get(run(key, actions))
    done = traj.done
    assert done.shape == (T, n) and done.sum() >= n

    # vectorised == single, env by env
    keys = jax.random.split(key, n)
    for i in (0, n - 1):
        single = _single_rollout(env, keys[i], actions[:, i])
        for t in range(T):
            for leaf_v, leaf_s in zip(
                jax.tree.leaves(jax.tree.map(lambda x: x[t, i], traj)), jax.tree.leaves(single[t + 1])
            ):
                np.testing.assert_allclose(leaf_v, leaf_s, rtol=1e-5, atol=1e-6)

    for i in range(n):
        ret, length = 0.0, 0
        prev_rng = s0.info["rng"][i]
        first_obs = [s0.obs[i]]
        for t in range(T):
            tr = jax.tree.map(lambda x: x[t, i], traj)
            ret += tr.reward
            length += 1
            assert tr.done == max(tr.info["terminated"], tr.info["truncation"])
            assert tr.info["running_length"] == (0 if tr.done else length)
            if tr.done:
                assert tr.info["episode_length"] == length
                np.testing.assert_allclose(tr.info["episode_return"], ret, rtol=1e-5)
                assert tr.info["steps"] == 0
                assert not np.array_equal(tr.info["rng"], prev_rng)  # fresh key
                assert not np.allclose(tr.obs, tr.info["terminal_obs"])  # new episode
                assert all(not np.allclose(tr.obs, f) for f in first_obs)  # never a repeat
                first_obs.append(tr.obs)
                if name == "cartpole" and tr.info["terminated"]:
                    th, x = tr.info["terminal_full_obs"][2], tr.info["terminal_full_obs"][0]
                    assert abs(th) > env.theta_threshold_radians or abs(x) > env.x_threshold
                    assert tr.info["truncation"] == 0
                ret, length = 0.0, 0
            else:
                np.testing.assert_array_equal(tr.obs, tr.info["terminal_obs"])
                np.testing.assert_array_equal(tr.info["rng"], prev_rng)
                assert tr.info["episode_length"] == 0 and tr.info["steps"] == length
            prev_rng = tr.info["rng"]
    if name != "cartpole":  # pure time limit: truncation, never termination
        assert traj.info["terminated"].sum() == 0
        np.testing.assert_array_equal(traj.info["truncation"], traj.done)
        np.testing.assert_array_equal(done[:, 0], [0, 0, 1, 0, 0, 1, 0, 0, 1])


def test_vector_env_action_shape_error():
    venv = VectorEnv(envs.make("cartpole"), 3)
    s = venv.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"\(3,\)"):
        venv.step(s, jnp.zeros((2,), jnp.int32))


# ------------------------------------------------------- random_episodes ---


def test_random_episodes_cartpole_never_past_termination():
    env = envs.make("cartpole")
    N, L = 64, 120
    ep = jax.device_get(random_episodes(env, jax.random.PRNGKey(0), N, L))
    assert ep.obs.shape == (N, L, 2) and ep.act.shape == (N, L, 1) and ep.lengths.dtype == np.int32
    np.testing.assert_array_equal(ep.act[:, 0], 0.0)
    np.testing.assert_array_equal(ep.act_index[:, 0], -1)
    np.testing.assert_array_equal(ep.reward[:, 0], 0.0)
    assert 5 < ep.lengths.mean() < 60 and ep.lengths.max() < L  # ~25 on average
    thr = env.theta_threshold_radians
    step = jax.jit(env.step)
    for i in range(N):
        n = ep.lengths[i]
        assert (ep.obs[i, n:] == 0).all() and (ep.act[i, n:] == 0).all()
        assert (ep.act_index[i, n:] == -1).all() and (ep.reward[i, n:] == 0).all()
        np.testing.assert_array_equal(ep.reward[i, 1:n], 1.0)
        av = np.asarray(env.action_values)
        np.testing.assert_array_equal(ep.act[i, 1:n], av[ep.act_index[i, 1:n]])
        x, th = ep.obs[i, n - 1]
        assert abs(th) > thr or abs(x) > env.x_threshold  # last one terminated
        assert (np.abs(ep.obs[i, : n - 1, 1]) <= thr).all()  # none before it
    # replaying episode 0 through env.step reproduces it and is done exactly at its end
    s = env.reset(jax.random.split(jax.random.split(jax.random.PRNGKey(0), N)[0])[0])
    np.testing.assert_array_equal(s.obs, ep.obs[0, 0])
    for t in range(1, ep.lengths[0]):
        s = step(s, jnp.int32(ep.act_index[0, t]))
        np.testing.assert_allclose(s.obs, ep.obs[0, t], rtol=1e-6)
        assert bool(s.done) == (t == ep.lengths[0] - 1)


def test_random_episodes_vmapped_over_seeds_and_truncation():
    env = envs.make("cartpole", max_steps=4)
    f = jax.jit(jax.vmap(lambda k: random_episodes(env, k, 5, 8)))
    ep = f(jax.random.split(jax.random.PRNGKey(0), 3))
    assert ep.obs.shape == (3, 5, 8, 2)
    assert not np.allclose(ep.obs[0], ep.obs[1])  # seeds differ
    np.testing.assert_array_equal(ep.lengths, 5)  # 4 steps -> 5 observations
    assert (np.asarray(ep.obs)[:, :, 5:] == 0).all()
    # Without the time limit, episodes end at termination (or max_len) only.
    free = jax.device_get(random_episodes(env.without_time_limit(), jax.random.PRNGKey(0), 50, 200))
    assert free.lengths.max() > 5 and free.lengths.max() < 200
    for i in range(50):
        n = free.lengths[i]
        assert (free.act_index[i, n:] == -1).all() and (free.obs[i, n:] == 0).all()
    one = random_episodes(env, jax.random.PRNGKey(0), 5, 1)
    assert one.obs.shape == (5, 1, 2) and (np.asarray(one.lengths) == 1).all()


def test_random_episode_sets_hold_each_keys_episodes():
    env = envs.make("cartpole").without_time_limit()
    ka, kb = jax.random.split(jax.random.PRNGKey(3))
    for max_len in (1, 40):
        sets = random_episode_sets(env, (ka, kb), (6, 3), max_len)
        for got, (k, n) in zip(sets, [(ka, 6), (kb, 3)]):
            want = random_episodes(env, k, n, max_len)
            assert got.obs.shape == (n, max_len, 2)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w)
    with pytest.raises(ValueError, match="one key per set"):
        random_episode_sets(env, (ka,), (6, 3), 40)
    with pytest.raises(ValueError, match="must be >= 1"):
        random_episode_sets(env, (ka, kb), (6, 0), 40)


# Both opt-in (-m slow) for test time: Reacher's rollout compiles for about 70 s on 2 busy cores. The default
# suite rolls out CartPole through the same random_episodes (test_random_episodes_vmapped_over_seeds_and_truncation)
# and steps both MuJoCo tasks against MuJoCo (tests/envs/test_envs_parity_f32.py).
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) for n in ("reacher", "swimmer")])
def test_random_episodes_mujoco(name):
    env = envs.make(name, max_steps=6)
    ep = jax.device_get(random_episodes(env, jax.random.PRNGKey(2), 3, 10))
    np.testing.assert_array_equal(ep.lengths, 7)
    assert (ep.obs[:, 7:] == 0).all() and np.abs(ep.obs[:, :7]).sum(-1).min() > 0
    np.testing.assert_array_equal(ep.act[:, 0], 0.0)
    assert ep.act.shape == (3, 10, 2) and ep.obs.dtype == np.float32
    # Exploration lifts the time limit (docs/method.md#q-learning); the original env keeps it.
    free = env.without_time_limit()
    assert (free.max_steps, env.max_steps) == (0, 6)


# The lifted limit's rollout is a second MJX compile: opt-in (-m slow) for test time. The
# default suite rolls out CartPole without its limit (test_random_episodes_vmapped_over_seeds_and_truncation),
# through the same POEnv.without_time_limit.
@pytest.mark.slow
@pytest.mark.parametrize("name", ["reacher", "swimmer"])
def test_random_episodes_mujoco_without_time_limit(name):
    free = envs.make(name, max_steps=6).without_time_limit()
    ep = jax.device_get(random_episodes(free, jax.random.PRNGKey(2), 3, 10))
    np.testing.assert_array_equal(ep.lengths, 10)
