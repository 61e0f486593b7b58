"""Command-line flags derived from a settings dataclass: each field names its flag's help in its metadata.

A settings field is a flag when its ``dataclasses.field(metadata=...)`` has a ``"help"``::

    lr: float = field(default=3e-4, metadata={"help": "Adam learning rate"})

``add_flags(parser, TrainSettings)`` adds ``--lr`` with the field's type, default and help, and
``settings_from_args(TrainSettings, args)`` builds the settings back from the parsed flags, so that a
setting is written once: its field. A field ``batch_size`` is the flag ``--batch-size`` (dest
``batch_size``); the field's type says how a word is parsed: ``int``; ``float``, refusing NaN and
infinity as a usage error naming the flag; ``str``; a bool is a ``store_true`` flag; ``tuple[str, ...]``
a comma list (``arguments.comma_list``) that may be repeated, its values joined without repeats
(``--tasks Suturing,Knot_Tying``, ``--tasks Suturing --tasks Knot_Tying``: ``arguments.CommaLists``);
``tuple[int, int]`` a size ``WxH`` (``arguments.size_type``);
``X | None`` an optional value whose absence (the default None) means None. A field holding a settings
dataclass (synth's ``Knobs``) contributes the flags of its own fields. Fields without ``"help"`` are no
flag (they keep their default). The defaults shown in ``--help`` are the field's defaults, written as
the flag takes them (``640x480``, ``Suturing,Knot_Tying``).

Metadata keys besides ``"help"`` (argparse's help: ``%`` is written ``%%``), where a field needs them:

``flag``       the flag, where it is not ``--field-name`` (evaluate's ``--splits`` for ``n_splits``)
``parse``      one command-line word -> the field's value, instead of the type's parser
``choices``    the words the flag takes: a sequence (the value is the word) or a mapping of each word to
               its value (``--cameras left|both``, ``--quirks auto|on|off``)
``none``       the word that stands for None in an optional field, shown as its default (``--size store``)
``spaced``     the words that may also follow a ``tuple[str, ...]`` field's value space separated, as
               0.3.0 took ``--tasks A B`` (deprecated; ``tasks_flag`` makes the whole metadata)
``metavar``    argparse's
``negatable``  True: a bool field is ``--x/--no-x`` instead of a ``store_true`` flag

This module imports only the standard library and the command line's light helpers, so that a command
module (which imports it) keeps ``surgeme --help`` fast.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from surgeme.arguments import CommaLists, comma_list, format_size, size_type, tasks_help
from surgeme.vocabulary import TASKS

KEYS = frozenset({"help", "flag", "parse", "choices", "none", "spaced", "metavar", "negatable"})


def tasks_flag(what: str) -> dict[str, Any]:
    """The metadata of a ``tasks`` field: ``--tasks`` comma-separated, repeatable; absent: every task."""
    return {"help": tasks_help(what), "spaced": TASKS, "metavar": "TASKS"}


def finite_float(text: str) -> float:
    """``float`` for argparse, refusing NaN and infinity: ``--lr inf`` is a usage error naming the flag."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, not {text.strip()}")
    return value


@dataclasses.dataclass(frozen=True)
class _Flag:
    """One field's flag: where the field is, how argparse takes it, and how its value becomes the field's."""

    path: tuple[str, ...]
    """Field names from the settings class down to the field (``("knobs", "style")``)."""
    flag: str
    kind: str
    """``bool``, ``names``, ``size`` or ``value``: how the default is written and the value converted."""
    parse: Callable[[str], Any] | None
    metadata: Mapping[str, Any]

    @property
    def dest(self) -> str:
        return self.flag[2:].replace("-", "_")

    @property
    def choices(self) -> Sequence[str] | Mapping[str, Any] | None:
        return self.metadata.get("choices")

    def shown(self, default: Any) -> Any:
        """The default as the flag takes it (argparse parses a string default like a typed word)."""
        if isinstance(self.choices, Mapping):
            words = [word for word, value in self.choices.items() if value == default]
            if not words:
                raise TypeError(f"{self.flag}: the default {default!r} is none of the choices' values")
            return words[0]
        if default is None:
            return self.metadata.get("none")
        if self.kind == "names":
            return ",".join(default)
        if self.kind == "size":
            return format_size(default)
        return default

    def value(self, parsed: Any) -> Any:
        """The field's value from what argparse made of the flag."""
        if isinstance(self.choices, Mapping):
            return self.choices[parsed]
        if self.kind == "names" and parsed is not None:
            return tuple(dict.fromkeys(parsed))
        return parsed


