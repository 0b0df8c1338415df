"""One steady servo period as one function of arrays (no ROS, no objects): the controller's tick,
the drives' period, MuJoCo's substeps, the encoder and the period's recorded row.  Plain Python
that numba compiles (shared/jit.py); run by CPython it is the reference path, and it repeats no
equation of the model or the PID: those are model/fastpath.py's ``inverse_dynamics3`` and ``fk3``
and control/pid.py's ``pid3``; mj_step is libmujoco's.  What it computes is what
ControllerCore.tick (TRACKING in pid / pid_ff, or HOLD) and DeltaSim.step compute for such a
period; which periods are steady, and the hand-off of the state, is closed_loop/steady.py.

It first checks every condition under which the Python path would do more than this - the
1 kHz slot has changed where its checks need Python (a goal pending, acceleration tolerances), a
feedforward update it cannot make (a joint reference), the reference has ended, a check of
supervision or of the path tolerances is crossed, the drives would trip on overspeed, the
forward kinematics or the model has no solution, the torque is not finite - and then returns
that code having changed nothing: the Python path runs the period and decides.  Otherwise it
runs the period and returns RAN.

Arrays (float64): C the controller's plan and state (C_* indices), D the drives' and the sim's
(D_* indices), G / S the PID's gains and state (pid3's), R the reference packed by row (q, qd,
qdd, p, pd, pdd: 18 columns), K the model's constants (fastpath.constants), rows the periods' rows
(row `r` is this period's: wire.SAMPLE_FIELDS, then ROW_PLAT, ROW_VREF, ROW_K).
"""
from __future__ import annotations

import math
import time

from ..control.pid import pid3
from ..model.fastpath import fk3, inverse_dynamics3
from ..sim.gil_step import int64_at, step_at

RAN, NEW_SLOT, FF_UPDATE, REFERENCE_END, CHECK, NOT_FINITE = 0, 1, 2, 3, 4, 5
WHY = {NEW_SLOT: "a 1 kHz goal check or acceleration tolerance check", FF_UPDATE: "a feedforward update of a joint reference",
       REFERENCE_END: "the reference's end", CHECK: "a check crossed or no solution (the Python path decides)",
       NOT_FINITE: "a value that is not finite"}

HOLD_MODE, PID_MODE, PID_FF_MODE = 0.0, 1.0, 2.0
IDLE_MODE = 3.0            # the drives disabled, no controller commanding: the servo's period alone

# C: the controller.  The plan (set by arm) ...
C_MODE, C_RATE, C_DYN, C_T0, C_N, C_DEC, C_INTERP, C_LIM, C_DT = range(9)
C_FE = 9                   # 3: supervision.<joint>.following_error (rad; 0: off)
C_VMAX, C_AGE, C_CF = 12, 13, 14    # supervision.max_joint_speed, .max_command_age, .cartesian.following_error
C_PTOL, C_VTOL = 15, 18    # 3 + 3: the path's position / velocity tolerances (0: off)
C_CTOL = 21                # constraints.cartesian.trajectory (0: off)
C_HOLDQ, C_HOLDTAU, C_HOLDP = 22, 25, 28   # 3 + 3 + 3: the held point, its gravity torque, its platform point
C_HASP = 31                # the held point / the reference has a platform point (Cartesian checks, the model term)
C_PATH = 32                # the path tolerances are checked (not on a stop's reference)
C_SLOT_PY = 33             # a new slot of the constraints needs Python (a goal pending; acceleration tolerances)
# ... and the state the steady periods change (copied in by arm, out by settle)
C_SUPSLOT, C_CONSLOT, C_LASTCMD = 34, 35, 36   # the supervisor's and the constraints' last slot; the core's _last_cmd_t
C_FFK, C_NEXTK = 37, 38    # the feedforward's last update's sample, its look-ahead's
C_FF0, C_FF1 = 39, 42      # 3 + 3: the feedforward held (recorded), its look-ahead
C_K, C_QR, C_VR, C_U, C_TAU = 45, 46, 49, 52, 55   # out: the last sample, its q, qd, the PID's u, tau
C_FFN, C_DIDFF = 58, 59    # out: feedforward updates made; the last period's
C_SIZE = 60

# D: the drives and the sim
D_T, D_STEPS, D_PERIOD, D_LIM, D_ALPHA, D_RES, D_BETA, D_OVERSPEED, D_SUBSTEPS = range(9)
D_ADR = 9                  # 6: the arms' qpos and qvel addresses
D_LASTCMD = 15             # the drives' _last_cmd_t
D_APPLIED, D_VEL, D_ENC, D_CMD, D_LASTTAU = 16, 19, 22, 25, 28   # 3 each
D_ACCEPTED, D_SATURATED = 31, 32   # counted during the steady run
D_STATE_END = 33           # (D_LASTCMD up to here: the state handed back and forth)
D_PADR = 33                # 3: the platform's qpos addresses
D_SIZE = 36

