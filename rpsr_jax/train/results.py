"""The run directory: config, per-episode CSV, summary, filter errors, curves.

Layout of ``run_dir``::

    config.yaml, config.json   the resolved ExperimentConfig (+ its hash)
    episodes.csv               seed,episode,return,length,env_steps_at_end
    checkpoints/               orbax steps (rpsr_jax.train.checkpoint)
    summary.json               docs/method.md#metrics metrics per seed and across seeds
    filter_errors.json         the PSR filter's prediction errors
    curves_episodes.png, curves_steps.png

Every file except the appended CSV is written atomically (temporary file,
fsync, ``os.replace``). CSV rows are appended, flushed and fsynced per call;
on resume, :meth:`RunDir.truncate_to` drops rows past the checkpoint's episode
counts (and any torn last line) so no episode is counted twice.

Trainer usage::

    rd = RunDir.create(run_dir, cfg)        # honours cfg.resume / cfg.overwrite
    ckpt = Checkpointer(rd.checkpoint_dir, rd.config_hash)
    if cfg.resume: ...restore...; rd.truncate_to(extra["episodes_per_seed"])
    rd.append_episodes(seed=..., episode=..., ret=..., length=..., env_steps=...)
    summary = rd.finalize(filter_errors={...})
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rpsr_jax.report import metrics
from rpsr_jax.report.metrics import jsonable
from rpsr_jax.train.config import ExperimentConfig, config_hash, resolve, to_dict

COLUMNS = ("seed", "episode", "return", "length", "env_steps_at_end")
CONFIG_JSON = "config.json"
CONFIG_YAML = "config.yaml"
EPISODES_CSV = "episodes.csv"
SUMMARY_JSON = "summary.json"
FILTER_ERRORS_JSON = "filter_errors.json"
CHECKPOINTS = "checkpoints"
PREPARE_CHECKPOINTS = "prepare_checkpoints"  # a preparation in parts (train.prepare_checkpoint_every)


class RunDirError(RuntimeError):
    """The run directory cannot be used as asked (exists, wrong config, ...)."""


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` to ``path`` via a temporary file, fsync and os.replace."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _json(obj: Any) -> str:
    return json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"


def check_run_dir(path: str | os.PathLike, cfg: ExperimentConfig) -> None:
    """Raises RunDirError if ``RunDir.create(path, cfg)`` would refuse; writes nothing.

    Rules: a missing or empty directory is always fine. A non-empty one needs
    ``resume`` (it must then hold a run of the same config hash) or
    ``overwrite`` (it must then look like a run directory, i.e. hold
    config.json, so a mistyped path never deletes unrelated files).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunDirError(f"run_dir {path} exists and is not a directory")
    empty = not path.exists() or not any(path.iterdir())
    if cfg.resume:
        if empty or not (path / CONFIG_JSON).is_file():
            raise RunDirError(f"resume=true but {path} holds no run to resume (no {CONFIG_JSON})")
        try:
            saved = json.loads((path / CONFIG_JSON).read_text())["config_hash"]
        except (OSError, ValueError, KeyError) as e:
            raise RunDirError(f"cannot read {path / CONFIG_JSON}: {e}") from None
        if saved != config_hash(cfg):
            raise RunDirError(
                f"resume=true but {path} holds a run of another config (hash {saved}, this "
                f"config {config_hash(cfg)}); diff {path / CONFIG_YAML} against your overrides"
            )
        return
    if empty:
        return
    if not cfg.overwrite:
        raise RunDirError(
            f"run directory {path} exists and is not empty; pass resume=true to continue "
            "that run or overwrite=true to replace it"
        )
    if not (path / CONFIG_JSON).is_file():
        raise RunDirError(
            f"overwrite=true but {path} does not look like a run directory (no {CONFIG_JSON}); refusing to delete it"
        )


