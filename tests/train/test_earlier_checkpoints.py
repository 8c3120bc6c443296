"""A run killed under the code before the agent protocol (feb9046) resumes under today's and ends as it would have.

Each fixture folder is a run directory as the killed run left it (its config, the episodes it had
written, its last two checkpoints), written by ``python -m experiments.run <args.txt> run_dir=...`` at
feb9046 and SIGKILLed after its second checkpoint (``tests/train/_procs.kill_mid_run``);
``episodes_uninterrupted.csv`` is the same command's episodes run to its end at feb9046.
"""

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rpsr_jax.train import loop

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = Path(__file__).parent / "fixtures" / "before_protocol"


def _rows(path: Path):
    with open(path) as f:
        return [tuple(r.values()) for r in csv.DictReader(f)]


# RPSP's run by default: its checkpoint maps the most fields (test_earlier_paths_map_the_learners_fields_under_learner
# tests the mapping of all three); the other two resume runs are opt-in (-m slow) for test time (about 30 and 40 s).
@pytest.mark.parametrize(
    "algo", [pytest.param("dqn_1frame", marks=pytest.mark.slow), pytest.param("drqn", marks=pytest.mark.slow), "rpsp"]
)
def test_a_run_checkpointed_before_the_agent_protocol_resumes_to_the_same_episodes(tmp_path, algo):
    src = FIXTURES / algo
    run_dir = tmp_path / algo
    shutil.copytree(src / "run", run_dir)
    args = (src / "args.txt").read_text().split()
    before = _rows(run_dir / "episodes.csv")
    want = _rows(src / "episodes_uninterrupted.csv")
    assert 0 < len(before) < len(want)
    out = subprocess.run(
        [sys.executable, "-m", "experiments.run", *args, f"run_dir={run_dir}", "resume=true"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "resumed" in out.stdout
    assert _rows(run_dir / "episodes.csv") == want


def test_earlier_paths_map_the_learners_fields_under_learner():
    rpsp, dqn = loop.earlier_path("rpsp"), loop.earlier_path("dqn_kframes")
    assert dqn("[0].enc_state") == "[0].learner.enc_state"
    assert dqn("[0].dqn.params['params']['Dense_0']['kernel']") == (
        "[0].learner.dqn.params['params']['Dense_0']['kernel']"
    )
    assert dqn("[0].env_state.obs") == "[0].env_state.obs"
    assert dqn("[0].nonfinite_step") == "[0].nonfinite_step"
    assert dqn("[1]['lengths']") == "[1]['lengths']"  # the preparation's report
    assert rpsp("[0].enc_params.W_h") == "[0].learner.model.W_h"
    assert rpsp("[0].dqn.updates") == "[0].learner.policy.updates"
    assert rpsp("[0].seg_pos") == "[0].learner.seg_pos"
