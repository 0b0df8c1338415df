"""Deployed as ROS users deploy it: in a namespace with the shipped parameter files and the
node-prefixed -p form, and on a ROS install without control_msgs / tf2_msgs."""
import sys

from delta_control.tools.launch import Proc, config, node_cmd


def _bringup_in(ns, *extra):
    cmd = [sys.executable, "-m", "delta_control.ros.bringup", "--ros-args", "-r", f"__ns:={ns}"]
    for f in ("delta.yaml", "servo.yaml", "controller.yaml"):
        cmd += ["--params-file", str(config(f))]
    return cmd + list(extra)


def _get(rig, node, *names):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    r = rig.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=list(names)))
    return [parameter_value_to_python(v) for v in r.values]


def test_in_a_namespace_the_shipped_files_and_the_node_prefixed_overrides_apply(rig, tmp_path):
    """bringup -r __ns:=/robot1: the files' /**/controller and /**/mujoco_servo sections apply
    (a changed gain shows), -p controller:... and -p mujoco_servo:... apply (lockstep, autostart:
    the robot comes up holding), and no file is reported as not applying."""
    import yaml
    doc = yaml.safe_load(config("controller.yaml").read_text())
    doc["/**/controller"]["ros__parameters"]["gains"]["joint_1"]["p"] = 2500.0
    mine = tmp_path / "controller.yaml"
    mine.write_text(yaml.safe_dump(doc))
    cmd = _bringup_in("/robot1", "-p", "mujoco_servo:mode:=lockstep", "-p", "mujoco_servo:autostart:=true",
                      "-p", "controller:loop_mode:=lockstep", "-p", "controller:autostart:=true")
    cmd[cmd.index(str(config("controller.yaml")))] = str(mine)
    from std_msgs.msg import String
    from rclpy.qos import DurabilityPolicy, QoSProfile
    status = []
    rig.node.create_subscription(String, "/robot1/controller/status", lambda m: status.append(m.data),
                                 QoSProfile(depth=50, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    p = Proc("bringup_ns", cmd, rig.env, rig.logs)
    rig.procs.append(p)
    rig.wait(lambda: any(s.startswith("HOLD") for s in status), 60, "robot1's controller in HOLD")
    assert _get(rig, "/robot1/controller", "gains.joint_1.p", "gains.joint_2.p", "loop_mode", "autostart",
                "frame_prefix") == [2500.0, 3000.0, "lockstep", True, "auto"]
    assert _get(rig, "/robot1/mujoco_servo", "mode", "command_owner") == ["lockstep", "controller"]
    log = p.log()
    assert "has no section for" not in log and "commands taken from /robot1/controller only" in log, log[-3000:]


def test_without_control_msgs_and_tf2_msgs_the_controller_runs_and_says_so_once(rig):
    """A ROS install without control_msgs (the desktop variant) or tf2_msgs: configure and
    activate succeed; one warning names what is off and what to install."""
    from std_msgs.msg import String
    from rclpy.qos import DurabilityPolicy, QoSProfile
    rig.start("servo", "servo.node", ["servo.yaml"], mode="lockstep", autostart=True)
    cmd = node_cmd("controller.node", [config("controller.yaml")], {"loop_mode": "lockstep", "autostart": True})
    blocked = ("import sys, runpy; sys.modules.update(control_msgs=None, tf2_msgs=None); "
               "sys.argv = ['controller'] + sys.argv[1:]; "
               "runpy.run_module('delta_control.ros.controller.node', run_name='__main__')")
    p = Proc("controller_bare", [sys.executable, "-c", blocked, *cmd[3:]], rig.env, rig.logs)
    rig.procs.append(p)
    rig.wait_status("HOLD", 60)
    topics = {t for t, _ in rig.node.get_topic_names_and_types()}
    assert "/controller/controller_state" not in topics and "/robot_description" in topics
    log = p.log()
    warn = [line for line in log.splitlines() if "running without" in line]
    assert len(warn) == 1, log[-3000:]
    assert "control_msgs" in warn[0] and "ros-jazzy-control-msgs" in warn[0] and "tf2_msgs" in warn[0], warn
    assert "Traceback" not in log


def test_on_rcl_rmw_of_other_struct_layouts_the_nodes_fall_back_to_rclpys_calls_and_say_so_once(rig):
    """ffi's struct layouts are rcl 9.2 / rmw 7.3's: on another version nothing is laid over
    memory; the nodes run on rclpy's own calls (the servo and the controller in two processes,
    lockstep: feedback, commands, drive services, enable), with one warning each."""
    layouts = "import delta_control.ros.plumbing.ffi as f; f.LAYOUTS['rmw'] = '99.0'; "
    procs = []
    for name, module, files, over in (("servo", "servo.node", ["servo.yaml"], {"mode": "lockstep", "autostart": True}),
                                      ("controller", "controller.node", ["controller.yaml"],
                                       {"loop_mode": "lockstep", "autostart": True})):
        cmd = node_cmd(module, [config(f) for f in files], over)
        run = (f"import sys, runpy; {layouts}sys.argv = ['{name}'] + sys.argv[1:]; "
               f"runpy.run_module('delta_control.ros.{module}', run_name='__main__')")
        p = Proc(f"{name}_fallback", [sys.executable, "-c", run, *cmd[3:]], rig.env, rig.logs)
        rig.procs.append(p)
        procs.append(p)
    rig.wait_status("HOLD", 60)
    from geometry_msgs.msg import PointStamped
    from delta_control.model.params import DeltaParams
    goal = rig.publisher(PointStamped, "/controller/goal")
    rig.wait(lambda: goal.get_subscription_count() > 0, 10, "the goal subscription")
    g = PointStamped()
    g.header.frame_id = "delta_base"
    g.point.x, g.point.y, g.point.z = DeltaParams.default().home[0] + 0.01, 0.0, DeltaParams.default().home[2]
    n0 = len(rig.status)
    goal.publish(g)
    rig.wait_status("HOLD: trajectory finished: goal reached", 60, n0)
    for p in procs:
        log = p.log()
        warn = [line for line in log.splitlines() if "fast paths off" in line]
        assert len(warn) == 1 and "rmw 7.3" in warn[0], log[-2000:]
        assert "Traceback" not in log
