"""The public API of rpsr_jax.psr (docs/psr.md): exports, input checks, conventions, read-out refit, save/load."""

import dataclasses
import importlib
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rpsr_jax import psr
from rpsr_jax.psr import bptt, readout, regression
from rpsr_jax.psr.filter import model_update_checked
from tests.psr._helpers import SMALL_CONFIG as SMALL
from tests.psr._helpers import linear_gaussian


@pytest.fixture(scope="module")
def small():
    # test_missing_obs.py's data: the same fit program, compiled once for both.
    obs, act, lengths, _ = linear_gaussian(3, 40, 30, min_len=12)
    model = psr.fit(jax.random.key(0), obs, act, lengths, SMALL)
    return dict(obs=obs, act=act, lengths=lengths, model=model)


# ----------------------------------------------------------------------------
# The package


def test_package_exports_only_the_documented_api():
    assert sorted(dir(psr)) == sorted(psr.__all__)
    for name in psr.__all__:
        obj = getattr(psr, name)
        doc = (obj.__doc__ or "").strip()
        assert doc and doc.splitlines()[0].strip(), name
        assert f"  {name} " in psr.__doc__, f"{name} is not listed in the package docstring"
    # no public name is also a submodule's name
    import pkgutil

    modules = {m.name for m in pkgutil.iter_modules(psr.__path__)}
    assert not modules & set(psr.__all__), modules & set(psr.__all__)
    assert callable(psr.refine) and psr.refine.__module__ == "rpsr_jax.psr.api"
    with pytest.raises(
        ModuleNotFoundError, match="No module named 'rpsr_jax.psr.refine'"
    ):  # no module shadows the function refine
        importlib.import_module("rpsr_jax.psr.refine")
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        psr.no_such_name  # noqa: B018


def test_help_shows_field_docs():
    for cls in (psr.RPSRModel, psr.FilterParams, psr.FeatureMap, psr.FilterOutput, psr.RefineHistory, psr.Trainable):
        for f in cls._fields:
            doc = getattr(cls, f).__doc__
            assert doc and not doc.startswith("Alias for field"), (cls.__name__, f)
            assert "[" in doc or doc.startswith(("FeatureMap", "FilterParams")), (cls.__name__, f, doc)  # a shape
    for cls in (psr.PSRConfig, psr.RefineConfig):
        import dataclasses

        for f in dataclasses.fields(cls):
            assert f"  {f.name}: " in cls.__doc__, (cls.__name__, f.name)


# ----------------------------------------------------------------------------
# Input checks


def test_fit_checks_its_inputs_and_names_the_argument():
    obs, act, lengths, _ = linear_gaussian(0, 5, 30)
    key = jax.random.key(0)
    cfg = psr.PSRConfig(p=4)
    cases = [
        ((obs[..., 0], act, lengths), ValueError, r"fit: obs must have rank 3"),
        ((obs, act[..., 0], lengths), ValueError, r"fit: act must have rank 3"),
        ((obs[:4], act, lengths), ValueError, r"fit: mismatched N"),
        ((obs[:, :20], act, lengths), ValueError, r"fit: mismatched T"),
        ((obs, act, lengths.astype(np.float32)), TypeError, r"fit: lengths must be integers"),
        ((obs.astype(np.complex64), act, lengths), TypeError, r"fit: obs must hold real numbers"),
        ((obs[:, :20], act[:, :20], np.minimum(lengths, 20)), ValueError, r"fit: T=20 must exceed"),
        ((obs, act, lengths + 100), ValueError, r"fit: lengths must lie in \[0, T=30\]"),
        ((obs, act, np.full(5, 20, np.int32)), ValueError, r"fit: no usable window"),
    ]
    bad = obs.copy()
    bad[1, 3, 0] = np.inf
    cases.append(((bad, act, lengths), ValueError, r"fit: obs is not finite within the valid steps.*\[1, 3\]"))
    a0 = act.copy()
    a0[2, 0, 0] = 0.5
    cases.append(((obs, a0, lengths), ValueError, r"fit: act\[2, 0\] = .* must be zero"))
    for args, err, msg in cases:
        with pytest.raises(err, match=msg):
            psr.fit(key, *args, cfg)
    with pytest.raises(TypeError, match="fit: key must be one PRNG key"):
        psr.fit(jax.random.split(key, 2), obs, act, lengths, cfg)
    with pytest.raises(TypeError, match="fit: config must be a PSRConfig"):
        psr.fit(key, obs, act, lengths, psr.RefineConfig())
    # the checks behind them, as `validate_data` (the benchmark's window count)
    info = regression.validate_data(obs, act, lengths, cfg)
    assert info["num_windows"] == int(np.maximum(lengths - 20, 0).sum())


