"""``tls-assist serve``: a local HTTP service holding one pipeline per client session (each route its own temporal
state), so the adapters work from agent environments where the core cannot be installed (``client.py``).

Standard library server (``http.server.ThreadingHTTPServer``, JSON, HTTP/1.1 keep-alive), bound to 127.0.0.1
by default. Endpoints (all replies are JSON objects; errors are ``{"error": {"code", "message"}}`` with a 4xx/5xx
status, and the service keeps running):

- ``GET  /health``                       status, version, uptime, sessions, frames served
- ``GET  /v1/sessions``                  the open sessions with their statistics
- ``POST /v1/sessions/<id>``             open a session: ``{"mode": "tls", "overrides": {...}, "config": "x.yaml"}``
                                         (``mode`` one of settings.MODES, passive ones excluded); re-opening with
                                         the same settings keeps its state, with different ones is a 409
- ``POST /v1/sessions/<id>/step``        ``{"frames": {"front": FRAME, "left": FRAME, "right": FRAME}, "source": ""}``
                                         -> the notice record (message, light, sign, parts, view, error, ...)
- ``POST /v1/sessions/<id>/reset``       forget the temporal state (a new route)
- ``GET  /v1/sessions/<id>/stats``       frames, errors, rejected requests, messages, latency (mean/p50/p95/max)
- ``DELETE /v1/sessions/<id>``           end the session

A FRAME is ``{"shape": [h, w, c], "dtype": "uint8", "order": "rgb"|"bgr"|"bgra"|"rgba", "encoding": "raw",
"data": base64}`` (or ``"encoding": "png"``/``"jpeg"`` with the file's bytes in ``data``). Sessions share the
loaded detector models (one inference at a time per model); idle sessions expire.
"""

from __future__ import annotations

import argparse
import base64
import binascii
import dataclasses
import json
import logging
import math
import re
import sys
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from tls_assist.detection import layers
from tls_assist.errors import TlsAssistError
from tls_assist.integrations.core_bridge import build_config, notice_record, rig_record
from tls_assist.integrations.settings import MODES, PASSIVE_MODES
from tls_assist.pipeline import Pipeline
from tls_assist.preprocessing.colour import to_rgb

LOG = logging.getLogger("tls_assist.service")
try:  # the installed distribution's version (the package __init__ is not needed for it)
    from importlib.metadata import version as _version

    __version__ = _version("tls-assist")
except Exception:  # pragma: no cover - not installed
    __version__ = "unknown"
DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
SESSION_ID = re.compile(r"^[A-Za-z0-9._-]{1,128}$")
CHANNELS = {"rgb": 3, "bgr": 3, "bgra": 4, "rgba": 4}
MAX_SIDE = 8192


class RequestError(Exception):
    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


class _LockedDetector:
    """One loaded model shared by sessions: one inference at a time (the backend reuses its buffers), so the
    single-frame and panorama stages over one model share ``lock``."""

    def __init__(self, detector: Any, lock: threading.Lock) -> None:
        self.detector = detector
        self.class_names = getattr(detector, "class_names", ())
        self._lock = lock

    def detect(self, image: np.ndarray):
        with self._lock:
            return self.detector.detect(image)


#: JPEG start-of-frame markers (baseline, progressive, lossless ...): the ones that carry the image size
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def encoded_size(raw: bytes) -> tuple[int, int] | None:
    """(height, width) a PNG or JPEG file declares, read from its header before anything is decoded (a small
    file may declare gigapixels); None when the header does not say."""
    if raw[:8] == b"\x89PNG\r\n\x1a\n" and len(raw) >= 24:
        return int.from_bytes(raw[20:24], "big"), int.from_bytes(raw[16:20], "big")
    i = 2 if raw[:2] == b"\xff\xd8" else len(raw)
    while i + 9 <= len(raw) and raw[i] == 0xFF:
        marker = raw[i + 1]
        if marker in _JPEG_SOF:
            return int.from_bytes(raw[i + 5:i + 7], "big"), int.from_bytes(raw[i + 7:i + 9], "big")
        i += 2 + int.from_bytes(raw[i + 2:i + 4], "big")
    return None


