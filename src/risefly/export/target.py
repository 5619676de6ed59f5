"""Cross-compile exported controllers for a Cortex-M4 and measure what they take (flash, RAM).

Debian's ``gcc-arm-none-eabi`` with ``-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os``.
Flash is ``text + data`` of the controller's object file (``arm-none-eabi-size``) plus its
parameter struct (a ``const`` in flash); RAM is ``sizeof`` the state struct, checked on the
target by the compiler itself (a negative array size if the figure were wrong).
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from risefly.errors import InputError
from risefly.export.generator import ExportedController

__all__ = ["CORTEX_M4_FLAGS", "TargetSize", "arm_compiler", "cortex_m4_size"]

CORTEX_M4_FLAGS = ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb", "-Os")


@dataclass(frozen=True)
class TargetSize:
    """Bytes one controller needs on the target."""

    name: str
    precision: str
    code: int  #: text + data of the object file (functions, constants)
    params: int  #: sizeof the parameter struct (a const initializer: flash)
    state: int  #: sizeof the state struct (RAM)

    @property
    def flash(self) -> int:
        """Code plus parameters."""
        return self.code + self.params


def arm_compiler() -> str | None:
    """``arm-none-eabi-gcc`` where installed, else None."""
    return shutil.which("arm-none-eabi-gcc")


def cortex_m4_size(exported: ExportedController, directory: str | Path) -> TargetSize:
    """Cross-compile ``exported`` (written into ``directory``) and measure it."""
    gcc = arm_compiler()
    size = shutil.which("arm-none-eabi-size")
    if gcc is None or size is None:
        raise InputError("arm-none-eabi-gcc is not installed (Debian: apt-get install gcc-arm-none-eabi)")
    out = Path(directory)
    exported.write(out)
    p = exported.prefix
    check = out / f"{exported.base}_sizes.c"
    check.write_text(
        f'#include "{exported.base}.h"\n'
        f"typedef char state_bytes_ok[(sizeof({p}_state) == {exported.state_bytes}) ? 1 : -1];\n"
        f"typedef char params_bytes_ok[(sizeof({p}_params) == {exported.params_bytes}) ? 1 : -1];\n"
        f"int {p}_size_check(void);\n"
        f"int {p}_size_check(void) {{ return (int)sizeof(state_bytes_ok) + (int)sizeof(params_bytes_ok); }}\n"
    )
    strict = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", *CORTEX_M4_FLAGS]
    obj = out / f"{exported.base}_m4.o"
    for src, target in ((out / f"{exported.base}.c", obj), (check, out / f"{exported.base}_sizes_m4.o")):
        proc = subprocess.run([gcc, *strict, "-c", str(src), "-o", str(target)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise InputError(f"arm-none-eabi-gcc rejected {src.name}: {proc.stderr.strip().splitlines()[0]}")
    proc = subprocess.run([size, str(obj)], capture_output=True, text=True, check=True)
    text, data, _bss = (int(v) for v in proc.stdout.splitlines()[1].split()[:3])
    return TargetSize(exported.name, exported.precision, text + data, exported.params_bytes, exported.state_bytes)
