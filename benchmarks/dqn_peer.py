"""DQN training throughput: ours (``algo=dqn_1frame``) against a port of PureJaxRL's ``dqn.py``.

What is measured: environment steps per second per CPU device of DQN training
on the partially observable CartPole (or another task, ``--task``), ``--seeds``
seeds split over ``--devices`` JAX CPU devices, ``--steps`` env steps a seed,
for programs doing the same work per env step:

* the peer: a single-file JAX DQN with the structure of PureJaxRL's
  ``purejaxrl/dqn.py`` (luchris429/purejaxrl at commit ``PUREJAXRL_COMMIT``):
  ``make_train(config)`` returns ``train(rng)``, the whole run one
  ``lax.scan`` of ``_update_step`` over a carry of (train state, flat replay
  buffer as arrays, env state, last observation, key); epsilon-greedy with a
  linear decay, a ``lax.cond`` learn phase (one Adam step of the squared TD
  loss on a uniform batch), a periodic hard target copy
  (``optax.incremental_update`` with tau 1), seeds as
  ``jax.jit(jax.vmap(train))(keys)``;
* ours: the project's training as ``python -m experiments.run env=cartpole
  algo=dqn_1frame`` runs it (``rpsr_jax.train.loop``: ``build``, then the
  jitted preparation, agent init and ``cfg.train.chunk_steps``-step chunks in
  a Python loop), timed as ``benchmarks/train_throughput.py``'s ``measure``
  does (nothing copied to the host between chunks), and lowered as the run
  lowers them (``loop.cpu_threefry_unrolled``: JAX's unrolled threefry on the
  CPU; the peers keep JAX's CPU default, a rolled loop).

The same work: both read one resolved config, ``resolve(from_dict({"env":
{"name": task}, "algo": {"name": "dqn_1frame"}, "seeds": S, "budget":
budget}))``. The peer's env is the env ``rpsr_jax.train.loop.build`` makes of
it (``env.obs_mask``, ``env.actions``, ``env.max_steps``, ``env.obs_noise``),
batched by ``cfg.env.num_envs`` with the project's ``VectorEnv``; its network,
replay and schedule come from ``cfg.algo.dqn`` (``peer_config``): hidden
widths ``hidden`` (ReLU MLP, Glorot-uniform kernels as ``agents.networks``),
``lr`` (Adam, optax's default betas, as ours), ``gamma``, ``batch_size``,
``buffer_capacity``, ``learning_starts_episodes``, ``target_sync``,
``eps_min`` and ``eps_decay_updates``, one update per vector step
(``replay_ratio`` 1; other values, the Huber loss, double Q and input
normalisation are refused), and the start of epsilon read off our
``agents.dqn.linear_epsilon``. Both act, step, store and (once learning has
started) update at every vector step, for every seed: under ``vmap`` each
``lax.cond`` on a per-seed predicate runs both branches, in both programs.

Two peers (``--peers``), the same training to the bit (the same keys give the
same episodes): ``flashbax``, the port itself, and ``seed_index``, the port with
its replay write index made a per-seed array. In the port, as in PureJaxRL with
flashbax, the buffer's ``current_index`` does not depend on the seed's key, so
under ``vmap`` it is one scalar shared by the seeds and the write becomes a
``dynamic-update-slice``; XLA:CPU (jax 0.10.2) fuses that into the replay
sample's gather and then copies the done and action rings (``[S, E, capacity]``)
twice every step to keep the old contents alive (seen in the compiled HLO of
the loop body; about half the port's step time at capacity 50,000). A per-seed
index (a data dependence on the seed's key, value unchanged) keeps the write a
scatter, in place, as our replay's is (its index lives in the vmapped state).

How: persistent compilation cache off (``jax_enable_compilation_cache``), the
backend started by a trivial program first; then in one process, interleaved
so machine noise hits all: each peer cold, ours cold (each first call from a
fresh ``jit``: tracing, compilation and the run, "compile included"), then
``--repeats`` rounds of the peers and ours (steady state; the median is
reported). Rates are all seeds' env steps over the wall time, divided by the
devices; ratio = ours / peer (below 1: ours is slower). Per program also:
episodes a seed and the mean return of the episodes that ended in the last
``cfg.train.chunk_steps`` vector steps, to show they learn alike.

Differences from PureJaxRL's ``dqn.py``, all deliberate:

* The environment is this project's (``rpsr_jax.envs``, through
  ``envs.VectorEnv``: fresh-key auto-reset with keys carried in the env
  state) instead of gymnax's ``CartPole-v1`` with ``FlattenObservationWrapper``,
  ``LogWrapper`` and a key per env per step; ``make_train`` takes the env.
* flashbax is not installed here, so ``make_flat_buffer`` below is a plain
  ``jax.numpy`` equivalent of ``fbx.make_flat_buffer(add_sequences=False)``
  (flashbax ``trajectory_buffer`` semantics: a ``[num_envs, capacity //
  num_envs]`` ring per leaf, uniform sampling of a row and of a start among
  the valid consecutive pairs (first, second), ``can_sample`` once
  ``min_length // num_envs + 1`` steps are in).
* Hyperparameters from our config, not PureJaxRL's CartPole ones; the network
  is ours (``hidden`` widths, Glorot-uniform kernels) instead of
  Dense(120)-Dense(84) with LeCun-normal kernels.
* Our schedule, counted as ours counts it: epsilon decays over gradient
  updates (``n_updates``) rather than env steps, the target is copied every
  ``target_sync`` updates rather than env steps, and learning starts after
  ``learning_starts_episodes`` finished episodes (an ``episodes`` counter
  added to the train state) rather than after ``LEARNING_STARTS`` env steps.
* PureJaxRL overwrites the seed's key with ``PRNGKey(0)`` inside ``train``
  (so every vmapped seed shares network init, exploration and replay
  sampling, and those random draws are not batched); here every key is split
  from the seed's own.
* Metrics: per step the TD loss, timesteps and updates as PureJaxRL's, and
  each env's finished-episode return and done flag (ours records the same)
  instead of LogWrapper's held ``returned_episode_returns``; no wandb.
* ``SEED_WRITE_INDEX`` (the ``seed_index`` peer only; above).

What still differs from ours, by design of each: the peer's TD target does not
bootstrap at the time limit (it masks with ``done``, as PureJaxRL does: its
flat buffer pairs a step with the next stored one, which after a reset is the
new episode's), ours bootstraps from the finished episode's last observation;
ours runs three programs (preparation, init, chunk) and a chunk loop, the peer
one program; CartPole's reward is the constant 1, so under ``vmap`` the peer's
reward ring is one array for all seeds (it is a key-independent value), ours
one per seed. The seeds' numbers differ from ours (other keys and replay), not
the work.

    python -m benchmarks.dqn_peer --seeds 8 --steps 20000 --devices 1
    python -m benchmarks.dqn_peer --record --from-json benchmarks/results/dqn_peer_cpu.json

Prints a markdown table and writes JSON (``--out``); ``--record`` writes the
section ``SECTION`` of benchmarks/RESULTS.md from it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from typing import Any, Callable, NamedTuple

import chex
import flax
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState

from benchmarks._results import RESULTS_MD, write_section
from rpsr_jax import envs
from rpsr_jax.agents.dqn import linear_epsilon
from rpsr_jax.train import distributed, loop
from rpsr_jax.train.config import BUDGETS, ENV_NAMES, from_dict, resolve

PUREJAXRL_COMMIT = "31756b197773a52db763fdbe6d635e4b46522a73"  # luchris429/purejaxrl, purejaxrl/dqn.py
SECTION = "## DQN against PureJaxRL's dqn.py"
ALGO = "dqn_1frame"


# --------------------------------------------------------------------------
# The peer: PureJaxRL's dqn.py, ported (the module docstring lists every change).


class QNetwork(nn.Module):
    """ReLU MLP ``[..., d] -> [..., action_dim]``; our widths and initialiser (``agents.networks``)."""

    hidden: tuple[int, ...]
    action_dim: int

    @nn.compact
    def __call__(self, x: jnp.ndarray):
        init = nn.initializers.xavier_uniform()
        for width in self.hidden:
            x = nn.Dense(width, kernel_init=init)(x)
            x = nn.relu(x)
        return nn.Dense(self.action_dim, kernel_init=init)(x)


@chex.dataclass(frozen=True)
class TimeStep:
    obs: chex.Array  # [d]
    action: chex.Array  # [], int32
    reward: chex.Array  # []
    done: chex.Array  # [], float: terminated or truncated


class CustomTrainState(TrainState):
    target_network_params: flax.core.FrozenDict
    timesteps: int
    n_updates: int
    episodes: int  # finished episodes, for our learning start


class FlatBufferState(NamedTuple):
    """flashbax's ``TrajectoryBufferState``.

    Attributes:
        experience: a ``TimeStep``, leaves ``[add_batch_size, max_length // add_batch_size, ...]``.
        current_index: the time index written next.  # shape=(), int32
        is_full: whether every time index holds data.  # shape=(), bool
    """

    experience: Any
    current_index: jax.Array
    is_full: jax.Array


class ExperiencePair(NamedTuple):
    first: Any  # TimeStep, leaves [B, ...]
    second: Any  # the TimeStep after it in the same env


class TransitionSample(NamedTuple):
    experience: ExperiencePair


class FlatBuffer(NamedTuple):
    init: Callable[[Any], FlatBufferState]
    add: Callable[[FlatBufferState, Any], FlatBufferState]
    sample: Callable[[FlatBufferState, jax.Array], TransitionSample]
    can_sample: Callable[[FlatBufferState], jax.Array]


def make_flat_buffer(max_length: int, min_length: int, sample_batch_size: int, add_batch_size: int) -> FlatBuffer:
    """``fbx.make_flat_buffer(max_length, min_length, sample_batch_size, add_sequences=False,
    add_batch_size)`` in plain jax.numpy: flashbax's trajectory buffer with sequence length 2, period 1.

    ``add`` takes one ``TimeStep`` per env (leaves ``[add_batch_size, ...]``); ``sample`` returns
    ``sample_batch_size`` pairs of consecutive steps of one env, uniform over env and start.
    """
    time_len = max_length // add_batch_size
    min_time = min_length // add_batch_size + 1
    if sample_batch_size > max_length:
        raise ValueError(f"sample_batch_size ({sample_batch_size}) must be <= max_length ({max_length})")
    if time_len < 2 or min_time > time_len:
        raise ValueError(
            f"max_length // add_batch_size must be >= 2 and >= min_length // add_batch_size + 1, got "
            f"{max_length} // {add_batch_size} = {time_len} (min_length {min_length})"
        )

    def init(example) -> FlatBufferState:
        experience = jax.tree.map(lambda x: jnp.zeros((add_batch_size, time_len, *jnp.shape(x)), x.dtype), example)
        return FlatBufferState(experience, jnp.zeros((), jnp.int32), jnp.zeros((), bool))

    def add(state: FlatBufferState, batch) -> FlatBufferState:
        for s, x in zip(jax.tree.leaves(state.experience), jax.tree.leaves(batch)):
            if x.shape != (s.shape[0], *s.shape[2:]) or x.dtype != s.dtype:  # trace time, as flashbax's chex checks
                raise ValueError(f"added leaf {x.shape} {x.dtype} does not match the buffer's {s.shape} {s.dtype}")
        batch = jax.tree.map(lambda x: x[:, None], batch)  # a time axis of 1 (flashbax's add_dim_to_args)
        indices = (jnp.arange(1) + state.current_index) % time_len  # an index array, as flashbax writes
        experience = jax.tree.map(lambda s, x: s.at[:, indices].set(x), state.experience, batch)
        index = state.current_index + 1
        return FlatBufferState(experience, index % time_len, state.is_full | (index >= time_len))

    def sample(state: FlatBufferState, rng: jax.Array) -> TransitionSample:
        max_time = jnp.where(state.is_full, time_len, state.current_index)
        head = jnp.where(state.is_full, state.current_index, 0)  # the oldest step
        max_start = max_time - 2
        num_valid = jnp.where(max_start >= 0, max_start + 1, 0)
        rng, k_items = jax.random.split(rng)
        rng, k_rows = jax.random.split(rng)
        start = (head + jax.random.randint(k_items, (sample_batch_size,), 0, num_valid)) % time_len
        rows = jax.random.randint(k_rows, (sample_batch_size,), 0, add_batch_size)
        idx = (start[:, None] + jnp.arange(2)) % time_len  # [B, 2]
        pairs = jax.tree.map(lambda x: x[rows[:, None], idx], state.experience)
        first = jax.tree.map(lambda x: x[:, 0], pairs)
        second = jax.tree.map(lambda x: x[:, 1], pairs)
        return TransitionSample(ExperiencePair(first, second))

    def can_sample(state: FlatBufferState) -> jax.Array:
        return state.is_full | (state.current_index >= min_time)

    return FlatBuffer(init, add, sample, can_sample)


def make_train(config: dict, env) -> Callable[[jax.Array], dict]:
    """PureJaxRL's ``make_train``: ``train(rng) -> {"runner_state", "metrics"}`` for one seed.

    Args:
        config: ``peer_config``'s dict (PureJaxRL's keys, our values).
        env: an unbatched ``rpsr_jax.envs`` task (``loop.build(cfg).env``).
    Returns:
        ``train``; ``metrics`` leaves ``[NUM_UPDATES, ...]`` (``done``, ``episode_return``:
        ``[NUM_UPDATES, NUM_ENVS]``).
    """
    config = dict(config)
    config["NUM_UPDATES"] = config["TOTAL_TIMESTEPS"] // config["NUM_ENVS"]
    venv = envs.VectorEnv(env, config["NUM_ENVS"])
    buffer = make_flat_buffer(
        max_length=config["BUFFER_SIZE"],
        min_length=config["BUFFER_BATCH_SIZE"],
        sample_batch_size=config["BUFFER_BATCH_SIZE"],
        add_batch_size=config["NUM_ENVS"],
    )
    network = QNetwork(hidden=tuple(config["HIDDEN"]), action_dim=env.n_actions)

    def train(rng):
        # INIT ENV
        rng, _rng = jax.random.split(rng)
        env_state = venv.reset(_rng)
        init_obs = env_state.obs

        # INIT BUFFER (from the reset's shapes: no dummy key)
        _timestep = TimeStep(
            obs=init_obs[0],
            action=jnp.zeros((), jnp.int32),
            reward=jnp.zeros((), env.dtype),
            done=jnp.zeros((), env.dtype),
        )
        buffer_state = buffer.init(_timestep)
        if config.get("SEED_WRITE_INDEX", False):  # a per-seed array under vmap (module docstring)
            index = buffer_state.current_index + (rng[0] * 0).astype(jnp.int32)
            buffer_state = buffer_state._replace(current_index=index)

        # INIT NETWORK AND OPTIMIZER
        rng, _rng = jax.random.split(rng)
        network_params = network.init(_rng, jnp.zeros((env.obs_size,), env.dtype))

        def linear_schedule(count):
            frac = 1.0 - (count / config["NUM_UPDATES"])
            return config["LR"] * frac

        lr = linear_schedule if config.get("LR_LINEAR_DECAY", False) else config["LR"]
        tx = optax.adam(learning_rate=lr)

        train_state = CustomTrainState.create(
            apply_fn=network.apply,
            params=network_params,
            target_network_params=jax.tree.map(lambda x: jnp.copy(x), network_params),
            tx=tx,
            timesteps=0,
            n_updates=0,
            episodes=jnp.zeros((), jnp.int32),
        )

        # epsilon-greedy exploration
        def eps_greedy_exploration(rng, q_vals, t):
            rng_a, rng_e = jax.random.split(rng, 2)  # a key for sampling random actions and one for picking
            eps = jnp.clip(
                ((config["EPSILON_FINISH"] - config["EPSILON_START"]) / config["EPSILON_ANNEAL_TIME"]) * t
                + config["EPSILON_START"],
                config["EPSILON_FINISH"],
            )
            greedy_actions = jnp.argmax(q_vals, axis=-1)
            chosed_actions = jnp.where(
                jax.random.uniform(rng_e, greedy_actions.shape) < eps,  # pick the actions that should be random
                jax.random.randint(rng_a, shape=greedy_actions.shape, minval=0, maxval=q_vals.shape[-1]),
                greedy_actions,
            )
            return chosed_actions.astype(jnp.int32)

        # TRAINING LOOP
        def _update_step(runner_state, unused):
            train_state, buffer_state, env_state, last_obs, rng = runner_state

            # STEP THE ENV (VectorEnv carries each env's key: no per-step env keys)
            rng, rng_a = jax.random.split(rng)
            q_vals = network.apply(train_state.params, last_obs)
            action = eps_greedy_exploration(rng_a, q_vals, train_state.n_updates)  # our schedule: over updates
            env_state = venv.step(env_state, action)
            obs, reward, done, info = env_state.obs, env_state.reward, env_state.done, env_state.info
            train_state = train_state.replace(timesteps=train_state.timesteps + config["NUM_ENVS"])

            # BUFFER UPDATE
            timestep = TimeStep(obs=last_obs, action=action, reward=reward, done=done)
            buffer_state = buffer.add(buffer_state, timestep)

            # NETWORKS UPDATE
            def _learn_phase(train_state, rng):
                learn_batch = buffer.sample(buffer_state, rng).experience
                q_next_target = network.apply(train_state.target_network_params, learn_batch.second.obs)  # [B, A]
                q_next_target = jnp.max(q_next_target, axis=-1)  # [B]
                target = learn_batch.first.reward + (1 - learn_batch.first.done) * config["GAMMA"] * q_next_target

                def _loss_fn(params):
                    q_vals = network.apply(params, learn_batch.first.obs)  # [B, A]
                    chosen_action_qvals = jnp.take_along_axis(
                        q_vals, jnp.expand_dims(learn_batch.first.action, axis=-1), axis=-1
                    ).squeeze(axis=-1)
                    return jnp.mean((chosen_action_qvals - target) ** 2)

                loss, grads = jax.value_and_grad(_loss_fn)(train_state.params)
                train_state = train_state.apply_gradients(grads=grads)
                train_state = train_state.replace(n_updates=train_state.n_updates + 1)
                return train_state, loss

            rng, _rng = jax.random.split(rng)
            is_learn_time = (
                buffer.can_sample(buffer_state)  # enough experience in buffer
                & (train_state.episodes >= config["LEARNING_STARTS_EPISODES"])  # pure exploration phase ended
                & (train_state.timesteps % config["TRAINING_INTERVAL"] == 0)  # training interval
            )
            train_state, loss = jax.lax.cond(
                is_learn_time,
                lambda train_state, rng: _learn_phase(train_state, rng),
                lambda train_state, rng: (train_state, jnp.array(0.0)),  # do nothing
                train_state,
                _rng,
            )
            train_state = train_state.replace(episodes=train_state.episodes + jnp.sum(done > 0).astype(jnp.int32))

            # update target network (every TARGET_UPDATE_INTERVAL updates, as ours)
            train_state = jax.lax.cond(
                train_state.n_updates % config["TARGET_UPDATE_INTERVAL"] == 0,
                lambda train_state: train_state.replace(
                    target_network_params=optax.incremental_update(
                        train_state.params, train_state.target_network_params, config["TAU"]
                    )
                ),
                lambda train_state: train_state,
                operand=train_state,
            )

            metrics = {
                "timesteps": train_state.timesteps,
                "updates": train_state.n_updates,
                "loss": loss.mean(),
                "done": done > 0,  # [NUM_ENVS]
                "episode_return": info["episode_return"],  # [NUM_ENVS], where done
            }
            runner_state = (train_state, buffer_state, env_state, obs, rng)
            return runner_state, metrics

        # train
        rng, _rng = jax.random.split(rng)
        runner_state = (train_state, buffer_state, env_state, init_obs, _rng)
        runner_state, metrics = jax.lax.scan(_update_step, runner_state, None, config["NUM_UPDATES"])
        return {"runner_state": runner_state, "metrics": metrics}

    return train


# --------------------------------------------------------------------------
# The shared config and the two programs.


def our_config(task: str, seeds: int, budget: str):
    """The resolved config of ``python -m experiments.run env=<task> algo=dqn_1frame seeds=<S> budget=<b>``."""
    return resolve(from_dict({"env": {"name": task}, "algo": {"name": ALGO}, "seeds": seeds, "budget": budget}))


def peer_config(cfg, total_timesteps: int) -> dict:
    """PureJaxRL's config dict with the values of our resolved ``cfg`` (env steps a seed: ``total_timesteps``).

    Raises:
        ValueError: a setting of ``cfg.algo.dqn`` the peer does not implement.
    """
    d = cfg.algo.dqn
    unsupported = {
        "replay_ratio": (d.replay_ratio, 1),
        "loss": (d.loss, "squared"),
        "double": (d.double, False),
        "input_norm": (d.input_norm, "none"),
    }
    for name, (value, want) in unsupported.items():
        if value != want:
            raise ValueError(f"algo.dqn.{name} must be {want!r} for the peer, got {value!r}")
    num_envs = int(cfg.env.num_envs)
    return {
        "NUM_ENVS": num_envs,
        "BUFFER_SIZE": int(d.buffer_capacity),
        "BUFFER_BATCH_SIZE": int(d.batch_size),
        "TOTAL_TIMESTEPS": int(total_timesteps),
        "EPSILON_START": float(linear_epsilon(jnp.zeros((), jnp.int32), float(d.eps_min), int(d.eps_decay_updates))),
        "EPSILON_FINISH": float(d.eps_min),
        "EPSILON_ANNEAL_TIME": int(d.eps_decay_updates),  # in updates, as ours
        "TARGET_UPDATE_INTERVAL": int(d.target_sync),  # in updates, as ours
        "LR": float(d.lr),
        "LEARNING_STARTS_EPISODES": int(d.learning_starts_episodes),
        "TRAINING_INTERVAL": num_envs * int(d.replay_ratio),  # every vector step
        "LR_LINEAR_DECAY": False,
        "GAMMA": float(d.gamma),
        "TAU": 1.0,  # a hard copy, as ours
        "HIDDEN": tuple(int(h) for h in d.hidden),
        "SEED": int(cfg.seed),
        "NUM_SEEDS": int(cfg.seeds),
    }


class Run(NamedTuple):
    """What a program's call left, for the sanity columns (device arrays until read)."""

    episodes: Any  # [S] finished episodes a seed
    done: Any  # [S, C, E] the last C vector steps
    episode_return: Any  # [S, C, E]


