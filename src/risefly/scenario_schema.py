"""The scenario file's schema: one pydantic model per table, unknown keys refused, JSON Schema for editors.

The schema checks the file's structure and types: which keys exist in which table and whether a
value is a number, a string, a list or a table. What a value means is checked where it is used
(:mod:`risefly.scenario` and the modules it calls): signs, definiteness, leading minors, lengths
against the plant, names of controllers, states and signal types. Both give one-line errors
(:class:`~risefly.errors.InputError`) naming the key and the fix.

Adding a table (e.g. ``[rig]``): write its model, a subclass of :class:`Table` whose fields are the
table's keys, and add one line to :class:`ScenarioFile`, ``rig: RigTable | None = None``. Unknown
keys in it are then refused with a suggestion, and ``risefly schema`` documents it.

List positions in messages are 1-based ("x0 entry 2", "plant.A row 1, column 3", "reference.u_m entry 3,
term 2"), as users count, and the same in the messages of :mod:`risefly.signals` and :mod:`risefly.reference`.
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from pydantic.json_schema import GenerateJsonSchema

from risefly.errors import InputError

#: The JSON Schema dialect ``risefly schema`` writes.
DIALECT = "https://json-schema.org/draft/2020-12/schema"


class Table(BaseModel):
    """A TOML table of the scenario file: its keys are the fields; any other key is refused."""

    model_config = ConfigDict(extra="forbid", strict=True)


def _enum(source: str) -> Any:
    """A JSON Schema hook listing names known at run time (controllers, integrators) for editors."""

    def hook(schema: dict[str, Any]) -> None:
        if source == "controllers":
            from risefly.controllers import CONTROLLERS

            schema["enum"] = sorted(CONTROLLERS)
        elif source == "integrators":
            from risefly.engine.compiled import INTEGRATORS

            schema["enum"] = list(INTEGRATORS)

    return hook


Vector = float | list[float]
Matrix = list[list[float]]


class SignalTable(BaseModel):
    """A signal of :mod:`risefly.signals`: ``type`` and that type's fields (checked by the signal)."""

    model_config = ConfigDict(extra="allow", strict=True)
    type: str = Field(description="constant, step, pulse, doublet, sine or chirp")


SignalSpec = float | SignalTable | list[float | SignalTable]


class NonlinearTermTable(Table):
    """A ``[[plant.nonlinear]]`` term: coefficient * function(x[of]) added to x[state]'."""

    state: str | int
    of: str | int
    function: str
    coefficient: float


class PlantGustTable(Table):
    """A plant's 1-cos gust (2.9)."""

    vector: list[float]
    U_ds: float | None = None
    H: float | None = None
    V0: float | None = None
    onset: float | None = None
    velocity_state: str | int | None = None
    airspeed_offset: float | None = None


class PlantTable(Table):
    """An inline plant (the keys of a plant TOML file): x' = A x + B u, y = C x."""

    name: str | None = None
    A: Matrix
    B: Matrix
    C: Matrix
    states: list[str] | None = None
    inputs: list[str] | None = None
    outputs: list[str] | None = None
    state_units: list[str] | None = None
    input_units: list[str] | None = None
    output_units: list[str] | None = None
    nonlinear: list[NonlinearTermTable] | None = None
    gust: PlantGustTable | None = None


class ReferenceTable(Table):
    """``[reference]``: a built-in model, a first-order lag per output, or A_m, B_m given."""

    model: str | None = Field(None, description="osprey, twin_rotor or first_order")
    x_m0: Vector | None = None
    bandwidth: Vector | None = None
    commands: list[SignalSpec] | None = Field(None, description="first_order: one command per output")
    A_m: Matrix | None = None
    B_m: Matrix | None = None
    u_m: list[SignalSpec] | None = Field(None, description="one signal per reference input")


class ControllerTable(BaseModel):
    """``[controller]``: ``name``, that controller's gains and ``[controller.<name>]`` sub-tables.

    The gains depend on the controller and are checked by it (unknown ones refused there).
    """

    model_config = ConfigDict(extra="allow", strict=True)
    name: str | None = Field(None, json_schema_extra=_enum("controllers"))


