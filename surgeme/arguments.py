"""Parsers for the command-line values several subcommands share."""

from __future__ import annotations

from surgeme.errors import SurgemeError


def parse_size(text: str, minimum: int = 1) -> tuple[int, int]:
    """``"320x240"`` -> (320, 240): width then height, each at least ``minimum`` pixels."""
    width, sep, height = text.strip().lower().partition("x")
    if not (sep and width.strip().isdigit() and height.strip().isdigit()):
        raise SurgemeError(f"--size {text!r} is not WIDTHxHEIGHT, e.g. 320x240")
    if min(int(width), int(height)) < minimum:
        raise SurgemeError(f"--size {text!r}: width and height must each be at least {minimum} pixels")
    return int(width), int(height)


def comma_list(text: str) -> list[str]:
    """``"B, C,,D"`` -> ["B", "C", "D"]."""
    return [part.strip() for part in text.split(",") if part.strip()]


def task_list(values: list[str] | None) -> list[str] | None:
    """``--tasks`` given comma- or space-separated (``nargs="+"``), without repeats; None when absent."""
    if not values:
        return None
    return list(dict.fromkeys(task for value in values for task in comma_list(value)))
