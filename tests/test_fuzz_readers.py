"""Property-based fuzz tests of the readers that take the user's own files.

The JIGSAWS text readers (kinematics, transcriptions, meta files, Experimental_setup fold lists, and
``discover`` over a tree) and the store's trial files (``surgeme inspect``, ``Store`` reads, the
``mcap_reader`` functions, and ``recognise``'s source) get valid files in the release's or the store's
real format, mutated by Hypothesis: truncations, byte flips, odd whitespace, Unicode, huge numbers, empty
files, CRLF line ends, extra and missing columns, non-ASCII digits. Every call either parses correctly
(checked against a strict reference parser, or against the intact file's values) or raises a
``SurgemeError`` whose message is one line naming the file; never another exception.

``make test`` runs the ``surgeme-fuzz`` profile: a fixed set of examples (derandomised) in seconds.
``SURGEME_FUZZ=long`` runs ``surgeme-fuzz-long``: thousands of fresh random examples per test::

    SURGEME_FUZZ=long .venv/bin/python -m pytest -q tests/test_fuzz_readers.py -p no:cacheprovider
"""

from __future__ import annotations

import os
import re
import struct
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import currently_in_test_context, event, example, given, settings
from hypothesis import strategies as st
from mcap.writer import MCAP0_MAGIC

from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import (
    KINEMATICS_BOUND,
    JigsawsFormatError,
    MetaRow,
    Segment,
    discover,
    read_folds,
    read_kinematics,
    read_meta,
    read_transcription,
)
from surgeme.store import inspect, mcap_reader
from surgeme.store.quantise import dequantise_flow
from surgeme.store.store import Store, open_store
from surgeme.synth.layout import format_kinematics, format_meta, format_transcription
from surgeme.vocabulary import N_KINEMATICS, SKILLS
from tests.synthetic import ingest, make_tree

settings.register_profile("surgeme-fuzz", max_examples=150, deadline=None, database=None, derandomize=True)
settings.register_profile("surgeme-fuzz-long", max_examples=5000, deadline=None, database=None)
PROFILE = settings.get_profile(
    "surgeme-fuzz-long" if os.environ.get("SURGEME_FUZZ") == "long" else "surgeme-fuzz"
)


def fuzz(share: float = 1.0) -> settings:
    """The profile's settings with ``share`` of its examples (the store files' tests read more bytes)."""
    return settings(PROFILE, max_examples=max(1, round(PROFILE.max_examples * share)))


def assert_one_line(error: BaseException, path: Path) -> None:
    """``error`` is a SurgemeError whose message is one line naming ``path``."""
    assert isinstance(error, SurgemeError), f"{type(error).__name__}: {error}"
    message = str(error)
    assert len(message.splitlines()) == 1, repr(message)
    assert str(path) in message, message


@contextmanager
def surgeme_error_or_success(path: Path) -> Iterator[list[BaseException]]:
    """The block succeeds, or raises a one-line SurgemeError naming ``path`` (recorded in the list)."""
    raised: list[BaseException] = []
    try:
        yield raised
    except Exception as error:
        assert_one_line(error, path)
        raised.append(error)
    if currently_in_test_context():  # --hypothesis-show-statistics shows the share of each
        event("refused" if raised else "read")


# --- mutations of text files -----------------------------------------------------------------------

NASTY = st.sampled_from(
    [
        *("", " ", "\t", "  ", "\n", "\r\n", "\r", "\n\n", "\x0b", "\x0c", "\x1c", "\x85", "\u00a0"),
        *("\u2003", "\u2028", "\ufeff", "\x00", "\x7f", "é", "\U0001f600", "\ud800"),
        *("0", "-0", "+1", "1e400", "-1e400", "1e-400", "1e6", "1000001", "9" * 400, "1" * 5000),
        *("4294967296", "99999999999", "nan", "NaN", "inf", "-Infinity", "1_0", "1__0", "0x10", "1.5.5"),
        *("\u0661\u0662", "\u0663.\u0665", "\uff11\uff12", "\U0001d7cf", "\u00b2", "\u0663"),
        *("+", "-", ".", "e5", "1e", "G1", "G0", "G7", "G15", "G16", "G\u0663", "g1", "G01"),
        *("N", "I", "E", "X", "Suturing_B001", "Suturing_B001_000001_000009.txt"),
    ]
)
"""Tokens and characters that break readers: whitespace of every kind, Unicode, huge numbers, other
numerals, near-miss gestures and skills (a lone surrogate becomes bytes that are not UTF-8)."""

TOKEN = st.one_of(
    NASTY,
    st.text(max_size=6),
    st.integers(-(10**30), 10**30).map(str),
    st.floats().map(repr),
    st.floats(-2e6, 2e6).map(lambda value: f"{value:15.8f}"),
)
INDEX = st.integers(0, 10**6)
"""Which line, token or position (taken modulo what the file has)."""