class InputLimitsTable(Table):
    """``[limits.<input>]``: one input's limits."""

    saturation: float | None = None
    rate: float | None = None


class LimitsTable(Table):
    """``[limits]``: ``apply`` and, per input name, a ``[limits.<input>]`` table."""

    model_config = ConfigDict(extra="allow")
    __pydantic_extra__: dict[str, InputLimitsTable] = Field(init=False)
    apply: bool | None = None


class GustTable(Table):
    """``[gust]``: switch the plant's 1-cos gust off, change its fields, or give one."""

    enabled: bool | None = None
    vector: list[float] | None = None
    U_ds: float | None = None
    H: float | None = None
    V0: float | None = None
    onset: float | None = None
    velocity_state: int | None = None
    airspeed_offset: float | None = None


class DisturbanceTable(Table):
    """``[disturbance]``: a constant push on state derivatives between ``start`` and ``stop``."""

    start: float | None = None
    stop: float | None = None
    states: dict[str, float] | None = None


class MetricsTable(Table):
    """``[metrics]``: diagonal weights of J (4.7)-(4.8)."""

    Q: Vector | None = None
    R: Vector | None = None


class ScenarioFile(Table):
    """A risefly scenario file (``risefly simulate SCENARIO.toml``)."""

    model_config = ConfigDict(title="risefly scenario")
    name: str | None = None
    description: str | None = None
    plant: str | PlantTable | None = Field(None, description="osprey, twin_rotor, a plant TOML path or a table")
    x0: Vector | dict[str, float] | None = Field(None, description="one value per state, or a table by state name")
    horizon: float | None = None
    dt: float | None = None
    integrator: str | None = Field(None, json_schema_extra=_enum("integrators"))
    substeps: int | None = None
    divergence_bound: float | None = None
    reference: ReferenceTable | None = None
    controller: ControllerTable | None = None
    limits: bool | LimitsTable | None = None
    gust: GustTable | None = None
    disturbance: DisturbanceTable | None = None
    metrics: MetricsTable | None = None


class _TomlJsonSchema(GenerateJsonSchema):
    """TOML has no null: an optional key is one that may be left out, not one that may be null."""

    def nullable_schema(self, schema: Any) -> Any:
        """The inner schema, without the null alternative."""
        return self.generate_inner(schema["schema"])

    def default_schema(self, schema: Any) -> Any:
        """No ``"default": null`` for keys that may be left out."""
        if schema.get("default", 0) is None:
            return self.generate_inner(schema["schema"])
        return super().default_schema(schema)


def json_schema() -> dict[str, Any]:
    """The JSON Schema of the scenario file (what ``risefly schema`` prints)."""
    schema = ScenarioFile.model_json_schema(schema_generator=_TomlJsonSchema)
    return {"$schema": DIALECT, **schema}


def plain(value: Any) -> Any:
    """``value`` with numpy arrays and scalars as lists and numbers, tuples as lists: the file's shapes."""
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray | list | tuple):
        return [plain(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, np.generic):
        return value.item()
    return value


def validate_scenario(data: Mapping[str, Any]) -> None:
    """Check scenario data against :class:`ScenarioFile`.

    Raises
    ------
    InputError
        One line naming the key and the fix: an unknown key with the closest known one, or a value
        of the wrong kind.
    """
    try:
        ScenarioFile.model_validate(plain(data))
    except ValidationError as exc:
        raise InputError(_one_line(exc.errors(), plain(data))) from None


# ---------------------------------------------------------------- one line from pydantic's errors
_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "bool_type": "true/false",
    "bool_parsing": "true/false",
    "list_type": "a list",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
}


def _real_path(loc: tuple[Any, ...], data: Any) -> list[Any]:
    """The keys and list positions of ``loc`` that index the data (pydantic's union tags dropped)."""
    out, node = [], data
    for e in loc:
        if isinstance(node, Mapping) and e in node:
            node = node[e]
        elif isinstance(node, list) and isinstance(e, int) and 0 <= e < len(node):
            node = node[e]
        else:
            continue
        out.append(e)
    return out


