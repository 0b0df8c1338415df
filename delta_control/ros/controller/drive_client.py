"""The controller's client of the servo's drive services over DDS (the servo in another process):
``/delta/servo/enable`` (std_srvs/SetBool) and ``/delta/servo/reset`` (std_srvs/Trigger).

The clients live on a node of their own, spun by their own executor thread, so that a transition
waiting for the drives never starves the main executor.  The same interface for drives in the
controller's own process: :class:`~.in_process.InProcessDrives`.
"""
from __future__ import annotations

import threading


class TopicDrives:
    def __init__(self, rclpy, node):
        """node: the clients' own node (common.side_node), spun by a thread of its own here."""
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import SetBool, Trigger

        from ..plumbing import names
        self.rclpy = rclpy
        self._SetBool, self._Trigger = SetBool, Trigger
        self.node = node
        self._enable = self.node.create_client(SetBool, names.ENABLE)
        self._reset = self.node.create_client(Trigger, names.RESET)
        self._ex = SingleThreadedExecutor()
        self._ex.add_node(self.node)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._spin, name="servo-clients", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.rclpy.ok():
            try:
                self._ex.spin_once(timeout_sec=0.05)
            except Exception:       # context shut down under us at exit
                return

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        self._ex.remove_node(self.node)

    def available(self) -> bool:
        return self._enable.service_is_ready()

    def _call(self, client, req, what, timeout=2.0) -> tuple[bool, str]:
        """Call a servo service and wait (bounded); a request sent just after discovery can be
        lost: sent once more after half the time."""
        if not client.wait_for_service(timeout_sec=timeout):
            return False, f"{what}: service {client.srv_name} not available"
        for _attempt in (1, 2):
            done = threading.Event()
            fut = client.call_async(req)
            fut.add_done_callback(lambda _f: done.set())
            if done.wait(timeout / 2):
                r = fut.result()
                return r.success, r.message
            fut.cancel()
        return False, f"{what}: no answer from {client.srv_name} within {timeout:.1f} s (2 attempts)"

    def enable(self, timeout: float = 12.0) -> tuple[bool, str]:
        # the servo looks its owner up in the ROS graph (names can take a second to resolve)
        return self._call(self._enable, self._SetBool.Request(data=True), "enable drives", timeout)

    def disable(self, timeout: float = 2.0) -> tuple[bool, str]:
        return self._call(self._enable, self._SetBool.Request(data=False), "disable drives", timeout)

    def reset(self, timeout: float = 2.0) -> tuple[bool, str]:
        return self._call(self._reset, self._Trigger.Request(), "reset drives", timeout)

    def disable_now(self) -> str:
        """Fire and forget, from the loop thread: torque off + brakes; the drives' own watchdog
        brakes too if this request is lost."""
        if self._enable.service_is_ready():
            self._enable.call_async(self._SetBool.Request(data=False))
            return "commanded the drives off (brakes on)"
        return "drives' enable service not available: relying on their command watchdog"
