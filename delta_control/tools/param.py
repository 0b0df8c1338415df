"""``delta-control param set|get NODE NAME [VALUE]``: a node's parameter, as ``ros2 param set`` /
``ros2 param get`` do (ros2cli is not on PyPI).

    delta-control param set /controller gains.joint_1.p 2500.0
    delta-control param get /controller gains.joint_1.p

VALUE is read as YAML (2500.0 a float, 5 an integer, true a bool, pid a string), as ros2 param
does.  Exit 0 when set (or got), 1 when the node refused it (its reason printed), 4 when the
node does not answer, 2 for bad arguments.
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="delta-control param", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("verb", choices=["set", "get"])
    ap.add_argument("node", help="fully qualified node name, e.g. /controller")
    ap.add_argument("name")
    ap.add_argument("value", nargs="?")
    ap.add_argument("--timeout", type=float, default=10.0)
    args = ap.parse_args(argv)
    if args.verb == "set" and args.value is None:
        ap.error("set needs a VALUE")
    if not args.timeout > 0:
        ap.error(f"--timeout {args.timeout:g}: must be > 0 s")
    import yaml
    value = None
    if args.verb == "set":
        try:
            value = yaml.safe_load(args.value)
        except yaml.YAMLError:
            value = args.value
    target = args.node if args.node.startswith("/") else f"/{args.node}"
    import rclpy
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter as P, parameter_value_to_python
    rclpy.init()
    node = rclpy.create_node("delta_control_param")
    try:
        if args.verb == "set":
            srv, req = SetParameters, SetParameters.Request(
                parameters=[Parameter(name=args.name, value=P(args.name, value=value).get_parameter_value())])
        else:
            srv, req = GetParameters, GetParameters.Request(names=[args.name])
        cli = node.create_client(srv, f"{target}/{args.verb}_parameters")
        if not cli.wait_for_service(timeout_sec=args.timeout):
            print(f"{target}: no parameter service (is the node running?)", file=sys.stderr)
            return 4
        fut = cli.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=args.timeout)
        if not fut.done():
            print(f"{target}: no answer within {args.timeout:g} s", file=sys.stderr)
            return 4
        if args.verb == "get":
            vals = fut.result().values
            if not vals or vals[0].type == 0:
                print(f"{target}: no parameter {args.name}", file=sys.stderr)
                return 1
            print(f"{args.name}: {parameter_value_to_python(vals[0])!r}")
            return 0
        r = fut.result().results[0]
        if r.successful:
            print(f"{target}: set {args.name} = {value!r}")
            return 0
        print(f"{target}: {args.name} refused: {r.reason}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
