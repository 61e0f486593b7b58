"""``surgeme inspect FILE.mcap|STORE [--validate | --layout OUT.json]``: what a store file or a store
holds; is it intact; the Foxglove layout that shows it.

A file's summary is read from its summary section (like ``mcap info``); a store folder's from its
``info.json``. ``--validate`` reads every record front to back with CRC checks (the data section, which
covers metadata and attachments; every chunk; the summary section), checks that a summary exists and
that its message counts match the messages read, and fails with one line naming the first problem.
``check_file`` is the cheap check a re-ingest makes of every file it keeps: magic at both ends, a
readable summary whose CRC holds, and every chunk inside the file.

``--layout`` writes the packaged Foxglove layout (``surgeme/layouts/surgeme.json``, made for the left
camera) adapted to the store's topics: the right camera's video and flow beside the left's when the
store has them, and nothing that names a topic the store lacks (Foxglove would show an empty panel).
The predicted gestures are shown only for the predictions file given with ``--predictions``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import struct
import zlib
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC

from surgeme.errors import SurgemeError, one_line
from surgeme.files import write_atomic
from surgeme.store.format import (
    TOPIC_PREDICTED,
    TOPIC_PROBABILITIES,
    TOPIC_TF,
    TRIAL_METADATA,
    camera_frame,
    image_topic,
)
from surgeme.vocabulary import CAMERAS

HELP = (
    "summarise a store file (topics, counts, video, flow, trial metadata) or a store; --validate checks "
    "it; --layout writes a Foxglove layout for it"
)
LAYOUT = "layouts/surgeme.json"
"""The Foxglove layout, in the package (for the left camera, and predictions opened beside the file)."""

_FOOTER_TAIL = 8 + 8 + 4 + 8
"""summary_start, summary_offset_start, summary_crc, then the closing magic."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="an .mcap file of a store, or a store folder")
    what = parser.add_mutually_exclusive_group()
    what.add_argument(
        "--validate", action="store_true", help="read every record with CRC checks (every file of a store)"
    )
    what.add_argument(
        "--layout",
        type=Path,
        metavar="OUT.json",
        help="write a Foxglove layout for the file's or store's topics, both cameras when it has them "
        "(default: print the summary)",
    )
    parser.add_argument(
        "--predictions",
        type=Path,
        metavar="FILE.mcap",
        help="with --layout: a predictions file (of surgeme segment or recognise) whose gestures the layout "
        "shows (default: none)",
    )


def run(args: argparse.Namespace) -> int:
    path: Path = args.file
    if args.predictions is not None and args.layout is None:
        raise SurgemeError("--predictions goes with --layout")
    if args.layout is not None:
        layout = write_layout(path, args.layout, args.predictions)
        panels = len(layout["configById"])
        print(f"wrote {args.layout}: a Foxglove layout of {panels} panels for {path}")
        return 0
    if path.is_dir():
        from surgeme.store.store import describe_store, store_files

        if args.validate:
            files = store_files(path)
            total = sum(validate(file) for file in files)
            print(f"{path}: OK ({len(files)} files, {total} messages, all CRCs valid)")
            return 0
        print(describe_store(path))
        return 0
    if not path.is_file():
        raise SurgemeError(f"{path}: no such file or store folder")
    if args.validate:
        messages = validate(path)
        print(f"{path}: OK ({messages} messages, all CRCs valid)")
        return 0
    print(describe(path))
    return 0


def read_summary(path: Path) -> tuple[Summary, list]:
    """(summary, metadata records); SurgemeError when the file has no readable summary."""
    with open(path, "rb") as stream:
        head = stream.read(len(MCAP0_MAGIC))
        stream.seek(max(path.stat().st_size - len(MCAP0_MAGIC), 0))
        tail = stream.read()
    if head != MCAP0_MAGIC:
        raise SurgemeError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    if tail != MCAP0_MAGIC:
        raise SurgemeError(f"{path}: truncated MCAP file (no closing magic: the file ends mid-record)")
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            metadata = list(reader.iter_metadata()) if summary is not None else []
    except Exception as error:
        raise SurgemeError(f"{path}: unreadable MCAP summary ({one_line(error)})") from None
    if summary is None:
        raise SurgemeError(f"{path}: MCAP file has no summary section")
    return summary, metadata


