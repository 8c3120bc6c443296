"""experiments.sequence runs a folder's declared runs in order and skips the finished ones."""

import pathlib

import pytest

from experiments import sequence
from experiments.pages import blocks, description
from experiments.pages.description import DescriptionError

# A fast stand-in for a training run: writes the run's summary.json (and fails for the setting "bad").
FAKE = (
    "python -c \"import pathlib, sys; sys.exit(3) if sys.argv[2] == 'bad' else None; "
    "p = pathlib.Path(sys.argv[1]); p.mkdir(parents=True, exist_ok=True); "
    "(p / 'summary.json').write_text('{{}}'); print('ran', sys.argv[2])\" {run} {setting[name]}"
)
TOML = (
    """
[[sequence]]
name = "grid"
command = '''"""
    + FAKE
    + """'''
run = "runs/s{sigma}-{setting[name]}"
log = "logs/s{sigma}-{setting[name]}.log"
grid.sigma = ["0.3", "0"]
grid.setting = [{ name = "a" }, { name = "b" }]
skip = [{ sigma = "0", setting = "a" }]

[[sequence]]
name = "other"
command = '''"""
    + FAKE.replace("{setting[name]}", "{setting}")
    + """'''
run = "runs/other-{setting}"
log = "logs/other-{setting}.log"
grid.setting = ["bad", "c"]
"""
)


@pytest.fixture
def folder(tmp_path):
    f = tmp_path / "demo"
    f.mkdir()
    (f / "results.toml").write_text(TOML)
    return f


def _names(folder, name):
    desc = description.load(folder)
    return [r.name for r in sequence.expand(desc.folder, {s.name: s for s in desc.sequences}[name])]


def test_the_grid_runs_first_axis_outermost_without_the_skipped(folder):
    assert _names(folder, "grid") == ["runs/s0.3-a", "runs/s0.3-b", "runs/s0-b"]


def test_finished_runs_are_skipped_and_the_others_run_once(folder, capsys):
    (folder / "runs" / "s0.3-b").mkdir(parents=True)
    (folder / "runs" / "s0.3-b" / "summary.json").write_text("{}")  # finished before
    assert sequence.main([str(folder), "grid", "--no-time"]) == 0
    out = capsys.readouterr().out
    assert "finished: runs/s0.3-b" in out
    assert sorted(p.name for p in (folder / "logs").iterdir()) == ["s0-b.log", "s0.3-a.log"]
    log = (folder / "logs" / "s0.3-a.log").read_text().splitlines()
    assert log[0].startswith("# started ") and " cores, commit " in log[0]
    assert log[1] == "ran a"
    stamp = (folder / "logs" / "s0.3-a.log").stat().st_mtime_ns
    assert sequence.main([str(folder), "grid", "--no-time"]) == 0  # everything finished: nothing runs
    assert "running" not in capsys.readouterr().out
    assert (folder / "logs" / "s0.3-a.log").stat().st_mtime_ns == stamp


# A stand-in that prints the settings it was given and finishes its run.
ARGS = (
    "python -c \"import pathlib, sys; print('given', *sys.argv[2:]); p = pathlib.Path(sys.argv[1]); "
    "p.mkdir(parents=True, exist_ok=True); (p / 'summary.json').write_text('{{}}')\" {run} seeds=2 overwrite=true"
)
RESUMING = f"""
[[sequence]]
name = "r"
command = '''{ARGS}'''
run = "runs/r-{{x}}"
log = "logs/r-{{x}}.log"
grid.x = ["a", "b", "c"]
"""


