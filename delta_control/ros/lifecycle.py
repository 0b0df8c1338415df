"""Both nodes as ROS 2 lifecycle (managed) nodes.

A :class:`ManagedNode` is what ``spin_node`` runs: an ``rclpy.lifecycle.LifecycleNode`` that owns
the node's parameters (declared and validated at start: bad ones exit 2 before anything exists)
and the lifecycle services (``~/change_state``, ``~/get_state``, ...; ``ros2 lifecycle set`` or
``delta-control lifecycle``).  Its *worker* - the node's topics, services, timers, side nodes and
real-time loop - exists from ``configure`` to ``cleanup``::

    unconfigured --configure--> inactive --activate--> active
         ^                        |  ^                   |
         +--------cleanup---------+  +----deactivate-----+        shutdown: from any of them

What activate / deactivate mean is the worker's (``activate() -> (ok, message)``,
``deactivate()``): the controller's activate enables the drives and holds at the measured
position, the servo's lets its drives be enabled.  A worker that must leave ``active`` on its own
(the controller's FAULT) calls ``leave_active`` and the node deactivates itself.  Every refusal
says why in the log and on the worker's status (ChangeState's answer is only a bool).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

ENTITY_KINDS = ("publishers", "subscriptions", "services", "clients", "timers")
_R = TransitionCallbackReturn


@dataclass(frozen=True)
class Transition:
    """One of the standard transitions (lifecycle_msgs/Transition ids and labels)."""
    id: int
    label: str
    start: str            # the primary state it leaves
    via: str              # the transition state while its callback runs
    goal: str             # the primary state on success (failure: back to start)


# the lifecycle's transitions (design.ros2.org/articles/node_lifecycle.html); ids: lifecycle_msgs/Transition
TRANSITIONS_TABLE = (
    Transition(1, "configure", "unconfigured", "configuring", "inactive"),
    Transition(2, "cleanup", "inactive", "cleaningup", "unconfigured"),
    Transition(3, "activate", "inactive", "activating", "active"),
    Transition(4, "deactivate", "active", "deactivating", "inactive"),
    Transition(5, "shutdown", "unconfigured", "shuttingdown", "finalized"),
    Transition(6, "shutdown", "inactive", "shuttingdown", "finalized"),
    Transition(7, "shutdown", "active", "shuttingdown", "finalized"),
)
# lifecycle_msgs/State ids
STATE_IDS = {"unknown": 0, "unconfigured": 1, "inactive": 2, "active": 3, "finalized": 4, "configuring": 10,
             "cleaningup": 11, "shuttingdown": 12, "activating": 13, "deactivating": 14, "errorprocessing": 15}


class ManagedNode(LifecycleNode):
    """spin_node's node object: an rclpy LifecycleNode whose worker is made at configure.

    It serves the lifecycle services itself (``enable_communication_interface=False``, then the
    standard ~/change_state, ~/get_state, ~/get_available_states, ~/get_available_transitions,
    ~/get_transition_graph and ~/transition_event on rclpy's public API): a transition that is not
    possible from the current state (activate while unconfigured) is answered ``success: false``
    with a log line saying why, and the node runs on."""

    def __init__(self, name: str, declare: Callable, make_worker: Callable, node_kwargs: dict | None = None,
                 unique: bool = False):
        """declare(node) -> DeclaredParams (raises ParameterError); make_worker(node, settings,
        shell) -> worker, at every configure, with the values in force (a worker updates
        ``worker.settings`` with the live changes it takes)."""
        # undeclared names reach _on_params, which refuses them naming the closest parameter
        # (rclpy's own answer is "Invalid access to undeclared parameter(s): []")
        super().__init__(name, enable_communication_interface=False,
                         **{"allow_undeclared_parameters": True, **(node_kwargs or {})})
        self.lc_name = name
        self.log = self.get_logger()
        self.worker = None
        self._exit_code = None
        self._make = make_worker
        self._lc_state = "unconfigured"
        self._error_goal = "unconfigured"          # where error processing ended
        try:
            self.settings = declare(self)
        except Exception:
            self.destroy_node()
            raise
        self._serve_lifecycle()
        self.add_on_set_parameters_callback(self._on_params)
        import time
        self._started = time.monotonic()
        self.name_unique = not unique            # known to be the only node of its name
        self._unique_timer = None
        if unique:                               # (no other timer: each executor wake costs the loop GIL time)
            from .common import steady_timer
            self._unique_timer = steady_timer(self, 0.5, self._check_unique)

    @property
    def node(self):
        """The rclpy node (this one): what spin_node spins."""
        return self

    # ------------------------------------------------------------ the lifecycle services
    def _serve_lifecycle(self) -> None:
        from lifecycle_msgs.msg import TransitionEvent
        from lifecycle_msgs.srv import ChangeState, GetAvailableStates, GetAvailableTransitions, GetState
        from rclpy.qos import QoSProfile
        self.create_service(ChangeState, "~/change_state", self._srv_change_state)
        self.create_service(GetState, "~/get_state", self._srv_get_state)
        self.create_service(GetAvailableStates, "~/get_available_states", self._srv_available_states)
        self.create_service(GetAvailableTransitions, "~/get_available_transitions", self._srv_available_transitions)
        self.create_service(GetAvailableTransitions, "~/get_transition_graph", self._srv_transition_graph)
        self._event_pub = self.create_publisher(TransitionEvent, "~/transition_event", QoSProfile(depth=10))

    def _srv_change_state(self, req, resp):
        t = self._find_transition(req.transition.id, req.transition.label)
        if t is None:
            what = req.transition.label or f"id {req.transition.id}"
            self.log.error(f"lifecycle transition {what!r} refused in state {self.state!r}: not a transition "
                           f"from {self.state} (possible: {', '.join(x.label for x in self._available()) or 'none'})")
            resp.success = False
            return resp
        resp.success = self._run_transition(t) == _R.SUCCESS
        return resp

    def _srv_get_state(self, req, resp):
        resp.current_state.id, resp.current_state.label = STATE_IDS.get(self.state, 0), self.state
        return resp

    def _srv_available_states(self, req, resp):
        from lifecycle_msgs.msg import State
        resp.available_states = [State(id=i, label=lbl) for lbl, i in STATE_IDS.items() if lbl != "unknown"]
        return resp

    def _srv_available_transitions(self, req, resp):
        resp.available_transitions = [self._description(t) for t in self._available()]
        return resp

    def _srv_transition_graph(self, req, resp):
        resp.available_transitions = [self._description(t) for t in TRANSITIONS_TABLE]
        return resp

    @staticmethod
    def _description(t: Transition):
        from lifecycle_msgs.msg import State, TransitionDescription
        from lifecycle_msgs.msg import Transition as TransitionMsg
        return TransitionDescription(transition=TransitionMsg(id=t.id, label=t.label),
                                     start_state=State(id=STATE_IDS[t.start], label=t.start),
                                     goal_state=State(id=STATE_IDS[t.goal], label=t.goal))

    def _available(self):
        return [t for t in TRANSITIONS_TABLE if t.start == self._lc_state]

    def _find_transition(self, tid: int, label: str) -> Transition | None:
        return next((t for t in self._available() if (t.label == label if label else t.id == tid)), None)

    def _run_transition(self, t: Transition):
        """Run transition t through rclpy's public trigger_* (its callbacks are the on_* below)
        and keep the state it ends in."""
        from lifecycle_msgs.msg import State, TransitionEvent
        from lifecycle_msgs.msg import Transition as TransitionMsg
        start = self._lc_state
        self._lc_state = t.via
        trigger = {"configure": self.trigger_configure, "cleanup": self.trigger_cleanup,
                   "activate": self.trigger_activate, "deactivate": self.trigger_deactivate,
                   "shutdown": self.trigger_shutdown}[t.label]
        try:
            ret = trigger()
        except Exception as e:               # rclpy's state machine refused: nothing ran
            self.log.error(f"lifecycle transition {t.label!r} refused in state {start!r}: {str(e).splitlines()[0]}")
            self._lc_state = start
            return _R.FAILURE
        self._lc_state = (t.goal if ret == _R.SUCCESS else start if ret == _R.FAILURE else self._error_goal)
        if self._lc_state != start:
            self._event_pub.publish(TransitionEvent(
                transition=TransitionMsg(id=t.id, label=t.label),
                start_state=State(id=STATE_IDS[start], label=start),
                goal_state=State(id=STATE_IDS[self._lc_state], label=self._lc_state)))
        return ret

    # ------------------------------------------------------------ rclpy's transition callbacks
    def on_configure(self, state):
        return self._guarded("configure", self._configure)

    def on_activate(self, state):
        ret = self._guarded("activate", self._activate)
        if ret == _R.SUCCESS:
            super().on_activate(state)          # lifecycle publishers publish from now on
        return ret

    def on_deactivate(self, state):
        ret = self._guarded("deactivate", self._deactivate)     # (a controlled stop: still published)
        super().on_deactivate(state)             # lifecycle publishers go quiet
        return ret

    def on_cleanup(self, state):
        return self._guarded("cleanup", self._cleanup)

    def on_shutdown(self, state):
        return self._guarded("shutdown", self._shutdown)

    def on_error(self, state):
        ret = self._guarded("error processing", self._error)
        self._error_goal = "unconfigured" if ret == _R.SUCCESS else "finalized"
        return ret

    # ------------------------------------------------------------ what spin_node calls
    @property
    def state(self) -> str:
        """The lifecycle state's label: unconfigured, inactive, active, finalized (or a transition)."""
        return self._lc_state

    @property
    def exit_code(self):
        """Set when the process should end: 0 after shutdown, 1 for a second node of this name."""
        return self._exit_code

    def start(self) -> None:
        """autostart (a read-only parameter of both nodes): configure and activate now."""
        if self.settings.values.get("autostart"):
            ok = self.transition("configure") == _R.SUCCESS
            if ok and self.transition("activate") != _R.SUCCESS:
                self.log.error("autostart: activate failed (see above); the node stays inactive")
            elif not ok:
                self.log.error("autostart: configure failed (see above); the node stays unconfigured")

    def transition(self, label: str):
        """Run a transition by its label from the current state (executor thread); FAILURE when
        it is not one from here."""
        t = self._find_transition(0, label)
        return _R.FAILURE if t is None else self._run_transition(t)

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

    # ------------------------------------------------------------ transitions (executor thread)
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
        try:
            return fn()
        except Exception as e:
            import traceback
            where = traceback.extract_tb(e.__traceback__)[-1]
            self.log.error(f"{what} failed: {type(e).__name__}: {e} ({where.filename}:{where.lineno})")
            return _R.ERROR

    def _activate(self):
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
        self._exit_code = 0
        self.log.info("shut down (finalized): exiting")
        return _R.SUCCESS

    def _error(self):
        self._tear_down()
        return _R.SUCCESS             # -> unconfigured

    def _tear_down(self) -> None:
        w, self.worker = self.worker, None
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
        if self.name_unique or self.state == "active" or up > 10.0:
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
        """Deactivate now if active (call it on the executor thread: the controller does from
        its status timer when it is in FAULT)."""
        if self.state == "active":
            self.log.warn("leaving active (see the status): deactivating")
            self.transition("deactivate")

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
