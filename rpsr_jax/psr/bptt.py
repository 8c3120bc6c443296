"""Refinement of the 2SR filter by back-propagation through time (docs/method.md#refinement).

`refine_bptt` is one pure function of fixed-shape arrays: a lax.while_loop over
epochs, a lax.scan over trajectories inside each epoch, and the schedule
logic as selects, so it jits with a static config and vmaps over seeds:

    refine_seeds = jax.jit(jax.vmap(lambda m, o, a, l: refine_bptt(m, o, a, l, rcfg)))

The public `rpsr_jax.psr.refine` checks its inputs, runs it and refits the
one-step read-out on the refined filter's states (`rpsr_jax.psr.readout`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Annotated, Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax

from rpsr_jax.psr._doc import document_fields
from rpsr_jax.psr.features import BLOCK_ROWS, apply_features_blocked, kron_rows
from rpsr_jax.psr.filter import filter_scan
from rpsr_jax.psr.regression import RPSRModel
from rpsr_jax.settings import Allowed, check_fields


@dataclasses.dataclass(frozen=True)
class RefineConfig:
    """BPTT settings of `rpsr_jax.psr.refine` (defaults: docs/method.md#refinement). Frozen and hashable.

    Validation runs before training, after every ``check_every``-th epoch and
    after the last epoch (``max_epochs``), so every config validates at least
    once and every epoch can be returned.

    Attributes:
      lr: Adam's step size of refinement, applied to its normalised update.
      b1: Adam's beta_1.
      b2: Adam's beta_2.
      max_epochs: BPTT epochs of refinement at most (one epoch: one Adam step per training trajectory, or per
        batch of ``batch``).
      num_val: the last num_val trajectories validate; the others train.
      check_every: epochs between validation checks (plus one after the last epoch).
      tol: relative tolerance: a rise above (1 + tol) x best (or a non-finite validation loss) reverts and halves
        the step; a change below tol stops.
      min_lr: refinement stops when halving the step would take it below min_lr.
      chunk: the filter is unrolled in chunks of ``chunk`` steps and the work on the padding after an episode's
        end is skipped (the same loss and gradient). A training step unrolls only the shortest of the prefix
        lengths ``prefix_steps(T, chunk, growth)`` that holds every valid state (lax.switch); validation skips
        whole chunks past the last valid state (lax.cond). Real skips where seeds are lax.map-ped (the CPU);
        under vmap every branch runs, so there ``chunk=0`` (one scan over all steps) is the faster.
        benchmarks/RESULTS.md, "Refinement variants", compares the schedules.
      growth: each prefix length (the unroll length of a training step) about this many times the last, in
        multiples of chunk: fewer lengths compile faster, more skip more padding. The loss and gradient are those
        of the full unroll whatever the growth (within float32 rounding).
      block_rows: padded steps whose random features are made at once when the trajectories' frozen features
        are precomputed; sets that step's memory, not its results.
      batch: training trajectories per Adam step. 1: one step per trajectory, in their order (the authors'
        code's; the paper's Algorithm 1 steps at every time step). B > 1: each step the mean gradient of B trajectories (their losses those of B = 1, vmapped);
        the training trajectories are sorted by length once and cut into ceil(N_train / B) batches of similar
        lengths (the least padding), visited in an order shuffled every epoch by a fixed key. A batch unrolls
        the shortest prefix length that holds its longest trajectory's valid states. On the CartPole paper budget
        with 8 seeds (results/cartpole_refine_batch_cpu) B = 16 ended refinement at a higher validation loss than
        B = 1 (mean of seeds 0.341 against 0.196) and with lower returns (last-25 mean 163.7 against 183.6,
        two-sided Welch p = 0.08; best running mean 195.6 against 199.9, p = 0.05); their preparation times, on a
        shared CPU, were not measured side by side.
    """

    lr: Annotated[float, Allowed(lo=0.0, lo_open=True)] = 1e-4
    b1: Annotated[float, Allowed(lo=0.0, hi=1.0, hi_open=True)] = 0.9
    b2: Annotated[float, Allowed(lo=0.0, hi=1.0, hi_open=True)] = 0.999
    max_epochs: Annotated[int, Allowed(lo=1)] = 100
    num_val: Annotated[int, Allowed(lo=1)] = 10
    check_every: Annotated[int, Allowed(lo=1)] = 5
    tol: Annotated[float, Allowed(lo=0.0, lo_open=True)] = 1e-3
    min_lr: Annotated[float, Allowed(lo=0.0, lo_open=True)] = 1e-5
    chunk: Annotated[int, Allowed(lo=0)] = 5
    growth: Annotated[float, Allowed(lo=1.0, lo_open=True)] = 1.25
    block_rows: Annotated[int, Allowed(lo=1)] = BLOCK_ROWS
    batch: Annotated[int, Allowed(lo=1)] = 1

    def __post_init__(self):
        check_fields(self)  # each field's type and Allowed
        if self.min_lr > self.lr:
            raise ValueError(f"RefineConfig.min_lr={self.min_lr} exceeds lr={self.lr}")


@document_fields
class Trainable(NamedTuple):
    """The parameters refinement trains (docs/method.md#refinement); everything else stays frozen.

    Attributes:
      W_h: [p*K_fa, k*d_o]: the horizon read-out (RPSRModel.W_h).
      W_s2ex: [p, K_efo*K_efa]: RPSRModel.filter.W_s2ex.
      W_s2oo: [p, K_oo*K_a]: RPSRModel.filter.W_s2oo.
      q0: [p]: the initial state (RPSRModel.q0).
    """

    W_h: jax.Array
    W_s2ex: jax.Array
    W_s2oo: jax.Array
    q0: jax.Array


@document_fields
class RefineHistory(NamedTuple):
    """Fixed-size record of a refinement (docs/method.md#refinement), E = RefineConfig.max_epochs.

    NaN where an epoch did not run or did not validate. Every loss is in one unit: the horizon loss of docs/method.md#refinement of one trajectory (the squared
    error of the k predicted observations, summed over the k values and the trajectory's valid windows),
    averaged over the trajectories it is taken on (those with at least one window).

    Attributes:
      train_loss: [E] float32: mean loss of the training trajectories during epoch e (each taken before its own
        Adam step).
      val_loss: [E] float32: mean loss of the validation trajectories after epoch e, where a check ran.
      lr: [E] float32: the step size used in epoch e.
      val_init: [] float32: mean validation loss of the input model (the 2SR start).
      best_val: [] float32: the best mean validation loss (that of the returned parameters).
      num_epochs: [] int32: epochs run.
    """

    train_loss: jax.Array
    val_loss: jax.Array
    lr: jax.Array
    val_init: jax.Array
    best_val: jax.Array
    num_epochs: jax.Array


@document_fields
class TrajData(NamedTuple):
    """Per-trajectory precomputed (frozen) features, [N, ...].

    Attributes:
      obs_feats: [N, T-k, K_o]: phi_o(o_t), t < T-k (the steps needed for q_0 .. q_{T-k}).
      act_feats: [N, T-k, K_a]: phi_a(a_t).
      fut_act_feats: [N, T-k+1, K_fa]: phi_fa(a_{t..t+k-1}).
      targets: [N, T-k+1, k*d_o]: o_{t..t+k-1}.
      mask: [N, T-k+1] float: 1 where t + k <= len.
      present: [N, T-k] bool: o_t was observed (the filter conditions on it), or None (every one was).
      target_present: [N, T-k+1, k*d_o] float: 1 where the target's o_{t+j} was observed (its error counts),
        or None (every one was).
    """

    obs_feats: jax.Array
    act_feats: jax.Array
    fut_act_feats: jax.Array
    targets: jax.Array
    mask: jax.Array
    present: jax.Array | None = None
    target_present: jax.Array | None = None


def trainable(model: RPSRModel) -> Trainable:
    """The parameters refinement trains, out of ``model``."""
    return Trainable(W_h=model.W_h, W_s2ex=model.filter.W_s2ex, W_s2oo=model.filter.W_s2oo, q0=model.q0)


def with_trainable(model: RPSRModel, tp: Trainable) -> RPSRModel:
    """``model`` with the trained parameters ``tp`` put back."""
    filt = model.filter._replace(W_s2ex=tp.W_s2ex, W_s2oo=tp.W_s2oo)
    return model._replace(filter=filt, W_h=tp.W_h, q0=tp.q0)


_trainable, _with = trainable, with_trainable  # the names RPSP imports


def fut_len_of(model: RPSRModel) -> int:
    """k, from the shapes of the horizon predictor and the observation map."""
    return model.W_h.shape[1] // model.obs_map.V.shape[0]


def prepare(
    model: RPSRModel,
    obs: jax.Array,
    act: jax.Array,
    lengths: jax.Array,
    block_rows: int = BLOCK_ROWS,
    present: jax.Array | None = None,
) -> TrajData:
    """Precompute the frozen features of padded trajectories [N, T, .].

    The random features of about ``block_rows`` padded steps exist at once
    (``features.apply_features_blocked``), not those of all N x T steps.
    ``present`` [N, T] bool (None: every observation present): an absent o_t is
    not conditioned on, and its error is left out of every window that predicts it.
    """
    chex.assert_rank([obs, act, lengths], [3, 3, 1])
    k = fut_len_of(model)
    n, t_max, d_o = obs.shape
    if t_max < k + 1:
        raise ValueError(f"T={t_max} must be at least fut_len + 1 = {k + 1}")
    obs = obs.astype(jnp.float32)
    act = act.astype(jnp.float32)
    nw = t_max - k + 1
    idx = jnp.arange(nw)[:, None] + jnp.arange(k)[None, :]  # [nw, k]
    fut_a = act[:, idx].reshape(n, nw, -1)
    seen, target_seen = None, None
    if present is not None:
        present = jnp.asarray(present, bool)
        obs = jnp.where(present[..., None], obs, 0.0)  # an absent o is not read, whatever it holds
        seen = present[:, : t_max - k]
        target_seen = jnp.repeat(present[:, idx], d_o, axis=-1).astype(jnp.float32)  # [N, nw, k*d_o]
    fut_o = obs[:, idx].reshape(n, nw, -1)
    mask = (jnp.arange(nw)[None, :] + k <= lengths[:, None]).astype(jnp.float32)

    def feats(fmap, x):
        return apply_features_blocked(fmap, x, block_rows)

    return TrajData(
        obs_feats=feats(model.obs_map, obs[:, : t_max - k]),
        act_feats=feats(model.act_map, act[:, : t_max - k]),
        fut_act_feats=feats(model.fut_act_map, fut_a),
        targets=fut_o,
        mask=mask,
        present=seen,
        target_present=target_seen,
    )


def states_upto(
    scan_fn,
    params,
    q0: jax.Array,
    act_feats: jax.Array,
    obs_feats: jax.Array,
    n_states: jax.Array | None,
    chunk: int,
    present: jax.Array | None = None,
) -> jax.Array:
    """``scan_fn(params, q0, act_feats, obs_feats)`` ([T+1, p]) where only states[:n_states] count.

    The T steps run in chunks of ``chunk``; a chunk whose output states all lie
    at or past ``n_states`` is skipped (``lax.cond``) and gives zeros. States
    before ``n_states`` are those of one scan over all steps. The last chunk is
    padded with copies of the last step's features (finite inputs, results
    dropped). ``chunk`` 0 or >= T: one scan. ``n_states`` None: every chunk
    runs (no cond). ``present`` [T] bool (None: all present) is passed on as
    ``scan_fn``'s keyword ``present``.
    """
    t = obs_feats.shape[0]

    def scan(q, ac, oc, pc):
        return scan_fn(params, q, ac, oc) if pc is None else scan_fn(params, q, ac, oc, present=pc)

    if chunk <= 0 or chunk >= t:
        return scan(q0, act_feats, obs_feats, present)
    nc = -(-t // chunk)
    pad = ((0, nc * chunk - t), (0, 0))
    a = jnp.pad(act_feats, pad, mode="edge").reshape(nc, chunk, -1)
    o = jnp.pad(obs_feats, pad, mode="edge").reshape(nc, chunk, -1)
    m = None if present is None else jnp.pad(present, pad[:1], mode="edge").reshape(nc, chunk)

    def run(q, ac, oc, pc):
        s = scan(q, ac, oc, pc)
        return s[-1], s[1:]

    def skip(q, ac, oc, pc):
        return q, jnp.zeros((chunk,) + q.shape, q.dtype)

    def body(q, xs):
        c, ac, oc, pc = xs
        if n_states is None:
            return run(q, ac, oc, pc)
        # chunk c's steps give states c*chunk + 1 .. c*chunk + chunk
        return jax.lax.cond(c * chunk + 1 < n_states, run, skip, q, ac, oc, pc)

    _, qs = jax.lax.scan(body, q0, (jnp.arange(nc), a, o, m))
    return jnp.concatenate([q0[None], qs.reshape(nc * chunk, -1)[:t]], axis=0)


def _traj_loss(model: RPSRModel, tp: Trainable, d: TrajData, chunk: int = 0, skip: bool = True) -> jax.Array:
    """sum_t mask_t ||kron(q_t, phi_fa(a_{t..t+k-1})) W_h - o_{t..t+k-1}||^2 for one trajectory.

    ``skip``: chunks past the last valid state are skipped (``states_upto``);
    False: every chunk runs.
    """
    m = with_trainable(model, tp)
    # mask_t = [t + k <= len]: a prefix, so the valid states are q_0 .. q_{n-1}
    n_valid = jnp.sum(d.mask > 0) if skip else None
    scan_fn = functools.partial(filter_scan, bptt=True)  # refinement's loss: the filter's BPTT solve
    states = states_upto(scan_fn, m.filter, tp.q0, d.act_feats, d.obs_feats, n_valid, chunk, d.present)
    pred = kron_rows(states, d.fut_act_feats) @ tp.W_h
    sq = (pred - d.targets) ** 2
    err = jnp.sum(sq if d.target_present is None else sq * d.target_present, axis=-1)
    return jnp.sum(jnp.where(d.mask > 0, err, 0.0))


def prefix_steps(t: int, chunk: int, growth: float = 2.0) -> tuple[int, ...]:
    """The unroll lengths of refinement's training steps (``RefineConfig.chunk``), increasing, the last T.

    ``chunk``, then each the larger of (the last + chunk) and (the last times
    ``growth``, rounded up to a multiple of chunk), while below T; then T.
    ``chunk`` 0 or >= T: ``(T,)``. ``growth`` 2: chunk, 2 chunk, 4 chunk, ...
    """
    if chunk <= 0 or chunk >= t:
        return (t,)
    out = [chunk]
    while True:
        nxt = max(out[-1] + chunk, math.ceil(out[-1] * growth / chunk - 1e-9) * chunk)
        if nxt >= t:
            return tuple(out) + (t,)
        out.append(nxt)


def _prefix(d: TrajData, steps: int) -> TrajData:
    """The first ``steps`` filter steps of a trajectory and the ``steps + 1`` states they give."""
    return TrajData(
        obs_feats=d.obs_feats[:steps],
        act_feats=d.act_feats[:steps],
        fut_act_feats=d.fut_act_feats[: steps + 1],
        targets=d.targets[: steps + 1],
        mask=d.mask[: steps + 1],
        present=None if d.present is None else d.present[:steps],
        target_present=None if d.target_present is None else d.target_present[: steps + 1],
    )


def traj_loss_and_grad(
    model: RPSRModel, tp: Trainable, d: TrajData, chunk: int = 0, growth: float = 2.0
) -> tuple[jax.Array, Trainable]:
    """Value and gradient (w.r.t. ``tp``) of one trajectory's horizon loss, unrolling only what counts.

    ``lax.switch`` over the unroll lengths of :func:`prefix_steps` with ``chunk``
    and ``growth`` (the shortest holding the valid states q_0 .. q_{n-1}, that is
    ``steps >= n - 1``), plus a branch of zeros for a trajectory with no valid
    state. ``chunk`` 0: one unroll over all steps. The same loss and gradient as
    the full unroll, up to rounding.
    """
    if chunk <= 0:
        return jax.value_and_grad(lambda p: _traj_loss(model, p, d, 0))(tp)
    steps = prefix_steps(d.obs_feats.shape[0], chunk, growth)

    def branch(s):
        return jax.value_and_grad(lambda p: _traj_loss(model, p, _prefix(d, s), 0, skip=False))

    def nothing(p):
        return jnp.zeros((), d.targets.dtype), jax.tree.map(jnp.zeros_like, p)

    n_valid = jnp.sum(d.mask > 0)
    idx = jnp.where(n_valid > 0, 1 + jnp.sum(jnp.asarray(steps[:-1]) < n_valid - 1), 0)
    return jax.lax.switch(idx, [nothing] + [branch(s) for s in steps], tp)


def batch_loss_and_grad(
    model: RPSRModel, tp: Trainable, d: TrajData, chunk: int = 0, growth: float = 2.0
) -> tuple[jax.Array, Trainable]:
    """Summed loss and mean gradient of a batch of trajectories ``d`` ([B, ...]), vmapped over the batch.

    Each trajectory's loss is that of :func:`traj_loss_and_grad`; the gradient
    is the mean over the batch's trajectories with a valid state (zeros where
    none has one). ``chunk`` > 0: one ``lax.switch`` for the batch, unrolling
    the shortest of :func:`prefix_steps` that holds its longest trajectory's
    valid states; the states past a shorter trajectory's end are masked out
    of its loss.
    """
    n_valid = jnp.sum(d.mask > 0, axis=1)  # [B]
    n_ok = jnp.maximum(jnp.sum(n_valid > 0), 1).astype(d.targets.dtype)

    def reduce(losses, grads):
        return jnp.sum(losses), jax.tree.map(lambda g: jnp.sum(g, axis=0) / n_ok, grads)

    def unroll(s):
        def run(p):
            loss = jax.value_and_grad(lambda q, dd: _traj_loss(model, q, _prefix(dd, s), 0, skip=False))
            return reduce(*jax.vmap(loss, in_axes=(None, 0))(p, d))

        return run

    t = d.obs_feats.shape[1]
    if chunk <= 0:
        return unroll(t)(tp)
    steps = prefix_steps(t, chunk, growth)

    def nothing(p):
        return jnp.zeros((), d.targets.dtype), jax.tree.map(jnp.zeros_like, p)

    n_max = jnp.max(n_valid)
    idx = jnp.where(n_max > 0, 1 + jnp.sum(jnp.asarray(steps[:-1]) < n_max - 1), 0)
    return jax.lax.switch(idx, [nothing] + [unroll(s) for s in steps], tp)


def length_batches(train: TrajData, usable: jax.Array, batch: int) -> TrajData:
    """``train``'s trajectories sorted by valid length and cut into ceil(N / batch) batches, [nb, batch, ...].

    Trajectories without a valid state (``usable`` False) go last; the last
    batch is filled up with trajectories whose mask is zeroed (no loss, no gradient).
    """
    n = usable.shape[0]
    nb = -(-n // batch)
    lens = jnp.where(usable, jnp.sum(train.mask > 0, axis=1), jnp.iinfo(jnp.int32).max)
    order = jnp.concatenate([jnp.argsort(lens, stable=True), jnp.zeros((nb * batch - n,), jnp.int32)])
    ok = jnp.concatenate([usable[order[:n]], jnp.zeros((nb * batch - n,), bool)])
    d = jax.tree.map(lambda x: x[order], train)
    d = d._replace(mask=d.mask * ok[:, None].astype(d.mask.dtype))
    return jax.tree.map(lambda x: x.reshape((nb, batch) + x.shape[1:]), d)


def horizon_losses(model: RPSRModel, obs, act, lengths, present=None) -> tuple[jax.Array, jax.Array]:
    """Per-trajectory horizon loss of docs/method.md#refinement and number of valid t. -> ([N], [N])."""
    d = prepare(model, obs, act, lengths, present=present)
    tp = trainable(model)
    losses = jax.vmap(lambda dd: _traj_loss(model, tp, dd))(d)
    return losses, jnp.sum(d.mask, axis=1)


def _tree_where(c, a, b):
    return jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)


