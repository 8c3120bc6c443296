"""The experiment configuration: Hydra structured configs (every option: docs/configuration.md).

Each part of the config is an immutable dataclass, each field's ``metadata`` its
one-line help and allowed range. The settings the library reads are not written
here: a field ``name = _lib(Source)`` takes its type, default, help and range from
the library's typed setting ``Source.name`` (``psr.PSRConfig``, ``psr.RefineConfig``,
``AgentHyper``, ``DRQNHyper``, ``RPSPHyper``; ``rpsr_jax.settings``), and
:func:`library` builds ``Source`` back from a section. The fields written here
are the experiment's own (the task, the budget, the run directory, the
exploration). OmegaConf checks the types and the keys: Hydra when it composes
the command line's config (the schemas are registered in its ConfigStore by
:func:`register_configs`), :func:`from_dict` for a plain dict. ``__post_init__``
checks the values' ranges, so a bad value raises ``ValueError`` naming the
dotted field, the value and what is allowed, however the config was made.

The algorithms are listed once, in :data:`ALGORITHMS`: each has its own config
group (``algo=<name>``, its schema a subclass of :class:`AlgoConfig` holding
only the settings that algorithm reads) and whether it sees the full
observation; ``rpsr_jax.train.algorithms.BUILDERS`` builds each.

Fields left ``None`` mean "the task's default" and are filled by :func:`resolve`
from the per-task table :data:`TASK_DEFAULTS` (docs/method.md#hyperparameters).

Typical use::

    cfg = resolve(from_dict({"env": {"name": "reacher"}, "seeds": 8}))
    h = config_hash(cfg)        # refuses checkpoints of another config
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple, Optional, Tuple

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException, ValidationError

from rpsr_jax import settings
from rpsr_jax.agents.dqn import LOSSES
from rpsr_jax.agents.dqn_agent import AgentHyper
from rpsr_jax.agents.drqn import DRQNHyper
from rpsr_jax.agents.rpsp import RPSPHyper
from rpsr_jax.envs import ACTION_PRESETS, ENV_NAMES
from rpsr_jax.envs.popgym import TASKS as _POPGYM_TASKS
from rpsr_jax.envs.popgym import check_task as _check_popgym_task
from rpsr_jax.psr.bptt import RefineConfig
from rpsr_jax.psr.regression import PSRConfig

ENV_NAMES: tuple[str, ...] = tuple(ENV_NAMES)
OBS_MASKS = ("paper", "full")
ACTION_SETS: tuple[str, ...] = tuple(ACTION_PRESETS)
BUDGETS = ("cpu", "paper", "popgym")
PREPARE_ON = ("default", "cpu")
INPUT_NORMS = ("none", "explore")
TD_LOSSES: tuple[str, ...] = tuple(LOSSES)
PSR_INPUTS = ("q", "q_obs")
MISSING_OBS = ("present", "flag")
POPGYM_ENV_STEPS = 500_000  # budget=popgym: env steps a seed, every task and algorithm

# CartPole's defaults, which POPGym's tasks share (TASK_DEFAULTS).
_CARTPOLE: Mapping[str, Any] = {
    "env.max_steps": 200,
    "algo.psr.p": 20,
    "algo.psr.kw": 90.0,
    # docs/method.md#features: random CartPole episodes last ~24.5 steps, so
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

# The one table of task defaults: dotted field -> value, per task. Every
# ``None`` field of a config is filled from here by ``resolve`` (fields the
# algorithm's config does not have are skipped). A field taken from a library
# setting (``_lib``) that this table or BUDGET_DEFAULTS names is None in the schema.
TASK_DEFAULTS: Mapping[str, Mapping[str, Any]] = types.MappingProxyType(
    {
        "cartpole": types.MappingProxyType(_CARTPOLE),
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
        # POPGym's tasks (env=popgym): CartPole's settings, the episode length the task's own (env.max_steps unset).
        "popgym": types.MappingProxyType({k: v for k, v in _CARTPOLE.items() if k != "env.max_steps"}),
    }
)

# budget="cpu" (the CLI's no-argument run): smaller budgets for the tasks a
# 2-core CPU can train in a few minutes; a task absent here keeps budget=paper's
# (the authors' code's, docs/method.md#hyperparameters). Applied before TASK_DEFAULTS, to fields left None only.
BUDGET_DEFAULTS: Mapping[str, Mapping[str, Mapping[str, Any]]] = types.MappingProxyType(
    {
        "cpu": types.MappingProxyType(
            {
                "cartpole": types.MappingProxyType(
                    {
                        "algo.psr.explore_episodes": 300,
                        "algo.psr.explore_max_len": 100,
                        "algo.psr.refine_epochs": 10,
                        # half as many unroll lengths as 1.25 gives: less to compile where refinement is short
                        "algo.psr.refine_growth": 2.0,
                        "algo.dqn.eps_decay_updates": 20_000,
                        "train.episodes": 600,
                    }
                ),
            }
        ),
        "paper": types.MappingProxyType({}),
        # The POPGym comparison's one budget (docs/method.md#tasks): the authors' settings, and every seed trains
        # for 500,000 env steps on every task (train.env_steps, in place of train.episodes).
        "popgym": types.MappingProxyType(
            {name: types.MappingProxyType({"train.env_steps": POPGYM_ENV_STEPS}) for name in ENV_NAMES}
        ),
    }
)

# Fields that do not change what a run computes: excluded from config_hash so
# a run can be resumed from another directory, with progress bars off, or on
# other devices (train.devices, train.cpu_devices, train.prepare_on: where the work runs).
_HASH_EXCLUDED = (
    "run_dir",
    "resume",
    "overwrite",
    "train.progress",
    "train.devices",
    "train.cpu_devices",
    "train.dry_run",
    "train.memory_check",
    "train.prepare_on",
    "train.prepare_checkpoint_every",  # the same results (tests/train/test_prepare_parts.py)
)


# --------------------------------------------------------------------------
# Fields: the default, a one-line help and the allowed range, checked by
# ``_Checked.__post_init__`` (OmegaConf has checked the type already where
# the config came through it; a directly constructed one gets the same message).


def _f(
    default: Any = None,
    *,
    help: str = "",
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: Callable[[], tuple[str, ...]] | None = None,
    allowed: str | None = None,
    type_doc: str | None = None,
    factory: Callable[[], Any] | None = None,
    sources: tuple[tuple[type, str], ...] = (),
) -> Any:
    """A dataclass field with its help and range in ``metadata``.

    ``lo``/``hi``: numeric bounds (``lo_open``: ``> lo``, ``hi_open``: ``< hi``); ``choices``: returns
    the allowed strings (looked up when checked); ``allowed``: the text of a
    range checked by the class itself (cross-field or structural checks; " or None" is
    added where the field is Optional); ``type_doc``: the type as the docs say it, where the
    annotation cannot (``Any``); ``sources``: the library settings ``(class, field)`` it sets
    (:func:`_lib`).
    """
    meta = {
        "help": help,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "choices": choices,
        "allowed": allowed,
        "type": type_doc,
        "sources": sources,
    }
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


_is_int = settings.is_int


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@functools.lru_cache(maxsize=None)
def _fields(cls: type) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _kind(annotation: Any) -> tuple[Any, bool]:
    """``(base type, optional)`` of a field's annotation."""
    return settings.optional_base(annotation)


