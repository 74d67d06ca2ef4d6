"""Reading an input file (scenario, campaign, equivalent mutants, bus configuration, manifest) into its typed
model (pydantic): the file checked before it is read (a regular file, at most :data:`MAX_BYTES`, UTF-8, its
tables at most :data:`MAX_DEPTH` deep), then validated whole, and the first error said as one line naming the
file and the key, with a near miss for a misspelt key, bounded in length (:data:`MAX_MESSAGE`).

The models' JSON Schemas (``bench schema``) are what editors use: a shipped TOML file declares its own with
taplo's ``#:schema`` directive on its first line.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import pydantic
from pydantic import BaseModel, ConfigDict
from pydantic_core import PydanticCustomError, core_schema

from bench.errors import ScenarioError

MAX_BYTES = 1 << 20  # an input file is a page of text: 1 MiB is far beyond any
MAX_DEPTH = 12  # tables within tables (a scenario's deepest: variant.NAME.sensor.x.cross_axis)
MAX_MESSAGE = 400  # characters of one error line
MAX_VALUE = 60  # characters of a bad value quoted in it

M = TypeVar("M", bound=BaseModel)

STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True, populate_by_name=True)


def quoted(value: Any) -> str:
    """``repr(value)``, cut to :data:`MAX_VALUE` characters."""
    text = repr(value)
    return text if len(text) <= MAX_VALUE else text[: MAX_VALUE - 5] + "...'" if text[0] == "'" else text[:MAX_VALUE]


def bounded(message: str) -> str:
    return message if len(message) <= MAX_MESSAGE else message[: MAX_MESSAGE - 3] + "..."


# ---------------------------------------------------------------- the file itself


def read_text(path: Path, what: str) -> str:
    """The text of ``path``: a regular file of at most MAX_BYTES, UTF-8; ScenarioError naming it otherwise."""
    try:
        st = path.stat()
    except OSError as exc:
        raise ScenarioError(bounded(f"{path}: cannot read: {exc.strerror}")) from None
    if not path.is_file():
        raise ScenarioError(bounded(f"{path}: not a regular file (expected {what})"))
    if st.st_size > MAX_BYTES:
        raise ScenarioError(bounded(f"{path}: {st.st_size} bytes, expected {what} of at most {MAX_BYTES}"))
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(bounded(f"{path}: cannot read: {exc.strerror}")) from None
    if len(raw) > MAX_BYTES:
        raise ScenarioError(bounded(f"{path}: more than {MAX_BYTES} bytes, expected {what}"))
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(bounded(f"{path}: not UTF-8 text (byte {exc.start}): expected {what}")) from None


def depth(value: Any) -> int:
    """How deep tables and arrays nest in ``value`` (a scalar is 0), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if d > MAX_DEPTH:
            break
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def _shallow(data: Any, source: str) -> None:
    if depth(data) > MAX_DEPTH:
        raise ScenarioError(bounded(f"{source}: tables nested more than {MAX_DEPTH} deep"))


def read_toml(path: Path, what: str = "a TOML file") -> dict[str, Any]:
    text = read_text(path, what)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(bounded(f"{path}: not valid TOML: {exc}")) from None
    except RecursionError:
        raise ScenarioError(bounded(f"{path}: tables nested more than {MAX_DEPTH} deep")) from None
    _shallow(data, str(path))
    return data


def read_json(path: Path, what: str = "a JSON file") -> Any:
    text = read_text(path, what)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(bounded(f"{path}: not valid JSON ({exc}): expected {what}")) from None
    except RecursionError:
        raise ScenarioError(bounded(f"{path}: nested more than {MAX_DEPTH} deep")) from None
    _shallow(data, str(path))
    return data


# ---------------------------------------------------------------- typed values


@dataclass(frozen=True)
class OneOf:
    """A string that is one of ``names`` (``Annotated[str, OneOf(...)]``): an ``enum`` in the JSON Schema."""

    names: tuple[str, ...]

    def _check(self, v: str) -> str:
        if v not in self.names:
            raise PydanticCustomError("one_of", "expected one of {names}", {"names": ", ".join(self.names)})
        return v

    def __get_pydantic_core_schema__(self, source: Any, handler: pydantic.GetCoreSchemaHandler) -> Any:
        return core_schema.no_info_after_validator_function(self._check, handler(source))

    def __get_pydantic_json_schema__(self, cs: Any, handler: pydantic.GetJsonSchemaHandler) -> Any:
        out = handler(cs)
        out["enum"] = list(self.names)
        return out


@dataclass(frozen=True)
class Named:
    """A name or id that goes into file names, XML and HTML: letters, digits, '_', '-', '.', at most ``longest``
    characters, beginning with a letter or digit."""

    longest: int = 64
    PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.-]*"

    def check(self, v: str) -> str:
        if not (len(v) <= self.longest and re.fullmatch(self.PATTERN, v)):
            raise PydanticCustomError(
                "named",
                "expected a name of letters, digits, '_', '-' or '.' (at most {n} characters, no '..')",
                {"n": self.longest},
            )
        if ".." in v:
            raise PydanticCustomError("named", "expected a name without '..'", {})
        return v

    def __get_pydantic_core_schema__(self, source: Any, handler: pydantic.GetCoreSchemaHandler) -> Any:
        return core_schema.no_info_after_validator_function(self.check, handler(source))

    def __get_pydantic_json_schema__(self, cs: Any, handler: pydantic.GetJsonSchemaHandler) -> Any:
        out = handler(cs)
        out.update(pattern=f"^{self.PATTERN}$", maxLength=self.longest)
        return out


