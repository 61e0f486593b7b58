"""The synthetic generator against docs/jigsaws.md (the release's layout, formats, quirks and statistics),
point by point, and against the reader."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from surgeme.cli import build_parser, main
from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import discover, read_kinematics, read_transcription
from surgeme.locks import LOCK_FILE
from surgeme.synth import Knobs, SynthReport, layout, render
from surgeme.synth.grammar import plan_trial
from surgeme.synth.motion import TECHNIQUE_PATH, TECHNIQUE_TURN, Style, angular_velocity, simulate, technique
from surgeme.synth.placement import SETUP_TURN, TRIAL_FRACTION, Placement
from surgeme.vocabulary import KINEMATICS_COLUMNS, SURGEONS, TASK_GESTURES, TASKS
from tests.synthetic import make_tree

SIZE = (128, 96)
EXPECTED_SKILL = {"B": "N", "G": "N", "H": "N", "I": "N", "C": "I", "F": "I", "D": "E", "E": "E"}


def _columns(prefix: str) -> list[int]:
    return [i for i, c in enumerate(KINEMATICS_COLUMNS) if c.startswith(prefix)]


def _field(manipulator: str, names: str) -> list[int]:
    return [KINEMATICS_COLUMNS.index(f"{manipulator}_{n}") for n in names.split()]


POS = {m: _field(m, "x y z") for m in ("mtml", "mtmr", "psml", "psmr")}
ROT = {m: _field(m, "r11 r12 r13 r21 r22 r23 r31 r32 r33") for m in POS}
VEL = {m: _field(m, "vx vy vz") for m in POS}
OMEGA = {m: _field(m, "wx wy wz") for m in POS}
GRIP = {m: KINEMATICS_COLUMNS.index(f"{m}_gripper") for m in POS}


@pytest.fixture(scope="session")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> SynthReport:
    """All three tasks, one surgeon of each skill, two trials each: small, so no quirks."""
    out = tmp_path_factory.mktemp("tiny")
    return make_tree(
        out, tasks=TASKS, surgeons=("B", "C", "D"), trials=2, seconds=8, size=SIZE, progress=False
    )


@pytest.fixture(scope="session")
def quirky(tmp_path_factory: pytest.TempPathFactory) -> SynthReport:
    """One task with 16 requested trials: large enough for every quirk."""
    out = tmp_path_factory.mktemp("quirky")
    return make_tree(
        out, tasks=("Needle_Passing",), trials=2, seconds=4, size=(64, 48), seed=3, progress=False
    )


def _kinematics(report: SynthReport, name: str) -> np.ndarray:
    return read_kinematics(layout.kinematics_path(report.root, name))


def _frames(path: Path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            return frames
        frames.append(frame)


def test_small_set_is_all_usable_and_laid_out_as_the_release(tiny: SynthReport) -> None:
    assert len(tiny.usable) == 18 and not (tiny.unannotated or tiny.empty or tiny.missing or tiny.half_size)
    root = tiny.root
    for name in tiny.usable:
        task = name.rsplit("_", 1)[0]
        assert re.fullmatch(rf"{task}_[BCD]00[12]", name)
        for path in (
            root / task / "video" / f"{name}_capture1.avi",
            root / task / "video" / f"{name}_capture2.avi",
            root / task / "kinematics" / "AllGestures" / f"{name}.txt",
            root / task / "transcriptions" / f"{name}.txt",
        ):
            assert path.is_file() and path.stat().st_size > 0, path
    for task in TASKS:
        assert (root / task / f"meta_file_{task}.txt").is_file()
        assert "G1" in (root / task / "readme.txt").read_text()
    readme = (root / "Needle_Passing" / "readme.txt").read_text()
    assert "G9" not in readme and "G10" not in readme  # the release's readme omits them
    hidden = [p for p in root.rglob(".*") if p.name not in (".surgeme_synth", LOCK_FILE)]
    assert hidden == []  # no temporary file left behind


def test_kinematics_files_have_76_fixed_width_columns(tiny: SynthReport) -> None:
    field = re.compile(r" *-?\d+\.\d{8}")
    for name in tiny.usable:
        lines = layout.kinematics_path(tiny.root, name).read_text().splitlines()
        assert len(lines) == next(t.n_kinematics_rows for t in tiny.trials if t.name == name)
        for line in lines[:: max(1, len(lines) // 7)]:
            assert len(line) == 76 * 15
            parts = [line[i : i + 15] for i in range(0, len(line), 15)]
            assert all(field.fullmatch(p) and p.startswith(" ") for p in parts)
        values = _kinematics(tiny, name)
        assert values.shape[1] == 76
        for m in POS:
            assert np.abs(values[:, POS[m]]).max() < 0.5  # metres


def test_transcriptions_follow_format_and_grammar(tiny: SynthReport) -> None:
    line_format = re.compile(r"\d+ \d+ G\d+ ")
    for record in tiny.trials:
        path = layout.transcription_path(tiny.root, record.name)
        lines = path.read_text().split("\n")
        assert lines[-1] == "" and all(line_format.fullmatch(line) for line in lines[:-1])
        segments = read_transcription(path, record.n_kinematics_rows)
        gestures = [s.gesture for s in segments]
        assert set(gestures) <= set(TASK_GESTURES[record.task])
        assert segments[0].start >= 1  # unlabelled lead-in (0-based index of the first labelled frame)
        assert gestures[-1] == "G11"
        first = {"Suturing": {"G1", "G5", "G8"}, "Knot_Tying": {"G1", "G12"}, "Needle_Passing": {"G1"}}
        assert gestures[0] in first[record.task]
        loop = {"Suturing": "G3", "Needle_Passing": "G3", "Knot_Tying": "G15"}[record.task]
        assert loop in gestures
        for a, b in itertools.pairwise(segments):
            assert b.start > a.end


def test_durations_follow_skill_and_seconds() -> None:
    def lengths(skill: str, seconds: float) -> float:
        rng = np.random.default_rng(0)
        return float(
            np.median([plan_trial("Suturing", skill, seconds, 1.0, rng).n_frames for _ in range(30)])
        )

    assert 1500 < lengths("E", 60) < 2300
    assert lengths("N", 60) > 1.2 * lengths("E", 60)  # novices take longer
    assert lengths("E", 120) > 1.7 * lengths("E", 60)
    short = plan_trial("Knot_Tying", "E", 5, 1.0, np.random.default_rng(1))
    assert min(n for _, n, _ in short.segments) >= 50 and short.n_frames < 500


def test_tasks_and_skills_take_the_release_share_of_time() -> None:
    """--seconds is an expert's Suturing trial; on the release an expert's Knot_Tying trial is half as
    long, a Needle_Passing trial a quarter longer, and a Knot_Tying novice 1.6 times a Knot_Tying expert."""

    def median(task: str, skill: str) -> float:
        rng = np.random.default_rng(0)
        return float(np.median([plan_trial(task, skill, 90, 1.0, rng).n_frames for _ in range(40)]))

    suturing = median("Suturing", "E")
    assert 0.4 < median("Knot_Tying", "E") / suturing < 0.6
    assert 1.1 < median("Needle_Passing", "E") / suturing < 1.4
    assert median("Knot_Tying", "N") > 1.4 * median("Knot_Tying", "E")
    assert median("Needle_Passing", "I") < 0.85 * median("Needle_Passing", "E")


def test_meta_file_fields_skill_and_grs(tiny: SynthReport) -> None:
    for task in TASKS:
        lines = (tiny.root / task / f"meta_file_{task}.txt").read_text().splitlines()
        names = []
        for line in lines:
            fields = line.split("\t")
            assert len(fields) == 11 and fields[1] == "" and fields[4] == ""
            name, _, skill, total, _, *scores = fields
            names.append(name)
            assert skill == EXPECTED_SKILL[name[-4]]
            assert all(1 <= int(s) <= 5 for s in scores) and int(total) == sum(map(int, scores))
        assert sorted(names) == sorted(n for n in tiny.usable if n.startswith(task))


def test_experimental_setup_folds_have_no_leakage(tiny: SynthReport) -> None:
    tree = discover(tiny.root)
    for task in TASKS:
        names = {t.name for t in tree.trials if t.task == task}
        folds = tree.folds[task]
        assert folds["louo"] == {n: f"{SURGEONS.index(n[-4]) + 1}_Out" for n in names}
        assert folds["loso"] == {n: f"{int(n[-3:])}_Out" for n in names}
        segments = {t.name: t.segments for t in tree.trials if t.task == task}
        setup = tiny.root / "Experimental_setup" / task / "Balanced" / "GestureClassification"
        for protocol in ("UserOut", "SuperTrialOut"):
            for fold in sorted((setup / protocol).iterdir()):
                files = {}
                for part in ("Train", "Test"):
                    lines = (fold / "itr_1" / f"{part}.txt").read_text().splitlines()
                    parsed = [
                        re.fullmatch(r"(\w+_[A-Z]\d{3})_(\d{6})_(\d{6})\.txt   (G\d+)", ln) for ln in lines
                    ]
                    assert all(parsed)
                    files[part] = {m[1] for m in parsed}
                    for m in parsed:  # each line is a segment of the transcription, 1-based
                        assert (m[4], int(m[2]) - 1, int(m[3]) - 1) in {
                            (s.gesture, s.start, s.end) for s in segments[m[1]]
                        }
                assert files["Train"].isdisjoint(files["Test"]) and files["Train"] | files["Test"] == names
        recognition = (
            tiny.root / "Experimental_setup" / task / "unBalanced" / "GestureRecognition" / "UserOut"
        )
        line = (recognition / "1_Out" / "itr_1" / "Test.txt").read_text().splitlines()[0]
        assert re.fullmatch(rf"({task}_B00\d)_\d{{6}}_\d{{6}}\.txt   \1\.txt", line)


def test_videos_are_longer_than_kinematics_by_2_to_17_frames(tiny: SynthReport) -> None:
    for record in tiny.trials:
        for camera in ("left", "right"):
            capture = cv2.VideoCapture(str(layout.video_path(tiny.root, record.name, camera)))
            n = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            assert 2 <= n - record.n_kinematics_rows <= 17
            assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(30)
            assert (capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT)) == SIZE
    name = tiny.usable[0]
    decoded = _frames(layout.video_path(tiny.root, name, "left"))
    assert len(decoded) == tiny.trials[0].n_video_frames


def test_rotations_are_valid_and_velocities_are_derivatives(tiny: SynthReport) -> None:
    for name in tiny.usable[::3]:
        k = _kinematics(tiny, name)
        for m in POS:
            R = k[:, ROT[m]].reshape(-1, 3, 3)
            assert np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max() < 1e-6
            assert np.abs(np.linalg.det(R) - 1).max() < 1e-6
            assert np.abs(np.gradient(k[:, POS[m]], 1 / 30, axis=0) - k[:, VEL[m]]).max() < 1e-6
            assert np.abs(angular_velocity(R) - k[:, OMEGA[m]]).max() < 1e-5
            assert np.abs(k[:, OMEGA[m]]).max() > 0.05  # the wrists do turn


def test_grippers_open_and_close_within_the_release_ranges(tiny: SynthReport) -> None:
    for name in tiny.usable:
        k = _kinematics(tiny, name)
        for m, (low, high) in (("psml", (-1.1, 0.54)), ("psmr", (-1.3, 0.53))):
            g = k[:, GRIP[m]]
            assert low - 1e-9 <= g.min() and g.max() <= high + 1e-9
        right = k[:, GRIP["psmr"]]
        assert right.max() > 0.2 and right.min() < -0.6  # G1 opens then grasps


def test_masters_follow_the_patient_side_with_motion_scaling(tiny: SynthReport) -> None:
    k = _kinematics(tiny, tiny.usable[1])
    for master, patient in (("mtml", "psml"), ("mtmr", "psmr")):
        np.testing.assert_allclose(
            k[:, POS[master]] - k[0, POS[master]], 3 * (k[:, POS[patient]] - k[0, POS[patient]]), atol=1e-7
        )
        np.testing.assert_allclose(k[:, ROT[master]], k[:, ROT[patient]], atol=1e-8)
        np.testing.assert_allclose(k[:, VEL[master]], 3 * k[:, VEL[patient]], atol=1e-7)
        assert np.corrcoef(k[:, GRIP[master]], k[:, GRIP[patient]])[0, 1] > 0.999


def test_tip_speed_is_near_the_release_median(tiny: SynthReport) -> None:
    speeds = []
    for name in tiny.usable:
        k = _kinematics(tiny, name)
        speeds += [np.linalg.norm(k[:, VEL[m]], axis=1) for m in ("psml", "psmr")]
    assert 3e-3 < np.median(np.concatenate(speeds)) < 12e-3  # m/s; the release: about 7 mm/s


@pytest.fixture(scope="session")
def tools_only(tmp_path_factory: pytest.TempPathFactory) -> SynthReport:
    """A Suturing and a Needle_Passing trial (whose camera sits farther back) with the instruments alone:
    no needle, suture or dent, a still camera."""
    folder, knobs = tmp_path_factory.mktemp("tools"), Knobs(props=0, nuisance=0)
    tasks = ("Suturing", "Needle_Passing")
    return make_tree(folder, tasks=tasks, surgeons=("B",), trials=1, seconds=8, size=SIZE, knobs=knobs)


@pytest.mark.parametrize("task", ["Suturing", "Needle_Passing"])
def test_rendered_tools_are_where_the_kinematics_project(tools_only: SynthReport, task: str) -> None:
    tiny = tools_only
    record = next(t for t in tiny.trials if t.task == task)
    k = _kinematics(tiny, record.name)
    for camera_name, camera in render.cameras(SIZE, record.task).items():
        frames = _frames(layout.video_path(tiny.root, record.name, camera_name))
        scene = cv2.cvtColor(render.background(record.task, camera, 0), cv2.COLOR_BGR2GRAY).astype(float)
        checked = 0
        for i in range(0, record.n_kinematics_rows, 25):
            gray = cv2.cvtColor(frames[i], cv2.COLOR_BGR2GRAY).astype(float)
            tips = camera.project(np.stack([k[i, POS["psml"]], k[i, POS["psmr"]]]))
            changed = np.abs(gray - scene) > 40
            apart = np.linalg.norm(tips[0] - tips[1]) > 14  # else one tool's jaws may hide the other's tip
            for u, v in np.round(tips).astype(int):
                if apart and 2 <= u < SIZE[0] - 2 and 2 <= v < SIZE[1] - 2:
                    assert gray[v, u] < 0.6 * scene[v, u]  # the dark clevis at the projected tip
                    checked += 1
            if not ((tips >= 0) & (tips < SIZE)).all():
                continue  # a tip out of view (parked at the end of a trial): its tool is not all there
            # What differs from the still scene lies along the tools: near a tip, or left/right of it.
            ys, xs = np.nonzero(changed)
            near = np.zeros(len(xs), bool)
            for (u, v), side in zip(tips, (-1, 1), strict=True):
                along = side * (xs - u) > -12
                near |= along & (np.abs(ys - v) < 0.25 * SIZE[1] + 0.3 * np.abs(xs - u))
            assert near.mean() > 0.97
        assert checked > 10
    left, right = (_frames(layout.video_path(tiny.root, record.name, c))[30] for c in ("left", "right"))
    assert np.abs(left.astype(int) - right).mean() > 5  # a second viewpoint, not a copy


def test_same_seed_same_trial_whatever_else_is_generated(tiny: SynthReport, tmp_path: Path) -> None:
    again = make_tree(
        tmp_path / "a", tasks=("Suturing",), surgeons=("C",), trials=1, seconds=8, size=SIZE, progress=False
    )
    name = "Suturing_C001"
    for path in (layout.kinematics_path, layout.transcription_path):
        assert path(again.root, name).read_bytes() == path(tiny.root, name).read_bytes()
    meta = (again.root / "Suturing" / "meta_file_Suturing.txt").read_text()
    assert meta in (tiny.root / "Suturing" / "meta_file_Suturing.txt").read_text()
    for camera in ("left", "right"):
        ours, theirs = (_frames(layout.video_path(r.root, name, camera)) for r in (again, tiny))
        assert len(ours) == len(theirs) and all(
            np.array_equal(a, b) for a, b in zip(ours, theirs, strict=True)
        )
    other = make_tree(
        tmp_path / "b",
        tasks=("Suturing",),
        surgeons=("C",),
        trials=1,
        seconds=8,
        size=SIZE,
        seed=1,
        progress=False,
    )
    assert (
        layout.kinematics_path(other.root, name).read_bytes()
        != layout.kinematics_path(tiny.root, name).read_bytes()
    )


def test_the_endoscope_placement_moves_the_video_and_never_the_kinematics(
    tiny: SynthReport, tmp_path: Path
) -> None:
    placed = make_tree(
        tmp_path,
        tasks=("Suturing",),
        surgeons=("C",),
        trials=1,
        seconds=8,
        size=SIZE,
        knobs=Knobs(placement=1),
        progress=False,
    )
    name = "Suturing_C001"
    for path in (layout.kinematics_path, layout.transcription_path):
        assert path(placed.root, name).read_bytes() == path(tiny.root, name).read_bytes()
    ours, theirs = (_frames(layout.video_path(r.root, name, "left"))[0] for r in (placed, tiny))
    assert np.abs(ours.astype(int) - theirs).mean() > 5


def test_a_surgeons_setup_keeps_its_placement_and_trials_move_a_little() -> None:
    rng = np.random.default_rng

    def draw(setup: int, trial: int) -> Placement:
        return Placement.draw(rng([1, setup]), rng([2, setup, trial]), 1.0)

    def baseline(cameras: dict[str, render.Camera]) -> float:
        left, right = (c.centre for c in cameras.values())
        return float(np.linalg.norm(left - right))

    assert Placement.draw(rng(0), rng(1), 0.0) == Placement()
    setups = np.array([draw(k, 0).yaw for k in range(2000)])
    assert 0.9 < setups.std() / (SETUP_TURN[0] * np.hypot(1, TRIAL_FRACTION)) < 1.1
    trials = np.array([draw(0, k).yaw for k in range(2000)])
    assert 0.9 < trials.std() / (SETUP_TURN[0] * TRIAL_FRACTION) < 1.1
    nominal = render.cameras(SIZE, "Suturing")
    for name, camera in Placement().move(nominal).items():
        assert np.allclose(camera.R, nominal[name].R) and np.allclose(camera.t, nominal[name].t)
    for k in range(20):
        moved = draw(k, 0).move(nominal)
        assert baseline(moved) == pytest.approx(baseline(nominal))  # the rig moves rigidly
        u, v = moved["left"].project(np.zeros(3))
        assert 0 <= u < SIZE[0] and 0 <= v < SIZE[1]  # the pad's centre stays in view


def test_quirks_in_a_large_set_are_what_the_reader_reports(quirky: SynthReport) -> None:
    assert quirky.missing and quirky.unannotated and len(quirky.empty) == 1
    assert quirky.half_size and len(quirky.short_video) == 1
    tree = discover(quirky.root)
    assert sorted(t.name for t in tree.trials) == sorted(quirky.usable)
    skipped = {s.name: s.reason for s in tree.skipped}
    assert sorted(skipped) == sorted(quirky.unannotated + quirky.empty)
    assert all("unannotated" in skipped[n] for n in quirky.unannotated)
    assert all("empty" in skipped[n] for n in quirky.empty)
    assert len(quirky.usable) + len(skipped) + len(quirky.missing) == 16
    for name in quirky.missing:
        assert not any(quirky.root.rglob(f"{name}*"))
    for name in quirky.empty:
        assert layout.kinematics_path(quirky.root, name).stat().st_size == 0
    for record in quirky.trials:
        if record.size is None:
            continue
        for camera in ("left", "right"):
            capture = cv2.VideoCapture(str(layout.video_path(quirky.root, record.name, camera)))
            size = (capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
            assert size == ((32, 24) if record.name in quirky.half_size else (64, 48))
            extra = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) - record.n_kinematics_rows
            assert extra < -50 if record.name in quirky.short_video else 2 <= extra <= 17
    assert set(tree.folds["Needle_Passing"]["louo"]) == set(quirky.usable)
    grs = {skill: [t.meta.grs_total for t in tree.trials if t.skill == skill] for skill in "NIE"}
    assert np.mean(grs["E"]) > np.mean(grs["I"]) > np.mean(grs["N"])  # GRS follows skill


def test_kinematics_tell_gestures_apart_across_surgeons(quirky: SynthReport) -> None:
    """A nearest-centroid classifier on simple motion features, trained on some surgeons, tested on others."""
    tree = discover(quirky.root)
    features: dict[bool, list[tuple[str, np.ndarray]]] = {True: [], False: []}
    columns = VEL["psml"] + VEL["psmr"] + OMEGA["psml"] + OMEGA["psmr"] + [GRIP["psml"], GRIP["psmr"]]
    for trial in tree.trials:
        k = read_kinematics(trial.kinematics)[:, columns]
        for s in trial.segments:
            window = k[s.start : s.start + 50]
            features[trial.surgeon in "BCDE"].append((s.gesture, np.r_[window.mean(0), window[-1, -2:]]))
    train, test = features[True], features[False]
    scale = np.std([f for _, f in train], axis=0) + 1e-9
    centroids = {g: np.mean([f for h, f in train if h == g], axis=0) / scale for g in {g for g, _ in train}}
    hits = [min(centroids, key=lambda c: np.linalg.norm(f / scale - centroids[c])) == g for g, f in test]
    chance = max(np.mean([g == h for g, _ in test]) for h in centroids)
    assert np.mean(hits) > max(0.5, 2 * chance)


def test_rerun_replaces_an_earlier_synth_tree_and_refuses_foreign_folders(tmp_path: Path) -> None:
    out = tmp_path / "tree"
    make_tree(
        out, tasks=("Knot_Tying",), surgeons=("B", "D"), trials=1, seconds=4, size=(64, 48), progress=False
    )
    make_tree(out, tasks=("Knot_Tying",), surgeons=("D",), trials=1, seconds=4, size=(64, 48), progress=False)
    tree = discover(out)
    assert [t.name for t in tree.trials] == ["Knot_Tying_D001"] and not tree.skipped
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(SurgemeError, match="not written by surgeme synth"):
        make_tree(foreign, tasks=("Knot_Tying",), surgeons=("D",), trials=1, progress=False)


def test_interrupted_video_leaves_no_file(tmp_path: Path) -> None:
    def broken():
        yield np.zeros((48, 64, 3), np.uint8)
        raise KeyboardInterrupt

    path = tmp_path / "Suturing" / "video" / "Suturing_B001_capture1.avi"
    with pytest.raises(KeyboardInterrupt):
        layout.write_video(path, broken(), (64, 48), 30)
    assert list(path.parent.iterdir()) == []


def test_command_line_in_parallel_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "cli")
    parser = build_parser()
    args = parser.parse_args(["synth", out])
    assert args.size == (640, 480) and args.workers == 1 and args.quirks == "auto"
    argv = ["synth", out, "--tasks", "Suturing", "--surgeons", "E,F", "--trials", "1", "--seconds", "4"]
    assert main([*argv, "--size", "64x48", "--workers", "2"]) == 0
    assert "wrote 2 usable trials" in capsys.readouterr().out
    assert [t.name for t in discover(out).trials] == ["Suturing_E001", "Suturing_F001"]
    assert main(["synth", out, "--tasks", "Surgery"]) == 2
    assert "unknown task" in capsys.readouterr().err
    assert main(["synth", out, "--size", "63x48"]) == 2
    assert "divisible by 4" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["synth", out, "--size", "big"])
    assert "size 'big' is not WIDTHxHEIGHT" in capsys.readouterr().err


def test_rerun_with_quirks_leaves_unannotated_trials_kinematics_only(tmp_path: Path) -> None:
    options = {
        "tasks": ("Suturing",),
        "surgeons": tuple("BCDEF"),
        "trials": 2,
        "seconds": 4,
        "size": (64, 48),
    }
    make_tree(tmp_path, quirks=False, progress=False, **options)
    report = make_tree(tmp_path, quirks=True, progress=False, **options)
    reasons = {s.name: s.reason for s in discover(tmp_path).skipped}
    assert report.unannotated
    for name in report.unannotated:
        assert reasons[name].startswith("unannotated: kinematics file only")


def test_the_scene_has_a_suture_and_needle_and_the_camera_is_not_perfectly_still(
    tiny: SynthReport, tools_only: SynthReport
) -> None:
    def frames_of(report: SynthReport) -> list[np.ndarray]:
        record = next(t for t in report.trials if t.task == "Suturing")
        return _frames(layout.video_path(report.root, record.name, "left"))

    def purple(image: np.ndarray) -> float:  # the suture's colour (BGR 140, 60, 110)
        b, g, r = (image[..., c].astype(int) for c in range(3))
        return float(((b - g > 40) & (r - g > 20)).mean())

    ours, bare = frames_of(tiny), frames_of(tools_only)
    assert max(purple(f) for f in ours) > 10 * max(max(purple(f) for f in bare), 1e-5)
    still = [np.abs(a.astype(int) - b).mean() for a, b in itertools.pairwise(ours[:8])]
    assert min(still) > 0.5  # sensor noise and flicker: no two frames are identical
    assert np.abs(bare[1].astype(int) - bare[0]).mean() < 0.5 * min(still)


def test_a_surgeons_technique_is_their_own_and_the_same_in_every_trial() -> None:
    surgeons = [Style.draw(np.random.default_rng(k), Knobs()) for k in range(2)]
    one = technique(surgeons[0], "Suturing", "G3", 1, 0, False, 1.0)
    assert np.array_equal(one, technique(surgeons[0], "Suturing", "G3", 1, 0, False, 1.0))
    assert not np.allclose(one, technique(surgeons[1], "Suturing", "G3", 1, 0, False, 1.0))
    assert not np.allclose(one, technique(surgeons[0], "Suturing", "G4", 1, 0, False, 1.0))
    assert not technique(surgeons[0], "Suturing", "G3", 1, 0, False, 0.0).any()
    many = np.array([
        technique(surgeon, task, f"G{g}", hand, key, turn, 1.0)
        for surgeon in surgeons for task in TASKS for g in range(1, 16) for hand in (0, 1)
        for key in range(3) for turn in (False, True)
    ]).reshape(-1, 2, 3)  # fmt: skip
    assert 0.8 < many[:, 0].std() / TECHNIQUE_PATH < 1.2 and 0.8 < many[:, 1].std() / TECHNIQUE_TURN < 1.2


def test_technique_changes_the_motion_only_when_asked() -> None:
    style = Style.draw(np.random.default_rng(0), Knobs())
    plan = plan_trial("Suturing", "E", 20, style.speed, np.random.default_rng(1))

    def motion(knobs: Knobs) -> np.ndarray:
        return simulate("Suturing", plan, "E", style, plan.n_frames, np.random.default_rng(2), knobs).position

    assert np.array_equal(motion(Knobs()), motion(Knobs(technique=0.0)))
    moved = np.linalg.norm(motion(Knobs(technique=1.0)) - motion(Knobs()), axis=-1)
    assert 0.002 < np.median(moved) < 0.05  # metres: a 12 mm spread per waypoint
