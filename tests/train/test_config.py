"""Tests for rpsr_jax.train.config: validation, task defaults, round trips, hashing."""

import dataclasses
import json

import pytest

from rpsr_jax.train import config as C
from rpsr_jax.train.config import (
    AlgoConfig,
    DQNConfig,
    EnvConfig,
    ExperimentConfig,
    PSRConfigSpec,
    TrainConfig,
    config_hash,
    from_dict,
    resolve,
    to_dict,
)

# (override dict, substring the error must contain: the dotted field and value)
BAD = [
    ({"seeds": "a"}, "seeds must be an int >= 1, got 'a'"),
    ({"seeds": 0}, "seeds must be an int >= 1, got 0"),
    ({"seeds": 2.0}, "seeds must be an int >= 1"),
    ({"seeds": True}, "seeds must be an int >= 1"),
    ({"seed": -1}, "seed must be an int >= 0"),
    ({"run_dir": ""}, "run_dir must be"),
    ({"run_dir": 3}, "run_dir must be"),
    ({"resume": "yes"}, "resume must be a bool"),
    ({"overwrite": 1}, "overwrite must be a bool"),
    ({"resume": True, "overwrite": True}, "overwrite must be false when resume is true"),
    ({"env": {"name": "pong"}}, "env.name must be one of ['cartpole', 'swimmer', 'reacher'], got 'pong'"),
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
    ({"algo": {"psr": {"kw": "90"}}}, "algo.psr.kw must be"),
    ({"algo": {"psr": {"past_len": 0}}}, "algo.psr.past_len must be an int >= 1"),
    ({"algo": {"psr": {"fut_len": 0}}}, "algo.psr.fut_len must be an int >= 1"),
    ({"algo": {"psr": {"num_rff": 0}}}, "algo.psr.num_rff must be an int >= 1"),
    ({"algo": {"psr": {"reg": 0.0}}}, "algo.psr.reg must be a finite float > 0"),
    ({"algo": {"psr": {"reg": float("nan")}}}, "algo.psr.reg must be"),
    ({"algo": {"psr": {"scale_inputs": "no"}}}, "algo.psr.scale_inputs must be a bool"),
    ({"algo": {"psr": {"explore_episodes": 0}}}, "algo.psr.explore_episodes must be an int >= 1"),
    # SPEC sec. 2: shorter than L + k + 1 gives no window.
    ({"algo": {"psr": {"explore_max_len": 20}}}, "algo.psr.explore_max_len must be an int >= 21"),
    ({"algo": {"psr": {"refine": 1}}}, "algo.psr.refine must be a bool"),
    ({"algo": {"psr": {"refine_epochs": -1}}}, "algo.psr.refine_epochs must be an int >= 5 or None"),
    ({"algo": {"psr": {"refine_lr": -1e-3}}}, "algo.psr.refine_lr must be"),
    ({"algo": {"dqn": {"hidden": [40, 0]}}}, "algo.dqn.hidden must be a non-empty list of ints >= 1"),
    ({"algo": {"dqn": {"hidden": []}}}, "algo.dqn.hidden must be"),
    ({"algo": {"dqn": {"hidden": 40}}}, "algo.dqn.hidden must be"),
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
    ({"train": {"episodes": 0}}, "train.episodes must be an int >= 1 or None, got 0"),
    ({"train": {"chunk_steps": 0}}, "train.chunk_steps must be an int >= 1"),
    ({"train": {"checkpoint_every": 0}}, "train.checkpoint_every must be an int >= 1"),
    ({"train": {"progress": "on"}}, "train.progress must be a bool"),
]


@pytest.mark.parametrize("override,message", BAD, ids=[repr(b[0]) for b in BAD])
def test_every_bad_value_names_field_value_and_allowed(override, message):
    with pytest.raises(ValueError) as info:
        from_dict(override)
    assert message in str(info.value)


@pytest.mark.parametrize(
    "override,names",
    [
        ({"sedes": 3}, ["sedes"]),
        ({"algo": {"dqn": {"lrr": 1e-3}}}, ["algo.dqn.lrr"]),
        ({"env": {"nmae": "reacher", "x": 1}}, ["env.nmae", "env.x"]),
        ({"train": {"epochs": 3}}, ["train.epochs"]),
    ],
)
def test_unknown_keys_are_named_with_allowed_keys(override, names):
    with pytest.raises(ValueError) as info:
        from_dict(override)
    msg = str(info.value)
    assert "unknown config key" in msg and "allowed keys" in msg
    for n in names:
        assert n in msg


def test_unknown_key_lists_allowed_keys():
    with pytest.raises(ValueError, match=r"allowed keys: \['batch_size', .*'lr'"):
        from_dict({"algo": {"dqn": {"lrr": 1e-3}}})


def test_direct_construction_is_validated_too():
    with pytest.raises(ValueError, match="algo.dqn.gamma"):
        DQNConfig(gamma=2.0)
    with pytest.raises(ValueError, match="env must be a EnvConfig"):
        ExperimentConfig(env={"name": "cartpole"})


def test_configs_are_frozen():
    cfg = ExperimentConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seeds = 4  # type: ignore[misc]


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


def test_resolve_matches_spec_table():
    # SPEC sec. 6 table, typed in from the SPEC as an independent oracle.
    spec = {
        "cartpole": (20, 90, (40,), 1e-3, 0.1, 64, 5000, 200),
        "swimmer": (10, 95, (50,), 1e-4, 0.1, 32, 1000, 1000),
        "reacher": (10, 95, (50, 32), 1e-4, 0.0, 8, 8000, 50),
    }
    for env, (p, kw, hidden, lr, eps, bs, episodes, steps) in spec.items():
        c = resolve(from_dict({"env": {"name": env}, "budget": "paper"}))
        got = (c.algo.psr.p, c.algo.psr.kw, c.algo.dqn.hidden, c.algo.dqn.lr, c.algo.dqn.eps_min,
               c.algo.dqn.batch_size, c.train.episodes, c.env.max_steps)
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
    for c in (cfg, resolve(cfg), ExperimentConfig()):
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
    for change in ({"seeds": 5}, {"seed": 1}, {"algo": {"dqn": {"lr": 3e-4}}},
                   {"env": {"name": "reacher"}}, {"train": {"episodes": 10}}):
        assert config_hash(from_dict(change)) != config_hash(a), change


def test_config_hash_fixed_value():
    # Pinned so an accidental change of the hashing scheme or of a default
    # (which makes old checkpoints unresumable) is noticed. Update deliberately.
    # algo.psr.block_rows (the fit in row blocks) changes the fitted model at float32 rounding
    # and above: old checkpoints are deliberately not resumed.
    assert config_hash(ExperimentConfig()) == "4ef8e7d711eab270"
    assert config_hash(from_dict({"seeds": 3})) == "407fa1db3d25e3b4"
    # where the work runs and whether it only compiles or checks memory is not what it computes
    assert config_hash(from_dict({"seeds": 3, "train": {"cpu_devices": 1, "dry_run": True,
                                                        "memory_check": False}})) == "407fa1db3d25e3b4"


def test_unknown_task_without_defaults(monkeypatch):
    monkeypatch.setattr(C, "ENV_NAMES", C.ENV_NAMES + ("pendulum",))
    cfg = ExperimentConfig(env=EnvConfig(name="pendulum"))
    with pytest.raises(ValueError, match="has no task defaults"):
        resolve(cfg)
    full = dict(
        env=EnvConfig(name="pendulum", max_steps=100),
        algo=AlgoConfig(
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
