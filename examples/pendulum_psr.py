"""A predictive state filter on gymnasium's Pendulum-v1 with the angular velocity hidden (docs/psr.md).

The observation is [cos theta, sin theta]; theta_dot, the third value of
gymnasium's observation, is hidden from the filter and used only to judge it.
Random-torque episodes (uniform in [-2, 2]) are collected, the filter is
fitted (`psr.fit`) and refined (`psr.refine`), and on held-out episodes
(`psr.filter_episodes`) the script prints

* the R^2 of a ridge read-out of theta_dot from the filter state against the
  same read-out from the observation alone: the state carries the hidden
  velocity, the observation does not;
* the filter's one-step prediction error of the next observation against
  holding the last observation (persistence) and the training mean, before
  and after refinement.

Run: ``python examples/pendulum_psr.py`` (about a minute or two on a 2-core
CPU; ``--episodes`` and ``--epochs`` make it smaller). The test
tests/examples/test_pendulum_psr.py runs `run` with a smaller budget.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import jax
import numpy as np

from rpsr_jax import psr


def collect(num_episodes: int, steps: int, seed: int):
    """Random-torque episodes of Pendulum-v1: obs [N, T, 2] = (cos, sin), act [N, T, 1], lengths [N], theta_dot [N, T].

    Index t holds (a_t, o_t): a_t the torque whose outcome is o_t; a_0 = 0 (docs/psr.md#conventions).
    """
    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(seed)
    obs = np.zeros((num_episodes, steps, 2), np.float32)
    act = np.zeros((num_episodes, steps, 1), np.float32)
    vel = np.zeros((num_episodes, steps), np.float32)
    for n in range(num_episodes):
        o, _ = env.reset(seed=int(rng.integers(2**31)))
        obs[n, 0], vel[n, 0] = o[:2], o[2]
        for t in range(1, steps):
            a = rng.uniform(-2.0, 2.0, size=1).astype(np.float32)
            o, *_ = env.step(a)
            obs[n, t], act[n, t], vel[n, t] = o[:2], a, o[2]
    env.close()
    return obs, act, np.full(num_episodes, steps, np.int32), vel


def ridge_r2(x_train, y_train, x_test, y_test, lam: float = 1e-3) -> float:
    """Held-out R^2 of a ridge read-out with an intercept."""
    xtr = np.c_[x_train, np.ones(len(x_train))]
    xte = np.c_[x_test, np.ones(len(x_test))]
    w = np.linalg.solve(xtr.T @ xtr + lam * np.eye(xtr.shape[1]), xtr.T @ y_train)
    return float(1.0 - np.mean((xte @ w - y_test) ** 2) / np.var(y_test))


def one_step_errors(model, obs, act, lengths, train_mean) -> dict:
    """Held-out mean squared error per observed value of the next observation: filter, persistence, mean."""
    out = psr.filter_episodes(model, obs, act, lengths)
    valid = np.asarray(out.mask)[:, 1:]  # o_{t+1} exists
    target = obs[:, 1:][valid]
    err = lambda pred: float(np.mean((pred - target) ** 2))  # noqa: E731
    return dict(
        filter=err(np.asarray(out.predictions)[:, :-1][valid]),
        persistence=err(obs[:, :-1][valid]),
        mean=err(train_mean),
    )


def run(
    episodes: int = 200,
    steps: int = 100,
    test_episodes: int = 50,
    epochs: int = 20,
    config: psr.PSRConfig = psr.PSRConfig(p=20),
    seed: int = 0,
    verbose: bool = True,
) -> dict:
    """Collect, fit, refine and judge (module docstring). Returns the figures as a dict."""
    say = print if verbose else (lambda *a, **k: None)
    obs, act, lengths, vel = collect(episodes, steps, seed)
    obs_te, act_te, len_te, vel_te = collect(test_episodes, steps, seed + 1)

    t0 = time.perf_counter()
    model = jax.block_until_ready(psr.fit(jax.random.key(seed), obs, act, lengths, config))
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    refined, history = jax.block_until_ready(
        psr.refine(model, obs, act, lengths, psr.RefineConfig(max_epochs=epochs, chunk=0))
    )
    refine_s = time.perf_counter() - t0
    say(
        f"fit {fit_s:.1f} s, refine {int(history.num_epochs)} epochs {refine_s:.1f} s (compile included); "
        f"validation loss per episode {float(history.val_init):.3f} -> {float(history.best_val):.3f}"
    )

    # theta_dot read out from the state at t (after o_t) and from o_t alone, held out.
    def rows(m, o, a, ln, v):
        s = psr.filter_episodes(m, o, a, ln)
        mask = np.asarray(s.mask)
        return np.asarray(s.states)[mask], o[mask], v[mask]

    figures = dict(fit_s=fit_s, refine_s=refine_s, refine_epochs=int(history.num_epochs))
    train_mean = obs[np.arange(steps)[None] < lengths[:, None]].mean(0)
    for name, m in (("fitted", model), ("refined", refined)):
        q_tr, o_tr, v_tr = rows(m, obs, act, lengths, vel)
        q_te, o_te, v_te = rows(m, obs_te, act_te, len_te, vel_te)
        figures[name] = dict(
            r2_state=ridge_r2(q_tr, v_tr, q_te, v_te),
            r2_obs=ridge_r2(o_tr, v_tr, o_te, v_te),
            one_step=one_step_errors(m, obs_te, act_te, len_te, train_mean),
        )
        f = figures[name]
        say(
            f"{name:>8}: theta_dot R^2 from the state {f['r2_state']:.3f}, from the observation "
            f"{f['r2_obs']:.3f}; one-step MSE filter {f['one_step']['filter']:.4f}, persistence "
            f"{f['one_step']['persistence']:.4f}, training mean {f['one_step']['mean']:.4f}"
        )
    return figures


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--p", type=int, default=20)
    args = ap.parse_args(argv)
    run(args.episodes, args.steps, epochs=args.epochs, config=psr.PSRConfig(p=args.p))


if __name__ == "__main__":
    main()
