"""Steady servo periods compiled: the controller's tick and the servo's period as one call (no ROS).

Most 5 kHz periods are steady: the controller is TRACKING (pid, pid_ff) or in HOLD, the 1 kHz
slot's checks and the feedforward update have run, every per-tick check passes, the drives are
enabled and doing nothing on their own.  Such a period is arithmetic and two MuJoCo substeps,
and runs as one numba call (steady_kernel.py); every other period - a new slot, a feedforward
update, a check crossed, a state change, an operation of another thread - runs on the Python
path (ControllerCore.tick, DeltaSim.step), which stays the reference: the two record the same
periods bit for bit (test_steady.py).

The hand-off of the state (ros2_controllers' RealtimeBuffer idea, on one thread): :meth:`arm`,
after a period of the Python path, copies what a steady period changes - the drives' command,
current loop, encoder and watchdog, the sim's time, the controller's last command - into two
arrays, and from then on the kernel owns it; :meth:`settle` writes it back before anything else
runs (the Python path, an operation, a reader on the loop thread).  The PID's state is the PID's
own array (pid3's: shared, not copied).  Where numba does not compile, nothing is armed and every
period runs on the Python path, said in one line (:func:`status`).
"""
from __future__ import annotations

import numpy as np

from ..control.controller_config import ControlMode
from ..shared.states import HOLD, TRACKING, DriveState
from . import steady_kernel as sk

_compiled = None                 # (the kernel compiled, why) or (None, why not)


def _mj_step_address() -> tuple[int, object]:
    """(libmujoco's mj_step address, its ctypes function with the GIL kept): the library the
    binding loaded, as sim/gil_step.py finds it (and fences it: the same version)."""
    import ctypes

    import mujoco

    from ..sim.gil_step import _library
    lib = _library()
    if lib.mj_version() != mujoco.mj_version():
        raise OSError(f"libmujoco says version {lib.mj_version()}, the binding {mujoco.mj_version()}")
    return ctypes.cast(lib.mj_step, ctypes.c_void_p).value, lib.mj_step


