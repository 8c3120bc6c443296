"""Random-feature maps: the exact bandwidth percentile and the blocked feature map."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rpsr_jax import psr
from rpsr_jax.psr import features as F


def _sorted_stats(vals, valid, rank):
    s = np.sort(vals[valid].astype(np.float32))
    return np.array([s[rank], s[min(rank + 1, len(s) - 1)]], np.float32)


@pytest.mark.parametrize("n, ties", [(40, False), (300, True), (1500, False)])
def test_masked_order_stats_are_numpys_sorted_values(n, ties):
    rng = np.random.default_rng(n)
    vals = (rng.random((n, n)) ** 3 * 50).astype(np.float32)
    if ties:  # many equal values: the rank and rank + 1 statistics often coincide
        vals = np.round(vals * 4) / 4
    vals[0, :5] = -0.0  # counts as 0.0
    vals[1, :3] = 1e-30  # tiny values and exact zeros below everything else
    vals[2, 2] = 0.0
    valid = rng.random((n, n)) < 0.6
    n_valid = int(valid.sum())
    stats = jax.jit(F._masked_order_stats)
    for rank in sorted({0, 1, 7, n_valid // 2, int(0.9 * n_valid), n_valid - 2, n_valid - 1}):
        got = np.asarray(stats(jnp.asarray(vals), jnp.asarray(valid), jnp.int32(rank)))
        np.testing.assert_array_equal(got, _sorted_stats(vals, valid, rank), err_msg=f"rank {rank}")


def test_masked_order_stats_vmap_over_seeds():
    rng = np.random.default_rng(1)
    vals = rng.random((3, 60, 60)).astype(np.float32)
    valid = rng.random((3, 60, 60)) < 0.5
    ranks = np.array([0, 500, int(valid[2].sum()) - 1], np.int32)
    got = np.asarray(jax.vmap(F._masked_order_stats)(jnp.asarray(vals), jnp.asarray(valid), jnp.asarray(ranks)))
    for s in range(3):
        np.testing.assert_array_equal(got[s], _sorted_stats(vals[s], valid[s], ranks[s]))


@pytest.mark.parametrize("kw", [10.0, 50.0, 90.0])
def test_percentile_bandwidth_is_numpys_percentile_of_pairwise_distances(kw):
    rng = np.random.default_rng(int(kw))
    x = (rng.normal(size=(700, 6)) * [1, 2, 3, 1, 0.5, 4] + 3.0).astype(np.float32)
    mask = rng.random(700) < 0.8
    # max_rows above the valid rows: every valid row is used, whatever the subsample's order.
    s = float(F.percentile_bandwidth(jax.random.PRNGKey(0), jnp.asarray(x), jnp.asarray(mask), kw, 1000))
    xv = x[mask].astype(np.float64)
    d2 = ((xv[:, None, :] - xv[None, :, :]) ** 2).sum(-1)
    ref = np.sqrt(np.percentile(d2[np.triu_indices(len(xv), 1)], kw))
    np.testing.assert_allclose(s, ref, rtol=1e-4)


def _feature_map(d, num_rff=300, k=7, seed=0):
    kv, ku = jax.random.split(jax.random.PRNGKey(seed))
    return psr.FeatureMap(V=jax.random.normal(kv, (d, num_rff)), U=jax.random.normal(ku, (2 * num_rff, k)) / 20,
                          bandwidth=jnp.float32(1.0))


@pytest.mark.parametrize("shape, max_rows", [((37, 11, 3), 50), ((37, 11, 3), 11), ((37, 11, 3), 10_000),
                                             ((1000, 2), 64), ((5, 4, 6, 3), 30), ((3,), 1)])
def test_apply_features_blocked_gives_apply_features(shape, max_rows):
    fmap = _feature_map(shape[-1])
    x = jax.random.normal(jax.random.PRNGKey(1), shape)
    got = jax.jit(lambda x: F.apply_features_blocked(fmap, x, max_rows))(x)
    np.testing.assert_allclose(np.asarray(got), np.asarray(F.apply_features(fmap, x)), rtol=1e-5, atol=1e-6)


def test_apply_features_blocked_never_holds_all_random_features():
    fmap = _feature_map(3, num_rff=1000)
    x = jnp.zeros((400, 50, 3))
    all_feats = 400 * 50 * 2000 * 4  # bytes of the [400, 50, 2000] float32 random features

    def temp(fn):
        return jax.jit(fn).lower(x).compile().memory_analysis().temp_size_in_bytes

    assert temp(lambda x: F.apply_features(fmap, x)) >= all_feats  # what blocking avoids
    assert temp(lambda x: F.apply_features_blocked(fmap, x, max_rows=2000)) < all_feats / 4