def _adam_step(adam, tp: Trainable, opt, g: Trainable, lr, ok) -> tuple[Trainable, optax.OptState]:
    """One Adam step of size ``lr`` from the gradient ``g``, taken only where ``ok``."""
    upd, opt1 = adam.update(g, opt, tp)
    tp1 = jax.tree.map(lambda p, u: p - lr * u, tp, upd)
    return _tree_where(ok, tp1, tp), _tree_where(ok, opt1, opt)


def _epoch_fn(model: RPSRModel, train: TrajData, usable: jax.Array, n_usable, adam, cfg: RefineConfig):
    """``epoch(tp, opt, lr, e) -> (tp, opt, mean training loss)``: one pass over the training trajectories.

    ``cfg.batch`` 1: one Adam step per usable trajectory, in their order. B > 1: one per batch of B
    trajectories of similar lengths (`length_batches`), the mean gradient, the batches in an order
    shuffled by epoch ``e`` with a fixed key.
    """
    if cfg.batch <= 1:

        def epoch(tp, opt, lr, e):
            def step(carry, xs):
                tp, opt = carry
                d, ok = xs
                loss, g = traj_loss_and_grad(model, tp, d, cfg.chunk, cfg.growth)
                return _adam_step(adam, tp, opt, g, lr, ok), loss

            (tp, opt), losses = jax.lax.scan(step, (tp, opt), (train, usable))
            return tp, opt, jnp.sum(losses) / n_usable

        return epoch

    batches = length_batches(train, usable, cfg.batch)
    n_batches = batches.mask.shape[0]

    def epoch_batched(tp, opt, lr, e):
        def step(carry, i):
            tp, opt = carry
            d = jax.tree.map(lambda x: x[i], batches)
            loss, g = batch_loss_and_grad(model, tp, d, cfg.chunk, cfg.growth)
            return _adam_step(adam, tp, opt, g, lr, jnp.any(d.mask > 0)), loss

        order = jax.random.permutation(jax.random.fold_in(jax.random.key(0), e), n_batches)
        (tp, opt), losses = jax.lax.scan(step, (tp, opt), order)
        return tp, opt, jnp.sum(losses) / n_usable

    return epoch_batched


