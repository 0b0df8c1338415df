"""``~/query_state`` (control_msgs/srv/QueryTrajectoryState), as joint_trajectory_controller serves
it: the reference's joint position, velocity and acceleration at a time.

  time       sim time (the controller's clock); 0: now
  answer     while a trajectory runs (TRACKING, or a stop on its path): its sample at that time,
             success; after its end: its last point, success, and a message saying so; before its
             start: success false with the reason.  Holding (HOLD, STARTING): the held position
             at rest, success, and a message saying so.  Not active, or not commanding: success
             false, the reason.

Read from the loop's snapshot (its reference arrays are never changed once made): the executor
does not wait for the loop.
"""
from __future__ import annotations

from ...control.admission import sample_index
from ...shared.states import HOLD, STARTING, STOPPING, TRACKING


class QueryState:
    def __init__(self, node, loop, lifecycle):
        from control_msgs.srv import QueryTrajectoryState
        self.loop, self.lifecycle = loop, lifecycle
        self.srv = node.create_service(QueryTrajectoryState, "~/query_state", self._on_query)

    def _on_query(self, req, res):
        snap, latest = self.loop.snap, self.loop.latest
        res.name = list(snap.robot.params.joint_names)
        if not self.lifecycle.active:
            res.success, res.message = False, "the controller is not active"
            return res
        t = req.time.sec + req.time.nanosec * 1e-9
        if t == 0.0 and latest is not None:
            t = latest.now
        r = snap.reference
        if snap.state in (TRACKING, STOPPING) and r.ref is not None:
            ref, rate = r.ref, snap.cfg.update_rate
            k = sample_index(r.ref_t0, t, rate)
            if k < 0:
                res.success = False
                res.message = (f"{t:.4f} s is before the running trajectory's start ({r.ref_t0:.4f} s, "
                               f"{ref.label})")
                return res
            res.success, res.message = True, f"{ref.label} at {t - r.ref_t0:.4f} s from its start"
            if k >= ref.n:
                k, res.message = ref.n - 1, (f"{t:.4f} s is after the end of {ref.label} "
                                             f"({r.ref_t0 + (ref.n - 1) / rate:.4f} s): its last point")
            res.position, res.velocity = ref.q[k].tolist(), ref.qd[k].tolist()
            res.acceleration = ref.qdd[k].tolist()
        elif snap.state in (HOLD, STARTING) and r.hold_q is not None:
            res.success = True
            res.message = f"no trajectory runs ({snap.state}): the held position, at rest"
            res.position, res.velocity, res.acceleration = list(r.hold_q), [0.0] * 3, [0.0] * 3
        else:
            res.success, res.message = False, f"the controller is not commanding ({snap.state}: {snap.reason})"
        return res
