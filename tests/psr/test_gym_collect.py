"""psr.collect (rpsr_jax/psr/gym_collect.py): gymnasium episodes in the library's convention, seeded, refusals.

The convention (docs/psr.md#conventions): index t holds (a_t, o_t), a_t the
control vector whose outcome is o_t, act[:, 0] = 0, lengths counts the
observations. A toy env whose observation echoes the action just taken makes
the pairing checkable value by value.
"""

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from rpsr_jax import psr


class Echo(gymnasium.Env):
    """Observation [the step count, the action's values]; the episode terminates after ``ends`` steps."""

    def __init__(self, action_space=spaces.Discrete(3), observation_space=None, ends=4):
        self.action_space = action_space
        size = 1 + int(np.prod(getattr(action_space, "shape", ()) or (1,)))
        self.observation_space = observation_space or spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.ends, self.t = ends, 0

    def _obs(self, a):
        return np.concatenate([[self.t], np.asarray(a, np.float32).reshape(-1)]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(np.zeros(self.observation_space.shape[0] - 1)), {}

    def step(self, a):
        self.t += 1
        return self._obs(a), 0.0, self.t >= self.ends, False, {}


def test_index_t_holds_the_action_whose_outcome_is_o_t():
    obs, act, lengths = psr.collect(Echo(ends=4), 5, seed=0)
    assert obs.shape == (5, 5, 2) and act.shape == (5, 5, 3) and obs.dtype == act.dtype == np.float32
    np.testing.assert_array_equal(lengths, 5)  # the reset's observation and one a step
    np.testing.assert_array_equal(act[:, 0], 0)
    np.testing.assert_array_equal(obs[:, :, 0], np.arange(5)[None].repeat(5, 0))
    np.testing.assert_array_equal(act[:, 1:], np.eye(3, dtype=np.float32)[obs[:, 1:, 1].astype(int)])  # one-hot


def test_matches_stepping_the_env_by_hand_and_pads_with_zeros():
    env = gymnasium.make("CartPole-v1")
    obs, act, lengths = psr.collect(env, 4, seed=3)
    sampler = gymnasium.make("CartPole-v1").action_space
    sampler.seed(3)
    hand = gymnasium.make("CartPole-v1")
    for n in range(4):
        o, _ = hand.reset(seed=3) if n == 0 else hand.reset()
        rows_o, rows_a, done = [o], [np.zeros(2)], False
        while not done:
            a = sampler.sample()
            o, _, term, trunc, _ = hand.step(a)
            rows_o.append(o)
            rows_a.append(np.eye(2)[a])
            done = term or trunc
        assert lengths[n] == len(rows_o)
        np.testing.assert_array_equal(obs[n, : lengths[n]], np.array(rows_o, np.float32))
        np.testing.assert_array_equal(act[n, : lengths[n]], np.array(rows_a, np.float32))
        np.testing.assert_array_equal(obs[n, lengths[n] :], 0)
        np.testing.assert_array_equal(act[n, lengths[n] :], 0)
    assert obs.shape[1] == lengths.max()


def test_termination_and_truncation_end_episodes():
    # always push left: the pole falls, the last observation is the terminal one
    obs, _, lengths = psr.collect(gymnasium.make("CartPole-v1"), 3, seed=0, policy=lambda o: 0)
    for n in range(3):
        theta = obs[n, : lengths[n], 2]
        assert abs(theta[-1]) > 0.2095 and np.all(np.abs(theta[:-1]) <= 0.2095), theta
    # a TimeLimit of 5 steps truncates a random CartPole episode (none falls that fast): 6 observations
    _, _, lengths = psr.collect(gymnasium.make("CartPole-v1", max_episode_steps=5), 6, seed=0)
    np.testing.assert_array_equal(lengths, 6)
    # max_steps caps the observations of an episode
    obs, _, lengths = psr.collect(gymnasium.make("CartPole-v1"), 6, seed=0, max_steps=7)
    assert obs.shape[1] == 7 and lengths.max() == 7 and lengths.min() >= 1


def test_same_seed_same_arrays_other_seed_other_arrays():
    env = gymnasium.make("CartPole-v1")
    a = psr.collect(env, 5, seed=7)
    b = psr.collect(env, 5, seed=7)
    c = psr.collect(env, 5, seed=8)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])
    venv = gymnasium.make_vec("CartPole-v1", num_envs=3)
    a, b = psr.collect(venv, 7, seed=7), psr.collect(venv, 7, seed=7)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def _lean_policy(obs):
    """Push toward the pole's lean: deterministic, so a vector env and single envs take the same actions."""
    return (np.asarray(obs)[..., 2] > 0).astype(np.int64)


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("max_steps", [None, 12])
def test_vector_env_gives_each_sub_envs_first_episodes(mode, max_steps):
    """Sub-env i (seeded seed + i) gives the episodes i, i + 3, ...: those of a single env seeded seed + i."""
    make = lambda: gymnasium.make("CartPole-v1", max_episode_steps=30)  # noqa: E731
    venv = SyncVectorEnv([make] * 3, autoreset_mode=mode)
    obs, act, lengths = psr.collect(venv, 8, seed=5, policy=_lean_policy, max_steps=max_steps)
    assert len(lengths) == 8
    for i, quota in enumerate((3, 3, 2)):
        o1, a1, l1 = psr.collect(make(), quota, seed=5 + i, policy=_lean_policy, max_steps=max_steps)
        rows = np.arange(i, 8, 3)
        np.testing.assert_array_equal(lengths[rows], l1)
        t = l1.max()
        np.testing.assert_array_equal(obs[rows, :t], o1)
        np.testing.assert_array_equal(act[rows, :t], a1)
    if max_steps is not None:
        assert lengths.max() == max_steps