def _schedule_state(tp0: Trainable, v0, adam, cfg: RefineConfig) -> dict:
    """The while loop's state before the first epoch: the input parameters are the best so far."""
    nan = jnp.full((cfg.max_epochs,), jnp.nan, jnp.float32)
    return dict(
        e=jnp.int32(0),
        tp=tp0,
        opt=adam.init(tp0),
        best=tp0,
        best_val=v0,
        prev=v0,
        lr=jnp.float32(cfg.lr),
        done=jnp.bool_(False),
        tr=nan,
        va=nan,
        lrs=nan,
    )


def _schedule_step(s: dict, tp: Trainable, opt, tr, v, check, cfg: RefineConfig) -> dict:
    """The schedule after epoch ``s["e"]`` gave ``tp``, ``opt`` and training loss ``tr``, and validation
    loss ``v`` where ``check``: keep the best; on a rise above (1 + tol) x best revert to it and halve the
    step; stop on a change below tol or when the halved step would fall below min_lr."""
    e = s["e"]
    # A non-finite V (diverged parameters) is a rise: NaN compares false, and would otherwise be kept.
    rise = check & ((v > s["best_val"] * (1.0 + cfg.tol)) | ~jnp.isfinite(v))
    improve = check & ~rise & (v < s["best_val"])
    flat = check & ~rise & (jnp.abs(v - s["prev"]) < cfg.tol * jnp.abs(s["prev"]))
    lr_half = s["lr"] * 0.5
    best = _tree_where(improve, tp, s["best"])
    best_val = jnp.where(improve, v, s["best_val"])
    tp = _tree_where(rise, s["best"], tp)  # revert to the best parameters
    lr = jnp.where(rise, jnp.maximum(lr_half, cfg.min_lr), s["lr"])
    done = flat | (rise & (lr_half < cfg.min_lr))
    prev = jnp.where(check, jnp.where(rise, s["best_val"], v), s["prev"])
    return dict(
        e=e + 1,
        tp=tp,
        opt=opt,
        best=best,
        best_val=best_val,
        prev=prev,
        lr=lr,
        done=done,
        tr=s["tr"].at[e].set(tr),
        va=s["va"].at[e].set(v),
        lrs=s["lrs"].at[e].set(s["lr"]),
    )