def test_nan_padding_past_the_episodes_is_ignored(small):
    obs, act, lengths = small["obs"].copy(), small["act"].copy(), small["lengths"]
    pad = np.arange(obs.shape[1])[None] >= lengths[:, None]
    assert pad.any()
    obs[pad], act[pad] = np.nan, np.nan
    model = psr.fit(jax.random.key(0), obs, act, lengths, SMALL)
    for a, b in zip(jax.tree.leaves(model), jax.tree.leaves(small["model"])):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    out = psr.filter_episodes(model, obs, act, lengths)
    assert np.all(np.isfinite(np.asarray(out.states))) and np.all(np.isfinite(np.asarray(out.predictions)))


def test_other_functions_check_against_the_model(small):
    m, obs, act, lengths = small["model"], small["obs"], small["act"], small["lengths"]
    with pytest.raises(
        ValueError, match=r"filter_episodes: obs has d_o = 2 values per step, the model was fitted on 1"
    ):
        psr.filter_episodes(m, np.concatenate([obs, obs], -1), act, lengths)
    with pytest.raises(ValueError, match=r"refine: needs more than RefineConfig.num_val=10"):
        psr.refine(m, obs[:10], act[:10], lengths[:10])
    with pytest.raises(TypeError, match="refine: model must be an RPSRModel"):
        psr.refine(m.filter, obs, act, lengths)
    batched = jax.tree.map(lambda x: jnp.stack([x, x]), m)
    with pytest.raises(ValueError, match="filter_episodes: model has a leading batch axis"):
        psr.filter_episodes(batched, obs, act, lengths)
    with pytest.raises(ValueError, match=r"update: q must be \[4\]"):
        psr.update(m, jnp.zeros((2, 4)), jnp.zeros(1), jnp.zeros(1))
    with pytest.raises(ValueError, match=r"init: o0 must be \[1\]"):
        psr.init(m, jnp.zeros(3))
    with pytest.raises(ValueError, match=r"predict: future_actions must be \[h, d_a=1\] with 1 <= h <= k=2"):
        psr.predict(m, m.q0, jnp.zeros((3, 1)))


# ----------------------------------------------------------------------------
# Conventions


def test_filter_episodes_states_are_init_then_update_and_predictions_predict(small):
    m, obs, act, lengths = small["model"], small["obs"], small["act"], small["lengths"]
    out = psr.filter_episodes(m, obs, act, lengths)
    n, t_max, _ = obs.shape
    assert out.states.shape == (n, t_max, SMALL.p) and out.predictions.shape == obs.shape
    np.testing.assert_array_equal(out.mask, np.arange(t_max)[None] < lengths[:, None])
    i = int(np.argmin(lengths))  # an episode with padding
    q = psr.init(m, jnp.asarray(obs[i, 0]))
    np.testing.assert_allclose(out.states[i, 0], q, rtol=2e-6, atol=2e-7)
    for t in range(1, lengths[i]):
        q = psr.update(m, q, jnp.asarray(act[i, t]), jnp.asarray(obs[i, t]))
        # measured (filter_episodes' scan against init/update, float32): 7.6e-4 of rtol 1e-3, atol 1e-4
        np.testing.assert_allclose(out.states[i, t], q, rtol=1e-5, atol=1e-6)
        # the prediction of o_t made at t - 1 from the next action
        want = psr.predict(m, out.states[i, t - 1], jnp.asarray(act[i, t : t + 1]))[0]
        np.testing.assert_allclose(out.predictions[i, t - 1], want, rtol=4e-6, atol=4e-7)
    assert np.all(np.asarray(out.states[i, lengths[i] :]) == 0)
    assert np.all(np.asarray(out.predictions[i, lengths[i] - 1 :]) == 0)
    # embed_action + update_embedded is update
    e = psr.embed_action(m, jnp.asarray(act[i, 1]))
    np.testing.assert_array_equal(
        psr.update_embedded(m, q, e, jnp.asarray(obs[i, 1])),
        psr.update(m, q, jnp.asarray(act[i, 1]), jnp.asarray(obs[i, 1])),
    )
    # predict over the full horizon is the horizon read-out; shorter horizons pad with the last action
    from rpsr_jax.psr.filter import predict_horizon

    a_k = jnp.asarray(act[i, 1 : 1 + 2])
    np.testing.assert_allclose(psr.predict(m, q, a_k), predict_horizon(m, q, a_k), rtol=1e-6)


