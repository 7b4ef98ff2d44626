"""``delaytrack node --config FILE``: the node's options from a TOML file
under the flags' own names, flags overriding it (delaytrack.config_file)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from delaytrack.cli import _config_file, _parser, main
from test_cli import run


def node_args(argv: list[str]) -> argparse.Namespace:
    parser = _parser()
    _config_file(parser, argv)
    return parser.parse_args(argv)


def test_the_example_file_gives_the_options_and_flags_override_it(repo_root: Path) -> None:
    example = repo_root / "scenarios" / "node.toml"
    args = node_args(["node", "--config", str(example)])
    assert args.rate == 50.0 and args.inject_delay == 0.12 and args.scenario == example.parent / "turtlebot3.toml"
    assert args.scenario.is_file()
    args = node_args(["node", "--config", str(example), "--rate", "100", "--stamped"])
    assert args.rate == 100.0 and args.stamped and args.inject_delay == 0.12


def test_underscores_and_dashes_both_name_a_flag(tmp_path: Path, paper_path: Path) -> None:
    f = tmp_path / "n.toml"
    f.write_text(f'scenario = "{paper_path}"\ninject_delay = 0.2\nany-pose-source = true\npose-type = "odom"\n')
    args = node_args(["node", "--config", str(f)])
    assert args.inject_delay == 0.2 and args.any_pose_source and args.pose_type == "odom"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("ratee = 5\n", "'ratee' is not an option of this command"),
        ("rate = -5\n", "rate: "),
        ("rate = true\n", "rate must be a number or a string"),
        ("stamped = 1\n", "stamped must be true or false"),
        ('pose-type = "gps"\n', "pose-type must be one of pose, odom"),
        ("[node]\nrate = 5\n", "'node' is not an option"),
        ("config = 'x.toml'\n", "'config' is not an option"),
        ("rate = [\n", "not valid TOML"),
    ],
)
def test_a_bad_file_is_one_line_and_exit_2(tmp_path: Path, text: str, words: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    p = run("node", "--config", str(f), "--scenario", "scenarios/paper.toml")
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and words in lines[0], p.stderr


def test_a_fifo_as_the_file_is_refused(tmp_path: Path) -> None:
    import os

    fifo = tmp_path / "node.toml"
    os.mkfifo(fifo)
    assert main(["node", "--config", str(fifo)]) == 2
