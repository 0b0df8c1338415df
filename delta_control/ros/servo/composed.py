"""The servo in the controller's process (``ros2 run delta_control bringup``), as a component
container holds two nodes and as mujoco_ros2_control runs MuJoCo under ros2_control's loop.

One 5 kHz deadline thread - the servo's - runs, every period, in this order::

    read    the drives' report of the state sampled now (sim.feedback)
    update  the controller's update on it (ControllerLoop.cycle: its queued operations, the
            core's tick; returns the torque command or None)
    write   the command to the drives (sim.command)
    step    one servo period of physics (sim.step)

so every period is answered by construction and nothing crosses the middleware on the way.
What observers see is handed to an :class:`~.outbox.Outbox` (published off the loop thread):
``/delta/servo/samples`` (every period, in batches), ``/delta/servo/joint_feedback`` and the
controller's state topics at 1 kHz, ``/clock``, the platform position and the drive state.

Both nodes keep their parameters, lifecycle, services, diagnostics and topics.  The rules of the
DDS path hold here in their in-process form: the drives take commands only from the controller
they were enabled for (here: the one in this process; effort commands arriving over DDS are
rejected and counted), the controller's drive report is read from the drives themselves every
period, and enable / reset come only from this controller (the DDS services refuse them;
disable stays open to anyone).
"""

import time
from functools import partial

import numpy as np

from ...shared.states import DriveReport, DriveState
from ..plumbing.bus import IN_PROCESS_OWNER
from ..plumbing.msgs import sec_nsec
from ..plumbing.wire import SAMPLE_FIELDS

_NAN3 = (float("nan"),) * 3


def drive_report(drives, owner) -> DriveReport:
    """What the drives report to the controller in their process."""
    return DriveReport(DriveState(drives.state), drives.fault_reason, owner == IN_PROCESS_OWNER, drives.brake_engaged)


