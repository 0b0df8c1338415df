"""The intake's start lead on a loaded host: a preemption whose validation outlasts start_lead
is planned again from a fresh snapshot (the late-start rule would refuse it at the loop), with
the clock faked so the validation's length is chosen here."""
from types import SimpleNamespace

from delta_control.ros.controller.target_intake import TargetIntake


class _Log:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


def _intake(start_lead=0.05):
    intake = TargetIntake.__new__(TargetIntake)        # the validation logic only: no node
    latest = SimpleNamespace(now=10.0)
    intake.loop = SimpleNamespace(latest=latest, snap=SimpleNamespace(shell=SimpleNamespace(
        start_lead=start_lead, max_start_delay=5.0)))
    intake.log = _Log()
    return intake, latest


def _header(stamp=0.0):
    return SimpleNamespace(stamp=SimpleNamespace(sec=int(stamp), nanosec=int(round((stamp % 1) * 1e9))))


def _planner(latest, durations, after_tracking=True):
    """plan(start): the validation takes durations[k] s of controller time on its k-th call."""
    starts = []

    def plan(start):
        starts.append((latest.now, start))
        latest.now += durations[len(starts) - 1]
        return SimpleNamespace(t0=start, after_tracking=after_tracking, label="goal")
    return plan, starts


def test_a_preemption_validated_slower_than_its_lead_is_planned_again_with_a_longer_one():
    intake, latest = _intake(0.05)
    plan, starts = _planner(latest, [0.0512, 0.02])     # CI's case: 1.2 ms past a 50 ms lead
    ref = intake.admit_in_time(_header(), plan)
    assert len(starts) == 2
    (n0, s0), (n1, s1) = starts
    assert abs(s0 - (n0 + 0.05)) < 1e-12
    assert abs(s1 - (n1 + 0.05 + 2 * 0.0512 + 0.005)) < 1e-9       # planned from the fresher instant
    assert ref.t0 == s1 and latest.now + 0.005 < ref.t0
    assert len(intake.log.lines) == 1 and "51.2 ms of a 50.0 ms start lead" in intake.log.lines[0]


def test_in_time_from_hold_or_stamped_it_is_planned_once():
    for durations, after_tracking, header in (([0.01], True, _header()),       # in time
                                              ([0.2], False, _header()),       # from HOLD: starts now
                                              ([0.2], True, _header(10.02))):  # the sender's stamp
        intake, latest = _intake(0.05)
        plan, starts = _planner(latest, durations, after_tracking)
        intake.admit_in_time(header, plan)
        assert len(starts) == 1 and not intake.log.lines


def test_it_gives_up_after_three_plans_and_the_loop_refuses_it():
    intake, latest = _intake(0.05)
    plan, starts = _planner(latest, [1.0, 3.0, 10.0, 30.0])   # a host ever slower
    ref = intake.admit_in_time(None, plan)               # ~/goal: no header
    assert len(starts) == 3 and len(intake.log.lines) == 2
    assert ref.t0 < latest.now                           # handover.start_time refuses it, with its words