def describe(path: Path) -> str:
    """A human summary: duration, messages per topic with schema, flow channel metadata, trial metadata."""
    summary, metadata = read_summary(path)
    stats = summary.statistics
    lines = [f"file:      {path} ({path.stat().st_size / 1e6:.2f} MB)"]
    if stats is not None:
        start, end = stats.message_start_time / 1e9, stats.message_end_time / 1e9
        lines += [
            f"duration:  {end - start:.3f} s ({start:.3f} .. {end:.3f})",
            f"messages:  {stats.message_count}",
            f"chunks:    {stats.chunk_count} ({_compressions(summary)})",
        ]
    lines.append("channels:")
    width = max((len(c.topic) for c in summary.channels.values()), default=0)
    for channel in sorted(summary.channels.values(), key=lambda c: c.topic):
        schema = summary.schemas.get(channel.schema_id)
        count = stats.channel_message_counts.get(channel.id, 0) if stats else "?"
        lines.append(f"  {channel.topic:<{width}}  {count:>6} msgs  {schema.name if schema else '-'}")
    for channel in sorted(summary.channels.values(), key=lambda c: c.topic):
        if channel.topic.endswith(("/flow", "/image")):
            lines.append(f"{channel.topic} metadata:")
            lines += [f"  {key}: {value}" for key, value in channel.metadata.items()]
    for record in metadata:
        lines.append(f"metadata {record.name!r}:")
        lines += [f"  {key}: {value}" for key, value in record.metadata.items()]
    if not any(record.name == TRIAL_METADATA for record in metadata):
        lines.append(f"(no {TRIAL_METADATA!r} metadata record)")
    for index in summary.attachment_indexes:
        lines.append(f"attachment: {index.name} ({index.media_type}, {index.data_size} bytes)")
    return "\n".join(lines)


def _compressions(summary: Summary) -> str:
    kinds = sorted({index.compression or "none" for index in summary.chunk_indexes})
    return ", ".join(kinds) or "none"


def validate(path: Path) -> int:
    """Check every record and CRC of ``path``; the message count, or SurgemeError naming the problem."""
    summary, _ = read_summary(path)
    counts: dict[int, int] = {}
    try:
        with open(path, "rb") as stream:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Message):
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
    except Exception as error:
        raise SurgemeError(f"{path}: corrupt MCAP data: {one_line(error)}") from None
    _check_summary_crc(path)
    if summary.statistics is not None and dict(summary.statistics.channel_message_counts) != counts:
        raise SurgemeError(f"{path}: summary message counts do not match the messages in the file")
    return sum(counts.values())


def check_file(path: Path, full: bool = False) -> None:
    """SurgemeError naming the problem when ``path`` is not an intact store file.

    The cheap check (magic, summary, summary CRC, chunks inside the file) catches truncation and most
    damage at the cost of reading the summary; ``full`` also reads every chunk and checks its CRC.
    """
    if full:
        validate(path)
        return
    summary, _ = read_summary(path)
    _check_summary_crc(path)
    size = path.stat().st_size
    for index in summary.chunk_indexes:
        if index.chunk_start_offset + index.chunk_length > size:
            raise SurgemeError(f"{path}: a chunk runs past the end of the file")


def _check_summary_crc(path: Path) -> None:
    with open(path, "rb") as stream:
        stream.seek(-_FOOTER_TAIL, os.SEEK_END)
        summary_start, _, summary_crc = struct.unpack("<QQI", stream.read(20))
        end = stream.seek(0, os.SEEK_END) - 12  # the CRC covers up to the footer's crc field
        stream.seek(summary_start)
        covered = stream.read(end - summary_start)
    if summary_crc and zlib.crc32(covered) != summary_crc:
        raise SurgemeError(f"{path}: summary section fails its CRC")


def packaged_layout() -> dict[str, Any]:
    """The Foxglove layout that ships with surgeme, as it is (the left camera)."""
    return json.loads(resources.files("surgeme").joinpath(LAYOUT).read_text(encoding="utf-8"))


def topics_of(path: Path) -> set[str]:
    """The topics of a store file (its channels) or of a store (its ``info.json``)."""
    if path.is_dir():
        from surgeme.store.store import read_info

        return set(read_info(path).topics)
    if not path.is_file():
        raise SurgemeError(f"{path}: no such file or store folder")
    summary, _ = read_summary(path)
    return {channel.topic for channel in summary.channels.values()}


def write_layout(path: Path, out: Path, predictions: Path | None = None) -> dict[str, Any]:
    """Write (atomically) the Foxglove layout for the store or store file ``path`` to ``out``; returns it.

    ``predictions``: a predictions file, whose predicted gestures the layout shows under the annotations.
    """
    if out.is_dir():
        raise SurgemeError(f"{out}: is a folder; give the layout's file name (.json)")
    predicted: set[str] = set()
    if predictions is not None:
        found = topics_of(predictions)
        predicted = {t for t in found if t == TOPIC_PREDICTED or t.startswith(f"{TOPIC_PREDICTED}/")}
        predicted.discard(TOPIC_PROBABILITIES)
        if not predicted:
            raise SurgemeError(f"{predictions}: not a predictions file (it has no {TOPIC_PREDICTED} topic)")
    layout = layout_for(topics_of(path), predicted)
    write_atomic(out, json.dumps(layout, indent=2) + "\n")
    return layout