TEXT_OP = st.one_of(
    st.tuples(st.just("replace_token"), INDEX, INDEX, TOKEN),
    st.tuples(st.just("insert_token"), INDEX, INDEX, TOKEN),
    st.tuples(st.just("delete_token"), INDEX, INDEX),
    st.tuples(st.just("insert_text"), INDEX, TOKEN),
    st.tuples(st.just("delete_range"), INDEX, st.integers(1, 40)),
    st.tuples(st.just("truncate"), INDEX),
    st.tuples(st.sampled_from(["delete_line", "duplicate_line", "swap_lines", "join_lines"]), INDEX),
    st.tuples(st.just("separators"), INDEX, st.sampled_from([" ", "\t", "\u00a0", "  ", "\t\t", ""])),
    st.tuples(st.just("line_ends"), st.sampled_from(["\r\n", "\r", "\n\n", " \n", "\n\u00a0"])),
    st.tuples(st.sampled_from(["empty", "blank", "no_final_newline"])),
)
BYTE_OP = st.one_of(
    st.tuples(st.just("flip_bit"), INDEX, st.integers(0, 7)),
    st.tuples(st.just("set_byte"), INDEX, st.integers(0, 255)),
    st.tuples(st.just("encode"), st.sampled_from(["utf-16", "latin-1", "utf-8-sig", "cp1252"])),
)
MUTATIONS = st.lists(st.one_of(TEXT_OP, TEXT_OP, BYTE_OP), max_size=4)


def _token_spans(line: str) -> list[re.Match]:
    return list(re.finditer(r"\S+", line))


def _edit_token(text: str, op: tuple) -> str:
    lines = text.split("\n")
    number = op[1] % len(lines)
    line, spans = lines[number], _token_spans(lines[number])
    if not spans:
        return text
    span = spans[op[2] % len(spans)]
    if op[0] == "replace_token":
        line = line[: span.start()] + op[3] + line[span.end() :]
    elif op[0] == "insert_token":
        line = line[: span.start()] + op[3] + " " + line[span.start() :]
    else:
        line = line[: span.start()] + line[span.end() :]
    lines[number] = line
    return "\n".join(lines)


def mutate_text(text: str, op: tuple) -> str:
    kind = op[0]
    if kind in ("replace_token", "insert_token", "delete_token"):
        return _edit_token(text, op)
    if kind == "insert_text":
        at = op[1] % (len(text) + 1)
        return text[:at] + op[2] + text[at:]
    if kind == "delete_range":
        at = op[1] % (len(text) + 1)
        return text[:at] + text[at + op[2] :]
    if kind == "truncate":
        return text[: op[1] % (len(text) + 1)]
    if kind in ("delete_line", "duplicate_line", "swap_lines", "join_lines"):
        lines = text.split("\n")
        number = op[1] % len(lines)
        if kind == "delete_line":
            del lines[number]
        elif kind == "duplicate_line":
            lines.insert(number, lines[number])
        elif number + 1 < len(lines):
            if kind == "swap_lines":
                lines[number], lines[number + 1] = lines[number + 1], lines[number]
            else:
                lines[number : number + 2] = [lines[number] + " " + lines[number + 1]]
        return "\n".join(lines)
    if kind == "separators":
        lines = text.split("\n")
        number = op[1] % len(lines)
        lines[number] = re.sub(r"[ \t]+", op[2], lines[number])
        return "\n".join(lines)
    if kind == "line_ends":
        return text.replace("\n", op[1])
    if kind == "empty":
        return ""
    if kind == "blank":
        return " \n\t\n\n"
    assert kind == "no_final_newline"
    return text.rstrip("\n")


def mutate(text: str, ops: list[tuple]) -> bytes:
    """The file's bytes after ``ops``, text edits first, then byte edits of its UTF-8 encoding."""
    encoding = "utf-8"
    for op in ops:
        if op[0] == "encode":
            encoding = op[1]
        elif op[0] not in ("flip_bit", "set_byte"):
            text = mutate_text(text, op)
    data = bytearray(text.encode(encoding, "surrogatepass" if encoding == "utf-8" else "replace"))
    for op in ops:
        if op[0] in ("flip_bit", "set_byte") and data:
            at = op[1] % len(data)
            data[at] = data[at] ^ (1 << op[2]) if op[0] == "flip_bit" else op[2]
    return bytes(data)


@contextmanager
def user_file(data: bytes, name: str) -> Iterator[Path]:
    """``data`` in a file of its own, made for one example."""
    with tempfile.TemporaryDirectory(prefix="surgeme-fuzz-") as folder:
        path = Path(folder) / name
        path.write_bytes(data)
        yield path


def read_text_as_readers_do(path: Path) -> str | None:
    try:
        return path.read_text()
    except UnicodeDecodeError:
        return None


