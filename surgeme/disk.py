"""Disk space before the work: what a run will write, against what the folder it writes has free.

A command that would fill the disk hours in refuses at once instead, with one line naming the folder,
the space the run needs and the space free there. ``--ignore-free-space`` runs it anyway (the estimate
may be pessimistic, or space may be freed while it runs).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from surgeme.errors import SurgemeError

IGNORE_FLAG = "--ignore-free-space"


def format_bytes(n: float) -> str:
    """``3.2 GiB``, ``840 MiB``, ``12 KiB``."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if abs(n) >= size:
            value = n / size
            return f"{value:.1f} {unit}" if value < 100 else f"{value:.0f} {unit}"
    return f"{n:.0f} B"


def free_bytes(folder: Path | str) -> int:
    """Free bytes on the file system that holds ``folder`` (or its nearest existing parent)."""
    folder = Path(folder).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return shutil.disk_usage(folder).free


def check_free(folder: Path | str, need: float, what: str, *, ignore: bool = False) -> None:
    """Refuse (one line) when ``need`` bytes for ``what`` do not fit the free space at ``folder``."""
    if ignore or need <= 0:
        return
    free = free_bytes(folder)
    if need > free:
        raise SurgemeError(
            f"{folder}: {what} needs about {format_bytes(need)} there and {format_bytes(free)} is free; "
            f"free some space, choose another folder, or pass {IGNORE_FLAG} to run anyway"
        )


def add_ignore_flag(parser: argparse.ArgumentParser) -> None:
    """The flag that runs a command whose disk estimate exceeds the free space."""
    parser.add_argument(
        IGNORE_FLAG,
        dest="ignore_free_space",
        action="store_true",
        help="run even when the estimated disk need exceeds the free space",
    )
