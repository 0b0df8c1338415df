"""``bag_recorder`` (also ``delta-control record``): record topics into a rosbag2 bag (MCAP,
metadata version 9) with the ``rosbags`` library, taking messages as serialized bytes.

    bag_recorder -o out/run1 [--topics /a /b ...] [--storage mcap|sqlite3] [--duration S]
    bag_recorder --recover out/run1 [-o out/run1_recovered]

* Subscriptions are raw (no deserialisation) with a deep queue; their QoS is chosen per topic as
  rosbag2 chooses it (its qos.cpp, adapt_request_to_offers): reliable only if every publisher
  offers reliable, transient_local only if every publisher offers it (mixed offers: a warning,
  and the weaker policy, so that every publisher matches); the offers go into metadata.yaml.
* One thread waits on every subscription (an rcl wait set, GIL released), takes the bytes and
  writes them (sqlite3 wants one thread for the Writer); no executor, no queue per message.
* Times as rosbag2 writes them: a message's log time is when the recorder received it (the DDS
  reception timestamp), its publish time the publisher's send time (the DDS source timestamp;
  MCAP keeps both, sqlite3 the log time).  A latched message gets the time the recorder received
  it, so the bag starts when the recording did and lasts as long.
* ``[record] receiving /topic`` is printed once a topic's first message is in: its publisher and
  the recorder have matched both ways (the graph shows the subscription earlier than that; a
  publisher in a busy process has matched it over 1.5 s later).  Start what must be recorded
  from its first message after that line.
* SIGINT / SIGTERM close the bag cleanly.  SIGKILL leaves the MCAP file without its summary and
  no metadata.yaml: every COMPLETE chunk is still on disk.  Chunks are closed and flushed to the
  OS every ``CHUNK_SECONDS`` (0.25 s; rosbags on its own closes one per 1 MiB), so a SIGKILL
  loses the open chunk.  ``--recover`` reads the records sequentially
  (foxglove's ``mcap`` stream reader) up to the torn end and writes a complete bag next to it.
* A write error (disk full): the file is cut back to its last complete chunk, the summary and
  metadata.yaml are written (a 1 MiB reserve file, kept in the bag until the end, makes room
  for them) and the final line gives the count that is really in the bag.
* Where ROS 2 is installed, ``ros2 bag record`` on the same topics is equivalent (README).
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import sys
import threading
import time
from pathlib import Path

# every topic the package defines: relative names (in the recorder's namespace: one robot's) and
# the three the robots share (only this robot's messages of those are kept: SharedTopicFilter)
DEFAULT_TOPICS = {
    "delta/servo/joint_feedback": "sensor_msgs/msg/JointState",
    "delta/servo/effort_command": "std_msgs/msg/Float64MultiArray",
    "delta/servo/samples": "std_msgs/msg/Float64MultiArray",
    "delta/servo/platform_position": "geometry_msgs/msg/PointStamped",
    "delta/servo/drive_state": "diagnostic_msgs/msg/DiagnosticStatus",
    "clock": "rosgraph_msgs/msg/Clock",
    "joint_states": "sensor_msgs/msg/JointState",
    "robot_description": "std_msgs/msg/String",
    "controller/reference": "sensor_msgs/msg/JointState",
    "controller/platform": "geometry_msgs/msg/PointStamped",
    "controller/platform_desired": "geometry_msgs/msg/PointStamped",
    "controller/tracking_error": "geometry_msgs/msg/Vector3Stamped",
    "controller/cartesian_trajectory": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "controller/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "controller/goal": "geometry_msgs/msg/PointStamped",
    "controller/status": "std_msgs/msg/String",
    "controller/state": "diagnostic_msgs/msg/DiagnosticStatus",
    "demo/segment": "std_msgs/msg/String",
    "controller/markers": "visualization_msgs/msg/MarkerArray",
    "controller/controller_state": "control_msgs/msg/JointTrajectoryControllerState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}
SHARED = ("/diagnostics", "/tf", "/tf_static")


def _known_qos() -> dict:
    """The QoS the package's own publishers offer (relative names), for a topic whose publisher
    is not yet discovered when recording starts (the bag then still says what a replay must
    offer: the latched topics replay latched)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from ..ros.plumbing import qos as ros
    latched = ("controller/status", "controller/state", "delta/servo/drive_state")
    hot = ("delta/servo/joint_feedback", "delta/servo/effort_command")
    out = {t: ros.LATCHED_PUB for t in latched}
    out.update({t: ros.HOT_PUB for t in hot})
    out.update({t: ros.STATE for t in ("delta/servo/samples", "delta/servo/platform_position", "clock",
                                       "joint_states", "controller/reference", "controller/platform",
                                       "controller/platform_desired", "controller/tracking_error")})
    once = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    out.update({"robot_description": once, "/tf_static": once})
    return out