def read_as_the_reference_does(
    path: Path, read: Callable[[Path], Any], reference: Callable[[str], Any]
) -> tuple[Any, Any] | None:
    """``read(path)``, which must refuse ``path`` (in one line naming it) exactly where the strict
    ``reference`` parser of its text finds no valid file: (what it read, what the reference read), or None
    when it refused."""
    decoded = read_text_as_readers_do(path)
    expected = None if decoded is None else reference(decoded)
    with surgeme_error_or_success(path) as raised:
        parsed = read(path)
    if raised:
        assert isinstance(raised[0], JigsawsFormatError) and raised[0].path == path
        assert expected is None, f"refused a valid file: {raised[0]}"
        return None
    assert expected is not None, "accepted a file its format does not allow"
    return parsed, expected


# --- reference parsers: the formats of docs/jigsaws.md, strictly -------------------------------------

_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|infinity|nan)", re.I)
"""A number as C's printf writes one (ASCII digits, no ``_``), or an infinity or NaN (refused later)."""
_INTEGER = re.compile(r"[0-9]{1,9}")
_GESTURE = re.compile(r"G(?:[1-9]|1[0-5])")


def expected_kinematics(text: str) -> np.ndarray | None:
    """76 finite numbers within the bound on every line, blank lines at the end ignored; else None."""
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    rows = [line.split() for line in lines]
    if not rows or any(len(r) != N_KINEMATICS or not all(_NUMBER.fullmatch(t) for t in r) for r in rows):
        return None
    values = np.array([[float(t) for t in r] for r in rows])
    if not np.isfinite(values).all() or (np.abs(values) > KINEMATICS_BOUND).any():
        return None
    return values


def expected_segments(text: str, n_frames: int | None) -> tuple[Segment, ...] | None:
    segments: list[Segment] = []
    previous_end = 0
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3:
            return None
        start, end, gesture = parts
        if not (_INTEGER.fullmatch(start) and _INTEGER.fullmatch(end) and _GESTURE.fullmatch(gesture)):
            return None
        first, last = int(start), int(end)
        if first < 1 or last < first or first <= previous_end or (n_frames is not None and last > n_frames):
            return None
        segments.append(Segment(gesture, first - 1, last - 1))
        previous_end = last
    return tuple(segments) or None


def expected_meta(text: str) -> dict[str, MetaRow] | None:
    rows: dict[str, MetaRow] = {}
    for line in text.splitlines():
        fields = [f.strip() for f in line.split("\t") if f.strip()]
        if not fields:
            continue
        if len(fields) != 9:
            return None
        name, skill, *scores = fields
        if name in rows or skill not in SKILLS or not all(_INTEGER.fullmatch(s) for s in scores):
            return None
        total, *elements = (int(s) for s in scores)
        rows[name] = MetaRow(name, skill, total, tuple(elements))
    return rows


# --- valid files in the release's format ---------------------------------------------------------------


def kinematics_text(rows: int, seed: int) -> tuple[str, np.ndarray]:
    values = np.random.default_rng(seed).uniform(-3, 3, (rows, N_KINEMATICS))
    return format_kinematics(values), values


def segment_rows(longest: int, gap: int = 40) -> st.SearchStrategy[list[tuple[int, int, str]]]:
    """Valid 1-based (start, end, gesture) rows: in order, each after a gap of 0 or more frames."""
    parts = st.tuples(st.integers(0, gap), st.integers(1, longest), st.integers(1, 15))
    return st.lists(parts, min_size=1, max_size=6).map(_placed)


def _placed(parts: list[tuple[int, int, int]]) -> list[tuple[int, int, str]]:
    placed, end = [], 0
    for gap, length, gesture in parts:
        placed.append((end + gap + 1, end + gap + length, f"G{gesture}"))
        end += gap + length
    return placed


META_ROWS = st.lists(
    st.tuples(
        st.sampled_from("BCDEFGHI"),
        st.integers(1, 5),
        st.sampled_from(SKILLS),
        st.lists(st.integers(1, 5), min_size=6, max_size=6),
    ),
    min_size=1,
    max_size=5,
    unique_by=lambda row: row[:2],
).map(lambda rows: [(f"Suturing_{s}{n:03d}", skill, tuple(scores)) for s, n, skill, scores in rows])


# --- the text readers -------------------------------------------------------------------------------


