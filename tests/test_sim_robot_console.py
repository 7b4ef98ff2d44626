"""What sim-robot says while no command comes (docs/deploying.md, "The
console"): every 2 s, the topic and type it waits on and the Twist-like
topics it sees on the DDS graph; per robot in a fleet; nothing with
``--quiet``. The hints themselves without DDS, the rest over loopback DDS."""

from __future__ import annotations

import io
import subprocess
import threading
import time
from types import SimpleNamespace

from delaytrack.ros import msgs
from delaytrack.ros.console import Console
from delaytrack.ros.graph import TWIST, Writers, did_you_mean, did_you_mean_command
from delaytrack.ros.sim_robot import WAITING_WARN, CommandWatch
from delaytrack.ros.topics import COMMAND_QOS, SENSOR_QOS, dds_topic_name
from test_ros import domain_for, start

POSE = "geometry_msgs/msg/PoseStamped"
ODOM = "nav_msgs/msg/Odometry"
STAMPED = "geometry_msgs/msg/TwistStamped"


# --- the hints, without DDS ------------------------------------------------------


def test_a_writer_of_the_awaited_pose_topic_is_said_to_be_seen_but_not_matched() -> None:
    # The node waits on /pose and the graph shows a writer there: it is one
    # whose match failed (no pose arrives), not "no pose-like topic".
    hint = did_you_mean("/pose", POSE, [("/pose", POSE)])
    assert (
        hint == "a writer of /pose (geometry_msgs/msg/PoseStamped) is seen but not matched (its type information, QoS or partition differ?)"
    )
    hint = did_you_mean("/pose", POSE, [("/odom", ODOM), ("/pose", ODOM)])
    assert hint.startswith(
        "a writer of /pose is seen but not matched: it publishes nav_msgs/msg/Odometry, not geometry_msgs/msg/PoseStamped"
    ), hint
    assert "(--pose-type odom?)" in hint and hint.endswith("other pose-like topics here: /odom (nav_msgs/msg/Odometry)"), hint
    # Without a writer of the awaited topic, as before.
    assert did_you_mean("/pose", POSE, []).startswith("no pose-like topic is published on this domain")
    assert did_you_mean("/pose", POSE, [("/odom", ODOM)]).endswith("did you mean --pose-topic /odom with --pose-type odom?")


def test_the_command_hint_names_the_twist_topics_and_says_why_the_awaited_one_is_silent() -> None:
    assert did_you_mean_command("/cmd_vel", []).startswith("no Twist-like topic is published on this domain")
    hint = did_you_mean_command("/cmd_vel", [("/robot1/cmd_vel", TWIST), ("/robot2/cmd_vel", STAMPED)])
    assert hint == (
        "Twist-like topics here: /robot1/cmd_vel (geometry_msgs/msg/Twist), /robot2/cmd_vel (geometry_msgs/msg/TwistStamped); "
        "did you mean --cmd-topic /robot1/cmd_vel?"
    )
    hint = did_you_mean_command("/cmd_vel", [("/robot2/cmd_vel", STAMPED)])
    assert hint.endswith("did you mean --cmd-topic /robot2/cmd_vel (it carries geometry_msgs/msg/TwistStamped: a node without --stamped)?")
    # A node with --stamped on the awaited topic: seen, not matched, and why.
    hint = did_you_mean_command("/cmd_vel", [("/cmd_vel", STAMPED)])
    assert hint == (
        "a writer of /cmd_vel is seen but not matched: it publishes geometry_msgs/msg/TwistStamped, "
        "not geometry_msgs/msg/Twist (a node without --stamped?)"
    )
    assert did_you_mean_command("/cmd_vel", [("/cmd_vel", TWIST)], matched=1) == "1 writer of /cmd_vel matched, sending nothing"
    # A fleet: the other robots' topics are never suggested; no option to name.
    hint = did_you_mean_command("/r2/cmd_vel", [("/r1/cmd_vel", TWIST), ("/r3/cmd_vel", TWIST)], option="", exclude=["/r1/cmd_vel"])
    assert hint == "Twist-like topics here: /r3/cmd_vel (geometry_msgs/msg/Twist); did you mean /r3/cmd_vel?"


def _publication(key: int, topic: str | None, dds_type: str | None, state: int = 16) -> SimpleNamespace:
    """A sample of the built-in publication topic as cyclonedds gives it (a
    writer's end: an invalid sample with its key, state 32 or 64)."""
    info = SimpleNamespace(valid_data=topic is not None, instance_state=state)
    return SimpleNamespace(key=key, topic_name=topic, type_name=dds_type, sample_info=info)


