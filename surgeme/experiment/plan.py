"""An experiment plan: a TOML file naming a store, its tasks and the recipes to compare.

    store = "store"                  # relative to the plan file, or absolute
    tasks = ["Suturing"]             # optional: every task of the store
    [evaluate]                       # optional: evaluate's settings (trees, protocols, umap = "none")
    trees = 60
    [[recipe]]
    name = "paper-80x60"
    size = "80x60"                   # any `surgeme train` setting, by its option name ("store": its own)
    epochs = 4
    lr = 1e-4

Recipe keys are ``surgeme train``'s option names (``batch-size`` or ``batch_size``); a key no train option
has, a value of the wrong kind, or two recipes of one name are one-line errors naming the file and key.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from surgeme.errors import SurgemeError
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.learners.settings import TrainSettings
from surgeme.options import word_value

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
NOT_A_RECIPE_SETTING = ("tasks", "val_surgeons", "exclude_surgeons")
"""The plan's tasks and the surgeons held out are the experiment's, the same for every recipe."""


@dataclass(frozen=True)
class Recipe:
    name: str
    settings: TrainSettings


@dataclass(frozen=True)
class Plan:
    path: Path
    store: Path
    tasks: tuple[str, ...] | None
    recipes: tuple[Recipe, ...]
    evaluate: EvaluateSettings


def _value(path: Path, where: str, cls: type, field: dataclasses.Field, value: Any) -> Any:
    """A TOML value as the setting's type (text as its flag takes it); SurgemeError naming the file and
    the key otherwise."""
    default, key = field.default, field.name
    try:
        if isinstance(value, str) and not isinstance(default, str) and "help" in field.metadata:
            return word_value(cls, key, value)  # a size, a camera choice, a comma list: as its flag
        if key == "size" and isinstance(value, list):
            return int(value[0]), int(value[1])
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise TypeError("expected true or false")
            return value
        if isinstance(default, int | float):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"expected a number, not {value!r}")
            if isinstance(default, int) and value != int(value):
                raise TypeError(f"expected a whole number, not {value!r}")
            return type(default)(value)
        if isinstance(default, tuple) or "tuple" in str(field.type):
            return tuple(value) if isinstance(value, list) else (value,)
        if isinstance(default, str) and not isinstance(value, str):
            raise TypeError(f"expected text, not {value!r}")
        return value
    except (TypeError, ValueError, KeyError, IndexError, SurgemeError) as error:
        raise SurgemeError(f"{path}: {where}: bad value for {key!r} ({error})") from None


def _settings(path: Path, where: str, table: dict, cls: type, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for raw, value in table.items():
        key = raw.replace("-", "_")
        if key not in fields or key in skip:
            known = ", ".join(sorted(k.replace("_", "-") for k in fields if k not in skip))
            raise SurgemeError(f"{path}: {where}: unknown setting {raw!r} (expected one of {known})")
        values[key] = _value(path, where, cls, fields[key], value)
    return values


def read_plan(path: Path | str) -> Plan:
    """Parse and check a plan; every mistake is one line naming the file and what is wrong."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SurgemeError(f"{path}: no such plan file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise SurgemeError(f"{path}: not a readable TOML plan ({error})") from None
    unknown = sorted(set(data) - {"store", "tasks", "recipe", "evaluate"})
    if unknown:
        raise SurgemeError(f"{path}: unknown key {unknown[0]!r} (expected store, tasks, evaluate, recipe)")
    if not isinstance(data.get("store"), str):
        raise SurgemeError(f"{path}: 'store' must name the store folder")
    store = Path(data["store"])
    store = store if store.is_absolute() else path.parent / store
    tasks = data.get("tasks")
    if tasks is not None and not (isinstance(tasks, list) and all(isinstance(t, str) for t in tasks)):
        raise SurgemeError(f"{path}: 'tasks' must be a list of task names")
    evaluate = EvaluateSettings(
        **({"umap": "none"} | _settings(path, "[evaluate]", data.get("evaluate", {}), EvaluateSettings))
    )
    recipes, names = [], set()
    tables = data.get("recipe", [])
    if not isinstance(tables, list) or not tables:
        raise SurgemeError(f"{path}: no [[recipe]] tables")
    for number, table in enumerate(tables, start=1):
        name = table.get("name")
        where = f"recipe {number}" + (f" ({name})" if name else "")
        if not isinstance(name, str) or not NAME.match(name):
            raise SurgemeError(f"{path}: {where}: needs a 'name' of letters, digits, '-', '_' or '.'")
        if name in names:
            raise SurgemeError(f"{path}: {where}: a second recipe named {name!r}")
        names.add(name)
        values = _settings(path, where, {k: v for k, v in table.items() if k != "name"}, TrainSettings,
                           NOT_A_RECIPE_SETTING)  # fmt: skip
        settings = TrainSettings(**values, tasks=tuple(tasks) if tasks else None)
        try:
            settings.check()
        except SurgemeError as error:
            raise SurgemeError(f"{path}: {where}: {error}") from None
        recipes.append(Recipe(name, settings))
    return Plan(path, store, tuple(tasks) if tasks else None, tuple(recipes), evaluate)
