"""Where each microsecond of a composed 5 kHz period goes (a measurement for ``make bench``, off
unless ``DELTA_STAGE_TIMES=<file.json>`` is set when the process starts).

The servo's period (``ComposedCycle.one_period``) and the calls it makes are timed per stage and
summed per period; at the end the p50 / p99 / mean of every stage, in microseconds per period,
go to the file.  Stages:

  controller update   ControllerLoop.cycle: the controller's queued operations and its tick
    supervision       - Supervisor.check (every commanding state)
    feedforward       - the model term (Feedforward.along / computed_torque)
  drives              the drive model: torque (watchdog, limits, current loop), encoder, command
  physics             the rest of sim.step: MuJoCo's substeps (mj_step) and their Python
    mj_step           - the call into MuJoCo itself (the period's substeps)
  recording           the period's sample into its batch, the 1 kHz topics (ComposedCycle._record, observe)
    outbox hand-off   - Outbox.put (the hand-off of what the outbox thread publishes)
  steady period       a tick of a steady run (closed_loop/steady_kernel.steady_run, compiled, no Python in
                      it): the controller's tick, the drives, mj_step, the encoder, the row - by the run's clock
  period              the whole period, either kind (read -> update -> write -> step -> record)
    period on the CPU - the loop thread's CPU time in it (the rest: waiting for the GIL or a core)

Each stage's figures are over the periods it ran in (their number: `periods`).  The timing wraps
the instances' methods (no change to the code measured); it costs ~0.1 us a timed call, which
the `period` row includes.
"""
from __future__ import annotations

import json
import os
import threading
import time
from collections import deque

ENV = "DELTA_STAGE_TIMES"
STAGES = ("period", "period on the CPU", "steady period", "controller update", "supervision", "feedforward",
          "drives", "physics", "mj_step", "recording", "outbox hand-off")
_IN_STEP = "_drives in sim.step"            # (subtracted from sim.step's time: physics)


class StageTimes:
    def __init__(self, path: str, periods: int = 400_000):
        self.path = path
        self.acc = dict.fromkeys((*STAGES, _IN_STEP), 0)
        self.rows = {s: deque(maxlen=periods) for s in self.acc}
        self.loop_ident = None              # the loop's thread: only its calls are timed

    @classmethod
    def from_env(cls):
        path = os.environ.get(ENV, "")
        return cls(path) if path else None

    def wrap(self, obj, method: str, *stages: str) -> None:
        """Time obj.method into each of `stages` (an instance attribute shadows the class's method)."""
        fn, acc, now = getattr(obj, method), self.acc, time.perf_counter_ns

        def timed(*a, **k):
            if threading.get_ident() != self.loop_ident:     # (e.g. the outbox's thread making a run's topics)
                return fn(*a, **k)
            t0 = now()
            try:
                return fn(*a, **k)
            finally:
                dt = now() - t0
                for s in stages:
                    acc[s] += dt
        setattr(obj, method, timed)

    def instrument_servo(self, cycle, sim, outbox) -> None:
        """Wrap what one composed period calls on the servo's side (ComposedCycle, its sim)."""
        d = sim.drives
        self.wrap(d, "torque", "drives", _IN_STEP)
        self.wrap(d, "encoder", "drives", _IN_STEP)
        self.wrap(sim, "command", "drives")
        self.wrap(sim, "step", "physics")
        self.wrap(sim, "_mj_step", "mj_step")
        self.wrap(cycle, "_record", "recording")
        self.wrap(cycle, "observe", "recording")
        self.wrap(outbox, "put", "outbox hand-off")
        fn, acc, now, cpu = cycle.one_period, self.acc, time.perf_counter_ns, time.thread_time_ns

        def period(*a, **k):                       # the whole period, then its row
            self.loop_ident = threading.get_ident()
            t0, c0 = now(), cpu()
            r = fn(*a, **k)
            acc["period on the CPU"] += cpu() - c0
            acc["period"] += now() - t0
            self.end_period()
            return r
        cycle.one_period = period
        runs = cycle.runs
        fs = runs.run

        def steady(*a, **k):                       # a steady run: its ticks' periods, from the run's own tick times
            r = fs(*a, **k)
            L, T = runs.L, runs.T
            from ...closed_loop import steady_kernel as sk
            ticks = T[:int(L[sk.L_TICKS])].tolist()
            for start, _, end in ticks:            # (a tick of a run: its periods and nothing else)
                acc["period"] += end - start
                acc["steady period"] += end - start
                self.end_period()
            return r
        runs.run = steady


    def instrument_controller(self, loop) -> None:
        """Wrap the controller's update (ControllerLoop.cycle) and the parts of its tick."""
        self.wrap(loop, "cycle", "controller update")
        core = loop.core
        self.wrap(core.supervisor, "check", "supervision")
        ff = core.command.feedforward
        self.wrap(ff, "along", "feedforward")
        self.wrap(ff, "computed_torque", "feedforward")

    def end_period(self) -> None:
        acc, rows = self.acc, self.rows
        for s in acc:
            rows[s].append(acc[s])
            acc[s] = 0

    def summary(self) -> dict:
        import numpy as np
        out = {}
        for s in STAGES:
            a = np.asarray(self.rows[s], dtype=float) / 1e3
            if s == "physics":                      # sim.step minus the drive model inside it
                a = a - np.asarray(self.rows[_IN_STEP], dtype=float) / 1e3
            a = a[a > 0]                            # the periods it ran in
            out[s] = {"p50_us": float(np.median(a)) if len(a) else None,
                      "p99_us": float(np.percentile(a, 99)) if len(a) else None,
                      "mean_us": float(a.mean()) if len(a) else None, "periods": int(len(a))}
        return out

    def write(self) -> None:
        with open(self.path, "w") as f:
            json.dump(self.summary(), f, indent=1)
