"""Every call past rclpy's Python API, in one module: rcl / rmw through ctypes on the handles rclpy
owns, and rclpy's internal wait set.  Nothing else in the package imports ctypes or rclpy.impl
(test/test_layout.py holds it to that, aliases included).

What it gives, and why rclpy's own API does not:
  SenderTake      a subscription's next message as bytes with its publisher's GID and send time
                  (rclpy's take returns no GID; the trust rules - bound servo, command owner -
                  need it): rcl_take_serialized_message
  publisher_gid   an rclpy publisher's own GID: rmw_get_gid_for_publisher
  ServiceTake     a std_srvs SetBool / Trigger request with its client's writer GUID, and the
                  response (rclpy's service callback has no client id): rcl_take_request_with_info,
                  rcl_send_response
  RawPublish      publish bytes with the GIL released (rclpy's publish holds it ~25-30 us):
                  rcl_publish_serialized_message
  Waiter          block until subscriptions / services have work, the GIL released: rclpy.impl's
                  WaitSet, as rclpy's executors use it
  set_timer_slack_ns   a real-time thread's sleeps wake on time: libc's prctl(PR_SET_TIMERSLACK)

The struct layouts below are those of rcl 9.2, rmw 7.3 and rcutils 6.7 (ROS 2 Jazzy; rcl/subscription.h,
rmw/types.h, RMW_GID_STORAGE_SIZE 16).  :func:`check` compares them with the installed versions
(share/<pkg>/package.xml) before the first use: on another version every piece falls back to
rclpy's own calls (no sender GIDs: the trust rules by GID are off; publishes hold the GIL; waits
poll), with one warning, and no struct is ever laid over memory of another layout.
"""
from __future__ import annotations

import ctypes
import os
import sys
import time

GID_SIZE = 16
RCL_RET_OK = 0
LAYOUTS = {"rcl": "9.2", "rmw": "7.3", "rcutils": "6.7"}     # major.minor the structs were written for
PR_SET_TIMERSLACK = 29                                        # linux/prctl.h
SYMBOLS = ("rcl_take_serialized_message", "rcl_publisher_get_rmw_handle", "rcl_take_request_with_info",
           "rcl_send_response", "rcl_publish_serialized_message", "rcutils_get_default_allocator",
           "rcutils_uint8_array_init", "rmw_get_gid_for_publisher")


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _U8Array(ctypes.Structure):          # rcutils_uint8_array_t == rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):              # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):      # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


class _RequestId(ctypes.Structure):        # rmw_request_id_t
    _fields_ = [("writer_guid", ctypes.c_uint8 * GID_SIZE), ("sequence_number", ctypes.c_int64)]


class _ServiceInfo(ctypes.Structure):      # rmw_service_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("request_id", _RequestId)]


class _RosString(ctypes.Structure):        # rosidl_runtime_c__String
    _fields_ = [("data", ctypes.c_char_p), ("size", ctypes.c_size_t), ("capacity", ctypes.c_size_t)]


class _OneByteRequest(ctypes.Structure):   # std_srvs SetBool_Request {bool data} / Trigger_Request {uint8}
    _fields_ = [("value", ctypes.c_uint8), ("_pad", ctypes.c_uint8 * 63)]


class _SuccessMessageResponse(ctypes.Structure):   # std_srvs SetBool_Response / Trigger_Response
    _fields_ = [("success", ctypes.c_bool), ("message", _RosString)]


# ---------------------------------------------------------------- the check, once per process
_state: dict = {}


def installed_version(package: str) -> str:
    """The version in share/<package>/package.xml of this prefix or an AMENT_PREFIX_PATH one."""
    import re
    for root in [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]:
        f = os.path.join(root, "share", package, "package.xml") if root else ""
        if f and os.path.isfile(f):
            m = re.search(r"<version>\s*([^<\s]+)\s*</version>", open(f).read())
            if m:
                return m.group(1)
    return ""


