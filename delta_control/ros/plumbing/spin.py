"""``spin_node``: how every node process of the package runs (signals, the executor, the exit)."""
from __future__ import annotations

import sys

from ...model.params import ParameterError
from .params import (NODE_NAMES, check_params_files, check_shadowed_overrides, check_unknown_parameters,
                     fail_startup, node_prefixed_overrides)
from .rclpy_tools import PROCESS_REMAPS, process_remaps

EXECUTOR_THREADS = 4      # a waiting transition holds one; parameters, services, the action, timers share the rest


def spin_node(name: str, make, argv=None) -> int:
    """Run a node with a real-time thread: our own SIGINT/SIGTERM handling stops the loop
    thread BEFORE the rclpy context goes away (rclpy's handler would pull it from under a
    publishing loop), a MultiThreadedExecutor spins the nodes (a transition that waits for the
    drives holds one of its threads, in the lifecycle callback group), and a dead loop thread
    ends the process.  A signal is obeyed in any state, start-up included: waits inside a
    transition end at once (ManagedNode.interrupt).  Every way out (signal, dead loop, error)
    first lets the node make its hardware safe (``prepare_exit``: the controller's controlled
    stop, then the drives off)."""
    import signal
    import threading

    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    args = list(sys.argv if argv is None else argv)
    own = args[1:args.index("--ros-args")] if "--ros-args" in args else args[1:]
    if "-h" in own or "--help" in own:
        mod = sys.modules.get(make.__module__)
        print(f"usage: ros2 run delta_control {name} [--ros-args "
              f"--params-file FILE ... -p {name}:KEY:=VALUE ...]\n\n{(mod.__doc__ or '').strip()}\n\n"
              f"Parameters: delta-control params {name}")
        return 0
    if own:
        return fail_startup(name, ParameterError(f"unknown arguments {own}: this node takes only --ros-args "
                                                 "(see --help)"))
    try:
        check_params_files(args)
        check_shadowed_overrides(NODE_NAMES.get(name, (name,)), args)
        overrides = node_prefixed_overrides(NODE_NAMES.get(name, (name,)), args)
        PROCESS_REMAPS[:] = process_remaps(args)
    except ParameterError as e:
        return fail_startup(name, e)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as e:                 # rcl's argument parser: one line, not a traceback
        return fail_startup(name, ParameterError(f"bad --ros-args: {str(e).splitlines()[0]}"))
    from .entry import STOP as stop, install_handlers
    prev = install_handlers()           # (already in since the entry point started: a signal then counts too)
    code = 0
    node = None
    try:
        if stop.is_set():
            sys.stderr.write(f"[{name}] stopped during start-up (nothing was running)\n")
            return 0
        try:
            node = make(overrides=overrides)
            for w in check_unknown_parameters(node.spun_nodes(), args):
                node.log.warn(w)
            from .ffi import fallback_notice
            if fallback_notice():
                node.log.warn(fallback_notice())
        except (ParameterError, ValueError) as e:
            if node is not None:
                for n in node.all_nodes():
                    n.destroy_node()
            return fail_startup(name, e)
        ex = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
        for n in node.spun_nodes():
            ex.add_node(n)
        node.start()
        try:
            while not stop.is_set():
                try:
                    ex.spin_once(timeout_sec=0.05)
                except Exception as e:     # a callback failed: said in one line, the node runs on
                    import traceback
                    where = traceback.extract_tb(e.__traceback__)[-1]
                    node.log.error(f"{name}: a callback failed: {type(e).__name__}: {e} "
                                   f"({where.filename}:{where.lineno}); running on")
                if not node.alive():
                    node.log.fatal(f"{name}: real-time loop died: {node.loop_error()!r}; exiting")
                    code = 1
                    break
                if node.exit_code is not None:
                    code = node.exit_code
                    break
        finally:
            node.interrupt()                   # a transition under way (autostart, activate) ends first
            node.prepare_exit()
            node.stop()
        node.shutdown_report()
        ex.shutdown(timeout_sec=0.5)
        for n in node.all_nodes():
            n.destroy_node()
        return code
    finally:
        for s, h in prev.items():
            signal.signal(s, h)
        if rclpy.ok():
            rclpy.shutdown()
