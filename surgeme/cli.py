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
import difflib
import errno
import importlib
import logging
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, NoReturn

import surgeme
from surgeme import console
from surgeme.arguments import join_spaced
from surgeme.errors import SurgemeError

COMMANDS: dict[str, str] = {
    "synth": "surgeme.synth.command",
    "summary": "surgeme.ingest.summary",
    "ingest": "surgeme.ingest.command",
    "inspect": "surgeme.store.inspect",
    "export": "surgeme.export.command",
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
    """A usage mistake is one line (what is wrong, and where help is), not the whole usage text.

    A flag is taken only as written in full (``--epoc`` is not ``--epochs``); an unknown one is an error
    that points to the subcommand's help. ``--tasks A B`` (the space-separated form of 0.3.0) is read as
    ``--tasks A,B``, with a warning (``args._warnings``, which ``main`` logs).
    """

    def __init__(self, *args: Any, allow_abbrev: bool = False, **kwargs: Any) -> None:
        super().__init__(*args, allow_abbrev=allow_abbrev, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_known_args(
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        argv, warnings = join_spaced(self, list(sys.argv[1:] if args is None else args))
        namespace, extras = super().parse_known_args(argv, namespace)
        if warnings:
            namespace._warnings = [*getattr(namespace, "_warnings", []), *warnings]
        return namespace, extras

    def parse_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> argparse.Namespace:
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:
            self.command_parser(namespace).unknown(extras)
        return namespace

    def command_parser(self, namespace: argparse.Namespace) -> Parser:
        """The parser of the subcommand ``namespace`` was parsed for (this parser if it has none)."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                return action.choices.get(getattr(namespace, action.dest, None), self)
        return self

    def unknown(self, extras: list[str]) -> NoReturn:
        """The error for words this parser does not take: the first unknown option, or the extra words."""
        options = [word.split("=", 1)[0] for word in extras if word.startswith("-") and word != "-"]
        if not options:
            self.error(f"unexpected argument{'s' * (len(extras) > 1)} {' '.join(extras)}")
        known = [option for action in self._actions for option in action.option_strings]
        close = difflib.get_close_matches(options[0], known, n=1)
        self.error(f"unknown option {options[0]}" + (f"; did you mean {close[0]}?" if close else ""))


def _verbosity(parser: argparse.ArgumentParser, default: Any) -> None:
    """``-v``/``-q``, before the subcommand (``default`` False) or after it (``argparse.SUPPRESS``, so that
    leaving them out there keeps what was given before)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "-v", "--verbose", action="store_true", default=default, help="also print debugging messages"
    )
    group.add_argument(
        "-q", "--quiet", action="store_true", default=default, help="print only warnings, errors and results"
    )


def _common() -> argparse.ArgumentParser:
    common = Parser(add_help=False)
    _verbosity(common, argparse.SUPPRESS)
    common.add_argument(
        "--no-progress",
        action="store_true",
        help=f"deprecated (removed in {NO_PROGRESS_REMOVED}): show no progress; use -q/--quiet",
    )
    return common


def build_parser() -> Parser:
    parser = Parser(prog="surgeme", description=surgeme.__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"surgeme {surgeme.__version__}")
    _verbosity(parser, False)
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
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.verbose and args.quiet:  # one before the subcommand, the other after it
        parser.command_parser(args).error("-v/--verbose and -q/--quiet exclude each other")
    verbosity = console.VERBOSE if args.verbose else console.QUIET if args.quiet else console.NORMAL
    console.configure(args.command, verbosity, progress=not args.no_progress)
    if args.no_progress:
        log.warning(f"--no-progress is deprecated and goes in {NO_PROGRESS_REMOVED}: use -q/--quiet")
    for warning in getattr(args, "_warnings", ()):
        log.warning(warning)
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
    finally:
        console.close_progress()


if __name__ == "__main__":
    sys.exit(main())
