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


def _stack(*vs):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *[_item(v) for v in vs])


def test_counters_are_int32_and_pos_advances_by_the_batch():
    rb = replay.make_replay(capacity=5, batch_size=2)
    state = rb.init(_item(0))
    assert state.pos.dtype == state.size.dtype == jnp.int32
    state = rb.add(state, _stack(1, 2))
    assert (int(state.pos), int(state.size)) == (2, 2) and state.size.dtype == jnp.int32
    state = rb.add(state, _stack(3, 4, 5, 6))  # wraps: slot 0 is overwritten by the sixth item
    assert (int(state.pos), int(state.size)) == (1, 5)
    np.testing.assert_array_equal(np.asarray(state.data["a"]), [6, 2, 3, 4, 5])


def test_a_batch_of_the_whole_capacity_fits_and_a_larger_one_is_refused():
    rb = replay.make_replay(capacity=3, batch_size=1)
    state = rb.add(rb.init(_item(0)), _stack(1, 2, 3))
    np.testing.assert_array_equal(np.asarray(state.data["a"]), [1, 2, 3])
    with pytest.raises(ValueError, match="cannot add 4 items to a buffer of capacity 3"):
        rb.add(state, _stack(1, 2, 3, 4))
    with pytest.raises(ValueError, match="items tree .* does not match the buffer's"):
        rb.add(state, {"x": jnp.zeros((1, 3), jnp.float32)})
    bad = {"x": jnp.zeros((1, 2), jnp.float32), "a": jnp.zeros((1,), jnp.int32)}
    with pytest.raises(ValueError, match=r"item leaf of shape \(2,\) .* the buffer's \(3,\) float32"):
        rb.add(state, bad)


def test_a_single_array_item_buffer():
    rb = replay.make_replay(capacity=4, batch_size=8)
    state = rb.add(rb.init(jnp.zeros((2,), jnp.float32)), jnp.ones((3, 2), jnp.float32))
    assert (int(state.pos), int(state.size)) == (3, 3)
    chex.assert_shape(rb.sample(state, jax.random.PRNGKey(0)), (8, 2))


def test_one_stored_item_is_the_only_one_sampled():
    rb = replay.make_replay(capacity=10, batch_size=64)
    state = rb.add(rb.init(_item(0)), _stack(7))
    assert set(np.asarray(rb.sample(state, jax.random.PRNGKey(0))["a"]).tolist()) == {7}


def test_sample_refuses_a_batched_state():
    rb = replay.make_replay(capacity=4, batch_size=2)
    states = jax.vmap(lambda _: rb.init(_item(0)))(jnp.arange(2))
    with pytest.raises(AssertionError, match="rank"):
        rb.sample(states, jax.random.PRNGKey(0))


def test_can_sample_once_the_buffer_holds_a_batch():
    rb = replay.make_replay(capacity=8, batch_size=3)
    state = rb.add(rb.init(_item(0)), _stack(1, 2))
    assert rb.can_sample(state).dtype == jnp.bool_ and not bool(rb.can_sample(state))
    assert bool(rb.can_sample(rb.add(state, _stack(3))))  # exactly batch_size items


def test_make_replay_sizes():
    rb = replay.make_replay(capacity=1, batch_size=1)
    assert int(rb.add(rb.init(_item(0)), _stack(1)).size) == 1
    for capacity, batch_size in ((0, 4), (4, 0)):
        with pytest.raises(ValueError, match=f"must be >= 1, got {capacity}, {batch_size}"):
            replay.make_replay(capacity=capacity, batch_size=batch_size)
