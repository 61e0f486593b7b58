"""One writer per folder: an OS file lock held for a whole run, and who holds it.

A store (or a run folder, or a cache) has one writer at a time. ``WriterLock`` takes an exclusive
``flock`` on ``FOLDER/.surgeme.lock`` through ``filelock`` for as long as the writer runs; the kernel
drops it when the process dies, however it dies, so a killed run never leaves a stale lock. Beside the
lock, ``FOLDER/.surgeme.lock.owner`` names the holder (process, host, command, start time), so that a
second writer is told who is writing instead of a bare "locked"; a stale owner file from a killed
holder is simply overwritten by the next one.

Taking the lock also clears the temporaries that dead writers left anywhere in the folder (a run killed
with ``kill -9`` had no chance to remove its own), so every writing command cleans up after a killed
predecessor on its next run.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time
from pathlib import Path
from types import TracebackType

from filelock import FileLock, Timeout

from surgeme.errors import SurgemeError
from surgeme.files import is_temporary, remove_abandoned

log = logging.getLogger(__name__)

LOCK_FILE = ".surgeme.lock"
OWNER_SUFFIX = ".owner"


class Busy(SurgemeError):
    """Another writer holds the folder's lock."""


class WriterLock:
    """``with WriterLock(folder, "store"):`` — exclusive for the block; ``wait`` blocks until free."""

    def __init__(self, folder: Path | str, what: str = "folder", *, wait: bool = False) -> None:
        self.folder = Path(folder)
        self.what = what
        self.wait = wait
        self.path = self.folder / LOCK_FILE
        self.owner_path = self.folder / (LOCK_FILE + OWNER_SUFFIX)
        self._lock = FileLock(self.path, thread_local=False)

    def holder(self) -> str:
        """Who holds the lock, in words (from the owner file; "another process" when it is unreadable)."""
        try:
            owner = json.loads(self.owner_path.read_text())
            started = time.strftime("%Y-%m-%d %H:%M", time.localtime(owner["started"]))
            return f"{owner['command']} (pid {owner['pid']} on {owner['host']}, since {started})"
        except (OSError, ValueError, KeyError, TypeError):
            return "another process"

    def acquire(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        try:
            self._lock.acquire(timeout=0)
        except Timeout:
            if not self.wait:
                raise Busy(
                    f"{self.folder}: this {self.what} is being written by {self.holder()}; "
                    "wait for it to finish (or pass --wait)"
                ) from None
            log.info(f"waiting for {self.holder()} to finish writing {self.folder}")
            self._lock.acquire()
        owner = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": " ".join(["surgeme", *sys.argv[1:]])[:200],
            "started": time.time(),
        }
        self.owner_path.write_text(json.dumps(owner))
        remove_abandoned(p for p in self.folder.rglob(".*") if is_temporary(p))

    def release(self) -> None:
        self.owner_path.unlink(missing_ok=True)
        self._lock.release()

    def __enter__(self) -> WriterLock:
        self.acquire()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()


def held_by_other(folder: Path | str) -> str | None:
    """Who writes ``folder`` now, or None when nobody does (or the folder cannot be locked: read-only)."""
    lock = WriterLock(folder)
    if not lock.path.exists():
        return None
    try:
        lock._lock.acquire(timeout=0)
    except Timeout:
        return lock.holder()
    except OSError:  # a read-only folder: nobody can be writing it through surgeme
        return None
    lock._lock.release()
    return None