# ---------------------------------------------------------------- validation and its messages


def _fields_at(model: Any, loc: tuple[str | int, ...]) -> list[str] | None:
    """The keys the table at ``loc`` of ``model`` takes (None where it is not a model's table)."""
    t: Any = model
    for part in loc:
        t = _inner(t)
        if isinstance(part, int):
            args = typing.get_args(t)
            t = args[0] if args else None
        elif isinstance(t, type) and issubclass(t, BaseModel):
            f = next((f for n, f in t.model_fields.items() if (f.alias or n) == part), None)
            t = None if f is None else f.annotation
        elif typing.get_origin(t) is dict:
            t = typing.get_args(t)[1]
        else:
            return None
    t = _inner(t)
    if isinstance(t, type) and issubclass(t, BaseModel):
        return [f.alias or n for n, f in t.model_fields.items()]
    return None


def _inner(t: Any) -> Any:
    """``X`` of ``X | None``, ``Annotated[X, ...]``."""
    while True:
        origin = typing.get_origin(t)
        if origin is typing.Annotated:
            t = typing.get_args(t)[0]
        elif origin in (typing.Union, types.UnionType):
            rest = [a for a in typing.get_args(t) if a is not type(None)]
            if len(rest) != 1:
                return t
            t = rest[0]
        else:
            return t


def _key(loc: tuple[str | int, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _at(data: Any, loc: tuple[str | int, ...]) -> Any:
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


TYPE_WORDS = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "a whole number",
    "int_parsing": "a whole number",
    "int_from_float": "a whole number",
    "string_type": "a string",
    "bool_type": "true or false",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "list_type": "an array",
    "tuple_type": "an array",
}


def _message(err: Any, model: type[BaseModel], data: Any) -> tuple[str, str]:
    """(key, what is wrong) for one pydantic error."""
    loc = tuple(err["loc"])
    kind, ctx, got = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "missing":
        key, table = loc[-1], _at(data, loc[:-1])
        hint = ""
        if isinstance(key, str) and isinstance(table, dict):
            known = set(_fields_at(model, loc[:-1]) or [])
            unknown = [k for k in table if isinstance(k, str) and k not in known]
            stem = key.rsplit("_", 1)[0]
            same_stem = [k for k in unknown if k.startswith(stem + "_") or k == stem]
            near = difflib.get_close_matches(key, unknown, n=1)
            if same_stem:
                hint = (
                    f" (the table has an unknown key {quoted(same_stem[0])}: the unit is part of the name, "
                    f"expected {key})"
                )
            elif near:
                hint = f" (the table has an unknown key {quoted(near[0])}: did you mean {key}?)"
        return _key(loc), "missing" + hint
    if kind == "extra_forbidden":
        fields = _fields_at(model, loc[:-1]) or []
        near = difflib.get_close_matches(str(loc[-1]), fields, n=1)
        hint = f"did you mean {near[0]!r}? " if near else ""
        return _key(loc), bounded(f"unknown key ({hint}expected one of {', '.join(fields) or 'nothing'})")
    if kind in TYPE_WORDS:
        return _key(loc), f"expected {TYPE_WORDS[kind]}, but got {quoted(got)}"
    if kind == "finite_number":
        return _key(loc), f"expected a finite number, but got {quoted(got)}"
    bounds = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
    if kind in bounds:
        limit = next(iter(ctx.values()))
        if kind == "greater_than" and limit == 0:
            return _key(loc), f"expected a positive number, but got {quoted(got)}"
        return _key(loc), f"expected a number {bounds[kind]} {limit:g}, but got {quoted(got)}"
    if kind == "string_pattern_mismatch":
        return _key(loc), f"expected a string matching {ctx.get('pattern')}, but got {quoted(got)}"
    if kind in ("one_of", "named"):
        return _key(loc), f"{err['msg']}, but got {quoted(got)}"
    if kind in ("too_short", "too_long"):
        if 3 in (ctx.get("min_length"), ctx.get("max_length")) and isinstance(got, list):
            return _key(loc), f"expected three numbers [x, y, z], but got {quoted(got)}"
        return _key(loc), f"{err['msg'].rstrip('.').lower()}, but got {quoted(got)}"
    if kind == "value_error":
        text = str(ctx.get("error", err["msg"]))
        key, sep, rest = text.partition(": ")
        if sep and re.fullmatch(r"[a-z_]+", key):  # a validator's message about one key of its table
            return _key((*loc, key)), rest
        return _key(loc), text
    return _key(loc), f"{err['msg']}, but got {quoted(got)}"


def validate(model: type[M], data: Any, source: str) -> M:
    """``data`` as a ``model``; ScenarioError "SOURCE: KEY: what is wrong" (the first error) otherwise."""
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        errors = sorted(exc.errors(include_url=False), key=lambda e: e["type"] == "extra_forbidden")
        key, what = _message(errors[0], model, data)
        raise ScenarioError(bounded(f"{source}: {key}: {what}" if key else f"{source}: {what}")) from None


def schema(model: type[BaseModel], title: str) -> dict[str, Any]:
    """The JSON Schema of ``model`` (draft 2020-12), as ``bench schema`` writes it."""
    out = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title}
    out |= model.model_json_schema(by_alias=True, mode="validation")
    return out


def finite_or(value: float | None, default: float = math.inf) -> float:
    """A bound a file may leave out (``None``: none, ``default``)."""
    return default if value is None else value
