"""``surgeme export STORE OUT --format lerobot``: a LeRobot dataset (format v3.0), one episode per trial.

The layout is LeRobot's v3.0 (``lerobot.datasets``: ``CODEBASE_VERSION = "v3.0"``, ``DEFAULT_DATA_PATH``,
``DEFAULT_VIDEO_PATH``, ``DEFAULT_EPISODES_PATH``, ``DEFAULT_TASKS_PATH``), so that
``LeRobotDataset(repo_id, root=OUT)`` loads it::

    OUT/
      meta/info.json                                  codebase_version, fps, features, totals, path templates
      meta/stats.json                                 per feature: min max mean std count q01 q10 q50 q90 q99
      meta/tasks.parquet                              one row per JIGSAWS task: task (the index), task_index
      meta/episodes/chunk-000/file-000.parquet        one row per episode: its frames, files, stats, labels
      data/chunk-000/file-<episode>.parquet           one file per episode: the frames' features
      videos/observation.images.left/chunk-000/file-<episode>.mp4   (and .right with --cameras both)

An episode is a trial, in task then trial order, and its task is the JIGSAWS task (``Suturing``). The
format lets each episode have files of its own (every episode row names its data file, its video files and
where in them it starts): a trial is then written, and held in memory, on its own, and its video starts at
0 s of its own file. A chunk folder holds at most 1000 files, as LeRobot's do (chunk i holds episodes
1000 i ...). The file sizes in ``info.json`` (100 MB of data, 200 MB of video) are where LeRobot's own
writer starts a new file when it appends episodes; LeRobot reads a larger file of one long trial as it is.

Features, one row per frame:

``observation.state``         float32 (76,): the kinematics, names ``mtml_x`` .. ``psmr_gripper``
``action``                    float32 (8,): the next frame's patient-side tool positions and grippers
                              (``psml_x psml_y psml_z psml_gripper psmr_x ...``); the last frame repeats its
                              own (a policy that holds still at the end). The da Vinci's surgeon drives
                              the patient-side tools through the masters, so the tool tip where the next
                              frame finds it is the command a policy learns to give, and it is in the same
                              frame as the state; the masters' own poses, in the console's frame, are in the
                              state.
``observation.images.<cam>``  video (H, W, 3): the store's video, decoded and re-encoded with libx264 as
                              yuv420p mp4 (the decoded YUV frames pass straight to the encoder: at
                              ``--h264-crf 0`` the export is lossless), a keyframe every 2 frames
                              (LeRobot's default, for random reads), no B-frames, frame i at i / fps
``gesture``                   string: the frame's gesture, ``""`` outside every segment
``gesture_index``             int64: the gesture's index in ``names``, the whole vocabulary ``G1`` .. ``G15``
                              (G3 is 2 in every export, whatever gestures its tasks have), -1 outside
                              every segment
``timestamp`` ``frame_index`` ``episode_index`` ``index`` ``task_index``   LeRobot's own

The episodes table also carries each trial's labels (``trial surgeon trial_number skill grs_total
fold_louo fold_loso``). Statistics are LeRobot's: per episode over its frames (the video's from up to 100
frames spread over the episode, per RGB channel in [0, 1]), and in ``stats.json`` aggregated over the
episodes as LeRobot aggregates them (exact mean and std, min and max; quantiles as the envelope of the
episodes').
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from surgeme.console import Progress
from surgeme.errors import SurgemeError
from surgeme.export.common import Trial, read_trial
from surgeme.export.settings import ExportSettings
from surgeme.files import atomic_path
from surgeme.store import Store
from surgeme.store.format import image_topic
from surgeme.store.mcap_reader import REINGEST, damaged
from surgeme.vocabulary import GESTURES, KINEMATICS_COLUMNS, UNLABELLED

log = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
ROBOT_TYPE = "da_vinci"
"""The JIGSAWS recordings' robot: the da Vinci Surgical System (its research API gave the kinematics)."""

