"""The RFF-PSR on random-policy exploration data of the partially observable Swimmer.

The companion of test_cartpole_model.py on the second task of docs/method.md#features:
the paper's exploration budget (50 random-policy episodes of 500 steps; Swimmer
never terminates), p = 10 and kw = 95 (docs/method.md#hyperparameters), and the paper's
mask: the three angles [0, 1, 2] of gymnasium's observation
[tip angle, joint 1, joint 2, v_x, v_y, tip angular velocity, joint 1 and 2
velocities], so the five masked velocities are the read-out targets. Judged on
20 held-out episodes by
  (a) 1-step and 10-step observation prediction against the training mean,
  (b) a ridge read-out of the masked velocities from the filter state against
      the same read-out from o_t alone,
  (c) BPTT refinement lowering the held-out horizon loss below the 2SR start.
Holding the last observation constant and the read-out from [o_t, o_{t-1}]
(finite differences) are printed for reference, not asserted (docs/method.md#metrics).
Run with `pytest -s tests/psr/test_swimmer_model.py` to see the figures.

What it shows: the filter's 1-step MSE is ~0.34 (the read-out refit on the filter's
states, docs/psr.md#one-step-read-out; ~0.44 with the stage-1 read-out of the 2SR) against
~2.93 for the training mean, but its error grows along the 10-step horizon and passes the
mean's by step 6, so that over the horizon it is only about level with the mean (2.92 vs
2.96 on average, 6.11 vs 2.98 at step 10). Refinement, which trains on that loss, brings
the horizon average to ~2.0 (4.05 at step 10); the refit read-out after it gives ~0.35 at
1 step (~0.45 with the stage-1 one): (a) is asserted for the 2SR filter at 1 step and for
the refined filter over the horizon. Holding the last observation is far better still
(0.012 at 1 step, 0.32 over 10): random torques move the angles little per step, and the
refit read-out does not come near it. The velocity read-out from q_t is better than from o_t
for every velocity but weak (R^2 0.01-0.28, mean 0.114, against 0.011 from o_t);
[o_t, o_{t-1}] reads the angular velocities with R^2 ~0.9, so the p = 10 state keeps
little of what a finite difference gives. Refinement lowered the held-out horizon loss
(feature space) by 31 %. `scale_inputs=true` was tried and was worse (mean R^2 0.05,
10-step 3.07).
"""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rpsr_jax import envs, psr
from rpsr_jax.envs.rollout import random_episodes
from rpsr_jax.psr import bptt, readout, regression
from rpsr_jax.psr.filter import predict_horizon, predict_one_step
from tests.psr._helpers import filter_states, ridge_r2

# Opt-in (-m slow): fitting the model at the paper's exploration budget takes minutes.
# The default suite checks the same estimator on the linear-Gaussian system
# (test_fit.py::test_model_models_linear_gaussian) and the fit's properties on small data
# (test_fit.py); test_cartpole_model.py, opt-in as well, checks it on CartPole.
pytestmark = pytest.mark.slow

MASK = [0, 1, 2]  # the paper's observed angles
VEL = [3, 4, 5, 6, 7]  # the masked velocities
N_TRAIN, N_TEST, T = 50, 20, 500  # docs/method.md#features: 50 episodes of 500 steps
K = 10  # fut_len
# max_bandwidth_rows lowered from 10,000 to 2,000 for test time; max_windows from the data.
BASE = psr.PSRConfig(p=10, kw=95.0, max_bandwidth_rows=2000)
RCFG = psr.RefineConfig(max_epochs=5)  # docs/method.md#refinement except the epoch cap (one validation check)
N_REFINE = 20  # refinement on the first 20 training episodes, for test time


def _episodes(env, key, n):
    ep = random_episodes(env, key, n, T)
    return np.asarray(ep.obs), np.asarray(ep.act), np.asarray(ep.lengths)


