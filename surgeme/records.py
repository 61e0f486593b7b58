"""What every versioned record shares (the store's ``StoreInfo``, an embeddings table's ``TableInfo``,
the ``Checkpoint``, the segmentation ``ModelsFile``): reading its version, and its known fields.

A record written without a version is version 1 (files of the versions before records had one); a
newer version than this surgeme knows is refused in one line naming the file, since its fields may mean
something this version cannot tell; keys this version does not know are left out.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from surgeme.errors import SurgemeError


def record_version(data: Any, path: Path | str, what: str, current: int, key: str = "format") -> int:
    """The version ``data`` records under ``key`` (1 when it has none); ``what`` names the record in the
    refusal of a newer one (``"a checkpoint"``)."""
    version = data.get(key, 1) if isinstance(data, dict) else 1
    if not isinstance(version, int) or version > current:
        raise SurgemeError(
            f"{path}: {what} of format {version}, newer than this surgeme reads ({current}); upgrade surgeme"
        )
    return version


def require_keys(data: Any, path: Path | str, what: str, required: tuple[str, ...]) -> None:
    """Refuse ``data`` that is not a mapping holding every key of ``required``; ``what`` names the record
    (``"checkpoint"``) in the one-line error."""
    missing = [k for k in required if not isinstance(data, dict) or k not in data]
    if missing:
        raise SurgemeError(f"{path}: not a surgeme {what} (lacks {', '.join(missing)})")


def known_fields(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """The items of ``data`` that are fields of the dataclass ``cls``."""
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in data.items() if k in names}
