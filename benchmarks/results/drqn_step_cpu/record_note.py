"""Writes RESULTS.md's "Training throughput: DRQN and RPSP beside DQN-kframes" from the JSONs beside this file.

    python -m benchmarks.results.drqn_step_cpu.record_note

The rows were measured in this order (two rounds of dqn_kframes, drqn, drqn at the
base commit, rpsp); the note's ratios are computed here from the JSONs and its operation counts from the shapes.
"""

import json
import os
import statistics
import subprocess
import sys

HERE = os.path.relpath(os.path.dirname(os.path.abspath(__file__)))
SECTION = "## Training throughput: DRQN and RPSP beside DQN-kframes"
ORDER = ("dqn_kframes", "drqn", "drqn_base", "rpsp")


def _load(name):
    with open(os.path.join(HERE, f"{name}.json")) as f:
        return json.load(f)


def _rate(name):
    return _load(name)["rows"][0]["steps_per_s"]


def note() -> str:
    base = _load("r1_drqn_base")["meta"]["commit"]
    ratios = {a: [_rate(f"r{i}_dqn_kframes") / _rate(f"r{i}_{a}") for i in (1, 2)] for a in ORDER[1:]}

    def fmt(a):
        return f"{statistics.median(ratios[a]):.1f} (rounds {', '.join(f'{r:.1f}' for r in ratios[a])})"

    # CartPole's defaults: batch 64, observation 2 + control 1, hidden 40, 2 actions, 4 frames, 8-step sequences.
    b, t, d, h, a, k = 64, 8, 3, 40, 2, 4
    cell = 2 * b * ((d + h) * 4 * h + h * a)  # one LSTM step and the head, for the batch
    drqn = cell * t * (1 + 1 + 1 + 2)  # online, target, next-input values, backward (twice the online pass)
    dqn = 2 * b * (k * d * h + h * a) * (1 + 1 + 2)  # online, target, backward
    return (
        "Machine: this project's 2-core CPU, shared with other sessions' jobs while this ran, so rates vary between "
        "rounds; compare rows of one round. Rows in run order, two rounds: dqn_kframes, drqn (this code), "
        f"drqn at {base} (before the joined LSTM gates), rpsp (its rows with --set algo.psr.explore_episodes=40 "
        "--set algo.psr.explore_max_len=60 --set algo.psr.refine=false). DQN-kframes' env steps/s over each row's, "
        f"median of the two rounds: drqn {fmt('drqn')}; drqn at {base} {fmt('drqn_base')}; rpsp {fmt('rpsp')}. "
        f"Floating-point operations of one update, from the shapes: DRQN {drqn / 1e6:.1f} M (2 B (d + H) 4H per LSTM "
        f"step and 2 B H A for the head, B = {b}, d = {d}, H = {h}, A = {a}, over T = {t} steps online, for the "
        f"target, for the next-input values and twice for the backward pass), DQN-kframes {dqn / 1e6:.2f} M "
        f"(2 B (k d H + H A), k = {k}, online, target, twice for the backward pass): {drqn / dqn:.0f} times."
    )


if __name__ == "__main__":
    files = [os.path.join(HERE, f"r{i}_{a}.json") for i in (1, 2) for a in ORDER]
    cmd = [sys.executable, "-m", "benchmarks.train_throughput", "--record", *files, "--section", SECTION]
    subprocess.run([*cmd, "--note", note()], check=True)
