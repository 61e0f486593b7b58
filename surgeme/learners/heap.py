"""Keep freed memory in the process while a learner runs, instead of handing it back to the kernel.

A training step allocates and frees the same large tensors every time (a batch of 320x240 flow is 250 MB
in bf16, the first convolution's output and its gradient over 100 MB each). glibc's malloc serves every
block over its mmap threshold with a fresh ``mmap`` and returns it with ``munmap`` when freed, so each
step touches that memory anew and the kernel zero-fills it page by page: on a 2-core Xeon the page
faults took a fifth of a 320x240 step (docs/benchmarks.md). Inside ``retained_heap()`` malloc takes
every block from its heap and keeps what is freed there for the next step. The price is memory: what
the process holds grows to its peak plus the heap's fragmentation and stays there until the block ends,
when the defaults come back and the free memory is returned (a 320x240 step at batch 32 settled at
2.9 GB resident against about 1.8 GB, 160x120 at 1.14 GB against about 1.0 GB).
Outside glibc (macOS, musl) this does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
from collections.abc import Iterator

# mallopt parameters (malloc.h) and glibc's defaults for them.
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4
_DEFAULT_TRIM_THRESHOLD, _DEFAULT_MMAP_MAX = 128 * 1024, 65536
_NEVER_TRIM = -1  # mallopt(3): "setting M_TRIM_THRESHOLD to -1 disables trimming completely"


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    """The C library already loaded into the process, if it is glibc (found without a subprocess, which
    ``ctypes.util.find_library`` would start on every call)."""
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018  (only glibc has it; AttributeError elsewhere)
    except (OSError, AttributeError):
        return None
    return libc


@contextlib.contextmanager
def retained_heap() -> Iterator[None]:
    """Serve and keep large blocks in malloc's heap for the duration of the block (glibc only)."""
    libc = _glibc()
    if libc is None:
        yield
        return
    libc.mallopt(_M_MMAP_MAX, 0)
    libc.mallopt(_M_TRIM_THRESHOLD, _NEVER_TRIM)
    try:
        yield
    finally:
        libc.mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
        libc.mallopt(_M_TRIM_THRESHOLD, _DEFAULT_TRIM_THRESHOLD)
        libc.malloc_trim(0)
