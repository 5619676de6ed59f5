"""``risefly export``: a scenario's controllers as C99 files, with the reference model and test vectors.

For each requested controller :func:`export_scenario` writes ``risefly_<name>.{h,c}``
(:mod:`risefly.export.generator`), and once per scenario ``risefly_refmodel.{h,c}``: the
reference model (3.1) with its exact zero-order-hold step, so a flight computer can form y_m and
the reference signals itself. Where a C compiler is present it then verifies each controller:
the scenario's run (compiled engine, x0 of the scenario) replayed through the numba kernel and
through the C (:mod:`risefly.export.verify`), the largest relative command difference reported.
``vectors=True`` also writes that replay's inputs and the kernel's commands as CSV, the input and
expected output of ``examples/c_harness``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from risefly.errors import InputError
from risefly.export.generator import PRECISIONS, ExportedController, generate
from risefly.export.layout import LAYOUTS, NOT_EXPORTED, exportable
from risefly.export.refmodel import refmodel_sources
from risefly.scenario import Scenario, load_scenario

__all__ = ["ExportResult", "export_scenario", "generate_refmodel"]


@dataclass
class ExportResult:
    """What :func:`export_scenario` wrote and measured."""

    directory: Path
    files: list[Path] = field(default_factory=list)
    exported: list[ExportedController] = field(default_factory=list)
    #: controller name -> max relative command difference C vs numba kernel (None: not verified)
    verified: dict[str, float | None] = field(default_factory=dict)


def generate_refmodel(sc: Scenario, precision: str = "double") -> tuple[str, str]:
    """Header and source of the scenario's reference model (3.1) with its exact ZOH step."""
    return refmodel_sources(sc.reference, sc.plant.C, sc.options.dt, sc.name, precision)


def _controllers(source: str | Scenario, names: list[str] | None) -> list[Scenario]:
    if isinstance(source, Scenario):
        if names and names != [source.controller.name]:
            raise InputError("pass a scenario source (name or TOML path) to export other controllers than its own")
        return [source]
    if not names:
        return [load_scenario(source)]
    return [load_scenario(source, {"controller": {"name": n}}) for n in names]


def _check_name(name: str) -> None:
    """Refuse early a controller name that is not exportable (a shipped law without C, an unknown name).

    A law of one's own (``package.module:Class``) passes here: its kernel is translated, and
    refused in one line if it leaves the kernel subset.
    """
    from risefly.controllers.registry import resolve

    known = ", ".join(LAYOUTS)
    if name in LAYOUTS:
        return
    if name in NOT_EXPORTED:
        raise InputError(f"controller {name!r} cannot be exported to C: {NOT_EXPORTED[name]}; exportable: {known}, all")
    try:
        cls = resolve(name)
    except KeyError:
        cls = None
    if cls is None or cls.__module__ == "risefly" or cls.__module__.startswith("risefly."):
        raise InputError(f"controller {name!r} cannot be exported to C; exportable: {known}, all, or a law of "
                         "your own as package.module:Class")  # fmt: skip


def _check_exportable(sc: Scenario) -> None:
    if sc.plant.extra_f is not None:
        raise InputError(
            f"plant {sc.plant.name} has an arbitrary Python nonlinear term (extra_f): the export is "
            "verified against the compiled engine's run of the scenario, which cannot run it; "
            "express f with NonlinearTerm pieces"
        )
    why = exportable(sc.controller)
    if why is not None:
        raise InputError(why)


def export_scenario(
    source: str | Scenario,
    controllers: list[str] | None = None,
    out: str | Path = "risefly-c",
    precision: str = "double",
    verify: bool = True,
    vectors: bool = False,
) -> ExportResult:
    """Export the controllers of a scenario to C99.

    Parameters
    ----------
    source : str or Scenario
        Shipped scenario name, TOML path, or a loaded scenario.
    controllers : list of str, optional
        Controller names (default: the scenario's own); "all" exports every exportable one.
    out : str or Path
        Output directory (created).
    precision : {"double", "float"}
    verify : bool
        Compile each controller (where a C compiler exists) and replay the scenario's run through
        it and through the numba kernel.
    vectors : bool
        Also write ``<name>_inputs.csv`` (y, y_m[, x_m, x_m', x_m'']) and ``<name>_expected_u.csv``.

    Returns
    -------
    ExportResult
    """
    if precision not in PRECISIONS:
        raise InputError(f"--precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if controllers == ["all"]:
        controllers = list(LAYOUTS)
    for name in controllers or []:
        _check_name(name)
    scenarios = _controllers(source, controllers)
    for sc in scenarios:
        _check_exportable(sc)
    directory = Path(out)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {directory}: {exc.strerror}") from None
    try:
        return _write(scenarios, directory, precision, verify, vectors)
    except OSError as exc:  # e.g. a full disk: say where, keep what was written
        raise InputError(f"cannot write into {directory}: {exc.strerror}") from None


def _write(scenarios: list[Scenario], directory: Path, precision: str, verify: bool, vectors: bool) -> ExportResult:
    result = ExportResult(directory)
    first = scenarios[0]
    head, src = generate_refmodel(first, precision)
    for name, text in (("risefly_refmodel.h", head), ("risefly_refmodel.c", src)):
        (directory / name).write_text(text)
        result.files.append(directory / name)
    for sc in scenarios:
        ex = generate(sc.controller, sc.options.dt, precision, sc.name)
        result.files += ex.write(directory)
        result.exported.append(ex)
        result.verified[ex.name] = None
        if verify or vectors:
            result.verified[ex.name] = _verify(sc, precision, directory if vectors else None, result)
    return result


def _verify(sc: Scenario, precision: str, vectors_dir: Path | None, result: ExportResult) -> float | None:
    from risefly.engine import simulate
    from risefly.export.binding import CController, compiler
    from risefly.export.verify import kernel_commands, relative_difference, replay_of

    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    rep = replay_of(rec, sc.reference, sc.options)
    u_kernel, _ = kernel_commands(sc.controller, rep)
    reads_ref = bool(sc.controller.reads & {"x_m"})
    if vectors_dir is not None:
        name = sc.controller.name
        cols = [f"y_{o}" for o in sc.plant.outputs] + [f"y_m_{o}" for o in sc.plant.outputs]
        data = [rep.y, rep.y_m]
        if reads_ref:
            cols += [f"{p}_{s}" for p in ("x_m", "x_m_dot", "x_m_ddot") for s in sc.plant.states]
            data.append(rep.ref)
        path_in = vectors_dir / f"{name}_inputs.csv"
        np.savetxt(path_in, np.hstack(data), delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
        path_u = vectors_dir / f"{name}_expected_u.csv"
        np.savetxt(path_u, u_kernel, delimiter=",", header=",".join(sc.plant.inputs), comments="", fmt="%.17g")
        result.files += [path_in, path_u]
    if compiler() is None:
        return None
    cc = CController(sc.controller, sc.options.dt, precision)
    cc.reset(sc.options.dt)
    return relative_difference(cc.run(rep.y, rep.y_m, rep.ref if reads_ref else None), u_kernel)