def test_a_stopped_run_resumes_from_its_checkpoint_its_log_appended(tmp_path, capsys):
    folder = tmp_path / "demo"
    folder.mkdir()
    (folder / "results.toml").write_text(RESUMING)
    (folder / "runs" / "r-a" / "checkpoints" / "20").mkdir(parents=True)  # stopped after a checkpoint
    (folder / "runs" / "r-b" / "checkpoints" / "10.orbax-checkpoint-tmp-7").mkdir(parents=True)  # none written
    (folder / "runs" / "r-c" / "prepare_checkpoints" / "3").mkdir(parents=True)  # inside its preparation
    (folder / "logs").mkdir()
    (folder / "logs" / "r-a.log").write_text("# started earlier\nthe first invocation\n")
    assert sequence.main([str(folder), "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in out] == ["would resume", "would run", "would resume"]
    (folder / "runs" / "r-c" / "prepare_checkpoints" / "3").rmdir()
    assert sequence.main([str(folder), "--dry-run", "--only", "r-c"]) == 0
    assert capsys.readouterr().out.startswith("would run: runs/r-c")
    assert "seeds=2 resume=true >> " in out[0] and "seeds=2 overwrite=true >> " in out[1]
    assert sequence.main([str(folder), "--no-time"]) == 0
    out = capsys.readouterr().out
    assert "resuming: runs/r-a" in out and "running: runs/r-b" in out and "running: runs/r-c" in out
    log = (folder / "logs" / "r-a.log").read_text().splitlines()
    assert log[:2] == ["# started earlier", "the first invocation"]
    assert log[2].startswith("# started ") and log[3] == "given seeds=2 resume=true"
    assert (folder / "logs" / "r-b.log").read_text().splitlines()[1:] == ["given seeds=2 overwrite=true"]


def test_dry_run_lists_and_runs_nothing(folder, capsys):
    assert sequence.main([str(folder), "--dry-run", "--only", "s0.3-*"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in out] == ["would run", "would run"]
    assert "runs/s0.3-a" in out[0] and "runs/s0.3-b" in out[1]
    assert not (folder / "runs").exists() and not (folder / "logs").exists()


def test_a_failed_run_is_reported_and_the_next_one_runs(folder, capsys):
    assert sequence.main([str(folder), "other", "--no-time"]) == 1
    assert "failed: runs/other-bad: exit status 3" in capsys.readouterr().err
    assert (folder / "runs" / "other-c" / "summary.json").is_file()


def test_an_unknown_sequence_is_refused_by_name(folder, capsys):
    with pytest.raises(SystemExit) as e:
        sequence.main([str(folder), "nightly"])
    assert e.value.code == 2
    assert "nightly" in capsys.readouterr().err


def test_the_committed_noise_grid_matches_its_runs():
    folder = pathlib.Path(__file__).resolve().parents[2] / "results" / "cartpole_noise_cpu"
    names = {pathlib.PurePath(n).name for n in _names(folder, "noise")}
    done = {p.name for p in (folder / "runs").iterdir() if (p / "summary.json").is_file()}
    assert done <= names  # every finished run is one the description declares
    assert not any(n.startswith("noise0-") and n.count("-") == 1 for n in names)  # σ = 0 paper settings skipped


def test_the_runs_not_made_are_listed_under_the_first_reason_that_matches(folder):
    (folder / "runs" / "s0.3-b").mkdir(parents=True)
    (folder / "runs" / "s0.3-b" / "summary.json").write_text("{}")
    reasons = [{"runs": "runs/other-*", "why": "Too slow here"}, {"runs": "runs/*-b", "why": "Never"}]
    text = blocks.not_made(folder, reasons)
    assert text.startswith("Runs not made: 4 of the 5 declared (`python -m experiments.sequence ")
    assert "- Too slow here. 2 runs: `other-bad`, `other-c`.\n" in text
    assert "- Never. 1 run: `s0-b`.\n" in text and "- Not run yet. 1 run: `s0.3-a`.\n" in text
    assert "s0.3-b`" not in text
    for r in ("s0.3-a", "s0-b", "other-bad", "other-c"):
        (folder / "runs" / r).mkdir(parents=True)
        (folder / "runs" / r / "summary.json").write_text("{}")
    assert blocks.not_made(folder, reasons) == "Every one of the 5 declared runs is made.\n"
    with pytest.raises(DescriptionError, match=r"not_made: expected a list of tables \{runs"):
        blocks.not_made(folder, [{"runs": "x"}])
