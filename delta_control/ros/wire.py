"""Who sent a message: raw takes that carry the publisher's GID, and a publisher's own GID.

rclpy 7 (Jazzy) returns a message's source timestamp and sequence numbers from
``take_message`` but not the publisher's GID, which rcl has in ``rmw_message_info_t``.  This
module calls ``rcl_take_serialized_message`` and ``rmw_get_gid_for_publisher`` through ctypes on
the handles rclpy already owns (``handle.pointer``, under the handle's context manager), from the
libraries that rclpy itself loads.  Measured here: 3 us per take (rclpy's raw take: 2 us).

The GID is the same 16 bytes that the ROS graph reports as ``endpoint_gid``
(``node.get_publishers_info_by_topic``), so a receiver can tell which node sent each message.
Layouts: ``rcl/subscription.h``, ``rmw/types.h`` (RMW_GID_STORAGE_SIZE 16 in Jazzy).
"""
from __future__ import annotations

import ctypes
import math
import os
import struct
import sys

GID_SIZE = 16
RCL_RET_OK = 0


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


_libs = None


def _load():
    global _libs
    if _libs is None:
        def lib(name):
            for d in (os.path.join(sys.prefix, "lib"), ""):
                try:
                    return ctypes.CDLL(os.path.join(d, name) if d else name)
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
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_U8Array), ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_U8Array),
                                                     ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        rcl.rcl_publisher_get_rmw_handle.argtypes = [ctypes.c_void_p]
        rcl.rcl_publisher_get_rmw_handle.restype = ctypes.c_void_p
        rcl.rcl_take_request_with_info.argtypes = [ctypes.c_void_p, ctypes.POINTER(_ServiceInfo), ctypes.c_void_p]
        rcl.rcl_take_request_with_info.restype = ctypes.c_int
        rcl.rcl_send_response.argtypes = [ctypes.c_void_p, ctypes.POINTER(_RequestId), ctypes.c_void_p]
        rcl.rcl_send_response.restype = ctypes.c_int
        rmw.rmw_get_gid_for_publisher.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Gid)]
        rmw.rmw_get_gid_for_publisher.restype = ctypes.c_int
        _libs = (rcl, rcutils, rmw)
    return _libs


def publisher_gid(publisher) -> bytes:
    """The 16-byte GID of an rclpy publisher (what receivers see as the sender)."""
    rcl, _, rmw = _load()
    gid = _Gid()
    with publisher.handle:
        h = rcl.rcl_publisher_get_rmw_handle(publisher.handle.pointer)
        rc = rmw.rmw_get_gid_for_publisher(h, ctypes.byref(gid))
    if rc != RCL_RET_OK:
        raise RuntimeError(f"rmw_get_gid_for_publisher failed ({rc})")
    return bytes(gid.data)


def gid_hex(gid: bytes) -> str:
    return gid.hex()


class SenderTake:
    """Take serialized messages from an rclpy subscription together with the sender's GID.

    Create the subscription with ``raw=True`` on a node that no executor spins; call
    :meth:`take` from one thread only (the buffers are reused)."""

    def __init__(self, subscription, capacity: int = 512):
        rcl, rcutils, _ = _load()
        self._sub = subscription
        self._alloc = rcutils.rcutils_get_default_allocator()
        self._arr = _U8Array()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self._arr), capacity, ctypes.byref(self._alloc)) != 0:
            raise MemoryError("rcutils_uint8_array_init failed")
        self._info = _MessageInfo()
        self._take = rcl.rcl_take_serialized_message
        self._args = (ctypes.byref(self._arr), ctypes.byref(self._info), None)
        self._string_at = ctypes.string_at

    def take(self):
        """(serialized bytes, publisher GID) of the next queued message, or None."""
        h = self._sub.handle
        with h:
            rc = self._take(h.pointer, *self._args)
        if rc != RCL_RET_OK:
            return None
        return self._string_at(self._arr.buffer, self._arr.buffer_length), bytes(self._info.publisher_gid.data)

    @property
    def subscription(self):
        return self._sub

    @property
    def source_timestamp_ns(self) -> int:
        """The publisher's send time (system clock, ns) of the message last taken."""
        return self._info.source_timestamp