class RunDir:
    """One run's output directory. Build it with :meth:`create`."""

    def __init__(self, path: str | os.PathLike, cfg: ExperimentConfig):
        self.path = Path(path)
        self.cfg = resolve(cfg)
        self.config_hash = config_hash(self.cfg)

    # -- creation -----------------------------------------------------------

    @classmethod
    def create(cls, path: str | os.PathLike, cfg: ExperimentConfig) -> "RunDir":
        """Creates (or reopens, with ``cfg.resume``) the run directory.

        A fresh or overwritten directory gets the resolved config written;
        a resumed one keeps its files.

        Raises:
          RunDirError: see :func:`check_run_dir`.
        """
        check_run_dir(path, cfg)
        rd = cls(path, cfg)
        if cfg.resume:
            return rd
        if rd.path.exists() and any(rd.path.iterdir()):  # overwrite, checked above
            shutil.rmtree(rd.path)
        rd.path.mkdir(parents=True, exist_ok=True)
        rd.write_config()
        return rd

    @property
    def checkpoint_dir(self) -> Path:
        return self.path / CHECKPOINTS

    @property
    def prepare_checkpoint_dir(self) -> Path:
        return self.path / PREPARE_CHECKPOINTS

    @property
    def episodes_csv(self) -> Path:
        return self.path / EPISODES_CSV

    def write_config(self) -> None:
        """Writes the resolved config as config.yaml and config.json."""
        d = to_dict(self.cfg)
        atomic_write_text(self.path / CONFIG_JSON, _json({"config_hash": self.config_hash, "config": d}))
        text = f"# config_hash: {self.config_hash}\n" + yaml.safe_dump(d, sort_keys=False)
        atomic_write_text(self.path / CONFIG_YAML, text)

    # -- episodes.csv -------------------------------------------------------

    def append_episodes(
        self,
        seed: Sequence[int] | np.ndarray | int,
        episode: Sequence[int] | np.ndarray | int,
        ret: Sequence[float] | np.ndarray | float,
        length: Sequence[int] | np.ndarray | int,
        env_steps: Sequence[int] | np.ndarray | int,
    ) -> int:
        """Appends finished episodes as rows, then flushes and fsyncs.

        All arguments are [R] (or scalars for one row), one entry per finished
        episode: the seed index, the episode index within that seed (0-based),
        its return, its length and the seed's cumulative env steps at its end.

        Returns:
          The number of rows written.
        """
        cols = [np.atleast_1d(np.asarray(c)) for c in (seed, episode, ret, length, env_steps)]
        n = cols[0].shape[0]
        if any(c.ndim != 1 or c.shape[0] != n for c in cols):
            raise ValueError(f"append_episodes needs equal-length 1-D columns, got {[c.shape for c in cols]}")
        if n == 0:
            return 0
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        for s, e, r, ln, st in zip(*cols):
            w.writerow([int(s), int(e), repr(float(r)), int(ln), int(st)])
        new = not self.episodes_csv.exists() or self.episodes_csv.stat().st_size == 0
        with open(self.episodes_csv, "a", encoding="utf-8", newline="") as f:
            if new:
                f.write(",".join(COLUMNS) + "\n")
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())
        return n

    def _read_rows(self) -> list[tuple[int, int, float, int, int]]:
        if not self.episodes_csv.exists():
            return []
        rows = []
        with open(self.episodes_csv, encoding="utf-8", newline="") as f:
            text = f.read()
        lines = text.split("\n")
        # A line without its newline is a torn append: ignore it.
        complete = lines[:-1]
        for i, line in enumerate(complete):
            if i == 0 and line.startswith("seed,"):
                continue
            parts = line.split(",")
            try:
                s, e, r, ln, st = parts
                rows.append((int(s), int(e), float(r), int(ln), int(st)))
            except ValueError:
                continue  # torn or garbled line from a crash
        return rows

    def read_episodes(self) -> dict[int, dict[str, np.ndarray]]:
        """seed -> {"episode", "return", "length", "env_steps_at_end"} arrays, in file order."""
        per: dict[int, list[tuple]] = {}
        for row in self._read_rows():
            per.setdefault(row[0], []).append(row)
        out = {}
        for s in sorted(per):
            a = per[s]
            out[s] = {
                "episode": np.array([r[1] for r in a], np.int64),
                "return": np.array([r[2] for r in a], np.float64),
                "length": np.array([r[3] for r in a], np.int64),
                "env_steps_at_end": np.array([r[4] for r in a], np.int64),
            }
        return out

    def truncate_to(self, counts_per_seed: Mapping[int, int] | Sequence[int]) -> None:
        """Keeps only the first ``counts_per_seed[s]`` rows of each seed.

        Call on resume with the episode counts stored in the checkpoint:
        rows written after that checkpoint (and torn lines) are dropped, so
        the resumed run does not duplicate them. Seeds absent from the counts
        keep no rows. Rewrites the file atomically.

        Raises:
          RunDirError: if the file has fewer rows of a seed than the
            checkpoint counts (rows were lost: the CSV and checkpoint disagree).
        """
        counts = dict(counts_per_seed) if isinstance(counts_per_seed, Mapping) else dict(enumerate(counts_per_seed))
        counts = {int(k): int(v) for k, v in counts.items()}
        kept: list[tuple] = []
        seen: dict[int, int] = {}
        for row in self._read_rows():
            s = row[0]
            if seen.get(s, 0) < counts.get(s, 0):
                kept.append(row)
                seen[s] = seen.get(s, 0) + 1
        short = {s: (seen.get(s, 0), c) for s, c in counts.items() if seen.get(s, 0) < c}
        if short:
            raise RunDirError(
                f"{self.episodes_csv} has fewer rows than the checkpoint counts (seed: (rows, checkpoint)) {short}"
            )
        lines = [",".join(COLUMNS)] + [f"{s},{e},{r!r},{ln},{st}" for s, e, r, ln, st in kept]
        atomic_write_text(self.episodes_csv, "\n".join(lines) + "\n")

    # -- outputs ------------------------------------------------------------

    def write_json(self, name: str, obj: Any) -> Path:
        """Writes ``obj`` as JSON (NaN -> null) to ``name`` atomically."""
        p = self.path / name
        atomic_write_text(p, _json(obj))
        return p

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        return self.write_json(SUMMARY_JSON, summary)

    def write_filter_errors(self, errors: Mapping[str, Any]) -> Path:
        """Writes the filter's prediction errors (any JSON-able dict)."""
        return self.write_json(FILTER_ERRORS_JSON, errors)

    def summarize(self) -> dict:
        """docs/method.md#metrics metrics from episodes.csv (see ``metrics.summarize``)."""
        eps = self.read_episodes()
        if not eps:
            raise RunDirError(f"{self.episodes_csv} holds no finished episode")
        window = metrics.authors_window(self.cfg.env.name)
        s = metrics.summarize({k: v["return"] for k, v in eps.items()}, window)
        s["env"] = self.cfg.env.name
        if self.cfg.env.task:  # a POPGym task
            s["task"] = self.cfg.env.task
        if self.cfg.env.flicker:
            s["flicker"] = self.cfg.env.flicker
        s["algo"] = self.cfg.algo.name
        s["config_hash"] = self.config_hash
        s["env_steps_per_seed"] = {k: int(v["env_steps_at_end"][-1]) for k, v in eps.items()}
        return s

    def plot(self) -> list[Path]:
        """Writes curves_episodes.png and curves_steps.png."""
        from rpsr_jax.report import plots  # matplotlib only when plotting

        eps = self.read_episodes()
        return plots.plot_learning_curves(
            {k: v["return"] for k, v in eps.items()},
            {k: v["env_steps_at_end"] for k, v in eps.items()},
            self.path,
            title=f"{self.cfg.env.name} / {self.cfg.algo.name}",
        )

    def finalize(
        self,
        filter_errors: Mapping[str, Any] | None = None,
        extra: Mapping[str, Any] | None = None,
        print_table: bool = True,
    ) -> dict:
        """Summary, filter errors, curves and the printed table, in one call.

        Args:
          filter_errors: written to filter_errors.json when given.
          extra: merged into summary.json (e.g. wall time, steps per second).
          print_table: print :func:`format_table` to stdout.

        Returns:
          The summary dict written to summary.json.
        """
        s = self.summarize()
        if extra:
            s.update(jsonable(dict(extra)))
        self.write_summary(s)
        if filter_errors is not None:
            self.write_filter_errors(filter_errors)
        self.plot()
        if print_table:
            print(format_table(s), flush=True)
        return jsonable(s)


