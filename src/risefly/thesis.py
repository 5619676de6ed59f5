"""The thesis' analyses that tests, benchmarks and the README share, above the studies.

Table 7.2 set beside our runs of its set-up (:mod:`risefly.studies.table_7_2`, re-exported here),
the MacKunis gain grid, and the sweep tables of Chapters 4-7 recomputed from the shipped catalogue.
``python -m risefly.thesis THESIS_TABLES.toml`` prints them all.
"""

from __future__ import annotations

from typing import Any

from risefly.metrics import average_metrics, compute_metrics
from risefly.studies.catalog import Catalog, load_catalog
from risefly.studies.runners import sweep_table
from risefly.studies.table_7_2 import (
    TABLE_7_2_METRICS,
    TABLE_7_2_ROWS,
    table_7_2_entries,
    table_7_2_initial_states,
    table_7_2_runs,
)

__all__ = [
    "MACKUNIS_GRID",
    "TABLE_7_2_METRICS",
    "TABLE_7_2_ROWS",
    "mackunis_gain_grid",
    "sweep_tables",
    "table_7_2_comparison",
    "table_7_2_entries",
    "table_7_2_initial_states",
    "table_7_2_runs",
]


def table_7_2_comparison(published: dict[str, Any], controller: str = "robust") -> list[dict[str, Any]]:
    """Rows (metric, row, thesis, ours, deviation %) of Table 7.2 for one controller column.

    Parameters
    ----------
    published : dict
        The ``[table_7_2]`` table of ``shared/thesis_tables.toml``.
    controller : str
    """
    col = published["controller"].index(controller)
    avg = average_metrics([compute_metrics(r) for r in table_7_2_runs(controller)])
    rows = []
    for key, label, row, signal, ours in table_7_2_entries(avg):
        thesis = published[f"{key}_{row}"][col]
        rows.append(
            {
                "metric": label,
                "row": row,
                "signal": signal,
                "thesis": thesis,
                "ours": ours,
                "deviation_pct": 100.0 * (ours - thesis) / thesis,
            }
        )
    return rows


#: The scalar MacKunis (3.35) gains searched by :func:`mackunis_gain_grid` (160 combinations;
#: Gamma_A = 1e-9 is "no adaptive feedforward").
MACKUNIS_GRID: dict[str, tuple[float, ...]] = {
    "k_s": (1.0, 3.0, 10.0, 30.0, 100.0),
    "alpha": (0.5, 1.0, 2.0, 5.0),
    "beta": (1.0, 5.0, 20.0, 80.0),
    "Gamma_A": (1e-9, 1.0),
}


def mackunis_gain_grid(
    published: dict[str, Any], grid: dict[str, tuple[float, ...]] | None = None
) -> list[dict[str, Any]]:
    """Score every scalar gain set of a grid for (3.35) against the thesis' MacKunis column.

    The thesis states no gains for its MacKunis (2009) column of Table 7.2. This runs the Table 7.2
    set-up for every combination of scalar gains in ``grid`` (default :data:`MACKUNIS_GRID`) and
    scores each by the worst |deviation| over the 16 RMS/std cells. It is evidence about the
    published column, not a calibration: the shipped defaults are not taken from it.

    Parameters
    ----------
    published : dict
        The ``[table_7_2]`` table of ``shared/thesis_tables.toml``.
    grid : dict, optional
        Gain name -> values.

    Returns
    -------
    list of dict
        One entry per combination whose five runs all stayed bounded, best first:
        ``{"gains": {...}, "worst_pct": float, "deviation_pct": {cell: float}}``.
    """
    import itertools

    grid = MACKUNIS_GRID if grid is None else grid
    col = published["controller"].index("mackunis2009")
    names = list(grid)
    out = []
    for values in itertools.product(*(grid[k] for k in names)):
        gains = dict(zip(names, values, strict=True))
        runs = table_7_2_runs("mackunis2009", {"controller": {"name": "mackunis2009", **gains}})
        if not all(r.ok for r in runs):
            continue
        avg = average_metrics([compute_metrics(r) for r in runs])
        dev = {
            f"{key}_{row}": 100.0 * (ours - published[f"{key}_{row}"][col]) / published[f"{key}_{row}"][col]
            for key, _, row, _, ours in table_7_2_entries(avg)
            if key != "ss"
        }
        out.append({"gains": gains, "worst_pct": max(abs(d) for d in dev.values()), "deviation_pct": dev})
    return sorted(out, key=lambda r: r["worst_pct"])


def sweep_tables(published: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Recompute Tables 4.3, 4.4, 5.3, 6.3 and 7.1 (sweeps over R, beta and K).

    Runs the simulated sweep studies of the shipped catalogue (``thesis_studies.toml``: their
    cases, from the osprey scenario's x(0) = (3.29), the thesis stating none) against
    ``published``. J of Table 4.3 is the *sum over samples* of 1/2 (e^T Q e + u^T R u), i.e. our J
    (4.7) divided by dt: the convention the thesis' numbers follow. MSE is the mean of e^2 over
    samples and outputs.
    """
    shipped = load_catalog()
    catalog = Catalog(shipped.studies, shipped.rows, published)
    out: dict[str, list[dict[str, Any]]] = {}
    for study in catalog.studies:
        if study.kind != "sweep" or study.simulated_experiment:
            continue
        table = sweep_table(study, catalog)
        out[f"Table {table.id}: {table.title}"] = [
            {"case": c.row, "thesis": c.thesis, "ours": c.ours, "deviation_pct": c.deviation_pct} for c in table.cells
        ]
    return out


def _main() -> None:
    import sys
    import tomllib

    path = sys.argv[1] if len(sys.argv) > 1 else "../shared/thesis_tables.toml"
    with open(path, "rb") as fh:
        published = tomllib.load(fh)
    controllers = published["table_7_2"]["controller"]
    print("Table 7.2 (5 runs from (7.1)); cells: thesis / risefly (deviation)")
    print("| metric | row | " + " | ".join(controllers) + " |\n|---|---|" + "---:|" * len(controllers))
    columns = {c: table_7_2_comparison(published["table_7_2"], c) for c in controllers}
    for i, r in enumerate(columns[controllers[0]]):
        cells = [
            f"{columns[c][i]['thesis']:.4g} / {columns[c][i]['ours']:.4g} ({columns[c][i]['deviation_pct']:+.0f} %)"
            for c in controllers
        ]
        print(f"| {r['metric']} | {r['row']} ({r['signal']}) | " + " | ".join(cells) + " |")
    grid = mackunis_gain_grid(published["table_7_2"])
    best = grid[0]
    print(
        f"\nMacKunis (3.35), {len(grid)} bounded scalar gain sets of {MACKUNIS_GRID}: best worst-case RMS/std "
        f"deviation {best['worst_pct']:.1f} % at {best['gains']} ("
        + ", ".join(f"{k} {v:+.0f} %" for k, v in best["deviation_pct"].items())
        + ")"
    )
    for title, rows in sweep_tables(published).items():
        print(f"\n{title}, from x(0) = (3.29)\n| case | thesis | risefly | deviation |\n|---|---:|---:|---:|")
        for r in rows:
            print(f"| {r['case']} | {r['thesis']:.4g} | {r['ours']:.4g} | {r['deviation_pct']:+.1f} % |")


if __name__ == "__main__":
    _main()
