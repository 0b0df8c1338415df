"""One steady servo period as one function of arrays (no ROS, no objects): the controller's tick,
the drives' period, MuJoCo's substeps, the encoder and the period's recorded row.  Plain Python
that numba compiles (shared/jit.py); run by CPython it is the reference path, and it repeats no
equation: the PID is control/pid.py's ``pid3``, mj_step is libmujoco's.  What it computes is
what ControllerCore.tick (TRACKING in pid / pid_ff, or HOLD) and DeltaSim.step compute for such a
period; which periods are steady, and the hand-off of the state, is closed_loop/steady.py.

It first checks every condition under which the Python path would do more than arithmetic - the
1 kHz slot has changed (its checks, the feedforward update), the reference has ended, a per-tick
check of supervision or of the path tolerances is crossed, the drives would trip on overspeed,
the torque is not finite - and then returns that code having changed nothing: the Python path
runs the period and decides.  Otherwise it runs the period and returns RAN.

Arrays (float64): C the controller's plan and state (C_* indices), D the drives' and the sim's
(D_* indices), G / S the PID's gains and state (pid3's), R the reference (q, qd, qdd: (n, 3)
each), row the period's row of /delta/servo/samples (19 values, wire.SAMPLE_FIELDS).
"""
from __future__ import annotations

import math

from ..control.pid import pid3

RAN, NEW_SLOT, FF_UPDATE, REFERENCE_END, CHECK, NOT_FINITE = 0, 1, 2, 3, 4, 5
WHY = {NEW_SLOT: "a new 1 kHz slot", FF_UPDATE: "a feedforward update", REFERENCE_END: "the reference's end",
       CHECK: "a check crossed (the Python path decides)", NOT_FINITE: "a torque that is not finite"}

HOLD_MODE, PID_MODE, PID_FF_MODE = 0.0, 1.0, 2.0

# C: the controller
C_MODE, C_SLOT, C_RATE, C_DYN, C_T0, C_N, C_FFK, C_DEC, C_INTERP, C_LIM, C_DT = range(11)
C_FE = 11                  # 3: supervision.<joint>.following_error (rad; 0: off)
C_VMAX, C_AGE, C_LASTCMD = 14, 15, 16     # supervision.max_joint_speed, .max_command_age; the core's _last_cmd_t
C_PTOL, C_VTOL = 17, 20    # 3 + 3: the path's position / velocity tolerances (0: off)
C_FF0, C_FF1 = 23, 26      # 3 + 3: the feedforward held (the recorded one), its look-ahead
C_HOLDQ, C_HOLDTAU = 29, 32   # 3 + 3: the held point, its gravity torque
C_K, C_QR, C_VR, C_U, C_TAU, C_ACC = 35, 36, 39, 42, 45, 48   # out: the last sample, its q, qd, the PID's u, tau, qdd
C_SIZE = 51

# D: the drives and the sim
D_T, D_STEPS, D_PERIOD, D_LIM, D_ALPHA, D_RES, D_BETA, D_OVERSPEED, D_SUBSTEPS = range(9)
D_LASTCMD = 9              # the drives' _last_cmd_t
D_APPLIED, D_VEL, D_ENC, D_CMD, D_LASTTAU = 10, 13, 16, 19, 22   # 3 each
D_ACCEPTED, D_SATURATED = 25, 26   # counted during the steady run
D_SIZE = 27


def mj_step_at(fn: int, model: int, data: int) -> None:
    """libmujoco's mj_step(model, data) at address fn (CPython: through ctypes, steady.py sets it)."""
    _MJ_STEP[0](model, data)


_MJ_STEP = [None]          # the ctypes function of the Python path (steady.py)


