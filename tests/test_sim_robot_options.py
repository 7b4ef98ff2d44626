"""sim-robot's options for identification: a network delay that changes
mid-run, mocap noise on the published pose, a first-order actuator lag.

They run on :class:`delaytrack.ros.sim_robot.RobotModel` (the robot's step
without DDS), at its 1 kHz step; the command-line parsing as well.
"""

from __future__ import annotations

import math
import statistics

import pytest

pytest.importorskip("cyclonedds")

from delaytrack.cli import UsageError, _parser  # noqa: E402
from delaytrack.ros.sim_robot import RobotConfig, RobotModel  # noqa: E402

DT = 0.001


def _delivery_times(model: RobotModel, sent: list[tuple[float, float]], until: float) -> dict[float, float]:
    """Step the model every ms to ``until``; each command (t, v) is received
    at t; returns, per v, the step time at which v came into force."""
    first: dict[float, float] = {}
    queue = sorted(sent)
    k = 0
    while k * DT <= until:
        now = k * DT
        while queue and queue[0][0] <= now + 1e-12:
            _, v = queue.pop(0)
            model.receive(now, v, 0.0)
        model.step(now, DT)
        v_now = model.command(now)[0]
        first.setdefault(v_now, now)
        k += 1
    return first


def test_network_delay_changes_at_its_time_and_queued_commands_keep_theirs():
    model = RobotModel(RobotConfig(network_delay=0.1, network_delay_changes=((1.0, 0.3),), cmd_timeout=5.0))
    assert model.network_delay(0.999) == 0.1
    assert model.network_delay(1.0) == 0.3
    # 0.05 m/s received before the change, 0.10 after it.
    first = _delivery_times(model, [(0.95, 0.05), (1.05, 0.10)], until=2.0)
    assert first[0.05] == pytest.approx(1.05, abs=1.5e-3)
    assert first[0.1] == pytest.approx(1.35, abs=1.5e-3)


def test_network_delay_decrease_lets_new_commands_overtake_queued_ones():
    # From 0.3 to 0.05 s at 1 s: a command received at 0.9 s (due 1.2 s) is
    # overtaken by one received at 1.05 s (due 1.1 s); both are obeyed, in
    # the order of their delivery times.
    model = RobotModel(RobotConfig(network_delay=0.3, network_delay_changes=((1.0, 0.05),), cmd_timeout=5.0))
    first = _delivery_times(model, [(0.9, 0.05), (1.05, 0.10)], until=1.5)
    assert first[0.1] == pytest.approx(1.10, abs=1.5e-3)
    assert first[0.05] == pytest.approx(1.20, abs=1.5e-3)
    assert model.command(1.5)[0] == 0.05  # the older one, delivered last, holds
    assert model.commands == 2


def test_later_changes_win_and_bad_changes_are_refused():
    model = RobotModel(RobotConfig(network_delay=0.0, network_delay_changes=((2.0, 0.2), (1.0, 0.1))), start=10.0)
    assert [model.network_delay(10.0 + t) for t in (0.5, 1.5, 2.5)] == [0.0, 0.1, 0.2]
    with pytest.raises(ValueError, match="network delay change"):
        RobotModel(RobotConfig(network_delay_changes=((1.0, -0.1),)))
    with pytest.raises(ValueError, match="network delay change"):
        RobotModel(RobotConfig(network_delay_changes=((math.nan, 0.1),)))


def test_pose_noise_is_gaussian_of_the_given_sigmas_and_seeded():
    def draws(seed: int, n: int = 4000) -> list[tuple[float, float, float]]:
        model = RobotModel(RobotConfig(initial_pose=(1.0, 2.0, 0.5), pose_noise=(0.001, 0.005), seed=seed))
        return [model.measured_pose() for _ in range(n)]

    a = draws(3)
    assert a == draws(3)
    assert a != draws(4)
    for i, (mean, sigma) in enumerate(((1.0, 0.001), (2.0, 0.001), (0.5, 0.005))):
        values = [p[i] for p in a]
        # 4000 draws: the sample standard deviation is within ~2.2 % (1σ) of σ.
        assert statistics.pstdev(values) == pytest.approx(sigma, rel=0.1)
        assert statistics.fmean(values) == pytest.approx(mean, abs=4 * sigma / math.sqrt(len(a)))
    # The true pose is not touched, and without noise the measured pose is it.
    quiet = RobotModel(RobotConfig(initial_pose=(1.0, 2.0, 0.5)))
    assert quiet.measured_pose() == (1.0, 2.0, 0.5)


def test_lag_is_first_order_with_the_given_time_constant():
    tau = 0.05
    model = RobotModel(RobotConfig(initial_pose=(0.0, 0.0, 0.0), lag=tau, cmd_timeout=5.0))
    model.receive(0.0, 0.2, 1.0)  # truncated to 0.2 m/s, 1.0 rad/s
    samples = {}
    for k in range(200):
        model.step(k * DT, DT)
        samples[k + 1] = model.velocity
    # y(t) = u (1 − e^{−t/τ}), exact at every step.
    for k in (1, 10, 50, 200):
        t = k * DT
        assert samples[k][0] == pytest.approx(0.2 * (1 - math.exp(-t / tau)), rel=1e-9)
        assert samples[k][1] == pytest.approx(1.0 * (1 - math.exp(-t / tau)), rel=1e-9)
    # The heading is the exact integral of ω: t − τ (1 − e^{−t/τ}).
    t = 0.2
    assert model.pose[2] == pytest.approx(t - tau * (1 - math.exp(-t / tau)), rel=1e-9)
    # Without the lag the robot turns at once: θ = ω t.
    plain = RobotModel(RobotConfig(initial_pose=(0.0, 0.0, 0.0), cmd_timeout=5.0))
    plain.receive(0.0, 0.2, 1.0)
    for k in range(200):
        plain.step(k * DT, DT)
    assert plain.pose[2] == pytest.approx(0.2, rel=1e-9)
    with pytest.raises(ValueError, match="lag"):
        RobotModel(RobotConfig(lag=0.0))


def test_lag_straight_line_distance_is_the_lagged_integral():
    tau = 0.05
    model = RobotModel(RobotConfig(initial_pose=(0.0, 0.0, 0.0), lag=tau, cmd_timeout=5.0))
    model.receive(0.0, 0.2, 0.0)
    for k in range(300):
        model.step(k * DT, DT)
    t = 0.3
    assert model.pose[0] == pytest.approx(0.2 * (t - tau * (1 - math.exp(-t / tau))), rel=1e-9)
    assert model.pose[1] == 0.0


def test_cli_parses_the_options():
    parser = _parser()
    args = parser.parse_args(
        [
            "sim-robot",
            "--network-delay-change",
            "20,0.25",
            "--network-delay-change",
            "40,0.1",
            "--pose-noise",
            "0.001,0.005",
            "--lag",
            "0.05",
            "--seed",
            "7",
        ]
    )
    assert args.network_delay_change == [(20.0, 0.25), (40.0, 0.1)]
    assert args.pose_noise == (0.001, 0.005)
    assert args.lag == 0.05
    assert args.seed == 7
    defaults = parser.parse_args(["sim-robot"])
    assert (defaults.network_delay_change, defaults.pose_noise, defaults.lag, defaults.seed) == ([], None, None, 0)
    for bad in (["--network-delay-change", "20"], ["--network-delay-change", "20,-1"], ["--pose-noise", "nan,0"], ["--lag", "0"]):
        with pytest.raises(UsageError, match=bad[0]):
            parser.parse_args(["sim-robot", *bad])
