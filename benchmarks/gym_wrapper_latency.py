"""The latency psr.gymnasium's wrappers add to a gymnasium step on the CPU, against the raw env in the same run.

    python -m benchmarks.gym_wrapper_latency                  # both dispatch modes, table and JSON
    python -m benchmarks.gym_wrapper_latency --record         # and RESULTS.md's section

A model is fitted once on random CartPole-v1 episodes (``psr.collect``,
``psr.PSRConfig(p=20)``, the example's config) and saved; then, for each of
JAX's CPU dispatch modes (``async``, JAX's default, and ``sync``:
``jax_cpu_enable_async_dispatch=False``, read when the CPU client starts, so
one child process a mode), a child loads it and, in ``--rounds`` interleaved
rounds of ``--steps`` steps with pre-sampled random actions, times

* one env: ``gymnasium.make("CartPole-v1")`` raw and wrapped in
  ``psr.gymnasium.PSRObservation`` (reset where an episode ends);
* a vector of 16: ``gymnasium.make_vec("CartPole-v1", 16)`` raw and wrapped
  in ``PSRVectorObservation`` (next-step autoreset);
* where the time goes: the wrapper's jitted call alone (with reading its
  result back), and the update's compute alone (1000 updates in one
  ``fori_loop``, per update).

The added latency is the median wrapped step minus the median raw step. The
issue's goal (issue 47): at most 100 us a step for one env, 20 us a sub-env
in a vector of 16. Prints a table, writes JSON (``--out``); ``--record``
writes RESULTS.md's section from it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from benchmarks._results import provenance, run_meta, save_and_print, write_section

SECTION = "## Gymnasium wrapper latency"
OUT = "benchmarks/results/gym_wrapper_latency_cpu.json"
MODES = ("async", "sync")
NUM_ENVS = 16
GOAL_US = {"single": 100.0, "vector": 20.0}  # one env a step; a sub-env a vector step


def _fit(path: str, episodes: int) -> dict:
    import gymnasium
    import jax

    from rpsr_jax import psr

    config = psr.PSRConfig(p=20)
    obs, act, lengths = psr.collect(gymnasium.make("CartPole-v1"), episodes, seed=0)
    model = psr.fit(jax.random.key(0), obs, act, lengths, config)
    psr.save(model, path, config)
    return {"episodes": episodes, "steps": int(lengths.sum()), "p": config.p}


def _time_steps(env, actions, vector: bool) -> float:
    """Seconds a step of ``env`` over ``actions`` (a single env is reset where an episode ends)."""
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if not vector and (term or trunc):
            env.reset()
    return (time.perf_counter() - t0) / len(actions)


def _child(mode: str, model_path: str, rounds: int, steps: int) -> dict:
    import jax

    jax.config.update("jax_cpu_enable_async_dispatch", mode == "async")
    import gymnasium
    import numpy as np

    from rpsr_jax import psr
    from rpsr_jax.psr.gymnasium import _filter_fns

    model = psr.load(model_path)
    single = {
        "raw": gymnasium.make("CartPole-v1"),
        "wrapped": psr.gymnasium.PSRObservation(gymnasium.make("CartPole-v1"), model),
    }
    vector = {
        "raw": gymnasium.make_vec("CartPole-v1", NUM_ENVS),
        "wrapped": psr.gymnasium.PSRVectorObservation(gymnasium.make_vec("CartPole-v1", NUM_ENVS), model),
    }
    rng = np.random.default_rng(0)
    acts = {"single": [int(a) for a in rng.integers(2, size=steps)], "vector": list(rng.integers(2, size=(steps, 16)))}
    envs = {"single": single, "vector": vector}
    for kind, pair in envs.items():
        for env in pair.values():
            env.reset(seed=0)
            _time_steps(env, acts[kind][:200], kind == "vector")  # warm-up, compile included
    times = {f"{k}_{v}": [] for k in envs for v in ("raw", "wrapped")}
    for _ in range(rounds):
        for kind, pair in envs.items():
            for variant, env in pair.items():
                times[f"{kind}_{variant}"].append(_time_steps(env, acts[kind], kind == "vector") * 1e6)

    # Where the time goes: the jitted call (result read back) and its compute alone.
    w, wv = single["wrapped"], vector["wrapped"]
    q, a, o = w.q, w._enc_a(np.array([0]))[0], np.zeros(4, np.float32)
    qv, av = wv.q, wv._enc_a(np.zeros(NUM_ENVS, np.int64))
    ov, rv = np.zeros((NUM_ENVS, 4), np.float32), np.zeros(NUM_ENVS, bool)

    def per_call(f, n=steps):
        f()
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        return (time.perf_counter() - t0) / n * 1e6

    _, step, step_or_start = _filter_fns(model, False, True)
    # the observation changes every iteration, so that nothing of the step is hoisted out of the loop
    loop = jax.jit(lambda q: jax.lax.fori_loop(0, 1000, lambda i, q: step(q, a, o + 1e-4 * i)[0], q))
    loop_v = jax.jit(
        jax.vmap(lambda q, a, r: jax.lax.fori_loop(0, 1000, lambda i, q: step_or_start(q, a, o + 1e-4 * i, r)[0], q))
    )
    parts = {
        "single_call": per_call(lambda: np.asarray(w._step(q, a, o)[1])),
        "vector_call": per_call(lambda: np.asarray(wv._step(qv, av, ov, rv)[1])),
        "single_compute": per_call(lambda: jax.block_until_ready(loop(q)), 20) / 1000,
        "vector_compute": per_call(lambda: jax.block_until_ready(loop_v(qv, av, rv)), 5) / 1000,
    }
    med = {k: float(np.median(v)) for k, v in times.items()}
    return {"mode": mode, "us_per_step": times, "median_us_per_step": med, "parts_us": parts}


def table(res: dict) -> list[str]:
    lines = [
        "| dispatch | env | raw us/step | wrapped us/step | added us/step | added us per sub-env | goal | met "
        "| jitted call us | its compute us |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["modes"]:
        med, parts = r["median_us_per_step"], r["parts_us"]
        for kind, n in (("single", 1), ("vector", NUM_ENVS)):
            added = med[f"{kind}_wrapped"] - med[f"{kind}_raw"]
            goal = GOAL_US[kind]
            name = "CartPole-v1" if n == 1 else f"CartPole-v1 x {n} (make_vec)"
            lines.append(
                f"| {r['mode']} | {name} | {med[f'{kind}_raw']:.1f} | {med[f'{kind}_wrapped']:.1f} | {added:.1f} | "
                f"{added / n:.1f} | {goal:.0f} | {'yes' if added / n <= goal else 'no'} | "
                f"{parts[f'{kind}_call']:.1f} | {parts[f'{kind}_compute']:.1f}{'' if n == 1 else ' (all 16)'} |"
            )
    return lines


def record(path: str) -> None:
    res = json.load(open(path))
    m = res["meta"]
    f = res["fit"]
    write_section(
        SECTION,
        [
            provenance(m, path),
            f"A model fitted on {f['episodes']} random CartPole-v1 episodes ({f['steps']} steps; "
            f"`psr.PSRConfig(p={f['p']})`). One child process a JAX CPU dispatch mode (`async`: JAX's default; "
            "`sync`: `jax_cpu_enable_async_dispatch=False`). Each times `gymnasium.make('CartPole-v1')` raw and "
            "in `psr.gymnasium.PSRObservation`, and `gymnasium.make_vec('CartPole-v1', 16)` raw and in "
            f"`PSRVectorObservation`, in {m['rounds']} interleaved rounds of {m['steps']} random steps; medians. "
            "Added: wrapped minus raw. Goal (issue 47): 100 us a step for one env, 20 us a sub-env for 16. "
            "Where the time goes: the wrapper's jitted call with its result read back, and the same step's compute "
            "alone (1000 steps in one `fori_loop`, per step; the vector's: 16 streams vmapped).",
            "",
            *table(res),
        ],
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000, help="steps a round")
    ap.add_argument("--episodes", type=int, default=100, help="training episodes of the model")
    ap.add_argument("--out", default=OUT)
    ap.add_argument("--record", action="store_true", help="write RESULTS.md's section from --out after measuring")
    ap.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--model", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.steps < 200:
        ap.error("--rounds must be >= 1 and --steps >= 200")
    if args.child:
        json.dump(_child(args.child, args.model, args.rounds, args.steps), sys.stdout)
        return

    with tempfile.TemporaryDirectory() as tmp:
        model_path = os.path.join(tmp, "model.npz")
        res = {"fit": _fit(model_path, args.episodes), "modes": []}
        for mode in MODES:
            cmd = [sys.executable, "-m", "benchmarks.gym_wrapper_latency", "--child", mode, "--model", model_path]
            cmd += ["--rounds", str(args.rounds), "--steps", str(args.steps)]
            out = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True).stdout
            res["modes"].append(json.loads(out))
            print(f"{mode}: " + json.dumps(res["modes"][-1]["median_us_per_step"]), flush=True)
    res["meta"] = run_meta("benchmarks.gym_wrapper_latency", argv, rounds=args.rounds, steps=args.steps)
    save_and_print(res, args.out, table(res), record if args.record else None)


if __name__ == "__main__":
    main()
