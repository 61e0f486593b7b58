"""What a person sees while a command runs: log messages and progress, on stderr.

Every module logs through ``logging.getLogger(__name__)`` (under the ``surgeme`` logger); the command
line calls ``configure`` once. Progress goes through ``progress``: a tqdm bar when stderr is a terminal;
in a batch log (stderr redirected to a file, a cluster job) a plain line every ``LOG_EVERY_S`` seconds
with the time of day, the count, the rate and the time left, because a carriage-return bar is unreadable
there; nothing when quiet. A step whose count does not move still gets its line every ``LOG_EVERY_S``
seconds (a heartbeat thread per open progress, stopped when it closes), so that a log that stops growing
means a stopped job. Log lines written while a bar is shown go above it (tqdm's logging redirect).
"""

from __future__ import annotations

import itertools
import logging
import sys
import threading
import time
import weakref
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import TracebackType

LOGGER = "surgeme"
LOG_EVERY_S = 10.0
"""Seconds between progress lines in a batch log."""
HEARTBEAT = "surgeme-progress"
"""The name of the threads that write a batch log's progress lines."""

QUIET, NORMAL, VERBOSE = -1, 0, 1
_state = {"verbosity": NORMAL, "progress": True, "command": ""}
_open: weakref.WeakSet[Progress] = weakref.WeakSet()
"""The progress counters not yet closed (``close_progress`` closes them)."""


class _Formatter(logging.Formatter):
    """``surgeme COMMAND: warning: ...``; information lines without the level."""

    def __init__(self, command: str) -> None:
        super().__init__()
        self.prefix = f"surgeme {command}: " if command else "surgeme: "

    def format(self, record: logging.LogRecord) -> str:
        message = record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"{self.prefix}{record.levelname.lower()}: {message}"
        return f"{self.prefix}{message}"


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of each message (it may be replaced later)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def configure(command: str = "", verbosity: int = NORMAL, progress: bool = True) -> None:
    """Send the ``surgeme`` logger's messages to stderr: warnings only when quiet, debug when verbose;
    ``progress=False`` shows no progress, whatever the verbosity."""
    _state["verbosity"], _state["progress"], _state["command"] = verbosity, progress, command
    logger = logging.getLogger(LOGGER)
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
    handler = _StderrHandler()
    handler.setFormatter(_Formatter(command))
    logger.addHandler(handler)
    logger.setLevel({QUIET: logging.WARNING, NORMAL: logging.INFO, VERBOSE: logging.DEBUG}[verbosity])
    logger.propagate = False


def quiet() -> bool:
    return _state["verbosity"] <= QUIET


def _interactive() -> bool:
    return sys.stderr.isatty()


