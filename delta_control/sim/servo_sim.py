"""AC servo drives and the simulated robot behind them (plain Python + MuJoCo, no ROS).

:class:`ServoDrives` models three joint-side servo amplifiers the way a controller sees them:
torque commands in N m, a drive torque limit, a first-order current-loop lag and an optional
transport delay, an encoder (counts per motor revolution through the gear) with the drive's own
filtered velocity estimate, a holding brake of finite torque, a command watchdog, an overspeed
limit and the states DISABLED -> ENABLED -> (STOPPING ->) DISABLED, and FAULT (latched until
:meth:`reset`).

Every stop the drives make on their own is a **quick stop** (CiA 402's quick-stop ramp, IEC
60204-1 stop category 1): a disable request, a command timeout and an overspeed all keep the
torque on under the drives' own velocity loop, which ramps each joint's speed to zero at
``quick_stop_deceleration``; at rest the holding brakes engage and the torque goes off.  Only
``fault_action: coast`` cuts the torque at once.  The brake holds up to ``brake_torque`` and
slips above it (dry friction), so a brake engaged at speed stops the arm over a distance, as a
real one does.

:class:`DeltaSim` wires the drives to the MuJoCo closed chain and advances one servo period
per :meth:`step` (several physics substeps if the MuJoCo timestep is shorter).  Everything is
deterministic: the same commands give bit-identical feedback (lockstep tests rely on it).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from .gil_step import gil_held_stepper
from .mjcf import MjDelta, SimSettings
from ..model.params import DeltaParams
from .servo_params import DEFAULTS as D
from ..shared.states import DriveState

DISABLED, ENABLED, STOPPING, FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.STOPPING, DriveState.FAULT

# the drives' own velocity loop during a quick stop (joint side): 10 N m per rad/s is ~450 rad/s of
# bandwidth on the lightest joint inertia (0.022 kg m^2), well inside the 5 kHz period and the
# 0.25 ms current loop; it saturates at the torque limit, so the ramp is followed as far as the
# drive can brake
QUICK_STOP_GAIN = 10.0        # N m s/rad
REST_SPEED = 0.2              # rad/s: after its ramp a quick stop engages the brakes below this ...
QUICK_STOP_SETTLE = 0.02      # s: ... or this long after the ramp's end, whichever comes first


@dataclass(frozen=True)
class DriveConfig:
    """Servo drive settings (joint side, SI units).  0 switches an effect off."""

    # defaults: the servo's parameter table (servo_params.py); None = the robot's (config/delta.yaml)
    torque_limit: float | None = None                 # N m, peak joint torque of each drive
    current_lag: float = D["drive.current_lag"]       # s, time constant of the first-order current-loop lag
    transport_delay: float = D["drive.transport_delay"]  # s, command-to-torque dead time (whole servo periods)
    encoder_counts: int = D["drive.encoder_counts"]   # counts per motor revolution (17 bit); joint = x gear ratio
    gear_ratio: float | None = None                   # -, motor revolutions per joint revolution
    velocity_filter: float = D["drive.velocity_filter"]  # s, time constant of the drive's velocity estimate
    viscous: float = D["drive.viscous"]               # N m s/rad, joint-side viscous friction
    coulomb: float = D["drive.coulomb"]               # N m, joint-side Coulomb friction (smoothed over 1e-3 rad/s)
    command_timeout: float = D["drive.command_timeout"]  # s of sim time without a valid command -> FAULT
    fault_action: str = D["drive.fault_action"]       # "brake" (quick stop, then the brake) or "coast" (torque off)
    overspeed: float = D["drive.overspeed"]           # rad/s, joint speed -> FAULT (quick stop)
    brake_torque: float = D["drive.brake_torque"]     # N m, joint-side holding torque of each brake (slips above)
    quick_stop_deceleration: float | None = None      # rad/s^2, the quick-stop ramp; None = robot.max_acceleration

    def for_robot(self, params: DeltaParams) -> "DriveConfig":
        """The robot's values where this config leaves them open (None)."""
        from dataclasses import replace
        return replace(self, torque_limit=params.drive_torque_limit if self.torque_limit is None else self.torque_limit,
                       gear_ratio=params.gear_ratio if self.gear_ratio is None else self.gear_ratio,
                       quick_stop_deceleration=(params.max_acceleration if self.quick_stop_deceleration is None
                                                else self.quick_stop_deceleration))

    def __post_init__(self):
        for k in ("torque_limit", "gear_ratio", "quick_stop_deceleration", "overspeed", "brake_torque"):
            if getattr(self, k) is not None and not (math.isfinite(getattr(self, k)) and getattr(self, k) > 0):
                raise ValueError(f"drive.{k}: must be > 0, got {getattr(self, k)}")
        for k in ("current_lag", "transport_delay", "velocity_filter", "viscous", "coulomb", "command_timeout"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"drive.{k}: must be finite and >= 0, got {v}")
        if self.encoder_counts < 0:
            raise ValueError(f"drive.encoder_counts: must be >= 0 (0 = ideal), got {self.encoder_counts}")
        if self.fault_action not in ("brake", "coast"):
            raise ValueError(f"drive.fault_action: 'brake' or 'coast', got {self.fault_action!r}")

    @classmethod
    def ideal(cls, **kw) -> "DriveConfig":
        """No lag, no delay, no quantisation, no friction (an ideal torque source)."""
        base = dict(current_lag=0.0, transport_delay=0.0, encoder_counts=0, velocity_filter=0.0)
        base.update(kw)
        return cls(**base)