# a period's row: the samples row (wire.SAMPLE_FIELDS), then what its topics need besides
ROW_PLAT = 19              # 3: the platform's position at the period's start (the observers' ~/platform_position)
ROW_VREF = 22              # 3: the reference's velocity commanded (rad/s)
ROW_K = 25                 # the reference's sample commanded (0 in HOLD)
ROW_WIDTH = 26


def mj_step_at(fn: int, model: int, data: int) -> None:
    """libmujoco's mj_step(model, data) at address fn (CPython: sim/gil_step.py's call; compiled:
    steady.py's intrinsic)."""
    step_at(fn, model, data)


def steady_period(C, D, G, S, R, K, qpos, qvel, ctrl, rows, r, fn, model, data):
    """One steady period, or (having changed nothing) the code of why not."""
    if rows.shape[1] < ROW_WIDTH or r >= rows.shape[0]:
        return CHECK                              # (no room for its row: the Python path's)
    now = D[D_T]
    q0, q1, q2 = D[D_ENC], D[D_ENC + 1], D[D_ENC + 2]
    v0, v1, v2 = D[D_VEL], D[D_VEL + 1], D[D_VEL + 2]
    mode = C[C_MODE]
    if mode == IDLE_MODE:                         # (ComposedCycle.one_period without an answer: nothing commanded)
        nan = math.nan
        row = rows[r]
        row[0] = now
        row[1], row[2], row[3] = q0, q1, q2
        row[4], row[5], row[6] = v0, v1, v2
        row[7], row[8], row[9] = D[D_LASTTAU], D[D_LASTTAU + 1], D[D_LASTTAU + 2]
        for i in range(10, 19):
            row[i] = nan
        row[ROW_VREF], row[ROW_VREF + 1], row[ROW_VREF + 2], row[ROW_K] = nan, nan, nan, 0.0
        servo_period(D, qpos, qvel, ctrl, fn, model, data, row, 0.0, 0.0, 0.0)   # (ServoDrives.torque: 0 disabled)
        return RAN
    slot = int(now * C[C_DYN] + 1e-6)             # the 1 kHz slot (ControllerCore.tick)
    con_due = slot != C[C_CONSLOT] and (mode == HOLD_MODE or C[C_PATH])   # the constraints' 1 kHz checks
    if con_due and C[C_SLOT_PY]:
        return NEW_SLOT
    k = 0
    if mode == HOLD_MODE:
        r0, r1, r2 = C[C_HOLDQ], C[C_HOLDQ + 1], C[C_HOLDQ + 2]
        w0 = w1 = w2 = 0.0
        p0, p1, p2 = C[C_HOLDP], C[C_HOLDP + 1], C[C_HOLDP + 2]
    else:
        k = int(round((now - C[C_T0]) * C[C_RATE]))          # admission.sample_index
        if k >= C[C_N]:
            return REFERENCE_END
        k = max(k, 0)
        r0, r1, r2 = R[k, 0], R[k, 1], R[k, 2]
        w0, w1, w2 = R[k, 3], R[k, 4], R[k, 5]
        p0, p1, p2 = R[k, 9], R[k, 10], R[k, 11]
    if not (math.isfinite(q0 + q1 + q2 + v0 + v1 + v2) and math.isfinite(r0 + r1 + r2 + w0 + w1 + w2)):
        return NOT_FINITE
    # supervision's checks (Supervisor.check outside a stop), then the path's (Constraints.path_violation)
    fe0, fe1, fe2 = C[C_FE], C[C_FE + 1], C[C_FE + 2]
    if (fe0 and abs(r0 - q0) > fe0) or (fe1 and abs(r1 - q1) > fe1) or (fe2 and abs(r2 - q2) > fe2):
        return CHECK
    vmax = C[C_VMAX]
    if vmax and (abs(v0) > vmax or abs(v1) > vmax or abs(v2) > vmax):
        return CHECK
    if C[C_AGE] and now - C[C_LASTCMD] > C[C_AGE] + 1e-9:
        return CHECK
    if mode != HOLD_MODE and C[C_PATH]:
        t0, t1, t2 = C[C_PTOL], C[C_PTOL + 1], C[C_PTOL + 2]
        if (t0 and abs(r0 - q0) > t0) or (t1 and abs(r1 - q1) > t1) or (t2 and abs(r2 - q2) > t2):
            return CHECK
        t0, t1, t2 = C[C_VTOL], C[C_VTOL + 1], C[C_VTOL + 2]
        if (t0 and abs(w0 - v0) > t0) or (t1 and abs(w1 - v1) > t1) or (t2 and abs(w2 - v2) > t2):
            return CHECK
    # the 1 kHz Cartesian checks: the measured platform (FK, MeasuredPlatform) from the desired point
    sup_due = C[C_CF] and C[C_HASP] and slot != C[C_SUPSLOT]
    cart_due = con_due and mode != HOLD_MODE and C[C_CTOL] and C[C_HASP]
    if sup_due or cart_due:
        st, x, y, z = fk3(K, q0, q1, q2)
        if st:
            return CHECK
        dist = math.sqrt((x - p0) ** 2 + (y - p1) ** 2 + (z - p2) ** 2)
        if not math.isfinite(dist) or (sup_due and dist > C[C_CF]) or (cart_due and dist > C[C_CTOL]):
            return CHECK
    if max(abs(v0), abs(v1), abs(v2)) > D[D_OVERSPEED]:     # the drives' overspeed trip (ServoDrives.torque)
        return CHECK
    # the model term (Feedforward.along): held, interpolated, or updated every `decimation` samples
    ffk, nextk = C[C_FFK], C[C_NEXTK]
    f0, f1, f2 = C[C_FF0], C[C_FF0 + 1], C[C_FF0 + 2]
    n0, n1, n2 = C[C_FF1], C[C_FF1 + 1], C[C_FF1 + 2]
    interp = C[C_INTERP]
    did = mode == PID_FF_MODE and not (0 <= k - ffk < C[C_DEC])
    if did:
        if not C[C_HASP]:
            return FF_UPDATE
        if interp and k == ffk + C[C_DEC] and nextk == k:        # the look-ahead made at the last update
            f0, f1, f2 = n0, n1, n2
        else:
            a = inverse_dynamics3(K, R[k, 9], R[k, 10], R[k, 11], R[k, 12], R[k, 13], R[k, 14],
                                  R[k, 15], R[k, 16], R[k, 17], 0.0, 0.0, 0.0)
            if a[0]:
                return CHECK
            f0, f1, f2 = a[10], a[11], a[12]
        if interp:
            nextk = min(k + C[C_DEC], C[C_N] - 1)
            j = int(nextk)
            a = inverse_dynamics3(K, R[j, 9], R[j, 10], R[j, 11], R[j, 12], R[j, 13], R[j, 14],
                                  R[j, 15], R[j, 16], R[j, 17], 0.0, 0.0, 0.0)
            if a[0]:
                return CHECK
            n0, n1, n2 = a[10], a[11], a[12]
        ffk = k
    # the PID (JointCommand.tracking / .holding), then the torque
    u0, u1, u2 = pid3(G, S, r0, r1, r2, w0, w1, w2, q0, q1, q2, v0, v1, v2, C[C_DT])
    if mode == HOLD_MODE:
        c0, c1, c2 = u0 + C[C_HOLDTAU], u1 + C[C_HOLDTAU + 1], u2 + C[C_HOLDTAU + 2]
    elif mode == PID_FF_MODE:
        if interp:
            w = (k - ffk) / C[C_DEC]
            c0, c1, c2 = u0 + (f0 + w * (n0 - f0)), u1 + (f1 + w * (n1 - f1)), u2 + (f2 + w * (n2 - f2))
        else:
            c0, c1, c2 = u0 + f0, u1 + f1, u2 + f2
    else:
        c0, c1, c2 = u0, u1, u2
    lim = C[C_LIM]
    c0, c1, c2 = max(-lim, min(lim, c0)), max(-lim, min(lim, c1)), max(-lim, min(lim, c2))
    # committed from here (finite inputs, finite gains and state: a finite torque): the controller's state and outputs
    if sup_due:
        C[C_SUPSLOT] = slot
    if con_due and mode != HOLD_MODE:
        C[C_CONSLOT] = slot
    C[C_LASTCMD] = now
    C[C_FFK], C[C_NEXTK] = ffk, nextk
    C[C_FF0], C[C_FF0 + 1], C[C_FF0 + 2] = f0, f1, f2
    C[C_FF1], C[C_FF1 + 1], C[C_FF1 + 2] = n0, n1, n2
    C[C_FFN] += did
    C[C_DIDFF] = did
    C[C_K] = k
    C[C_QR], C[C_QR + 1], C[C_QR + 2] = r0, r1, r2
    C[C_VR], C[C_VR + 1], C[C_VR + 2] = w0, w1, w2
    C[C_U], C[C_U + 1], C[C_U + 2] = u0, u1, u2
    C[C_TAU], C[C_TAU + 1], C[C_TAU + 2] = c0, c1, c2
    # the period's row (ComposedCycle._record): t, position, velocity, effort, command, reference, feedforward
    row = rows[r]
    row[0] = now
    row[1], row[2], row[3] = q0, q1, q2
    row[4], row[5], row[6] = v0, v1, v2
    row[7], row[8], row[9] = D[D_LASTTAU], D[D_LASTTAU + 1], D[D_LASTTAU + 2]
    row[10], row[11], row[12] = c0, c1, c2
    row[13], row[14], row[15] = r0, r1, r2
    row[16], row[17], row[18] = f0, f1, f2          # Feedforward.ff (in HOLD: the held point's gravity torque)
    row[ROW_VREF], row[ROW_VREF + 1], row[ROW_VREF + 2] = w0, w1, w2
    row[ROW_K] = k
    # the drives: the command taken (ServoDrives.command), the period's torque (ServoDrives.torque)
    D[D_CMD], D[D_CMD + 1], D[D_CMD + 2] = c0, c1, c2
    D[D_LASTCMD] = now
    D[D_ACCEPTED] += 1
    dl = D[D_LIM]
    if abs(c0) > dl or abs(c1) > dl or abs(c2) > dl:
        D[D_SATURATED] += 1
        c0, c1, c2 = max(-dl, min(dl, c0)), max(-dl, min(dl, c1)), max(-dl, min(dl, c2))
    a = D[D_ALPHA]
    a0 = D[D_APPLIED] = D[D_APPLIED] + a * (c0 - D[D_APPLIED])
    a1 = D[D_APPLIED + 1] = D[D_APPLIED + 1] + a * (c1 - D[D_APPLIED + 1])
    a2 = D[D_APPLIED + 2] = D[D_APPLIED + 2] + a * (c2 - D[D_APPLIED + 2])
    servo_period(D, qpos, qvel, ctrl, fn, model, data, row, a0, a1, a2)
    return RAN


