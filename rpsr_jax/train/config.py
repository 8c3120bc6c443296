"""Typed, frozen experiment configuration (SPEC sections 6 and 7).

Every config is a frozen dataclass validated once in ``__post_init__``; a bad
value raises ``ValueError`` naming the dotted field, the value and what is
allowed (STYLE habit 9). Fields left ``None`` mean "the task's default" and
are filled by :func:`resolve` from the single table :data:`TASK_DEFAULTS`
(SPEC section 6 table).

Typical use::

    cfg = resolve(from_dict({"env": {"name": "reacher"}, "seeds": 8}))
    h = config_hash(cfg)        # refuses checkpoints of another config
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
from collections.abc import Mapping
from typing import Any

try:  # The env package owns the list of task names once it exists.
    from rpsr_jax.envs import ENV_NAMES as _ENV_NAMES  # type: ignore[attr-defined]

    ENV_NAMES: tuple[str, ...] = tuple(_ENV_NAMES)
except ImportError:  # pragma: no cover - depends on the env package's progress
    ENV_NAMES = ("cartpole", "swimmer", "reacher")

# Algorithms the CLI may name; each baseline adds its name here.
ALGO_NAMES: tuple[str, ...] = ("rpsr_dqn", "dqn_1frame", "dqn_kframes", "dqn_full", "drqn", "rpsp")

OBS_MASKS = ("paper", "full")
ACTION_SETS = ("paper", "authors")

# The one table of task defaults: dotted field -> value, per task. Every
# ``None`` field of a config is filled from here by ``resolve``.
TASK_DEFAULTS: Mapping[str, Mapping[str, Any]] = types.MappingProxyType(
    {
        "cartpole": types.MappingProxyType(
            {
                "env.max_steps": 200,
                "algo.psr.p": 20,
                "algo.psr.kw": 90.0,
                # SPEC sec. 2: random CartPole episodes last ~24.5 steps, so
                # 1000 episodes (~7,500 windows) rather than the authors' 100.
                "algo.psr.explore_episodes": 1000,
                "algo.psr.explore_max_len": 200,
                "algo.dqn.hidden": (40,),
                "algo.dqn.lr": 1e-3,
                "algo.dqn.eps_min": 0.1,
                "algo.dqn.batch_size": 64,
                "train.episodes": 5000,
                "algo.psr.refine_epochs": 100,
                "algo.dqn.eps_decay_updates": 100_000,
            }
        ),
        "swimmer": types.MappingProxyType(
            {
                "env.max_steps": 1000,
                "algo.psr.p": 10,
                "algo.psr.kw": 95.0,
                "algo.psr.explore_episodes": 50,
                "algo.psr.explore_max_len": 500,
                "algo.dqn.hidden": (50,),
                "algo.dqn.lr": 1e-4,
                "algo.dqn.eps_min": 0.1,
                "algo.dqn.batch_size": 32,
                "train.episodes": 1000,
                "algo.psr.refine_epochs": 100,
                "algo.dqn.eps_decay_updates": 100_000,
            }
        ),
        "reacher": types.MappingProxyType(
            {
                "env.max_steps": 50,
                "algo.psr.p": 10,
                "algo.psr.kw": 95.0,
                "algo.psr.explore_episodes": 50,
                "algo.psr.explore_max_len": 500,
                "algo.dqn.hidden": (50, 32),
                "algo.dqn.lr": 1e-4,
                "algo.dqn.eps_min": 0.0,
                "algo.dqn.batch_size": 8,
                "train.episodes": 8000,
                "algo.psr.refine_epochs": 100,
                "algo.dqn.eps_decay_updates": 100_000,
            }
        ),
    }
)

BUDGETS = ("cpu", "paper")
PREPARE_ON = ("default", "cpu")

# budget="cpu" (the CLI's no-argument run): smaller budgets for the tasks a
# 2-core CPU can train in a few minutes; a task absent here keeps the paper's
# budget. Applied before TASK_DEFAULTS, to fields left None only.
BUDGET_DEFAULTS: Mapping[str, Mapping[str, Mapping[str, Any]]] = types.MappingProxyType(
    {
        "cpu": types.MappingProxyType(
            {
                "cartpole": types.MappingProxyType(
                    {
                        "algo.psr.explore_episodes": 300,
                        "algo.psr.explore_max_len": 100,
                        "algo.psr.refine_epochs": 10,
                        "algo.dqn.eps_decay_updates": 20_000,
                        "train.episodes": 600,
                    }
                ),
            }
        ),
        "paper": types.MappingProxyType({}),
    }
)

# Fields that do not change what a run computes: excluded from config_hash so
# a run can be resumed from another directory, with progress bars off, or on
# other devices (train.devices, train.cpu_devices, train.prepare_on: where the work runs).
_HASH_EXCLUDED = ("run_dir", "resume", "overwrite", "train.progress", "train.devices", "train.cpu_devices",
                  "train.dry_run", "train.memory_check",
                  "train.prepare_on")


# --------------------------------------------------------------------------
# Validation helpers. Each returns the (possibly normalised) value.


def _fail(path: str, value: Any, allowed: str) -> None:
    raise ValueError(f"{path} must be {allowed}, got {value!r}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _int(path: str, v: Any, lo: int | None = None, optional: bool = False) -> int | None:
    allowed = "an int" + (f" >= {lo}" if lo is not None else "") + (" or None" if optional else "")
    if v is None:
        if optional:
            return None
        _fail(path, v, allowed)
    if not _is_int(v) or (lo is not None and v < lo):
        _fail(path, v, allowed)
    return int(v)


def _float(
    path: str,
    v: Any,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    optional: bool = False,
) -> float | None:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    allowed = "a finite float" + (" " + " and ".join(parts) if parts else "")
    allowed += " or None" if optional else ""
    if v is None:
        if optional:
            return None
        _fail(path, v, allowed)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(path, v, allowed)
    f = float(v)
    if not math.isfinite(f):
        _fail(path, v, allowed)
    if lo is not None and (f <= lo if lo_open else f < lo):
        _fail(path, v, allowed)
    if hi is not None and f > hi:
        _fail(path, v, allowed)
    return f


def _bool(path: str, v: Any) -> bool:
    if not isinstance(v, bool):
        _fail(path, v, "a bool (true or false)")
    return v


def _choice(path: str, v: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(v, str) or v not in choices:
        _fail(path, v, f"one of {list(choices)}")
    return v


def _int_tuple(path: str, v: Any, lo: int, optional: bool = False) -> tuple[int, ...] | None:
    allowed = f"a non-empty list of ints >= {lo}" + (" or None" if optional else "")
    if v is None:
        if optional:
            return None
        _fail(path, v, allowed)
    if isinstance(v, (str, bytes)) or not isinstance(v, (list, tuple)) or not v:
        _fail(path, v, allowed)
    if not all(_is_int(x) and x >= lo for x in v):
        _fail(path, v, allowed)
    return tuple(int(x) for x in v)


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)  # normalise a frozen field


# --------------------------------------------------------------------------
# The configs. ``_PATH`` is where each lives in ExperimentConfig, so errors
# carry the full dotted name.


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The partially observable task (SPEC sec. 7).

    Attributes:
      name: task name, one of ``ENV_NAMES``.
      obs_mask: "paper" (velocities removed), "full", or explicit indices
        into the full observation (range checked by the env).
      actions: "paper" (15-value grid per actuator) or "authors" preset.
      max_steps: episode length limit; None = task default.
      num_envs: parallel envs per seed.
    """

    _PATH = "env"

    name: str = "cartpole"
    obs_mask: str | tuple[int, ...] = "paper"
    actions: str = "paper"
    max_steps: int | None = None
    num_envs: int = 1

    def __post_init__(self) -> None:
        p = self._PATH
        _choice(f"{p}.name", self.name, ENV_NAMES)
        if isinstance(self.obs_mask, str):
            _choice(f"{p}.obs_mask", self.obs_mask, OBS_MASKS)
        else:
            m = self.obs_mask
            ok = (
                isinstance(m, (list, tuple))
                and len(m) > 0
                and all(_is_int(x) and x >= 0 for x in m)
                and len(set(m)) == len(m)
            )
            if not ok:
                _fail(
                    f"{p}.obs_mask",
                    m,
                    f"one of {list(OBS_MASKS)} or a non-empty list of distinct ints >= 0",
                )
            _set(self, "obs_mask", tuple(int(x) for x in m))
        _choice(f"{p}.actions", self.actions, ACTION_SETS)
        _int(f"{p}.max_steps", self.max_steps, 1, optional=True)
        _int(f"{p}.num_envs", self.num_envs, 1)