class ServoDrives:
    """Three drives: command validation, watchdog, state machine, torque shaping, encoder."""

    def __init__(self, cfg: DriveConfig, period: float):
        self.cfg, self.period = cfg, period
        self.state = DISABLED
        self.fault_reason = ""
        self.fault_time = math.nan
        self.rejected = 0
        self.last_reject = ""
        self.saturated = 0
        self.accepted = 0
        self._cmd = (0.0, 0.0, 0.0)
        self.awaiting_command = False      # enabled, brakes still on until the first command
        self._last_cmd_t = -math.inf
        self._applied = [0.0, 0.0, 0.0]
        n = int(round(cfg.transport_delay / period))
        self._delay = deque([(0.0, 0.0, 0.0)] * n, maxlen=n) if n > 0 else None
        self._alpha = 1.0 - math.exp(-period / cfg.current_lag) if cfg.current_lag > 0 else 1.0
        self._res = 2 * math.pi / (cfg.encoder_counts * cfg.gear_ratio) if cfg.encoder_counts > 0 else 0.0
        self._beta = 1.0 - math.exp(-period / cfg.velocity_filter) if cfg.velocity_filter > 0 else 1.0
        self._enc_prev = None
        self._vel = [0.0, 0.0, 0.0]
        self._qs = None                    # a quick stop under way: (t0, speeds at t0, ramp time)
        self.quick_stops = 0

    # ------------------------------------------------------------ commands and states
    def command(self, tau, now: float) -> bool:
        """Offer a joint torque command (3 values, N m).  Invalid ones are rejected, not applied;
        during a quick stop none is applied (the drives stop on their own)."""
        try:
            vals = tuple(float(x) for x in tau)
        except (TypeError, ValueError):
            return self._reject(f"not a sequence of numbers: {tau!r:.60}")
        if len(vals) != 3:
            return self._reject(f"expected 3 joint torques, got {len(vals)}")
        if not all(math.isfinite(v) for v in vals):
            return self._reject(f"non-finite value in {vals}")
        if self._qs is not None:
            return self._reject("quick stop in progress: commands are not applied")
        self._cmd = vals
        self._last_cmd_t = now
        self.awaiting_command = False
        self.accepted += 1
        return True

    def _reject(self, why: str) -> bool:
        self.rejected += 1
        self.last_reject = why
        return False

    @property
    def stopping(self) -> bool:
        """A quick stop is under way (torque on under the drives' own velocity loop)."""
        return self._qs is not None

    def enable(self, now: float) -> tuple[bool, str]:
        if self.state == FAULT:
            return False, f"drives faulted ({self.fault_reason}): reset first"
        if self._qs is not None:
            return False, "quick stop in progress: enable when it has ended"
        if self.state == ENABLED:
            return True, "already enabled"
        self.state = ENABLED
        self._last_cmd_t = now          # the watchdog starts counting at enable
        # a command from before the enable is never applied: zero torque, brakes on, until the
        # first command after it arrives (then the brakes release under that torque)
        self._cmd = (0.0, 0.0, 0.0)
        self.awaiting_command = True
        return True, "enabled: brakes release with the first command"

    def disable(self, now: float = math.nan) -> tuple[bool, str]:
        """Torque off: with a quick stop first if the torque is on (then the brakes, then off)."""
        if self.state == FAULT:
            return True, "faulted: " + ("quick stop in progress" if self._qs is not None else "torque already off")
        if self.state == STOPPING:
            return True, "quick stop in progress: torque off and brakes when at rest"
        if self.state == ENABLED and not self.awaiting_command:
            self.state = STOPPING
            self._start_quick_stop(now)
            return True, "quick stop: the joints ramp to rest, then the brakes engage and the torque goes off"
        self.state = DISABLED
        self._applied = [0.0, 0.0, 0.0]
        return True, "disabled: torque off, brakes engaged"

    def reset(self) -> tuple[bool, str]:
        if self.state != FAULT:
            return True, f"no fault to reset (state {self.state})"
        if self._qs is not None:
            return False, "quick stop in progress: reset when it has ended"
        self.state, self.fault_reason = DISABLED, ""
        return True, "fault cleared: drives disabled, brakes engaged"

    def trip(self, reason: str, now: float = math.nan) -> None:
        """Latch a fault.  Its reaction: a quick stop if the torque was on and fault_action is
        brake (the brakes engage at rest), else torque off at once."""
        if self.state == FAULT:
            return
        torque_on = self._qs is not None or (self.state == ENABLED and not self.awaiting_command)
        self.state, self.fault_reason, self.fault_time = FAULT, reason, now
        if torque_on and self.cfg.fault_action == "brake":
            if self._qs is None:
                self._start_quick_stop(now)
        else:
            self._qs = None
            self._applied = [0.0, 0.0, 0.0]

    def _start_quick_stop(self, now: float) -> None:
        v0 = tuple(self._vel)
        ramp = max(abs(v) for v in v0) / self.cfg.quick_stop_deceleration
        self._qs = (now, v0, ramp)
        self.quick_stops += 1

    def _quick_stop_torque(self, now: float):
        """The drives' velocity loop on a speed ramp to zero; at rest: brakes on, torque off."""
        t0, v0, ramp = self._qs
        el = now - t0 if math.isfinite(t0) else 0.0
        if not math.isfinite(t0):
            self._qs = (now, v0, ramp)
        vel = self._vel
        if el + 0.5 * self.period >= ramp and (max(abs(v) for v in vel) < REST_SPEED or el >= ramp + QUICK_STOP_SETTLE):
            self._qs = None
            if self.state == STOPPING:
                self.state = DISABLED
            self._applied = [0.0, 0.0, 0.0]
            return (0.0, 0.0, 0.0)
        a, lim, ap, al = self.cfg.quick_stop_deceleration, self.cfg.torque_limit, self._applied, self._alpha
        for j in range(3):
            vr = math.copysign(max(0.0, abs(v0[j]) - a * el), v0[j])
            c = max(-lim, min(lim, QUICK_STOP_GAIN * (vr - vel[j])))
            ap[j] += al * (c - ap[j])
        return tuple(ap)

    @property
    def brake_engaged(self) -> bool:
        if self._qs is not None:
            return False
        return (self.state == DISABLED or (self.state == FAULT and self.cfg.fault_action == "brake")
                or (self.state == ENABLED and self.awaiting_command))

    # ------------------------------------------------------------ one servo period
    def torque(self, now: float):
        """Joint torques (N m) to apply during the next period; runs the watchdog."""
        cfg = self.cfg
        if self.state == ENABLED:
            if now - self._last_cmd_t > cfg.command_timeout + 1e-12:
                self.trip(f"command timeout: no valid command for {1e3 * (now - self._last_cmd_t):.1f} ms "
                          f"(limit {1e3 * cfg.command_timeout:.1f} ms)", now)
            else:
                w0, w1, w2 = self._vel
                if max(abs(w0), abs(w1), abs(w2)) > cfg.overspeed:
                    j = max(range(3), key=lambda i: abs(self._vel[i]))
                    self.trip(f"overspeed: joint {j + 1} at {self._vel[j]:.1f} rad/s (limit "
                              f"{cfg.overspeed:g} rad/s)", now)
        if self._qs is not None:
            return self._quick_stop_torque(now)
        if self.state != ENABLED:
            if self._delay is not None:
                self._delay.extend([(0.0, 0.0, 0.0)] * len(self._delay))
            return (0.0, 0.0, 0.0)
        lim = cfg.torque_limit
        cmd = self._cmd
        c0, c1, c2 = cmd
        if abs(c0) > lim or abs(c1) > lim or abs(c2) > lim:
            self.saturated += 1
            cmd = c0, c1, c2 = max(-lim, min(lim, c0)), max(-lim, min(lim, c1)), max(-lim, min(lim, c2))
        if self._delay is not None:
            out = self._delay[0]
            self._delay.append(cmd)
            c0, c1, c2 = out
        a, ap = self._alpha, self._applied          # the current loop's first-order lag
        a0 = ap[0] = ap[0] + a * (c0 - ap[0])
        a1 = ap[1] = ap[1] + a * (c1 - ap[1])
        a2 = ap[2] = ap[2] + a * (c2 - ap[2])
        return a0, a1, a2

    def encoder(self, q, qd_true):
        """(position, velocity estimate) the drive reports: quantised angle, filtered difference.
        q, qd_true: 3 floats each (rad, rad/s)."""
        if self._res > 0:
            r, fl = self._res, math.floor
            pos = [fl(q[0] / r + 0.5) * r, fl(q[1] / r + 0.5) * r, fl(q[2] / r + 0.5) * r]
        else:
            pos = [float(x) for x in q]
        if self._res == 0 and self._beta == 1.0:
            self._vel = [float(x) for x in qd_true]
        elif self._enc_prev is not None:          # the filtered difference of the quantised angle
            b, dt, (v0, v1, v2), pp = self._beta, self.period, self._vel, self._enc_prev
            self._vel = [v0 + b * ((pos[0] - pp[0]) / dt - v0), v1 + b * ((pos[1] - pp[1]) / dt - v1),
                         v2 + b * ((pos[2] - pp[2]) / dt - v2)]
        self._enc_prev = pos
        return pos, list(self._vel)


