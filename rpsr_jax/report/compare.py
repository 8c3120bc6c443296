"""Cross-run comparison: the paper's Tables 1 and 2, learning speed, claims.

Pure functions over per-seed episode-return arrays (docs/method.md#metrics); the
CLI ``python -m experiments.table`` only reads run directories and writes
what these functions return. NumPy/SciPy on the host, no JAX.

Definitions (all per seed, then mean and two-sided 95 % Student-t CI across
seeds with :func:`rpsr_jax.report.metrics.mean_ci`):

* Table 1, best reward: the largest single-episode return of the run.
* Table 2, mean reward: the mean return of the last 25 episodes.
* Learning speed: the number of episodes (and env steps) until the trailing
  running mean (window ``window``, default 25, partial over the first
  episodes, see :func:`metrics.episodes_to_reach`) first reaches the
  threshold ``baseline + fraction * (target - baseline)``. The task's target
  is, unless given, the best across-seed mean of the last-25 mean over all
  algorithms run on that task. The baseline is 0 when the target is >= 0
  (so the threshold is ``fraction * target``, e.g. 90 % of it); for a
  negative target (Reacher) ``fraction * target`` would lie above the target,
  so the baseline is then the lowest across-seed mean of the first 25
  episodes over all algorithms (the start level). Both can be overridden.
  A seed that never reaches the threshold is *censored*: its value is the
  run length (episodes, env steps), a lower bound on the true time.
* Claims: Welch's t-test (``scipy.stats.ttest_ind(equal_var=False)``), one
  sided where the claim is one-sided, level ``alpha`` = 0.05, no correction
  for multiple comparisons. The 95 % CI given for a difference is the
  two-sided Welch interval ``diff ± t_{0.975, df} * se``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from rpsr_jax.report import metrics, plots
from rpsr_jax.report.metrics import jsonable

ALGO_ORDER = ("rpsr_dqn", "drqn", "dqn_1frame", "dqn_kframes", "dqn_full", "rpsp")
TASK_ORDER = ("cartpole", "swimmer", "reacher")
PAPER_NAMES = {"rpsr_dqn": "RPSR-DQN", "drqn": "DRQN", "dqn_1frame": "DQN-1frame", "rpsp": "RPSP"}
TASK_TITLES = {"cartpole": "CartPole-v1", "swimmer": "Swimmer-v1", "reacher": "Reacher-v1"}

# docs/method.md#metrics, Table 1 (best reward) and Table 2 (mean of the last 25).
PAPER = {
    "best": {
        "drqn": {"cartpole": 200.0, "swimmer": 56.0, "reacher": -1.15},
        "dqn_1frame": {"cartpole": 54.0, "swimmer": 40.58, "reacher": -6.43},
        "rpsr_dqn": {"cartpole": 200.0, "swimmer": 59.52, "reacher": -0.02},
        "rpsp": {"cartpole": 158.0, "swimmer": 38.96, "reacher": -57.78},
    },
    "last25_mean": {
        "drqn": {"cartpole": 189.0, "swimmer": 30.23, "reacher": -11.25},
        "dqn_1frame": {"cartpole": 46.76, "swimmer": 23.78, "reacher": -17.78},
        "rpsr_dqn": {"cartpole": 194.0, "swimmer": 38.51, "reacher": -9.24},
        "rpsp": {"cartpole": 116.0, "swimmer": 21.32, "reacher": -70.23},
    },
}
METRIC_TITLES = {
    "best": "Table 1: best reward (largest single-episode return)",
    "last25_mean": "Table 2: mean reward (mean return of the last 25 episodes)",
}
ALPHA = 0.05


@dataclass
class Group:
    """All seeds of one (env, algo), pooled over run directories.

    ``returns[i]`` [E_i] and ``env_steps[i]`` [E_i] belong to seed
    ``labels[i]`` (e.g. "runs/a:0"); seeds may differ in episode count.
    """

    env: str
    algo: str
    returns: list[np.ndarray] = field(default_factory=list)
    env_steps: list[np.ndarray] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    sources: list[str] = field(default_factory=list)

    def add_seed(self, label: str, returns: Sequence[float], env_steps: Sequence[int]) -> None:
        r = np.asarray(returns, np.float64)
        s = np.asarray(env_steps, np.float64)
        if r.ndim != 1 or r.shape != s.shape or r.size == 0:
            raise ValueError(f"{label}: returns {r.shape} and env_steps {s.shape} must be equal, 1-D, non-empty")
        self.returns.append(r)
        self.env_steps.append(s)
        self.labels.append(label)

    @property
    def n(self) -> int:
        return len(self.returns)


def _ordered(names: Iterable[str], order: Sequence[str]) -> list[str]:
    names = set(names)
    return [a for a in order if a in names] + sorted(names - set(order))


def order_algos(names: Iterable[str]) -> list[str]:
    """rpsr_dqn, drqn, dqn_1frame, dqn_kframes, dqn_full, rpsp, then the rest sorted."""
    return _ordered(names, ALGO_ORDER)


def order_tasks(names: Iterable[str]) -> list[str]:
    return _ordered(names, TASK_ORDER)


def display_name(algo: str) -> str:
    return PAPER_NAMES.get(algo, {"dqn_kframes": "DQN-kframes", "dqn_full": "DQN-full"}.get(algo, algo))


# -- per-seed metrics and table cells ---------------------------------------------


def per_seed(returns: Sequence[np.ndarray], metric: str) -> np.ndarray:
    """[S] one value per seed: ``best`` or ``last25_mean`` (docs/method.md#metrics)."""
    if metric == "best":
        return np.array([metrics.best_reward(r) for r in returns])
    if metric == "last25_mean":
        return np.array([metrics.last_k_mean(r, metrics.LAST_K) for r in returns])
    raise ValueError(f"unknown metric {metric!r}; use 'best' or 'last25_mean'")


def cell(values: Sequence[float]) -> dict:
    """Mean, 95 % CI and the per-seed values (CI fields None for n == 1)."""
    ci = metrics.mean_ci(values)
    d = ci.as_dict()
    d["values"] = [float(v) for v in values]
    return d


def format_cell(c: Mapping | None, digits: int = 4) -> str:
    """'m ± h (n=k)'; 'm (n=1, no CI)'; 'not run' for None."""
    if c is None:
        return "not run"
    m = _num(c["mean"], digits)
    if c.get("half_width") is None or (isinstance(c["half_width"], float) and math.isnan(c["half_width"])):
        return f"{m} (n={c['n']}, no CI)"
    return f"{m} ± {_num(c['half_width'], 3)} (n={c['n']})"


def _num(x: float | None, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def metric_table(groups: Mapping[tuple[str, str], Group], metric: str) -> dict:
    """{task: {algo: cell}} for ``metric`` over every group."""
    out: dict = {}
    for (env, algo), g in groups.items():
        out.setdefault(env, {})[algo] = cell(per_seed(g.returns, metric))
    return out


def _table_rows(table: Mapping, metric: str) -> tuple[list[str], list[str]]:
    tasks = order_tasks(table)
    present = {a for t in tasks for a in table[t]}
    paper_algos = {a for a, row in PAPER[metric].items() if any(t in row for t in tasks)}
    return tasks, order_algos(present | paper_algos)


def render_markdown(table: Mapping, metric: str) -> str:
    """Rows algorithms, per task a column 'this project' and one 'paper'."""
    tasks, algos = _table_rows(table, metric)
    head = ["algorithm"]
    for t in tasks:
        head += [f"{t}: this project, mean ± 95 % CI (n=seeds)", f"{t}: paper"]
    lines = [
        f"### {METRIC_TITLES[metric]}",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] * len(head)) + "|",
    ]
    for a in algos:
        row = [display_name(a)]
        for t in tasks:
            row.append(format_cell(table[t].get(a)))
            p = PAPER[metric].get(a, {}).get(t)
            row.append("—" if p is None else f"{p:g}")
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "'this project': across-seed mean ± half-width of the two-sided 95 % Student-t CI, "
        "n = seeds pooled over run directories; 'paper': the paper's number (docs/method.md#metrics, "
        "no seeds or CI reported); '—': not in the paper; 'not run': no run directory.",
    ]
    return "\n".join(lines) + "\n"