@fuzz()
@given(rows=st.integers(1, 3), seed=st.integers(0, 2**32 - 1), ops=MUTATIONS)
@example(rows=1, seed=0, ops=[("replace_token", 0, 3, "\u0663.\u0665")])  # was read as 3.5
@example(rows=2, seed=0, ops=[("replace_token", 1, 0, "1_0")])  # was read as 10.0
@example(rows=1, seed=0, ops=[("replace_token", 0, 75, "\uff11\uff12")])  # full-width digits, read as 12.0
@example(rows=1, seed=0, ops=[("separators", 0, "\u00a0"), ("line_ends", "\r\n")])
@example(rows=1, seed=0, ops=[("replace_token", 0, 0, "1" * 5000)])
def test_kinematics_parse_exactly_or_raise_one_line(rows: int, seed: int, ops: list[tuple]) -> None:
    text, values = kinematics_text(rows, seed)
    with user_file(mutate(text, ops), "Suturing_B001.txt") as path:
        read = read_as_the_reference_does(path, read_kinematics, expected_kinematics)
        if read is None:
            return
        parsed, expected = read
        assert parsed.dtype == np.float64 and parsed.shape == expected.shape
        np.testing.assert_array_equal(parsed, expected)
        if not ops:  # the intact file round-trips its values to the printed precision
            np.testing.assert_allclose(parsed, values, rtol=0, atol=5e-9)


@fuzz()
@given(segments=segment_rows(300), n_frames=st.one_of(st.none(), st.integers(0, 3000)), ops=MUTATIONS)
@example(segments=[(1, 9, "G1")], n_frames=None, ops=[("replace_token", 0, 1, "9" * 5000)])  # ValueError
@example(segments=[(1, 9, "G1")], n_frames=10, ops=[("replace_token", 0, 0, "1" * 4301)])  # ValueError
@example(segments=[(80, 219, "G1")], n_frames=None, ops=[("replace_token", 0, 0, "\u0668\u0660")])
@example(segments=[(80, 219, "G1")], n_frames=None, ops=[("line_ends", "\r\n"), ("separators", 0, "\t")])
def test_transcriptions_parse_exactly_or_raise_one_line(
    segments: list[tuple[int, int, str]], n_frames: int | None, ops: list[tuple]
) -> None:
    with user_file(mutate(format_transcription(segments), ops), "Suturing_B001.txt") as path:
        read = read_as_the_reference_does(
            path, lambda p: read_transcription(p, n_frames), lambda text: expected_segments(text, n_frames)
        )
        if read is None:
            return
        parsed, expected = read
        assert parsed == expected
        if not ops:
            assert parsed == tuple(Segment(g, start - 1, end - 1) for start, end, g in segments)


@fuzz()
@given(rows=META_ROWS, ops=MUTATIONS)
@example(rows=[("Suturing_B001", "N", (3, 2, 1, 2, 2, 3))], ops=[("replace_token", 0, 2, "1" * 5000)])
@example(rows=[("Suturing_B001", "N", (3, 2, 1, 2, 2, 3))], ops=[("replace_token", 0, 4, "4294967296")])
@example(rows=[("Suturing_B001", "E", (3, 2, 1, 2, 2, 3))], ops=[("replace_token", 0, 5, "\u0663")])
@example(
    rows=[("Suturing_B001", "I", (3, 2, 1, 2, 2, 3))], ops=[("line_ends", "\r\n"), ("duplicate_line", 0)]
)
def test_meta_files_parse_exactly_or_raise_one_line(
    rows: list[tuple[str, str, tuple[int, ...]]], ops: list[tuple]
) -> None:
    with user_file(mutate(format_meta(rows), ops), "meta_file_Suturing.txt") as path:
        read = read_as_the_reference_does(path, read_meta, expected_meta)
        if read is None:
            return
        parsed, expected = read
        assert parsed == expected
        if not ops:
            assert parsed == {n: MetaRow(n, skill, sum(s), s) for n, skill, s in rows}


_FOLD_FILES = {
    ("UserOut", "1_Out"): ["B001", "B002"],
    ("UserOut", "2_Out"): ["C001", "C002"],
    ("SuperTrialOut", "1_Out"): ["B001", "C001"],
    ("SuperTrialOut", "2_Out"): ["B002", "C002"],
}


def _test_file(root: Path, balance: str, protocol: str, fold: str) -> Path:
    return (
        root
        / "Experimental_setup/Suturing"
        / balance
        / "GestureClassification"
        / protocol
        / fold
        / "itr_1/Test.txt"
    )


def _setup_root(root: Path, texts: dict[tuple[str, str], bytes], balance: str) -> Path:
    for (protocol, fold), data in texts.items():
        test_file = _test_file(root, balance, protocol, fold)
        test_file.parent.mkdir(parents=True, exist_ok=True)
        test_file.write_bytes(data)
    return root


