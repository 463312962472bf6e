"""The per-tick runner every adapter shares: which backend runs the pipeline, every k-th tick, a time budget per
run, failure counters, and the held notice (its string only changes when the validated state changes).

Backends:
- ``InProcessBackend``: the core's Pipeline in this process (Python 3.11 with tls-assist's dependencies);
- ``ServiceBackend``: a session on ``tls-assist serve`` through ``client.TlsAssistClient`` (any Python >= 3.7).

``NoticeEngine.tick(front, left, right)`` never raises and never blocks longer than the budget: the run happens in
one worker thread; a run over budget gives no message for that tick (it finishes in the background and the
result is dropped), and while it is still running later ticks are answered at once with no message ("busy").
Each kind of failure is logged once and counted in ``stats()``. Every tick replaces ``current`` (what the BEVDriver
text injector reads), a failed or blind one (``blind_tick``: no front view) with an empty notice, so a light seen
before is never handed on past a tick that could not see. A side view that cannot be copied is dropped with a note
(``Notice.notes``, counted as ``dropped_view``): the pipeline then uses the front view alone, as it does in process
for a side view it cannot use.

Python 3.7 syntax, standard library + numpy (the in-process backend imports the core only when built).
"""

import json
import logging
import queue
import threading
import time

import numpy as np

from tls_assist.integrations.client import MAX_TIMEOUT_S, Notice, ServiceError, TlsAssistClient, check_limit

LOG = logging.getLogger("tls_assist.integrations")
#: the longest time budget per run (one day, in ms); ``threading`` waits overflow beyond about 9.2e9 s
MAX_BUDGET_MS = MAX_TIMEOUT_S * 1000.0


class BackendUnavailable(RuntimeError):
    """The chosen backend cannot run here; the message says what to do instead."""


class InProcessBackend(object):
    """The core pipeline in this process. ``detectors`` is passed to ``Pipeline`` (tests inject scripted ones)."""

    def __init__(self, mode="tls", overrides=None, config="", colour_order="rgb", detectors=None):
        try:
            from tls_assist.integrations import core_bridge
        except Exception as exc:  # ImportError (onnxruntime, cv2 ...), SyntaxError on old Pythons
            raise BackendUnavailable(
                "the in-process tls-assist pipeline cannot be imported here (%s: %s); it needs Python 3.11 and "
                "tls-assist's dependencies. Start `tls-assist serve` in such an environment and set "
                "TLS_ASSIST_SERVICE=127.0.0.1:8765" % (type(exc).__name__, exc))
        self._bridge = core_bridge
        self.colour_order = colour_order
        self.pipeline = core_bridge.build_pipeline(mode, overrides, config or None, colour_order, detectors)
        self.rig = core_bridge.rig_record(self.pipeline.config)
        self.description = "in-process pipeline (mode %s)" % mode

    def step(self, front, left=None, right=None, source=""):
        result = self.pipeline.step(front, left, right, source=source)
        notice = Notice.from_record(self._bridge.notice_record(result, self.pipeline.config))
        notice.latency_ms = float(result.timings_ms.get("total", 0.0))
        return notice

    def reset(self):
        self.pipeline.reset()

    def close(self):
        pass

    def failures(self):
        return {}


class ServiceBackend(object):
    """A session on ``tls-assist serve``; when the service is down each tick simply has no message."""

    def __init__(self, address, mode="tls", overrides=None, config="", colour_order="rgb", timeout_s=1.0,
                 session=None):
        self.colour_order = colour_order
        self.client = TlsAssistClient(address, session=session, mode=mode, overrides=overrides, config=config,
                                      timeout_s=timeout_s)
        self.description = "tls-assist service at %s (session %s, mode %s)" % (self.client.address,
                                                                              self.client.session, mode)
        try:
            self.client.open()
        except ServiceError as exc:
            self.client.record_failure(exc.kind, exc.detail)  # logged once; step() tries again after retry_s
        self.rig = self.client.rig

    def step(self, front, left=None, right=None, source=""):
        return self.client.step(front, left, right, colour_order=self.colour_order, source=source)

    def reset(self):
        self.client.reset()

    def close(self):
        self.client.close()

    def failures(self):
        return dict((k, v) for k, v in self.client.failures.items() if v)


def make_backend(settings, colour_order, hook="", detectors=None, session=None):
    """The backend the settings ask for: the service when ``service`` is set, else in process."""
    overrides = settings.pipeline_overrides(hook)
    if settings.service:
        return ServiceBackend(settings.service, settings.mode, overrides, settings.config, colour_order,
                              settings.timeout_s, session=session)
    return InProcessBackend(settings.mode, overrides, settings.config, colour_order, detectors)


class _Job(object):
    __slots__ = ("fn", "args", "kwargs", "done", "result", "error", "started")

    def __init__(self, fn, args, kwargs):
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.started = time.monotonic()
        self.done = threading.Event()
        self.result = None
        self.error = None

    def run(self):
        try:
            self.result = self.fn(*self.args, **self.kwargs)
        except BaseException as exc:  # noqa: B902 - reported to the ticking thread, never raised in the worker
            self.error = exc
        finally:
            self.done.set()


