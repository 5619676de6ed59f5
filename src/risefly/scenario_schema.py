"""The scenario file's schema: one msgspec struct per table, unknown keys refused, JSON Schema for editors.

The schema checks the file's structure and types: which keys exist in which table and whether a
value is a number, a string, a list or a table. What a value means is checked where it is used
(:mod:`risefly.scenario` and the modules it calls): signs, definiteness, leading minors, lengths
against the plant, names of controllers, states and signal types. Both give one-line errors
(:class:`~risefly.errors.InputError`) naming the key and the fix.

msgspec rather than pydantic: the same checks and JSON Schema, for about a tenth of the import
time, which every ``risefly`` command pays (see the README, "Scenario files: the schema").

Adding a table (e.g. ``[rig]``): write its struct, a subclass of :class:`Table` whose fields are the
table's keys (``key: float | UnsetType = UNSET`` for an optional one), and add one line to
:class:`ScenarioFile`, ``rig: RigTable | UnsetType = UNSET``. Unknown keys in it are then refused
with the closest known one, and ``risefly schema`` documents it.

List positions in messages are 1-based ("x0 entry 2", "plant.A row 1, column 3", "reference.u_m entry 3,
term 2"), as users count, and the same in the messages of :mod:`risefly.signals` and :mod:`risefly.reference`.
"""

from __future__ import annotations

import difflib
import json
import re
from collections.abc import Mapping
from typing import Any

import msgspec
import msgspec.inspect as mi
import numpy as np
from msgspec import UNSET, Struct, UnsetType

from risefly.errors import InputError

#: The JSON Schema dialect ``risefly schema`` writes (msgspec writes 2020-12 ``$defs``/``$ref``).
DIALECT = "https://json-schema.org/draft/2020-12/schema"


class Table(Struct, forbid_unknown_fields=True, kw_only=True):
    """A TOML table of the scenario file: its keys are the fields; any other key is refused."""


class SignalTable(Struct, kw_only=True):
    """A signal of :mod:`risefly.signals`: ``type`` and that type's fields.

    ``type`` is constant, step, pulse, doublet, sine or chirp; the fields depend on it and are
    checked by the signal.
    """

    type: str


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
    U_ds: float | UnsetType = UNSET
    H: float | UnsetType = UNSET
    V0: float | UnsetType = UNSET
    onset: float | UnsetType = UNSET
    velocity_state: str | int | UnsetType = UNSET
    airspeed_offset: float | UnsetType = UNSET


class PlantTable(Table, kw_only=True):
    """An inline plant (the keys of a plant TOML file): x' = A x + B u, y = C x."""

    name: str | UnsetType = UNSET
    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    states: list[str] | UnsetType = UNSET
    inputs: list[str] | UnsetType = UNSET
    outputs: list[str] | UnsetType = UNSET
    state_units: list[str] | UnsetType = UNSET
    input_units: list[str] | UnsetType = UNSET
    output_units: list[str] | UnsetType = UNSET
    nonlinear: list[NonlinearTermTable] | UnsetType = UNSET
    gust: PlantGustTable | UnsetType = UNSET


class ReferenceTable(Table):
    """``[reference]``: a built-in ``model`` (osprey, twin_rotor), a first-order lag per output, or A_m, B_m given."""

    model: str | UnsetType = UNSET
    x_m0: float | list[float] | UnsetType = UNSET
    bandwidth: float | list[float] | UnsetType = UNSET
    commands: list[SignalSpec] | UnsetType = UNSET
    A_m: list[list[float]] | UnsetType = UNSET
    B_m: list[list[float]] | UnsetType = UNSET
    u_m: list[SignalSpec] | UnsetType = UNSET


class ControllerTable(Struct, kw_only=True):
    """``[controller]``: ``name``, that controller's gains and ``[controller.<name>]`` sub-tables.

    The gains depend on the controller and are checked by it (unknown ones refused there).
    """

    name: str | UnsetType = UNSET


class InputLimitsTable(Table):
    """``[limits.<input>]``: one input's saturation and rate limit."""

    saturation: float | UnsetType = UNSET
    rate: float | UnsetType = UNSET


#: ``[limits]``: ``apply = true/false`` and, per input name, a ``[limits.<input>]`` table.
LimitsTable = dict[str, bool | InputLimitsTable]


