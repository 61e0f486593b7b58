"""Atomic outputs: a file appears under its final name only when it is complete.

Each output is written to a hidden temporary sibling (same folder, so the rename is atomic) and renamed
into place when the write succeeded; on failure (a full disk included) the temporary file is removed. An
interrupted run never leaves a half-written file under a name that a reader would take: a temporary
name ends in the writer's PID and a random token, never in the output's extension, so that a tool
listing ``*.mcap`` (a viewer, a script, ``Path.glob``) never picks up a half-written file. A writer that
chooses its format by the file's extension (OpenCV's video writer) writes under the final name inside a
hidden temporary folder instead (``keep_extension``). Two writers never share a temporary; one whose
writer is dead (killed with no chance to clean up) is removed by ``remove_abandoned`` at the next run.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: Path | str, durable: bool = False, keep_extension: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; rename it to ``path`` on success, delete it on failure.

    ``durable`` also fsyncs the file and its folder, for outputs that must survive a power cut
    (store files and tables, checkpoints). ``keep_extension``: the temporary file has the output's own
    name, in a hidden temporary folder beside it (for writers that go by the extension).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = None
    if keep_extension:
        folder = temporary_path(path)
        folder.mkdir()
        temporary = folder / path.name
    else:
        temporary = temporary_path(path)
    try:
        yield temporary
        if durable:
            with open(temporary, "rb+") as stream:
                os.fsync(stream.fileno())
        os.replace(temporary, path)
        if durable:
            fsync_dir(path.parent)
    except OSError as error:  # name the output, not its temporary (a full disk, a read-only folder)
        if error.filename is None or Path(error.filename) == temporary:
            raise OSError(error.errno, error.strerror, str(path)) from None
        raise
    finally:
        temporary.unlink(missing_ok=True)
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)


_TEMPORARY = re.compile(r"^\..+\.tmp(?P<pid>[0-9]+)-[0-9a-f]+(\.[^.]*)?$")
"""Temporary names; the optional extension is that of earlier versions' temporaries, still cleared."""


def temporary_path(path: Path) -> Path:
    """A hidden sibling of ``path`` unique to this writer, ``.<name>.tmp<pid>-<token>``: it ends in the
    token, not in ``path``'s extension."""
    return path.with_name(f".{path.name}.tmp{os.getpid()}-{secrets.token_hex(4)}")


def is_temporary(path: Path) -> bool:
    """Whether ``path`` is a temporary file of ``atomic_path`` (never a finished output)."""
    return _TEMPORARY.match(path.name) is not None


def writer_pid(path: Path) -> int | None:
    """The PID in a temporary name (``.x.tmp123-ab.mcap`` -> 123), None for other names."""
    match = _TEMPORARY.match(path.name)
    return int(match["pid"]) if match else None


def alive(pid: int) -> bool:
    """Whether a process with this PID runs (on this machine); a zombie, dead but not yet reaped, does not."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no /proc (not Linux): the signal check is all there is
    return state not in ("Z", "X")


def remove_abandoned(paths: Iterable[Path]) -> list[Path]:
    """Delete the temporary files (or folders) among ``paths`` whose writer is dead; returns those removed."""
    removed = []
    for path in paths:
        pid = writer_pid(path)
        if pid is not None and pid != os.getpid() and not alive(pid):
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def check_writable(folder: Path | str) -> None:
    """Create ``folder`` if needed and prove it writable by writing (and removing) a probe file, so that
    a long computation is refused at once rather than failing when its result is saved. OSError if not."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    probe = temporary_path(folder / "probe")
    try:
        probe.write_bytes(b"")
    finally:
        probe.unlink(missing_ok=True)


def write_atomic(path: Path | str, data: bytes | str, durable: bool = False) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically; returns ``path``."""
    with atomic_path(path, durable) as temporary:
        temporary.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)


RESULTS_FILE = "results.json"
"""The machine-readable results of every command that writes a report folder (evaluate, segment,
experiment), under one name."""


def write_results(folder: Path | str, results: dict, earlier_name: str | None = None) -> Path:
    """``FOLDER/results.json`` (strict JSON: a NaN is an error, not a token other readers refuse), atomically.

    ``earlier_name``: the same file also under the name this command's results had before 0.3.0
    (``segmentation.json``, ``experiment.json``), for scripts that read it; kept until 0.4.0.
    """
    text = json.dumps(results, indent=1, allow_nan=False) + "\n"
    if earlier_name is not None:
        write_atomic(Path(folder) / earlier_name, text)
    return write_atomic(Path(folder) / RESULTS_FILE, text)


def results_path(folder: Path | str, earlier_name: str) -> Path:
    """The results file of an output folder: ``results.json``, or the earlier name in a folder written
    before 0.3.0."""
    folder = Path(folder)
    return folder / RESULTS_FILE if (folder / RESULTS_FILE).is_file() else folder / earlier_name


def fsync_dir(folder: Path) -> None:
    """Make a rename inside ``folder`` durable."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