# ---------------------------------------------------------------- CDR of std_msgs/Float64MultiArray
# encapsulation CDR_LE (00 01 00 00); layout.dim: uint32 count; layout.data_offset: uint32;
# data: uint32 length, padding to 8 (relative to the body), float64 values.
_F64_HEAD = struct.Struct("<4sIII")
_F64_3 = struct.Struct("<3d")
_CDR_LE = b"\x00\x01\x00\x00"


def decode_float64_array(data: bytes):
    """The values of a serialized std_msgs/Float64MultiArray (list of float).  Three values with
    an empty layout take the struct path (~1 us); anything else is decoded the slow way."""
    if len(data) == 44:
        enc, ndim, offset, n = _F64_HEAD.unpack_from(data, 0)
        if enc == _CDR_LE and ndim == 0 and offset == 0 and n == 3:
            return list(_F64_3.unpack_from(data, 20))
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    return list(deserialize_message(data, Float64MultiArray).data)


# ---------------------------------------------------------------- trajectory point counts
# trajectory_msgs/JointTrajectory and MultiDOFJointTrajectory both begin with
# header (int32 sec, uint32 nanosec, string frame_id), string[] joint_names, then points[]:
# the point count sits after a few strings and can be read without deserialising the points.
_U32 = struct.Struct("<I")


def _skip_string(data: bytes, off: int) -> int:
    off = (off + 3) & ~3
    (n,) = _U32.unpack_from(data, 4 + off)
    return off + 4 + n


def trajectory_point_count(data: bytes) -> int:
    """Number of points in a serialized (MultiDOF)JointTrajectory; ValueError if malformed."""
    try:
        if data[:4] != _CDR_LE:
            raise ValueError("not little-endian CDR")
        off = _skip_string(data, 8)                     # after the stamp: frame_id
        off = (off + 3) & ~3
        (names,) = _U32.unpack_from(data, 4 + off)
        if names > len(data):
            raise ValueError("joint_names count beyond the message")
        off += 4
        for _ in range(names):
            off = _skip_string(data, off)
        off = (off + 3) & ~3
        (n,) = _U32.unpack_from(data, 4 + off)
        return n
    except struct.error as e:
        raise ValueError(f"truncated trajectory message: {e}") from None


# ---------------------------------------------------------------- the two 5 kHz topics as bytes
_I_U = struct.Struct("<iI")


F64_PADDING = slice(16, 20)      # CDR alignment padding: unspecified bytes (rclpy leaves them as they were)
_f64_template: bytearray | None = None


def encode_float64_array(values) -> bytes:
    """CDR of std_msgs/Float64MultiArray with an empty layout and 3 values, patched into a
    template that rclpy serialized once (equal to rclpy's bytes but for F64_PADDING)."""
    global _f64_template
    if _f64_template is None:
        from rclpy.serialization import serialize_message
        from std_msgs.msg import Float64MultiArray
        _f64_template = bytearray(exact_cdr(serialize_message(Float64MultiArray(data=[0.0, 0.0, 0.0])), Float64MultiArray))
    _F64_3.pack_into(_f64_template, 20, *values)
    return bytes(_f64_template)


