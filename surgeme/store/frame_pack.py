"""A frame pack: arrays of one shape and dtype, each compressed on its own, read back one by one.

The decoded cache keeps every flow field (and grayscale frame, when asked for) in one of these per trial
and camera. The store's MCAP chunks hold about 2 MiB of fields each, so reading one field from the
store means decompressing (and checking the CRC of) a whole chunk; here each field is its own zstd
frame, so a window's 25 fields cost 25 small decompressions and the file is as small as the store's
flow (zstd level 1 compresses the quantised flow about as well as the store's level 3).

Layout: the frames one after another, then the byte offset of each frame and of the end (uint64,
little-endian), then a JSON header (version, count, shape, dtype), its length (uint32) and the magic
``SGMPACK1``. A reader maps the file and decompresses straight from the mapping; decompression releases
the GIL, so a prefetch thread runs beside the learner. The file is written under a temporary name and
renamed into place when complete (``surgeme.files.atomic_path``): a file under its final name is whole.
"""

from __future__ import annotations

import json
import mmap
import struct
import threading
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import zstandard

from surgeme.errors import SurgemeError
from surgeme.files import atomic_path

PACK_VERSION = 1
MAGIC = b"SGMPACK1"
LEVEL = 1
"""zstd level 1: within 3 % of level 3's size on quantised flow, compressing 15 % faster."""
_TAIL = struct.Struct("<I8s")
_LOCAL = threading.local()
"""Each thread's own decompressor (``_decompressor``)."""


def write_pack(path: Path | str, arrays: Iterable[np.ndarray], shape: tuple[int, ...], dtype) -> int:
    """Write ``arrays`` (each of ``shape`` and ``dtype``) as the pack ``path``; the number written."""
    compressor = zstandard.ZstdCompressor(level=LEVEL, write_checksum=True)
    dtype = np.dtype(dtype)
    offsets = [0]
    with atomic_path(path) as temporary, open(temporary, "wb") as stream:
        for array in arrays:
            if array.shape != tuple(shape) or array.dtype != dtype:
                raise ValueError(f"{path}: an array of {array.shape} {array.dtype}, not {shape} {dtype}")
            frame = compressor.compress(np.ascontiguousarray(array).data)
            stream.write(frame)
            offsets.append(offsets[-1] + len(frame))
        header = json.dumps(
            {"version": PACK_VERSION, "count": len(offsets) - 1, "shape": list(shape), "dtype": dtype.str}
        ).encode()
        stream.write(np.asarray(offsets, dtype="<u8").tobytes())
        stream.write(header)
        stream.write(_TAIL.pack(len(header), MAGIC))
    return len(offsets) - 1


class FramePack:
    """A pack opened for reading: ``read(i)`` is array ``i``; ``len(pack)`` the number of arrays."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        with open(self.path, "rb") as stream:
            try:
                self._map = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError:  # an empty file cannot be mapped
                raise SurgemeError(f"{self.path}: not a frame pack (empty)") from None
        try:
            header_size, magic = _TAIL.unpack_from(self._map, len(self._map) - _TAIL.size)
            end = len(self._map) - _TAIL.size
            header = json.loads(self._map[end - header_size : end])
            self.count = int(header["count"])
            self.shape = tuple(int(n) for n in header["shape"])
            self.dtype = np.dtype(header["dtype"])
            version = header["version"]
            start = end - header_size - 8 * (self.count + 1)
            self._offsets = np.frombuffer(self._map, dtype="<u8", count=self.count + 1, offset=start)
        except (struct.error, ValueError, KeyError, TypeError) as error:
            raise SurgemeError(f"{self.path}: not a frame pack ({error})") from None
        if magic != MAGIC or version != PACK_VERSION or int(self._offsets[-1]) != start:
            raise SurgemeError(f"{self.path}: not a frame pack of version {PACK_VERSION}")
        self._size = int(np.prod(self.shape)) * self.dtype.itemsize

    def __len__(self) -> int:
        return self.count

    def __getstate__(self) -> dict:
        """A pack travels (to a DataLoader worker process, say) as its path and is mapped again there."""
        return {"path": self.path}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"])

    def read(self, index: int) -> np.ndarray:
        """Array ``index``, decompressed (read-only: a view of the decompressed bytes)."""
        begin, end = int(self._offsets[index]), int(self._offsets[index + 1])
        try:
            data = _decompressor().decompress(self._map[begin:end], max_output_size=self._size)
        except zstandard.ZstdError as error:
            raise SurgemeError(f"{self.path}: frame {index} is damaged ({error})") from None
        if len(data) != self._size:
            raise SurgemeError(f"{self.path}: frame {index} holds {len(data)} bytes, not {self._size}")
        return np.frombuffer(data, dtype=self.dtype).reshape(self.shape)

    def close(self) -> None:
        self._map.close()


def _decompressor() -> zstandard.ZstdDecompressor:
    """One decompressor per thread: a decompressor must not be used by two threads at once."""
    if not hasattr(_LOCAL, "decompressor"):
        _LOCAL.decompressor = zstandard.ZstdDecompressor()
    return _LOCAL.decompressor
