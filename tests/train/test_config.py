"""Tests for rpsr_jax.train.config: validation, the algorithm registry and its config groups,
task defaults, round trips, hashing."""

import dataclasses
import json
import re

import pytest

from rpsr_jax import psr, settings
from rpsr_jax.agents.dqn_agent import AgentHyper
from rpsr_jax.agents.drqn import DRQNHyper
from rpsr_jax.agents.rpsp import RPSPHyper
from rpsr_jax.train import algorithms
from rpsr_jax.train import config as C
from rpsr_jax.train.config import (
    DQNConfig,
    DRQNConfig,
    EnvConfig,
    ExperimentConfig,
    PSRConfigSpec,
    RPSRDQNConfig,
    TrainConfig,
    config_hash,
    from_dict,
    resolve,
    to_dict,
)

# (override dict, substring the error must contain: the dotted field and value). Wrong types are
# refused by OmegaConf, ranges by the dataclasses; both are worded alike.
BAD = [
    ({"seeds": "a"}, "seeds must be an int >= 1, got 'a'"),
    ({"seeds": 0}, "seeds must be an int >= 1, got 0"),
    ({"seeds": 2.0}, "seeds must be an int >= 1"),
    ({"seeds": True}, "seeds must be an int >= 1"),
    ({"seed": -1}, "seed must be an int >= 0"),
    ({"run_dir": ""}, "run_dir must be"),
    ({"run_dir": [3]}, "run_dir must be"),
    ({"resume": "maybe"}, "resume must be a bool (true or false), got 'maybe'"),
    ({"overwrite": 2.5}, "overwrite must be a bool"),
    ({"resume": True, "overwrite": True}, "overwrite must be false when resume is true"),
    ({"env": {"name": "pong"}}, "env.name must be one of ['cartpole', 'swimmer', 'reacher', 'popgym'], got 'pong'"),
    ({"train": {"prepare_on": "tpu"}}, "train.prepare_on must be one of ['default', 'cpu'], got 'tpu'"),
    ({"env": {"obs_mask": "half"}}, "env.obs_mask must be one of ['paper', 'full']"),
    ({"env": {"obs_mask": [0, 0]}}, "env.obs_mask must be"),
    ({"env": {"obs_mask": [-1]}}, "env.obs_mask must be"),
    ({"env": {"obs_mask": []}}, "env.obs_mask must be"),
    ({"env": {"obs_mask": [0.5]}}, "env.obs_mask must be"),
    ({"env": {"actions": "bits"}}, "env.actions must be one of ['paper', 'authors'], got 'bits'"),
    ({"env": {"max_steps": 0}}, "env.max_steps must be an int >= 1 or None, got 0"),
    ({"env": {"num_envs": 0}}, "env.num_envs must be an int >= 1, got 0"),
    ({"env": 3}, "env must be a mapping"),
    ({"algo": {"name": "ppo"}}, "algo.name must be one of ['rpsr_dqn', 'dqn_1frame', "),
    ({"algo": {"psr": {"p": 0}}}, "algo.psr.p must be an int >= 1 or None, got 0"),
    ({"algo": {"psr": {"kw": 0}}}, "algo.psr.kw must be a finite float > 0 and <= 100"),
    ({"algo": {"psr": {"kw": 101}}}, "algo.psr.kw must be"),
    ({"algo": {"psr": {"kw": "ninety"}}}, "algo.psr.kw must be a finite float > 0 and <= 100 or None, got 'ninety'"),
    ({"algo": {"psr": {"past_len": 0}}}, "algo.psr.past_len must be an int >= 1"),
    ({"algo": {"psr": {"fut_len": 0}}}, "algo.psr.fut_len must be an int >= 1"),
    ({"algo": {"psr": {"num_rff": 0}}}, "algo.psr.num_rff must be an int >= 1"),
    ({"algo": {"psr": {"reg": 0.0}}}, "algo.psr.reg must be a finite float > 0"),
    ({"algo": {"psr": {"reg": float("nan")}}}, "algo.psr.reg must be"),
    (
        {"algo": {"psr": {"scale_inputs": "maybe"}}},
        "algo.psr.scale_inputs must be one of ['none', 'blocks', 'components']",
    ),
    ({"algo": {"psr": {"explore_episodes": 0}}}, "algo.psr.explore_episodes must be an int >= 1"),
    # docs/method.md#features: shorter than L + k + 1 gives no window.
    ({"algo": {"psr": {"explore_max_len": 20}}}, "algo.psr.explore_max_len must be an int >= 21"),
    ({"algo": {"psr": {"refine": 0.5}}}, "algo.psr.refine must be a bool"),
    ({"algo": {"psr": {"refine_epochs": -1}}}, "algo.psr.refine_epochs must be an int >= 5 or None"),
    ({"algo": {"psr": {"refine_lr": -1e-3}}}, "algo.psr.refine_lr must be"),
    ({"algo": {"psr": {"refine_batch": 0}}}, "algo.psr.refine_batch must be an int >= 1, got 0"),
    ({"algo": {"psr": {"refine_growth": 1.0}}}, "algo.psr.refine_growth must be a finite float > 1 or None, got 1.0"),
    ({"algo": {"psr": {"block_rows": 0}}}, "algo.psr.block_rows must be an int >= 1, got 0"),
    ({"algo": {"dqn": {"hidden": [40, 0]}}}, "algo.dqn.hidden must be a non-empty list of ints >= 1"),
    ({"algo": {"dqn": {"hidden": []}}}, "algo.dqn.hidden must be"),
    ({"algo": {"dqn": {"hidden": 40}}}, "algo.dqn.hidden must be"),
    ({"algo": {"dqn": {"hidden": [40, "a"]}}}, "algo.dqn.hidden must be"),
    ({"algo": {"dqn": {"hidden": {"a": 1}}}}, "algo.dqn.hidden must be"),
    ({"algo": {"dqn": {"lr": 0}}}, "algo.dqn.lr must be a finite float > 0"),
    ({"algo": {"dqn": {"eps_min": 1.5}}}, "algo.dqn.eps_min must be a finite float >= 0 and <= 1"),
    ({"algo": {"dqn": {"batch_size": 0}}}, "algo.dqn.batch_size must be an int >= 1"),
    (
        {"algo": {"dqn": {"batch_size": 64, "buffer_capacity": 10}}},
        "algo.dqn.batch_size must be <= algo.dqn.buffer_capacity (10), got 64",
    ),
    ({"algo": {"dqn": {"eps_decay_updates": 0}}}, "algo.dqn.eps_decay_updates must be an int >= 1"),
    ({"algo": {"dqn": {"buffer_capacity": 0}}}, "algo.dqn.buffer_capacity must be an int >= 1"),
    ({"algo": {"dqn": {"target_sync": 0}}}, "algo.dqn.target_sync must be an int >= 1"),
    ({"algo": {"dqn": {"learning_starts_episodes": -1}}}, "algo.dqn.learning_starts_episodes must be an int >= 0"),
    ({"algo": {"dqn": {"gamma": 1.01}}}, "algo.dqn.gamma must be a finite float >= 0 and <= 1"),
    ({"algo": {"dqn": {"replay_ratio": 0}}}, "algo.dqn.replay_ratio must be an int >= 1"),
    ({"algo": {"dqn": {"loss": "l1"}}}, "algo.dqn.loss must be one of ['squared', 'huber'], got 'l1'"),
    ({"algo": {"dqn": {"double": "maybe"}}}, "algo.dqn.double must be a bool"),
    ({"algo": {"dqn": {"input_norm": "batch"}}}, "algo.dqn.input_norm must be one of ['none', 'explore'], got 'batch'"),
    ({"algo": {"psr_input": "obs"}}, "algo.psr_input must be one of ['q', 'q_obs'], got 'obs'"),
    ({"algo": {"missing_obs": "zeros"}}, "algo.missing_obs must be one of ['present', 'flag'], got 'zeros'"),
    ({"env": {"obs_noise": -0.1}}, "env.obs_noise must be a finite float >= 0, got -0.1"),
    ({"env": {"flicker": 1.0}}, "env.flicker must be a finite float in [0, 1)"),
    ({"env": {"task": "RepeatFirstEasy"}}, "env.task must be None except with env=popgym"),
    ({"algo": {"name": "drqn", "dqn": {"double": True}}}, "algo.dqn.double must be false for drqn"),
    ({"algo": {"name": "rpsp", "dqn": {"loss": "huber"}}}, "algo.dqn.loss must be squared for rpsp"),
    ({"algo": {"name": "rpsp", "dqn": {"double": True}}}, "algo.dqn.double must be false for rpsp"),
    ({"algo": {"name": "rpsp", "dqn": {"input_norm": "explore"}}}, "algo.dqn.input_norm must be none for rpsp"),
    ({"train": {"episodes": 0}}, "train.episodes must be an int >= 1 or None, got 0"),
    ({"train": {"env_steps": -5}}, "train.env_steps must be an int >= 1 or None, got -5"),
    ({"train": {"chunk_steps": 0}}, "train.chunk_steps must be an int >= 1"),
    ({"train": {"checkpoint_every": 0}}, "train.checkpoint_every must be an int >= 1"),
    ({"train": {"prepare_checkpoint_every": -1}}, "train.prepare_checkpoint_every must be an int >= 0"),
    ({"train": {"progress": "sometimes"}}, "train.progress must be a bool"),
    ({"train": {"devices": 3}, "seeds": 4}, "train.devices must be a divisor of seeds (4)"),
    ({"train": {"devices": 0}}, "train.devices must be an int >= 1 or None, got 0"),
    ({"train": {"cpu_devices": 0}}, "train.cpu_devices must be an int >= 1 or None, got 0"),
    ({"train": {"dry_run": "x"}}, "train.dry_run must be a bool (true or false), got 'x'"),
    ({"train": {"memory_check": "x"}}, "train.memory_check must be a bool (true or false), got 'x'"),
    ({"budget": "huge"}, "budget must be one of ['cpu', 'paper', 'popgym'], got 'huge'"),
    ({"algo": 3}, "algo must be a mapping"),
    ({"algo": {"dqn": 3}}, "algo.dqn must be a mapping of DQNConfig fields, got 3"),
    # each algorithm's own group
    ({"algo": {"name": "dqn_kframes", "kframes": {"k": 0}}}, "algo.kframes.k must be an int >= 1, got 0"),
    ({"algo": {"name": "dqn_kframes", "kframes": 2}}, "algo.kframes must be a mapping of KFramesConfig fields, got 2"),
    ({"algo": {"name": "drqn", "drqn": {"seq_len": 0}}}, "algo.drqn.seq_len must be an int >= 1, got 0"),
    ({"algo": {"name": "drqn", "drqn": {"burn_in": -1}}}, "algo.drqn.burn_in must be an int >= 0, got -1"),
    ({"algo": {"name": "drqn", "drqn": {"prev_action": "x"}}}, "algo.drqn.prev_action must be a bool"),
    (
        {"algo": {"name": "rpsp", "rpsp": {"rollout_len": 4}}},
        "algo.rpsp.rollout_len must be >= algo.psr.fut_len (10), got 4",
    ),
    ({"algo": {"name": "rpsp", "rpsp": {"pred_weight": -1}}}, "algo.rpsp.pred_weight must be a finite float >= 0"),
    ({"algo": {"name": "rpsp", "rpsp": {"filter_lr": 0}}}, "algo.rpsp.filter_lr must be a finite float > 0"),
]