def _tex(s: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("_", r"\_"), ("%", r"\%"), ("&", r"\&"), ("#", r"\#")):
        s = s.replace(a, b)
    return s


def _tex_cell(c: Mapping | None) -> str:
    if c is None:
        return "not run"
    m = _num(c["mean"])
    if c.get("half_width") is None:
        return f"${m}$ ($n={c['n']}$, no CI)"
    return f"${m} \\pm {_num(c['half_width'], 3)}$ ($n={c['n']}$)"


def render_latex(table: Mapping, metric: str) -> str:
    """A booktabs tabular: per task the columns 'ours' and 'paper'."""
    tasks, algos = _table_rows(table, metric)
    cols = "l" + "rr" * len(tasks)
    top = " & ".join([""] + [f"\\multicolumn{{2}}{{c}}{{{_tex(TASK_TITLES.get(t, t))}}}" for t in tasks])
    rules = " ".join(f"\\cmidrule(lr){{{2 + 2 * i}-{3 + 2 * i}}}" for i in range(len(tasks)))
    sub = " & ".join(["Algorithm"] + ["this project", "paper"] * len(tasks))
    lines = [
        f"% {METRIC_TITLES[metric]}",
        "% this project: mean $\\pm$ 95 % Student-t CI half-width across seeds (n = seeds); paper: docs/method.md#metrics",
        "\\begin{tabular}{" + cols + "}",
        "\\toprule",
        top + " \\\\",
        rules,
        sub + " \\\\",
        "\\midrule",
    ]
    for a in algos:
        row = [_tex(display_name(a))]
        for t in tasks:
            row.append(_tex_cell(table[t].get(a)))
            p = PAPER[metric].get(a, {}).get(t)
            row.append("--" if p is None else f"${p:g}$")
        lines.append(" & ".join(row) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


# -- learning speed -------------------------------------------------------------


def start_level(returns: Sequence[np.ndarray], k: int = metrics.LAST_K) -> float:
    """Across-seed mean of each seed's first-``k``-episode mean."""
    return float(np.mean([np.mean(r[:k]) for r in returns]))


def task_thresholds(
    groups: Mapping[tuple[str, str], Group],
    fraction: float = 0.9,
    targets: Mapping[str, float] | None = None,
    baselines: Mapping[str, float] | None = None,
) -> dict:
    """Per task: target, baseline and threshold (see the module docstring).

    Returns:
      {task: {"target", "target_source", "baseline", "baseline_source",
      "fraction", "threshold"}}
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    targets, baselines = dict(targets or {}), dict(baselines or {})
    by_task: dict[str, list[Group]] = {}
    for (env, _), g in groups.items():
        by_task.setdefault(env, []).append(g)
    out = {}
    for t in order_tasks(by_task):
        gs = by_task[t]
        if t in targets:
            target, tsrc = float(targets[t]), "given (--target)"
        else:
            finals = {g.algo: float(np.mean(per_seed(g.returns, "last25_mean"))) for g in gs}
            best_algo = max(finals, key=finals.get)
            target, tsrc = finals[best_algo], f"best last-25 mean over algorithms ({best_algo})"
        if t in baselines:
            base, bsrc = float(baselines[t]), "given (--baseline)"
        elif target >= 0:
            base, bsrc = 0.0, "target >= 0, so threshold = fraction * target"
        else:
            base = min(start_level(g.returns) for g in gs)
            bsrc = "start level: lowest mean of the first 25 episodes over algorithms (target < 0)"
        out[t] = {
            "target": target,
            "target_source": tsrc,
            "baseline": base,
            "baseline_source": bsrc,
            "fraction": float(fraction),
            "threshold": base + fraction * (target - base),
        }
    return out


def time_to_threshold(
    returns: Sequence[np.ndarray],
    env_steps: Sequence[np.ndarray],
    threshold: float,
    window: int = metrics.LAST_K,
) -> dict:
    """Per seed: episodes and env steps until the running mean reaches ``threshold``.

    Censored seeds (never reached) get their run length (episodes and the
    env steps at the last episode) as a lower bound.

    Returns:
      {"episodes": [S], "env_steps": [S], "censored": [S] bool,
      "n_censored": int, "episodes_ci": cell, "env_steps_ci": cell}
    """
    eps, steps, cens = [], [], []
    for r, s in zip(returns, env_steps):
        e = metrics.episodes_to_reach(r, threshold, fraction=1.0, window=window)
        if e is None:
            eps.append(float(r.size))
            steps.append(float(s[-1]))
            cens.append(True)
        else:
            eps.append(float(e))
            steps.append(float(s[e - 1]))
            cens.append(False)
    return {
        "episodes": eps,
        "env_steps": steps,
        "censored": cens,
        "n_censored": int(sum(cens)),
        "episodes_ci": cell(eps),
        "env_steps_ci": cell(steps),
    }


def learning_speed(
    groups: Mapping[tuple[str, str], Group], thresholds: Mapping[str, Mapping], window: int = metrics.LAST_K
) -> dict:
    """{task: {algo: time_to_threshold(...)}}."""
    out: dict = {}
    for (env, algo), g in groups.items():
        out.setdefault(env, {})[algo] = time_to_threshold(g.returns, g.env_steps, thresholds[env]["threshold"], window)
    return out


def render_speed_markdown(speed: Mapping, thresholds: Mapping, window: int) -> str:
    lines = [
        "### Learning speed: episodes / env steps until the running mean reaches the threshold",
        "",
        f"Running mean over {window} episodes (partial over the first ones); threshold = baseline + "
        "fraction × (target − baseline). Censored seeds never reached it: their run length is "
        "used as a lower bound, so a mean with censored seeds is a lower bound too (marked ≥; "
        "its CI is that of the lower bounds).",
        "",
        "| task | algorithm | threshold | episodes, mean ± 95 % CI | env steps, mean ± 95 % CI | censored |",
        "|---|---|---|---|---|---|",
    ]
    for t in order_tasks(speed):
        th = thresholds[t]
        for a in order_algos(speed[t]):
            s = speed[t][a]
            n = len(s["censored"])
            lb = "≥ " if s["n_censored"] else ""
            lines.append(
                f"| {t} | {display_name(a)} | {th['threshold']:.4g} | {lb}{format_cell(s['episodes_ci'])} | "
                f"{lb}{format_cell(s['env_steps_ci'])} | {s['n_censored']}/{n} |"
            )
    lines.append("")
    for t in order_tasks(thresholds):
        th = thresholds[t]
        lines.append(
            f"- {t}: target {th['target']:.4g} ({th['target_source']}); baseline {th['baseline']:.4g} "
            f"({th['baseline_source']}); fraction {th['fraction']:g}; threshold {th['threshold']:.4g}."
        )
    return "\n".join(lines) + "\n"


# -- Welch's test and claims ----------------------------------------------------


def welch(a: Sequence[float], b: Sequence[float], alternative: str = "two-sided", confidence: float = 0.95) -> dict:
    """Welch's t-test of mean(a) - mean(b).

    Args:
      a, b: per-seed values, each n >= 2.
      alternative: 'two-sided', 'greater' (H1: mean a > mean b) or 'less'.

    Returns:
      {"diff", "diff_lo", "diff_hi" (two-sided ``confidence`` CI), "t", "df",
      "p", "p_opposite" (the one-sided p of the other direction), "alternative", "n_a", "n_b", "mean_a", "mean_b", "note"}. With zero
      variance in both groups the difference is exact: p is 0 if the
      difference lies strictly in the alternative's direction, else 1.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if a.size < 2 or b.size < 2:
        raise ValueError(f"Welch's test needs n >= 2 per group, got {a.size} and {b.size}")
    diff = float(a.mean() - b.mean())
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    note = ""
    if se == 0.0:
        df = float(a.size + b.size - 2)
        t = math.nan
        if alternative == "greater":
            p, p_opp = (0.0 if diff > 0 else 1.0), (0.0 if diff < 0 else 1.0)
        elif alternative == "less":
            p, p_opp = (0.0 if diff < 0 else 1.0), (0.0 if diff > 0 else 1.0)
        else:
            p = p_opp = 0.0 if diff != 0 else 1.0
        lo = hi = diff
        note = "zero variance in both groups: the difference is exact"
    else:
        df = float((va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1)))
        with warnings.catch_warnings():  # one group of identical values: se > 0 still, result exact
            warnings.filterwarnings("ignore", "Precision loss", RuntimeWarning)
            res = stats.ttest_ind(a, b, equal_var=False, alternative=alternative)
        t, p = float(res.statistic), float(res.pvalue)
        p_opp = {"greater": float(stats.t.cdf(t, df)), "less": float(stats.t.sf(t, df))}.get(alternative, p)
        half = float(stats.t.ppf(0.5 + confidence / 2.0, df) * se)
        lo, hi = diff - half, diff + half
    return {
        "mean_a": float(a.mean()),
        "mean_b": float(b.mean()),
        "n_a": int(a.size),
        "n_b": int(b.size),
        "diff": diff,
        "diff_lo": lo,
        "diff_hi": hi,
        "t": t,
        "df": df,
        "p": p,
        "p_opposite": p_opp,
        "alternative": alternative,
        "note": note,
    }


