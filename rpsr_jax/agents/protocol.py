"""The agent protocol: a :class:`Learner`, and the one step that runs any learner in a vector env.

A learner is pure functions over its own NamedTuple state ``L``, for one seed's
batch of ``E`` environments (optax's ``GradientTransformation`` is the model):

* ``init(keys, env_state, prepared) -> L``: ``keys [init_keys, 2]``, the reset
  batch's ``env_state`` and the algorithm's prepared parameters;
* ``act(L, env_state, key) -> Acted``: an action per environment, the
  exploration rate, and whatever ``observe`` reuses (``memo``);
* ``observe(L, acted, env_state) -> L``: the environment's answer, ``env_state``
  after the step (``reward``, ``done``, ``obs`` of the next step, which after an
  auto-reset is a new episode's first; ``info["terminal_obs"]``, the observation the
  action produced; ``info["terminated"]``, a true termination rather than a time limit);
* ``learn(L, episodes, key) -> (L, loss)``: the updates of this step, given the
  episodes finished before it (``key`` is None where ``step_keys`` is 1);
* ``finite(L) -> bool``: the learner's recurrent state is finite;
* ``params(L) -> {"q": ..., "encoder": ...}``: what ``final_params.npz`` holds, a
  selection of ``L``'s fields (the loop applies it to the seeds' stacked states).

:func:`make_agent` owns what every learner shares: the running key, acting in the
vector env, the env step and episode counters, the non-finite flag and
:class:`StepMetrics`. A new algorithm is a learner (one file) and an
:class:`AlgoSpec` in the registry (``rpsr_jax.train.config.ALGORITHMS``).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from rpsr_jax.agents.encoders import Encoder


class Acted(NamedTuple):
    actions: jnp.ndarray  # [E] int32 action indices
    epsilon: jnp.ndarray  # [] the exploration rate they were drawn with (0 for a stochastic policy)
    memo: Any = ()  # what act computed that observe reuses (e.g. the Q-network's input)


class Learner(NamedTuple):
    init: Callable[[jax.Array, Any, Any], Any]
    act: Callable[[Any, Any, jax.Array], Acted]
    observe: Callable[[Any, Acted, Any], Any]
    learn: Callable[[Any, jnp.ndarray, jax.Array | None], tuple[Any, jnp.ndarray]]
    finite: Callable[[Any], jnp.ndarray]
    params: Callable[[Any], dict]
    init_keys: int = 1  # keys init receives, split from a seed's key with the env's and the run's
    step_keys: int = 2  # keys a step draws besides the next running key: act's, then learn's


class RunState(NamedTuple):
    """The whole carried state of one seed.

    Attributes:
        env_state: the batched environment state, leaves ``[E, ...]``.
        learner: the learner's own state.
        key: this seed's running PRNG key (raw uint32 ``[2]``).
        env_steps: environment steps taken, all ``E`` environments counted.  # (), int32
        episodes: episodes completed.  # (), int32
        nonfinite_step: the first env step at which the learner's state was not finite, else -1.  # (), int32
    """

    env_state: Any
    learner: Any
    key: jax.Array
    env_steps: jnp.ndarray
    episodes: jnp.ndarray
    nonfinite_step: jnp.ndarray


class StepMetrics(NamedTuple):
    done: jnp.ndarray  # [E] bool: an episode ended at this step
    episode_return: jnp.ndarray  # [E] its return where done
    episode_length: jnp.ndarray  # [E] its length where done
    loss: jnp.ndarray  # [] the learner's loss of this step's updates (0 where it made none)
    epsilon: jnp.ndarray  # []


class Agent(NamedTuple):
    init: Callable[[jax.Array, Any], RunState]  # (key, prepared) -> RunState
    step: Callable[[RunState], tuple[RunState, StepMetrics]]


def make_agent(venv, learner: Learner) -> Agent:
    """``init(key, prepared)`` and ``step(state)`` for one seed (callers vmap over seeds).

    Args:
        venv: a batched auto-resetting environment (``rpsr_jax.envs.VectorEnv``).
        learner: the algorithm's :class:`Learner` for ``venv``.
    """
    num_envs = int(venv.num_envs)

    def init(key: jax.Array, prepared: Any) -> RunState:
        keys = jax.random.split(key, learner.init_keys + 2)
        env_state = venv.reset(keys[0])
        zero = jnp.zeros((), jnp.int32)
        return RunState(env_state, learner.init(keys[1:-1], env_state, prepared), keys[-1], zero, zero, zero - 1)

    def step(state: RunState) -> tuple[RunState, StepMetrics]:
        keys = jax.random.split(state.key, learner.step_keys + 1)
        acted = learner.act(state.learner, state.env_state, keys[1])
        env_state = venv.step(state.env_state, acted.actions)
        learned = learner.observe(state.learner, acted, env_state)
        learned, loss = learner.learn(learned, state.episodes, keys[2] if learner.step_keys > 1 else None)
        done = env_state.done > 0
        env_steps = state.env_steps + num_envs
        bad = (state.nonfinite_step < 0) & ~learner.finite(learned)
        new = RunState(
            env_state=env_state,
            learner=learned,
            key=keys[0],
            env_steps=env_steps,
            episodes=state.episodes + jnp.sum(done).astype(jnp.int32),
            nonfinite_step=jnp.where(bad, env_steps, state.nonfinite_step),
        )
        info = env_state.info
        return new, StepMetrics(done, info["episode_return"], info["episode_length"], loss, acted.epsilon)

    return Agent(init=init, step=step)


class PrepareParts(NamedTuple):
    """A preparation in parts, for a loop that checkpoints and reports between them
    (``train.prepare_checkpoint_every``), each a pure function of one seed.

    ``start(key) -> carry``; ``advance(carry) -> carry``: one more block of the preparation's long loop
    (a carry already finished is returned as it is); ``position(carry) -> (units done, finished)``;
    ``finish(carry) -> (prepared, report)``. ``finish`` after ``advance`` until every seed is finished
    gives ``prepare(key)``'s prepared parameters and report (tests/train/test_prepare_parts.py).
    ``total``: the units at most; ``unit``: what one is, for progress lines.
    """

    start: Callable[[jax.Array], Any]
    advance: Callable[[Any], Any]
    position: Callable[[Any], tuple[jax.Array, jax.Array]]
    finish: Callable[[Any], tuple[Any, Any]]
    total: int
    unit: str


class AlgoSpec(NamedTuple):
    """An algorithm as the training loop sees it.

    ``prepare(key) -> (prepared, report)`` is a pure function for one seed (the
    loop runs it for all seeds at once) before training: it fits whatever the
    learner needs (for RPSR-DQN: explore, two-stage regression, BPTT refinement);
    ``report`` is a pytree of per-seed arrays written to the run directory.
    ``make_learner(venv, encoder, hyper) -> Learner`` builds the learner
    (``None``: the DQN on ``encoder``'s state, ``dqn_agent.make_learner``).
    ``prepare_parts(every) -> PrepareParts``: the same preparation in parts of ``every`` units of its
    long loop (RPSR-DQN's and RPSP's: refinement epochs); None where it has none.
    """

    name: str
    encoder: Encoder
    prepare: Callable[[jax.Array], tuple[Any, Any]]
    make_learner: Callable[..., Learner] | None = None
    prepare_parts: Callable[[int], PrepareParts] | None = None


def no_prepare(key: jax.Array):
    """The preparation of an algorithm with nothing to fit: no parameters, an empty report."""
    return (), {}


# The name of the seed axis of the training loop's vmap (``train.loop.make_chunk``).
SEED_AXIS_NAME = "seeds"


def any_over_seeds(flag: jax.Array) -> jax.Array:
    """``flag`` or-ed over the seeds of the loop's vmap (unbatched), else ``flag`` itself.

    Under ``vmap`` a ``lax.cond`` on a per-seed predicate runs both branches
    for every seed (it becomes a select). A predicate reduced over the named
    seed axis is one value, so the cond skips its branch when no seed needs
    it; the branch must then still select per seed. Outside the loop's vmap
    (the axis name unbound) the flag is returned unchanged.
    """
    try:
        return jax.lax.pmax(flag.astype(jnp.int32), SEED_AXIS_NAME) > 0
    except NameError:  # not under the loop's named vmap
        return flag
