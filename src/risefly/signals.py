"""Reference input signals u_m(t): vectorised, composable, and loadable from scenario data.

Each signal maps an array of times to an array of values of the same shape, so the engine can
sample a whole run at once before its compiled loop starts (any user callable therefore works in
the compiled engine too). Signals add: ``Pulse(...) + Sine(...)``.

Conventions (decided here, the thesis does not state them): the unit step is 1 at t >= t0, so
``u_s(t - t0)`` switches *on* at t0 and a window ``[u_s(t-a) - u_s(t-b)]`` is on for a <= t < b;
``Sine`` uses absolute time, ``0.2 sin(t)[u_s(t-6) - u_s(t-10)]`` in (3.28) is
``Sine(0.2, omega=1, start=6, stop=10)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from risefly.errors import InputError


class Signal:
    """A scalar function of time, evaluated on arrays."""

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Evaluate the signal at times ``t`` (any shape); returns float64 of the same shape."""
        raise NotImplementedError

    def __add__(self, other: Signal) -> Signal:
        return Sum((self, other))


def _window(t: np.ndarray, start: float, stop: float) -> np.ndarray:
    return ((t >= start) & (t < stop)).astype(float)


@dataclass(frozen=True)
class Constant(Signal):
    """u(t) = value."""

    value: float = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        return np.full(np.shape(t), float(self.value))


@dataclass(frozen=True)
class Step(Signal):
    """u(t) = amplitude * u_s(t - time)."""

    amplitude: float = 1.0
    time: float = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        return self.amplitude * (np.asarray(t) >= self.time)


@dataclass(frozen=True)
class Pulse(Signal):
    """u(t) = amplitude * [u_s(t - start) - u_s(t - stop)] (on for start <= t < stop)."""

    amplitude: float = 1.0
    start: float = 0.0
    stop: float = 1.0

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        return self.amplitude * _window(np.asarray(t), self.start, self.stop)


@dataclass(frozen=True)
class Doublet(Signal):
    """+amplitude for ``width`` seconds from ``start``, then -amplitude for ``width`` seconds."""

    amplitude: float = 1.0
    start: float = 0.0
    width: float = 1.0

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        t = np.asarray(t)
        mid = self.start + self.width
        return self.amplitude * (_window(t, self.start, mid) - _window(t, mid, mid + self.width))


@dataclass(frozen=True)
class Sine(Signal):
    """u(t) = amplitude * sin(omega t + phase) + offset on start <= t < stop (absolute time)."""

    amplitude: float = 1.0
    omega: float = 1.0
    phase: float = 0.0
    offset: float = 0.0
    start: float = -math.inf
    stop: float = math.inf

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape)
        on = (t >= self.start) & (t < self.stop)
        ts = t[on]  # evaluate sin only inside the window
        out[on] = self.amplitude * np.sin(self.omega * ts + self.phase) + self.offset
        return out


@dataclass(frozen=True)
class Chirp(Signal):
    """Linear chirp from f0 to f1 [Hz] over start..stop: amplitude * sin(2 pi (f0 s + (f1-f0) s^2/(2T)))."""

    amplitude: float = 1.0
    f0: float = 0.1
    f1: float = 2.0
    start: float = 0.0
    stop: float = 10.0

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        t = np.asarray(t, dtype=float)
        s = t - self.start
        span = max(self.stop - self.start, 1e-12)
        phase = 2 * np.pi * (self.f0 * s + 0.5 * (self.f1 - self.f0) * s * s / span)
        return self.amplitude * np.sin(phase) * _window(t, self.start, self.stop)


@dataclass(frozen=True)
class Sum(Signal):
    """The sum of several signals."""

    terms: tuple[Signal, ...] = field(default_factory=tuple)

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        out = np.zeros(np.shape(t))
        for term in self.terms:
            out = out + term(t)
        return out


@dataclass(frozen=True)
class FromCallable(Signal):
    """Wrap a user function ``fn(t) -> value``; vectorised if it accepts arrays, else looped."""

    fn: Callable[[Any], Any]

    def __call__(self, t: np.ndarray) -> np.ndarray:  # noqa: D102
        t = np.asarray(t, dtype=float)
        try:
            out = np.asarray(self.fn(t), dtype=float)
            if out.shape == t.shape:
                return out
        except (TypeError, ValueError):
            pass
        return np.vectorize(lambda s: float(self.fn(float(s))), otypes=[float])(t)


_KINDS: dict[str, type[Signal]] = {
    "constant": Constant,
    "step": Step,
    "pulse": Pulse,
    "doublet": Doublet,
    "sine": Sine,
    "chirp": Chirp,
}


def signal_from_spec(spec: object, where: str = "signal") -> Signal:
    """Build a signal from scenario data.

    Parameters
    ----------
    spec : float, dict, list of dict, or callable
        A number is a constant; a dict has ``type`` (constant, step, pulse, doublet, sine, chirp)
        and that type's fields; a list is a sum; a callable is wrapped.
    where : str
        Location used in error messages.

    Returns
    -------
    Signal
    """
    if isinstance(spec, Signal):
        return spec
    if isinstance(spec, bool):
        raise InputError(f"{where}: expected a number or a signal table, got {spec!r}")
    if isinstance(spec, int | float):
        if not math.isfinite(spec):
            raise InputError(f"{where}: value must be finite, got {spec}")
        return Constant(float(spec))
    if callable(spec):
        return FromCallable(spec)
    if isinstance(spec, list | tuple):
        return Sum(tuple(signal_from_spec(s, f"{where}, term {i + 1}") for i, s in enumerate(spec)))
    if isinstance(spec, Mapping):
        fields = dict(spec)
        kind = str(fields.pop("type", "")).lower()
        if kind not in _KINDS:
            raise InputError(f"{where}: unknown signal type {kind!r}; use one of {', '.join(_KINDS)}")
        cls = _KINDS[kind]
        allowed = set(cls.__dataclass_fields__)
        unknown = set(fields) - allowed
        if unknown:
            raise InputError(
                f"{where}: {kind} has no field(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(allowed))}"
            )
        for key, val in fields.items():
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise InputError(f"{where}.{key} must be a number, got {val!r}")
            if math.isnan(val):
                raise InputError(f"{where}.{key} is NaN")
        return cls(**{k: float(v) for k, v in fields.items()})
    raise InputError(f"{where}: expected a number, a signal table or a list of them, got {spec!r}")


def sample_signals(signals: tuple[Signal, ...], t: np.ndarray) -> np.ndarray:
    """Evaluate one signal per channel on the times ``t``; returns shape ``(len(t), len(signals))``."""
    out = np.empty((t.size, len(signals)))
    for j, sig in enumerate(signals):
        out[:, j] = sig(t)
    if not np.all(np.isfinite(out)):
        j = int(np.argmax(~np.all(np.isfinite(out), axis=0)))
        raise InputError(f"reference input channel {j + 1} gives NaN or Inf: fix that signal")
    return out