@dataclass
class Feedback:
    """What the drives report after a period: sim time (s), encoder position (rad), drive
    velocity estimate (rad/s), applied torque (N m)."""

    t: float
    position: list
    velocity: list
    effort: list
    state: str


class DeltaSim:
    """The Delta robot in MuJoCo behind three servo drives.  One :meth:`step` = one servo period."""

    def __init__(self, params: DeltaParams, variant: str = "full", drive: DriveConfig = DriveConfig(),
                 period: float = 2e-4, settings: SimSettings | None = None, home=None):
        settings = settings or SimSettings()
        self.substeps = int(round(period / settings.timestep))
        if self.substeps < 1 or abs(self.substeps * settings.timestep - period) > 1e-12:
            raise ValueError(f"servo period {period} s must be a whole multiple of the MuJoCo timestep "
                             f"{settings.timestep} s")
        self.params, self.period = params, period
        self.mj = MjDelta(params, variant, settings)
        self.model, self.data = self.mj.model, self.mj.data
        self._arm_q = tuple(int(i) for i in self.mj.arm_q)       # qpos / qvel addresses of the arms
        self._arm_v = tuple(int(i) for i in self.mj.arm_v)
        self.mj.set_payload(params.payload)
        self.drives = ServoDrives(drive.for_robot(params), period)
        m = self.model
        self._brake_on = None
        self.t = 0.0
        self.steps = 0
        if home is not None:
            from ..model.robot import DeltaRobot
            h = np.asarray(home, dtype=float)
            self.mj.set_configuration(DeltaRobot(params).inverse_kinematics(h), h)
        mujoco.mj_forward(m, self.data)
        # mj_step: the binding's, or with the GIL kept if asked for (gil_step.py); step_note: why not
        self._mj_step, self.step_note = gil_held_stepper(m, self.data)
        self._engage_brakes(self.drives.brake_engaged)
        self._last_tau = (0.0, 0.0, 0.0)
        self._sample_encoder()

    # ------------------------------------------------------------ brakes: dry friction of finite torque
    def _engage_brakes(self, on: bool) -> None:
        """A holding brake is MuJoCo's joint friction loss (a dry-friction constraint): it holds
        the joint at rest against up to brake_torque (creep < 1e-6 rad/s with the stiff
        solreffriction of the MJCF) and slips above it, braking at brake_torque."""
        torque = self.drives.cfg.brake_torque if on else 0.0
        if (on, torque) == self._brake_on:
            return
        self.model.dof_frictionloss[self.mj.arm_v] = torque
        self._brake_on = (on, torque)

    # ------------------------------------------------------------ interface
    def command(self, tau) -> bool:
        ok = self.drives.command(tau, self.t)
        self._engage_brakes(self.drives.brake_engaged)     # the first command releases them
        return ok

    def enable(self):
        ok, msg = self.drives.enable(self.t)
        self._engage_brakes(self.drives.brake_engaged)
        return ok, msg

    def disable(self):
        r = self.drives.disable(self.t)
        self._engage_brakes(self.drives.brake_engaged)
        return r

    def reset(self):
        r = self.drives.reset()
        self._engage_brakes(self.drives.brake_engaged)
        return r

    def trip(self, reason: str) -> None:
        """Latch a drive fault now (e.g. a watchdog kept outside the sim's own time)."""
        self.drives.trip(reason, self.t)
        self._engage_brakes(self.drives.brake_engaged)

    def reconfigure_drives(self, cfg: DriveConfig) -> None:
        """New drive settings at run time (between two periods): the torque limit, the command
        watchdog, the fault action and friction take effect from the next period; the settings
        the drive model is built from (lags, delay, encoder) cannot change."""
        cfg = cfg.for_robot(self.params)
        fixed = ("current_lag", "transport_delay", "encoder_counts", "gear_ratio", "velocity_filter")
        old = self.drives.cfg
        changed = [k for k in fixed if getattr(cfg, k) != getattr(old, k)]
        if changed:
            raise ValueError(f"drive.{changed[0]}: cannot change at run time")
        self.drives.cfg = cfg

    def set_payload(self, payload: float) -> None:
        """Change the payload carried by the platform (kg) - a pick-and-place robot picks things up."""
        if not (math.isfinite(payload) and payload >= 0):
            raise ValueError(f"payload must be finite and >= 0 kg, got {payload}")
        self.mj.set_payload(payload)

    def step(self, n: int = 1) -> Feedback:
        m, d, dr = self.model, self.data, self.drives
        cfg = dr.cfg
        arm_v = self.mj.arm_v
        step, substeps = self._mj_step, self.substeps
        for _ in range(n):
            tau = dr.torque(self.t)
            self._engage_brakes(dr.brake_engaged)
            d.ctrl[:3] = tau
            if cfg.viscous or cfg.coulomb:
                qd = d.qvel[arm_v]
                d.qfrc_applied[arm_v] = -cfg.viscous * qd - cfg.coulomb * np.tanh(qd / 1e-3)
            step(m, d, substeps)               # the period's substeps in one call (gil_step.py)
            self.steps += 1
            self.t = self.steps * self.period
            self._last_tau = tau
            self._sample_encoder()
        return self.feedback()

    def _sample_encoder(self) -> None:
        """Read the encoders once per servo period (the velocity estimator advances here only)."""
        d, (i, j, k), (u, v, w) = self.data, self._arm_q, self._arm_v
        q, qd = d.qpos, d.qvel
        self._enc = self.drives.encoder((q.item(i), q.item(j), q.item(k)), (qd.item(u), qd.item(v), qd.item(w)))

    def feedback(self) -> Feedback:
        """The drives' latest report; reading it has no side effects."""
        pos, vel = self._enc
        return Feedback(self.t, list(pos), list(vel), list(self._last_tau), self.drives.state)

    def platform_position(self) -> np.ndarray:
        return self.mj.platform_position()

    def joint_state_true(self):
        return self.data.qpos[self.mj.arm_q].copy(), self.data.qvel[self.mj.arm_v].copy()

    def closure_error(self) -> float:
        return self.mj.closure_error()