def steady_period(C, D, G, S, Rq, Rqd, Rqdd, qpos, qvel, ctrl, adr, row, fn, model, data):
    """One steady period, or (having changed nothing) the code of why not.  adr: the arms' qpos
    and qvel addresses (6, int64)."""
    now = D[D_T]
    q0, q1, q2 = D[D_ENC], D[D_ENC + 1], D[D_ENC + 2]
    v0, v1, v2 = D[D_VEL], D[D_VEL + 1], D[D_VEL + 2]
    if int(now * C[C_DYN] + 1e-6) != C[C_SLOT]:
        return NEW_SLOT
    mode = C[C_MODE]
    k = 0
    if mode == HOLD_MODE:
        r0, r1, r2 = C[C_HOLDQ], C[C_HOLDQ + 1], C[C_HOLDQ + 2]
        w0 = w1 = w2 = 0.0
    else:
        k = int(round((now - C[C_T0]) * C[C_RATE]))          # admission.sample_index
        if k >= C[C_N]:
            return REFERENCE_END
        k = max(k, 0)
        if mode == PID_FF_MODE and not (0 <= k - C[C_FFK] < C[C_DEC]):
            return FF_UPDATE
        r0, r1, r2 = Rq[k, 0], Rq[k, 1], Rq[k, 2]
        w0, w1, w2 = Rqd[k, 0], Rqd[k, 1], Rqd[k, 2]
    # supervision's per-tick checks (Supervisor.check outside a stop), then the path's (Constraints.path_violation)
    fe0, fe1, fe2 = C[C_FE], C[C_FE + 1], C[C_FE + 2]
    if (fe0 and abs(r0 - q0) > fe0) or (fe1 and abs(r1 - q1) > fe1) or (fe2 and abs(r2 - q2) > fe2):
        return CHECK
    vmax = C[C_VMAX]
    if vmax and (abs(v0) > vmax or abs(v1) > vmax or abs(v2) > vmax):
        return CHECK
    if C[C_AGE] and now - C[C_LASTCMD] > C[C_AGE] + 1e-9:
        return CHECK
    if mode != HOLD_MODE:
        t0, t1, t2 = C[C_PTOL], C[C_PTOL + 1], C[C_PTOL + 2]
        if (t0 and abs(r0 - q0) > t0) or (t1 and abs(r1 - q1) > t1) or (t2 and abs(r2 - q2) > t2):
            return CHECK
        t0, t1, t2 = C[C_VTOL], C[C_VTOL + 1], C[C_VTOL + 2]
        if (t0 and abs(w0 - v0) > t0) or (t1 and abs(w1 - v1) > t1) or (t2 and abs(w2 - v2) > t2):
            return CHECK
    if max(abs(v0), abs(v1), abs(v2)) > D[D_OVERSPEED]:     # the drives' overspeed trip (ServoDrives.torque)
        return CHECK
    # the PID and the mode's model term (JointCommand.tracking / .holding)
    u0, u1, u2 = pid3(G, S, r0, r1, r2, w0, w1, w2, q0, q1, q2, v0, v1, v2, C[C_DT])
    if mode == HOLD_MODE:
        f0, f1, f2 = C[C_HOLDTAU], C[C_HOLDTAU + 1], C[C_HOLDTAU + 2]
    elif mode == PID_FF_MODE:
        f0, f1, f2 = C[C_FF0], C[C_FF0 + 1], C[C_FF0 + 2]
        if C[C_INTERP]:
            w = (k - C[C_FFK]) / C[C_DEC]
            f0, f1, f2 = (f0 + w * (C[C_FF1] - f0), f1 + w * (C[C_FF1 + 1] - f1), f2 + w * (C[C_FF1 + 2] - f2))
    else:
        f0 = f1 = f2 = 0.0
    lim = C[C_LIM]
    if mode == PID_MODE:
        c0, c1, c2 = u0, u1, u2
    else:
        c0, c1, c2 = u0 + f0, u1 + f1, u2 + f2
    c0, c1, c2 = max(-lim, min(lim, c0)), max(-lim, min(lim, c1)), max(-lim, min(lim, c2))
    if not (math.isfinite(c0) and math.isfinite(c1) and math.isfinite(c2)):
        return NOT_FINITE
    # committed from here: the controller's outputs
    C[C_LASTCMD] = now
    C[C_K] = k
    C[C_QR], C[C_QR + 1], C[C_QR + 2] = r0, r1, r2
    C[C_VR], C[C_VR + 1], C[C_VR + 2] = w0, w1, w2
    C[C_U], C[C_U + 1], C[C_U + 2] = u0, u1, u2
    C[C_TAU], C[C_TAU + 1], C[C_TAU + 2] = c0, c1, c2
    if mode != HOLD_MODE:
        C[C_ACC], C[C_ACC + 1], C[C_ACC + 2] = Rqdd[k, 0], Rqdd[k, 1], Rqdd[k, 2]
    # the period's row (ComposedCycle._record): t, position, velocity, effort, command, reference, feedforward
    row[0] = now
    row[1], row[2], row[3] = q0, q1, q2
    row[4], row[5], row[6] = v0, v1, v2
    row[7], row[8], row[9] = D[D_LASTTAU], D[D_LASTTAU + 1], D[D_LASTTAU + 2]
    row[10], row[11], row[12] = c0, c1, c2
    row[13], row[14], row[15] = r0, r1, r2
    row[16], row[17], row[18] = C[C_FF0], C[C_FF0 + 1], C[C_FF0 + 2]       # the feedforward held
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
    # the physics (DeltaSim.step)
    ctrl[0], ctrl[1], ctrl[2] = a0, a1, a2       # (no joint friction: steady.py arms without it)
    for _ in range(int(D[D_SUBSTEPS])):
        mj_step_at(fn, model, data)
    steps = D[D_STEPS] + 1
    D[D_STEPS] = steps
    D[D_T] = steps * D[D_PERIOD]
    D[D_LASTTAU], D[D_LASTTAU + 1], D[D_LASTTAU + 2] = a0, a1, a2
    # the encoders (ServoDrives.encoder)
    x0, x1, x2 = qpos[adr[0]], qpos[adr[1]], qpos[adr[2]]
    res = D[D_RES]
    if res > 0:
        x0 = math.floor(x0 / res + 0.5) * res
        x1 = math.floor(x1 / res + 0.5) * res
        x2 = math.floor(x2 / res + 0.5) * res
    if res == 0 and D[D_BETA] == 1.0:
        D[D_VEL], D[D_VEL + 1], D[D_VEL + 2] = qvel[adr[3]], qvel[adr[4]], qvel[adr[5]]
    else:
        b, dt = D[D_BETA], D[D_PERIOD]
        D[D_VEL] = v0 + b * ((x0 - q0) / dt - v0)
        D[D_VEL + 1] = v1 + b * ((x1 - q1) / dt - v1)
        D[D_VEL + 2] = v2 + b * ((x2 - q2) / dt - v2)
    D[D_ENC], D[D_ENC + 1], D[D_ENC + 2] = x0, x1, x2
    return RAN
