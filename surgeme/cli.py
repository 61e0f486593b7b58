"""The `surgeme` command: one subcommand per stage.

Each stage lives in its own module exposing ``HELP``, ``configure(parser)`` and ``run(args) -> int``;
this file only wires them together and turns user mistakes (``SurgemeError``) into one-line errors.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from surgeme.errors import SurgemeError

COMMANDS: dict[str, str] = {
    "synth": "surgeme.synth.command",
    "ingest": "surgeme.ingest.command",
    "inspect": "surgeme.ingest.inspect",
    "summary": "surgeme.ingest.summary",
    "train": "surgeme.learners.train_command",
    "embed": "surgeme.learners.embed_command",
    "evaluate": "surgeme.evaluation.command",
    "demo": "surgeme.demo",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="surgeme", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.configure(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except SurgemeError as error:
        print(f"surgeme {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"surgeme {args.command}: interrupted; finished work is kept: run the command again to resume"
            " (train: with --resume)",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
