"""The line a fresh run prints before its preparation says what it fits, how much and where."""

from rpsr_jax.train import loop
from rpsr_jax.train.config import from_dict, resolve


def _plan(overrides, seeds=4, cpu_devices=2):
    return loop.preparation_plan(resolve(from_dict(overrides)), seeds, cpu_devices)


def test_the_default_run_names_its_exploration_fit_and_refinement_and_where_they_run():
    assert _plan({}) == (
        "preparing 4 seed(s) on 2 CPU device(s), a device's one after the other: exploration (300 random-policy "
        "episodes a seed, at most 100 steps each), the filter's two-stage regression, its refinement (at most 10 "
        "epochs of one Adam step per episode); nothing more is printed until it ends"
    )


def test_the_plan_follows_the_settings():
    popgym = _plan({"env": {"name": "popgym", "task": "PositionOnlyPendulumEasy"}, "budget": "popgym"}, 8)
    assert "preparing 8 seed(s) on 2 CPU" in popgym and "(1000 random-policy episodes a seed, at most 200 " in popgym
    assert "(at most 100 epochs of" in popgym
    assert "one Adam step per 16 episodes)" in _plan({"algo": {"psr": {"refine_batch": 16}}})
    unrefined = _plan({"algo": {"name": "rpsp", "psr": {"refine": False}}}, 8, 0)
    assert unrefined.startswith("preparing 8 seed(s) at once: exploration (")
    assert "two-stage regression;" in unrefined and "refinement" not in unrefined
    parts = _plan({"train": {"prepare_checkpoint_every": 10}})
    assert parts.endswith("; a line and a checkpoint after the fit and every 10 refinement epochs")
    unrefined_parts = _plan({"algo": {"psr": {"refine": False}}, "train": {"prepare_checkpoint_every": 10}})
    assert unrefined_parts.endswith("; nothing more is printed until it ends")  # nothing to cut into parts


def test_a_frame_baseline_fits_nothing_or_only_its_input_scale():
    assert _plan({"algo": {"name": "dqn_kframes"}}) == "preparing 4 seed(s): nothing to fit"
    scaled = _plan({"algo": {"name": "drqn", "dqn": {"input_norm": "explore"}}})
    assert scaled.endswith(
        ": exploration (300 random-policy episodes a seed, at most 100 steps each) for the input "
        "scale; nothing more is printed until it ends"
    )
