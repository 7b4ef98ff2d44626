"""A physical plant: a Turtlebot3 Waffle Pi–sized robot in MuJoCo.

The paper's model (1) is kinematic; its Remark 5 says forces and inertia
are not modelled. This plant has them: a 1.8 kg robot (chassis 1.5 kg,
wheels 0.1 kg each, caster 0.1 kg) on two driven wheels (radius 0.033 m,
separation 0.287 m) with velocity actuators whose torque is limited
(``torque_limit``, N·m; the Waffle Pi's XM430-W210 servos stall at about
1.4 N·m), and a frictionless rear caster (``condim = 1`` with contact
``priority`` so the caster's, not the floor's, contact model applies;
without it the caster drags). Wheel speed set-points come from the
command as ``φR,L = (v ± ω L/2)/r``, after the robot's own truncation to
0.01 and clamp to 0.26 m/s, 1.82 rad/s (:data:`delaytrack.WAFFLE_PI`).

Needs the ``mujoco`` extra (``pip install delaytrack[mujoco]``).

>>> from delaytrack.mujoco_plant import MujocoRobot, track  # doctest: +SKIP
>>> run = track(delaytrack.paper_scenario(), control_period=0.01)  # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

import delaytrack
from delaytrack.scenario import WAFFLE_PI, Plant, Scenario

WHEEL_RADIUS = 0.033  # m
WHEEL_SEPARATION = 0.287  # m
MASS = 1.8  # kg, the Waffle Pi's

_MJCF = """
<mujoco model="waffle_pi_like">
  <option timestep="{timestep}" integrator="implicitfast"/>
  <worldbody>
    <geom name="floor" type="plane" size="20 20 0.1" friction="1 0.005 0.0001"/>
    <body name="base" pos="{x} {y} {z}" euler="0 0 {yaw_deg}">
      <freejoint/>
      <geom name="chassis" type="box" size="0.14 0.15 0.05" pos="-0.03 0 0.05" mass="1.5" contype="0" conaffinity="0"/>
      <body name="wheel_left" pos="0 {half} 0">
        <joint name="left" type="hinge" axis="0 1 0" damping="0.001"/>
        <geom type="cylinder" size="{r} 0.009" zaxis="0 1 0" mass="0.1" friction="1.0 0.005 0.0001"/>
      </body>
      <body name="wheel_right" pos="0 -{half} 0">
        <joint name="right" type="hinge" axis="0 1 0" damping="0.001"/>
        <geom type="cylinder" size="{r} 0.009" zaxis="0 1 0" mass="0.1" friction="1.0 0.005 0.0001"/>
      </body>
      <geom name="caster" type="sphere" size="0.012" pos="-0.12 0 -0.021" mass="0.1" condim="1" priority="1"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="v_left" joint="left" kv="{kv}" forcelimited="true" forcerange="-{tau} {tau}"/>
    <velocity name="v_right" joint="right" kv="{kv}" forcelimited="true" forcerange="-{tau} {tau}"/>
  </actuator>