class ComposedCycle:
    """The servo's side of the in-process link (``w``: the servo worker): its loop body with the
    controller in its process (read -> update -> write -> step) for the realtime deadline loop
    (:meth:`tick`) and for lockstep (:meth:`run_lockstep`); the drives' report and their
    enable / disable / reset for that controller (loop thread); every period's sample recorded."""

    def __init__(self, w):
        from std_msgs.msg import Float64MultiArray

        from ..plumbing import qos
        from ..plumbing import names
        from ..plumbing.wire import SampleBatchLayout
        self.w = w
        self.samples_pub = w.rt_node.create_publisher(Float64MultiArray, names.SAMPLES, qos.STATE)
        self.batch = SampleBatchLayout(w.cfg.samples_per_message)
        self.k = 0                          # rows filled in the batch
        self.samples = 0                    # periods recorded
        self.samples_messages = 0
        self.cycles = 0
        self.enabled_cycles = 0             # periods with the drives enabled
        self.answered = 0                   # of those: periods the controller answered (their own feedback)
        self.publish_ns = 0                 # loop time spent handing messages over (encode + put)
        from .steady_runs import SteadyRuns
        self.runs = SteadyRuns(self)        # the steady periods' runs (realtime; closed_loop/steady.py)
        from .stage_times import StageTimes
        self.stage_times = StageTimes.from_env()   # make bench's per-stage timing (off: None)
        self._timed_ctrl = None
        if self.stage_times is not None:
            self.stage_times.instrument_servo(self, w.sim, w.bus.outbox)
        self.first_cmd_t = None             # sim time of the period the controller first commanded
        self.messages_from_first_cmd = 0    # samples messages handed over that hold a period from then on
        self.bus_report = None
        self._bus_key = None
        self._fb = w.sim.feedback()
        self.update_bus_report()
        self._rows = np.frombuffer(self.batch.buffer, dtype="<f8").reshape(self.batch.n, self.batch.width)

    # ------------------------------------------------------------ for the controller of this process
    def alive(self) -> bool:
        return self.w.alive()

    def update_bus_report(self) -> None:
        """The drives' report for the controller in this process (a new object on every change)."""
        w = self.w
        dr = w.sim.drives
        key = (dr.state, dr.fault_reason, dr.brake_engaged, w.own.owner)
        if key != self._bus_key:
            self._bus_key = key
            self.bus_report = drive_report(dr, w.own.owner)

    def servo_active(self) -> bool:
        """Is the servo node lifecycle-active (the drives may be enabled)?  (any thread)"""
        return self.w.active

    def bus_enable(self, name: str):
        """The controller in this process enables the drives for itself (loop thread)."""
        w = self.w
        if not w.active:
            return False, (f"{w.node.get_fully_qualified_name()} is not active (lifecycle state inactive): "
                           "activate it before enabling the drives")
        if w.sim.drives.state == DriveState.FAULT:
            return False, f"drives faulted ({w.sim.drives.fault_reason}): reset first"
        r = w.enable_for(IN_PROCESS_OWNER, name)
        self.update_bus_report()
        return r

    def bus_disable(self):
        r = self.w.disable()
        self.update_bus_report()
        return r

    def bus_reset(self):
        r = self.w.reset()
        self.update_bus_report()
        return r

    # ------------------------------------------------------------ the loop bodies
    def observe(self, fb, force: bool = False) -> None:
        """What observers see of one period (decimated): taken now, made into messages on the
        outbox's thread."""
        w = self.w
        feedback, clock, plat = self._observers_due(w.sim.steps)
        feedback = feedback or force
        if not (feedback or clock or plat):
            return
        w.published += feedback
        w.bus.outbox.put(None, partial(self._observed, fb.t, fb.position, fb.velocity, fb.effort, feedback, clock,
                                       w.sim.platform_position().tolist() if plat else None))

    def observe_rows(self, steps: list, fb, platform) -> None:
        """What observers see of a steady run's periods `steps` (their rows' feedback t, q, v,
        effort and platform position, copies): counted now, made into messages in one job on
        the outbox's thread (the periods where nothing of theirs is due: skipped there)."""
        fd = self.w.cfg.feedback_decimation
        self.w.published += sum(1 for p in steps if p % fd == 0)
        self.w.bus.outbox.put(None, partial(self._observed_rows, steps, fb, platform))

    def _observers_due(self, steps: int) -> tuple[bool, bool, bool]:
        """What observers get after period `steps`: (joint_feedback, /clock, platform_position)."""
        w, cfg = self.w, self.w.cfg
        return (steps % cfg.feedback_decimation == 0, w.clock_pub is not None and steps % cfg.clock_decimation == 0,
                steps % cfg.platform_decimation == 0)

    def _observed_rows(self, steps, fb, platform) -> list:
        out = []
        for p, x, xyz in zip(steps, fb.tolist(), platform.tolist()):
            feedback, clock, plat = self._observers_due(p)
            if feedback or clock or plat:
                out.extend(self._observed(x[0], x[1:4], x[4:7], x[7:10], feedback, clock, xyz if plat else None))
        return out

    def _observed(self, t, q, v, e, feedback, clock, platform) -> list:
        """(the outbox's thread) The observers' messages of one period."""
        w = self.w
        sec, nsec = sec_nsec(t)
        out = []
        if feedback:
            out.append((w.fb_pub, w.fb_layout.encode(sec, nsec, q, v, e)))
        if clock:
            from rosgraph_msgs.msg import Clock
            c = Clock()
            c.clock.sec, c.clock.nanosec = sec, nsec
            out.append((w.clock_pub, c))
        if platform is not None:
            x, y, z = platform
            out.append((w.plat_pub, w.plat_layout.encode(sec, nsec, float(x), float(y), float(z))))
        return out

    def _drain_foreign(self) -> None:
        """The drives take commands from the controller here only: effort commands that arrive
        over DDS are never applied; while owned they are counted and named."""
        w = self.w
        sub = w.topics.cmd_sub
        while True:
            m = sub.take()
            if m is None:
                return
            if w.own.owner is not None:
                w.own.arrived(m[1])      # never the owner's: counted as foreign
            else:
                w.own.last_seen[m[1]] = time.monotonic()

    def tick(self, start_ns):
        """Realtime: the missed periods of a stall (up to in_process.max_catchup) run back to
        back, each a full closed-loop cycle; while armed, a steady run (SteadyRuns.run) runs
        this tick and the next ones on their deadlines until the Python side is due (then the
        rest of the tick it ended in, if any, runs here).  Returns the (start, deadline) of the
        tick it ended in when a steady run ran further ticks."""
        w = self.w
        n = last = None
        if self.runs.armed:
            last, n = self.runs.run(start_ns)
            if n == 0 and not self.runs.ended:      # (its ticks filled T: it goes on at the next tick)
                w.periods += 1
                return last
            self.runs.settle()
            start_ns = last[0] if last is not None else start_ns
        w.drain_ops()
        self.update_bus_report()
        if n is None and w.periods % 5 == 0:         # (a steady run drains them at its end)
            self._drain_foreign()
        if n is None:
            n = max(1, int(w.periods_due(start_ns, w.cfg.in_process_max_catchup)))
        for _ in range(n):
            self.one_period()
        w.periods += 1
        w.reporter.publish_drive_state()
        self.runs.arm()
        return last

    def run_lockstep(self):
        """Lockstep: one period per command, as fast as the host runs; while nobody commands,
        time stands still (the state is shown every lockstep.republish_period).  Every period on
        the Python path (the reference; test_steady.py holds the steady periods to it): lockstep
        runs as fast as the host lets it, and steady periods would run it 2-3x faster against
        the executor's wall-clock timers (FollowJointTrajectory's result, a sim-time window, came
        late for MoveIt's execution window in 3 of 6 runs)."""
        w = self.w
        last_pub = 0.0
        while not w.stopped.is_set():
            w.drain_ops()
            self.update_bus_report()
            self._drain_foreign()
            if self.one_period(lockstep=True):
                w.reporter.publish_drive_state()
                continue
            w.reporter.publish_drive_state()
            now = time.monotonic()
            if now - last_pub > w.cfg.republish_period:
                self.observe(w.sim.feedback(), force=True)
                last_pub = now
            time.sleep(0.001)

    # ------------------------------------------------------------ what the steady runs hand back
    def settle(self) -> None:
        self.runs.settle()

    def batch_full(self) -> None:
        """The samples batch holds all its rows: handed to the outbox."""
        self.w.bus.outbox.put(self.samples_pub, self.batch.encode())
        self._handed(1)

    def batches_full(self, rows: np.ndarray) -> None:
        """Whole batches of rows (a steady run's: a multiple of the batch's) handed to the outbox
        at once: the bytes copied now, the messages made on its thread."""
        b = self.batch
        nb = len(rows) // b.n
        data, head, size, pub = rows.astype("<f8", copy=False).tobytes(), b.head, 8 * b.n * b.width, self.samples_pub
        self.w.bus.outbox.put(None, lambda: [(pub, head + data[i * size:(i + 1) * size]) for i in range(nb)])
        self._handed(nb)
        self._rows[:] = rows[-b.n:]                       # (the last one: as batch_full leaves it)

    def _handed(self, n: int) -> None:
        """`n` samples messages handed to the outbox (after the first command: their last rows are)."""
        self.samples_messages += n
        self.messages_from_first_cmd += n * (self.first_cmd_t is not None)

    def count_idle(self, n: int) -> None:
        """`n` periods ran as idle ones (the servo's alone, the drives disabled): recorded."""
        self.cycles += n
        self.samples += n

    def count_steady(self, n: int) -> None:
        """`n` periods ran as steady ones: answered, commanded, recorded."""
        self.cycles += n
        self.enabled_cycles += n
        self.answered += n
        self.w.commands += n
        self.samples += n

    def one_period(self, lockstep: bool = False) -> bool:
        """read -> update -> write -> step; True if the period ran.  Lockstep: a period runs only
        when the controller commands it (or the drives stop on their own); otherwise time stands
        still and False is returned."""
        w = self.w
        sim, drives = w.sim, w.sim.drives
        fb = self._fb
        ctrl = w.bus.controller
        if self.stage_times is not None and ctrl is not None and ctrl is not self._timed_ctrl:
            self._timed_ctrl = ctrl
            self.stage_times.instrument_controller(ctrl)
        tau = ctrl.cycle(fb.t, fb.position, fb.velocity) if ctrl is not None else None
        self.update_bus_report()
        stopping = drives.stopping
        if lockstep and tau is None and not stopping:
            return False
        if drives.state == DriveState.ENABLED and not stopping:
            self.enabled_cycles += 1
            if tau is not None:
                self.answered += 1
        if tau is not None and not stopping:
            if self.first_cmd_t is None:
                self.first_cmd_t = fb.t
            if not sim.command(tau):
                w.note_rejected()
            w.commands += 1
            w.last_cmd_step = sim.steps
        t0 = time.perf_counter_ns()
        self._record(fb, tau, ctrl.core.command if tau is not None else None)
        self.observe(fb)
        self.publish_ns += time.perf_counter_ns() - t0
        was = drives.state
        self._fb = sim.step()
        if drives.state == DriveState.FAULT and was != DriveState.FAULT:
            w.fault_wall_time = time.time()
        self.update_bus_report()
        self.cycles += 1
        return True

    def flush_partial(self) -> None:
        """The rows of a batch not yet full (at the end: the last periods are recorded too)."""
        self.settle()
        k, b = self.k, self.batch
        if k == 0:
            return
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension
        import struct
        m = Float64MultiArray(data=list(struct.unpack_from(f"<{k * b.width}d", b.buffer)))
        m.layout.dim = [MultiArrayDimension(label="samples", size=k, stride=k * b.width),
                        MultiArrayDimension(label=",".join(SAMPLE_FIELDS), size=b.width, stride=b.width)]
        self.k = 0
        self.w.bus.outbox.put(self.samples_pub, m)
        self._handed(1)

    def _record(self, fb, tau, command) -> None:
        """command: the controller's JointCommand when it answered (its reference, its model term)."""
        b = self.batch
        p, v, e = fb.position, fb.velocity, fb.effort
        c = tau if tau is not None else _NAN3
        r, f = (command.last_des[0], command.feedforward.ff) if command is not None else (_NAN3, _NAN3)
        if r is None:
            r = _NAN3
        b.pack(self.k, fb.t, p[0], p[1], p[2], v[0], v[1], v[2], e[0], e[1], e[2], c[0], c[1], c[2],
               r[0], r[1], r[2], f[0], f[1], f[2])
        self.k += 1
        self.samples += 1
        if self.k == b.n:
            self.k = 0
            self.batch_full()
