"""Step an exported C controller from Python, like any risefly controller (ctypes, compiled on demand).

:func:`compile_controller` writes the generated files and a small shim next to them, compiles
them with the system C compiler (``$CC``, else ``cc``) into a shared library in a cache
directory keyed by the sources' hash (``$RISEFLY_C_CACHE``, else ``~/.cache/risefly/c``), and
loads it. :class:`CController` has the :class:`risefly.controllers.Controller` stepping protocol
(``reset(dt)``, ``step(t, y, y_m, x_m=..., ...)``, ``state``), so the C code runs inside
:func:`risefly.engine.simulate_python`, a JSBSim loop or a rig loop unchanged.

The shim converts float64 arrays to the exported precision and back; the controller files
themselves are compiled exactly as generated (``-std=c99 -O2``, no fast-math).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from risefly.controllers.base import Controller
from risefly.errors import InputError
from risefly.export.generator import ExportedController, generate
from risefly.validation import as_vector, positive_scalar

__all__ = ["CController", "CLibrary", "cache_dir", "compile_controller", "compiler"]

_SHIM = """\
#include <stddef.h>
#include "{base}.h"
typedef {p}_real real;
size_t shim_sizeof_params(void) {{ return sizeof({p}_params); }}
size_t shim_sizeof_state(void) {{ return sizeof({p}_state); }}
void shim_default_params({p}_params *p) {{ const {p}_params v = {up}_PARAMS_INIT; *p = v; }}
void shim_set_dt({p}_params *p, double dt) {{ p->dt = (real)dt; }}
int shim_init(const {p}_params *p, {p}_state *s) {{ return {p}_init(p, s); }}
static void load(real *dst, const double *src, int n) {{ int i; for (i = 0; i < n; ++i) dst[i] = (real)src[i]; }}
void shim_step(const {p}_params *p, {p}_state *s, const double *y, const double *ym, const double *ref, double *u)
{{
    real yy[{up}_M], yym[{up}_M], rr[{nref}], uu[{up}_M];
    int i;
    load(yy, y, {up}_M);
    load(yym, ym, {up}_M);
    if (ref) load(rr, ref, {nref});
    {p}_step(p, s, yy, yym, ref ? rr : NULL, uu);
    for (i = 0; i < {up}_M; ++i) u[i] = (double)uu[i];
}}
/* n samples of recorded inputs (rows of Y, YM, REF), commands into U: one call per run */
void shim_run(const {p}_params *p, {p}_state *s, long n, const double *Y, const double *YM, const double *REF,
    double *U)
{{
    long k;
    for (k = 0; k < n; ++k)
        {run_one}(p, s, Y + k * {up}_M, YM + k * {up}_M, REF ? REF + k * {nref} : NULL, U + k * {up}_M);
}}
void shim_limit(const {p}_params *p, {p}_state *s, const double *y, const double *ym, const double *u,
    const double *umax, double *uapp)
{{
    real a[{up}_M], b[{up}_M], c[{up}_M], d[{up}_M], o[{up}_M];
    int i;
    load(a, y, {up}_M); load(b, ym, {up}_M); load(c, u, {up}_M); load(d, umax, {up}_M);
    {p}_limit(p, s, a, b, c, d, o);
    for (i = 0; i < {up}_M; ++i) uapp[i] = (double)o[i];
}}
void shim_state(const {p}_state *s, double *out)
{{
    const real *w = (const real *)s;
    size_t i;
    for (i = 0; i < sizeof(*s) / sizeof(real); ++i) out[i] = (double)w[i];
}}
"""

_DOUBLE = ctypes.POINTER(ctypes.c_double)
_LONG = ctypes.POINTER(ctypes.c_long)
_LOOP = Path(__file__).with_name("templates") / "closed_loop.c"


def compiler() -> str | None:
    """The system C compiler (``$CC`` or ``cc``), or None where there is none."""
    cc = os.environ.get("CC", "cc")
    return shutil.which(cc)


def cache_dir() -> Path:
    """Where compiled controllers are kept (``$RISEFLY_C_CACHE`` or ``~/.cache/risefly/c``)."""
    root = os.environ.get("RISEFLY_C_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "risefly" / "c"


class CLibrary:
    """A loaded shared library of one exported controller (see :func:`compile_controller`)."""

    def __init__(self, path: Path, exported: ExportedController) -> None:
        self.path = path
        self.exported = exported
        lib = ctypes.CDLL(str(path))
        vp = ctypes.c_void_p
        for name, args, res in (
            ("shim_sizeof_params", [], ctypes.c_size_t),
            ("shim_sizeof_state", [], ctypes.c_size_t),
            ("shim_default_params", [vp], None),
            ("shim_set_dt", [vp, ctypes.c_double], None),
            ("shim_init", [vp, vp], ctypes.c_int),
            ("shim_step", [vp, vp, _DOUBLE, _DOUBLE, _DOUBLE, _DOUBLE], None),
            ("shim_run", [vp, vp, ctypes.c_long, _DOUBLE, _DOUBLE, _DOUBLE, _DOUBLE], None),
            ("shim_limit", [vp, vp, _DOUBLE, _DOUBLE, _DOUBLE, _DOUBLE, _DOUBLE], None),
            ("shim_state", [vp, _DOUBLE], None),
            (
                "rf_closed_loop",
                [vp, vp, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_long, ctypes.c_double, ctypes.c_double]
                + [_DOUBLE] * 5
                + [ctypes.c_int, _LONG, _LONG, _LONG]
                + [_DOUBLE] * 9,
                ctypes.c_long,
            ),
        ):
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, res
        self.lib = lib
        self.sizeof_params = int(lib.shim_sizeof_params())
        self.sizeof_state = int(lib.shim_sizeof_state())


def compile_controller(exported: ExportedController, flags: tuple[str, ...] = ("-O2",)) -> CLibrary:
    """Compile ``exported`` (as generated) plus the binding shim into a cached shared library.

    Raises
    ------
    InputError
        When there is no C compiler, or it rejects the code (its first error line is quoted).
    """
    cc = compiler()
    if cc is None:
        raise InputError("no C compiler found: install one (e.g. apt-get install gcc) or set CC")
    lay = exported.layout
    nref = 3 * lay.sizes["N"][0] if lay.reads_ref else 1
    # in double the recorded rows are the controller's own arrays: run() calls step with no copies
    run_one = f"{exported.prefix}_step" if exported.precision == "double" else "shim_step"
    up = f"RF_{exported.name.upper()}"
    shim = _SHIM.format(base=exported.base, p=exported.prefix, up=up, nref=nref, run_one=run_one)
    all_flags = ["-std=c99", "-fPIC", "-shared", *flags]
    parts = [exported.header, exported.source, shim, _LOOP.read_text(), cc, *all_flags]
    key = hashlib.sha256("\0".join(parts).encode()).hexdigest()[:20]
    where = cache_dir() / f"{exported.base}_{exported.precision}_{key}"
    lib_path = where / f"lib{exported.base}.so"
    if not lib_path.exists():
        try:
            where.mkdir(parents=True, exist_ok=True)
            exported.write(where)
        except OSError as exc:
            raise InputError(f"cannot write the C cache {where}: {exc.strerror}; set RISEFLY_C_CACHE") from None
        (where / "shim.c").write_text(shim)
        tmp = lib_path.with_suffix(f".{os.getpid()}.tmp")
        shutil.copy(_LOOP, where / "closed_loop.c")
        generic = ["-DRF_GENERIC", f'-DRF_HEADER="{exported.base}.h"', f"-I{where}"]
        sources = [str(where / f) for f in (f"{exported.base}.c", "shim.c", "closed_loop.c")]
        cmd = [cc, *all_flags, *generic, "-o", str(tmp), *sources, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            lines = proc.stderr.strip().splitlines() or ["(no message)"]
            first = next((ln for ln in lines if "error" in ln), lines[0])
            raise InputError(f"the C compiler rejected {exported.base}.c: {first}")
        os.replace(tmp, lib_path)  # atomic: a concurrent process sees the old or the whole new file
    return CLibrary(lib_path, exported)


def _ptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(_DOUBLE)


class CController:
    """An exported C controller with the stepping protocol of :class:`risefly.controllers.Controller`.

    Parameters
    ----------
    controller : Controller
        The controller to export (its gains are baked into the C parameter initializer).
    dt : float
        Sample time written into the parameters (``reset(dt)`` may change it).
    precision : {"double", "float"}
    flags : tuple of str
        Extra compiler flags (default ``-O2``).
    """

    def __init__(
        self, controller: Controller, dt: float, precision: str = "double", flags: tuple[str, ...] = ("-O2",)
    ) -> None:
        self.source = controller
        self.name = controller.name
        self.m = controller.m
        self.reads = controller.reads
        self.reads_second_derivative = controller.reads_second_derivative
        self.precision = precision
        self.exported = generate(controller, dt, precision)
        self.library = compile_controller(self.exported, flags)
        lib = self.library
        self._p = ctypes.create_string_buffer(lib.sizeof_params)
        self._s = ctypes.create_string_buffer(lib.sizeof_state)
        lib.lib.shim_default_params(self._p)
        self._n_state = sum(f.count for f in self.exported.layout.state)
        self._reads_ref = self.exported.layout.reads_ref
        self._u = np.zeros(self.m)
        self._started = False

    def gains(self) -> dict[str, Any]:
        """The source controller's gains."""
        return self.source.gains()

    def reset(self, dt: float) -> None:
        """Start a new run with sample time ``dt`` [s] (``init`` of the C code; raises if it refuses)."""
        dt = positive_scalar(dt, "dt")
        self.library.lib.shim_set_dt(self._p, dt)
        code = self.library.lib.shim_init(self._p, self._s)
        if code != 0:
            raise InputError(f"{self.exported.prefix}_init refused parameter field {-code}")
        self._started = True

    @property
    def state(self) -> np.ndarray | None:
        """The C state struct as float64, in the layout of the Python controller's state vector."""
        if not self._started:
            return None
        real = 8 if self.precision == "double" else 4
        out = np.zeros(self.library.sizeof_state // real)
        self.library.lib.shim_state(self._s, _ptr(out))
        return out[: self._n_state]  # float builds append compensation terms

    def step(
        self,
        t: float,
        y: np.ndarray,
        y_m: np.ndarray,
        *,
        x_m: np.ndarray | None = None,
        x_m_dot: np.ndarray | None = None,
        x_m_ddot: np.ndarray | None = None,
        x: np.ndarray | None = None,
        dt: float | None = None,
    ) -> np.ndarray:
        """U at ``t`` from ``y`` and ``y_m`` (and the reference signals where the law reads them).

        ``x`` is accepted and ignored (no exported controller reads the plant state); a ``dt``
        other than the one given to :meth:`reset` is refused (the C code has a fixed sample time).
        """
        if not self._started:
            raise InputError("call reset(dt) before step()")
        if dt is not None:
            raise InputError("the exported C controller runs at the fixed dt given to reset()")
        yv = np.ascontiguousarray(as_vector(y, "y", self.m))
        ymv = np.ascontiguousarray(as_vector(y_m, "y_m", self.m))
        ref = None
        if self._reads_ref:
            if x_m is None or x_m_dot is None or x_m_ddot is None:
                raise InputError(f"controller {self.name} needs x_m, x_m_dot and x_m_ddot at every step")
            ref = np.ascontiguousarray(np.concatenate([np.ravel(x_m), np.ravel(x_m_dot), np.ravel(x_m_ddot)]), float)
        self.library.lib.shim_step(
            self._p, self._s, _ptr(yv), _ptr(ymv), None if ref is None else _ptr(ref), _ptr(self._u)
        )
        return self._u.copy()

    def run(self, y: np.ndarray, y_m: np.ndarray, ref: np.ndarray | None = None) -> np.ndarray:
        """Step through recorded inputs (rows of ``y``, ``y_m`` and ``ref``) in one C call; returns u per row."""
        Y = np.ascontiguousarray(y, dtype=float)
        YM = np.ascontiguousarray(y_m, dtype=float)
        if Y.ndim != 2 or Y.shape[1] != self.m or YM.shape != Y.shape:
            raise InputError(f"y and y_m must be (samples, {self.m}) arrays of the same shape")
        R = None
        if self._reads_ref:
            if ref is None or np.shape(ref)[0] != Y.shape[0]:
                raise InputError(f"controller {self.name} needs one row of [x_m, x_m', x_m''] per sample")
            R = np.ascontiguousarray(ref, dtype=float)
        U = np.zeros_like(Y)
        if not self._started:
            raise InputError("call reset(dt) before run()")
        self.library.lib.shim_run(
            self._p, self._s, Y.shape[0], _ptr(Y), _ptr(YM), None if R is None else _ptr(R), _ptr(U)
        )
        return U

    def closed_loop(self, plant: Any, reference: Any, x0: object, options: Any) -> Any:
        """The compiled engine's closed loop with this C controller, entirely in C (verification).

        Only the Table 7.2 kind of set-up: forward Euler, one step per sample, no actuator limits,
        no additive disturbance (anything else: use :func:`risefly.engine.simulate_python`).
        Returns a :class:`risefly.record.SimulationRecord` like :func:`risefly.engine.simulate`'s.
        """
        from risefly.engine.compiled import build_record, check_loop

        opt = options
        if opt.integrator != "euler" or opt.substeps != 1 or opt.limits is not None or opt.disturbance is not None:
            raise InputError("the C closed loop runs Euler, 1 substep, no limits, no disturbance; use simulate_python")
        x = np.array(check_loop(plant, self, reference, x0), dtype=float)  # type: ignore[arg-type]
        from risefly.engine.plant_arrays import plant_arrays

        cp = plant_arrays(plant)  # raises InputError for a Python extra_f
        n, m = plant.n, plant.m
        xm = np.array(reference.x_m0, dtype=float)
        um = np.ascontiguousarray(reference.sample_inputs(opt.input_times()), dtype=float)
        N = opt.n_steps + 1
        Y, YM, U = np.zeros((N, m)), np.zeros((N, m)), np.zeros((N, m))
        mats = [np.ascontiguousarray(a, dtype=float) for a in (cp.A, cp.B, cp.C, reference.A_m, reference.B_m)]
        ints = [
            np.ascontiguousarray(a, dtype=f"i{ctypes.sizeof(ctypes.c_long)}")
            for a in (cp.nl_state, cp.nl_of, cp.nl_function)
        ]
        floats = [np.ascontiguousarray(a, dtype=float) for a in (cp.nl_coefficient, cp.gust_vector, cp.gust_params)]
        self.reset(opt.dt)
        lp = ctypes.POINTER(ctypes.c_long)
        count = self.library.lib.rf_closed_loop(
            self._p, self._s, n, m, um.shape[1], opt.n_steps, opt.dt, opt.divergence_bound,
            *(_ptr(a) for a in mats), len(cp.nl_coefficient), *(a.ctypes.data_as(lp) for a in ints),
            *(_ptr(a) for a in floats), _ptr(um), _ptr(x), _ptr(xm), _ptr(Y), _ptr(YM), _ptr(U),
        )  # fmt: skip
        if count < 0:
            raise InputError(f"the C closed loop supports at most 64 states, plant {plant.name} has {n}")
        # the loop keeps only y, y_m and u; x, x_m are not recorded (NaN)
        series = {
            "x": np.full((count, n), np.nan),
            "x_m": np.full((count, n), np.nan),
            "y": Y[:count],
            "y_m": YM[:count],
            "u": U[:count],
            "u_cmd": U[:count],
        }
        status = 0 if count == N else 2
        meta = {"controller": self.name, "backend": f"c ({self.precision})", "controller_state": self.state}
        return build_record(plant, opt.dt, np.arange(count) * opt.dt, series, 0.0, meta, status, 0)

    def limit(self, y: np.ndarray, y_m: np.ndarray, u: np.ndarray, u_max: np.ndarray) -> np.ndarray:
        """The C ``limit``: u clipped to ``u_max`` with the anti-windup of the robust family."""
        args = [np.ascontiguousarray(as_vector(v, name, self.m)) for v, name in ((y, "y"), (y_m, "y_m"), (u, "u"))]
        umax = np.ascontiguousarray(np.broadcast_to(np.asarray(u_max, dtype=float), (self.m,)))
        out = np.zeros(self.m)
        self.library.lib.shim_limit(self._p, self._s, *(_ptr(a) for a in args), _ptr(umax), _ptr(out))
        return out


def simulate_c(scenario: Any, precision: str = "double") -> Any:
    """Run a scenario with its controller exported to C, in :func:`risefly.engine.simulate_python`.

    The record's ``meta["backend"]`` says ``"c"`` and which precision.
    """
    from risefly.engine import simulate_python

    sc = scenario
    ctrl = CController(sc.controller, sc.options.dt, precision)
    rec = simulate_python(sc.plant, ctrl, sc.reference, sc.x0, sc.options)  # type: ignore[arg-type]
    rec.meta["backend"] = f"c ({precision})"
    return rec


_SAMPLE = """\
#include <stddef.h>
#include "risefly_refmodel.h"
#include "{base}.h"
typedef {p}_real real;
/* one flight sample as risefly.fdm.sample.flight_sample does it, with the exported C */
void rf_flight_sample(const {p}_params *p, {p}_state *s, const rf_refmodel_params *rp, rf_refmodel_state *rs,
    const double *y, const double *um, const double *umax, double *ym, double *ucmd, double *uapp, double *xm)
{{
    real yy[{up}_M], uu[RF_REFMODEL_NU], lim[{up}_M], yym[{up}_M], ref[3 * RF_REFMODEL_N], uc[{up}_M], ua[{up}_M];
    int i;
    for (i = 0; i < {up}_M; ++i) {{ yy[i] = (real)y[i]; lim[i] = (real)umax[i]; }}
    for (i = 0; i < RF_REFMODEL_NU; ++i) uu[i] = (real)um[i];
    rf_refmodel_step(rp, rs, uu, yym, {ref});
    {p}_step(p, s, yy, yym, {ref}, uc);
    {p}_limit(p, s, yy, yym, uc, lim, ua);
    for (i = 0; i < {up}_M; ++i) {{ ym[i] = (double)yym[i]; ucmd[i] = (double)uc[i]; uapp[i] = (double)ua[i]; }}
    for (i = 0; i < RF_REFMODEL_N; ++i) xm[i] = (double)rs->x_m[i];
}}
int rf_flight_init(const rf_refmodel_params *rp, rf_refmodel_state *rs, const {p}_params *p, {p}_state *s)
{{
    rf_refmodel_reset(rp, rs);
    return {p}_init(p, s);
}}
size_t rf_flight_sizes(int which)
{{
    return which == 0 ? sizeof({p}_params) : which == 1 ? sizeof({p}_state) : which == 2 ? sizeof(rf_refmodel_params)
        : sizeof(rf_refmodel_state);
}}
void rf_flight_defaults({p}_params *p, rf_refmodel_params *rp)
{{
    const {p}_params v = {up}_PARAMS_INIT;
    const rf_refmodel_params w = RF_REFMODEL_PARAMS_INIT;
    *p = v;
    *rp = w;
}}
"""


class CFlightSample:
    """The exported C doing one flight sample: reference model (3.1) ZOH step, controller, limits.

    The C counterpart of :func:`risefly.fdm.sample.flight_sample` (what ``risefly fly --backend c``
    runs): ``risefly_refmodel.c`` forms y_m and the reference signals and advances x_m exactly,
    the controller steps, and its ``limit`` clips to the actuator range with the thesis family's
    anti-windup.

    Parameters
    ----------
    controller : Controller
    reference : ReferenceModel
    C : ndarray (m, n)
        Output matrix (y_m = C x_m).
    dt : float
    precision : {"double", "float"}
    """

    def __init__(self, controller: Controller, reference: Any, C: np.ndarray, dt: float, precision: str = "double"):
        from risefly.export.refmodel import refmodel_sources

        cc = compiler()
        if cc is None:
            raise InputError("no C compiler found: install one (e.g. apt-get install gcc) or set CC")
        ex = generate(controller, dt, precision)
        rh, rc = refmodel_sources(reference, np.asarray(C, dtype=float), dt, "flight", precision)
        reads_ref = ex.layout.reads_ref
        glue = _SAMPLE.format(base=ex.base, p=ex.prefix, up=f"RF_{ex.name.upper()}", ref="ref" if reads_ref else "NULL")
        flags = ["-std=c99", "-fPIC", "-shared", "-O2"]
        key = hashlib.sha256("\0".join([ex.header, ex.source, rh, rc, glue, cc, *flags]).encode()).hexdigest()[:20]
        where = cache_dir() / f"flight_{ex.base}_{precision}_{key}"
        lib_path = where / "libflight.so"
        if not lib_path.exists():
            where.mkdir(parents=True, exist_ok=True)
            ex.write(where)
            for fname, text in (("risefly_refmodel.h", rh), ("risefly_refmodel.c", rc), ("glue.c", glue)):
                (where / fname).write_text(text)
            tmp = lib_path.with_suffix(f".{os.getpid()}.tmp")
            sources = [str(where / f) for f in (f"{ex.base}.c", "risefly_refmodel.c", "glue.c")]
            proc = subprocess.run(
                [cc, *flags, f"-I{where}", "-o", str(tmp), *sources, "-lm"], capture_output=True, text=True
            )
            if proc.returncode != 0:
                lines = proc.stderr.strip().splitlines() or ["(no message)"]
                first = next((ln for ln in lines if "error" in ln), lines[0])
                raise InputError(f"the C compiler rejected the flight sample: {first}")
            os.replace(tmp, lib_path)
        lib = ctypes.CDLL(str(lib_path))
        vp = ctypes.c_void_p
        lib.rf_flight_sample.argtypes = [vp, vp, vp, vp] + [_DOUBLE] * 7
        lib.rf_flight_sample.restype = None
        lib.rf_flight_init.argtypes = [vp, vp, vp, vp]
        lib.rf_flight_init.restype = ctypes.c_int
        lib.rf_flight_sizes.argtypes = [ctypes.c_int]
        lib.rf_flight_sizes.restype = ctypes.c_size_t
        lib.rf_flight_defaults.argtypes = [vp, vp]
        lib.rf_flight_defaults.restype = None
        self.lib, self.exported, self.m, self.n = lib, ex, controller.m, reference.A_m.shape[0]
        self._p, self._s, self._rp, self._rs = (
            ctypes.create_string_buffer(int(lib.rf_flight_sizes(i))) for i in range(4)
        )
        self.reset()

    def reset(self) -> None:
        """Back to the exported parameters and the initial controller and reference-model state."""
        self.lib.rf_flight_defaults(self._p, self._rp)
        if self.lib.rf_flight_init(self._rp, self._rs, self._p, self._s) != 0:
            raise InputError(f"{self.exported.prefix}_init refused the exported parameters")

    def sample(
        self, y: np.ndarray, u_m: np.ndarray, limits: np.ndarray, x_m: np.ndarray, y_m: np.ndarray,
        u: np.ndarray, u_app: np.ndarray,
    ) -> None:  # fmt: skip
        """One sample: fills ``y_m``, ``u`` (command), ``u_app`` (applied) and ``x_m`` (advanced to t + dt)."""
        arrs = [np.ascontiguousarray(a, dtype=float) for a in (y, u_m, limits)]
        self.lib.rf_flight_sample(
            self._p, self._s, self._rp, self._rs, *(_ptr(a) for a in arrs), _ptr(y_m), _ptr(u), _ptr(u_app), _ptr(x_m)
        )

    def bind(
        self, y: np.ndarray, limits: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, u: np.ndarray, u_app: np.ndarray
    ) -> Callable[[int], None]:
        """:meth:`sample` on fixed arrays, as a function of the address of ``u_m`` only.

        For a loop that samples every tick into the same arrays (``risefly rig run --backend c``):
        the pointers are taken once, so a call costs one foreign call with integer arguments.
        The arrays must stay alive and C-contiguous float64 (checked here).
        """
        arrays = (y, limits, x_m, y_m, u, u_app)
        for a in arrays:
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError("bind() needs C-contiguous float64 arrays")
        fn = ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 11)(("rf_flight_sample", self.lib))
        state = [ctypes.addressof(b) for b in (self._p, self._s, self._rp, self._rs)]
        ay, al, axm, aym, au, aua = (a.ctypes.data for a in arrays)

        def sample_at(u_m_address: int, _keep: tuple = (arrays, self)) -> None:
            fn(*state, ay, u_m_address, al, aym, au, aua, axm)

        return sample_at
