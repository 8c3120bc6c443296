"""The RFF-PSR on random-policy exploration data of the partially observable CartPole.

docs/method.md#features to #refinement and 8: fit (2SR) on random-policy episodes, never stepped past
termination; judge on held-out episodes (another key) by
  (a) 1-step and 10-step observation prediction against the training mean,
  (b) a ridge read-out of the masked velocities (x_dot, theta_dot) from the
      filter state against the same read-out from o_t alone,
  (c) BPTT refinement lowering the held-out horizon loss below the 2SR start,
  (d) the one-step read-out refit on the filter's own states (docs/psr.md#one-step-read-out)
      against the stage-1 read-out of the 2SR and the training mean, before and after
      refinement.
Holding the last observation constant is printed, not asserted: on CartPole it is not
beaten. The refit halves the one-step error of the stage-1 read-out (about 0.0084 ->
0.0041 per observed value for the 2SR filter, 0.0071 -> 0.0033 refined), but that stays
about 15x the error of persistence (0.0002): a step of 0.02 s moves the observed
positions by about 0.015, and the state after o_t reproduces o_t itself only to about
0.004 (a ridge read-out, printed by (d)), so no read-out of the state predicts o_{t+1}
as well as o_t does.

Observations are the paper's mask, cart position and pole angle, taken as
columns [0, 2] of the full observation [x, x_dot, theta, theta_dot] of an env
built with obs_mask="full", so the masked velocities are available as targets.
Run with `pytest -s tests/psr/test_cartpole_model.py` to see the figures.
"""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rpsr_jax import envs, psr
from rpsr_jax.envs.rollout import random_episodes
from rpsr_jax.psr import bptt, readout, regression
from tests.psr._helpers import filter_states, ridge_r2

MASK = [0, 2]  # the paper's observed coordinates of [x, x_dot, theta, theta_dot]
VEL = [1, 3]  # the masked velocities
N_TRAIN, N_TEST = 1000, 400  # random-policy episodes (budget in episodes, docs/method.md#features)
K = 10  # fut_len
# max_bandwidth_rows lowered from 10,000 to 2,000 for test time (the exact percentile
# over ~5e7 pairs costs seconds per map); max_windows is set from the data below.
BASE = psr.PSRConfig(p=20, kw=90.0, max_bandwidth_rows=2000)
# docs/method.md#refinement settings except, for test time: max_epochs capped at 5 (one validation check)
# and refinement on the first N_REFINE usable training episodes (T trimmed to their longest).
RCFG = psr.RefineConfig(max_epochs=5)
N_REFINE = 150


# Opt-in (-m slow): fitting at 1,000 exploration episodes and the refinement take
# minutes. The default suite checks the estimator on
# the linear-Gaussian system (test_fit.py::test_model_models_linear_gaussian) and that
# refinement lowers the held-out horizon loss (test_fit.py); on CartPole, RPSR-DQN's
# learning test (opt-in as well) asserts that refinement lowered the held-out error.
pytestmark = pytest.mark.slow


def _episodes(key, n):
    env = envs.make("cartpole", obs_mask="full")
    ep = random_episodes(env, key, n, 200)
    full = np.asarray(ep.obs)
    return full, np.asarray(ep.act), np.asarray(ep.lengths)