class _Refinement(NamedTuple):
    """What refinement's epochs need of the data: the precomputed features split, the epoch and the validation."""

    epoch: Callable  # (tp, opt, lr, e) -> (tp, opt, mean training loss)
    val_loss: Callable  # tp -> summed validation loss
    n_val: jax.Array  # validation trajectories with a window (the history's means divide by it)
    adam: Any


def _refinement(model: RPSRModel, obs, act, lengths, cfg: RefineConfig, present) -> _Refinement:
    n = obs.shape[0]
    if n <= cfg.num_val:
        raise ValueError(f"refine needs more than RefineConfig.num_val={cfg.num_val} trajectories, got {n}")
    data = prepare(model, obs, act, lengths, cfg.block_rows, present)
    train = jax.tree.map(lambda x: x[: n - cfg.num_val], data)
    val = jax.tree.map(lambda x: x[n - cfg.num_val :], data)
    usable = jnp.sum(train.mask, axis=1) > 0  # [N_train]
    n_usable = jnp.maximum(jnp.sum(usable), 1)
    n_val = jnp.maximum(jnp.sum(jnp.sum(val.mask, axis=1) > 0), 1).astype(jnp.float32)
    adam = optax.scale_by_adam(b1=cfg.b1, b2=cfg.b2)
    epoch = _epoch_fn(model, train, usable, n_usable, adam, cfg)

    def val_loss(tp):
        return jnp.sum(jax.vmap(lambda d: _traj_loss(model, tp, d, cfg.chunk))(val))

    return _Refinement(epoch, val_loss, n_val, adam)


