"""The ``[rig]`` table of a scenario: link, loop rate, channels, limits, watchdogs, emulator model.

Every field is checked here, with a one-line :class:`~risefly.errors.InputError` naming the field
and the fix, so that ``risefly rig run`` and ``risefly rig emulate`` fail before opening anything.

Channels are listed in wire order. A measurement maps a plant output to device units by
``physical = scale * raw + offset`` and declares its valid range (the twin rotor's Table 3.4 sensor
range, +-97.4 deg/s pitch and +-57.3 deg/s yaw rate); a command maps a plant input the same way and
declares its limit (|u| <= limit, Table 3.4's +-24 V), its rate limit and its safe value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from risefly.errors import InputError
from risefly.rig.protocol import frame_size
from risefly.rig.transport import link_address

_RIG_KEYS = {
    "connect",
    "baud",
    "rate",
    "duration",
    "arm_after",
    "silent_ticks",
    "max_bad_frames",
    "max_missed_ticks",
    "stop_hold",
    "device_watchdog",
    "align",
    "rehearse",
    "measurements",
    "commands",
    "emulator",
}
_MEAS_KEYS = {"name", "unit", "scale", "offset", "range"}
_CMD_KEYS = {"name", "unit", "scale", "offset", "limit", "rate_limit", "safe"}
_EMU_KEYS = {"noise", "quantisation", "delay", "substep", "fan", "seed"}
_FAN_KEYS = {"state", "amplitude", "onset", "tau", "turbulence"}


@dataclass(frozen=True)
class Channel:
    """One measurement or command channel, in wire order.

    Attributes
    ----------
    name : str
        The plant output (measurement) or input (command) it carries.
    unit : str
    scale, offset : float
        physical = scale * raw + offset.
    low, high : float
        Valid range of a measurement; for a command -limit, +limit.
    rate_limit : float
        Commands only: |du/dt| bound [unit/s] (inf: none).
    safe : float
        Commands only: the safe value sent when disarmed or faulted.
    """

    name: str
    unit: str
    scale: float
    offset: float
    low: float
    high: float
    rate_limit: float = math.inf
    safe: float = 0.0


@dataclass(frozen=True)
class Fan:
    """The emulator's fan-like disturbance: a first-order spin-up plus band-limited turbulence.

    d(t) = amplitude (1 - exp(-(t - onset)/tau)) (1 + turbulence * w(t)) for t >= onset, added to the
    derivative of ``state`` (w: unit-variance noise low-passed at 1/tau).
    """

    state: str = "yaw_rate"
    amplitude: float = 0.0
    onset: float = 5.0
    tau: float = 0.5
    turbulence: float = 0.0


@dataclass(frozen=True)
class EmulatorModel:
    """What the emulator adds to the ideal plant: sensor noise, quantisation, delay, a fan."""

    noise: tuple[float, ...]
    quantisation: tuple[float, ...]
    delay: float = 0.0
    substep: float = 1e-4
    fan: Fan = field(default_factory=Fan)
    seed: int = 0


@dataclass(frozen=True)
class RigConfig:
    """The validated ``[rig]`` table.

    Attributes
    ----------
    connect : str
        Default link for ``rig run`` (a device path, a pyserial URL or ``udp://host:port``); may be empty.
    baud : int
    rate : float
        Loop rate [Hz]; the period is 1/rate.
    duration : float
        Default run length [s] once armed.
    arm_after : int
        Consecutive valid frames before DISARMED -> ARMED.
    silent_ticks : int
        k: no valid frame for k periods -> FAULT.
    max_bad_frames : int
        Bad frames in a row -> FAULT.
    max_missed_ticks : int
        Overrun budget: late ticks skipped in a run before FAULT.
    stop_hold : float
        Seconds the safe command keeps streaming after a stop, before the runner exits.
    device_watchdog : float
        The device's command watchdog [s] (the emulator's; a real device has its own).
    align : float
        Tick phase after a frame's arrival, as a fraction of the period.
    rehearse : bool
        Run each tick once on a copy of its arrays in the spin window before the deadline, so the
        real tick finds its code and data in the caches (:meth:`risefly.rig.loop.RigLoop.rehearse`).
    measurements, commands : tuple of Channel
    emulator : EmulatorModel
    """

    connect: str
    baud: int
    rate: float
    duration: float
    arm_after: int
    silent_ticks: int
    max_bad_frames: int
    max_missed_ticks: int
    stop_hold: float
    device_watchdog: float
    align: float
    rehearse: bool
    measurements: tuple[Channel, ...]
    commands: tuple[Channel, ...]
    emulator: EmulatorModel

    @property
    def period(self) -> float:
        """Loop period [s]."""
        return 1.0 / self.rate

    def in_plant_order(self, plant: Any) -> tuple[np.ndarray, np.ndarray]:
        """Wire position of each plant output and of each plant input (index arrays)."""
        meas = [c.name for c in self.measurements]
        cmds = [c.name for c in self.commands]
        return np.array([meas.index(n) for n in plant.outputs]), np.array([cmds.index(n) for n in plant.inputs])


def _num(val: Any, where: str, *, positive: bool = False, integer: bool = False, allow_inf: bool = False) -> float:
    if isinstance(val, bool) or not isinstance(val, int | float):
        raise InputError(f"[rig] {where} must be a number, got {val!r}")
    if math.isnan(val) or (math.isinf(val) and not allow_inf):
        raise InputError(f"[rig] {where} must be finite, got {val}")
    if integer and (not float(val).is_integer()):
        raise InputError(f"[rig] {where} must be a whole number, got {val}")
    if positive and val <= 0:
        raise InputError(f"[rig] {where} must be > 0, got {val}")
    return float(val)


def _table(val: Any, where: str, keys: set[str]) -> dict[str, Any]:
    if not isinstance(val, Mapping):
        raise InputError(f"[rig] {where} must be a table")
    unknown = set(val) - keys
    if unknown:
        raise InputError(
            f"[rig] {where}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(keys))}"
        )
    return dict(val)


def _channels(spec: Any, names: tuple[str, ...], units: tuple[str, ...], what: str) -> tuple[Channel, ...]:
    key = "measurements" if what == "output" else "commands"
    if spec is None:
        raise InputError(f"[rig] needs [[rig.{key}]], one per plant {what} ({', '.join(names)})")
    if not isinstance(spec, list):
        raise InputError(f"[rig] {key} must be an array of tables ([[rig.{key}]])")
    if len(spec) != len(names):
        raise InputError(
            f"[rig] has {len(spec)} {key} but the plant has {len(names)} {what}s ({', '.join(names)}): give one each"
        )
    out = []
    seen: set[str] = set()
    for i, raw in enumerate(spec):
        where = f"{key}[{i}]"
        ch = _table(raw, where, _MEAS_KEYS if what == "output" else _CMD_KEYS)
        name = ch.get("name")
        if name not in names:
            raise InputError(f"[rig] {where}.name {name!r} is not a plant {what}; use one of {', '.join(names)}")
        if name in seen:
            raise InputError(f"[rig] {where}.name {name!r} appears twice; each plant {what} once")
        seen.add(name)
        scale = _num(ch.get("scale", 1.0), f"{where}.scale")
        if scale == 0.0:
            raise InputError(f"[rig] {where}.scale must be non-zero")
        offset = _num(ch.get("offset", 0.0), f"{where}.offset")
        unit = str(ch.get("unit", units[names.index(name)]))
        if what == "output":
            rng = ch.get("range")
            if not isinstance(rng, list) or len(rng) != 2:
                raise InputError(f"[rig] {where}.range must be [low, high] in {unit}")
            low, high = (_num(v, f"{where}.range", allow_inf=True) for v in rng)
            if not low < high:
                raise InputError(f"[rig] {where}.range must have low < high, got {rng}")
            out.append(Channel(name, unit, scale, offset, low, high))
        else:
            if "limit" not in ch:
                raise InputError(f"[rig] {where}.limit is required: |{name}| <= limit in {unit}")
            limit = _num(ch["limit"], f"{where}.limit", positive=True)
            rate = _num(ch.get("rate_limit", math.inf), f"{where}.rate_limit", positive=True, allow_inf=True)
            safe = _num(ch.get("safe", 0.0), f"{where}.safe")
            if abs(safe) > limit:
                raise InputError(
                    f"[rig] {where}.safe = {safe:g} {unit} is outside the command limits +-{limit:g}: "
                    "the safe command must be one the actuator can take"
                )
            out.append(Channel(name, unit, scale, offset, -limit, limit, rate, safe))
    return tuple(out)


def _per_channel(val: Any, m: int, where: str) -> tuple[float, ...]:
    vals = val if isinstance(val, list) else [val] * m
    if len(vals) != m:
        raise InputError(f"[rig] emulator.{where} needs {m} values (one per measurement) or one for all")
    out = tuple(_num(v, f"emulator.{where}") for v in vals)
    if any(v < 0 for v in out):
        raise InputError(f"[rig] emulator.{where} must be >= 0")
    return out


def _emulator(spec: Any, m: int, states: tuple[str, ...]) -> EmulatorModel:
    e = _table(spec or {}, "emulator", _EMU_KEYS)
    fan_spec = _table(e.get("fan", {}), "emulator.fan", _FAN_KEYS)
    fan = Fan(
        state=str(fan_spec.get("state", "yaw_rate" if "yaw_rate" in states else states[-1])),
        amplitude=_num(fan_spec.get("amplitude", 0.0), "emulator.fan.amplitude"),
        onset=_num(fan_spec.get("onset", 5.0), "emulator.fan.onset"),
        tau=_num(fan_spec.get("tau", 0.5), "emulator.fan.tau", positive=True),
        turbulence=_num(fan_spec.get("turbulence", 0.0), "emulator.fan.turbulence"),
    )
    if fan.state not in states:
        raise InputError(f"[rig] emulator.fan.state {fan.state!r} is not a plant state; use one of {', '.join(states)}")
    delay = _num(e.get("delay", 0.0), "emulator.delay")
    if delay < 0:
        raise InputError("[rig] emulator.delay must be >= 0")
    return EmulatorModel(
        noise=_per_channel(e.get("noise", 0.0), m, "noise"),
        quantisation=_per_channel(e.get("quantisation", 0.0), m, "quantisation"),
        delay=delay,
        substep=_num(e.get("substep", 1e-4), "emulator.substep", positive=True),
        fan=fan,
        seed=int(_num(e.get("seed", 0), "emulator.seed", integer=True)),
    )


def _count(t: dict[str, Any], key: str, default: int, minimum: int = 1) -> int:
    val = int(_num(t.get(key, default), key, integer=True))
    if val < minimum:
        raise InputError(f"[rig] {key} must be >= {minimum}, got {val}")
    return val


def parse_rig(spec: Any, plant: Any) -> RigConfig:
    """Validate the ``[rig]`` table of a scenario for ``plant``.

    Parameters
    ----------
    spec : mapping or None
        The table as read from TOML.
    plant : Plant
        The scenario's plant (channel names are its outputs and inputs).

    Returns
    -------
    RigConfig
    """
    if spec is None:
        raise InputError("the scenario has no [rig] table: add one (see the shipped twin_rotor_rig scenario)")
    t = _table(spec, "table", _RIG_KEYS)
    rate = _num(t.get("rate", 500.0), "rate", positive=True)
    baud = int(_num(t.get("baud", 921600), "baud", positive=True, integer=True))
    meas = _channels(t.get("measurements"), plant.outputs, plant.output_units, "output")
    cmds = _channels(t.get("commands"), plant.inputs, plant.input_units, "input")
    bits = 10 * frame_size(max(len(meas), len(cmds))) * rate
    if bits > baud:
        raise InputError(
            f"[rig] baud {baud} cannot carry {rate:g} frames/s of {frame_size(len(meas))} bytes ({bits:.0f} bit/s "
            "with 8N1 framing): raise baud or lower rate"
        )
    align = _num(t.get("align", 0.2), "align")
    if not 0.0 <= align < 1.0:
        raise InputError(f"[rig] align must be in [0, 1) (a fraction of the period), got {align}")
    watchdog = _num(t.get("device_watchdog", 0.1), "device_watchdog", positive=True)
    stop_hold = _num(t.get("stop_hold", 0.1), "stop_hold")
    if stop_hold < 0:
        raise InputError("[rig] stop_hold must be >= 0")
    connect = t.get("connect", "")
    if not isinstance(connect, str):
        raise InputError("[rig] connect must be a string (a device path, a pyserial URL or udp://host:port)")
    rehearse = t.get("rehearse", True)
    if not isinstance(rehearse, bool):
        raise InputError(f"[rig] rehearse must be true or false, got {rehearse!r}")
    link_address(connect, "[rig] connect", resolve=False)  # the host resolves when rig run opens the link
    return RigConfig(
        connect=connect,
        baud=baud,
        rate=rate,
        duration=_num(t.get("duration", 20.0), "duration", positive=True),
        arm_after=_count(t, "arm_after", 50),
        silent_ticks=_count(t, "silent_ticks", 5),
        max_bad_frames=_count(t, "max_bad_frames", 3),
        max_missed_ticks=_count(t, "max_missed_ticks", 50, 0),
        stop_hold=stop_hold,
        device_watchdog=watchdog,
        align=align,
        rehearse=rehearse,
        measurements=meas,
        commands=cmds,
        emulator=_emulator(t.get("emulator"), len(meas), plant.states),
    )


def load_rig(source: str, overrides: Mapping[str, Any] | None = None) -> tuple[Any, RigConfig]:
    """Load a scenario and its ``[rig]`` table; ``overrides`` may hold a ``rig`` sub-table.

    Returns
    -------
    (Scenario, RigConfig)
    """
    from risefly.scenario import load_scenario

    scen = load_scenario(source, overrides)
    return scen, parse_rig(scen.data.get("rig"), scen.plant)