class SharedTopicFilter:
    """Keeps, on the topics every robot shares, the messages of the recorder's robot: /tf and
    /tf_static transforms whose child frames carry its frame prefix (at the root: no prefix),
    /diagnostics arrays whose status names carry its name (ros/plumbing/names.py)."""

    def __init__(self, prefix: str, explicit_frame_prefix: str | None = None):
        self.prefix = prefix                                   # 'robot1/' or ''
        self.frame_prefix = prefix if explicit_frame_prefix is None else explicit_frame_prefix
        from rclpy.serialization import deserialize_message
        from diagnostic_msgs.msg import DiagnosticArray
        self._de, self._Diag = deserialize_message, DiagnosticArray
        self._TF = None

    def _ours_frame(self, frame: str) -> bool:
        fp = self.frame_prefix
        return frame.startswith(fp) and (fp != "" or "/" not in frame)

    def keep(self, topic: str, data: bytes) -> bool:
        try:
            if topic == "/diagnostics":
                m = self._de(data, self._Diag)
                want = f"{self.prefix}delta_control: "
                return bool(m.status) and all(s.name.startswith(want) for s in m.status)
            if self._TF is None:
                from tf2_msgs.msg import TFMessage
                self._TF = TFMessage
            m = self._de(data, self._TF)
            return bool(m.transforms) and all(self._ours_frame(t.child_frame_id) for t in m.transforms)
        except Exception:                      # undecodable: not this robot's to keep
            return False


def ensure_type(typestore, typename: str) -> None:
    """Teach rosbags' typestore a message type it does not ship (control_msgs), from the .msg file
    installed with the package (share/<pkg>/msg/<Name>.msg, in this prefix or an AMENT_PREFIX_PATH one)."""
    import os
    if typename in typestore.fielddefs:
        return
    from rosbags.typesys import get_types_from_msg
    pkg, kind, name = typename.split("/")
    for root in [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(":")]:
        f = Path(root) / "share" / pkg / kind / f"{name}.msg"
        if root and f.is_file():
            typestore.register(get_types_from_msg(f.read_text(), typename))
            return
    raise ValueError(f"no definition of {typename} (share/{pkg}/{kind}/{name}.msg) in {sys.prefix} or AMENT_PREFIX_PATH")


def _importable(typename: str) -> bool:
    try:
        _import_msg(typename)
        return True
    except (ImportError, AttributeError):
        return False


def rosbag2_qos(offered, depth: int = 10000):
    """The subscription rosbag2 makes for a topic with these publishers' QoS offers (qos.cpp's
    adapt_request_to_offers): (QoSProfile, a warning or '')."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    n = len(offered)
    reliable = sum(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = sum(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    warn = []
    if 0 < reliable < n:
        warn.append(f"{reliable} of {n} publishers offer reliable: recording best effort to match all")
    if 0 < latched < n:
        warn.append(f"{latched} of {n} publishers offer transient_local: recording volatile to match all "
                    "(their latched messages are not recorded)")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                     reliability=ReliabilityPolicy.RELIABLE if reliable == n else ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if n and latched == n else DurabilityPolicy.VOLATILE)
    return qos, "; ".join(warn)


def _mcap_writer_class():
    """rosbags' MCAP writer (pinned, requirements-base.txt) with a publish time of its own per
    message: rosbag2 writes the receive time as log time and the send time as publish time."""
    from io import BytesIO

    from rosbags.rosbag2 import storage_mcap as m

    class McapWriter(m.McapWriter):
        publish_time = None              # the next message's publish time (ns); None: its log time

        def write(self, connection, timestamp: int, data) -> None:
            pub = timestamp if self.publish_time is None else self.publish_time
            self.message_start_time = min(timestamp, self.message_start_time)
            self.message_end_time = max(timestamp, self.message_end_time)
            self.channel_stats[connection.id] += 1
            ch = self.chunk
            ch.message_start_time = min(timestamp, ch.message_start_time)
            ch.message_end_time = max(timestamp, ch.message_end_time)
            ch.msgs[connection.id].append((timestamp, ch.bio.tell()))
            rec = BytesIO()
            m.write_uint16(rec, connection.id)
            m.write_uint32(rec, 0)
            m.write_uint64(rec, timestamp)       # log_time
            m.write_uint64(rec, pub)             # publish_time
            rec.write(data)
            m.write_record(ch.bio, 0x05, rec)
            if ch.bio.tell() > 2 ** 20:
                self.close_chunk()
    return McapWriter


def _writer(out: Path, storage: str):
    """A rosbags Writer (version 9) whose MCAP storage keeps each message's publish time."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    class BagWriter(Writer):
        STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _mcap_writer_class()}
    return BagWriter(out, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)


