"""The `surgeme` command: one subcommand per stage.

Each stage has a command module exposing ``HELP``, ``configure(parser)`` and ``run(args) -> int``. Command
modules import only argparse helpers and their stage's settings (whose defaults become the flags'
defaults); the stage's library loads inside ``run``, so that ``surgeme --help`` starts at once. This file
wires them together and turns user mistakes (``SurgemeError``) and environment faults (a full disk, a
read-only folder: ``OSError``) into one line on stderr and a non-zero exit status.

Exit status: 0 success; 1 the command ran but some inputs failed (e.g. trials that could not be
ingested, listed above the summary); 2 an error stopped the command (one line says why); 130
interrupted (finished work is kept and the same command resumes).
"""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import sys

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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    verbosity = console.VERBOSE if args.verbose else console.QUIET if args.quiet else console.NORMAL
    console.configure(args.command, verbosity)
    try:
        with console.redirected():
            return int(args._run(args) or 0)
    except SurgemeError as error:
        log.error(" ".join(str(error).split()))
        return 2
    except OSError as error:
        log.error(environment_fault(error))
        return 2
    except KeyboardInterrupt:
        log.error(
            "interrupted; finished work is kept: run the same command again to resume (train: with --resume)"
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