#: Keys whose value is a matrix (a list of rows): positions in them read "row i, column j".
_MATRICES = {"A", "B", "C", "A_m", "B_m"}


def _where(path: list[Any]) -> str:
    """``x0 entry 2``, ``plant.A row 1, column 3``, ``reference.u_m entry 1, term 2`` (1-based)."""
    text, i = "", 0
    while i < len(path):
        e = path[i]
        if isinstance(e, int):
            nested = i + 1 < len(path) and isinstance(path[i + 1], int)
            if nested and i > 0 and path[i - 1] in _MATRICES:
                text += f" row {e + 1}, column {path[i + 1] + 1}"
            elif nested:  # a signal that is a sum of terms
                text += f" entry {e + 1}, term {path[i + 1] + 1}"
            else:
                text += f" entry {e + 1}"
            i += 2 if nested else 1
            continue
        text += f".{e}" if text else str(e)
        i += 1
    return text or "scenario"


def _unwrap(tp: Any) -> list[Any]:
    """The alternatives of a (possibly optional) annotation."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(tp) if a is not type(None)]
    return [tp]


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The model class whose table ``loc`` (pydantic's location, tags included) points into."""
    current: list[Any] = [ScenarioFile]
    for e in loc:
        nxt: list[Any] = []
        for tp in (alt for t in current for alt in _unwrap(t)):
            if isinstance(tp, type) and issubclass(tp, BaseModel):
                if tp.__name__ == e:
                    nxt.append(tp)
                elif e in tp.model_fields:
                    nxt.append(tp.model_fields[e].annotation)
                else:
                    extra = typing.get_type_hints(tp).get("__pydantic_extra__")
                    if extra is not None:
                        nxt.append(typing.get_args(extra)[1])
            elif typing.get_origin(tp) is list and isinstance(e, int):
                nxt.append(typing.get_args(tp)[0])
            elif typing.get_origin(tp) is dict:
                nxt.append(typing.get_args(tp)[1])
        current = nxt
    models = [t for c in current for t in _unwrap(c) if isinstance(t, type) and issubclass(t, BaseModel)]
    return models[0] if models else None


def _table_name(path: list[Any]) -> str:
    if not path:
        return "scenario"
    return f"[{_where(path)}]" if all(isinstance(e, str) for e in path) else _where(path)


def _one_line(errors: list[dict[str, Any]], data: Any) -> str:
    def depth(err: dict[str, Any]) -> int:
        return len(_real_path(err["loc"], data))

    # the deepest error is in the alternative of a union that matched the value's kind
    first = min(
        enumerate(errors),
        key=lambda ie: (-depth(ie[1]) - (ie[1]["type"] == "missing"), ie[1]["type"] != "extra_forbidden", ie[0]),
    )[1]
    if first["type"] in ("extra_forbidden", "missing"):
        table = _real_path(first["loc"][:-1], data)
        key = str(first["loc"][-1])
        model = _model_at(first["loc"][:-1])
        known = list(model.model_fields) if model is not None else []
        if first["type"] == "missing":
            return f"{_table_name(table)}: missing key {key!r}; give it a value"
        close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return f"{_table_name(table)}: unknown key {key!r}{hint}; known: {', '.join(known)}"
    path = _real_path(first["loc"], data)
    same = [e for e in errors if _real_path(e["loc"], data) == path and e["type"] != "missing"]
    expected = list(dict.fromkeys(_expected(e) for e in same))
    kinds = expected[0] if len(expected) == 1 else f"{', '.join(expected[:-1])} or {expected[-1]}"
    return f"{_where(path)} must be {kinds}, got {first['input']!r}"


def _expected(err: dict[str, Any]) -> str:
    if err["type"] == "literal_error":
        return f"one of {err['ctx']['expected']}"
    return _EXPECTED.get(err["type"], err["msg"].lower())
