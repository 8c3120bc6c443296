"""The memory preflight: the compiled preparation's buffers, the estimate and its message."""

import pytest

from rpsr_jax.train import loop, memory
from rpsr_jax.train.config import from_dict, resolve

GiB = 2**30


def test_default_preparation_temporaries_are_bounded():
    """The default run's compiled preparation holds at most 0.5 GB of temporaries per device
    (XLA's memory_analysis: deterministic). Materialising the bandwidth's 10^8 pairwise
    distances and the windows' random features, as the fit once did, takes 3.9 GB. The training
    chunk reuses the state's buffers for the new state."""
    out = loop.dry_run(resolve(from_dict({})))
    prep = out["memory"]["prepare"]
    assert 0 < prep["temp"] < 0.5e9, prep
    assert out["memory"]["chunk"]["temp"] < 0.1e9
    assert out["memory"]["state"] > 0  # the replay buffers
    # the training chunk writes the new state into the donated state's buffers, every one of them
    chunk = out["memory"]["chunk"]
    assert chunk["alias"] == chunk["argument"] > 0, chunk
    assert out["memory_estimate_bytes"] >= out["memory"]["rss_compiled"]
    assert out["compile_seconds"] > 0


SMALL_PSR = {"explore_episodes": 60, "explore_max_len": 60, "refine": False, "num_rff": 400}


# opt-in for test time; test_default_preparation_temporaries_are_bounded stays in the default suite.
@pytest.mark.slow
def test_block_rows_sets_the_fits_temporaries():
    """Fewer rows a block, less memory: the fit's temporaries follow algo.psr.block_rows."""
    temps = {}
    for rows in (64, 4096):
        cfg = resolve(from_dict({"algo": {"psr": {**SMALL_PSR, "block_rows": rows}}, "seeds": 1}))
        temps[rows] = loop.dry_run(cfg)["memory"]["prepare"]["temp"]
    assert temps[64] < temps[4096] / 2, temps


def test_refused_run_writes_nothing(tmp_path, monkeypatch):
    """The preflight runs before the run directory is made: a refused run leaves no trace."""
    monkeypatch.setattr(memory, "available_bytes", lambda: 2**20)
    # A baseline compiles quickest; the preflight's order is the loop's, whatever the algorithm.
    cfg = resolve(from_dict({"algo": {"name": "dqn_kframes"}, "seeds": 1}))
    with pytest.raises(memory.InsufficientMemory, match="needs about"):
        loop.train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def _estimate(**kw):
    base = dict(
        rss_compiled=1 * GiB,
        rss_peak_compiling=int(1.5 * GiB),
        prepare=memory.ProgramMemory(temp=2 * GiB, argument=0, output=0, code=0),
        prepare_devices=2,
        chunk=memory.ProgramMemory(temp=GiB // 10, argument=0, output=0, code=0),
        state=GiB // 2,
        train_devices=2,
    )
    return memory.Estimate(**{**base, **kw})


def test_estimate_counts_every_host_device():
    est = _estimate()
    assert est.prepare_peak == 5 * GiB
    assert est.train_peak == GiB + 2 * (GiB // 10) + GiB // 2
    assert est.peak == 5 * GiB
    assert _estimate(prepare_devices=0, train_devices=0).peak == int(1.5 * GiB)  # an accelerator's buffers
    assert _estimate(prepare=None).peak == est.train_peak  # a resumed run does not prepare
    # outputs written into the donated state's buffers are not new memory; the rest (metrics) is
    chunk = memory.ProgramMemory(temp=GiB // 10, argument=GiB // 4, output=GiB // 4 + 1000, code=0, alias=GiB // 4)
    assert _estimate(chunk=chunk).train_peak == GiB + 2 * (GiB // 10 + 1000) + GiB // 2


def test_check_names_the_need_the_supply_and_the_remedies():
    cfg = resolve(from_dict({"seeds": 4}))
    memory.check(_estimate(), 6 * GiB, cfg)  # fits: nothing raised
    memory.check(_estimate(), None, cfg)  # unknown: nothing raised
    with pytest.raises(memory.InsufficientMemory, match="needs about 5.4 GB") as e:
        memory.check(_estimate(), 3 * GiB, cfg)
    msg = str(e.value)
    assert "needs about 5.4 GB" in msg and "3.2 GB is available" in msg
    for remedy in ("algo.psr.block_rows=256", "train.cpu_devices=1", "seeds=4", "train.memory_check=false"):
        assert remedy in msg, remedy


def test_host_memory_readings():
    assert memory.resident_bytes() > 10 * 2**20
    assert memory.peak_resident_bytes() >= memory.resident_bytes() * 0.5
    avail = memory.available_bytes()
    assert avail is None or avail > memory.resident_bytes()
    memory.release_freed_memory()  # no error where malloc_trim exists or not