class JointStateLayout:
    """A sensor_msgs/JointState with fixed joint names and 3 positions, velocities, efforts:
    rclpy serializes a template once; :meth:`encode` patches the stamp and the 9 values into
    a copy, :meth:`decode` reads them back after checking every byte that carries meaning (the
    frame, the names, the lengths; not the alignment padding, which differs between processes).
    A message of another layout decodes to None."""

    def __init__(self, names, frame_id: str = ""):
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import JointState
        m = JointState(name=list(names), position=[0.0] * 3, velocity=[0.0] * 3, effort=[0.0] * 3)
        m.header.frame_id = frame_id
        self.template = bytearray(exact_cdr(serialize_message(m), JointState))
        b = bytes(self.template)
        # the bytes that carry meaning besides the stamp and the values: every length and every
        # character (CDR alignment padding between them is left out: rclpy does not initialise
        # it, so it differs from one process to another)
        meaning = []

        def string_at(off):                                       # -> end of the string
            off = (off + 3) & ~3
            (n,) = _U32.unpack_from(b, 4 + off)
            meaning.append((4 + off, 4 + off + 4 + n))
            return off + 4 + n
        off = string_at(8)                                        # frame_id
        off = (off + 3) & ~3
        (n,) = _U32.unpack_from(b, 4 + off)
        meaning.append((4 + off, 4 + off + 4))                    # names: count
        off += 4
        for _ in range(n):
            off = string_at(off)
        self.offsets = []
        for _ in range(3):                                        # position, velocity, effort
            off = (off + 3) & ~3
            (k,) = _U32.unpack_from(b, 4 + off)
            assert k == 3
            meaning.append((4 + off, 4 + off + 4))                # the array's count
            off = (off + 4 + 7) & ~7
            self.offsets.append(4 + off)
            off += 24
        self.size = len(b)
        self._fixed = meaning
        self._fixed_bytes = [b[a:z] for a, z in meaning]

    def encode(self, sec: int, nanosec: int, position, velocity, effort) -> bytes:
        buf = self.template
        _I_U.pack_into(buf, 4, sec, nanosec)
        p, v, e = self.offsets
        _F64_3.pack_into(buf, p, *position)
        _F64_3.pack_into(buf, v, *velocity)
        _F64_3.pack_into(buf, e, *effort)
        return bytes(buf)

    def decode(self, data: bytes):
        """(stamp_s, position, velocity, effort) or None if the layout is not this one."""
        if len(data) != self.size or data[:4] != _CDR_LE:
            return None
        for (a, z), fixed in zip(self._fixed, self._fixed_bytes):
            if data[a:z] != fixed:
                return None
        sec, nsec = _I_U.unpack_from(data, 4)
        p, v, e = self.offsets
        return (sec + nsec * 1e-9, list(_F64_3.unpack_from(data, p)), list(_F64_3.unpack_from(data, v)),
                list(_F64_3.unpack_from(data, e)))


class StampedVector3Layout:
    """geometry_msgs PointStamped or Vector3Stamped with a fixed frame_id: a header, then three
    float64 at the end.  rclpy serializes a template once; :meth:`encode` patches the stamp and
    the three values (the 1 kHz state topics go out as bytes, like the 5 kHz ones)."""

    def __init__(self, msg_type, frame_id: str):
        from rclpy.serialization import serialize_message
        m = msg_type()
        m.header.frame_id = frame_id
        self.template = bytearray(exact_cdr(serialize_message(m), msg_type))
        self._xyz = len(self.template) - 24

    def encode(self, sec: int, nanosec: int, x: float, y: float, z: float) -> bytes:
        buf = self.template
        _I_U.pack_into(buf, 4, sec, nanosec)
        _F64_3.pack_into(buf, self._xyz, x, y, z)
        return bytes(buf)


def exact_cdr(data: bytes, msg_type) -> bytes:
    """The serialized message cut to its CDR size: rclpy's serialize_message can return more
    (4 alignment bytes after a message that ends in an empty sequence; 64 bytes of whatever the
    buffer held after a JointTrajectoryControllerState), which a DDS writer never sends and
    rosbags' reader refuses.  The shortest prefix rclpy still deserializes (a binary search)."""
    from rclpy.serialization import deserialize_message

    def ok(n):
        try:
            deserialize_message(data[:n], msg_type)
            return True
        except Exception:
            return False
    lo, hi = 4, len(data)                     # ok(hi); the answer is the smallest n with ok(n)
    while lo < hi:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid + 1
    return data[:hi]


