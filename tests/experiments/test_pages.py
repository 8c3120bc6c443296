"""experiments.pages: a results folder's description is checked, and its pages are generated from it."""

import json
import pathlib
import tomllib
import types

import pytest

from experiments.pages import __main__ as pages_cli
from experiments.pages import blocks, description
from experiments.pages.description import DescriptionError
from experiments.pages.noise import log_lines

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _folder(tmp_path: pathlib.Path, toml: str) -> pathlib.Path:
    folder = tmp_path / "results" / "demo"
    (folder / "runs" / "a").mkdir(parents=True)
    (folder / "runs" / "a" / "summary.json").write_text(json.dumps({"across_seeds": {"best": {"mean": 1.23456}}}))
    (folder / "runs" / "a" / "copy.csv").write_text("1,2\n")
    (folder / "runs" / "a" / "same.csv").write_text("1,2\n")
    (folder / "part.md").write_text("\n| table |\n\n")
    (folder / "results.toml").write_text(toml)
    return folder


BLOCKS = """
runs = ["runs/a"]

[page]
layout = "blocks"
blocks = [
    { text = "# Demo\\n\\n" },
    { template = "best {s[across_seeds][best][mean]:.3g}; ", values = { s = "runs/a/summary.json" } },
    { same = [["runs/a/copy.csv", "runs/a/same.csv"]], yes = "identical", no = "NOT identical" },
    { text = "\\n\\n" },
    { include = "part.md" },
    { text = "\\n" },
]
"""


def test_every_committed_description_parses():
    found = description.folders()
    assert len(found) >= 8
    for folder in found:
        desc = description.load(folder)
        assert desc.runs or desc.tables is not None or desc.page is not None, folder


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ('runs = ["runs/a", "runs/missing"]\n', "runs/missing"),
        ("colour = 1\n", "colour"),
        ('[page]\nlayout = "blocks"\nblocks = []\nfont = "x"\n', "font"),
        ('[page]\nlayout = "poster"\n', "poster"),
        ('[page]\nlayout = "task"\ntask = "cartpole"\n', "title"),
        (
            '[page]\nlayout = "task"\ntask = "cartpole"\ntitle = "T"\ndate = "d"\nbudget = "b"\nhorizon = "10"\n',
            "horizon",
        ),
        ('[tables]\nruns = ["runs/gone"]\n', "runs/gone"),
        ('[[sequence]]\nname = "s"\ncommand = "true"\nrun = "r"\nlog = "l"\nretries = 2\n', "retries"),
        ('[[sequence]]\nname = "s"\ncommand = "true"\nrun = "r"\nlog = "l"\nskip = [{ colour = "x" }]\n', "skip"),
    ],
)
def test_a_description_that_cannot_be_used_is_refused_naming_the_key(tmp_path, change, named):
    folder = _folder(tmp_path, change)
    with pytest.raises(DescriptionError, match=named) as e:
        description.load(folder)
    assert "results.toml" in str(e.value)


def test_a_missing_description_is_refused(tmp_path):
    with pytest.raises(DescriptionError, match="no results.toml"):
        description.load(tmp_path)


def test_blocks_page_is_written_then_current_and_check_finds_a_stale_one(tmp_path, capsys):
    folder = _folder(tmp_path, BLOCKS)
    assert pages_cli.main([str(folder), "--check"]) == 1  # no README yet
    assert not (folder / "README.md").exists()
    assert pages_cli.main([str(folder)]) == 0
    assert (folder / "README.md").read_text() == "# Demo\n\nbest 1.23; identical\n\n| table |\n"
    assert pages_cli.main([str(folder), "--check"]) == 0
    (folder / "runs" / "a" / "same.csv").write_text("1,3\n")  # the identity no longer holds
    assert pages_cli.main([str(folder), "--check"]) == 1
    assert "NOT identical" in capsys.readouterr().err
    assert "identical" in (folder / "README.md").read_text()  # --check wrote nothing


def test_a_block_with_an_unknown_key_is_refused(tmp_path, capsys):
    folder = _folder(tmp_path, BLOCKS.replace('{ include = "part.md" }', '{ include = "part.md", strip = false }'))
    assert pages_cli.main([str(folder)]) == 2
    assert "strip" in capsys.readouterr().err


def test_a_template_field_not_in_its_values_is_named(tmp_path, capsys):
    folder = _folder(tmp_path, BLOCKS.replace("{s[across_seeds][best][mean]:.3g}", "{s[across_seeds][worst]}"))
    assert pages_cli.main([str(folder)]) == 2
    assert "worst" in capsys.readouterr().err


def test_the_timings_latest_row_skips_reverted_runs():
    folder = ROOT / "results" / "cartpole_cpu_2026-12-18_rpsr"
    rows = tomllib.loads((folder / "results.toml").read_text())["page"]["rows"]
    row, summary = blocks.latest_timing(folder)
    assert row == [r for r in rows if not r.get("reverted", False)][-1]
    assert summary["wall_seconds"] > 0


def test_a_log_of_a_resumed_run_says_the_run_is_whole_and_the_wall_its_last_invocations(tmp_path):
    (tmp_path / "logs").mkdir()
    (tmp_path / "runs" / "r").mkdir(parents=True)
    (tmp_path / "runs" / "r" / "summary.json").write_text("{}")
    first = "# started t0 on cpu, 2 cores, commit a\nrun directory: runs/r\n"
    again = "# started t1 on cpu, 2 cores, commit b\nrun directory: runs/r\nresumed runs/r at chunk 110\n"
    wall = "\tElapsed (wall clock) time (h:mm:ss or m:ss): {}\n"
    (tmp_path / "logs" / "r.log").write_text(first + again + wall.format("40:00.00"))
    rows = log_lines(types.SimpleNamespace(folder=tmp_path, page={}))
    assert rows[2] == "| `r` | t0 on cpu, 2 cores, commit a | 40:00.00 | — |"
    assert "holds 2 invocations of the same command, the later resuming the run from its last checkpoint" in rows[-1]
    assert "(the earlier: no GNU time record)" in rows[-1] and "overwrite=true" not in rows[-1]
    (tmp_path / "logs" / "r.log").write_text(first + wall.format("1:00.00") + first + wall.format("40:00.00"))
    assert "with `overwrite=true` each replaced" in log_lines(types.SimpleNamespace(folder=tmp_path, page={}))[-1]
