"""Tests for rpsr_jax.train.results (run directory) and rpsr_jax.report.plots."""

import json

import numpy as np
import pytest
import yaml

from rpsr_jax.report import metrics
from rpsr_jax.train.config import ExperimentConfig, config_hash, from_dict, resolve
from rpsr_jax.train.results import COLUMNS, RunDir, RunDirError, check_run_dir, format_table


def cfg(**kw):
    return from_dict({"train": {"episodes": 5}, "seeds": 2, **kw})


def write_two_seeds(rd, n0=30, n1=40):
    # seed 0: returns 0..n0-1, length 10; seed 1: returns 2*i, length 5.
    rd.append_episodes(
        np.zeros(n0, int), np.arange(n0), np.arange(n0, dtype=float), np.full(n0, 10), 10 * np.arange(1, n0 + 1)
    )
    rd.append_episodes(np.ones(n1, int), np.arange(n1), 2.0 * np.arange(n1), np.full(n1, 5), 5 * np.arange(1, n1 + 1))


def test_create_writes_resolved_config(tmp_path):
    rd = RunDir.create(tmp_path / "run", cfg())
    j = json.loads((tmp_path / "run" / "config.json").read_text())
    assert j["config_hash"] == config_hash(cfg())
    assert from_dict(j["config"]) == resolve(cfg())
    y = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert from_dict(y) == resolve(cfg())
    assert rd.checkpoint_dir == tmp_path / "run" / "checkpoints"
    # An existing empty directory is fine.
    (tmp_path / "empty").mkdir()
    RunDir.create(tmp_path / "empty", cfg())


def test_refuses_existing_nonempty_unless_overwrite_or_resume(tmp_path):
    p = tmp_path / "run"
    rd = RunDir.create(p, cfg())
    rd.append_episodes(0, 0, 1.0, 1, 1)
    with pytest.raises(RunDirError, match="exists and is not empty; pass resume=true .* or overwrite=true"):
        RunDir.create(p, cfg())
    # overwrite: the old files are gone.
    RunDir.create(p, cfg(overwrite=True))
    assert not (p / "episodes.csv").exists()
    assert (p / "config.json").exists()
    # resume keeps files.
    rd = RunDir(p, cfg())
    rd.append_episodes(0, 0, 1.0, 1, 1)
    RunDir.create(p, cfg(resume=True))
    assert (p / "episodes.csv").exists()


def test_resume_refuses_other_config_or_missing_run(tmp_path):
    p = tmp_path / "run"
    RunDir.create(p, cfg())
    with pytest.raises(RunDirError, match="another config"):
        check_run_dir(p, cfg(resume=True, seeds=3))
    with pytest.raises(RunDirError, match="holds no run to resume"):
        check_run_dir(tmp_path / "nothing", cfg(resume=True))


def test_overwrite_refuses_a_non_run_directory(tmp_path):
    p = tmp_path / "precious"
    p.mkdir()
    (p / "thesis.tex").write_text("x")
    with pytest.raises(RunDirError, match="does not look like a run directory"):
        RunDir.create(p, cfg(overwrite=True))
    assert (p / "thesis.tex").exists()
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(RunDirError, match="not a directory"):
        RunDir.create(f, cfg())


def test_append_and_read_episodes(tmp_path):
    rd = RunDir.create(tmp_path / "r", cfg())
    write_two_seeds(rd, 3, 2)
    rd.append_episodes(0, 3, -1.5, 7, 37)  # scalars: one row
    lines = (tmp_path / "r" / "episodes.csv").read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS) == "seed,episode,return,length,env_steps_at_end"
    assert len(lines) == 1 + 6
    eps = rd.read_episodes()
    np.testing.assert_array_equal(eps[0]["return"], [0.0, 1.0, 2.0, -1.5])
    np.testing.assert_array_equal(eps[0]["env_steps_at_end"], [10, 20, 30, 37])
    np.testing.assert_array_equal(eps[1]["episode"], [0, 1])
    with pytest.raises(ValueError, match="equal-length"):
        rd.append_episodes([0, 1], [0], [1.0], [1], [1])