class Progress:
    """A counter shown as a tqdm bar on a terminal, as a line every ``LOG_EVERY_S`` s otherwise."""

    def __init__(
        self,
        total: int | None,
        desc: str,
        unit: str = "it",
        *,
        enabled: bool = True,
        weights: Sequence[float] | None = None,
    ) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.count = 0
        # The work done after each item, when items cost unequal time: the time left is then the work
        # left at the rate of work so far, not the items left at the rate of items.
        self._work = None if weights is None else [0.0, *itertools.accumulate(map(float, weights))]
        self.postfix = ""
        self._started = self._last = time.monotonic()
        self._bar = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._heartbeat: threading.Thread | None = None
        self._enabled = enabled and not quiet() and bool(_state["progress"])
        if self._enabled and _interactive():
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr)
        elif self._enabled:
            stop = self._stop
            self._heartbeat = threading.Thread(
                target=_heartbeat,
                args=(weakref.ref(self, lambda _: stop.set()), stop),
                name=HEARTBEAT,
                daemon=True,
            )
            self._heartbeat.start()
            _open.add(self)

    def update(self, n: int = 1) -> None:
        self.count += n
        if self._bar is not None:
            self._bar.update(n)
        elif self._enabled:
            self._log_if_due()

    def _log_if_due(self) -> None:
        """The line, when ``LOG_EVERY_S`` have passed since the last (from ``update`` or the heartbeat)."""
        with self._lock:
            now = time.monotonic()
            if now - self._last < LOG_EVERY_S or self._stop.is_set():
                return
            self._last = now
        logging.getLogger(LOGGER).info(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {self.line()}")

    def _due_in(self) -> float:
        """Seconds until the next line is due."""
        return max(self._last + LOG_EVERY_S - time.monotonic(), 0.01)

    def set_postfix(self, text: str) -> None:
        self.postfix = text
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def line(self) -> str:
        """``desc: 120/400 fields (35.2 fields/s, 8 s left)``; without ``desc`` where it is the command's
        name, which the log line's prefix already gives (``surgeme synth: 3/10 trials ...``)."""
        elapsed = max(time.monotonic() - self._started, 1e-9)
        rate = self.count / elapsed
        done = self._done()
        left = ""
        if self._work is not None and 0 < self.count < len(self._work):
            done_work = self._work[self.count]
            if done_work > 0:
                left = f", {duration((self._work[-1] - done_work) * elapsed / done_work)} left"
        elif self.total is not None and rate > 0:
            left = f", {duration((self.total - self.count) / rate)} left"
        extra = f", {self.postfix}" if self.postfix else ""
        desc = "" if self.desc == _state["command"] else f"{self.desc}: "
        return f"{desc}{done} {self.unit} ({rate:.3g} {self.unit}/s{left}{extra})"

    def _done(self) -> str:
        return f"{self.count}/{self.total}" if self.total is not None else f"{self.count}"

    def close(self) -> None:
        """Remove the bar, or stop the heartbeat (waiting for its thread to end); in a batch log, a last
        line with the count and the time taken when the step lasted long enough to have had a line."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self._enabled and not self._stop.is_set():
            elapsed = time.monotonic() - self._started
            if elapsed >= LOG_EVERY_S:
                desc = "" if self.desc == _state["command"] else f"{self.desc}: "
                logging.getLogger(LOGGER).info(
                    f"{time.strftime('%Y-%m-%d %H:%M:%S')} {desc}{self._done()} {self.unit} done in "
                    f"{duration(elapsed)}"
                )
        self._stop.set()
        if self._heartbeat is not None and self._heartbeat is not threading.current_thread():
            self._heartbeat.join()
        _open.discard(self)

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _heartbeat(shown: weakref.ref[Progress], stop: threading.Event) -> None:
    """A progress line whenever one is due, until ``stop`` is set (``close``, or the counter is gone)."""
    while True:
        counter = shown()
        if counter is None:
            return
        wait = counter._due_in()
        del counter  # hold no reference while waiting: a counter dropped unclosed is then collected
        if stop.wait(wait):
            return
        counter = shown()
        if counter is not None:
            counter._log_if_due()
        del counter


def close_progress() -> None:
    """Close every progress counter still open (what a command left open when it failed), so that no
    heartbeat outlives it."""
    for shown in list(_open):
        shown.close()


def progress(
    total: int | None,
    desc: str,
    unit: str = "it",
    *,
    enabled: bool = True,
    weights: Sequence[float] | None = None,
) -> Progress:
    """A new ``Progress``; ``enabled=False`` (a library caller's ``progress=False``) shows nothing;
    ``weights``: each item's relative cost, in the order the items finish (the time left follows them)."""
    return Progress(total, desc, unit, enabled=enabled, weights=weights)


def track(items, desc: str, unit: str = "it", *, enabled: bool = True) -> Iterator:
    """Iterate ``items`` (a sized iterable) while showing progress."""
    with progress(len(items), desc, unit, enabled=enabled) as shown:
        for item in items:
            yield item
            shown.update()


@contextmanager
def redirected() -> Iterator[None]:
    """Log lines written while a tqdm bar is on the terminal go above the bar."""
    if not _interactive():
        yield
        return
    from tqdm.contrib.logging import logging_redirect_tqdm

    with logging_redirect_tqdm(loggers=[logging.getLogger(LOGGER)]):
        yield


def duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 120:
        return f"{seconds} s"
    if seconds < 7200:
        return f"{seconds // 60} min"
    return f"{seconds // 3600} h {seconds % 3600 // 60} min"
