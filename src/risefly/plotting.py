"""PNG figures of a run in the layout of the thesis' Figs. 3.1-3.7.

Reference vs actual per output, tracking error, control input, input rate. matplotlib is
imported only when a figure is drawn.
"""

from __future__ import annotations

from pathlib import Path

from risefly.record import SimulationRecord


def pyplot():
    """The pyplot module on matplotlib's file-only Agg backend (no display needed), imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(count: int) -> tuple[int, int]:
    cols = 2 if count > 1 else 1
    return (count + cols - 1) // cols, cols


def plot_record(rec: SimulationRecord, directory: str | Path, title: str = "") -> list[Path]:
    """Write ``outputs.png``, ``error.png``, ``input.png`` and ``input_rate.png`` into ``directory``.

    Parameters
    ----------
    rec : SimulationRecord
    directory : str or Path
    title : str
        Prefix of each figure title.

    Returns
    -------
    list of Path
    """
    plt = pyplot()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def unit(units: tuple[str, ...], i: int) -> str:
        return f" [{units[i]}]" if units and units[i] else ""

    panels = [
        ("outputs", "reference (dashed) and actual (solid)", rec.outputs, rec.output_units, rec.y, rec.y_m),
        ("error", "tracking error e = y - y_m", rec.outputs, rec.output_units, rec.e, None),
        ("input", "control input u", rec.inputs, rec.input_units, rec.u, None),
        (
            "input_rate",
            "control input rate",
            rec.inputs,
            tuple(f"{u}/s" if u else "" for u in rec.input_units),
            rec.u_dot,
            None,
        ),
    ]
    for stem, what, names, units, data, ref in panels:
        rows, cols = _grid(len(names))
        fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 2.6 * rows), squeeze=False, sharex=True)
        for i, name in enumerate(names):
            ax = axes[i // cols][i % cols]
            ax.plot(rec.t, data[:, i], lw=1.2, label="actual" if ref is not None else name)
            if ref is not None:
                ax.plot(rec.t, ref[:, i], "--", lw=1.2, label="reference")
            ax.set_ylabel(f"{name}{unit(units, i)}")
            ax.grid(alpha=0.3)
        for j in range(len(names), rows * cols):
            axes[j // cols][j % cols].set_visible(False)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        fig.suptitle(f"{title}: {what}" if title else what)
        fig.tight_layout()
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
