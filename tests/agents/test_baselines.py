"""Small-budget learning tests of the DQN baselines on CartPole (docs/method.md#baselines).

Each baseline, 2 seeds, through ``loop.train``, must beat the random policy's
mean return (measured here, 400 episodes) by a stated factor in the mean of its
seeds' last 25 episodes. The DQN settings are the DRQN test's (test_drqn.py):
learning after 10 episodes, epsilon over 5,000 updates, target sync 200.

`pytest -s tests/agents/test_baselines.py` prints each algorithm's last-25 means
against the random policy's. The 1-frame DQN sees neither velocity, so it is
held to the smallest margin; that it learns something at all comes from the
pole angle alone being informative near the upright.
"""

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rpsr_jax import envs
from rpsr_jax.envs.rollout import random_episodes
from rpsr_jax.train import loop
from rpsr_jax.train.config import from_dict, resolve

DQN = {
    "learning_starts_episodes": 10,
    "eps_decay_updates": 5000,
    "target_sync": 200,
    "buffer_capacity": 20000,
    "batch_size": 32,
}

# algo -> (episodes, factor over the random policy)
CASES = {
    "dqn_full": (150, 3.0),
    "dqn_kframes": (800, 2.0),
    "dqn_1frame": (800, 1.8),
}


@pytest.fixture(scope="module")
def random_return():
    env = envs.make("cartpole", obs_mask="paper", max_steps=200)
    ep = random_episodes(env, jax.random.PRNGKey(123), 400, 200)
    r = float(jnp.mean(jnp.sum(ep.reward, axis=1)))
    assert 15 < r < 35, r
    return r


@pytest.mark.parametrize("algo", sorted(CASES))
def test_baseline_learns_cartpole(tmp_path, algo, random_return):
    episodes, factor = CASES[algo]
    cfg = resolve(
        from_dict(
            {
                "env": {"name": "cartpole", "obs_mask": "paper"},
                "algo": {"name": algo, "dqn": DQN, **({"kframes": {"k": 2}} if algo == "dqn_kframes" else {})},
                "train": {"episodes": episodes, "chunk_steps": 1000, "checkpoint_every": 100, "progress": False},
                "seeds": 2,
                "run_dir": str(tmp_path),
            }
        )
    )
    loop.train(cfg, tmp_path)
    with open(tmp_path / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    per_seed = [[float(r["return"]) for r in rows if r["seed"] == s] for s in ("0", "1")]
    assert all(len(r) == episodes for r in per_seed)
    assert per_seed[0] != per_seed[1]
    last = float(np.mean([np.mean(r[-25:]) for r in per_seed]))
    print(
        f"{algo}: last-25 mean {last:.1f} (seeds {[round(float(np.mean(r[-25:])), 1) for r in per_seed]}) "
        f"vs random {random_return:.1f} = {last / random_return:.2f}x (needs {factor}x)"
    )
    assert last >= factor * random_return, (last, random_return)
