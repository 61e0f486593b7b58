"""The Foxglove layout ``surgeme/layouts/surgeme.json`` checked against store files that ingest wrote.

A layout names topics, message paths and coordinate frames as plain strings, and Foxglove shows an empty
panel, not an error, when one of them is wrong. So every name in the layout is checked here against a real
file: topics against its channels, message paths against the protobuf schemas the file carries (the
descriptors Foxglove itself decodes the messages with), frames against the transforms published on
``/tf``, and the raw flow panel's grey range against the flow values the file holds.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from surgeme.store.format import (
    FLOW_OFFSET,
    TOPIC_GESTURE,
    TOPIC_PREDICTED,
    TOPIC_TF,
    calibration_topic,
    flow_preview_topic,
    flow_topic,
    image_topic,
)
from surgeme.store.mcap_reader import iter_quantised_flow

ROOT = Path(__file__).parent.parent
LAYOUT = ROOT / "surgeme" / "layouts" / "surgeme.json"
PANEL_TYPES = {"Image", "3D", "Plot", "StateTransitions"}
TITLE_KEYS = ("foxglovePanelTitle", "lichtblickPanelTitle")
"""Foxglove and Lichtblick each read the custom panel title from their own config key."""
IMAGE_SCHEMAS = {"foxglove.CompressedVideo", "foxglove.CompressedImage", "foxglove.RawImage"}
CALIBRATION_SCHEMA = "foxglove.CameraCalibration"
NUMERIC = {
    FieldDescriptor.TYPE_DOUBLE,
    FieldDescriptor.TYPE_FLOAT,
    FieldDescriptor.TYPE_INT32,
    FieldDescriptor.TYPE_INT64,
    FieldDescriptor.TYPE_UINT32,
    FieldDescriptor.TYPE_UINT64,
    FieldDescriptor.TYPE_SINT32,
    FieldDescriptor.TYPE_SINT64,
    FieldDescriptor.TYPE_FIXED32,
    FieldDescriptor.TYPE_FIXED64,
    FieldDescriptor.TYPE_SFIXED32,
    FieldDescriptor.TYPE_SFIXED64,
}
STATES = NUMERIC | {FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BOOL, FieldDescriptor.TYPE_ENUM}
"""What the State Transitions panel can show: any primitive value."""
DEFAULT_RANGES = {(0, 10000), (0, 65535)}
"""mono16 grey ranges Foxglove falls back to without minValue/maxValue (older and newer releases)."""

_BUILD = """
import sys
from tests.synthetic import ingest, make_tree
tree, store, jpeg = sys.argv[1:]
make_tree(tree, tasks=["Suturing"], surgeons=["B", "C"], trials=1, seconds=3, size=(160, 120), seed=0)
status = ingest(tree, store, flow="dis").exit_status
status |= ingest(tree, jpeg, flow="dis", video_format="jpeg").exit_status
sys.exit(status)
"""


@pytest.fixture(scope="module")
def trial_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """video format -> one trial file: the same tiny synthetic trial ingested with H.264 and with JPEG.

    Synthesis and ingest run in a subprocess, as for the other store fixtures: ingest forks its workers,
    which must not inherit this process's state.
    """
    base = tmp_path_factory.mktemp("foxglove-layout")
    stores = {"h264": base / "store", "jpeg": base / "store-jpeg"}
    command = [sys.executable, "-c", _BUILD, str(base / "tree"), str(stores["h264"]), str(stores["jpeg"])]
    subprocess.run(command, check=True, capture_output=True, cwd=ROOT)
    return {name: next((store / "Suturing").glob("*.mcap")) for name, store in stores.items()}


@pytest.fixture(scope="module")
def layout() -> dict[str, Any]:
    return json.loads(LAYOUT.read_text())


def leaves(node: Any) -> Iterator[str]:
    """The panel ids of a react-mosaic tree: a leaf is a panel id, a split has ``first`` and ``second``."""
    if isinstance(node, str):
        yield node
        return
    assert isinstance(node, dict), node
    assert node["direction"] in ("row", "column"), node
    assert set(node) <= {"direction", "first", "second", "splitPercentage"}, node
    if "splitPercentage" in node:
        assert 0 < node["splitPercentage"] < 100, node
    yield from leaves(node["first"])
    yield from leaves(node["second"])


def names(value: Any) -> Iterator[str]:
    """Every string of a config, dict keys included (the 3D panel keys its topic settings by topic)."""
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield key
            yield from names(item)
    elif isinstance(value, list):
        for item in value:
            yield from names(item)


def topic_references(layout: dict[str, Any]) -> set[str]:
    """Topics and message paths (``/topic.field.field``): every string of the panel configs that starts
    with ``/``. Topic names have no dots, so a message path's topic is what comes before the first."""
    return {name for name in names(layout["configById"]) if name.startswith("/")}