CLAIMS = (
    (1, "RPSR-DQN learns faster than DRQN (episodes to the threshold)", "drqn"),
    (2, "RPSR-DQN ends at least as high as DRQN (last-25 mean)", "drqn"),
    (3, "RPSR-DQN beats DQN-1frame (last-25 mean and best reward)", "dqn_1frame"),
    (4, "RPSR-DQN beats RPSP (last-25 mean and best reward)", "rpsp"),
    (5, "RPSR-DQN beats DQN-kframes (last-25 mean and best reward; not a paper claim)", "dqn_kframes"),
)
SUBJECT = "rpsr_dqn"


def _test_verdict(p: float, kind: str) -> str:
    """kind 'superior': holds iff p < ALPHA (H1 in the claim's direction).

    kind 'noninferior': the test is H1: a < b; holds iff p >= ALPHA, i.e. a is
    not significantly lower (absence of evidence of a deficit, not proof of
    equality).
    """
    if kind == "superior":
        return "holds" if p < ALPHA else "does not hold"
    return "does not hold" if p < ALPHA else "holds"


def _combine(verdicts: Sequence[str]) -> str:
    if any(v == "inconclusive" for v in verdicts):
        return "inconclusive"
    return "holds" if all(v == "holds" for v in verdicts) else "does not hold"


