"""A predictive state for a gymnasium env: CartPole-v1 with its velocities hidden, collected, fitted and wrapped.

A gymnasium ``ObservationWrapper`` (`MaskVelocity`) keeps CartPole's cart
position x and pole angle theta and hides their velocities. Then, with
nothing but gymnasium and `rpsr_jax.psr` (docs/psr.md#with-gymnasium):

1. ``psr.collect`` gathers random episodes of the masked env;
2. ``psr.fit`` fits the filter on them;
3. ``psr.gymnasium.PSRObservation`` wraps the masked env so that its
   observation is ``[q, o]``, the filter state and the masked observation:
   what any gymnasium agent library would train on.

The script steps the wrapped env on held-out random episodes and prints the
held-out R^2 of a linear read-out (ridge, with an intercept) of the hidden
velocities (x_dot, theta_dot, from ``env.unwrapped.state``) from the filter
state q, from the wrapper's observation [q, o], and from the masked
observation o alone: the filter state carries the velocities, the masked
observation does not.

Run: ``python examples/gymnasium_psr.py`` (about half a minute on a 2-core
CPU, most of it the fit's compile). tests/examples/test_gymnasium_psr.py
runs `run` and asserts the state's R^2 beats the observation's.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import jax
import numpy as np

from rpsr_jax import psr


class MaskVelocity(gym.ObservationWrapper):
    """CartPole's observation without its velocities: [x, theta] of [x, x_dot, theta, theta_dot]."""

    KEEP = np.array([0, 2])

    def __init__(self, env: gym.Env):
        super().__init__(env)
        box = env.observation_space
        self.observation_space = gym.spaces.Box(box.low[self.KEEP], box.high[self.KEEP], dtype=box.dtype)

    def observation(self, observation):
        return observation[self.KEEP]


def make_env() -> gym.Env:
    return MaskVelocity(gym.make("CartPole-v1"))


def ridge_r2(x_train, y_train, x_test, y_test, lam: float = 1e-3) -> np.ndarray:
    """Held-out R^2 of a ridge read-out with an intercept, one a column of y."""
    xtr = np.c_[x_train, np.ones(len(x_train))]
    xte = np.c_[x_test, np.ones(len(x_test))]
    w = np.linalg.solve(xtr.T @ xtr + lam * np.eye(xtr.shape[1]), xtr.T @ y_train)
    return 1.0 - ((xte @ w - y_test) ** 2).mean(0) / y_test.var(0)


def wrapped_rows(env: psr.gymnasium.PSRObservation, episodes: int, seed: int):
    """Random episodes of the wrapped env: its observations [q, o] and the hidden velocities, one row a step."""
    rng = np.random.default_rng(seed)
    rows, hidden = [], []
    for n in range(episodes):
        x, _ = env.reset(seed=seed if n == 0 else None)
        done = False
        while True:
            rows.append(x)
            hidden.append(np.asarray(env.unwrapped.state)[[1, 3]])
            if done:
                break
            x, _, term, trunc, _ = env.step(int(rng.integers(2)))
            done = term or trunc
    return np.array(rows), np.array(hidden)


def run(
    episodes: int = 300,
    test_episodes: int = 100,
    config: psr.PSRConfig = psr.PSRConfig(p=20),
    seed: int = 0,
    verbose: bool = True,
) -> dict:
    """Collect, fit, wrap and judge (module docstring). Returns the R^2 figures as a dict."""
    say = print if verbose else (lambda *a, **k: None)
    t0 = time.perf_counter()
    obs, act, lengths = psr.collect(make_env(), episodes, seed=seed)  # act: one-hot [N, T, 2], act[:, 0] = 0
    model = jax.block_until_ready(psr.fit(jax.random.key(seed), obs, act, lengths, config))
    fit_s = time.perf_counter() - t0
    say(f"collected {episodes} episodes ({int(lengths.sum())} steps) and fitted p={config.p} in {fit_s:.1f} s")

    env = psr.gymnasium.PSRObservation(make_env(), model, include_obs=True)  # observation [q, x, theta]
    x_tr, v_tr = wrapped_rows(env, test_episodes, seed + 1)
    x_te, v_te = wrapped_rows(env, test_episodes, seed + 2)
    p = config.p
    figures = {"fit_s": fit_s}
    for name, cols in (("state", slice(0, p)), ("wrapper", slice(None)), ("masked", slice(p, None))):
        r2 = ridge_r2(x_tr[:, cols], v_tr, x_te[:, cols], v_te)
        figures[name] = {"x_dot": float(r2[0]), "theta_dot": float(r2[1])}
    for name, what in (("state", "filter state q"), ("wrapper", "wrapper's [q, o]"), ("masked", "masked o")):
        f = figures[name]
        say(f"R^2 of the hidden velocities from the {what:>16}: x_dot {f['x_dot']:.3f}, theta_dot {f['theta_dot']:.3f}")
    return figures


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--p", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    run(args.episodes, config=psr.PSRConfig(p=args.p), seed=args.seed)


if __name__ == "__main__":
    main()