def _fmt(x: Any) -> str:
    return "nan" if x is None else f"{x:.4g}"


def format_table(summary: Mapping[str, Any]) -> str:
    """A plain-text table: per seed best / last-25 / best running mean; across seeds mean ± CI."""
    w = summary.get("window", "?")
    head = f"{'seed':>6} {'episodes':>9} {'best':>10} {'last25':>10} {f'best_rm{w}':>10}"
    lines = [head, "-" * len(head)]
    for seed, m in sorted(summary["per_seed"].items(), key=lambda kv: int(kv[0])):
        lines.append(
            f"{seed!s:>6} {m['episodes']:>9d} {_fmt(m['best']):>10} "
            f"{_fmt(m['last25_mean']):>10} {_fmt(m['best_running_mean']):>10}"
        )
    lines.append("-" * len(head))
    pct = int(round(100 * summary.get("confidence", 0.95)))
    for name, label in (
        ("best", "best"),
        ("last25_mean", "last-25 mean"),
        ("best_running_mean", f"best running mean ({w})"),
    ):
        a = summary["across_seeds"][name]
        hw = a["half_width"]
        ci = f"± {_fmt(hw)} ({pct} % CI, n={a['n']})" if hw is not None else f"(n={a['n']}: no CI)"
        lines.append(f"{label:>26}: {_fmt(a['mean'])} {ci}")
    return "\n".join(lines)


__all__ = [
    "COLUMNS",
    "RunDir",
    "RunDirError",
    "atomic_write_text",
    "check_run_dir",
    "format_table",
]
