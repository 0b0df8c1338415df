"""Who may command the simulated drives, and the drive bus's control word.

:class:`Ownership`: while enabled the drives take commands from ONE publisher (its GID); others
are counted and named.  :class:`DriveServices`: ``/delta/servo/enable`` (std_srvs/SetBool) and
``/delta/servo/reset`` (std_srvs/Trigger), served by a thread of their own that reads each
request's client (rmw's request header, wire.ServiceTake), so that only the process that
commands the drives enables or resets them; anyone may disable them (a stop).
"""
from __future__ import annotations

import threading
import time

from ...shared.states import DriveState

from ..plumbing.names import COMMAND as CMD_TOPIC, ENABLE, RESET
from ..plumbing.rclpy_tools import fq_name


class Ownership:
    def __init__(self):
        self.owner: bytes | None = None       # GID of the publisher whose commands the drives take
        self.owner_name = ""
        self.foreign = 0                      # commands from other publishers while owned (rejected)
        self.foreign_gids: dict = {}          # gid -> count
        self.last_seen: dict = {}             # gid -> monotonic time of its newest command

    def arrived(self, gid: bytes) -> bool:
        """A command from `gid` arrived: is it the owner's (or are the drives unowned)?  Others'
        are counted while owned."""
        self.last_seen[gid] = time.monotonic()
        if self.owner is None or gid == self.owner or not gid:     # b'': sender unknown (ffi's fallback)
            return True
        self.foreign += 1
        self.foreign_gids[gid] = self.foreign_gids.get(gid, 0) + 1
        return False

    def enable_for(self, sim, gid, name):
        """(loop thread) Torque on for `gid`'s commands."""
        if sim.drives.state == DriveState.ENABLED:
            if gid != self.owner:
                return False, f"already enabled for another publisher ({self.owner_name})"
            return True, "already enabled"
        ok, msg = sim.enable()
        if ok:
            self.owner, self.owner_name = gid, name
            msg = f"{msg}; commands taken from {name} only"
        return ok, msg

    def disable(self, sim):
        r = sim.disable()
        if sim.drives.state != DriveState.FAULT:
            self.owner, self.owner_name = None, ""
        return r

    def reset(self, sim):
        r = sim.reset()
        if sim.drives.state == DriveState.DISABLED:
            self.owner, self.owner_name = None, ""
        return r


