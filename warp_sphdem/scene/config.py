"""Typed, validated scene configuration.

A scene file is TOML. Its tables map onto the dataclasses of :mod:`warp_sphdem.scene.schema`; every key is
checked here against the dataclass field it lands on: unknown keys (with a did-you-mean), wrong types,
values outside the physical range stated in the field's metadata, and choices. Errors raise
:class:`SceneError` whose message is one line naming the file, the dotted key and what is allowed.

Resolution presets live in ``[presets.<name>]`` as partial scene tables deep-merged over the base
before validation; command-line ``--set key.path=value`` overrides are merged last, through the same
checks.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import typing
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "SceneError",
    "field_spec",
    "from_dict",
    "to_dict",
    "deep_merge",
    "parse_override",
    "load_toml",
]


class SceneError(ValueError):
    """Bad scene input: a one-line message naming the file and key. The CLI turns it into exit code 2."""


def field_spec(default=dataclasses.MISSING, *, lo=None, hi=None, lo_open=False, hi_open=False,
               choices=None, unit="", doc="", length=None, default_factory=dataclasses.MISSING):
    """A dataclass field with validation metadata.

    ``lo``/``hi`` bound numbers (inclusive unless ``*_open``); ``choices`` restricts strings;
    ``length`` fixes the length of a list; ``unit`` is the SI unit shown in messages.
    """
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices, unit=unit, doc=doc,
                length=length)
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None and hi is not None:
        lb = "(" if meta.get("lo_open") else "["
        hb = ")" if meta.get("hi_open") else "]"
        return f"a number in {lb}{lo:g}, {hi:g}{hb}{unit}"
    if lo is not None:
        return f"a number {'>' if meta.get('lo_open') else '>='} {lo:g}{unit}"
    if hi is not None:
        return f"a number {'<' if meta.get('hi_open') else '<='} {hi:g}{unit}"
    return f"a number{unit}"


def _fail(src: str, key: str, msg: str):
    raise SceneError(f"{src}: {key}: {msg}")


def _check_number(src, key, value, meta, typ):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(src, key, f"expected {'an integer' if typ is int else 'a number'}, got {type(value).__name__} {value!r}")
    if typ is int and not float(value).is_integer():
        _fail(src, key, f"expected an integer, got {value!r}")
    if not math.isfinite(float(value)):
        _fail(src, key, f"expected a finite value, got {value!r}; allowed: {_range_text(meta)}")
    lo, hi = meta.get("lo"), meta.get("hi")
    v = float(value)
    bad = (lo is not None and (v < lo or (meta.get("lo_open") and v == lo))) or (
        hi is not None and (v > hi or (meta.get("hi_open") and v == hi)))
    if bad:
        _fail(src, key, f"{value!r} is out of range; allowed: {_range_text(meta)}")
    return typ(value)


def _convert(src: str, key: str, value: Any, typ: Any, meta: dict):
    origin = typing.get_origin(typ)
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            _fail(src, key, f"expected a table, got {type(value).__name__}")
        return from_dict(typ, value, src=src, prefix=key)
    if origin is list:
        (item,) = typing.get_args(typ)
        if not isinstance(value, list):
            _fail(src, key, f"expected a list, got {type(value).__name__} {value!r}")
        n = meta.get("length")
        if n is not None and len(value) != n:
            _fail(src, key, f"expected a list of {n} values, got {len(value)}")
        item_meta = dict(meta, length=None)
        return [_convert(src, f"{key}[{i}]", v, item, item_meta) for i, v in enumerate(value)]
    if typ is bool:
        if not isinstance(value, bool):
            _fail(src, key, f"expected true or false, got {value!r}")
        return value
    if typ in (int, float):
        return _check_number(src, key, value, meta, typ)
    if typ is str:
        if not isinstance(value, str):
            _fail(src, key, f"expected a string, got {type(value).__name__} {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            hint = difflib.get_close_matches(value, choices, n=1)
            dym = f" (did you mean '{hint[0]}'?)" if hint else ""
            _fail(src, key, f"'{value}' is not allowed{dym}; allowed: {', '.join(choices)}")
        return value
    raise TypeError(f"unsupported schema type {typ!r} at {key}")


def from_dict(cls, data: dict, *, src: str = "<scene>", prefix: str = ""):
    """Build dataclass ``cls`` from ``data``, validating every key (see module docstring)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in fields:
            hint = difflib.get_close_matches(k, list(fields), n=1)
            dym = f" (did you mean '{hint[0]}'?)" if hint else ""
            where = f"{prefix}.{k}" if prefix else k
            _fail(src, where, f"unknown key{dym}; allowed keys here: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(src, key, data[name], hints[name], dict(f.metadata))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            _fail(src, key, "missing required key")
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(src, prefix)
    return obj


def to_dict(obj) -> dict:
    """Dataclass tree to plain dict (TOML-serialisable)."""
    return dataclasses.asdict(obj)


def deep_merge(base: dict, over: dict) -> dict:
    """Tables merge recursively; every other value (lists included) is replaced."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_override(text: str) -> dict:
    """``a.b.c=VALUE`` to ``{"a": {"b": {"c": value}}}``; VALUE is parsed as TOML, else taken as a string."""
    if "=" not in text:
        raise SceneError(f"--set: '{text}' is not of the form key.path=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not p for p in key.split(".")):
        raise SceneError(f"--set: '{text}' has an empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    out: dict = {}
    cur = out
    parts = key.split(".")
    for p in parts[:-1]:
        cur[p] = {}
        cur = cur[p]
    cur[parts[-1]] = value
    return out


def load_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SceneError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise SceneError(f"{path}: is a directory, expected a scene .toml file") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{path}: not valid TOML: {e}") from None