class _Worker(threading.Thread):
    def __init__(self):
        threading.Thread.__init__(self, name="tls-assist-worker")
        self.daemon = True  # a stuck run never keeps the evaluation process alive
        self.jobs = queue.Queue()

    def run(self):
        while True:
            job = self.jobs.get()
            if job is None:
                return
            job.run()


def _copy(view):
    return None if view is None else np.array(view, copy=True)


def copy_views(front, left, right):
    """(front, left, right, notes): copies of the views (the worker may read them after the tick has returned).
    A side view that cannot be copied (a ragged tuple, an object whose ``__array__`` fails ...) is dropped, with a
    note naming it; a front view that cannot be copied raises ValueError naming it."""
    try:
        front = _copy(front)
    except Exception as exc:
        raise ValueError("front view unusable: %s: %s" % (type(exc).__name__, exc))
    sides, notes = [], []
    for name, view in (("left", left), ("right", right)):
        try:
            sides.append(_copy(view))
        except Exception as exc:
            sides.append(None)
            notes.append("%s view dropped, the front view is used alone: not an image array (%s: %s)"
                         % (name, type(exc).__name__, exc))
    return front, sides[0], sides[1], notes


def check_budget_ms(budget_ms):
    """``budget_ms`` as a float in (0, MAX_BUDGET_MS]; ValueError otherwise (inf, nan, <= 0, over a day)."""
    return check_limit("budget_ms", budget_ms, MAX_BUDGET_MS)


