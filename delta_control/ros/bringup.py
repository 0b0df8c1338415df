"""``bringup``: the MuJoCo servo and the controller in one process (as a component container).

    ros2 run delta_control bringup --ros-args --params-file config/delta.yaml \\
        --params-file config/servo.yaml --params-file config/controller.yaml \\
        [-p mujoco_servo:mode:=lockstep -p controller:loop_mode:=lockstep]

The two nodes are the same lifecycle nodes as ``mujoco_servo`` and ``controller`` (the same
parameters, services, topics and diagnostics; parameters are given per node, ``-p NODE:KEY:=VALUE``).
With the controller's ``servo_link`` ``auto`` or ``in_process`` the servo's 5 kHz loop
runs the controller's update every period - read -> update -> write -> step (ros/servo/composed.py)
- and the 5 kHz samples leave in 1 kHz batches on /delta/servo/samples, published off the loop
thread.  ``-p controller:servo_link:=topics`` keeps both nodes in this process on the DDS path.
Each node follows its own lifecycle and ``autostart`` (``ros2 lifecycle set /mujoco_servo
configure`` ... as with two processes).
"""
from __future__ import annotations

import sys


class Composed:
    """Several lifecycle nodes in one process, behind the one-node interface spin_node runs.
    Exits in reverse order (the controller's controlled stop needs the servo's loop running)."""

    def __init__(self, managed, bus=None):
        self.managed = list(managed)
        self.bus = bus
        self.node = self.managed[0].node
        self.log = self.managed[0].log

    def spun_nodes(self):
        return [m.node for m in self.managed]

    def all_nodes(self):
        return [n for m in self.managed for n in m.all_nodes()]

    def start(self) -> None:
        for m in self.managed:
            m.start()

    def alive(self) -> bool:
        return all(m.alive() for m in self.managed)

    def loop_error(self):
        return next((e for e in (m.loop_error() for m in self.managed) if e is not None), None)

    @property
    def exit_code(self):
        codes = [m.exit_code for m in self.managed]
        if any(c not in (None, 0) for c in codes):
            return next(c for c in codes if c not in (None, 0))
        return 0 if codes and all(c == 0 for c in codes) else None

    def interrupt(self) -> None:
        for m in self.managed:
            m.stopping.set()
        for m in self.managed:
            m.interrupt()

    def prepare_exit(self) -> None:
        for m in reversed(self.managed):
            m.prepare_exit()

    def stop(self) -> None:
        for m in reversed(self.managed):
            m.stop()
        if self.bus is not None:
            self.bus.outbox.stop()

    def shutdown_report(self) -> None:
        for m in self.managed:
            m.shutdown_report()


def make_node(overrides=None):
    """overrides: node name -> rclpy Parameters (the command line's -p NODE:key:=value)."""
    from .controller import node as controller_node
    from .servo import node as mujoco_servo_node
    from .plumbing.bus import InProcessBus
    from ..closed_loop.steady import status as steady_status
    # the steady periods' kernel compiled (or loaded from numba's cache, ~0.5 s) before either node
    # starts: the first start after an install compiles it (~7 s here), and neither the servo's
    # configure nor the controller's activation (it waits 3 s for feedback) may wait for that
    steady_status()
    bus = InProcessBus()
    servo = mujoco_servo_node.make_node(bus, overrides)
    try:
        ctrl = controller_node.make_node(bus, overrides)
    except Exception:
        servo.node.destroy_node()
        raise
    return Composed([servo, ctrl], bus)


def main(argv=None) -> int:
    from .plumbing.spin import spin_node
    return spin_node("bringup", make_node, argv)


if __name__ == "__main__":
    sys.exit(main())
