"""Every command README.md documents is run here, so that a README command that breaks fails
`make test` (issue "What a ROS user expects", item 4).

* The block of ``## Using it with a full ROS 2 Jazzy install`` runs in order against lockstep
  nodes, its ``ros2`` lines translated to the package's own tools (ros2cli is not on PyPI);
  ``# terminal N`` lines (the nodes, the recorder) run in the background.
* Every other command - in code blocks or inline code - must be listed in COVERED with how it
  is exercised; a new one that is not fails :func:`test_every_readme_command_is_covered`.
"""
import re
import shlex
import signal
import subprocess
import time
import sys
from pathlib import Path

import pytest

from delta_control.tools.launch import ros_env

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
PY = sys.executable
SETUP = ("mkdir ", "pip install ", "colcon build", "source ")   # the workspace: test_colcon_build_installs_the_executables

# command (as README writes it, inline) -> how it is exercised
COVERED = {
    "make demo": "make-n", "make test": "make-n", "make venv": "make-n", "make bench": "make-n", "make soak": "make-n",
    "make validate": "make-n", "make demo MODE=lockstep": "make-n", "make demo LINK=topics": "make-n",
    "delta-control params controller": "run", "delta-control params mujoco_servo": "run",
    "delta-control validate": "run",
    "delta-control lifecycle /controller activate": "block",         # the translation of `ros2 lifecycle set`
    "delta-control param set /controller gains.joint_1.p 2500.0": "block",
    "delta-control record -o out/run1": "block",                      # the translation of `ros2 bag record`
    "delta-control report out/run1": "block",                         # run on the block's bag
    "ros2 lifecycle set /controller activate": "block",
    "trajectory_publisher --wait": "block",
    # names of a command or an option in prose, run where the test named runs them
    "bag_recorder --recover": "test_workflow.py::test_recorder_killed_with_sigkill_loses_at_most_one_second",
    "delta-control record": "block", "ros2 param set": "block", "ros2 lifecycle set": "block",
    "make -n": "this file",
    "ros2 run delta_control bringup": "block",
    "ros2 run delta_control controller": "test_nodes.py::test_lockstep_closed_loop_tracks_the_7ms_line",
    "ros2 run delta_control mujoco_servo": "test_nodes.py::test_lockstep_closed_loop_tracks_the_7ms_line",
    "delta-control demo": "test_workflow.py::test_demo_end_to_end_in_lockstep",
    "delta-control lifecycle": "block", "ros2 bag record": "block",
    "delta-control mjcf": "test_workflow.py::test_colcon_build_installs_the_executables",
    "delta-control params": "test_params.py::test_the_docs_show_the_table",
    "ros2 launch delta_control delta_control.launch.py":
        "test_launch.py::test_the_launch_file_brings_the_robot_up_tracks_the_line_and_ctrl_c_ends_it",
    "bag_recorder --ros-args -r __ns:=/robot1":
        "test_launch.py::test_two_robots_in_namespaces_share_a_domain_each_tracking_its_own_line_into_its_own_bag",
    "delta-control report": "block",                                  # run on the block's bag
    "delta-control urdf": "test_moveit_config.py::test_the_installed_urdf_is_what_the_controller_publishes_and_the_verb_prints",
}
TEMPLATE = re.compile(r"\.\.\.|\b(NODE|BAG|DIR|FILE)\b|[\[{]")         # syntax descriptions, not commands


def _blocks():
    return [m.group(1) for m in re.finditer(r"```bash\n(.*?)```", README, re.S)]


def _lines(block: str) -> list[str]:
    """Commands of a shell block: continuations joined, comments kept apart, `&&` split."""
    out = []
    for line in block.replace("\\\n", " ").splitlines():
        cmd, _, comment = line.partition("#")
        for part in cmd.split("&&"):
            if part.strip():
                out.append((" ".join(part.split()), comment.strip()))
    return out


