"""A DQN acting on an encoded agent state in a batch of environments: one jitted step.

One step, for one seed's batch of ``E`` environments (docs/method.md#q-learning):
epsilon-greedy actions from ``Q(features(s_t))``, environment step, encoder
update with the action's control vector and the observation it produced,
replay add, ``replay_ratio`` gradient updates once learning has started, target
sync. Everything that changes is in :class:`AgentState`; callers vmap over
seeds and ``lax.scan`` over steps (``rpsr_jax.train.loop``).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from rpsr_jax.agents import replay as replay_lib
from rpsr_jax.agents.dqn import DQNState, Transition, epsilon_greedy, linear_epsilon, make_dqn
from rpsr_jax.agents.encoders import Encoder
from rpsr_jax.agents.networks import QNetwork


class AgentState(NamedTuple):
    """The whole carried state of one seed.

    Attributes:
        env_state: the batched environment state, leaves ``[E, ...]``.
        enc_state: the encoder state per environment, ``[E, ...]``.
        enc_params: the encoder's frozen parameters, after ``Encoder.freeze`` (RPSR-DQN: the ``psr.Filter``).
        dqn: network parameters, target parameters, optimiser state, update count.
        replay: the replay buffer.
        key: this seed's running PRNG key (raw uint32 ``[2]``).
        env_steps: environment steps taken, all ``E`` environments counted.  # (), int32
        episodes: episodes completed.  # (), int32
        nonfinite_step: the first env step at which the encoder state was not finite, else -1.  # (), int32
    """

    env_state: Any
    enc_state: Any
    enc_params: Any
    dqn: DQNState
    replay: replay_lib.ReplayState
    key: jax.Array
    env_steps: jnp.ndarray
    episodes: jnp.ndarray
    nonfinite_step: jnp.ndarray


class StepMetrics(NamedTuple):
    done: jnp.ndarray  # [E] bool: an episode ended at this step
    episode_return: jnp.ndarray  # [E] its return where done
    episode_length: jnp.ndarray  # [E] its length where done
    loss: jnp.ndarray  # [] mean TD loss of this step's updates (0 before learning starts)
    epsilon: jnp.ndarray  # []

    @classmethod
    def of(cls, done, info, loss, epsilon) -> "StepMetrics":
        """From an environment step's ``done`` and ``info`` (episode_return, episode_length)."""
        return cls(
            done=done,
            episode_return=info["episode_return"],
            episode_length=info["episode_length"],
            loss=loss,
            epsilon=epsilon,
        )


class AgentHyper(NamedTuple):
    hidden: tuple[int, ...]
    lr: float
    gamma: float
    eps_min: float
    eps_decay_updates: int
    batch_size: int
    buffer_capacity: int
    target_sync: int
    learning_starts_episodes: int
    replay_ratio: int
    loss: str = "squared"  # the TD loss: squared (the paper's) or huber (dqn.LOSSES)
    double: bool = False  # double Q-learning's target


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


class Agent(NamedTuple):
    init: Callable[[jax.Array, Any], AgentState]
    step: Callable[[AgentState], tuple[AgentState, StepMetrics]]
    q_values: Callable[[Any, jnp.ndarray], jnp.ndarray]