def _run_epochs(r: _Refinement, s: dict, stop, cfg: RefineConfig) -> dict:
    """The schedule's state ``s`` after its epochs up to ``stop`` (or until it stops)."""

    def cond(s):
        return (s["e"] < stop) & ~s["done"]

    def body(s):
        e = s["e"]
        tp, opt, tr = r.epoch(s["tp"], s["opt"], s["lr"], e)
        check = ((e + 1) % cfg.check_every == 0) | (e + 1 == cfg.max_epochs)
        v = jax.lax.cond(check, r.val_loss, lambda _: jnp.float32(jnp.nan), tp)
        return _schedule_step(s, tp, opt, tr, v, check, cfg)

    extra = {k: s[k] for k in ("v0", "n_val")}  # carried beside the loop, not through it
    loop = jax.lax.while_loop(cond, body, {k: v for k, v in s.items() if k not in extra})
    return dict(loop, **extra)


def _result(model: RPSRModel, s: dict) -> tuple[RPSRModel, RefineHistory]:
    hist = RefineHistory(
        train_loss=s["tr"],
        val_loss=s["va"] / s["n_val"],
        lr=s["lrs"],
        val_init=s["v0"] / s["n_val"],
        best_val=s["best_val"] / s["n_val"],
        num_epochs=s["e"],
    )
    return with_trainable(model, s["best"]), hist