</mujoco>
"""


class MujocoRobot:
    """The robot in MuJoCo, started at rest at a world pose ``(x, y, θ)``.

    Parameters
    ----------
    pose : tuple of 3 floats
        Initial world pose, m, m, rad.
    timestep : float
        MuJoCo step, s.
    torque_limit : float
        Wheel actuator torque limit, N·m.
    kv : float
        Velocity servo gain, N·m·s/rad.
    firmware : Plant
        Truncation and limits the robot applies to the command before the
        wheels (default the Waffle Pi's).
    """

    def __init__(
        self,
        pose: Sequence[float] = (0.0, 0.0, 0.0),
        timestep: float = 0.002,
        torque_limit: float = 1.4,
        kv: float = 0.5,
        firmware: Plant = WAFFLE_PI,
    ) -> None:
        import mujoco

        self._mj = mujoco
        xml = _MJCF.format(
            timestep=timestep,
            x=pose[0],
            y=pose[1],
            z=WHEEL_RADIUS,
            yaw_deg=math.degrees(pose[2]),
            half=WHEEL_SEPARATION / 2,
            r=WHEEL_RADIUS,
            kv=kv,
            tau=torque_limit,
        )
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.firmware = firmware
        self._theta = pose[2]
        mujoco.mj_forward(self.model, self.data)

    @property
    def mass(self) -> float:
        """Total mass, kg."""
        return float(self.model.body_mass.sum())

    def command(self, v: float, omega: float) -> None:
        """Sets the wheel speed set-points for the body command ``(v, ω)``,
        as the firmware receives it (:meth:`Plant.received`)."""
        v, omega = self.firmware.received(v, omega)
        half = WHEEL_SEPARATION / 2
        self.data.ctrl[0] = (v - omega * half) / WHEEL_RADIUS  # left
        self.data.ctrl[1] = (v + omega * half) / WHEEL_RADIUS  # right

    def step(self, duration: float) -> None:
        """Advances the physics by ``duration`` s (whole MuJoCo steps)."""
        for _ in range(max(1, round(duration / self.model.opt.timestep))):
            self._mj.mj_step(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def pose(self) -> tuple[float, float, float]:
        """World pose ``(x, y, θ)`` of the wheel axle's centre, θ continuous."""
        q = self.data.qpos
        w, x, y, z = q[3:7]
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        self._theta += math.atan2(math.sin(yaw - self._theta), math.cos(yaw - self._theta))
        return float(q[0]), float(q[1]), self._theta


@dataclass(frozen=True)
class MujocoRun:
    """A tracking run on :class:`MujocoRobot`, one row per control tick.

    Attributes: ``t`` (N,) s; ``pose`` (N, 3) world; ``command`` (N, 2)
    computed at t (m/s, rad/s); ``reference`` (N, 2) desired position at t.
    """

    t: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    reference: np.ndarray

    def position_error(self) -> np.ndarray:
        """Robot-to-reference distance, m."""
        return np.hypot(self.pose[:, 0] - self.reference[:, 0], self.pose[:, 1] - self.reference[:, 1])

    def tail_rms(self, start: float) -> float:
        """RMS position error over t ≥ start, m."""
        e = self.position_error()[self.t >= start]
        return float(np.sqrt(np.mean(e**2)))


def track(scenario: Scenario, control_period: float = 0.01, duration: float | None = None, **robot: Any) -> MujocoRun:
    """Runs :class:`delaytrack.Tracker` on the MuJoCo robot: every tick the
    pose is measured, the tracker computes (v, ω), and the command reaches
    the wheels ``scenario.delay`` later (a queue of whole ticks), held over
    each tick. The tracker is told the firmware's command grid and clamp
    (as a scenario's ``[plant]`` tells it) where the scenario does not say,
    so that it sends what the robot reads as the nearest grid value and
    predicts with what the wheels get."""
    if scenario.delay_change_at is not None or scenario.delay_drift:
        # The queue below is a fixed number of ticks long.
        key = "delay.drift" if scenario.delay_change_at is None else "delay.change_at"
        raise delaytrack.ScenarioError(f"{key}: the MuJoCo plant applies a constant delay; a step or drift is the sampled run's")
    duration = scenario.duration if duration is None else duration
    bot = MujocoRobot(scenario.initial_pose, **robot)
    keys = ("command_resolution", "max_linear_speed", "max_angular_speed")
    told = {k: getattr(bot.firmware, k) for k in keys if getattr(scenario.plant, k) is None}
    if any(v is not None for v in told.values()):
        scenario = scenario.with_(plant=replace(scenario.plant, **told))
    tracker = delaytrack.Tracker(scenario, control_period)
    lag = round(scenario.plant_delay / control_period)
    queue: deque[tuple[float, float]] = deque([(0.0, 0.0)] * lag)
    ref = scenario.reference
    ticks = round(duration / control_period)
    t_out, pose_out, cmd_out, ref_out = [], [], [], []
    for k in range(ticks + 1):
        t = k * control_period
        pose = bot.pose()
        u = tracker.update(t, pose, t)
        t_out.append(t)
        pose_out.append(pose)
        cmd_out.append(u)
        ref_out.append((ref.A * math.cos(ref.p * t), ref.B * math.sin(2 * ref.p * t)))
        queue.append(u)
        bot.command(*queue.popleft())
        bot.step(control_period)
    return MujocoRun(np.array(t_out), np.array(pose_out), np.array(cmd_out), np.array(ref_out))
