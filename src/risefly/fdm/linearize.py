"""Linearise a trimmed JSBSim aircraft (JSBSim's ``FGLinearization``) into a risefly :class:`Plant`.

JSBSim linearises about the current (trimmed) state by finite differences of its own equations:
states Vt, Alpha, Theta, Q, Rpm, Beta, Phi, P, Psi, R, Latitude, Longitude, Alt; inputs ThtlCmd,
DaCmd, DeCmd, DrCmd. risefly keeps the eight rigid-body states of the thesis' Osprey model (2.3)
in its order and names, with the airspeed in m/s (the row and column of Vt rescaled from ft/s):
the position states and heading do not feed back at this order, and the engine speed responds
much faster than the airframe (JSBSim's B already carries the throttle's effect on Vt).

The linear model is used for what needs a model: D (the signs of CB's leading principal minors,
the only model knowledge the robust family gets), the LQR and MacKunis baselines, the
self-tuning run that produces the gains, and ``risefly linearize``.
"""

from __future__ import annotations

import numpy as np

from risefly.errors import InputError
from risefly.fdm.jsbsim_plant import FT, OUTPUTS, JSBSimPlant, _quiet
from risefly.models.plant import Plant

#: risefly state name -> JSBSim linearisation state name (Osprey order, (2.3)).
STATES = {
    "velocity": "Vt",
    "angle_of_attack": "Alpha",
    "pitch_rate": "Q",
    "pitch_angle": "Theta",
    "sideslip": "Beta",
    "roll_rate": "P",
    "yaw_rate": "R",
    "bank_angle": "Phi",
}
STATE_UNITS = tuple(OUTPUTS[s][2] for s in STATES)  # every state is also a trackable output

#: risefly input name -> JSBSim linearisation input name.
LIN_INPUTS = {"elevator": "DeCmd", "throttle": "ThtlCmd", "aileron": "DaCmd", "rudder": "DrCmd"}


def state_properties() -> list[tuple[str, float]]:
    """(JSBSim property, scale) of each linear state, to read the plant's state deviation."""
    return [OUTPUTS[s][:2] for s in STATES]


def linearize(jsb: JSBSimPlant) -> Plant:
    """The linear model of the trimmed aircraft in risefly's names (call ``jsb.trim()`` first).

    Parameters
    ----------
    jsb : JSBSimPlant
        Trimmed; its ``outputs`` choose C, its ``inputs`` the columns of B.

    Returns
    -------
    Plant
        States as :data:`STATES`, SI units; f = 0.

    Raises
    ------
    InputError
        When one of the requested inputs has no effect on the airframe (e.g. a throttle on an
        aircraft without an engine): the controllers could not use it.
    """
    import jsbsim

    lin = _quiet(lambda: jsbsim.FGLinearization(jsb.fdm))
    # FGLinearization leaves the integration suspended (time step 0): restore the plant's step
    jsb.fdm.set_dt(jsb.dt / jsb.substeps)
    A_full = np.asarray(lin.system_matrix, dtype=float)
    B_full = np.asarray(lin.input_matrix, dtype=float)
    xi = [list(lin.x_names).index(STATES[s]) for s in STATES]
    ui = [list(lin.u_names).index(LIN_INPUTS[u]) for u in jsb.inputs]
    A = A_full[np.ix_(xi, xi)]
    B = B_full[np.ix_(xi, ui)]
    S = np.ones(len(STATES))
    S[0] = FT  # Vt in m/s: x_si = S x_jsbsim
    A = (S[:, None] * A) / S[None, :]
    B = S[:, None] * B
    dead = [u for j, u in enumerate(jsb.inputs) if not np.any(np.abs(B[:, j]) > 1e-9)]
    if dead:
        raise InputError(
            f"aircraft {jsb.aircraft} has no working {', '.join(dead)} control (e.g. a glider has no throttle); "
            f"the controllers need every one of {', '.join(jsb.inputs)}: choose another aircraft"
        )
    names = list(STATES)
    C = np.zeros((len(jsb.outputs), len(names)))
    for i, out in enumerate(jsb.outputs):
        if out not in names:
            raise InputError(f"output {out} is not a state of the linear model ({', '.join(names)})")
        C[i, names.index(out)] = 1.0
    return Plant(
        A=A,
        B=B,
        C=C,
        states=tuple(names),
        inputs=jsb.inputs,
        outputs=jsb.outputs,
        state_units=STATE_UNITS,
        input_units=tuple("norm" for _ in jsb.inputs),
        output_units=tuple(OUTPUTS[o][2] for o in jsb.outputs),
        name=f"{jsb.aircraft}_linear",
    )
