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
from ..sim.gil_step import addresses, libc_clock_addresses, mj_step_address
from ..shared.states import HOLD, TRACKING, DriveState
from . import steady_kernel as sk

_compiled = None                 # (the kernel compiled, why) or (None, why not)


def _register_for_numba() -> None:
    """The kernel's callees callable from numba: the PID and the model's kernels as they are (their
    one source; model/compiled.py compiles the same functions), mj_step_at as a
    call of the function at an address (an llvmlite intrinsic: nothing process-specific is
    compiled in, so the kernel caches)."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic, overload, register_jitable

    from ..control.pid import pid3
    from ..model.fastpath import fk3, inverse_dynamics3
    for fn in (pid3, fk3, inverse_dynamics3):
        register_jitable(fn)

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

    i32, i64 = ir.IntType(32), ir.IntType(64)
    timespec = ir.LiteralStructType([i64, i64])                  # (x86_64 / aarch64 Linux: time_t, long)

    @intrinsic
    def _clock(typingctx, fn):
        def codegen(context, builder, signature, args):
            ts = builder.alloca(timespec)
            f = builder.inttoptr(args[0], ir.FunctionType(i32, [i32, timespec.as_pointer()]).as_pointer())
            builder.call(f, [ir.Constant(i32, _CLOCK_MONOTONIC), ts])
            sec = builder.load(builder.gep(ts, [ir.Constant(i32, 0), ir.Constant(i32, 0)]))
            nsec = builder.load(builder.gep(ts, [ir.Constant(i32, 0), ir.Constant(i32, 1)]))
            return builder.add(builder.mul(sec, ir.Constant(i64, 1_000_000_000)), nsec)
        return types.int64(types.int64), codegen

    @intrinsic
    def _nap(typingctx, fn, t):
        def codegen(context, builder, signature, args):
            ts = builder.alloca(timespec)
            g = ir.Constant(i64, 1_000_000_000)
            builder.store(builder.sdiv(args[1], g), builder.gep(ts, [ir.Constant(i32, 0), ir.Constant(i32, 0)]))
            builder.store(builder.srem(args[1], g), builder.gep(ts, [ir.Constant(i32, 0), ir.Constant(i32, 1)]))
            p = timespec.as_pointer()
            f = builder.inttoptr(args[0], ir.FunctionType(i32, [i32, i32, p, p]).as_pointer())
            builder.call(f, [ir.Constant(i32, _CLOCK_MONOTONIC), ir.Constant(i32, _TIMER_ABSTIME), ts,
                             ir.Constant(p, None)])
            return context.get_dummy_value()
        return types.void(types.int64, types.int64), codegen

    @intrinsic
    def _flag(typingctx, addr):
        def codegen(context, builder, signature, args):
            return builder.load_atomic(builder.inttoptr(args[0], i64.as_pointer()), "acquire", 8)
        return types.int64(types.int64), codegen

    overload(sk.now_ns)(lambda fn: lambda fn: _clock(fn))
    overload(sk.sleep_until)(lambda fn, t: lambda fn, t: _nap(fn, t))
    overload(sk.flag_at)(lambda addr: lambda addr: _flag(addr))
    register_jitable(sk.servo_period)
    register_jitable(sk.steady_period)


_CLOCK_MONOTONIC, _TIMER_ABSTIME = 1, 1     # <time.h> (Linux)


def kernel():
    """(steady_period compiled, or None; the line that says which and why)."""
    return _kernels()[0], _kernels()[2]


def run_kernel():
    """steady_run compiled (the composed loop's steady runs), or None."""
    return _kernels()[1]


def _kernels():
    global _compiled
    if _compiled is None:
        import os

        from ..shared.jit import jit_decorator
        jit, why = jit_decorator(nogil=True)           # (a steady run sleeps to its deadlines: never with the GIL)
        if os.environ.get("DELTA_STEADY", "1") == "0":
            jit, why = None, "DELTA_STEADY=0"
        if jit is None:
            _compiled = (None, None, f"{why}: every period on the Python path")
            return _compiled
        try:
            addr = mj_step_address()
            _register_for_numba()
            k, run = jit(sk.steady_period), jit(sk.steady_run)
            C = np.zeros(sk.C_SIZE)
            C[sk.C_MODE] = sk.PID_MODE                # a reference of 0 samples: REFERENCE_END at once
            args = (C, np.zeros(sk.D_SIZE), np.zeros((6, 3)), np.zeros((2, 3)), np.zeros((1, 18)), np.zeros(40),
                    np.zeros(12), np.zeros(12), np.zeros(3), np.zeros((5, sk.ROW_WIDTH)))
            k(*args, 0, addr, 0, 0)
            L, flag = np.zeros(sk.L_SIZE, dtype=np.int64), np.zeros(1, dtype=np.int64)
            L[sk.L_CLOCK], L[sk.L_SLEEP] = libc_clock_addresses()
            L[sk.L_WAKE], L[sk.L_CAP], L[sk.L_MAXCATCH], L[sk.L_PERIOD] = flag.ctypes.data, 5, 1, 200_000
            run(*args, addr, 0, 0, L, np.zeros((4, 3), dtype=np.int64))
        except Exception as e:                        # no compiler, llvmlite, libmujoco, an unwritable cache
            _compiled = (None, None, f"steady periods not compiled ({type(e).__name__}: {e}): every period on the Python path")
            return _compiled
        from ..control.rt_loop import compile_ring
        ring = compile_ring()                         # (the runs' ticks into the loop's statistics)
        _compiled = (k, run, f"steady periods compiled by {why}"
                     + ("" if ring.startswith("compiled") else f"; their ticks recorded in Python ({ring})"))
    return _compiled


def status() -> str:
    return kernel()[1]


class SteadyPeriods:
    """The steady periods of one controller core and one sim (the composed loop in realtime; tests);
    core None: the sim's idle periods only (:meth:`arm_idle`)."""

    def __init__(self, core, sim, compiled: bool = True):
        """compiled=False: the kernel on CPython (the tests' reference for the compiled one)."""
        k, self.why = kernel()
        if not compiled and k is not None:
            k, self.why = sk.steady_period, "steady periods on CPython (the kernel's reference)"
        self.k = k
        self.run_k = (run_kernel() if compiled else sk.steady_run) if k is not None else None
        self.core, self.sim = core, sim
        self.C, self.D = np.zeros(sk.C_SIZE), np.zeros(sk.D_SIZE)
        self.armed = False
        self.ran = 0                      # steady periods since arm
        self.total = 0                    # steady periods in all
        self.ff_updates = 0               # feedforward updates the last settled run made
        self.fallbacks = [0] * 6          # periods that ran on the Python path by the kernel's code
        d = sim.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self.D[sk.D_ADR:sk.D_ADR + 6] = sim._arm_q + sim._arm_v
        self.D[sk.D_PADR:sk.D_PADR + 3] = sim.mj.plat_q
        self._addr = mj_step_address() if k is not None else 0
        self._m, self._d = addresses(sim.model, d)
        self._plan_key = None
        self._ref = None                  # the reference the plan is for, and its rows packed (R)
        self._R = self._R_hold = np.zeros((1, 18))
        self.idle = False                 # armed in IDLE_MODE (arm_idle)
        self._G0, self._S0, self._K0 = np.zeros((6, 3)), np.zeros((2, 3)), np.zeros(40)   # (its kernel's unused)
        self._G, self._S, self._K, self._Rnow = self._G0, self._S0, self._K0, self._R_hold

    # ------------------------------------------------------------ the hand-off
    def _plan(self, key, st, ref) -> None:
        """What stays fixed while the controller's state, reference and configuration do."""
        core = self.core
        cfg, cmd = core.cfg, core.command
        sv = cfg.supervision
        C = self.C
        C[sk.C_RATE], C[sk.C_DYN], C[sk.C_DEC] = cfg.update_rate, cfg.dynamics_rate, cfg.decimation
        C[sk.C_INTERP], C[sk.C_LIM], C[sk.C_DT] = bool(cfg.ff_interpolation), cfg.torque_limit, cmd.pid.dt
        C[sk.C_FE:sk.C_FE + 3] = sv.following_error
        C[sk.C_VMAX], C[sk.C_AGE], C[sk.C_CF] = sv.max_joint_speed, sv.max_command_age, sv.cartesian_following_error
        if st == TRACKING:
            C[sk.C_MODE] = sk.PID_FF_MODE if cfg.mode == ControlMode.PID_FF else sk.PID_MODE
            C[sk.C_T0], C[sk.C_N] = ref.t0, ref.n
            tol = ref.tolerances.path if ref.tolerances is not None else core.constraints.defaults(cfg).path
            C[sk.C_PATH] = not ref.stop_reason
            C[sk.C_PTOL:sk.C_PTOL + 3] = tol.position
            C[sk.C_VTOL:sk.C_VTOL + 3] = tol.velocity if tol.checks_velocity else (0.0, 0.0, 0.0)
            C[sk.C_CTOL] = cfg.cartesian_trajectory_tolerance
            C[sk.C_HASP] = ref.p is not None
            self._acceleration_tolerances = tol.checks_acceleration
            if ref is not self._ref:
                cols = (ref.q, ref.qd, ref.qdd) + ((ref.p, ref.pd, ref.pdd) if ref.p is not None
                                                   else (np.full((ref.n, 9), np.nan),))
                self._R, self._ref = np.ascontiguousarray(np.hstack(cols), dtype=np.float64), ref
        else:
            C[sk.C_MODE] = sk.HOLD_MODE
            C[sk.C_HOLDQ:sk.C_HOLDQ + 3] = cmd.hold_q
            C[sk.C_HOLDTAU:sk.C_HOLDTAU + 3] = cmd.hold_tau
            C[sk.C_HASP] = cmd.hold_p is not None
            C[sk.C_HOLDP:sk.C_HOLDP + 3] = cmd.hold_p if cmd.hold_p is not None else (0.0, 0.0, 0.0)
            C[sk.C_PATH] = 0.0
        self._plan_key = key

    def arm(self, now: float) -> bool:
        """After a period of the Python path: can the next ones be steady?  If so the state they
        change is copied into the kernel's arrays (owned by it until :meth:`settle`).  (`now`:
        the controller's time of that period, for the caller's bookkeeping.)"""
        if self.armed or self.k is None:
            return self.armed
        core, sim = self.core, self.sim
        dr, cfg = sim.drives, core.cfg
        cmd = core.command
        st = core.state
        if not (dr.state == DriveState.ENABLED and dr._qs is None and not dr.awaiting_command
                and dr._delay is None and dr._enc_prev is not None and not dr.cfg.viscous and not dr.cfg.coulomb
                and core.drives.ready and cmd.pid.compiled and not core.wants_drives_off
                and getattr(core.robot.fast, "compiled", False)):
            return False
        ref = core.ref
        if st == TRACKING and ref is not None and cfg.mode in (ControlMode.PID, ControlMode.PID_FF):
            key = (st, cfg, ref, core.robot)
        elif st == HOLD and cmd.hold_q is not None:
            key = (st, cfg, cmd.hold_q, cmd.hold_p, cmd.hold_tau, core.robot)
        else:
            return False
        pk = self._plan_key                  # (by identity: a Reference's == would compare its arrays)
        if pk is None or len(pk) != len(key) or not all(a is b for a, b in zip(key, pk)):
            self._plan(key, st, ref)
        C = self.C
        C[sk.C_SLOT_PY] = (core.constraints.goal is not None) if st == HOLD else self._acceleration_tolerances
        ff = cmd.feedforward
        C[sk.C_SUPSLOT:sk.C_FF1 + 3] = [core.supervisor._slot, core.constraints.slot, core._last_cmd_t, ff._k,
                                        ff._next_k, *ff.ff, *ff._next]
        C[sk.C_FFN] = 0.0
        self._arm_drives()
        self._G, self._S, self._K = cmd.pid._G, cmd.pid._S, core.robot.fast.Ka
        self._Rnow = self._R if st == TRACKING else self._R_hold
        self.armed, self.ran, self.idle = True, 0, False
        return True

    def arm_idle(self) -> bool:
        """After a period of the Python path with the drives disabled and no controller commanding
        (none in the process, or one that is not active: its tick does nothing): can the next
        ones be the servo's periods alone (IDLE_MODE)?  The drives' and the sim's state copied in
        as by :meth:`arm`; the core, if any, is not touched."""
        if self.armed or self.k is None:
            return self.armed
        dr = self.sim.drives
        if not (dr.state == DriveState.DISABLED and dr._qs is None and dr._delay is None
                and dr._enc_prev is not None and not dr.cfg.viscous and not dr.cfg.coulomb):
            return False
        self._plan_key = None                 # (C holds no controller's plan now)
        self.C[sk.C_MODE] = sk.IDLE_MODE
        self._arm_drives()
        self._G, self._S, self._K, self._Rnow = self._G0, self._S0, self._K0, self._R_hold
        self.armed, self.ran, self.idle = True, 0, True
        return True

    def _arm_drives(self) -> None:
        sim = self.sim
        dr = sim.drives
        D = self.D
        D[sk.D_T], D[sk.D_STEPS], D[sk.D_PERIOD], D[sk.D_SUBSTEPS] = sim.t, sim.steps, sim.period, sim.substeps
        dc = dr.cfg
        D[sk.D_LIM], D[sk.D_ALPHA], D[sk.D_RES], D[sk.D_BETA], D[sk.D_OVERSPEED] = (
            dc.torque_limit, dr._alpha, dr._res, dr._beta, dc.overspeed)
        D[sk.D_LASTCMD:sk.D_STATE_END] = [dr._last_cmd_t, *dr._applied, *dr._vel, *dr._enc_prev, *dr._cmd,
                                          *sim._last_tau, 0.0, 0.0]

    def period(self, rows, r: int) -> int:
        """One steady period (armed), its row written into rows[r] (sk.ROW_WIDTH float64): sk.RAN,
        or the code of why it must run on the Python path (then nothing changed; :meth:`settle`
        before it runs)."""
        try:
            code = self.k(self.C, self.D, self._G, self._S, self._Rnow, self._K, self._qpos, self._qvel, self._ctrl,
                          rows, r, self._addr, self._m, self._d)
        except ArithmeticError:       # (FK or the model dividing by zero: raised before anything changed)
            code = sk.CHECK           # the Python path decides (MeasuredPlatform: no solution, a FAULT)
        if code == sk.RAN:
            self.ran += 1
        else:
            self.fallbacks[code] += 1
        return code

    def run(self, rows, L, T) -> int:
        """Steady periods on their deadlines (sk.steady_run; armed), their rows from rows[L[L_ROW]]
        on: sk.RUN_END (something is due on the Python side), or the code of the period that must
        run on the Python path (then nothing changed in it; :meth:`settle` before it runs).  L
        says where the run ended (the tick, its periods left, the next row) and T holds the ticks
        it completed."""
        r0 = int(L[sk.L_ROW])
        try:
            code = self.run_k(self.C, self.D, self._G, self._S, self._Rnow, self._K, self._qpos, self._qvel,
                              self._ctrl, rows, self._addr, self._m, self._d, L, T)
        except ArithmeticError:       # (in a period's FK or model: raised before that period changed anything)
            code = sk.CHECK
        self.ran += int(L[sk.L_ROW]) - r0
        if code != sk.RUN_END:
            self.fallbacks[code] += 1
        return code

    def latest(self, row):
        """What a steady period commanded, on its feedback, from its row (the kernel's state
        not read: a run may be going on): (t s, q, v, q_des, v_des, a_des, tau), as the Python
        path's tick leaves it."""
        x = row.tolist()
        return (x[0], x[1:4], x[4:7], x[13:16], x[sk.ROW_VREF:sk.ROW_VREF + 3], self.reference_acc(int(x[sk.ROW_K])),
                tuple(x[10:13]))

    def reference_acc(self, k):
        """The reference's acceleration at its sample(s) k (rad/s^2; a copy for an index array),
        zero while holding: what the periods commanded as a_des."""
        if self.C[sk.C_MODE] == sk.HOLD_MODE:
            return np.zeros(np.shape(k) + (3,))
        return self._Rnow[k, 6:9]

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
        d = self.D[sk.D_LASTCMD:sk.D_STATE_END].tolist()
        sim = self.sim
        dr = sim.drives
        dr._last_cmd_t, dr._applied, dr._vel, dr._enc_prev, dr._cmd = d[0], d[1:4], d[4:7], d[7:10], tuple(d[10:13])
        dr.accepted += int(d[16])
        dr.saturated += int(d[17])
        sim.steps = int(self.D[sk.D_STEPS])
        sim.t = float(self.D[sk.D_T])
        sim._last_tau = tuple(d[13:16])
        sim._enc = (list(dr._enc_prev), list(dr._vel))
        if self.idle:
            return n
        c = self.C[sk.C_SUPSLOT:sk.C_SIZE].tolist()
        core = self.core
        cmd = core.command
        o = sk.C_SUPSLOT                      # c[i - o]: C[i]
        core.supervisor._slot, core.constraints.slot = int(c[0]), int(c[1])
        core._last_cmd_t = c[sk.C_LASTCMD - o]
        core.ticks += n
        ff = cmd.feedforward
        if c[sk.C_FFN - o]:
            ff._k, ff._next_k = int(c[sk.C_FFK - o]), int(c[sk.C_NEXTK - o])
            ff.ff, ff._next = tuple(c[sk.C_FF0 - o:sk.C_FF0 - o + 3]), tuple(c[sk.C_FF1 - o:sk.C_FF1 - o + 3])
        self.ff_updates = int(c[sk.C_FFN - o])
        u = c[sk.C_U - o:sk.C_U - o + 3]
        cmd.pid.u = u
        cmd.last_u = tuple(u)
        cmd.last_tau = tuple(c[sk.C_TAU - o:sk.C_TAU - o + 3])
        cmd.did_ff = bool(c[sk.C_DIDFF - o])
        if self.C[sk.C_MODE] != sk.HOLD_MODE:
            cmd.last_des = (c[sk.C_QR - o:sk.C_QR - o + 3], c[sk.C_VR - o:sk.C_VR - o + 3])
            cmd.last_acc = self._ref.qdd[int(c[sk.C_K - o])]
        return n


if __name__ == "__main__":       # make venv: compile into the cache now
    import time
    t0 = time.perf_counter()
    line = status()
    print(f"[steady] {line} ({time.perf_counter() - t0:.1f} s)")
