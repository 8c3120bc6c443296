"""examples/gymnasium_psr.py runs: collect, fit and wrap gymnasium's CartPole-v1 with its velocities masked.

A smaller budget than the example's default (200 training episodes, 60 + 60
held-out episodes through the wrapper). Measured margins over seeds 0, 1, 2:
the wrapper's [q, o] reads the hidden velocities out with an R^2 0.29 to 0.48
above the masked observation's (0.39 to 0.60), the filter state q alone 0.22
to 0.46 above it. The test asserts margins of 0.2 and 0.1 on seed 0. Run
with ``-s`` to see the figures.
"""

from examples import gymnasium_psr


def test_gymnasium_example_state_carries_the_hidden_velocities():
    f = gymnasium_psr.run(episodes=200, test_episodes=60, seed=0)
    for v in ("x_dot", "theta_dot"):
        assert f["wrapper"][v] >= f["masked"][v] + 0.2, (v, f)
        assert f["state"][v] >= f["masked"][v] + 0.1, (v, f)
        assert f["wrapper"][v] >= 0.7, (v, f)