class PatchTemplate:
    """Bytes of a message of fixed shape whose float64 values and header stamps change from one
    publish to the next: rclpy serializes it once with marker values in the slots that change,
    the slots' offsets are found in those bytes, and :meth:`encode` patches a copy (a few us
    where rclpy's serialize_message takes ~0.9 ms for an 11-transform TFMessage).

    build(floats, stamps) must return the message with ``floats(k)`` in the k-th changing float
    field and ``stamps(0)`` (a builtin_interfaces/Time) in every stamp that changes (all get the
    same time)."""

    _F = struct.Struct("<d")

    def __init__(self, build):
        from builtin_interfaces.msg import Time
        from rclpy.serialization import serialize_message
        marks_f, marks_s = [], []

        def floats(k):
            while len(marks_f) <= k:
                marks_f.append(math.ldexp(1.0 + (len(marks_f) + 1) * 2.0 ** -20, 700))   # unique, exact
            return marks_f[k]

        def stamps(k):
            while len(marks_s) <= k:
                marks_s.append((0x5A5A0000 + len(marks_s), 0xC3C30000 + len(marks_s)))
            return Time(sec=marks_s[k][0], nanosec=marks_s[k][1])
        msg = build(floats, stamps)
        b = exact_cdr(serialize_message(msg), type(msg))
        self.template = bytearray(b)

        def where(pattern, what):
            i = b.find(pattern)
            if i < 0 or b.find(pattern, i + 1) >= 0:
                raise ValueError(f"PatchTemplate: {what} not found exactly once in the serialized message")
            return i
        self.float_offsets = [where(self._F.pack(v), f"float slot {k}") for k, v in enumerate(marks_f)]
        self.stamp_offsets = []                 # a stamp slot may stand in several headers
        for k, v in enumerate(marks_s):
            pat, i = _I_U.pack(*v), b.find(_I_U.pack(*v))
            if i < 0:
                raise ValueError(f"PatchTemplate: stamp slot {k} not found in the serialized message")
            while i >= 0:
                self.stamp_offsets.append(i)
                i = b.find(pat, i + 8)
        self._floats = struct.Struct("<" + "d" * len(marks_f))
        order = sorted(range(len(marks_f)), key=lambda k: self.float_offsets[k])
        # contiguous runs of slots pack in one call
        self._runs = []
        for k in order:
            off = self.float_offsets[k]
            if self._runs and self._runs[-1][0] + 8 * len(self._runs[-1][1]) == off:
                self._runs[-1][1].append(k)
            else:
                self._runs.append((off, [k]))
        self._runs = [(off, struct.Struct("<" + "d" * len(ks)), ks) for off, ks in self._runs]

    @property
    def n_floats(self) -> int:
        return len(self.float_offsets)

    def encode(self, sec: int, nanosec: int, values) -> bytes:
        """The message with every stamp slot at (sec, nanosec) and the float slots = values."""
        buf = self.template
        for off in self.stamp_offsets:
            _I_U.pack_into(buf, off, sec, nanosec)
        for off, st, ks in self._runs:
            st.pack_into(buf, off, *[values[k] for k in ks])
        return bytes(buf)


class BlockingTake:
    """Block (GIL released) until the subscription has a message, then take it with its sender
    (rcl wait set, as rclpy's executors do internally)."""

    def __init__(self, node, subscription, capacity: int = 512):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self._sub = subscription
        self._ctx = node.context
        self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self._ctx.handle)
        self.take = SenderTake(subscription, capacity).take

    def wait(self, timeout_s: float) -> bool:
        """True when a message is (probably) ready; False on timeout."""
        with self._sub.handle, self._ctx.handle:
            ws = self._ws
            ws.clear_entities()
            ws.add_subscription(self._sub.handle)
            ws.wait(int(timeout_s * 1e9))
            return bool(ws.get_ready_entities("subscription"))


class ServiceWait:
    """Block (GIL released) until one of some services has a request (rcl wait set)."""

    def __init__(self, node, services):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self._services, self._ctx = list(services), node.context
        self._ws = _rclpy.WaitSet(0, 0, 0, 0, len(self._services), 0, self._ctx.handle)

    def wait(self, timeout_s: float) -> None:
        with self._ctx.handle:
            ws = self._ws
            ws.clear_entities()
            for srv in self._services:
                with srv.handle:
                    ws.add_service(srv.handle)
            ws.wait(int(timeout_s * 1e9))


class ServiceTake:
    """Requests of a std_srvs SetBool or Trigger service with the client's writer GUID (rmw's
    request header, which rclpy does not hand to a service callback), and their responses.

    Create the service on a node that no executor spins and call :meth:`take` / :meth:`respond`
    from one thread.  The first 12 bytes of a GUID are its DDS participant (one per process and
    context), so a request can be matched to the process that owns a publisher."""

    def __init__(self, service):
        self._rcl = _load()[0]
        self._srv = service
        self._info = _ServiceInfo()
        self._req = _OneByteRequest()

    def take(self):
        """(value of the request's one field, client writer GUID, request id) or None."""
        with self._srv.handle:
            rc = self._rcl.rcl_take_request_with_info(self._srv.handle.pointer, ctypes.byref(self._info),
                                                      ctypes.byref(self._req))
        if rc != RCL_RET_OK:
            return None
        rid = _RequestId()
        ctypes.memmove(ctypes.byref(rid), ctypes.byref(self._info.request_id), ctypes.sizeof(_RequestId))
        return self._req.value, bytes(rid.writer_guid), rid

    def respond(self, request_id, success: bool, message: str) -> bool:
        data = message.encode()
        resp = _SuccessMessageResponse(bool(success), _RosString(data, len(data), len(data) + 1))
        with self._srv.handle:
            rc = self._rcl.rcl_send_response(self._srv.handle.pointer, ctypes.byref(request_id), ctypes.byref(resp))
        return rc == RCL_RET_OK

    @property
    def service(self):
        return self._srv


