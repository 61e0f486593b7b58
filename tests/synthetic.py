"""Small synthetic JIGSAWS trees and stores for the tests, built through the library entry points."""

from __future__ import annotations

from pathlib import Path

from surgeme.ingest.pipeline import IngestReport, ingest_tree
from surgeme.ingest.settings import IngestSettings
from surgeme.synth import SynthReport, SynthSettings, generate


def make_tree(out: Path | str, *, progress: bool = False, **settings) -> SynthReport:
    """``generate`` with ``SynthSettings(**settings)``; lists become tuples."""
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()}
    return generate(out, SynthSettings(**values), progress=progress)


def ingest(root: Path | str, store: Path | str, *, progress: bool = False, **settings) -> IngestReport:
    """``ingest_tree`` with ``IngestSettings(**settings)`` (default 160x120, one worker)."""
    options = {k: settings.pop(k) for k in ("prune", "verify", "wait") if k in settings}
    values = {"size": (160, 120), "workers": 1} | settings
    return ingest_tree(root, store, IngestSettings(**values), progress=progress, **options)