def test_the_graph_forgets_a_topic_once_its_last_writer_is_gone() -> None:
    w = Writers()
    twist = "geometry_msgs::msg::dds_::Twist_"
    w.update(
        [_publication(1, "rt/cmd_vel", twist), _publication(2, "rt/cmd_vel", twist), _publication(3, "rt/r1/delaytrack/command", twist)]
    )
    w.update([_publication(4, "DCPSParticipant", "x")])  # not a ROS topic
    assert w.topics == {"/cmd_vel": TWIST, "/r1/delaytrack/command": TWIST}
    assert w.of_types([TWIST]) == [("/cmd_vel", TWIST)]  # a node's own topic is never suggested
    w.update([_publication(1, None, None, state=32)])
    assert w.of_types([TWIST]) == [("/cmd_vel", TWIST)]  # one writer left
    w.update([_publication(2, None, None, state=64), _publication(9, None, None, state=32)])  # 9: never seen
    assert w.of_types([TWIST]) == []


def test_the_watch_warns_two_seconds_after_the_start_and_the_last_command_and_every_two_seconds() -> None:
    out = io.StringIO()
    console = Console("delaytrack sim-robot: ", stream=out)
    watch = CommandWatch("/cmd_vel", console, lambda: "the hint")
    watch.start(100.0)
    assert watch.check(100.0) is None and watch.check(101.999) is None
    first = watch.check(102.0)
    assert first == "NO COMMAND for 2 s on /cmd_vel (geometry_msgs/msg/Twist) since the start; the hint", first
    assert watch.check(103.9) is None and watch.check(104.0) is not None  # every 2 s
    watch.received(104.5)
    watch.received(105.0)
    assert watch.check(106.9) is None
    assert watch.check(107.0) == "NO COMMAND for 2 s on /cmd_vel (geometry_msgs/msg/Twist) since the last one (2 received); the hint"
    broken = CommandWatch("/x", console, lambda: str(1 / 0), who="/r1: ")
    broken.start(0.0)
    assert (
        broken.check(WAITING_WARN)
        == "/r1: NO COMMAND for 2 s on /x (geometry_msgs/msg/Twist) since the start; the DDS graph cannot be read (ZeroDivisionError)"
    )
    quiet = CommandWatch("/cmd_vel", None, lambda: "the hint")
    quiet.start(0.0)
    assert all(quiet.check(t) is None for t in (2.0, 4.0, 60.0)) and quiet.warnings == 0
    console.close()
    assert out.getvalue().count("delaytrack sim-robot: ") == 4 and watch.warnings == 3, out.getvalue()


# --- over loopback DDS -------------------------------------------------------------


class Lines:
    """A pipe's lines as they come, each with its arrival (monotonic s)."""

    def __init__(self, pipe) -> None:
        self.lines: list[tuple[float, str]] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe) -> None:
        for line in pipe:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def warnings(self, after: float = 0.0) -> list[tuple[float, str]]:
        return [(t, s) for t, s in list(self.lines) if "NO COMMAND" in s and t >= after]

    def wait(self, match, deadline: float, after: float = 0.0, tick=None) -> tuple[float, str] | None:
        """The first warning after ``after`` for which ``match`` holds, waiting until ``deadline``."""
        while time.monotonic() < deadline:
            found = [(t, s) for t, s in self.warnings(after) if match(s)]
            if found:
                return found[0]
            if tick is not None:
                tick()
            time.sleep(0.05)
        return None

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)


def _stop(proc: subprocess.Popen, out: Lines, err: Lines) -> str:
    """Ends a sim-robot started by `start`; its stdout."""
    proc.terminate()
    proc.wait(15)
    out.join(5)
    err.join(5)
    return "\n".join(s for _, s in out.lines)


def _first_pose(participant, topic: str, deadline: float) -> float:
    """When the first pose on ``topic`` arrived (the robot's loop runs)."""
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    reader = DataReader(participant, Topic(participant, dds_topic_name(topic), msgs.PoseStamped), qos=SENSOR_QOS)
    while time.monotonic() < deadline:
        if reader.take(N=10):
            return time.monotonic()
        time.sleep(0.01)
    raise AssertionError(f"no pose on {topic}")


def _writer(participant, topic: str):
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    return DataWriter(participant, Topic(participant, dds_topic_name(topic), msgs.Twist), qos=COMMAND_QOS)