def evaluate_claims(groups: Mapping[tuple[str, str], Group], speed: Mapping | None = None) -> list[dict]:
    """Every claim (see ``CLAIMS``) on every task that has runs.

    Returns:
      A list of {"claim", "statement", "task", "verdict", "reason", "tests":
      [{"metric", "kind", "verdict", **welch(...)}]}.
    """
    tasks = order_tasks({env for env, _ in groups})
    out = []
    for num, statement, other in CLAIMS:
        for t in tasks:
            rec = {"claim": num, "statement": statement, "task": t, "tests": [], "reason": ""}
            ga, gb = groups.get((t, SUBJECT)), groups.get((t, other))
            missing = [a for a, g in ((SUBJECT, ga), (other, gb)) if g is None]
            small = [f"{a} (n={g.n})" for a, g in ((SUBJECT, ga), (other, gb)) if g is not None and g.n < 2]
            if missing or small:
                rec["verdict"] = "inconclusive"
                rec["reason"] = "; ".join(
                    ([f"no runs of {', '.join(missing)}"] if missing else [])
                    + ([f"fewer than 2 seeds: {', '.join(small)}"] if small else [])
                )
                out.append(rec)
                continue
            if num == 1:
                sp = speed[t] if speed is not None else None
                if sp is None:
                    raise ValueError("claim 1 needs the learning-speed results")
                sa, sb = sp[SUBJECT], sp[other]
                verdicts = []
                for unit in ("episodes", "env_steps"):
                    w = welch(sa[unit], sb[unit], alternative="less")
                    v = _test_verdict(w["p"], "superior")
                    w.update(metric=f"{unit}_to_threshold", kind="superior (lower is better)", verdict=v)
                    w["censored_a"], w["censored_b"] = sa["n_censored"], sb["n_censored"]
                    rec["tests"].append(w)
                    verdicts.append(v)
                v = verdicts[0]  # the claim is about episodes; env steps are reported alongside
                reasons = []
                if sa["n_censored"] == len(sa["censored"]) and sb["n_censored"] == len(sb["censored"]):
                    v = "inconclusive"
                    reasons.append("no seed of either algorithm reached the threshold")
                elif sa["n_censored"] and v == "holds":
                    v = "inconclusive"
                    reasons.append(f"{sa['n_censored']} RPSR-DQN seed(s) censored: their lower bounds favour the claim")
                elif sa["n_censored"] or sb["n_censored"]:
                    reasons.append(
                        f"censored seeds (lower bounds): RPSR-DQN {sa['n_censored']}, "
                        f"{display_name(other)} {sb['n_censored']}"
                    )
                rec["verdict"], rec["reason"] = v, "; ".join(reasons)
            else:
                ms = ("last25_mean",) if num == 2 else ("last25_mean", "best")
                verdicts = []
                for m in ms:
                    kind = "noninferior" if num == 2 else "superior"
                    alt = "less" if num == 2 else "greater"
                    w = welch(per_seed(ga.returns, m), per_seed(gb.returns, m), alternative=alt)
                    v = _test_verdict(w["p"], kind)
                    w.update(metric=m, kind=kind, verdict=v)
                    rec["tests"].append(w)
                    verdicts.append(v)
                rec["verdict"] = _combine(verdicts)
            out.append(rec)
    return out


