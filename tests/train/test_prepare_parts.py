"""A preparation in parts (train.prepare_checkpoint_every): checkpointed, resumed inside, the same results."""

import json

import numpy as np
import pytest

from rpsr_jax.train import loop
from rpsr_jax.train.config import config_hash, from_dict, resolve
from tests.train.test_loop import _rows

# RPSR-DQN with a short refinement (5 epochs) and a few training episodes.
SMALL = {
    "algo": {
        "name": "rpsr_dqn",
        "psr": {"explore_episodes": 60, "explore_max_len": 40, "refine_epochs": 5},
        "dqn": {"learning_starts_episodes": 2},
    },
    "train": {"episodes": 8, "chunk_steps": 100, "checkpoint_every": 1, "progress": False},
    "seeds": 2,
}


def _cfg(run_dir, every, **over):
    d = {**SMALL, "run_dir": str(run_dir), **over}
    d["train"] = {**SMALL["train"], "prepare_checkpoint_every": every}
    return resolve(from_dict(d))


def test_prepare_checkpoint_every_is_refused_with_the_preparation_on_the_host_cpu():
    with pytest.raises(ValueError, match="train.prepare_checkpoint_every needs the preparation where the run trains"):
        resolve(
            from_dict({"algo": {"name": "rpsr_dqn"}, "train": {"prepare_checkpoint_every": 5, "prepare_on": "cpu"}})
        )


def test_prepare_checkpoint_every_leaves_the_config_hash():
    assert config_hash(_cfg("/unused", 2)) == config_hash(_cfg("/unused", 0))


@pytest.mark.slow  # three compiles of RPSR-DQN's preparation (about 3 minutes on 2 cores)
def test_preparation_in_parts_stopped_then_resumed_equals_one_program(tmp_path, monkeypatch, capsys):
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    loop.train(_cfg(whole, 0), whole)

    # The second block of epochs fails, as a killed process would: the start and the first block are on disk.
    compile_parts = loop._compile_parts

    def failing(*args):
        compiled, mem = compile_parts(*args)
        calls = []

        def advance(carry):
            calls.append(1)
            if len(calls) == 2:
                raise RuntimeError("stopped")
            return compiled.advance(carry)

        return compiled._replace(advance=advance), mem

    monkeypatch.setattr(loop, "_compile_parts", failing)
    with pytest.raises(RuntimeError, match="stopped"):
        loop.train(_cfg(parts, 2), parts)
    out = capsys.readouterr().out
    assert "refinement epochs 0 to 0 of at most 5 a seed, 0 of 2 seeds done; checkpoint 0" in out
    assert "refinement epochs 2 to 2 of at most 5 a seed, 0 of 2 seeds done; checkpoint 1" in out
    assert sorted(p.name for p in (parts / "prepare_checkpoints").iterdir() if p.name.isdigit()) == ["0", "1"]
    assert not (parts / "checkpoints").exists() or not any((parts / "checkpoints").iterdir())

    monkeypatch.setattr(loop, "_compile_parts", compile_parts)
    loop.train(_cfg(parts, 2, resume=True), parts)
    out = capsys.readouterr().out
    assert f"resumed the preparation of {parts} at its checkpoint 1" in out
    assert "refinement epochs 4 to 4" in out and "2 of 2 seeds done" in out
    assert not (parts / "prepare_checkpoints").exists()  # training's step 0 holds what they led to

    assert _rows(parts) == _rows(whole) and len(_rows(whole)) == 2 * 8
    assert json.loads((parts / "filter_errors.json").read_text()) == json.loads(
        (whole / "filter_errors.json").read_text()
    )
    a, b = np.load(whole / "final_params.npz"), np.load(parts / "final_params.npz")
    assert a.files == b.files
    for name in a.files:
        np.testing.assert_array_equal(a[name], b[name], name)
    summary = json.loads((parts / "summary.json").read_text())
    assert summary["resumed_at_chunk"] == 0 and summary["wall_seconds"] > summary["wall_seconds_this_process"]


def test_a_resume_that_would_not_use_the_preparations_checkpoints_is_refused(tmp_path):
    """resume=true with train.prepare_checkpoint_every=0 past a preparation's checkpoints would prepare from the
    start and delete them: refused before compiling, the checkpoints kept."""
    from rpsr_jax.train.checkpoint import Checkpointer
    from rpsr_jax.train.results import RunDir, RunDirError

    run_dir = tmp_path / "run"
    rd = RunDir.create(run_dir, _cfg(run_dir, 10))
    Checkpointer(rd.prepare_checkpoint_dir, rd.config_hash).save(3, {"x": np.zeros(2)}, {"elapsed_seconds": 1.0})
    with pytest.raises(
        RunDirError, match=r"holds the preparation's checkpoint 3, which train.prepare_checkpoint_every=0"
    ):
        loop.train(_cfg(run_dir, 0, resume=True), run_dir)
    assert Checkpointer(rd.prepare_checkpoint_dir, rd.config_hash).latest_step() == 3