def decode_frame(name: str, obj: Any) -> np.ndarray:
    """A request's frame object -> H x W x 3 uint8 RGB; RequestError (400 bad_frame) naming what is wrong."""
    def bad(text: str) -> RequestError:
        return RequestError(400, "bad_frame", f"frame {name!r}: {text}")

    if not isinstance(obj, Mapping):
        raise bad(f"must be an object with shape, dtype, order and data, got {type(obj).__name__}")
    encoding = obj.get("encoding", "raw")
    if encoding not in ("raw", "png", "jpeg"):
        raise bad(f"encoding must be raw, png or jpeg, got {encoding!r}")
    data = obj.get("data")
    if not isinstance(data, str):
        raise bad("needs 'data': a base64 string")
    try:
        raw = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError):
        raise bad("'data' is not valid base64") from None
    if encoding != "raw":
        declared = encoded_size(raw)
        if declared is not None and not (0 < declared[0] <= MAX_SIDE and 0 < declared[1] <= MAX_SIDE):
            raise bad(f"the {encoding.upper()} image is {declared[0]} x {declared[1]}; sides 1..{MAX_SIDE} are taken")
        image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise bad(f"'data' is not a decodable {encoding.upper()} image")
        if max(image.shape[:2]) > MAX_SIDE:  # a header the check above could not read
            raise bad(f"the {encoding.upper()} image is {image.shape[0]} x {image.shape[1]}; sides 1..{MAX_SIDE} "
                      "are taken")
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    shape = obj.get("shape")
    if (not isinstance(shape, list) or len(shape) != 3
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in shape)):
        raise bad(f"'shape' must be [height, width, channels] (integers), got {shape!r}")
    height, width, channels = shape
    if not (0 < height <= MAX_SIDE and 0 < width <= MAX_SIDE) or channels not in (3, 4):
        raise bad(f"'shape' {shape} is out of range (sides 1..{MAX_SIDE}, 3 or 4 channels)")
    if obj.get("dtype", "uint8") != "uint8":
        raise bad(f"'dtype' must be uint8, got {obj.get('dtype')!r}")
    order = obj.get("order")
    if order not in CHANNELS:
        raise bad(f"'order' must be one of {', '.join(CHANNELS)}, got {order!r}")
    if CHANNELS[order] != channels:
        raise bad(f"'order' {order} has {CHANNELS[order]} channels but 'shape' says {channels}")
    if len(raw) != height * width * channels:
        raise bad(f"'data' holds {len(raw)} bytes; shape {shape} needs {height * width * channels}")
    return to_rgb(np.frombuffer(raw, np.uint8).reshape(height, width, channels), order)


class Session:
    def __init__(self, session_id: str, mode: str, overrides: dict, config_path: str, pipeline: Pipeline) -> None:
        self.id, self.mode, self.overrides, self.config_path = session_id, mode, overrides, config_path
        self.pipeline = pipeline
        self.lock = threading.Lock()
        self.created = self.last_used = time.monotonic()
        self.frames = self.errors = self.rejected = self.messages = self.resets = 0
        self.latencies: deque[float] = deque(maxlen=2000)

    def stats(self) -> dict[str, Any]:
        lat = sorted(self.latencies)

        def pct(q: float) -> float | None:
            return round(lat[min(len(lat) - 1, int(q * len(lat)))], 2) if lat else None

        return {
            "session": self.id, "mode": self.mode, "overrides": self.overrides, "config": self.config_path,
            "frames": self.frames, "errors": self.errors, "rejected": self.rejected, "messages": self.messages,
            "resets": self.resets,
            "latency_ms": {"mean": round(sum(lat) / len(lat), 2) if lat else None, "p50": pct(0.5),
                           "p95": pct(0.95), "max": round(lat[-1], 2) if lat else None,
                           "last": round(self.latencies[-1], 2) if lat else None},
            "age_s": round(time.monotonic() - self.created, 1),
            "idle_s": round(time.monotonic() - self.last_used, 1),
        }


