"""benchmarks/mutation.py's table: argued equivalents leave the score, other survivors stay in it."""

from benchmarks import mutation


def _res(survivors):
    counts = dict.fromkeys(mutation.STATUSES, 0)
    counts.update(killed=8, survived=len(survivors), timeout=1)
    m = dict(module="rpsr_jax/agents/replay.py", mutants=9 + len(survivors), counts=counts, capped=False)
    return dict(modules=[dict(m, survivors=survivors)])


def test_equivalents_leave_the_score_and_unargued_survivors_are_listed():
    res = _res({"m.a": "-    x = 1\n+    x = 2", "m.b": "-    y\n+    z"})
    lines = mutation.table(res, {"rpsr_jax/agents/replay.py": {"m.a": "same result by construction"}})
    assert lines[2] == "| `rpsr_jax/agents/replay.py` | 11 | 8 | 2 | 1 | 0 | 1 | 90 % |"  # 9 of 10
    text = "\n".join(lines)
    assert "`m.a`: same result by construction" in text and "`m.b`: not argued: a test to add" in text
    assert "  +    x = 2" in text
    assert mutation.table(res, {})[2].endswith("| 0 | 82 % |")  # 9 of 11


def test_every_listed_module_has_tests_that_exist():
    import os

    assert len(mutation.MODULE_TESTS) == 10
    for module, tests in mutation.MODULE_TESTS.items():
        assert os.path.isfile(module), module
        assert tests and all(os.path.isfile(t) for t in tests), (module, tests)
