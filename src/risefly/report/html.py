"""Write the report: ``index.html``, ``tables/*.csv`` and ``summary.json``.

``index.html`` is self-contained (figures as PNG files beside it); ``summary.json`` has every table
cell: thesis, ours, deviation, kind and reason.

Every value cell of the HTML tables carries ``data-table``, ``data-row``, ``data-column``,
``data-thesis`` and ``data-ours`` attributes, so that the page and ``summary.json`` can be checked
against each other.
"""

from __future__ import annotations

import csv
import html
import json
import math
from pathlib import Path
from typing import Any

from risefly.studies.catalog import CHAPTERS
from risefly.studies.results import TOLERANCE_PCT, Cell, ResultTable, StudyResult

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; line-height: 1.4; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 2px solid #ccd; padding-bottom: 0.2em; margin-top: 2em; }
.banner { padding: 0.8em 1em; border-radius: 6px; margin: 1em 0; }
.banner.ok { background: #eef7ee; border: 1px solid #9c9; } .banner.bad { background: #fdecea; border: 1px solid #e99; }
table { border-collapse: collapse; margin: 0.6em 0 0.3em; font-size: 0.85em; }
th, td { border: 1px solid #ccd; padding: 3px 7px; text-align: right; } th { background: #f2f3f7; }
td.row { text-align: left; } td.over { background: #fff1e6; } td.na { color: #888; }
.figs { display: flex; flex-wrap: wrap; gap: 12px; }
figure { margin: 0; width: 380px; } figure img { width: 100%; border: 1px solid #dde; }
figcaption { font-size: 0.8em; color: #444; }
.study { margin: 1.4em 0 2em; } .desc { font-size: 0.88em; color: #444; }
.tag { display: inline-block; background: #ffe8a8; border-radius: 4px; padding: 0 6px; font-size: 0.8em; }
.err { color: #b00; } ol.reasons { font-size: 0.8em; color: #553; margin-top: 0.2em; }
"""


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    if not math.isfinite(v):
        return "diverged" if v != v else str(v)
    a = abs(v)
    if a != 0 and (a >= 1e5 or a < 1e-3):
        return f"{v:.3e}"
    return f"{v:.4g}"


def _attr(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def _cell_html(c: Cell, reasons: list[str]) -> str:
    attrs = (
        f'data-table="{html.escape(c.table)}" data-row="{html.escape(c.row)}" '
        f'data-column="{html.escape(c.column)}" data-thesis="{_attr(c.thesis)}" data-ours="{_attr(c.ours)}"'
    )
    ours = _fmt(c.ours)
    if c.thesis is None:
        return f"<td {attrs}>{ours}</td>"
    if c.kind == "timing" and c.ours:
        dev = f"x{c.thesis / c.ours:,.0f} faster"
    else:
        d = c.deviation_pct
        dev = "n/a" if d is None else f"{d:+.1f} %"
    mark = ""
    cls = ""
    if c.marked:
        cls = ' class="over"'
        reason = c.reason or "no reason recorded"
        if reason not in reasons:
            reasons.append(reason)
        mark = f" <sup>[{reasons.index(reason) + 1}]</sup>"
    return f"<td{cls} {attrs}>{_fmt(c.thesis)} / {ours}<br><small>{dev}{mark}</small></td>"


def table_html(table: ResultTable) -> str:
    """One result table: rows x columns, each cell "thesis / risefly (deviation)"."""
    cols = table.columns
    compared = any(c.thesis is not None for c in table.cells)
    head = "".join(f"<th>{html.escape(col)}</th>" for col in cols)
    reasons: list[str] = []
    body = []
    for row in table.rows:
        cells = []
        for col in cols:
            c = table.cell(row, col)
            cells.append('<td class="na">-</td>' if c is None else _cell_html(c, reasons))
        body.append(f'<tr><td class="row">{html.escape(row)}</td>{"".join(cells)}</tr>')
    hint = "cells: thesis / risefly, deviation" if compared else "risefly values"
    out = [
        f'<table class="result" id="table-{html.escape(table.id)}"><caption><b>Table {html.escape(table.id)}</b> '
        f"{html.escape(table.title)} <small>({hint})</small></caption>",
        f"<thead><tr><th></th>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>",
    ]
    if reasons:
        items = "".join(f"<li>{html.escape(r)}</li>" for r in reasons)
        out.append(f'<ol class="reasons">{items}</ol>')
    return "\n".join(out)


def counts(results: list[StudyResult]) -> dict[str, Any]:
    """How many reproduced (kind ``simulation``) cells are within 10 %, and other totals."""
    cells = [c for r in results for t in r.tables for c in t.cells]
    sim = [c for c in cells if c.kind == "simulation" and c.thesis is not None]
    within = sum(1 for c in sim if c.within)
    slowest = max(results, key=lambda r: r.seconds) if results else None
    return {
        "reproduced_cells": len(sim),
        "within_10pct": within,
        "beyond_10pct": len(sim) - within,
        "hardware_cells": sum(1 for c in cells if c.kind == "hardware"),
        "marked_without_reason": sum(1 for c in cells if c.marked and not c.reason),
        "figures": sum(len(r.figures) for r in results),
        "simulations": sum(r.simulations for r in results),
        "slowest_study": None if slowest is None else {"id": slowest.id, "seconds": slowest.seconds},
        "failed_studies": [r.id for r in results if r.error],
    }


def _study_html(r: StudyResult) -> str:
    tag = ' <span class="tag">simulated experiment</span>' if r.simulated_experiment else ""
    parts = [
        f'<div class="study" id="study-{html.escape(r.id)}"><h3>{html.escape(r.id)}: {html.escape(r.title)}{tag}</h3>',
        f'<p class="desc">{html.escape(r.description)} <br><small>{r.simulations} simulation(s), '
        f"{r.seconds:.2f} s wall ({r.simulate_s:.3f} s in the simulation loop)</small></p>",
    ]
    if r.error:
        parts.append(f'<p class="err">Failure: {html.escape(r.error)}</p>')
    for t in r.tables:
        parts.append(table_html(t))
    if r.figures:
        figs = "".join(
            f'<figure><img src="{html.escape(f.path)}" alt="Fig. {html.escape(f.id)}">'
            f"<figcaption><b>Fig. {html.escape(f.id)}</b> {html.escape(f.caption)}</figcaption></figure>"
            for f in r.figures
        )
        parts.append(f'<div class="figs">{figs}</div>')
    parts.append("</div>")
    return "\n".join(parts)


def write_report(directory: Path, results: list[StudyResult], meta: dict[str, Any]) -> dict[str, Any]:
    """Write ``index.html``, ``tables/*.csv`` and ``summary.json`` for ``results`` into ``directory``.

    Parameters
    ----------
    directory : Path
    results : list of StudyResult
    meta : dict
        ``complete`` (bool), ``total_s``, ``started``, ``version``, ``machine``, ``note``.

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    directory.mkdir(parents=True, exist_ok=True)
    tables_dir = directory / "tables"
    tables_dir.mkdir(exist_ok=True)
    tally = counts(results)
    fields = ["table", "row", "column", "thesis", "ours", "deviation_pct", "within_10pct", "kind", "reason", "unit"]
    for r in results:
        for t in r.tables:
            with open(tables_dir / f"table_{t.id.replace('.', '_')}.csv", "w", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
                w.writeheader()
                for c in t.cells:
                    w.writerow(c.as_dict())
    summary = {
        **meta,
        "counts": tally,
        "tolerance_pct": TOLERANCE_PCT,
        "studies": [
            {
                "id": r.id,
                "chapter": r.chapter,
                "title": r.title,
                "seconds": r.seconds,
                "simulate_s": r.simulate_s,
                "simulations": r.simulations,
                "error": r.error,
                "figures": [{"id": f.id, "path": f.path, "caption": f.caption} for f in r.figures],
                "tables": [t.id for t in r.tables],
            }
            for r in results
        ],
        "cells": [c.as_dict() for r in results for t in r.tables for c in t.cells],
    }
    (directory / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False), encoding="utf-8")
    ok = meta.get("complete", False) and not tally["failed_studies"]
    state = "complete" if ok else ("INCOMPLETE" if not meta.get("complete") else "complete, with failures")
    banner_cls = "ok" if ok else "bad"
    slow = tally["slowest_study"]
    banner = (
        f'<div class="banner {banner_cls}" id="status" data-complete="{str(bool(meta.get("complete"))).lower()}">'
        f"<b>Report {state}.</b> {html.escape(str(meta.get('note', '')))}<br>"
        f"{tally['within_10pct']} of {tally['reproduced_cells']} reproduced cells within {TOLERANCE_PCT:g} % of the "
        f"thesis; {tally['hardware_cells']} hardware cells shown beside simulated experiments (not reproductions); "
        f"{tally['simulations']} simulations, {tally['figures']} figures, {meta.get('total_s', 0.0):.1f} s in all"
        + (f"; slowest study {html.escape(slow['id'])} ({slow['seconds']:.1f} s)" if slow else "")
        + f". risefly {html.escape(str(meta.get('version', '')))}, {html.escape(str(meta.get('machine', '')))}, "
        f"{html.escape(str(meta.get('started', '')))}.</div>"
    )
    toc, sections = [], []
    for key, heading in CHAPTERS.items():
        chunk = [r for r in results if r.chapter == key]
        if not chunk:
            continue
        toc.append(f'<li><a href="#chapter-{key}">{html.escape(heading)}</a></li>')
        sections.append(f'<h2 id="chapter-{key}">{html.escape(heading)}</h2>')
        sections.extend(_study_html(r) for r in chunk)
    page = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        "<title>risefly reproduce - thesis studies</title>"
        f"<style>{_CSS}</style></head><body>"
        "<h1>risefly: the thesis' studies, reproduced</h1>"
        "<p>Every simulation study of Chapters 3-7, run by <code>risefly reproduce</code>. Table cells show the "
        f"thesis' value / risefly's value and the deviation; cells beyond {TOLERANCE_PCT:g} % are shaded and carry "
        "a numbered reason. Hardware results (Tables 4.5, 7.3) sit beside <i>simulated</i> experiments and are "
        "labelled so: they are not reproductions.</p>"
        f"{banner}<ul>{''.join(toc)}</ul>{''.join(sections)}</body></html>"
    )
    (directory / "index.html").write_text(page, encoding="utf-8")
    return summary
