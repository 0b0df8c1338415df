"""JTC's tolerance rules (control_msgs JointTolerance.msg and jazzy's get_segment_tolerances for
a goal), written out case by case: > 0 the goal's value, 0 the default, -1 erased (not checked),
any other negative value or an unknown joint: logged, and every default kept."""
import math

from delta_control.control.controller_config import ControllerConfig
from delta_control.control.tolerances import SegmentTolerances, StateTolerances, default_tolerances, goal_tolerances

NAMES = ["joint_1", "joint_2", "joint_3"]
D = SegmentTolerances(StateTolerances((0.02, 0.03, 0.04)),
                      StateTolerances((0.001, 0.002, 0.003), (0.01, 0.01, 0.01)), 0.5)


def test_the_parameters_give_jtcs_defaults():
    cfg = ControllerConfig(joint_trajectory_tolerance=(0.1, 0.2, 0.3), joint_goal_tolerance=(0.01, 0.02, 0.03),
                           stopped_velocity_tolerance=0.05, goal_time=0.7)
    d = default_tolerances(cfg)
    assert d.path == StateTolerances((0.1, 0.2, 0.3), (0.0,) * 3, (0.0,) * 3)       # velocity, acceleration: not checked
    assert d.goal == StateTolerances((0.01, 0.02, 0.03), (0.05,) * 3, (0.0,) * 3)   # at rest: stopped_velocity_tolerance
    assert d.goal_time == 0.7


def test_positive_replaces_zero_keeps_minus_one_erases():
    t, why = goal_tolerances(D, NAMES, [("joint_2", 0.5, 1e-6, 0.0), ("joint_3", -1.0, -1.0, 7.0)],
                             [("joint_1", 0.0, 0.2, -1.0)], 0.0)
    assert why == ""
    assert t.path.position == (0.02, 0.5, 0.0) and t.path.velocity == (0.0, 1e-6, 0.0)
    assert t.path.acceleration == (0.0, 0.0, 7.0)
    assert t.goal.position == (0.001, 0.002, 0.003) and t.goal.velocity == (0.2, 0.01, 0.01)
    assert t.goal.acceleration == (0.0, 0.0, 0.0)
    assert t.goal_time == 0.5                                        # 0: the parameter


def test_goal_time_minus_one_means_no_limit():
    t, why = goal_tolerances(D, NAMES, [], [], -1.0)
    assert why == "" and t.goal_time == 0.0                          # 0 in the check: no limit
    t, why = goal_tolerances(D, NAMES, [], [], 2.5)
    assert t.goal_time == 2.5


def test_an_unknown_joint_or_an_invalid_value_keeps_every_default_and_says_why():
    for path, goal, gt, words in (([("elbow", 0.1, 0.0, 0.0)], [], 0.0, "'elbow' in goal.path_tolerance"),
                                  ([("joint_1", 0.1, 0.0, 0.0)], [("wrist", 0.1, 0.0, 0.0)], 0.0,
                                   "'wrist' in goal.goal_tolerance"),
                                  ([("joint_1", 0.1, -2.0, 0.0)], [], 0.0, "invalid velocity tolerance"),
                                  ([], [("joint_2", math.nan, 0.0, 0.0)], 0.0, "invalid position tolerance"),
                                  ([("joint_1", 0.1, 0.0, 0.0)], [], -3.0, "illegal goal_time_tolerance")):
        t, why = goal_tolerances(D, NAMES, path, goal, gt)
        assert t is D and words in why and "default tolerances" in why, why


def test_the_goal_time_is_cut_to_end_inside_the_clients_execution_window():
    from delta_control.control.tolerances import within_window
    # a 0.2 s goal received at 0, starting 50 ms later: MoveIt cancels at 1.1 x 0.2 + 0.5 = 0.72 s;
    # its result may come 75 ms after the goal-time window: that window ends by 0.645 s, 0.395 s after the end
    assert math.isclose(within_window(0.5, 0.0, 0.2, 0.25, 1.1, 0.5, 0.075), 0.395)
    assert math.isclose(within_window(0.0, 0.0, 0.2, 0.25, 1.1, 0.5, 0.075), 0.395)    # no limit: the window's
    assert within_window(0.5, 0.0, 10.0, 10.05, 1.1, 0.5, 0.075) == 0.5                # a long goal: room enough
    assert within_window(0.5, 0.0, 0.2, 0.25, 0.0, 0.5, 0.075) == 0.5                  # no window
    assert within_window(0.5, 0.0, 0.2, 5.0, 1.1, 0.5, 0.075) == 1e-6                  # no room: one check