def add_flags(
    parser: argparse.ArgumentParser,
    settings: type,
    *,
    only: Sequence[str] | None = None,
    skip: Sequence[str] = (),
    defaults: Any = None,
) -> None:
    """Add the flag of every field of ``settings`` that has a help (those of nested settings too).

    ``only``: the fields to add, in this order (nested ones as ``"knobs.style"``), so that a command can
    put its own flags between them; otherwise every flag in field order, less ``skip``. ``defaults``: an
    instance of ``settings`` whose values are the flags' defaults (otherwise ``settings()``'s).
    """
    defaults = settings() if defaults is None else defaults
    flags = {".".join(flag.path): flag for flag in _flags(settings)}
    unknown = [name for name in [*(only or ()), *skip] if name not in flags]
    if unknown:
        raise TypeError(f"{settings.__name__} has no flag for {', '.join(unknown)}")
    for name in only if only is not None else [name for name in flags if name not in skip]:
        flag = flags[name]
        default = defaults
        for field_name in flag.path:
            default = getattr(default, field_name)
        _add(parser, flag, default)


def settings_from_args(settings: type, args: argparse.Namespace, **overrides: Any) -> Any:
    """An instance of ``settings`` from the flags ``add_flags`` added; ``overrides`` (by field name) win.

    A field whose flag the parser does not have, or that has no flag, keeps its default.
    """
    return _build(settings, args, (), overrides)


def flag_type(settings: type, name: str) -> Callable[[str], Any]:
    """What turns one word of field ``name``'s flag into its value (``"store"`` -> None for train's
    ``--size``), for a command that takes a stage's setting under a flag of its own (``surgeme demo``)."""
    for flag in _flags(settings):
        if ".".join(flag.path) == name and flag.parse is not None:
            return flag.parse
    raise TypeError(f"{settings.__name__}.{name} has no flag that parses a word")


def word_value(settings: type, name: str, word: str) -> Any:
    """The value one word given to field ``name``'s flag stands for, exactly as the command line takes it
    (a size ``"80x60"``, ``"store"`` for None, ``"both"`` for two cameras, a comma list), for files
    that name settings as the flags do (an experiment plan). ValueError for a word the flag refuses."""
    for flag in _flags(settings):
        if ".".join(flag.path) != name:
            continue
        choices = flag.choices
        if choices is not None and word not in choices:
            raise ValueError(f"expected one of {', '.join(choices)}, not {word!r}")
        try:
            parsed = flag.parse(word) if flag.parse is not None else word
        except argparse.ArgumentTypeError as error:
            raise ValueError(str(error)) from None
        return flag.value(parsed)
    raise TypeError(f"{settings.__name__}.{name} has no flag")


def _add(parser: argparse.ArgumentParser, flag: _Flag, default: Any) -> None:
    metadata = flag.metadata
    common: dict[str, Any] = {"dest": flag.dest, "help": metadata["help"]}
    if flag.kind == "bool":
        if metadata.get("negatable"):
            parser.add_argument(flag.flag, action=argparse.BooleanOptionalAction, default=default, **common)
            return
        if default:
            raise TypeError(f"{flag.flag}: a store_true flag must default to False (say negatable)")
        parser.add_argument(flag.flag, action="store_true", **common)
        return
    if "metavar" in metadata:
        common["metavar"] = metadata["metavar"]
    if flag.kind == "names":
        common.update(action=CommaLists, spaced=metadata.get("spaced", ()))
    choices = flag.choices
    if choices is not None:
        common["choices"] = list(choices)
    parser.add_argument(flag.flag, type=flag.parse, default=flag.shown(default), **common)


