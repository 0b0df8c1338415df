"""sim/gil_step.py: MuJoCo's mj_step through libmujoco with the GIL kept (DELTA_MJ_STEP=gil_held)
equals the binding's step bit for bit along a driven trajectory, keeps the GIL while it runs, and
falls back to the binding with the reason when the library does not match; without the
variable the binding runs."""
import sys
import threading
import time

import mujoco
import numpy as np

from delta_control.sim import gil_step
from delta_control.sim.servo_sim import DeltaSim
from delta_control.model.robot import DeltaRobot

P = DeltaRobot().params


def _driven(sim, n=2000):
    """The arms under a varying torque, enabled (the brakes off): the state after n periods."""
    sim.enable()
    for k in range(n):
        sim.command((3.0 * np.sin(k * 1e-3), -2.0, 1.5 * np.cos(k * 2e-3)))
        sim.step()
    return np.array(sim.data.qpos), np.array(sim.data.qvel), sim.t


def test_the_gil_held_step_equals_the_bindings_bit_for_bit(monkeypatch):
    monkeypatch.delenv(gil_step.ENV, raising=False)
    bound = DeltaSim(P)
    assert bound._mj_step is mujoco.mj_step and bound.step_note == ""        # the default
    monkeypatch.setenv(gil_step.ENV, "gil_held")
    held = DeltaSim(P)
    assert held.step_note == "" and held._mj_step is not mujoco.mj_step
    a, b = _driven(held), _driven(bound)
    assert a[2] == b[2] and np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert np.abs(a[1]).max() > 0.1                       # it moved


def test_no_other_python_thread_runs_while_it_steps(monkeypatch):
    """A counting thread advances only while it holds the GIL.  Through the binding it gets the GIL
    at every mj_step (which releases it), and the stepping thread waits a switch interval to get it
    back; through the GIL-held call the counter never runs, however many substeps."""
    monkeypatch.setenv(gil_step.ENV, "gil_held")
    sim = DeltaSim(P)
    m, d = sim.model, sim.data
    count, stop = [0], [False]

    def counter():
        while not stop[0]:
            count[0] += 1
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.2)                            # s: how long a waiting thread waits before it asks
    th = threading.Thread(target=counter, daemon=True)
    th.start()
    try:
        time.sleep(0.05)
        c0 = count[0]
        for _ in range(3):
            mujoco.mj_step(m, d, 200)                     # the GIL released for ~2-4 ms each
        bound = count[0] - c0
        time.sleep(0.001)
        c0 = count[0]
        sim._mj_step(m, d, 200)                           # ~2-4 ms of C code, far shorter than the interval
        held = count[0] - c0
    finally:
        stop[0] = True
        th.join()
        sys.setswitchinterval(old)
    assert bound > 0 and held == 0, (bound, held)


def test_a_library_that_does_not_match_falls_back_to_the_binding_with_the_reason(monkeypatch):
    class Other:
        def __init__(self, real):
            self.mj_step = real.mj_step

        @staticmethod
        def mj_version():
            return 1
    monkeypatch.setenv(gil_step.ENV, "gil_held")
    real = gil_step._library
    monkeypatch.setattr(gil_step, "_library", lambda: Other(real()))
    sim = DeltaSim(P)
    assert sim._mj_step is mujoco.mj_step and "version 1" in sim.step_note, sim.step_note
    monkeypatch.setattr(gil_step, "_same_result", lambda *a: False)
    monkeypatch.setattr(gil_step, "_library", real)
    sim = DeltaSim(P)
    assert sim._mj_step is mujoco.mj_step and "differs from the binding" in sim.step_note, sim.step_note


def test_an_unknown_choice_runs_the_binding_and_says_so(monkeypatch):
    monkeypatch.setenv(gil_step.ENV, "fast")
    sim = DeltaSim(P)
    assert sim._mj_step is mujoco.mj_step and "'fast' is neither" in sim.step_note, sim.step_note
