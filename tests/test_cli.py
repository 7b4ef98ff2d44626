"""The command line: files written, exit statuses, one-line errors."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

EXE = [sys.executable, "-m", "delaytrack.cli"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120)


def test_simulate_writes_the_csv_contract(tmp_path, paper_path, paper_result):
    p = run("simulate", str(paper_path), "--out", str(tmp_path / "out"))
    assert p.returncode == 0, p.stderr
    path = tmp_path / "out" / "trajectory.csv"
    with path.open() as f:
        header = next(csv.reader(f))
    expected = ["t", "x", "y", "theta", "v", "omega", "x_ref", "y_ref", "theta_ref"]
    expected += [f"w{j}_{i}" for j in (1, 2, 3) for i in (1, 2, 3)] + ["e_1", "e_2", "e_3"]
    assert header == expected
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (60_001, len(expected))
    # Full double precision: the file reads back to the very same doubles.
    assert np.array_equal(data, paper_result.table())


def test_plot_option_writes_a_png(tmp_path, paper_path):
    p = run("simulate", str(paper_path), "--out", str(tmp_path), "--plot")
    assert p.returncode == 0, p.stderr
    png = (tmp_path / "xy.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.parametrize(
    "make,words",
    [
        (lambda d: ["simulate", str(d / "missing.toml"), "--out", str(d)], "no such file"),
        (lambda d: ["simulate", str(d)], "--out"),
        (lambda d: ["frobnicate"], "invalid choice"),
        (lambda d: [], "command is required"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, make, words):
    p = run(*make(tmp_path))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], p.stderr
    assert "Traceback" not in p.stderr


def test_bad_scenario_exits_2_naming_the_key(tmp_path, paper_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(paper_path.read_text().replace("step = 0.001", "step = 0.0007"))
    p = run("simulate", str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "simulation.step" in lines[0] and "bad.toml" in lines[0], p.stderr
    assert not (tmp_path / "o" / "trajectory.csv").exists()


def test_not_toml_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("this is [not toml")
    p = run("simulate", str(bad), "--out", str(tmp_path))
    assert p.returncode == 2 and "not valid TOML" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_version_is_the_packages():
    import delaytrack

    p = run("--version")
    assert p.returncode == 0 and p.stdout.strip() == f"delaytrack {delaytrack.__version__}", p.stdout + p.stderr


def test_sim_robot_help_gives_each_topic_its_type_and_default():
    p = run("sim-robot", "--help")
    text = " ".join(p.stdout.split())
    assert p.returncode == 0
    # Relative names (ROS 2's rules): /vrpn_mocap/turtlebot3/pose and so on in
    # the root namespace, under /NAME for each robot of --robot NAME,...
    for option, default in [("--pose-topic", "vrpn_mocap/turtlebot3/pose"), ("--odom-topic", "odom"), ("--cmd-topic", "cmd_vel")]:
        assert f"{option} TOPIC" in text and f"(default: {default})" in text, text


@pytest.mark.parametrize("command", ["simulate", "paper", "stability-map"])
def test_an_out_that_cannot_be_made_exits_1_in_one_line(command, paper_path):
    # docs/numerics.md: 2 for bad input, 1 when the output cannot be written.
    args = [str(paper_path)] if command == "simulate" else []
    p = run(command, *args, "--out", "/proc/nope")
    assert p.returncode == 1, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out /proc/nope: cannot create directory" in lines[0], p.stderr


# --- plot (a node's flight log) -----------------------------------------------


def test_plot_refuses_an_out_that_is_a_file(tmp_path):
    log = tmp_path / "some.mcap"
    log.write_bytes(b"")
    afile = tmp_path / "afile"
    afile.write_text("")
    p = run("plot", str(log), "--out", str(afile))
    # Output that cannot be written is exit 1 (docs/numerics.md), as for simulate.
    assert p.returncode == 1 and "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out" in lines[0] and "cannot create directory" in lines[0], p.stderr


def test_plot_says_a_directory_is_a_directory(tmp_path):
    p = run("plot", str(tmp_path), "--out", str(tmp_path / "fig"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "is a directory" in lines[0] and "no such file" not in lines[0], p.stderr
    p = run("plot", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "fig"))
    assert p.returncode == 2 and "missing.mcap: no such file" in p.stderr


@pytest.mark.parametrize("data", [b"garbage\n", b"", b"\x89MCAP0\r\n"])
def test_plot_refuses_a_file_that_is_not_mcap(tmp_path, data):
    log = tmp_path / "g.mcap"
    log.write_bytes(data)
    p = run("plot", str(log), "--out", str(tmp_path / "pl"))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "g.mcap" in lines[0] and "not an MCAP file" in lines[0], p.stderr
    assert not list(tmp_path.glob("pl/*.png"))


@pytest.mark.parametrize(
    "command",
    [
        ["simulate", "{bad}", "--out", "{out}"],
        ["node", "--scenario", "{bad}"],
        ["design", "--delay", "0.12", "--gains", "4,4,4", "--scenario", "{bad}"],
    ],
)
def test_every_command_names_the_scenario_file_it_refuses(tmp_path, paper_path, command):
    # The node refuses the file before it touches DDS.
    bad = tmp_path / "bad.toml"
    bad.write_text(paper_path.read_text().replace("step = 0.001", "step = 0.0007"))
    p = run(*[a.format(bad=bad, out=tmp_path / "o") for a in command])
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines() == [
        f"delaytrack: error: {bad}: simulation.step: 0.0007 s does not divide h/n = 0.04 s into a whole number of steps"
    ], p.stderr


@pytest.mark.parametrize(
    "old, new, key",
    [
        # Each asked the allocator for terabytes (the process aborted) or
        # overflowed a capacity (a PanicException) before it was refused.
        ("stages = 3", "stages = 1099511627776", "predictor.stages"),
        ("stages = 3", "stages = 9223372036854775807", "predictor.stages"),
        ("step = 0.001", "step = 1e-12", "simulation.duration"),
        ("duration = 60.0", "duration = 1000000.0", "simulation.duration"),
        ("input = 0.12", "input = 0.12\nactual = 1000000.0", "delay.actual"),
        # Within the step budget, beyond what a recorded run keeps.
        ("duration = 60.0", "duration = 20000.0", "simulation.duration"),
    ],
)
def test_sizes_no_run_can_take_exit_2_naming_the_key(tmp_path, paper_path, old, new, key):
    text = paper_path.read_text()
    assert old in text
    bad = tmp_path / "big.toml"
    bad.write_text(text.replace(old, new))
    p = run("simulate", str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 2, p.stderr[-2000:]
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0], p.stderr[-2000:]


def test_refused_huge_and_tiny_numbers_are_written_short(tmp_path, paper_path):
    # Rust writes a double positionally (1e300 as 301 digits); a refusal
    # gives it an exponent, so the line stays readable.
    for old, new, short in [("input = 0.12", "input = 1e300", "1e300 s"), ("step = 0.001 ", "step = 1e-300 ", "1e-300 s")]:
        bad = tmp_path / "x.toml"
        bad.write_text(paper_path.read_text().replace(old, new))
        p = run("simulate", str(bad), "--out", str(tmp_path / "o"))
        assert p.returncode == 2 and short in p.stderr and len(p.stderr) < 300, p.stderr
