"""Field docs for ``help()``: each NamedTuple field's docstring from its class's ``Attributes:`` section."""

from __future__ import annotations

import inspect


def attribute_docs(cls) -> dict[str, str]:
    """``{name: text}`` of the ``Attributes:`` section of ``cls``'s docstring (Google style)."""
    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return out
    indent, name = None, None
    for line in lines[start + 1 :]:
        if not line.strip():
            continue
        lead = len(line) - len(line.lstrip())
        if lead == 0:  # the section ended
            break
        if indent is None:
            indent = lead
        if lead == indent and ":" in line:
            name, text = line.strip().split(":", 1)
            name = name.split(" ")[0]
            out[name] = text.strip()
        elif name is not None:
            out[name] += " " + line.strip()
    return out


def document_fields(cls):
    """Give each field of the NamedTuple ``cls`` its ``Attributes:`` line as ``__doc__``; returns ``cls``.

    Without it ``help()`` shows "Alias for field number N". Raises if a field is undocumented.
    """
    docs = attribute_docs(cls)
    missing = [f for f in cls._fields if f not in docs]
    if missing:
        raise AssertionError(f"{cls.__name__}: fields without an Attributes entry: {missing}")
    for f in cls._fields:
        getattr(cls, f).__doc__ = docs[f]
    return cls
