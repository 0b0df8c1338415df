"""Where the two nodes of one process (``ros2 run delta_control bringup``) find each other: the
servo's worker registers while it is configured, the controller's (servo_link in_process) while
it is; one outbox publishes for both."""
from __future__ import annotations

IN_PROCESS_OWNER = b"in-process"     # the drives' owner when the controller is in their process


class InProcessBus:
    """Where the two nodes of one process find each other: the servo worker registers while it
    is configured, the controller worker (servo_link in_process) while it is."""

    def __init__(self):
        from .outbox import Outbox
        self.servo = None
        self.controller = None
        # one thread publishes for both nodes (each wake costs the loop a GIL hand-over)
        self.outbox = Outbox("in-process-outbox", period=0.002)

    def start(self, priority: int = 0) -> None:
        if not self.outbox.started:
            self.outbox.start(priority)
        elif priority > self.outbox.priority:      # started first by the controller's link: raise it
            self.outbox.set_priority(priority)
