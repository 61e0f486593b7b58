"""Ingest: synthetic JIGSAWS trees -> MCAP store, checked topic by topic against the sources."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from surgeme import rig
from surgeme.cli import main
from surgeme.ingest import trial as trial_module
from surgeme.ingest.jigsaws import Segment, discover, read_kinematics, read_transcription
from surgeme.ingest.settings import IngestSettings
from surgeme.ingest.topics import quaternions
from surgeme.ingest.trial import clip_segments, ingest_trial, runs
from surgeme.store import mcap_reader
from surgeme.store.flow import FARNEBACK_PARAMS
from surgeme.store.format import frame_time_ns
from surgeme.store.quantise import dequantise_flow, quantise_flow
from tests.synthetic import make_tree

SIZE = (160, 120)
VIDEO = (320, 240)
TOPICS = {
    "/camera/left/image": "foxglove.CompressedVideo",
    "/camera/left/flow": "foxglove.RawImage",
    "/camera/left/flow_preview": "foxglove.CompressedImage",
    "/camera/left/calibration": "foxglove.CameraCalibration",
    "/kinematics": "surgeme.Kinematics",
    "/tf": "foxglove.FrameTransforms",
    "/gesture": "surgeme.Gesture",
}


def ingest(root: Path, store: Path, *extra: str) -> int:
    """``surgeme ingest`` as a user types it (160x120 flow)."""
    return main(["ingest", str(root), str(store), "--size", "160x120", *extra])


def mtimes(store: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in sorted(store.glob("*/*.mcap"))}


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("synth") / "jigsaws"
    make_tree(
        root,
        tasks=["Suturing"],
        surgeons=["B", "C", "D"],
        trials=1,
        seconds=3,
        size=(320, 240),
        progress=False,
    )
    return root


@pytest.fixture(scope="session")
def store(synth_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    store = tmp_path_factory.mktemp("store") / "store"
    assert ingest(synth_root, store, "--workers", "2") == 0
    return store


@pytest.fixture(scope="session")
def tree(synth_root: Path):
    return discover(synth_root)


def decoded(path: Path) -> dict[str, list]:
    """topic -> [(log_time, decoded message)] for every message of the file."""
    out: dict[str, list] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, proto in reader.iter_decoded_messages():
            assert schema.name == TOPICS[channel.topic]
            out.setdefault(channel.topic, []).append((message.log_time, proto))
    return out


def test_every_topic_decodes_with_frame_times(store: Path, tree) -> None:
    trial = tree.trials[0]
    info = mcap_reader.read_trial_info(store / "Suturing" / f"{trial.name}.mcap")
    messages = decoded(store / "Suturing" / f"{trial.name}.mcap")
    assert set(messages) == set(TOPICS)
    n = info.n_frames
    assert (
        n
        == min(info.n_video_frames, info.n_kinematics_rows)
        == min(info.n_video_frames, trial.n_kinematics_rows)
    )
    every = info.flow_preview["every"]
    expected = {topic: n for topic in TOPICS} | {
        "/camera/left/flow": n - 1,
        "/camera/left/flow_preview": -(-(n - 1) // every),
        "/camera/left/calibration": -(-n // 30),
    }
    assert {topic: len(m) for topic, m in messages.items()} == expected
    steps = {"/camera/left/flow_preview": every, "/camera/left/calibration": 30}
    for topic, items in messages.items():
        for index, (log_time, proto) in enumerate(items):
            assert log_time == frame_time_ns(index * steps.get(topic, 1), info.fps)
            stamp = proto.transforms[0].timestamp if topic == "/tf" else proto.timestamp
            assert stamp.ToNanoseconds() == log_time
    raw = messages["/camera/left/flow"][0][1]
    assert (raw.encoding, raw.width, raw.height, raw.step) == ("16UC1", SIZE[0], 2 * SIZE[1], 2 * SIZE[0])


def test_video_is_stored_at_the_source_size_as_h264_that_decodes(store: Path, tree) -> None:
    trial = tree.trials[0]
    path = store / "Suturing" / f"{trial.name}.mcap"
    info = mcap_reader.read_trial_info(path)
    assert (info.video_width, info.video_height, info.video_format) == (*VIDEO, "h264")
    assert (info.width, info.height) == SIZE
    messages = decoded(path)["/camera/left/image"]
    keyframes = [i for i, (_, m) in enumerate(messages) if b"\x00\x00\x00\x01\x67" in m.data[:64]]
    assert keyframes[:3] == [0, 30, 60] and all(m.format == "h264" for _, m in messages)
    assert all(m.data.startswith(b"\x00\x00\x00\x01") for _, m in messages)
    frames = list(mcap_reader.iter_images(path))
    assert [f for f, _ in frames] == list(range(info.n_frames))
    capture = cv2.VideoCapture(str(trial.videos["left"]))
    for frame, image in frames[:40]:
        ok, source = capture.read()
        assert ok and image.shape == (VIDEO[1], VIDEO[0], 3)
        assert np.abs(image.astype(float) - source).mean() < 6, frame  # lossy, but the same picture


def test_jpeg_video_and_a_chosen_video_size(synth_root: Path, tmp_path: Path) -> None:
    store = tmp_path / "store"
    assert (
        ingest(synth_root, store, "--tasks", "Suturing", "--video-format", "jpeg", "--video-size", "96x72")
        == 0
    )
    path = next(store.glob("Suturing/*.mcap"))
    info = mcap_reader.read_trial_info(path)
    assert (info.video_width, info.video_height, info.video_format) == (96, 72, "jpeg")
    frame, image = next(mcap_reader.iter_images(path))
    assert frame == 0 and image.shape == (72, 96, 3)


def test_calibration_and_static_frames_place_the_camera(store: Path, tree) -> None:
    path = store / "Suturing" / f"{tree.trials[0].name}.mcap"
    messages = decoded(path)
    calibration = messages["/camera/left/calibration"][0][1]
    assert (calibration.width, calibration.height, calibration.frame_id) == (*VIDEO, "camera_left")
    np.testing.assert_allclose(np.reshape(calibration.K, (3, 3)), rig.intrinsics(VIDEO))
    assert len(calibration.P) == 12 and calibration.P[0] > 0
    image = messages["/camera/left/image"][0][1]
    assert image.frame_id == calibration.frame_id
    by_child = {t.child_frame_id: t for t in messages["/tf"][0][1].transforms}
    camera, master = by_child["camera_left"], by_child["master"]
    assert camera.parent_frame_id == "world" and master.parent_frame_id == "world"
    _, centre = rig.pose("left", "Suturing")
    np.testing.assert_allclose([camera.translation.x, camera.translation.y, camera.translation.z], centre)
    assert by_child["mtml_tip"].parent_frame_id == "master"
    with open(path, "rb") as stream:
        channels = {c.topic: c for c in make_reader(stream).get_summary().channels.values()}
    assert "nominal" in channels["/camera/left/calibration"].metadata["calibration"]
    assert channels["/camera/left/image"].metadata["source_width"] == str(VIDEO[0])


def test_flow_preview_brightness_follows_the_trial_speed(store: Path, tree) -> None:
    info = mcap_reader.read_trial_info(store / "Suturing" / f"{tree.trials[0].name}.mcap")
    speeds = info.flow_speed_percentiles
    assert 0 < speeds["p50"] <= speeds["p90"] <= speeds["p99"]
    assert info.flow_preview["full_scale_px"] == pytest.approx(speeds["p99"])
    preview = decoded(store / "Suturing" / f"{tree.trials[0].name}.mcap")["/camera/left/flow_preview"]
    brightness = [
        cv2.imdecode(np.frombuffer(m.data, np.uint8), cv2.IMREAD_COLOR).max(axis=2) for _, m in preview
    ]
    bright = np.mean([(b > 200).mean() for b in brightness])
    assert 0.0005 < bright < 0.2  # the fastest percent of the motion shows at full brightness


def test_store_describes_itself(store: Path, tree) -> None:
    info = json.loads((store / "info.json").read_text())
    assert info["format_version"] == 2 and info["counts"]["trials"] == len(tree.trials)
    assert info["topics"]["/camera/left/image"] == "foxglove.CompressedVideo"
    assert info["window"]["frames"] == 50 and info["flow_quantisation"]["scale"] == 64.0
    stats = pq.read_table(store / "stats.parquet").to_pandas()
    trial = tree.trials[0]
    rows = mcap_reader.read_kinematics(store / "Suturing" / f"{trial.name}.mcap")
    mine = stats[stats["trial"] == trial.name].set_index("column")
    np.testing.assert_allclose(mine["mean"].to_numpy(), rows.mean(0), rtol=1e-9)
    np.testing.assert_allclose(mine["std"].to_numpy(), rows.std(0), rtol=1e-7, atol=1e-12)
    everything = np.concatenate(
        [mcap_reader.read_kinematics(p) for p in sorted(store.glob("Suturing/*.mcap"))]
    )
    task = stats[stats["trial"] == ""].set_index("column")
    np.testing.assert_allclose(task["std"].to_numpy(), everything.std(0), rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(task["max"].to_numpy(), everything.max(0))
    assert main(["inspect", str(store)]) == 0


def test_kinematics_round_trip_exactly(store: Path, tree) -> None:
    for trial in tree.trials:
        stored = mcap_reader.read_kinematics(store / "Suturing" / f"{trial.name}.mcap")
        source = read_kinematics(trial.kinematics)[: len(stored)]
        np.testing.assert_allclose(stored, source, rtol=0, atol=1e-9)


def test_tf_poses_come_from_the_kinematics(store: Path, tree) -> None:
    trial = tree.trials[1]
    rows = read_kinematics(trial.kinematics)
    transforms = decoded(store / "Suturing" / f"{trial.name}.mcap")["/tf"]
    for frame in (0, len(transforms) // 2):
        by_child = {t.child_frame_id: t for t in transforms[frame][1].transforms}
        assert set(by_child) == {"psml_tip", "psmr_tip", "mtml_tip", "mtmr_tip", "camera_left", "master"}
        psmr = by_child["psmr_tip"]
        assert psmr.parent_frame_id == "world"
        block = rows[frame, 57:76]
        np.testing.assert_allclose([psmr.translation.x, psmr.translation.y, psmr.translation.z], block[:3])
        q = np.array([psmr.rotation.x, psmr.rotation.y, psmr.rotation.z, psmr.rotation.w])
        expected = Rotation.from_matrix(block[3:12].reshape(3, 3)).as_quat()
        assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-6


def test_quaternions_match_scipy() -> None:
    rotations = Rotation.random(50, random_state=1)
    noisy = rotations.as_matrix() + np.random.default_rng(0).normal(scale=1e-3, size=(50, 3, 3))
    expected = rotations.as_quat()
    expected *= np.sign(expected[:, 3:])
    np.testing.assert_allclose(quaternions(rotations.as_matrix()), expected, atol=1e-9)
    np.testing.assert_allclose(quaternions(noisy), Rotation.from_matrix(noisy).as_quat(canonical=True))
    # A damaged row, no rotation at all, still gets its nearest rotation's quaternion (a half turn about
    # y is nearest to this reflection).
    damaged = quaternions(np.stack([np.zeros((3, 3)), np.diag([1.0, 2.0, -3.0])]))
    np.testing.assert_allclose(damaged, [[0, 0, 0, 1], [0, 1, 0, 0]], atol=1e-12)


def test_flow_matches_farneback_on_the_source_video(store: Path, tree) -> None:
    trial = tree.trials[0]
    path = store / "Suturing" / f"{trial.name}.mcap"
    stored = dict(mcap_reader.iter_flow(path, "left", 0, 40))
    assert sorted(stored) == list(range(40))
    capture = cv2.VideoCapture(str(trial.videos["left"]))
    grays = []
    for _ in range(41):
        ok, frame = capture.read()
        assert ok
        small = cv2.resize(frame, SIZE, interpolation=cv2.INTER_AREA)
        grays.append(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY))
    p = FARNEBACK_PARAMS
    worst = 0.0
    for frame in range(40):
        flow = cv2.calcOpticalFlowFarneback(
            grays[frame], grays[frame + 1], None, p["pyr_scale"], p["levels"], p["winsize"],
            p["iterations"], p["poly_n"], p["poly_sigma"], p["flags"],
        )  # fmt: skip
        worst = max(worst, float(np.abs(stored[frame] - flow.transpose(2, 0, 1)).max()))
    assert 0 < worst <= 1 / 64
    np.testing.assert_array_equal(mcap_reader.read_flow(path, 7), stored[7])


def test_quantisation_bound_and_clipping() -> None:
    rng = np.random.default_rng(0)
    flow = rng.uniform(-500, 500, size=(24, 32, 2)).astype(np.float32)
    flow[0, 0] = (600.0, -700.0)
    q = quantise_flow(flow)
    assert q.dtype == np.uint16 and q.shape == (48, 32)
    back = dequantise_flow(q.reshape(2, 24, 32))
    error = np.abs(back - flow.transpose(2, 0, 1))
    error[:, 0, 0] = 0
    assert error.max() <= 1 / 128 + 1e-4
    assert back[0, 0, 0] == pytest.approx(65535 / 64 - 512) and back[1, 0, 0] == -512


def test_chunks_hold_one_channel_each(store: Path) -> None:
    for path in store.glob("*/*.mcap"):
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
        assert summary.chunk_indexes
        for chunk in summary.chunk_indexes:
            assert len(chunk.message_index_offsets) == 1
            assert chunk.compression == "zstd"


def test_metadata_and_attachment(store: Path, tree) -> None:
    trial = tree.trials[0]
    path = store / "Suturing" / f"{trial.name}.mcap"
    info = mcap_reader.read_trial_info(path)
    assert (info.task, info.trial, info.surgeon, info.skill) == (
        "Suturing",
        trial.name,
        trial.surgeon,
        trial.skill,
    )
    assert info.grs_total == trial.meta.grs_total and info.grs_scores == list(trial.meta.grs_scores)
    assert info.flow_algorithm == "farneback" and info.flow_params == FARNEBACK_PARAMS
    assert info.source_width == VIDEO[0] and info.settings["video"]["format"] == "h264"
    assert len(info.sources["video_left"]["sha256"]) == 64 and info.fps == 30.0
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        attachments = list(reader.iter_attachments())
        flow_channel = next(
            c for c in reader.get_summary().channels.values() if c.topic == "/camera/left/flow"
        )
    assert [a.data for a in attachments] == [trial.transcription.read_bytes()]
    assert flow_channel.metadata["scale"] == "64.0" and flow_channel.metadata["layout"] == "u_above_v"
    assert flow_channel.metadata["algorithm"] == "farneback"


def test_tables_and_gestures_agree_with_transcriptions(store: Path, tree) -> None:
    index = pq.read_table(store / "index.parquet").to_pylist()
    segments = pq.read_table(store / "segments.parquet").to_pylist()
    assert [row["trial"] for row in index] == sorted(t.name for t in tree.trials)
    for trial in tree.trials:
        row = next(r for r in index if r["trial"] == trial.name)
        assert row["file"] == f"Suturing/{trial.name}.mcap"
        assert (row["width"], row["height"], row["cameras"]) == (160, 120, ["left"])
        assert row["fold_louo"] == tree.folds["Suturing"]["louo"][trial.name]
        assert row["fold_loso"] == tree.folds["Suturing"]["loso"][trial.name]
        assert row["n_kinematics_rows"] == trial.n_kinematics_rows and row["trial_number"] == trial.number
        expected = [
            (s.gesture, s.start, min(s.end, row["n_frames"] - 1))
            for s in read_transcription(trial.transcription)
            if s.start < row["n_frames"]
        ]
        mine = [
            (s["gesture"], s["start_frame"], s["end_frame"]) for s in segments if s["trial"] == trial.name
        ]
        assert mine == expected
        labels = [m.gesture for _, m in decoded(store / row["file"])["/gesture"]]
        for gesture, start, end in expected:
            assert labels[start : end + 1] == [gesture] * (end - start + 1)
        assert labels.count("") == row["n_frames"] - sum(e - s + 1 for _, s, e in expected)


def test_segments_are_clipped_to_the_common_length() -> None:
    segments = (Segment("G1", 0, 9), Segment("G2", 15, 30), Segment("G3", 40, 50))
    kept, clipped, dropped = clip_segments(segments, 20)
    assert kept == [Segment("G1", 0, 9), Segment("G2", 15, 19)]
    assert clipped == [segments[1]] and dropped == [segments[2]]
    assert [(s.gesture, s.start, s.end) for s in runs(kept, 20)] == [
        ("G1", 0, 9), ("", 10, 14), ("G2", 15, 19)
    ]  # fmt: skip


def test_rerun_skips_and_changes_reingest(store: Path, synth_root: Path, tmp_path: Path) -> None:
    before = mtimes(store)
    assert ingest(synth_root, store, "--workers", "1") == 0
    assert mtimes(store) == before

    root, copy = tmp_path / "jigsaws", tmp_path / "store"
    shutil.copytree(synth_root, root)
    shutil.copytree(store, copy)
    kinematics = root / "Suturing" / "kinematics" / "AllGestures" / "Suturing_C001.txt"
    kinematics.write_text(kinematics.read_text().replace("0", "1", 1))
    assert ingest(root, copy, "--workers", "1") == 0
    changed = {name for name, mtime in mtimes(copy).items() if mtime != before[name]}
    assert changed == {"Suturing_C001.mcap"}

    assert ingest(root, copy, "--workers", "1", "--flow", "dis") == 0
    assert all(mtime != before[name] for name, mtime in mtimes(copy).items())
    index = pq.read_table(copy / "index.parquet").to_pylist()
    assert {row["flow_algorithm"] for row in index} == {"dis"}
    assert '"preset": "fast"' in index[0]["flow_params"]


@pytest.fixture(scope="session")
def bad_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """B truncated video, C garbage video, D malformed kinematics, E transcription out of range,
    F good, G unannotated (kinematics only), H 0-byte kinematics."""
    root = tmp_path_factory.mktemp("bad") / "jigsaws"
    make_tree(
        root, tasks=["Suturing"], surgeons=list("BCDEF"), trials=1, seconds=3, size=SIZE, progress=False
    )
    task = root / "Suturing"
    video = task / "video" / "Suturing_B001_capture1.avi"
    data = video.read_bytes()
    video.write_bytes(data[: len(data) * 6 // 10])
    (task / "video" / "Suturing_C001_capture1.avi").write_bytes(b"not a video" * 100)
    kinematics = task / "kinematics" / "AllGestures"
    lines = (kinematics / "Suturing_D001.txt").read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split()[3], "abc", 1)
    (kinematics / "Suturing_D001.txt").write_text("\n".join(lines) + "\n")
    transcription = task / "transcriptions" / "Suturing_E001.txt"
    transcription.write_text(transcription.read_text() + "5000 5100 G11 \n")
    shutil.copy(kinematics / "Suturing_F001.txt", kinematics / "Suturing_G001.txt")
    (kinematics / "Suturing_H001.txt").write_bytes(b"")
    for camera in ("capture1", "capture2"):
        shutil.copy(
            task / "video" / f"Suturing_F001_{camera}.avi", task / "video" / f"Suturing_H001_{camera}.avi"
        )
    shutil.copy(task / "transcriptions" / "Suturing_F001.txt", task / "transcriptions" / "Suturing_H001.txt")
    meta = task / "meta_file_Suturing.txt"
    meta.write_text(meta.read_text() + "Suturing_H001\t\tN\t13\t\t3\t2\t1\t2\t2\t3\n")
    return root


def test_bad_inputs_are_reported_and_the_rest_ingested(
    bad_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    store = tmp_path / "store"
    assert ingest(bad_root, store, "--workers", "1") == 1
    captured = capsys.readouterr()
    out = captured.out
    lines = [line.split(": ", 1)[1] for line in captured.err.splitlines() if ": " in line]
    lines = [line.removeprefix("warning: ") for line in lines]
    reasons = {line.split(":", 1)[0]: line for line in lines if line.startswith(("failed ", "skipped "))}
    assert "truncated video" in reasons["failed Suturing_B001"]
    assert "unreadable video" in reasons["failed Suturing_C001"]
    assert "non-numeric value 'abc'" in reasons["skipped Suturing_D001"]
    assert "goes beyond the last frame" in reasons["skipped Suturing_E001"]
    assert "unannotated" in reasons["skipped Suturing_G001"]
    assert "empty kinematics file" in reasons["skipped Suturing_H001"]
    assert len(reasons) == 6
    assert list(mtimes(store)) == ["Suturing_F001.mcap"]
    assert not [p for p in store.rglob("*.tmp*") if p.name != "index.parquet"]
    assert "1 ingested" in out and "2 failed" in out and "2 skipped for bad" in out

    # Known release quirks alone (unannotated, 0-byte kinematics) do not fail the run.
    good = tmp_path / "quirks_only"
    shutil.copytree(bad_root, good)
    for name in "BCDE":
        for path in good.glob(f"Suturing/*/Suturing_{name}001*"):
            path.unlink()
        for path in good.glob(f"Suturing/*/*/Suturing_{name}001*"):
            path.unlink()
    meta = good / "Suturing" / "meta_file_Suturing.txt"
    meta.write_text("".join(line for line in meta.read_text().splitlines(True) if line[9] not in "BCDE"))
    assert ingest(good, tmp_path / "store2", "--workers", "1") == 0


def test_an_interrupted_write_leaves_no_file(tree, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(trial_module, "write_gestures", interrupted)
    path = tmp_path / "Suturing" / "Suturing_B001.mcap"
    with pytest.raises(KeyboardInterrupt):
        ingest_trial(tree.trials[0], path, IngestSettings(size=SIZE), ("B", "1"))
    assert not path.exists()
    assert not list(tmp_path.rglob("*.mcap*"))


def test_user_mistakes_are_one_line_errors(
    tmp_path: Path, synth_root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert ingest(tmp_path / "missing", tmp_path / "store") == 2
    assert "no such JIGSAWS folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ingest(synth_root, tmp_path / "store", "--size", "big")
    assert "--size" in capsys.readouterr().err
    assert ingest(synth_root, tmp_path / "store", "--tasks", "Juggling") == 2
    error = capsys.readouterr().err
    assert "unknown task" in error and len(error.strip().splitlines()) == 1
