"""A run watched live in Foxglove, over its WebSocket protocol (no ROS install).

:class:`LiveView` serves one run on ``ws://HOST:PORT`` with the ``foxglove-sdk``
package (a WebSocket server in Rust, on threads of its own). Foxglove opens
it with *Open connection → Foxglove WebSocket*; the layout
``docs/foxglove-live-layout.json`` shows the 3D panel, the plots and the log
(docs/deploying.md, "Live view in Foxglove"). The channels, in Foxglove's
own schemas (protobuf), and one JSON channel for the plots:

==========================  ==========================  =================================================
topic                       schema                      what
==========================  ==========================  =================================================
``/tf``                     ``foxglove.FrameTransform``  the robot's pose, ``world → base_link``
``/pose``                   ``foxglove.PoseInFrame``     the robot's pose (x, y, θ)
``/predicted_pose``         ``foxglove.PoseInFrame``     the chain's prediction of the pose h ahead (10)–(12)
``/reference_pose``         ``foxglove.PoseInFrame``     the desired pose (xd, yd, θd) at the tick
``/reference_path``         ``foxglove.PosesInFrame``    the reference path (sent again to a late client)
``/scene``                  ``foxglove.SceneUpdate``     the footprint, the trail and the path
``/values``                 ``delaytrack.LiveValues``    JSON: tracking error (34), (v, ω), delay estimate
``/log``                    ``foxglove.Log``             the run's log lines
==========================  ==========================  =================================================

The view is read-only: the server advertises no capability (no client
publishing, services or parameters; the SDK answers such a request with
an error status and calls nothing here), and a callback the SDK might
still make is counted in :attr:`LiveView.refused` and ignored. Each client
has a bounded queue (:data:`BACKLOG` messages, the oldest dropped when it is
full), so a slow client loses messages, never the caller's time: a call
encodes its messages once and hands them to the server's queues without
waiting (``bench/live_view_tick.py`` measures it with 0 and 20 clients).
No call raises into its caller: a failure is counted in
:attr:`LiveView.failures`, its first text kept in :attr:`LiveView.last_failure`.

No DDS here: the node, ``sim-robot`` and ``simulate --live`` use it alike.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import math
import socket
import sys
import threading
from collections import deque
from collections.abc import Sequence
from typing import Any

__all__ = [
    "BACKLOG",
    "DEFAULT_HOST",
    "LiveView",
    "LiveViewError",
    "VALUES_SCHEMA",
    "check_address",
    "parse_address",
    "stream",
    "world_prediction",
]

#: The host bound when an address gives only a port.
DEFAULT_HOST = "127.0.0.1"
#: Messages queued per client before the oldest is dropped (the SDK's ``message_backlog_size``).
BACKLOG = 256
#: The scene (footprint and trail) is sent at most this often, s of stamp.
SCENE_PERIOD = 0.1
#: A trail point is kept when the robot moved this far from the last one, m.
TRAIL_STEP = 0.01
#: Trail points kept (the oldest go first): 20 m at :data:`TRAIL_STEP`.
TRAIL_POINTS = 2000
#: The longest :meth:`LiveView.close` waits for the server to stop, s.
CLOSE_WAIT = 2.0
#: The Turtlebot3 Waffle Pi's footprint, length × width × height, m.
FOOTPRINT = (0.281, 0.306, 0.141)

#: The JSON schema of ``/values`` (what Foxglove's Plot panel reads:
#: ``/values.error_x`` and so on).
VALUES_SCHEMA: dict[str, Any] = {
    "title": "delaytrack.LiveValues",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "run time, s (the node: since the first valid pose)"},
        "error_x": {"type": "number", "description": "tracking error e1 (34), m"},
        "error_y": {"type": "number", "description": "tracking error e2 (34), m"},
        "error_theta": {"type": "number", "description": "tracking error e3 (34), rad"},
        "v": {"type": "number", "description": "linear speed command, m/s"},
        "omega": {"type": "number", "description": "angular speed command, rad/s"},
        "delay": {"type": ["number", "null"], "description": "the live delay estimate, s (null: none)"},
    },
    "required": ["t", "error_x", "error_y", "error_theta", "v", "omega", "delay"],
}

_LEVELS = {"debug": "Debug", "info": "Info", "warn": "Warning", "warning": "Warning", "error": "Error", "fatal": "Fatal"}


class _SdkLines(logging.Handler):
    """The SDK's own log lines (a client's bad handshake, a message on an
    unknown channel...), counted and kept from stderr: a client must not be
    able to fill the node's stderr. The last one is kept."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.count = 0
        self.last: str | None = None

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        self.last = record.getMessage()[:200]


