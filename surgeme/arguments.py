"""Parsers for the command-line values several subcommands share, and the flags they share."""

from __future__ import annotations

import argparse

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


def task_list(values: list[str] | None) -> tuple[str, ...] | None:
    """``--tasks`` given comma- or space-separated (``nargs="+"``), without repeats; None when absent."""
    if not values:
        return None
    return tuple(dict.fromkeys(task for value in values for task in comma_list(value)))


def add_tasks(parser: argparse.ArgumentParser, what: str) -> None:
    """``--tasks``: comma or space separated; absent means every task the input has."""
    parser.add_argument(
        "--tasks",
        nargs="+",
        metavar="TASK",
        help=f"tasks {what}, comma or space separated, of {', '.join(TASKS)} (default: all)",
    )
