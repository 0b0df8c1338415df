"""How a validated reference becomes the running one (loop thread, between two ticks): the
late-start rule, and the checks that it was validated in the controller's current epoch and
state (admission.py validated it against a snapshot that may be a few ticks old)."""
from __future__ import annotations

import numpy as np

from ..shared.states import HOLD, TRACKING
from .admission import Reference


def install(core, ref: Reference, now: float):
    """Start a prepared reference (loop thread).  Returns (ok, message).  The late-start rule:
    a reference handed over after its start time (validation outlasted start_lead) never
    starts in the past - that would jump the reference into its middle: from HOLD it starts
    now from its first point (the held point it was validated against); a preemption, whose
    splice point has gone by, is rejected."""
    late = now - ref.t0
    if late <= 0.5 * core.cfg.dt:
        return start(core, ref, ref.t0 if late >= -0.5 * core.cfg.dt else now)
    if ref.after_tracking:
        return _refuse(core, f"rejected: {ref.label} arrived {1e3 * late:.1f} ms after its start time; a late "
                            f"preemption would jump the reference (resend it with a later start)")
    ok, msg = start(core, ref, now)
    if ok:
        core.event(f"{ref.label} started {1e3 * late:.1f} ms after its requested start (validation took longer)")
    return ok, msg


def _refuse(core, msg: str):
    core.rejected += 1
    core.event(msg)
    return False, msg


def start(core, ref: Reference, now: float):
    """TRACKING `ref` from `now` if it was validated in this epoch and state: (ok, message)."""
    if ref.epoch != core.epoch:
        return _refuse(core, f"rejected: {ref.label} was validated before the controller was last enabled, "
                            "reset, disabled or faulted; it is dropped (resend it)")
    if core.state not in (HOLD, TRACKING):
        return _refuse(core, f"rejected: controller is {core.state} ({core.reason}); enable or reset first")
    if ref.after_tracking != (core.state == TRACKING):
        return _refuse(core, f"rejected: validated while {'TRACKING' if ref.after_tracking else 'HOLD'} but "
                            f"the controller is now {core.state}; resend")
    preempt = core.state == TRACKING
    if preempt and ref.continues is not None and core.ref is not ref.continues:
        return _refuse(core, f"rejected: {ref.label} was planned to continue {ref.continues.label}, which no longer "
                             f"runs (now {core.ref.label if core.ref is not None else 'none'}: {core.reason}); resend")
    core.constraints.goal = None        # a new target ends the previous one's goal check
    core.result, core.result_tag = None, ref.tag     # its result, once it is over
    ref.t0, core.ref, core.state = now, ref, TRACKING
    core.feedforward.restart()
    core.accepted += 1
    core.reason = (f"{'preempted by' if preempt else 'tracking'} {ref.label}: {(ref.n - 1) * core.cfg.dt:.3f} s, "
                   f"peak predicted torque {np.round(ref.peak_tau, 2).tolist()} N m")
    core.event(core.reason)
    return True, core.reason
