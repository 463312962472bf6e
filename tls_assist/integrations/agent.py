"""``TlsAssistAgent``: a CARLA leaderboard agent that wraps another ``AutonomousAgent`` and hands it TLS-Assist
messages. The leaderboard gets ``entry/tls_assist_agent.py`` as ``--agent`` (see RUNBOOK.md).

What the wrapper does:

- ``setup``: reads the settings (``settings.SWITCHES``: agent config file, then environment), loads the wrapped
  agent the way the leaderboard does (its file, ``get_entry_point()``, ``Class(agent_config)``) and connects the
  hook. Configuration errors (unknown mode, missing model, no wrapped agent) fail here, loudly, so an ablation
  never runs silently as another.
- ``sensors``: the wrapped agent's list plus the rig cameras it lacks (``sensors.merge_sensors``); in the passive
  modes (off, gt) exactly the wrapped agent's list.
- ``run_step``: takes the BGRA views out of ``input_data`` (``(frame, array)`` tuples), runs the pipeline every
  k-th tick within the time budget (``engine.NoticeEngine``), strips the cameras it added, hands the message to
  the wrapped agent and returns the wrapped agent's control. Nothing of TLS-Assist can crash or stall the
  wrapped agent: a failing or slow run means no message that tick, logged once and counted (``tls_assist_stats``).
- everything else (``set_global_plan``, ``destroy``, attributes the leaderboard sets such as LMDrive's
  ``town_id``, ``sampled_scenarios``, ``scenario_cofing_name``) is forwarded to the wrapped agent.

The hook (``TLS_ASSIST_HOOK``, auto = by the wrapped agent's class):

- ``generic``: ``input_data['tls_assist_notice'] = (frame_id, message)`` (the leaderboard's (frame, data)
  convention; message '' = nothing to say), and, when the wrapped agent defines it,
  ``wrapped.on_tls_assist_notice(message, notice)`` each tick before ``run_step`` (``notice``: a
  ``client.Notice`` with ``light``, ``sign``, ``parts``, ``ok``, ``error``, ``stale``);
- ``lmdrive``: the message becomes LMDrive's ``traffic_notice(tick_data)`` (its notice path; needs
  ``agent_use_notice = True``); in mode ``off`` that call returns '' (no simulator ground truth either);
- ``bevdriver``: the message is appended to the model's text input within the token budget (``bevdriver``).

Python 3.7 syntax, standard library + numpy (+ ``carla`` and the leaderboard when present).
"""

import importlib
import importlib.util
import logging
import os
import sys
from collections.abc import Mapping

from tls_assist.integrations import bevdriver, lmdrive
from tls_assist.integrations.client import Notice
from tls_assist.integrations.engine import NoticeEngine, make_backend
from tls_assist.integrations.sensors import DEFAULT_POSITION, camera_spec, frame_id, merge_sensors, view_array
from tls_assist.integrations.settings import Settings, SettingsError, load_agent_config

LOG = logging.getLogger("tls_assist.integrations.agent")
NOTICE_KEY = "tls_assist_notice"
HOOK_METHOD = "on_tls_assist_notice"

try:  # the real base class inside a leaderboard checkout
    from leaderboard.autoagents.autonomous_agent import AutonomousAgent, Track
    HAVE_LEADERBOARD = True
except Exception:  # pragma: no cover - exercised where the leaderboard is absent (here)
    HAVE_LEADERBOARD = False
    from enum import Enum

    class Track(Enum):
        SENSORS = "SENSORS"
        MAP = "MAP"

    class AutonomousAgent(object):
        """The leaderboard 1.0 interface, for use without a leaderboard checkout (tests, tools)."""

        def __init__(self, path_to_conf_file):
            self.track = Track.SENSORS
            self._global_plan = None
            self._global_plan_world_coord = None
            self.sensor_interface = None
            self.setup(path_to_conf_file)
            self.wallclock_t0 = None

        def setup(self, path_to_conf_file):
            pass

        def sensors(self):
            return []

        def run_step(self, input_data, timestamp):
            return make_control()

        def destroy(self):
            pass

        def __call__(self):
            input_data = self.sensor_interface.get_data()
            control = self.run_step(input_data, 0.0)
            control.manual_gear_shift = False
            return control

        def set_global_plan(self, global_plan_gps, global_plan_world_coord):
            self._global_plan_world_coord = [(p[0], p[1]) for p in global_plan_world_coord]
            self._global_plan = list(global_plan_gps)


def get_entry_point():
    return "TlsAssistAgent"


def make_control(steer=0.0, throttle=0.0, brake=0.0):
    """A ``carla.VehicleControl`` (the real one)."""
    import carla

    control = carla.VehicleControl()
    control.steer, control.throttle, control.brake = float(steer), float(throttle), float(brake)
    return control


