"""Both nodes as ROS 2 lifecycle (managed) nodes, on rclpy's own lifecycle.

A :class:`ManagedNode` is what ``spin_node`` runs: rclpy's lifecycle node (its state machine, its
services ``~/change_state``, ``~/get_state``, ``~/get_available_states``,
``~/get_available_transitions``, ``~/get_transition_graph`` and its ``~/transition_event``;
``ros2 lifecycle set`` or ``delta-control lifecycle``) that overrides the ``on_*`` transition
callbacks, as ros2/demos' lifecycle talker does.  It owns the node's parameters (declared and
validated at start: bad ones exit 2 before anything exists).  Its *worker* - the node's topics,
services, timers, side nodes and real-time loop - exists from ``configure`` to ``cleanup``::

    unconfigured --configure--> inactive --activate--> active
         ^                        |  ^                   |
         +--------cleanup---------+  +----deactivate-----+        shutdown: from any of them

The lifecycle services have a callback group of their own, and spin_node spins a
MultiThreadedExecutor: a transition that waits for the drives (activate) holds one executor
thread while parameters, services, the action and the status keep being answered.  (That is
the one thing rclpy.lifecycle.LifecycleNode does not pass through: this class is its two bases,
LifecycleNodeMixin and Node, with the group given; docs/lifecycle.md.)  Work a node starts on
its own - autostart, leaving active on a FAULT - is posted to that group too, so that two
transitions never run at once.

What activate / deactivate mean is the worker's (``activate() -> (ok, message)``,
``deactivate()``): the controller's activate enables the drives and holds at the measured
position, the servo's lets its drives be enabled.  Every refusal says why in the log and on the
worker's status (ChangeState's answer is only a bool).
"""
from __future__ import annotations

import collections
import threading
from typing import Callable

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn
from rclpy.node import Node

ENTITY_KINDS = ("publishers", "subscriptions", "services", "clients", "timers")
_R = TransitionCallbackReturn


