"""The live view in Foxglove (delaytrack.live_view), watched by Foxglove's own
WebSocket client (@foxglove/ws-protocol in Node.js, tests/foxglove_client:
`make foxglove-client` installs it): every advertised channel decoded by its
schema, the streamed pose against the run's own record, the message rate, a
late client, a client that tries to write, several views, the refusals of
the command line. Every server binds 127.0.0.1."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dds_domains import domain_for
from delaytrack import live_view
from delaytrack.live_view import LiveView, LiveViewError, check_address, parse_address

ROOT = Path(__file__).resolve().parent.parent
CLIENT = ROOT / "tests" / "foxglove_client"
LOOPBACK = ROOT / "dds" / "loopback.xml"
EXE = [sys.executable, "-m", "delaytrack.cli"]
TOPICS = {
    "/tf": "foxglove.FrameTransform",
    "/pose": "foxglove.PoseInFrame",
    "/predicted_pose": "foxglove.PoseInFrame",
    "/reference_pose": "foxglove.PoseInFrame",
    "/reference_path": "foxglove.PosesInFrame",
    "/scene": "foxglove.SceneUpdate",
    "/values": "delaytrack.LiveValues",
    "/log": "foxglove.Log",
}


def env(domain: int) -> dict[str, str]:
    e = dict(os.environ)
    e["CYCLONEDDS_URI"] = f"file://{LOOPBACK}"
    e["ROS_DOMAIN_ID"] = str(domain)
    return e


def watch(port: int, seconds: float, out: Path, hostile: bool = False) -> subprocess.Popen:
    """Foxglove's client on ws://127.0.0.1:PORT for `seconds`, its findings to `out`."""
    assert (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir(), "run `make foxglove-client` (npm ci in tests/foxglove_client)"
    spec = {"url": f"ws://127.0.0.1:{port}", "seconds": seconds, "out": str(out), "hostile": hostile}
    return subprocess.Popen(
        ["node", str(CLIENT / "watch.cjs"), json.dumps(spec)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def result_of(client: subprocess.Popen, out: Path, timeout: float = 30) -> dict:
    _, err = client.communicate(timeout=timeout)
    assert client.returncode == 0, err
    seen = json.loads(out.read_text())
    for messages in seen["messages"].values():
        for m in messages:
            m["timestamp"] = int(m["timestamp"])  # ns, sent as text (a JavaScript number keeps 53 bits)
    return seen


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_subscribed(view: LiveView, topics: tuple[str, ...] = ("/pose", "/values"), timeout: float = 10.0) -> None:
    """Until the client has subscribed to `topics` (the view sends nothing for a channel without one)."""
    channels = {
        "/pose": view._pose,
        "/values": view._values,
        "/reference_path": view._path_channel,
        "/scene": view._scene,
        "/log": view._log,
    }
    deadline = time.monotonic() + timeout
    while not all(channels[t].has_sinks() for t in topics):
        assert time.monotonic() < deadline, f"no subscription to {topics} in {timeout} s"
        time.sleep(0.02)


def run_ticks(view: LiveView, seconds: float, rate: float = 50.0) -> list[tuple[float, tuple[float, float, float]]]:
    """Ticks at `rate` Hz for `seconds`: a robot on a unit circle; returns (stamp, pose) of each."""
    sent = []
    t0 = time.time()
    k = 0
    while (now := time.time()) - t0 < seconds:
        t = k / rate
        pose = (math.cos(t), math.sin(t), t + math.pi / 2)
        view.tick(now, pose, pose, (1.0, 0.0, math.pi / 2), (0.01, -0.02, 0.03), (0.2, 0.2), 0.12 if k % 2 else None, t)
        sent.append((now, pose))
        k += 1
        time.sleep(max(0.0, t0 + k / rate - time.time()))
    return sent


# -- addresses ----------------------------------------------------------------


def test_addresses_default_to_loopback_and_malformed_ones_are_refused_by_name():
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:8765") == ("::1", 8765)
    assert parse_address("localhost:0") == ("localhost", 0)
    for bad in ("", "http", ":8765", "127.0.0.1:", "127.0.0.1:65536", "1.2.3.4:-1", "::1:8765", "host name:80", "8765.5"):
        with pytest.raises(LiveViewError, match="--foxglove"):
            parse_address(bad)
    assert issubclass(LiveViewError, ValueError)


def test_a_port_in_use_is_refused_naming_the_address():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LiveViewError, match=f"127.0.0.1:{port}: cannot bind"):
            check_address(f"127.0.0.1:{port}")
        with pytest.raises(LiveViewError, match=f"--foxglove {port}: cannot bind"):
            LiveView(str(port))


def test_a_second_view_on_a_served_port_is_refused():
    view = LiveView("127.0.0.1:0")
    try:
        with pytest.raises(LiveViewError, match=str(view.port)):
            LiveView(f"127.0.0.1:{view.port}")
    finally:
        view.close()


def test_binding_beyond_loopback_warns_that_the_stream_is_unauthenticated(capsys, monkeypatch):
    # The tests bind 127.0.0.1 only: the warning's rule is checked as it
    # stands, and its line by making 127.0.0.1 count as another interface.
    assert live_view._is_loopback("127.0.0.1") and live_view._is_loopback("::1") and live_view._is_loopback("localhost")
    assert not live_view._is_loopback("0.0.0.0") and not live_view._is_loopback("192.168.1.10")
    LiveView("127.0.0.1:0").close()
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(live_view, "_is_loopback", lambda host: False)
    view = LiveView("127.0.0.1:0")
    view.close()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning" in err and "not authenticated" in err and f"port {view.port}" in err


@pytest.mark.parametrize("command", ["node", "sim-robot", "simulate"])
def test_the_command_line_refuses_a_port_in_use_in_one_line_before_starting(command, tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        args = {
            "node": ["node", "--scenario", str(ROOT / "scenarios" / "turtlebot3.toml"), "--foxglove", str(port), "--duration", "1"],
            "sim-robot": ["sim-robot", "--foxglove", f"127.0.0.1:{port}", "--duration", "1"],
            "simulate": ["simulate", str(ROOT / "scenarios" / "paper.toml"), "--out", str(tmp_path), "--live", "--foxglove", str(port)],
        }[command]
        p = subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=60, env=env(domain_for(f"in-use-{command}")))
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and f"{port}: cannot bind" in p.stderr, p.stderr
    assert p.stdout == ""  # the simulate did not run: no trajectory written
    assert not (tmp_path / "trajectory.csv").exists()


def test_the_command_line_refuses_a_malformed_address():
    p = subprocess.run([*EXE, "sim-robot", "--foxglove", "localhost:http"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--foxglove" in p.stderr and "PORT" in p.stderr, p.stderr


# -- what a client sees -------------------------------------------------------


def test_foxglove_client_decodes_every_channel_and_the_values_are_the_ticks(tmp_path):
    view = LiveView("127.0.0.1:0", name="robot1")
    out = tmp_path / "seen.json"
    try:
        client = watch(view.port, 3.0, out)
        view.path([0.0, 1.0, 2.0], [0.0, 0.5, 0.0], time.time())
        # The client subscribes channel by channel; a log line sent before
        # its /log subscription is (rightly) sent to no one.
        wait_subscribed(view, ("/pose", "/values", "/log"))
        view.log("warn", "a warning", time.time())
        view.log(40, "an error (ROS level)", time.time())
        sent = run_ticks(view, 1.5)
        seen = result_of(client, out)
    finally:
        view.close()
    assert seen["errors"] == [], seen["errors"]
    assert seen["serverInfo"]["name"] == "robot1"
    assert {c["topic"]: c["schemaName"] for c in seen["channels"]} == TOPICS
    assert set(seen["counts"]) == set(TOPICS)  # a message decoded on every channel
    assert view.failures == 0, view.last_failure
    # The streamed poses are the ticks', in order, stamped as sent.
    poses = seen["messages"]["/pose"]
    by_stamp = {round(stamp * 1e9): pose for stamp, pose in sent}
    assert len(poses) >= 0.95 * len(sent)
    for m in poses:
        x, y, theta = by_stamp[m["timestamp"]]
        p, q = m["value"]["pose"]["position"], m["value"]["pose"]["orientation"]
        assert (p["x"], p["y"]) == pytest.approx((x, y), abs=1e-12)
        assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(math.remainder(theta, 2 * math.tau), abs=1e-9)
        assert m["value"]["frame_id"] == "world"
    values = seen["messages"]["/values"]
    assert {v["value"]["delay"] for v in values} == {None, 0.12}
    assert values[0]["value"]["error_y"] == -0.02 and values[0]["value"]["v"] == 0.2
    levels = [m["value"]["level"] for m in seen["messages"]["/log"]]
    assert levels == ["WARNING", "ERROR"]


def test_a_late_client_gets_the_path_at_once_with_no_tick(tmp_path):
    view = LiveView("127.0.0.1:0")
    out = tmp_path / "late.json"
    try:
        xs = [math.cos(k / 10) for k in range(63)]
        ys = [math.sin(k / 10) for k in range(63)]
        view.path(xs, ys, time.time())  # no client yet: nothing is sent now
        time.sleep(0.3)
        client = watch(view.port, 1.5, out)
        seen = result_of(client, out)
    finally:
        view.close()
    assert seen["errors"] == []
    assert seen["counts"].get("/reference_path") == 1 and seen["counts"].get("/scene") == 1
    path = seen["messages"]["/reference_path"][0]["value"]["poses"]
    assert [p["position"]["x"] for p in path] == xs and [p["position"]["y"] for p in path] == ys
    assert seen["first"]["/reference_path"] - seen["started"] < 1.0
    assert view.resent == 2


def test_the_view_is_read_only_a_client_that_writes_is_refused_and_the_ticks_go_on(tmp_path, capfd):
    view = LiveView("127.0.0.1:0")
    lines = live_view.SDK_LINES.count
    out = tmp_path / "hostile.json"
    try:
        client = watch(view.port, 2.5, out, hostile=True)
        wait_subscribed(view)
        sent = run_ticks(view, 1.5)
        seen = result_of(client, out)
    finally:
        view.close()
    assert seen["serverInfo"]["capabilities"] == []  # no publishing, services or parameters
    refusals = [s["message"] for s in seen["statuses"]]
    assert any("clientPublish" in m for m in refusals) and any("parameters" in m for m in refusals), refusals
    assert view.refused == 0  # nothing reached the view's callbacks
    assert seen["errors"] == [] and seen["closed"] is None  # still served, to the end
    assert seen["counts"]["/pose"] >= 0.95 * len(sent)
    # The SDK's complaint about the message on a channel it refused is counted, not printed.
    assert live_view.SDK_LINES.count > lines and "unknown channel" in (live_view.SDK_LINES.last or "")
    assert capfd.readouterr().err == ""


def test_two_views_in_one_process_each_serve_their_own_robot(tmp_path):
    a, b = LiveView("127.0.0.1:0", name="robot_a"), LiveView("127.0.0.1:0", name="robot_b")
    try:
        assert a.port != b.port
        clients = [watch(v.port, 2.0, tmp_path / f"{v.port}.json") for v in (a, b)]
        wait_subscribed(a)
        wait_subscribed(b)
        for k in range(40):
            now = time.time()
            for view, x in ((a, 1.0), (b, -1.0)):
                view.tick(now, (x, float(k), 0.0), (x, 0.0, 0.0), (x, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), None)
            time.sleep(0.02)
        seen = [result_of(c, tmp_path / f"{v.port}.json") for c, v in zip(clients, (a, b), strict=True)]
    finally:
        a.close()
        b.close()
    for s, name, x in ((seen[0], "robot_a", 1.0), (seen[1], "robot_b", -1.0)):
        assert s["serverInfo"]["name"] == name and s["errors"] == []
        assert {m["value"]["pose"]["position"]["x"] for m in s["messages"]["/pose"]} == {x}
        assert len(s["channels"]) == len(TOPICS)


def test_calls_never_raise_into_the_caller_and_are_counted():
    view = LiveView("127.0.0.1:0")
    try:
        view.tick(float("nan"), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), None)
        view.tick(1.0, (0.0,), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), None)  # type: ignore[arg-type]
        view.path(["a"], [0.0], 1.0)  # type: ignore[list-item]
        view.sampled_path(lambda t: 1 / 0, 0.0, 1.0, 0.1, 1.0)
        view.log("warn", "x", float("inf"))  # nobody subscribed to /log: nothing built
        assert view.failures == 4 and view.last_failure is not None
        view.path([], [], 1.0)
        assert view.failures == 4
    finally:
        view.close()
    view.close()  # idempotent
    view.tick(1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), None)
    assert view.failures == 4


HANDSHAKE = (
    b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
    b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
)


def test_clients_that_never_read_or_never_finish_the_handshake_hold_neither_a_tick_nor_close():
    view = LiveView("127.0.0.1:0")
    silent = [socket.create_connection(("127.0.0.1", view.port)) for _ in range(5)]  # no handshake
    stalled = []
    for _ in range(5):  # a handshake, then never a read
        c = socket.create_connection(("127.0.0.1", view.port))
        c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        c.sendall(HANDSHAKE)
        stalled.append(c)
    try:
        time.sleep(0.3)
        took = []
        for k in range(3000):
            start = time.perf_counter()
            view.tick(time.time(), (k * 1e-3, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), None)
            took.append(time.perf_counter() - start)
        took.sort()
        # No client subscribed: each tick builds nothing. Median 8.1 µs back
        # to back (bench/live_view_tick.py); pinned at 100 µs, and the 99th percentile (a shared
        # 2-core machine's preemptions included) at a tenth of the node's
        # default 20 ms period.
        assert took[len(took) // 2] < 1e-4 and took[len(took) * 99 // 100] < 2e-3, (took[len(took) // 2], took[-30])
        start = time.monotonic()
        view.close()
        took = time.monotonic() - start
    finally:
        for c in silent + stalled:
            c.close()
    # A connection that never finished its handshake holds the SDK's stop:
    # close gives up after CLOSE_WAIT and says so.
    assert took < live_view.CLOSE_WAIT + 0.5
    assert view.failures == 1 and "did not stop" in (view.last_failure or "")


def test_world_prediction_inverts_the_body_frame_change_of_coordinates():
    # (4): xr = cos θ x + sin θ y, yr = −sin θ x + cos θ y.
    x, y, th = 0.3, -1.2, 2.0
    body = (math.cos(th) * x + math.sin(th) * y, -math.sin(th) * x + math.cos(th) * y, th)
    assert live_view.world_prediction(body) == pytest.approx((x, y, th), abs=1e-15)


# -- the commands ---------------------------------------------------------------


def test_simulate_live_streams_the_logged_run_at_the_control_rate(tmp_path):
    scenario = tmp_path / "short.toml"
    text = (ROOT / "scenarios" / "paper.toml").read_text().replace("duration = 60.0", "duration = 5.0")
    assert "duration = 5.0" in text
    scenario.write_text(text)
    port = free_port()
    run = subprocess.Popen(
        [*EXE, "simulate", str(scenario), "--out", str(tmp_path / "out"), "--live", "--foxglove", str(port), "--speed", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out = tmp_path / "sim.json"
    try:
        deadline = time.monotonic() + 30
        while run.poll() is None and b"serving" not in (line := run.stdout.readline().encode()):
            assert time.monotonic() < deadline
        assert b"serving" in line, run.stderr.read() if run.stderr else ""
        seen = result_of(watch(port, 2.0, out), out)
        rest, err = run.communicate(timeout=30)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, err
    assert "played 251 ticks live" in rest  # 5 s at 50 Hz, both ends
    assert seen["errors"] == []
    assert {c["topic"] for c in seen["channels"]} == set(TOPICS)
    with (tmp_path / "out" / "trajectory.csv").open() as f:
        rows = {round(float(r["t"]), 6): r for r in csv.DictReader(f)}
    run_time = {m["timestamp"]: m["value"]["t"] for m in seen["messages"]["/values"]}
    poses = seen["messages"]["/pose"]
    assert len(poses) > 50
    # Each pose against the logged row of its tick (named by the /values
    # message of the same stamp: the client subscribes to the channels one
    # after another, so a first pose or two may come before /values does).
    matched = [m for m in poses if m["timestamp"] in run_time]
    assert len(matched) >= len(poses) - 5, (len(matched), len(poses))
    for m in matched:
        row = rows[round(run_time[m["timestamp"]], 6)]
        p = m["value"]["pose"]["position"]
        assert (p["x"], p["y"]) == (float(row["x"]), float(row["y"]))
    # At least the control rate: 50 Hz of run time at x2, 100 messages a wall second.
    stamps = sorted(m["timestamp"] * 1e-9 for m in poses)
    assert (len(stamps) - 1) / (stamps[-1] - stamps[0]) >= 0.95 * 100


def test_the_node_streams_the_poses_it_acts_on_at_its_rate(tmp_path):
    from delaytrack.logs.logdata import flight_rows, load_run

    domain = domain_for("live-node")
    port = free_port()
    log = tmp_path / "run.mcap"
    robot = subprocess.Popen(
        [*EXE, "sim-robot", "--initial-pose", "0.7,0.0,1.5707963267948966", "--duration", "14"],
        env=env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    scenario = ROOT / "scenarios" / "turtlebot3.toml"
    node = subprocess.Popen(
        [
            *EXE,
            "node",
            "--scenario",
            str(scenario),
            "--rate",
            "50",
            "--duration",
            "9",
            "--log",
            str(log),
            "--foxglove",
            str(port),
            "--quiet",
        ],
        env=env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out = tmp_path / "node.json"
    try:
        time.sleep(4.0)
        seen = result_of(watch(port, 3.0, out), out)
        _, err = node.communicate(timeout=40)
    finally:
        for p in (node, robot):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                p.communicate(timeout=20)
    assert node.returncode == 0, err
    assert seen["errors"] == [] and {c["topic"] for c in seen["channels"]} == set(TOPICS)
    assert seen["counts"]["/reference_path"] >= 1  # the preview, at once to a late client
    data = flight_rows(load_run(log))
    logged = {(p["x"], p["y"]) for p in data["/pose"] if p["valid"]}
    poses = seen["messages"]["/pose"]
    streamed = [(m["value"]["pose"]["position"]["x"], m["value"]["pose"]["position"]["y"]) for m in poses]
    assert len(streamed) > 100
    assert all(p in logged for p in streamed)  # each the pose of the log the tick acted on
    # Each tick's reference and error as logged at the same tick time t.
    logged_ticks = {round(r["t"], 6): r for r in data["/tracking_error"]}
    run_time = {m["timestamp"]: m["value"] for m in seen["messages"]["/values"]}
    matched = 0
    for m in poses:
        values = run_time.get(m["timestamp"])
        row = logged_ticks.get(round(values["t"], 6)) if values is not None else None
        if row is not None:
            matched += 1
            assert (values["error_x"], values["error_y"], values["error_theta"]) == pytest.approx(
                (row["e1"], row["e2"], row["e3"]), abs=1e-12
            )
    assert matched >= 0.95 * len(poses)
    stamps = sorted(m["timestamp"] * 1e-9 for m in poses)
    assert (len(stamps) - 1) / (stamps[-1] - stamps[0]) >= 0.9 * 50


def test_the_layout_in_docs_is_the_views_and_names_only_its_topics(repo_root):
    text = (repo_root / "docs" / "foxglove-live-layout.json").read_text(encoding="utf-8")
    assert text == live_view.layout_json()  # docs/deploying.md, "Live view in Foxglove", writes it
    layout = json.loads(text)
    panels = layout["configById"]
    assert {key.split("!")[0] for key in panels} == {"3D", "Plot", "RosOut"}
    named = set(panels["3D!live"]["topics"]) | {panels["RosOut!live"]["topicToRender"]}
    named |= {p["value"].split(".")[0] for key, c in panels.items() if key.startswith("Plot") for p in c["paths"]}
    assert named <= set(TOPICS) and set(TOPICS) - named == {"/tf"}  # /tf: the frames, not a topic setting
    fields = {p["value"].split(".", 1)[1] for key, c in panels.items() if key.startswith("Plot") for p in c["paths"]}
    assert fields == set(live_view.VALUES_SCHEMA["properties"]) - {"t"}

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
