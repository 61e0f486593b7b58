"""Read one trial's MCAP file: its ``trial`` metadata, kinematics, flow and video frames.

The ``trial`` Metadata record is a flat string map (MCAP metadata values are strings): text fields are
stored as they are, every other field as JSON (``TrialInfo`` in ``surgeme.store.format``). Reads of the
data that feeds a learner (kinematics, flow) check every chunk's CRC, so a damaged file is an error
naming it, never silently wrong numbers. Video frames are read through ``iter_images`` whatever their
encoding (H.264 or JPEG). Every read raises ``SurgemeError`` in one line on a damaged or foreign file,
whatever the MCAP, zstd, protobuf or video decoder raised.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from surgeme.errors import SurgemeError
from surgeme.store.format import (
    FLOW_OFFSET,
    FLOW_SCALE,
    TOPIC_KINEMATICS,
    TRIAL_METADATA,
    TrialInfo,
    flow_topic,
    frame_time_ns,
    image_topic,
    kinematics_row,
)
from surgeme.store.quantise import dequantise_flow

REINGEST = "run surgeme ingest again to rewrite it"


def damaged(path: Path | str, what: str, error: BaseException) -> SurgemeError:
    """The one-line error for a store file that cannot be read as it should."""
    reason = " ".join(str(error).split()) or type(error).__name__
    return SurgemeError(f"{path}: damaged or unreadable {what} ({reason}); {REINGEST}")


@contextmanager
def _reading(path: Path | str, what: str) -> Iterator[None]:
    """Whatever reading ``what`` raises on the file's bytes, as ``damaged``; an OSError naming a file (one
    that cannot be opened) is the disk's, not the bytes', and passes as it is."""
    try:
        yield
    except SurgemeError:
        raise
    except OSError as error:
        if error.filename is not None:
            raise
        raise damaged(path, what, error) from None
    except Exception as error:  # whatever a decoder raises on damaged bytes (McapError, ZstdError, ...)
        raise damaged(path, what, error) from None


def read_trial_info(path: Path | str) -> TrialInfo:
    """The ``trial`` metadata of a store file (SurgemeError on a file without a readable one)."""
    return read_trial_summary(path)[0]


def read_trial_summary(path: Path | str) -> tuple[TrialInfo, dict[str, str]]:
    """(the ``trial`` metadata, topic -> schema name) of a store file."""
    with _reading(path, f"{TRIAL_METADATA!r} metadata"), open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        topics = {}
        if summary is not None:
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                topics[channel.topic] = schema.name if schema else ""
        for record in reader.iter_metadata():
            if record.name == TRIAL_METADATA:
                return TrialInfo.from_metadata(record.metadata), topics
    raise SurgemeError(f"{path}: no {TRIAL_METADATA!r} metadata record")


def topic_bytes(path: Path | str, topic: str) -> int:
    """The compressed bytes of ``topic``'s chunks in a store file (each chunk holds one channel), from
    the file's summary alone."""
    with _reading(path, "summary"), open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
        if summary is None:
            raise ValueError("no summary section")
        ids = {i for i, channel in summary.channels.items() if channel.topic == topic}
        return sum(c.compressed_size for c in summary.chunk_indexes if ids & set(c.message_index_offsets))


def read_kinematics(path: Path | str) -> np.ndarray:
    """The (n_frames, 76) float64 kinematics of a trial, exactly as in its text file (CRCs checked)."""
    with _reading(path, TOPIC_KINEMATICS), open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        rows = [kinematics_row(m) for _, _, _, m in reader.iter_decoded_messages(topics=[TOPIC_KINEMATICS])]
        if not rows:
            raise ValueError(f"no {TOPIC_KINEMATICS} messages")
    return np.stack(rows)


def iter_quantised_flow(
    path: Path | str, camera: str = "left", start: int = 0, stop: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, flow from frame to frame+1 as stored: (2, H, W) uint16) for frames start..stop-1.

    Only the flow channel's chunks are read (chunks hold one channel each). A channel quantised other
    than with the schemas' scale and offset is an error: every reader relies on those.
    """
    topic = flow_topic(camera)
    with _reading(path, topic), open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        channel = next((c for c in summary.channels.values() if c.topic == topic), None) if summary else None
        if channel is None:
            raise ValueError(f"no {topic} channel")
        scale, offset = float(channel.metadata["scale"]), float(channel.metadata["offset"])
        if (scale, offset) != (FLOW_SCALE, FLOW_OFFSET):
            raise ValueError(f"quantised with scale {scale}, offset {offset}")
        fps = float(channel.metadata["fps"])
        ending_before = None if stop is None else frame_time_ns(stop, fps)
        for _, _, message, image in reader.iter_decoded_messages(
            topics=[topic], starting_at=frame_time_ns(start, fps), ending_before=ending_before
        ):
            frame = round(message.log_time * fps / 1e9)
            yield frame, np.frombuffer(image.data, dtype="<u2").reshape(2, image.height // 2, image.width)


def iter_flow(
    path: Path | str, camera: str = "left", start: int = 0, stop: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, flow from frame to frame+1 as (2, H, W) float32 pixels) for frames start..stop-1."""
    for frame, quantised in iter_quantised_flow(path, camera, start, stop):
        yield frame, dequantise_flow(quantised)


def read_flow(path: Path | str, frame: int, camera: str = "left") -> np.ndarray:
    """The flow from ``frame`` to ``frame + 1`` as (2, H, W) float32 pixels."""
    for found, flow in iter_flow(path, camera, frame, frame + 1):
        if found == frame:
            return flow
    raise SurgemeError(f"{path}: no flow for frame {frame} on camera {camera!r}")


def iter_images(path: Path | str, camera: str = "left") -> Iterator[tuple[int, np.ndarray]]:
    """(frame, BGR image) of a camera's stored video, in frame order, whatever its encoding.

    JPEG frames decode one by one; H.264 runs through one decoder from the first frame (a keyframe), as
    a viewer plays it. PyAV decodes H.264; it is a dependency of surgeme for the writer anyway.
    """
    import cv2

    topic = image_topic(camera)
    decoder = None
    with _reading(path, topic), open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        channel = next((c for c in summary.channels.values() if c.topic == topic), None) if summary else None
        if channel is None:
            raise ValueError(f"no {topic} channel")
        fps = _fps(summary)
        for _, _, message, image in reader.iter_decoded_messages(topics=[topic]):
            frame = round(message.log_time * fps / 1e9)
            if image.format == "jpeg":
                decoded = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
                if decoded is None:
                    raise ValueError(f"frame {frame} is not a JPEG image")
                yield frame, decoded
                continue
            if image.format != "h264":
                raise ValueError(f"frames of format {image.format!r}")
            if decoder is None:
                import av

                decoder = av.CodecContext.create("h264", "r")
                decoder.thread_count = 1
            for decoded in decoder.decode(av.Packet(image.data)):
                yield frame, decoded.to_ndarray(format="bgr24")


def _fps(summary) -> float:
    """The frame rate the flow channel records (every store file has one)."""
    for channel in summary.channels.values():
        if "fps" in channel.metadata:
            return float(channel.metadata["fps"])
    raise ValueError("no channel records the frame rate")
