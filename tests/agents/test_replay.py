import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rpsr_jax.agents import replay


def _item(v):
    return {"x": jnp.full((3,), v, jnp.float32), "a": jnp.asarray(v, jnp.int32)}


def test_add_wraps_fifo_and_size_saturates():
    rb = replay.make_replay(capacity=4, batch_size=2)
    state = rb.init(_item(0))
    assert int(state.size) == 0 and not bool(rb.can_sample(state))
    add = jax.jit(rb.add)
    for start in range(0, 6, 2):
        items = jax.tree.map(lambda *xs: jnp.stack(xs), _item(start + 1), _item(start + 2))
        state = add(state, items)
    assert int(state.size) == 4
    # 6 items into capacity 4: slots hold 5, 6, 3, 4 (the two oldest overwritten).
    np.testing.assert_array_equal(np.asarray(state.data["a"]), [5, 6, 3, 4])
    assert int(state.pos) == 2


def test_sample_only_filled_slots_and_key_dependence():
    rb = replay.make_replay(capacity=100, batch_size=64)
    state = rb.init(_item(0))
    items = jax.tree.map(lambda *xs: jnp.stack(xs), *[_item(v) for v in (7, 8, 9)])
    state = rb.add(state, items)
    s1 = jax.jit(rb.sample)(state, jax.random.PRNGKey(0))
    s2 = jax.jit(rb.sample)(state, jax.random.PRNGKey(1))
    assert set(np.asarray(s1["a"]).tolist()) <= {7, 8, 9}
    assert len(set(np.asarray(s1["a"]).tolist())) == 3
    assert not np.array_equal(np.asarray(s1["a"]), np.asarray(s2["a"]))
    chex.assert_trees_all_equal(s1, jax.jit(rb.sample)(state, jax.random.PRNGKey(0)))


def test_add_rejects_mismatched_items():
    rb = replay.make_replay(capacity=4, batch_size=1)
    state = rb.init(_item(0))
    bad = {"x": jnp.zeros((1, 2), jnp.float32), "a": jnp.zeros((1,), jnp.int32)}
    with pytest.raises(ValueError, match="does not match"):
        rb.add(state, bad)
    bad_dtype = {"x": jnp.zeros((1, 3), jnp.float32), "a": jnp.zeros((1,), jnp.float32)}
    with pytest.raises(ValueError, match="dtype"):
        rb.add(state, bad_dtype)


def test_vmapped_buffers_are_independent():
    rb = replay.make_replay(capacity=8, batch_size=4)
    states = jax.vmap(lambda _: rb.init(_item(0)))(jnp.arange(2))
    items = jax.vmap(lambda v: jax.tree.map(lambda x: x[None], _item(v)))(jnp.arange(2) + 1)
    states = jax.vmap(rb.add)(states, items)
    np.testing.assert_array_equal(np.asarray(states.data["a"][:, 0]), [1, 2])
