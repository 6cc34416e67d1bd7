"""The scenario schema as a Markdown table: ``python -m toro_balance.docs_schema [OUT]``.

One row per key of :class:`config.Scenario` (dotted; ``[]`` marks the items of a list),
with its type, default, unit, allowed values and the source of the default, walked from
the dataclasses themselves and their declared :class:`config.Spec` (``config.PLANT_SPECS``
for Drake's ``MultibodyPlantConfig``), the same declaration the validation reads, so
the table cannot drift from the code (``tests/test_docs.py`` compares it with
``docs/schema.md``).
"""

from __future__ import annotations

import dataclasses as dc
import sys
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .config import PLANT_SPECS, Scenario, Spec, spec_of

HEADER = """# The scenario schema

Every key a scenario file, a robot's settings file or `--set` may give, with its type,
default, unit, allowed values (for a list: each item; `size` its length) and where the
default comes from (generated from the declarations in `toro_balance/config.py` by
`python -m toro_balance.docs_schema`, which are also what the validation checks; a test
keeps it current). Every number must also be finite. `[]` marks the items of a list,
addressed on the command line as `key[NAME]` or `key[N]`. How the files combine:
[scenarios](scenarios.md); the checks across fields: [robustness](robustness.md#bad-input).

| key | type | default | unit | allowed | source |
|---|---|---|---|---|---|
"""


def _type_name(t: Any) -> str:
    origin = typing.get_origin(t)
    if origin is None:
        return getattr(t, "__name__", str(t))
    args = ", ".join(_type_name(a) for a in typing.get_args(t))
    return f"{getattr(origin, '__name__', str(origin))}[{args}]"


def _default(f: dc.Field) -> Any:
    if f.default is not dc.MISSING:
        return f.default
    if f.default_factory is not dc.MISSING:
        return f.default_factory()
    return None


def _allowed(spec: Spec | None) -> str:
    if spec is None:
        return ""
    text = spec.range_text()
    if spec.size is not None:
        text = f"size {spec.size}" + (f", each {text}" if text else "")
    return text


def rows(cls: Any = Scenario, prefix: str = "", obj: Any = None) -> Iterator[tuple[str, ...]]:
    """(dotted key, type, default, unit, allowed, source) of every leaf of ``cls`` (whose
    defaults, for one of Drake's structs, are those of ``obj``: a scenario's plant is
    not ``MultibodyPlantConfig()``)."""
    if dc.is_dataclass(cls):
        hints = typing.get_type_hints(cls)
        fields = [(f.name, hints[f.name], _default(f), spec_of(f)) for f in dc.fields(cls)]
    else:  # Drake's config structs list their __fields__
        obj = cls() if obj is None else obj
        fields = [
            (f.name, f.type, getattr(obj, f.name), PLANT_SPECS.get(f.name)) for f in cls.__fields__
        ]
    for name, t, default, spec in fields:
        key = prefix + name
        item = typing.get_args(t)[0] if typing.get_origin(t) is list else None
        if dc.is_dataclass(t):
            yield from rows(t, key + ".")
        elif hasattr(t, "__fields__"):
            yield from rows(t, key + ".", default)
        elif item is not None and dc.is_dataclass(item):
            yield key, f"list of {item.__name__}", repr(default) if default else "[]", "", "", ""
            yield from rows(item, key + "[].")
        else:
            unit = spec.unit if spec else ""
            source = spec.source if spec else ""
            yield key, _type_name(t), repr(default), unit, _allowed(spec), source


def table() -> str:
    def cell(x: str) -> str:
        return x.replace("|", "/")

    body = "".join(
        f"| `{k}` | {cell(t)} | `{cell(d)}` | {u} | {cell(a)} | {src} |\n"
        for k, t, d, u, a, src in rows()
    )
    return HEADER + body


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else "docs/schema.md")
    out.write_text(table())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
