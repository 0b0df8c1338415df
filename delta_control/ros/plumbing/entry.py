"""The nodes' console entry points (``ros2 run delta_control bringup | controller | mujoco_servo``).

The SIGINT / SIGTERM handlers go in before anything heavy is imported: a Ctrl-C at any moment of
the start-up (launch sends one to every process it started) ends the process cleanly with exit
code 0, never with a KeyboardInterrupt traceback.  spin_node takes over the same ``STOP`` event.
"""
from __future__ import annotations

import signal
import sys
import threading

STOP = threading.Event()          # a stop was asked for (the signal handlers set it)


def install_handlers() -> dict:
    """Our handlers for SIGINT and SIGTERM (they set STOP); returns the previous ones."""
    return {s: signal.signal(s, lambda *_: STOP.set()) for s in (signal.SIGINT, signal.SIGTERM)}


def _run(module: str) -> int:
    install_handlers()
    try:
        import importlib
        mod = importlib.import_module(f"delta_control.ros.{module}")
        if STOP.is_set():
            sys.stderr.write(f"[{module}] stopped during start-up (nothing was running)\n")
            return 0
        return mod.main()
    except KeyboardInterrupt:                 # (a handler replaced by a library meanwhile)
        return 0


def bringup() -> None:
    sys.exit(_run("bringup"))


def controller() -> None:
    sys.exit(_run("controller.node"))


def mujoco_servo() -> None:
    sys.exit(_run("servo.node"))
