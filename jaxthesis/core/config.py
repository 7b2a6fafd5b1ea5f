"""One typed config mechanism for every study.

A study's config is a frozen dataclass whose fields are declared with :func:`param`: a default,
a one-line help text (it becomes ``--help``), and the allowed values (``choices``, or a numeric
range). :func:`validate` checks every field and names the bad one with what is allowed, before
any work starts; a config class may add cross-field rules in a ``check(self)`` method that raises
:class:`ConfigError`.

Fields whose default is a tuple are lists on the command line (``--C 1 16 64``): those are the
sweep axes, and each element is checked against the field's rule.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import numbers
import types
import typing
from collections.abc import Sequence
from typing import Any


class ConfigError(ValueError):
    """A config value outside what its field allows. The message names the field."""


def param(
    default: Any,
    help: str,
    *,
    choices: Sequence[Any] | None = None,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
    unique: bool = False,
) -> Any:
    """Declares a config field with its help text and its allowed values.

    Args:
        default: the default value (a tuple for list-valued sweep fields);
            ``dataclasses.MISSING`` for a field the caller must give.
        help: one line for ``--help``.
        choices: the allowed values, if the field is an enumeration.
        low, high: the allowed numeric range; ``None`` leaves that side open.
        low_inclusive, high_inclusive: whether the range includes its ends.
        unique: a list field (a sweep axis) whose values may appear only once.
    """
    meta = {
        "help": help,
        "choices": tuple(choices) if choices is not None else None,
        "low": low,
        "high": high,
        "low_inclusive": low_inclusive,
        "high_inclusive": high_inclusive,
        "unique": unique,
    }
    return dataclasses.field(default=default, metadata=meta)


def _allowed_text(meta: dict) -> str:
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    parts = []
    if meta["low"] is not None:
        parts.append((">= " if meta["low_inclusive"] else "> ") + str(meta["low"]))
    if meta["high"] is not None:
        parts.append(("<= " if meta["high_inclusive"] else "< ") + str(meta["high"]))
    return " and ".join(parts) if parts else "any value"


_UNSET = "none"  # what an optional field's option takes to set it back to None
_NOT_GIVEN = object()


def _optional(field_type: Any) -> bool:
    """Whether a field annotation such as ``float | None`` allows None."""
    return (typing.get_origin(field_type) in (typing.Union, types.UnionType)
            and type(None) in typing.get_args(field_type))


def _none_or(elem_type: type):
    """An argparse type for an optional field: ``none`` is None, anything else ``elem_type``."""
    def parse(text: str):
        return None if text.lower() == _UNSET else elem_type(text)
    parse.__name__ = elem_type.__name__  # argparse names the type in its error message
    return parse


def _element_type(field_type: Any) -> tuple[type, bool]:
    """Returns (element type, is_list) for a field annotation such as ``tuple[int, ...]``."""
    origin = typing.get_origin(field_type)
    if origin is tuple:
        return typing.get_args(field_type)[0], True
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(field_type) if a is not type(None)]
        return _element_type(args[0])
    return field_type, False


def _check_value(name: str, value: Any, elem_type: type, meta: dict) -> None:
    if elem_type is bool:
        ok_type = isinstance(value, bool)
    elif elem_type is int:  # numpy's integers too (sizes read off arrays)
        ok_type = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    elif elem_type is float:
        ok_type = isinstance(value, numbers.Real) and not isinstance(value, bool)
        ok_type = ok_type and math.isfinite(value)
    else:
        ok_type = isinstance(value, elem_type)
    if not ok_type:
        raise ConfigError(f"{name}: {value!r} is not a valid {elem_type.__name__}")
    if meta["choices"] is not None and value not in meta["choices"]:
        raise ConfigError(f"{name}: {value!r} is not allowed; expected {_allowed_text(meta)}")
    low, high = meta["low"], meta["high"]
    too_low = low is not None and (value < low if meta["low_inclusive"] else value <= low)
    too_high = high is not None and (value > high if meta["high_inclusive"] else value >= high)
    if too_low or too_high:
        raise ConfigError(f"{name}: {value!r} is out of range; expected {_allowed_text(meta)}")


def validate(config: Any) -> Any:
    """Checks every :func:`param` field of ``config`` and its cross-field rules; returns it
    unchanged (other fields, such as a sharding, are not config values and go unchecked).

    Raises:
        ConfigError: naming the first bad field and what it allows.
    """
    hints = typing.get_type_hints(type(config))
    for field in dataclasses.fields(config):
        if "help" not in field.metadata:  # not declared with param()
            continue
        value = getattr(config, field.name)
        elem_type, is_list = _element_type(hints[field.name])
        if value is None:
            continue
        if is_list:
            if not isinstance(value, tuple) or len(value) == 0:
                raise ConfigError(f"{field.name}: expected a non-empty list, got {value!r}")
            for v in value:
                _check_value(field.name, v, elem_type, field.metadata)
            twice = [v for i, v in enumerate(value) if v in value[:i]]
            if field.metadata.get("unique") and twice:
                raise ConfigError(f"{field.name}: {twice[0]!r} is listed twice; each value "
                                  "may appear once")
        else:
            _check_value(field.name, value, elem_type, field.metadata)
    check = getattr(config, "check", None)
    if check is not None:
        check()
    return config


def add_arguments(parser: argparse.ArgumentParser, config_cls: type) -> None:
    """Adds one ``--option`` per field of ``config_cls``, documented by the field's help.

    An optional field with a set default (``grad_clip: float | None = 1.0``) also takes
    ``none``, for None."""
    hints = typing.get_type_hints(config_cls)
    for field in dataclasses.fields(config_cls):
        elem_type, is_list = _element_type(hints[field.name])
        takes_none = _optional(hints[field.name]) and not is_list and field.default is not None
        flag = "--" + field.name.replace("_", "-")
        meta = field.metadata
        # an unset (None) default is what the help text says it means, not "None"
        notes = [] if field.default is None else [f"default: {_format_default(field.default)}"]
        allowed = _allowed_text(meta)
        notes += [allowed] if allowed != "any value" else []
        notes += [f"or {_UNSET}"] if takes_none else []
        text = meta["help"] + (f" ({'; '.join(notes)})" if notes else "")
        # an option not given leaves no attribute, so that `none` can mean None
        kwargs: dict[str, Any] = {"dest": field.name, "default": argparse.SUPPRESS,
                                  "help": text}
        if elem_type is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["type"] = _none_or(elem_type) if takes_none else elem_type
            kwargs["metavar"] = field.name.upper() if len(field.name) == 1 else None
            if is_list:
                kwargs["nargs"] = "+"
        parser.add_argument(flag, **kwargs)


def to_args(config: Any) -> list[str]:
    """The command-line options that give ``config`` (:func:`add_arguments`' parser and
    :func:`from_args` read them back): one per field that differs from its default."""
    argv = []
    for field in dataclasses.fields(config):
        value, flag = getattr(config, field.name), "--" + field.name.replace("_", "-")
        if value == field.default:
            continue
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + flag[2:])
        elif value is None:
            argv += [flag, _UNSET]
        else:
            argv += [flag, *map(str, value if isinstance(value, tuple) else (value,))]
    return argv


def _format_default(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value)
    return str(value)


def from_args(config_cls: type, args: argparse.Namespace, base: Any = None) -> Any:
    """Builds a validated config from parsed arguments; unset options keep ``base``'s values."""
    base = base if base is not None else config_cls()
    overrides = {}
    for field in dataclasses.fields(config_cls):
        value = getattr(args, field.name, _NOT_GIVEN)
        if value is not _NOT_GIVEN:
            overrides[field.name] = tuple(value) if isinstance(value, list) else value
    return validate(dataclasses.replace(base, **overrides))


def to_dict(config: Any) -> dict:
    """A JSON-ready dict of the config (tuples become lists)."""
    items = dataclasses.asdict(config).items()
    return {k: list(v) if isinstance(v, tuple) else v for k, v in items}


def from_dict(config_cls: type, data: dict) -> Any:
    """Rebuilds and validates a config from :func:`to_dict`'s output.

    Raises:
        ConfigError: on an unknown field or a bad value.
    """
    names = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        allowed = ", ".join(sorted(names))
        raise ConfigError(f"{unknown[0]}: unknown field; expected one of {allowed}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return validate(config_cls(**values))


def dumps(config: Any) -> str:
    return json.dumps(to_dict(config), indent=2, sort_keys=True)
