"""The linear part of each sampled controller, as the kernels compute it (for :mod:`.sampled`).

Each builder returns the :class:`~risefly.preflight.sampled.LinearLaw` of the kernel with e as
input (y_m, the reference signals and the Sgn/tanh integral are exogenous or bounded and left
out), and the per-channel gains (k_p, k_h) on e_i used by the scalar criterion:

- robust family (3.16)-(3.18), (4.19), (5.5), (6.5): k_p = K_i (+ (R^-1)_ii for the robust optimal
  law), k_h = K_i Lambda_i; the learning feed-forward of the adaptive and NN laws acts one sample
  late (no gain on e_k) and is left out, its integral-gain bound Gamma |Y|^2 reported; the
  self-tuning law at its ceiling K_max where one is set, else at K(0);
- pid: k_p = Kp_i plus the derivative's gain at the Nyquist frequency, 2 Kd_i / (2 tau_d + dt)
  (backward difference filtered by v += dt/(tau_d + dt)(raw - v): at z = -1 raw = -2 e / dt and the
  filter passes a / (2 - a) of it), k_h = Ki_i;
- mackunis2009 (3.35): u = s/(s + alpha) of Omega_hat^-1 (k_s + 1)(e ...): k_p = (k_s,i + 1) times
  (Omega Omega_hat^-1)_ii / Omega_ii, k_h = k_p alpha_i;
- lqr: state feedback (no per-channel number; the whole-loop matrix only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from risefly.controllers import Controller
from risefly.preflight.sampled import LinearLaw


@dataclass(frozen=True)
class ChannelGains:
    """Per-channel gains on e_i and the name of the gain a user turns to change k_p."""

    k_p: np.ndarray
    k_h: np.ndarray
    knob: str  # "K", "Kp", "k_s" or "" (no per-channel knob)
    knob_value: np.ndarray  # the knob's current value per channel
    offset: np.ndarray  # k_p = scale * knob_value + offset (R^-1, the PID derivative, k_s + 1)
    note: str = ""


def _robust_K(ctrl: Controller) -> tuple[np.ndarray, str]:
    K = np.asarray(ctrl.K, dtype=float)  # type: ignore[attr-defined]
    if ctrl.name == "robust_selftuning":
        K_max = np.asarray(ctrl.K_max, dtype=float)  # type: ignore[attr-defined]
        if np.all(np.isfinite(K_max)):
            return K_max, "at its ceiling K_max (the self-tuning law can raise K up to it)"
        return K, "at K(0): the self-tuning law raises K during the run; set K_max to bound it"
    return K, ""


def learning_gain(ctrl: Controller, feature_power: float) -> np.ndarray:
    """Upper bound of the learning feed-forward's integral gain Gamma |Y_i|^2 per channel (0 if none).

    ``feature_power`` is the largest |Sigma|^2 of the regressor (5.19) along the reference (the
    NN's tanh features are bounded by 1 each, so it uses 3n instead).
    """
    m = ctrl.m
    if ctrl.name == "nn_robust":
        return np.full(m, float(ctrl.k_n) * 3 * ctrl.n)  # type: ignore[attr-defined]
    if ctrl.name == "robust_adaptive":
        rows = np.bincount([p[0] for p in ctrl.paths], minlength=m)  # type: ignore[attr-defined]
        return float(np.max(ctrl.Gamma)) * rows * feature_power  # type: ignore[attr-defined]
    return np.zeros(m)


def channel_gains(ctrl: Controller, dt: float, feature_power: float = 0.0) -> ChannelGains | None:
    """The per-channel (k_p, k_h) of ``ctrl`` (None for state feedback, the LQR oracle)."""
    m = ctrl.m
    if hasattr(ctrl, "Lambda") and hasattr(ctrl, "K"):
        K, note = _robust_K(ctrl)
        lam = np.asarray(ctrl.Lambda, dtype=float)  # type: ignore[attr-defined]
        Q = getattr(ctrl, "Q", None)
        offset = np.diag(Q).copy() if Q is not None else np.zeros(m)
        kI = learning_gain(ctrl, feature_power)
        if np.any(kI):
            note = (note + "; " if note else "") + (
                "the learning feed-forward is left out: it acts one sample late, with an integral gain "
                f"Gamma |Y|^2 up to {float(np.max(kI)):.3g} that varies with the reference"
            )
        return ChannelGains(K + offset, K * lam, "K", K, offset, note)
    if ctrl.name == "pid":
        deriv = 2.0 * ctrl.Kd / (2.0 * ctrl.tau_d + dt)  # type: ignore[attr-defined]
        return ChannelGains(ctrl.Kp + deriv, ctrl.Ki.copy(), "Kp", ctrl.Kp.copy(), deriv)  # type: ignore[attr-defined]
    if ctrl.name == "mackunis2009":
        ks1 = ctrl.k_s + 1.0  # type: ignore[attr-defined]
        return ChannelGains(ks1, ks1 * ctrl.alpha, "k_s", ctrl.k_s.copy(), np.ones(m))  # type: ignore[attr-defined]
    return None


def linear_law(
    ctrl: Controller, dt: float, feature_power: float = 0.0, knob_scale: np.ndarray | None = None
) -> LinearLaw:
    """The controller's linear part with e as input; ``knob_scale`` multiplies its gain knob per channel.

    Raises ``NotImplementedError`` for a controller this module does not know.
    """
    m = ctrl.m
    scale = np.ones(m) if knob_scale is None else np.asarray(knob_scale, dtype=float)
    eye, zero = np.eye(m), np.zeros((m, m))
    if hasattr(ctrl, "Lambda") and hasattr(ctrl, "K"):
        D = np.diag(np.asarray(ctrl.D, dtype=float))  # type: ignore[attr-defined]
        K = _robust_K(ctrl)[0] * scale
        lam = np.asarray(ctrl.Lambda, dtype=float)  # type: ignore[attr-defined]
        Q = getattr(ctrl, "Q", None)
        Kp = np.diag(K) + (Q if Q is not None else zero)
        # states h: h_{k+1} = h + dt e;  u = -D (Kp e + K Lambda h)  (learning feed-forward left out)
        return LinearLaw(eye.copy(), dt * eye, -D @ np.diag(K * lam), -D @ Kp)
    if ctrl.name == "pid":
        D = np.diag(ctrl.D)  # type: ignore[attr-defined]
        Kp, Ki, Kd = ctrl.Kp * scale, ctrl.Ki, ctrl.Kd  # type: ignore[attr-defined]
        a = dt / (ctrl.tau_d + dt)  # type: ignore[attr-defined]
        # states [I, y_prev, v_prev]; with y = e (y_m exogenous): v = (1-a) v_prev - a (e - y_prev)/dt
        v_s = np.hstack((zero, a / dt * eye, (1 - a) * eye))
        v_e = -a / dt * eye
        Ac = np.vstack((np.hstack((eye, zero, zero)), np.zeros((m, 3 * m)), v_s))
        Bc = np.vstack((-dt * np.diag(Ki), eye, v_e))
        Cc = D @ (np.hstack((eye, zero, zero)) + np.diag(Kd) @ v_s)
        Dc = D @ (-np.diag(Kp) + np.diag(Kd) @ v_e)
        return LinearLaw(Ac, Bc, Cc, Dc)
    if ctrl.name == "mackunis2009":
        Oi = np.linalg.inv(ctrl.Omega_hat)  # type: ignore[attr-defined]
        ks1 = np.diag((ctrl.k_s * scale) + 1.0)  # type: ignore[attr-defined]
        al = np.diag(ctrl.alpha)  # type: ignore[attr-defined]
        # e_M = -e; u = -alpha Iu + Oi (ks1 e_M + Iy); Iu' = Iu + dt u; Iy' = Iy + dt alpha ks1 e_M
        Cc = np.hstack((-al, Oi))
        Dc = -Oi @ ks1
        Ac = np.vstack((np.hstack((eye, zero)) + dt * Cc, np.hstack((zero, eye))))
        Bc = np.vstack((dt * Dc, -dt * al @ ks1))
        return LinearLaw(Ac, Bc, Cc, Dc)
    if ctrl.name == "lqr":
        # u = -Kx x - Kxi xi (the feed-forward is exogenous), xi_{k+1} = xi + dt e
        return LinearLaw(eye, dt * eye, -ctrl.Kxi, zero, -ctrl.Kx)  # type: ignore[attr-defined]
    raise NotImplementedError(ctrl.name)
