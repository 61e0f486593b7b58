"""``surgeme export``: Parquet tables, one HDF5 file and a LeRobot v3.0 dataset, each holding the store's
frames, kinematics, gestures (and flow, video) exactly; OUT refused or replaced as the other commands do."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import av
import h5py
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from surgeme.errors import SurgemeError
from surgeme.export import ExportSettings, export
from surgeme.export.common import MARKER
from surgeme.files import is_temporary
from surgeme.store import open_store
from surgeme.store.mcap_reader import iter_images
from surgeme.vocabulary import GESTURES, KINEMATICS_COLUMNS
from tests.conftest import error_line, no_temporaries, start, surgeme

TASK = "Suturing"

# LeRobot's v3.0 format as its source publishes it (huggingface/lerobot, src/lerobot/datasets/utils.py,
# dataset_metadata.py, utils/constants.py), written out here so that the test needs no LeRobot.
V3_INFO_KEYS = {
    "codebase_version",
    "robot_type",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "fps",
    "splits",
    "data_path",
    "video_path",
    "features",
}
V3_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V3_EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_DEFAULT_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
V3_EPISODE_COLUMNS = {
    "episode_index",
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
}
V3_VIDEO_COLUMNS = ("chunk_index", "file_index", "from_timestamp", "to_timestamp")
V3_STATS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


def expected_gestures(store, trial: str) -> list[str]:
    """Each frame's gesture from segments.parquet (0-based inclusive), "" outside every segment."""
    labels = [""] * int(store.trials.loc[trial, "n_frames"])
    for segment in store.segments[store.segments["trial"] == trial].itertuples():
        labels[segment.start_frame : segment.end_frame + 1] = [segment.gesture] * (
            segment.end_frame - segment.start_frame + 1
        )
    return labels


def task_trials(store, task: str = TASK) -> list[str]:
    return sorted(store.trials.index[store.trials["task"] == task])


def decoded(path) -> list[np.ndarray]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.pix_fmt == "yuv420p"
        return [(frame.time, frame.to_ndarray(format="bgr24")) for frame in container.decode(stream)]


def test_parquet_is_one_table_per_trial_with_the_stores_frames(tiny_store, tmp_path):
    store = open_store(tiny_store)
    out = tmp_path / "tables"
    report = export(tiny_store, out, ExportSettings(format="parquet", tasks=(TASK,)), progress=False)
    trials = task_trials(store)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.parquet")) == [
        f"{TASK}/{trial}.parquet" for trial in trials
    ]
    assert report.trials == len(trials) and report.frames == store.trials.loc[trials, "n_frames"].sum()
    assert (out / MARKER).is_file() and no_temporaries(out) and not list(tmp_path.glob(".*"))

    everything = pd.read_parquet(out)  # the folder is one dataset to pandas
    assert list(everything.columns) == [
        *("task", "trial", "surgeon", "skill", "grs_total", "frame", "time_s", "gesture"),
        *KINEMATICS_COLUMNS,
        *("fold_louo", "fold_loso"),
    ]
    assert len(everything) == report.frames
    for trial in trials:
        rows = pd.read_parquet(out / TASK / f"{trial}.parquet")
        row = store.trials.loc[trial]
        n = int(row["n_frames"])
        assert len(rows) == n and rows["frame"].tolist() == list(range(n))
        np.testing.assert_allclose(rows["time_s"], np.arange(n) / row["fps"])
        kinematics = rows[list(KINEMATICS_COLUMNS)].to_numpy()
        assert kinematics.dtype == np.float32
        np.testing.assert_array_equal(kinematics, store.kinematics(trial).astype(np.float32))
        assert rows["gesture"].tolist() == expected_gestures(store, trial)
        for column in ("task", "trial", "surgeon", "skill", "grs_total", "fold_louo", "fold_loso"):
            assert (rows[column] == row[column]).all(), column

    # A second export replaces the first whole: no Suturing table is left beside the Knot_Tying ones.
    export(tiny_store, out, ExportSettings(format="parquet", tasks=("Knot_Tying",)), progress=False)
    assert {p.parent.name for p in out.rglob("*.parquet")} == {"Knot_Tying"}
    assert no_temporaries(tmp_path)