def check() -> tuple[bool, str]:
    """(True, '') when the libraries rclpy loaded are the versions the layouts were written for
    and have every symbol; else (False, why).  Computed once."""
    if "ok" not in _state:
        why = ""
        for pkg, want in LAYOUTS.items():
            have = installed_version(pkg)
            if not have.startswith(want + "."):
                why = f"{pkg} {have or 'of unknown version'} (the struct layouts are {pkg} {want}.x's)"
                break
        if not why:
            try:
                _state["libs"] = _load()
            except (OSError, AttributeError) as e:
                why = str(e)
        _state["ok"], _state["why"] = not why, why
    return _state["ok"], _state["why"]


def fallback_notice() -> str:
    """The one warning a node logs when the fast paths are off ('' when they are on)."""
    ok, why = check()
    if ok:
        return ""
    return (f"rcl/rmw fast paths off: {why}; using rclpy's own calls instead: no sender GIDs (the drives' "
            "command owner and the controller's bound servo are not checked by GID), publishes hold the GIL, "
            "the real-time waits poll")


def available() -> bool:
    return check()[0]


def _load():
    def lib(name, kind=ctypes.CDLL):
        for d in (os.path.join(sys.prefix, "lib"), ""):
            try:
                return kind(os.path.join(d, name) if d else name)
            except OSError:
                continue
        raise OSError(f"cannot load {name} (the library rclpy uses)")
    rcl, rcutils = lib("librcl.so"), lib("librcutils.so")
    # the rmw functions live in rmw_implementation (a full ROS install) or directly in the
    # middleware's library (the PyPI build links rcl to rmw_fastrtps_cpp)
    impl = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    for name in ("librmw_implementation.so", f"lib{impl}.so"):
        try:
            rmw = lib(name)
            rmw.rmw_get_gid_for_publisher
            break
        except (OSError, AttributeError):
            continue
    else:
        raise OSError(f"no rmw library with rmw_get_gid_for_publisher (tried rmw_implementation, {impl})")
    for s in SYMBOLS:
        getattr(rcl if s.startswith("rcl_") else rcutils if s.startswith("rcutils") else rmw, s)
    rcutils.rcutils_get_default_allocator.restype = _Allocator
    rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_U8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
    rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_U8Array),
                                                 ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
    rcl.rcl_take_serialized_message.restype = ctypes.c_int
    # the same take with the GIL held through it (PyDLL): a few us, on a loop thread; a release
    # there lets another thread take the GIL, and the loop waits until that one lets it go
    take = lib("librcl.so", ctypes.PyDLL).rcl_take_serialized_message
    take.argtypes, take.restype = rcl.rcl_take_serialized_message.argtypes, ctypes.c_int
    _state["take_holding_gil"] = take
    rcl.rcl_publisher_get_rmw_handle.argtypes = [ctypes.c_void_p]
    rcl.rcl_publisher_get_rmw_handle.restype = ctypes.c_void_p
    rcl.rcl_take_request_with_info.argtypes = [ctypes.c_void_p, ctypes.POINTER(_ServiceInfo), ctypes.c_void_p]
    rcl.rcl_take_request_with_info.restype = ctypes.c_int
    rcl.rcl_send_response.argtypes = [ctypes.c_void_p, ctypes.POINTER(_RequestId), ctypes.c_void_p]
    rcl.rcl_send_response.restype = ctypes.c_int
    rcl.rcl_publish_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_U8Array), ctypes.c_void_p]
    rcl.rcl_publish_serialized_message.restype = ctypes.c_int
    rmw.rmw_get_gid_for_publisher.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Gid)]
    rmw.rmw_get_gid_for_publisher.restype = ctypes.c_int
    return rcl, rcutils, rmw