def test_sim_robot_warns_while_no_command_comes_names_the_twist_topics_and_stops_once_commands_come() -> None:
    from cyclonedds.domain import DomainParticipant

    domain = domain_for("sim-robot-console")
    dp = DomainParticipant(domain)
    robot = start(["sim-robot", "--duration", "40"], domain)
    out, err = Lines(robot.stdout), Lines(robot.stderr)
    try:
        ready = _first_pose(dp, "/vrpn_mocap/turtlebot3/pose", time.monotonic() + 20)
        # No node: within 3 s of its start (the first pose comes after it), the topic and type.
        first = err.wait(lambda s: True, ready + 3.0)
        assert first is not None, err.lines
        assert first[1] == (
            "delaytrack sim-robot: NO COMMAND for 2 s on /cmd_vel (geometry_msgs/msg/Twist) since the start; "
            "no Twist-like topic is published on this domain (ROS_DOMAIN_ID, the DDS configuration, is the node running?)"
        ), first
        # Twist on another topic: named, every 2 s while no command comes.
        other = _writer(dp, "/robot1/cmd_vel")
        named = err.wait(lambda s: "did you mean --cmd-topic /robot1/cmd_vel?" in s, first[0] + 5.0, after=first[0] + 0.1)
        assert named is not None, err.lines
        seconds = "4" if named[0] < first[0] + 3.0 else "6"  # the next warning, or the one after when discovery was late
        assert named[1] == (
            f"delaytrack sim-robot: NO COMMAND for {seconds} s on /cmd_vel (geometry_msgs/msg/Twist) since the start; "
            "Twist-like topics here: /robot1/cmd_vel (geometry_msgs/msg/Twist); did you mean --cmd-topic /robot1/cmd_vel?"
        ), named
        gaps = [b - a for (a, _), (b, _) in zip(err.warnings(), err.warnings()[1:], strict=False)]
        assert gaps and all(1.8 < g < 2.5 for g in gaps), gaps
        # Commands on its topic, 20 Hz for 3 s: no warning from the first one on.
        cmd = _writer(dp, "/cmd_vel")
        deadline = time.monotonic() + 5.0
        while not cmd.get_matched_subscriptions() and time.monotonic() < deadline:
            time.sleep(0.01)
        began, sent = time.monotonic(), 0
        while time.monotonic() < began + 3.0:
            cmd.write(msgs.twist(0.05, 0.0))
            other.write(msgs.twist(0.05, 0.0))
            sent += 1
            time.sleep(0.05)
        ended = time.monotonic()
        assert err.warnings(after=began + 0.3) == [], err.lines
        # Then 2 s after the last one it warns again: the writer it hears is silent.
        again = err.wait(lambda s: True, ended + 3.0, after=ended)
        assert again is not None, err.lines
        assert again[0] - ended > 1.5, (again, ended)
        assert "NO COMMAND for 2 s on /cmd_vel (geometry_msgs/msg/Twist) since the last one (" in again[1], again
        assert again[1].endswith(
            "1 writer of /cmd_vel matched, sending nothing; other Twist-like topics here: /robot1/cmd_vel (geometry_msgs/msg/Twist)"
        ), again
    finally:
        stdout = _stop(robot, out, err)
    assert robot.returncode == 0, err.lines
    # Reliable over loopback, each written after the match: every one obeyed.
    assert f"delaytrack sim-robot: {sent} commands, 0 not finite" in stdout, (sent, stdout)


def test_each_robot_of_a_fleet_warns_on_its_own_naming_itself_and_quiet_says_nothing() -> None:
    from cyclonedds.domain import DomainParticipant

    domain = domain_for("sim-fleet-console")
    dp = DomainParticipant(domain)
    writers = [_writer(dp, "/r1/cmd_vel"), _writer(dp, "/r3/cmd_vel")]  # /r3: no robot of the fleet's
    fed = writers[0]
    fleet = start(["sim-robot", "--robot", "r1,0,0,0,0", "--robot", "r2,0,1,0,0", "--duration", "30"], domain)
    quiet = start(["sim-robot", "--quiet", "--cmd-topic", "q/cmd_vel", "--duration", "3"], domain)
    out, err = Lines(fleet.stdout), Lines(fleet.stderr)
    qout, qerr = Lines(quiet.stdout), Lines(quiet.stderr)

    def feed() -> None:
        fed.write(msgs.twist(0.01, 0.0))

    try:
        ready = _first_pose(dp, "/r1/vrpn_mocap/turtlebot3/pose", time.monotonic() + 20)
        warned = err.wait(lambda s: True, ready + 3.0, tick=feed)
        assert warned is not None, err.lines
        # r2 alone, named; the fleet's own r1 never suggested, /r3 is.
        assert warned[1] == (
            "delaytrack sim-robot: /r2: NO COMMAND for 2 s on /r2/cmd_vel (geometry_msgs/msg/Twist) since the start; "
            "Twist-like topics here: /r3/cmd_vel (geometry_msgs/msg/Twist); did you mean /r3/cmd_vel?"
        ), warned
        err.wait(lambda s: False, time.monotonic() + 1.0, tick=feed)  # r1 fed 1 s more
        assert all("/r2: " in s for _, s in err.warnings()), err.lines
        assert quiet.wait(15) == 0
    finally:
        _stop(fleet, out, err)
        if quiet.poll() is None:
            _stop(quiet, qout, qerr)
    qout.join(5)
    qerr.join(5)
    assert fleet.returncode == 0, err.lines
    # --quiet: 3 s without a command and not a word of it.
    assert qerr.warnings() == [] and any("0 commands" in s for _, s in qout.lines), (qout.lines, qerr.lines)