@pytest.fixture(scope="module")
def setup_roots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A JIGSAWS root with only Experimental_setup, for each balance: its folders are made once (they are
    slow to make on some disks) and each example writes its own Test.txt files."""
    return {balance: tmp_path_factory.mktemp(f"fuzz-{balance}") for balance in ("Balanced", "unBalanced")}


def _fold_text(trials: list[str]) -> str:
    return "".join(
        f"Suturing_{t}_{80 * k + 1:06d}_{80 * k + 79:06d}.txt   G1\n" for t in trials for k in (0, 1)
    )


@fuzz(0.5)
@given(
    which=st.sampled_from(sorted(_FOLD_FILES)),
    balance=st.sampled_from(["Balanced", "unBalanced"]),
    ops=MUTATIONS,
)
@example(which=("UserOut", "1_Out"), balance="Balanced", ops=[("set_byte", 0, 0xFF)])  # UnicodeDecodeError
@example(
    which=("UserOut", "2_Out"), balance="Balanced", ops=[("replace_token", 0, 0, "Suturing_B001_1_2.txt")]
)
def test_fold_lists_read_or_raise_one_line(
    setup_roots: dict[str, Path], which: tuple[str, str], balance: str, ops: list[tuple]
) -> None:
    texts = {key: _fold_text(trials).encode() for key, trials in _FOLD_FILES.items()}
    texts[which] = mutate(texts[which].decode(), ops)
    root = _setup_root(setup_roots[balance], texts, balance)
    with surgeme_error_or_success(root) as raised:
        folds = read_folds(root, "Suturing")
    if raised:
        assert isinstance(raised[0], JigsawsFormatError)
        return
    for protocol, folder_name in (("louo", "UserOut"), ("loso", "SuperTrialOut")):
        for trial, fold in folds.get(protocol, {}).items():
            assert (folder_name, fold) in _FOLD_FILES and re.fullmatch(r".+_[A-Z][0-9]{3}", trial)
    if not ops:
        trials = ("B001", "B002", "C001", "C002")
        assert folds == {
            "louo": {f"Suturing_{t}": {"B": "1_Out", "C": "2_Out"}[t[0]] for t in trials},
            "loso": {f"Suturing_{t}": f"{t[-1]}_Out" for t in trials},
        }


def test_a_fold_list_that_is_a_folder_is_one_line(tmp_path: Path) -> None:
    """Found by hand beside the fuzzing: ``itr_1/Test.txt`` as a folder was an IsADirectoryError."""
    texts = {key: _fold_text(trials).encode() for key, trials in _FOLD_FILES.items()}
    root = _setup_root(tmp_path, texts, "Balanced")
    test_file = _test_file(root, "Balanced", "UserOut", "1_Out")
    test_file.unlink()
    test_file.mkdir()
    with pytest.raises(JigsawsFormatError, match="cannot read fold list") as error:
        read_folds(root, "Suturing")
    assert_one_line(error.value, test_file)


_TRIAL_FILES = {
    "kinematics": "Suturing/kinematics/AllGestures/Suturing_B001.txt",
    "transcription": "Suturing/transcriptions/Suturing_B001.txt",
    "meta": "Suturing/meta_file_Suturing.txt",
}


@pytest.fixture(scope="module")
def tree_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A JIGSAWS root's folders for one trial, and its video (which ``discover`` does not open)."""
    root = tmp_path_factory.mktemp("fuzz-tree")
    for relative in _TRIAL_FILES.values():
        (root / relative).parent.mkdir(parents=True, exist_ok=True)
    (root / "Suturing/video").mkdir()
    (root / "Suturing/video/Suturing_B001_capture1.avi").touch()
    return root


@fuzz(0.5)
@given(
    which=st.sampled_from(sorted(_TRIAL_FILES)),
    segments=segment_rows(4, gap=3),
    rows=st.integers(1, 3),
    ops=MUTATIONS,
)
def test_discover_uses_or_skips_a_mutated_trial_never_crashes(
    tree_root: Path, which: str, segments: list[tuple[int, int, str]], rows: int, ops: list[tuple]
) -> None:
    """A trial whose files are damaged is skipped with a one-line reason (a damaged meta file stops the
    command with a one-line error); one that parses is used with exactly what its files say."""
    n_frames = segments[-1][1] + rows - 1
    texts = {
        "kinematics": kinematics_text(n_frames, 0)[0],
        "transcription": format_transcription(segments),
        "meta": format_meta([("Suturing_B001", "N", (3, 2, 1, 2, 2, 3))]),
    }
    root = tree_root
    for key, relative in _TRIAL_FILES.items():
        (root / relative).write_bytes(mutate(texts[key], ops) if key == which else texts[key].encode())
    with surgeme_error_or_success(root) as raised:
        tree = discover(root)
    if raised:
        assert which == "meta" and isinstance(raised[0], JigsawsFormatError)
        return
    assert len(tree.trials) + len(tree.skipped) == 1
    for line in tree.skip_lines():
        assert len(line.splitlines()) == 1, repr(line)
    kinematics = read_text_as_readers_do(root / _TRIAL_FILES["kinematics"])
    values = None if kinematics is None else expected_kinematics(kinematics)
    transcription = read_text_as_readers_do(root / _TRIAL_FILES["transcription"])
    expected = (
        None if values is None or transcription is None else expected_segments(transcription, len(values))
    )
    if tree.trials:
        trial = tree.trials[0]
        assert values is not None and trial.n_kinematics_rows == len(values)
        assert trial.segments == expected
    elif tree.skipped[0].reason.startswith("no row in"):
        assert which == "meta"
    else:
        assert values is None or expected is None, tree.skipped[0].reason