# ---------------------------------------------------------------- GIDs
def publisher_gid(publisher, node=None) -> bytes:
    """The 16-byte GID of an rclpy publisher (what receivers see as the sender).  Fallback: the
    graph's endpoint_gid of this node's publisher on the topic (node needed), else b''."""
    if available():
        rcl, _, rmw = _state["libs"]
        gid = _Gid()
        with publisher.handle:
            h = rcl.rcl_publisher_get_rmw_handle(publisher.handle.pointer)
            rc = rmw.rmw_get_gid_for_publisher(h, ctypes.byref(gid))
        if rc != RCL_RET_OK:
            raise RuntimeError(f"rmw_get_gid_for_publisher failed ({rc})")
        return bytes(gid.data)
    if node is None:
        return b""
    mine = [bytes(i.endpoint_gid)[:GID_SIZE] for i in node.get_publishers_info_by_topic(publisher.topic_name)
            if i.node_name == node.get_name() and i.node_namespace == node.get_namespace()]
    return mine[0] if len(mine) == 1 else b""


class SenderTake:
    """Serialized messages of an rclpy subscription (created with ``raw=True`` on a node no
    executor spins) with the sender's GID; :meth:`take` from one thread only, the GIL held
    (the loops take from the middleware's queue, ~2 us: the GIL released there cost the
    composed loop's hand-off up to ~1 ms waiting for the outbox thread to let it go)."""

    def __init__(self, subscription, capacity: int = 512):
        self._sub = subscription
        self.source_timestamp_ns = 0        # the publisher's send time (system clock) of the last take
        self.received_timestamp_ns = 0      # when this process received it (system clock)
        if available():
            rcl, rcutils, _ = _state["libs"]
            self._alloc = rcutils.rcutils_get_default_allocator()
            self._arr = _U8Array()
            if rcutils.rcutils_uint8_array_init(ctypes.byref(self._arr), capacity, ctypes.byref(self._alloc)) != 0:
                raise MemoryError("rcutils_uint8_array_init failed")
            self._info = _MessageInfo()
            self._take_c = _state["take_holding_gil"]
            self._args = (ctypes.byref(self._arr), ctypes.byref(self._info), None)
            self._string_at = ctypes.string_at
            self.take = self._take_fast
        else:
            self.take = self._take_rclpy

    def _take_fast(self):
        """(serialized bytes, publisher GID) of the next queued message, or None."""
        h = self._sub.handle
        with h:
            rc = self._take_c(h.pointer, *self._args)
        if rc != RCL_RET_OK:
            return None
        self.source_timestamp_ns = self._info.source_timestamp
        self.received_timestamp_ns = self._info.received_timestamp
        return self._string_at(self._arr.buffer, self._arr.buffer_length), bytes(self._info.publisher_gid.data)

    def _take_rclpy(self):
        with self._sub.handle:
            r = self._sub.handle.take_message(self._sub.msg_type, True)
        if r is None:
            return None
        data, info = r
        self.source_timestamp_ns = info.get("source_timestamp", 0)
        self.received_timestamp_ns = info.get("received_timestamp", 0) or time.time_ns()
        return data, b""

    @property
    def subscription(self):
        return self._sub


class ServiceTake:
    """Requests of a std_srvs SetBool or Trigger service with the client's writer GUID (rmw's
    request header), and their responses; create the service on a node that no executor spins
    and call :meth:`take` / :meth:`respond` from one thread.  The first 12 bytes of a GUID are
    its DDS participant (one per process and context).  Fallback: rclpy's own take and send
    (the client GUID unknown: b'')."""

    def __init__(self, service):
        self._srv = service
        if available():
            self._rcl = _state["libs"][0]
            self._info = _ServiceInfo()
            self._req = _OneByteRequest()

    def take(self):
        """(value of the request's one field, client writer GUID, request id) or None."""
        if not available():
            with self._srv.handle:
                r = self._srv.handle.service_take_request(self._srv.srv_type.Request)
            if r is None or r[0] is None:
                return None
            req, header = r
            return int(getattr(req, "data", 0)), b"", header
        with self._srv.handle:
            rc = self._rcl.rcl_take_request_with_info(self._srv.handle.pointer, ctypes.byref(self._info),
                                                      ctypes.byref(self._req))
        if rc != RCL_RET_OK:
            return None
        rid = _RequestId()
        ctypes.memmove(ctypes.byref(rid), ctypes.byref(self._info.request_id), ctypes.sizeof(_RequestId))
        return self._req.value, bytes(rid.writer_guid), rid

    def respond(self, request_id, success: bool, message: str) -> bool:
        if not available():
            self._srv.send_response(self._srv.srv_type.Response(success=bool(success), message=message), request_id)
            return True
        data = message.encode()
        resp = _SuccessMessageResponse(bool(success), _RosString(data, len(data), len(data) + 1))
        with self._srv.handle:
            rc = self._rcl.rcl_send_response(self._srv.handle.pointer, ctypes.byref(request_id), ctypes.byref(resp))
        return rc == RCL_RET_OK

    @property
    def service(self):
        return self._srv


