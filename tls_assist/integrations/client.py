"""Client of ``tls-assist serve``: one session per route, frames in, notice out.

Runs on Python 3.7+ with nothing but the standard library and numpy, so it works inside LMDrive's and
BEVDriver's own environments (Python 3.8, CARLA 0.9.10.1) where tls-assist's core cannot be installed. It imports
nothing else from tls-assist: the file can also be copied next to an agent and imported as ``client``.

    client = TlsAssistClient("127.0.0.1:8765", mode="tls")
    notice = client.step(front_rgb, left_rgb, right_rgb, colour_order="rgb")
    notice.message, notice.light, notice.sign, notice.ok
    client.reset()      # a new route
    client.close()      # ends the session on the service

``step`` never raises and never waits longer than ``timeout_s`` per socket operation: when the service is down,
slow or replies with something unusable, the notice is empty (``ok`` False, ``error`` says why), each kind of
failure is logged once (``logging``, logger ``tls_assist.client``), counted in ``failures``, and the service is
not asked again for ``retry_s`` seconds, so a dead service costs nothing per tick.

Wire format (JSON over HTTP/1.1, keep-alive): a frame is ``{"shape": [h, w, c], "dtype": "uint8", "order":
"rgb"|"bgr"|..., "encoding": "raw", "data": base64 of the C-order bytes}``. Alpha channels are dropped before
sending (BGRA -> BGR), which saves a quarter of the bytes.
"""

import base64
import http.client
import json
import logging
import os
import socket
import sys
import threading
import time
import uuid

import numpy as np

LOG = logging.getLogger("tls_assist.client")
DEFAULT_ADDRESS = "127.0.0.1:8765"
API = "/v1"
CHANNELS = {"rgb": 3, "bgr": 3, "bgra": 4, "rgba": 4}
FAILURE_KINDS = ("down", "timeout", "bad_reply", "error_reply", "bad_frame", "client_error")
#: the longest socket timeout a client takes (one day); ``socket`` itself overflows beyond about 9.2e9 s, and a
#: per-request timeout of more than a day is a mistake, not a setting
MAX_TIMEOUT_S = 86400.0  # settings.ONE_DAY_S: this file stands alone (copied into an agent's environment)


class ServiceError(Exception):
    """The service could not be reached or gave an unusable reply (only raised by ``health`` and ``open``)."""

    def __init__(self, kind, detail):
        Exception.__init__(self, detail)
        self.kind = kind
        self.detail = detail


class Notice(object):
    """The outcome of one tick: ``message`` ('' = nothing to say), the validated ``light`` state and ``sign``,
    ``parts`` (shorter alternatives of the message, best first: its light and sign sentences and the phrase
    bank's shortest wordings), ``ok``/``error`` for failures, and ``notes``: what was left out of the input
    (e.g. a side view that could not be used, dropped so that the front view was used alone)."""

    __slots__ = ("message", "light", "sign", "parts", "frame", "error", "ok", "latency_ms", "view", "stale",
                 "notes")

    def __init__(self, message="", light="none", sign="none", parts=(), frame=-1, error=None, ok=True,
                 latency_ms=0.0, view="", stale=False, notes=()):
        self.message = message
        self.light = light
        self.sign = sign
        self.parts = tuple(parts)
        self.frame = frame
        self.error = error
        self.ok = ok
        self.latency_ms = latency_ms
        self.view = view
        self.stale = stale  # handed on from an earlier run (every k-th tick)
        self.notes = tuple(notes)

    @classmethod
    def failed(cls, error, frame=-1, latency_ms=0.0):
        return cls(error=error, ok=False, frame=frame, latency_ms=latency_ms)

    @property
    def key(self):
        """What the notice says, independent of its wording: (light, sign)."""
        return (self.light, self.sign)

    @classmethod
    def from_record(cls, data):
        """Build from a service reply / core record; raises ValueError when a field has the wrong type."""
        if not isinstance(data, dict):
            raise ValueError("reply is not a JSON object")
        message = data.get("message", "")
        light = data.get("light", "none")
        sign = data.get("sign", "none")
        parts = data.get("parts", [])
        error = data.get("error")
        for name, value in (("message", message), ("light", light), ("sign", sign)):
            if not isinstance(value, str):
                raise ValueError("reply field %r must be a string, got %r" % (name, value))
        if not isinstance(parts, list) or not all(isinstance(p, str) for p in parts):
            raise ValueError("reply field 'parts' must be a list of strings, got %r" % (parts,))
        if error is not None and not isinstance(error, str):
            raise ValueError("reply field 'error' must be a string or null, got %r" % (error,))
        frame = data.get("frame", -1)
        latency = data.get("latency_ms", 0.0)
        return cls(message=message, light=light, sign=sign, parts=parts, frame=int(frame), error=error,
                   ok=error is None, latency_ms=float(latency), view=str(data.get("view", "")))

    def to_dict(self):
        return {name: (list(getattr(self, name)) if name in ("parts", "notes") else getattr(self, name))
                for name in self.__slots__}

    def __repr__(self):
        return "Notice(%s)" % ", ".join("%s=%r" % (k, getattr(self, k)) for k in ("message", "light", "sign",
                                                                                  "ok", "error", "frame"))


