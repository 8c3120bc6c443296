"""Tests for the Hydra CLI, experiments/run.py.

Three kinds, each checked from exit codes and the files written:

* parsing and validation (no trainer needed): bad overrides fail before any
  work with the field named on stderr; an existing run dir is refused;
* directories with a stand-in trainer (``fake_loop``): the default run dir,
  ``--multirun`` subdirs, no Hydra clutter in the working directory (these
  and the refusals are the calls of one child process);
* real training with a tiny budget through ``rpsr_jax.train.loop.train``.
"""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from hydra import compose, initialize_config_dir

from rpsr_jax.train import algorithms
from rpsr_jax.train import config as C
from rpsr_jax.train.config import EnvConfig, ExperimentConfig, from_dict, resolve, to_dict

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
CONFIGS = ROOT / "experiments" / "configs"

TINY = [
    "train.episodes=3",
    "seeds=2",
    "algo.dqn.learning_starts_episodes=1",
    "train.chunk_steps=50",
    "train.progress=false",
]
# The filter's (algo.psr exists for the algorithms that fit one only).
TINY_PSR = ["algo.psr.explore_episodes=60", "algo.psr.explore_max_len=40", "algo.psr.refine=false"]


def _child_env():
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=os.pathsep.join([str(ROOT), str(HERE)]))
    env.pop("HYDRA_FULL_ERROR", None)
    return env


def cli(args, cwd, timeout=600):
    """``python -m experiments.run *args`` in ``cwd``, with the real trainer."""
    cmd = [sys.executable, "-m", "experiments.run", *args]
    return subprocess.run(cmd, cwd=cwd, env=_child_env(), capture_output=True, text=True, timeout=timeout)


def read_rows(run_dir):
    with open(run_dir / "episodes.csv") as f:
        return list(csv.DictReader(f))


# -- the composed config is the schema's ------------------------------------


@pytest.mark.parametrize("env", ["cartpole", "swimmer", "reacher"])
@pytest.mark.parametrize("algo", C.ALGO_NAMES)
def test_composed_config_is_the_schema_defaults(env, algo):
    # config.yaml only selects the groups: every value comes from the dataclasses.
    from omegaconf import OmegaConf

    C.register_configs()
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        dcfg = compose(config_name="config", overrides=[f"env={env}", f"algo={algo}"])
    cfg = from_dict(OmegaConf.to_container(dcfg, resolve=True))
    assert cfg == ExperimentConfig(env=EnvConfig(name=env), algo=C.ALGORITHMS[algo].config())


def test_yaml_holds_no_option_values():
    d = yaml.safe_load((CONFIGS / "config.yaml").read_text())
    assert set(d) == {"defaults", "hydra"}
    assert sorted(p.name for p in CONFIGS.iterdir() if p.suffix == ".yaml") == ["config.yaml"]


# -- calls over the stand-in trainer -----------------------------------------

REFUSALS = [
    ("seeds=a", "seeds must be an int >= 1, got 'a'"),
    ("seeds=0", "seeds must be an int >= 1, got 0"),
    ("seeds=2.5", "seeds must be an int >= 1, got 2.5"),
    ("resume=maybe", "resume must be a bool (true or false), got 'maybe'"),
    ("algo.dqn.lr=-1", "algo.dqn.lr must be a finite float > 0"),
    ("algo.dqn.hidden=40", "algo.dqn.hidden must be a non-empty list of ints >= 1 or None, got 40"),
    ("env.obs_mask=half", "env.obs_mask must be one of"),
    ("+algo.dqn.lrr=3", "unknown config key(s) algo.dqn.lrr at algo.dqn; allowed keys: ['batch_size'"),
    ("algo.dqn.lrr=3", "unknown config key(s) algo.dqn.lrr"),
    (
        "env=pong",
        "env must be one of ['cartpole', 'popgym', 'reacher', 'swimmer'] (the options of the config group env), got 'pong'",
    ),
    ("env.name=pong", "env.name must be one of ['cartpole', 'swimmer', 'reacher', 'popgym'], got 'pong'"),
    ("algo=ppo", "algo must be one of ['dqn_1frame', 'dqn_full', 'dqn_kframes', 'drqn', 'rpsp', 'rpsr_dqn']"),
    ("algo.name=drqn", "algo.name must be 'rpsr_dqn', the algorithm selected"),
    (
        "algo.kframes.k=2",
        "unknown config key(s) algo.kframes at algo; allowed keys: ['dqn', 'missing_obs', 'name', 'psr', 'psr_input']",
    ),
    ("algo.psr.explore_max_len=5", "algo.psr.explore_max_len must be an int >= 21"),
    ("algo.psr.refine_batch=0", "algo.psr.refine_batch must be an int >= 1, got 0"),
    ("resume=true", "holds no run to resume"),
]