class RawPublish:
    """Publish serialized bytes on an rclpy publisher with the GIL released for the middleware's
    ~25-30 us (fallback: publisher.publish, GIL held).  Call from one thread only."""

    def __init__(self, publisher):
        self.publisher = publisher
        if available():
            rcl, rcutils, _ = _state["libs"]
            self._fn = rcl.rcl_publish_serialized_message
            self._arr = _U8Array()
            self._arr.allocator = rcutils.rcutils_get_default_allocator()
            self._ref = ctypes.byref(self._arr)
            self._u8p = ctypes.POINTER(ctypes.c_uint8)
        else:
            self.publish = publisher.publish

    def publish(self, data: bytes) -> None:
        a = self._arr
        a.buffer = ctypes.cast(ctypes.c_char_p(data), self._u8p)     # no copy: `data` outlives the call
        a.buffer_length = a.buffer_capacity = len(data)
        h = self.publisher.handle
        with h:
            rc = self._fn(h.pointer, self._ref, None)
        if rc != RCL_RET_OK:
            raise RuntimeError(f"rcl_publish_serialized_message failed ({rc})")


class Waiter:
    """Block (GIL released) until one of some subscriptions or services has work, or a timeout:
    rclpy.impl's WaitSet, as the executors use it.  (Fallback: short sleeps; the caller takes
    and finds nothing when nothing came.)"""

    def __init__(self, node, subscriptions=(), services=()):
        self._subs, self._srvs, self._ctx = tuple(subscriptions), tuple(services), node.context
        self._ws = None
        if available():
            from rclpy.impl.implementation_singleton import rclpy_implementation as impl
            self._ws = impl.WaitSet(len(self._subs), 0, 0, 0, len(self._srvs), 0, self._ctx.handle)

    def wait(self, timeout_s: float) -> bool:
        """True when an entity is (probably) ready; False on a timeout (always, polling)."""
        if self._ws is None:
            time.sleep(min(timeout_s, 2e-4))
            return True
        import contextlib
        with contextlib.ExitStack() as stack:
            for e in (*self._subs, *self._srvs):
                stack.enter_context(e.handle)
            stack.enter_context(self._ctx.handle)
            ws = self._ws
            ws.clear_entities()
            for s in self._subs:
                ws.add_subscription(s.handle)
            for s in self._srvs:
                ws.add_service(s.handle)
            ws.wait(int(timeout_s * 1e9))
            return bool(ws.get_ready_entities("subscription") or ws.get_ready_entities("service"))


def set_timer_slack_ns(ns: int = 1) -> bool:
    """Linux prctl(PR_SET_TIMERSLACK) for the calling thread: its sleeps wake closer to their
    deadline (default slack 50 us).  libc, no struct: independent of the rcl/rmw check."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def same_participant(gid_a: bytes, gid_b: bytes) -> bool:
    """Two DDS endpoint GUIDs of one participant (their 12-byte GUID prefix)."""
    return len(gid_a) >= 12 and gid_a[:12] == gid_b[:12]


class BlockingTake:
    """One subscription's Waiter and SenderTake together: wait (GIL released), then take."""

    def __init__(self, node, subscription, capacity: int = 512):
        self._waiter = Waiter(node, (subscription,))
        self.take = SenderTake(subscription, capacity).take

    def wait(self, timeout_s: float) -> bool:
        return self._waiter.wait(timeout_s)
