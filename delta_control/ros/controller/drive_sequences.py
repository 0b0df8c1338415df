"""The controller's ways into and out of motion, run by the lifecycle transitions (their own
callback group: they may wait, nothing else does): the enable sequence (activate), the fault
reset (activate from a FAULT), the controlled stop (deactivate, exit).  Every way in re-seeds
from the measured state; every check comes before anything changes, so a refusal leaves a FAULT
latched as it was.  What they do to the controller runs on its loop (ControllerLoop.call); what
they look at is the loop's snapshot and latest sample.  Every wait of an activate shares one
budget, drive_enable_timeout, and ends at once when the process is going."""
from __future__ import annotations

import time

from ...shared.states import COMMANDING, FAULT, HOLD, IDLE, STARTING, TRACKING, DriveState
from .loop import LoopTimeout
from .status import StatusEvent

FRESH = 0.5          # s (wall): feedback younger than this is the servo that is there now


class DriveSequences:
    def __init__(self, loop, drives, log, stopping):
        """loop: the ControllerLoop; drives: TopicDrives or InProcessDrives; stopping: set when
        the process is going (every wait here ends at once)."""
        self.loop, self.drives, self.log, self.stopping = loop, drives, log, stopping
        self._deadline = None

    @property
    def snap(self):
        return self.loop.snap

    def _left(self) -> float:
        """Seconds left of this activate's budget (drive_enable_timeout), 0 once stopping."""
        if self.stopping.is_set():
            return 0.0
        return max(0.0, self._deadline - time.monotonic()) if self._deadline is not None else 10.0

    def _wait(self, cond, limit: float | None = None) -> bool:
        """Wait (polling) until cond() or the budget (or `limit` s) is spent; cond()'s last value."""
        t_end = time.monotonic() + (self._left() if limit is None else min(limit, self._left()))
        while not cond() and time.monotonic() < t_end and not self.stopping.is_set():
            time.sleep(0.005)
        return bool(cond())

    def _fresh(self) -> bool:
        latest = self.loop.latest
        return latest is not None and time.monotonic() - latest.wall <= FRESH

    def _say(self, line: str) -> None:
        status = self.loop.status
        self.loop.post(lambda: status.queue(line, StatusEvent.REJECTED))

    def activate(self) -> tuple[bool, str]:
        """inactive -> active: the drives enabled for this controller and HOLD at the measured
        position.  From a FAULT (the controller leaves active on one) activating is the reset:
        the drives' and the controller's faults are cleared first, then it enables re-seeded
        from the measured state."""
        snap = self.snap
        self._deadline = time.monotonic() + snap.cfg.drive_enable_timeout
        try:
            if snap.state == FAULT or snap.drives.state == DriveState.FAULT:
                ok, msg = self._reset_sequence()
            else:
                ok, msg = self._enable_sequence()
        except LoopTimeout as e:
            ok, msg = False, f"{e}; nothing was enabled"
        finally:
            self._deadline = None
        if not ok and self.stopping.is_set():
            msg = f"{msg} (the process is shutting down)"
        if not ok:
            self._say(f"activate refused: {msg}")
        return ok, msg

    def deactivate(self) -> str:
        """active -> inactive: a controlled stop (on the path while tracking), the drives off, then
        IDLE (a FAULT stays latched: activate resets it)."""
        self.controlled_stop("deactivate requested")
        ok, smsg = self.drives.disable()
        snap = self.snap
        return f"controller {snap.state} ({snap.reason}); drives: {smsg}"

    def prepare_exit(self, alive: bool) -> None:
        """Every exit path (shutdown, SIGINT, SIGTERM): a controlled stop, then drives off (brakes
        on) before going quiet."""
        if self.snap.state not in COMMANDING and not self.snap.drives.owned:
            return
        if alive:
            self.controlled_stop("exit requested", wall_timeout=5.0)
            time.sleep(0.05)              # the stop's last ~/status and ~/state leave before the writers go
            # the stop's end asked the drives off already: their report confirms it, or the request is repeated
            off = lambda: self.snap.drives.state != DriveState.ENABLED or not self.snap.drives.owned   # noqa: E731
            t_end = time.monotonic() + 0.3
            while not off() and time.monotonic() < t_end:
                time.sleep(0.005)
            if off():
                self.log.info(f"exit: drives off: {self.snap.drives.describe()}")
                return
        ok, msg = self.drives.disable(timeout=1.0)
        (self.log.info if ok else self.log.warn)(f"exit: drives {'off' if ok else 'not confirmed off'}: {msg}")

    def controlled_stop(self, why: str, wall_timeout: float = 10.0) -> None:
        """Stop category 1 from any commanding state: the core brings the arm to rest, asks for
        the drives off and ends in IDLE; wait for that (bounded: the stop's own bound in sim time,
        and wall_timeout for a sim that runs slower than real time)."""
        loop = self.loop
        if self.snap.state not in COMMANDING or loop.latest is None:
            return

        def stop():
            if loop.fb is not None:
                loop.core.request_stop(loop.now, loop.fb[0], loop.fb[1], why, IDLE)
                loop.after_core()
        try:
            loop.call(stop)
        except LoopTimeout:
            pass                                 # cut below
        t_end = time.monotonic() + wall_timeout      # (not cut short by `stopping`: this is the exit's stop)
        while self.snap.state in COMMANDING and time.monotonic() < t_end and loop.link.alive():
            time.sleep(0.005)
        if self.snap.state in COMMANDING:        # the loop is stuck or the servo gone: cut
            try:
                loop.call(lambda: (loop.core.disable(), loop.after_core()), timeout=0.5)
            except LoopTimeout as e:
                self.log.error(f"controlled stop: {e}; the drives' command watchdog brakes")

    def _core(self, fn):
        """fn(core) on the loop, then its transitions out: fn's result."""
        loop = self.loop

        def op():
            r = fn(loop.core)
            loop.after_core()
            return r
        return loop.call(op)

    def _reset_sequence(self) -> tuple[bool, str]:
        """Clear the drives' and the controller's faults, then enable (re-seeded from the
        measured state).  What the drives say is judged by a report made after the newest
        feedback (the servo repeats it every 0.5 s): after a stall of this process the report it
        has can be one from before, "enabled", while the drives faulted meanwhile.  Without a
        current report within a second the drives are asked to reset anyway (a reset of drives
        without a fault changes nothing)."""
        why = self._ready_to_enable(resetting=True)
        if why:
            return False, f"{why}; the FAULT stays latched"
        t_fb = self.loop.latest.now
        current = self._wait(lambda: self.snap.drives.made_since(t_fb), 1.0)
        msg_d = "no fault"
        if not current or self.snap.drives.state == DriveState.FAULT:
            ok_d, msg_d = self.drives.reset(timeout=max(0.1, self._left()))
            if ok_d:                             # the drives' new state arrives on its own topic
                self._wait(lambda: self.snap.drives.state != DriveState.FAULT, 1.0)
            if not ok_d or self.snap.drives.state == DriveState.FAULT:
                return False, f"the drives were not reset ({msg_d}); the FAULT stays latched"
        old = self.snap.reason if self.snap.state == FAULT else ""
        self._core(lambda c: c.clear_fault())
        ok, msg = self._enable_sequence(after_reset=True)
        if not ok and old:                       # the enable itself failed: latched again, with both reasons
            self._core(lambda c: c.fault(f"{old} (activate refused: {msg})"))
        return ok, (f"{msg}; faults reset (drives: {msg_d})" if ok else msg)

    def _ready_to_enable(self, resetting: bool = False) -> str:
        """'' when the controller may enable now, else why not (waits, within the budget, for
        fresh feedback and the drives' report).  Nothing changes here."""
        loop = self.loop
        # fresh feedback from the servo that is there now (a restarted one can take a moment to be
        # discovered), within this activate's budget
        self._wait(self._fresh)
        latest = loop.latest
        if latest is None:
            return "no joint feedback from the servo (is /mujoco_servo configured?)"
        if not self._fresh():
            return f"no joint feedback from the servo for {time.monotonic() - latest.wall:.1f} s"
        self._wait(lambda: self.snap.drives.state != DriveState.UNKNOWN)   # the latched drive state: its own topic
        d, snap = self.snap.drives, self.snap
        if d.state == DriveState.UNKNOWN:
            return "the drives have not reported their state (/delta/servo/drive_state) yet; not enabling"
        if not resetting and snap.state == FAULT:
            return f"in FAULT ({snap.reason}): activate again to reset it"
        if not resetting and d.state == DriveState.FAULT:
            return f"{d.describe()}: activate again to reset it"
        if d.state == DriveState.ENABLED and not d.owned:
            return f"{d.describe()} ({loop.call(loop.link.owner)}): another controller owns the drives; not enabling"
        # one servo: feedback from one publisher, the drive state from its process (the drive
        # state repeats every 0.5 s, but a restarted servo's can take longer to be discovered on
        # a loaded host: waited for within the rest of this activate's budget)
        last = [""]

        def one_servo() -> bool:
            last[0] = loop.call(loop.link.one_servo)
            return not last[0]
        self._wait(one_servo)
        return last[0]

    def _enable_sequence(self, after_reset: bool = False) -> tuple[bool, str]:
        """IDLE -> STARTING (re-seeded from the measured state, hold torque commanded) -> drives
        enabled for this controller's publisher -> HOLD once the drives' report confirms it."""
        loop = self.loop
        if self.snap.state in (HOLD, TRACKING):
            return True, f"already {self.snap.state}; {self.snap.drives.describe()}"
        why = self._ready_to_enable()
        if why:
            return False, why
        ok, msg = self._core(lambda c: c.enable(loop.now, loop.fb[0], loop.fb[1], after_reset))
        if not ok:
            return False, msg
        # the servo looks its owner up in the ROS graph (names can take a second to resolve)
        ok, smsg = self.drives.enable(timeout=max(0.1, self._left()))
        if not ok:
            self._core(lambda c: c.disable())
            return False, f"drives did not enable: {smsg}; controller back to IDLE"
        self._wait(lambda: self.snap.state != STARTING)
        st = self.snap.state
        if st in (HOLD, TRACKING):
            why = loop.call(loop.link.bind)
            if why:
                self.controlled_stop(f"not bound to one servo: {why}")
                self.drives.disable()
                return False, f"{why}; controller IDLE, drives off"
            return True, f"{self.snap.reason}; drives: {smsg}; bound to the servo's feedback and drive state"
        if st == STARTING:
            self._core(lambda c: c.disable())
            self.drives.disable()
            return False, f"the drives did not confirm ({self.snap.drives.describe()}); controller IDLE, drives off"
        return False, f"{st}: {self.snap.reason}"