def test_hdf5_holds_kinematics_gestures_and_the_quantised_flow(tiny_store, tmp_path):
    store = open_store(tiny_store)
    out = tmp_path / "jigsaws.h5"
    export(tiny_store, out, ExportSettings(format="hdf5", tasks=(TASK,)), progress=False)
    trials = task_trials(store)
    with h5py.File(out, "r") as file:
        assert sorted(file) == trials
        assert file.attrs["flow_scale"] == 64 and file.attrs["flow_offset"] == 32768
        assert list(file.attrs["kinematics_columns"]) == list(KINEMATICS_COLUMNS)
        for trial in trials:
            group, row = file[trial], store.trials.loc[trial]
            n = int(row["n_frames"])
            assert group.attrs["task"] == TASK and group.attrs["surgeon"] == row["surgeon"]
            assert (
                group.attrs["grs_total"] == row["grs_total"] and group.attrs["fold_louo"] == row["fold_louo"]
            )
            kinematics = group["kinematics"]
            assert kinematics.dtype == np.float32 and kinematics.shape == (n, 76)
            np.testing.assert_array_equal(kinematics[:], store.kinematics(trial).astype(np.float32))
            assert group["gesture"].asstr()[:].tolist() == expected_gestures(store, trial)
            flow = group["flow"]
            height, width = int(row["height"]), int(row["width"])
            assert flow.dtype == np.uint16 and flow.shape == (n - 1, 2, height, width)
            assert flow.chunks == (1, 2, height, width) and flow.compression == "gzip"
            assert kinematics.compression == "gzip" and group["gesture"].compression == "gzip"
            assert flow.attrs["scale"] == 64 and flow.attrs["offset"] == 32768
            assert list(flow.attrs["channels"]) == ["left_u", "left_v"]
        first = trials[0]
        np.testing.assert_array_equal(file[first]["flow"][:], np.stack(list(store.iter_flow(first))))
    assert no_temporaries(tmp_path)