def test_model_update_checked_is_the_update_and_flags_a_non_finite_state(small):
    m, obs, act = small["model"], small["obs"], small["act"]
    q = psr.init(m, jnp.asarray(obs[0, 0]))
    a, o = jnp.asarray(act[0, 1]), jnp.asarray(obs[0, 1])
    q1, ok = model_update_checked(m, q, o=o, a=a)
    np.testing.assert_allclose(q1, psr.update(m, q, a, o), rtol=1e-6, atol=1e-7)
    assert ok.dtype == jnp.bool_ and ok.shape == () and bool(ok)
    q1, ok = model_update_checked(m, q, o=o.at[0].set(jnp.nan), a=a)
    assert not bool(ok) and not np.isfinite(np.asarray(q1)).all()


def test_trainable_round_trip(small):
    m = small["model"]
    tp = psr.trainable(m)
    assert isinstance(tp, psr.Trainable) and tp.W_s2ex is m.filter.W_s2ex
    moved = psr.with_trainable(m, tp._replace(q0=tp.q0 + 1.0))
    np.testing.assert_allclose(moved.q0, m.q0 + 1.0)
    assert moved.filter.U_st is m.filter.U_st and moved.W_1s is m.W_1s


# ----------------------------------------------------------------------------
# fit = the 2SR, then the one-step read-out on the filter's states


def test_fit_is_the_2sr_plus_the_readout_refit(small):
    obs, act, lengths, m = small["obs"], small["act"], small["lengths"], small["model"]
    two = regression.fit_jit(jax.random.key(0), obs, act, lengths, SMALL)
    # everything but W_1s is the 2SR's, bit for bit: the filter the agents use is unchanged
    for name in psr.RPSRModel._fields:
        if name != "W_1s":
            for a, b in zip(jax.tree.leaves(getattr(m, name)), jax.tree.leaves(getattr(two, name))):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    w = jax.jit(readout.one_step_readout)(two, obs, act, lengths, SMALL.reg)
    np.testing.assert_allclose(m.W_1s, w, rtol=1e-4, atol=1e-5)
    assert not np.allclose(m.W_1s, two.W_1s)


def _readout_ridge_f64(m, obs, act, lengths, reg):
    """W_1s by NumPy in float64: the ridge solution (lambda = ``reg``) on ``m``'s own filter states."""
    from rpsr_jax.psr.filter import act_features

    states, _ = readout.pre_states(m, jnp.asarray(obs), jnp.asarray(act))
    pa = np.asarray(jax.vmap(jax.vmap(lambda a: act_features(m, a)))(jnp.asarray(act)), np.float64)
    q = np.asarray(states, np.float64)[:, 1 : obs.shape[1]]
    valid = np.arange(1, obs.shape[1])[None] < lengths[:, None]
    x = (q[..., :, None] * pa[:, 1:, None, :]).reshape(*q.shape[:2], -1)[valid]
    y = obs[:, 1:][valid].astype(np.float64)
    return np.linalg.solve(x.T @ x + reg * np.eye(x.shape[1]), x.T @ y)


# Measured: float32 against float64, 2.9e-6 of max |W_1s| at reg = 0.01 (the Gram matrix's
# condition number is ~1e8), 9e-8 at reg = 1.
READOUT_TOL = 2e-5


def test_readout_refit_is_the_least_squares_fit_on_the_filter_states(small):
    """The refit W_1s is the ridge solution on the filter's own states (NumPy, float64)."""
    m, obs, act, lengths = small["model"], small["obs"], small["act"], small["lengths"]
    w = _readout_ridge_f64(m, obs, act, lengths, SMALL.reg)
    np.testing.assert_allclose(m.W_1s, w, rtol=0, atol=READOUT_TOL * np.abs(w).max())


