"""RPSP (Hefny et al. 2018, "Recurrent Predictive State Policy Networks"; docs/method.md#baselines).

The RPSR filter of RPSR-DQN, prepared the same way (explore, two-stage
regression, optional BPTT refinement: ``rpsr_dqn.make``'s ``prepare``), is
then trained JOINTLY with a reactive softmax policy over the discrete actions,
``pi(a | q_t) = softmax(MLP(q_t))`` with the task's hidden layers.

Training, per seed, inside the loop's per-step ``lax.scan``: every call of
``step`` advances each of the ``E`` environments by one step, acting on the
filter state ``q_t`` with the current parameters, and records the step in a
segment buffer. When ``rollout_len`` steps are recorded, one Adam update is
made of the joint loss, by back-propagation through the filter over the
segment (re-run from the segment's first state, held fixed: truncated BPTT)::

    L = L_pg + value_weight * L_v - entropy * H + pred_weight * L_pred

* ``L_pg = -mean_t log pi(a_t | q_t) A_t``: the variance-reduced policy
  gradient, ``A_t = G_t - V(q_t)`` normalised over the segment, with the
  discounted return-to-go ``G_t`` inside the segment bootstrapped by the
  learned value ``V`` (an MLP on ``q_t``, the task's hidden layers) at the
  segment's end and at time-limit truncations, not at terminations;
* ``L_v = mean_t (G_t - V(q_t))^2``, trains ``V`` only (no gradient into the
  filter: unnormalised returns would swamp the other two terms);
* ``L_pred``: the filter's horizon prediction loss (docs/method.md#refinement), the sum
  of squared errors of ``kron(q_t, phi_fa(a_{t..t+k-1})) W_h`` against the
  next ``k`` observations, for every window of the segment inside one
  episode, averaged over windows. ``pred_weight`` defaults to 1: both terms
  are O(1) per step on CartPole (normalised advantages; horizon errors of a
  2SR-fitted filter ~0.1-1 per window), and the paper weights them equally
  after normalisation.

Trainable: policy and value parameters (Adam, ``lr``) and the filter's
``W_s2ex, W_s2oo, q0, W_h`` (Adam, ``filter_lr``); the feature maps and
bases stay frozen. The current filter is the learner state's ``model`` (an
``RPSRModel``), the policy and value its ``policy.params``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any, NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from rpsr_jax import psr
from rpsr_jax.agents import rpsr_dqn
from rpsr_jax.agents.dqn_agent import AgentHyper
from rpsr_jax.agents.protocol import Acted, Learner, any_over_seeds
from rpsr_jax.settings import Allowed


class MLPHead(nn.Module):
    """MLP on the filter state ``[..., p] -> [..., out]`` (ReLU, Glorot-uniform)."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        init = nn.initializers.xavier_uniform()
        for width in self.hidden:
            x = nn.relu(nn.Dense(width, kernel_init=init)(x))
        return nn.Dense(self.out, kernel_init=init)(x)


class RPSPHyper(NamedTuple):
    """RPSP's joint training of the filter and a softmax policy (docs/method.md#baselines; the loss: this
    module's docstring); the networks' widths, lr and gamma are ``AgentHyper``'s.

    Attributes:
      rollout_len: env steps per environment per policy-gradient update.
      pred_weight: weight of the filter's horizon prediction loss.
      filter_lr: Adam step of the filter parameters (W_s2ex, W_s2oo, q0, W_h).
      entropy: weight of the policy's entropy bonus.
      value_weight: weight of the value loss.
    """

    rollout_len: Annotated[int, Allowed(lo=1, text="an int >= fut_len (the filter's horizon k)")] = 32
    pred_weight: Annotated[float, Allowed(lo=0.0)] = 1.0
    filter_lr: Annotated[float, Allowed(lo=0.0, lo_open=True)] = 1e-4
    entropy: Annotated[float, Allowed(lo=0.0)] = 0.01
    value_weight: Annotated[float, Allowed(lo=0.0)] = 0.5


