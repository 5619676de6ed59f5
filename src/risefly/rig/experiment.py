"""The thesis' twin-rotor experiment run against the emulated rig (for ``risefly reproduce``).

Each controller runs through the whole rig path: the emulator in its own process (lockstep, with its
sensor noise, quantisation and delay model), the pseudo-terminal, the protocol, the loop with its
state machine and limits, the crash-safe log; the metrics come from the log. Lockstep makes it
deterministic and faster than real time. It is labelled "emulated rig": the plant behind the
protocol is still the model (2.10)-(2.14), not hardware.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from typing import Any

from risefly.errors import RiseflyError


def emulated_rig_run(controller: dict[str, Any], scenario: str = "twin_rotor_rig", duration: float = 20.0) -> dict:
    """One lockstep run of ``controller`` (a ``[controller]`` override); returns its metrics dict.

    Raises
    ------
    RiseflyError
        The emulator did not start, or the run faulted.
    """
    from risefly.rig.config import load_rig
    from risefly.rig.log import read_log
    from risefly.rig.loop import RigLoop
    from risefly.rig.replay import log_metrics
    from risefly.rig.transport import open_link

    scen, rig = load_rig(scenario, {"controller": dict(controller)})
    name = str(controller.get("name", "robust"))
    emu = subprocess.Popen(
        [sys.executable, "-m", "risefly.cli", "rig", "emulate", scenario, "--lockstep", "--controller", name,
         "--rt-priority", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    fd, log = tempfile.mkstemp(suffix=".rflog", prefix="risefly-emulated-")
    os.close(fd)
    try:
        address = emu.stdout.readline().strip() if emu.stdout else ""
        if not address:
            raise RiseflyError(f"the rig emulator did not start: {emu.stderr.read().strip() if emu.stderr else ''}")
        link = open_link(address, rig.baud)
        try:
            loop = RigLoop(scen, rig, link, log, lockstep=True, status=False)
            res = loop.run(duration)
        finally:
            link.close()
        if loop.stopped_by == "SIGINT":  # the loop had the user's Ctrl-C: it stops the whole reproduce, too
            raise KeyboardInterrupt
        if res.code:
            raise RiseflyError(f"emulated rig run of {name} stopped: {res.reason}")
        header, data = read_log(log)
        return log_metrics(header, data, scen)
    finally:
        emu.terminate()
        emu.wait()
        os.unlink(log)


def emulated_rig_tables(study: Any, catalog: Any, quick: bool = False) -> tuple[list[Any], list[str]]:
    """Table 7.3's hardware MSE beside the emulated rig's, for the study's controllers.

    The cells are of kind "beyond" (a different set-up beside the thesis' numbers: 500 Hz, R = 0.1 I,
    Gamma = 10 I), never "reproduced".

    Returns
    -------
    (tables, failures)
    """
    from risefly.studies.results import Cell, ResultTable

    failures: list[str] = []
    tables = []
    duration = 5.0 if quick else 20.0
    for tab in study.tables:
        pub = catalog.published[tab["published"]]
        table = ResultTable(str(tab["id"]), str(tab.get("title", "")))
        for spec in study.controllers:
            name = str(spec["name"])
            try:
                value = emulated_rig_run(dict(spec), study.scenario, duration)["mse_mean"]
            except RiseflyError as exc:
                failures.append(str(exc))
                value = math.nan
            col = pub["controller"].index(name)
            reason = str(tab.get("reason", "hardware measurement beside the emulated rig: not a reproduction"))
            table.cells.append(Cell(table.id, name, "MSE", float(pub[tab["key"]][col]), value, "beyond", reason))
        tables.append(table)
    return tables, failures
