"""benchmarks/memory.py: its table and its command line (no run is made here)."""

import pytest

from benchmarks import memory


def _run(compile_seconds):
    return {
        "peak_rss_bytes": 9_800_000_000,
        "peak_rss_by_stage": {"start": 400_000_000, "preparation": 9_800_000_000, "training": 1_700_000_000},
        "seconds_by_stage": {},
        "wall_seconds": 56.0,
        "summary_wall_seconds": 55.3,
        "prepare_seconds": 44.0,
        "compile_seconds": compile_seconds,
    }


def test_table_row_of_an_older_checkout_without_a_dry_run():
    case = {"overrides": [], "date": "2026-12-24", "commit": "9da0e97", "train_episodes": None, "run": _run(None)}
    header, rule, row = memory.table({"default@9da0e97": case})
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cells) == len([c for c in header.strip("|").split("|")])
    assert cells[0] == "default@9da0e97"
    assert cells[2:5] == ["-", "-", "-"]  # no memory_analysis: older code has no dry run
    assert cells[5] == "- / 9.80 / 1.70"  # that code announces no compile stage
    assert cells[6] == "9.80"
    assert cells[7] == "55 (44, -)"  # no compile seconds in its summary
    assert cells[9] == "2026-12-24, 9da0e97"


def test_table_row_with_compile_seconds():
    case = {"overrides": ["budget=paper"], "date": "d", "commit": "c", "train_episodes": 1, "run": _run(19.4)}
    row = memory.table({"x": case})[2]
    assert "| 55 (44, 19) |" in row and "| 1 |" in row and "`budget=paper`" in row


def test_checkout_must_be_a_project_checkout(tmp_path, capsys):
    with pytest.raises(SystemExit, match="^2$") as e:
        memory.main(["--cases", "default", "--parts", "run", "--checkout", str(tmp_path), "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    assert "no experiments/run.py there" in capsys.readouterr().err


def test_checkout_measures_the_run_part_only(tmp_path, capsys):
    (tmp_path / "experiments").mkdir()
    (tmp_path / "experiments" / "run.py").write_text("")
    with pytest.raises(SystemExit, match="^2$") as e:
        memory.main(["--cases", "default", "--checkout", str(tmp_path), "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    assert "add --parts run" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_an_older_checkouts_row_comes_just_before_its_case():
    def case(commit):
        return {"overrides": [], "date": "d", "commit": commit, "train_episodes": None, "run": _run(1.0)}

    cases = {"default_kframes": case("new"), "default": case("new"), "default@old": case("old")}
    names = [row.split("|")[1].strip() for row in memory.table(cases)[2:]]
    assert names == ["default@old", "default", "default_kframes"]