def _inline():
    spans = re.findall(r"`([^`\n]+)`", README)
    return sorted({s for s in spans if re.match(r"(make|delta-control|ros2|bag_recorder|trajectory_publisher) \S", s)
                   and not TEMPLATE.search(s)})


def _deploy_block() -> str:
    sec = README[README.index("## Using it with a full ROS 2 Jazzy install"):]
    return _blocks()[[b in sec for b in _blocks()].index(True)]


def test_every_readme_command_is_covered():
    block_cmds = {c for b in _blocks() for c, _ in _lines(b)}
    missing = [s for s in _inline() if s not in COVERED and s not in block_cmds]
    assert not missing, f"README commands no test runs (add them to COVERED): {missing}"
    first = [c for c, _ in _lines(_blocks()[0])]
    assert first == ["make demo", "make test"], first                   # the newcomer's two commands
    stale = [c for c in COVERED if c not in _inline() and c not in block_cmds]
    assert not stale, f"COVERED lists commands README no longer has: {stale}"
    for how in COVERED.values():                                        # a test named must exist
        if "::" in how:
            file, name = how.split("::")
            assert f"def {name}(" in (REPO / "test" / file).read_text(), how


@pytest.mark.parametrize("cmd", sorted(c for c, how in COVERED.items() if how.startswith(("make-n", "run"))))
def test_a_readme_command_runs(cmd, tmp_path):
    how = COVERED[cmd]
    argv = shlex.split(cmd)
    if how == "make-n":
        # -B: what the target runs even where it is up to date (make venv in a built tree)
        r = subprocess.run(["make", "-n", "-B", *argv[1:]], cwd=REPO, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        mods = re.findall(r"-m (\S+)", r.stdout)
        assert mods, r.stdout                                   # it runs a Python module ...
        for m in mods:                                          # ... that exists, where make runs it
            found = subprocess.run([PY, "-c", f"import importlib.util, sys; sys.exit(importlib.util.find_spec({m!r}) "
                                    "is None)"], cwd=REPO, capture_output=True)
            assert found.returncode == 0, f"{cmd}: python -m {m} does not exist"
        return
    if argv[0] == "delta-control":
        argv = [PY, "-m", "delta_control.tools.cli", *argv[1:]]
        if argv[3:4] == ["validate"]:
            argv += ["--out", str(tmp_path)]
    elif argv[0] == "bag_recorder":
        argv = [PY, "-m", "delta_control.tools.bag_recorder", *argv[1:]]
    if how == "run-help":
        argv.append("--help")
    r = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    if how == "run-help":                                   # the options README shows exist
        assert all(o in r.stdout for o in shlex.split(cmd)[1:] if o.startswith("--")), r.stdout


def _count(bag: Path, topic: str) -> int:
    """Messages on `topic` in the bag (rosbags' reader: independent of the recorder)."""
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:
        return sum(c.msgcount for c in r.connections if c.topic == topic)


def _translate(cmd: str, bag: Path) -> list[str]:
    """A README `ros2 ...` line as the package's own tools run it here (nodes in lockstep)."""
    cfg = str(REPO / "config")
    argv = [a.replace("install/delta_control/share/delta_control/config", cfg) for a in shlex.split(cmd)]
    if argv[:3] == ["ros2", "run", "delta_control"]:
        exe, rest = argv[3], argv[4:]
        module = {"mujoco_servo": "delta_control.ros.servo.node", "controller": "delta_control.ros.controller.node",
                  "bringup": "delta_control.ros.bringup",
                  "trajectory_publisher": "delta_control.tools.trajectory_publisher"}[exe]
        lock = {"mujoco_servo": ["-p", "mujoco_servo:mode:=lockstep"],
                "controller": ["-p", "controller:loop_mode:=lockstep"],
                "bringup": ["-p", "mujoco_servo:mode:=lockstep", "-p", "controller:loop_mode:=lockstep"]}.get(exe, [])
        return [PY, "-m", module, *rest, *lock]
    if argv[:3] == ["ros2", "lifecycle", "set"]:
        return [PY, "-m", "delta_control.tools.cli", "lifecycle", *argv[3:]]
    if argv[:3] == ["ros2", "param", "set"]:
        return [PY, "-m", "delta_control.tools.cli", "param", "set", *argv[3:]]
    if argv[:3] == ["ros2", "bag", "record"]:
        rest = argv[3:]
        if "--qos-profile-overrides-path" in rest:       # the shipped file (what it holds: test_bag_times.py)
            i = rest.index("--qos-profile-overrides-path")
            assert Path(rest[i + 1]).is_file(), rest[i + 1]
            del rest[i:i + 2]
        topics = [a for a in rest if a.startswith("/")]
        return [PY, "-m", "delta_control.tools.cli", "record", "-o", str(bag), "--topics", *topics]
    raise AssertionError(f"no translation for README command {cmd!r}")


def _wait_for_line(path: Path, text: str, timeout: float, proc) -> None:
    t_end = time.monotonic() + timeout
    while text not in path.read_text():
        assert proc.poll() is None and time.monotonic() < t_end, \
            f"no {text!r} within {timeout} s (rc {proc.poll()}):\n{path.read_text()[-1500:]}"
        time.sleep(0.1)


def test_the_deploy_block_runs_in_order_against_lockstep_nodes(tmp_path):
    env = ros_env(170 + (subprocess.os.getpid() % 9))
    bag = tmp_path / "run1"
    background, ran = [], []
    try:
        for cmd, comment in _lines(_deploy_block()):
            if cmd.startswith(SETUP) or cmd.startswith("cp ") or cmd.startswith("cd "):
                continue
            argv = _translate(cmd, bag)
            if comment.startswith("terminal"):
                log = open(tmp_path / f"bg{len(background)}.log", "w")
                background.append((subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                                    cwd=tmp_path), log, cmd))
                if cmd.startswith("ros2 bag record"):       # as a user does: the next line once it records
                    _wait_for_line(Path(log.name), "[record] recording", 60, background[-1][0])
                continue
            r = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=180, cwd=tmp_path)
            logs = "".join(f"--- {c}\n{Path(lg.name).read_text()[-1500:]}" for _p, lg, c in background)
            assert r.returncode == 0, f"README: {cmd}\n-> {argv}\nrc {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}\n{logs}"
            assert "Traceback" not in r.stderr
            ran.append(cmd)
    finally:
        for p, log, _c in reversed(background):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
            log.close()
    assert background and all(p.returncode == 0 for p, _l, _c in background), [Path(lg.name).read_text()[-1500:]
                                                                     for _p, lg, _c in background]
    assert any("trajectory_publisher line" in c for c in ran) and any("deactivate" in c for c in ran)
    # the inline `delta-control report out/run1`, on what the block recorded
    before = set(tmp_path.iterdir())
    r = subprocess.run([PY, "-m", "delta_control.tools.cli", "report", str(bag)], capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert set(tmp_path.iterdir()) - before == {tmp_path / "run1_report"}      # beside the bag, nothing else
    summary = (tmp_path / "run1_report" / "summary.md").read_text()
    assert "| SUCCESSFUL |" in summary, summary[:800]                         # the line's result, from ~/state
    assert (tmp_path / "run1_report" / "joint_error.png").exists()
    assert _count(bag, "/controller/cartesian_trajectory") == 1                 # the trajectory sent is in the bag
    from rosbags.rosbag2 import Reader
    with Reader(bag) as rd:                                                     # latched topics replay latched
        qos = {c.topic: c.ext.offered_qos_profiles for c in rd.connections}
    for t in ("/controller/status", "/controller/state", "/delta/servo/drive_state"):
        assert qos[t] and all(q.durability.value == 1 for q in qos[t]), (t, qos[t])     # TRANSIENT_LOCAL
