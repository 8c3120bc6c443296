"""RPSR-DQN (the paper's Algorithm 1; docs/method.md#pipeline, #q-learning): explore, fit, refine, then DQN.

Per seed, all under ``vmap`` by the caller:

1. explore: ``explore_episodes`` random-policy episodes of at most
   ``explore_max_len`` observations (the task's training time limit does not
   apply: docs/method.md#hyperparameters), never stepped past termination; the budget
   is stated in episodes, and the usable windows they give are counted and
   reported (docs/method.md#features);
2. fit: RFF + PCA features and the two-stage regression (``rpsr_jax.psr.fit``);
3. refine: BPTT of the horizon loss (``rpsr_jax.psr.refine``), optional;
4. the DQN then acts on the frozen filter's state (``encoders.psr_encoder``).

The filter's prediction errors before and after refinement are measured on
separate held-out random-policy episodes and reported.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from rpsr_jax import psr
from rpsr_jax.agents.encoders import psr_encoder, split_flag
from rpsr_jax.agents.input_norm import Normalized, feature_stats, standardized
from rpsr_jax.agents.protocol import PrepareParts
from rpsr_jax.envs.rollout import random_episode_sets
from rpsr_jax.psr import bptt, readout

# Rows of window data kept for the fit when the padded batch is much larger
# than the windows it holds (random CartPole episodes are short: docs/method.md#features).
_COMPACT_ROWS = 16384
_COMPACT_ABOVE = 32768


def max_windows(explore_episodes: int, explore_max_len: int, past_len: int, fut_len: int) -> int | None:
    """``psr.PSRConfig.max_windows`` for this exploration: the rows of window data the fit keeps
    when the padded batch is much larger than the windows it holds, else None (all of them)."""
    slots = explore_episodes * max(explore_max_len - past_len - fut_len, 0)
    return _COMPACT_ROWS if slots > _COMPACT_ABOVE else None


def num_eval_episodes(explore_episodes: int) -> int:
    """Held-out random-policy episodes the filter's prediction errors are measured on."""
    return max(20, int(explore_episodes) // 10)


def usable_windows(lengths: jnp.ndarray, past_len: int, fut_len: int) -> jnp.ndarray:
    """Windows ``t in [L, len - k)`` per episode, summed. ``lengths [N] -> []``."""
    return jnp.sum(jnp.maximum(lengths - past_len - fut_len, 0))


def prediction_errors(model: psr.RPSRModel, obs, act, lengths, present=None) -> dict:
    """Held-out mean squared prediction errors of the filter, per observed value.

    Pre-states ``q_0 = q0``, ``q_{t+1} = f(q_t, a_t, o_t)``; the one-step
    prediction of ``o_t`` is ``kron(q_t, phi_a(a_t)) W_1s`` and the horizon
    prediction of ``o_{t..t+k-1}`` is ``kron(q_t, phi_fa(a_{t..t+k-1})) W_h``.
    Both are compared with the training-free predictors "the mean of these
    episodes' observations" and "the last observation held constant".

    Args:
        obs: ``[N, T, d_o]``; act: ``[N, T, d_a]``; lengths: ``[N]``.
        present: ``[N, T]`` bool, or None (every observation present): the filter steps through an absent
          observation on the action alone (``psr.update``'s ``present``), only present observations are
          predicted and averaged, and "the last observation" is the last present one.
    Returns:
        dict of scalars: ``one_step``, ``horizon``, ``one_step_persistence``,
        ``horizon_persistence``, ``mean_predictor``.
    """
    k = model.W_h.shape[1] // obs.shape[-1]
    n, t_max, d_o = obs.shape
    given = present is not None
    if present is None:
        present = jnp.ones((n, t_max), bool)

    def per_traj(o, a, ln, pr):
        def step(q, xs):
            oo, aa, pp = xs
            return (psr.update(model, q, aa, oo, present=pp) if given else psr.update(model, q, aa, oo)), q

        _, q_pre = jax.lax.scan(step, model.q0, (o, a, pr))  # [T, p], q_pre[t] = q_t
        one = jax.vmap(lambda q, aa: psr.predict(model, q, aa[None])[0])(q_pre, a)
        starts = jnp.arange(t_max - k + 1)
        a_win = jax.vmap(lambda s: jax.lax.dynamic_slice_in_dim(a, s, k))(starts)
        o_win = jax.vmap(lambda s: jax.lax.dynamic_slice_in_dim(o, s, k))(starts)
        hor = jax.vmap(lambda q, aw: psr.predict(model, q, aw))(q_pre[: t_max - k + 1], a_win)
        p_win = jax.vmap(lambda s: jax.lax.dynamic_slice_in_dim(pr, s, k))(starts)  # [W, k]
        t = jnp.arange(t_max)
        m1 = (t < ln) & (t >= 1) & pr
        mh = ((starts + k <= ln) & (starts >= 1))[:, None] & p_win  # [W, k]
        e1 = jnp.sum(jnp.where(m1[:, None], (one - o) ** 2, 0.0))
        eh = jnp.sum(jnp.where(mh[..., None], (hor - o_win) ** 2, 0.0))
        # the last present observation before t (o_0 where none is)
        last = jax.lax.scan(lambda c, x: (jnp.where(x[1], x[0], c),) * 2, o[0], (o, pr))[1]
        prev = jnp.concatenate([o[:1], last[:-1]], axis=0)
        p1 = jnp.sum(jnp.where(m1[:, None], (prev - o) ** 2, 0.0))
        ph = jnp.sum(jnp.where(mh[..., None], (o_win - prev[: t_max - k + 1, None, :]) ** 2, 0.0))
        return e1, eh, p1, ph, jnp.sum(m1), jnp.sum(mh)

    e1, eh, p1, ph, n1, nh = jax.vmap(per_traj)(obs, act, lengths, present)
    valid = ((jnp.arange(t_max)[None, :] < lengths[:, None]) & present)[..., None]
    mean = jnp.sum(jnp.where(valid, obs, 0.0), axis=(0, 1)) / jnp.maximum(jnp.sum(valid), 1)
    mean_err = jnp.sum(jnp.where(valid, (obs - mean) ** 2, 0.0)) / jnp.maximum(jnp.sum(valid) * d_o, 1)
    d1 = jnp.maximum(jnp.sum(n1) * d_o, 1)
    dh = jnp.maximum(jnp.sum(nh) * d_o, 1)
    return {
        "one_step": jnp.sum(e1) / d1,
        "horizon": jnp.sum(eh) / dh,
        "one_step_persistence": jnp.sum(p1) / d1,
        "horizon_persistence": jnp.sum(ph) / dh,
        "mean_predictor": mean_err,
    }


class Stages(NamedTuple):
    """RPSR-DQN's preparation for one seed, stage by stage (``make``'s ``prepare`` runs them in turn).

    Attributes:
      explore: ``key -> (data, held, k_fit)``: the exploration episodes, the held-out episodes
        the prediction errors are measured on (``envs.rollout.Episodes``) and the fit's key.
      fit: ``(k_fit, data) -> model``: ``psr.fit``.
      refine: ``(model, data) -> (model, psr.RefineHistory)``: ``psr.refine``; None without refinement.
      errors: ``(model, held) -> dict``: :func:`prediction_errors`.
      refine_start, refine_epochs, refine_result: ``refine`` in parts (``make``'s ``parts``):
        ``(model, data) -> state``, ``(model, data, state, epochs) -> state`` and
        ``(model, data, state) -> (model, psr.RefineHistory)``.
    """

    explore: Callable
    fit: Callable
    refine: Callable | None
    errors: Callable
    refine_start: Callable
    refine_epochs: Callable
    refine_result: Callable


def stages(
    env,
    fit: psr.PSRConfig,
    refine: psr.RefineConfig | None,
    *,
    explore_episodes: int,
    explore_max_len: int,
    flagged: bool = False,
) -> Stages:
    """The stages of ``make``'s ``prepare`` (arguments as there), each a pure function of one seed."""
    n_explore, max_len = int(explore_episodes), int(explore_max_len)
    n_eval = num_eval_episodes(n_explore)
    # Exploration episodes last up to explore_max_len observations whatever the
    # training time limit (docs/method.md#hyperparameters: Reacher explored 50 x 500, its
    # limit of 50 lifted); they still end at termination (docs/method.md#features).
    explore_env = env.without_time_limit()

    def explore(key):
        k_explore, k_eval, k_fit = jax.random.split(key, 3)
        # one rollout for both sets: the env's step is compiled once
        data, held = random_episode_sets(explore_env, (k_explore, k_eval), (n_explore, n_eval), max_len)
        return data, held, k_fit

    def filt(obs):  # the filter's observations and which are present (None: all)
        return split_flag(obs) if flagged else (obs, None)

    def fit_stage(k_fit, data):
        obs, present = filt(data.obs)
        return psr.fit(k_fit, obs, data.act, data.lengths, fit, present=present)

    def refine_stage(model, data):
        obs, present = filt(data.obs)
        return psr.refine(model, obs, data.act, data.lengths, refine, present=present)

    def errors(model, held):
        obs, present = filt(held.obs)
        return prediction_errors(model, obs, held.act, held.lengths, present)

    # refine_stage in parts (psr.bptt's refine_start, refine_epochs and refine_result, then the read-out's refit)
    def refine_start(model, data):
        obs, present = filt(data.obs)
        return bptt.refine_start(model, obs, data.act, data.lengths, refine, present)

    def refine_epochs(model, data, state, epochs):
        obs, present = filt(data.obs)
        return bptt.refine_epochs(model, obs, data.act, data.lengths, state, epochs, refine, present)

    def refine_result(model, data, state):  # psr.refine's end: the one-step read-out refit on the refined filter
        obs, present = filt(data.obs)
        refined, hist = bptt.refine_result(model, state)
        reg, rows = refined.filter.reg, refine.block_rows
        return readout.with_one_step_readout(refined, obs, data.act, data.lengths, reg, rows, present), hist

    return Stages(
        explore, fit_stage, None if refine is None else refine_stage, errors, refine_start, refine_epochs, refine_result
    )


def make(
    env,
    fit: psr.PSRConfig,
    refine: psr.RefineConfig | None,
    *,
    explore_episodes: int,
    explore_max_len: int,
    psr_input: str = "q",
    input_norm: bool = False,
    flagged: bool = False,
):
    """``(encoder, prepare, parts)`` for RPSR-DQN on ``env``.

    Args:
      fit: the PSR fit (``psr.fit``); refine: the BPTT refinement (``psr.refine``), None for none.
      explore_episodes, explore_max_len: the random-policy exploration the fit is made on.
      psr_input: the Q-network's input (``encoders.psr_encoder``): ``q`` or ``q_obs``.
      input_norm: standardise the Q-network's input with its mean and standard
        deviation over the exploration episodes, measured on the final filter
        (``input_norm.feature_stats``); the parameters are then
        ``input_norm.Normalized(model, norm)``.
      flagged: ``env`` flickers and its observations end with the absent flag (``encoders.split_flag``): the
        filter is fitted, refined, measured and run on the values before it, told which are present
        (docs/method.md#missing-observations). False: the flag, where there is one, is one more observed value.

    ``prepare(key) -> (params, report)`` for one seed runs :func:`stages` in turn; ``report``
    holds the exploration counts and the prediction errors before/after refinement.
    ``parts(every) -> protocol.PrepareParts``: the same preparation with its refinement in blocks of
    ``every`` epochs (``bptt.refine_epochs``); None without refinement.
    """
    st = stages(env, fit, refine, explore_episodes=explore_episodes, explore_max_len=explore_max_len, flagged=flagged)
    n_explore = int(explore_episodes)
    encoder = psr_encoder(psr_input, flagged)

    def explored(key):
        data, held, k_fit = st.explore(key)
        model = st.fit(k_fit, data)
        report = {
            "explore_episodes": jnp.asarray(n_explore),
            "explore_env_steps": jnp.sum(data.lengths - 1),
            "usable_windows": usable_windows(data.lengths, fit.past_len, fit.fut_len),
            "usable_episodes": jnp.sum(data.lengths >= fit.past_len + fit.fut_len + 1),
        }
        return data, held, model, report

    def finished(data, held, model, report, refined=None, hist=None):
        if refined is None:
            report["before_refine"] = st.errors(model, held)
        else:
            # both models' errors as one computation (lax.map), compiled once
            both = jax.lax.map(lambda m: st.errors(m, held), jax.tree.map(lambda *m: jnp.stack(m), model, refined))
            report["before_refine"], report["after_refine"] = (jax.tree.map(lambda e: e[i], both) for i in (0, 1))
            model = refined
            report["refine_epochs"] = hist.num_epochs
            report["refine_val_init"] = hist.val_init
            report["refine_val_best"] = hist.best_val
        if input_norm:
            return Normalized(model, feature_stats(encoder, model, data, env.action_values)), report
        return model, report

    def prepare(key):
        data, held, model, report = explored(key)
        if st.refine is None:
            return finished(data, held, model, report)
        return finished(data, held, model, report, *st.refine(model, data))

    def parts(every: int) -> PrepareParts:
        def start(key):
            data, held, model, report = explored(key)
            return dict(data=data, held=held, model=model, report=report, refine=st.refine_start(model, data))

        def advance(carry):
            return dict(carry, refine=st.refine_epochs(carry["model"], carry["data"], carry["refine"], every))

        def position(carry):
            return carry["refine"]["e"], carry["refine"]["done"] | (carry["refine"]["e"] >= refine.max_epochs)

        def finish(carry):
            refined, hist = st.refine_result(carry["model"], carry["data"], carry["refine"])
            return finished(carry["data"], carry["held"], carry["model"], dict(carry["report"]), refined, hist)

        return PrepareParts(start, advance, position, finish, int(refine.max_epochs), "refinement epochs")

    return (standardized(encoder) if input_norm else encoder), prepare, (None if refine is None else parts)