def _start(model: RPSRModel, r: _Refinement, cfg: RefineConfig) -> dict:
    tp0 = trainable(model)
    v0 = r.val_loss(tp0)
    return dict(_schedule_state(tp0, v0, r.adam, cfg), v0=v0, n_val=r.n_val)


def refine_bptt(
    model: RPSRModel,
    obs: jax.Array,
    act: jax.Array,
    lengths: jax.Array,
    config: RefineConfig = RefineConfig(),
    present: jax.Array | None = None,
) -> tuple[RPSRModel, RefineHistory]:
    """BPTT refinement of W_h, W_s2ex, W_s2oo, q0 (docs/method.md#refinement); W_1s untouched.

    One Adam step per training trajectory (trajectories without a valid t are
    skipped; ``config.batch`` B > 1: one per batch of B, the mean gradient), validation on the last `num_val` trajectories every
    `check_every` epochs and after the last epoch, with the halve-and-revert /
    stop schedule; the best parameters are returned. The schedule compares
    sums over the validation trajectories; the history reports means
    (`RefineHistory`), the same decisions. Jittable (config static) and vmappable.
    `refine_start`, `refine_epochs` and `refine_result` run the same refinement in parts.

    Args:
      model: fitted RPSRModel.
      obs: [N, T, d_o]; act: [N, T, d_a]; lengths: [N].
      config: RefineConfig.
      present: [N, T] bool, or None (every observation present): an absent o_t is filtered through on the
        action alone and left out of the loss (docs/method.md#missing-observations).
    Returns:
      (refined model, RefineHistory).
    """
    r = _refinement(model, obs, act, lengths, config, present)
    return _result(model, _run_epochs(r, _start(model, r, config), config.max_epochs, config))


