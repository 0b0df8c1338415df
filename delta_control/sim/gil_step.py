"""MuJoCo's mj_step with the GIL kept, on request (``DELTA_MJ_STEP=gil_held``): the one call into
libmujoco outside its Python binding (the package's other FFI, for rcl/rmw, is ros/plumbing/ffi.py).

The binding releases the GIL around every mj_step.  In the realtime composed loop that costs the
loop its turn: while the C code runs (~15 us) another Python thread takes the GIL, and the loop
waits to get it back - in the composed demo with the recorder on, the call's p50 / p99 / mean
went 45.9 / 607.5 / 65.1 us -> 32.3 / 122.7 / 38.6 us with the GIL kept.  But the release is also
what lets the node's executor run while the loop runs flat out: in lockstep (the tests) and in a
servo process whose switch interval is CPython's 5 ms, keeping the GIL starved the executor (FJT
goals started 1.7-3.6 s of sim time late, diagnostics stopped).  So the binding is the default,
and this is a measurement (bench/stage_bench.py) and an option for the realtime composed loop.

The call is libmujoco's own ``mj_step(const mjModel*, mjData*)`` on the library the binding
loaded (the same file, so the same loaded library), through ``ctypes.PyDLL`` (which keeps the
GIL) with the binding's own pointers (``MjModel._address``, ``MjData._address``): no struct is
declared here, so no layout can drift.  It is fenced at creation: the library's mj_version must
be the binding's, and two steps of a copy of the data through it must equal two steps through
the binding bit for bit.  Anything else - no such library, no ``_address``, another version, a
different result - and the binding is used, with the reason.

The steady periods' compiled deadline loop (closed_loop/steady_kernel.steady_run) calls mj_step,
libc's clock_gettime and clock_nanosleep by the addresses this module gives, and reads the flag
another thread sets by address (:func:`int64_at` is that read on the reference path).
"""
from __future__ import annotations

import copy
import ctypes
import os
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

ENV = "DELTA_MJ_STEP"


def _library():
    pkg = Path(mujoco.__file__).resolve().parent
    found = sorted(pkg.glob("libmujoco.so*")) + sorted(pkg.glob("libmujoco*.dylib")) + sorted(pkg.glob("mujoco.dll"))
    if not found:
        raise OSError(f"no libmujoco next to the binding in {pkg}")
    lib = ctypes.PyDLL(str(found[0]))
    lib.mj_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.mj_step.restype = None
    lib.mj_version.argtypes = []
    lib.mj_version.restype = ctypes.c_int
    return lib


def _same_result(fn, model, data) -> bool:
    a, b = copy.copy(data), copy.copy(data)
    mujoco.mj_step(model, a, 2)
    fn(model, b, 2)
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("qpos", "qvel", "qacc", "act")) \
        and a.time == b.time


def gil_held_stepper(model, data) -> tuple[Callable[[object, object, int], None], str]:
    """(step(model, data, n), '') - mj_step n times with the GIL held, if DELTA_MJ_STEP=gil_held
    asks for it - or the binding's mujoco.mj_step with '' (the default) or why the GIL-held call
    that was asked for is not used."""
    asked = os.environ.get(ENV, "")
    if asked in ("", "binding"):
        return mujoco.mj_step, ""
    if asked != "gil_held":
        return mujoco.mj_step, f"{ENV}={asked!r} is neither 'binding' nor 'gil_held': the binding's mj_step"
    try:
        lib = _library()
        if lib.mj_version() != mujoco.mj_version():
            raise OSError(f"libmujoco says version {lib.mj_version()}, the binding {mujoco.mj_version()}")
        mj_step = lib.mj_step

        def step(m, d, n: int = 1, _f=mj_step):
            pm, pd = m._address, d._address
            for _ in range(n):
                _f(pm, pd)
        if not _same_result(step, model, data):
            raise OSError("a step through libmujoco differs from the binding's")
        return step, ""
    except (OSError, AttributeError, TypeError) as e:
        return mujoco.mj_step, f"the binding's mj_step (it releases the GIL each period): {e}"


def mj_step_address() -> int:
    """The address of libmujoco's ``mj_step(const mjModel*, mjData*)`` in the library the binding
    loaded (fenced: the same version), for a compiled caller (closed_loop/steady.py); OSError if
    there is none."""
    lib = _library()
    if lib.mj_version() != mujoco.mj_version():
        raise OSError(f"libmujoco says version {lib.mj_version()}, the binding {mujoco.mj_version()}")
    return ctypes.cast(lib.mj_step, ctypes.c_void_p).value


def addresses(m, d) -> tuple[int, int]:
    """The binding's own pointers of an MjModel and an MjData (what libmujoco's functions take)."""
    return m._address, d._address


_BY_ADDRESS: dict = {}


def step_at(fn: int, model: int, data: int) -> None:
    """mj_step at address fn on (model, data) addresses, from Python (the GIL kept): a compiled
    caller's reference path."""
    f = _BY_ADDRESS.get(fn)
    if f is None:
        f = _BY_ADDRESS[fn] = ctypes.PYFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(fn)
    f(model, data)



def libc_clock_addresses() -> tuple[int, int]:
    """(clock_gettime, clock_nanosleep) in libc: the clock and the sleep of a compiled deadline
    loop (closed_loop/steady_kernel.steady_run calls them by address)."""
    libc = ctypes.CDLL(None)
    return tuple(ctypes.cast(f, ctypes.c_void_p).value for f in (libc.clock_gettime, libc.clock_nanosleep))


def int64_at(addr: int) -> int:
    """The int64 at an address, read now (a flag another thread sets; the compiled caller's
    reference path)."""
    return ctypes.c_int64.from_address(int(addr)).value
