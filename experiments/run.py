"""Train an agent from the command line (Hydra).

    python -m experiments.run                                  # RPSR-DQN, partially observable CartPole
    python -m experiments.run env=reacher seeds=8
    python -m experiments.run train.episodes=100 algo.dqn.lr=3e-4
    python -m experiments.run run_dir=runs/x resume=true       # continue from the last checkpoint
    python -m experiments.run --multirun seeds=1,2             # one run dir per job
    python -m experiments.run train.dry_run=true               # compile, print the memory estimate, stop

Thin by design (STYLE habit 7): the composed Hydra config is converted to
the typed ``ExperimentConfig`` (``from_dict``: unknown keys, wrong types and
bad values are refused here, before any work, with exit status 2), the run
directory is checked, and ``rpsr_jax.train.loop.train`` does the rest. A run whose
estimated peak memory exceeds what the machine has is refused before any work
(``train.memory_check``), also with exit status 2.

Directories: a single run writes only to ``run_dir`` (default
``runs/<env>-<algo>-<timestamp>``); Hydra neither changes the working
directory nor writes ``outputs/`` or ``.hydra/``. ``--multirun`` puts job
``n`` in ``<run_dir or runs/multirun-<timestamp>>/<n>-<env>-<algo>`` and
Hydra's ``multirun.yaml`` beside them.
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from rpsr_jax.train.config import ExperimentConfig, from_dict, resolve
from rpsr_jax.train.results import RunDirError, check_run_dir

EXIT_BAD_CONFIG = 2

# ${rpsr_or:a,b}: a unless it is null, else b (the sweep dir follows run_dir).
if not OmegaConf.has_resolver("rpsr_or"):
    OmegaConf.register_new_resolver("rpsr_or", lambda a, b: b if a is None else a)


def default_run_dir(cfg: ExperimentConfig, now: datetime.datetime | None = None) -> Path:
    """``runs/<env>-<algo>-<YYYYmmdd-HHMMSS>``, suffixed -1, -2, ... if taken."""
    stamp = (now or datetime.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{cfg.env.name}-{cfg.algo.name}-{stamp}"
    path, i = base, 0
    while path.exists() and any(path.iterdir()):
        i += 1
        path = base.with_name(f"{base.name}-{i}")
    return path


def _relative(p: str | Path) -> Path:
    p = Path(p)
    try:
        return p.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        return p


def build_config(container: dict[str, Any], multirun_dir: str | None = None) -> ExperimentConfig:
    """Typed, resolved config with its run directory filled in.

    Args:
      container: the composed config as a plain dict.
      multirun_dir: this job's directory under --multirun (else None).

    Raises:
      ValueError: bad config (from ``from_dict`` / ``resolve``).
      RunDirError: the run directory cannot be used as asked.
    """
    cfg = resolve(from_dict(container))
    if multirun_dir is not None:
        run_dir = _relative(multirun_dir)
    elif cfg.run_dir is not None:
        run_dir = Path(cfg.run_dir)
    else:
        run_dir = default_run_dir(cfg)
    cfg = dataclasses.replace(cfg, run_dir=str(run_dir))
    check_run_dir(run_dir, cfg)
    return cfg


def _fail(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr, flush=True)
    sys.exit(EXIT_BAD_CONFIG)


@hydra.main(version_base="1.3", config_path="configs", config_name="config")
def main(dcfg: DictConfig) -> dict:
    # Hydra's own logging config leaves the root logger at INFO, which lets
    # orbax/absl print pages per checkpoint; keep library logs to warnings.
    logging.getLogger().setLevel(logging.WARNING)
    container = OmegaConf.to_container(dcfg, resolve=True)
    hc = HydraConfig.get()
    multirun_dir = hc.runtime.output_dir if hc.mode == RunMode.MULTIRUN else None
    from rpsr_jax.train import distributed

    try:
        multi = distributed.initialize()  # several processes: from JAX_COORDINATOR_ADDRESS etc., SLURM, MPI
    except ValueError as e:
        _fail(str(e))
    if multi and container.get("run_dir") is None:
        _fail("a multi-process job needs run_dir= set to a directory every process can reach")
    try:
        cfg = build_config(container, multirun_dir)
    except (ValueError, RunDirError) as e:
        _fail(str(e))
    if multi:  # every process checks the run directory before process 0 writes to it
        distributed.barrier("rpsr_config_checked")
    from rpsr_jax.train.loop import train  # heavy imports only after validation
    from rpsr_jax.train.memory import InsufficientMemory

    if not cfg.train.dry_run:
        print(f"run directory: {cfg.run_dir}", flush=True)
    try:
        return train(cfg, Path(cfg.run_dir))
    except InsufficientMemory as e:
        _fail(str(e))


if __name__ == "__main__":
    main()
