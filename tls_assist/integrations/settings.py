"""The integrations' switches, declared once: each has an environment variable, a key of the agent config file,
a default and a meaning. ``env_table()`` renders them for RUNBOOK.md (a test keeps the two in step):

    python -m tls_assist.integrations.settings             # prints the tables of RUNBOOK.md
    python -m tls_assist.integrations.settings --runbook   # rewrites them in RUNBOOK.md

Precedence: defaults < agent config file (JSON, or YAML when PyYAML is importable) < environment. So one config
file plus one changed variable (``TLS_ASSIST_MODE``) switches a LangAuto run between the ablations.

Python 3.7 syntax, standard library only: this module runs inside the agents' own environments.
"""

import json
import os
from collections import OrderedDict

# mode -> (pipeline config overrides, meaning). D = detection only, RP = relevance prediction, SV = state
# validation; the D/RP/SV ablations are traffic-light ablations, so they run with signs off (d_rp_sv == tlr).
MODES = OrderedDict([
    ("off", ({}, "baseline: no TLS-Assist message; with the lmdrive hook the simulator's light notice is "
                 "suppressed too")),
    ("gt", ({}, "reference: no TLS-Assist message and the agent left untouched (LMDrive keeps its simulator "
                "ground-truth light notice)")),
    ("tls", ({}, "TLS-Assist: lights (relevance + validation) and signs")),
    ("tlr", ({"signs.enabled": False}, "TLR only: traffic lights, no signs")),
    ("tsr", ({"lights.enabled": False}, "TSR only: traffic signs, no lights")),
    ("d", ({"signs.enabled": False, "lights.relevance": False, "lights.validation": False},
           "lights, detection only: most confident light, this frame's state")),
    ("d_rp", ({"signs.enabled": False, "lights.validation": False}, "lights, detection + relevance prediction")),
    ("d_sv", ({"signs.enabled": False, "lights.relevance": False}, "lights, detection + state validation")),
    ("d_rp_sv", ({"signs.enabled": False}, "lights, detection + relevance + validation (same as tlr)")),
])
#: modes that run no pipeline at all
PASSIVE_MODES = ("off", "gt")
HOOKS = ("auto", "generic", "lmdrive", "bevdriver")


class SettingsError(ValueError):
    """A switch with a value that cannot be used; the message names the variable and what it accepts."""


#: a day: the largest time budget / client timeout taken (``socket`` and ``threading`` overflow beyond about
#: 9.2e9 s, and a limit of more than a day per tick is a mistake, not a setting)
ONE_DAY_S = 86400


class Switch(object):
    """``minimum`` (int switches: the smallest whole number taken) and ``maximum`` (float switches: the largest
    number taken; they must be > 0) say what a value may be."""

    __slots__ = ("key", "default", "kind", "meaning", "choices", "minimum", "maximum", "limit_note")

    def __init__(self, key, default, kind, meaning, choices=None, minimum=0, maximum=None, limit_note=""):
        self.key, self.default, self.kind, self.meaning, self.choices = key, default, kind, meaning, choices
        self.minimum, self.maximum, self.limit_note = minimum, maximum, limit_note

    @property
    def env(self):
        return "TLS_ASSIST_" + self.key.upper()


SWITCHES = (
    Switch("mode", "tls", "choice", "which ablation runs (see the modes table)", tuple(MODES)),
    Switch("config", "", "str", "YAML pipeline config (`tls-assist config --yaml`); empty = the defaults, or the "
                                "service's `--config`; with `TLS_ASSIST_SERVICE` the service reads this path"),
    Switch("set", "", "overrides", "extra pipeline config overrides, `key=value;key=value` (values read as JSON, "
                                   "e.g. `signs.min_height_px=12;messages.paraphrase=\"random\"`)"),
    Switch("phrases", "", "str", "phrase bank `paper` or `lmdrive`; empty = `lmdrive` for the lmdrive and "
                                 "bevdriver hooks, else the config's"),
    Switch("every", 1, "int", "run the pipeline every k-th tick (the leaderboard ticks at 20 Hz); between runs "
                              "the last message is handed on", minimum=1),
    Switch("budget_ms", 1000.0, "float", "time budget per run; a slower or failing run gives no message for that "
                                         "tick, is logged once and counted, and never blocks the next tick",
           maximum=ONE_DAY_S * 1000, limit_note="one day"),
    Switch("service", "", "address", "`host:port` of `tls-assist serve`; empty = run the pipeline in this "
                                     "process (needs Python 3.11 and tls-assist's dependencies)"),
    Switch("timeout_s", 1.0, "float", "client timeout per request to the service; on timeout or when the "
                                      "service is down: no message (logged once)",
           maximum=ONE_DAY_S, limit_note="one day; a socket takes no more than about 9.2e9 s"),
    Switch("hook", "auto", "choice", "how the message reaches the wrapped agent: `lmdrive` (its notice path), "
                                     "`bevdriver` (appended to the text input), `generic` (input_data key and "
                                     "`on_tls_assist_notice`); auto = by the agent's class", HOOKS),
    Switch("agent", "", "str", "the wrapped leaderboard agent (.py file), e.g. "
                               "`leaderboard/team_code/lmdriver_agent.py`"),
    Switch("agent_config", "", "str", "the config passed to the wrapped agent's `setup()`; empty = the "
                                      "leaderboard's `--agent-config` when that is not a TLS-Assist file"),
    Switch("max_tokens", 0, "int", "BEVDriver text budget in tokens; 0 = the model's `max_txt_len`, else 64"),
    Switch("record", "", "str", "append one JSON line per tick (message, state, latency, errors) to this file"),
)
SWITCH_BY_KEY = OrderedDict((s.key, s) for s in SWITCHES)


