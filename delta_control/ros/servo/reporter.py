"""What the servo tells its users: ``/delta/servo/drive_state`` (latched; on every change and
every DRIVE_STATE_REPEAT s, like a drive bus's cyclic status word), ``/diagnostics`` and the
shutdown summary."""
from __future__ import annotations

import math
import time

import numpy as np

from ..plumbing.msgs import sec_nsec
from ..plumbing import rclpy_tools
from ...shared.states import DriveState
from .ownership import CMD_TOPIC

DRIVE_STATE_REPEAT = 0.5        # s (wall) between two publications of an unchanged drive state


class ServoReporter:
    def __init__(self, w):
        """w: the servo worker (its sim, counters, ownership and publishers)."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

        from ..plumbing import qos
        from ..plumbing import names
        from ..plumbing.ffi import publisher_gid
        self.w = w
        self._DiagArray = DiagnosticArray
        self.drive_pub = w.rt_node.create_publisher(DiagnosticStatus, names.DRIVE_STATE, qos.LATCHED_PUB)
        self.diag_pub = w.node.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self.diag_name = names.diagnostic_name(w.node, "servo drives")
        self.hardware_id = w.node.get_fully_qualified_name()
        self.fb_gid_hex = publisher_gid(w.fb_pub, w.rt_node).hex()      # the controller takes feedback from it only
        self._key = None                  # last published (state, reason, brake, quick stop, owner)
        self._seq = 0                     # publications so far: the reader keeps the newest of two paths
        self._pub_wall = 0.0
        self.closure_mm = 1e3 * w.sim.closure_error()       # the loop thread refreshes it
        self._closure_step = 0
        rclpy_tools.steady_timer(w.node, w.cfg.diagnostics_period, self.publish_diagnostics)

    def publish_drive_state(self) -> None:
        """(loop thread) The latched drive state, on every change and again every
        DRIVE_STATE_REPEAT s: a latched sample that DDS did not deliver (seen: a new servo's
        first state to a reader that had matched a killed one) must not leave a controller with
        an old one."""
        w = self.w
        sim, dr = w.sim, w.sim.drives
        if sim.steps - self._closure_step >= 1000:
            # read on the loop thread: the executor thread reading MuJoCo's arrays while mj_step
            # runs (it releases the GIL) saw them mid-update
            self._closure_step = sim.steps
            self.closure_mm = 1e3 * sim.closure_error()
        key = (dr.state, dr.fault_reason, dr.brake_engaged, dr.stopping, w.own.owner)
        now = time.monotonic()
        if key == self._key and now - self._pub_wall < DRIVE_STATE_REPEAT:
            return
        self._pub_wall = now
        if dr.state == DriveState.FAULT and (self._key is None or self._key[:2] != key[:2]):
            w.log.error(f"drives fault: {dr.fault_reason}; " + ("quick stop, then the brakes" if dr.stopping else
                                                                "brakes engaged" if dr.brake_engaged else "coasting"))
        self._key = key
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
        st = DiagnosticStatus()
        st.level = DiagnosticStatus.ERROR if dr.state == DriveState.FAULT else DiagnosticStatus.OK
        st.name, st.hardware_id = self.diag_name, self.hardware_id
        st.message = f"drives {dr.state}" + (f": {dr.fault_reason}" if dr.fault_reason else "")
        own = w.own
        vals = {"state": dr.state, "fault_reason": dr.fault_reason, "brake_engaged": str(dr.brake_engaged),
                "quick_stop": str(dr.stopping), "owner_node": own.owner_name,
                "owner_gid": own.owner.hex() if own.owner else "", "feedback_gid": self.fb_gid_hex,
                "sim_time_s": f"{sim.t:.6f}", "sequence": str(self._seq)}
        self._seq += 1
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        if w.bus is not None:
            w.bus.outbox.put(self.drive_pub, st)
        else:
            self.drive_pub.publish(st)

    def _foreign_names(self) -> str:
        """'node (count)' for every foreign sender seen, named from the ROS graph."""
        w = self.w
        if not w.own.foreign_gids:
            return ""
        names = {bytes(i.endpoint_gid): rclpy_tools.fq_name(i) for i in w.node.get_publishers_info_by_topic(CMD_TOPIC)}
        return ", ".join(f"{names.get(g, 'gone, gid ' + g.hex())} ({n})" for g, n in dict(w.own.foreign_gids).items())

    def publish_diagnostics(self):
        w = self.w
        sim, dr, t = w.sim, w.sim.drives, w.topics
        wall = time.monotonic() - w.wall0
        vals = {"state": dr.state, "fault_reason": dr.fault_reason, "sim_time_s": sim.t,
                "real_time_factor": sim.t / wall if wall > 0 else 0.0, "feedback_published": w.published,
                "commands_received": w.commands, "commands_accepted": dr.accepted,
                "commands_rejected": dr.rejected, "last_rejection": dr.last_reject,
                "torque_saturations": dr.saturated, "closure_error_mm": self.closure_mm,
                "catchup_periods": w.catchup_periods, "dropped_periods": w.dropped_periods,
                "fault_wall_time": w.fault_wall_time, "waited_for_controller_periods": w.waited_periods,
                "brake_engaged": dr.brake_engaged, "mode": w.cfg.mode,
                "command_owner": w.own.owner_name, "foreign_commands_rejected": w.own.foreign,
                "fresh_periods_pct": 100.0 * t.fresh_periods / max(1, w.periods),
                "command_lag_p50_periods": float(np.percentile(t.cmd_lag, 50)) if t.cmd_lag else math.nan,
                "command_lag_p99_periods": float(np.percentile(t.cmd_lag, 99)) if t.cmd_lag else math.nan,
                "loop_cycles": w.periods, "wall_time_s": wall,
                "ticks_per_wall_s": w.periods / wall if wall > 0 else 0.0,   # deadline-loop wake-ups (5000: no bursts)
                "stale_commands_dropped": t.stale_commands,
                "foreign_publishers": self._foreign_names(), "refused_requests": w.services.refused_requests}
        c = w.composed
        if c is not None:                      # the controller in this process
            box = w.bus.outbox
            vals.update({"in_process": True, "fresh_periods_pct": 100.0 * c.answered / max(1, c.enabled_cycles),
                         "answered_periods": c.answered, "enabled_periods": c.enabled_cycles,
                         "loop_cycles": c.cycles, "samples_recorded_periods": c.samples,
                         "samples_messages": c.samples_messages,
                         "loop_publish_us_per_period": c.publish_ns / 1e3 / max(1, c.cycles),
                         "outbox_published": box.published, "outbox_dropped": box.dropped,
                         "outbox_errors": box.errors, "outbox_last_error": box.last_error,
                         "outbox_backlog": box.backlog})
            idle = c.runs.idle_periods
            if idle is not None:               # the servo's periods alone (no controller commanding), compiled
                vals["steady_idle_periods"] = idle.total + idle.ran
            st = c.runs.periods
            if st is not None:                 # periods run as one compiled call, and why the others were not
                from ...closed_loop.steady_kernel import WHY
                vals["steady_periods"] = st.total + st.ran
                vals["steady_topic_periods"] = c.runs.topic_periods     # (of those: with topics made after)
                vals.update({f"steady_fallback {why}": st.fallbacks[code] for code, why in WHY.items()})
        if w.loop is not None:
            while w.loop.notes:                # what the loop thread could not set up (e.g. SCHED_FIFO)
                w.log.warn(f"servo loop: {w.loop.notes.pop(0)}")
            vals.update({f"loop_{k}": v for k, v in w.loop.stats.summary().items()})
        level = 2 if dr.state == DriveState.FAULT else (1 if dr.rejected or w.own.foreign else 0)
        arr = self._DiagArray()
        arr.header.stamp.sec, arr.header.stamp.nanosec = sec_nsec(sim.t)   # sim time: every stamp's clock in a bag
        arr.status = [rclpy_tools.diag_status(self.diag_name, self.hardware_id, level,
                                           f"drives {dr.state}" + (f": {dr.fault_reason}" if dr.fault_reason else ""),
                                           vals)]
        self.diag_pub.publish(arr)

    def shutdown_report(self):
        w = self.w
        c = w.composed
        if c is not None:
            if c.stage_times is not None:
                c.stage_times.write()
                w.log.info(f"stage times per period written to {c.stage_times.path}")
            box = w.bus.outbox
            n = box.published_by.get(c.samples_pub, 0)
            if c.first_cmd_t is not None:           # what a recorder started with the run can have
                after = w.sim.steps - int(round(c.first_cmd_t / w.cfg.period))
                w.log.info(f"in process: {after} periods from the first command at {c.first_cmd_t:.4f} s, in "
                           f"{c.messages_from_first_cmd} samples messages")
            w.log.info(f"in process: {n} samples messages published ({n * c.batch.n} periods) of "
                       f"{c.samples_messages} handed over; outbox dropped {box.dropped}; {c.cycles} cycles, "
                       f"{c.answered} of {c.enabled_cycles} enabled periods answered; loop publish cost "
                       f"{c.publish_ns / 1e3 / max(1, c.cycles):.1f} us per period")
        w.log.info(f"stopped: {w.published} feedback messages published "
                   f"({w.topics.published_commanded} after the first command), "
                   f"{w.sim.drives.rejected} commands rejected, sim time {w.sim.t:.3f} s")
