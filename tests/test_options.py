"""``surgeme.options``: flags, help and parsing derived from a settings dataclass's fields."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import pytest

from surgeme.cli import HelpFormatter, Parser, build_parser
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.ingest.settings import IngestSettings
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.options import add_flags, flag_type, settings_from_args, tasks_flag
from surgeme.segmentation.settings import RecogniseSettings, SegmentSettings
from surgeme.synth.settings import SynthSettings


@dataclass(frozen=True)
class Inner:
    depth: float = field(default=1.5, metadata={"help": "how deep"})
    hidden: int = 7


@dataclass(frozen=True)
class Example:
    batch_size: int = field(default=8, metadata={"help": "items per step"})
    rate: float = field(default=0.5, metadata={"help": "a rate, 50%% at most"})
    mode: str = field(default="fast", metadata={"help": "how", "choices": ("fast", "slow")})
    verbose: bool = field(default=False, metadata={"help": "say more"})
    colour: bool = field(default=True, metadata={"help": "in colour", "negatable": True})
    names: tuple[str, ...] = field(default=("a", "b"), metadata={"help": "comma-separated names"})
    size: tuple[int, int] = field(default=(32, 24), metadata={"help": "WxH"})
    limit: int | None = field(default=None, metadata={"help": "at most this many (default: all)"})
    shape: tuple[int, int] | None = field(default=None, metadata={"help": "WxH or native", "none": "native"})
    switch: bool | None = field(
        default=None,
        metadata={"help": "on, off or auto", "choices": {"auto": None, "on": True, "off": False}},
    )
    n_rounds: int = field(default=3, metadata={"help": "rounds", "flag": "--rounds"})
    tasks: tuple[str, ...] | None = field(default=None, metadata=tasks_flag("to use"))
    inner: Inner = field(default_factory=Inner)
    unflagged: float = 2.0


def parser_of(settings: type = Example, **kwargs) -> argparse.ArgumentParser:
    parser = Parser(prog="example", formatter_class=HelpFormatter)
    add_flags(parser, settings, **kwargs)
    return parser


def test_flags_types_and_defaults_come_from_the_fields() -> None:
    parser = parser_of()
    flags = [a.option_strings[0] for a in parser._actions if a.option_strings and a.dest != "help"]
    assert flags == [
        *("--batch-size", "--rate", "--mode", "--verbose", "--colour", "--names", "--size", "--limit"),
        *("--shape", "--switch", "--rounds", "--tasks", "--depth"),
    ]
    defaults = vars(parser.parse_args([]))
    assert defaults["batch_size"] == 8 and defaults["rounds"] == 3 and defaults["switch"] == "auto"
    assert settings_from_args(Example, parser.parse_args([])) == Example()

    argv = (
        "--batch-size 4 --rate 0.25 --mode slow --verbose --no-colour --size 64x48 --limit 3 --shape Native"
    )
    argv += " --switch off --rounds 9 --tasks Suturing,Knot_Tying --tasks Suturing --depth 2"
    args = parser.parse_args([*argv.split(), "--names", "x, y"])
    assert settings_from_args(Example, args) == Example(
        batch_size=4,
        rate=0.25,
        mode="slow",
        verbose=True,
        colour=False,
        names=("x", "y"),
        size=(64, 48),
        limit=3,
        shape=None,
        switch=False,
        n_rounds=9,
        tasks=("Suturing", "Knot_Tying"),
        inner=Inner(depth=2.0),
    )
    assert settings_from_args(Example, parser.parse_args(["--shape", "16x8"])).shape == (16, 8)
    assert settings_from_args(Example, args, mode="fast", unflagged=1.0).unflagged == 1.0


def test_help_shows_each_field_help_and_its_default_as_the_flag_takes_it() -> None:
    text = " ".join(parser_of().format_help().split())
    for expected in [
        "--batch-size BATCH_SIZE items per step (default: 8)",
        "--rate RATE a rate, 50% at most (default: 0.5)",
        "--mode {fast,slow} how (default: fast)",
        "--names NAMES comma-separated names (default: a,b)",
        "--size SIZE WxH (default: 32x24)",
        "--limit LIMIT at most this many (default: all)",
        "--shape SHAPE WxH or native (default: native)",
        "--switch {auto,on,off} on, off or auto (default: auto)",
        "--rounds ROUNDS rounds (default: 3)",
        "--tasks TASKS tasks to use, comma-separated (or repeat the flag)",
        "--depth DEPTH how deep (default: 1.5)",
    ]:
        assert expected in text, expected
    assert "--verbose say more --colour" in text  # store_true: no default shown
    assert "--unflagged" not in text and "--hidden" not in text


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", " NaN"])
def test_non_finite_floats_are_a_usage_error_naming_the_flag(value, capsys) -> None:
    with pytest.raises(SystemExit) as exit_status:
        parser_of().parse_args([f"--rate={value}"])  # "-inf" alone reads as a flag
    assert exit_status.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "argument --rate: must be a finite number" in err[0], err
    with pytest.raises(SystemExit):
        parser_of().parse_args([f"--depth={value}"])  # a nested field too
    assert "argument --depth: must be a finite number" in capsys.readouterr().err


def test_bad_words_are_usage_errors(capsys) -> None:
    for argv, message in [
        (["--rate", "fast"], "invalid float value: 'fast'"),
        (["--size", "big"], "size 'big' is not WIDTHxHEIGHT"),
        (["--switch", "maybe"], "invalid choice: 'maybe'"),
        (["--batch-size", "1.5"], "invalid int value"),
    ]:
        with pytest.raises(SystemExit):
            parser_of().parse_args(argv)
        assert message in capsys.readouterr().err


def test_only_orders_and_skip_leaves_out_and_defaults_replace_the_class_defaults() -> None:
    parser = parser_of(only=("inner.depth", "mode"))
    assert [a.dest for a in parser._actions if a.dest != "help"] == ["depth", "mode"]
    assert settings_from_args(Example, parser.parse_args(["--depth", "3"])) == Example(inner=Inner(depth=3.0))
    skipped = parser_of(skip=("tasks", "inner.depth"))
    assert not {"tasks", "depth"} & set(vars(skipped.parse_args([])))
    custom = parser_of(defaults=Example(batch_size=2, names=("z",)))
    assert settings_from_args(Example, custom.parse_args([])) == Example(batch_size=2, names=("z",))


def test_mistakes_in_settings_are_caught_when_the_flags_are_added() -> None:
    @dataclass
    class Typo:
        x: int = field(default=1, metadata={"help": "x", "chioces": (1, 2)})

    @dataclass
    class AlwaysOn:
        on: bool = field(default=True, metadata={"help": "on"})

    @dataclass
    class Unparsed:
        when: complex = field(default=1j, metadata={"help": "when"})

    for settings in (Typo, AlwaysOn, Unparsed):
        with pytest.raises(TypeError):
            parser_of(settings)
    with pytest.raises(TypeError, match="no flag for nothing"):
        parser_of(only=("nothing",))
    with pytest.raises(TypeError, match="no field nothing"):
        settings_from_args(Example, parser_of().parse_args([]), nothing=1)


def test_flag_type_parses_a_word_as_the_field_flag_does() -> None:
    size = flag_type(TrainSettings, "size")
    assert size("store") is None and size(" Store ") is None and size("32x24") == (32, 24)
    with pytest.raises(argparse.ArgumentTypeError):
        size("32by24")


COMMANDS = [
    ("synth", SynthSettings, ["out"]),
    ("ingest", IngestSettings, ["root", "store"]),
    ("train", TrainSettings, ["store", "run"]),
    ("embed", EmbedSettings, ["run", "store", "out.parquet"]),
    ("evaluate", EvaluateSettings, ["table.parquet", "out"]),
    ("segment", SegmentSettings, ["store", "table.parquet", "out"]),
    ("recognise", RecogniseSettings, ["run", "source.mcap", "--model", "out"]),
]


@pytest.mark.parametrize(("command", "settings", "positional"), COMMANDS, ids=[c[0] for c in COMMANDS])
def test_every_command_without_flags_gives_the_settings_defaults(command, settings, positional) -> None:
    args = build_parser().parse_args([command, *positional])
    assert settings_from_args(settings, args) == settings()


def test_the_commands_special_flags_parse_as_before() -> None:
    parser = build_parser()
    train = parser.parse_args(["train", "s", "r", "--size", "store", "--val-surgeons", "none"])
    assert settings_from_args(TrainSettings, train).val_surgeons == ()
    train = parser.parse_args(
        ["train", "s", "r", "--tasks", "Suturing", "--tasks", "Knot_Tying,Suturing", "--cameras", "both"]
    )
    settings = settings_from_args(TrainSettings, train)
    assert settings.tasks == ("Suturing", "Knot_Tying") and settings.cameras == ("left", "right")
    assert settings_from_args(
        TrainSettings, parser.parse_args(["train", "s", "r", "--size", "32x24"])
    ).size == (
        32,
        24,
    )
    synth = parser.parse_args(["synth", "o", "--quirks", "off", "--jitter", "2", "--surgeons", "B,C"])
    assert synth.quirks == "off"
    settings = settings_from_args(SynthSettings, synth)
    assert settings.quirks is False and settings.knobs.jitter == 2.0 and settings.surgeons == ("B", "C")
    evaluate = parser.parse_args(["evaluate", "t", "o", "--splits", "3", "--baselines", ""])
    settings = settings_from_args(EvaluateSettings, evaluate)
    assert settings.n_splits == 3 and settings.baselines == ()
