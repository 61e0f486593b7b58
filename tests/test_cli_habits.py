"""The command line's habits: flags taken only in full, ``-v``/``-q`` on either side of the subcommand,
an unknown flag pointing to the subcommand's help, one list syntax (commas, or the flag repeated) that
never takes the positional arguments, and progress lines in a batch log that keep coming while a step
is silent, with the time of day and without the command's name twice."""

from __future__ import annotations

import argparse
import dataclasses
import re
import threading
import time
import typing
from collections.abc import Iterator, Mapping

import pytest

from surgeme import console
from surgeme.arguments import CommaLists
from surgeme.cli import build_parser, main
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.ingest.settings import IngestSettings
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.options import settings_from_args
from surgeme.segmentation.settings import RecogniseSettings, SegmentSettings
from surgeme.synth.settings import SynthSettings
from tests.conftest import error_line, surgeme


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def usage_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The one line a usage mistake prints (exit status 2)."""
    with pytest.raises(SystemExit) as exit_status:
        main(argv)
    assert exit_status.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    return lines[0]


def test_no_parser_takes_abbreviated_flags(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    assert parser.allow_abbrev is False
    assert all(command.allow_abbrev is False for command in subparsers(parser).values())
    line = usage_error(["train", "store", "run", "--epoc", "3"], capsys)
    assert (
        line
        == "surgeme train: error: unknown option --epoc; did you mean --epochs? (see surgeme train --help)"
    )
    line = usage_error(["ingest", "root", "store", "--vid=jpeg"], capsys)
    assert line.startswith("surgeme ingest: error: unknown option --vid") and "surgeme ingest --help" in line


def test_an_unknown_flag_from_a_shell_is_one_line_naming_the_subcommand_help() -> None:
    result = surgeme("embed", "run", "store", "out.parquet", "--frobnicate")
    assert result.returncode == 2
    assert (
        error_line(result) == "surgeme embed: error: unknown option --frobnicate (see surgeme embed --help)"
    )
    assert len(result.stderr.strip().splitlines()) == 1


def test_verbosity_before_or_after_the_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    for argv, verbose, quiet in [
        (["inspect", "x"], False, False),
        (["-q", "inspect", "x"], False, True),
        (["inspect", "x", "-q"], False, True),
        (["--verbose", "inspect", "x"], True, False),
        (["inspect", "-v", "x"], True, False),
        (["-v", "inspect", "x", "-v"], True, False),
    ]:
        args = parser.parse_args(argv)
        assert (args.verbose, args.quiet) == (verbose, quiet), argv
    line = usage_error(["-v", "inspect", "x", "-q"], capsys)
    assert "-v/--verbose and -q/--quiet exclude each other" in line and "surgeme inspect --help" in line


def test_list_flags_never_take_the_positional_arguments() -> None:
    parser = build_parser()
    args = parser.parse_args(["train", "--tasks", "Suturing", "store", "run"])
    assert (str(args.store), str(args.run)) == ("store", "run")
    assert settings_from_args(TrainSettings, args).tasks == ("Suturing",)
    args = parser.parse_args(["train", "--tasks", "Suturing", "--tasks", "Knot_Tying,Suturing", "s", "r"])
    assert settings_from_args(TrainSettings, args).tasks == ("Suturing", "Knot_Tying")
    args = parser.parse_args(["summary", "--tasks", "Knot_Tying", "root"])
    assert args.root == "root" and settings_from_args(IngestSettings, args).tasks == ("Knot_Tying",)
    args = parser.parse_args(["evaluate", "t.parquet", "out", "--protocols", "louo", "--protocols", "loso"])
    assert settings_from_args(EvaluateSettings, args).protocols == ("louo", "loso")
    synth = settings_from_args(
        SynthSettings, parser.parse_args(["synth", "out", "--surgeons", "B", "--surgeons", "C"])
    )
    assert synth.surgeons == ("B", "C") and synth.tasks == SynthSettings().tasks


def test_space_separated_tasks_still_work_with_a_warning(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    args = parser.parse_args(["train", "--tasks", "Suturing", "Knot_Tying", "store", "run", "--epochs", "1"])
    assert settings_from_args(TrainSettings, args).tasks == ("Suturing", "Knot_Tying")
    assert (str(args.store), str(args.run), args.epochs) == ("store", "run", 1)
    (warning,) = args._warnings
    assert "--tasks Suturing,Knot_Tying" in warning and "deprecated" in warning
    args = parser.parse_args(["summary", "--tasks", "Suturing", "Needle_Passing", "root"])
    assert args.root == "root"
    assert settings_from_args(IngestSettings, args).tasks == ("Suturing", "Needle_Passing")
    assert not hasattr(parser.parse_args(["summary", "--tasks", "Suturing", "root"]), "_warnings")


SETTINGS = {
    "synth": SynthSettings,
    "ingest": IngestSettings,
    "train": TrainSettings,
    "embed": EmbedSettings,
    "evaluate": EvaluateSettings,
    "segment": SegmentSettings,
    "recognise": RecogniseSettings,
}


def list_flags(settings: type) -> Iterator[str]:
    """The flags of the ``tuple[str, ...]`` fields of ``settings`` (those of nested settings too)."""
    hints = typing.get_type_hints(settings)
    for item in dataclasses.fields(settings):
        hint = hints[item.name]
        if dataclasses.is_dataclass(hint):
            yield from list_flags(hint)
            continue
        names = any(typing.get_args(t) == (str, ...) for t in [hint, *typing.get_args(hint)])
        if names and "help" in item.metadata and not isinstance(item.metadata.get("choices"), Mapping):
            yield item.metadata.get("flag", "--" + item.name.replace("_", "-"))


@pytest.mark.parametrize("command", sorted(SETTINGS))
def test_every_list_flag_of_the_settings_is_a_repeatable_comma_list(command: str) -> None:
    parser = subparsers(build_parser())[command]
    actions = {option: action for action in parser._actions for option in action.option_strings}
    for flag in list_flags(SETTINGS[command]):
        assert isinstance(actions[flag], CommaLists), flag
        assert actions[flag].nargs is None, flag


@pytest.fixture
def batch_log(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Progress as in a batch log (stderr is not a terminal under capsys), a line every 0.05 s."""
    monkeypatch.setattr(console, "LOG_EVERY_S", 0.05)
    console.configure("synth")
    yield
    console.close_progress()
    console.configure()


