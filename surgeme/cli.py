"""The `surgeme` command: one subcommand per stage.

Each stage has a command module exposing ``HELP``, ``configure(parser)`` and ``run(args) -> int``. Command
modules import only argparse helpers and their stage's settings (whose defaults become the flags'
defaults); the stage's library loads inside ``run``, so that ``surgeme --help`` starts at once. This file
wires them together and turns user mistakes (``SurgemeError``) and environment faults (a full disk, a
read-only folder: ``OSError``) into one line on stderr and a non-zero exit status.

Exit status: 0 success; 1 the command ran but some inputs failed (e.g. trials that could not be
ingested, listed above the summary); 2 an error stopped the command (one line says why); 130
interrupted by Ctrl-C, 143 stopped by SIGTERM (what a batch scheduler sends before SIGKILL): either way
the command's own cleanup runs, finished work is kept, and the same command resumes.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import surgeme
from surgeme import console
from surgeme.errors import SurgemeError

COMMANDS: dict[str, str] = {
    "synth": "surgeme.synth.command",
    "summary": "surgeme.ingest.summary",
    "ingest": "surgeme.ingest.command",
    "inspect": "surgeme.store.inspect",
    "train": "surgeme.learners.train_command",
    "embed": "surgeme.learners.embed_command",
    "evaluate": "surgeme.evaluation.command",
    "segment": "surgeme.segmentation.command",
    "recognise": "surgeme.segmentation.recognise_command",
    "experiment": "surgeme.experiment.command",
    "demo": "surgeme.demo",
}

NO_PROGRESS_REMOVED = "0.4.0"
"""``--no-progress`` (replaced by ``-q/--quiet`` in 0.2.0) still works, with a warning, until this version."""

log = logging.getLogger("surgeme.cli")  # not __name__: that is "__main__" under python -m


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults shown after each flag's help, except for flags whose absence means "not given"."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or isinstance(action, argparse._StoreTrueAction | argparse._VersionAction):
            return action.help
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """A usage mistake is one line (what is wrong, and where help is), not the whole usage text."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _common() -> argparse.ArgumentParser:
    common = Parser(add_help=False)
    group = common.add_mutually_exclusive_group()
    group.add_argument("-v", "--verbose", action="store_true", help="also print debugging messages")
    group.add_argument("-q", "--quiet", action="store_true", help="print only warnings, errors and results")
    common.add_argument(
        "--no-progress",
        action="store_true",
        help=f"deprecated (removed in {NO_PROGRESS_REMOVED}): show no progress; use -q/--quiet",
    )
    return common


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="surgeme", description=surgeme.__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"surgeme {surgeme.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    common = _common()
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(
            name,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=HelpFormatter,
            parents=[common],
        )
        module.configure(command)
        command.set_defaults(_run=module.run)
    return parser


def environment_fault(error: OSError) -> str:
    """An OSError as one line naming the file: ``store/x.mcap: No space left on device``."""
    where = error.filename if error.filename is not None else "surgeme"
    what = error.strerror or str(error)
    if error.errno == errno.ENOSPC:
        what += " (free some space and run the same command again: finished work is kept)"
    elif error.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        what += " (choose a folder you can write to)"
    return f"{where}: {what}"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, so that it unwinds as it does on Ctrl-C."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``Terminated`` (a ``KeyboardInterrupt``) instead of killing the
    process on the spot, so that every ``finally`` and ``with`` runs: temporaries are removed, locks
    released. Only the main thread can take signals; elsewhere the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    verbosity = console.VERBOSE if args.verbose else console.QUIET if args.quiet else console.NORMAL
    console.configure(args.command, verbosity, progress=not args.no_progress)
    if args.no_progress:
        log.warning(f"--no-progress is deprecated and goes in {NO_PROGRESS_REMOVED}: use -q/--quiet")
    try:
        with sigterm_as_interrupt(), console.redirected():
            return int(args._run(args) or 0)
    except SurgemeError as error:
        log.error(" ".join(str(error).split()))
        return 2
    except OSError as error:
        log.error(environment_fault(error))
        return 2
    except KeyboardInterrupt as stop:
        what = "terminated" if isinstance(stop, Terminated) else "interrupted"
        log.error(f"{what}; finished work is kept: run the same command again to resume (train: --resume)")
        return 143 if isinstance(stop, Terminated) else 130


if __name__ == "__main__":
    sys.exit(main())
