"""RPSR-DQN (the paper's Algorithm 1, SPEC sections 1 and 6): explore, fit, refine, then DQN.

Per seed, all under ``vmap`` by the caller:

1. explore: ``explore_episodes`` random-policy episodes of at most
   ``explore_max_len`` observations (the task's training time limit does not
   apply: SPEC sec. 6), never stepped past termination; the budget
   is stated in episodes, and the usable windows they give are counted and
   reported (SPEC section 2);
2. fit: RFF + PCA features and the two-stage regression (``rpsr_jax.psr.fit``);
3. refine: BPTT of the horizon loss (``rpsr_jax.psr.refine``), optional;
4. the DQN then acts on the frozen filter's state (``encoders.psr_encoder``).

The filter's prediction errors before and after refinement are measured on
separate held-out random-policy episodes and reported.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rpsr_jax import psr
from rpsr_jax.agents.encoders import psr_encoder
from rpsr_jax.envs.rollout import random_episodes

# Rows of window data kept for the fit when the padded batch is much larger
# than the windows it holds (random CartPole episodes are short: SPEC section 2).
_COMPACT_ROWS = 16384
_COMPACT_ABOVE = 32768


def psr_config(cfg) -> psr.PSRConfig:
    """The PSR fit settings of a resolved ``ExperimentConfig``."""
    pc = cfg.algo.psr
    n, t = int(pc.explore_episodes), int(pc.explore_max_len)
    slots = n * max(t - pc.past_len - pc.fut_len, 0)
    return psr.PSRConfig(
        p=int(pc.p),
        past_len=int(pc.past_len),
        fut_len=int(pc.fut_len),
        num_rff=int(pc.num_rff),
        kw=float(pc.kw),
        reg=float(pc.reg),
        scale_inputs=bool(pc.scale_inputs),
        block_rows=int(pc.block_rows),
        max_windows=_COMPACT_ROWS if slots > _COMPACT_ABOVE else None,
    )


def refine_config(cfg) -> psr.RefineConfig:
    """The refinement settings; the skip of padding by where the preparation runs.

    Seeds are ``lax.map``-ped on the CPU (``train.loop.over_seeds``), where
    skipping padding is real (RefineConfig's default chunk and growth), and
    ``vmap``-ped on an accelerator, where any skip becomes a select that runs
    every branch: there one scan over all steps (``chunk=0``: no skip, no
    per-chunk overhead; ``psr.RefineConfig``).
    """
    pc = cfg.algo.psr
    on_cpu = cfg.train.prepare_on == "cpu" or jax.default_backend() == "cpu"
    skip = {} if on_cpu else dict(chunk=0)
    return psr.RefineConfig(lr=float(pc.refine_lr), max_epochs=int(pc.refine_epochs),
                            block_rows=int(pc.block_rows), **skip)


def num_eval_episodes(cfg) -> int:
    return max(20, int(cfg.algo.psr.explore_episodes) // 10)


def usable_windows(lengths: jnp.ndarray, past_len: int, fut_len: int) -> jnp.ndarray:
    """Windows ``t in [L, len - k)`` per episode, summed. ``lengths [N] -> []``."""
    return jnp.sum(jnp.maximum(lengths - past_len - fut_len, 0))


def prediction_errors(model: psr.RPSRModel, obs, act, lengths) -> dict:
    """Held-out mean squared prediction errors of the filter, per observed value.

    Pre-states ``q_0 = q0``, ``q_{t+1} = f(q_t, o_t, a_t)``; the one-step
    prediction of ``o_t`` is ``kron(q_t, phi_a(a_t)) W_1s`` and the horizon
    prediction of ``o_{t..t+k-1}`` is ``kron(q_t, phi_fa(a_{t..t+k-1})) W_h``.
    Both are compared with the training-free predictors "the mean of these
    episodes' observations" and "the last observation held constant".

    Args:
        obs: ``[N, T, d_o]``; act: ``[N, T, d_a]``; lengths: ``[N]``.
    Returns:
        dict of scalars: ``one_step``, ``horizon``, ``one_step_persistence``,
        ``horizon_persistence``, ``mean_predictor``.
    """
    k = model.W_h.shape[1] // obs.shape[-1]
    n, t_max, d_o = obs.shape

    def per_traj(o, a, ln):
        def step(q, xs):
            oo, aa = xs
            return psr.model_update(model, q, oo, aa), q

        _, q_pre = jax.lax.scan(step, model.q0, (o, a))  # [T, p], q_pre[t] = q_t
        one = jax.vmap(lambda q, aa: psr.predict_one_step(model, q, aa))(q_pre, a)
        starts = jnp.arange(t_max - k + 1)
        a_win = jax.vmap(lambda s: jax.lax.dynamic_slice_in_dim(a, s, k))(starts)
        o_win = jax.vmap(lambda s: jax.lax.dynamic_slice_in_dim(o, s, k))(starts)
        hor = jax.vmap(lambda q, aw: psr.predict_horizon(model, q, aw))(q_pre[: t_max - k + 1], a_win)
        t = jnp.arange(t_max)
        m1 = (t < ln) & (t >= 1)
        mh = (starts + k <= ln) & (starts >= 1)
        e1 = jnp.sum(jnp.where(m1[:, None], (one - o) ** 2, 0.0))
        eh = jnp.sum(jnp.where(mh[:, None, None], (hor - o_win) ** 2, 0.0))
        prev = jnp.concatenate([o[:1], o[:-1]], axis=0)
        p1 = jnp.sum(jnp.where(m1[:, None], (prev - o) ** 2, 0.0))
        ph = jnp.sum(jnp.where(mh[:, None, None], (o_win - prev[: t_max - k + 1, None, :]) ** 2, 0.0))
        return e1, eh, p1, ph, jnp.sum(m1), jnp.sum(mh)

    e1, eh, p1, ph, n1, nh = jax.vmap(per_traj)(obs, act, lengths)
    valid = (jnp.arange(t_max)[None, :] < lengths[:, None])[..., None]
    mean = jnp.sum(jnp.where(valid, obs, 0.0), axis=(0, 1)) / jnp.maximum(jnp.sum(valid), 1)
    mean_err = jnp.sum(jnp.where(valid, (obs - mean) ** 2, 0.0)) / jnp.maximum(jnp.sum(valid) * d_o, 1)
    d1 = jnp.maximum(jnp.sum(n1) * d_o, 1)
    dh = jnp.maximum(jnp.sum(nh) * d_o * k, 1)
    return {
        "one_step": jnp.sum(e1) / d1,
        "horizon": jnp.sum(eh) / dh,
        "one_step_persistence": jnp.sum(p1) / d1,
        "horizon_persistence": jnp.sum(ph) / dh,
        "mean_predictor": mean_err,
    }


def make(cfg, env):
    """``(encoder, prepare)`` for RPSR-DQN on ``env`` from a resolved config.

    ``prepare(key) -> (model, report)`` for one seed; ``report`` holds the
    exploration counts and the prediction errors before/after refinement.
    """
    pc = cfg.algo.psr
    fit_cfg = psr_config(cfg)
    ref_cfg = refine_config(cfg)
    n_explore, max_len = int(pc.explore_episodes), int(pc.explore_max_len)
    n_eval = num_eval_episodes(cfg)
    # Exploration episodes last up to explore_max_len observations whatever the
    # training time limit (SPEC sec. 6: Reacher explored 50 x 500, its limit of
    # 50 lifted); they still end at termination (SPEC sec. 2).
    explore_env = env.without_time_limit()

    def prepare(key):
        k_explore, k_eval, k_fit = jax.random.split(key, 3)
        data = random_episodes(explore_env, k_explore, n_explore, max_len)
        held = random_episodes(explore_env, k_eval, n_eval, max_len)
        model = psr.fit(k_fit, data.obs, data.act, data.lengths, fit_cfg)
        report = {
            "explore_episodes": jnp.asarray(n_explore),
            "explore_env_steps": jnp.sum(data.lengths - 1),
            "usable_windows": usable_windows(data.lengths, fit_cfg.past_len, fit_cfg.fut_len),
            "usable_episodes": jnp.sum(data.lengths >= fit_cfg.past_len + fit_cfg.fut_len + 1),
            "before_refine": prediction_errors(model, held.obs, held.act, held.lengths),
        }
        if pc.refine:
            model, hist = psr.refine(model, data.obs, data.act, data.lengths, ref_cfg)
            report["after_refine"] = prediction_errors(model, held.obs, held.act, held.lengths)
            report["refine_epochs"] = hist.num_epochs
            report["refine_val_init"] = hist.val_init
            report["refine_val_best"] = hist.best_val
        return model, report

    return psr_encoder(), prepare