class ServiceState:
    """Sessions and shared detectors; every method raises RequestError for a request that cannot be served."""

    def __init__(self, config_path: str | None = None, default_mode: str = "tls",
                 detectors: Mapping[str, Any] | None = None, max_sessions: int = 64,
                 idle_timeout_s: float = 900.0, max_body_bytes: int = 64 << 20) -> None:
        self.config_path = config_path or ""
        self.default_mode = default_mode
        self.injected = dict(detectors) if detectors is not None else None
        self.max_sessions = max_sessions
        self.idle_timeout_s = idle_timeout_s
        self.max_body_bytes = max_body_bytes
        self.sessions: dict[str, Session] = {}
        self.started = time.monotonic()
        self.frames = 0
        self._lock = threading.Lock()
        self._detectors: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {}  # single-frame, panorama stages

    # --- sessions --------------------------------------------------------------------------------------------

    def _pipeline(self, mode: str, overrides: dict, config_path: str, asked: bool = False) -> Pipeline:
        """``asked``: the request named the overrides or config, so a model they name that cannot load is the
        request's mistake (400), not the service's (500)."""
        try:
            config = build_config(mode, overrides, config_path or None, "rgb")
        except TlsAssistError as exc:
            raise RequestError(400, "bad_config", str(exc)) from None
        if self.injected is not None:
            pipeline = Pipeline(config, detectors=self.injected)
            pipeline.warm_up(detectors=False)
            return pipeline
        # multi_view too: the panorama's stages may run another build of the model (detection.int8)
        key = json.dumps([dataclasses.asdict(config.detection), config.lights.enabled, config.signs.enabled,
                          config.preprocessing.multi_view], sort_keys=True)
        with self._lock:
            shared = self._detectors.get(key)
            if shared is None:
                try:
                    pipeline = Pipeline(config)
                except TlsAssistError as exc:
                    raise RequestError(400 if asked else 500, "model_error", str(exc)) from None
                wrappers: dict[int, _LockedDetector] = {}
                locks: dict[int, threading.Lock] = {}

                def locked(detectors: Mapping[str, Any]) -> dict[str, Any]:
                    return {family: wrappers.setdefault(id(det), _LockedDetector(det, locks.setdefault(
                        id(layers(det)[-1]), threading.Lock()))) for family, det in detectors.items()}

                shared = locked(pipeline.detectors), locked(pipeline.panorama_detectors)
                self._detectors[key] = shared
        pipeline = Pipeline(config, detectors=shared[0], panorama_detectors=shared[1])
        pipeline.warm_up(detectors=False)  # at open, so the route's first step does not build the stitch maps
        return pipeline

    def _expire(self) -> None:
        now = time.monotonic()
        with self._lock:
            for sid in [s.id for s in self.sessions.values() if now - s.last_used > self.idle_timeout_s]:
                LOG.info("session %s expired after %.0f s idle", sid, now - self.sessions[sid].last_used)
                del self.sessions[sid]

    def get(self, session_id: str) -> Session:
        with self._lock:
            session = self.sessions.get(session_id)
        if session is None:
            raise RequestError(404, "unknown_session",
                               f"no session {session_id!r}; open it with POST /v1/sessions/{session_id}")
        return session

    def open(self, session_id: str, body: Mapping[str, Any]) -> dict[str, Any]:
        self._expire()
        mode = body.get("mode", self.default_mode)
        if not isinstance(mode, str) or mode not in MODES or mode in PASSIVE_MODES:
            active = [m for m in MODES if m not in PASSIVE_MODES]
            raise RequestError(400, "bad_request", f"'mode' must be one of {', '.join(active)}, got {mode!r}")
        overrides = body.get("overrides", {}) or {}
        if not isinstance(overrides, Mapping) or not all(isinstance(k, str) for k in overrides):
            raise RequestError(400, "bad_request", "'overrides' must be an object of dotted config keys")
        config_path = body.get("config", "") or self.config_path
        if not isinstance(config_path, str):
            raise RequestError(400, "bad_request", "'config' must be a path string")
        overrides = dict(overrides)
        with self._lock:
            existing = self.sessions.get(session_id)
        if existing is not None:
            if (existing.mode, existing.overrides, existing.config_path) != (mode, overrides, config_path):
                raise RequestError(409, "session_conflict",
                                   f"session {session_id!r} is open with mode {existing.mode} and other settings; "
                                   "DELETE it first or use another session id")
            existing.last_used = time.monotonic()
            return {"session": session_id, "created": False, "mode": mode,
                    "rig": rig_record(existing.pipeline.config)}
        with self._lock:
            if len(self.sessions) >= self.max_sessions:
                raise RequestError(503, "too_many_sessions",
                                   f"{len(self.sessions)} sessions are open (limit {self.max_sessions}); "
                                   "close some (DELETE) or wait for idle ones to expire")
        pipeline = self._pipeline(mode, overrides, config_path, asked=bool(overrides or body.get("config")))
        with self._lock:
            self.sessions[session_id] = Session(session_id, mode, overrides, config_path, pipeline)
        LOG.info("session %s opened (mode %s, overrides %s)", session_id, mode, overrides or "none")
        return {"session": session_id, "created": True, "mode": mode, "rig": rig_record(pipeline.config)}

    def step(self, session_id: str, body: Mapping[str, Any]) -> dict[str, Any]:
        session = self.get(session_id)
        start = time.perf_counter()
        try:
            frames = body.get("frames")
            if not isinstance(frames, Mapping) or frames.get("front") is None:
                raise RequestError(400, "bad_request", "'frames' must be an object with at least 'front' "
                                                       "(and optionally 'left' and 'right')")
            unknown = sorted(set(frames) - {"front", "left", "right"})
            if unknown:
                raise RequestError(400, "bad_request", f"unknown view(s) {', '.join(unknown)}; "
                                                       "expected front, left, right")
            views = {name: decode_frame(name, frames[name]) for name in frames if frames[name] is not None}
            source = body.get("source", "")
            if not isinstance(source, str):
                raise RequestError(400, "bad_request", "'source' must be a string")
        except RequestError:
            session.rejected += 1
            session.errors += 1
            raise
        with session.lock:
            session.last_used = time.monotonic()
            try:
                result = session.pipeline.step(views["front"], views.get("left"), views.get("right"),
                                               source=source)
            except Exception as exc:  # a detector failure: counted and answered, the service goes on
                session.errors += 1
                LOG.exception("session %s: pipeline failed", session_id)
                raise RequestError(500, "pipeline_error", f"{type(exc).__name__}: {exc}") from None
            record = notice_record(result, session.pipeline.config)
            latency = (time.perf_counter() - start) * 1000.0
            session.frames += 1
            session.latencies.append(latency)
            if result.error:
                session.errors += 1
            if result.message:
                session.messages += 1
        with self._lock:
            self.frames += 1
        record["session"] = session_id
        record["latency_ms"] = round(latency, 3)
        return record

    def reset(self, session_id: str) -> dict[str, Any]:
        session = self.get(session_id)
        with session.lock:
            session.pipeline.reset()
            session.resets += 1
            session.last_used = time.monotonic()
        return {"session": session_id, "reset": True}

    def delete(self, session_id: str) -> dict[str, Any]:
        session = self.get(session_id)
        with self._lock:
            self.sessions.pop(session_id, None)
        LOG.info("session %s closed after %d frames", session_id, session.frames)
        return {"session": session_id, "deleted": True, "stats": session.stats()}

    def health(self) -> dict[str, Any]:
        with self._lock:
            count = len(self.sessions)
        return {"status": "ok", "version": __version__, "uptime_s": round(time.monotonic() - self.started, 1),
                "sessions": count, "max_sessions": self.max_sessions, "frames": self.frames,
                "default_mode": self.default_mode, "config": self.config_path}

    def list(self) -> dict[str, Any]:
        with self._lock:
            sessions = list(self.sessions.values())
        return {"sessions": [s.stats() for s in sessions]}


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server_version = f"tls-assist/{__version__}"
    state: ServiceState  # set on the subclass made by make_server

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        LOG.debug("%s %s", self.address_string(), format % args)

    def _reply(self, status: int, payload: Mapping[str, Any]) -> None:
        body = json.dumps(payload).encode("utf-8")
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        self.wfile.write(body)

    def _error(self, error: RequestError) -> None:
        self._reply(error.status, {"error": {"code": error.code, "message": error.message}})

    def send_error(self, code: int, message: str | None = None, explain: str | None = None) -> None:
        """http.server's own errors (a malformed request line, an unsupported method) as JSON too."""
        self.close_connection = True
        phrase = self.responses.get(code, ("error",))[0]
        self._error(RequestError(code, phrase.lower().replace(" ", "_"), message or phrase))

    def _body(self) -> dict[str, Any]:
        length = self.headers.get("Content-Length")
        if length is None:
            self.close_connection = True
            raise RequestError(411, "length_required", "send a Content-Length header with the JSON body")
        try:
            size = int(length)
        except ValueError:
            self.close_connection = True
            raise RequestError(400, "bad_request", f"Content-Length {length!r} is not a number") from None
        if size < 0:
            self.close_connection = True
            raise RequestError(400, "bad_request", f"Content-Length {size} is negative")
        if size > self.state.max_body_bytes:
            if 0 < size <= 16 * self.state.max_body_bytes:  # drain it, so the client reads the reply
                left = size
                while left > 0:
                    chunk = self.rfile.read(min(left, 1 << 20))
                    if not chunk:
                        break
                    left -= len(chunk)
            else:
                self.close_connection = True  # the body is not read: the connection cannot be reused
            raise RequestError(413, "too_large", f"body of {size} bytes exceeds {self.state.max_body_bytes}")
        raw = self.rfile.read(size) if size else b""
        if not raw.strip():
            return {}
        try:
            data = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise RequestError(400, "bad_json", f"body is not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise RequestError(400, "bad_json", f"body must be a JSON object, got {type(data).__name__}")
        return data

    def _route(self, method: str) -> None:
        try:
            path = self.path.split("?", 1)[0].rstrip("/") or "/"
            parts = path.strip("/").split("/")
            body = self._body() if method == "POST" or self.headers.get("Content-Length") else {}
            if method == "GET" and path == "/health":
                return self._reply(200, self.state.health())
            if method == "GET" and path == "/v1/sessions":
                return self._reply(200, self.state.list())
            if len(parts) >= 3 and parts[:2] == ["v1", "sessions"] and len(parts) <= 4:
                sid = parts[2]
                if not SESSION_ID.match(sid):
                    raise RequestError(400, "bad_session_id", "a session id is 1-128 of A-Z a-z 0-9 . _ -")
                action = parts[3] if len(parts) == 4 else ""
                table = {("POST", ""): lambda: self.state.open(sid, body),
                         ("DELETE", ""): lambda: self.state.delete(sid),
                         ("POST", "step"): lambda: self.state.step(sid, body),
                         ("POST", "reset"): lambda: self.state.reset(sid),
                         ("GET", "stats"): lambda: self.get_stats(sid)}
                handler = table.get((method, action))
                if handler is not None:
                    return self._reply(200, handler())
                if any(a == action for _, a in table):
                    raise RequestError(405, "method_not_allowed", f"{method} is not allowed on {path}")
            raise RequestError(404, "not_found", f"no endpoint {method} {path}; see GET /health, "
                                                 "POST /v1/sessions/<id>[/step|/reset], GET /v1/sessions/<id>/stats")
        except RequestError as exc:
            self._error(exc)
        except Exception as exc:  # never let one request take the service down
            LOG.exception("internal error on %s %s", method, self.path)
            self._error(RequestError(500, "internal", f"{type(exc).__name__}: {exc}"))

    def get_stats(self, sid: str) -> dict[str, Any]:
        return self.state.get(sid).stats()

    def do_GET(self) -> None:  # noqa: N802 - http.server's naming
        self._route("GET")

    def do_POST(self) -> None:  # noqa: N802
        self._route("POST")

    def do_DELETE(self) -> None:  # noqa: N802
        self._route("DELETE")


def make_server(state: ServiceState, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> ThreadingHTTPServer:
    """A ready (not yet serving) server; port 0 picks a free one (``server.server_address``)."""
    handler = type("BoundHandler", (Handler,), {"state": state})
    server = ThreadingHTTPServer((host, port), handler)
    server.daemon_threads = True
    return server


def serve_main(argv: Sequence[str] | None = None) -> int:
    """``tls-assist serve``: run the service until interrupted. 0 = stopped cleanly, 2 = cannot start."""
    parser = argparse.ArgumentParser(prog="tls-assist serve", description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default=DEFAULT_HOST, help="address to bind (default %(default)s: this machine "
                                                             "only; the service has no authentication)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port (default %(default)s)")
    parser.add_argument("--config", metavar="FILE", help="YAML pipeline config for all sessions (a session may "
                                                         "name its own)")
    active = [m for m in MODES if m not in PASSIVE_MODES]
    parser.add_argument("--mode", default="tls", choices=active, help="mode of sessions that name none")
    parser.add_argument("--max-sessions", type=int, default=64, help="open sessions at most (default %(default)s)")
    parser.add_argument("--idle-timeout", type=float, default=900.0, metavar="S",
                        help="close sessions idle this long, seconds (default %(default)s)")
    parser.add_argument("--max-body-mb", type=float, default=64.0, help="largest request body (default %(default)s)")
    parser.add_argument("--no-preload", action="store_true",
                        help="do not load the model at start (by default a missing model fails here, not per route)")
    parser.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    args = parser.parse_args(list(argv or []))
    if not 0 <= args.port <= 65535:
        parser.error(f"--port must lie in 0..65535 (0 = any free port), got {args.port}")
    if args.max_sessions < 1:
        parser.error(f"--max-sessions must be >= 1, got {args.max_sessions}")
    for option, value in (("--idle-timeout", args.idle_timeout), ("--max-body-mb", args.max_body_mb)):
        if not 0 < value < math.inf:
            parser.error(f"{option} must be a number > 0, got {value}")
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    state = ServiceState(args.config, args.mode, max_sessions=args.max_sessions, idle_timeout_s=args.idle_timeout,
                         max_body_bytes=int(args.max_body_mb * (1 << 20)))
    if not args.no_preload:
        try:
            state._pipeline(args.mode, {}, args.config or "")
        except RequestError as exc:
            print(f"tls-assist serve: error: {exc.message}", file=sys.stderr)
            return 2
    try:
        server = make_server(state, args.host, args.port)
    except OSError as exc:
        print(f"tls-assist serve: error: cannot listen on {args.host}:{args.port}: {exc.strerror}", file=sys.stderr)
        return 2
    host, port = server.server_address[:2]
    if host not in ("127.0.0.1", "::1", "localhost"):
        LOG.warning("listening on %s: the service has no authentication; anyone who can reach the port can use it",
                    host)
    print(f"tls-assist serve: listening on http://{host}:{port} (GET /health); Ctrl-C stops", file=sys.stderr)
    try:
        server.serve_forever(poll_interval=0.5)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    print("tls-assist serve: stopped", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(serve_main(sys.argv[1:]))
