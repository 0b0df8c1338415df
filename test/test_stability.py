"""The gain bound (control/stability.py) against the simulated arm, and the ranges that use it."""
from dataclasses import replace

import numpy as np
import pytest

from delta_control.control.controller_config import ControllerConfig
from delta_control.control.core import ControllerCore
from delta_control.control.pid import PidGains
from delta_control.control.stability import (DRIVE_CURRENT_LAG, DRIVE_VELOCITY_FILTER, inertias_of, largest_stable,
                                             spectral_radius, unstable_gain)
from delta_control.control.supervision import SupervisionLimits
from delta_control.model.params import ParameterError
from delta_control.model.robot import DeltaRobot
from delta_control.closed_loop.lockstep import LockstepRunner, drive_report
from delta_control.sim.servo_params import DEFAULTS as SERVO
from delta_control.sim.servo_sim import DeltaSim, DriveConfig

ROBOT = DeltaRobot()
P = ROBOT.params
SHIPPED = PidGains(3000.0, 60000.0, 20.0, 20.0, 60.0, 0.0)
DT = 2e-4


def test_the_model_uses_the_drives_data():
    assert DRIVE_CURRENT_LAG == SERVO["drive.current_lag"] and DRIVE_VELOCITY_FILTER == SERVO["drive.velocity_filter"]


def hold_with_realtime_delay(gains, ticks=1500):
    """HOLD at home in lockstep, each command applied one period after the feedback it answers
    (as the realtime servo latches it); clamps off so that the loop is linear.  Joint deviation."""
    g = replace(gains, u_clamp=1e9, i_clamp=1e9)
    sim = DeltaSim(P, "full", DriveConfig(torque_limit=1e6, command_timeout=1.0))
    core = ControllerCore(ROBOT, ControllerConfig(gains=(g,) * 3, torque_limit=1e6,
                                                  supervision=SupervisionLimits((0.0,) * 3, 0.0, 0.0, 0.0)))
    run = LockstepRunner(sim, core)
    assert run.enable()[0]
    run.run(5)
    pending, qs = None, []
    for k in range(ticks):
        if k == 20:
            sim.data.qvel[sim.mj.arm_v] += [0.05, -0.05, 0.02]       # a nudge
        fb = sim.feedback()
        core.set_drives(drive_report(sim))
        tau = core.tick(sim.t, fb.position, fb.velocity, fb.t)
        if pending is not None:
            sim.command(pending)
        pending = tau
        sim.step()
        qs.append(fb.position)
    q = np.array(qs)
    return np.abs(q[-300:] - q[15]).max()


@pytest.mark.parametrize("key", ["d", "p"])
def test_the_derived_bound_is_where_the_simulated_arm_goes_unstable(key):
    """The largest stable gain from the linear model holds the MuJoCo arm still; 1.5x it does not."""
    bound = largest_stable(SHIPPED, key, inertias_of(P), DT)
    assert hold_with_realtime_delay(replace(SHIPPED, **{key: bound})) < 1e-4          # rad: settled
    assert hold_with_realtime_delay(replace(SHIPPED, **{key: 1.5 * bound})) > 0.01     # rad: oscillating


def test_the_shipped_gains_are_inside_the_bound_with_room():
    J = inertias_of(P)
    assert not unstable_gain(SHIPPED, J, DT)
    assert max(spectral_radius(SHIPPED, j, DT) for j in J) < 0.999
    assert largest_stable(SHIPPED, "d", J, DT) > 3 * SHIPPED.d
    assert largest_stable(SHIPPED, "p", J, DT) > 3 * SHIPPED.p


def _settings(**changes):
    from delta_control.control.controller_params import CONTROLLER_PARAMS
    from delta_control.shared.param_table import expand
    from delta_control.control.controller_settings import settings_from
    values = {}
    for name, p in expand(CONTROLLER_PARAMS, P.joint_names):
        values[name] = getattr(P, p.from_robot) if p.from_robot else p.default
    values.update(changes)
    return settings_from(P, values)


@pytest.mark.parametrize("key, value, why", [
    ("gains.joint_2.d", 1.79e308, "unstable"),
    ("gains.joint_1.p", 1e5, "unstable"),
    ("gains.joint_3.i", 5e6, "unstable"),
    ("gains.joint_1.u_clamp", 100.0, "robot.drive_torque_limit"),
    ("gains.joint_1.i_clamp", 61.0, "robot.drive_torque_limit"),
])
def test_gains_the_loop_cannot_hold_or_clamps_beyond_the_drives_are_refused(key, value, why):
    _settings()                                    # the shipped values pass
    with pytest.raises(ParameterError, match=why) as e:
        _settings(**{key: value})
    assert key.split(".")[1] in str(e.value)


def test_a_payload_beyond_the_rated_payload_is_refused():
    with pytest.raises(ParameterError, match="max_payload"):
        P.with_payload(1e4)
    assert P.with_payload(P.max_payload).payload == P.max_payload