@pytest.mark.parametrize("override,message", BAD, ids=[repr(b[0]) for b in BAD])
def test_every_bad_value_names_field_value_and_allowed(override, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        from_dict(override)


@pytest.mark.parametrize(
    "override,names",
    [
        ({"sedes": 3}, ["sedes"]),
        ({"algo": {"dqn": {"lrr": 1e-3}}}, ["algo.dqn.lrr"]),
        ({"env": {"nmae": "reacher", "x": 1}}, ["env.nmae", "env.x"]),
        ({"train": {"epochs": 3}}, ["train.epochs"]),
        # an algorithm's config has no other algorithm's settings
        ({"algo": {"name": "dqn_1frame", "psr": {"p": 3}}}, ["algo.psr"]),
        ({"algo": {"name": "dqn_kframes", "drqn": {"seq_len": 3}}}, ["algo.drqn"]),
        ({"algo": {"name": "drqn", "kframes": {"k": 2}}}, ["algo.kframes"]),
        ({"algo": {"name": "rpsr_dqn", "rpsp": {"rollout_len": 8}}}, ["algo.rpsp"]),
        ({"algo": {"name": "dqn_kframes", "psr_input": "q_obs"}}, ["algo.psr_input"]),
        # a flat name of before the per-algorithm groups
        ({"algo": {"name": "drqn", "drqn_seq_len": 8}}, ["algo.drqn_seq_len"]),
    ],
)
def test_unknown_keys_are_named_with_allowed_keys(override, names):
    with pytest.raises(ValueError, match="unknown config key") as info:
        from_dict(override)
    msg = str(info.value)
    assert "unknown config key" in msg and "allowed keys" in msg
    for n in names:
        assert n in msg


def test_unknown_key_lists_allowed_keys():
    with pytest.raises(ValueError, match=r"allowed keys: \['batch_size', .*'lr'"):
        from_dict({"algo": {"dqn": {"lrr": 1e-3}}})


def test_omegaconf_converts_what_it_can():
    # Types are OmegaConf's: strings and ints that read as the field's type are taken (as on the
    # command line), then range-checked like any other value.
    cfg = from_dict({"seeds": "3", "resume": "yes", "run_dir": 3, "algo": {"psr": {"kw": "90"}}})
    assert (cfg.seeds, cfg.resume, cfg.run_dir, cfg.algo.psr.kw) == (3, True, "3", 90.0)
    with pytest.raises(ValueError, match="seeds must be an int >= 1, got 0"):
        from_dict({"seeds": "0"})


def test_direct_construction_is_range_checked_too():
    with pytest.raises(ValueError, match="algo.dqn.gamma"):
        DQNConfig(gamma=2.0)
    with pytest.raises(ValueError, match="env.num_envs must be an int >= 1, got 0"):
        EnvConfig(num_envs=0)
    with pytest.raises(ValueError, match=r"algo.name must be 'drqn' in DRQNConfig"):
        DRQNConfig(name="rpsr_dqn")
    assert EnvConfig(obs_mask=[1, 0]).obs_mask == (1, 0)


def test_configs_are_frozen_and_hashable():
    cfg = ExperimentConfig()
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'seeds'"):
        cfg.seeds = 4  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'lr'"):
        cfg.algo.dqn.lr = 1.0  # type: ignore[misc]
    assert hash(cfg) == hash(ExperimentConfig()) and dataclasses.replace(cfg, seeds=5).seeds == 5


def test_normalisation_ints_to_floats_and_lists_to_tuples():
    cfg = from_dict({"env": {"obs_mask": [0, 2]}, "algo": {"psr": {"kw": 90}, "dqn": {"hidden": [8, 4], "lr": 1}}})
    assert cfg.env.obs_mask == (0, 2)
    assert cfg.algo.dqn.hidden == (8, 4)
    assert isinstance(cfg.algo.psr.kw, float) and isinstance(cfg.algo.dqn.lr, float)


@pytest.mark.parametrize("env", ["cartpole", "swimmer", "reacher"])
def test_resolve_fills_the_task_defaults(env):
    cfg = resolve(from_dict({"env": {"name": env}, "budget": "paper"}))
    table = C.TASK_DEFAULTS[env]
    for key, value in table.items():
        node = cfg
        for part in key.split("."):
            node = getattr(node, part)
        assert node == value, key
    # Nothing task-dependent is left unset.
    for key in C._defaulted_fields():
        node = cfg
        for part in key.split("."):
            node = getattr(node, part)
        assert node is not None, key
    assert resolve(cfg) == cfg  # idempotent


def test_resolve_matches_the_hyperparameter_table():
    # docs/method.md#hyperparameters, typed in from that table as an independent oracle.
    spec = {
        "cartpole": (20, 90, (40,), 1e-3, 0.1, 64, 5000, 200),
        "swimmer": (10, 95, (50,), 1e-4, 0.1, 32, 1000, 1000),
        "reacher": (10, 95, (50, 32), 1e-4, 0.0, 8, 8000, 50),
    }
    for env, (p, kw, hidden, lr, eps, bs, episodes, steps) in spec.items():
        c = resolve(from_dict({"env": {"name": env}, "budget": "paper"}))
        got = (
            c.algo.psr.p,
            c.algo.psr.kw,
            c.algo.dqn.hidden,
            c.algo.dqn.lr,
            c.algo.dqn.eps_min,
            c.algo.dqn.batch_size,
            c.train.episodes,
            c.env.max_steps,
        )
        assert got == (p, kw, hidden, lr, eps, bs, episodes, steps), env


def test_resolve_keeps_explicit_values():
    cfg = resolve(from_dict({"env": {"name": "reacher", "max_steps": 7}, "algo": {"dqn": {"lr": 3e-4}}}))
    assert cfg.env.max_steps == 7
    assert cfg.algo.dqn.lr == 3e-4
    assert cfg.algo.dqn.batch_size == 8  # still the task default


def test_resolve_rejects_a_default_that_breaks_a_constraint():
    # cartpole's default batch size 64 > an explicit buffer of 10.
    with pytest.raises(ValueError, match="algo.dqn.batch_size"):
        resolve(from_dict({"algo": {"dqn": {"buffer_capacity": 10}}}))


def test_round_trip_through_dict_and_json():
    cfg = from_dict(
        {
            "env": {"name": "swimmer", "obs_mask": [0, 1, 2], "num_envs": 4},
            "algo": {"dqn": {"hidden": [16, 16]}, "psr": {"refine": False}},
            "train": {"episodes": 3},
            "seeds": 5,
            "run_dir": "runs/x",
        }
    )
    others = [resolve(from_dict({"algo": {"name": n}, "env": {"name": "reacher"}})) for n in C.ALGO_NAMES]
    for c in (cfg, resolve(cfg), ExperimentConfig(), *others):
        d = to_dict(c)
        assert from_dict(d) == c
        assert from_dict(json.loads(json.dumps(d))) == c


def test_to_dict_is_plain():
    d = to_dict(resolve(ExperimentConfig()))
    json.dumps(d)  # JSON-ready
    assert d["algo"]["dqn"]["hidden"] == [40]
    assert set(d) == {"env", "algo", "train", "seeds", "seed", "budget", "run_dir", "resume", "overwrite"}


def test_config_hash_is_stable_and_sensitive():
    a = ExperimentConfig()
    assert config_hash(a) == config_hash(ExperimentConfig())
    assert len(config_hash(a)) == 16
    # Resolution does not change the hash; explicit task defaults hash the same.
    assert config_hash(a) == config_hash(resolve(a))
    assert config_hash(a) == config_hash(from_dict({"algo": {"dqn": {"lr": 1e-3}}}))
    # Bookkeeping fields are not part of it.
    same = from_dict({"run_dir": "elsewhere", "resume": True, "train": {"progress": False}})
    assert config_hash(same) == config_hash(a)
    for change in (
        {"seeds": 5},
        {"seed": 1},
        {"algo": {"dqn": {"lr": 3e-4}}},
        {"env": {"name": "reacher"}},
        {"train": {"episodes": 10}},
    ):
        assert config_hash(from_dict(change)) != config_hash(a), change


def test_config_hash_fixed_value():
    # Pinned so an accidental change of the hashing scheme, of a default or of a key's name or
    # place (any of which makes old checkpoints unresumable) is noticed; update deliberately.
    # The hash covers the resolved config's every key and value (algo: only the selected
    # algorithm's own groups) except _HASH_EXCLUDED: where a run writes and runs, whether it
    # resumes, only compiles or checks memory, and progress bars.
    assert config_hash(ExperimentConfig()) == "718c099ee47ea846"
    assert config_hash(from_dict({"seeds": 3})) == "f62f170b203f092b"
    assert (
        config_hash(from_dict({"seeds": 3, "train": {"cpu_devices": 1, "dry_run": True, "memory_check": False}}))
        == "f62f170b203f092b"
    )
    # refine_batch changes the hash only where it is not the default
    assert config_hash(from_dict({"seeds": 3, "algo": {"psr": {"refine_batch": 1}}})) == "f62f170b203f092b"
    assert config_hash(from_dict({"seeds": 3, "algo": {"psr": {"refine_batch": 16}}})) != "f62f170b203f092b"


def test_unknown_task_without_defaults(monkeypatch):
    monkeypatch.setattr(C, "ENV_NAMES", C.ENV_NAMES + ("pendulum",))
    cfg = ExperimentConfig(env=EnvConfig(name="pendulum"))
    with pytest.raises(ValueError, match="has no task defaults"):
        resolve(cfg)
    full = dict(
        env=EnvConfig(name="pendulum", max_steps=100),
        algo=RPSRDQNConfig(
            psr=PSRConfigSpec(p=5, kw=90, explore_episodes=10, explore_max_len=50, refine_epochs=5),
            dqn=DQNConfig(hidden=(8,), lr=1e-3, eps_min=0.1, batch_size=4, eps_decay_updates=100),
        ),
        train=TrainConfig(episodes=10),
    )
    assert resolve(ExperimentConfig(**full)) == ExperimentConfig(**full)


def test_cpu_budget_shrinks_cartpole_only_and_keeps_explicit_values():
    cpu = resolve(from_dict({}))
    paper = resolve(from_dict({"budget": "paper"}))
    assert cpu.budget == "cpu" and paper.train.episodes == 5000
    assert cpu.train.episodes == C.BUDGET_DEFAULTS["cpu"]["cartpole"]["train.episodes"] < 5000
    assert cpu.algo.psr.explore_episodes < paper.algo.psr.explore_episodes
    for env in ("swimmer", "reacher"):  # no CPU overlay: the paper's budget
        a = resolve(from_dict({"env": {"name": env}}))
        b = resolve(from_dict({"env": {"name": env}, "budget": "paper"}))
        assert a.train == b.train and a.algo == b.algo
    explicit = resolve(from_dict({"train": {"episodes": 7}, "algo": {"psr": {"refine_epochs": 6}}}))
    assert explicit.train.episodes == 7 and explicit.algo.psr.refine_epochs == 6
    with pytest.raises(ValueError, match="budget must be one of"):
        from_dict({"budget": "huge"})


# -- the algorithm registry and its config groups ------------------------------

# Each algorithm's config holds the DQN settings and its own groups, nothing of another's.
OWN_GROUPS = {
    "rpsr_dqn": {"psr", "psr_input", "missing_obs"},
    "dqn_1frame": set(),
    "dqn_kframes": {"kframes"},
    "dqn_full": set(),
    "drqn": {"drqn"},
    "rpsp": {"psr", "rpsp"},
}


def test_registry_lists_every_algorithm_once():
    assert C.ALGO_NAMES == tuple(C.ALGORITHMS) == tuple(OWN_GROUPS) == tuple(algorithms.BUILDERS)
    for name, entry in C.ALGORITHMS.items():
        assert entry.config().name == name and issubclass(entry.config, C.AlgoConfig)
        assert callable(algorithms.BUILDERS[name])
    assert [n for n, e in C.ALGORITHMS.items() if e.full_observation] == ["dqn_full"]


@pytest.mark.parametrize("name", list(OWN_GROUPS))
def test_each_algorithm_config_has_only_its_own_groups(name):
    d = to_dict(resolve(from_dict({"algo": {"name": name}})))["algo"]
    assert set(d) == {"name", "dqn"} | OWN_GROUPS[name]
    assert type(from_dict({"algo": {"name": name}}).algo) is C.ALGORITHMS[name].config


def test_per_algorithm_settings_keep_their_defaults():
    get = lambda name: from_dict({"algo": {"name": name}}).algo  # noqa: E731
    assert get("dqn_kframes").kframes.k == 4
    assert (get("drqn").drqn.seq_len, get("drqn").drqn.burn_in, get("drqn").drqn.prev_action) == (8, 0, True)
    r = get("rpsp").rpsp
    assert (r.rollout_len, r.pred_weight, r.filter_lr) == (32, 1.0, 1e-4)
    assert get("rpsp").psr == get("rpsr_dqn").psr == PSRConfigSpec()


def test_resolve_fills_only_the_fields_an_algorithm_has():
    cfg = resolve(from_dict({"algo": {"name": "drqn"}, "env": {"name": "reacher"}, "budget": "paper"}))
    assert cfg.algo.dqn.hidden == (50, 32) and not hasattr(cfg.algo, "psr")


def test_config_hash_tells_the_algorithms_apart():
    hashes = {config_hash(from_dict({"algo": {"name": n}})) for n in C.ALGO_NAMES}
    assert len(hashes) == len(C.ALGO_NAMES)


def test_the_schemas_compose_in_hydra():
    # The ConfigStore entries experiments/configs/config.yaml selects: the primary schema and the groups.
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    C.register_configs()
    with initialize_config_module("experiments.configs", version_base="1.3"):
        for name in C.ALGO_NAMES:
            d = OmegaConf.to_container(compose("config", overrides=[f"algo={name}", "env=swimmer"]), resolve=True)
            assert from_dict(d) == from_dict({"algo": {"name": name}, "env": {"name": "swimmer"}})


def _leaves(cls, prefix):
    for f in dataclasses.fields(cls):
        t = C._hints(cls)[f.name]
        if dataclasses.is_dataclass(t):
            if f.name != "algo":
                yield from _leaves(t, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}"


def test_every_option_has_a_refusal_above():
    # A bad value of every option is refused with its message (BAD); a new option needs its line there.
    options = set(_leaves(ExperimentConfig, ""))
    for entry in C.ALGORITHMS.values():
        options |= set(_leaves(entry.config, "algo.")) - {"algo.name"}

    def keys(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from keys(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}"

    refused = {k for override, _ in BAD for k in keys(override)}
    assert options - refused == set()


# -- the library's typed settings are the schema ----------------------------

# Each library class, the section that takes its settings, and those it leaves at the library's
# default: a setting added to the library fails here until the schema takes it or lists it.
TAKEN = [
    (AgentHyper, C.DQNConfig, set()),
    (DRQNHyper, C.DRQNSettings, set()),
    (RPSPHyper, C.RPSPSettings, {"entropy", "value_weight"}),
    (
        psr.PSRConfig,
        C.PSRConfigSpec,
        {"K_h", "K_o", "K_a", "K_fo", "K_fa", "K_efo", "K_efa", "K_oo"}
        | {"power_iters", "oversample", "max_bandwidth_rows", "max_windows"},
    ),
    (psr.RefineConfig, C.PSRConfigSpec, {"b1", "b2", "num_val", "check_every", "tol", "min_lr", "chunk"}),
]


def _taken(lib, section) -> dict[str, str]:
    """The library field -> the schema field taking it."""
    return {n: f.name for f in dataclasses.fields(section) for c, n in f.metadata["sources"] if c is lib}


@pytest.mark.parametrize("lib,section,left", TAKEN, ids=[t[0].__name__ for t in TAKEN])
def test_every_library_setting_is_taken_or_left_at_its_default(lib, section, left):
    taken = set(_taken(lib, section))
    assert taken | left == set(settings.declared(lib)) and not taken & left


@pytest.mark.parametrize("lib,section,left", TAKEN, ids=[t[0].__name__ for t in TAKEN])
def test_a_taken_setting_keeps_the_library_default_help_and_range(lib, section, left):
    filled = {k for t in C.TASK_DEFAULTS.values() for k in t} | {
        k for b in C.BUDGET_DEFAULTS.values() for t in b.values() for k in t
    }
    for name, key in _taken(lib, section).items():
        d, f = settings.declared(lib)[name], C._fields(section)[key]
        dotted = f"{section._PATH}.{key}"
        assert f.default == (None if dotted in filled else d.default), dotted
        assert d.help.removesuffix(".") in f.metadata["help"], dotted
        meta = tuple(f.metadata[k] for k in ("hi", "lo_open", "hi_open", "allowed"))
        assert meta == (d.allowed.hi, d.allowed.lo_open, d.allowed.hi_open, d.allowed.text), dotted
        if d.allowed.choices is not None:
            assert f.metadata["choices"]() == tuple(d.allowed.choices), dotted
    # the one stricter range, the experiment's own (refinement validates every 5 epochs)
    assert C._fields(C.PSRConfigSpec)["refine_epochs"].metadata["lo"] == 5


def test_library_builds_the_typed_settings_from_a_resolved_section():
    cfg = resolve(from_dict({"algo": {"dqn": {"gamma": 0.5}}}))
    want = AgentHyper(hidden=(40,), lr=1e-3, eps_min=0.1, batch_size=64, eps_decay_updates=20_000, gamma=0.5)
    assert C.library(cfg.algo.dqn, AgentHyper) == want
    rc = C.library(cfg.algo.psr, psr.RefineConfig)
    assert (rc.max_epochs, rc.growth, rc.block_rows) == (10, 2.0, 1024)  # cartpole at the cpu budget
    paper = resolve(from_dict({"budget": "paper"}))
    assert C.library(paper.algo.psr, psr.RefineConfig).growth == psr.RefineConfig().growth  # null: the library's
    with pytest.raises(ValueError, match=r"algo.dqn.hidden, algo.dqn.lr, .* must be set for AgentHyper"):
        C.library(from_dict({}).algo.dqn, AgentHyper)
