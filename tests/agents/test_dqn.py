import chex
import jax
import jax.numpy as jnp
import numpy as np

from rpsr_jax.agents.dqn import Transition, epsilon_greedy, linear_epsilon, make_dqn, td_error
from rpsr_jax.agents.networks import QNetwork


def test_td_error_bootstraps_unless_terminal():
    q_tm1 = jnp.array([1.0, 2.0])
    q_t = jnp.array([3.0, 5.0])
    # Non-terminal (or truncated): r + gamma * max Q_target - Q(s, a).
    np.testing.assert_allclose(td_error(q_tm1, 1, 1.0, 0.9, q_t), 1.0 + 0.9 * 5.0 - 2.0, rtol=1e-6)
    # Terminal: no bootstrap.
    np.testing.assert_allclose(td_error(q_tm1, 0, 1.0, 0.0, q_t), 1.0 - 1.0, rtol=1e-6)


def test_linear_epsilon_schedule():
    eps = jax.vmap(lambda u: linear_epsilon(u, 0.1, 100))(jnp.array([0, 50, 100, 1000]))
    np.testing.assert_allclose(eps, [1.0, 0.55, 0.1, 0.1], rtol=1e-6)


def test_epsilon_greedy_extremes_and_rate():
    q = jnp.array([0.0, 3.0, 1.0])
    keys = jax.random.split(jax.random.PRNGKey(0), 2000)
    greedy = jax.vmap(epsilon_greedy, in_axes=(0, None, None))(keys, q, 0.0)
    assert np.all(np.asarray(greedy) == 1)
    rand = np.asarray(jax.vmap(epsilon_greedy, in_axes=(0, None, None))(keys, q, 1.0))
    assert set(rand.tolist()) == {0, 1, 2}
    half = np.asarray(jax.vmap(epsilon_greedy, in_axes=(0, None, None))(keys, q, 0.5))
    # P(action != greedy) = 0.5 * 2/3.
    assert abs(np.mean(half != 1) - 1 / 3) < 0.05


def test_q_network_glorot_and_shapes():
    net = QNetwork(hidden=(50, 32), n_actions=225)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((10,)))
    out = net.apply(params, jnp.ones((7, 10)))
    chex.assert_shape(out, (7, 225))
    k = params["params"]["Dense_0"]["kernel"]
    limit = np.sqrt(6.0 / (10 + 50))
    assert np.all(np.abs(np.asarray(k)) <= limit) and np.std(np.asarray(k)) > limit / 3


def test_update_lowers_loss_and_syncs_target():
    net = QNetwork(hidden=(16,), n_actions=2)
    dqn = make_dqn(net.apply, net.init, lr=1e-2, gamma=0.9, target_sync=3)
    state = dqn.init(jax.random.PRNGKey(0), jnp.zeros((4,)))
    key = jax.random.PRNGKey(1)
    batch = Transition(
        s_tm1=jax.random.normal(key, (32, 4)),
        a_tm1=jnp.zeros((32,), jnp.int32),
        r_t=jnp.ones((32,)),
        s_t=jax.random.normal(jax.random.PRNGKey(2), (32, 4)),
        terminal_t=jnp.ones((32,)),
    )
    update = jax.jit(dqn.update)
    first = None
    for i in range(30):
        prev_target = state.target_params
        state, loss = update(state, batch)
        first = loss if first is None else first
        synced = (i + 1) % 3 == 0
        same = jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), state.target_params, state.params))
        assert same == synced
        if not synced:
            chex.assert_trees_all_equal(state.target_params, prev_target)
    assert float(loss) < 0.1 * float(first)
    assert int(state.updates) == 30