def make_agent(
    venv, encoder: Encoder, hp: AgentHyper, *, embed_actions: bool = True, skip_idle_resets: bool = True
) -> Agent:
    """Builds ``init(key, enc_params)`` and ``step(state)`` for one seed.

    Args:
        venv: a batched auto-resetting environment (``rpsr_jax.envs.wrappers.VectorEnv``)
            with ``reset(key)``, ``step(state, actions[E])``, ``num_envs`` and the
            wrapped env's ``action_values [A, act_dim]``.
        encoder: the agent-state encoder.
        hp: hyperparameters (docs/method.md#q-learning).
        embed_actions: use the encoder's update by action index (``Encoder.update_index``,
            on the parameters ``Encoder.freeze`` made once at ``init``); False: the
            encoder's plain update of the control vector at every step. The same values.
        skip_idle_resets: compute the encoder's episode-start states only on steps
            where some environment of some seed reset; False: at every step. The
            same values.
    """
    env = venv.env
    action_values = jnp.asarray(env.action_values)
    n_actions = int(action_values.shape[0])
    num_envs = int(venv.num_envs)
    net = QNetwork(hidden=tuple(hp.hidden), n_actions=n_actions)
    dqn = make_dqn(
        net.apply, net.init, lr=hp.lr, gamma=hp.gamma, target_sync=hp.target_sync, loss=hp.loss, double=hp.double
    )
    rb = replay_lib.make_replay(hp.buffer_capacity, hp.batch_size)

    enc_init = jax.vmap(encoder.init, in_axes=(None, 0))
    enc_update = jax.vmap(encoder.update, in_axes=(None, 0, 0, 0))
    enc_feat = jax.vmap(encoder.features, in_axes=(None, 0))
    indexed = embed_actions and encoder.update_index is not None
    enc_update_index = jax.vmap(encoder.update_index, in_axes=(None, 0, 0, 0)) if indexed else None

    def encode_step(enc_params, enc_state, actions, ctrl, obs):
        """The encoder's update for every environment, by action index where it has one."""
        if indexed:
            return enc_update_index(enc_params, enc_state, actions, obs)
        return enc_update(enc_params, enc_state, ctrl, obs)

    def init(key: jax.Array, enc_params: Any) -> AgentState:
        k_env, k_net, k_run = jax.random.split(key, 3)
        if encoder.freeze is not None:
            enc_params = encoder.freeze(enc_params, action_values)
        env_state = venv.reset(k_env)
        enc_state = enc_init(enc_params, env_state.obs)
        x = enc_feat(enc_params, enc_state)
        dqn_state = dqn.init(k_net, x[0])
        example = Transition(
            s_tm1=x[0],
            a_tm1=jnp.zeros((), jnp.int32),
            r_t=jnp.zeros((), x.dtype),
            s_t=x[0],
            terminal_t=jnp.zeros((), x.dtype),
        )
        zero = jnp.zeros((), jnp.int32)
        return AgentState(
            env_state=env_state,
            enc_state=enc_state,
            enc_params=enc_params,
            dqn=dqn_state,
            replay=rb.init(example),
            key=k_run,
            env_steps=zero,
            episodes=zero,
            nonfinite_step=zero - 1,
        )

    def learn(dqn_state: DQNState, replay_state, key):
        def one(carry, k):
            d = carry
            batch = rb.sample(replay_state, k)
            d, loss = dqn.update(d, batch)
            return d, loss

        dqn_state, losses = jax.lax.scan(one, dqn_state, jax.random.split(key, hp.replay_ratio))
        return dqn_state, jnp.mean(losses)

    def step(state: AgentState) -> tuple[AgentState, StepMetrics]:
        key, k_act, k_learn = jax.random.split(state.key, 3)
        x = enc_feat(state.enc_params, state.enc_state)
        q = net.apply(state.dqn.params, x)
        eps = linear_epsilon(state.dqn.updates, hp.eps_min, hp.eps_decay_updates)
        actions = jax.vmap(epsilon_greedy, in_axes=(0, 0, None))(jax.random.split(k_act, num_envs), q, eps)
        env_state = venv.step(state.env_state, actions)
        info = env_state.info
        ctrl = action_values[actions].astype(x.dtype)
        # The transition's next state conditions on the observation the action produced,
        # which after an auto-reset is the finished episode's last observation.
        s_next = encode_step(state.enc_params, state.enc_state, actions, ctrl, info["terminal_obs"])
        x_next = enc_feat(state.enc_params, s_next)
        done = env_state.done > 0
        terminal = info["terminated"].astype(x.dtype)
        replay_state = rb.add(
            state.replay,
            Transition(x, actions, env_state.reward.astype(x.dtype), x_next, terminal),
        )
        # Where an episode ended, the next agent state starts the new episode. It is computed
        # only on steps where an environment of some seed reset (a real cond over the loop's
        # seeds: most steps of long episodes skip the encoder's episode start, for RPSR-DQN
        # a second filter update).
        s_reset = jax.lax.cond(
            any_over_seeds(jnp.any(done)) | (not skip_idle_resets),
            lambda: enc_init(state.enc_params, env_state.obs),
            lambda: s_next,
        )
        enc_state = jax.tree.map(
            lambda r, n: jnp.where(done.reshape((-1,) + (1,) * (n.ndim - 1)), r, n), s_reset, s_next
        )
        episodes = state.episodes + jnp.sum(done).astype(jnp.int32)
        ready = (state.episodes >= hp.learning_starts_episodes) & rb.can_sample(replay_state)
        dqn_state, loss = jax.lax.cond(
            ready,
            lambda: learn(state.dqn, replay_state, k_learn),
            lambda: (state.dqn, jnp.zeros((), x.dtype)),
        )
        env_steps = state.env_steps + num_envs
        finite = jnp.all(jnp.isfinite(enc_feat(state.enc_params, enc_state)))
        nonfinite_step = jnp.where((state.nonfinite_step < 0) & ~finite, env_steps, state.nonfinite_step)
        new = AgentState(
            env_state=env_state,
            enc_state=enc_state,
            enc_params=state.enc_params,
            dqn=dqn_state,
            replay=replay_state,
            key=key,
            env_steps=env_steps,
            episodes=episodes,
            nonfinite_step=nonfinite_step,
        )
        return new, StepMetrics.of(done, info, loss, eps)

    return Agent(init=init, step=step, q_values=lambda params, x: net.apply(params, x))