def topic_of(reference: str) -> str:
    return reference.split(".", 1)[0]


def panels(layout: dict[str, Any], kind: str) -> dict[str, dict[str, Any]]:
    return {key: config for key, config in layout["configById"].items() if key.split("!")[0] == kind}


def panel_on(layout: dict[str, Any], topic: str) -> dict[str, Any]:
    """The one Image panel showing ``topic``."""
    found = [c for c in panels(layout, "Image").values() if c["imageMode"].get("imageTopic") == topic]
    assert len(found) == 1, f"{len(found)} Image panels show {topic}"
    return found[0]


def message_paths(layout: dict[str, Any], kind: str) -> list[str]:
    return [path["value"] for config in panels(layout, kind).values() for path in config["paths"]]


def schemas(path: Path) -> dict[str, Descriptor]:
    """topic -> message descriptor, built from the FileDescriptorSet each MCAP schema record carries."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    found = {}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf"), channel.topic
        files = list(descriptor_pb2.FileDescriptorSet.FromString(schema.data).file)
        pool = descriptor_pool.DescriptorPool()
        added: set[str] = set()
        while files:  # each file after the files it imports, whatever order the set lists them in
            ready = [f for f in files if set(f.dependency) <= added]
            assert ready, f"{channel.topic}: the schema's files import files it does not hold"
            for proto in ready:
                pool.AddSerializedFile(proto.SerializeToString())
                added.add(proto.name)
                files.remove(proto)
        found[channel.topic] = pool.FindMessageTypeByName(schema.name)
    return found


def _repeated(field: FieldDescriptor) -> bool:
    if hasattr(field, "is_repeated"):  # protobuf >= 6; ``label`` is gone in newer releases
        return field.is_repeated
    return field.label == FieldDescriptor.LABEL_REPEATED


def resolve(descriptor: Descriptor, reference: str) -> FieldDescriptor:
    """The field a message path ends at; fails naming the first field the schema does not have.

    Only plain ``.field`` steps are taken (the layout uses no indices, slices or filters), so no step may
    be a repeated field: Foxglove would give a list there, which a Plot series cannot draw.
    """
    rest = reference.partition(".")[2]
    assert rest, f"{reference}: a topic, not a message path"
    field: FieldDescriptor | None = None
    current: Descriptor | None = descriptor
    for step in rest.split("."):
        assert current is not None, f"{reference}: {step} is below a value, not a message"
        assert step in current.fields_by_name, f"{reference}: {current.full_name} has no field {step!r}"
        field = current.fields_by_name[step]
        assert not _repeated(field), f"{reference}: {step} is repeated"
        current = field.message_type
    assert field is not None and field.message_type is None, f"{reference} ends at a message, not a value"
    return field


def decoded(path: Path, topic: str, limit: int | None = None) -> list[Any]:
    """The first ``limit`` messages of ``topic``, decoded (all of them without a limit)."""
    messages = []
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, _, _, message in reader.iter_decoded_messages(topics=[topic]):
            messages.append(message)
            if limit is not None and len(messages) == limit:
                break
    assert messages, f"{path.name}: no {topic} messages"
    return messages


def tf_frames(path: Path) -> set[str]:
    """Every frame id, parent or child, that the file's ``/tf`` messages name."""
    frames = set()
    for message in decoded(path, TOPIC_TF):
        for transform in message.transforms:
            frames.update((transform.parent_frame_id, transform.child_frame_id))
    return frames