class DriveServices:
    """The servo's enable / reset services (`w`: the servo worker; its ops run on its loop thread)."""

    def __init__(self, w):
        from std_srvs.srv import SetBool, Trigger

        from ..plumbing.ffi import ServiceTake
        self.w = w
        rt = w.rt_node
        self._services = (
            (ServiceTake(rt.create_service(SetBool, ENABLE, lambda _q, r: r)), self._srv_enable),
            (ServiceTake(rt.create_service(Trigger, RESET, lambda _q, r: r)), self._srv_reset))
        self.refused_requests = 0
        self._stop = threading.Event()
        self._thread = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._serve, name="drive-services", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)

    def _serve(self):
        """Block on both (rcl wait set, GIL released), answer each request."""
        from ..plumbing.ffi import Waiter
        w = self.w
        wait = Waiter(w.rt_node, services=[take.service for take, _h in self._services])
        while not self._stop.is_set():
            try:
                wait.wait(0.1)
                for take, handler in self._services:
                    r = take.take()
                    if r is not None:
                        value, guid, rid = r
                        ok, msg = handler(bool(value), guid)
                        take.respond(rid, ok, msg)
            except Exception as e:            # the context going away at exit
                if not self._stop.is_set() and w.rclpy.ok():
                    w.log.error(f"drive services: {type(e).__name__}: {e}")
                return

    def find_owner(self, wait: float = 5.0, live: float = 0.5):
        """(gid, name) of the publisher that the drives will take commands from, or (None, why):
        a publisher of the command topic on node ``command_owner`` (ROS graph) whose commands
        arrived within the last ``live`` seconds (a controller asks for enable while it already
        commands its hold torque; a crashed one can linger in the graph until its DDS lease ends).
        Node names reach the graph after the endpoints: wait for them, bounded."""
        from ..plumbing import ffi
        w = self.w
        want = w.cfg.command_owner
        if not ffi.available():               # no sender GIDs: the publisher on node command_owner, if one
            mine = [bytes(i.endpoint_gid)[:16] for i in w.node.get_publishers_info_by_topic(CMD_TOPIC)
                    if fq_name(i) == want]
            return (mine[0], want) if len(mine) == 1 else (None, f"{len(mine)} publishers of {CMD_TOPIC} on {want}")
        t_end = time.monotonic() + wait
        while True:
            infos = w.node.get_publishers_info_by_topic(CMD_TOPIC)
            names = [fq_name(i) for i in infos]
            now = time.monotonic()
            cands = [bytes(i.endpoint_gid) for i, n in zip(infos, names) if n == want]
            alive = [g for g in cands if now - w.own.last_seen.get(g, -1e9) < live]
            if len(alive) == 1 or time.monotonic() > t_end:
                break
            time.sleep(0.05)
        if len(alive) == 1:
            return alive[0], want
        if len(alive) > 1:
            return None, (f"{len(alive)} publishers of {CMD_TOPIC} from nodes named {want} are commanding: is a "
                          "second controller running? Not enabling for either")
        return None, (f"no commands from a publisher of node {want} (command_owner) within {live} s; publishers "
                      f"of {CMD_TOPIC}: {names or 'none'}")

    def _from_owner(self, guid: bytes, what: str, live: float = 0.5) -> str:
        """'' if the request comes from the process (DDS participant) of the command publisher
        the drives take commands from while it commands (within the last `live` s), else of a
        publisher on node command_owner: a crashed owner's publisher lingers in the graph until
        its DDS lease ends (seen: ~30 s), and the controller restarted in its place must be able
        to reset the fault its crash left."""
        from ..plumbing import ffi
        from ..plumbing.ffi import same_participant
        if not ffi.available():
            return ""                          # (no client GUIDs: ffi's fallback)
        w = self.w
        infos = w.node.get_publishers_info_by_topic(CMD_TOPIC)
        owners = [bytes(i.endpoint_gid) for i in infos if fq_name(i) == w.cfg.command_owner]
        own = w.own
        if own.owner is not None and own.owner in owners and time.monotonic() - own.last_seen.get(own.owner, -1e9) < live:
            owners = [own.owner]               # the owner is there and commanding: only its process
        if any(same_participant(guid, g) for g in owners):
            return ""
        self.refused_requests += 1
        return (f"{what} refused: the request does not come from the process of {w.cfg.command_owner}'s command "
                f"publisher (client {guid.hex()}); only the controller that commands the drives may {what} them")

    def _srv_enable(self, on: bool, guid: bytes):
        from ..plumbing.ffi import same_participant
        w = self.w
        if on and w.bus is not None:
            self.refused_requests += 1
            ok, msg = False, ("enable refused: these drives are commanded by the controller in their own process "
                              "(bringup); activate /controller to enable them")
        elif on and not w.active:
            ok, msg = False, (f"{w.node.get_fully_qualified_name()} is not active (lifecycle state inactive): "
                              "activate it before enabling the drives")
        elif on:
            gid, name = self.find_owner() if w.sim.drives.state != DriveState.FAULT else (None, None)
            if name is None:
                ok, msg = False, f"drives faulted ({w.sim.drives.fault_reason}): reset first"
            elif gid is None:
                ok, msg = False, name
            elif guid and not same_participant(guid, gid):
                self.refused_requests += 1
                ok, msg = False, (f"enable refused: the request does not come from the process of {name}'s command "
                                  f"publisher (client {guid.hex()}); only the controller that commands the drives "
                                  "may enable them")
            else:
                ok, msg = w.run_op(lambda: w.enable_for(gid, name))
        else:                                  # a stop: anyone may ask for it (a quick stop, then the brakes)
            ok, msg = w.run_op(w.disable)
        if ok:       # rclpy binds a severity to each call site: one call per severity
            w.log.info(f"enable({on}): {msg}")
        else:
            w.log.warn(f"enable({on}) refused: {msg}")
        return ok, msg

    def _srv_reset(self, _value: bool, guid: bytes):
        w = self.w
        if w.bus is not None:
            self.refused_requests += 1
            why = ("reset refused: these drives are commanded by the controller in their own process (bringup); "
                   "activate /controller to reset them")
        else:
            why = self._from_owner(guid, "reset")
        ok, msg = (False, why) if why else w.run_op(w.reset)
        w.log.info(f"reset: {msg}")
        return ok, msg
