"""Mutation testing of the core maths: how many of mutmut's mutants of each module the tests kill.

    nice -n 19 python -m benchmarks.mutation rpsr_jax/agents/replay.py --time-cap 1800   # writes --out
    python -m benchmarks.mutation --record       # RESULTS.md's section from --out
    python -m benchmarks.mutation --list         # the modules and the tests run on each one's mutants

Not a CI gate: every module takes hours on a 2-core CPU. For each module named (default: all
of MODULE_TESTS), in a scratch copy of this checkout (its git-tracked files as they are in the
working tree), mutmut (the ``test`` extra) mutates that module alone and runs, on each mutant,
the module's tests in MODULE_TESTS that reach the mutated function (mutmut's own per-function
selection from one instrumented run of them). Each mutant runs in a fresh process
(``process_isolation = "spawn"``), so JAX traces the mutated code afresh, with the checkout's
JAX compilation cache (``RPSR_JAX_CACHE_DIR``, read by tests/conftest.py): unchanged programs
load, mutated ones compile. A module still running at ``--time-cap`` seconds is stopped and
its mutants not yet run are counted as unchecked. Survivors argued equivalent (the same
results by construction) in benchmarks/mutation_equivalents.toml, ``[module]`` tables of
``mutant = "reason"``, are listed with their reason and left out of the score.

Writes JSON (``--out``): per module the counts by mutmut status and every survivor's diff.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib

from benchmarks._results import code_version, machine

SECTION = "## Mutation testing"
OUT = "benchmarks/results/mutation.json"
EQUIVALENTS = "benchmarks/mutation_equivalents.toml"

# The tests run on each module's mutants: those that exercise it, default suite and opt-in alike.
MODULE_TESTS = {
    "rpsr_jax/psr/filter.py": ["tests/psr/test_filter.py", "tests/psr/test_api.py"],
    "rpsr_jax/psr/readout.py": ["tests/psr/test_api.py"],
    "rpsr_jax/psr/regression.py": ["tests/psr/test_fit.py", "tests/psr/test_api.py"],
    "rpsr_jax/psr/bptt.py": ["tests/psr/test_fit.py", "tests/psr/test_api.py"],
    "rpsr_jax/psr/linalg.py": ["tests/psr/test_filter.py"],
    "rpsr_jax/psr/features.py": ["tests/psr/test_features.py", "tests/psr/test_fit.py"],
    "rpsr_jax/agents/dqn.py": ["tests/agents/test_dqn.py", "tests/agents/test_terminal_flags.py"],
    "rpsr_jax/agents/replay.py": ["tests/agents/test_replay.py", "tests/agents/test_terminal_flags.py"],
    "rpsr_jax/agents/dqn_agent.py": [
        "tests/agents/test_dqn_agent.py",
        "tests/agents/test_terminal_flags.py",
        "tests/agents/test_rpsr_dqn.py",
    ],
    "rpsr_jax/agents/sequence_replay.py": ["tests/agents/test_drqn.py", "tests/agents/test_terminal_flags.py"],
}
# mutmut's statuses, in the table's order; "timeout" counts as killed in mutmut's own score, here apart.
STATUSES = ("killed", "survived", "timeout", "suspicious", "no tests", "segfault", "not checked")


def _config(module: str, tests: list[str]) -> str:
    quote = lambda xs: "[" + ", ".join(json.dumps(x) for x in xs) + "]"  # noqa: E731
    return "\n".join(
        [
            "",
            "[tool.mutmut]",
            'source_paths = ["rpsr_jax"]',
            f"only_mutate = {quote([module])}",
            f"pytest_add_cli_args_test_selection = {quote(tests)}",
            'pytest_add_cli_args = ["-p", "no:cacheprovider", "-x", "-q"]',
            'process_isolation = "spawn"',
            "",
        ]
    )


def _scratch(checkout: str, module: str) -> str:
    """A copy of the checkout's tracked files with a [tool.mutmut] table for ``module`` added."""
    work = tempfile.mkdtemp(prefix="mutation-")
    files = subprocess.run(["git", "-C", checkout, "ls-files", "-z"], capture_output=True, check=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        src = os.path.join(checkout, rel)
        if os.path.isfile(src):
            os.makedirs(os.path.dirname(os.path.join(work, rel)) or work, exist_ok=True)
            shutil.copy2(src, os.path.join(work, rel))
    with open(os.path.join(work, "pyproject.toml"), "a") as f:
        f.write(_config(module, MODULE_TESTS[module]))
    return work


def _mutmut(work: str, *args: str, timeout: float | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mutmut", *args], cwd=work, capture_output=True, text=True, timeout=timeout
    )


def run_module(module: str, checkout: str, time_cap: float, max_children: int) -> dict:
    work = _scratch(checkout, module)
    env_cache = os.path.abspath(os.path.join(checkout, ".jax_cache"))
    os.environ.setdefault("RPSR_JAX_CACHE_DIR", env_cache)
    t0 = time.time()
    proc = subprocess.Popen(
        [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children)],
        cwd=work,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        proc.wait(timeout=time_cap)
        capped = False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 15)  # mutmut and the test processes it started
        proc.wait()
        capped = True
    seconds = time.time() - t0
    status = {}
    for line in _mutmut(work, "results", "--all", "true").stdout.splitlines():
        name, sep, st = line.strip().rpartition(": ")
        if sep and name.startswith("rpsr_jax."):
            status[name] = st.strip()
    survivors = {}
    for name, st in sorted(status.items()):
        if st == "survived":
            diff = _mutmut(work, "show", name).stdout
            survivors[name] = "\n".join(
                ln for ln in diff.splitlines() if ln[:1] in "-+" and ln[:3] not in ("---", "+++")
            )
    shutil.rmtree(work, ignore_errors=True)
    counts = {s: sum(1 for v in status.values() if v == s) for s in STATUSES}
    other = len(status) - sum(counts.values())
    return dict(
        module=module,
        tests=MODULE_TESTS[module],
        mutants=len(status),
        counts=counts,
        other=other,
        seconds=round(seconds, 1),
        capped=capped,
        survivors=survivors,
    )


