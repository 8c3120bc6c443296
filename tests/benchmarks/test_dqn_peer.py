"""benchmarks/dqn_peer.py: the peer's config is our dqn_1frame work, and PureJaxRL's dqn.py runs on it."""

import importlib.util

import jax
import numpy as np
import pytest

from benchmarks import dqn_peer
from rpsr_jax.train.config import from_dict, resolve

HAVE_BENCH = all(importlib.util.find_spec(m) is not None for m in ("flashbax", "gymnax"))


def test_peer_config_is_our_dqn_1frame_work():
    cfg = dqn_peer.our_config("cartpole", 8, "cpu")
    c = dqn_peer.peer_config(cfg, 4000)
    d = cfg.algo.dqn
    assert c["NUM_ENVS"] == cfg.env.num_envs == 1
    assert c["TRAINING_INTERVAL"] == 1  # one update an env step
    assert (c["BUFFER_SIZE"], c["BUFFER_BATCH_SIZE"]) == (d.buffer_capacity, d.batch_size) == (50_000, 64)
    assert c["LEARNING_STARTS"] == d.batch_size
    assert (c["EPSILON_START"], c["EPSILON_FINISH"], c["EPSILON_ANNEAL_TIME"]) == (1.0, d.eps_min, d.eps_decay_updates)
    assert (c["LR"], c["GAMMA"], c["TAU"], c["TARGET_UPDATE_INTERVAL"]) == (d.lr, d.gamma, 1.0, d.target_sync)
    assert (c["TOTAL_TIMESTEPS"], c["NUM_SEEDS"], c["ENV_NAME"]) == (4000, 8, "CartPole-v1")


@pytest.mark.parametrize("field,value", [("replay_ratio", 2), ("loss", "huber"), ("double", True)])
def test_peer_config_refuses_what_the_peer_lacks(field, value):
    cfg = resolve(from_dict({"env": {"name": "cartpole"}, "algo": {"name": "dqn_1frame", "dqn": {field: value}}}))
    with pytest.raises(ValueError, match=f"algo.dqn.{field}"):
        dqn_peer.peer_config(cfg, 1000)


@pytest.mark.slow  # compiles PureJaxRL's training (about 10 s)
@pytest.mark.skipif(not HAVE_BENCH, reason="the bench extra (flashbax, gymnax) is not installed")
def test_purejaxrl_dqn_trains_with_our_widths():
    cfg = dqn_peer.our_config("cartpole", 2, "cpu")
    train, config = dqn_peer.make_peer_train(cfg, 300)
    out = jax.jit(train)(jax.random.split(jax.random.PRNGKey(0), 2))
    params = out["runner_state"][0].params["params"]
    assert params["Dense_0"]["kernel"].shape == (2, 4, 40)  # seeds, CartPole-v1's observation, our width
    assert params["Dense_1"]["kernel"].shape == (2, 40, 2)
    updates = np.asarray(out["runner_state"][0].n_updates)
    # learning from step LEARNING_STARTS + 1 on, one update a step
    np.testing.assert_array_equal(updates, 300 - config["LEARNING_STARTS"])