def servo_period(D, qpos, qvel, ctrl, fn, model, data, row, a0, a1, a2):
    """The servo's period with the torques (a0, a1, a2) applied (DeltaSim.step: MuJoCo's substeps,
    then the encoders), the platform's position at its start into the row."""
    q0, q1, q2 = D[D_ENC], D[D_ENC + 1], D[D_ENC + 2]
    v0, v1, v2 = D[D_VEL], D[D_VEL + 1], D[D_VEL + 2]
    # the physics (no joint friction: steady.py arms without it), from the platform here
    row[ROW_PLAT] = qpos[int(D[D_PADR])]
    row[ROW_PLAT + 1] = qpos[int(D[D_PADR + 1])]
    row[ROW_PLAT + 2] = qpos[int(D[D_PADR + 2])]
    ctrl[0], ctrl[1], ctrl[2] = a0, a1, a2
    for _ in range(int(D[D_SUBSTEPS])):
        mj_step_at(fn, model, data)
    steps = D[D_STEPS] + 1
    D[D_STEPS] = steps
    D[D_T] = steps * D[D_PERIOD]
    D[D_LASTTAU], D[D_LASTTAU + 1], D[D_LASTTAU + 2] = a0, a1, a2
    # the encoders (ServoDrives.encoder)
    x0, x1, x2 = qpos[int(D[D_ADR])], qpos[int(D[D_ADR + 1])], qpos[int(D[D_ADR + 2])]
    res = D[D_RES]
    if res > 0:
        x0 = math.floor(x0 / res + 0.5) * res
        x1 = math.floor(x1 / res + 0.5) * res
        x2 = math.floor(x2 / res + 0.5) * res
    if res == 0 and D[D_BETA] == 1.0:
        D[D_VEL] = qvel[int(D[D_ADR + 3])]
        D[D_VEL + 1] = qvel[int(D[D_ADR + 4])]
        D[D_VEL + 2] = qvel[int(D[D_ADR + 5])]
    else:
        b, dt = D[D_BETA], D[D_PERIOD]
        D[D_VEL] = v0 + b * ((x0 - q0) / dt - v0)
        D[D_VEL + 1] = v1 + b * ((x1 - q1) / dt - v1)
        D[D_VEL + 2] = v2 + b * ((x2 - q2) / dt - v2)
    D[D_ENC], D[D_ENC + 1], D[D_ENC + 2] = x0, x1, x2


