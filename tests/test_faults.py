"""Nothing lost, nothing silent: every fault a user can meet, on tiny synthetic sets, with its outcome.

Each test reproduces one fault (a concurrent writer, a killed run, a source missing for a moment, a
failed upgrade, bit-rot, a bad meta file, a store that is not the tables', a full disk, a read-only
folder, ...) and asserts what the user gets: no good store file lost (every one still passes
``inspect --validate``), one line naming the file and the fault, and the documented exit status.
Processes a test starts are gone when it ends. Full disks and read-only folders are made for real, in
a private mount namespace (``unshare``); those tests are skipped where the machine cannot make one.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from surgeme.cli import main
from surgeme.files import is_temporary
from surgeme.store import open_store
from surgeme.store.inspect import validate
from surgeme.store.store import store_files
from tests.conftest import ROOT, SURGEME, copy_store, error_line, no_temporaries, start, surgeme
from tests.synthetic import ingest, make_tree


def intact(store: Path) -> dict[str, int]:
    """name -> mtime of every store file, each checked record by record (inspect --validate)."""
    files = store_files(store)
    for path in files:
        validate(path)
    return {p.name: p.stat().st_mtime_ns for p in files}


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, grandchildren, ...), from /proc."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(entry.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Suturing, surgeons B, C, D, one 4 s trial each, 160x120 video with both cameras."""
    root = tmp_path_factory.mktemp("faults") / "jigsaws"
    make_tree(root, tasks=["Suturing"], surgeons=["B", "C", "D"], trials=1, seconds=4, size=(160, 120))
    return root