def load_agent(path, agent_config):
    """Construct the agent of a leaderboard agent file, as the leaderboard does."""
    path = os.path.abspath(path)
    if not os.path.isfile(path):
        raise SettingsError("wrapped agent file %s not found (TLS_ASSIST_AGENT / 'agent')" % path)
    module_name = os.path.splitext(os.path.basename(path))[0]
    folder = os.path.dirname(path)
    if folder not in sys.path:
        sys.path.insert(0, folder)  # as the leaderboard does: the agent's siblings are importable
    module = sys.modules.get(module_name)
    if module is None or os.path.abspath(getattr(module, "__file__", "") or "") != path:
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        spec.loader.exec_module(module)
    entry = getattr(module, "get_entry_point", None)
    if entry is None:
        raise SettingsError("wrapped agent file %s has no get_entry_point()" % path)
    return getattr(module, entry())(agent_config)


def detect_hook(agent):
    names = " ".join(c.__name__.lower() for c in type(agent).__mro__)
    if "bevdriver" in names:
        return "bevdriver"
    if "lmdrive" in names:
        return "lmdrive"
    return "generic"


# attributes that belong to the wrapper alone; every other attribute set on it also goes to the wrapped agent
_LOCAL = frozenset(["sensor_interface", "wallclock_t0", "track", "_global_plan", "_global_plan_world_coord"])


