"""A JSBSim aircraft as a black-box plant: trimmed, stepped at the controller rate from Python.

The controller sees deviations from trim: y = [pitch_rate, velocity, roll_rate, yaw_rate] minus
their trimmed values (rad/s, true airspeed in m/s), and commands u = [elevator, throttle, aileron,
rudder] as JSBSim's normalised commands minus their trimmed values. JSBSim's own trim puts the
elevator trim into ``fcs/pitch-trim-cmd-norm`` and leaves the others in the command properties;
both are read after ``simulation/do_simple_trim``. The command ranges ([-1, 1] for surfaces,
[0, 1] for the throttle) become symmetric actuator limits around trim: +-min(upper - trim,
trim - lower), so that a command never leaves the range (rate limits: JSBSim's own actuators).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from risefly.errors import InputError, RiseflyError

FT = 0.3048  # m per ft
KT = 0.514444  # m/s per kt

#: risefly name -> (JSBSim property, scale to SI, unit) of the outputs the controller may track.
OUTPUTS: dict[str, tuple[str, float, str]] = {
    "pitch_rate": ("velocities/q-rad_sec", 1.0, "rad/s"),
    "velocity": ("velocities/vt-fps", FT, "m/s"),
    "roll_rate": ("velocities/p-rad_sec", 1.0, "rad/s"),
    "yaw_rate": ("velocities/r-rad_sec", 1.0, "rad/s"),
    "angle_of_attack": ("aero/alpha-rad", 1.0, "rad"),
    "sideslip": ("aero/beta-rad", 1.0, "rad"),
    "pitch_angle": ("attitude/theta-rad", 1.0, "rad"),
    "bank_angle": ("attitude/phi-rad", 1.0, "rad"),
}

#: risefly name -> (command property, lower, upper) of the inputs.
INPUTS: dict[str, tuple[str, float, float]] = {
    "elevator": ("fcs/elevator-cmd-norm", -1.0, 1.0),
    "throttle": ("fcs/throttle-cmd-norm", 0.0, 1.0),
    "aileron": ("fcs/aileron-cmd-norm", -1.0, 1.0),
    "rudder": ("fcs/rudder-cmd-norm", -1.0, 1.0),
}

#: What the applied surfaces/attitude look like, recorded for the figures.
OBSERVED = {
    "altitude": ("position/h-sl-ft", FT),
    "pitch_angle": ("attitude/theta-rad", 1.0),
    "bank_angle": ("attitude/phi-rad", 1.0),
    "heading": ("attitude/psi-rad", 1.0),
    "elevator_pos": ("fcs/elevator-pos-norm", 1.0),
    "aileron_pos": ("fcs/left-aileron-pos-norm", 1.0),
    "rudder_pos": ("fcs/rudder-pos-norm", 1.0),
}

DEFAULT_OUTPUTS = ("pitch_rate", "velocity", "roll_rate", "yaw_rate")
DEFAULT_INPUTS = ("elevator", "throttle", "aileron", "rudder")


def jsbsim_root() -> Path:
    """The JSBSim data directory shipped with the ``jsbsim`` package (aircraft, engine, systems)."""
    import jsbsim

    return Path(jsbsim.get_default_root_dir())


def bundled_aircraft() -> list[str]:
    """Names of the aircraft shipped with the ``jsbsim`` package."""
    root = jsbsim_root() / "aircraft"
    return sorted(p.name for p in root.iterdir() if (p / f"{p.name}.xml").exists())


@dataclass(frozen=True)
class FlightCondition:
    """Where the aircraft is trimmed: altitude [ft], true airspeed [kt], heading [deg]."""

    altitude_ft: float = 4000.0
    airspeed_kt: float = 100.0
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("altitude_ft", "airspeed_kt", "heading_deg"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise InputError(f"{name} must be finite, got {v}")
        if self.airspeed_kt <= 0:
            raise InputError(f"airspeed must be positive, got {self.airspeed_kt} kt")
        if self.altitude_ft < 0:
            raise InputError(f"altitude must be >= 0 ft, got {self.altitude_ft}")


#: Milspec turbulence level -> (JSBSim severity index, wind speed at 20 ft AGL [ft/s]).
TURBULENCE = {"none": (0, 0.0), "light": (3, 25.0), "moderate": (4, 50.0), "severe": (6, 75.0)}


@dataclass(frozen=True)
class Disturbances:
    """Optional atmosphere: steady wind, JSBSim's cosine gust and Milspec turbulence.

    Attributes
    ----------
    wind_kt : (north, east, down) steady wind [kt]
    gust_fps : float
        Magnitude of JSBSim's cosine gust [ft/s] (0: none), body-frame vertical.
    gust_start_s : float
        When the gust starts [s].
    turbulence : str
        ``none``, ``light``, ``moderate`` or ``severe`` (Milspec Dryden/Tustin, turb-type 3).
    """

    wind_kt: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_fps: float = 0.0
    gust_start_s: float = 5.0
    turbulence: str = "none"

    def __post_init__(self) -> None:
        if self.turbulence not in TURBULENCE:
            raise InputError(f"turbulence must be one of {', '.join(TURBULENCE)}, got {self.turbulence!r}")


class JSBSimPlant:
    """A bundled JSBSim aircraft, trimmed at a flight condition, stepped sample by sample.

    Parameters
    ----------
    aircraft : str
        A bundled aircraft name (``c172p``, ``c310``, ``pa28``, ``J3Cub``, ...).
    condition : FlightCondition
    control_rate_hz : float
        Controller sample rate (default 100 Hz).
    substeps : int
        JSBSim steps per control sample (JSBSim runs at ``control_rate_hz * substeps``).
    outputs, inputs : tuple of str
        Tracked outputs (keys of :data:`OUTPUTS`) and commanded inputs (keys of :data:`INPUTS`).
    disturbances : Disturbances, optional
    """

    def __init__(
        self,
        aircraft: str,
        condition: FlightCondition | None = None,
        control_rate_hz: float = 100.0,
        substeps: int = 10,
        outputs: tuple[str, ...] = DEFAULT_OUTPUTS,
        inputs: tuple[str, ...] = DEFAULT_INPUTS,
        disturbances: Disturbances | None = None,
    ) -> None:
        import jsbsim

        self.aircraft = str(aircraft)
        self.condition = condition or FlightCondition()
        if not (math.isfinite(control_rate_hz) and control_rate_hz > 0):
            raise InputError(f"control rate must be a positive number of Hz, got {control_rate_hz}")
        if int(substeps) != substeps or substeps < 1:
            raise InputError(f"substeps must be a positive integer, got {substeps}")
        for name in outputs:
            if name not in OUTPUTS:
                raise InputError(f"unknown output {name!r}; use some of {', '.join(OUTPUTS)}")
        for name in inputs:
            if name not in INPUTS:
                raise InputError(f"unknown input {name!r}; use some of {', '.join(INPUTS)}")
        if len(outputs) != len(inputs):
            raise InputError(f"{len(outputs)} outputs but {len(inputs)} inputs: the controllers need as many of each")
        self.outputs, self.inputs = tuple(outputs), tuple(inputs)
        self.dt = 1.0 / control_rate_hz
        self.substeps = int(substeps)
        self.disturbances = disturbances or Disturbances()
        known = bundled_aircraft()
        if self.aircraft not in known:
            raise InputError(f"unknown aircraft {self.aircraft!r}; bundled with jsbsim: {', '.join(known)}")
        self.fdm = _quiet(lambda: jsbsim.FGFDMExec(str(jsbsim_root())))  # its banner goes to stdout
        self.fdm.set_debug_level(0)
        if not _quiet(lambda: self.fdm.load_model(self.aircraft)):
            raise InputError(f"JSBSim could not load aircraft {self.aircraft!r}")
        if "throttle" in self.inputs and self.fdm.get_propulsion().get_num_engines() == 0:
            raise InputError(
                f"aircraft {self.aircraft} has no engine, so no throttle control (a glider); "
                f"the controllers need every one of {', '.join(self.inputs)}: choose another aircraft"
            )
        self.fdm.set_dt(self.dt / self.substeps)
        self.y_trim = np.zeros(len(self.outputs))
        self.u_trim = np.zeros(len(self.inputs))
        self.trim_report: dict[str, Any] = {}
        self.t = 0.0
        self._gust_started = False

    # ------------------------------------------------------------------ set-up
    def trim(self) -> dict[str, Any]:
        """Set the initial condition, start the engines and trim (``simulation/do_simple_trim``).

        Returns
        -------
        dict
            The trimmed commands, outputs, angle of attack and pitch trim.

        Raises
        ------
        RiseflyError
            When JSBSim's trim does not converge (exit code 1).
        """
        import jsbsim

        fdm, c = self.fdm, self.condition
        fdm["ic/h-sl-ft"] = c.altitude_ft
        fdm["ic/vt-kts"] = c.airspeed_kt
        fdm["ic/psi-true-deg"] = c.heading_deg
        fdm["ic/gamma-deg"] = 0.0
        try:
            _quiet(fdm.run_ic)
            fdm["propulsion/set-running"] = -1
            _quiet(lambda: fdm.__setitem__("simulation/do_simple_trim", 1))
        except jsbsim.TrimFailureError:
            raise RiseflyError(
                f"JSBSim could not trim {self.aircraft} at {c.altitude_ft:g} ft, {c.airspeed_kt:g} kt; "
                "try another --airspeed or --altitude"
            ) from None
        except RuntimeError as exc:  # JSBSim's own errors (e.g. a model that needs FlightGear properties)
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RiseflyError(f"JSBSim could not initialise {self.aircraft}: {first}") from None
        self.u_trim = np.array([fdm[INPUTS[n][0]] for n in self.inputs])
        self.y_trim = self._raw_outputs()
        self.t = 0.0
        self.trim_report = {
            "altitude_ft": c.altitude_ft,
            "airspeed_kt": c.airspeed_kt,
            "heading_deg": c.heading_deg,
            "commands": {n: float(v) for n, v in zip(self.inputs, self.u_trim, strict=True)},
            "pitch_trim_cmd_norm": float(fdm["fcs/pitch-trim-cmd-norm"]),
            "outputs": {n: float(v) for n, v in zip(self.outputs, self.y_trim, strict=True)},
            "alpha_deg": math.degrees(fdm["aero/alpha-rad"]),
        }
        return self.trim_report

    def limits(self) -> np.ndarray:
        """Symmetric deviation limits around trim for each input (stay inside the command range)."""
        out = []
        for name, trim in zip(self.inputs, self.u_trim, strict=True):
            _, lo, hi = INPUTS[name]
            out.append(max(0.0, min(hi - trim, trim - lo)))
        return np.array(out)

    def start_disturbances(self) -> None:
        """Switch on the wind and turbulence (the aircraft is trimmed and linearised in still air).

        Called once, after the last trim: JSBSim's trim and linearisation do not converge in
        turbulence.
        """
        d, fdm = self.disturbances, self.fdm
        north, east, down = (v / FT * KT for v in d.wind_kt)  # kt -> ft/s
        fdm["atmosphere/wind-north-fps"] = north
        fdm["atmosphere/wind-east-fps"] = east
        fdm["atmosphere/wind-down-fps"] = down
        if d.turbulence != "none":
            fdm["atmosphere/turb-type"] = 3
            severity, wind20 = TURBULENCE[d.turbulence]
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = wind20
            fdm["atmosphere/turbulence/milspec/severity"] = severity
        self._gust_started = False

    # ------------------------------------------------------------------ stepping
    def _raw_outputs(self) -> np.ndarray:
        return np.array([self.fdm[OUTPUTS[n][0]] * OUTPUTS[n][1] for n in self.outputs])

    def outputs_now(self) -> np.ndarray:
        """Y - y_trim at the current time (SI units)."""
        return self._raw_outputs() - self.y_trim

    def observe(self) -> dict[str, float]:
        """Attitude, altitude and surface positions now (for the record and figures)."""
        return {k: self.fdm[p] * s for k, (p, s) in OBSERVED.items()}

    def step(self, u: np.ndarray) -> None:
        """Hold the deviation command ``u`` (added to trim) for one control sample."""
        fdm = self.fdm
        for name, trim, value in zip(self.inputs, self.u_trim, u, strict=True):
            fdm[INPUTS[name][0]] = trim + value
        d = self.disturbances
        if d.gust_fps and not self._gust_started and self.t >= d.gust_start_s:
            fdm["atmosphere/cosine-gust/startup-duration-sec"] = 0.5
            fdm["atmosphere/cosine-gust/steady-duration-sec"] = 1.0
            fdm["atmosphere/cosine-gust/end-duration-sec"] = 0.5
            fdm["atmosphere/cosine-gust/magnitude-ft_sec"] = d.gust_fps
            fdm["atmosphere/cosine-gust/frame"] = 2  # body frame
            fdm["atmosphere/cosine-gust/Z-velocity-ft_sec"] = 1.0
            fdm["atmosphere/cosine-gust/start"] = 1
            self._gust_started = True
        for _ in range(self.substeps):
            fdm.run()
        self.t += self.dt


def flush_native_stdout() -> None:
    """Flush the C stdio buffers (JSBSim's std::cout goes through them) into the current fd 1."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C runtime reachable: nothing buffered we could flush
        pass


def _quiet(fn):
    """Run ``fn`` with JSBSim's console chatter (written to fd 1 by C++) sent to /dev/null."""
    import contextlib
    import io
    import sys

    sys.stdout.flush()
    flush_native_stdout()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(io.StringIO()):
            # fd 1 for C++ writes, sys.stdout for what the binding routes through Python
            os.dup2(null.fileno(), 1)
            try:
                return fn()
            finally:
                flush_native_stdout()  # what fn buffered goes to /dev/null too
    finally:
        os.dup2(saved, 1)
        os.close(saved)