@dataclasses.dataclass(frozen=True)
class PSRConfigSpec:
    """The predictive state filter: features, 2SR and BPTT (SPEC secs. 2-5).

    None fields take the task default of ``TASK_DEFAULTS``.
    """

    _PATH = "algo.psr"

    p: int | None = None
    kw: float | None = None
    past_len: int = 10
    fut_len: int = 10
    num_rff: int = 1000
    reg: float = 0.01
    scale_inputs: bool = False
    explore_episodes: int | None = None
    explore_max_len: int | None = None
    refine: bool = True
    refine_epochs: int | None = None  # None = task default (100)
    refine_lr: float = 1e-4
    # Rows each stage of the fit and of refinement's feature precomputation holds at once:
    # sets the preparation's memory (not its results, beyond float32 rounding).
    block_rows: int = 1024

    def __post_init__(self) -> None:
        p = self._PATH
        _int(f"{p}.p", self.p, 1, optional=True)
        _set(self, "kw", _float(f"{p}.kw", self.kw, 0.0, 100.0, lo_open=True, optional=True))
        _int(f"{p}.past_len", self.past_len, 1)
        _int(f"{p}.fut_len", self.fut_len, 1)
        _int(f"{p}.num_rff", self.num_rff, 1)
        _set(self, "reg", _float(f"{p}.reg", self.reg, 0.0, lo_open=True))
        _bool(f"{p}.scale_inputs", self.scale_inputs)
        _int(f"{p}.explore_episodes", self.explore_episodes, 1, optional=True)
        # SPEC sec. 2: an episode shorter than L + k + 1 gives no window.
        min_len = self.past_len + self.fut_len + 1
        _int(f"{p}.explore_max_len", self.explore_max_len, min_len, optional=True)
        _bool(f"{p}.refine", self.refine)
        # refinement validates every 5 epochs and returns the best-validated parameters:
        # fewer epochs than that would silently change nothing.
        _int(f"{p}.refine_epochs", self.refine_epochs, 5, optional=True)
        _set(self, "refine_lr", _float(f"{p}.refine_lr", self.refine_lr, 0.0, lo_open=True))
        _int(f"{p}.block_rows", self.block_rows, 1)


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """The DQN on filter states (SPEC sec. 6). None fields: task default."""

    _PATH = "algo.dqn"

    hidden: tuple[int, ...] | None = None
    lr: float | None = None
    eps_min: float | None = None
    batch_size: int | None = None
    eps_decay_updates: int | None = None  # None = task default (100,000)
    buffer_capacity: int = 50_000
    target_sync: int = 1001
    learning_starts_episodes: int = 50
    gamma: float = 0.99
    replay_ratio: int = 1

    def __post_init__(self) -> None:
        p = self._PATH
        _set(self, "hidden", _int_tuple(f"{p}.hidden", self.hidden, 1, optional=True))
        _set(self, "lr", _float(f"{p}.lr", self.lr, 0.0, lo_open=True, optional=True))
        _set(self, "eps_min", _float(f"{p}.eps_min", self.eps_min, 0.0, 1.0, optional=True))
        _int(f"{p}.eps_decay_updates", self.eps_decay_updates, 1, optional=True)
        _int(f"{p}.buffer_capacity", self.buffer_capacity, 1)
        _int(f"{p}.batch_size", self.batch_size, 1, optional=True)
        if self.batch_size is not None and self.batch_size > self.buffer_capacity:
            _fail(
                f"{p}.batch_size",
                self.batch_size,
                f"<= {p}.buffer_capacity ({self.buffer_capacity})",
            )
        _int(f"{p}.target_sync", self.target_sync, 1)
        _int(f"{p}.learning_starts_episodes", self.learning_starts_episodes, 0)
        _set(self, "gamma", _float(f"{p}.gamma", self.gamma, 0.0, 1.0))
        _int(f"{p}.replay_ratio", self.replay_ratio, 1)


