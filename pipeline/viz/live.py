"""Live Rerun: a replay (or a running simulation) streamed batch by batch to a viewer while it is computed.

:class:`LiveTargets` says where to (frozen, checked where it is built); :meth:`LiveViewer.open` makes the connection
before any frame is computed (so ``--serve-web`` can print its address first); :class:`LiveWriter` sends the same
entities, timeline and layout as the ``.rrd`` (:class:`~pipeline.viz.rerun.RecordingWriter`), flushing each batch to
the viewer as soon as it is sent.

- ``connect``: a running viewer's gRPC proxy (``rerun+http://HOST:PORT/proxy``; default the local viewer's,
  :data:`DEFAULT_URL`), on this machine or another;
- ``spawn``: start the viewer bundled with rerun-sdk on ``grpc_port`` (or connect to one already there), then
  stream into it: no file needed;
- ``serve_web``: host a gRPC server on ``grpc_port`` and a web viewer on ``web_port`` in this process, for a
  headless machine: :attr:`LiveViewer.web_url` is what to open in a browser (the server keeps every message for
  late viewers, up to ``server_memory_limit``).

A viewer that cannot be reached, or that goes away while streaming, is a :class:`~pipeline.errors.ViewerWarning`
naming the address (one line from the CLI); the replay's other outputs are written as usual.
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import time
import urllib.parse
import uuid
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from ..errors import FbidError, InputError, ViewerWarning
from ..io.schema import LogHeader
from ..io.source import LogContext
from . import DEFAULT_GRPC_PORT, DEFAULT_URL, DEFAULT_WEB_PORT
from .rerun import DEFAULT_FORCE_SCALE_M_PER_N, RecordingWriter

__all__ = ["DEFAULT_GRPC_PORT", "DEFAULT_URL", "DEFAULT_WEB_PORT", "LiveTargets", "LiveViewer", "LiveWriter",
           "bundled_viewer"]

_SCHEMES = {"rerun": 80, "rerun+http": 80, "rerun+https": 443}
CONNECT_TIMEOUT_S = 2.0  # how long a viewer may take to accept the connection
SPAWN_TIMEOUT_S = 15.0  # how long a started viewer may take to listen
FLUSH_TIMEOUT_S = 30.0  # how long one batch may take to reach the viewer before it counts as gone


def _check_url(url: str) -> tuple[str, int]:
    """(host, port) of a viewer URL; :class:`InputError` naming what is wrong."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in _SCHEMES or parts.path != "/proxy" or not parts.hostname:
        raise InputError(f"--connect {url!r}: a Rerun viewer URL is rerun+http://HOST:PORT/proxy (also rerun:// or "
                         f"rerun+https://), e.g. {DEFAULT_URL}")
    try:
        port = parts.port or _SCHEMES[parts.scheme]
    except ValueError as err:
        raise InputError(f"--connect {url!r}: {err}") from None
    return parts.hostname, port


