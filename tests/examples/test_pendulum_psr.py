"""examples/pendulum_psr.py runs, and the filter earns its claims on Pendulum-v1 with theta_dot hidden.

A smaller budget than the example's default, for test time (100 episodes of 60
steps, 500 random frequencies, 5 epochs of refinement); the test asserts, on
held-out episodes, that
  * theta_dot reads out from the filter state (R^2 >= 0.9) and not from the
    observation (R^2 <= 0.1), before and after refinement;
  * the one-step prediction of the next observation beats holding the last
    observation, before and after refinement.
Run with ``-s`` to see the figures.
"""

from examples import pendulum_psr
from rpsr_jax import psr


def test_pendulum_example_state_carries_the_hidden_velocity():
    f = pendulum_psr.run(
        episodes=100,
        steps=60,
        test_episodes=30,
        epochs=5,
        config=psr.PSRConfig(p=20, num_rff=500, max_bandwidth_rows=2000),
    )
    for name in ("fitted", "refined"):
        r = f[name]
        assert r["r2_state"] >= 0.9, (name, r)
        assert r["r2_obs"] <= 0.1, (name, r)
        e = r["one_step"]
        assert e["filter"] < e["persistence"] < e["mean"], (name, e)
    assert f["refine_epochs"] == 5