def parse_overrides(text):
    """``"a.b=1;c.d=true"`` -> ``{"a.b": 1, "c.d": True}``; a value that is not JSON stays a string."""
    out = OrderedDict()
    for item in str(text).replace("\n", ";").split(";"):
        item = item.strip()
        if not item:
            continue
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SettingsError("TLS_ASSIST_SET needs key=value items separated by ';', got %r" % item)
        value = value.strip()
        try:
            out[key.strip()] = json.loads(value)
        except ValueError:
            out[key.strip()] = value
    return out


def check_address(text):
    """True when ``text`` is an address the service client takes (``client.parse_address``: ``host:port``,
    ``http://host:port``, ``:port`` or ``host``, a port 1-65535)."""
    from tls_assist.integrations.client import parse_address  # here: the client needs numpy, the switches not

    try:
        parse_address(text)
    except ValueError:
        return False
    return True


def _need(switch):
    """What a switch accepts, for its error message."""
    if switch.kind == "int":
        return "a whole number >= %d" % switch.minimum
    if switch.kind == "float":
        if switch.maximum is None:
            return "a number > 0"
        note = " (%s)" % switch.limit_note if switch.limit_note else ""
        return "a number > 0 and at most %s%s" % (_number(switch.maximum), note)
    if switch.kind == "address":
        return "host:port of `tls-assist serve` (e.g. 127.0.0.1:8765, port 1-65535) or empty"
    return switch.kind


def _number(value):
    return "%d" % value if float(value) == int(value) else "%g" % value


def _coerce(switch, value, origin):
    if value is None:
        return switch.default
    try:
        if switch.kind == "int":
            if isinstance(value, bool) or float(value) != int(float(value)):
                raise ValueError
            out = int(float(value))
            if out < switch.minimum:
                raise ValueError
            return out
        if switch.kind == "float":
            if isinstance(value, bool):
                raise ValueError
            out = float(value)
            if not out > 0 or (switch.maximum is not None and not out <= switch.maximum):  # nan, inf, 1e400 ...
                raise ValueError
            return out
        if switch.kind == "overrides":
            if isinstance(value, dict):
                return OrderedDict(value)
            return parse_overrides(value)
        out = str(value).strip()
        if switch.kind == "choice":
            out = out.lower()
            if out not in switch.choices:
                raise SettingsError("%s must be one of %s, got %r" % (origin, ", ".join(switch.choices), value))
        if switch.kind == "address" and out and not check_address(out):
            raise ValueError
        return out
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: int(float("1e400"))
        if isinstance(exc, SettingsError):
            raise
        raise SettingsError("%s must be %s, got %r" % (origin, _need(switch), value))