class PolicyState(NamedTuple):
    """The policy's and value's parameters, ``params = {"policy", "value"}``, and the optimisers' states."""

    params: chex.ArrayTree
    opt_state: optax.OptState  # policy/value Adam
    filter_opt_state: optax.OptState  # filter Adam
    updates: jnp.ndarray  # shape=(), int32


class Segment(NamedTuple):
    """``rollout_len`` recorded steps, leaves ``[K, E, ...]``."""

    a: jnp.ndarray  # int32 action index
    ctrl: jnp.ndarray  # [act_dim] its control vector
    r: jnp.ndarray  # reward
    o_next: jnp.ndarray  # [d_o] observation the action produced (an ended episode's last)
    o_reset: jnp.ndarray  # [d_o] the next episode's first observation where done
    done: jnp.ndarray  # float
    terminal: jnp.ndarray  # float, true terminations only


class LearnerState(NamedTuple):
    """RPSP's learner state for one seed.

    Attributes:
        model: the current (jointly trained) ``RPSRModel``.
        policy: policy/value parameters and both optimisers' states.
        q: the filter state per env at acting time.  # [E, p]
        seg: the segment being recorded, leaves ``[K, E, ...]``.
        seg_q: the filter state at the segment's first step.  # [E, p]
        seg_pos: steps recorded in the segment.  # (), int32
    """

    model: Any
    policy: PolicyState
    q: jnp.ndarray
    seg: Segment
    seg_q: jnp.ndarray
    seg_pos: jnp.ndarray


def returns_to_go(r, done, terminal, boot_trunc, boot_end, gamma: float):
    """Discounted returns inside one segment of one stream, bootstrapped at its end and at truncations.

    Args:
        r, done, terminal, boot_trunc: ``[K]`` (``boot_trunc[t]``: value of the
            truncated episode's last state, used where done and not terminal).
        boot_end: ``[]`` value after the segment's last step.
    Returns:
        ``[K]``.
    """
    chex.assert_rank([r, done, terminal, boot_trunc, boot_end], [1, 1, 1, 1, 0])

    def back(g_next, xs):
        rt, dt, tt, bt = xs
        g_cont = jnp.where(dt > 0, (1.0 - tt) * bt, g_next)
        g = rt + gamma * g_cont
        return g, g

    _, g = jax.lax.scan(back, boot_end, (r, done, terminal, boot_trunc), reverse=True)
    return g


def horizon_loss(model, qs, ctrl, o_next, done, fut_len: int):
    """The horizon loss (docs/method.md#refinement) over the windows of one stream's segment inside one episode.

    Args:
        qs: ``[K, p]`` pre-states (``qs[t]`` has seen everything before ``a_t``).
        ctrl: ``[K, d_a]``; o_next: ``[K, d_o]`` (``o_next[t]`` produced by ``ctrl[t]``); done: ``[K]``.
    Returns:
        ``(sum of squared errors over valid windows, number of valid windows)``.
    """
    k_len = qs.shape[0]
    n_win = k_len - fut_len + 1
    starts = jnp.arange(n_win)
    win = lambda x: jax.vmap(lambda s: jax.lax.dynamic_slice_in_dim(x, s, fut_len))(starts)
    a_w, o_w, d_w = win(ctrl), win(o_next), win(done)
    pred = jax.vmap(lambda q, a: psr.predict(model, q, a))(qs[:n_win], a_w)
    # Valid: no episode ended before the window's last observation.
    valid = jnp.all(d_w[:, :-1] <= 0, axis=1)
    sse = jnp.sum((pred - o_w) ** 2, axis=(1, 2))
    return jnp.sum(jnp.where(valid, sse, 0.0)), jnp.sum(valid)


def _filter_fns():
    """The filter's update and episode start, vmapped over a batch of streams."""
    return (
        jax.vmap(psr.update, in_axes=(None, 0, 0, 0)),
        jax.vmap(psr.init, in_axes=(None, 0)),
    )