# Every CLI call over the stand-in trainer (``fake_loop``), by name: its calls in order, made in a
# directory of the name's own. One child process makes them all (``fake_loop.run_calls``): a
# process per call would import the CLI each time.
FAKE_CALLS = {
    **{f"refuse {override}": [[override]] for override, _ in REFUSALS},
    "bad value": [["train.episodes=0"]],
    "own options": [
        ["algo=dqn_kframes", "algo.kframes.k=0"],
        ["algo=dqn_kframes", "algo.drqn.seq_len=3"],
        ["algo=drqn", "algo.drqn.seq_len=3", "run_dir=out", "train.episodes=2", "seeds=1"],
    ],
    "existing run dir": [
        ["run_dir=out", "train.episodes=2", "seeds=1"],
        ["run_dir=out", "train.episodes=3", "seeds=1"],
    ],
    "overwrite": [
        ["run_dir=out", "train.episodes=2", "seeds=1"],
        ["run_dir=out", "train.episodes=4", "seeds=1", "overwrite=true"],
    ],
    "default run dir": [
        ["env=reacher", "seeds=2", "train.episodes=5", "algo.dqn.lr=3e-4", "algo.dqn.hidden=[8,4]"],
    ],
    "multirun": [["--multirun", "seeds=1,2", "train.episodes=3"]],
    "multirun run_dir": [["--multirun", "run_dir=sweep", "env=cartpole,reacher", "train.episodes=2", "seeds=1"]],
}


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    """FAKE_CALLS' name -> (its directory, its calls' results: returncode, stdout, stderr)."""
    root = tmp_path_factory.mktemp("fake_calls")
    calls, spans = [], {}
    for i, (name, argvs) in enumerate(FAKE_CALLS.items()):
        cwd = root / f"call{i}"
        cwd.mkdir()
        spans[name] = (cwd, len(calls), len(argvs))
        calls += [[str(cwd), argv] for argv in argvs]
    (root / "calls.json").write_text(json.dumps(calls))
    code = "import fake_loop, sys; fake_loop.run_calls(*sys.argv[1:])"
    p = subprocess.run(
        [sys.executable, "-c", code, str(root / "calls.json"), str(root / "results.json")],
        cwd=root,
        env=_child_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    results = [SimpleNamespace(**r) for r in json.loads((root / "results.json").read_text())]
    return {name: (cwd, results[i : i + n]) for name, (cwd, i, n) in spans.items()}


@pytest.mark.parametrize("override,message", REFUSALS)
def test_bad_override_fails_before_any_work(fake, override, message):
    cwd, (r,) = fake[f"refuse {override}"]
    assert r.returncode == 2, r.stderr
    assert message in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "Traceback" not in r.stderr
    assert list(cwd.iterdir()) == []  # nothing written, no hydra clutter


def test_an_algorithms_own_options(fake):
    cwd, (bad, other, drqn) = fake["own options"]
    assert bad.returncode == 2 and "algo.kframes.k must be an int >= 1, got 0" in bad.stderr
    assert other.returncode == 2 and "unknown config key(s) algo.drqn at algo" in other.stderr
    assert drqn.returncode == 0, drqn.stderr
    cfg = from_dict(json.loads((cwd / "out" / "config.json").read_text())["config"])
    assert cfg.algo.drqn.seq_len == 3 and set(to_dict(cfg)["algo"]) == {"name", "dqn", "drqn"}


def test_refine_batch_is_accepted_and_reaches_refinement(tmp_path):
    r = cli(["algo.psr.refine_batch=16", "--cfg", "job"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "refine_batch: 16" in r.stdout, r.stdout
    cfg = resolve(from_dict({"algo": {"psr": {"refine_batch": 16}}}))
    assert algorithms.refine_config(cfg).batch == 16
    assert algorithms.refine_config(resolve(from_dict({}))).batch == 1


def test_help_points_to_the_reference(tmp_path):
    r = cli(["--help"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "docs/configuration.md" in r.stdout
    assert "algo: " in r.stdout and "drqn" in r.stdout  # the config groups
    assert list(tmp_path.iterdir()) == []


def test_bad_value_exits_2_with_error_prefix(fake):
    _, (r,) = fake["bad value"]
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == "error: train.episodes must be an int >= 1 or None, got 0"


def test_refuses_existing_run_dir_unless_overwrite(fake):
    def episodes(cwd):
        return from_dict(json.loads((cwd / "out" / "config.json").read_text())["config"]).train.episodes

    cwd, (first_run, again) = fake["existing run dir"]
    assert first_run.returncode == 0, first_run.stderr
    assert again.returncode == 2
    assert "exists and is not empty" in again.stderr and "overwrite=true" in again.stderr
    assert episodes(cwd) == 2 and len(read_rows(cwd / "out")) == 2  # the refused call wrote nothing
    cwd, (first_run, overwritten) = fake["overwrite"]
    assert first_run.returncode == 0 and overwritten.returncode == 0, overwritten.stderr
    assert episodes(cwd) == 4 and len(read_rows(cwd / "out")) == 4


def test_default_run_dir_and_overrides_reach_the_config(fake):
    cwd, (r,) = fake["default run dir"]
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in cwd.iterdir()) == ["runs"]  # no outputs/, .hydra, logs
    (run,) = list((cwd / "runs").iterdir())
    assert run.name.startswith("reacher-rpsr_dqn-")
    cfg = from_dict(yaml.safe_load((run / "config.yaml").read_text()))
    assert (cfg.env.name, cfg.seeds, cfg.train.episodes) == ("reacher", 2, 5)
    assert cfg.algo.dqn.lr == 3e-4 and cfg.algo.dqn.hidden == (8, 4)
    assert cfg.algo.dqn.batch_size == 8  # resolved task default
    assert cfg.run_dir == str(Path("runs") / run.name)
    assert json.loads((run / "fake_train_called.json").read_text())["seeds"] == 2
    assert f"run directory: runs/{run.name}" in r.stdout


def test_multirun_one_subdir_per_job(fake):
    cwd, (r,) = fake["multirun"]
    assert r.returncode == 0, r.stderr
    (sweep,) = list((cwd / "runs").iterdir())
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert [p.name for p in jobs] == ["0-cartpole-rpsr_dqn", "1-cartpole-rpsr_dqn"]
    for job, seeds in zip(jobs, (1, 2)):
        assert from_dict(json.loads((job / "config.json").read_text())["config"]).seeds == seeds
        assert {row["seed"] for row in read_rows(job)} == {str(s) for s in range(seeds)}
    assert sorted(p.name for p in cwd.iterdir()) == ["runs"]


def test_multirun_under_explicit_run_dir(fake):
    cwd, (r,) = fake["multirun run_dir"]
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (cwd / "sweep").iterdir() if p.is_dir())
    assert names == ["0-cartpole-rpsr_dqn", "1-reacher-rpsr_dqn"]


# -- real training, tiny budget ---------------------------------------------


# Real training runs through the CLI, each opt-in (-m slow) for test time: the default
# algorithm (RPSR-DQN) with a tiny budget and no refinement; resume and --multirun with the
# 1-frame DQN (no filter to fit), which exercise the same CLI and run-directory code. The
# default suite trains RPSR-DQN in-process
# (tests/agents/test_rpsr_dqn.py::test_rpsr_dqn_trains_in_chunks_and_improves_on_its_first_chunks)
# and runs the CLI over the fake loop.
DQN1 = ["algo=dqn_1frame"]


def check_complete(run_dir, seeds, episodes):
    rows = read_rows(run_dir)
    per = {}
    for row in rows:
        per.setdefault(int(row["seed"]), []).append(int(row["episode"]))
    assert sorted(per) == list(range(seeds))
    for s, eps in per.items():
        assert eps == list(range(len(eps))), (s, eps)  # contiguous, no duplicates
        assert len(eps) >= episodes
    summary = json.loads((run_dir / "summary.json").read_text())
    assert set(summary["per_seed"]) == {str(s) for s in range(seeds)}
    for name in ("config.yaml", "config.json", "curves_episodes.png", "curves_steps.png"):
        assert (run_dir / name).is_file(), name
    return rows


# opt-in for test time; the default suite runs the loop in-process (tests/train/test_loop.py) and the CLI over the fake loop.
@pytest.mark.slow
def test_real_default_run_tiny_budget(tmp_path):
    r = cli(TINY + TINY_PSR + ["run_dir=run"], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    check_complete(tmp_path / "run", 2, 3)


# opt-in for test time; tests/train/test_loop.py's SIGKILL + resume stays in the default suite.
@pytest.mark.slow
def test_real_resume_same_run_dir(tmp_path):
    r = cli(DQN1 + TINY + ["run_dir=run"], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    before = check_complete(tmp_path / "run", 2, 3)
    r = cli(DQN1 + TINY + ["run_dir=run", "resume=true"], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    after = check_complete(tmp_path / "run", 2, 3)
    assert after[: len(before)] == before  # nothing rewritten or duplicated
    # Another config on the same run dir is refused.
    r = cli(DQN1 + TINY + ["run_dir=run", "resume=true", "seed=5"], tmp_path)
    assert r.returncode != 0 and "another config" in r.stderr


# opt-in for test time; the default suite's peer: the fake-loop multirun test.
@pytest.mark.slow
def test_real_multirun_two_values(tmp_path):
    args = [a for a in TINY if not a.startswith("seeds=")]
    r = cli(["--multirun", "seeds=1,2", "run_dir=sweep", *DQN1, *args], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    check_complete(tmp_path / "sweep" / "0-cartpole-dqn_1frame", 1, 3)
    check_complete(tmp_path / "sweep" / "1-cartpole-dqn_1frame", 2, 3)


# Opt-in (-m slow): two Reacher training compiles. The default suite round-trips an MJX state through the Checkpointer
# (tests/train/test_checkpoint.py::test_mjx_env_state_round_trip) and kills and resumes a CartPole
# run (tests/train/test_loop.py::test_sigkill_then_resume_equals_uninterrupted[dqn_kframes]).
@pytest.mark.slow
def test_real_mjx_run_checkpoints_and_resumes(tmp_path):
    # An MJX task through the whole CLI: its state (MJX data, zero-size contact
    # arrays included) is checkpointed and restored by a resume.
    args = (
        DQN1
        + [a for a in TINY if not a.startswith(("train.episodes", "train.chunk_steps"))]
        + [
            "env=reacher",
            "env.num_envs=2",
            "train.episodes=2",
            "train.chunk_steps=25",
            "train.checkpoint_every=1",
            "run_dir=run",
        ]
    )
    r = cli(args, tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    before = check_complete(tmp_path / "run", 2, 2)
    assert {int(row["length"]) for row in before} == {50}  # Reacher's fixed episode length
    r = cli(args + ["resume=true"], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "resumed" in r.stdout
    assert check_complete(tmp_path / "run", 2, 2) == before