def test_readout_refit_solves_with_the_reg_it_is_given(small):
    """`one_step_readout`'s ``reg`` is the ridge lambda of its solve, whatever its value."""
    m, obs, act, lengths = small["model"], small["obs"], small["act"], small["lengths"]
    want = {reg: _readout_ridge_f64(m, obs, act, lengths, reg) for reg in (0.0, 0.01, 1.0)}
    refit = jax.jit(readout.one_step_readout)
    for reg in (0.01, 1.0):
        w = want[reg]
        np.testing.assert_allclose(refit(m, obs, act, lengths, reg), w, rtol=0, atol=READOUT_TOL * np.abs(w).max())
        # The check can fail: another lambda, or none (the ridge term dropped), is far outside it.
        for other in set(want) - {reg}:
            assert np.abs(want[other] - w).max() > 1e3 * READOUT_TOL * np.abs(w).max(), (reg, other)


def test_psr_config_reg_reaches_the_fit(small):
    """PSRConfig.reg is the filter's lambda, the read-out refit's and the 2SR's (no constant in its place)."""
    obs, act, lengths, m = small["obs"], small["act"], small["lengths"], small["model"]
    cfg = dataclasses.replace(SMALL, reg=1.0)
    m1 = psr.fit(jax.random.key(0), obs, act, lengths, cfg)
    assert float(m1.filter.reg) == 1.0 and float(m.filter.reg) == pytest.approx(SMALL.reg)
    w = _readout_ridge_f64(m1, obs, act, lengths, 1.0)
    np.testing.assert_allclose(m1.W_1s, w, rtol=0, atol=READOUT_TOL * np.abs(w).max())
    # The same key draws the same feature maps; everything the 2SR solves for moves with lambda.
    np.testing.assert_array_equal(np.asarray(m1.obs_map.V), np.asarray(m.obs_map.V))
    for name in ("W_s2ex", "W_s2oo", "U_st"):
        a, b = np.asarray(getattr(m1.filter, name)), np.asarray(getattr(m.filter, name))
        assert np.abs(a - b).max() > 1e-2 * np.abs(b).max(), name
    for name in ("W_h", "q0"):
        a, b = np.asarray(getattr(m1, name)), np.asarray(getattr(m, name))
        assert np.abs(a - b).max() > 1e-2 * np.abs(b).max(), name


def test_pre_states_with_lengths_stop_after_the_longest_episode(small):
    m, obs, act = small["model"], jnp.asarray(small["obs"]), jnp.asarray(small["act"])
    lengths = jnp.minimum(jnp.asarray(small["lengths"]), 7)  # the scan's chunks past step 7 are skipped
    full, pa_full = readout.pre_states(m, obs, act)
    part, pa = readout.pre_states(m, obs, act, lengths=lengths)
    assert part.shape == full.shape and obs.shape[1] > readout.STATE_CHUNK
    np.testing.assert_array_equal(np.asarray(pa), np.asarray(pa_full))
    upto = readout.STATE_CHUNK + 1  # states 0 .. 10: the chunk holding steps 0 .. 6 (and its rest)
    np.testing.assert_allclose(np.asarray(part[:, :upto]), np.asarray(full[:, :upto]), rtol=1e-5, atol=1e-6)
    assert not np.any(np.asarray(part[:, upto:]))


# ----------------------------------------------------------------------------
# refine


def test_refine_validates_at_the_last_epoch_and_refits_the_readout(small):
    obs, act, lengths, m = small["obs"], small["act"], small["lengths"], small["model"]
    # 3 epochs < check_every = 5: validated after the last one, so the epochs count
    refined, hist = psr.refine(m, obs, act, lengths, psr.RefineConfig(max_epochs=3, lr=1e-2))
    assert int(hist.num_epochs) == 3
    va = np.asarray(hist.val_loss)
    assert np.isnan(va[:2]).all() and np.isfinite(va[2])
    assert float(hist.best_val) < float(hist.val_init)  # it improved, and the improvement is returned
    assert not np.allclose(refined.filter.W_s2ex, m.filter.W_s2ex)
    # the loss unit: a mean over trajectories, the same as the validation trajectories' horizon losses
    losses, _ = bptt.horizon_losses(m, obs[-10:], act[-10:], lengths[-10:])
    np.testing.assert_allclose(hist.val_init, np.mean(np.asarray(losses)), rtol=1e-4)
    # the one-step read-out is refit on the refined filter's states
    w = jax.jit(readout.one_step_readout)(refined, obs, act, lengths, SMALL.reg)
    np.testing.assert_allclose(refined.W_1s, w, rtol=1e-4, atol=1e-5)