# ---------------------------------------------------------------- a steady run: the periods on their deadlines
RUN_END = 6                # steady_run: something is due on the Python side (or the rows are full)

# L (int64): a steady run's loop.  In: the first tick (its start and deadline: the deadline loop's,
# rt_loop.DeadlineLoop), the period and the spin margin (ns, CLOCK_MONOTONIC: time.perf_counter_ns's
# clock), ServoNode.periods_due's origin, the first period count not to run here, the most periods
# a tick runs, libc's clock_gettime and clock_nanosleep, the address of the int64 another thread
# sets to end the run (an operation queued), the rows' capacity.  Out: the tick the run ended in
# (start, deadline, its periods not run here), the origin moved by dropped periods, the counts.
L_START, L_DEADLINE, L_PERIOD, L_MARGIN, L_T0, L_UNTIL, L_MAXCATCH, L_CLOCK, L_SLEEP, L_WAKE, L_CAP = range(11)
L_DUE, L_TICKS, L_DROPPED, L_CATCHUP, L_ROW = 11, 12, 13, 14, 15
L_SIZE = 16


def now_ns(fn: int) -> int:
    """CLOCK_MONOTONIC in ns by libc's clock_gettime at address fn (CPython: time.perf_counter_ns)."""
    return time.perf_counter_ns()