STATE = "observation.state"
ACTION = "action"
ACTION_COLUMNS: tuple[str, ...] = tuple(
    f"{m}_{f}" for m in ("psml", "psmr") for f in ("x", "y", "z", "gripper")
)
ACTION_INDEX = np.array([KINEMATICS_COLUMNS.index(column) for column in ACTION_COLUMNS])
GESTURE_NAMES: tuple[str, ...] = tuple(GESTURES)
QUANTILES: dict[str, float] = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
"""LeRobot's quantiles (``compute_stats.DEFAULT_QUANTILES``), by their keys."""
STATS_FRAMES = 100
"""Video frames per episode that its image statistics are taken from, spread evenly over it."""
STATS_SIDE = 150
"""Frames at least twice this size are subsampled to about this size for the statistics (LeRobot's)."""
PRESET = "veryfast"
"""x264 preset of the exported video: smaller files than ingest's ultrafast, for a one-off export."""

DEFAULT_FEATURES: dict[str, dict] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
"""The features every LeRobot dataset has (``lerobot.utils.constants.DEFAULT_FEATURES``)."""


def video_key(camera: str) -> str:
    return f"observation.images.{camera}"


def chunk_file(episode: int) -> tuple[int, int]:
    """(chunk index, file index) of an episode's own data and video files."""
    return divmod(episode, CHUNKS_SIZE)


def _fps(store: Store, trials: list[str]) -> int:
    rates = sorted({float(rate) for rate in store.trials.loc[trials, "fps"]})
    if len(rates) > 1 or abs(rates[0] - round(rates[0])) > 1e-6:
        raise SurgemeError(
            f"store {store.root}: a LeRobot dataset has one whole frame rate, these trials have "
            f"{', '.join(f'{rate:g}' for rate in rates)} fps (export them with --tasks apart)"
        )
    return round(rates[0])


def video_size(store: Store, trials: list[str], settings: ExportSettings) -> tuple[int, int]:
    """(width, height) of the exported video: the setting, or the largest stored video of the trials."""
    if settings.video_size is not None:
        return settings.video_size
    rows = store.trials.loc[trials]
    sizes = sorted({(int(w), int(h)) for w, h in zip(rows["video_width"], rows["video_height"], strict=True)})
    return max(sizes, key=lambda size: size[0] * size[1])


def features(settings: ExportSettings, size: tuple[int, int], fps: int) -> dict[str, dict]:
    """``info.json``'s features, in the order of the data files' columns (videos have no column)."""
    width, height = size
    video = {
        "dtype": "video",
        "shape": [height, width, 3],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": height,
            "video.width": width,
            "video.codec": "h264",
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": False,
            "video.fps": fps,
            "video.channels": 3,
            "video.g": settings.keyframe_every,
            "video.crf": settings.h264_crf,
            "video.preset": PRESET,
            "has_audio": False,
        },
    }
    return {
        STATE: {"dtype": "float32", "shape": [len(KINEMATICS_COLUMNS)], "names": list(KINEMATICS_COLUMNS)},
        ACTION: {"dtype": "float32", "shape": [len(ACTION_COLUMNS)], "names": list(ACTION_COLUMNS)},
        **{video_key(camera): json.loads(json.dumps(video)) for camera in settings.cameras},
        "gesture": {"dtype": "string", "shape": [1], "names": None},
        "gesture_index": {"dtype": "int64", "shape": [1], "names": list(GESTURE_NAMES)},
        **DEFAULT_FEATURES,
    }


def data_schema(features: dict[str, dict]) -> pa.Schema:
    """The data files' schema, as LeRobot's Hugging Face features make it (a vector is a fixed-size list)."""
    types = {"float32": pa.float32(), "int64": pa.int64(), "string": pa.string()}
    fields = []
    for key, feature in features.items():
        if feature["dtype"] == "video":
            continue
        kind = types[feature["dtype"]]
        shape = feature["shape"]
        fields.append(pa.field(key, kind if shape == [1] else pa.list_(kind, shape[0])))
    return pa.schema(fields)