class NoticeEngine(object):
    """Runs ``backend.step`` every ``every``-th tick within ``budget_ms``; ``tick`` returns a Notice."""

    LOG_TEXT = {
        "timeout": "a tls-assist run took longer than its budget of %.0f ms; such ticks get no message",
        "busy": "a tls-assist run was still busy at the next run; such ticks get no message",
        "exception": "a tls-assist run failed with an exception; such ticks get no message",
        "failed": "a tls-assist run gave no usable result; such ticks get no message",
        "dropped_view": "a tls-assist side view could not be used and was dropped; such ticks use the front view "
                        "alone",
    }

    def __init__(self, backend, every=1, budget_ms=1000.0, hold=True, record="", logger=None):
        self.backend = backend
        self.every = max(1, int(every))
        self.budget_s = check_budget_ms(budget_ms) / 1000.0
        self.hold = hold
        self.log = logger or LOG
        self.counts = dict((k, 0) for k in ("ticks", "runs", "skipped", "messages", "timeout", "busy",
                                            "exception", "failed", "dropped_view"))
        self._latency_sum = 0.0
        self._latency_max = 0.0
        self._ok_runs = 0
        self._held = None
        self._last = Notice()
        self._job = None
        self._worker = None
        self._logged = set()
        self._record = None
        if record:
            try:
                self._record = open(record, "a")
            except OSError as exc:
                self.log.warning("tls-assist cannot open record file %s (%s); not recording", record, exc)

    # --- the tick ------------------------------------------------------------------------------------------------

    def tick(self, front, left=None, right=None, source=""):
        """The notice for this tick; never raises."""
        try:
            notice = self._tick(front, left, right, source)
        except Exception as exc:  # a bug here must never reach the agent
            self.count_failure("exception", "%s: %s" % (type(exc).__name__, exc))
            notice = Notice.failed("%s: %s" % (type(exc).__name__, exc))
            self._last = notice  # what the text injector reads: never the light of an earlier tick
        self._write(notice, source)
        return notice

    def blind_tick(self, error, kind="failed", detail=None, source=""):
        """A tick whose input cannot be run at all (no front view): counted as a tick (the every-k-th cadence
        follows the simulator's ticks), no run; its empty, failed notice replaces ``current``, so the message of
        an earlier tick is not handed on. ``kind`` (a failure kind, or None when the caller counts it) is counted
        with ``detail`` (default: ``error``). Returns the notice; never raises."""
        notice = Notice.failed(error)
        try:
            self.counts["ticks"] += 1
            if kind:
                self.count_failure(kind, detail or error)
        except Exception:  # pragma: no cover - counting never matters more than the tick
            pass
        self._last = notice
        self._write(notice, source)
        return notice

    def _tick(self, front, left, right, source):
        self.counts["ticks"] += 1
        if (self.counts["ticks"] - 1) % self.every:
            self.counts["skipped"] += 1
            last = self._last
            return Notice(last.message, last.light, last.sign, last.parts, last.frame, last.error, last.ok,
                          0.0, last.view, stale=True, notes=last.notes)
        if self._job is not None and not self._job.done.is_set():
            age_ms = (time.monotonic() - self._job.started) * 1000.0
            self.count_failure("busy", "previous run started %.0f ms ago" % age_ms)
            self._last = Notice.failed("previous run still busy")
            return self._last
        if self._worker is None or not self._worker.is_alive():
            self._worker = _Worker()
            self._worker.start()
        try:
            front, left, right, notes = copy_views(front, left, right)
        except ValueError as exc:  # the front view: nothing to fall back to
            self.count_failure("failed", str(exc))
            self._last = Notice.failed(str(exc))
            return self._last
        for note in notes:
            self.count_failure("dropped_view", note)
        self.counts["runs"] += 1
        job = _Job(self.backend.step, (front, left, right), {"source": source})
        self._job = job
        started = time.monotonic()
        self._worker.jobs.put(job)
        if not job.done.wait(self.budget_s):
            self.count_failure("timeout", None)
            self._last = Notice.failed("over the %.0f ms budget" % (self.budget_s * 1000.0),
                                       latency_ms=(time.monotonic() - started) * 1000.0)
            return self._last
        self._job = None
        if job.error is not None:
            self.count_failure("exception", "%s: %s" % (type(job.error).__name__, job.error))
            self._last = Notice.failed("%s: %s" % (type(job.error).__name__, job.error))
            return self._last
        notice = job.result
        if not isinstance(notice, Notice):
            self.count_failure("exception", "backend returned %r" % (notice,))
            self._last = Notice.failed("backend returned no Notice")
            return self._last
        elapsed = (time.monotonic() - started) * 1000.0
        notice.latency_ms = elapsed
        for note in notice.notes:  # the backend's own (the service client drops side views it cannot send)
            self.count_failure("dropped_view", note)
        notice.notes = tuple(notes) + tuple(notice.notes)
        if not notice.ok:
            self.count_failure("failed", notice.error)
            self._last = notice
            return notice
        self._ok_runs += 1
        self._latency_sum += elapsed
        self._latency_max = max(self._latency_max, elapsed)
        notice = self._apply_hold(notice)
        if notice.message:
            self.counts["messages"] += 1
        self._last = notice
        return notice

    def _apply_hold(self, notice):
        """Keep the previous string while (light, sign) stay the same, so a random paraphrase never flickers
        (a new string re-inserts the notice in LMDrive)."""
        if not self.hold:
            return notice
        if self._held is not None and self._held.key == notice.key:
            notice.message, notice.parts = self._held.message, self._held.parts
        else:
            self._held = Notice(notice.message, notice.light, notice.sign, notice.parts)
        return notice

    def count_failure(self, kind, detail):
        """Count one failure of ``kind`` (timeout, busy, exception, failed, dropped_view); the first of each kind
        is logged."""
        self.counts[kind] += 1
        if kind not in self._logged:
            self._logged.add(kind)
            text = self.LOG_TEXT[kind]
            if "%" in text:
                text = text % (self.budget_s * 1000.0)
            self.log.warning("%s%s (logged once, counted in stats()[%r])", text,
                             (": %s" % detail) if detail else "", kind)

    def _write(self, notice, source):
        if self._record is None:
            return
        try:
            line = {"tick": self.counts["ticks"] - 1, "source": source, "message": notice.message,
                    "light": notice.light, "sign": notice.sign, "ok": notice.ok, "error": notice.error,
                    "stale": notice.stale, "latency_ms": round(notice.latency_ms, 2)}
            if notice.notes:
                line["notes"] = list(notice.notes)
            self._record.write(json.dumps(line) + "\n")
            self._record.flush()
        except (OSError, ValueError) as exc:
            self.log.warning("tls-assist stops recording: %s", exc)
            self._record = None

    # --- lifecycle -----------------------------------------------------------------------------------------------

    @property
    def current(self):
        """The notice of the latest tick."""
        return self._last

    def reset(self):
        """A new route: the backend forgets its temporal state, the held notice is dropped."""
        self._held = None
        self._last = Notice()
        if self._job is not None and not self._job.done.is_set():
            # a run over budget is still going: reset after it, in the worker, never concurrently with it
            self._worker.jobs.put(_Job(self.backend.reset, (), {}))
            return
        try:
            self.backend.reset()
        except Exception as exc:
            self.count_failure("exception", "reset: %s: %s" % (type(exc).__name__, exc))

    def stats(self):
        out = dict(self.counts)
        out["latency_ms_mean"] = round(self._latency_sum / self._ok_runs, 2) if self._ok_runs else None
        out["latency_ms_max"] = round(self._latency_max, 2) if self._ok_runs else None
        try:
            service = self.backend.failures()
        except Exception:
            service = {}
        if service:
            out["service_failures"] = service
        return out

    def close(self):
        """Stop the worker (without waiting for a stuck run) and close the backend; never raises."""
        if self._worker is not None:
            self._worker.jobs.put(None)
            self._worker = None
        try:
            self.backend.close()
        except Exception:
            pass
        if self._record is not None:
            try:
                self._record.close()
            except OSError:
                pass
            self._record = None
