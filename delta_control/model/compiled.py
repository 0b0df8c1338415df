"""The single-sample model compiled: fastpath.py's kernels (the same source, one copy of each
equation) JIT-compiled by numba, cached on disk (``cache=True``: compiled once, by ``make venv``
or at the first start, then loaded in ~0.1 s).

:func:`fast_model` gives a :class:`CompiledDelta` where numba imports and compiles, and the
Python :class:`~.fastpath.FastDelta` otherwise (also with ``DELTA_CONTROL_JIT=0``), saying once
which and why (:func:`status`).  Both give the same numbers (test_model.py: within 1e-12).
"""
from __future__ import annotations

import threading

import numpy as np

from ..shared.jit import jit_decorator
from . import fastpath as fp
from .params import DeltaParams

_lock = threading.Lock()
_kernels = None                  # (ik3, inverse_dynamics3, fk3) compiled, or False: not available
_why = ""


def _load():
    """Compile (or load from the cache) once per process."""
    global _kernels, _why
    with _lock:
        if _kernels is not None:
            return _kernels
        jit, version = jit_decorator()
        if jit is None:
            _kernels, _why = False, f"{version}: the model runs on its Python path"
            return _kernels
        try:
            ks = (jit(fp.ik3), jit(fp.inverse_dynamics3), jit(fp.fk3))
            K = np.array(fp.constants(DeltaParams.default()), dtype=np.float64)
            ks[0](K, 0.0, 0.0, 0.3)                       # compile (or load) each now, not in the loop
            ks[1](K, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            ks[2](K, 0.0, 0.0, 0.0)
        except Exception as e:                            # no compiler, an unwritable cache, ...
            _kernels, _why = False, f"numba could not compile the model ({type(e).__name__}: {e}): Python path"
            return _kernels
        _kernels, _why = ks, f"model compiled by {version}"
        return _kernels


def status() -> str:
    """One line: which path the model runs on, and why."""
    _load()
    return _why


class CompiledDelta(fp.FastDelta):
    """FastDelta whose ik, fk and inverse_dynamics run compiled (same arguments, same results)."""

    __slots__ = ("Ka", "_ik3", "_id3", "_fk3")
    compiled = True

    def __init__(self, params: DeltaParams, kernels):
        super().__init__(params)
        self.Ka = np.array(self.K, dtype=np.float64)
        self._ik3, self._id3, self._fk3 = kernels

    def ik(self, x: float, y: float, z: float):
        r = self._ik3(self.Ka, x, y, z)
        if r[0]:
            fp.raise_status(r[0], "ik", (x, y, z))
        return r[1], r[2], r[3]

    def inverse_dynamics(self, p, v, a, f=None):
        fx, fy, fz = (0.0, 0.0, 0.0) if f is None else f
        r = self._id3(self.Ka, p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2], fx, fy, fz)
        if r[0]:
            fp.raise_status(r[0], "id", p)
        return (r[1], r[2], r[3]), (r[4], r[5], r[6]), (r[7], r[8], r[9]), (r[10], r[11], r[12])

    def fk(self, t1: float, t2: float, t3: float):
        r = self._fk3(self.Ka, t1, t2, t3)
        if r[0]:
            fp.raise_status(r[0], "fk", (t1, t2, t3))
        return r[1], r[2], r[3]


def fast_model(params: DeltaParams) -> fp.FastDelta:
    """The single-sample model for these parameters: compiled where it can be."""
    ks = _load()
    return CompiledDelta(params, ks) if ks else fp.FastDelta(params)


if __name__ == "__main__":       # make venv: compile into the cache now
    import time
    t0 = time.perf_counter()
    line = status()
    print(f"[model] {line} ({time.perf_counter() - t0:.1f} s)")
