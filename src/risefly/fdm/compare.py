"""The controller comparison on a JSBSim aircraft (README table): ``python -m risefly.fdm.compare``.

Every controller flies the default manoeuvre, gains from :func:`risefly.fdm.flight.design_gains`,
in still air and in turbulence; the table gives the RMS tracking error per output relative to that
reference's RMS (yaw rate: absolute, its reference is 0), the RMS surface deflection and the final
airspeed error.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from risefly.errors import RiseflyError
from risefly.fdm.flight import fly
from risefly.fdm.jsbsim_plant import Disturbances
from risefly.metrics import compute_metrics

COMPARED = ("robust", "robust_optimal", "robust_adaptive", "nn_robust", "pid", "lqr")


def compare(aircraft: str = "c172p", controllers=COMPARED, turbulence=("none", "moderate")) -> list[dict[str, Any]]:
    """One row per (turbulence, controller): relative RMS errors, RMS surfaces, final airspeed error."""
    rows = []
    for turb in turbulence:
        for name in controllers:
            row: dict[str, Any] = {"turbulence": turb, "controller": name}
            try:
                f = fly(aircraft, name, disturbances=Disturbances(turbulence=turb))
            except RiseflyError as exc:
                rows.append({**row, "failure": str(exc)})
                continue
            m = compute_metrics(f.record)
            for out in ("pitch_rate", "roll_rate"):
                row[out] = m.rms_error[out] / m.rms_reference[out]
            row["yaw_rate_rms"] = m.rms_error["yaw_rate"]
            row["velocity_end"] = float(f.record.e[-1, f.record.outputs.index("velocity")])
            surf = [i for i, u in enumerate(f.record.inputs) if u != "throttle"]
            row["surface_rms"] = {f.record.inputs[i]: float(np.sqrt(np.mean(f.record.u[:, i] ** 2))) for i in surf}
            row["controller_over_fdm"] = f.controller_s / f.fdm_s
            rows.append(row)
    return rows


def _main() -> None:
    aircraft = sys.argv[1] if len(sys.argv) > 1 else "c172p"
    print(f"{aircraft}, 4000 ft, 100 kt, default manoeuvre, 100 Hz control, JSBSim at 1 kHz")
    print(
        "| air | controller | pitch rate e/ref | roll rate e/ref | yaw rate RMS [rad/s] "
        "| airspeed error at end [m/s] | RMS elevator / aileron / rudder [norm] |"
    )
    print("|---|---|---:|---:|---:|---:|---|")
    for r in compare(aircraft):
        if "failure" in r:
            print(f"| {r['turbulence']} | {r['controller']} | failed: {r['failure']} |||||")
            continue
        s = r["surface_rms"]
        print(
            f"| {r['turbulence']} | {r['controller']} | {r['pitch_rate']:.3f} | {r['roll_rate']:.3f} | "
            f"{r['yaw_rate_rms']:.4f} | {r['velocity_end']:+.2f} | "
            f"{s.get('elevator', 0):.3f} / {s.get('aileron', 0):.3f} / {s.get('rudder', 0):.3f} |"
        )


if __name__ == "__main__":
    _main()
