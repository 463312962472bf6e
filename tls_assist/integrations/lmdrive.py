"""LMDrive: camera-based notices through LMDrive's own notice path (``agent_use_notice = True``).

LMDrive's ``run_step`` calls ``self._instruction_planner.traffic_notice(tick_data)`` on every model tick (every
2nd leaderboard tick from step 20); the planner answers from the simulator's light states. ``LMDriveNotice`` is a
drop-in for that call: the same argument (``tick_data['rgb_front']``, ``['rgb_left']``, ``['rgb_right']``, RGB
arrays as LMDrive's ``tick()`` makes them), the notice string back. Scenario notices (``pos2notice``) keep their
precedence, as with the ground truth. Use it either

- without touching LMDrive: ``--agent`` = ``tls_assist/integrations/entry/tls_assist_agent.py`` wrapping
  ``lmdriver_agent.py`` (see RUNBOOK.md); the wrapper installs the drop-in with ``patch_traffic_notice``; or
- in LMDrive's code, one line at the end of ``LMDriveAgent._init``::

      from tls_assist.integrations.lmdrive import LMDriveNotice
      self._instruction_planner.traffic_notice = LMDriveNotice().traffic_notice

The string only changes when the validated state (light, sign) changes, so a notice is inserted once per change
(LMDrive re-inserts its notice whenever the string differs). LMDrive's phrase bank is the default (the
sentences it was trained on); sign notices come with it (``TLS_ASSIST_MODE=tls``), ``tlr`` leaves them out.
Settings come from the environment (``settings.SWITCHES``); ``TLS_ASSIST_SERVICE`` makes it a client of
``tls-assist serve`` (the way to run it inside LMDrive's Python 3.8 environment).

Python 3.7 syntax, standard library + numpy.
"""

import logging

from tls_assist.integrations.engine import NoticeEngine, make_backend
from tls_assist.integrations.settings import Settings

LOG = logging.getLogger("tls_assist.integrations.lmdrive")
HOOK = "lmdrive"


class LMDriveNotice(object):
    """``traffic_notice(tick_data) -> str`` from the cameras. ``engine`` (a NoticeEngine) may be injected;
    otherwise one is built from ``settings`` (default: the environment) with the LMDrive phrase bank."""

    def __init__(self, settings=None, engine=None, detectors=None, original=None):
        self.settings = settings or Settings.resolve()
        self.original = original  # the simulator's traffic_notice, used by mode "gt"
        if engine is None and self.settings.active:
            backend = make_backend(self.settings, "rgb", HOOK, detectors=detectors)
            engine = NoticeEngine(backend, every=self.settings.every, budget_ms=self.settings.budget_ms,
                                  record=self.settings.record)
            LOG.info("tls-assist LMDrive notices from the %s", backend.description)
        self.engine = engine

    def traffic_notice(self, tick_data):
        """The notice for this tick ('' = none); never raises."""
        if self.engine is None:
            if self.settings.mode == "gt" and self.original is not None:
                return self.original(tick_data)
            return ""
        try:
            front = tick_data.get("rgb_front")
            left = tick_data.get("rgb_left")
            right = tick_data.get("rgb_right")
        except Exception:  # not a dict (None, a list ...), or a mapping that fails
            front = left = right = None
        if front is None:
            # a tick that could not see: it replaces the engine's current notice (what BEVDriver's text input
            # gets), so the light of an earlier tick is not handed on
            return self.engine.blind_tick("no front view in tick_data", "failed",
                                          "tick_data has no 'rgb_front'").message
        return self.engine.tick(front, left, right).message

    __call__ = traffic_notice

    def reset(self):
        if self.engine is not None:
            self.engine.reset()

    def stats(self):
        return self.engine.stats() if self.engine is not None else {}

    def close(self):
        if self.engine is not None:
            self.engine.close()


def patch_traffic_notice(agent, provider):
    """Make ``agent._instruction_planner.traffic_notice`` call ``provider(tick_data, original)`` instead of the
    simulator's version, now if the planner exists, else right after LMDrive's ``_init`` creates it (first
    ``run_step``). Returns nothing; safe to call once per agent instance."""

    def install():
        planner = getattr(agent, "_instruction_planner", None)
        if planner is None or getattr(planner, "_tls_assist_patched", False):
            return
        original = planner.traffic_notice

        def traffic_notice(tick_data):
            return provider(tick_data, original)

        planner.traffic_notice = traffic_notice
        planner._tls_assist_patched = True

    install()
    init = getattr(agent, "_init", None)
    if init is None or getattr(init, "_tls_assist_patched", False):
        return

    def _init(*args, **kwargs):
        out = init(*args, **kwargs)
        install()
        return out

    _init._tls_assist_patched = True
    agent._init = _init


def check_notice_path(agent, log=LOG):
    """Warn when LMDrive's notice path is off: then no notice reaches the model. Returns the flag."""
    flag = getattr(agent, "agent_use_notice", None)
    if flag is None:
        config = getattr(agent, "config", None)
        flag = getattr(config, "agent_use_notice", None)
    if flag is False:
        log.warning("LMDrive's agent_use_notice is False, so notices never reach the model: set "
                    "agent_use_notice = True in leaderboard/team_code/lmdriver_config.py (LangAuto-Notice)")
    return flag


def install(agent, notice=None):
    """Make a constructed LMDrive agent take its light notices from ``notice`` (an LMDriveNotice; default: one
    built from the environment). Returns the LMDriveNotice."""
    notice = notice or LMDriveNotice()
    check_notice_path(agent)

    def provider(tick_data, original):
        if notice.original is None:
            notice.original = original
        return notice.traffic_notice(tick_data)

    patch_traffic_notice(agent, provider)
    return notice