@dataclasses.dataclass(frozen=True)
class AlgoConfig:
    """Which algorithm, with its filter and DQN settings."""

    _PATH = "algo"

    name: str = "rpsr_dqn"
    psr: PSRConfigSpec = dataclasses.field(default_factory=PSRConfigSpec)
    dqn: DQNConfig = dataclasses.field(default_factory=DQNConfig)
    kframes: int = 4  # dqn_kframes: how many observations (and actions) are stacked
    drqn_seq_len: int = 8  # drqn: length of the replayed sequences the loss is taken on
    drqn_burn_in: int = 0  # drqn: steps before each sequence that only warm the LSTM (0 = zero start)
    drqn_prev_action: bool = True  # drqn: the LSTM also sees the control vector that produced o_t
    rpsp_rollout_len: int = 32  # rpsp: env steps per policy-gradient segment
    rpsp_pred_weight: float = 1.0  # rpsp: weight of the filter's horizon prediction loss
    rpsp_filter_lr: float = 1e-4  # rpsp: Adam step of the filter parameters (SPEC sec. 5's)

    def __post_init__(self) -> None:
        _choice(f"{self._PATH}.name", self.name, ALGO_NAMES)
        _int(f"{self._PATH}.kframes", self.kframes, 1)
        _int(f"{self._PATH}.drqn_seq_len", self.drqn_seq_len, 1)
        _int(f"{self._PATH}.drqn_burn_in", self.drqn_burn_in, 0)
        _bool(f"{self._PATH}.drqn_prev_action", self.drqn_prev_action)
        _int(f"{self._PATH}.rpsp_rollout_len", self.rpsp_rollout_len, 1)
        _set(self, "rpsp_pred_weight", _float(f"{self._PATH}.rpsp_pred_weight", self.rpsp_pred_weight, 0.0))
        _set(self, "rpsp_filter_lr", _float(f"{self._PATH}.rpsp_filter_lr", self.rpsp_filter_lr, 0.0, lo_open=True))
        _instance(f"{self._PATH}.psr", self.psr, PSRConfigSpec)
        _instance(f"{self._PATH}.dqn", self.dqn, DQNConfig)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The training loop's budget and bookkeeping."""

    _PATH = "train"

    episodes: int | None = None
    chunk_steps: int = 1000
    checkpoint_every: int = 10
    progress: bool = True
    devices: int | None = None  # devices the seeds are split over; None: the most that divide them evenly
    # Where the per-seed preparation (exploration, encoder fit, refinement) runs:
    # "default" = JAX's default device(s), like training; "cpu" = the host's CPU
    # devices, seeds split over them, then training on the default device(s).
    # On a GPU, refinement's BPTT (a long chain of small steps) can run faster on
    # CPU cores; the host's CPU devices (cpu_devices below) prepare that many seed
    # blocks in parallel.
    prepare_on: str = "default"
    # JAX CPU devices the host's cores are split into (distributed.set_cpu_devices),
    # set when the run starts, before anything touches a device. None: one per core,
    # unless JAX_NUM_CPU_DEVICES or XLA_FLAGS=--xla_force_host_platform_device_count=N
    # already chose. On a CPU-only machine the seeds are then split over them.
    cpu_devices: int | None = None
    # Compile every program, print the compile time and the estimated peak memory, and
    # stop before any work (nothing is written).
    dry_run: bool = False
    # Before any work, stop with a message if the estimated peak memory (from the compiled
    # programs, train.memory) exceeds what the machine has available.
    memory_check: bool = True

    def __post_init__(self) -> None:
        p = self._PATH
        _int(f"{p}.episodes", self.episodes, 1, optional=True)
        _int(f"{p}.chunk_steps", self.chunk_steps, 1)
        _int(f"{p}.checkpoint_every", self.checkpoint_every, 1)
        _bool(f"{p}.progress", self.progress)
        _int(f"{p}.devices", self.devices, 1, optional=True)
        _choice(f"{p}.prepare_on", self.prepare_on, PREPARE_ON)
        _int(f"{p}.cpu_devices", self.cpu_devices, 1, optional=True)
        _bool(f"{p}.dry_run", self.dry_run)
        _bool(f"{p}.memory_check", self.memory_check)


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """One experiment: a task, an algorithm, a budget and ``seeds`` seeds.

    Attributes:
      seeds: number of independent seeds (vmapped), >= 1.
      seed: base PRNG seed, >= 0.
      run_dir: output directory; None = ``runs/<env>-<algo>-<timestamp>``.
      resume: continue from the run directory's latest checkpoint.
      overwrite: delete an existing non-empty run directory first.
    """

    _PATH = ""

    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    algo: AlgoConfig = dataclasses.field(default_factory=AlgoConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    seeds: int = 4
    seed: int = 0
    budget: str = "cpu"  # "cpu": BUDGET_DEFAULTS' small CPU budgets where a task has one; "paper": SPEC's
    run_dir: str | None = None
    resume: bool = False
    overwrite: bool = False

    def __post_init__(self) -> None:
        _instance("env", self.env, EnvConfig)
        _instance("algo", self.algo, AlgoConfig)
        _instance("train", self.train, TrainConfig)
        _int("seeds", self.seeds, 1)
        _int("seed", self.seed, 0)
        _choice("budget", self.budget, BUDGETS)
        if self.run_dir is not None and (not isinstance(self.run_dir, str) or not self.run_dir):
            _fail("run_dir", self.run_dir, "a non-empty path string or None")
        _bool("resume", self.resume)
        _bool("overwrite", self.overwrite)
        if self.train.devices is not None and self.seeds % self.train.devices:
            _fail("train.devices", self.train.devices,
                  f"a divisor of seeds ({self.seeds}) so that every device gets as many seeds, or None")
        if self.resume and self.overwrite:
            _fail("overwrite", self.overwrite, "false when resume is true (they exclude each other)")


def _instance(path: str, v: Any, cls: type) -> None:
    if not isinstance(v, cls):
        _fail(path, v, f"a {cls.__name__} (a mapping of its fields)")


# --------------------------------------------------------------------------
# Task defaults.


def _get(cfg: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        cfg = getattr(cfg, part)
    return cfg


def _replace(cfg: Any, dotted: str, value: Any) -> Any:
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: _replace(getattr(cfg, head), rest, value)})