def _allowed(cls: type, name: str) -> settings.Allowed:
    m = _fields(cls)[name].metadata
    return settings.Allowed(m["lo"], m["hi"], m["lo_open"], m["hi_open"], m["choices"], m["allowed"])


def allowed(cls: type, name: str) -> str:
    """What ``cls``'s field ``name`` allows, in words (as error messages and docs say it)."""
    return settings.describe(_hints(cls)[name], _allowed(cls, name))


def _check(cls: type, path: str, name: str, v: Any) -> Any:
    """``v`` for ``cls``'s field ``name`` (at dotted ``path``), normalised; ValueError if out of range."""
    return settings.check(path, _hints(cls)[name], _allowed(cls, name), v)


class _Checked:
    """Checks every field's range after construction (each class's ``_PATH``: where it is in the
    config), then freezes the instance.

    Frozen here rather than by ``dataclass(frozen=True)``: OmegaConf makes the
    nodes of frozen dataclasses read-only, and Hydra could not apply overrides to them.
    """

    _PATH = ""

    def __post_init__(self) -> None:
        prefix = f"{self._PATH}." if self._PATH else ""
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not dataclasses.is_dataclass(v):
                object.__setattr__(self, f.name, _check(type(self), prefix + f.name, f.name, v))
        object.__setattr__(self, "_frozen", True)

    def __setattr__(self, name: str, value: Any) -> None:
        if self.__dict__.get("_frozen"):
            raise dataclasses.FrozenInstanceError(
                f"cannot assign to field {name!r} (dataclasses.replace makes a changed copy)"
            )
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        raise dataclasses.FrozenInstanceError(f"cannot delete field {name!r}")

    def _fail(self, name: str, value: Any, allowed_text: str) -> None:
        prefix = f"{self._PATH}." if self._PATH else ""
        raise ValueError(f"{prefix}{name} must be {allowed_text}, got {value!r}")


# --------------------------------------------------------------------------
# Fields taken from the library's typed settings.


class _Lib(NamedTuple):
    """A schema field taken from library settings: ``sources`` ``(class, field)``, the first giving its
    type, default and range; ``lo`` replaces the range's least value."""

    sources: tuple[tuple[type, str | None], ...]
    lo: float | None


def _lib(source: type, name: str | None = None, *, also: tuple[type, ...] = (), lo: float | None = None) -> Any:
    """The schema field (its name the attribute's) of ``source``'s setting ``name`` (default: the same name).

    ``also``: more classes whose same-named setting the field sets (one value for both). ``lo``: a
    stricter least value than the library's, where the experiment has a reason. A field the per-task
    tables fill (``TASK_DEFAULTS``, ``BUDGET_DEFAULTS``) is ``Optional``, default None; any other takes
    the library's default. Only in the body of a class decorated with :func:`_settings`.
    """
    return _Lib(((source, name), *((c, name) for c in also)), lo)


def _task_keys() -> tuple[set[str], set[str]]:
    """(keys some task's or budget's table fills, keys every task's table fills)."""
    tables = list(TASK_DEFAULTS.values()) + [t for b in BUDGET_DEFAULTS.values() for t in b.values()]
    return {k for t in tables for k in t}, set.intersection(*(set(t) for t in TASK_DEFAULTS.values()))


