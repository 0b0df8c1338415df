"""Publishing off the real-time thread (the pattern of realtime_tools' RealtimePublisher).

The loop thread hands a message over with :meth:`Outbox.put` - a deque append, no middleware
call - and a thread of its own publishes what was handed over, every ``period`` seconds.
Serialized messages (bytes) go out through ``rcl_publish_serialized_message`` by ctypes, which
releases the GIL for the call (wire.RawPublish): rclpy's ``publish`` holds it for the ~25-30 us
the middleware takes per sample, and the loop would wait for it.  A
loop that publishes nothing itself keeps its period free of the ~25 us a publish costs here.
Nothing is lost silently: when the thread falls behind by ``capacity`` messages, the newest are
dropped and counted (``dropped``), as RealtimePublisher drops what it cannot take.
"""
from __future__ import annotations

import collections
import threading
import time


class Outbox:
    """(publisher, message, serialized bytes, or a function that builds the message) pairs, and
    jobs that make several, published in order by one thread."""

    def __init__(self, name: str, period: float = 0.001, capacity: int = 50000):
        self.name, self.period, self.capacity = name, period, capacity
        self.priority = 0               # SCHED_FIFO priority of its thread (0: normal)
        self._q: collections.deque = collections.deque()
        self.put_count = 0              # handed over by the loop
        self.published = 0              # published by the thread
        self.dropped = 0                # refused: the thread was `capacity` messages behind
        self.errors = 0
        self.published_by: dict = {}    # publisher -> messages published
        self._raw: dict = {}            # publisher -> wire.RawPublish (bytes leave without the GIL)
        self.last_error = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()   # flush from the thread and from a worker's teardown
        self.poll = None                # called on the thread before each flush (what it hands over goes out then)

    def put(self, publisher, msg) -> None:
        """Loop thread: hand a message over (never blocks).  publisher None: msg is a job, a
        function returning [(publisher, message or bytes)] to publish, called on this thread."""
        if len(self._q) >= self.capacity:
            self.dropped += 1
            return
        self._q.append((publisher, msg))
        self.put_count += 1

    @property
    def started(self) -> bool:
        return self._thread is not None

    def start(self, priority: int = 0) -> "Outbox":
        """priority > 0: the thread runs at SCHED_FIFO `priority` (below the loop's, above a
        recorder's), so that what the loop hands over leaves in time; refused: a note."""
        self.priority = priority
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def set_priority(self, priority: int) -> None:
        """SCHED_FIFO `priority` for the running thread (whoever started it first)."""
        self.priority = priority
        self._apply_priority(self._thread.native_id)

    def _apply_priority(self, tid: int) -> None:
        import os
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(self.priority))
        except OSError as e:
            self.last_error = f"SCHED_FIFO {self.priority} not permitted ({e.strerror}): normal priority"

    def _run(self) -> None:
        if self.priority > 0:
            self._apply_priority(0)
        sleep = time.sleep
        while not self._stop.is_set():
            sleep(self.period)
            if self.poll is not None:
                try:
                    self.poll()
                except Exception as e:
                    self._failed(e)
            self.flush()

    def flush(self) -> None:
        with self._lock:                # one publisher's RawPublish buffer is in use during a call
            self._flush()

    def _flush(self) -> None:
        q = self._q
        while q:
            pub, msg = q.popleft()
            if pub is None:                    # a job: the messages it makes here, in its order
                try:
                    made = msg()
                except Exception as e:
                    self._failed(e)
                    continue
                for p, m in made:
                    self._publish(p, m)
            else:
                self._publish(pub, msg)

    def _publish(self, pub, msg) -> None:
        try:
            if callable(msg):              # a message built here, off the loop thread
                msg = msg()
            if isinstance(msg, bytes):
                r = self._raw.get(pub)
                if r is None:
                    from .ffi import RawPublish
                    r = self._raw[pub] = RawPublish(pub)
                r.publish(msg)             # the GIL is free while the middleware works
            else:
                pub.publish(msg)
            self.published += 1
            self.published_by[pub] = self.published_by.get(pub, 0) + 1
        except Exception as e:       # a publisher destroyed at teardown: counted, not fatal
            self._failed(e)

    def _failed(self, e: Exception) -> None:
        self.errors += 1
        self.last_error = f"{type(e).__name__}: {e}"

    def stop(self, timeout: float = 1.0) -> None:
        """Publish what is left, then end the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.flush()

    @property
    def backlog(self) -> int:
        return len(self._q)