def make_joint_loss(n_actions: int, hp: AgentHyper, rh: RPSPHyper = RPSPHyper(), fut_len: int = 10):
    """``joint_loss(params, trainable, model, seg, seg_q) -> (loss, parts)``: the joint loss of one segment
    ``[K, E]`` (the module docstring), with the policy and value heads of ``hp.hidden``."""
    policy = MLPHead(tuple(hp.hidden), n_actions)
    value = MLPHead(tuple(hp.hidden), 1)
    f_update, f_init = _filter_fns()
    gamma = hp.gamma

    def joint_loss(params, tp: psr.Trainable, model, seg: Segment, seg_q):
        m = psr.with_trainable(model, tp)

        def run(q, xs):
            ctrl, o_next, o_reset, done = xs
            q_cont = f_update(m, q, ctrl, o_next)
            q_new = jnp.where(done[:, None] > 0, f_init(m, o_reset), q_cont)
            return q_new, (q, q_cont)

        q_last, (qs, q_conts) = jax.lax.scan(run, seg_q, (seg.ctrl, seg.o_next, seg.o_reset, seg.done))
        logits = policy.apply(params["policy"], qs)  # [K, E, A]
        v_sg = jax.lax.stop_gradient
        # The baseline reads the state without shaping it: the filter is
        # trained by the policy gradient and the prediction loss only.
        v = value.apply(params["value"], v_sg(qs))[..., 0]  # [K, E]
        boot_trunc = v_sg(value.apply(params["value"], q_conts)[..., 0])
        boot_end = v_sg(value.apply(params["value"], q_last)[..., 0])
        g = jax.vmap(lambda *a: returns_to_go(*a, gamma=gamma), in_axes=(1, 1, 1, 1, 0), out_axes=1)(
            seg.r, seg.done, seg.terminal, boot_trunc, boot_end
        )
        adv = v_sg(g - v)
        adv = (adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8)
        logp = jax.nn.log_softmax(logits)
        logp_a = jnp.take_along_axis(logp, seg.a[..., None], axis=-1)[..., 0]
        pg = -jnp.mean(logp_a * adv)
        vloss = jnp.mean((v_sg(g) - v) ** 2)
        ent = -jnp.mean(jnp.sum(jnp.exp(logp) * logp, axis=-1))
        sse, n = jax.vmap(lambda *a: horizon_loss(m, *a, fut_len=fut_len), in_axes=1)(
            qs, seg.ctrl, seg.o_next, seg.done
        )
        pred = jnp.sum(sse) / jnp.maximum(jnp.sum(n), 1)
        total = pg + rh.value_weight * vloss - rh.entropy * ent + rh.pred_weight * pred
        return total, {"pg": pg, "value": vloss, "entropy": ent, "pred": pred}

    return joint_loss