def _qos_rosbags(profile):
    """rclpy QoSProfile -> rosbags Qos (for metadata.yaml)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(d):
        ns = d.nanoseconds if hasattr(d, "nanoseconds") else 0
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)
    return Qos(QosHistory(int(profile.history)), int(profile.depth), QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), t(profile.deadline), t(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), t(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def _import_msg(typename: str):
    import importlib
    pkg, _, name = typename.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


CHUNK_SECONDS = 0.25          # longest a chunk stays open (bounds what a SIGKILL loses)
RESERVE_BYTES = 1 << 20       # room for the summary and metadata.yaml on a full disk
BATCH_SECONDS = 0.001         # while messages flow, take them in batches this far apart


class Recorder:
    def __init__(self, node, out: Path, topics: dict, storage: str = "mcap", shared_filter=None):
        """topics: resolved name -> type; shared_filter: SharedTopicFilter for /tf, /tf_static,
        /diagnostics (None: keep every message)."""
        from rosbags.typesys import Stores, get_typestore
        self.node, self.out, self.topics = node, out, topics
        self.filter = shared_filter
        if out.exists():
            raise FileExistsError(f"{out} exists; rosbag2 bags are never overwritten - choose another -o")
        if not out.parent.exists():
            raise FileNotFoundError(f"parent directory {out.parent} does not exist")
        self.writer = _writer(out, storage)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self.counts = {t: 0 for t in topics}          # received
        self.written: dict[str, int] = {}             # in complete chunks (what the bag holds)
        self.lost_to_error = 0
        self.conns = {}
        self.subs = []
        self.error: BaseException | None = None
        self._done = threading.Event()
        self._takers: tuple = ()                     # (connection, topic, take) per subscription
        self._ws, self._ws_n = None, 0
        self._thread = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._opened = threading.Event()

    @property
    def writer_thread_id(self) -> int:
        return self._thread.native_id

    def start(self):
        self._thread.start()
        self._opened.wait(5.0)
        if self.error:
            raise self.error
        known = {self.node.resolve_topic_name(t): q for t, q in _known_qos().items()}
        for topic, typename in self.topics.items():
            pubs = self.node.get_publishers_info_by_topic(topic)
            # no publisher yet: this package's own QoS for its topics (rosbag2 would take the
            # default, reliable and volatile, and miss a latched topic's message)
            offered = [p.qos_profile for p in pubs] or ([known[topic]] if topic in known else [])
            qos, warn = rosbag2_qos(offered)
            if warn:
                self.node.get_logger().warn(f"{topic}: {warn}")
            ensure_type(self.typestore, typename)
            conn = self._call_writer(lambda: self.writer.add_connection(
                topic, typename, typestore=self.typestore,
                offered_qos_profiles=[_qos_rosbags(q) for q in offered] or [_qos_rosbags(qos)]))
            self.conns[topic] = conn
            # no executor spins this node: the writer thread waits on the subscriptions and takes
            # their bytes itself (no callback, no queue per message)
            self.subs.append(self.node.create_subscription(_import_msg(typename), topic, lambda _m: None, qos,
                                                           raw=True))
        from ..ros.plumbing.ffi import SenderTake
        keep = self.filter.keep if self.filter is not None else None
        self._takers = tuple((self.conns[t], t, SenderTake(sub, 4096), keep if t in SHARED else None)
                             for t, sub in zip(self.topics, self.subs))

    def _call_writer(self, fn):
        """Run fn on the writer thread (sqlite3 needs the Writer on one thread) and return its result."""
        box, ev = {}, threading.Event()

        def job():
            try:
                box["r"] = fn()
            except BaseException as e:
                box["e"] = e
            ev.set()
        self.q.put(job)
        if not ev.wait(10.0):
            raise RuntimeError(f"the bag writer thread did not answer within 10 s "
                               f"({'it died: ' + repr(self.error) if self.error else 'it is stuck'})")
        if "e" in box:
            raise box["e"]
        return box["r"]

    def _wait(self, timeout_s: float) -> None:
        """Block (GIL released) until one of the subscriptions has data, or the timeout."""
        subs = tuple(self.subs)        # a snapshot: start() may still be adding subscriptions
        if not subs:
            time.sleep(timeout_s)
            return
        if self._ws is None or self._ws_n != len(subs):
            from ..ros.plumbing.ffi import Waiter
            self._ws, self._ws_n = Waiter(self.node, subs), len(subs)
        self._ws.wait(timeout_s)

    def _write_loop(self):
        try:
            self.writer.open()
            self._reserve = self.out / ".reserve"
            with open(self._reserve, "wb") as f:
                f.write(bytes(RESERVE_BYTES))       # written, not sparse: deleting it frees space
        except BaseException as e:
            self.error = e
            self._opened.set()
            return
        self._opened.set()
        w = self.writer.write
        st = self.writer.storage
        self._commit_state()
        t_chunk = time.monotonic()
        counts, stopping, took, busy = self.counts, False, 0, 0.0
        while not stopping:
            while True:                        # writer calls made from other threads; None = stop
                try:
                    job = self.q.get_nowait()
                except queue.Empty:
                    break
                if job is None:
                    stopping = True            # one last take below, then close
                else:
                    job()
            if not stopping:
                if took:
                    # busy: let 1 ms of messages gather (their queues hold 1000 each), and never
                    # work more than half the time: a flood on a recorded topic cannot take a core
                    # from the nodes when the recorder runs at real-time priority
                    time.sleep(max(BATCH_SECONDS, busy))
                else:
                    self._wait(0.05)
            took, t_pass = 0, time.monotonic()
            try:
                for conn, topic, taker, keep in self._takers:
                    take = taker.take
                    while True:
                        m = take()
                        if m is None:
                            break
                        if keep is not None and not keep(topic, m[0]):
                            continue             # another robot's (a topic the robots share)
                        took += 1
                        counts[topic] += 1
                        # as rosbag2: log time = receipt (DDS reception timestamp, system clock:
                        # not the batching's 1 ms of jitter), publish time = the send time
                        st.publish_time = taker.source_timestamp_ns or None
                        w(conn, taker.received_timestamp_ns or time.time_ns(), m[0])
                        now = time.monotonic()
                        if now - t_chunk > CHUNK_SECONDS:
                            t_chunk = now
                            if st.chunk.bio.tell():
                                st.close_chunk()
                            st.bio.flush()
                            self._commit_state()
            except OSError as e:               # e.g. disk full: keep what is complete, say so
                self.error = e
                self._salvage()
                break
            busy = time.monotonic() - t_pass
        try:
            self.writer.close()
        except BaseException as e:
            self.error = self.error or e
        else:
            self.written = {c.topic: self.writer.counts[c.id] for c in self.writer.connections}
        try:
            self._reserve.unlink()
        except OSError:
            pass
        self._done.set()

    def _commit_state(self) -> None:
        """Remember the bag as it is after a complete chunk (file offset, counts, indexes)."""
        st, wr = self.writer.storage, self.writer
        self._good = (st.bio.tell(), dict(wr.counts), dict(st.channel_stats), len(st.chunks),
                      wr.min_timestamp, wr.max_timestamp)

    def _salvage(self) -> None:
        """After a failed write: drop the open chunk, cut the file back to the last complete one
        and free the reserve, so that close() can write a summary that matches the contents."""
        st, wr = self.writer.storage, self.writer
        offset, counts, stats, nchunks, t_min, t_max = self._good
        self.lost_to_error = sum(wr.counts.values()) - sum(counts.values())
        try:
            self._reserve.unlink()
        except OSError:
            pass
        path = st.bio.name
        try:
            st.bio.close()                     # its buffered tail cannot be written: discard it
        except OSError:
            pass
        st.bio = open(path, "r+b")
        st.bio.truncate(offset)
        st.bio.seek(offset)
        from collections import defaultdict
        st.chunk = type(st.chunk)(2 ** 63 - 1, 0, type(st.chunk.bio)(), defaultdict(list))
        del st.chunks[nchunks:]
        st.channel_stats.clear()
        st.channel_stats.update(stats)
        wr.counts.clear()
        wr.counts.update(counts)
        wr.min_timestamp, wr.max_timestamp = t_min, t_max

    def close(self, timeout: float = 30.0):
        self.q.put(None)                      # the writer takes what is queued, then closes the bag
        self._done.wait(timeout)
        for s in self.subs:
            self.node.destroy_subscription(s)
        return self.counts


def recover(broken: Path, out: Path) -> dict:
    """Rebuild a complete bag from a recorder killed with SIGKILL: read the MCAP records in
    order up to the torn end, write every complete message into a new bag."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from rosbags.rosbag2.metadata import parse_qos
    from rosbags.typesys import Stores, get_typestore
    files = sorted(broken.glob("*.mcap")) if broken.is_dir() else [broken]
    if not files:
        raise FileNotFoundError(f"no .mcap file in {broken}")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    torn = ""
    with _writer(out, "mcap") as writer:
        conns, channels, schemas = {}, {}, {}
        for f in files:
            with open(f, "rb") as fh:
                try:
                    for rec in StreamReader(fh, skip_magic=False).records:
                        if isinstance(rec, Schema):
                            schemas[rec.id] = rec
                        elif isinstance(rec, Channel):
                            channels[rec.id] = rec
                        elif isinstance(rec, Message):
                            ch = channels[rec.channel_id]
                            if ch.topic not in conns:
                                qos = ch.metadata.get("offered_qos_profiles", "")
                                if schemas[ch.schema_id].name not in typestore.fielddefs:   # from the bag itself
                                    from rosbags.typesys import get_types_from_msg
                                    typestore.register(get_types_from_msg(
                                        schemas[ch.schema_id].data.decode().split("\n=====")[0],
                                        schemas[ch.schema_id].name))
                                conns[ch.topic] = writer.add_connection(
                                    ch.topic, schemas[ch.schema_id].name, typestore=typestore,
                                    offered_qos_profiles=parse_qos(qos) if qos else [])
                            writer.storage.publish_time = rec.publish_time
                            writer.write(conns[ch.topic], rec.log_time, rec.data)
                            counts[ch.topic] = counts.get(ch.topic, 0) + 1
                except Exception as e:       # the torn tail: everything before it is kept
                    torn = f"{type(e).__name__}: {e}"
    return {"counts": counts, "torn_tail": torn}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    argv = argv[: argv.index("--ros-args")] if ros_args else argv
    ap = argparse.ArgumentParser(prog="bag_recorder", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", help="bag directory to create (must not exist)")
    ap.add_argument("--topics", nargs="*", help="topics to record (default: the package's topics, in this "
                    "node's namespace: --ros-args -r __ns:=/robot1 records robot1's)")
    ap.add_argument("--frame-prefix", default=None, help="the robot's TF frame prefix, if not its namespace's "
                    "(the controller's frame_prefix): which /tf messages are this robot's")
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0 = until SIGINT)")
    ap.add_argument("--stats", help="write the per-topic counts as JSON here at the end")
    ap.add_argument("--recover", metavar="BROKEN", help="rebuild a bag left by a killed recorder")
    ap.add_argument("--priority", type=int, default=0,
                    help="SCHED_FIFO priority of the thread that takes and writes messages and of its DDS "
                         "receive threads (+1), e.g. 30 below the loops' 40 and 50 when they run at "
                         "real-time priority; it works at most half the time; default 0 = normal scheduling")
    args = ap.parse_args(argv)
    import math
    if not 0 <= args.priority <= 99:
        ap.error(f"--priority {args.priority}: must be in [0, 99]")
    if not (math.isfinite(args.duration) and 0 <= args.duration <= 1e6):
        ap.error(f"--duration {args.duration:g}: must be finite and in [0, 1e6] s")
    if args.recover:
        src = Path(args.recover)
        dst = Path(args.output) if args.output else src.with_name(src.name + "_recovered")
        try:
            r = recover(src, dst)
        except (OSError, ValueError, KeyError) as e:
            print(f"bag_recorder --recover: {e}", file=sys.stderr)
            return 2
        print(f"[record] recovered {sum(r['counts'].values())} messages into {dst}"
              + (f" (stopped at the torn tail: {r['torn_tail']})" if r["torn_tail"] else ""))
        for k, v in sorted(r["counts"].items()):
            print(f"  {k}: {v}")
        return 0
    if not args.output:
        ap.error("-o/--output is required")
    out = Path(args.output)
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=["bag_recorder", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bag_recorder")
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    # every topic the package defines (the ones whose message packages import here), resolved in
    # this node's namespace
    wanted = args.topics or [t for t, ty in DEFAULT_TOPICS.items() if _importable(ty)]
    topics = {node.resolve_topic_name(t): DEFAULT_TOPICS.get(t) or DEFAULT_TOPICS.get(t.lstrip("/")) for t in wanted}
    from ..ros.plumbing.names import namespace_prefix
    shared = SharedTopicFilter(namespace_prefix(node), args.frame_prefix)
    try:
        unknown = [t for t, ty in topics.items() if ty is None]
        if unknown:                       # discover the types of topics we do not know
            t0 = time.monotonic()
            while unknown and time.monotonic() - t0 < 5.0:
                found = dict((n, ts[0]) for n, ts in node.get_topic_names_and_types())
                for t in list(unknown):
                    if t in found:
                        topics[t] = found[t]
                        unknown.remove(t)
                time.sleep(0.1)
            if unknown:
                print(f"[record] cannot find the type of {unknown} (no publisher yet); not recorded", file=sys.stderr)
                for t in unknown:
                    topics.pop(t)
        try:
            rec = Recorder(node, out, topics, args.storage, shared)
            rec.start()
        except (OSError, FileExistsError, FileNotFoundError) as e:
            print(f"[record] cannot record to {out}: {e}", file=sys.stderr)
            return 2
        except RuntimeError as e:
            print(f"[record] failed while starting: {e}", file=sys.stderr)
            return 1
        if args.priority:
            # the recorder must keep up with 5 kHz topics next to two real-time loops: its receive,
            # take and write threads run at real-time priority below theirs
            from ..control.rt_loop import raise_receive_threads
            _, notes = raise_receive_threads(min(99, args.priority + 1))
            try:
                os.sched_setscheduler(rec.writer_thread_id, os.SCHED_FIFO, os.sched_param(args.priority))
            except OSError as e:
                notes = [f"SCHED_FIFO priority {args.priority} not permitted ({e.strerror})"]
            for n in notes[:1]:
                print(f"[record] {n}: recording at normal priority", file=sys.stderr)
        print(f"[record] recording {len(topics)} topics into {out} ({args.storage}); Ctrl-C to stop", flush=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        last_print = time.monotonic()
        heard: set = set()
        while not stop.is_set() and time.monotonic() < t_end and rec.error is None:
            stop.wait(min(0.2, max(0.0, t_end - time.monotonic())))    # the writer thread does the work
            for t in [t for t, n in rec.counts.items() if n and t not in heard]:
                heard.add(t)       # a topic's first message is in: its publishers and this reader have matched
                print(f"[record] receiving {t}", flush=True)
            if time.monotonic() - last_print > 5.0:
                last_print = time.monotonic()
                print(f"[record] {sum(rec.counts.values())} messages so far", flush=True)
        received = dict(rec.close())
        counts = rec.written or received
        if rec.error:
            print(f"[record] ERROR while writing {out}: {rec.error}; the bag keeps every complete chunk "
                  f"({rec.lost_to_error} messages of the open chunk lost"
                  + ("" if rec.written else "; no summary written: use --recover") + ")", file=sys.stderr)
        total = sum(counts.values())
        print(f"[record] closed {out}: {total} messages in the bag ({sum(received.values())} received)")
        for k, v in counts.items():
            print(f"  {k}: {v}")
        if args.stats:
            Path(args.stats).write_text(json.dumps(counts, indent=2))
        return 1 if rec.error else 0
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