def _test_line(w: Mapping, other: str) -> str:
    alt = {"greater": "one-sided, H1: RPSR-DQN higher", "less": "one-sided, H1: RPSR-DQN lower"}.get(
        w["alternative"], "two-sided"
    )
    p = "n/a" if w["p"] is None else f"{w['p']:.3g}"
    s = (
        f"{w['metric']}: RPSR-DQN {w['mean_a']:.4g} vs {display_name(other)} {w['mean_b']:.4g}, "
        f"difference {w['diff']:+.4g} (95 % CI {w['diff_lo']:+.4g} to {w['diff_hi']:+.4g}), "
        f"Welch p = {p} ({alt}; n = {w['n_a']} vs {w['n_b']}) -> {w['verdict']}"
    )
    if w["alternative"] != "two-sided" and w.get("p_opposite") is not None:
        if w["p"] >= ALPHA and w["p_opposite"] < ALPHA:
            other_way = "higher" if w["alternative"] == "less" else "lower"
            s += f"; RPSR-DQN is significantly {other_way} (one-sided p = {w['p_opposite']:.3g})"
        elif w["p"] >= ALPHA and w["p_opposite"] >= ALPHA:
            s += "; no significant difference either way"
    if w.get("note"):
        s += f" [{w['note']}]"
    if "censored_a" in w:
        s += f" [censored: {w['censored_a']} vs {w['censored_b']}]"
    return s


