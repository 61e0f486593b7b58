"""An MCAP writer whose chunks each hold one channel, written atomically under a temporary name.

``mcap.writer.Writer`` puts every message into the chunk in progress, so interleaved topics share
chunks and reading kinematics alone would decompress the video too. Here each channel's serialized
messages are buffered separately and written as a run followed by ``Writer.flush()``, which closes the
chunk: every chunk holds exactly one channel (the chunk index says which), and a kinematics-only read
seeks past the image and flow chunks. Chunks are zstd-compressed at the mcap writer's level (3).

The file is written under a hidden temporary name unique to this writer (``surgeme.files``), fsynced and
renamed only after ``finish()``, so a file under its final name is always complete and a file already
there is replaced only by a complete new one; on any error (a full disk included) the temporary file is
removed.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TypeVar

from google.protobuf.message import Message
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

import surgeme
from surgeme.files import fsync_dir, temporary_path

CHUNK_BYTES = 2 * 1024 * 1024
"""Uncompressed bytes buffered per channel before its chunk is written."""

M = TypeVar("M", bound=Message)


def stamp(message: M, log_time_ns: int) -> M:
    """``message`` with its ``timestamp`` field set to its log time."""
    message.timestamp.FromNanoseconds(log_time_ns)
    return message


@dataclass
class _Channel:
    id: int
    pending: list[tuple[int, bytes]] = field(default_factory=list)
    pending_bytes: int = 0
    sequence: int = 0


class GroupedMcapWriter:
    """Write protobuf messages to ``path`` with one channel per chunk; use as a context manager."""

    def __init__(self, path: Path | str, chunk_bytes: int = CHUNK_BYTES) -> None:
        self.path = Path(path)
        self.tmp_path = temporary_path(self.path)
        self.chunk_bytes = chunk_bytes
        self._file = open(self.tmp_path, "wb")  # noqa: SIM115 (closed in finish/abort)
        # The writer's own size-based chunking must never split a run: give it a limit it cannot reach.
        self._writer = Writer(
            self._file,
            chunk_size=1 << 62,
            compression=CompressionType.ZSTD,
            enable_data_crcs=True,
        )
        self._writer.start(profile="", library=f"surgeme {surgeme.__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, _Channel] = {}

    def add_channel(
        self, topic: str, message_class: type[Message], metadata: dict[str, str] | None = None
    ) -> int:
        """Register ``topic`` with the protobuf schema of ``message_class``; returns the channel id."""
        name = message_class.DESCRIPTOR.full_name
        if name not in self._schemas:
            data = build_file_descriptor_set(message_class).SerializeToString()
            self._schemas[name] = self._writer.register_schema(name=name, encoding="protobuf", data=data)
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding="protobuf", schema_id=self._schemas[name], metadata=metadata or {}
        )
        self._channels[channel_id] = _Channel(channel_id)
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, message: Message) -> None:
        """Queue one message at ``log_time_ns`` (also used as publish time)."""
        data = message.SerializeToString()
        channel = self._channels[channel_id]
        channel.pending.append((log_time_ns, data))
        channel.pending_bytes += len(data)
        if channel.pending_bytes >= self.chunk_bytes:
            self._flush_channel(channel)

    def _flush_channel(self, channel: _Channel) -> None:
        if not channel.pending:
            return
        for log_time, data in channel.pending:
            self._writer.add_message(
                channel.id, log_time=log_time, data=data, publish_time=log_time, sequence=channel.sequence
            )
            channel.sequence += 1
        self._writer.flush()
        channel.pending.clear()
        channel.pending_bytes = 0

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int = 0) -> None:
        self._writer.add_attachment(
            create_time=0, log_time=log_time_ns, name=name, media_type=media_type, data=data
        )

    def finish(self) -> None:
        """Write the remaining chunks and the summary, fsync, and move the file to its final name."""
        for channel in self._channels.values():
            self._flush_channel(channel)
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        os.replace(self.tmp_path, self.path)
        fsync_dir(self.path.parent)

    def abort(self) -> None:
        """Close and delete the temporary file; nothing appears under the final name."""
        with contextlib.suppress(OSError):  # closing flushes, which fails on a full disk: delete it anyway
            self._file.close()
        self.tmp_path.unlink(missing_ok=True)

    def __enter__(self) -> GroupedMcapWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        if kind is not None:
            self.abort()
            return
        try:
            self.finish()
        except BaseException:
            self.abort()
            raise