def _lib_help(path: str, sources: tuple[tuple[type, str], ...]) -> str:
    """The help of a field taken from ``sources``: each one's ``Attributes:`` line (named where several),
    without the full stop the schema's own help lines do not have."""
    declared = [(c, n, settings.declared(c)[n]) for c, n in sources]
    if any(not d.help or d.type != declared[0][2].type for _, _, d in declared):
        raise TypeError(f"{path}: every source needs an Attributes line and the same type, got {sources}")
    lines = [(c, n, d.help.removesuffix(".")) for c, n, d in declared]
    return lines[0][2] if len(lines) == 1 else "; ".join(f"{c.__name__}.{n}: {t}" for c, n, t in lines)


def _lib_field(path: str, key: str, spec: _Lib) -> tuple[Any, dataclasses.Field]:
    """``(annotation, field)`` of schema field ``key`` of the class at ``path``."""
    sources = tuple((cls, name or key) for cls, name in spec.sources)
    cls, name = sources[0]
    d = settings.declared(cls)[name]
    text = _lib_help(f"{path}.{key}", sources)
    some, every = _task_keys()
    optional = f"{path}.{key}" in some
    if optional and f"{path}.{key}" not in every and d.default is not settings.REQUIRED:
        text += f"; null: {cls.__name__}'s default, {d.default!r}"
    if not optional and d.default is settings.REQUIRED:
        raise TypeError(f"{path}.{key}: {cls.__name__}.{name} has no default and no task fills it")
    a = d.allowed
    base = Tuple[typing.get_args(d.type)] if typing.get_origin(d.type) is tuple else d.type
    choices = a.choices if callable(a.choices) or a.choices is None else (lambda c=tuple(a.choices): c)
    field = _f(
        None if optional else d.default,
        help=text,
        lo=a.lo if spec.lo is None else spec.lo,
        hi=a.hi,
        lo_open=a.lo_open,
        hi_open=a.hi_open,
        choices=choices,
        allowed=a.text,
        sources=sources,
    )
    return (Optional[base] if optional else base), field


def _settings(cls: type) -> type:
    """``cls`` as a checked schema dataclass whose ``_lib`` attributes are fields taken from the library,
    in the order of the class body (own annotated fields among them)."""
    own = cls.__dict__.get("__annotations__", {})
    annotations = {}
    for key, value in list(vars(cls).items()):
        if isinstance(value, _Lib):
            annotations[key], field = _lib_field(cls._PATH, key, value)
            setattr(cls, key, field)
        elif key in own:
            annotations[key] = own[key]
    if set(own) - set(annotations):
        raise TypeError(f"{cls.__name__}: fields without a default: {sorted(set(own) - set(annotations))}")
    cls.__annotations__ = annotations
    return dataclasses.dataclass(unsafe_hash=True)(cls)


def library(section: Any, target: type, **extra: Any) -> Any:
    """The library settings ``target`` from the fields of config ``section`` taken from it (``_lib``),
    plus ``extra``.

    A field left None gives ``target`` its own default. E.g. ``library(cfg.algo.psr, psr.RefineConfig)``.

    Raises:
      ValueError: a field ``target`` has no default for is None (the config is not resolved).
    """
    kwargs, unset = {}, []
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        for cls, name in f.metadata.get("sources", ()):
            if cls is target and value is not None:
                kwargs[name] = value
            elif cls is target and settings.declared(target)[name].default is settings.REQUIRED:
                unset.append(f"{section._PATH}.{f.name}")
    if unset:
        raise ValueError(f"{', '.join(unset)} must be set for {target.__name__} (resolve the config first), got None")
    return target(**kwargs, **extra)


# --------------------------------------------------------------------------
# The schemas.