def render_claims(claims: Sequence[Mapping], tasks_present: Sequence[str]) -> str:
    """claims.md: per claim a summary over tasks, then one line per task."""
    lines = [
        "# Claims of docs/method.md#metrics, tested on these runs",
        "",
        f"Welch's t-test, level {ALPHA:g}, no multiple-comparison correction. 'holds' for a "
        "'beats'/'faster' claim: the one-sided test in the claim's direction has p < 0.05; "
        "'does not hold': it has not (no significant advantage, or the opposite). Claim 2 "
        "(at least as high) holds unless RPSR-DQN is significantly lower (one-sided p < 0.05), "
        "which is absence of evidence of a deficit, not proof of equality. Claims 3-5 hold only "
        "if both the last-25 mean and the best reward tests hold. 'inconclusive': an algorithm "
        "has no runs or fewer than 2 seeds on the task, or (claim 1) censoring prevents a verdict.",
        "",
    ]
    all_tasks = [t for t in TASK_ORDER]
    for num, statement, other in CLAIMS:
        recs = [c for c in claims if c["claim"] == num]
        counts = {v: sum(c["verdict"] == v for c in recs) for v in ("holds", "does not hold", "inconclusive")}
        absent = [t for t in all_tasks if t not in tasks_present]
        lines.append(f"## Claim {num}: {statement}")
        lines.append("")
        summary = (
            f"Holds on {counts['holds']} of {len(recs)} task(s) with runs; does not hold on "
            f"{counts['does not hold']}; inconclusive on {counts['inconclusive']}."
        )
        if absent:
            summary += f" No runs at all for: {', '.join(absent)}."
        lines.append(summary)
        lines.append("")
        for c in recs:
            head = f"- {c['task']}: **{c['verdict']}**"
            if c["reason"]:
                head += f" ({c['reason']})"
            lines.append(head)
            for w in c["tests"]:
                lines.append(f"  - {_test_line(w, other)}")
        lines.append("")
    return "\n".join(lines)


