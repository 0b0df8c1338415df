"""``delta-control``: one command for the package's offline tools and the demo.

    delta-control validate [--out DIR]            Fig. 5: model vs MuJoCo full, PNG + table
    delta-control mjcf [--variant full|simplified] > delta.xml
    delta-control urdf [--params-file F] > delta_robot.urdf   the robot_description the controller publishes
    delta-control trajectory ...                  validate and publish a target trajectory
    delta-control record ...                      record a rosbag2 (MCAP) bag
    delta-control report BAG [--out DIR]          plots and summary of a recorded run
    delta-control demo [--mode realtime|lockstep] the simulated robot under control, end to end
    delta-control params controller|mujoco_servo  a node's parameter table (markdown)
    delta-control lifecycle NODE TRANSITION       configure / activate / ... a node (as ros2 lifecycle set)
    delta-control param set|get NODE NAME [VALUE] a node's parameter (as ros2 param set / get)
"""
from __future__ import annotations

import argparse
import sys


def _validate(args) -> int:
    from . import validate
    return validate.main(args.out, args.params_file)


def _mjcf(args) -> int:
    from ..sim.mjcf import SimSettings, build_mjcf
    from ..model.params import DeltaParams
    P = DeltaParams.from_yaml(args.params_file) if args.params_file else DeltaParams.default()
    sys.stdout.write(build_mjcf(P, args.variant, SimSettings(timestep=args.timestep)))
    return 0


def _urdf(args) -> int:
    from ..model.description import build_urdf
    from ..model.params import DeltaParams
    P = DeltaParams.from_yaml(args.params_file) if args.params_file else DeltaParams.default()
    sys.stdout.write(build_urdf(P, args.base_frame, args.platform_frame))
    return 0


def node_params(node: str):
    """The parameter table of a node."""
    from ..control.controller_params import CONTROLLER_PARAMS
    from ..sim.servo_params import SERVO_PARAMS
    return {"controller": CONTROLLER_PARAMS, "mujoco_servo": SERVO_PARAMS}[node]


def _params(args) -> int:
    from ..shared.param_table import markdown
    print(markdown(node_params(args.node)))
    return 0


def _forward(module: str, argv: list[str]) -> int:
    import importlib
    return importlib.import_module(f"delta_control.tools.{module}").main(argv)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    forwarded = {"trajectory": "trajectory_publisher", "record": "bag_recorder", "report": "report",
                 "lifecycle": "lifecycle", "param": "param",
                 "demo": "demo"}
    if argv and argv[0] in forwarded:
        return _forward(forwarded[argv[0]], argv[1:])
    ap = argparse.ArgumentParser(prog="delta-control", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    v = sub.add_parser("validate", help="reproduce the paper's Fig. 5 (model vs MuJoCo full)")
    v.add_argument("--out", default="out")
    v.add_argument("--params-file", default=None, help="robot parameter YAML (default: config/delta.yaml)")
    v.set_defaults(fn=_validate)
    m = sub.add_parser("mjcf", help="write the MuJoCo model to stdout")
    m.add_argument("--variant", choices=["full", "simplified"], default="full")
    m.add_argument("--timestep", type=float, default=2e-4)
    m.add_argument("--params-file", default=None)
    m.set_defaults(fn=_mjcf)
    u = sub.add_parser("urdf", help="write the robot's URDF (what the controller publishes on robot_description)")
    u.add_argument("--params-file", default=None, help="robot parameter YAML (default: config/delta.yaml)")
    u.add_argument("--base-frame", default="delta_base", help="the controller's base_frame")
    u.add_argument("--platform-frame", default="platform", help="the controller's platform_joint")
    u.set_defaults(fn=_urdf)
    pr = sub.add_parser("params", help="a node's parameter table as markdown (docs/interfaces.md's tables come from it)")
    pr.add_argument("node", choices=["controller", "mujoco_servo"])
    pr.set_defaults(fn=_params)
    for name in forwarded:
        sub.add_parser(name, help=f"see 'delta-control {name} --help'")
    args = ap.parse_args(argv)
    ts = getattr(args, "timestep", None)
    if ts is not None and not (0 < ts < 1):
        ap.error(f"--timestep {ts:g}: must be in (0, 1) s")
    from ..model.params import ParameterError
    try:
        return args.fn(args)
    except ParameterError as e:              # one line, no traceback
        print(f"delta-control {args.cmd}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
