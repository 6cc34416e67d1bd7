"""The scenario schema as a Markdown table: ``python -m toro_balance.docs_schema [OUT]``.

One row per key of :class:`config.Scenario` (dotted; ``[]`` marks the items of a list),
with its type and default, walked from the dataclasses themselves (and Drake's
``MultibodyPlantConfig`` for ``plant``), so the table cannot drift from the code
(``tests/test_docs.py`` compares it with ``docs/schema.md``). Ranges and units are in
the field comments of ``toro_balance/config.py``.
"""

from __future__ import annotations

import dataclasses as dc
import sys
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .config import Scenario

HEADER = """# The scenario schema

Every key a scenario file, a robot's settings file or `--set` may give, with its type
and default (generated from `toro_balance/config.py` by `python -m
toro_balance.docs_schema`; a test keeps it current). `[]` marks the items of a list,
addressed on the command line as `key[NAME]` or `key[N]`. How the files combine:
[scenarios](scenarios.md).

| key | type | default |
|---|---|---|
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


def rows(cls: Any = Scenario, prefix: str = "") -> Iterator[tuple[str, str, str]]:
    """(dotted key, type, default) of every leaf of ``cls``."""
    if dc.is_dataclass(cls):
        hints = typing.get_type_hints(cls)
        fields = [(f.name, hints[f.name], _default(f)) for f in dc.fields(cls)]
    else:  # Drake's config structs list their __fields__
        obj = cls()
        fields = [(f.name, f.type, getattr(obj, f.name)) for f in cls.__fields__]
    for name, t, default in fields:
        key = prefix + name
        item = typing.get_args(t)[0] if typing.get_origin(t) is list else None
        if dc.is_dataclass(t) or hasattr(t, "__fields__"):
            yield from rows(t, key + ".")
        elif item is not None and dc.is_dataclass(item):
            yield key, f"list of {item.__name__}", repr(default) if default else "[]"
            yield from rows(item, key + "[].")
        else:
            yield key, _type_name(t), repr(default)


def table() -> str:
    body = "".join(
        f"| `{k}` | {t.replace('|', '/')} | `{d.replace('|', '/')}` |\n" for k, t, d in rows()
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
