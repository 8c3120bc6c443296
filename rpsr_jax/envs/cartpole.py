"""Partially observable CartPole (docs/method.md#tasks), pure JAX.

Gymnasium CartPole-v1's equations with its explicit Euler integrator
(`classic_control/cartpole.py`), the paper's limits: terminate when
|theta| > 15 degrees or |x| > 2.4, time limit 200, reward +1 every step
(the terminating one included, as gymnasium). Initial state uniform in
[-0.05, 0.05]^4. The pipeline state is [x, x_dot, theta, theta_dot]; the
full observation is that vector; the paper observes indices [0, 2].

Actions: the control vector is the applied force in Newtons. Preset "paper":
2 actions, index 0 = push left (-force_mag), 1 = push right (+force_mag),
force_mag = 10 as gymnasium. Preset "authors": the authors' code used a
continuous force of +-1 N; approximated by the same 2 actions with +-1 N.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from rpsr_jax.envs.base import POEnv

__all__ = ["CartPole", "cartpole_action_values"]


def cartpole_action_values(preset: str, force_mag: float = 10.0) -> np.ndarray:
    """[2, 1] forces: "paper" +-force_mag, "authors" +-1 N."""
    if preset == "paper":
        f = float(force_mag)
    elif preset == "authors":
        f = 1.0
    else:
        raise ValueError(f"cartpole: actions must be 'paper' or 'authors', got {preset!r}")
    return np.array([[-f], [f]])


class CartPole(POEnv):
    """Gymnasium CartPole-v1 dynamics with the paper's thresholds."""

    name = "cartpole"
    metric_names = ()

    def __init__(
        self,
        *,
        action_values: np.ndarray,
        obs_indices=(0, 2),
        max_steps: int = 200,
        theta_threshold_degrees: float = 15.0,
        x_threshold: float = 2.4,
        reset_noise: float = 0.05,
    ):
        super().__init__(action_values=action_values, obs_indices=obs_indices, max_steps=max_steps, full_obs_size=4)
        if self.act_dim != 1:
            raise ValueError(f"cartpole: action_values must be [n, 1] forces, got {self.action_values.shape}")
        self.gravity = 9.8
        self.masscart = 1.0
        self.masspole = 0.1
        self.total_mass = self.masspole + self.masscart
        self.length = 0.5  # half the pole's length
        self.polemass_length = self.masspole * self.length
        self.tau = 0.02
        # Same expression as gymnasium (12 * 2 * math.pi / 360) so thresholds agree bit for bit.
        self.theta_threshold_radians = theta_threshold_degrees * 2 * math.pi / 360
        self.x_threshold = float(x_threshold)
        self.reset_noise = float(reset_noise)

    @property
    def backend(self) -> str:
        return "jax"

    def _reset_physics(self, rng):
        return jax.random.uniform(rng, (4,), self.dtype, -self.reset_noise, self.reset_noise)

    def _pipeline_from_physics(self, physics):
        if physics.shape != (4,):
            raise ValueError(f"cartpole: physical state is [x, x_dot, theta, theta_dot], got {physics.shape}")
        return physics

    def _full_obs(self, pipeline_state):
        return pipeline_state

    def _step_physics(self, s, u):
        x, x_dot, theta, theta_dot = s[0], s[1], s[2], s[3]
        force = u[0]
        costheta = jnp.cos(theta)
        sintheta = jnp.sin(theta)
        temp = (force + self.polemass_length * jnp.square(theta_dot) * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * jnp.square(costheta) / self.total_mass)
        )
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        x = x + self.tau * x_dot
        x_dot = x_dot + self.tau * xacc
        theta = theta + self.tau * theta_dot
        theta_dot = theta_dot + self.tau * thetaacc
        s = jnp.stack([x, x_dot, theta, theta_dot]).astype(self.dtype)
        terminated = (
            (x < -self.x_threshold)
            | (x > self.x_threshold)
            | (theta < -self.theta_threshold_radians)
            | (theta > self.theta_threshold_radians)
        )
        return s, jnp.ones((), self.dtype), terminated, {}