def layout_for(topics: Iterable[str], predicted: Iterable[str] = ()) -> dict[str, Any]:
    """The packaged layout adapted to ``topics``: each camera's panels (the left camera's in the packaged
    layout) for every camera whose video is among them, side by side, and only the panels, 3D topics and
    series whose topics are there. ``predicted``: the topics of predicted gestures, one State Transitions
    series each."""
    layout = packaged_layout()
    available = set(topics) | set(predicted)
    for camera in [c for c in CAMERAS if c != "left" and image_topic(c) in available]:
        _add_camera(layout, camera)
    configs = layout["configById"]
    for config in configs.values():
        if "paths" in config:
            config["paths"] = _series(config["paths"], available, sorted(predicted))
        if "topics" in config:
            config["topics"] = {t: v for t, v in config["topics"].items() if t in available}
        for settings in [config.get("imageMode", {}), *config.get("topics", {}).values()]:
            for key in ("calibrationTopic", "cameraInfoTopic"):
                if settings.get(key) not in (None, *available):
                    del settings[key]
    for panel, config in list(configs.items()):
        image = config.get("imageMode", {}).get("imageTopic")
        if (
            (image is not None and image not in available)
            or ("paths" in config and not config["paths"])
            or (panel.startswith("3D!") and TOPIC_TF not in available)
        ):
            del configs[panel]
    layout["layout"] = _prune(layout["layout"], set(configs))
    return layout


def _retarget(value: Any, camera: str) -> Any:
    """``value`` (a panel's config, a key) with the left camera's topics, frame and title words made
    ``camera``'s."""
    if isinstance(value, str):
        for left, other in [
            (image_topic("left").removesuffix("image"), image_topic(camera).removesuffix("image")),
            (camera_frame("left"), camera_frame(camera)),
            ("left camera", f"{camera} camera"),
        ]:
            value = value.replace(left, other)
        return value
    if isinstance(value, dict):
        return {_retarget(key, camera): _retarget(item, camera) for key, item in value.items()}
    if isinstance(value, list):
        return [_retarget(item, camera) for item in value]
    return value


def _add_camera(layout: dict[str, Any], camera: str) -> None:
    """Beside each of the left camera's Image panels the same panel for ``camera``; in the 3D panels the
    left camera's topics and frame repeated for ``camera``."""
    configs = layout["configById"]
    beside = {}
    for panel, config in list(configs.items()):
        if panel.startswith("Image!") and _retarget(config, camera) != config:
            beside[panel] = f"{panel}-{camera}"
            configs[beside[panel]] = _retarget(copy.deepcopy(config), camera)
        elif panel.startswith("3D!"):
            for key in ("topics", "transforms"):
                for name, settings in list(config.get(key, {}).items()):
                    config[key].setdefault(_retarget(name, camera), _retarget(settings, camera))
    layout["layout"] = _split(layout["layout"], beside)


def _split(node: Any, beside: dict[str, str]) -> Any:
    """The layout tree with each panel id in ``beside`` replaced by a row of it and its counterpart."""
    if isinstance(node, str):
        if node not in beside:
            return node
        return {"direction": "row", "first": node, "second": beside[node], "splitPercentage": 50}
    return {**node, "first": _split(node["first"], beside), "second": _split(node["second"], beside)}


def _prune(node: Any, panels: set[str]) -> Any:
    """The layout tree with only ``panels``; a split that loses one side becomes its other side."""
    if isinstance(node, str):
        return node if node in panels else None
    first, second = _prune(node["first"], panels), _prune(node["second"], panels)
    if first is None or second is None:
        return first if second is None else second
    return {**node, "first": first, "second": second}


def _series(paths: list[dict[str, Any]], available: set[str], predicted: list[str]) -> list[dict[str, Any]]:
    """A panel's series whose topics are available; the predictions' series once per predicted topic."""
    kept = []
    for path in paths:
        topic, _, field = path["value"].partition(".")
        if topic == TOPIC_PREDICTED:
            for other in predicted:
                variant = other.removeprefix(TOPIC_PREDICTED).strip("/")
                label = f"{path['label']} ({variant})" if variant else path["label"]
                kept.append({**path, "value": f"{other}.{field}", "label": label})
        elif topic in available:
            kept.append(path)
    return kept