class ManagedNode(LifecycleNodeMixin, Node):
    """spin_node's node object: rclpy's lifecycle node whose worker is made at configure."""

    def __init__(self, name: str, declare: Callable, make_worker: Callable, node_kwargs: dict | None = None,
                 unique: bool = False):
        """declare(node) -> DeclaredParams (raises ParameterError); make_worker(node, settings,
        shell) -> worker, at every configure, with the values in force (a worker updates
        ``worker.settings`` with the live changes it takes)."""
        # undeclared names reach _on_params, which refuses them naming the closest parameter
        # (rclpy's own answer is "Invalid access to undeclared parameter(s): []")
        Node.__init__(self, name, **{"allow_undeclared_parameters": True, **(node_kwargs or {})})
        self.lifecycle_group = MutuallyExclusiveCallbackGroup()
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True, callback_group=self.lifecycle_group)
        self.lc_name = name
        self.log = self.get_logger()
        self.worker = None
        self.active = False                      # between a successful activate and deactivate
        self.finalized = False
        self.stopping = threading.Event()       # the process is going: waits in transitions end now
        self._exit_code = None
        self._make = make_worker
        self._idle = threading.Event()           # no transition callback running
        self._idle.set()
        self._posted: collections.deque = collections.deque()
        try:
            self.settings = declare(self)
        except Exception:
            self.destroy_node()
            raise
        self.add_on_set_parameters_callback(self._on_params)
        from .rclpy_tools import steady_timer
        self._post_timer = steady_timer(self, 0.001, self._run_posted, callback_group=self.lifecycle_group)
        self._post_timer.cancel()
        import time
        self._started = time.monotonic()
        self.name_unique = not unique            # known to be the only node of its name
        self._unique_timer = None
        if unique:                               # (no other timer: each executor wake costs the loop GIL time)
            self._unique_timer = steady_timer(self, 0.5, self._check_unique)

    @property
    def node(self):
        """The rclpy node (this one): what spin_node spins."""
        return self

    # ------------------------------------------------------------ work in the lifecycle group
    def post(self, fn) -> None:
        """Run fn in the lifecycle callback group (never beside a transition), soon."""
        self._posted.append(fn)
        self._post_timer.reset()

    def _run_posted(self) -> None:
        self._post_timer.cancel()
        while self._posted and not self.stopping.is_set():
            self._posted.popleft()()

    # ------------------------------------------------------------ rclpy's transition callbacks
    def on_configure(self, state):
        return self._guarded("configure", self._configure)

    def on_activate(self, state):
        ret = self._guarded("activate", self._activate)
        if ret == _R.SUCCESS:
            self.active = True
            super().on_activate(state)          # lifecycle publishers publish from now on
        return ret

    def on_deactivate(self, state):
        ret = self._guarded("deactivate", self._deactivate)     # (a controlled stop: still published)
        self.active = False
        super().on_deactivate(state)             # lifecycle publishers go quiet
        return ret

    def on_cleanup(self, state):
        return self._guarded("cleanup", self._cleanup)

    def on_shutdown(self, state):
        return self._guarded("shutdown", self._shutdown)

    def on_error(self, state):
        return self._guarded("error processing", self._error)

    # ------------------------------------------------------------ what spin_node calls
    @property
    def state(self) -> str:
        """Where the node is, as this node knows it (rclpy's state machine holds the state; this
        is what its transition callbacks last did): for the log."""
        if self.finalized:
            return "finalized"
        if self.worker is None:
            return "unconfigured"
        return "active" if self.active else "inactive"

    @property
    def exit_code(self):
        """Set when the process should end: 0 after shutdown, 1 for a second node of this name."""
        return self._exit_code

    def start(self) -> None:
        """autostart (a read-only parameter of both nodes): configure and activate, posted to the
        lifecycle group (the executor runs it; Ctrl-C meanwhile is obeyed)."""
        if self.settings.values.get("autostart"):
            self.post(self._autostart)

    def _autostart(self) -> None:
        if self.trigger_configure() != _R.SUCCESS:
            self.log.error("autostart: configure failed (see above); the node stays unconfigured")
        elif not self.stopping.is_set() and self.trigger_activate() != _R.SUCCESS:
            self.log.error("autostart: activate failed (see above); the node stays inactive")

    def interrupt(self, wait: float = 1.5) -> None:
        """The process is going (Ctrl-C, SIGTERM): every wait inside a transition ends, posted work
        is dropped; returns once no transition runs (bounded by `wait`)."""
        self.stopping.set()
        self._idle.wait(wait)

    def alive(self) -> bool:
        return self.worker is None or self.worker.alive()

    def loop_error(self):
        return None if self.worker is None else self.worker.loop_error()

    def prepare_exit(self) -> None:
        if self.worker is not None:
            self.worker.prepare_exit()

    def stop(self) -> None:
        if self.worker is not None:
            self.worker.stop()

    def shutdown_report(self) -> None:
        if self.worker is not None:
            self.worker.shutdown_report()
        self.log.info(f"lifecycle state at exit: {self.state}")

    def spun_nodes(self):
        return [self]

    def all_nodes(self):
        return [self, *(self.worker.side_nodes() if self.worker is not None else ())]

    # ------------------------------------------------------------ transitions (the lifecycle group)
    def _configure(self):
        before = {k: set(getattr(self, k)) for k in ENTITY_KINDS}
        try:
            w = self._make(self, self.settings, self)
            w.start()
        except Exception as e:             # a bad combination of live-changed values, say
            self.log.error(f"configure failed: {type(e).__name__}: {e}")
            self._destroy_new(before)
            return _R.FAILURE
        self._before, self.worker = before, w
        self.log.info("configured (inactive)")
        return _R.SUCCESS

    def _guarded(self, what: str, fn):
        """A transition callback that raises would end in rclpy's error processing without a
        word: say what went wrong (the transition then fails: ERROR -> on_error -> unconfigured)."""
        self._idle.clear()
        try:
            return fn()
        except Exception as e:
            import traceback
            where = traceback.extract_tb(e.__traceback__)[-1]
            self.log.error(f"{what} failed: {type(e).__name__}: {e} ({where.filename}:{where.lineno})")
            return _R.ERROR
        finally:
            self._idle.set()

    def _activate(self):
        if self.stopping.is_set():
            self.log.error("activate refused: the process is shutting down")
            return _R.FAILURE
        ok, msg = self.worker.activate()
        if ok:                              # rclpy: one severity per logging call site
            self.log.info(f"activate done: {msg}")
        else:
            self.log.error(f"activate refused: {msg}")
        return _R.SUCCESS if ok else _R.FAILURE

    def _deactivate(self):
        msg = self.worker.deactivate()
        self.log.info(f"deactivated: {msg}")
        return _R.SUCCESS

    def _cleanup(self):
        self._tear_down()
        self.log.info("cleaned up (unconfigured)")
        return _R.SUCCESS

    def _shutdown(self):
        self._tear_down()
        self.finalized = True
        self._exit_code = 0
        self.log.info("shut down (finalized): exiting")
        return _R.SUCCESS

    def _error(self):
        self._tear_down()
        return _R.SUCCESS             # -> unconfigured

    def _tear_down(self) -> None:
        w, self.worker = self.worker, None
        self.active = False
        if w is None:
            return
        try:
            w.prepare_exit()
        finally:
            w.stop()
            self.settings = w.settings
            for n in w.side_nodes():
                n.destroy_node()
            self._destroy_new(self._before)

    def _destroy_new(self, before) -> None:
        for kind in ENTITY_KINDS:
            for e in set(getattr(self, kind)) - before[kind]:
                getattr(self, f"destroy_{kind[:-1]}")(e)

    def _check_unique(self) -> None:
        """One node per name: a newcomer (up for less than 10 s, not active) that finds another
        node with its name exits with code 1; the running one stays.  (Two /controller nodes
        would answer the same lifecycle requests and publish contradicting latched states.)"""
        import time
        up = time.monotonic() - self._started
        if self.name_unique or self.active or up > 10.0:
            self.name_unique = True
            self._unique_timer.cancel()          # done: no more wakes of the executor
            return
        me = self.get_fully_qualified_name()
        n = sum(1 for name, ns in self.get_node_names_and_namespaces() if f"{ns.rstrip('/')}/{name}" == me)
        if n > 1:
            self.log.fatal(f"another node named {me} is running on ROS_DOMAIN_ID "
                           f"{self.context.get_domain_id()}; not starting a second one")
            self._exit_code = 1
        elif up > 3.0:
            self.name_unique = True              # discovery has had its time
            self._unique_timer.cancel()

    # ------------------------------------------------------------ the worker leaves active by itself
    def leave_active(self) -> None:
        """Deactivate if active (any thread: the controller calls it from its status timer in
        FAULT): posted to the lifecycle group."""
        def go():
            if self.active:
                self.log.warn("leaving active (see the status): deactivating")
                self.trigger_deactivate()
        if self.active:
            self.post(go)

    # ------------------------------------------------------------ parameters
    def _on_params(self, params):
        """Configured: the worker decides (live ones applied between two ticks).  Unconfigured:
        each value is checked against its table entry now and the whole at the next configure."""
        import difflib

        from rcl_interfaces.msg import SetParametersResult
        names = self.list_parameters([], 0).names
        for p in params:
            if p.name not in names:
                near = difflib.get_close_matches(p.name, sorted(names), n=1, cutoff=0.6)
                return SetParametersResult(successful=False, reason=(
                    f"{self.get_fully_qualified_name()} has no parameter {p.name!r}"
                    + (f"; did you mean {near[0]!r}?" if near else "") + " (nothing changed)"))
        if self.worker is not None:
            return self.worker.on_params(params)
        why = self.settings.change(params)
        return SetParametersResult(successful=not why, reason=why)