def test_box_multidiscrete_and_table_actions():
    obs, act, lengths = psr.collect(gymnasium.make("Pendulum-v1", max_episode_steps=6), 2, seed=0)
    assert act.shape == (2, 7, 1) and np.all(np.abs(act) <= 2.0) and np.all(act[:, 1:] != 0)
    obs, act, _ = psr.collect(Echo(spaces.MultiDiscrete([2, 3])), 3, seed=1)
    assert act.shape[-1] == 5
    np.testing.assert_array_equal(act[:, 1:, :2], np.eye(2)[obs[:, 1:, 1].astype(int)])
    np.testing.assert_array_equal(act[:, 1:, 2:], np.eye(3)[obs[:, 1:, 2].astype(int)])
    table = np.array([[1.0, -1.0], [0.5, 2.0], [-3.0, 0.0]])
    obs, act, _ = psr.collect(Echo(spaces.Discrete(3, start=4)), 3, seed=1, action_table=table)
    np.testing.assert_array_equal(act[:, 1:], table[obs[:, 1:, 1].astype(int) - 4].astype(np.float32))
    np.testing.assert_array_equal(act[:, 0], 0)


@pytest.mark.parametrize(
    "env, kwargs, error, match",
    [
        ("not an env", {}, TypeError, r"collect: env must be a gymnasium.Env or gymnasium.vector.VectorEnv, got str"),
        (Echo(), dict(episodes=0), ValueError, r"collect: episodes must be at least 1, got 0"),
        (Echo(), dict(episodes=2.0), TypeError, r"collect: episodes must be an int, got float"),
        (Echo(), dict(seed="0"), TypeError, r"collect: seed must be an int, got str"),
        (Echo(), dict(seed=-1), ValueError, r"collect: seed must be at least 0"),
        (Echo(), dict(max_steps=0), ValueError, r"collect: max_steps must be at least 1, got 0"),
        (Echo(), dict(max_steps=2.5), TypeError, r"collect: max_steps must be an int or None, got float"),
        (Echo(), dict(policy=3), TypeError, r"collect: policy must be a callable obs -> action or None, got int"),
        (Echo(), dict(action_table=np.eye(2)), ValueError, r"collect: action_table must be \[3, d\].*shape \(2, 2\)"),
        (Echo(), dict(action_table=np.eye(3)[None]), ValueError, r"collect: action_table must be \[3, d\]"),
        (Echo(), dict(action_table=np.full((3, 2), np.nan)), ValueError, r"collect: action_table must be finite"),
        (Echo(), dict(action_table=np.eye(3, dtype=bool)), TypeError, r"collect: action_table must hold real"),
        (
            Echo(spaces.MultiDiscrete([2, 3])),
            dict(action_table=[np.eye(2)]),
            ValueError,
            r"collect: action_table must hold one table a component of MultiDiscrete\(\[2 3\]\) \(2\), got 1",
        ),
        (
            Echo(spaces.MultiDiscrete([2, 3])),
            dict(action_table=[np.eye(2), np.eye(2)]),
            ValueError,
            r"collect: action_table\[1\] must be \[3, d\]",
        ),
        (
            Echo(spaces.Box(-1, 1, (2,))),
            dict(action_table=np.eye(2)),
            ValueError,
            r"collect: action_table applies to Discrete and MultiDiscrete spaces, action_space is Box",
        ),
        (Echo(spaces.Text(5)), {}, TypeError, r"collect: action_space Text \(Text\(1, 5.*\) cannot be encoded"),
        (
            Echo(spaces.Tuple([spaces.Discrete(2)] * 2)),
            {},
            TypeError,
            r"collect: action_space Tuple \(.*\) cannot be encoded",
        ),
        (
            Echo(observation_space=spaces.Dict({"x": spaces.Box(-1, 1, (2,))})),
            {},
            TypeError,
            r"collect: observation_space Dict \(.*\) cannot be encoded as a vector.*FlattenObservation",
        ),
        (
            Echo(observation_space=spaces.Graph(spaces.Box(-1, 1, (2,)), None)),
            {},
            TypeError,
            r"collect: observation_space Graph \(.*\) cannot be encoded",
        ),
        (
            SyncVectorEnv([lambda: Echo(spaces.Sequence(spaces.Discrete(2)))]),
            {},
            TypeError,
            r"collect: action_space Sequence \(.*\) cannot be encoded",
        ),
    ],
)
def test_refusals_name_the_argument_or_the_space(env, kwargs, error, match):
    args = dict(episodes=2, seed=0) | kwargs
    with pytest.raises(error, match=match):
        psr.collect(env, args.pop("episodes"), **args)


def test_policy_actions_outside_the_space_are_refused():
    with pytest.raises(ValueError, match=r"collect: action_space's value \[5\] is not in Discrete\(3\)"):
        psr.collect(Echo(), 2, seed=0, policy=lambda o: 5)
