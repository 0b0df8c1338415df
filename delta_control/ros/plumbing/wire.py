"""The package's wire formats: the CDR bytes of the messages the hot paths send and read, made
from templates that rclpy serialized once and patched per message (a few us, where building and
serializing a message object takes 30-900 us), and read back by checking every byte that carries
meaning.  Pure bytes: the calls past rclpy's API that move them are ros/plumbing/ffi.py's."""
from __future__ import annotations

import math
import struct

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


# ---------------------------------------------------------------- every servo period, in batches
SAMPLE_FIELDS = ("t", "position_1", "position_2", "position_3", "velocity_1", "velocity_2", "velocity_3",
                 "effort_1", "effort_2", "effort_3", "command_1", "command_2", "command_3",
                 "reference_1", "reference_2", "reference_3", "feedforward_1", "feedforward_2", "feedforward_3")


class SampleBatchLayout:
    """``/delta/servo/samples``: std_msgs/Float64MultiArray holding `n` servo periods, one row of
    SAMPLE_FIELDS each (row-major): t = sim time (s) the feedback was sampled, position / velocity
    / effort = what the drives reported (rad, rad/s, applied N m), command = the torque the
    controller answered it with and the drives applied in the period that followed (N m; NaN when
    none), reference = the joint position the controller's PID tracked in that answer (rad) and
    feedforward = the model term it carried (N m; both NaN when none): the tracking error of every
    period is in the bag.  The layout is the standard MultiArrayLayout: dim[0] "samples" (size n,
    stride n*19), dim[1] the field names joined by commas (size 19, stride 19).  rclpy serializes the template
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
