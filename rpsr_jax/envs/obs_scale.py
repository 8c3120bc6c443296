"""Per-component observation scale of each task (generated: do not edit).

Written by ``python -m experiments.make_obs_scale`` (experiments/make_obs_scale.py says how it is measured):
the standard deviation of each full-observation component over the task's
exploration data at the paper's budget. ``obs_noise`` multiplies it (docs/method.md#tasks).
"""

OBS_SCALE = {
    "cartpole": (0.1437, 0.5964, 0.1221, 0.9129),
    "swimmer": (0.7419, 1.159, 1.147, 0.494, 0.8696, 1.053, 1.834, 1.844),
    "reacher": (0.7113, 0.7409, 0.7016, 0.6479, 0.09546, 0.1095, 14.54, 8.419, 0.1362, 0.146),
}