class TlsAssistAgent(AutonomousAgent):
    """Wraps a leaderboard agent; see the module docstring."""

    #: ready detectors for the in-process pipeline ({"lights": d, "signs": d}); None = the configured models.
    #: For tests and tools: set it on a subclass.
    tls_assist_detectors = None

    # --- set-up --------------------------------------------------------------------------------------------------

    def setup(self, path_to_conf_file):
        self._tls_wrapped = None
        self._tls_engine = None
        self._tls_plan = None
        self._tls_notice = Notice()
        self._tls_logged = set()
        self._tls_counts = {"no_front": 0, "hook_errors": 0}
        file_values = load_agent_config(path_to_conf_file)
        settings = Settings.resolve(file_values)
        self._tls_settings = settings
        base = os.path.dirname(os.path.abspath(path_to_conf_file)) if file_values is not None else ""
        agent_path = self._tls_path(settings.agent, base)
        if not agent_path:
            raise SettingsError("no agent to wrap: set TLS_ASSIST_AGENT=path/to/agent.py or 'agent' in %s"
                                % (path_to_conf_file or "the agent config"))
        if settings.agent_config:
            agent_config = self._tls_path(settings.agent_config, base)
        else:
            agent_config = "" if file_values is not None else path_to_conf_file
        wrapped = load_agent(agent_path, agent_config)
        self._tls_wrapped = wrapped
        self.track = getattr(wrapped, "track", self.track)
        hook = settings.hook if settings.hook != "auto" else detect_hook(wrapped)
        self._tls_hook = hook
        self._tls_position = DEFAULT_POSITION
        if settings.active:
            backend = make_backend(settings, "bgra", hook, detectors=type(self).tls_assist_detectors)
            self._tls_rig = backend.rig
            self._tls_engine = NoticeEngine(backend, every=settings.every, budget_ms=settings.budget_ms,
                                            record=settings.record)
            LOG.info("tls-assist wraps %s (hook %s, mode %s, every %d tick(s), budget %.0f ms) with the %s",
                     type(wrapped).__name__, hook, settings.mode, settings.every, settings.budget_ms,
                     backend.description)
        else:
            self._tls_rig = None
            LOG.info("tls-assist wraps %s in mode %s: no pipeline runs", type(wrapped).__name__, settings.mode)
        self._tls_install_hook()

    @staticmethod
    def _tls_path(path, base):
        if not path:
            return ""
        if os.path.isabs(path) or os.path.exists(path) or not base:
            return path
        candidate = os.path.join(base, path)
        return candidate if os.path.exists(candidate) else path

    def _tls_install_hook(self):
        wrapped, mode = self._tls_wrapped, self._tls_settings.mode
        if self._tls_hook == "lmdrive" and mode != "gt":
            lmdrive.check_notice_path(wrapped)
            lmdrive.patch_traffic_notice(wrapped, lambda tick_data, original: self._tls_notice.message)
        elif self._tls_hook == "bevdriver" and self._tls_engine is not None:
            lmdrive.patch_traffic_notice(wrapped, lambda tick_data, original: self._tls_notice.message)
            if getattr(wrapped, "net", None) is not None:
                bevdriver.install(wrapped, lambda: self._tls_notice, self._tls_settings.max_tokens)
            else:
                LOG.warning("tls-assist: the BEVDriver agent has no 'net' after setup; messages cannot reach "
                            "its text input")

    # --- forwarding ----------------------------------------------------------------------------------------------

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)
        if name.startswith("_tls_") or name in _LOCAL:
            return
        wrapped = self.__dict__.get("_tls_wrapped")
        if wrapped is not None:
            setattr(wrapped, name, value)

    def __getattr__(self, name):  # only for names the wrapper lacks
        wrapped = self.__dict__.get("_tls_wrapped")
        if wrapped is None or name.startswith("_tls_"):
            raise AttributeError(name)
        return getattr(wrapped, name)

    def set_global_plan(self, global_plan_gps, global_plan_world_coord):
        wrapped = self._tls_wrapped
        wrapped.set_global_plan(global_plan_gps, global_plan_world_coord)
        for name in ("_global_plan", "_global_plan_world_coord"):
            object.__setattr__(self, name, getattr(wrapped, name, None))
        if self._tls_engine is not None:
            self._tls_engine.reset()

    # --- sensors -------------------------------------------------------------------------------------------------

    def sensors(self):
        wanted = self._tls_wrapped.sensors()
        if self._tls_engine is None:
            return wanted
        plan = merge_sensors(wanted, self._tls_rig, self._tls_position)
        self._tls_plan = plan
        for note in plan.notes:
            LOG.info("tls-assist: %s", note)
        if plan.missing:
            LOG.warning("tls-assist: no room for the %s camera(s); %s", ", ".join(plan.missing),
                        "the pipeline uses the front view alone" if "front" not in plan.missing
                        else "without a front camera no message can be made")
        return plan.sensors

    # --- the tick ------------------------------------------------------------------------------------------------

    def _tls_once(self, kind, text):
        if kind not in self._tls_logged:
            self._tls_logged.add(kind)
            LOG.warning("%s (logged once)", text)

    def _tls_tick(self, input_data):
        """This tick's Notice from the cameras; never raises. A tick that cannot be run (no front camera, a bug)
        still replaces the engine's current notice (``engine.blind_tick``), so no earlier message is handed on."""
        engine = self._tls_engine
        try:
            if self._tls_plan is None:
                self.sensors()
            plan = self._tls_plan
            if not isinstance(input_data, Mapping):
                self._tls_counts["no_front"] += 1
                self._tls_once("no_input", "tls-assist: input_data is %s, not the leaderboard's dict; no message"
                               % type(input_data).__name__)
                return engine.blind_tick("input_data is not a dict", kind=None)
            views = {}
            for view in ("front", "left", "right"):
                sensor_id = plan.ids.get(view)
                views[view] = view_array(input_data, sensor_id, camera_spec(view, self._tls_rig))
            if views["front"] is None:
                self._tls_counts["no_front"] += 1
                self._tls_once("no_front", "tls-assist: input_data has no usable front camera (%r); no message"
                               % (plan.ids.get("front"),))
                return engine.blind_tick("no front camera in input_data", kind=None)
            notice = engine.tick(views["front"], views["left"], views["right"],
                                 source="frame %d" % frame_id(input_data, plan.ids.get("front")))
            notice.frame = frame_id(input_data, plan.ids.get("front"))
            return notice
        except Exception as exc:
            error = "%s: %s" % (type(exc).__name__, exc)
            return engine.blind_tick(error, kind="exception")

    def run_step(self, input_data, timestamp):
        wrapped = self._tls_wrapped
        if self._tls_engine is None:
            return wrapped.run_step(input_data, timestamp)
        notice = self._tls_tick(input_data)
        self._tls_notice = notice
        plan = self._tls_plan
        data = input_data
        if isinstance(input_data, Mapping):
            if plan is not None and plan.added:
                data = dict((k, v) for k, v in input_data.items() if k not in plan.added)
            if self._tls_hook == "generic":
                if data is input_data:
                    data = dict(input_data)
                data[NOTICE_KEY] = (notice.frame, notice.message)
        # else: not the leaderboard's dict; handed on to the wrapped agent as it came (logged in _tls_tick)
        if self._tls_hook == "generic":
            callback = getattr(wrapped, HOOK_METHOD, None)
            if callback is not None:
                try:
                    callback(notice.message, notice)
                except Exception as exc:
                    self._tls_counts["hook_errors"] += 1
                    self._tls_once("hook", "tls-assist: %s.%s raised %s: %s; ignored"
                                   % (type(wrapped).__name__, HOOK_METHOD, type(exc).__name__, exc))
        return wrapped.run_step(data, timestamp)

    # --- end -----------------------------------------------------------------------------------------------------

    @property
    def tls_assist_stats(self):
        """Counters of this route: ticks, runs, messages, timeouts, busy, failures, latency, hook errors."""
        out = dict(self._tls_counts)
        if self._tls_engine is not None:
            out.update(self._tls_engine.stats())
        net = getattr(self._tls_wrapped, "net", None)
        if isinstance(net, bevdriver.TextInputInjector):
            out["text_input"] = net.tls_assist_stats
        return out

    def destroy(self):
        try:
            if self._tls_engine is not None:
                LOG.info("tls-assist route statistics: %s", self.tls_assist_stats)
                self._tls_engine.close()
        finally:
            self._tls_engine = None
            wrapped = self._tls_wrapped
            if wrapped is not None:
                wrapped.destroy()