def action(kinematics: np.ndarray) -> np.ndarray:
    """Each frame's next patient-side positions and grippers (the last frame's own at the end)."""
    following = np.append(np.arange(1, len(kinematics)), len(kinematics) - 1)
    return kinematics[following][:, ACTION_INDEX]


def gesture_index(gestures: np.ndarray) -> np.ndarray:
    lookup = {name: i for i, name in enumerate(GESTURE_NAMES)}
    return np.array([lookup[g] if g != UNLABELLED else -1 for g in gestures], np.int64)


def episode_columns(
    trial: Trial, episode: int, start: int, task_index: int, fps: int
) -> dict[str, np.ndarray]:
    """The data file's columns of one episode (numbers as arrays, the gestures as str)."""
    n = trial.n_frames
    frames = np.arange(n, dtype=np.int64)
    return {
        STATE: trial.kinematics,
        ACTION: action(trial.kinematics),
        "gesture": trial.gestures,
        "gesture_index": gesture_index(trial.gestures),
        "timestamp": (frames / fps).astype(np.float32),
        "frame_index": frames,
        "episode_index": np.full(n, episode, np.int64),
        "index": start + frames,
        "task_index": np.full(n, task_index, np.int64),
    }


def _column(values: np.ndarray, kind: pa.DataType) -> pa.Array:
    if pa.types.is_fixed_size_list(kind):
        flat = pa.array(np.ascontiguousarray(values).reshape(-1), kind.value_type)
        return pa.FixedSizeListArray.from_arrays(flat, kind.list_size)
    if pa.types.is_string(kind):
        return pa.array(values.tolist(), kind)
    return pa.array(values, kind)


def feature_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot's statistics of one feature over an episode's frames (axis 0): shape (D,), count (1,)."""
    values = values.reshape(len(values), -1).astype(np.float64)
    stats = {
        "min": values.min(axis=0),
        "max": values.max(axis=0),
        "mean": values.mean(axis=0),
        "std": values.std(axis=0),
        "count": np.array([len(values)]),
    }
    for key, q in QUANTILES.items():
        stats[key] = np.quantile(values, q, axis=0)
    return stats


def image_stats(frames: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Per RGB channel over sampled frames, in [0, 1], each of shape (3, 1, 1) (count: the frames)."""
    pixels = np.concatenate([frame.reshape(-1, 3) for frame in frames]).astype(np.float64) / 255.0
    stats = {key: value.reshape(3, 1, 1) for key, value in feature_stats(pixels).items() if key != "count"}
    return {**stats, "count": np.array([len(frames)])}


def aggregate(stats: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Episodes' statistics of one feature pooled as LeRobot pools them (``aggregate_feature_stats``)."""
    means = np.stack([s["mean"] for s in stats])
    variances = np.stack([s["std"] ** 2 for s in stats])
    counts = np.stack([s["count"] for s in stats]).astype(np.float64)
    total = counts.sum(axis=0)
    while counts.ndim < means.ndim:
        counts = counts[..., None]
    mean = (means * counts).sum(axis=0) / total
    variance = ((variances + (means - mean) ** 2) * counts).sum(axis=0) / total
    pooled = {
        "min": np.min(np.stack([s["min"] for s in stats]), axis=0),
        "max": np.max(np.stack([s["max"] for s in stats]), axis=0),
        "mean": mean,
        "std": np.sqrt(variance),
        "count": total.astype(np.int64),
    }
    for key, q in QUANTILES.items():
        values = np.stack([s[key] for s in stats])
        pooled[key] = values.min(axis=0) if q <= 0.5 else values.max(axis=0)
    return pooled


def _listed(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, list]]:
    return {key: {name: value.tolist() for name, value in feature.items()} for key, feature in stats.items()}