@pytest.fixture(scope="module")
def cp():
    t0 = time.perf_counter()
    full_tr, act_tr, len_tr = _episodes(jax.random.key(0), N_TRAIN)
    full_te, act_te, len_te = _episodes(jax.random.key(1), N_TEST)
    # Trim the zero padding past the longest episode of either set (no data lost).
    t_max = int(max(len_tr.max(), len_te.max()))
    full_tr, act_tr, full_te, act_te = (x[:, :t_max] for x in (full_tr, act_tr, full_te, act_te))
    obs_tr, obs_te = full_tr[..., MASK], full_te[..., MASK]
    info = regression.validate_data(obs_tr, act_tr, len_tr, BASE)
    max_windows = -(-info["num_windows"] // 500) * 500
    cfg = psr.PSRConfig(**{**BASE.__dict__, "max_windows": max_windows})
    info_te = regression.validate_data(obs_te, act_te, len_te, psr.PSRConfig(p=20))
    print(
        f"\n[CP] train: {N_TRAIN} random-policy episodes (key 0), mean length "
        f"{len_tr.mean():.1f}, {info['num_episodes']} usable, {info['num_windows']} windows "
        f"(max_windows={max_windows}); held-out: {N_TEST} episodes (key 1), "
        f"{info_te['num_episodes']} usable, {info_te['num_windows']} windows; T={t_max}"
    )
    # psr.fit is the 2SR followed by the read-out refit (tests/psr/test_api.py); run as the two
    # parts here so that the stage-1 read-out of the 2SR is there to compare with.
    t1 = time.perf_counter()
    model_2sr = jax.block_until_ready(regression.fit_jit(jax.random.key(2), obs_tr, act_tr, len_tr, cfg))
    model = jax.block_until_ready(jax.jit(readout.with_one_step_readout)(model_2sr, obs_tr, act_tr, len_tr, cfg.reg))
    print(
        f"[CP] fit (incl. compile) {time.perf_counter() - t1:.1f} s; bandwidths past/obs/act/"
        f"fo/fa "
        + " ".join(
            f"{float(m.bandwidth):.3g}"
            for m in (model.past_map, model.obs_map, model.act_map, model.fut_obs_map, model.fut_act_map)
        )
    )
    # Refinement on the first N_REFINE usable training episodes (T trimmed to their longest).
    use = np.flatnonzero(len_tr > cfg.past_len + K)[:N_REFINE]
    t_r = int(len_tr[use].max())
    o, a = (jnp.asarray(x[use, :t_r]) for x in (obs_tr, act_tr))
    l = jnp.asarray(len_tr[use])
    t1 = time.perf_counter()
    refined, hist = jax.block_until_ready(psr.refine(model, o, a, l, RCFG))
    print(
        f"[CP] refine on {len(use)} usable episodes (T={t_r}) (max_epochs={RCFG.max_epochs}, "
        f"else docs/method.md#refinement): {int(hist.num_epochs)} epochs in {time.perf_counter() - t1:.1f} s "
        f"(incl. compile), val/episode {float(hist.val_init):.4f} -> {float(hist.best_val):.4f}"
    )
    print("[CP] refine lr per epoch", np.asarray(hist.lr))
    d = dict(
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
    return d


def test_prediction_beats_training_mean(cp):
    m, o, a, lens = cp["model"], cp["obs_te"], cp["act_te"], cp["len_te"]
    q = cp["q_te"]
    n, t_max, _ = o.shape
    from rpsr_jax.psr.filter import predict_horizon, predict_one_step

    one = np.asarray(
        jax.vmap(jax.vmap(lambda qq, aa: predict_one_step(m, qq, aa)))(jnp.asarray(q[:, :t_max]), jnp.asarray(a))
    )
    tt = np.arange(t_max)[None]
    v1 = (tt < lens[:, None]) & (tt >= 1)  # t = 0 is predicted from q0 alone
    idx = np.arange(t_max - K + 1)[:, None] + np.arange(K)[None]  # [T-K+1, K]
    hor = np.asarray(
        jax.vmap(jax.vmap(lambda qq, aa: predict_horizon(m, qq, aa)))(
            jnp.asarray(q[:, : t_max - K + 1]), jnp.asarray(a[:, idx])
        )
    )  # [N, T-K+1, K, d_o]
    th = np.arange(t_max - K + 1)[None]
    vk = (th + K <= lens[:, None]) & (th >= 1)
    mu = cp["obs_tr"][np.arange(t_max)[None] < cp["len_tr"][:, None]].mean(0)
    last = o[:, idx[:, :1] - 1]  # o_{t-1} held for o_{t..t+K-1} (t >= 1)
    err = lambda pred, tgt, v: ((pred - tgt) ** 2).sum(-1)[v]
    e1, mean1 = err(one, o, v1).mean(), err(mu, o, v1).mean()
    hold1 = err(o[:, :-1], o[:, 1:], v1[:, 1:]).mean()
    tgt = o[:, idx]
    ek, meank, holdk = (err(x, tgt, vk).mean(0) for x in (hor, mu, last))  # per step of the horizon
    print(
        f"\n[CP] held-out 1-step MSE: filter {e1:.5f}  train-mean {mean1:.5f}  "
        f"hold-last {hold1:.5f}  ({int(v1.sum())} steps)"
    )
    print(
        f"[CP] held-out {K}-step horizon MSE/step: filter {ek.mean():.5f}  train-mean "
        f"{meank.mean():.5f}  hold-last {holdk.mean():.5f}  ({int(vk.sum())} windows)"
    )
    print(
        f"[CP] held-out MSE at step {K} of the horizon: filter {ek[-1]:.5f}  train-mean "
        f"{meank[-1]:.5f}  hold-last {holdk[-1]:.5f}"
    )
    assert e1 < mean1, (e1, mean1)
    assert ek.mean() < meank.mean() and ek[-1] < meank[-1], (ek, meank)


def test_state_reads_out_masked_velocities(cp):
    def rows(q, obs, full, lens):
        t_max = obs.shape[1]
        tt = np.arange(t_max)[None]
        v = (tt < lens[:, None]) & (tt >= 1)  # t >= 1 so o_{t-1} exists for the reference
        qs = q[:, 1 : t_max + 1][v]  # state after conditioning on o_t
        o1 = obs[v]
        o2 = np.concatenate([obs, np.concatenate([obs[:, :1], obs[:, :-1]], 1)], -1)[v]
        return qs, o1, o2, full[..., VEL][v]

    tr = rows(cp["q_tr"], cp["obs_tr"], cp["full_tr"], cp["len_tr"])
    te = rows(cp["q_te"], cp["obs_te"], cp["full_te"], cp["len_te"])
    r2_q = ridge_r2(tr[0], tr[3], te[0], te[3])
    r2_o = ridge_r2(tr[1], tr[3], te[1], te[3])
    r2_oo = ridge_r2(tr[2], tr[3], te[2], te[3])
    fmt = lambda r: f"x_dot {r[0]:.3f}, theta_dot {r[1]:.3f}"
    print(
        f"\n[CP] held-out velocity R^2 ({len(te[0])} steps): from q_t: {fmt(r2_q)}; "
        f"from o_t: {fmt(r2_o)}; from [o_t, o_t-1] (reference): {fmt(r2_oo)}"
    )
    assert np.all(r2_q > r2_o + 0.2), (r2_q, r2_o)


def test_refinement_lowers_heldout_horizon_loss(cp):
    te = [jnp.asarray(cp[x]) for x in ("obs_te", "act_te", "len_te")]
    before, n = bptt.horizon_losses(cp["model"], *te)
    after, _ = bptt.horizon_losses(cp["refined"], *te)
    b, a_ = float(before.sum() / n.sum()), float(after.sum() / n.sum())
    print(f"\n[CP] held-out horizon loss/window {b:.5f} -> {a_:.5f} ({(1 - a_ / b):.1%} lower)")
    print(f"[CP] module wall time so far {time.perf_counter() - cp['t0']:.0f} s")
    assert np.isfinite(a_) and a_ < b


def test_one_step_readout_refit(cp):
    """docs/psr.md#one-step-read-out: the read-out refit on the filter's states against the stage-1 one."""
    o, a, lens = cp["obs_te"], cp["act_te"], cp["len_te"]
    t_max = o.shape[1]
    mu = cp["obs_tr"][np.arange(t_max)[None] < cp["len_tr"][:, None]].mean(0)
    models = {
        "2SR, stage-1 read-out": cp["model_2sr"],
        "2SR, refit read-out": cp["model"],
        "refined, stage-1 read-out": cp["refined"]._replace(W_1s=cp["model_2sr"].W_1s),
        "refined, refit read-out": cp["refined"],
    }
    err = {}
    for name, m in models.items():
        out = psr.filter_episodes(m, o, a, lens)
        v = np.asarray(out.mask)[:, 1:]
        tgt = o[:, 1:][v]
        err[name] = ((np.asarray(out.predictions)[:, :-1][v] - tgt) ** 2).mean()
    hold, mean = ((o[:, :-1][v] - tgt) ** 2).mean(), ((mu - tgt) ** 2).mean()
    for name, e in err.items():
        print(
            f"[CP] held-out one-step MSE/value, {name}: {e:.6f} ({e / hold:.2f} x persistence {hold:.6f}; "
            f"training mean {mean:.5f}; {int(v.sum())} steps)"
        )
    # How well the state after o_t holds o_t itself: the bound on any read-out's one-step error.
    states = {}
    for part in ("tr", "te"):
        out = psr.filter_episodes(cp["refined"], cp[f"obs_{part}"], cp[f"act_{part}"], cp[f"len_{part}"])
        mk = np.asarray(out.mask)
        states[part] = (np.asarray(out.states)[mk], cp[f"obs_{part}"][mk])
    x, y = (np.c_[states["tr"][0], np.ones(len(states["tr"][0]))], states["tr"][1])
    w = np.linalg.solve(x.T @ x + 1e-6 * np.eye(x.shape[1]), x.T @ y)
    xt = np.c_[states["te"][0], np.ones(len(states["te"][0]))]
    recon = ((xt @ w - states["te"][1]) ** 2).mean()
    print(
        f"[CP] held-out MSE/value of o_t read out from the refined state after o_t: {recon:.5f} "
        f"({recon / hold:.1f} x persistence's one-step error)"
    )
    assert err["2SR, refit read-out"] < err["2SR, stage-1 read-out"]
    assert err["refined, refit read-out"] < err["refined, stage-1 read-out"]
    assert err["refined, refit read-out"] < mean
