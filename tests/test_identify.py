"""Delay identification (delaytrack.identify) on simulated runs whose delay is known.

The runs are the sampled Turtlebot3 scenario (control period 0.02 s) with
the plant's delay ``delay.actual`` set apart from the design h = 0.12 s, so
the truth is the number the simulator applied.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

import delaytrack
from delaytrack.identify import IdentificationError, identify_delay

PERIOD = 0.02


def _run(actual: float, lag: float | None = None, duration: float = 40.0) -> delaytrack.SimulationResult:
    base = delaytrack.load_scenario("scenarios/turtlebot3.toml")
    plant = dataclasses.replace(base.plant, lag=lag)
    scenario = base.with_(mode="sampled", control_period=PERIOD, actual_delay=actual, duration=duration, plant=plant)
    return delaytrack.simulate(scenario)


def _arrays(result: delaytrack.SimulationResult, noise: tuple[float, float] = (0.0, 0.0), seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    n = len(result.t)
    pose = result.pose + rng.standard_normal((n, 3)) * np.array([noise[0], noise[0], noise[1]])
    return result.t, result.command[:, 0], result.command[:, 1], result.t, pose[:, 0], pose[:, 1], pose[:, 2]


@pytest.fixture(scope="module")
def run_022() -> delaytrack.SimulationResult:
    return _run(0.22)


def test_noiseless_delay_is_found_to_a_microsecond(run_022: delaytrack.SimulationResult) -> None:
    estimate = identify_delay(*_arrays(run_022))
    assert abs(estimate.delay - 0.22) < 1e-6
    assert estimate.residual < 1e-5  # m: the model is the simulator's


def test_mocap_noise_leaves_the_estimate_within_5_ms_and_its_stderr_honest(run_022: delaytrack.SimulationResult) -> None:
    errors = []
    for seed in range(3):
        estimate = identify_delay(*_arrays(run_022, noise=(1e-3, 5e-3), seed=seed))
        errors.append(estimate.delay - 0.22)
        assert abs(estimate.delay - 0.22) < 5e-3
        assert 1e-5 < estimate.delay_stderr < 5e-3
        assert abs(estimate.residual - 1e-3) < 2e-4  # the position noise, m
    # The error is within a few standard errors, not far outside them.
    assert max(abs(e) for e in errors) < 4 * estimate.delay_stderr + 1e-4


def test_a_lag_is_told_apart_from_a_delay() -> None:
    result = _run(0.16, lag=0.05)
    plain = identify_delay(*_arrays(result))
    assert abs(plain.delay - 0.21) < 2e-3  # without a lag term, d absorbs τ
    with_lag = identify_delay(*_arrays(result), lag=True)
    assert with_lag.lag is not None
    assert abs(with_lag.delay - 0.16) < 1e-3
    assert abs(with_lag.lag - 0.05) < 1e-3
    assert with_lag.residual < 0.1 * plain.residual


def test_a_robot_that_never_moves_or_never_turns_is_refused(run_022: delaytrack.SimulationResult) -> None:
    t, v, w, pt, x, y, th = _arrays(run_022)
    with pytest.raises(IdentificationError, match="barely moves"):
        identify_delay(t, v * 0, w * 0, pt, x * 0, y * 0, th * 0)
    with pytest.raises(IdentificationError, match="never turns"):
        identify_delay(t, v, w * 0, pt, 0.1 * pt, y * 0, th * 0)


@pytest.mark.parametrize(
    ("corrupt", "message"),
    [
        (lambda a: a[4].__setitem__(7, np.nan), r"x\[7\] is not finite"),
        (lambda a: a[3].__setitem__(5, a[3][3]), "pose times must increase: sample 5"),
        (lambda a: a[0].__setitem__(2, 99.0), "command times must increase: sample 3"),
    ],
)
def test_bad_arrays_are_named(run_022: delaytrack.SimulationResult, corrupt, message: str) -> None:  # type: ignore[no-untyped-def]
    arrays = [a.copy() for a in _arrays(run_022)]
    corrupt(arrays)
    with pytest.raises(IdentificationError, match=message):
        identify_delay(*arrays)


def test_too_few_samples_are_refused() -> None:
    t = np.arange(5) * PERIOD
    with pytest.raises(IdentificationError, match="too few samples"):
        identify_delay(t, t, t, t, t, t, t)


@pytest.mark.parametrize("delay", [0.03, 0.10, 0.25])
def test_the_suggested_chain_is_on_the_control_grid_and_meets_the_design_bound(delay: float) -> None:
    from delaytrack.design import design
    from delaytrack.identify import suggest_chain

    scenario = delaytrack.load_scenario("scenarios/turtlebot3.toml")
    chain = suggest_chain(delay, PERIOD, (4.0, 4.0, 4.0), scenario, injected=0.12)
    periods = round(chain.input_delay / PERIOD)
    assert abs(periods * PERIOD - chain.input_delay) < 1e-12
    assert abs(chain.input_delay - (delay + 0.12)) <= PERIOD / 2 + 1e-12  # rounded to the grid
    assert chain.n_min == design(chain.input_delay, (4.0, 4.0, 4.0), scenario=scenario).n_min
    assert chain.stages >= chain.n_min and periods % chain.stages == 0  # h̄ = h/n whole periods
    # The least such n: no smaller one qualifies.
    assert not any(periods % k == 0 for k in range(chain.n_min, chain.stages))


# -- delaytrack identify on a rosbag2 MCAP -------------------------------------

T0 = 1_700_000_000.0  # s: log times are wall-clock times
LATENCY = 0.005  # s, from a pose's capture (its stamp) to its receipt


def _write_bag(path: Path, result: delaytrack.SimulationResult, edit=None) -> Path:  # type: ignore[no-untyped-def]
    """A bag as another program records it: /cmd_vel (Twist) when published,
    the poses (PoseStamped, stamped at capture) when received."""
    from delaytrack.logs.bag import QOS_SENSOR, BagWriter
    from delaytrack.ros import msgs

    t, pose = result.t.copy(), result.pose.copy()
    stamps = T0 + t
    if edit is not None:
        edit(stamps, pose)
    with BagWriter(path) as bag:
        bag.add_topic("/cmd_vel", msgs.Twist)
        bag.add_topic("/pose", msgs.PoseStamped, QOS_SENSOR)
        for k in range(len(t)):
            bag.write("/cmd_vel", msgs.twist(float(result.command[k, 0]), float(result.command[k, 1])), round((T0 + t[k]) * 1e9))
            x, y, th = (float(c) for c in pose[k])
            header = msgs.Header(stamp=msgs.Time.from_seconds(float(stamps[k])), frame_id="world")
            message = msgs.PoseStamped(
                header=header, pose=msgs.Pose(position=msgs.Point(x=x, y=y), orientation=msgs.quaternion_from_yaw(th))
            )
            bag.write("/pose", message, round((T0 + t[k] + LATENCY) * 1e9))
    return path


def _identify(*argv: str) -> tuple[int, str, str]:
    import contextlib
    import io

    from delaytrack.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(["identify", *argv])
    return status, out.getvalue(), err.getvalue()


def test_identify_reads_a_bag_and_suggests_the_chain(tmp_path: Path, run_022: delaytrack.SimulationResult) -> None:
    bag = _write_bag(tmp_path / "run.mcap", run_022)
    status, out, err = _identify(str(bag), "--json", "--scenario", "scenarios/turtlebot3.toml")
    assert status == 0, err
    result = json.loads(out)
    assert set(result) >= {"delay", "delay_stderr", "lag", "residual", "samples", "suggested_input_delay", "suggested_stages"}
    assert abs(result["delay"] - 0.22) < 1e-3  # the simulator's delay.actual
    assert result["pose_time"] == "stamp" and abs(result["pose_latency"] - LATENCY) < 1e-6
    assert result["lag"] is None and result["samples"] == len(run_022.t)
    # 0.22 + 0.005 s on the 20 ms grid (the commands' interval): 0.22 s, 11 periods; 11 is prime.
    assert abs(result["suggested_input_delay"] - 0.22) < 1e-9
    assert result["suggested_stages"] == 11
    status, out, _ = _identify(str(bag))
    assert status == 0 and "delay d = 220.0 ± 0.0 ms" in out and "predictor.stages = 11" in out


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda stamps, pose: pose.__setitem__((40, 0), np.inf), r"x\[40\] is not finite"),
        (lambda stamps, pose: stamps.__setitem__(30, stamps[28]), "pose stamps must increase: sample 30"),
    ],
)
def test_identify_names_a_bad_value_in_one_line_with_exit_2(
    tmp_path: Path, run_022: delaytrack.SimulationResult, edit, message: str
) -> None:  # type: ignore[no-untyped-def]
    bag = _write_bag(tmp_path / "bad.mcap", run_022, edit)
    status, out, err = _identify(str(bag))
    assert status == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and re.search(message, err), err


def test_identify_refuses_a_log_without_the_topics_or_samples(tmp_path: Path) -> None:
    from delaytrack.logs.bag import BagWriter
    from delaytrack.ros import msgs

    with BagWriter(tmp_path / "cmd_only.mcap") as bag:
        bag.add_topic("/cmd_vel", msgs.Twist)
        for k in range(100):
            bag.write("/cmd_vel", msgs.twist(0.1, 0.1), round((T0 + 0.02 * k) * 1e9))
    status, _, err = _identify(str(tmp_path / "cmd_only.mcap"))
    assert status == 2 and len(err.strip().splitlines()) == 1 and "pose" in err
    short = _run(0.22, duration=0.1)
    status, _, err = _identify(str(_write_bag(tmp_path / "short.mcap", short)))
    assert status == 2 and "too few samples" in err
    status, _, err = _identify(str(tmp_path / "missing.mcap"))
    assert status == 2 and "no such file" in err