def _schedule(val_init, val_loss, lr, tol, min_lr, max_epochs):
    """docs/method.md#refinement's schedule replayed on a refinement's validation losses (check_every = 1).

    Returns (the step size of each epoch run, epochs run, best validation loss, and for each epoch e > 0 the
    epoch whose parameters epoch e starts from: -1 the input's, j those after epoch j).
    """
    best, best_at, prev, lrs, starts, at = val_init, -1, val_init, [], [], -1
    for e in range(max_epochs):
        lrs.append(lr)
        if e > 0:
            starts.append(at)
        v, at = val_loss[e], e
        if v > (1 + tol) * best:  # a rise: revert to the best, halve the step or stop
            at, prev = best_at, best
            if lr / 2 < min_lr:
                break
            lr /= 2
            continue
        if v < best:
            best, best_at = v, e
        if abs(v - prev) < tol * abs(prev):
            break
        prev = v
    return lrs, len(lrs), best, starts


@pytest.mark.parametrize(
    "lr,min_lr",
    [
        (0.1, 0.0125),  # three rises and halvings, an improvement, a rise that would halve below min_lr: stop
        (0.05, 1e-5),  # two rises, an improvement, three rises, a change < tol from the best after a revert: stop
    ],
)
def test_refine_halves_and_reverts_on_a_rise_and_reports_its_step_sizes(small, lr, min_lr):
    """One training trajectory (its loss in the history is then the loss of the parameters each epoch starts
    from) and a check after every epoch, with step sizes large enough to overshoot: every branch of the
    schedule, replayed from the validation losses by `_schedule`, and the best parameters returned."""
    obs, act, lengths = (jnp.asarray(small[k][:11]) for k in ("obs", "act", "lengths"))
    m = small["model"]
    cfg = psr.RefineConfig(lr=lr, min_lr=min_lr, check_every=1, max_epochs=8)
    refined, hist = bptt.refine_jit(m, obs, act, lengths, cfg)
    n = int(hist.num_epochs)
    tr, va, lrs = (np.asarray(x, np.float64) for x in (hist.train_loss, hist.val_loss, hist.lr))
    want_lrs, want_n, want_best, starts = _schedule(float(hist.val_init), va, lr, cfg.tol, min_lr, cfg.max_epochs)
    assert n == want_n < cfg.max_epochs  # stopped by the schedule, not by the epoch limit
    np.testing.assert_allclose(lrs[:n], want_lrs, rtol=1e-6)
    assert np.isnan(lrs[n:]).all() and np.isnan(va[n:]).all() and np.isnan(tr[n:]).all()
    assert any(b < a for a, b in zip(want_lrs, want_lrs[1:])) and min(want_lrs) < lr  # it halved
    # Each epoch starts where the schedule says: after a rise, from the best parameters (reverted).
    loss_of = {j: tr[j + 1] for j in range(-1, n - 1)}  # the training loss of the parameters after epoch j
    assert any(s != e - 1 for e, s in enumerate(starts, start=1)), "no revert happened"
    for e, s in enumerate(starts, start=1):
        np.testing.assert_allclose(tr[e], loss_of[s], rtol=1e-6, err_msg=f"epoch {e} starts from epoch {s}'s")
    np.testing.assert_allclose(float(hist.best_val), want_best, rtol=1e-6)
    losses, _ = bptt.horizon_losses(refined, obs[-10:], act[-10:], lengths[-10:])
    np.testing.assert_allclose(np.mean(np.asarray(losses)), want_best, rtol=2e-6)  # the best is returned