def resolve(cfg: ExperimentConfig) -> ExperimentConfig:
    """Fills every ``None`` task-dependent field from ``TASK_DEFAULTS``.

    Explicitly set fields are kept. ``run_dir`` stays as given (the CLI picks
    the default directory).

    Raises:
      ValueError: if the task has no defaults and a field was left None, or
        the filled config is invalid (e.g. a default batch size above an
        explicit buffer capacity).
    """
    if not isinstance(cfg, ExperimentConfig):
        raise TypeError(f"resolve expects an ExperimentConfig, got {type(cfg).__name__}")
    table = TASK_DEFAULTS.get(cfg.env.name)
    if table is None:
        missing = [k for k in _defaulted_fields() if _get(cfg, k) is None]
        if missing:
            raise ValueError(
                f"env.name={cfg.env.name!r} has no task defaults; set explicitly: {missing}"
            )
        return cfg
    overlay = BUDGET_DEFAULTS[cfg.budget].get(cfg.env.name, {})
    for key, value in list(overlay.items()) + list(table.items()):
        if _get(cfg, key) is None:
            cfg = _replace(cfg, key, value)
    return cfg


def _defaulted_fields() -> list[str]:
    return sorted({k for t in TASK_DEFAULTS.values() for k in t})


# --------------------------------------------------------------------------
# Plain dicts and hashing.


