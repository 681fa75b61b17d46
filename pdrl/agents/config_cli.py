"""An argparse parser generated from a frozen config dataclass; help text from the field docstrings.

Supported field types: bool (``--x/--no-x``), int, float, str, ``Literal[...]`` and enums (choices),
``X | None`` (default None), ``tuple[int, ...]`` (several values) and nested dataclasses
(their fields become an argument group, names unprefixed, so they must be unique).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import enum
import inspect
import textwrap
import types
import typing
from typing import Any, Literal


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (the string literal right after each annotated field)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        body = tree.body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:], strict=False):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_dataclass_arguments(parser: argparse.ArgumentParser | Any, cls: type) -> None:
    """Add one option per field of ``cls`` (recursively for nested dataclasses)."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        tp, optional = _unwrap_optional(hints[f.name])
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            group = parser.add_argument_group(f"{f.name} options", docs.get(f.name) or (tp.__doc__ or "").strip())
            add_dataclass_arguments(group, tp)
            continue
        default = f.default if f.default is not dataclasses.MISSING else None
        doc = docs.get(f.name)
        if not doc:
            raise TypeError(f"{cls.__name__}.{f.name} has no docstring; every config field needs help text")
        shown = "" if default in (None, "") else f" [default: {default}]"
        help_text = f"{doc}{shown}".replace("%", "%%")
        kw: dict[str, Any] = dict(dest=f.name, default=argparse.SUPPRESS, help=help_text)
        if tp is bool:
            parser.add_argument(_flag(f.name), action=argparse.BooleanOptionalAction, **kw)
        elif typing.get_origin(tp) is Literal:
            choices = list(typing.get_args(tp))
            parser.add_argument(_flag(f.name), choices=choices, type=type(choices[0]), **kw)
        elif isinstance(tp, type) and issubclass(tp, enum.Enum):
            parser.add_argument(_flag(f.name), choices=[m.value for m in tp], type=str, **kw)
        elif typing.get_origin(tp) is tuple:
            item = typing.get_args(tp)[0]
            parser.add_argument(_flag(f.name), nargs="+", type=item, metavar="N", **kw)
        elif tp in (int, float, str):
            parser.add_argument(_flag(f.name), type=tp, metavar=f.name.split("_")[-1].upper(), **kw)
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: unsupported config type {tp!r}")


def build_dataclass(cls: type, values: dict[str, Any]) -> Any:
    """An instance of ``cls`` from a flat ``{field: value}`` mapping (nested dataclasses filled in)."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            nested = values.get(f.name)
            kwargs[f.name] = nested if dataclasses.is_dataclass(nested) else build_dataclass(tp, values)
        elif f.name in values:
            v = values[f.name]
            kwargs[f.name] = tuple(v) if typing.get_origin(tp) is tuple and v is not None else v
    return cls(**kwargs)


def to_dict(cfg: Any) -> dict[str, Any]:
    """JSON-friendly nested dict of a config."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Inverse of ``to_dict`` (unknown keys are an error naming them)."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown config keys {unknown}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        tp, _ = _unwrap_optional(hints[f.name])
        v = data[f.name]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp) and isinstance(v, dict):
            v = from_dict(tp, v)
        elif typing.get_origin(tp) is tuple and v is not None:
            v = tuple(v)
        kwargs[f.name] = v
    return cls(**kwargs)