@pytest.fixture(scope="module")
def store(tree: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    store = tmp_path_factory.mktemp("faults-store") / "store"
    assert ingest(tree, store, flow="dis").exit_status == 0
    return store


@pytest.fixture(scope="module")
def long_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Long enough (4 trials of 15 s at 320x240) that an ingest can be caught in the middle."""
    root = tmp_path_factory.mktemp("faults-long") / "jigsaws"
    make_tree(root, tasks=["Suturing"], surgeons=["B", "C"], trials=2, seconds=15, size=(320, 240))
    return root


def wait_for(condition, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


# --- data loss ---------------------------------------------------------------------------------


def test_a_second_writer_is_refused_with_the_holder_named_and_can_wait(
    long_tree: Path, tmp_path: Path
) -> None:
    store = tmp_path / "store"
    first = start("ingest", long_tree, store, "--size", "160x120", "--workers", "1")
    try:
        wait_for(lambda: (store / ".surgeme.lock.owner").is_file())
        second = surgeme("ingest", long_tree, store, "--size", "160x120")
        assert second.returncode == 2
        line = error_line(second)
        assert str(store) in line and f"pid {first.pid}" in line and "surgeme ingest" in line
        waiting = start("ingest", long_tree, store, "--size", "160x120", "--wait")
        out, err = waiting.communicate(timeout=600)
        assert waiting.returncode == 0, err
        assert "4 up to date" in out  # it waited for the first writer, then found its work done
    finally:
        first.wait(timeout=600)
    assert first.returncode == 0, first.stderr.read()
    assert len(intact(store)) == 4 and no_temporaries(store)


def test_kill_9_of_a_parallel_ingest_leaves_no_process_and_the_next_run_completes(
    long_tree: Path, tmp_path: Path
) -> None:
    store = tmp_path / "store"
    run = start("ingest", long_tree, store, "--size", "160x120", "--workers", "2")
    wait_for(lambda: len([p for p in store.rglob("*") if is_temporary(p)]) >= 2)
    below = descendants(run.pid)
    assert len(below) >= 3  # the fork server and two workers
    os.kill(run.pid, signal.SIGKILL)
    run.wait(timeout=10)
    wait_for(lambda: not any(alive(pid) for pid in below), timeout=15)
    left = [p for p in store.rglob("*") if is_temporary(p)]
    assert left and not [p for p in left if p.suffix == ".mcap"]  # no half-written file looks like a trial
    assert not [p for p in store.glob("*/*.mcap") if is_temporary(p)]
    again = surgeme("ingest", long_tree, store, "--size", "160x120", "--workers", "2")
    assert again.returncode == 0, again.stderr
    assert len(intact(store)) == 4 and no_temporaries(store)


def test_a_source_missing_for_a_moment_keeps_every_file(tree: Path, store: Path, tmp_path: Path) -> None:
    root = tmp_path / "jigsaws"
    shutil.copytree(tree, root)
    mine = copy_store(store, tmp_path / "store")
    before = intact(mine)
    kinematics = root / "Suturing" / "kinematics"
    kinematics.rename(tmp_path / "moved-away")
    result = surgeme("ingest", root, mine, "--size", "160x120", "--flow", "dis")
    assert result.returncode == 1  # every trial skipped for a missing file: a failure, said once each
    assert intact(mine) == before
    assert result.stderr.count("stale ") == 3 and "kept" in result.stderr
    assert "3 stale kept" in result.stdout and "3 trials" in result.stdout
    (tmp_path / "moved-away").rename(kinematics)
    back = surgeme("ingest", root, mine, "--size", "160x120", "--flow", "dis")
    assert back.returncode == 0 and "3 up to date" in back.stdout
    assert intact(mine) == before


def test_prune_is_the_only_way_a_stale_file_goes(tree: Path, store: Path, tmp_path: Path) -> None:
    root = tmp_path / "jigsaws"
    shutil.copytree(tree, root)
    mine = copy_store(store, tmp_path / "store")
    for path in root.rglob("Suturing_C001*"):
        path.unlink()
    kept = surgeme("ingest", root, mine, "--size", "160x120", "--flow", "dis")
    assert kept.returncode == 0 and "1 stale kept" in kept.stdout
    assert "Suturing_C001.mcap" in intact(mine)
    assert "Suturing_C001" in open_store(mine).trials.index  # still in the index: the file is there
    pruned = surgeme("ingest", root, mine, "--size", "160x120", "--flow", "dis", "--prune")
    assert pruned.returncode == 0 and "1 pruned" in pruned.stdout
    assert sorted(intact(mine)) == ["Suturing_B001.mcap", "Suturing_D001.mcap"]


def test_a_failed_two_camera_upgrade_keeps_the_left_camera_file(
    tree: Path, store: Path, tmp_path: Path
) -> None:
    root = tmp_path / "jigsaws"
    shutil.copytree(tree, root)
    mine = copy_store(store, tmp_path / "store")
    before = intact(mine)
    (root / "Suturing" / "video" / "Suturing_B001_capture2.avi").unlink()
    result = surgeme("ingest", root, mine, "--size", "160x120", "--flow", "dis", "--cameras", "both")
    assert result.returncode == 1
    assert "failed Suturing_B001" in result.stderr and "previous store file is kept" in result.stderr
    after = intact(mine)
    assert after["Suturing_B001.mcap"] == before["Suturing_B001.mcap"]
    assert open_store(mine).trials.loc["Suturing_B001", "cameras"] == ["left"]
    assert open_store(mine).trials.loc["Suturing_C001", "cameras"] == ["left", "right"]
    assert no_temporaries(mine)


# --- silent wrong results ----------------------------------------------------------------------


def _flip_a_chunk(path: Path, topic: str) -> None:
    """Flip bytes in the middle of one ``topic`` chunk (bit-rot that leaves the summary intact)."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    channel = next(c.id for c in summary.channels.values() if c.topic == topic)
    chunk = next(c for c in summary.chunk_indexes if channel in c.message_index_offsets)
    data = bytearray(path.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 8] = bytes(b ^ 0x5A for b in data[middle : middle + 8])
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("topic", ["/camera/left/flow", "/kinematics"])
def test_bit_rot_is_an_error_naming_the_file_and_verify_rewrites_it(
    tree: Path, store: Path, tmp_path: Path, topic: str
) -> None:
    mine = copy_store(store, tmp_path / "store")
    damaged = mine / "Suturing" / "Suturing_C001.mcap"
    _flip_a_chunk(damaged, topic)
    run = tmp_path / "run"
    result = surgeme("train", mine, run, "--size", "32x24", "--epochs", "1", "--embedding-dim", "8")
    assert result.returncode == 2
    line = error_line(result)
    assert str(damaged) in line and "damaged" in line and "ingest" in line
    quick = surgeme("ingest", tree, mine, "--size", "160x120", "--flow", "dis")
    assert quick.returncode == 0 and "3 up to date" in quick.stdout  # the summary still checks out
    verified = surgeme("ingest", tree, mine, "--size", "160x120", "--flow", "dis", "--verify")
    assert verified.returncode == 0 and "1 ingested" in verified.stdout and "damaged" in verified.stderr
    intact(mine)


def test_a_duplicate_meta_row_is_an_error_naming_file_line_and_trial(tree: Path, tmp_path: Path) -> None:
    root = tmp_path / "jigsaws"
    shutil.copytree(tree, root)
    meta = root / "Suturing" / "meta_file_Suturing.txt"
    lines = meta.read_text().splitlines()
    meta.write_text("\n".join([*lines, lines[0].replace("\t3\t", "\t5\t", 1)]) + "\n")
    result = surgeme("ingest", root, tmp_path / "store")
    assert result.returncode == 2
    line = error_line(result)
    assert f"{meta}:{len(lines) + 1}" in line and "Suturing_B001" in line and "second row" in line
    assert not (tmp_path / "store" / "index.parquet").exists()


def test_a_missing_meta_file_is_reported_once(tree: Path, tmp_path: Path) -> None:
    root = tmp_path / "jigsaws"
    shutil.copytree(tree, root)
    (root / "Suturing" / "meta_file_Suturing.txt").unlink()
    result = surgeme("ingest", root, tmp_path / "store", "--size", "160x120", "--flow", "dis")
    assert result.returncode == 1
    mentions = [line for line in result.stderr.splitlines() if "meta_file_Suturing.txt" in line]
    assert len(mentions) == 1 and "missing file" in mentions[0] and "3 trials" in mentions[0]
    assert "no row" not in result.stderr


@pytest.fixture(scope="module")
def tables(store: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A learned and an untrained embeddings table of the store (run folder ``run-table`` beside them)."""
    return _tables(store, tmp_path_factory.mktemp("faults-tables"), "table")


def _tables(store: Path, tmp_path: Path, name: str) -> tuple[Path, Path]:
    run = tmp_path / f"run-{name}"
    args = ["--size", "32x24", "--epochs", "1", "--embedding-dim", "8", "--batch-size", "8", "--quiet"]
    assert main(["train", str(store), str(run), *args]) == 0
    learned, untrained = tmp_path / f"{name}.parquet", tmp_path / f"{name}-untrained.parquet"
    assert main(["embed", str(run), str(store), str(learned), "--quiet"]) == 0
    assert main(["embed", str(run), str(store), str(untrained), "--untrained", "--quiet"]) == 0
    return learned, untrained


def test_tables_of_two_stores_and_another_stores_baseline_are_refused(
    tree: Path, store: Path, tables: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other"
    assert ingest(tree, other, flow="farneback", size=(80, 60)).exit_status == 0
    first = tables
    second = _tables(other, tmp_path, "second")
    fast = ["--trees", "5", "--umap", "none", "--protocols", "random", "--quiet"]
    capsys.readouterr()
    assert main(["evaluate", *map(str, first + second), str(tmp_path / "mixed"), *fast]) == 2
    assert "2 different stores" in capsys.readouterr().err
    assert main(["evaluate", *map(str, first), str(tmp_path / "wrong"), "--store", str(other), *fast]) == 2
    assert "not the store the tables were embedded from" in capsys.readouterr().err
    allowed = tmp_path / "allowed"
    assert main(["evaluate", *map(str, first + second), str(allowed), "--allow-mixed-stores", *fast]) == 0
    results = json.loads((allowed / "results.json").read_text())["results"]
    stores = {r["store"] for r in results if r["representation"] == "learned"}
    assert len(stores) == 2 and all(s.startswith(("store (", "other (")) for s in stores)
    markdown = (allowed / "report.md").read_text()
    assert all(s in markdown for s in stores)


# --- one line, never a traceback ---------------------------------------------------------------


def test_a_store_file_listed_in_the_index_but_missing(store: Path, tmp_path: Path) -> None:
    mine = copy_store(store, tmp_path / "store")
    (mine / "Suturing" / "Suturing_D001.mcap").unlink()
    result = surgeme("train", mine, tmp_path / "run", "--size", "32x24", "--epochs", "1")
    assert result.returncode == 2
    line = error_line(result)
    assert "Suturing_D001.mcap" in line and "missing" in line


def test_an_index_with_the_wrong_schema(store: Path, tmp_path: Path) -> None:
    mine = copy_store(store, tmp_path / "store")
    pd.DataFrame({"trial": ["x"]}).to_parquet(mine / "index.parquet")
    result = surgeme("train", mine, tmp_path / "run", "--size", "32x24")
    assert result.returncode == 2 and "not a store index" in error_line(result)


def test_output_paths_that_are_files_or_folders(store: Path, tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("mine")
    result = surgeme("train", store, tmp_path / "a-file", "--size", "32x24")
    assert result.returncode == 2 and "not a folder" in error_line(result)
    (tmp_path / "someones").mkdir()
    (tmp_path / "someones" / "notes.txt").write_text("mine")
    result = surgeme("train", store, tmp_path / "someones", "--size", "32x24")
    assert result.returncode == 2 and "holds no run" in error_line(result)
    run = tmp_path / "run"
    assert (
        main(["train", str(store), str(run), "--size", "32x24", "--epochs", "1", "--embedding-dim", "8"]) == 0
    )
    (tmp_path / "out.parquet").mkdir()
    started = time.monotonic()
    result = surgeme("embed", run, store, tmp_path / "out.parquet")
    assert result.returncode == 2 and "is a folder" in error_line(result)
    assert len(result.stderr.strip().splitlines()) == 1  # refused before computing
    assert time.monotonic() - started < 30


def test_bad_numbers_are_refused(store: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["train", str(store), str(tmp_path / "r"), "--size", "32x24", "--checkpoint-every", "-1"]) == 2
    )
    assert "--checkpoint-every" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "t.parquet"), str(tmp_path / "o"), "--trees", "0"]) == 2
    assert "--trees" in capsys.readouterr().err


def test_a_killed_checkpoint_save_leaves_nothing_after_the_next_run(store: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["train", str(store), str(run), "--size", "32x24", "--epochs", "1", "--embedding-dim", "8"]
    assert main(args) == 0
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    left = run / f".checkpoint.tmp{int(dead.stdout)}-0badc0de.pt"
    left.write_bytes(b"half a checkpoint")
    ours = run / f".checkpoint.pt.tmp{int(dead.stdout)}-0badc0de"
    ours.write_bytes(b"half a checkpoint")
    assert main([*args, "--epochs", "2", "--resume"]) == 0
    assert not left.exists() and not ours.exists() and no_temporaries(run)


def test_a_video_shorter_than_its_kinematics_is_a_warning_with_what_was_dropped(
    tree: Path, tmp_path: Path
) -> None:
    root = tmp_path / "jigsaws"
    shutil.copytree(tree, root)
    kinematics = root / "Suturing" / "kinematics" / "AllGestures" / "Suturing_B001.txt"
    rows = kinematics.read_text().splitlines()
    kinematics.write_text("\n".join(rows + rows[-200:]) + "\n")  # 200 rows past the end of the video
    result = surgeme(
        "ingest", root, tmp_path / "store", "--size", "160x120", "--flow", "dis", "--tasks", "Suturing"
    )
    assert result.returncode == 0
    (warning,) = [line for line in result.stderr.splitlines() if "Suturing_B001: the video has" in line]
    assert (
        "warning:" in warning and "kinematics rows are not stored" in warning and "gesture segment" in warning
    )


# --- full disk and read-only folders, for real -------------------------------------------------


def _namespace_works() -> bool:
    try:
        probe = subprocess.run(["unshare", "-rm", "true"], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


namespaces = pytest.mark.skipif(
    not _namespace_works(),
    reason="needs unshare (user and mount namespaces) to make a full or read-only disk",
)


def in_namespace(setup: str, *argv: str | Path, after: str = "true") -> subprocess.CompletedProcess:
    """``surgeme argv`` after the shell ``setup`` (mounts) in a private mount namespace, then ``after``
    (which sees the namespace's mounts, e.g. to list what a full disk was left holding)."""
    command = " ".join(f"'{a}'" for a in [*SURGEME, *map(str, argv)])
    script = f"{setup} && {{ {command}; rc=$?; {after}; exit $rc; }}"
    return subprocess.run(
        ["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=600
    )


_EACH = """
import json, sys
from surgeme.cli import main
for argv in json.loads(sys.argv[1]):
    try:
        status = main(argv)
    except SystemExit as stop:
        status = stop.code
    print(json.dumps({"status": status}), flush=True)
    print("\\f", file=sys.stderr, flush=True)
"""


def each_in_namespace(setup: str, cases: list[tuple]) -> list[subprocess.CompletedProcess]:
    """Every ``surgeme argv`` of ``cases`` after ``setup`` in one private mount namespace, in one process
    (which imports torch once, not once a command); one result per command, its stdout the status."""
    argvs = json.dumps([[str(a) for a in argv] for argv in cases])
    command = " ".join(f"'{a}'" for a in [sys.executable, "-c", _EACH, argvs])
    script = f"{setup} && {command}"
    done = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=600
    )
    assert done.returncode == 0, done.stderr
    statuses = [json.loads(line)["status"] for line in done.stdout.splitlines()]
    errors = done.stderr.split("\f\n")[: len(cases)]
    return [
        subprocess.CompletedProcess(argv, s, "", e)
        for argv, s, e in zip(cases, statuses, errors, strict=True)
    ]


def read_only(folder: Path) -> str:
    return f"mount --bind '{folder}' '{folder}' && mount -o remount,ro,bind '{folder}'"


def small_disk(folder: Path, size: str) -> str:
    return f"mount -t tmpfs -o size={size} tmpfs '{folder}'"


def leftovers(folder: Path) -> str:
    """A shell command printing ``LEFT <path>`` for each temporary file under ``folder``."""
    return f"find '{folder}' -name '.*.tmp*' | sed 's/^/LEFT /'"


@namespaces
def test_a_full_disk_in_ingest_and_train_is_one_line_and_leaves_no_temporary(
    tree: Path, store: Path, tmp_path: Path
) -> None:
    disk = tmp_path / "disk"
    disk.mkdir()
    result = in_namespace(
        small_disk(disk, "300k"),
        "ingest", tree, disk / "store", "--size", "160x120", "--flow", "dis",
        after=leftovers(disk),
    )  # fmt: skip
    assert result.returncode in (1, 2) and "Traceback" not in result.stderr
    assert "No space left on device" in result.stderr and "LEFT" not in result.stdout
    failed = [line for line in result.stderr.splitlines() if "failed Suturing_" in line]
    assert len(failed) == 3 and all("No space left on device" in line for line in failed)
    train = in_namespace(
        small_disk(disk, "2m"),
        "train", store, disk / "run", "--size", "32x24", "--epochs", "1", "--cache-dir", tmp_path / "cache",
        after=leftovers(disk),
    )  # fmt: skip
    assert train.returncode == 2 and "LEFT" not in train.stdout
    line = error_line(train)
    assert "No space left on device" in line and str(disk / "run") in line


@namespaces
def test_a_full_disk_while_the_cache_is_built_is_one_line_not_a_bus_error(
    store: Path, tmp_path: Path
) -> None:
    """A cache that would not fit is refused before it is built; built anyway, the full disk is one line
    naming the cache's file (the memory-mapped cache of earlier versions was killed by SIGBUS here)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    cache = disk / "cache"
    argv = ["train", store, tmp_path / "run", "--size", "32x24", "--epochs", "1", "--cache-dir", cache]
    refused = in_namespace(small_disk(disk, "1m"), *argv, after=leftovers(disk))
    assert refused.returncode == 2 and "LEFT" not in refused.stdout, refused.stderr
    line = error_line(refused)
    assert f"{disk / 'cache'}: the decoded cache needs about" in line and "--ignore-free-space" in line
    train = in_namespace(small_disk(disk, "1m"), *argv, "--ignore-free-space", after=leftovers(disk))
    assert train.returncode == 2 and "LEFT" not in train.stdout, train.stderr
    line = error_line(train)
    assert "No space left on device" in line and str(disk / "cache") in line


@namespaces
def test_read_only_folders_are_one_line_errors_and_train_can_cache_elsewhere(
    tree: Path,
    store: Path,
    tables: tuple[Path, Path],
    tiny_store: Path,
    segment_run: Path,
    sliding_table: Path,
    segmented: tuple[Path, dict],
    tmp_path: Path,
) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    mine = copy_store(store, tmp_path / "store")
    run = tables[0].parent / "run-table"
    segmented_folder = segmented[0]
    trial = next((tiny_store / "Suturing").glob("*.mcap"))
    plan = tmp_path / "plan.toml"
    plan.write_text(f'store = "{tiny_store}"\n[[recipe]]\nname = "tiny"\nsize = "32x24"\nepochs = 1\n')
    cases = [
        (
            "synth",
            locked / "tree",
            "--tasks",
            "Suturing",
            "--surgeons",
            "B",
            "--trials",
            "1",
            "--seconds",
            "2",
        ),
        ("ingest", tree, locked / "store", "--size", "160x120"),
        ("train", mine, locked / "run", "--size", "32x24", "--epochs", "1"),
        ("embed", run, mine, locked / "e.parquet"),
        ("evaluate", *tables, locked / "report", "--umap", "none"),
        ("segment", tiny_store, sliding_table, locked / "segmentation"),
        ("recognise", segment_run, trial, "--model", segmented_folder, "--out", locked / "predicted.mcap"),
        ("experiment", plan, locked / "experiment"),
        ("demo", locked / "demo"),
    ]
    for argv, result in zip(cases, each_in_namespace(read_only(locked), cases), strict=True):
        assert result.returncode == 2, (argv, result.stderr)
        line = error_line(result)
        assert str(locked) in line and "Read-only file system" in line, line
    refused = in_namespace(
        read_only(mine), "train", mine, tmp_path / "run", "--size", "32x24", "--epochs", "1"
    )
    assert refused.returncode == 2 and "--cache-dir" in error_line(refused)
    cached = in_namespace(
        read_only(mine),
        "train", mine, tmp_path / "run", "--size", "32x24", "--epochs", "1",
        "--cache-dir", tmp_path / "cache",
    )  # fmt: skip
    assert cached.returncode == 0, cached.stderr
    assert (tmp_path / "run" / "checkpoint.pt").is_file() and any((tmp_path / "cache").iterdir())
