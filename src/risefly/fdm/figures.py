"""Figures of a JSBSim flight beyond the tracking ones: attitude, altitude and surfaces."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from risefly.fdm.flight import Flight
from risefly.plotting import pyplot


def plot_flight(flight: Flight, directory: str | Path) -> list[Path]:
    """Write ``attitude.png``, ``altitude.png`` and ``surfaces.png`` into ``directory``.

    Parameters
    ----------
    flight : Flight
    directory : str or Path

    Returns
    -------
    list of Path
    """
    plt = pyplot()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    t = flight.record.t
    obs = flight.observed
    title = f"{flight.aircraft} ({flight.record.meta['controller']})"
    panels = {
        "attitude": [("pitch_angle", "pitch angle [deg]", np.degrees), ("bank_angle", "bank angle [deg]", np.degrees),
                     ("heading", "heading [deg]", np.degrees)],
        "altitude": [("altitude", "altitude [m]", None)],
        "surfaces": [("elevator_pos", "elevator position [norm]", None), ("aileron_pos", "left aileron [norm]", None),
                     ("rudder_pos", "rudder position [norm]", None)],
    }  # fmt: skip
    written = []
    for stem, rows in panels.items():
        fig, axes = plt.subplots(len(rows), 1, figsize=(7.0, 2.2 * len(rows) + 0.4), sharex=True, squeeze=False)
        for ax, (key, label, conv) in zip(axes[:, 0], rows, strict=True):
            v = obs.get(key, np.full(t.shape, np.nan))[: t.size]
            ax.plot(t, conv(v) if conv else v, lw=1.2)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        if stem == "surfaces":
            j = flight.record.inputs.index("throttle") if "throttle" in flight.record.inputs else None
            if j is not None:
                axes[0, 0].figure.axes[-1].plot(t, flight.record.u[:, j], "--", lw=1.0, label="throttle dev.")
                axes[0, 0].figure.axes[-1].legend(fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"{title}: {stem}")
        fig.tight_layout()
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written