def test_lerobot_dataset_has_the_v3_layout_and_the_stores_frames(tiny_store, tmp_path):
    store = open_store(tiny_store)
    out = tmp_path / "lerobot"
    export(tiny_store, out, ExportSettings(format="lerobot", tasks=(TASK,)), progress=False)
    trials = task_trials(store)
    lengths = [int(store.trials.loc[trial, "n_frames"]) for trial in trials]
    height, width = int(store.trials.iloc[0]["video_height"]), int(store.trials.iloc[0]["video_width"])

    info = json.loads((out / "meta/info.json").read_text())
    assert set(info) == V3_INFO_KEYS
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30
    assert info["data_path"] == V3_DATA_PATH and info["video_path"] == V3_VIDEO_PATH
    assert info["total_episodes"] == len(trials) and info["total_frames"] == sum(lengths)
    assert info["total_tasks"] == 1 and info["splits"] == {"train": f"0:{len(trials)}"}
    features = info["features"]
    for key, dtype in V3_DEFAULT_FEATURES.items():
        assert features[key] == {"dtype": dtype, "shape": [1], "names": None}
    state, action, video = (
        features["observation.state"],
        features["action"],
        features["observation.images.left"],
    )
    assert state == {"dtype": "float32", "shape": [76], "names": list(KINEMATICS_COLUMNS)}
    assert action["dtype"] == "float32" and action["shape"] == [8] and len(action["names"]) == 8
    assert video["dtype"] == "video" and video["shape"] == [height, width, 3]
    assert video["names"] == ["height", "width", "channels"]
    assert video["info"]["video.codec"] == "h264" and video["info"]["video.pix_fmt"] == "yuv420p"
    assert features["gesture"]["dtype"] == "string" and features["gesture_index"]["dtype"] == "int64"
    assert features["gesture_index"]["names"] == list(GESTURES)

    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task" and tasks["task_index"].to_dict() == {TASK: 0}

    episodes = pd.read_parquet(out / V3_EPISODES_PATH.format(chunk_index=0, file_index=0))
    video_columns = {f"videos/observation.images.left/{c}" for c in V3_VIDEO_COLUMNS}
    assert V3_EPISODE_COLUMNS | video_columns <= set(episodes.columns)
    assert episodes["episode_index"].tolist() == list(range(len(trials)))
    assert episodes["trial"].tolist() == trials and episodes["length"].tolist() == lengths
    assert [list(t) for t in episodes["tasks"]] == [[TASK]] * len(trials)
    ends = np.cumsum(lengths).tolist()
    assert episodes["dataset_from_index"].tolist() == [0, *ends[:-1]]
    assert episodes["dataset_to_index"].tolist() == ends
    stats_columns = {c for c in episodes.columns if c.startswith("stats/")}
    for key in ("observation.state", "action", "observation.images.left", "gesture_index", "timestamp"):
        assert {f"stats/{key}/{stat}" for stat in V3_STATS} <= stats_columns, key

    for row in episodes.to_dict("records"):
        episode, trial, n = row["episode_index"], row["trial"], row["length"]
        assert (row["data/chunk_index"], row["data/file_index"]) == (0, episode)  # a file per episode
        table = pq.read_table(out / V3_DATA_PATH.format(chunk_index=0, file_index=episode))
        schema = table.schema
        assert schema.names == [k for k, f in features.items() if f["dtype"] != "video"]
        assert schema.field("observation.state").type == pa.list_(pa.float32(), 76)
        assert schema.field("action").type == pa.list_(pa.float32(), 8)
        assert schema.field("timestamp").type == pa.float32() and schema.field("gesture").type == pa.string()
        frames = table.to_pandas()
        assert len(frames) == n and frames["frame_index"].tolist() == list(range(n))
        assert frames["index"].tolist() == list(range(row["dataset_from_index"], row["dataset_to_index"]))
        assert (frames["episode_index"] == episode).all() and (frames["task_index"] == 0).all()
        np.testing.assert_allclose(frames["timestamp"], np.arange(n) / 30, atol=1e-5)
        expected = store.kinematics(trial).astype(np.float32)
        np.testing.assert_array_equal(np.stack(frames["observation.state"].to_numpy()), expected)
        following = np.append(np.arange(1, n), n - 1)
        columns = [KINEMATICS_COLUMNS.index(name) for name in action["names"]]
        np.testing.assert_array_equal(np.stack(frames["action"].to_numpy()), expected[following][:, columns])
        gestures = expected_gestures(store, trial)
        assert frames["gesture"].tolist() == gestures
        assert frames["gesture_index"].tolist() == [list(GESTURES).index(g) if g else -1 for g in gestures]

        key = "observation.images.left"
        assert (row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"]) == (0, episode)
        assert row[f"videos/{key}/from_timestamp"] == 0 and row[f"videos/{key}/to_timestamp"] == n / 30
        video_frames = decoded(out / V3_VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=episode))
        assert len(video_frames) == n and video_frames[0][1].shape == (height, width, 3)
        np.testing.assert_allclose([time for time, _ in video_frames], np.arange(n) / 30, atol=1e-6)
        if episode == 0:  # the re-encoded frames are the store's, frame for frame
            stored = [image for frame, image in iter_images(store.path(trial)) if frame < n]
            errors = [
                np.abs(a.astype(int) - b.astype(int)).mean()
                for a, (_, b) in zip(stored, video_frames, strict=True)
            ]
            assert max(errors) < 6, max(errors)  # crf 23 on small noisy frames

    stats = json.loads((out / "meta/stats.json").read_text())
    assert set(stats) == {k for k, f in features.items() if f["dtype"] != "string"}
    assert all(set(feature) == V3_STATS for feature in stats.values())
    everything = np.concatenate([store.kinematics(t).astype(np.float32) for t in trials]).astype(np.float64)
    np.testing.assert_allclose(
        stats["observation.state"]["mean"], everything.mean(axis=0), rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(
        stats["observation.state"]["std"], everything.std(axis=0), rtol=1e-6, atol=1e-9
    )
    np.testing.assert_array_equal(stats["observation.state"]["max"], everything.max(axis=0))
    assert stats["observation.state"]["count"] == [sum(lengths)]
    assert np.array(stats["observation.images.left"]["mean"]).shape == (3, 1, 1)
    assert (
        0
        <= np.min(stats["observation.images.left"]["min"])
        <= np.max(stats["observation.images.left"]["max"])
        <= 1
    )
    assert no_temporaries(tmp_path)


def test_both_cameras_give_two_videos_and_stacked_flow(stereo_store, tmp_path):
    store = open_store(stereo_store)
    (trial,) = store.trials.index
    n = int(store.trials.loc[trial, "n_frames"])
    out = tmp_path / "stereo"
    settings = ExportSettings(format="lerobot", cameras=("left", "right"), h264_crf=0)
    export(stereo_store, out, settings, progress=False)
    info = json.loads((out / "meta/info.json").read_text())
    for camera in ("left", "right"):
        key = f"observation.images.{camera}"
        assert info["features"][key]["dtype"] == "video"
        video_frames = decoded(out / V3_VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0))
        stored = [image for frame, image in iter_images(store.path(trial), camera) if frame < n]
        assert len(video_frames) == len(stored) == n
        # the store's frames pass through in YUV: at --h264-crf 0 the export loses nothing
        assert all(np.array_equal(a, b) for a, (_, b) in zip(stored, video_frames, strict=True)), camera

    h5 = tmp_path / "stereo.h5"
    settings = ExportSettings(format="hdf5", cameras=("left", "right"), compression="lzf")
    export(stereo_store, h5, settings, progress=False)
    with h5py.File(h5, "r") as file:
        flow = file[trial]["flow"]
        assert flow.shape[:2] == (n - 1, 4) and flow.compression == "lzf"
        assert list(flow.attrs["channels"]) == ["left_u", "left_v", "right_u", "right_v"]
        for c, camera in enumerate(("left", "right")):
            np.testing.assert_array_equal(
                flow[:, 2 * c : 2 * c + 2], np.stack(list(store.iter_flow(trial, camera)))
            )


