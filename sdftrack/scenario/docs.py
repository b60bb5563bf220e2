"""Generate docs/scenario.md from the schema: every field with its type, default and meaning.

Run ``python -m sdftrack.scenario.docs > docs/scenario.md``; a test checks the file is current.
"""

from __future__ import annotations

import types
import typing

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from sdftrack.scenario.schema import Scenario


def _models_in(annotation) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found = []
    for arg in typing.get_args(annotation):
        found.extend(_models_in(arg))
    return found


def _listed_models(annotation, inside_list: bool = False) -> set[type[BaseModel]]:
    """The models that appear as list items in an annotation."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return {annotation} if inside_list else set()
    is_list = typing.get_origin(annotation) is list
    found: set[type[BaseModel]] = set()
    for arg in typing.get_args(annotation):
        found |= _listed_models(arg, inside_list or is_list)
    return found


def _type_name(annotation) -> str:
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return " \\| ".join(f"`{a}`" for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(
            _type_name(a) for a in typing.get_args(annotation) if a is not type(None)
        ) + " (optional)" * (type(None) in typing.get_args(annotation))
    if origin is typing.Annotated:
        return _type_name(typing.get_args(annotation)[0])
    if origin in (list, tuple):
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        inner = ", ".join(_type_name(a) for a in args)
        return f"list of {inner}" if origin is list else f"({inner})"
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation)


def _default(field) -> str:
    if field.default is PydanticUndefined and field.default_factory is None:
        return "**required**"
    if field.default_factory is not None:
        value = field.default_factory()
        return "see below" if isinstance(value, BaseModel) else f"`{value!r}`"
    return f"`{field.default!r}`"


def field_rows(model: type[BaseModel], prefix: str = "") -> list[tuple[str, str, str, str]]:
    """``(path, type, default, meaning)`` for every field, nested models expanded after their parent."""
    rows = []
    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        rows.append(
            (path, _type_name(field.annotation), _default(field), (field.description or "").replace("|", "\\|"))
        )
        for sub in _models_in(field.annotation):
            listed = sub in _listed_models(field.annotation)
            rows.extend(field_rows(sub, f"{path}[i]." if listed else f"{path}."))
    return rows


def _limits_text() -> list[str]:
    """The limits of `sdftrack/scenario/limits.py`, as a paragraph."""
    from sdftrack.scenario import limits

    return [
        "The file must be UTF-8 text and may not give a key twice in one mapping. Limits (refused",
        "beyond them, with the field's path): every number is finite, `true`/`false` is not a number, and",
        f"no value exceeds {limits.MAX_MAGNITUDE:g} in magnitude (seeds excepted); `runs` <= {limits.MAX_RUNS};",
        f"the flight holds 1 to {limits.MAX_EPOCHS} epochs (`duration_s / measurement.interval_s`);",
        f"`carrier_hz` <= {limits.MAX_CARRIER_HZ:g}; altitudes within +-{limits.MAX_ALTITUDE_M:g} m;",
        f"`estimation.accel_sigma` <= {limits.MAX_ACCEL_SIGMA:g} m/s^1.5; the signal model takes at most",
        f"{limits.MAX_SAMPLES_PER_INTERVAL:g} samples per interval (`sample_rate_hz * interval_s`); a pause's",
        "`at_waypoint` names a waypoint of its route; a UAV's `schedule` entries come in increasing `until_s`.",
    ]


def render() -> str:
    lines = [
        "# Scenario files",
        "",
        "A scenario is a YAML file read with `yaml.safe_load` and validated by the schema in",
        "`sdftrack/scenario/schema.py`. Coordinates are local ENU (x east, y north, z up) in metres;",
        "headings are degrees clockwise from north. A wrong or missing field stops `sdftrack` with exit",
        "status 2 and one line per problem naming the field's path, e.g. `uavs[2].speed_mps: must be > 0`.",
        "",
        "`uavs` is either a list of UAVs (paths `uavs[i].…`) or a fleet launched from one point",
        "(paths `uavs.…`, e.g. `uavs.count`). This page is generated: `python -m sdftrack.scenario.docs`.",
        "",
        *_limits_text(),
        "",
        "| field | type | default | meaning [unit] |",
        "| --- | --- | --- | --- |",
    ]
    seen = set()
    for path, type_name, default, meaning in field_rows(Scenario):
        if path in seen:
            continue
        seen.add(path)
        lines.append(f"| `{path}` | {type_name} | {default} | {meaning} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(render(), end="")