# --- the store's trial files ------------------------------------------------------------------------


def record_starts(data: bytes) -> dict[int, list[int]]:
    """Opcode -> offsets of the file's top-level MCAP records (the data and the summary section)."""
    starts: dict[int, list[int]] = {}
    position = len(MCAP0_MAGIC)
    while position + 9 <= len(data) - len(MCAP0_MAGIC):
        opcode, length = data[position], struct.unpack_from("<Q", data, position + 1)[0]
        starts.setdefault(opcode, []).append(position)
        position += 9 + length
    return starts


OPCODES = st.sampled_from(
    [0x01, 0x02, 0x03, 0x04, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D, 0x0E, 0x0F]
)
"""Header, Footer, Schema, Channel, Chunk, MessageIndex, ChunkIndex, Attachment, AttachmentIndex,
Statistics, Metadata, MetadataIndex, SummaryOffset, DataEnd."""
WHERE = st.one_of(
    st.tuples(st.just("record"), OPCODES, INDEX, st.integers(-4, 64)),  # a record's opcode, length, fields
    st.tuples(st.just("anywhere"), INDEX, INDEX, st.just(0)),
)
BYTES = st.one_of(
    st.binary(min_size=1, max_size=24),
    st.integers(1, 24).map(bytes),
    st.integers(1, 24).map(lambda n: b"\xff" * n),
)
DAMAGE = st.lists(
    st.one_of(
        st.tuples(st.just("truncate"), WHERE),
        st.tuples(st.just("flip_bit"), WHERE, st.integers(0, 7)),
        st.tuples(st.just("set_byte"), WHERE, st.integers(0, 255)),
        st.tuples(st.just("overwrite"), WHERE, BYTES),
        st.tuples(st.just("delete"), WHERE, st.integers(1, 64)),
        st.tuples(st.just("insert"), WHERE, BYTES),
        st.tuples(st.just("append"), BYTES),
    ),
    min_size=1,
    max_size=3,
)


def damage(data: bytes, ops: list[tuple]) -> bytes:
    """The file after ``ops``; positions are near a record of a kind, or anywhere."""
    starts = record_starts(data)
    everything = sorted(o for offsets in starts.values() for o in offsets)
    buffer = bytearray(data)
    for op in ops:
        if op[0] == "append":
            buffer += op[1]
            continue
        if not buffer:
            continue
        kind, opcode, nth, delta = op[1]
        if kind == "record":
            offsets = starts.get(opcode) or everything
            at = offsets[nth % len(offsets)] + delta
        else:
            at = (nth * 1_000_003 + opcode) % len(buffer)
        at = min(max(at, 0), len(buffer) - 1)
        if op[0] == "truncate":
            del buffer[at:]
        elif op[0] == "flip_bit":
            buffer[at] ^= 1 << op[2]
        elif op[0] == "set_byte":
            buffer[at] = op[2]
        elif op[0] == "overwrite":
            buffer[at : at + len(op[2])] = op[2]
        elif op[0] == "delete":
            del buffer[at : at + op[2]]
        else:
            buffer[at:at] = op[2]
    return bytes(buffer)


TRIAL = "Suturing_B001"
FILE = f"Suturing/{TRIAL}.mcap"


class Intact(dict):
    """What a correct read of a damaged copy must give: the intact file's bytes, tables and values (a
    short repr, for Hypothesis's report of a failing example)."""

    def __repr__(self) -> str:
        return f"Intact({', '.join(self)})"


@pytest.fixture(scope="module")
def trial_files(tmp_path_factory: pytest.TempPathFactory) -> Intact:
    """One 10 s trial at 64x48, flow at 32x24, stored with H.264 and with JPEG video."""
    base = tmp_path_factory.mktemp("fuzz-store")
    make_tree(base / "jigsaws", tasks=["Suturing"], surgeons=["B"], trials=1, seconds=1, size=(64, 48))
    files = Intact()
    for video in ("h264", "jpeg"):
        store = base / f"store-{video}"
        assert ingest(base / "jigsaws", store, flow="dis", size=(32, 24), video_format=video).exit_status == 0
        opened = open_store(store)
        files[video] = Intact(
            bytes=(store / FILE).read_bytes(),
            trials=opened.trials,
            segments=opened.segments,
            info=mcap_reader.read_trial_info(store / FILE),
            kinematics=opened.kinematics(TRIAL),
            flow=np.stack(list(opened.iter_flow(TRIAL))),
        )
    return files