def test_lerobot_video_size_resizes_every_frame(stereo_store, tmp_path):
    out = tmp_path / "small"
    export(stereo_store, out, ExportSettings(format="lerobot", video_size=(80, 60)), progress=False)
    info = json.loads((out / "meta/info.json").read_text())
    assert info["features"]["observation.images.left"]["shape"] == [60, 80, 3]
    key = "observation.images.left"
    video_frames = decoded(out / V3_VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0))
    assert len(video_frames) == info["total_frames"] and video_frames[0][1].shape == (60, 80, 3)


def test_mistakes_are_one_line_before_anything_is_written(tiny_store, tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    result = surgeme("export", tiny_store, foreign, "--tasks", TASK)
    assert result.returncode == 2
    assert str(foreign) in error_line(result) and "not written by surgeme export" in error_line(result)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]

    result = surgeme("export", tiny_store, tmp_path / "x", "--format", "lerobot", "--cameras", "both")
    assert result.returncode == 2 and ".mcap: no right camera" in error_line(result)
    assert not (tmp_path / "x").exists()

    with pytest.raises(SurgemeError, match="has no task Needle_Passing"):
        export(tiny_store, tmp_path / "y", ExportSettings(tasks=("Needle_Passing",)), progress=False)
    with pytest.raises(SurgemeError, match="is a folder"):
        export(tiny_store, foreign, ExportSettings(format="hdf5", tasks=(TASK,)), progress=False)
    with pytest.raises(SurgemeError, match="--video-size 161x120"):
        export(
            tiny_store,
            tmp_path / "z",
            ExportSettings(format="lerobot", video_size=(161, 120)),
            progress=False,
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign"]


def test_sigterm_stops_an_hdf5_export_at_once_and_its_next_run_clears_a_dead_writers_temporary(
    tiny_store, tmp_path
):
    out = tmp_path / "jigsaws.h5"
    run = start("export", tiny_store, out, "--format", "hdf5", "-q")
    deadline = time.monotonic() + 60
    while not [p for p in tmp_path.iterdir() if is_temporary(p)] and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # inside h5py's writes, where an interrupt raised at once would be lost
    run.send_signal(signal.SIGTERM)
    _, stderr = run.communicate(timeout=30)
    assert run.returncode == 143, stderr
    assert "terminated" in stderr and "Traceback" not in stderr and "Exception ignored" not in stderr
    assert list(tmp_path.iterdir()) == []
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    abandoned = tmp_path / f".jigsaws.h5.tmp{int(dead.stdout)}-0badc0de"
    abandoned.write_bytes(b"half a file")
    export(tiny_store, out, ExportSettings(format="hdf5", tasks=("Knot_Tying",)), progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jigsaws.h5"]
