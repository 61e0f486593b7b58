"""The embeddings table: one row per window, written beside the store by ``surgeme embed``.

Columns (``EMBEDDING_COLUMNS``): task, trial, surgeon, skill, gesture, start_frame, encoder_tasks, checkpoint,
embedding (a fixed-size list of float32), plus the folds ``fold_louo`` and ``fold_loso`` the store
assigned to the trial. ``encoder_tasks`` names the task(s) the encoder was trained on (comma-joined), so
a table of task B's windows embedded by an encoder trained on task A is a transfer table; ``checkpoint``
names the weights, or a baseline (``untrained``, ``kinematics``).

How the table was made is its ``TableInfo``, kept in the Parquet schema's metadata under ``surgeme``:
embed writes it, and segment, evaluate, experiment and recognise read its fields, never its keys.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from surgeme.errors import SurgemeError
from surgeme.files import atomic_path
from surgeme.records import known_fields, record_version
from surgeme.store.format import LABEL_COLUMNS

EMBEDDING_COLUMNS: tuple[str, ...] = (*LABEL_COLUMNS, "encoder_tasks", "checkpoint", "embedding")
UNTRAINED = "untrained"
KINEMATICS = "kinematics"
TABLE_FORMAT = 1
"""The version of ``TableInfo``; a table that records a newer one is refused (a newer surgeme wrote it)."""


@dataclass(frozen=True)
class TableInfo:
    """How an embeddings table was made. Every field may be missing in a table written by hand or by an
    older surgeme (None, or empty)."""

    store: str | None = None
    """The store's folder when the table was embedded."""
    store_identity: str | None = None
    """``Store.identity()``: tables of different stores are not mixed unless asked for."""
    run: str | None = None
    """The run folder of the encoder."""
    weights: str | None = None
    """A hash of the weights' origin (``surgeme.learners.embed.weights_identity``)."""
    size: tuple[int, int] | None = None
    """The encoder's input (width, height)."""
    cameras: tuple[str, ...] = ()
    embedding_dim: int | None = None
    policy: str = "segment"
    """``segment`` or ``sliding`` windows (``surgeme.store.windows``)."""
    hop: int | None = None
    """Frames between sliding windows; None for segment windows."""
    encoder_tasks: tuple[str, ...] = ()
    targets: str | None = None
    seed: int | None = None
    epoch: int | None = None
    """The checkpoint's epoch; None for the untrained encoder."""
    untrained: bool = False
    compute: dict[str, Any] = field(default_factory=dict)
    """How the encoder ran (``Compute.describe()``)."""
    format: int = TABLE_FORMAT

    def to_metadata(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_metadata(cls, data: dict[str, Any], path: Path | str) -> TableInfo:
        """The record of ``path``'s metadata; tables of 0.2.0 and earlier carry no ``format`` (version 1).
        Keys this version does not know are left out."""
        record_version(data, path, "an embeddings table", TABLE_FORMAT)
        values = known_fields(cls, data)
        for name in ("size", "cameras", "encoder_tasks"):
            if isinstance(values.get(name), list):
                values[name] = tuple(values[name])
        try:
            return cls(**values)
        except TypeError as error:
            raise SurgemeError(f"{path}: unreadable embeddings table metadata ({error})") from None


def write_embeddings(
    path: Path | str, rows: pd.DataFrame, embeddings: np.ndarray, info: TableInfo | None = None
) -> None:
    """Write the table atomically: ``rows`` holds every column but ``embedding``; ``embeddings`` is (N, D)."""
    path = Path(path)
    embeddings = np.ascontiguousarray(embeddings, dtype=np.float32)
    if embeddings.ndim != 2 or len(embeddings) != len(rows):
        raise ValueError(f"embeddings of shape {embeddings.shape} do not match {len(rows)} rows")
    missing = [c for c in EMBEDDING_COLUMNS if c != "embedding" and c not in rows.columns]
    if missing:
        raise ValueError(f"rows lack columns {missing}")
    table = pa.Table.from_pandas(rows.reset_index(drop=True), preserve_index=False)
    values = pa.FixedSizeListArray.from_arrays(pa.array(embeddings.reshape(-1)), embeddings.shape[1])
    table = table.append_column("embedding", values)
    schema_metadata = {b"surgeme": json.dumps((info or TableInfo()).to_metadata()).encode()}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **schema_metadata})
    with atomic_path(path) as temporary:
        pq.write_table(table, temporary)


def read_embeddings(path: Path | str) -> tuple[pd.DataFrame, np.ndarray, TableInfo]:
    """Read a table: (rows without the embedding column, embeddings (N, D) float32, how it was made)."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as error:
        raise SurgemeError(f"{path}: not a readable Parquet embeddings table ({error})") from None
    missing = [c for c in EMBEDDING_COLUMNS if c not in table.column_names]
    if missing:
        raise SurgemeError(f"{path}: embeddings table lacks column(s) {', '.join(missing)}")
    column = table.column("embedding").combine_chunks()
    if not pa.types.is_fixed_size_list(column.type) and not pa.types.is_list(column.type):
        raise SurgemeError(f"{path}: column 'embedding' is {column.type}, expected a list of float32")
    if pa.types.is_fixed_size_list(column.type):
        embeddings = (
            column.flatten().to_numpy(zero_copy_only=False).reshape(len(column), column.type.list_size)
        )
    else:
        lengths = set(column.value_lengths().to_pylist())
        if len(lengths) > 1:
            raise SurgemeError(f"{path}: embeddings have different lengths {sorted(lengths)}")
        width = lengths.pop() if lengths else 0
        embeddings = column.flatten().to_numpy(zero_copy_only=False).reshape(len(column), width)
    rows = table.drop_columns(["embedding"]).to_pandas()
    raw = (table.schema.metadata or {}).get(b"surgeme", b"{}")
    try:
        metadata = json.loads(raw)
    except ValueError:
        raise SurgemeError(f"{path}: unreadable embeddings table metadata (not JSON)") from None
    if not isinstance(metadata, dict):
        raise SurgemeError(f"{path}: unreadable embeddings table metadata (not a JSON object)")
    return rows, embeddings.astype(np.float32, copy=False), TableInfo.from_metadata(metadata, path)