def validation_fails(path: Path) -> bool:
    try:
        inspect.validate(path)
    except SurgemeError:
        return True
    return False


@contextmanager
def damaged_copy(original: Intact, ops: list[tuple]) -> Iterator[tuple[Path, Store]]:
    """A damaged copy of the trial file, made for one example, and a Store whose index lists it."""
    with tempfile.TemporaryDirectory(prefix="surgeme-fuzz-") as folder:
        path = Path(folder) / FILE
        path.parent.mkdir()
        path.write_bytes(damage(original["bytes"], ops))
        yield path, Store(Path(folder), original["trials"], original["segments"])


# Damage that made the mcap_reader functions (and so ``surgeme recognise FILE.mcap``) raise another
# exception than a SurgemeError, found by this file (the reader that raised it, what it raised): each is
# now a one-line "damaged or unreadable" error naming the file.
KEY_ERROR = [("flip_bit", ("record", 0x0F, 1, 23), 0)]  # a schema's id: iter_images, KeyError
STRUCT_ERROR = [("flip_bit", ("record", 0x08, 2, 44), 5)]  # a chunk index's map length: all, struct.error
MEMORY_ERROR = [("flip_bit", ("record", 0x06, 1, 51), 0)]  # a chunk's records length: read_flow, MemoryError
OVERFLOW = [("set_byte", ("record", 0x06, 1, 52), 178)]  # the same field: read_flow, OverflowError
TYPE_ERROR = [("set_byte", ("record", 0x03, 1, 58), 112)]  # a schema's descriptor: read_flow, TypeError
PROTOBUF = [("flip_bit", ("record", 0x03, 1, 44), 3)]  # the same: read_flow, protobuf DecodeError
SEEK = [("flip_bit", ("record", 0x02, 0, 15), 4)]  # the footer's summary start: all, OSError (Errno 22)
ZSTD = [("flip_bit", ("record", 0x06, 0, 57), 3)]  # a chunk's zstd frame: iter_images, ZstdError
END_OF_FILE = [("set_byte", ("record", 0x0D, 0, 13), 144)]  # metadata index: read_trial_info, EndOfFile
NOT_UTF8 = [("set_byte", ("record", 0x0F, 0, 59), 170)]  # a schema's name: all, UnicodeDecodeError
HUGE_LENGTH = [("set_byte", ("record", 0x08, 5, 5), 169)]  # a record's length: all, RecordLengthLimitExceeded
SCHEMA = [("flip_bit", ("record", 0x0F, 0, 49), 0)]  # a schema's name: iter_images, McapError
DECODER = [
    ("set_byte", ("record", 0x0F, 0, 63), 50)
]  # a schema's encoding: iter_images, DecoderNotFoundError
MAGIC = [("flip_bit", ("record", 0x0F, 0, 13), 0)]  # a record's opcode: read_kinematics, InvalidMagic
CRC = [("flip_bit", ("record", 0x06, 4, 41), 6)]  # a chunk's header: read_kinematics, CRCValidationError


@fuzz(0.7)
@given(ops=DAMAGE)
@example(ops=STRUCT_ERROR)
@example(ops=SEEK)
@example(ops=[("truncate", ("anywhere", 0, 0, 0))])
@example(ops=[("append", b"\x00" * 8)])
def test_inspect_summarises_validates_and_checks_a_damaged_file(
    trial_files: Intact, ops: list[tuple]
) -> None:
    with damaged_copy(trial_files["h264"], ops) as (path, _):
        for call in (inspect.describe, inspect.validate, inspect.check_file):
            with surgeme_error_or_success(path):
                call(path)


@fuzz(0.4)
@given(ops=DAMAGE)
@example(ops=MEMORY_ERROR)
@example(ops=CRC)
@example(ops=[("overwrite", ("record", 0x06, 0, 41), bytes(4))])  # no CRC: the values must still hold
def test_store_reads_of_a_damaged_file_are_exact_or_one_line(trial_files: Intact, ops: list[tuple]) -> None:
    original = trial_files["h264"]
    with damaged_copy(original, ops) as (path, store):
        with surgeme_error_or_success(path) as raised:
            kinematics = store.kinematics(TRIAL)
        if not raised:
            np.testing.assert_array_equal(kinematics, original["kinematics"])
        with surgeme_error_or_success(path) as raised:
            flow = np.stack(list(store.iter_flow(TRIAL)))
        if not raised:
            np.testing.assert_array_equal(flow, original["flow"])
        with surgeme_error_or_success(path) as raised:
            some = store.flow_at(TRIAL, [0, 7, len(original["flow"]) - 1])
        if not raised:
            np.testing.assert_array_equal(some, original["flow"][[0, 7, -1]])


