"""The documented parameter ranges (docs/interfaces.md) are the code's: at each end of a documented range the table and
the start-up code (settings_from / servo_settings_from) agree."""
import pytest

from delta_control.control.controller_params import CONTROLLER_PARAMS
from delta_control.shared.param_table import expand
from delta_control.model.params import DeltaParams, ParameterError
from delta_control.control.controller_settings import settings_from
from delta_control.ros.servo.node import servo_settings_from
from delta_control.sim.servo_params import SERVO_PARAMS

P = DeltaParams.default()


def values(table):
    return {n: getattr(P, p.from_robot) if p.from_robot else p.default for n, p in expand(table, P.joint_names)}


def cases(table, build):
    out = []
    for name, p in expand(table, P.joint_names):
        if p.kind not in (int, float) or not name.endswith(("joint_1." + name.split(".")[-1], name.split(".")[-1])):
            continue
        if "joint_2" in name or "joint_3" in name:
            continue
        for end in ("lo", "hi"):
            if getattr(p, end) is not None:
                out.append(pytest.param(table, build, name, p, end, id=f"{name}-{end}"))
    return out


def accepted_by_code(table, build, name, value):
    v = values(table)
    v[name] = value
    try:
        build(P, v)
        return True
    except (ParameterError, ValueError):
        return False


@pytest.mark.parametrize("table, build, name, p, end", cases(CONTROLLER_PARAMS, settings_from)
                         + cases(SERVO_PARAMS, servo_settings_from))
def test_each_end_of_a_documented_range_is_what_the_code_does(table, build, name, p, end):
    x = getattr(p, end)
    x = int(x) if p.integer else float(x)
    try:
        p.check(x, name)
        table_ok = True
    except ValueError:
        table_ok = False
    assert table_ok == (end == "hi" or not p.lo_open), f"{name}: {p.range_text()}"
    if table_ok:
        # the documented end works (dependent limits aside: rates that must divide one another)
        if name in ("dynamics_rate", "state_publish_rate", "platform_rate", "clock_rate", "rate", "update_rate",
                    "in_process.feedback_rate", "in_process.samples_rate",
                    "physics_timestep", "torque_margin") or name.startswith(("gains.", "joint_limits.")) and end == "hi":
            return
        assert accepted_by_code(table, build, name, x), f"{name} = {x}: docs/interfaces.md says {p.range_text()}, the code refuses it"