def _port(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 < value < 65536:
        raise InputError(f"{name} must be a port number in 1..65535, got {value!r}")
    return value


def bundled_viewer() -> str:
    """The Rerun viewer binary of the installed rerun-sdk (``rerun_cli/rerun``), whatever the PATH."""
    import rerun_cli  # the package of the binary (rerun-sdk's dependency)

    path = Path(rerun_cli.__file__).parent / "rerun"
    if not path.is_file():
        raise FbidError("the Rerun viewer of rerun-sdk is not installed (no rerun_cli/rerun); pip install rerun-sdk")
    return str(path)


@dataclass(frozen=True)
class LiveTargets:
    """Where to stream (any combination): ``connect`` (a viewer URL), ``spawn``, ``serve_web``; ports for the
    spawned viewer or the served one; ``viewer``: the binary ``spawn`` starts (default :func:`bundled_viewer`)."""

    connect: str | None = None
    spawn: bool = False
    serve_web: bool = False
    grpc_port: int = DEFAULT_GRPC_PORT
    web_port: int = DEFAULT_WEB_PORT
    viewer: str | None = None
    server_memory_limit: str = "2GiB"

    def __post_init__(self) -> None:
        if self.connect is not None:
            _check_url(self.connect)
        _port("--grpc-port", self.grpc_port)
        _port("--web-port", self.web_port)
        if self.spawn and self.serve_web:
            raise InputError("--spawn and --serve-web both host the viewer's port; choose one (--connect adds a "
                             "viewer that runs elsewhere)")

    @property
    def any(self) -> bool:
        return self.connect is not None or self.spawn or self.serve_web


def _reachable(host: str, port: int, timeout_s: float) -> str | None:
    """None if something accepts TCP connections at ``host:port``, else why not (for the warning)."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return None
    except OSError as err:
        return err.strerror or type(err).__name__


@contextlib.contextmanager
def _errors(what: str) -> Iterator[None]:
    """What Rerun raises while setting up (a port in use) as one line."""
    try:
        yield
    except (RuntimeError, OSError, ValueError) as err:
        raise FbidError(f"could not {what}: {err}") from err


def _spawn(targets: LiveTargets) -> str | None:
    """Start the viewer on ``grpc_port`` (unless one listens there already); its URL, or None if it exited (a
    :class:`ViewerWarning` says so: a viewer without a display exits at once). Its own output is discarded."""
    url = f"rerun+http://127.0.0.1:{targets.grpc_port}/proxy"
    if _reachable("127.0.0.1", targets.grpc_port, CONNECT_TIMEOUT_S) is None:
        return url  # a viewer is there: stream into it
    viewer = targets.viewer or bundled_viewer()
    try:
        proc = subprocess.Popen([viewer, "--port", str(targets.grpc_port), "--hide-welcome-screen",
                                 "--expect-data-soon"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError as err:
        raise FbidError(f"could not start the Rerun viewer {viewer!r}: {err.strerror or err}") from err
    deadline = time.monotonic() + SPAWN_TIMEOUT_S
    while time.monotonic() < deadline:
        if _reachable("127.0.0.1", targets.grpc_port, CONNECT_TIMEOUT_S) is None:
            return url
        code = proc.poll()
        if code is not None:
            warnings.warn(f"the Rerun viewer {viewer!r} exited at once (code {code}; no display? --serve-web serves a "
                          "web viewer instead); not streaming to it, the other outputs are written", ViewerWarning,
                          stacklevel=3)
            return None
        time.sleep(0.05)
    return url


class LiveViewer:
    """An open live target: a Rerun recording stream connected to (or serving) viewers. Build with :meth:`open`.

    ``url``: the gRPC address viewers read from; ``web_url``: the page to open (``serve_web``); ``recording_id``:
    shared with the ``.rrd`` of the same run, so both are the same recording; ``alive``: False once the viewer went
    away (the stream then stops; a :class:`ViewerWarning` said so).
    """

    def __init__(self, recording: rr.RecordingStream, recording_id: str, urls: list[str], web_url: str | None,
                 serving: bool) -> None:
        self.recording, self.recording_id = recording, recording_id
        self.urls, self.web_url, self.serving = urls, web_url, serving
        self.alive = True

    @property
    def url(self) -> str:
        return ", ".join(self.urls)

    @classmethod
    def open(cls, targets: LiveTargets, *, application_id: str = "fbid",
             recording_id: str | None = None) -> LiveViewer | None:
        """Serve, start or connect to the viewers of ``targets``; None (after a :class:`ViewerWarning` naming each
        address) if none can be reached. Returns before any data is sent."""
        if not targets.any:
            return None
        recording_id = recording_id or str(uuid.uuid4())
        rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
        if not rr.is_enabled(recording=rec):
            warnings.warn("Rerun logging is disabled in this process (environment RERUN=off?); not streaming",
                          ViewerWarning, stacklevel=2)
            return None
        sinks: list[Any] = []
        urls: list[str] = []
        server = None
        if targets.serve_web:
            server = rr.GrpcServerSink(port=targets.grpc_port, server_memory_limit=targets.server_memory_limit)
            sinks.append(server)
            urls.append(f"rerun+http://127.0.0.1:{targets.grpc_port}/proxy")
        clients = [] if targets.connect is None else [targets.connect]
        spawned = _spawn(targets) if targets.spawn else None
        if spawned is not None:
            clients.insert(0, spawned)
        for url in clients:
            why = _reachable(*_check_url(url), CONNECT_TIMEOUT_S)
            if why is not None:
                warnings.warn(f"no Rerun viewer at {url} ({why}); not streaming there (start one with 'rerun', or "
                              "use --spawn or --serve-web); the other outputs are written", ViewerWarning, stacklevel=2)
                continue
            sinks.append(rr.GrpcSink(url))
            urls.append(url)
        if not sinks:
            return None
        with _errors(f"stream to {', '.join(urls)}"):
            rec.set_sinks(*sinks)
        web_url = None
        if server is not None:
            with _errors(f"serve the web viewer on port {targets.web_port}"):
                rr.serve_web_viewer(web_port=targets.web_port, open_browser=False, connect_to=urls[0])
            web_url = f"http://127.0.0.1:{targets.web_port}/?url={urllib.parse.quote(urls[0], safe='')}"
        return cls(rec, recording_id, urls, web_url, server is not None)

    def flush(self) -> None:
        """Wait until what was sent reached the viewer; a viewer gone is a :class:`ViewerWarning`, and the end of
        streaming (``alive`` False)."""
        if not self.alive:
            return
        try:
            self.recording.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except (RuntimeError, OSError) as err:
            self.alive = False
            warnings.warn(f"the Rerun viewer at {self.url} stopped receiving ({err}); live streaming ended, the other "
                          "outputs are written", ViewerWarning, stacklevel=2)
            self.recording.disconnect()  # drops what could not be sent

    def close(self) -> None:
        """Flush and disconnect (a served viewer stays until :meth:`shutdown`: the caller keeps the process up)."""
        self.flush()
        if not self.serving:
            self.shutdown()

    def shutdown(self) -> None:
        if self.alive:
            self.recording.disconnect()
        self.alive = False


class LiveWriter(RecordingWriter):
    """A :class:`~pipeline.viz.rerun.RecordingWriter` into a :class:`LiveViewer`: each batch flushed to the viewer
    when sent; the layout sent as the viewer's default blueprint with the first batch."""

    def __init__(self, viewer: LiveViewer, header: LogHeader | LogContext, *,
                 force_scale_m_per_N: float = DEFAULT_FORCE_SCALE_M_PER_N) -> None:
        self.viewer = viewer
        super().__init__(header, recording_id=viewer.recording_id, force_scale_m_per_N=force_scale_m_per_N)

    def _open(self, blueprint: rrb.Blueprint) -> rr.RecordingStream:
        rec = self.viewer.recording
        rec.send_blueprint(blueprint, make_active=True, make_default=True)
        return rec

    def _sent(self) -> None:
        self.viewer.flush()

    def add_series(self, t_ns: Any, q: Any, series: list[Any], truth_positions: Any = None,
                   truth_forces: Any = None) -> None:
        if self.viewer.alive:  # a viewer gone: nothing more is sent (it would pile up in memory)
            super().add_series(t_ns, q, series, truth_positions, truth_forces)

    def send_events(self, events: Iterable[Any]) -> None:
        if self.viewer.alive:
            super().send_events(events)

    def close(self, events: Iterable[Any] = ()) -> None:
        try:
            self.send_events(events)
            self.viewer.close()
        finally:
            self._rec = None
            self._tmp.cleanup()

    def abort(self) -> None:
        self._rec = None  # the stream belongs to the viewer: what reached it stays
        self.viewer.close()
        self._tmp.cleanup()