class GustTable(Table):
    """``[gust]``: switch the plant's 1-cos gust off (``enabled = false``), change its fields, or give one."""

    enabled: bool | UnsetType = UNSET
    vector: list[float] | UnsetType = UNSET
    U_ds: float | UnsetType = UNSET
    H: float | UnsetType = UNSET
    V0: float | UnsetType = UNSET
    onset: float | UnsetType = UNSET
    velocity_state: int | UnsetType = UNSET
    airspeed_offset: float | UnsetType = UNSET


class DisturbanceTable(Table):
    """``[disturbance]``: a constant push on state derivatives (``states``, by name) from ``start`` to ``stop``."""

    start: float | UnsetType = UNSET
    stop: float | UnsetType = UNSET
    states: dict[str, float] | UnsetType = UNSET


class NoiseTable(Table):
    """``[noise]``: white Gaussian sensor noise, ``std`` per output (one number, a list or by name), ``seed``."""

    std: float | list[float] | dict[str, float] | UnsetType = UNSET
    seed: int | UnsetType = UNSET


class MetricsTable(Table):
    """``[metrics]``: diagonal weights Q, R of J (4.7)-(4.8)."""

    Q: float | list[float] | UnsetType = UNSET
    R: float | list[float] | UnsetType = UNSET


class ScenarioFile(Table):
    """A risefly scenario file (``risefly simulate SCENARIO.toml``).

    ``plant``: osprey, twin_rotor, a plant TOML path or an inline table; ``x0``: one value per
    state, one for all, or a table by state name.
    """

    name: str | UnsetType = UNSET
    description: str | UnsetType = UNSET
    plant: str | PlantTable | UnsetType = UNSET
    x0: float | list[float] | dict[str, float] | UnsetType = UNSET
    horizon: float | UnsetType = UNSET
    dt: float | UnsetType = UNSET
    integrator: str | UnsetType = UNSET
    substeps: int | UnsetType = UNSET
    divergence_bound: float | UnsetType = UNSET
    reference: ReferenceTable | UnsetType = UNSET
    controller: ControllerTable | UnsetType = UNSET
    limits: bool | LimitsTable | UnsetType = UNSET
    gust: GustTable | UnsetType = UNSET
    disturbance: DisturbanceTable | UnsetType = UNSET
    noise: NoiseTable | UnsetType = UNSET
    metrics: MetricsTable | UnsetType = UNSET
    # read by risefly montecarlo, which checks their contents itself (risefly.montecarlo.uncertainty)
    uncertainty: dict[str, Any] | UnsetType = UNSET
    requirement: dict[str, Any] | UnsetType = UNSET
    true_plant: dict[str, Any] | UnsetType = UNSET  # the plant flown when it differs from the design model
    rig: dict[str, Any] | UnsetType = UNSET  # risefly rig; its fields are checked by risefly.rig.config


def json_schema() -> dict[str, Any]:
    """The JSON Schema of the scenario file (what ``risefly schema`` prints).

    The names resolved at run time are listed for editors: controllers and integrators.
    """
    from risefly.controllers import CONTROLLERS
    from risefly.engine.compiled import INTEGRATORS

    defs = msgspec.json.schema(ScenarioFile)["$defs"]
    root = defs.pop("ScenarioFile")  # the file itself at the top, not behind a $ref
    defs["ControllerTable"]["properties"]["name"]["enum"] = sorted(CONTROLLERS)
    root["properties"]["integrator"]["enum"] = list(INTEGRATORS)
    return {"$schema": DIALECT, **root, "title": "risefly scenario", "$defs": defs}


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
    data = plain(data)
    try:
        msgspec.convert(data, ScenarioFile, strict=True)
    except msgspec.ValidationError as exc:
        raise InputError(_one_line(str(exc), data)) from None


# ---------------------------------------------------------------- one line from msgspec's error
_MESSAGE = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$")
_TOKEN = re.compile(r"\.([^.\[]+)|\[(\d+)\]|\[\.\.\.\]")
_KINDS = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true/false",
    "array": "a list",
    "object": "a table",
}

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")

#: Keys whose value is a matrix (a list of rows): positions in them read "row i, column j".
_MATRICES = {"A", "B", "C", "A_m", "B_m"}


def _alternatives(t: mi.Type) -> list[mi.Type]:
    return list(t.types) if isinstance(t, mi.UnionType) else [t]


def _step(t: mi.Type | None, node: Any, token: str | int | None) -> mi.Type | None:
    """The type one step down from ``t`` (a field, a list item or a table value), for the value ``node``."""
    for alt in _alternatives(t) if t is not None else []:
        if isinstance(alt, mi.StructType) and isinstance(node, Mapping) and isinstance(token, str):
            fields = {f.encode_name: f.type for f in alt.fields}
            if token in fields:
                return fields[token]
        elif isinstance(alt, mi.ListType) and isinstance(node, list) and isinstance(token, int):
            return alt.item_type
        elif isinstance(alt, mi.DictType) and isinstance(node, Mapping) and isinstance(token, str):
            return alt.value_type
    return None


