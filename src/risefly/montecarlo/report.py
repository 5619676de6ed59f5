"""The sweep report: one HTML page (ECDFs, histograms, intervals, sensitivity) and the worst runs as scenarios.

Each worst run is written as a scenario TOML (``worst/<controller>-run<N>.toml``) that
``risefly simulate`` replays bit for bit: the drawn A and B under ``[true_plant]`` (the controller
is still designed on the nominal model), the drawn x0, gust, gains and bias in their own keys,
every float written with ``repr``.
"""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from risefly.montecarlo.stats import SCORE
from risefly.montecarlo.sweep import Sweep


def worst_runs(sweep: Sweep, frame: Any, out: Path, count: int = 3) -> list[Path]:
    """Write the ``count`` worst runs of ``frame`` (largest failure margin first) as replay scenarios."""
    from risefly.tuning import write_scenario

    score = frame["score"].to_numpy(dtype=float)
    order = np.argsort(-np.where(np.isnan(score), np.inf, score), kind="stable")[:count]
    paths = []
    name = sweep.scenario.controller.name
    for idx in order:
        row = frame.iloc[int(idx)]
        values = np.array([float(row[v]) for v in sweep.model.names])
        data = sweep.scenario_data(values)
        run = int(row["run"])
        data["name"] = f"{sweep.scenario.name}-{name}-run{run}"
        data["description"] = (
            f"Run {run} of the Monte Carlo sweep of {sweep.scenario.name} ({name}): worst-axis relative RMS error "
            f"{row[SCORE]:.6g}, status {row['status']}. Replays bit for bit with `risefly simulate`."
        )
        paths.append(write_scenario(data, out / f"{name}-run{run}.toml"))
    return paths


def _figure(frames: dict[str, Any]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, frame in frames.items():
        s = np.sort(frame[SCORE].to_numpy(dtype=float))
        finite = s[np.isfinite(s)]
        a1.step(s, np.arange(1, s.size + 1) / s.size, where="post", label=name)
        if finite.size:
            a2.hist(finite, bins=60, histtype="step", label=name)
    a1.set_xscale("log")
    a1.set_xlabel("worst-axis RMS error / RMS reference")
    a1.set_ylabel("ECDF")
    a1.grid(True, alpha=0.3)
    a1.legend()
    a2.set_xlabel("worst-axis RMS error / RMS reference")
    a2.set_ylabel("runs")
    a2.set_yscale("log")
    a2.grid(True, alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _fmt(v: float) -> str:
    return "inf" if isinstance(v, float) and math.isinf(v) else f"{v:.4g}"


def write_html(
    path: Path, title: str, summaries: dict[str, dict[str, Any]], frames: dict[str, Any], worst: dict
) -> Path:
    """Write the report page; returns its path."""
    names = list(summaries)
    rows = [
        ("runs", lambda s: str(s["failure"]["runs"])),
        ("failures k", lambda s: str(s["failure"]["failures"])),
        ("diverged", lambda s: str(s["diverged"])),
        ("p = k/n", lambda s: _fmt(s["failure"]["p_hat"])),
        ("Clopper-Pearson 95 %", lambda s: "[" + ", ".join(_fmt(v) for v in s["failure"]["clopper_pearson"]) + "]"),
        ("Wilson 95 %", lambda s: "[" + ", ".join(_fmt(v) for v in s["failure"]["wilson"]) + "]"),
        ("upper bound (one-sided 95 %)", lambda s: _fmt(s["failure"]["upper_bound_one_sided"])),
        *[(f"error quantile {q}", lambda s, q=q: _fmt(s["quantiles"][q])) for q in ("0.5", "0.9", "0.99", "0.999")],
        ("max error", lambda s: _fmt(s["max"])),
        ("CVaR 5 %", lambda s: _fmt(s["cvar"]["5%"])),
        ("CVaR 1 %", lambda s: _fmt(s["cvar"]["1%"])),
    ]
    table = "<tr><th></th>" + "".join(f"<th>{html.escape(n)}</th>" for n in names) + "</tr>"
    for label, fn in rows:
        table += f"<tr><td>{label}</td>" + "".join(f"<td>{fn(summaries[n])}</td>" for n in names) + "</tr>"
    sens = ""
    for n in names:
        items = list(summaries[n]["sensitivity"].items())[:12]
        sens += f"<h3>{html.escape(n)}</h3><table><tr><th>parameter</th><th>rho (error)</th><th>rho (failure)</th></tr>"
        sens += "".join(
            f"<tr><td>{html.escape(k)}</td><td>{v['error']:+.3f}</td><td>{v['failure']:+.3f}</td></tr>"
            for k, v in items
        )
        sens += "</table>"
    worst_html = "".join(
        f"<li>{html.escape(n)}: "
        + ", ".join(f"<a href='{html.escape(p.name)}'>{html.escape(p.name)}</a>" for p in ps)
        + "</li>"
        for n, ps in worst.items()
    )
    page = f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}td:first-child{{text-align:left}}</style></head><body>
<h1>{html.escape(title)}</h1>
<p>Failure: a run that breaks any requirement of the scenario's [requirement] table. Intervals from
scipy.stats.binomtest; CVaR = mean of the worst 5 % / 1 % of the worst-axis relative RMS error (diverged = inf).</p>
<table>{table}</table>
<h2>Worst-axis relative RMS error</h2><img src="data:image/png;base64,{_figure(frames)}" alt="ECDF and histogram">
<h2>Sensitivity (Spearman rank correlation)</h2>
<p>rho between each drawn parameter and the worst-axis error / the failure indicator (monotone effects only).</p>
{sens}
<h2>Worst runs (replay: risefly simulate FILE)</h2><ul>{worst_html}</ul>
</body></html>
"""
    path.write_text(page)
    return path