def _fields(cls: type) -> list[dataclasses.Field]:
    return list(dataclasses.fields(cls))


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as a plain, JSON/YAML-ready dict (tuples become lists)."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: plain(getattr(v, f.name)) for f in _fields(type(v))}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    return plain(cfg)


def _build(cls: type, d: Any, path: str) -> Any:
    where = path or "the top level"
    if not isinstance(d, Mapping):
        raise ValueError(f"{path or 'config'} must be a mapping of {cls.__name__} fields, got {d!r}")
    fields = {f.name: f for f in _fields(cls)}
    unknown = [k for k in d if k not in fields]
    if unknown:
        names = ", ".join(f"{path + '.' if path else ''}{k}" for k in map(str, unknown))
        raise ValueError(
            f"unknown config key(s) {names} at {where}; allowed keys: {sorted(fields)}"
        )
    kwargs = {}
    for name, value in d.items():
        sub = _NESTED.get((cls, name))
        full = f"{path}.{name}" if path else name
        if sub is not None:
            kwargs[name] = _build(sub, value, full)
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


_NESTED: dict[tuple[type, str], type] = {
    (ExperimentConfig, "env"): EnvConfig,
    (ExperimentConfig, "algo"): AlgoConfig,
    (ExperimentConfig, "train"): TrainConfig,
    (AlgoConfig, "psr"): PSRConfigSpec,
    (AlgoConfig, "dqn"): DQNConfig,
}


def from_dict(d: Mapping[str, Any]) -> ExperimentConfig:
    """Builds and validates an ExperimentConfig from a (partial) nested dict.

    Missing keys take their defaults; lists become tuples.

    Raises:
      ValueError: on an unknown key (naming it and the allowed keys), a wrong
        type or a bad value (naming the dotted field and what is allowed).
    """
    return _build(ExperimentConfig, d, "")


def config_hash(cfg: ExperimentConfig) -> str:
    """A stable hex digest of the resolved config.

    Fields that do not change the computation (``run_dir``, ``resume``,
    ``overwrite``, ``train.progress``) are left out, so a resumed run matches.
    """
    d = to_dict(resolve(cfg))
    for key in _HASH_EXCLUDED:
        node = d
        *parents, leaf = key.split(".")
        for part in parents:
            node = node[part]
        node.pop(leaf, None)
    blob = json.dumps(d, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


__all__ = [
    "ACTION_SETS",
    "ALGO_NAMES",
    "AlgoConfig",
    "DQNConfig",
    "ENV_NAMES",
    "EnvConfig",
    "ExperimentConfig",
    "OBS_MASKS",
    "PSRConfigSpec",
    "TASK_DEFAULTS",
    "TrainConfig",
    "config_hash",
    "from_dict",
    "resolve",
    "to_dict",
]