class Settings(object):
    """The resolved switches; attribute names are the keys of ``SWITCHES`` (``settings.mode``, ``.every`` ...)."""

    def __init__(self, **values):
        unknown = [k for k in values if k not in SWITCH_BY_KEY]
        if unknown:
            raise SettingsError("unknown TLS-Assist setting(s) %s; known: %s"
                                % (", ".join(sorted(unknown)), ", ".join(SWITCH_BY_KEY)))
        for key, switch in SWITCH_BY_KEY.items():
            setattr(self, key, _coerce(switch, values.get(key), "%s (%s)" % (key, switch.env)))

    @classmethod
    def resolve(cls, file_values=None, environ=None):
        """Defaults, then ``file_values`` (a mapping from the agent config file), then the environment."""
        environ = os.environ if environ is None else environ
        file_values = dict(file_values or {})
        unknown = [k for k in file_values if k not in SWITCH_BY_KEY]
        if unknown:
            raise SettingsError("unknown key(s) %s in the TLS-Assist agent config; known: %s"
                                % (", ".join(sorted(unknown)), ", ".join(SWITCH_BY_KEY)))
        values = {}
        for key, switch in SWITCH_BY_KEY.items():
            if key in file_values:
                values[key] = _coerce(switch, file_values[key], "config key %r" % key)
            raw = environ.get(switch.env)
            if raw is not None and str(raw).strip() != "":
                values[key] = _coerce(switch, raw, switch.env)
        return cls(**values)

    @property
    def active(self):
        """False for the passive modes (off, gt): no pipeline runs."""
        return self.mode not in PASSIVE_MODES

    def pipeline_overrides(self, hook=""):
        """Dotted config overrides for this mode, plus TLS_ASSIST_SET and the phrase bank."""
        out = OrderedDict(MODES[self.mode][0])
        phrases = self.phrases or ("lmdrive" if hook in ("lmdrive", "bevdriver") else "")
        if phrases:
            out["messages.phrases"] = phrases
        out.update(self.set)
        return out

    def as_dict(self):
        return OrderedDict((key, getattr(self, key)) for key in SWITCH_BY_KEY)

    def __repr__(self):
        return "Settings(%s)" % ", ".join("%s=%r" % kv for kv in self.as_dict().items())


def load_agent_config(path):
    """Read a TLS-Assist agent config file: a JSON object, or YAML when PyYAML is importable. Returns the
    mapping, or None when ``path`` is not such a file (e.g. it is the wrapped agent's own config)."""
    if not path or not os.path.isfile(path):
        return None
    lower = path.lower()
    if not lower.endswith((".json", ".yaml", ".yml")):
        return None
    with open(path, "r") as handle:
        text = handle.read()
    if lower.endswith(".json"):
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise SettingsError("agent config %s is not valid JSON: %s" % (path, exc))
    else:
        try:
            import yaml
        except ImportError:
            raise SettingsError("agent config %s is YAML but PyYAML is not installed here; use a .json file"
                                % path)
        data = yaml.safe_load(text)
    if not isinstance(data, dict):
        return None
    section = data.get("tls_assist")
    if isinstance(section, dict):
        return section
    return data if "agent" in data or "mode" in data else None


def _cell(value):
    if value == "" or value is None:
        return "(empty)"
    return "`%s`" % (value,)


def env_table():
    """Markdown table of every switch: variable, config-file key, default, meaning."""
    rows = ["| variable | config key | default | meaning |", "|---|---|---|---|"]
    for s in SWITCHES:
        meaning = s.meaning
        if s.kind == "choice" and s.key != "mode":
            meaning += " (%s)" % " / ".join(s.choices)
        rows.append("| `%s` | `%s` | %s | %s |" % (s.env, s.key, _cell(s.default), meaning))
    return "\n".join(rows) + "\n"


def modes_table():
    """Markdown table of the ablation modes and the config overrides each one applies."""
    rows = ["| `TLS_ASSIST_MODE` | config overrides | meaning |", "|---|---|---|"]
    for name, (overrides, meaning) in MODES.items():
        shown = ", ".join("`%s=%s`" % (k, json.dumps(v)) for k, v in overrides.items()) or "none"
        if name in PASSIVE_MODES:
            shown = "(no pipeline)"
        rows.append("| `%s` | %s | %s |" % (name, shown, meaning))
    return "\n".join(rows) + "\n"


def update_runbook(text):
    """``text`` (RUNBOOK.md) with the two generated tables replaced between their marker comments."""
    import re

    for name, table in (("env-table", env_table()), ("modes-table", modes_table())):
        pattern = r"(<!-- %s:start -->\n).*?(<!-- %s:end -->)" % (name, name)
        text = re.sub(pattern, lambda m: m.group(1) + table + m.group(2), text, flags=re.S)
    return text


if __name__ == "__main__":  # pragma: no cover - documentation helper
    import sys

    if sys.argv[1:2] == ["--runbook"]:  # rewrite the tables of RUNBOOK.md in place
        path = sys.argv[2] if len(sys.argv) > 2 else os.path.join(os.path.dirname(__file__), "RUNBOOK.md")
        with open(path) as handle:
            old = handle.read()
        with open(path, "w") as handle:
            handle.write(update_runbook(old))
    else:
        print(env_table())
        print(modes_table())