def encode_frame(image, colour_order="rgb"):
    """One view as the service's JSON frame object; raises ValueError for anything but H x W x C uint8."""
    order = str(colour_order).lower()
    if order not in CHANNELS:
        raise ValueError("unknown colour order %r; expected one of %s" % (colour_order, ", ".join(CHANNELS)))
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != CHANNELS[order]:
        raise ValueError("expected an H x W x %d uint8 %s array, got shape %s dtype %s"
                         % (CHANNELS[order], order.upper(), tuple(array.shape), array.dtype))
    if CHANNELS[order] == 4:  # the alpha channel carries nothing: send BGR / RGB
        array = array[:, :, :3]
        order = order[:3]
    array = np.ascontiguousarray(array)
    return {"shape": [int(v) for v in array.shape], "dtype": "uint8", "order": order, "encoding": "raw",
            "data": base64.b64encode(array.tobytes()).decode("ascii")}


def parse_address(address):
    """``host:port``, ``http://host:port`` or ``:port`` -> (host, port)."""
    text = str(address or DEFAULT_ADDRESS).strip()
    if "://" in text:
        text = text.split("://", 1)[1]
    text = text.rstrip("/")
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, "8765"
    try:
        port_number = int(port)
    except ValueError:
        port_number = -1
    if not 0 < port_number < 65536:
        raise ValueError("service address must be host:port with a port 1-65535, got %r" % (address,))
    return host or "127.0.0.1", port_number