class Mp4Writer:
    """One episode's video: yuv420p frames in, H.264 (libx264) mp4 out, frame i at i / fps."""

    def __init__(self, path: Path, size: tuple[int, int], fps: int, settings: ExportSettings) -> None:
        import av  # loaded only where video is encoded

        self.frames = 0
        self._container = av.open(str(path), "w", format="mp4")
        options = {
            "preset": PRESET,
            "crf": str(settings.h264_crf),
            "g": str(settings.keyframe_every),
            "bf": "0",
            "sc_threshold": "0",
        }
        self._stream = self._container.add_stream("libx264", rate=fps, options=options)
        self._stream.width, self._stream.height = size
        self._stream.pix_fmt = "yuv420p"
        self._stream.codec_context.thread_count = 1

    def add(self, frame) -> None:
        frame.pts = self.frames
        self.frames += 1
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        try:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
        finally:
            self._container.close()


def stored_frames(path: Path, camera: str, size: tuple[int, int]) -> Iterator:
    """The camera's stored video frames in order, as new yuv420p ``av.VideoFrame`` at ``size``.

    H.264 frames pass on as the decoder gives them, in YUV: no round trip through RGB, so that the
    export loses only what its own encoding loses. JPEG frames are converted as ingest converts its
    frames for H.264 (OpenCV's I420).
    """
    import av
    import cv2
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    topic = image_topic(camera)
    width, height = size
    decoder = None
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, _, _, image in reader.iter_decoded_messages(topics=[topic]):
                if image.format == "jpeg":
                    bgr = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
                    if bgr is None:
                        raise ValueError("a frame is not a JPEG image")
                    if (bgr.shape[1], bgr.shape[0]) != size:
                        shrink = bgr.shape[1] > width
                        bgr = cv2.resize(
                            bgr, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
                        )
                    yuv = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)
                    yield av.VideoFrame.from_ndarray(yuv, format="yuv420p")
                    continue
                if image.format != "h264":
                    raise ValueError(f"frames of format {image.format!r}")
                if decoder is None:
                    decoder = av.CodecContext.create("h264", "r")
                    decoder.thread_count = 1
                for frame in decoder.decode(av.Packet(image.data)):
                    if (frame.width, frame.height) != size or frame.format.name != "yuv420p":
                        shrink = frame.width > width
                        frame = frame.reformat(
                            width, height, "yuv420p", interpolation="AREA" if shrink else "BILINEAR"
                        )
                    # a new frame: the decoder's carries its picture type, which x264 would obey
                    yield av.VideoFrame.from_ndarray(frame.to_ndarray(format="yuv420p"), format="yuv420p")
    except SurgemeError:
        raise
    except OSError as error:
        if error.filename is not None:
            raise
        raise damaged(path, topic, error) from None
    except Exception as error:  # whatever the MCAP reader or a decoder raises on damaged bytes
        raise damaged(path, topic, error) from None