# ------------------------------------------------------------ the client side (tools, tests)
TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")


def request_transition(node, target: str, label: str, timeout: float = 30.0) -> tuple[bool | None, str]:
    """Ask the lifecycle node `target` (e.g. "/controller") for a transition by its label, as
    ``ros2 lifecycle set`` does, spinning `node` meanwhile.  (ok, the state it is in after), or
    (None, why) when the node does not answer."""
    import rclpy
    from lifecycle_msgs.srv import ChangeState
    cli = node.create_client(ChangeState, f"{target}/change_state")
    try:
        if not cli.wait_for_service(timeout_sec=timeout):
            return None, f"{target}/change_state not available (is the node running?)"
        req = ChangeState.Request()
        req.transition.label = label
        fut = cli.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
        if not fut.done():
            return None, f"{target}: no answer to {label!r} within {timeout:g} s"
        ok = bool(fut.result().success)
    finally:
        node.destroy_client(cli)
    if ok and label == "shutdown":
        return ok, "finalized (the process exits)"
    return ok, lifecycle_state(node, target)


def lifecycle_state(node, target: str, timeout: float = 5.0) -> str:
    """The label of `target`'s lifecycle state ("unconfigured", "inactive", "active", ...)."""
    import rclpy
    from lifecycle_msgs.srv import GetState
    cli = node.create_client(GetState, f"{target}/get_state")
    try:
        if not cli.wait_for_service(timeout_sec=timeout):
            return "unknown (no answer)"
        fut = cli.call_async(GetState.Request())
        rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
        return fut.result().current_state.label if fut.done() else "unknown (no answer)"
    finally:
        node.destroy_client(cli)