def heartbeats() -> list[threading.Thread]:
    return [thread for thread in threading.enumerate() if thread.name == console.HEARTBEAT]


LINE = re.compile(r"surgeme synth: \d{4}-\d\d-\d\d \d\d:\d\d:\d\d (?P<rest>.*)")


def test_a_silent_step_still_prints_timestamped_lines(batch_log, capsys: pytest.CaptureFixture[str]) -> None:
    with console.progress(10, "synth", "trials") as shown:
        time.sleep(0.4)  # the counter does not move
        lines = capsys.readouterr().err.splitlines()
        shown.update(4)
        time.sleep(0.1)
    assert len(lines) >= 3, lines
    for line in lines:
        match = LINE.fullmatch(line)
        assert match is not None and match["rest"].startswith("0/10 trials ("), line
    assert "synth: synth:" not in capsys.readouterr().err
    assert heartbeats() == []
    time.sleep(0.15)
    assert capsys.readouterr().err == ""  # nothing after the close


def test_a_step_of_its_own_name_keeps_it_and_an_unclosed_counter_is_stopped(
    batch_log, capsys: pytest.CaptureFixture[str]
) -> None:
    shown = console.progress(5, "caching flow", "fields")
    time.sleep(0.15)
    assert heartbeats()
    console.close_progress()
    assert heartbeats() == []
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(
        LINE.fullmatch(line)["rest"].startswith("caching flow: 0/5 fields") for line in lines
    )
    shown.update()
    time.sleep(0.1)
    assert capsys.readouterr().err == ""


def test_the_time_left_follows_the_items_weights(batch_log) -> None:
    """Three fits, the last eight times the cost of each of the first two: after two in 10 s, 40 s are
    left (the count alone would say 5 s)."""
    with console.progress(3, "evaluate", "fits", weights=[1, 1, 8]) as weighted:
        weighted.update(2)
        weighted._started -= 10
        assert "40 s left" in weighted.line()
    with console.progress(3, "evaluate", "fits") as plain:
        plain.update(2)
        plain._started -= 10
        assert "5 s left" in plain.line()