@dataclasses.dataclass(unsafe_hash=True)
class EnvConfig(_Checked):
    """The partially observable task (docs/method.md#tasks)."""

    _PATH = "env"

    name: str = _f("cartpole", help="the task; the config group env=<name> sets it", choices=lambda: ENV_NAMES)
    # Any: a name or a list of indices (OmegaConf has no unions of containers); checked below.
    obs_mask: Any = _f(
        "paper",
        help="observed part of the state: paper (velocities removed), full, "
        "or a list of indices into the full observation (range checked by the env)",
        allowed=f"one of {list(OBS_MASKS)} or a non-empty list of distinct ints >= 0",
        type_doc="str or list[int]",
    )
    actions: str = _f(
        "paper",
        help="discrete action set: paper (15-value grid per actuator) or the authors' preset",
        choices=lambda: ACTION_SETS,
    )
    max_steps: Optional[int] = _f(None, help="episode length limit of training episodes", lo=1)
    num_envs: int = _f(1, help="parallel environments per seed", lo=1)
    obs_noise: float = _f(
        0.0,
        help="observation noise: Gaussian, standard deviation this times each observed component's "
        "scale (its spread under the random policy; docs/method.md#tasks), in every algorithm's "
        "observations, exploration included",
        lo=0.0,
    )
    # POPGym's tasks and missing observations (rpsr_jax.envs.popgym, docs/method.md#tasks): checked in __post_init__.
    task: Optional[str] = _f(
        None,
        help="with env=popgym (which needs it), the POPGym task: its class name with the difficulty, e.g. "
        "RepeatPreviousEasy (the names: rpsr_jax.envs.POPGYM_TASKS)",
        allowed="None, or with env=popgym a POPGym class name with its difficulty (rpsr_jax.envs.POPGYM_TASKS)",
    )
    flicker: float = _f(
        0.0,
        help="probability that an observation is absent: zeros with an absent flag appended, in every "
        "algorithm's observations, exploration included",
        allowed="a finite float in [0, 1)",
        lo=0.0,
        hi=1.0,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.task is not None and self.name != "popgym":
            self._fail("task", self.task, "None except with env=popgym")
        if self.task is not None:
            try:
                _check_popgym_task(self.task)
            except ValueError as e:
                raise ValueError(f"env.task: {e}") from None
        if not self.flicker < 1.0:
            self._fail("flicker", self.flicker, allowed(EnvConfig, "flicker"))
        if self.name == "popgym":  # POPGym's tasks as they are: their episode length, noise and actions
            for key, default in (("max_steps", None), ("obs_noise", 0.0), ("actions", "paper")):
                if getattr(self, key) != default:
                    self._fail(key, getattr(self, key), f"{default!r} with env=popgym (POPGym's task as it is)")
        m = self.obs_mask
        if isinstance(m, str):
            if m not in OBS_MASKS:
                self._fail("obs_mask", m, allowed(EnvConfig, "obs_mask"))
            return
        ok = (
            isinstance(m, (list, tuple))
            and len(m) > 0
            and all(_is_int(x) and x >= 0 for x in m)
            and len(set(m)) == len(m)
        )
        if not ok:
            self._fail("obs_mask", m, allowed(EnvConfig, "obs_mask"))
        object.__setattr__(self, "obs_mask", tuple(int(x) for x in m))


@_settings
class PSRConfigSpec(_Checked):
    """The predictive state filter: features (docs/method.md#features), two-stage regression
    (docs/method.md#two-stage-regression) and BPTT refinement (docs/method.md#refinement)."""

    _PATH = "algo.psr"

    p = _lib(PSRConfig)
    kw = _lib(PSRConfig)
    past_len = _lib(PSRConfig)
    fut_len = _lib(PSRConfig)
    num_rff = _lib(PSRConfig)
    reg = _lib(PSRConfig)
    scale_inputs = _lib(PSRConfig)
    explore_episodes: Optional[int] = _f(None, help="random-policy episodes explored for the fit", lo=1)
    explore_max_len: Optional[int] = _f(
        None,
        help="observations per exploration episode at most (the training time limit is lifted)",
        allowed="an int >= past_len + fut_len + 1",
    )
    refine: bool = _f(True, help="refine the fitted filter by BPTT of the horizon loss")
    # Refinement validates every 5 epochs (RefineConfig.check_every) and returns the
    # best-validated parameters: fewer epochs than that would silently change nothing.
    refine_epochs = _lib(RefineConfig, "max_epochs", lo=5)
    refine_lr = _lib(RefineConfig, "lr")
    refine_growth = _lib(RefineConfig, "growth")
    refine_batch = _lib(RefineConfig, "batch")
    block_rows = _lib(PSRConfig, also=(RefineConfig,))

    def __post_init__(self) -> None:
        super().__post_init__()
        # docs/method.md#features: an episode shorter than L + k + 1 gives no window.
        t, min_len = self.explore_max_len, self.past_len + self.fut_len + 1
        if t is not None and not (_is_int(t) and t >= min_len):
            self._fail("explore_max_len", t, f"an int >= {min_len} or None")


@_settings
class DQNConfig(_Checked):
    """The DQN on the agent state (docs/method.md#q-learning); RPSP's policy and value nets use
    its hidden, lr and gamma."""

    _PATH = "algo.dqn"

    hidden = _lib(AgentHyper)
    lr = _lib(AgentHyper)
    eps_min = _lib(AgentHyper)
    batch_size = _lib(AgentHyper)
    eps_decay_updates = _lib(AgentHyper)
    buffer_capacity = _lib(AgentHyper)
    target_sync = _lib(AgentHyper)
    learning_starts_episodes = _lib(AgentHyper)
    gamma = _lib(AgentHyper)
    replay_ratio = _lib(AgentHyper)
    loss = _lib(AgentHyper)
    double = _lib(AgentHyper)
    input_norm: str = _f(
        "none",
        help="Q-network input: as it is (none), or standardised per dimension by its mean and "
        "standard deviation over random-policy exploration episodes, frozen before training (explore)",
        choices=lambda: INPUT_NORMS,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.batch_size is not None and self.batch_size > self.buffer_capacity:
            self._fail("batch_size", self.batch_size, f"<= {self._PATH}.buffer_capacity ({self.buffer_capacity})")


@dataclasses.dataclass(unsafe_hash=True)
class KFramesConfig(_Checked):
    """The stacked-frames agent state of dqn_kframes (docs/method.md#baselines)."""

    _PATH = "algo.kframes"

    k: int = _f(4, help="observations (and the actions that produced them) stacked", lo=1)


@_settings
class DRQNSettings(_Checked):
    """DRQN's recurrent Q-network and sequence replay (docs/method.md#baselines)."""

    _PATH = "algo.drqn"

    seq_len = _lib(DRQNHyper)
    burn_in = _lib(DRQNHyper)
    prev_action = _lib(DRQNHyper)


@_settings
class RPSPSettings(_Checked):
    """RPSP's joint training of the filter and a softmax policy (docs/method.md#baselines)."""

    _PATH = "algo.rpsp"

    # RPSPHyper's entropy and value_weight keep the library's defaults: a key added here would
    # change every RPSP config's hash.
    rollout_len = _lib(RPSPHyper)
    pred_weight = _lib(RPSPHyper)
    filter_lr = _lib(RPSPHyper)


def _algo_name(name: Any) -> Any:
    """The ``name`` field of an algorithm's config: the registry's key for it (written only here)."""
    return _f(name, help="the algorithm; the config group algo=<name> sets it", choices=lambda: ALGO_NAMES)


@dataclasses.dataclass(unsafe_hash=True)
class AlgoConfig(_Checked):
    """An algorithm's config: the base of each algorithm's config group (``algo=<name>``).

    Every algorithm is trained with the DQN settings (``algo.dqn``); each
    subclass adds only what its algorithm reads.
    """

    _PATH = "algo"

    name: str = _algo_name(MISSING)
    dqn: DQNConfig = _f(factory=DQNConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if ALGORITHMS[self.name].config is not type(self):
            (own,) = [n for n, a in ALGORITHMS.items() if a.config is type(self)]
            self._fail(
                "name",
                self.name,
                f"{own!r} in {type(self).__name__} (the config group algo={own}; "
                "another algorithm is selected with algo=<name>)",
            )


@dataclasses.dataclass(unsafe_hash=True)
class RPSRDQNConfig(AlgoConfig):
    """rpsr_dqn: DQN on the state of a fitted, refined predictive state filter (docs/method.md#pipeline)."""

    name: str = _algo_name("rpsr_dqn")
    psr: PSRConfigSpec = _f(factory=PSRConfigSpec)
    psr_input: str = _f(
        "q",
        help="the Q-network's input: the filter state q_t (q), or q_t and the raw observation o_t (q_obs)",
        choices=lambda: PSR_INPUTS,
    )
    missing_obs: str = _f(
        "present",
        help="with env.flicker > 0, how the filter takes an absent observation: present (the library's "
        "handling, docs/method.md#missing-observations: the filter is told which observations are present and "
        "steps through a gap on the action alone; the absent flag is not one of its observed values) or flag "
        "(the zeros and the flag are observed values, as every other algorithm sees them)",
        choices=lambda: MISSING_OBS,
    )


@dataclasses.dataclass(unsafe_hash=True)
class DQN1FrameConfig(AlgoConfig):
    """dqn_1frame: DQN on the current (masked) observation (docs/method.md#baselines)."""

    name: str = _algo_name("dqn_1frame")


@dataclasses.dataclass(unsafe_hash=True)
class DQNFullConfig(AlgoConfig):
    """dqn_full: DQN on the full observation, an upper bound (docs/method.md#baselines)."""

    name: str = _algo_name("dqn_full")


@dataclasses.dataclass(unsafe_hash=True)
class DQNKFramesConfig(AlgoConfig):
    """dqn_kframes: DQN on the last k observations and actions (docs/method.md#baselines)."""

    name: str = _algo_name("dqn_kframes")
    kframes: KFramesConfig = _f(factory=KFramesConfig)


@dataclasses.dataclass(unsafe_hash=True)
class DRQNConfig(AlgoConfig):
    """drqn: the DQN with its first layer an LSTM, trained on replayed sequences (docs/method.md#baselines)."""

    name: str = _algo_name("drqn")
    drqn: DRQNSettings = _f(factory=DRQNSettings)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.dqn.double:
            raise ValueError(
                "algo.dqn.double must be false for drqn (its sequence loss has no double-Q target), got true"
            )


@dataclasses.dataclass(unsafe_hash=True)
class RPSPConfig(AlgoConfig):
    """rpsp: RPSR-DQN's filter trained jointly with a softmax policy by policy gradient
    (docs/method.md#baselines)."""

    name: str = _algo_name("rpsp")
    psr: PSRConfigSpec = _f(factory=PSRConfigSpec)
    rpsp: RPSPSettings = _f(factory=RPSPSettings)

    def __post_init__(self) -> None:
        super().__post_init__()
        d = self.dqn
        for name, value, default in (
            ("loss", d.loss, "squared"),
            ("double", d.double, False),
            ("input_norm", d.input_norm, "none"),
        ):
            if value != default:
                raise ValueError(
                    f"algo.dqn.{name} must be {str(default).lower()} for rpsp (it trains a policy, not a "
                    f"Q-network), got {str(value).lower()}"
                )
        if self.rpsp.rollout_len < self.psr.fut_len:
            raise ValueError(
                f"algo.rpsp.rollout_len must be >= algo.psr.fut_len ({self.psr.fut_len}), got {self.rpsp.rollout_len}"
            )


@dataclasses.dataclass(unsafe_hash=True)
class TrainConfig(_Checked):
    """The training loop's budget, bookkeeping and where it runs.

    Compiling is most of the default run's preparation (benchmarks/RESULTS.md, "Memory"). With
    ``JAX_COMPILATION_CACHE_DIR=<dir>`` in the environment, JAX keeps the compiled programs in that
    directory, and a later run of the same config on the same devices loads them instead.
    """

    _PATH = "train"

    episodes: Optional[int] = _f(
        None, help="episodes every seed trains for; None with env_steps set (the two exclude each other)", lo=1
    )
    env_steps: Optional[int] = _f(
        None,
        help="environment steps every seed trains for (its num_envs envs counted), in place of episodes: the run "
        "ends at the first chunk end at or past them and keeps the episodes that end within them",
        lo=1,
    )
    chunk_steps: int = _f(1000, help="vector steps per jitted chunk (between progress updates)", lo=1)
    checkpoint_every: int = _f(10, help="chunks between checkpoints", lo=1)
    prepare_checkpoint_every: int = _f(
        0,
        help="refinement epochs between checkpoints of the preparation, each with a progress line, so that a "
        "stopped run resumes (resume=true) inside its preparation; the same results as 0, where the preparation "
        "is one program (faster to compile) and is not checkpointed. Only for a refining algorithm (RPSR-DQN, "
        "RPSP) prepared where it trains (train.prepare_on=default). A resume with 0 past such checkpoints is "
        "refused: it would prepare from the start and delete them",
        lo=0,
    )
    progress: bool = _f(True, help="show a progress bar")
    devices: Optional[int] = _f(
        None, help="devices the seeds are split over (a divisor of seeds); None: the most that divide them evenly", lo=1
    )
    # On a GPU, refinement's BPTT (a long chain of small steps) can run faster on
    # the CPU cores; the host's CPU devices (cpu_devices) prepare that many seed
    # blocks in parallel.
    prepare_on: str = _f(
        "default",
        help="where the preparation (exploration, fit, refinement) runs: "
        "default (as training) or cpu (the host's CPU devices)",
        choices=lambda: PREPARE_ON,
    )
    cpu_devices: Optional[int] = _f(
        None,
        help="JAX CPU devices the host's cores are split into; None: one per "
        "core unless JAX_NUM_CPU_DEVICES or XLA_FLAGS chose",
        lo=1,
    )
    dry_run: bool = _f(
        False, help="compile every program, print the compile time and the estimated peak memory, stop (writes nothing)"
    )
    memory_check: bool = _f(
        True, help="stop before any work if the estimated peak memory exceeds what the machine has available"
    )


@dataclasses.dataclass(unsafe_hash=True)
class ExperimentConfig(_Checked):
    """One experiment: a task, an algorithm, a budget and ``seeds`` seeds."""

    _PATH = ""

    env: EnvConfig = _f(factory=EnvConfig)
    algo: AlgoConfig = _f(factory=RPSRDQNConfig)
    train: TrainConfig = _f(factory=TrainConfig)
    seeds: int = _f(4, help="independent seeds, trained at once", lo=1)
    seed: int = _f(0, help="base PRNG seed; seed i's keys depend on (seed, i) only", lo=0)
    budget: str = _f(
        "cpu",
        help="cpu: small budgets where a task has them (BUDGET_DEFAULTS); paper: the authors' code's budgets "
        "(docs/method.md#hyperparameters); popgym: those, with train.env_steps=500000 on every task "
        "(the POPGym comparison's budget)",
        choices=lambda: BUDGETS,
    )
    run_dir: Optional[str] = _f(
        None, help="output directory; None: runs/<env>-<algo>-<timestamp>", allowed="a non-empty path string"
    )
    resume: bool = _f(False, help="continue from the run directory's latest checkpoint")
    overwrite: bool = _f(False, help="replace an existing run directory")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.train.devices is not None and self.seeds % self.train.devices:
            raise ValueError(
                f"train.devices must be a divisor of seeds ({self.seeds}) so that every device gets "
                f"as many seeds, or None, got {self.train.devices!r}"
            )
        if self.resume and self.overwrite:
            self._fail("overwrite", self.overwrite, "false when resume is true (they exclude each other)")


# --------------------------------------------------------------------------
# The algorithm registry.


class Algorithm(NamedTuple):
    """One algorithm ``experiments.run`` can name (``algo=<name>``); its builder is
    ``rpsr_jax.train.algorithms.BUILDERS[name]``.

    Attributes:
      config: the schema of its config group.
      full_observation: the env is made with the full observation, whatever ``env.obs_mask``.
    """

    config: type
    full_observation: bool = False


def _registry(*entries: Algorithm) -> Mapping[str, Algorithm]:
    return types.MappingProxyType({_fields(e.config)["name"].default: e for e in entries})


# name (its config's ``name`` default) -> the algorithm; this order is the docs' and the errors'.
ALGORITHMS: Mapping[str, Algorithm] = _registry(
    Algorithm(RPSRDQNConfig),
    Algorithm(DQN1FrameConfig),
    Algorithm(DQNKFramesConfig),
    Algorithm(DQNFullConfig, full_observation=True),
    Algorithm(DRQNConfig),
    Algorithm(RPSPConfig),
)
ALGO_NAMES: tuple[str, ...] = tuple(ALGORITHMS)
DEFAULT_ALGO: str = _fields(ExperimentConfig)["algo"].default_factory().name


# --------------------------------------------------------------------------
# OmegaConf schemas, Hydra's ConfigStore, plain dicts.


def schema(obj: Any) -> DictConfig:
    """The OmegaConf schema of a config class or instance."""
    return OmegaConf.structured(obj)


def experiment_schema(algo: str | None = DEFAULT_ALGO) -> DictConfig:
    """ExperimentConfig's schema with algorithm ``algo``'s group (None: the algorithm left missing)."""
    node = schema(ExperimentConfig)
    node.algo = MISSING if algo is None else schema(ALGORITHMS[algo].config)
    return node


def register_configs() -> None:
    """Registers the schemas in Hydra's ConfigStore: ``experiment`` (the primary config's schema),
    ``env/<task>`` and ``algo/<name>`` (the config groups). Idempotent."""
    cs = ConfigStore.instance()
    cs.store(name="experiment", node=experiment_schema(None))
    for name in ENV_NAMES:
        cs.store(group="env", name=name, node=schema(EnvConfig(name=name)))
    for name, entry in ALGORITHMS.items():
        cs.store(group="algo", name=name, node=schema(entry.config))


def _schema_class(node: Any) -> type | None:
    while isinstance(node, ListConfig):
        node = node._get_parent()
    t = OmegaConf.get_type(node) if isinstance(node, DictConfig) else None
    return t if dataclasses.is_dataclass(t) else None


def _field_class(path: str, node: Any) -> type | None:
    """The dataclass holding ``path``'s last field: ``node``'s type, else found from ExperimentConfig."""
    cls = _schema_class(node)
    if cls is not None:
        return cls
    cls = ExperimentConfig
    for part in path.split(".")[:-1]:
        f = _fields(cls).get(part)
        if f is None or f.default_factory is dataclasses.MISSING:
            return None
        cls = f.default_factory
    return cls


def error_message(e: OmegaConfBaseException) -> str:
    """An OmegaConf type or key error as this module words its errors (dotted field, value, allowed)."""
    path = re.sub(r"\[\d+\]", "", e.full_key or "")
    where, _, leaf = path.rpartition(".")
    if isinstance(e, (ConfigKeyError, ConfigAttributeError)):
        parent = e.parent_node
        keys = sorted(parent.keys()) if isinstance(parent, DictConfig) else []
        return f"unknown config key(s) {path} at {where or 'the top level'}; allowed keys: {keys}"
    if isinstance(e, ValidationError) and path:
        cls = _field_class(path, e.parent_node)
        if cls is not None and leaf in _fields(cls):
            return f"{path} must be {allowed(cls, leaf)}, got {e.value!r}"
    first = str(e.msg).splitlines()[0] if e.msg else type(e).__name__
    return f"{path}: {first}" if path else first


def _check_keys(node: DictConfig, d: Mapping, path: str) -> None:
    """Refuses the first mapping with unknown keys, naming all of them and the allowed keys
    (OmegaConf would stop at the first), and a non-mapping where a section is due."""
    unknown = [str(k) for k in d if k not in node]
    if unknown:
        names = ", ".join(f"{path + '.' if path else ''}{k}" for k in unknown)
        raise ValueError(
            f"unknown config key(s) {names} at {path or 'the top level'}; allowed keys: {sorted(node.keys())}"
        )
    for k, v in d.items():
        sub = node._get_node(k)
        full = f"{path}.{k}" if path else str(k)
        if isinstance(sub, ListConfig) and isinstance(v, Mapping):  # OmegaConf's error names no key
            raise ValueError(f"{full} must be {allowed(OmegaConf.get_type(node), str(k))}, got {v!r}")
        if isinstance(sub, DictConfig) and dataclasses.is_dataclass(OmegaConf.get_type(sub)):
            if not isinstance(v, Mapping):
                raise ValueError(f"{full} must be a mapping of {OmegaConf.get_type(sub).__name__} fields, got {v!r}")
            _check_keys(sub, v, full)


def from_dict(d: Mapping[str, Any]) -> ExperimentConfig:
    """Builds and validates an ExperimentConfig from a (partial) nested dict.

    Missing keys take their defaults; ``algo.name`` (default ``rpsr_dqn``) picks
    the algorithm's schema. Types and keys are checked by OmegaConf (which
    converts what it can: ``"3"`` for an int, ``"yes"`` or ``1`` for a bool),
    the ranges by the dataclasses.

    Raises:
      ValueError: on an unknown key (naming it and the allowed keys), a wrong
        type or a bad value (naming the dotted field, the value and what is allowed).
    """
    if not isinstance(d, Mapping):
        raise ValueError(f"config must be a mapping of ExperimentConfig fields, got {d!r}")
    algo = d.get("algo", {})
    if not isinstance(algo, Mapping):
        raise ValueError(f"algo must be a mapping of AlgoConfig fields, got {algo!r}")
    name = algo.get("name", DEFAULT_ALGO)
    if not isinstance(name, str) or name not in ALGORITHMS:
        raise ValueError(f"algo.name must be one of {list(ALGO_NAMES)}, got {name!r}")
    node = experiment_schema(name)
    _check_keys(node, d, "")
    try:
        return OmegaConf.to_object(OmegaConf.merge(node, d))
    except OmegaConfBaseException as e:
        raise ValueError(error_message(e)) from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as a plain, JSON/YAML-ready dict (tuples become lists)."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    return plain(cfg)


# --------------------------------------------------------------------------
# Task defaults and hashing.


def _get(cfg: Any, dotted: str, default: Any = None) -> Any:
    for part in dotted.split("."):
        if not hasattr(cfg, part):
            return default
        cfg = getattr(cfg, part)
    return cfg


def _has(cfg: Any, dotted: str) -> bool:
    marker = object()
    return _get(cfg, dotted, marker) is not marker


def _replace(cfg: Any, dotted: str, value: Any) -> Any:
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: _replace(getattr(cfg, head), rest, value)})


def _defaulted_fields() -> list[str]:
    return sorted({k for t in TASK_DEFAULTS.values() for k in t})


def resolve(cfg: ExperimentConfig) -> ExperimentConfig:
    """Fills every ``None`` task-dependent field from ``TASK_DEFAULTS``.

    Explicitly set fields are kept; fields the algorithm's config does not
    have are skipped. ``run_dir`` stays as given (the CLI picks the default
    directory).

    Raises:
      ValueError: if the task has no defaults and a field was left None, or
        the filled config is invalid (e.g. a default batch size above an
        explicit buffer capacity).
    """
    if not isinstance(cfg, ExperimentConfig):
        raise TypeError(f"resolve expects an ExperimentConfig, got {type(cfg).__name__}")
    if cfg.train.prepare_checkpoint_every > 0 and cfg.train.prepare_on == "cpu":
        raise ValueError(
            "train.prepare_checkpoint_every needs the preparation where the run trains (train.prepare_on=default); "
            "with train.prepare_on=cpu it is one program: set train.prepare_checkpoint_every=0"
        )
    if cfg.env.name == "popgym" and cfg.env.task is None:
        raise ValueError(f"env.task must be set with env=popgym: one of {list(_POPGYM_TASKS)}")
    table = TASK_DEFAULTS.get(cfg.env.name)
    if table is None:
        missing = [k for k in _defaulted_fields() if _has(cfg, k) and _get(cfg, k) is None]
        if missing:
            raise ValueError(f"env.name={cfg.env.name!r} has no task defaults; set explicitly: {missing}")
        return cfg
    overlay = BUDGET_DEFAULTS[cfg.budget].get(cfg.env.name, {})
    if cfg.train.episodes is not None and cfg.train.env_steps is not None:
        raise ValueError("train.episodes and train.env_steps exclude each other: set one (the run's budget)")
    explicit_episodes = cfg.train.episodes is not None
    for key, value in list(overlay.items()) + list(table.items()):
        if key == "train.env_steps" and explicit_episodes:
            continue  # an explicit episode budget wins over the budget's env steps
        if key == "train.episodes" and cfg.train.env_steps is not None:
            continue
        if _has(cfg, key) and _get(cfg, key) is None:
            cfg = _replace(cfg, key, value)
    return cfg


def config_hash(cfg: ExperimentConfig) -> str:
    """A stable hex digest of the resolved config: what a run computes.

    Fields that do not change the computation (``_HASH_EXCLUDED``: where the
    run writes, runs and whether it resumes) are left out, so a resumed run matches.
    """
    d = to_dict(resolve(cfg))
    for key in _HASH_EXCLUDED:
        node = d
        *parents, leaf = key.split(".")
        for part in parents:
            node = node[part]
        node.pop(leaf, None)
    # the default refine_batch (1) is left out: configs that do not set it keep their hash
    psr_node = d.get("algo", {}).get("psr", {})
    if psr_node.get("refine_batch") == 1:
        psr_node.pop("refine_batch")
    if d.get("algo", {}).get("missing_obs") == "present":  # and so is the default missing_obs
        d["algo"].pop("missing_obs")
    if d["train"].get("env_steps", 0) is None:  # and so is an unset env-step budget
        d["train"].pop("env_steps")
    # so are env.task and env.flicker at their defaults (None, 0)
    for key, default in (("task", None), ("flicker", 0.0)):
        if key in d["env"] and d["env"][key] == default:
            d["env"].pop(key)
    blob = json.dumps(d, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


__all__ = [
    "ACTION_SETS",
    "ALGORITHMS",
    "ALGO_NAMES",
    "Algorithm",
    "AlgoConfig",
    "BUDGETS",
    "BUDGET_DEFAULTS",
    "MISSING_OBS",
    "POPGYM_ENV_STEPS",
    "DQN1FrameConfig",
    "DQNConfig",
    "DQNFullConfig",
    "DQNKFramesConfig",
    "DRQNConfig",
    "DRQNSettings",
    "ENV_NAMES",
    "EnvConfig",
    "ExperimentConfig",
    "KFramesConfig",
    "INPUT_NORMS",
    "OBS_MASKS",
    "PSR_INPUTS",
    "PREPARE_ON",
    "PSRConfigSpec",
    "RPSPConfig",
    "RPSPSettings",
    "RPSRDQNConfig",
    "TASK_DEFAULTS",
    "TD_LOSSES",
    "TrainConfig",
    "config_hash",
    "error_message",
    "experiment_schema",
    "from_dict",
    "library",
    "register_configs",
    "resolve",
    "schema",
    "to_dict",
]