def _register_for_numba() -> None:
    """pid3 and mj_step_at callable from numba: pid3 as it is (its one source), mj_step_at as a
    call of the function at an address (an llvmlite intrinsic: nothing process-specific is
    compiled in, so the kernel caches)."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic, overload, register_jitable

    from ..control.pid import pid3
    register_jitable(pid3)

    @intrinsic
    def _call(typingctx, fn, model, data):
        def codegen(context, builder, signature, args):
            p = ir.IntType(8).as_pointer()
            f = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [p, p]).as_pointer())
            builder.call(f, [builder.inttoptr(args[1], p), builder.inttoptr(args[2], p)])
            return context.get_dummy_value()
        return types.void(types.int64, types.int64, types.int64), codegen

    @overload(sk.mj_step_at)
    def _mj_step_at(fn, model, data):
        return lambda fn, model, data: _call(fn, model, data)


def kernel():
    """(steady_period compiled, or None; the line that says which and why)."""
    global _compiled
    if _compiled is None:
        from ..shared.jit import jit_decorator
        jit, why = jit_decorator(nogil=True)       # released like the binding's mj_step: the executor runs beside
        if jit is None:
            _compiled = (None, f"{why}: every period on the Python path")
            return _compiled
        try:
            addr, fn = _mj_step_address()
            sk._MJ_STEP[0] = fn
            _register_for_numba()
            k = jit(sk.steady_period)
            C = np.zeros(sk.C_SIZE)
            C[sk.C_SLOT] = -1.0                       # NEW_SLOT at once: compiled (or loaded), nothing stepped
            z3, a6 = np.zeros((1, 3)), np.zeros(6, dtype=np.int64)
            k(C, np.zeros(sk.D_SIZE), np.zeros((6, 3)), np.zeros((2, 3)), z3, z3, z3, np.zeros(12), np.zeros(12),
              np.zeros(3), a6, np.zeros(19), addr, 0, 0)
        except Exception as e:                        # no compiler, llvmlite, libmujoco, an unwritable cache
            _compiled = (None, f"steady periods not compiled ({type(e).__name__}: {e}): every period on the Python path")
            return _compiled
        _compiled = (k, f"steady periods compiled by {why}")
    return _compiled


def status() -> str:
    return kernel()[1]


class SteadyPeriods:
    """The steady periods of one controller core and one sim (the composed loop, lockstep)."""

    def __init__(self, core, sim, compiled: bool = True):
        """compiled=False: the kernel on CPython (the tests' reference for the compiled one)."""
        k, self.why = kernel()
        if not compiled and k is not None:
            k, self.why = sk.steady_period, "steady periods on CPython (the kernel's reference)"
        self.k = k
        self.core, self.sim = core, sim
        self.C, self.D = np.zeros(sk.C_SIZE), np.zeros(sk.D_SIZE)
        self.armed = False
        self.ran = 0                      # steady periods since arm
        self.total = 0                    # steady periods in all
        self.fallbacks = [0] * 6          # periods that ran on the Python path by the kernel's code
        d = sim.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._adr = np.array(sim._arm_q + sim._arm_v, dtype=np.int64)
        self._addr = _mj_step_address()[0] if k is not None else 0
        self._m, self._d = sim.model._address, d._address
        self._ref = None
        self._none = np.zeros((1, 3))      # the reference arrays' stand-in in HOLD

    @property
    def available(self) -> bool:
        return self.k is not None

    # ------------------------------------------------------------ the hand-off
    def arm(self, now: float) -> bool:
        """After a period of the Python path at controller time `now`: can the next ones be
        steady?  If so the state they change is copied into the kernel's arrays (owned by it until
        :meth:`settle`)."""
        if self.armed or self.k is None:
            return self.armed
        core, sim = self.core, self.sim
        dr, cfg = sim.drives, core.cfg
        cmd, pid = core.command, core.command.pid
        st = core.state
        if not (dr.state == DriveState.ENABLED and dr._qs is None and not dr.awaiting_command
                and dr._delay is None and dr._enc_prev is not None and not dr.cfg.viscous and not dr.cfg.coulomb
                and core.drives.ready and pid.compiled and not core.wants_drives_off):
            return False
        C = self.C
        if st == TRACKING and core.ref is not None and cfg.mode in (ControlMode.PID, ControlMode.PID_FF):
            ref = core.ref
            C[sk.C_MODE] = sk.PID_FF_MODE if cfg.mode == ControlMode.PID_FF else sk.PID_MODE
            C[sk.C_T0], C[sk.C_N] = ref.t0, ref.n
            tol = ref.tolerances.path if ref.tolerances is not None else core.constraints.defaults(cfg).path
            C[sk.C_PTOL:sk.C_PTOL + 3] = (0.0, 0.0, 0.0) if ref.stop_reason else tol.position
            C[sk.C_VTOL:sk.C_VTOL + 3] = (0.0, 0.0, 0.0) if ref.stop_reason else tol.velocity
            ff = cmd.feedforward
            C[sk.C_FFK] = ff._k
            C[sk.C_FF1:sk.C_FF1 + 3] = ff._next
            self._ref = ref
        elif st == HOLD and cmd.hold_q is not None:
            C[sk.C_MODE] = sk.HOLD_MODE
            C[sk.C_HOLDQ:sk.C_HOLDQ + 3] = cmd.hold_q
            C[sk.C_HOLDTAU:sk.C_HOLDTAU + 3] = cmd.hold_tau
            self._ref = None
        else:
            return False
        sv = cfg.supervision
        C[sk.C_SLOT] = int(now * cfg.dynamics_rate + 1e-6)
        C[sk.C_RATE], C[sk.C_DYN], C[sk.C_DEC] = cfg.update_rate, cfg.dynamics_rate, cfg.decimation
        C[sk.C_INTERP], C[sk.C_LIM], C[sk.C_DT] = bool(cfg.ff_interpolation), cfg.torque_limit, pid.dt
        C[sk.C_FE:sk.C_FE + 3] = sv.following_error
        C[sk.C_VMAX], C[sk.C_AGE], C[sk.C_LASTCMD] = sv.max_joint_speed, sv.max_command_age, core._last_cmd_t
        C[sk.C_FF0:sk.C_FF0 + 3] = cmd.feedforward.ff
        D, dc = self.D, dr.cfg
        D[sk.D_T], D[sk.D_STEPS], D[sk.D_PERIOD], D[sk.D_SUBSTEPS] = sim.t, sim.steps, sim.period, sim.substeps
        D[sk.D_LIM], D[sk.D_ALPHA], D[sk.D_RES], D[sk.D_BETA] = dc.torque_limit, dr._alpha, dr._res, dr._beta
        D[sk.D_OVERSPEED], D[sk.D_LASTCMD] = dc.overspeed, dr._last_cmd_t
        D[sk.D_APPLIED:sk.D_APPLIED + 3] = dr._applied
        D[sk.D_VEL:sk.D_VEL + 3] = dr._vel
        D[sk.D_ENC:sk.D_ENC + 3] = dr._enc_prev
        D[sk.D_CMD:sk.D_CMD + 3] = dr._cmd
        D[sk.D_LASTTAU:sk.D_LASTTAU + 3] = sim._last_tau
        D[sk.D_ACCEPTED] = D[sk.D_SATURATED] = 0.0
        self.armed, self.ran = True, 0
        return True

    @property
    def steps(self) -> int:
        """The sim's period count (armed: the kernel's; DeltaSim.steps is settled later)."""
        return int(self.D[sk.D_STEPS]) if self.armed else self.sim.steps

    @property
    def now(self) -> float:
        """s, sim time of the next period's feedback (armed: the kernel's)."""
        return float(self.D[sk.D_T]) if self.armed else self.sim.t

    def period(self, row) -> int:
        """One steady period (armed), its samples row written into `row` (19 float64): sk.RAN,
        or the code of why it must run on the Python path (then nothing changed; :meth:`settle`
        before it runs)."""
        ref = self._ref
        R = (ref.q, ref.qd, ref.qdd) if ref is not None else (self._none,) * 3
        code = self.k(self.C, self.D, self.core.command.pid._G, self.core.command.pid._S, R[0], R[1], R[2],
                      self._qpos, self._qvel, self._ctrl, self._adr, row, self._addr, self._m, self._d)
        if code == sk.RAN:
            self.ran += 1
        else:
            self.fallbacks[code] += 1
        return code

    def settle(self) -> int:
        """Disarm: the state the steady periods changed, back where the Python path keeps it.
        Returns how many periods ran since arm."""
        if not self.armed:
            return 0
        self.armed = False
        n, self.ran = self.ran, 0
        if n == 0:
            return 0
        self.total += n
        C, D = self.C, self.D
        core, sim = self.core, self.sim
        dr, cmd = sim.drives, core.command
        dr._cmd = tuple(D[sk.D_CMD:sk.D_CMD + 3].tolist())
        dr._last_cmd_t = float(D[sk.D_LASTCMD])
        dr._applied = D[sk.D_APPLIED:sk.D_APPLIED + 3].tolist()
        dr._vel = D[sk.D_VEL:sk.D_VEL + 3].tolist()
        dr._enc_prev = D[sk.D_ENC:sk.D_ENC + 3].tolist()
        dr.accepted += int(D[sk.D_ACCEPTED])
        dr.saturated += int(D[sk.D_SATURATED])
        sim.steps = int(D[sk.D_STEPS])
        sim.t = float(D[sk.D_T])
        sim._last_tau = tuple(D[sk.D_LASTTAU:sk.D_LASTTAU + 3].tolist())
        sim._enc = (list(dr._enc_prev), list(dr._vel))
        core.ticks += n
        core._last_cmd_t = float(C[sk.C_LASTCMD])
        u = C[sk.C_U:sk.C_U + 3].tolist()
        cmd.pid.u = u
        cmd.last_u = tuple(u)
        cmd.last_tau = tuple(C[sk.C_TAU:sk.C_TAU + 3].tolist())
        cmd.did_ff = False
        if C[sk.C_MODE] != sk.HOLD_MODE:
            cmd.last_des = (C[sk.C_QR:sk.C_QR + 3].tolist(), C[sk.C_VR:sk.C_VR + 3].tolist())
            cmd.last_acc = self._ref.qdd[int(C[sk.C_K])]
        self._ref = None
        return n
