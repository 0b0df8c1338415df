"""How a validated reference becomes the running one (loop thread, between two ticks): the
late-start rule, and the checks that it was validated in the controller's current epoch and
state (admission.py validated it against a snapshot that may be a few ticks old).  These are
decisions; ControllerCore alone applies them."""
from __future__ import annotations

import numpy as np

from ..shared.states import HOLD, TRACKING, ControllerState
from .admission import Reference, sample_index


def start_time(ref: Reference, now: float, dt: float, preempting: bool) -> tuple[float | None, str]:
    """The late-start rule: (when `ref` starts, a note for the log) or (None, why it is refused).
    A reference handed over after its start time (validation outlasted start_lead) never starts
    in the past - that would jump the reference into its middle: from HOLD it starts now from its
    first point (the held point it was validated against; refusal checks that); a preemption of
    a running reference (`preempting`), whose splice point has gone by, is refused."""
    late = now - ref.t0
    if late <= 0.5 * dt:
        return (ref.t0 if late >= -0.5 * dt else now), ""
    if preempting:
        return None, (f"rejected: {ref.label} arrived {1e3 * late:.1f} ms after its start time; a late "
                      f"preemption would jump the reference (resend it with a later start)")
    return now, f"{ref.label} started {1e3 * late:.1f} ms after its requested start (validation took longer)"


def continues_its_end(ref: Reference, hold_q, t0: float, rate: float) -> bool:
    """Was `ref` planned from the end of the reference it continues (its start at or after that
    one's last sample), which has since finished on its own and is held (hold_q, rad, its last
    point)?  Then starting it from HOLD is the same step as that finish: no jump."""
    done = ref.continues
    if done is None or done.stop_reason or hold_q is None:
        return False
    return (sample_index(done.t0, t0, rate) >= done.n - 1
            and np.array_equal(np.asarray(hold_q, float), done.q[-1]))


def refusal(ref: Reference, epoch: int, state: ControllerState, reason: str, running: Reference | None,
            hold_q, t0: float, rate: float) -> str:
    """Why `ref` may not become the running reference now ('' it may): validated in another
    epoch or state, or planned to continue a reference that no longer runs (unless planned from
    its end, and it ended where HOLD now holds - hold_q rad, `ref` starting at t0 s, references
    sampled at `rate` Hz: continues_its_end)."""
    if ref.epoch != epoch:
        return (f"rejected: {ref.label} was validated before the controller was last enabled, reset, disabled or "
                "faulted; it is dropped (resend it)")
    if state not in (HOLD, TRACKING):
        return f"rejected: controller is {state} ({reason}); enable or reset first"
    if ref.after_tracking and state == HOLD and continues_its_end(ref, hold_q, t0, rate):
        return ""
    if ref.after_tracking != (state == TRACKING):
        return (f"rejected: validated while {'TRACKING' if ref.after_tracking else 'HOLD'} but the controller is "
                f"now {state}; resend")
    if state == TRACKING and ref.continues is not None and running is not ref.continues:
        return (f"rejected: {ref.label} was planned to continue {ref.continues.label}, which no longer runs (now "
                f"{running.label if running is not None else 'none'}: {reason}); resend")
    return ""


def started(ref: Reference, preempt: bool, dt: float) -> str:
    """The reason the controller gives once `ref` runs."""
    return (f"{'preempted by' if preempt else 'tracking'} {ref.label}: {(ref.n - 1) * dt:.3f} s, "
            f"peak predicted torque {np.round(ref.peak_tau, 2).tolist()} N m")