def same_participant(gid_a: bytes, gid_b: bytes) -> bool:
    """Two DDS endpoint GUIDs of one participant (their 12-byte GUID prefix)."""
    return len(gid_a) >= 12 and gid_a[:12] == gid_b[:12]


# ---------------------------------------------------------------- every servo period, in batches
SAMPLE_FIELDS = ("t", "position_1", "position_2", "position_3", "velocity_1", "velocity_2", "velocity_3",
                 "effort_1", "effort_2", "effort_3", "command_1", "command_2", "command_3")


class SampleBatchLayout:
    """``/delta/servo/samples``: std_msgs/Float64MultiArray holding `n` servo periods, one row of
    SAMPLE_FIELDS each (row-major): t = sim time (s) the feedback was sampled, position / velocity
    / effort = what the drives reported (rad, rad/s, applied N m), command = the torque the
    controller answered it with and the drives applied in the period that followed (N m; NaN when
    none).  The layout is the standard MultiArrayLayout: dim[0] "samples" (size n, stride n*13),
    dim[1] the field names joined by commas (size 13, stride 13).  rclpy serializes the template
    once; :meth:`encode` appends the values' bytes to its head (the data is the message's tail)."""

    def __init__(self, n: int):
        from rclpy.serialization import serialize_message
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension
        self.n, self.width = n, len(SAMPLE_FIELDS)
        m = Float64MultiArray(data=[0.0] * (n * self.width))
        m.layout.dim = [MultiArrayDimension(label="samples", size=n, stride=n * self.width),
                        MultiArrayDimension(label=",".join(SAMPLE_FIELDS), size=self.width, stride=self.width)]
        b = exact_cdr(serialize_message(m), Float64MultiArray)
        self.head = b[:len(b) - 8 * n * self.width]
        self.row = struct.Struct(f"<{self.width}d")
        self.buffer = bytearray(8 * n * self.width)

    def pack(self, k: int, *values) -> None:
        """Row k of the batch being filled."""
        self.row.pack_into(self.buffer, 8 * self.width * k, *values)

    def encode(self) -> bytes:
        return self.head + bytes(self.buffer)


# ---------------------------------------------------------------- publishing without holding the GIL
class RawPublish:
    """Publish serialized bytes on an rclpy publisher through ``rcl_publish_serialized_message``
    called by ctypes, which releases the GIL for the call: the ~25-30 us the middleware takes to
    hand a sample to its readers no longer stop the other Python threads (the 5 kHz loop).
    rclpy's own ``publish`` holds the GIL throughout.  Call from one thread only."""

    def __init__(self, publisher):
        rcl, rcutils, _ = _load()
        if not getattr(rcl.rcl_publish_serialized_message, "_delta_typed", False):
            rcl.rcl_publish_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_U8Array), ctypes.c_void_p]
            rcl.rcl_publish_serialized_message.restype = ctypes.c_int
            rcl.rcl_publish_serialized_message._delta_typed = True
        self.publisher = publisher
        self._fn = rcl.rcl_publish_serialized_message
        self._arr = _U8Array()
        self._arr.allocator = rcutils.rcutils_get_default_allocator()
        self._ref = ctypes.byref(self._arr)
        self._u8p = ctypes.POINTER(ctypes.c_uint8)

    def publish(self, data: bytes) -> None:
        a = self._arr
        a.buffer = ctypes.cast(ctypes.c_char_p(data), self._u8p)     # no copy: `data` outlives the call
        a.buffer_length = a.buffer_capacity = len(data)
        h = self.publisher.handle
        with h:
            rc = self._fn(h.pointer, self._ref, None)
        if rc != RCL_RET_OK:
            raise RuntimeError(f"rcl_publish_serialized_message failed ({rc})")