def _build(settings: type, args: argparse.Namespace, path: tuple[str, ...], overrides: dict) -> Any:
    flags = {flag.path: flag for flag in _flags(settings, path)}
    values = {}
    for item, kind in _fields(settings):
        here = (*path, item.name)
        if not path and item.name in overrides:
            values[item.name] = overrides.pop(item.name)
        elif kind == "nested":
            values[item.name] = _build(_hints(settings)[item.name], args, here, {})
        elif here in flags and hasattr(args, flags[here].dest):
            values[item.name] = flags[here].value(getattr(args, flags[here].dest))
    if overrides:
        raise TypeError(f"{settings.__name__} has no field {', '.join(overrides)}")
    return settings(**values)


def _flags(settings: type, path: tuple[str, ...] = ()) -> Iterator[_Flag]:
    """The flags of ``settings``' fields, depth first in field order."""
    hints = _hints(settings)
    for item, kind in _fields(settings):
        here = (*path, item.name)
        if kind == "nested":
            yield from _flags(hints[item.name], here)
            continue
        if "help" not in item.metadata:
            continue
        unknown = set(item.metadata) - KEYS
        if unknown:
            raise TypeError(f"{settings.__name__}.{item.name}: unknown metadata {', '.join(sorted(unknown))}")
        base, optional = _unwrap(hints[item.name])
        kind, parse = _kind(base, item.metadata, f"{settings.__name__}.{item.name}")
        if optional and "none" in item.metadata:
            parse = _none_or(item.metadata["none"], parse)
        flag = item.metadata.get("flag", "--" + item.name.replace("_", "-"))
        yield _Flag(here, flag, kind, parse, item.metadata)


def _fields(settings: type) -> Iterator[tuple[dataclasses.Field, str]]:
    hints = _hints(settings)
    for item in dataclasses.fields(settings):
        nested = dataclasses.is_dataclass(hints[item.name]) and "help" not in item.metadata
        yield item, "nested" if nested else "field"


def _kind(base: Any, metadata: Mapping[str, Any], where: str) -> tuple[str, Callable[[str], Any] | None]:
    """(how the field is written and converted, the parser of one word) of a field of type ``base``."""
    parse = metadata.get("parse")
    if isinstance(metadata.get("choices"), Mapping):
        return "value", parse  # the words themselves: settings_from_args looks their values up
    if "spaced" in metadata and typing.get_args(base) != (str, ...):
        raise TypeError(f"{where}: spaced only for a tuple[str, ...] field")
    if base is bool:
        return "bool", None
    if typing.get_origin(base) is tuple:
        arguments = typing.get_args(base)
        if arguments == (str, ...):
            return "names", parse or comma_list
        if arguments == (int, int):
            return "size", parse or size_type
    if parse is not None:
        return "value", parse
    if base in (int, str):
        return "value", base
    if base is float:
        return "value", finite_float
    raise TypeError(f"{where}: say how to parse a {base} flag (metadata 'parse')")


def _none_or(word: str, parse: Callable[[str], Any] | None) -> Callable[[str], Any]:
    def parse_or_none(text: str) -> Any:
        if text.strip().lower() == word.lower():
            return None
        return text if parse is None else parse(text)

    parse_or_none.__name__ = getattr(parse, "__name__", "value")
    return parse_or_none


def _unwrap(hint: Any) -> tuple[Any, bool]:
    """(the type, whether None is allowed) of ``X | None``; (X, False) of anything else."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        others = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        if len(others) == 1:
            return others[0], len(others) < len(typing.get_args(hint))
    return hint, False


@functools.cache
def _hints(settings: type) -> dict[str, Any]:
    return typing.get_type_hints(settings)