def test_top_level(layout: dict[str, Any]) -> None:
    """What Lichtblick's import (``validateLayoutData``) requires; Foxglove's accepts any object."""
    assert set(layout) == {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    assert isinstance(layout["configById"], dict) and layout["configById"]
    assert isinstance(layout["layout"], dict | str)
    assert layout["globalVariables"] == {} and layout["userNodes"] == {}
    assert layout["playbackConfig"] == {"speed": 1}
    assert all(isinstance(config, dict) for config in layout["configById"].values())


def test_every_panel_is_laid_out_once(layout: dict[str, Any]) -> None:
    laid_out = list(leaves(layout["layout"]))
    assert len(laid_out) == len(set(laid_out)), "a panel appears twice in the layout tree"
    assert set(laid_out) == set(layout["configById"])
    for panel_id, config in layout["configById"].items():
        kind, _, suffix = panel_id.partition("!")
        assert kind in PANEL_TYPES and suffix, panel_id
        titles = {config.get(key) for key in TITLE_KEYS}
        assert len(titles) == 1 and isinstance(titles.pop(), str), f"{panel_id}: one title in both keys"


def test_panels_show_what_the_viewer_page_says(layout: dict[str, Any]) -> None:
    video = panel_on(layout, image_topic("left"))
    assert video["imageMode"]["calibrationTopic"] == calibration_topic("left")
    panel_on(layout, flow_preview_topic("left"))
    raw = panel_on(layout, flow_topic("left"))["imageMode"]
    assert raw["colorMode"] == "gradient" and len(raw["gradient"]) == 2

    velocities = {f"/kinematics.{arm}.{axis}" for arm in ("psml", "psmr") for axis in ("vx", "vy", "vz")}
    grippers = {"/kinematics.psml.gripper", "/kinematics.psmr.gripper"}
    plotted = [{path["value"] for path in config["paths"]} for config in panels(layout, "Plot").values()]
    assert sorted(plotted, key=len) == [grippers, velocities]
    for config in panels(layout, "Plot").values():
        for path in config["paths"]:
            assert path["enabled"] is True and path["timestampMethod"] == "receiveTime", path

    (scene,) = panels(layout, "3D").values()
    assert scene["followTf"] == "world"
    assert scene["scene"]["transforms"]["enablePreloading"] is True
    camera = scene["topics"][image_topic("left")]
    assert camera["visible"] is True and camera["cameraInfoTopic"] == calibration_topic("left")
    frames = {key.removeprefix("frame:") for key, value in scene["transforms"].items() if value["visible"]}
    assert {"psml_tip", "psmr_tip", "mtml_tip", "mtmr_tip", "camera_left"} <= frames

    states = message_paths(layout, "StateTransitions")
    assert states == [f"{TOPIC_GESTURE}.gesture", f"{TOPIC_PREDICTED}.gesture"]


@pytest.mark.parametrize("video", ["h264", "jpeg"])
def test_every_topic_is_a_channel(layout: dict[str, Any], trial_files: dict[str, Path], video: str) -> None:
    """Every topic the layout names is in a store file, except the predictions, which are in files of
    their own (opened beside the trial file)."""
    topics = schemas(trial_files[video])
    missing = {topic_of(reference) for reference in topic_references(layout)} - set(topics)
    assert missing == {TOPIC_PREDICTED}
    for config in panels(layout, "Image").values():
        assert topics[config["imageMode"]["imageTopic"]].full_name in IMAGE_SCHEMAS
        if "calibrationTopic" in config["imageMode"]:
            assert topics[config["imageMode"]["calibrationTopic"]].full_name == CALIBRATION_SCHEMA
    for config in panels(layout, "3D").values():
        for topic, settings in config["topics"].items():
            if "cameraInfoTopic" in settings:
                assert topics[topic].full_name in IMAGE_SCHEMAS
                assert topics[settings["cameraInfoTopic"]].full_name == CALIBRATION_SCHEMA


def test_message_paths_name_fields_of_the_schemas(
    layout: dict[str, Any], trial_files: dict[str, Path]
) -> None:
    """Plot series end at numbers, State Transitions series at primitive values. The predictions carry
    the annotations' message (``surgeme.Gesture``), so their path is checked against /gesture's schema."""
    topics = schemas(trial_files["h264"])
    topics.setdefault(TOPIC_PREDICTED, topics[TOPIC_GESTURE])
    references = {r for r in topic_references(layout) if "." in r}
    plotted = set(message_paths(layout, "Plot"))
    states = set(message_paths(layout, "StateTransitions"))
    assert references == plotted | states, "a message path outside the Plot and State Transitions panels"
    for reference in plotted:
        assert resolve(topics[topic_of(reference)], reference).type in NUMERIC, reference
    for reference in states:
        assert resolve(topics[topic_of(reference)], reference).type in STATES, reference


def test_every_frame_is_on_tf(layout: dict[str, Any], trial_files: dict[str, Path]) -> None:
    """The display frame, the frames given settings and the grid's frame are all published on /tf, and so
    is the frame of the camera's images and calibration, in which the 3D panel draws the image."""
    path = trial_files["h264"]
    published = tf_frames(path)
    named = set()
    for config in panels(layout, "3D").values():
        named.add(config["followTf"])
        for key in config["transforms"]:
            assert key.startswith("frame:"), key
            named.add(key.removeprefix("frame:"))
        named.update(layer["frameId"] for layer in config["layers"].values() if "frameId" in layer)
    assert named <= published, f"not on /tf: {sorted(named - published)}"
    for topic in (image_topic("left"), calibration_topic("left")):
        assert decoded(path, topic, limit=1)[0].frame_id in published, topic


def test_calibration_fits_the_images_it_is_paired_with(
    layout: dict[str, Any], trial_files: dict[str, Path]
) -> None:
    """A calibration of another image size would misplace the image; the flow images (other sizes) go
    without one, so Foxglove makes a pinhole model from their own size."""
    for video, path in trial_files.items():
        (calibration,) = decoded(path, calibration_topic("left"), limit=1)
        size = (calibration.width, calibration.height)
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
        metadata = {channel.topic: channel.metadata for channel in summary.channels.values()}
        for config in panels(layout, "Image").values():
            mode = config["imageMode"]
            if "calibrationTopic" in mode:
                shown = metadata[mode["imageTopic"]]
                assert (int(shown["width"]), int(shown["height"])) == size, (video, mode)
            else:
                assert mode["imageTopic"] in (flow_topic("left"), flow_preview_topic("left")), mode


def test_raw_flow_range_shows_the_flow(layout: dict[str, Any], trial_files: dict[str, Path]) -> None:
    """The 16-bit flow is near 32768 (zero motion) everywhere; under a default grey range (0..10000 or
    0..65535) it is one flat shade. The layout's range must hold the bulk of the values (1st..99th
    percentile), keep zero motion mid-grey, and be narrow enough that the values span some grey levels."""
    mode = panel_on(layout, flow_topic("left"))["imageMode"]
    low, high = mode["minValue"], mode["maxValue"]
    assert isinstance(low, int) and isinstance(high, int)
    assert (low, high) not in DEFAULT_RANGES
    assert low < FLOW_OFFSET < high and FLOW_OFFSET - low == high - FLOW_OFFSET

    path = trial_files["h264"]
    (message,) = decoded(path, flow_topic("left"), limit=1)
    assert message.encoding == "16UC1"
    samples = np.stack([flow for frame, flow in iter_quantised_flow(path) if frame % 30 == 15])
    first, last = np.percentile(samples, [1, 99])
    assert low < first <= last < high, (first, last)
    assert (last - first) / (high - low) * 255 >= 8, "the flow would span fewer than 8 grey levels"