def make_learner(venv, hp: AgentHyper, rh: RPSPHyper = RPSPHyper(), fut_len: int = 10) -> Learner:
    """RPSP as a ``protocol.Learner`` for one seed; ``prepared``: the fitted ``RPSRModel``."""
    action_values = jnp.asarray(venv.env.action_values)
    n_actions = int(action_values.shape[0])
    num_envs = int(venv.num_envs)
    K = int(rh.rollout_len)
    if K < fut_len:
        raise ValueError(f"RPSPHyper.rollout_len must be >= fut_len ({fut_len}), got {K}")
    policy = MLPHead(tuple(hp.hidden), n_actions)
    value = MLPHead(tuple(hp.hidden), 1)
    pv_opt = optax.adam(hp.lr)
    f_opt = optax.adam(rh.filter_lr)
    f_update, f_init = _filter_fns()
    grad_fn = jax.value_and_grad(make_joint_loss(n_actions, hp, rh, fut_len), argnums=(0, 1), has_aux=True)

    def update(ls: LearnerState):
        tp = psr.trainable(ls.model)
        (loss, _), (g_pv, g_f) = grad_fn(ls.policy.params, tp, ls.model, ls.seg, ls.seg_q)
        u_pv, pv_state = pv_opt.update(g_pv, ls.policy.opt_state, ls.policy.params)
        u_f, f_state = f_opt.update(g_f, ls.policy.filter_opt_state, tp)
        params = optax.apply_updates(ls.policy.params, u_pv)
        tp = optax.apply_updates(tp, u_f)
        pol = PolicyState(params, pv_state, f_state, ls.policy.updates + 1)
        return pol, psr.with_trainable(ls.model, tp), loss

    def init(keys: jax.Array, env_state, model) -> LearnerState:
        obs = env_state.obs
        q = f_init(model, obs)
        params = {"policy": policy.init(keys[0], q[0]), "value": value.init(keys[1], q[0])}
        tp = psr.trainable(model)
        pol = PolicyState(params, pv_opt.init(params), f_opt.init(tp), jnp.zeros((), jnp.int32))
        fz = jnp.zeros((K, num_envs), obs.dtype)
        seg = Segment(
            a=jnp.zeros((K, num_envs), jnp.int32),
            ctrl=jnp.zeros((K, num_envs, action_values.shape[1]), obs.dtype),
            r=fz,
            o_next=jnp.zeros((K,) + obs.shape, obs.dtype),
            o_reset=jnp.zeros((K,) + obs.shape, obs.dtype),
            done=fz,
            terminal=fz,
        )
        return LearnerState(model, pol, q, seg, q, jnp.zeros((), jnp.int32))

    def act(ls: LearnerState, env_state, key) -> Acted:
        logits = policy.apply(ls.policy.params["policy"], ls.q)
        actions = jax.random.categorical(key, logits).astype(jnp.int32)
        return Acted(actions, jnp.zeros((), ls.q.dtype))

    def observe(ls: LearnerState, acted: Acted, env_state) -> LearnerState:
        actions, info, dt = acted.actions, env_state.info, ls.q.dtype
        ctrl = action_values[actions].astype(dt)
        done = env_state.done > 0
        q_cont = f_update(ls.model, ls.q, ctrl, info["terminal_obs"])
        q = jnp.where(done[:, None], f_init(ls.model, env_state.obs), q_cont)
        rec = Segment(
            actions,
            ctrl,
            env_state.reward.astype(dt),
            info["terminal_obs"],
            env_state.obs,
            done.astype(dt),
            info["terminated"].astype(dt),
        )
        seg = jax.tree.map(lambda s, x: s.at[ls.seg_pos].set(x), ls.seg, rec)
        return ls._replace(q=q, seg=seg, seg_pos=ls.seg_pos + 1)

    def learn(ls: LearnerState, episodes, key):
        full = ls.seg_pos >= K
        keep = (ls.policy, ls.model, jnp.zeros((), ls.q.dtype))
        # One update every K steps: the cond's predicate is or-ed over the seeds
        # (they step in lockstep), so that under the loop's vmap the update is
        # skipped on the other K - 1 steps instead of computed and discarded.
        pol, model, loss = jax.lax.cond(
            any_over_seeds(full),
            lambda: jax.tree.map(lambda a, b: jnp.where(full, a, b), update(ls), keep),
            lambda: keep,
        )
        # The next segment starts from the state the env is now in (the filter
        # state is carried on with the parameters it was computed with).
        seg_q = jnp.where(full, ls.q, ls.seg_q)
        return ls._replace(model=model, policy=pol, seg_q=seg_q, seg_pos=jnp.where(full, 0, ls.seg_pos)), loss

    return Learner(
        init=init,
        act=act,
        observe=observe,
        learn=learn,
        finite=lambda ls: jnp.all(jnp.isfinite(ls.q)),
        params=lambda ls: {"q": ls.policy.params, "encoder": ls.model},
        init_keys=2,
        step_keys=1,
    )


def make(
    env,
    fit: psr.PSRConfig,
    refine: psr.RefineConfig | None,
    rh: RPSPHyper = RPSPHyper(),
    *,
    explore_episodes: int,
    explore_max_len: int,
):
    """``(encoder, prepare, make_learner, prepare_parts)`` for ``algorithms.AlgoSpec``: RPSR-DQN's prepare
    and its parts (``rpsr_dqn.make``, the same arguments), RPSP's agent with ``rh``."""
    encoder, prepare, parts = rpsr_dqn.make(
        env, fit, refine, explore_episodes=explore_episodes, explore_max_len=explore_max_len
    )
    fut_len = int(fit.fut_len)
    return encoder, prepare, lambda venv, encoder, hp: make_learner(venv, hp, rh, fut_len), parts