#: Every line the foxglove-sdk logged in this process (``SDK_LINES.count``, ``.last``).
SDK_LINES = _SdkLines()


def _quiet_sdk() -> None:
    logger = logging.getLogger("foxglove")
    if SDK_LINES not in logger.handlers:
        logger.addHandler(SDK_LINES)
        logger.propagate = False


class LiveViewError(ValueError):
    """A ``--foxglove`` address that cannot be served: malformed, or its port in use."""


def parse_address(address: str) -> tuple[str, int]:
    """``[HOST:]PORT`` (an IPv6 host in brackets, ``[::1]:8765``) as
    ``(host, port)``; the host defaults to :data:`DEFAULT_HOST`, port 0 asks
    for a free one. Raises :class:`LiveViewError` naming the address."""
    text = address.strip()
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    elif ":" in host:
        raise LiveViewError(f"--foxglove {address!r}: an IPv6 host goes in brackets, [::1]:PORT")
    if sep and not host:
        raise LiveViewError(f"--foxglove {address!r}: no host before the ':' (give PORT alone for {DEFAULT_HOST})")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LiveViewError(f"--foxglove {address!r}: expected [HOST:]PORT with PORT in 0..65535")
    if any(c.isspace() for c in host):
        raise LiveViewError(f"--foxglove {address!r}: the host holds a space")
    return host, int(port_text)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_address(address: str) -> tuple[str, int]:
    """:func:`parse_address`, and the port bound and released again, so a
    port in use is refused before anything else starts (the node checks
    before any DDS participant exists). Raises :class:`LiveViewError`."""
    host, port = parse_address(address)
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError) as e:
        raise LiveViewError(f"--foxglove {address}: unknown host {host!r} ({e})") from None
    family, _, _, _, sockaddr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        # As the server binds: a port left in TIME_WAIT is free, a listener's is not.
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(sockaddr)
        except OSError as e:
            raise LiveViewError(f"--foxglove {address}: cannot bind {host} port {port}: {e.strerror or e}") from None
    return host, port


def _quaternion(theta: float) -> Any:
    from foxglove.messages import Quaternion

    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def _timestamp(stamp: float) -> Any:
    from foxglove.messages import Timestamp

    return Timestamp.from_epoch_secs(stamp)


class _Listener:
    """The SDK's server listener (every callback of its ``ServerListener``):
    subscriptions to the path are answered with the path; anything a
    client sends is counted and ignored."""

    def __init__(self, view: LiveView):
        self._view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:  # noqa: ARG002 - the SDK's API
        self._view._subscribed(channel.topic)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:  # noqa: ARG002
        return None

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:  # noqa: ARG002
        return None

    def on_parameters_subscribe(self, param_names: list[str]) -> None:  # noqa: ARG002
        return None

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:  # noqa: ARG002
        return None

    def on_connection_graph_subscribe(self) -> None:
        return None

    def on_connection_graph_unsubscribe(self) -> None:
        return None

    def on_playback_control_request(self, request: Any) -> None:  # noqa: ARG002
        return None

    def on_client_advertise(self, client: Any, channel: Any) -> None:  # noqa: ARG002
        self._view.refused += 1

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:  # noqa: ARG002
        self._view.refused += 1

    def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:  # noqa: ARG002
        self._view.refused += 1
        return []

    def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:  # noqa: ARG002
        self._view.refused += 1
        return []


