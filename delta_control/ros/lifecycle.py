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

from typing import Callable

ENTITY_KINDS = ("publishers", "subscriptions", "services", "clients", "timers")


class ManagedNode:
    """spin_node's node object: the lifecycle shell around a worker made at configure."""

    def __init__(self, name: str, declare: Callable, make_worker: Callable, node_kwargs: dict | None = None,
                 unique: bool = False):
        """declare(node) -> DeclaredParams (raises ParameterError); make_worker(node, settings,
        shell) -> worker, at every configure, with the values in force (a worker updates
        ``worker.settings`` with the live changes it takes)."""
        from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
        self._R = TransitionCallbackReturn
        outer = self

        class _Node(LifecycleNode):
            def on_configure(self, state):
                return outer._guard("configure", outer._configure)

            def on_activate(self, state):
                return outer._guard("activate", outer._activate)

            def on_deactivate(self, state):
                return outer._guard("deactivate", outer._deactivate)

            def on_cleanup(self, state):
                return outer._guard("cleanup", outer._cleanup)

            def on_shutdown(self, state):
                return outer._guard("shutdown", outer._shutdown)

            def on_error(self, state):
                return outer._guard("error processing", outer._error)

        self.name = name
        self.node = _Node(name, **(node_kwargs or {}))
        self.log = self.node.get_logger()
        self.worker = None
        self._exit_code = None
        self._make = make_worker
        try:
            self.settings = declare(self.node)
        except Exception:
            self.node.destroy_node()
            raise
        # an impossible transition (activate while unconfigured) must be a refusal, not an
        # exception out of the executor that ends the process
        srv = self.node._service_change_state
        inner = srv.callback

        def change_state(req, resp):
            try:
                return inner(req, resp)
            except Exception as e:
                what = req.transition.label or f"id {req.transition.id}"
                self.log.error(f"lifecycle transition {what!r} refused in state {self.state!r}: "
                               f"{str(e).splitlines()[0]}")
                resp.success = False
                return resp
        srv.callback = change_state
        self.node.add_on_set_parameters_callback(self._on_params)
        import time
        self._started = time.monotonic()
        self.name_unique = not unique            # known to be the only node of its name
        self._unique_timer = None
        if unique:                               # (no other timer: each executor wake costs the loop GIL time)
            from .common import steady_timer
            self._unique_timer = steady_timer(self.node, 0.5, self._check_unique)

    # ------------------------------------------------------------ what spin_node calls
    @property
    def state(self) -> str:
        """The lifecycle state's label: unconfigured, inactive, active, finalized (or a transition)."""
        return self.node._state_machine.current_state[1]

    @property
    def exit_code(self):
        """Set when the process should end: 0 after shutdown, 1 for a second node of this name."""
        return self._exit_code

    def start(self) -> None:
        """autostart (a read-only parameter of both nodes): configure and activate now."""
        if self.settings.values.get("autostart"):
            ok = self.node.trigger_configure() == self._R.SUCCESS
            if ok and self.node.trigger_activate() != self._R.SUCCESS:
                self.log.error("autostart: activate failed (see above); the node stays inactive")
            elif not ok:
                self.log.error("autostart: configure failed (see above); the node stays unconfigured")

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
        return [self.node]

    def all_nodes(self):
        return [self.node, *(self.worker.side_nodes() if self.worker is not None else ())]

    # ------------------------------------------------------------ transitions (executor thread)
    def _configure(self):
        node = self.node
        before = {k: set(getattr(node, k)) for k in ENTITY_KINDS}
        try:
            w = self._make(node, self.settings, self)
            w.start()
        except Exception as e:             # a bad combination of live-changed values, say
            self.log.error(f"configure failed: {type(e).__name__}: {e}")
            self._destroy_new(before)
            return self._R.FAILURE
        self._before, self.worker = before, w
        self.log.info("configured (inactive)")
        return self._R.SUCCESS

    def _guard(self, what: str, fn):
        """A transition callback that raises would end in rclpy's error processing without a
        word: say what went wrong (the transition then fails: ERROR -> on_error -> unconfigured)."""
        try:
            return fn()
        except Exception as e:
            import traceback
            where = traceback.extract_tb(e.__traceback__)[-1]
            self.log.error(f"{what} failed: {type(e).__name__}: {e} ({where.filename}:{where.lineno})")
            return self._R.ERROR

    def _activate(self):
        ok, msg = self.worker.activate()
        if ok:                              # rclpy: one severity per logging call site
            self.log.info(f"activate done: {msg}")
        else:
            self.log.error(f"activate refused: {msg}")
        return self._R.SUCCESS if ok else self._R.FAILURE

    def _deactivate(self):
        msg = self.worker.deactivate()
        self.log.info(f"deactivated: {msg}")
        return self._R.SUCCESS

    def _cleanup(self):
        self._tear_down()
        self.log.info("cleaned up (unconfigured)")
        return self._R.SUCCESS

    def _shutdown(self):
        self._tear_down()
        self._exit_code = 0
        self.log.info("shut down (finalized): exiting")
        return self._R.SUCCESS

    def _error(self):
        self._tear_down()
        return self._R.SUCCESS             # -> unconfigured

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
        node = self.node
        for kind in ENTITY_KINDS:
            for e in set(getattr(node, kind)) - before[kind]:
                getattr(node, f"destroy_{kind[:-1]}")(e)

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
        me = self.node.get_fully_qualified_name()
        n = sum(1 for name, ns in self.node.get_node_names_and_namespaces() if f"{ns.rstrip('/')}/{name}" == me)
        if n > 1:
            self.log.fatal(f"another node named {me} is running on ROS_DOMAIN_ID "
                           f"{self.node.context.get_domain_id()}; not starting a second one")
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
            self.node.trigger_deactivate()

    # ------------------------------------------------------------ parameters
    def _on_params(self, params):
        """Configured: the worker decides (live ones applied between two ticks).  Unconfigured:
        each value is checked against its table entry now and the whole at the next configure."""
        from rcl_interfaces.msg import SetParametersResult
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
