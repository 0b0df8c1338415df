"""How fast the controller answers while a transition waits on the drives (two processes,
realtime, the shipped config): the servo frozen (SIGSTOP) under a configured controller, then
`activate`; GetParameters sent every 20 ms meanwhile.  The pass/fail version is
test_nodes.py::test_with_the_servo_frozen_activate_is_refused_with_the_reason_and_the_node_answers_meanwhile."""
import shutil
import signal
import tempfile
import time
from pathlib import Path

import numpy as np

from delta_control.tools.launch import config, ros_env, start_node

from .common import Client, table

DOMAIN = 166
ROUNDS = 3


def _round(c, servo):
    from lifecycle_msgs.srv import ChangeState
    from rcl_interfaces.srv import GetParameters
    params = c.node.create_client(GetParameters, "/controller/get_parameters")
    c.wait(params.service_is_ready, 10)
    servo.p.send_signal(signal.SIGSTOP)
    try:
        c.spin(0.7)                               # the feedback older than the controller's 0.5 s
        req = ChangeState.Request()
        req.transition.label = "activate"
        t0 = time.monotonic()
        activate = c.lifecycle.call_async(req)
        lat, late = [], 0
        while not activate.done() and time.monotonic() - t0 < 15:
            t1 = time.monotonic()
            fut = params.call_async(GetParameters.Request(names=["update_rate"]))
            c.wait(lambda: fut.done(), 5)
            if fut.done():
                lat.append(1e3 * (time.monotonic() - t1))
            else:
                late += 1
            c.spin(max(0.0, 0.02 - (time.monotonic() - t1)))
        t_act = time.monotonic() - t0
        ok = activate.done() and activate.result().success
    finally:
        servo.p.send_signal(signal.SIGCONT)
    c.node.destroy_client(params)
    return t_act, ok, lat, late


def run():
    tmp = Path(tempfile.mkdtemp(prefix="delta_resp_"))
    env = ros_env(DOMAIN)
    servo = start_node("servo", "servo.node", tmp, env, [config("servo.yaml")], {"autostart": True})
    ctrl = start_node("controller", "controller.node", tmp, env, [config("controller.yaml")], {})
    c = Client(DOMAIN)
    rows = []
    try:
        c.wait(c.lifecycle.service_is_ready, 30)
        c.transition("configure")
        c.spin(2.0)                               # the servo active, its feedback arriving
        for k in range(ROUNDS):
            t_act, ok, lat, late = _round(c, servo)
            a = np.array(lat) if lat else np.array([np.nan])
            rows.append((k + 1, f"{t_act:.2f} s", "refused" if not ok else "succeeded", len(lat),
                         f"{np.median(a):.1f}", f"{a.max():.1f}", late))
            c.spin(1.5)
    finally:
        c.close()
        for p in (ctrl, servo):
            p.stop(signal.SIGINT, timeout=15)
        shutil.rmtree(tmp, ignore_errors=True)
    table("Servo frozen, `activate` on the controller (drive_enable_timeout 3.0 s); GetParameters every 20 ms "
          "while it waits",
          ["round", "activate answered after", "activate", "GetParameters answered", "latency p50 ms",
           "latency max ms", "unanswered within 5 s"], rows)


if __name__ == "__main__":
    run()
