"""The same sampled-data loop as the compiled engine, written as a plain NumPy per-step loop.

It is the slow reference: it runs plants the engine cannot compile (a Python ``extra_f``), it
cross-checks the compiled kernel in the tests, and it is the "pure Python" baseline of the
benchmarks. The controller is stepped through its public :meth:`Controller.step` protocol, exactly
as a black-box plant (JSBSim, a rig) would step it.
"""

from __future__ import annotations

import time

import numpy as np

from risefly.controllers.base import Controller
from risefly.engine.compiled import SimOptions, build_record, check_loop
from risefly.models.plant import Plant
from risefly.noise import sensor_noise
from risefly.record import SimulationRecord
from risefly.reference import ReferenceModel


def simulate_python(
    plant: Plant, controller: Controller, reference: ReferenceModel, x0: object, options: SimOptions | None = None
) -> SimulationRecord:
    """Pure-Python twin of :func:`risefly.engine.simulate` (same conventions, same record).

    Parameters
    ----------
    plant : Plant
        May carry a Python ``extra_f``.
    controller : Controller
    reference : ReferenceModel
    x0 : array_like, shape (n,)
    options : SimOptions, optional

    Returns
    -------
    SimulationRecord
    """
    opt = options or SimOptions()
    x = check_loop(plant, controller, reference, x0).copy()
    n, m = plant.n, plant.m
    xm = reference.x_m0.copy()
    d_g = 0.0
    per = opt.substeps if opt.integrator == "euler" else 2 * opt.substeps
    um_table = reference.sample_inputs(opt.input_times())
    h = opt.dt / opt.substeps
    onset = plant.gust.onset if plant.gust is not None else np.inf
    dist = opt.disturbance
    # the sensor noise the compiled engines add (risefly.noise): the controller reads y + v_k
    v = sensor_noise(opt.noise, opt.n_steps + 1) if opt.noise is not None and opt.noise.on else None

    def deriv(xv: np.ndarray, xmv: np.ndarray, dg: float, u: np.ndarray, t: float, um: np.ndarray):
        dx = plant.derivative(xv, u, t, dg)
        if dist is not None:
            dx = dx + dist.at(t)
        dxm = reference.A_m @ xmv + reference.B_m @ um
        ddg = plant.airspeed(xv) if (plant.gust is not None and t >= onset) else 0.0
        return dx, dxm, ddg

    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("t", "x", "xm", "y", "ym", "u", "ucmd")}
    controller.reset(opt.dt)
    u = np.zeros(m)
    status, index = 0, -1
    t0 = time.perf_counter()
    for k in range(opt.n_steps + 1):
        t = k * opt.dt
        y, ym = plant.C @ x, plant.C @ xm
        xmdot = reference.A_m @ xm + reference.B_m @ um_table[k * per]
        um_dot = (um_table[k * per] - um_table[max(k - 1, 0) * per]) / opt.dt
        xmddot = reference.A_m @ xmdot + reference.B_m @ um_dot
        y_seen = y if v is None else y + v[k]
        ucmd = controller.step(t, y_seen, ym, x_m=xm, x_m_dot=xmdot, x_m_ddot=xmddot, x=x)
        u = opt.limits.apply(ucmd, u, opt.dt) if opt.limits is not None else ucmd
        for key, val in (("t", t), ("x", x), ("xm", xm), ("y", y), ("ym", ym), ("u", u), ("ucmd", ucmd)):
            rows[key].append(np.copy(val))
        bad_u = ~(np.abs(ucmd) <= opt.divergence_bound)
        if bad_u.any():
            status, index = 2, int(np.argmax(bad_u))
            break
        if k == opt.n_steps:
            break
        for s in range(opt.substeps):
            ts = t + s * h
            if opt.integrator == "euler":
                dx, dxm, ddg = deriv(x, xm, d_g, u, ts, um_table[k * per + s])
                x, xm, d_g = x + h * dx, xm + h * dxm, d_g + h * ddg
            else:
                r = k * per + 2 * s
                a = deriv(x, xm, d_g, u, ts, um_table[r])
                b = deriv(
                    x + 0.5 * h * a[0], xm + 0.5 * h * a[1], d_g + 0.5 * h * a[2], u, ts + 0.5 * h, um_table[r + 1]
                )
                c = deriv(
                    x + 0.5 * h * b[0], xm + 0.5 * h * b[1], d_g + 0.5 * h * b[2], u, ts + 0.5 * h, um_table[r + 1]
                )
                d = deriv(x + h * c[0], xm + h * c[1], d_g + h * c[2], u, ts + h, um_table[r + 2])
                x = x + h / 6 * (a[0] + 2 * b[0] + 2 * c[0] + d[0])
                xm = xm + h / 6 * (a[1] + 2 * b[1] + 2 * c[1] + d[1])
                d_g = d_g + h / 6 * (a[2] + 2 * b[2] + 2 * c[2] + d[2])
        bad_x = ~(np.abs(x) <= opt.divergence_bound)
        if bad_x.any():
            status, index = 1, int(np.argmax(bad_x))
            break
    elapsed = time.perf_counter() - t0
    series = {
        key: np.array(rows[src]).reshape(-1, width)
        for key, src, width in (
            ("x", "x", n),
            ("x_m", "xm", n),
            ("y", "y", m),
            ("y_m", "ym", m),
            ("u", "u", m),
            ("u_cmd", "ucmd", m),
        )
    }
    meta = {"controller": controller.name, "engine": "python", "controller_state": controller.state}
    return build_record(plant, opt.dt, np.array(rows["t"]), series, elapsed, meta, status, index)
