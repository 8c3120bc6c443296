"""benchmarks/drqn_update.py: its flops from the shapes, its section, and (slow) a measurement."""

import json

import pytest

from benchmarks import drqn_update


def test_flops_are_the_unrolls_and_passes_from_the_shapes():
    # DRQN: 5 unrolls of T = 8 LSTM steps, each 2 B ((d + H) 4H + H A); DQN: 4 passes of 2 B (d H + H A).
    assert drqn_update.flops("drqn", batch=64, d=3, hidden=40, actions=2) == 35_635_200
    assert drqn_update.flops("dqn_kframes", batch=64, d=12, hidden=40, actions=2) == 286_720
    assert drqn_update.flops("drqn", batch=1, d=1, hidden=1, actions=1, seq_len=2) == 5 * 2 * 2 * (2 * 4 + 1)


def _result():
    rows = [
        {"algo": "dqn_kframes", "part": "learn", "us_per_update": [50.0, 60.0], "median_us": 55.0},
        {"algo": "drqn", "part": "learn", "us_per_update": [1100.0, 1200.0], "median_us": 1150.0},
        {"algo": "drqn", "part": "sample", "us_per_update": [90.0, 100.0], "median_us": 95.0},
    ]
    for r in rows:
        r["of_dqn_kframes_learn"] = r["median_us"] / 55.0
    rows[0].update(flops=286_720, gflops=286_720 / 55.0 / 1e3)
    rows[1].update(flops=35_635_200, gflops=35_635_200 / 1150.0 / 1e3)
    meta = {"command": "python -m benchmarks.drqn_update", "machine": "m", "jax": "0.10.2", "commit": "c", "date": "d"}
    return {"rows": rows, "seeds": 2, "updates": 200, "rounds": 2, "meta": meta}


def test_record_writes_the_section_with_each_round_and_the_ratio(tmp_path):
    src, md = tmp_path / "r.json", tmp_path / "RESULTS.md"
    src.write_text(json.dumps(_result()))
    md.write_text("# Benchmark results\n\n## Other\n\nkept\n")
    drqn_update.record(str(src), str(md))
    text = md.read_text()
    assert "## Other\n\nkept" in text and drqn_update.SECTION in text
    assert "| drqn | learn | 1100.0, 1200.0 | 1150.0 | 20.9 | 35,635,200 | 31.0 |" in text
    assert "| drqn | sample | 90.0, 100.0 | 95.0 | 1.7 |  |  |" in text
    assert "Command: `python -m benchmarks.drqn_update`" in text


@pytest.mark.slow
def test_a_measurement_gives_every_row(tmp_path, capsys):
    out = tmp_path / "r.json"
    drqn_update.main(["--updates", "2", "--rounds", "1", "--out", str(out)])
    res = json.loads(out.read_text())
    parts = [(r["algo"], r["part"]) for r in res["rows"]]
    assert parts[:2] == [("dqn_kframes", "learn"), ("dqn_kframes", "sample")] and len(parts) == 7
    assert all(r["median_us"] > 0 for r in res["rows"]) and res["rows"][0]["of_dqn_kframes_learn"] == 1.0
    assert "| drqn | sample + LSTM products |" in capsys.readouterr().out
