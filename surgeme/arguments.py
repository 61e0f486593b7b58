"""Parsers for the command-line values several subcommands share, and the flags they share."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from surgeme.errors import SurgemeError
from surgeme.numbers import ascii_digits
from surgeme.vocabulary import TASKS


def parse_size(text: str, minimum: int = 1) -> tuple[int, int]:
    """``"320x240"`` -> (320, 240): width then height, each at least ``minimum`` pixels."""
    width, sep, height = text.strip().lower().partition("x")
    if not (sep and ascii_digits(width.strip()) and ascii_digits(height.strip())):
        raise SurgemeError(f"size {text!r} is not WIDTHxHEIGHT, e.g. 320x240")
    if min(int(width), int(height)) < minimum:
        raise SurgemeError(f"size {text!r}: width and height must each be at least {minimum} pixels")
    return int(width), int(height)


def size_type(text: str) -> tuple[int, int]:
    """``parse_size`` for argparse: a bad size is a usage error naming the flag."""
    try:
        return parse_size(text)
    except SurgemeError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def format_size(size: tuple[int, int] | None) -> str | None:
    """(320, 240) -> ``"320x240"``, the form the flags take."""
    return None if size is None else f"{size[0]}x{size[1]}"


def comma_list(text: str) -> list[str]:
    """``"B, C,,D"`` -> ["B", "C", "D"]."""
    return [part.strip() for part in text.split(",") if part.strip()]


SPACED_REMOVED = "0.5.0"
"""``--tasks A B`` (space separated, as 0.3.0 took it) still works, with a warning, until this version."""


class CommaLists(argparse.Action):
    """A list flag: comma-separated values, and the flag may be repeated (``--tasks A,B --tasks C`` is
    A, B, C); the first value given replaces the default. ``type`` parses one word into a list.

    ``spaced``: the words that may also follow the flag's value space separated (``--tasks Suturing
    Knot_Tying``, as 0.3.0 took it; deprecated). Only these words are taken, so that the positional
    arguments after the flag are never taken for its values: ``join_spaced`` joins them with commas.
    """

    def __init__(self, option_strings: list[str], dest: str, spaced: Iterable[str] = (), **kwargs: Any):
        super().__init__(option_strings, dest, **kwargs)
        self.spaced = frozenset(spaced)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        earlier = getattr(namespace, self.dest, None)
        kept = [] if earlier is None or earlier is self.default else list(earlier)
        if self.nargs is not None:  # several words, each parsed into a list
            values = [value for word in values for value in word]
        setattr(namespace, self.dest, [*kept, *values])


def join_spaced(parser: argparse.ArgumentParser, argv: list[str]) -> tuple[list[str], list[str]]:
    """``argv`` with each ``--tasks A B`` written ``--tasks A,B``, and a deprecation warning for each.

    Only the words that the ``CommaLists`` flag lists as ``spaced`` are joined, nothing after ``--``.
    """
    flags = {
        option: action
        for action in parser._actions
        if isinstance(action, CommaLists) and action.spaced
        for option in action.option_strings
    }
    out: list[str] = []
    warnings: list[str] = []
    i = 0
    while i < len(argv):
        word = argv[i]
        if word == "--":
            out += argv[i:]
            break
        out.append(word)
        i += 1
        action = flags.get(word)
        if action is None or i == len(argv) or argv[i].startswith("-"):
            continue
        values = [argv[i]]
        i += 1
        while i < len(argv) and argv[i] in action.spaced:
            values.append(argv[i])
            i += 1
        out.append(",".join(values))
        if len(values) > 1:
            warnings.append(
                f"{word} {' '.join(values)}: space-separated values are deprecated and stop working in "
                f"{SPACED_REMOVED}: write {word} {','.join(values)}"
            )
    return out, warnings


def tasks_help(what: str) -> str:
    """The help of a ``--tasks`` flag; ``what`` says what the tasks are for (``"to ingest"``)."""
    return f"tasks {what}, comma-separated (or repeat the flag), of {', '.join(TASKS)} (default: all)"


def add_cache_flags(parser: argparse.ArgumentParser) -> None:
    """``--cache-dir`` and ``--ignore-free-space``, for the commands that read the decoded cache."""
    from surgeme.disk import add_ignore_flag

    parser.add_argument(
        "--cache-dir", type=Path, default=None, help="folder for the decoded cache (default: STORE/.cache)"
    )
    add_ignore_flag(parser)
