"""docs/configuration.md is generated from the config schema and must match it."""

import dataclasses

from experiments import make_config_doc
from rpsr_jax.train import config as C


def test_configuration_doc_is_current():
    want = make_config_doc.render()
    have = make_config_doc.DOC.read_text() if make_config_doc.DOC.exists() else ""
    assert have == want, f"docs/configuration.md is out of date: run `{make_config_doc.COMMAND}`"


def _leaves(cls, prefix):
    for f in dataclasses.fields(cls):
        t = C._hints(cls)[f.name]
        if dataclasses.is_dataclass(t):
            if f.name != "algo":
                yield from _leaves(t, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", cls, f


def test_every_option_has_help_and_is_in_the_doc():
    text = make_config_doc.render()
    options = list(_leaves(C.ExperimentConfig, ""))
    for entry in C.ALGORITHMS.values():
        options += [o for o in _leaves(entry.config, "algo.") if o[0] != "algo.name"]
    for dotted, cls, f in options:
        assert f.metadata.get("help"), f"{cls.__name__}.{f.name} has no help"
        assert f"| `{dotted}` |" in text, dotted
    for name in C.ALGO_NAMES:
        assert f"| `{name}` |" in text