def load_equivalents(path: str = EQUIVALENTS) -> dict:
    if not os.path.exists(path):
        return {}
    with open(path, "rb") as f:
        return tomllib.load(f)


def table(res: dict, equivalents: dict) -> list[str]:
    lines = [
        "| module | mutants | killed | survived | timed out | not checked | equivalent | killed of non-equivalent |",
        "|---|---|---|---|---|---|---|---|",
    ]
    details = []
    for m in res["modules"]:
        c, eq = m["counts"], equivalents.get(m["module"], {})
        argued = [n for n in m["survivors"] if n in eq]
        checked = c["killed"] + c["survived"] + c["timeout"]
        score = (c["killed"] + c["timeout"]) / max(checked - len(argued), 1)
        cap = " (stopped at the time cap)" if m["capped"] else ""
        lines.append(
            f"| `{m['module']}`{cap} | {m['mutants']} | {c['killed']} | {c['survived']} | {c['timeout']} | "
            f"{c['not checked']} | {len(argued)} | {100 * score:.0f} % |"
        )
        for name, diff in m["survivors"].items():
            reason = eq.get(name, "not argued: a test to add")
            details += [f"* `{name}`: {reason}", "", "  ```diff", *["  " + d for d in diff.splitlines()], "  ```"]
    return lines + ([""] + ["Survivors:", ""] + details if details else [])


def record(path: str) -> None:
    from benchmarks._results import provenance, write_section

    res = json.load(open(path))
    mods = ", ".join(f"`{m['module']}` {m['seconds']:.0f} s" for m in res["modules"])
    write_section(
        SECTION,
        [
            provenance(res["meta"], path) + f" Modules run: {mods}.",
            "mutmut's mutants of each module, each run in a fresh process on the module's tests that reach the "
            "mutated function (`benchmarks/mutation.py` lists them); timeouts count as killed in the score. "
            "Survivors argued equivalent are in `benchmarks/mutation_equivalents.toml` and out of the score. "
            "Not a CI gate: all modules take hours on this machine.",
            "",
            *table(res, load_equivalents()),
        ],
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("modules", nargs="*", help="modules to mutate (default: every one in MODULE_TESTS)")
    ap.add_argument("--out", default=OUT)
    ap.add_argument("--time-cap", type=float, default=4 * 3600, help="seconds per module before it is stopped")
    ap.add_argument("--max-children", type=int, default=os.cpu_count() or 2, help="mutants run at once")
    ap.add_argument("--list", action="store_true", help="print the module -> tests mapping and exit")
    ap.add_argument("--record", action="store_true", help="only write RESULTS.md's section from --out")
    args = ap.parse_args(argv)
    if args.list:
        for m, tests in MODULE_TESTS.items():
            print(m, "<-", " ".join(tests))
        return
    if args.record:
        record(args.out)
        return
    unknown = [m for m in args.modules if m not in MODULE_TESTS]
    if unknown:
        ap.error(f"modules not in MODULE_TESTS: {unknown}; choose from {sorted(MODULE_TESTS)}")
    checkout = os.path.abspath(".")
    meta = dict(
        command="python -m benchmarks.mutation " + " ".join(argv if argv is not None else sys.argv[1:]),
        machine=machine(),
        jax=__import__("jax").__version__,
        commit=code_version(checkout),
        date=datetime.date.today().isoformat(),
        mutmut=__import__("importlib.metadata").metadata.version("mutmut"),
    )
    modules = []
    for module in args.modules or list(MODULE_TESTS):
        modules.append(run_module(module, checkout, args.time_cap, args.max_children))
        res = dict(meta=meta, modules=modules)
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
        print("\n".join(table(res, load_equivalents())))


if __name__ == "__main__":
    main()