@pytest.fixture(scope="module")
def sw():
    t0 = time.perf_counter()
    env = envs.make("swimmer", obs_mask="full")
    # One batch of independent episodes (one compile of the MJX rollout), split into train and held-out.
    full, act, lens = _episodes(env, jax.random.key(0), N_TRAIN + N_TEST)
    (full_tr, full_te), (act_tr, act_te), (len_tr, len_te) = ((x[:N_TRAIN], x[N_TRAIN:]) for x in (full, act, lens))
    obs_tr, obs_te = full_tr[..., MASK], full_te[..., MASK]
    info = regression.validate_data(obs_tr, act_tr, len_tr, BASE)
    cfg = psr.PSRConfig(**{**BASE.__dict__, "max_windows": -(-info["num_windows"] // 500) * 500})
    print(
        f"\n[SW] exploration {time.perf_counter() - t0:.1f} s (incl. compile): train {N_TRAIN} x {T} "
        f"(lengths {len_tr.min()}-{len_tr.max()}), {info['num_windows']} windows; held-out "
        f"{N_TEST} x {T}, other episodes of the same batch"
    )
    t1 = time.perf_counter()
    # psr.fit is the 2SR followed by the read-out refit (tests/psr/test_api.py); run as the two
    # parts here so that the stage-1 read-out of the 2SR is there to compare with.
    model_2sr = jax.block_until_ready(regression.fit_jit(jax.random.key(2), obs_tr, act_tr, len_tr, cfg))
    model = jax.block_until_ready(jax.jit(readout.with_one_step_readout)(model_2sr, obs_tr, act_tr, len_tr, cfg.reg))
    print(f"[SW] fit (incl. compile) {time.perf_counter() - t1:.1f} s")
    t1 = time.perf_counter()
    o, a, l = (jnp.asarray(x[:N_REFINE]) for x in (obs_tr, act_tr, len_tr))
    refined, hist = jax.block_until_ready(psr.refine(model, o, a, l, RCFG))
    print(
        f"[SW] refine on {N_REFINE} episodes (max_epochs={RCFG.max_epochs}): {int(hist.num_epochs)} epochs "
        f"in {time.perf_counter() - t1:.1f} s (incl. compile), val {float(hist.val_init):.4f} -> "
        f"{float(hist.best_val):.4f}"
    )
    return dict(
        model=model,
        model_2sr=model_2sr,
        refined=refined,
        cfg=cfg,
        t0=t0,
        full_tr=full_tr,
        full_te=full_te,
        obs_tr=obs_tr,
        obs_te=obs_te,
        act_tr=act_tr,
        act_te=act_te,
        len_tr=len_tr,
        len_te=len_te,
        q_tr=filter_states(model, obs_tr, act_tr),
        q_te=filter_states(model, obs_te, act_te),
    )


def _prediction_errors(m, q, o, a, lens, o_train, len_train):
    """Held-out squared errors: 1-step (filter, mean, hold) and per horizon step (filter, mean, hold)."""
    t_max = o.shape[1]
    one = np.asarray(
        jax.vmap(jax.vmap(lambda qq, aa: predict_one_step(m, qq, aa)))(jnp.asarray(q[:, :t_max]), jnp.asarray(a))
    )
    tt = np.arange(t_max)[None]
    v1 = (tt < lens[:, None]) & (tt >= 1)
    idx = np.arange(t_max - K + 1)[:, None] + np.arange(K)[None]
    hor = np.asarray(
        jax.vmap(jax.vmap(lambda qq, aa: predict_horizon(m, qq, aa)))(
            jnp.asarray(q[:, : t_max - K + 1]), jnp.asarray(a[:, idx])
        )
    )
    th = np.arange(t_max - K + 1)[None]
    vk = (th + K <= lens[:, None]) & (th >= 1)
    mu = o_train[np.arange(t_max)[None] < len_train[:, None]].mean(0)
    err = lambda pred, tgt, v: ((pred - tgt) ** 2).sum(-1)[v]
    one_step = [err(one, o, v1).mean(), err(mu, o, v1).mean(), err(o[:, :-1], o[:, 1:], v1[:, 1:]).mean()]
    tgt = o[:, idx]
    horizon = [err(x, tgt, vk).mean(0) for x in (hor, mu, o[:, idx[:, :1] - 1])]
    return one_step, horizon, int(v1.sum()), int(vk.sum())


def test_prediction_beats_training_mean(sw):
    o, a, lens = sw["obs_te"], sw["act_te"], sw["len_te"]
    (e1, mean1, hold1), (ek, meank, holdk), n1, nk = _prediction_errors(
        sw["model"], sw["q_te"], o, a, lens, sw["obs_tr"], sw["len_tr"]
    )
    q_ref = filter_states(sw["refined"], o, a)
    (r1, _, _), (rk, _, _), _, _ = _prediction_errors(sw["refined"], q_ref, o, a, lens, sw["obs_tr"], sw["len_tr"])
    (s1, _, _), _, _, _ = _prediction_errors(sw["model_2sr"], sw["q_te"], o, a, lens, sw["obs_tr"], sw["len_tr"])
    stale = sw["refined"]._replace(W_1s=sw["model_2sr"].W_1s)
    (rs1, _, _), _, _, _ = _prediction_errors(stale, q_ref, o, a, lens, sw["obs_tr"], sw["len_tr"])
    print(
        f"\n[SW] held-out 1-step MSE: 2SR filter {e1:.5f} (stage-1 read-out {s1:.5f})  refined {r1:.5f} "
        f"(stage-1 read-out {rs1:.5f})  train-mean {mean1:.5f}  hold-last {hold1:.5f}  ({n1} steps)"
    )
    print(
        f"[SW] held-out {K}-step horizon MSE/step: 2SR filter {ek.mean():.5f}  refined {rk.mean():.5f}  "
        f"train-mean {meank.mean():.5f}  hold-last {holdk.mean():.5f}  ({nk} windows)"
    )
    p3 = lambda x: np.array2string(x, precision=3)
    print(f"[SW] per horizon step: 2SR {p3(ek)}; refined {p3(rk)}; train-mean {p3(meank)}")
    assert e1 < mean1 and r1 < mean1, (e1, r1, mean1)
    assert e1 < s1 and r1 < rs1, (e1, s1, r1, rs1)  # the read-out refit on the filter's states helps
    # The 2SR filter's horizon error grows past the mean's within the horizon (module docstring);
    # the refined filter, trained on that loss, is the one held to beat the mean over 10 steps.
    assert rk.mean() < 0.8 * meank.mean(), (rk, meank)


def test_state_reads_out_masked_velocities(sw):
    def rows(q, obs, full, lens):
        tt = np.arange(obs.shape[1])[None]
        v = (tt < lens[:, None]) & (tt >= 1)
        o2 = np.concatenate([obs, np.concatenate([obs[:, :1], obs[:, :-1]], 1)], -1)[v]
        return q[:, 1 : obs.shape[1] + 1][v], obs[v], o2, full[..., VEL][v]

    tr = rows(sw["q_tr"], sw["obs_tr"], sw["full_tr"], sw["len_tr"])
    te = rows(sw["q_te"], sw["obs_te"], sw["full_te"], sw["len_te"])
    r2_q, r2_o, r2_oo = (ridge_r2(tr[i], tr[3], te[i], te[3]) for i in range(3))
    fmt = lambda r: np.array2string(r, precision=3)
    print(
        f"\n[SW] held-out R^2 of (v_x, v_y, tip, joint 1, joint 2 velocities), {len(te[0])} steps: "
        f"from q_t {fmt(r2_q)} (mean {r2_q.mean():.3f}); from o_t {fmt(r2_o)} (mean {r2_o.mean():.3f}); "
        f"from [o_t, o_t-1] (reference) {fmt(r2_oo)}"
    )
    assert np.all(r2_q > r2_o), (r2_q, r2_o)
    assert r2_q.mean() > r2_o.mean() + 0.05, (r2_q, r2_o)


def test_refinement_lowers_heldout_horizon_loss(sw):
    te = [jnp.asarray(sw[x]) for x in ("obs_te", "act_te", "len_te")]
    before, n = bptt.horizon_losses(sw["model"], *te)
    after, _ = bptt.horizon_losses(sw["refined"], *te)
    b, a_ = float(before.sum() / n.sum()), float(after.sum() / n.sum())
    print(f"\n[SW] held-out horizon loss/window (feature space) {b:.5f} -> {a_:.5f} ({(1 - a_ / b):.1%} lower)")
    print(f"[SW] module wall time so far {time.perf_counter() - sw['t0']:.0f} s")
    assert np.isfinite(a_) and a_ < b
