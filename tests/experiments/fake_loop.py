"""A stand-in for rpsr_jax.train.loop used by the CLI tests that check parsing
and directories only: it writes the run directory the way the trainer does
(RunDir.create, a few episodes, finalize) without training anything."""

import json
import sys
import types

import numpy as np

from rpsr_jax.train.results import RunDir


def train(cfg, run_dir):
    rd = RunDir.create(run_dir, cfg)
    n = cfg.train.episodes
    for s in range(cfg.seeds):
        rd.append_episodes(
            np.full(n, s), np.arange(n), np.arange(n, dtype=float) + s, np.full(n, 10), 10 * np.arange(1, n + 1)
        )
    (rd.path / "fake_train_called.json").write_text(json.dumps({"run_dir": str(run_dir), "seeds": cfg.seeds}))
    return rd.finalize()


def install():
    mod = types.ModuleType("rpsr_jax.train.loop")
    mod.train = train
    sys.modules["rpsr_jax.train.loop"] = mod
