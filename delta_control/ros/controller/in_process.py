"""servo_link in_process, the controller's side: the servo in this process (``ros2 run
delta_control bringup``) runs the controller's update in its 5 kHz loop (servo/composed.py);
the drives' report is read from the drives themselves, enable / disable / reset act between two
periods."""
from __future__ import annotations

import time

from ...shared.states import DriveReport


class InProcessDrives:
    """The controller's client of drives in its own process.  enable / disable / reset run as
    operations of the controller's update (the servo's loop thread drains them before the
    controller ticks), so they act between two periods; ``disable_now`` is for the loop thread."""

    def __init__(self, bus, call, name: str):
        """call: ControllerLoop.call (the lifecycle transitions' way to run on the loop)."""
        self.bus, self._call, self.name = bus, call, name

    def _servo_op(self, what: str, fn, timeout: float = 2.0) -> tuple[bool, str]:
        if self.bus.servo is None:
            return False, f"{what}: the servo of this process is not configured (configure /mujoco_servo)"
        from .loop import LoopTimeout
        try:
            return self._call(lambda: fn(self.bus.servo), timeout=timeout)
        except LoopTimeout as e:
            return False, f"{what}: {e}"

    def available(self) -> bool:
        return self.bus.servo is not None

    def enable(self, timeout: float = 2.0) -> tuple[bool, str]:
        """(a lifecycle transition's call: it may wait) Both nodes autostarting: the servo may be
        activating in the same instant; its activation is waited for within `timeout`."""
        t_end = time.monotonic() + timeout
        while (self.bus.servo is not None and not self.bus.servo.servo_active()
               and time.monotonic() < t_end):
            time.sleep(0.005)
        return self._servo_op("enable drives", lambda s: s.bus_enable(self.name), max(0.1, t_end - time.monotonic()))

    def disable(self, timeout: float = 2.0) -> tuple[bool, str]:
        return self._servo_op("disable drives", lambda s: s.bus_disable(), timeout)

    def reset(self, timeout: float = 2.0) -> tuple[bool, str]:
        return self._servo_op("reset drives", lambda s: s.bus_reset(), timeout)

    def disable_now(self) -> str:
        """Loop thread (inside the controller's update): torque off + brakes at once."""
        s = self.bus.servo
        if s is None:
            return "no servo in this process: relying on the drives' command watchdog"
        s.bus_disable()
        return "commanded the drives off (brakes on)"


class InProcessLink:
    """servo_link in_process, the controller's side: the servo's loop runs the controller's
    update (ControllerLoop.cycle) every period; the drive report is read from the drives
    themselves; one servo by construction (nothing to bind)."""
    name = "in_process"
    foreign_feedback = 0

    def __init__(self, loop, bus):
        self.loop, self.bus = loop, bus

    def refresh(self, urgent: bool = False) -> None:
        servo = self.bus.servo
        self.loop.drive_report = servo.bus_report if servo is not None else DriveReport()

    def bind(self) -> str:
        return ""

    def unbind(self) -> None:
        pass

    def one_servo(self) -> str:
        return ""

    def owner(self) -> str:
        return "owner: not the controller of this process"

    def start(self) -> None:
        self.bus.start()
        self.bus.controller = self.loop          # the servo's loop runs `cycle` from now on

    def stop(self) -> None:
        self.loop.stopped.set()
        if self.bus.controller is self.loop:
            self.bus.controller = None
        time.sleep(0.002)                        # a cycle under way ends (a period is 0.2 ms)
        self.bus.outbox.flush()                  # before the publishers go

    def alive(self) -> bool:                     # the loop is the servo's (absent: nothing to die)
        servo = self.bus.servo
        return servo is None or servo.alive()