class LiveView:
    """One run served to Foxglove on ``address`` (``[HOST:]PORT``).

    ``name`` is the server's name as Foxglove shows it; ``frame`` the world
    frame of every pose (the robot's frame is ``base_link``). Raises
    :class:`LiveViewError` (a ``ValueError``) naming the address when it is
    malformed or its port is in use; binding a host other than loopback
    prints one warning on stderr (the stream is not authenticated).
    Each view has its own SDK context: several views (robots) in one
    process each serve their own port.
    """

    def __init__(self, address: str, name: str = "delaytrack", frame: str = "world") -> None:
        host, port = check_address(address)
        try:
            import foxglove
            from foxglove import channels
        except ImportError as e:
            raise LiveViewError(
                f"--foxglove {address}: the live view needs foxglove-sdk (pip install 'foxglove-sdk>=0.30,<0.31'): {e}"
            ) from None
        self.address = address
        self.frame = frame or "world"
        #: Calls that failed (never raised into the caller).
        self.failures = 0
        self.last_failure: str | None = None
        #: Client requests refused (advertise, publish, parameters).
        self.refused = 0
        #: Late subscriptions answered with the path.
        self.resent = 0
        #: Subscriptions seen, every client and channel.
        self.subscriptions = 0
        self._lock = threading.Lock()
        self._path: tuple[Any, Any, int] | None = None  # PosesInFrame, SceneEntity, log time ns
        self._trail: deque[Any] = deque(maxlen=TRAIL_POINTS)
        self._last_trail: tuple[float, float] | None = None
        self._next_scene = -math.inf
        self._closed = False
        _quiet_sdk()
        # Kept: the channels and the server hold the context weakly.
        self._context = context = foxglove.Context()
        self._tf = channels.FrameTransformChannel("/tf", context=context)
        self._pose = channels.PoseInFrameChannel("/pose", context=context)
        self._predicted = channels.PoseInFrameChannel("/predicted_pose", context=context)
        self._reference = channels.PoseInFrameChannel("/reference_pose", context=context)
        self._path_channel = channels.PosesInFrameChannel("/reference_path", context=context)
        self._scene = channels.SceneUpdateChannel("/scene", context=context)
        self._log = channels.LogChannel("/log", context=context)
        schema = foxglove.Schema(name="delaytrack.LiveValues", encoding="jsonschema", data=json.dumps(VALUES_SCHEMA).encode())
        self._values = foxglove.Channel("/values", schema=schema, message_encoding="json", context=context)
        try:
            self._server = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                capabilities=[],
                server_listener=_Listener(self),
                context=context,
                message_backlog_size=BACKLOG,
            )
        except Exception as e:  # the SDK's bind error (a RuntimeError)
            raise LiveViewError(f"--foxglove {address}: cannot serve {host} port {port}: {' '.join(str(e).split())}") from None
        #: The port served (the one chosen when ``address`` asked for port 0).
        self.port: int = self._server.port
        self.host = host
        if not _is_loopback(host):
            print(
                f"delaytrack: warning: --foxglove {address}: the live view on {host} port {self.port} is not authenticated:"
                " anyone who reaches it sees the run",
                file=sys.stderr,
            )

    # -- the caller's calls (never raise) -----------------------------------

    def _failed(self, error: Exception) -> None:
        self.failures += 1
        if self.last_failure is None:
            self.last_failure = f"{type(error).__name__}: {error}"

    def path(self, xs: Sequence[float], ys: Sequence[float], stamp: float) -> None:
        """The reference path, world frame, m; ``stamp``: wall clock, s.
        Kept and sent again to every client that subscribes later."""
        try:
            from foxglove.messages import Color, LinePrimitive, Point3, Pose, PosesInFrame, SceneEntity, Vector3

            n = min(len(xs), len(ys))
            if n == 0 or self._closed:
                return
            ts = _timestamp(stamp)
            poses, points = [], []
            for k in range(n):
                x, y = float(xs[k]), float(ys[k])
                if not (math.isfinite(x) and math.isfinite(y)):
                    continue
                nx, ny = float(xs[min(k + 1, n - 1)]), float(ys[min(k + 1, n - 1)])
                px, py = float(xs[max(k - 1, 0)]), float(ys[max(k - 1, 0)])
                heading = math.atan2(ny - py, nx - px) if (nx, ny) != (px, py) else 0.0
                poses.append(Pose(position=Vector3(x=x, y=y, z=0.0), orientation=_quaternion(heading)))
                points.append(Point3(x=x, y=y, z=0.0))
            message = PosesInFrame(timestamp=ts, frame_id=self.frame, poses=poses)
            line = LinePrimitive(thickness=0.02, points=points, color=Color(r=0.2, g=0.6, b=1.0, a=1.0))
            entity = SceneEntity(timestamp=ts, frame_id=self.frame, id="path", lines=[line])
            log_time = round(stamp * 1e9)
            with self._lock:
                self._path = (message, entity, log_time)
            self._send_path(message, entity, log_time)
        except Exception as e:
            self._failed(e)

    def sampled_path(self, reference: Any, t0: float, length: float, step: float, stamp: float) -> None:
        """The path ``reference(t)`` → (x, y, θ) (m, m, rad) from ``t0`` over
        ``length`` s every ``step`` s, as :meth:`path`; ``stamp``: wall clock, s."""
        try:
            n = max(1, round(length / step))
            points = [reference(t0 + k * step) for k in range(n + 1)]
            self.path([p[0] for p in points], [p[1] for p in points], stamp)
        except Exception as e:
            self._failed(e)

    def _send_path(self, message: Any, entity: Any, log_time: int) -> None:
        from foxglove.messages import SceneUpdate

        self._path_channel.log(message, log_time=log_time)
        self._scene.log(SceneUpdate(entities=[entity]), log_time=log_time)

    def _subscribed(self, topic: str) -> None:
        """A client subscribed (the SDK's thread): the path at once on the
        path's channels."""
        self.subscriptions += 1
        try:
            if topic not in ("/reference_path", "/scene"):
                return
            with self._lock:
                kept = self._path
            if kept is None or self._closed:
                return
            from foxglove.messages import SceneUpdate

            if topic == "/reference_path":
                self._path_channel.log(kept[0], log_time=kept[2])
            else:
                self._scene.log(SceneUpdate(entities=[kept[1]]), log_time=kept[2])
            self.resent += 1
        except Exception as e:
            self._failed(e)

    def tick(
        self,
        stamp: float,
        pose: tuple[float, float, float],
        predicted: tuple[float, float, float],
        reference: tuple[float, float, float],
        error: tuple[float, float, float],
        command: tuple[float, float],
        delay: float | None,
        t: float | None = None,
    ) -> None:
        """One control tick: ``stamp`` its wall clock time, s; ``pose``,
        ``predicted`` (the pose at stamp + h, (10)–(12)) and ``reference``
        world poses (x, y, θ), m, m, rad; ``error`` the tracking error (34),
        m, m, rad; ``command`` (v, ω), m/s, rad/s; ``delay`` the live delay
        estimate, s (None: none); ``t`` the run's time, s (default: ``stamp``).
        Never blocks: each message is encoded once and queued to each
        client; with no client subscribed to a channel, nothing is built for it."""
        try:
            if self._closed:
                return
            from foxglove.messages import FrameTransform, Pose, PoseInFrame, Vector3

            ts = _timestamp(stamp)
            log_time = round(stamp * 1e9)
            x, y, theta = pose
            if self._tf.has_sinks():
                transform = FrameTransform(
                    timestamp=ts,
                    parent_frame_id=self.frame,
                    child_frame_id="base_link",
                    translation=Vector3(x=x, y=y, z=0.0),
                    rotation=_quaternion(theta),
                )
                self._tf.log(transform, log_time=log_time)
            for channel, value in ((self._pose, pose), (self._predicted, predicted), (self._reference, reference)):
                if channel.has_sinks():
                    p = Pose(position=Vector3(x=value[0], y=value[1], z=0.0), orientation=_quaternion(value[2]))
                    channel.log(PoseInFrame(timestamp=ts, frame_id=self.frame, pose=p), log_time=log_time)
            if self._values.has_sinks():
                values = {
                    "t": stamp if t is None else t,
                    "error_x": error[0],
                    "error_y": error[1],
                    "error_theta": error[2],
                    "v": command[0],
                    "omega": command[1],
                    "delay": delay,
                }
                self._values.log(json.dumps(values, allow_nan=False).encode(), log_time=log_time)
            self._scene_tick(stamp, ts, log_time, x, y)
        except Exception as e:
            self._failed(e)

    def _scene_tick(self, stamp: float, ts: Any, log_time: int, x: float, y: float) -> None:
        from foxglove.messages import Color, CubePrimitive, LinePrimitive, Point3, Pose, SceneEntity, SceneUpdate, Vector3

        last = self._last_trail
        if math.isfinite(x) and math.isfinite(y) and (last is None or math.hypot(x - last[0], y - last[1]) >= TRAIL_STEP):
            self._trail.append(Point3(x=x, y=y, z=0.0))
            self._last_trail = (x, y)
        if stamp < self._next_scene or not self._scene.has_sinks():
            return
        self._next_scene = stamp + SCENE_PERIOD
        length, width, height = FOOTPRINT
        cube = CubePrimitive(
            pose=Pose(position=Vector3(x=0.0, y=0.0, z=height / 2), orientation=_quaternion(0.0)),
            size=Vector3(x=length, y=width, z=height),
            color=Color(r=0.9, g=0.5, b=0.1, a=0.8),
        )
        robot = SceneEntity(timestamp=ts, frame_id="base_link", id="footprint", frame_locked=True, cubes=[cube])
        trail = LinePrimitive(thickness=0.01, points=list(self._trail), color=Color(r=0.9, g=0.5, b=0.1, a=1.0))
        entities = [robot, SceneEntity(timestamp=ts, frame_id=self.frame, id="trail", lines=[trail])]
        self._scene.log(SceneUpdate(entities=entities), log_time=log_time)

    def robot(self, stamp: float, pose: tuple[float, float, float]) -> None:
        """The robot alone (``sim-robot``: no tracker, so no prediction,
        reference or error): ``/tf``, ``/pose`` and the scene's footprint and
        trail; ``stamp``: wall clock, s; ``pose``: world (x, y, θ), m, m, rad."""
        try:
            if self._closed:
                return
            from foxglove.messages import FrameTransform, Pose, PoseInFrame, Vector3

            ts = _timestamp(stamp)
            log_time = round(stamp * 1e9)
            x, y, theta = pose
            if self._tf.has_sinks():
                transform = FrameTransform(
                    timestamp=ts,
                    parent_frame_id=self.frame,
                    child_frame_id="base_link",
                    translation=Vector3(x=x, y=y, z=0.0),
                    rotation=_quaternion(theta),
                )
                self._tf.log(transform, log_time=log_time)
            if self._pose.has_sinks():
                p = Pose(position=Vector3(x=x, y=y, z=0.0), orientation=_quaternion(theta))
                self._pose.log(PoseInFrame(timestamp=ts, frame_id=self.frame, pose=p), log_time=log_time)
            self._scene_tick(stamp, ts, log_time, x, y)
        except Exception as e:
            self._failed(e)

    def log(self, level: str | int, message: str, stamp: float) -> None:
        """A log line (``level``: debug, info, warn, error or fatal, or a
        rcl_interfaces/Log level, 10 to 50); ``stamp``: wall clock, s."""
        try:
            if self._closed or not self._log.has_sinks():
                return
            from foxglove.messages import Log, LogLevel

            if isinstance(level, int):
                level = ("debug", "info", "warn", "error", "fatal")[min(4, max(0, level // 10 - 1))]
            line = Log(
                timestamp=_timestamp(stamp),
                level=getattr(LogLevel, _LEVELS.get(level.lower(), "Unknown")),
                message=message,
                name="delaytrack",
            )
            self._log.log(line, log_time=round(stamp * 1e9))
        except Exception as e:
            self._failed(e)

    def close(self) -> None:
        """Stops the server (idempotent), waiting :data:`CLOSE_WAIT` s at
        most: the SDK's stop waits for every connection, and one that never
        finished its handshake would hold it for ever; then the server is
        left to the process's exit (counted in :attr:`failures`)."""
        if self._closed:
            return
        self._closed = True

        def stop() -> None:
            try:
                self._server.stop()
            except Exception as e:
                self._failed(e)

        stopper = threading.Thread(target=stop, name="live view stop", daemon=True)
        stopper.start()
        stopper.join(CLOSE_WAIT)
        if stopper.is_alive():
            self._failed(TimeoutError(f"the server did not stop within {CLOSE_WAIT:g} s (a client that never finished its handshake)"))


def world_prediction(body: Sequence[float]) -> tuple[float, float, float]:
    """A body-frame prediction ŵn = (xr, yr, θr) (4) as the world pose
    (x, y, θ) it stands for: x = cos θ·xr − sin θ·yr, y = sin θ·xr + cos θ·yr."""
    xr, yr, th = float(body[0]), float(body[1]), float(body[2])
    c, s = math.cos(th), math.sin(th)
    return c * xr - s * yr, s * xr + c * yr, th


#: The most path points ``stream`` sends (the reference thinned to them).
STREAM_PATH_POINTS = 2000


def stream(
    view: LiveView,
    result: Any,
    speed: float = 1.0,
    rate: float = 50.0,
    stop: threading.Event | None = None,
    clock: Any = None,
) -> int:
    """Plays a finished run (:class:`delaytrack.SimulationResult`) on
    ``view`` at real time × ``speed``: one :meth:`LiveView.tick` each
    ``1/rate`` s of run time (``rate`` in Hz, at most one per recorded row),
    stamped with the wall clock it is shown at, ``t`` the run's time (s),
    so ``/values.t`` names the trajectory CSV's row. The whole reference
    path first. Returns the ticks sent; ``stop`` ends it early."""
    import time

    sleep, now = (time.sleep, time.time) if clock is None else clock
    t, pose, command = result.t, result.pose, result.command
    reference, error, prediction = result.reference, result.tracking_error, result.prediction
    delay = float(result.scenario.delay)
    every = max(1, round(1.0 / (rate * float(result.row_step))))
    thin = max(1, math.ceil(len(t) / STREAM_PATH_POINTS))
    start = now()
    view.path(reference[::thin, 0].tolist(), reference[::thin, 1].tolist(), start)
    view.log("info", f"simulate: {result.scenario.name}, {float(t[-1]):g} s at x{speed:g}, h = {delay:g} s", start)
    sent = 0
    for k in range(0, len(t), every):
        if stop is not None and stop.is_set():
            break
        run_time = float(t[k])
        due = start + (run_time - float(t[0])) / speed
        wait = due - now()
        if wait > 0:
            sleep(wait)
        view.tick(
            due,
            (float(pose[k, 0]), float(pose[k, 1]), float(pose[k, 2])),
            world_prediction(prediction[k]),
            (float(reference[k, 0]), float(reference[k, 1]), float(reference[k, 2])),
            (float(error[k, 0]), float(error[k, 1]), float(error[k, 2])),
            (float(command[k, 0]), float(command[k, 1])),
            delay,
            run_time,
        )
        sent += 1
    view.log("info", f"simulate: end of the run, {sent} ticks", now())
    return sent


def layout_json() -> str:
    """Foxglove's layout for the view (``docs/foxglove-live-layout.json`` is
    this text; Layouts → Import from file): the 3D panel in the world frame
    (the scene, the path, the robot's, predicted and reference poses), a
    plot of the tracking error (34), one of the commands (v, ω) and the
    delay estimate, and the log."""

    def series(field: str, label: str) -> dict[str, Any]:
        return {"value": f"/values.{field}", "enabled": True, "timestampMethod": "receiveTime", "label": label}

    def plot(title: str, paths: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "title": title,
            "paths": paths,
            "showXAxisLabels": True,
            "showYAxisLabels": True,
            "showLegend": True,
            "legendDisplay": "floating",
            "showPlotValuesInLegend": True,
            "isSynced": True,
            "xAxisVal": "timestamp",
            "followingViewWidth": 30,
        }

    def arrow(color: str, scale: float) -> dict[str, Any]:
        return {"visible": True, "type": "arrow", "arrowScale": [scale, scale / 5, scale / 5], "color": color}

    three_d = {
        "cameraState": {
            "perspective": False,
            "distance": 3.5,
            "phi": 0.01,
            "thetaOffset": 90,
            "target": [0, 0, 0],
            "targetOffset": [0, 0, 0],
            "targetOrientation": [0, 0, 0, 1],
            "fovy": 45,
            "near": 0.01,
            "far": 5000,
        },
        "followMode": "follow-none",
        "followTf": "world",
        "scene": {"enableStats": False, "transforms": {"showLabel": False, "editable": False}},
        "transforms": {"frame:base_link": {"visible": True}},
        "topics": {
            "/scene": {"visible": True},
            "/reference_path": {"visible": True, "type": "line", "lineWidth": 0.01, "gradient": ["#1e88e5ff", "#1e88e566"]},
            "/reference_pose": arrow("#1e88e5ff", 0.12),
            "/pose": arrow("#f28c28ff", 0.15),
            "/predicted_pose": arrow("#43a047ff", 0.12),
        },
        "layers": {
            "grid": {
                "visible": True,
                "frameLocked": True,
                "label": "Grid",
                "instanceId": "grid",
                "layerId": "foxglove.Grid",
                "size": 4,
                "divisions": 40,
                "lineWidth": 1,
                "color": "#9e9e9e80",
                "position": [0, 0, 0],
                "rotation": [0, 0, 0],
                "order": 1,
            }
        },
    }
    layout = {
        "configById": {
            "3D!live": three_d,
            "Plot!error": plot(
                "tracking error (34): e1, e2 [m], e3 [rad]",
                [series("error_x", "e1 [m]"), series("error_y", "e2 [m]"), series("error_theta", "e3 [rad]")],
            ),
            "Plot!commands": plot("commands: v [m/s], ω [rad/s]", [series("v", "v [m/s]"), series("omega", "ω [rad/s]")]),
            "Plot!delay": plot("delay estimate [s]", [series("delay", "delay [s]")]),
            "RosOut!live": {"searchTerms": [], "minLogLevel": 1, "topicToRender": "/log"},
        },
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row",
            "first": {"direction": "column", "first": "3D!live", "second": "RosOut!live", "splitPercentage": 75},
            "second": {
                "direction": "column",
                "first": "Plot!error",
                "second": {"direction": "column", "first": "Plot!commands", "second": "Plot!delay", "splitPercentage": 50},
                "splitPercentage": 40,
            },
            "splitPercentage": 55,
        },
    }
    return json.dumps(layout, indent=2, ensure_ascii=False) + "\n"
