"""Loading scenario files: YAML by a `yaml.safe_load` loader that refuses duplicate keys, checked by the schema."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import BaseModel, ConfigDict, TypeAdapter, ValidationError

from sdftrack.scenario.limits import check_magnitude
from sdftrack.scenario.schema import Scenario


class ScenarioError(Exception):
    """A scenario file that cannot be used; ``str()`` is one message per problem, with the field's path."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: " + "; ".join(problems) if len(problems) == 1 else source)

    def __str__(self) -> str:
        if len(self.problems) == 1:
            return f"{self.source}: {self.problems[0]}"
        return f"{self.source}:\n" + "\n".join(f"  {p}" for p in self.problems)


def _field_path(loc: tuple[Any, ...]) -> str:
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        elif re.fullmatch(r"[a-z_][a-z0-9_]*", str(part)):
            path += ("." if path else "") + str(part)
        # Anything else is pydantic's name of a union member: not part of the YAML path.
    return path


_MESSAGES = {
    "greater_than": "must be > {gt}",
    "greater_than_equal": "must be >= {ge}",
    "less_than": "must be < {lt}",
    "less_than_equal": "must be <= {le}",
    "missing": "required field is missing",
    "extra_forbidden": "unknown field",
    "literal_error": "must be one of {expected}",
    "too_short": "needs at least {min_length} items",
    "too_long": "takes at most {max_length} items",
    "finite_number": "must be a finite number",
    "float_parsing": "expected a number",
    "float_type": "expected a number",
    "int_parsing": "expected a whole number",
    "int_type": "expected a whole number",
    "int_from_float": "expected a whole number",
    "string_type": "expected text",
    "bool_parsing": "expected true or false",
    "list_type": "expected a list",
    "tuple_type": "expected a list",
    "model_type": "expected a mapping of fields",
    "dict_type": "expected a mapping of fields",
}


_TOP_LEVEL = "(top level)"


def _shown_bounds(context: dict[str, Any]) -> dict[str, Any]:
    """Bounds as written in the schema: a whole float such as 0.0 or 3e11 shown as 0 or 300000000000."""
    return {
        key: int(value) if isinstance(value, float) and value.is_integer() and abs(value) < 1e15 else value
        for key, value in context.items()
    }


def format_validation_error(error: ValidationError) -> list[str]:
    """One ``path: what was expected`` line per problem (union alternatives folded)."""
    problems: dict[str, str] = {}
    for item in error.errors(include_url=False):
        path = _field_path(tuple(item["loc"]))
        template = _MESSAGES.get(item["type"])
        message = template.format(**_shown_bounds(item.get("ctx", {}))) if template else item["msg"]
        if item["type"] == "value_error":
            message = str(item.get("ctx", {}).get("error", item["msg"]))
        if (
            item["type"] not in ("missing", "extra_forbidden")
            and "input" in item
            and not isinstance(item["input"], dict | list)
        ):
            message += f", got {item['input']!r}"
        # A union reports every alternative; the first problem at a path is the useful one.
        problems.setdefault(path or _TOP_LEVEL, message)
    # A check of the whole scenario names its fields in its message.
    return [message if path == _TOP_LEVEL else f"{path}: {message}" for path, message in problems.items()]


def check_field_value(model: type[BaseModel], name: str, value: Any) -> Any:
    """Check one value (e.g. a command-line option) against a schema field's declaration and limits.

    Returns
    -------
    The validated value.

    Raises
    ------
    ValueError
        With what was expected, e.g. ``"must be > 0, got inf"``.
    """
    field = model.model_fields[name]
    adapter = TypeAdapter(Annotated[field.annotation, field], config=ConfigDict(allow_inf_nan=False))
    try:
        checked = adapter.validate_python(value)
        check_magnitude(checked)
    except ValidationError as error:
        raise ValueError(format_validation_error(error)[0]) from None
    except ValueError as error:
        raise ValueError(f"{error}, got {value!r}") from None
    return checked


def scenario_from_dict(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario mapping; raise :class:`ScenarioError` naming each bad field."""
    if not isinstance(data, dict):
        raise ScenarioError(source, ["expected a mapping of scenario fields at the top level"])
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(source, format_validation_error(error)) from None


class UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.safe_load``'s loader, refusing a key given twice in one mapping.

    Plain YAML keeps the last of two equal keys silently; in a scenario that hides a typo
    (``duration_s`` given twice). Keys merged in with ``<<`` may still be overridden.
    """


def _construct_unique_mapping(loader: UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node, deep=deep)
        try:
            first_line = seen.get(key)
        except TypeError:  # an unhashable key: construct_mapping reports it
            continue
        if first_line is not None:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first given on line {first_line})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line + 1
    return loader.construct_mapping(node, deep=deep)


UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)


def read_yaml_file(path: str | Path, error: type[ScenarioError] = ScenarioError) -> Any:
    """Parse a YAML file (UTF-8, safe loader, no duplicate keys); raise ``error`` naming the file and line.

    Raises
    ------
    ScenarioError
        (or the ``error`` subclass given) when the file cannot be read, is not UTF-8 text, is not
        YAML or repeats a key.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as problem:
        raise error(str(path), [f"cannot read the file ({problem.strerror})"]) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as problem:
        line = data.count(b"\n", 0, problem.start) + 1
        byte = data[problem.start]
        raise error(str(path), [f"line {line}: not UTF-8 text (byte {byte:#04x}: {problem.reason})"]) from None
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)
    except yaml.YAMLError as problem:
        mark = getattr(problem, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = getattr(problem, "problem", None) or problem
        if isinstance(problem, yaml.constructor.ConstructorError):
            raise error(str(path), [f"{where}{what}"]) from None
        raise error(str(path), [f"{where}not valid YAML ({what})"]) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file.

    Raises
    ------
    ScenarioError
        When the file is missing, not UTF-8 YAML, repeats a key, or a field is wrong or missing.
    """
    return scenario_from_dict(read_yaml_file(path), str(Path(path)))