def _mesh(seeds: int, devices: int):
    return distributed.seed_mesh(seeds, devices) if devices > 1 else None


PEERS = {"flashbax": False, "seed_index": True}  # --peers name -> SEED_WRITE_INDEX


def build_peer(cfg, total_timesteps: int, devices: int, window: int, seed_index: bool) -> Callable[[], Run]:
    """The peer, jitted over seeds (``over_devices`` where ``devices`` > 1): ``run()`` trains every seed once."""
    config = dict(peer_config(cfg, total_timesteps), SEED_WRITE_INDEX=seed_index)
    env = loop.build(cfg).env  # exactly our run's env
    mesh = _mesh(cfg.seeds, devices)
    train = jax.vmap(make_train(config, env))
    train_vjit = jax.jit(train if mesh is None else distributed.over_devices(train, mesh))
    rngs = jax.random.split(jax.random.PRNGKey(config["SEED"]), config["NUM_SEEDS"])
    if mesh is not None:
        rngs = distributed.put(rngs, mesh)

    def run() -> Run:
        out = jax.block_until_ready(train_vjit(rngs))
        m = out["metrics"]
        return Run(out["runner_state"][0].episodes, m["done"][:, -window:], m["episode_return"][:, -window:])

    return run


def build_ours(cfg, vector_steps: int, chunk_steps: int, devices: int) -> Callable[[], Run]:
    """Ours as ``loop.train`` runs it (prepare, init, chunks), as ``train_throughput.measure`` times it."""
    setup = loop.build(cfg)
    mesh = _mesh(cfg.seeds, devices)
    k_prep, k_agent = loop.seed_keys(cfg.seed, cfg.seeds)
    if mesh is not None:
        k_prep, k_agent = distributed.put((k_prep, k_agent), mesh)
    prepare, init = loop.make_prepare(setup, mesh), loop.make_init(setup, mesh)
    chunk = loop.make_chunk(setup, chunk_steps, mesh)

    def run() -> Run:
        with loop.cpu_threefry_unrolled():  # as loop.compile_programs lowers the run's programs
            enc, _ = prepare(k_prep)
            state = init(k_agent, enc)
            for _ in range(vector_steps // chunk_steps):
                state, m = chunk(state)
            jax.block_until_ready((state, m))
        return Run(state.episodes, m.done, m.episode_return)

    return run


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _sanity(run: Run) -> dict:
    done = np.asarray(run.done, bool)
    rets = np.asarray(run.episode_return, np.float64)
    n = int(done.sum())
    return {
        "episodes_per_seed_mean": float(np.mean(np.asarray(run.episodes))),
        "window_episodes": n,
        "window_return_mean": float(rets[done].mean()) if n else None,
    }


def measure(cfg, steps: int, devices: int, chunk_steps: int, repeats: int, peers=tuple(PEERS), log=print) -> dict:
    """The peers and ours on ``cfg``'s work, interleaved: each cold, then ``repeats`` steady rounds.

    Args:
        cfg: our resolved ``dqn_1frame`` config (seeds: ``cfg.seeds``).
        steps: env steps a seed (a multiple of ``cfg.env.num_envs * chunk_steps``).
        devices: CPU devices the seeds are split over (a divisor of the seeds).
        chunk_steps: vector steps of our chunks; also the window of the sanity columns.
        repeats: steady rounds.
        peers: names in ``PEERS``.
    Returns:
        ``{"rows": [each peer, ours], "ratio": {peer: {rate: ours / peer}}}``.
    """
    num_envs = int(cfg.env.num_envs)
    vector_steps = steps // num_envs
    if steps % num_envs or vector_steps % chunk_steps:
        raise ValueError(
            f"--steps ({steps}) must be a multiple of env.num_envs * chunk steps ({num_envs} * {chunk_steps})"
        )
    total = vector_steps * num_envs * int(cfg.seeds)  # env steps, all seeds
    jax.block_until_ready(jax.jit(lambda x: x + 1)(jnp.zeros(())))  # the backend's start, before any program
    builders = {
        f"peer_{p}": (lambda p=p: build_peer(cfg, vector_steps * num_envs, devices, chunk_steps, PEERS[p]))
        for p in peers
    }
    builders["ours"] = lambda: build_ours(cfg, vector_steps, chunk_steps, devices)
    runs, cold, steady, last = {}, {}, {k: [] for k in builders}, {}

    def cold_call(name):
        runs[name] = builders[name]()
        return runs[name]()

    for name in builders:
        cold[name], last[name] = _timed(lambda name=name: cold_call(name))
        log(f"{name}: first call (compile included) {cold[name]:.2f} s")
    for r in range(repeats):
        for name in builders:
            s, last[name] = _timed(runs[name])
            steady[name].append(s)
            log(f"{name}: steady round {r + 1}/{repeats} {s:.2f} s")
    rows = []
    for name in builders:
        med = statistics.median(steady[name]) if steady[name] else None
        rows.append(
            {
                "program": name,
                "seeds": int(cfg.seeds),
                "devices": devices,
                "num_envs": num_envs,
                "steps_per_seed": vector_steps * num_envs,
                "env_steps": total,
                "chunk_steps": chunk_steps if name == "ours" else vector_steps,
                "compile_included_s": cold[name],
                "compile_included_steps_per_s_per_device": total / cold[name] / devices,
                "steady_s": steady[name],
                "steady_median_s": med,
                "steady_steps_per_s_per_device": total / med / devices if med else None,
                **_sanity(last[name]),
            }
        )
    ours = rows[-1]
    rates = ("compile_included_steps_per_s_per_device", "steady_steps_per_s_per_device")
    ratio = {r["program"]: {k: (ours[k] / r[k] if ours[k] and r[k] else None) for k in rates} for r in rows[:-1]}
    return {"rows": rows, "ratio": ratio}


# --------------------------------------------------------------------------
# Output.

_LABELS = {
    "peer_flashbax": "PureJaxRL dqn.py port (flashbax's ops)",
    "peer_seed_index": "the port, per-seed write index",
    "ours": f"ours ({ALGO})",
}


def table(res: dict) -> list[str]:
    """The markdown table of a result JSON."""
    f = lambda v, fmt: "-" if v is None else format(v, fmt)  # noqa: E731
    repeats = len(res["rows"][0]["steady_s"])
    window = res["meta"]["window"]
    lines = [
        "| program | seeds | devices | env steps (all seeds) | first call s (compile included) "
        "| env steps/s per device, compile included "
        f"| steady s (median of {repeats}) | env steps/s per device, steady | episodes a seed "
        f"| mean return, last {window} steps |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {_LABELS[r['program']]} | {r['seeds']} | {r['devices']} | {r['env_steps']} | "
            f"{r['compile_included_s']:.2f} | {r['compile_included_steps_per_s_per_device']:.0f} | "
            f"{f(r['steady_median_s'], '.2f')} | {f(r['steady_steps_per_s_per_device'], '.0f')} | "
            f"{r['episodes_per_seed_mean']:.1f} | {f(r['window_return_mean'], '.1f')} |"
        )
    for peer, q in res["ratio"].items():
        lines.append(
            f"| ours / {_LABELS[peer]} | | | | | {f(q['compile_included_steps_per_s_per_device'], '.2f')} | | "
            f"{f(q['steady_steps_per_s_per_device'], '.2f')} | | |"
        )
    return lines


def record(json_path: str, md_path: str = RESULTS_MD, note: str = "") -> None:
    """Writes ``SECTION`` of RESULTS.md from a result JSON (figures are never typed)."""
    res = json.load(open(json_path))
    m = res["meta"]
    lines = [
        f"Command: `{m['command']}`; devices {m['devices']}, {m['cpu_count']} CPU cores, {m['platform']}, "
        f"jax {m['jax']}, Python {m['python']}; code {m['commit']}; date {m['date']}. Generated from `{json_path}`.",
        f"DQN training env steps per second per CPU device, {m['seeds']} seeds split over {m['devices_used']} "
        f"device(s), {m['steps_per_seed']} env steps a seed, on `env={m['task']} algo={ALGO} budget={m['budget']}` "
        f"({m['config_fields']}). Peer: a port of PureJaxRL's `purejaxrl/dqn.py` (commit {PUREJAXRL_COMMIT[:7]}; "
        "its structure, our env, network and schedule, flashbax replaced by the same ops in jax.numpy; "
        "`benchmarks/dqn_peer.py`'s docstring lists every difference); `per-seed write index`: the same training "
        "with the replay's write index a per-seed array, which spares XLA:CPU two copies of the done and action "
        "rings a step (the docstring says why). Ours: `rpsr_jax.train.loop`'s "
        f"prepare, init and {m['window']}-step chunks, lowered as the run lowers them (with JAX's unrolled "
        "threefry, `loop.cpu_threefry_unrolled`; the peers with JAX's default). Compile cache off; peers and ours interleaved in one process: "
        "first calls (compile included) from fresh jits, then steady rounds.",
    ]
    if note:
        lines += ["", note]
    lines += ["", *table(res)]
    write_section(SECTION, lines, md_path)


def _commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True)
        return out.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="cartpole", choices=ENV_NAMES)
    ap.add_argument("--budget", default="cpu", choices=BUDGETS, help="the config's budget (its DQN schedule)")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=20_000, help="env steps a seed")
    ap.add_argument("--devices", type=int, default=1, help="JAX CPU devices the seeds are split over")
    ap.add_argument(
        "--chunk-steps", type=int, default=None, help="vector steps of our chunks (default: train.chunk_steps)"
    )
    ap.add_argument("--repeats", type=int, default=2, help="steady rounds (peers, ours) after the first calls")
    ap.add_argument(
        "--peers", default=",".join(PEERS), help=f"comma-separated peers to run, of {list(PEERS)} (module docstring)"
    )
    ap.add_argument("--out", default="benchmarks/results/dqn_peer_cpu.json")
    ap.add_argument("--record", action="store_true", help=f"write the section {SECTION!r} of {RESULTS_MD}")
    ap.add_argument("--from-json", default=None, help="with --record: record this JSON instead of measuring")
    ap.add_argument("--note", default="", help="a line added to the RESULTS.md section (with --record)")
    args = ap.parse_args(argv)
    if args.from_json:
        if not args.record:
            ap.error("--from-json needs --record")
        record(args.from_json, note=args.note)
        return
    if args.devices > 1:
        distributed.set_cpu_devices(args.devices)  # before anything touches a device
    jax.config.update("jax_enable_compilation_cache", False)  # both compile from scratch
    cfg = our_config(args.task, args.seeds, args.budget)
    chunk_steps = args.chunk_steps or min(cfg.train.chunk_steps, args.steps // cfg.env.num_envs)
    d = cfg.algo.dqn
    meta = {
        "command": "python -m benchmarks.dqn_peer " + " ".join(argv if argv is not None else sys.argv[1:]),
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "devices": [str(x) for x in jax.devices()],
        "devices_used": args.devices,
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "python": platform.python_version(),
        "commit": _commit(),
        "purejaxrl_commit": PUREJAXRL_COMMIT,
        "task": args.task,
        "budget": args.budget,
        "seeds": args.seeds,
        "steps_per_seed": args.steps,
        "window": chunk_steps,
        "peer_config": peer_config(cfg, args.steps),
        "config_fields": (
            f"env.obs_mask={cfg.env.obs_mask}, env.actions={cfg.env.actions}, env.max_steps={cfg.env.max_steps}, "
            f"env.num_envs={cfg.env.num_envs}; algo.dqn: hidden={list(d.hidden)}, lr={d.lr}, gamma={d.gamma}, "
            f"batch_size={d.batch_size}, buffer_capacity={d.buffer_capacity}, "
            f"learning_starts_episodes={d.learning_starts_episodes}, replay_ratio={d.replay_ratio}, "
            f"target_sync={d.target_sync}, eps_min={d.eps_min}, eps_decay_updates={d.eps_decay_updates}"
        ),
    }
    print(f"work: {meta['config_fields']}", flush=True)
    peers = [p for p in args.peers.split(",") if p]
    bad = [p for p in peers if p not in PEERS]
    if bad:
        ap.error(f"--peers: unknown {bad}; allowed: {list(PEERS)}")
    res = measure(cfg, args.steps, args.devices, chunk_steps, args.repeats, peers, log=lambda s: print(s, flush=True))
    res = {"meta": meta, **res, "complete": True}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out + ".tmp", "w") as f:
        json.dump(res, f, indent=2)
    os.replace(args.out + ".tmp", args.out)
    print("\n" + "\n".join(table(res)))
    if args.record:
        record(args.out, note=args.note)


if __name__ == "__main__":
    main()
