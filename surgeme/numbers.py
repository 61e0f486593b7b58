"""Checks of the numbers users type: every float setting finite, names parsed with ASCII digits only.

A settings object's ``check`` calls ``require_finite`` first, so that ``--lr inf`` or ``--smoothing nan``
is refused before any work: a comparison such as ``not lr > 0`` lets infinity through, and NaN passes
every ``<`` check. ``ascii_digits`` is what ``str.isdigit`` is not: it accepts only 0-9 (``isdigit`` and
``int`` also take Arabic-Indic and other Unicode digits, so ``B٠٠١`` would read as trial 1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from surgeme.errors import SurgemeError


def require_finite(settings: Any) -> None:
    """Refuse any float field of a settings dataclass (or of a dataclass inside it) that is NaN or
    infinite, naming the flag (``--field-name``)."""
    for item in dataclasses.fields(settings):
        value = getattr(settings, item.name)
        if dataclasses.is_dataclass(value):
            require_finite(value)
        elif isinstance(value, float) and not math.isfinite(value):
            raise SurgemeError(f"--{item.name.replace('_', '-')} must be a finite number, not {value}")


def ascii_digits(text: str) -> bool:
    """Whether ``text`` is one or more of the ASCII digits 0-9 (and nothing else)."""
    return text.isascii() and text.isdigit()
