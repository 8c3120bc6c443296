"""benchmarks/missing_obs.py end to end at a tiny size: its JSON, its table and RESULTS.md's section."""

import functools
import json

import pytest

from benchmarks import _results, missing_obs


# three fits and two refinements compiled (about 70 s on 2 cores): opt-in (-m slow) for test time; the default
# suite tests the methods it compares in tests/psr/test_missing_obs.py and tests/agents/test_missing_obs_agent.py.
@pytest.mark.slow
def test_missing_obs_benchmark_writes_json_table_and_section(tmp_path, monkeypatch, capsys):
    md = tmp_path / "RESULTS.md"
    monkeypatch.setattr(missing_obs, "write_section", functools.partial(_results.write_section, md_path=str(md)))
    out = tmp_path / "missing.json"
    args = ["--seeds", "1", "--episodes", "16", "--test-episodes", "6", "--steps", "30", "--p", "4", "--num-rff", "40"]
    missing_obs.main([*args, "--out", str(out), "--record"])
    res = json.load(open(out))
    seed = res["seeds"][0]
    for method in missing_obs.METHODS:
        assert set(seed[method]) == {"r2", "r2_absent", "one_step"}, method
        assert seed[method]["one_step"] > 0
    assert 0.3 < seed["present_fraction"] < 0.7
    text = md.read_text()
    assert missing_obs.SECTION in text and "| present= |" in text and "| flag |" in text
    assert "| present= |" in capsys.readouterr().out