def check_limit(name, value, maximum, what="a number", allow_zero=False):
    """``value`` as a float in (0, ``maximum``] ([0, ...] with ``allow_zero``; ``maximum`` is one day in the unit
    of ``name``); ValueError naming ``name`` otherwise (inf, nan, negative, or over a day, which ``socket`` and
    ``threading`` may not even accept)."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = float("nan")
    low_ok = (out >= 0) if allow_zero else (out > 0)  # False for nan
    if isinstance(value, bool) or not (low_ok and out <= maximum):
        raise ValueError("%s must be %s %s 0 and at most %d (one day), got %r"
                         % (name, what, ">=" if allow_zero else ">", maximum, value))
    return out


class TlsAssistClient(object):
    """A session on ``tls-assist serve``. Thread-safe (one request at a time). The constructor raises ValueError
    for an unusable address, ``timeout_s`` (finite, > 0, at most MAX_TIMEOUT_S) or ``retry_s``."""

    def __init__(self, address=DEFAULT_ADDRESS, session=None, mode="tls", overrides=None, config="",
                 timeout_s=1.0, retry_s=2.0, logger=None):
        self.host, self.port = parse_address(address)
        self.address = "%s:%d" % (self.host, self.port)
        self.session = session or "%s-%d-%s" % (socket.gethostname().split(".")[0] or "client", os.getpid(),
                                                uuid.uuid4().hex[:8])
        self.mode = mode
        self.overrides = dict(overrides or {})
        self.config = config or ""
        self.timeout_s = check_limit("timeout_s", timeout_s, MAX_TIMEOUT_S, "a number of seconds")
        self.retry_s = check_limit("retry_s", retry_s, MAX_TIMEOUT_S, "a number of seconds", allow_zero=True)
        self.log = logger or LOG
        self.failures = dict((kind, 0) for kind in FAILURE_KINDS)
        self.dropped_views = {"left": 0, "right": 0}  # side views not sent (unusable); the front was used alone
        self.requests = 0
        self.rig = None  # the service pipeline's camera rig, once the session is open
        self._conn = None
        self._opened = False
        self._retry_at = 0.0
        self._logged = set()
        self._failing = False
        self._lock = threading.Lock()

    # --- transport ---------------------------------------------------------------------------------------------

    def _request(self, method, path, body=None, timeout_s=None):
        """(status, decoded JSON object); raises ServiceError(kind, detail)."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        payload = None if body is None else json.dumps(body).encode("utf-8")
        headers = {"Accept": "application/json"}
        if payload is not None:
            headers["Content-Type"] = "application/json"
        for attempt in (0, 1):  # one retry on a fresh connection when a kept-alive one was closed by the server
            fresh = self._conn is None
            if fresh:
                self._conn = http.client.HTTPConnection(self.host, self.port, timeout=timeout_s)
            self._conn.timeout = timeout_s
            if self._conn.sock is not None:
                self._conn.sock.settimeout(timeout_s)
            try:
                self._conn.request(method, path, body=payload, headers=headers)
                response = self._conn.getresponse()
                raw = response.read()
                status = response.status
                if response.getheader("Connection", "").lower() == "close":
                    self._close_connection()
                break
            except socket.timeout:
                self._close_connection()
                raise ServiceError("timeout", "no reply within %.2f s" % timeout_s)
            except (http.client.RemoteDisconnected, ConnectionResetError, BrokenPipeError) as exc:
                self._close_connection()
                if fresh or attempt:
                    raise ServiceError("down", "%s: %s" % (type(exc).__name__, exc))
            except (OSError, http.client.HTTPException) as exc:
                self._close_connection()
                raise ServiceError("down", "%s: %s" % (type(exc).__name__, exc))
            except Exception as exc:  # e.g. OverflowError from a socket timeout: the connection is half-used
                self._close_connection()
                raise ServiceError("client_error", "%s: %s" % (type(exc).__name__, exc))
            except BaseException:  # KeyboardInterrupt ...: never leave a half-sent request for the next call
                self._close_connection()
                raise
        self.requests += 1
        try:
            data = json.loads(raw.decode("utf-8"))
        except ValueError:
            raise ServiceError("bad_reply", "HTTP %d with a body that is not JSON: %r" % (status, raw[:120]))
        if not isinstance(data, dict):
            raise ServiceError("bad_reply", "HTTP %d with a JSON body that is not an object" % status)
        return status, data

    def _close_connection(self):
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:  # pragma: no cover - closing never matters
                pass
        self._conn = None

    def _call(self, method, path, body=None, timeout_s=None):
        status, data = self._request(method, path, body, timeout_s)
        if status >= 400:
            err = data.get("error") if isinstance(data.get("error"), dict) else {}
            raise ServiceError("error_reply", "HTTP %d %s: %s" % (status, err.get("code", "error"),
                                                                 err.get("message", data)))
        return data

    def _session_path(self, suffix=""):
        return "%s/sessions/%s%s" % (API, self.session, suffix)

    # --- failure bookkeeping -----------------------------------------------------------------------------------

    def record_failure(self, kind, detail):
        """Count a failure of ``kind`` (FAILURE_KINDS), log it once per kind, back off for retry_s if the
        service is down or slow."""
        self.failures[kind] = self.failures.get(kind, 0) + 1
        self._failing = True
        if kind in ("down", "timeout"):
            self._retry_at = time.monotonic() + self.retry_s
        if kind not in self._logged:
            self._logged.add(kind)
            what = {"down": "is unreachable", "timeout": "is too slow", "bad_reply": "sent an unusable reply",
                    "error_reply": "rejected a request", "bad_frame": "was not asked: a frame is unusable",
                    "client_error": "was not asked: the request failed in the client"}[kind]
            self.log.warning("tls-assist service at %s %s (%s); continuing with no message on such ticks "
                             "(logged once, counted in failures[%r])", self.address, what, detail, kind)

    def _recovered(self):
        if self._failing:
            self._failing = False
            self.log.info("tls-assist service at %s answers again", self.address)

    # --- API -----------------------------------------------------------------------------------------------------

    def health(self):
        """The service's health record; raises ServiceError."""
        with self._lock:
            return self._call("GET", "/health")

    def open(self, timeout_s=30.0):
        """Create (or re-attach to) this client's session with its mode and overrides; raises ServiceError.
        Opening builds the session's pipeline on the service (about a second), hence its own longer timeout;
        call it at set-up (``step`` opens lazily too, within the normal timeout)."""
        with self._lock:
            return self._open(max(timeout_s, self.timeout_s))

    def _open(self, timeout_s=None):
        body = {"mode": self.mode, "overrides": self.overrides, "config": self.config,
                "client": {"python": sys.version.split()[0], "pid": os.getpid()}}
        data = self._call("POST", self._session_path(), body, timeout_s)
        self.rig = data.get("rig")
        self._opened = True
        return data

    def step(self, front, left=None, right=None, colour_order="rgb", source=""):
        """Run the pipeline on one tick; a Notice, never an exception."""
        start = time.monotonic()
        with self._lock:
            if time.monotonic() < self._retry_at:
                return Notice.failed("service unavailable (retrying in %.1f s)" % (self._retry_at - time.monotonic()))
            try:
                frames = {"front": encode_frame(front, colour_order)}
            except Exception as exc:  # ValueError for a wrong array; whatever numpy raises on a non-array
                self.record_failure("bad_frame", "front view: %s" % (exc,))
                return Notice.failed("frame not sent: front view unusable: %s" % (exc,))
            notes = self._side_frames(frames, left, right, colour_order)
            body = {"frames": frames, "source": source}
            try:
                if not self._opened:
                    self._open()
                try:
                    data = self._call("POST", self._session_path("/step"), body)
                except ServiceError as exc:
                    if exc.kind != "error_reply" or "unknown_session" not in exc.detail:
                        raise
                    self.log.warning("tls-assist service at %s no longer knows session %s (restarted?); "
                                     "opening it again, its temporal state starts afresh", self.address,
                                     self.session)
                    self._open()
                    data = self._call("POST", self._session_path("/step"), body)
                notice = Notice.from_record(data)
            except ServiceError as exc:
                self.record_failure(exc.kind, exc.detail)
                return Notice.failed(exc.detail, latency_ms=(time.monotonic() - start) * 1000.0)
            except (ValueError, TypeError) as exc:
                self.record_failure("bad_reply", str(exc))
                return Notice.failed("unusable reply: %s" % exc)
            except Exception as exc:  # a bug here must never reach the agent; the next step starts clean
                self._close_connection()
                self.record_failure("client_error", "%s: %s" % (type(exc).__name__, exc))
                return Notice.failed("%s: %s" % (type(exc).__name__, exc))
            self._recovered()
            notice.latency_ms = (time.monotonic() - start) * 1000.0
            notice.notes = tuple(notes) + notice.notes
            return notice

    def _side_frames(self, frames, left, right, colour_order):
        """Encode the side views into ``frames``; one that cannot be used is left out (the service then uses the
        front view alone, as the pipeline does in process), with a note naming it, logged once per view."""
        notes = []
        for name, view in (("left", left), ("right", right)):
            if view is None:
                continue
            try:
                frames[name] = encode_frame(view, colour_order)
            except Exception as exc:
                note = "%s view dropped, the front view is used alone: %s" % (name, exc)
                notes.append(note)
                self.dropped_views[name] += 1
                if "dropped_" + name not in self._logged:
                    self._logged.add("dropped_" + name)
                    self.log.warning("tls-assist client: %s (logged once, counted in dropped_views[%r])", note,
                                     name)
        return notes

    def reset(self):
        """Forget the session's temporal state (a new route). True when the service confirmed it."""
        with self._lock:
            if not self._opened:
                return True  # nothing to forget yet
            try:
                self._call("POST", self._session_path("/reset"), {})
                self._recovered()
                return True
            except ServiceError as exc:
                self.record_failure(exc.kind, exc.detail)
                return False

    def stats(self):
        """The service's statistics of this session (frames, errors, latency), or None when unavailable."""
        with self._lock:
            try:
                return self._call("GET", self._session_path("/stats"))
            except ServiceError:
                return None

    def close(self):
        """End the session on the service and close the connection; never raises."""
        with self._lock:
            if self._opened and time.monotonic() >= self._retry_at:
                try:
                    self._call("DELETE", self._session_path())
                except ServiceError:
                    pass
            self._opened = False
            self._close_connection()