# -- figures ----------------------------------------------------------------------


def plot_task_curves(
    task: str,
    task_groups: Mapping[str, Group],
    out_dir: str | Path,
    smooth: int = metrics.LAST_K,
    threshold: float | None = None,
) -> list[Path]:
    """Figures 3/4: every algorithm's mean curve and 95 % band, vs episodes and env steps.

    Writes ``curves_<task>_episodes.png`` and ``curves_<task>_steps.png``;
    ``threshold`` (the learning-speed threshold) is drawn as a dashed line.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    paths = []
    for xname, xlabel in (("episodes", "episode"), ("steps", "environment steps")):
        fig = Figure(figsize=(7.0, 4.4), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        for i, algo in enumerate(order_algos(task_groups)):
            g = task_groups[algo]
            rets = dict(enumerate(g.returns))
            if xname == "episodes":
                x, c = plots.curves_by_episode(rets, smooth)
            else:
                x, c = plots.curves_by_steps(rets, dict(enumerate(g.env_steps)), smooth)
            mean, lo, hi = metrics.band(c)
            color = f"C{i % 10}"
            ax.plot(x, mean, color=color, lw=1.6, label=f"{display_name(algo)} (n={g.n})")
            if g.n > 1:
                ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)
        if threshold is not None:
            ax.axhline(threshold, color="0.3", ls="--", lw=0.9, label=f"learning-speed threshold {threshold:.4g}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"return (running mean of {smooth} episodes)")
        ax.set_title(f"{TASK_TITLES.get(task, task)}: mean and 95 % CI band across seeds")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        fig.tight_layout()
        path = out_dir / f"curves_{task}_{xname}.png"
        tmp = path.with_name(f".{path.name}.tmp")
        fig.savefig(tmp, format="png")
        tmp.replace(path)
        paths.append(path)
    return paths


# -- everything -----------------------------------------------------------------


def compare(
    groups: Mapping[tuple[str, str], Group],
    fraction: float = 0.9,
    window: int = metrics.LAST_K,
    targets: Mapping[str, float] | None = None,
    baselines: Mapping[str, float] | None = None,
) -> dict:
    """Tables, learning speed and claims of all groups, as one JSON-ready dict."""
    if not groups:
        raise ValueError("no runs to compare")
    thresholds = task_thresholds(groups, fraction, targets, baselines)
    speed = learning_speed(groups, thresholds, window)
    tables = {m: metric_table(groups, m) for m in ("best", "last25_mean")}
    return {
        "tasks": order_tasks({e for e, _ in groups}),
        "algos": order_algos({a for _, a in groups}),
        "groups": {
            f"{e}/{a}": {
                "env": e,
                "algo": a,
                "n_seeds": g.n,
                "seeds": g.labels,
                "sources": g.sources,
                "episodes_per_seed": [int(r.size) for r in g.returns],
            }
            for (e, a), g in groups.items()
        },
        "table1_best": tables["best"],
        "table2_last25_mean": tables["last25_mean"],
        "paper": PAPER,
        "learning_speed": {"window": window, "thresholds": thresholds, "per_task": speed},
        "claims": evaluate_claims(groups, speed),
        "alpha": ALPHA,
    }


__all__ = [
    "ALGO_ORDER",
    "CLAIMS",
    "PAPER",
    "Group",
    "cell",
    "compare",
    "evaluate_claims",
    "format_cell",
    "jsonable",
    "learning_speed",
    "metric_table",
    "order_algos",
    "order_tasks",
    "plot_task_curves",
    "render_claims",
    "render_latex",
    "render_markdown",
    "render_speed_markdown",
    "task_thresholds",
    "time_to_threshold",
    "welch",
]