def test_truncate_to_drops_rows_past_checkpoint_and_torn_lines(tmp_path):
    rd = RunDir.create(tmp_path / "r", cfg())
    write_two_seeds(rd, 5, 5)
    with open(rd.episodes_csv, "a") as f:
        f.write("1,5,3.0,5")  # torn append (crash mid-write)
    rd.truncate_to({0: 3, 1: 4})
    eps = rd.read_episodes()
    np.testing.assert_array_equal(eps[0]["episode"], [0, 1, 2])
    np.testing.assert_array_equal(eps[1]["episode"], [0, 1, 2, 3])
    # Appending after truncation continues cleanly.
    rd.append_episodes(0, 3, 9.0, 1, 31)
    assert rd.read_episodes()[0]["return"][-1] == 9.0
    rd.truncate_to([1, 0])  # list form: seed index -> count
    eps = rd.read_episodes()
    assert list(eps) == [0] and eps[0]["episode"].tolist() == [0]
    with pytest.raises(RunDirError, match="fewer rows than the checkpoint"):
        rd.truncate_to({0: 5})


def test_truncate_to_zero_and_missing_file(tmp_path):
    rd = RunDir.create(tmp_path / "r", cfg())
    rd.truncate_to({0: 0, 1: 0})  # no file yet: writes the header only
    assert rd.read_episodes() == {}
    assert rd.episodes_csv.read_text() == ",".join(COLUMNS) + "\n"


def test_finalize_summary_table_filter_errors_and_plots(tmp_path, capsys):
    rd = RunDir.create(tmp_path / "r", cfg())
    write_two_seeds(rd)
    s = rd.finalize(filter_errors={"horizon_1": 0.01, "nan": float("nan")})
    on_disk = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(s))
    assert on_disk["per_seed"]["0"]["best"] == 29.0
    assert on_disk["per_seed"]["0"]["last25_mean"] == np.mean(np.arange(5, 30))
    assert on_disk["per_seed"]["1"]["last25_mean"] == np.mean(2.0 * np.arange(15, 40))
    assert on_disk["window"] == 100  # cartpole: authors' window
    assert on_disk["per_seed"]["1"]["best_running_mean"] == np.mean(2.0 * np.arange(40))
    best = metrics.mean_ci([29.0, 78.0])
    assert on_disk["across_seeds"]["best"]["mean"] == pytest.approx(best.mean)
    assert on_disk["across_seeds"]["best"]["half_width"] == pytest.approx(best.half_width)
    assert on_disk["env_steps_per_seed"] == {"0": 300, "1": 200}
    fe = json.loads((tmp_path / "r" / "filter_errors.json").read_text())
    assert fe == {"horizon_1": 0.01, "nan": None}
    for name in ("curves_episodes.png", "curves_steps.png"):
        data = (tmp_path / "r" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    out = capsys.readouterr().out
    assert "last-25 mean" in out and "95 % CI, n=2" in out
    assert not list((tmp_path / "r").glob(".*tmp*"))  # no temporary files left


def test_single_seed_table_says_no_ci(tmp_path):
    rd = RunDir.create(tmp_path / "r", from_dict({"seeds": 1, "env": {"name": "reacher"}}))
    rd.append_episodes([0, 0], [0, 1], [-3.0, -1.0], [50, 50], [50, 100])
    s = rd.finalize(print_table=False)
    assert s["window"] == 25
    assert s["across_seeds"]["best"]["half_width"] is None
    assert "no CI" in format_table(s)


def test_summarize_without_episodes_raises(tmp_path):
    rd = RunDir.create(tmp_path / "r", cfg())
    with pytest.raises(RunDirError, match="no finished episode"):
        rd.summarize()


def test_plot_curves_by_steps_interpolates_with_nan_outside():
    from rpsr_jax.report import plots

    x, c = plots.curves_by_steps(
        {0: np.array([1.0, 3.0]), 1: np.array([5.0, 5.0, 5.0])},
        {0: np.array([10, 20]), 1: np.array([10, 30, 40])},
        smooth=1,
        points=4,
    )
    np.testing.assert_allclose(x, [10, 20, 30, 40])
    np.testing.assert_allclose(c[0, :2], [1.0, 3.0])
    assert np.isnan(c[0, 2:]).all()
    np.testing.assert_allclose(c[1], [5.0, 5.0, 5.0, 5.0])
    xe, ce = plots.curves_by_episode({0: np.array([1.0, 3.0]), 1: np.array([5.0])}, smooth=2)
    np.testing.assert_allclose(xe, [1, 2])
    np.testing.assert_allclose(ce[0], [1.0, 2.0])
    assert np.isnan(ce[1, 1])


def test_default_config_resolves_in_rundir(tmp_path):
    rd = RunDir(tmp_path, ExperimentConfig())
    assert rd.cfg.train.episodes == 600  # budget="cpu" (the default) on CartPole
    assert RunDir(tmp_path, ExperimentConfig(budget="paper")).cfg.train.episodes == 5000