def refine_start(model: RPSRModel, obs, act, lengths, config: RefineConfig = RefineConfig(), present=None) -> dict:
    """`refine_bptt` in parts, for a refinement that is checkpointed or reported on between them: the
    schedule's state before the first epoch (a dict of arrays; ``"e"`` the epochs run, ``"done"`` stopped).

    ``refine_result(model, refine_epochs(model, ..., refine_start(model, ...), config.max_epochs, ...))``
    is ``refine_bptt(model, ...)`` in three programs: the same refined parameters, step sizes and epochs, bit
    for bit; the history's mean losses within float32 rounding (tests/psr/test_api.py)."""
    return _start(model, _refinement(model, obs, act, lengths, config, present), config)


def refine_epochs(
    model: RPSRModel, obs, act, lengths, state: dict, epochs: int, config: RefineConfig = RefineConfig(), present=None
) -> dict:
    """``state`` (`refine_start`'s) after up to ``epochs`` more epochs: fewer where the schedule stops or
    ``config.max_epochs`` is reached. The same ``model`` and trajectories as `refine_start`'s."""
    r = _refinement(model, obs, act, lengths, config, present)
    return _run_epochs(r, state, jnp.minimum(state["e"] + epochs, config.max_epochs), config)


def refine_result(model: RPSRModel, state: dict) -> tuple[RPSRModel, RefineHistory]:
    """The refined model and its history from the schedule's ``state`` (`refine_epochs`'), as `refine_bptt` returns."""
    return _result(model, state)


refine_jit = jax.jit(refine_bptt, static_argnames=("config",))  # BPTT alone, jitted