def sleep_until(fn: int, t: int) -> None:
    """Sleep until CLOCK_MONOTONIC time t ns (clock_nanosleep at address fn, TIMER_ABSTIME)."""
    d = t - time.perf_counter_ns()
    if d > 0:
        time.sleep(d * 1e-9)


def flag_at(addr: int) -> int:
    """The int64 at addr, read anew each time (compiled: an atomic load; another thread sets it)."""
    return int64_at(addr)


def steady_run(C, D, G, S, R, K, qpos, qvel, ctrl, rows, fn, model, data, L, T):
    """Steady periods on their deadlines (rt_loop.DeadlineLoop's: sleep to deadline - margin, spin
    to it, run the periods due, skip the deadlines overrun), from the tick L describes (its wait
    done by the caller) until something is due on the Python side: a period needs it (the
    steady_period code: nothing changed in that period), the period count L_UNTIL is reached,
    another thread set the flag at L_WAKE, or the rows or ticks would run out (RUN_END).  The
    return is always inside a tick: L_START / L_DEADLINE are that tick's, L_DUE its periods left
    for the Python path (0: at its end, the count reached or T full; not in T).  Periods due at a tick: ServoNode.periods_due's arithmetic, its excess
    over L_MAXCATCH dropped from sim time (L_DUE > 0 on entry: the first tick's periods left, its
    arithmetic done).  Rows from L_ROW on; T[i]: tick i's start, deadline, end (ns)."""
    start, deadline, period, margin = L[L_START], L[L_DEADLINE], L[L_PERIOD], L[L_MARGIN]
    clock, nap, wake, cap, maxc = L[L_CLOCK], L[L_SLEEP], L[L_WAKE], L[L_CAP], L[L_MAXCATCH]
    until, nt = L[L_UNTIL], T.shape[0]
    r = L[L_ROW]
    L[L_TICKS] = 0
    while True:
        L[L_START], L[L_DEADLINE] = start, deadline       # (L is where the run is, whatever raises)
        steps = int(D[D_STEPS])
        due = L[L_DUE]                                     # (> 0: the rest of a tick begun before)
        if due <= 0:
            due = (start - L[L_T0]) // period - steps      # ServoNode.periods_due
            if due > maxc:
                L[L_DROPPED] += due - maxc
                L[L_T0] += (due - maxc) * period
                due = maxc
            if due > 1:
                L[L_CATCHUP] += due - 1
            due = max(1, due)
        for i in range(due):
            L[L_DUE] = due - i
            code = RUN_END
            if steps + i < until and flag_at(wake) == 0 and r < cap:
                code = steady_period(C, D, G, S, R, K, qpos, qvel, ctrl, rows, r, fn, model, data)
            if code != RAN:
                return code
            r += 1
            L[L_ROW] = r
        L[L_DUE] = 0
        ticks = L[L_TICKS]
        if ticks == nt or D[D_STEPS] >= until:    # (T full, or the count reached: the caller records this tick)
            return RUN_END
        end = now_ns(clock)
        T[ticks, 0], T[ticks, 1], T[ticks, 2] = start, deadline, end
        L[L_TICKS] = ticks + 1
        deadline += period
        if end > deadline:               # overran into the next slot(s): skip them
            deadline += ((end - deadline) // period + 1) * period
        if deadline - margin > now_ns(clock):
            sleep_until(nap, deadline - margin)
        while now_ns(clock) < deadline:
            pass
        start = now_ns(clock)
