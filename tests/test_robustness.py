"""What a hostile but realistic user meets: absurd numbers, two writers of one folder, SIGTERM, non-ASCII
digits, OpenCV's own log lines, and temporaries that must never look like outputs."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from surgeme.arguments import parse_size
from surgeme.cli import main
from surgeme.errors import SurgemeError
from surgeme.files import atomic_path, is_temporary, temporary_path
from surgeme.ingest.jigsaws import JigsawsFormatError, read_kinematics, read_meta, read_transcription
from surgeme.learners.checkpoint import read_checkpoint
from surgeme.learners.embed import embed
from surgeme.learners.run_folder import CHECKPOINT
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.learners.train import train
from surgeme.locks import WriterLock
from surgeme.segmentation.run import segment
from surgeme.segmentation.settings import SegmentSettings
from surgeme.store import open_store
from surgeme.synth.settings import Knobs, SynthSettings
from surgeme.vocabulary import parse_trial_name
from tests.conftest import TINY_MODEL, no_temporaries, start, surgeme

KINEMATICS_ROW = " ".join(["0.1"] * 76)


@pytest.mark.parametrize(
    ("settings", "flag"),
    [
        (TrainSettings(lr=float("inf")), "--lr"),
        (TrainSettings(weight_decay=float("nan")), "--weight-decay"),
        (TrainSettings(views=float("inf")), "--views"),
        (SegmentSettings(smoothing=float("nan")), "--smoothing"),
        (SegmentSettings(tau=float("inf")), "--tau"),
        (SynthSettings(seconds=float("inf")), "--seconds"),
        (SynthSettings(knobs=Knobs(jitter=float("nan"))), "--jitter"),
    ],
)
def test_every_float_setting_refuses_non_finite_values(settings, flag):
    with pytest.raises(SurgemeError, match=f"{flag} must be a finite number"):
        settings.check()


def test_non_finite_flags_are_one_line_before_any_work(tmp_path, capsys):
    store, table = tmp_path / "store", tmp_path / "sliding.parquet"  # never read: the flags are refused first
    cases = [
        ["train", str(store), str(tmp_path / "run"), "--lr", "inf"],
        ["segment", str(store), str(table), str(tmp_path / "seg"), "--smoothing", "nan"],
        ["synth", str(tmp_path / "tree"), "--seconds", "inf"],
    ]
    for argv in cases:  # a usage error, refused while the flags are parsed
        with pytest.raises(SystemExit) as stop:
            main(argv)
        assert stop.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "must be a finite number" in err[0], err
    assert not (tmp_path / "run").exists() and not (tmp_path / "seg").exists()


def test_a_kinematics_value_beyond_any_physical_bound_is_named_with_file_and_line(tmp_path):
    path = tmp_path / "Suturing_B001.txt"
    path.write_text(f"{KINEMATICS_ROW}\n{' '.join(['0.1'] * 40 + ['1e300'] + ['0.1'] * 35)}\n")
    with pytest.raises(JigsawsFormatError, match=r"Suturing_B001.txt:2: value 1e\+300 in column 41"):
        read_kinematics(path)
    path.write_text(f"{KINEMATICS_ROW}\n{' '.join(['-250.5'] * 76)}\n")  # large but physical: kept
    assert read_kinematics(path).shape == (2, 76)


def test_a_loss_that_turns_non_finite_stops_training_and_keeps_the_last_good_checkpoint(tiny_store, tmp_path):
    run = tmp_path / "run"
    settings = TrainSettings(
        tasks=("Suturing",),
        size=(32, 24),
        epochs=2,
        batch_size=8,
        embedding_dim=8,
        lr=1e30,
        checkpoint_every=1,
    )
    with pytest.raises(SurgemeError, match="training loss became nan in epoch 1"):
        train(tiny_store, run, settings, progress=False)
    state = read_checkpoint(run / CHECKPOINT)  # the step before the loss went wrong
    assert state.epoch == 0 and state.step >= 1
    assert all(torch.isfinite(v).all() for v in state.model.values() if v.is_floating_point())
    assert no_temporaries(run)


def test_a_second_segment_into_the_same_folder_is_refused(tiny_store, sliding_table, tmp_path, capsys):
    out = tmp_path / "segmented"
    with WriterLock(out, "segmentation folder"):
        assert main(["segment", str(tiny_store), str(sliding_table), str(out), "--epochs", "1"]) == 2
    err = capsys.readouterr().err
    assert "is being written by" in err and not (out / "results.json").exists()


def test_segment_takes_the_tables_hop_and_needs_no_table_for_the_kinematics(
    tiny_store, segment_run, tmp_path
):
    table = tmp_path / "hop10.parquet"
    embed(
        segment_run,
        tiny_store,
        table,
        EmbedSettings(policy="sliding", hop=10, tasks=("Suturing",)),
        progress=False,
    )
    small = SegmentSettings(**TINY_MODEL | {"epochs": 1}, protocols=("louo",), models=("causal",))
    results = segment(
        tiny_store, table, tmp_path / "from-table", dataclasses.replace(small, features=("embeddings",))
    )
    assert results["settings"]["hop"] == 10
    with pytest.raises(SurgemeError, match="not every 5"):
        segment(tiny_store, table, tmp_path / "refused", dataclasses.replace(small, hop=5), progress=False)
    with pytest.raises(SurgemeError, match="need an embeddings table"):
        segment(tiny_store, None, tmp_path / "refused", small, progress=False)
    out = tmp_path / "kinematics"
    argv = ["segment", str(tiny_store), str(out), "--features", "kinematics", "--protocols", "louo"]
    argv += ["--models", "causal", "--epochs", "1", "--stages", "1", "--layers", "2", "--channels", "4"]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["inputs"]["table"] is None and results["settings"]["hop"] == 5
    assert {r["features"] for r in results["results"]} == {"kinematics"}
    assert json.loads((out / "segmentation.json").read_text()) == results  # the earlier name, until 0.4.0
    method = (out / "segmentation.md").read_text().split("## ")[0]
    assert "Kinematics are the store's 76 raw columns" in method
    assert "optical flow" not in method and "Embeddings come from" not in method
    trials = open_store(tiny_store).trials
    assert results["tasks"]["Suturing"]["trials"] == int((trials["task"] == "Suturing").sum())


def test_sigterm_stops_recognise_like_ctrl_c_and_its_next_run_clears_a_dead_writers_temporary(
    tiny_store, segment_run, segmented, tmp_path
):
    out, _ = segmented
    trial = next((tiny_store / "Suturing").glob("*.mcap"))
    written = tmp_path / "online.mcap"
    run = start("recognise", segment_run, trial, "--model", out, "--out", written, "--realtime", "-q")
    deadline = time.monotonic() + 60
    while not [p for p in tmp_path.iterdir() if is_temporary(p)] and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(0.5)
    run.send_signal(signal.SIGTERM)
    _, stderr = run.communicate(timeout=30)
    assert run.returncode == 143, stderr
    assert "terminated; finished work is kept" in stderr and "Traceback" not in stderr
    assert list(tmp_path.iterdir()) == []  # neither a temporary nor a half-written output
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    abandoned = tmp_path / f".online.mcap.tmp{int(dead.stdout)}-0badc0de"
    abandoned.write_bytes(b"half a recording")
    done = surgeme("recognise", segment_run, trial, "--model", out, "--out", written, "-q")
    assert done.returncode == 0, done.stderr
    assert written.is_file() and not abandoned.exists()


def test_temporaries_never_carry_the_outputs_extension(tmp_path):
    for name in ("Suturing_B001.mcap", "results.json", "checkpoint.pt"):
        temporary = temporary_path(tmp_path / name)
        assert is_temporary(temporary) and temporary.name.startswith(f".{name}.tmp")
        assert not temporary.name.endswith(Path(name).suffix)
    with atomic_path(tmp_path / "video.avi", keep_extension=True) as temporary:
        assert temporary.name == "video.avi" and is_temporary(temporary.parent)
        temporary.write_bytes(b"frames")
        assert list(tmp_path.glob("*.avi")) == []
    assert [p.name for p in tmp_path.iterdir()] == ["video.avi"]


@pytest.mark.parametrize(
    "text",
    [
        "Suturing_B\u0660\u0660\u0661",  # Arabic-Indic digits
        "Suturing_B\uff10\uff10\uff11",  # full-width digits
        "Suturing_B00\u00b9",  # a superscript one
    ],
)
def test_trial_names_take_ascii_digits_only(text):
    with pytest.raises(ValueError):
        parse_trial_name(text)


def test_every_parsed_number_takes_ascii_digits_only(tmp_path):
    with pytest.raises(SurgemeError, match="not WIDTHxHEIGHT"):
        parse_size("\uff13\uff12\uff10x240")
    transcription = tmp_path / "Suturing_B001.txt"
    transcription.write_text("\u0661 50 G1\n")
    with pytest.raises(JigsawsFormatError, match=r"\.txt:1: "):
        read_transcription(transcription)
    meta = tmp_path / "meta_file_Suturing.txt"
    meta.write_text("Suturing_B001\tE\t\u0661\u0662\t2\t2\t2\t2\t2\t2\n")
    with pytest.raises(JigsawsFormatError, match=r"\.txt:1: "):
        read_meta(meta)


def test_an_unreadable_video_is_one_line_without_opencvs_own_warnings(tmp_path):
    video = tmp_path / "Suturing_B001_capture1.avi"
    video.write_bytes(b"RIFF")
    script = (
        "from surgeme.ingest.video import VideoReader\n"
        "try:\n    VideoReader(__import__('sys').argv[1])\nexcept Exception as error:\n    print(error)\n"
    )
    done = subprocess.run([sys.executable, "-c", script, str(video)], capture_output=True, text=True)
    assert "unreadable video" in done.stdout and done.stderr == "", done.stderr


def test_an_interrupted_command_exits_130_and_a_terminated_one_143():
    """SIGTERM (a batch scheduler's stop) unwinds like Ctrl-C: the same cleanup, its own exit status."""
    script = (
        "import os, signal, sys\n"
        "import surgeme.ingest.summary as summary\n"
        "from surgeme import cli\n"
        "summary.run = lambda args: os.kill(os.getpid(), getattr(signal, sys.argv[1]))\n"
        "sys.exit(cli.main(['summary', '.']))\n"
    )
    for name, status, word in (("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")):
        done = subprocess.run([sys.executable, "-c", script, name], capture_output=True, text=True)
        assert done.returncode == status, done.stderr
        assert f"{word}; finished work is kept" in done.stderr and "Traceback" not in done.stderr


def test_the_lock_clears_what_a_dead_writer_left_anywhere_in_the_folder(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    deep = tmp_path / "mcap" / "Suturing"
    deep.mkdir(parents=True)
    left = [deep / f".x.mcap.tmp{int(dead.stdout)}-00ff", tmp_path / f".old.tmp{int(dead.stdout)}-00ff.json"]
    mine = tmp_path / f".y.json.tmp{os.getpid()}-00ff"
    for path in [*left, mine]:
        path.write_text("half")
    with WriterLock(tmp_path, "folder"):
        assert not any(p.exists() for p in left) and mine.exists()


def test_kill_9_of_an_experiment_then_the_same_command_completes_and_leaves_no_temporary(
    tiny_store, tmp_path
):
    plan = tmp_path / "plan.toml"
    recipe = 'name = "tiny"\nsize = "32x24"\nepochs = 2\nbatch-size = 8\nembedding_dim = 8\n'
    evaluate = '[evaluate]\ntrees = 5\nprotocols = ["louo"]\ntargets = ["gesture"]\numap = "none"\n'
    plan.write_text(f'store = "{tiny_store}"\ntasks = ["Suturing"]\n{evaluate}[[recipe]]\n{recipe}')
    out = tmp_path / "experiment"
    run = start("experiment", plan, out, "-q")
    deadline = time.monotonic() + 120
    while not (out / "runs" / "tiny" / CHECKPOINT).is_file() and time.monotonic() < deadline:
        time.sleep(0.05)
    run.kill()  # SIGKILL: no cleanup of any kind runs
    run.wait(timeout=30)
    assert run.returncode == -signal.SIGKILL
    again = surgeme("experiment", plan, out, "-q")
    assert again.returncode == 0, again.stderr
    ranking = json.loads((out / "results.json").read_text())["ranking"]
    assert [r["recipe"] for r in ranking if r["kind"] == "recipe"] == ["tiny"]
    assert no_temporaries(out)