def _write_video(
    store: Store,
    trial: Trial,
    camera: str,
    path: Path,
    size: tuple[int, int],
    fps: int,
    settings: ExportSettings,
) -> dict[str, np.ndarray]:
    """Encode the trial's video of ``camera`` (its first n_frames frames) to ``path``; returns its image
    statistics."""
    source = store.existing(trial.name)
    n = trial.n_frames
    sampled = set(np.linspace(0, n - 1, min(n, STATS_FRAMES)).round().astype(int).tolist())
    step = max(1, max(size) // STATS_SIDE) if max(size) >= 2 * STATS_SIDE else 1
    samples = []
    with atomic_path(path) as temporary:
        writer = Mp4Writer(temporary, size, fps, settings)
        try:
            frames = stored_frames(source, camera, size)
            for i, frame in zip(range(n), frames, strict=False):
                if i in sampled:  # RGB, as LeRobot's statistics are
                    samples.append(frame.to_ndarray(format="rgb24")[::step, ::step])
                writer.add(frame)
            frames.close()
        finally:
            writer.close()
        if writer.frames != n:
            raise SurgemeError(f"{source}: its {camera} video has {writer.frames} of {n} frames; {REINGEST}")
    return image_stats(samples)


def write(store: Store, trials: list[str], folder: Path, settings: ExportSettings, shown: Progress) -> int:
    """Write the LeRobot dataset of ``trials`` into ``folder``; returns the frames written."""
    fps = _fps(store, trials)
    size = video_size(store, trials, settings)
    rows = store.trials.loc[trials]
    resized = int(((rows["video_width"] != size[0]) | (rows["video_height"] != size[1])).sum())
    if resized:
        log.info(
            f"{resized} of {len(trials)} trials' video resized to {size[0]}x{size[1]} (one size for LeRobot)"
        )
    feature_map = features(settings, size, fps)
    schema = data_schema(feature_map)
    tasks = sorted(dict.fromkeys(store.trials.loc[trials, "task"]))
    task_index = {task: i for i, task in enumerate(tasks)}
    episodes, all_stats = [], []
    start = 0
    for episode, name in enumerate(trials):
        trial = read_trial(store, name)
        n, task = trial.n_frames, str(trial.row["task"])
        columns = episode_columns(trial, episode, start, task_index[task], fps)
        table = pa.table([_column(columns[f.name], f.type) for f in schema], schema=schema)
        chunk, file = chunk_file(episode)
        with atomic_path(folder / DATA_PATH.format(chunk_index=chunk, file_index=file)) as temporary:
            pq.write_table(table, temporary, compression="snappy")
        stats = {key: feature_stats(values) for key, values in columns.items() if key != "gesture"}
        row = {
            "episode_index": episode,
            "tasks": [task],
            "length": n,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": start,
            "dataset_to_index": start + n,
        }
        for camera in settings.cameras:
            key = video_key(camera)
            path = folder / VIDEO_PATH.format(video_key=key, chunk_index=chunk, file_index=file)
            stats[key] = _write_video(store, trial, camera, path, size, fps, settings)
            row |= {
                f"videos/{key}/chunk_index": chunk,
                f"videos/{key}/file_index": file,
                f"videos/{key}/from_timestamp": 0.0,
                f"videos/{key}/to_timestamp": n / fps,
            }
        stats = {key: stats[key] for key in feature_map if key in stats}
        row |= {
            f"stats/{key}/{stat}": value.tolist()
            for key, feature in stats.items()
            for stat, value in feature.items()
        }
        row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        labels = trial.labels()
        row |= {
            key: labels[key]
            for key in ("trial", "surgeon", "trial_number", "skill", "grs_total", "fold_louo", "fold_loso")
        }
        episodes.append(row)
        all_stats.append(stats)
        start += n
        shown.update(n)

    with atomic_path(folder / EPISODES_PATH.format(chunk_index=0, file_index=0)) as temporary:
        pq.write_table(pa.Table.from_pylist(episodes), temporary, compression="snappy")
    tasks_table = pd.DataFrame({"task_index": range(len(tasks))}, index=pd.Index(tasks, name="task"))
    with atomic_path(folder / TASKS_PATH) as temporary:
        tasks_table.to_parquet(temporary)
    pooled = {key: aggregate([s[key] for s in all_stats]) for key in all_stats[0]}
    _write_json(folder / STATS_PATH, _listed(pooled))
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(trials),
        "total_frames": start,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{len(trials)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if settings.cameras else None,
        "features": feature_map,
    }
    _write_json(folder / INFO_PATH, info)
    return start


def _write_json(path: Path, data: dict) -> None:
    with atomic_path(path) as temporary:
        temporary.write_text(json.dumps(data, indent=4, allow_nan=False) + "\n")