def _resolve(path: str, data: Any) -> tuple[list[str | int], mi.Type | None]:
    """The keys and list positions of msgspec's error path, with the keys it elides (``[...]``) found again."""
    out: list[str | int] = []
    node, t = data, mi.type_info(ScenarioFile)
    for m in _TOKEN.finditer(path):
        key, pos = m.group(1), m.group(2)
        if key is None and pos is None:  # a table value whose key msgspec does not print: the one that fails
            value_type = _step(t, node, "")
            bad = [k for k, v in node.items() if not _fits(v, value_type)] if isinstance(node, Mapping) else []
            if not bad:
                break
            key = bad[0]
        token: str | int = key if key is not None else int(pos)
        t = _step(t, node, token)
        out.append(token)
        try:
            node = node[token]
        except (KeyError, IndexError, TypeError):
            break
    return out, t


def _fits(value: Any, t: mi.Type | None) -> bool:
    if t is None:
        return True
    try:
        msgspec.convert({"v": value}, dict[str, _python_type(t)], strict=True)  # type: ignore[misc]
    except msgspec.ValidationError:
        return False
    return True


def _python_type(t: mi.Type) -> Any:
    """Back from msgspec's type description to an annotation (for the few kinds table values take)."""
    if isinstance(t, mi.UnionType):
        alts = [_python_type(a) for a in t.types]
        out = alts[0]
        for a in alts[1:]:
            out = out | a
        return out
    simple = {mi.FloatType: float, mi.IntType: int, mi.StrType: str, mi.BoolType: bool}
    if type(t) in simple:
        return simple[type(t)]
    if isinstance(t, mi.StructType):
        return t.cls
    if isinstance(t, mi.ListType):
        return list[_python_type(t.item_type)]
    if isinstance(t, mi.DictType):
        return dict[str, _python_type(t.value_type)]
    return Any


def _where(path: list[str | int]) -> str:
    """``x0 entry 2``, ``plant.A row 1, column 3``, ``reference.u_m entry 1, term 2`` (1-based)."""
    text, i = "", 0
    while i < len(path):
        e = path[i]
        if isinstance(e, int):
            nested = i + 1 < len(path) and isinstance(path[i + 1], int)
            if nested and i > 0 and path[i - 1] in _MATRICES:
                text += f" row {e + 1}, column {int(path[i + 1]) + 1}"
            elif nested:  # a signal that is a sum of terms
                text += f" entry {e + 1}, term {int(path[i + 1]) + 1}"
            else:
                text += f" entry {e + 1}"
            i += 2 if nested else 1
            continue
        key = e if _BARE_KEY.match(e) else json.dumps(e, ensure_ascii=False)  # as TOML writes the key
        text += f".{key}" if text else key
        i += 1
    return text or "scenario"


def _table_name(path: list[str | int]) -> str:
    if not path:
        return "scenario"
    return f"[{_where(path)}]" if all(isinstance(e, str) for e in path) else _where(path)


def _value_at(data: Any, path: list[str | int]) -> Any:
    for token in path:
        data = data[token]
    return data


def _one_line(message: str, data: Any) -> str:
    m = _MESSAGE.match(message)
    what, raw = (m.group("what"), m.group("path") or "") if m else (message, "")
    path, t = _resolve(raw, data)
    unknown = re.match(r"Object contains unknown field `(.*)`$", what)
    if unknown:
        key = unknown.group(1)
        known = [f.encode_name for a in _alternatives(t) if isinstance(a, mi.StructType) for f in a.fields]
        close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return f"{_table_name(path)}: unknown key {key!r}{hint}; known: {', '.join(known)}"
    missing = re.match(r"Object missing required field `(.*)`$", what)
    if missing:
        return f"{_table_name(path)}: missing key {missing.group(1)!r}; give it a value"
    expected = re.match(r"Expected `(.*)`, got `.*`$", what)
    if expected:
        kinds = [_KINDS.get(k.strip(), k.strip()) for k in expected.group(1).split("|")]
        text = kinds[0] if len(kinds) == 1 else f"{', '.join(kinds[:-1])} or {kinds[-1]}"
        return f"{_where(path)} must be {text}, got {_value_at(data, path)!r}"
    return f"{_where(path)}: {what}"
