"""Partially observable Reacher (docs/method.md#tasks): gymnasium Reacher-v5 in MJX.

Replicates `gymnasium/envs/mujoco/reacher_v5.py` with its defaults:
frame_skip 2; full observation (10 values) [cos qpos[:2], sin qpos[:2],
qpos[2:4] (target), qvel[:2], (xpos[fingertip] - xpos[target])[:2]];
reward computed AFTER the step (v5) from the body positions that the step
leaves in the data: reward_dist = -|xpos[fingertip] - xpos[target]| (3-D
norm) * reward_dist_weight, reward_ctrl = -sum(action^2) *
reward_control_weight on the UNCLIPPED action. No termination; time limit 50.
The target lives in qpos[2:4] (slide joints), as in gymnasium.

Reset: qpos = qpos0 + U(-0.1, 0.1) on the arm; target uniform in the disk of
radius 0.2. Gymnasium draws it by rejection sampling from the square
[-0.2, 0.2]^2 (open disk); a fixed-shape JAX program uses polar sampling
instead (r = 0.2 sqrt(U), phi = 2 pi U'), which has the same (uniform on the
disk) distribution but a different random stream, so seeds do not match
gymnasium's. qvel = U(-0.005, 0.005) on the arm, 0 on the target.
The paper observes indices [0, 1, 2, 3, 8, 9].

Action presets (2 actuators, ctrlrange [-1, 1]; MuJoCo clips):
  "paper":   the 15-value grid -1.4..1.4 per actuator, 225 actions
             (index = 15 * i0 + i1).
  "authors": 64 non-negative actions, 8 values per actuator
             {0, 0.2, ..., 1.4} (n_j = (index >> (3 j)) & 7, value = 0.2 n_j).
             The authors' other Reacher changes (observation [sin th1, sin th2,
             target], +0.1 reward, episode end at step 49) are not applied:
             use obs_mask / max_steps for those.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rpsr_jax.envs.mujoco_env import MujocoPOEnv

__all__ = ["Reacher", "reacher_authors_action_values"]


def reacher_authors_action_values() -> np.ndarray:
    """[64, 2] non-negative actions, 3 bits per actuator -> 0.2 n."""
    idx = np.arange(64)
    n = np.stack([(idx >> (3 * j)) & 7 for j in range(2)], axis=-1)
    return 0.2 * n


class Reacher(MujocoPOEnv):
    """gymnasium Reacher-v5 stepped by MJX."""

    name = "reacher"
    xml_file = "reacher.xml"
    metric_names = ("reward_dist", "reward_ctrl")

    def __init__(
        self,
        *,
        action_values: np.ndarray,
        obs_indices=(0, 1, 2, 3, 8, 9),
        max_steps: int = 50,
        frame_skip: int = 2,
        reward_dist_weight: float = 1.0,
        reward_control_weight: float = 1.0,
        target_radius: float = 0.2,
    ):
        super().__init__(
            frame_skip=frame_skip,
            action_values=action_values,
            obs_indices=obs_indices,
            max_steps=max_steps,
            full_obs_size=10,
        )
        self.reward_dist_weight = float(reward_dist_weight)
        self.reward_control_weight = float(reward_control_weight)
        self.target_radius = float(target_radius)
        self._fingertip = self.body_id("fingertip")
        self._target = self.body_id("target")

    def _reset_physics(self, rng):
        k_pos, k_r, k_phi, k_vel = jax.random.split(rng, 4)
        qpos = self.init_qpos + jax.random.uniform(k_pos, (self.nq,), self.dtype, -0.1, 0.1)
        r = self.target_radius * jnp.sqrt(jax.random.uniform(k_r, (), self.dtype))
        phi = 2.0 * jnp.pi * jax.random.uniform(k_phi, (), self.dtype)
        qpos = qpos.at[-2:].set(jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi)]))
        qvel = self.init_qvel + jax.random.uniform(k_vel, (self.nv,), self.dtype, -0.005, 0.005)
        qvel = qvel.at[-2:].set(0.0)
        return self._set_state(qpos, qvel)

    def _tip_minus_target(self, d):
        return d.xpos[self._fingertip] - d.xpos[self._target]

    def _full_obs(self, d):
        theta = d.qpos[:2]
        return jnp.concatenate([jnp.cos(theta), jnp.sin(theta), d.qpos[2:], d.qvel[:2], self._tip_minus_target(d)[:2]])

    def _step_physics(self, d, u):
        d = self._simulate(d, u)
        reward_dist = -jnp.linalg.norm(self._tip_minus_target(d)) * self.reward_dist_weight
        reward_ctrl = -jnp.sum(jnp.square(u)) * self.reward_control_weight
        metrics = {"reward_dist": reward_dist, "reward_ctrl": reward_ctrl}
        return d, reward_dist + reward_ctrl, jnp.zeros((), bool), metrics
