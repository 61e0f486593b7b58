"""``surgeme inspect STORE --layout OUT.json``: the packaged Foxglove layout, adapted to a store's topics.

Foxglove shows an empty panel, not an error, for a topic a file lacks, so the written layout may name
only the topics of the store (and of the predictions file it was given); a store with both cameras gets
the right camera's panels beside the left's. ``tests/test_foxglove_layout.py`` checks the packaged
layout itself against store files.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from surgeme.cli import main
from surgeme.segmentation.recording import PredictionWriter
from surgeme.store import inspect
from surgeme.store.format import TOPIC_PREDICTED, calibration_topic, flow_topic, image_topic
from tests.conftest import no_temporaries
from tests.test_foxglove_layout import names


def topics_named(layout: dict[str, Any]) -> set[str]:
    """The topics of every topic and message path (``/topic.field``) the panels name."""
    return {name.split(".", 1)[0] for name in names(layout["configById"]) if name.startswith("/")}


def leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return leaves(node["first"]) + leaves(node["second"])


def store_topics(store: Path) -> set[str]:
    """The topics of every file of a store, read from the files themselves."""
    return set().union(*(inspect.topics_of(path) for path in store.glob("*/*.mcap")))


def write(source: Path, out: Path, *extra: str) -> dict[str, Any]:
    assert main(["inspect", str(source), "--layout", str(out), *extra]) == 0
    assert no_temporaries(out.parent)
    return json.loads(out.read_text())


def check_consistent(layout: dict[str, Any]) -> None:
    """The parts a layout file has, each panel laid out once, and no series-less panel."""
    assert set(layout) == {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    laid_out = leaves(layout["layout"])
    assert sorted(laid_out) == sorted(layout["configById"])
    assert all(config.get("paths", [None]) for config in layout["configById"].values())


def image_topics(layout: dict[str, Any]) -> set[str]:
    return {
        config["imageMode"]["imageTopic"]
        for panel, config in layout["configById"].items()
        if panel.startswith("Image!")
    }


def test_the_layout_is_package_data() -> None:
    packaged = resources.files("surgeme").joinpath(inspect.LAYOUT)
    assert packaged.is_file()
    assert json.loads(packaged.read_text(encoding="utf-8")) == inspect.packaged_layout()


def test_a_one_camera_store_gets_the_left_camera_only(tiny_store: Path, tmp_path: Path) -> None:
    layout = write(tiny_store, tmp_path / "layout.json")
    check_consistent(layout)
    named = topics_named(layout)
    assert named <= store_topics(tiny_store), named - store_topics(tiny_store)
    assert TOPIC_PREDICTED not in named  # no predictions file given
    assert image_topics(layout) == {image_topic("left"), flow_topic("left"), "/camera/left/flow_preview"}
    right = ("/camera/right/", "camera_right", "right camera")
    assert not [name for name in names(layout) if any(word in name for word in right)]


@pytest.mark.parametrize("what", ["store", "file"])
def test_a_stereo_store_gets_both_cameras_side_by_side(stereo_store: Path, tmp_path: Path, what: str) -> None:
    source = stereo_store if what == "store" else next(stereo_store.glob("*/*.mcap"))
    layout = write(source, tmp_path / "layout.json")
    check_consistent(layout)
    named = topics_named(layout)
    assert named <= store_topics(stereo_store), named - store_topics(stereo_store)
    shown = image_topics(layout)
    for camera in ("left", "right"):
        assert {image_topic(camera), flow_topic(camera), f"/camera/{camera}/flow_preview"} <= shown
    (scene,) = [config for panel, config in layout["configById"].items() if panel.startswith("3D!")]
    for camera in ("left", "right"):
        assert scene["topics"][image_topic(camera)]["cameraInfoTopic"] == calibration_topic(camera)
        assert scene["transforms"][f"frame:camera_{camera}"]["visible"] is True
    right = layout["configById"]["Image!video-right"]
    assert right["imageMode"]["calibrationTopic"] == calibration_topic("right")
    assert "right camera" in right["foxglovePanelTitle"]


def test_predictions_add_their_series_and_only_theirs(tiny_store: Path, tmp_path: Path) -> None:
    predictions = tmp_path / "Suturing_B001.predicted.mcap"
    with PredictionWriter(predictions, 30.0, ["G1", "G2"], {"trial": "Suturing_B001"}) as out:
        out.gesture(0, "G1", (0, 1))
        out.gesture(1, "G1", (0, 1), variant="causal")
    layout = write(tiny_store, tmp_path / "layout.json", "--predictions", str(predictions))
    check_consistent(layout)
    series = [
        path["value"]
        for panel, config in layout["configById"].items()
        if panel.startswith("StateTransitions!")
        for path in config["paths"]
    ]
    assert series == ["/gesture.gesture", f"{TOPIC_PREDICTED}.gesture", f"{TOPIC_PREDICTED}/causal.gesture"]
    assert topics_named(layout) <= store_topics(tiny_store) | inspect.topics_of(predictions)


def test_mistakes_are_one_line_errors(
    tiny_store: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    trial = next(tiny_store.glob("*/*.mcap"))
    assert main(["inspect", str(tiny_store), "--predictions", str(trial)]) == 2
    assert "--predictions goes with --layout" in capsys.readouterr().err
    out = tmp_path / "layout.json"
    assert main(["inspect", str(tiny_store), "--layout", str(out), "--predictions", str(trial)]) == 2
    assert "not a predictions file" in capsys.readouterr().err
    assert main(["inspect", str(tiny_store), "--layout", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert not out.exists() and no_temporaries(tmp_path)
