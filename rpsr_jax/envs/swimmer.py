"""Partially observable Swimmer (docs/method.md#tasks): gymnasium Swimmer-v5 in MJX.

Replicates `gymnasium/envs/mujoco/swimmer_v5.py` with its defaults:
frame_skip 4; reset qpos = qpos0 + U(-0.1, 0.1), qvel = U(-0.1, 0.1);
full observation concat(qpos[2:], qvel) (8 values); reward =
forward_reward_weight * x_velocity - ctrl_cost_weight * sum(action^2), where
x_velocity = (qpos[0] after - qpos[0] before) / dt (the torso's slider, as
gymnasium) and the control cost uses the UNCLIPPED action. No termination;
time limit 1000. The paper observes the 3 angles qpos[2:] (indices [0, 1, 2]).

Action presets (2 actuators, ctrlrange [-1, 1]; MuJoCo clips):
  "paper":   15 values per actuator, -1.4, -1.2, ..., 1.4; 225 joint actions,
             index = 15 * i0 + i1 (actuator 0 major).
  "authors": 64 actions decoded from 6 bits, 3 bits per actuator:
             n_j = (index >> (3 * j)) & 7, value_j = 1.2 - 0.4 * n_j, i.e.
             each actuator in {1.2, 0.8, ..., -1.6} (clipped to [-1, 1] by the
             dynamics, cost unclipped).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rpsr_jax.envs.mujoco_env import MujocoPOEnv

__all__ = ["Swimmer", "grid_action_values", "swimmer_authors_action_values"]


def grid_action_values(act_dim: int = 2) -> np.ndarray:
    """[15^act_dim, act_dim] grid -1.4..1.4 step 0.2, first actuator major."""
    vals = np.round(np.arange(-7, 8) * 0.2, 10)
    mesh = np.meshgrid(*([vals] * act_dim), indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=-1)


def swimmer_authors_action_values() -> np.ndarray:
    """[64, 2]: bits (3 per actuator, actuator 0 = low bits) -> 1.2 - 0.4 n."""
    idx = np.arange(64)
    n = np.stack([(idx >> (3 * j)) & 7 for j in range(2)], axis=-1)
    return 1.2 - 0.4 * n


class Swimmer(MujocoPOEnv):
    """gymnasium Swimmer-v5 stepped by MJX."""

    name = "swimmer"
    xml_file = "swimmer.xml"
    metric_names = ("reward_forward", "reward_ctrl", "x_velocity")

    def __init__(
        self,
        *,
        action_values: np.ndarray,
        obs_indices=(0, 1, 2),
        max_steps: int = 1000,
        frame_skip: int = 4,
        forward_reward_weight: float = 1.0,
        ctrl_cost_weight: float = 1e-4,
        reset_noise_scale: float = 0.1,
    ):
        super().__init__(
            frame_skip=frame_skip,
            action_values=action_values,
            obs_indices=obs_indices,
            max_steps=max_steps,
            full_obs_size=8,
        )
        self.forward_reward_weight = float(forward_reward_weight)
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        self.reset_noise_scale = float(reset_noise_scale)

    def _reset_physics(self, rng):
        k_pos, k_vel = jax.random.split(rng)
        s = self.reset_noise_scale
        qpos = self.init_qpos + jax.random.uniform(k_pos, (self.nq,), self.dtype, -s, s)
        qvel = self.init_qvel + jax.random.uniform(k_vel, (self.nv,), self.dtype, -s, s)
        return self._set_state(qpos, qvel)

    def _full_obs(self, d):
        return jnp.concatenate([d.qpos[2:], d.qvel])

    def _step_physics(self, d, u):
        x_before = d.qpos[0]
        d = self._simulate(d, u)
        x_velocity = (d.qpos[0] - x_before) / self.dt
        reward_forward = self.forward_reward_weight * x_velocity
        ctrl_cost = self.ctrl_cost_weight * jnp.sum(jnp.square(u))
        metrics = {"reward_forward": reward_forward, "reward_ctrl": -ctrl_cost, "x_velocity": x_velocity}
        return d, reward_forward - ctrl_cost, jnp.zeros((), bool), metrics