def test_refine_reverts_and_halves_on_a_nan_validation_loss(small):
    """A step size so large that the parameters diverge in one epoch: every check's validation loss is NaN,
    which counts as a rise (revert to the best, halve the step) until halving would go below min_lr; the input
    filter, the best validated, is returned."""
    obs, act, lengths = (jnp.asarray(small[k][:11]) for k in ("obs", "act", "lengths"))
    m = small["model"]
    cfg = psr.RefineConfig(lr=1e12, min_lr=1e11, check_every=1, max_epochs=8)
    refined, hist = psr.refine(m, obs, act, lengths, cfg)
    n = int(hist.num_epochs)
    assert n == 4 and np.isnan(np.asarray(hist.val_loss)[:n]).all()
    np.testing.assert_allclose(np.asarray(hist.lr)[:n], [1e12, 5e11, 2.5e11, 1.25e11], rtol=1e-6)
    assert float(hist.best_val) == float(hist.val_init)
    for got, want in zip(jax.tree.leaves(psr.trainable(refined)), jax.tree.leaves(psr.trainable(m))):
        np.testing.assert_array_equal(got, want)


def test_refine_in_parts_is_refine_bptt(small):
    """refine_start, then refine_epochs in blocks of 4 (one stopped early by max_epochs), then refine_result:
    refine_bptt's parameters, step sizes and epochs, each bit for bit (the schedule decides on sums computed
    alike); the history's mean losses within float32 rounding (how a mean divides is the compiler's). A block
    on a finished state adds nothing."""
    obs, act, lengths = (jnp.asarray(small[k]) for k in ("obs", "act", "lengths"))
    m = small["model"]
    cfg = psr.RefineConfig(max_epochs=9, check_every=2, chunk=0)  # one unroll: the least to compile
    want_m, want_h = bptt.refine_jit(m, obs, act, lengths, cfg)
    start = jax.jit(bptt.refine_start, static_argnames="config")
    epochs = jax.jit(bptt.refine_epochs, static_argnames=("config", "epochs"))
    s = start(m, obs, act, lengths, config=cfg)
    seen = [int(s["e"])]
    for _ in range(4):
        s = epochs(m, obs, act, lengths, s, epochs=4, config=cfg)
        seen.append(int(s["e"]))
    assert seen == [0, 4, 8, 9, 9]  # the last block ran no epoch
    got_m, got_h = bptt.refine_result(m, s)
    for a, b in zip(jax.tree.leaves(got_m), jax.tree.leaves(want_m)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for name in ("lr", "num_epochs"):
        np.testing.assert_array_equal(np.asarray(getattr(got_h, name)), np.asarray(getattr(want_h, name)), name)
    for name in ("train_loss", "val_loss", "val_init", "best_val"):
        np.testing.assert_allclose(getattr(got_h, name), getattr(want_h, name), rtol=1e-6, err_msg=name)


# ----------------------------------------------------------------------------
# save / load


def test_save_load_round_trip_and_version_refused(small, tmp_path):
    m = small["model"]
    path = tmp_path / "model.rpsr"  # written exactly there, no suffix added
    psr.save(m, path, SMALL)
    back = psr.load(path)
    assert isinstance(back, psr.RPSRModel)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(m)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jax.tree.structure(back) == jax.tree.structure(m)
    assert psr.load_config(path) == SMALL
    psr.save(m, tmp_path / "bare.npz")
    assert psr.load_config(tmp_path / "bare.npz") is None
    out_a = psr.filter_episodes(back, small["obs"], small["act"], small["lengths"])
    out_b = psr.filter_episodes(m, small["obs"], small["act"], small["lengths"])
    np.testing.assert_array_equal(out_a.states, out_b.states)

    # another format version
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files}
    meta = json.loads(str(arrays["__meta__"]))
    meta["version"] = 99
    arrays["__meta__"] = np.array(json.dumps(meta))
    with open(tmp_path / "v99.npz", "wb") as f:
        np.savez(f, **arrays)
    with pytest.raises(ValueError, match="format version 99; this rpsr_jax reads version 1"):
        psr.load(tmp_path / "v99.npz")
    # not a model file
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not an rpsr_jax.psr.RPSRModel file"):
        psr.load(tmp_path / "other.npz")
    batched = jax.tree.map(lambda x: jnp.stack([x, x]), m)
    with pytest.raises(ValueError, match="save: model has a leading batch axis"):
        psr.save(batched, tmp_path / "b.npz")
