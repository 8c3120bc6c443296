"""rpsr_jax.psr: RFF features, two-stage regression, the kernel-Bayes filter, BPTT.

docs/method.md#features to #refinement. One-stream maths; callers vmap over streams and seeds.
"""

from rpsr_jax.psr.features import (FeatureMap, Windows, apply_features, extract_windows,
                                   fit_feature_map, percentile_bandwidth, randomized_basis, rff)
from rpsr_jax.psr.filter import (FilterParams, act_features, checked_filter_scan, checkify_filter_scan,
                                 filter_scan, filter_update, initial_state, model_update, model_update_checked,
                                 obs_features, predict_horizon, predict_one_step)
from rpsr_jax.psr.refine import RefineConfig, RefineHistory, horizon_losses, refine, refine_jit
from rpsr_jax.psr.regression import PSRConfig, RPSRModel, fit, fit_jit, validate_data

__all__ = [
    "FeatureMap", "Windows", "apply_features", "extract_windows", "fit_feature_map",
    "percentile_bandwidth", "randomized_basis", "rff",
    "FilterParams", "act_features", "checked_filter_scan", "checkify_filter_scan", "filter_scan",
    "filter_update", "initial_state", "model_update", "model_update_checked",
    "obs_features", "predict_horizon", "predict_one_step",
    "RefineConfig", "RefineHistory", "horizon_losses", "refine", "refine_jit",
    "PSRConfig", "RPSRModel", "fit", "fit_jit", "validate_data",
]