@fuzz(0.4)
@given(ops=DAMAGE)
@example(ops=STRUCT_ERROR)
@example(ops=MEMORY_ERROR)
@example(ops=OVERFLOW)
@example(ops=TYPE_ERROR)
@example(ops=PROTOBUF)
@example(ops=SEEK)
@example(ops=END_OF_FILE)
@example(ops=NOT_UTF8)
@example(ops=HUGE_LENGTH)
@example(ops=MAGIC)
@example(ops=CRC)
def test_mcap_reader_reads_of_a_damaged_file_are_exact_or_one_line(
    trial_files: dict, ops: list[tuple]
) -> None:
    original = trial_files["h264"]
    with damaged_copy(original, ops) as (path, _):
        with surgeme_error_or_success(path) as raised:
            info, topics = mcap_reader.read_trial_summary(path)
        if not raised and not validation_fails(path):
            # The seeking read checks no CRC over the metadata record (the data section's CRC covers it):
            # only a file that passes ``inspect --validate`` must read as the intact one.
            assert info == original["info"] and topics["/kinematics"] == "surgeme.Kinematics"
        with surgeme_error_or_success(path) as raised:
            kinematics = mcap_reader.read_kinematics(path)
        if not raised:
            np.testing.assert_array_equal(kinematics, original["kinematics"])
        with surgeme_error_or_success(path) as raised:
            flow = mcap_reader.read_flow(path, 7)
        if not raised:
            np.testing.assert_array_equal(flow, dequantise_flow(original["flow"][7]))


@fuzz(0.25)
@given(video=st.sampled_from(["h264", "jpeg"]), ops=DAMAGE)
@example(video="h264", ops=KEY_ERROR)
@example(video="h264", ops=ZSTD)
@example(video="h264", ops=SCHEMA)
@example(video="h264", ops=DECODER)
def test_video_of_a_damaged_file_decodes_or_is_one_line(
    trial_files: dict, video: str, ops: list[tuple]
) -> None:
    """``surgeme recognise FILE.mcap`` plays the file's left camera (``open_source``); training on
    images reads ``Store.gray_frames``."""
    from surgeme.segmentation.online import open_source  # torch, loaded only here

    original = trial_files[video]
    height, width = (
        int(original["trials"].loc[TRIAL, "video_height"]),
        int(original["trials"].loc[TRIAL, "video_width"]),
    )
    with damaged_copy(original, ops) as (path, store):
        with surgeme_error_or_success(path):
            for image in open_source(path).frames():
                assert image.dtype == np.uint8 and image.shape == (height, width, 3)
        with surgeme_error_or_success(path) as raised:
            frames = store.gray_frames(TRIAL, "left", (32, 24))
        if not raised:
            assert frames.shape == (int(original["trials"].loc[TRIAL, "n_frames"]), 24, 32)


def test_a_store_file_that_is_not_mcap_at_all_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "Suturing_B001.mcap"
    for data in (b"", b"\x89MCAP0\r", MCAP0_MAGIC, MCAP0_MAGIC * 2, b"not an mcap file\n" * 10):
        path.write_bytes(data)
        for call in (inspect.describe, inspect.validate, inspect.check_file, mcap_reader.read_trial_info):
            with surgeme_error_or_success(path) as raised:
                call(path)
            assert raised, f"{call.__name__} accepted {data!r}"


def test_a_frame_that_is_not_a_jpeg_is_one_line(trial_files: Intact, tmp_path: Path) -> None:
    """A JPEG frame that OpenCV cannot decode was yielded as None, to crash whatever read it (the chunk
    CRCs hold: the bytes are as written, by another writer)."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from surgeme.segmentation.online import open_source

    source, path = tmp_path / "intact.mcap", tmp_path / "Suturing_B001.mcap"
    source.write_bytes(trial_files["jpeg"]["bytes"])
    with open(source, "rb") as stream, open(path, "wb") as out:
        reader, writer = make_reader(stream), Writer(out)
        writer.start()
        summary = reader.get_summary()
        schemas = {i: writer.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channels = {
            i: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
            for i, c in summary.channels.items()
        }
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        for _, channel, message in reader.iter_messages(topics=["/camera/left/image"]):
            image = CompressedImage.FromString(message.data)
            if message.log_time > 0:
                image.data = b"not a JPEG image"
            writer.add_message(
                channels[channel.id], message.log_time, image.SerializeToString(), message.publish_time
            )
        writer.finish()
    assert next(mcap_reader.iter_images(path))[1].shape == (48, 64, 3)  # the first frame is intact
    for frames in (mcap_reader.iter_images(path), open_source(path).frames()):
        with pytest.raises(SurgemeError, match="frame 1 is not a JPEG image") as error:
            list(frames)
        assert_one_line(error.value, path)
