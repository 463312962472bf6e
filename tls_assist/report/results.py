"""Read one CARLA leaderboard 1.0 results file (what ``--checkpoint`` writes) into typed records.

Format (``leaderboard/utils/statistics_manager.py`` + ``checkpoint_tools.py``)::

    {"_checkpoint": {"progress": [done, total],
                     "records": [{"route_id": "RouteScenario_3", "index": 0,
                                  "status": "Completed" | "Failed - Agent deviated from the route" | ...,
                                  "scores": {"score_route": RC, "score_penalty": IS, "score_composed": RC*IS},
                                  "meta": {"duration_system": s, "duration_game": s, "route_length": m},
                                  "infractions": {"collisions_pedestrian": [msg, ...], ...}}, ...],
                     "global_record": {...}},
     "values": [...], "labels": [...], "sensors": [...], "entry_status": "...", "eligible": bool}

Only ``_checkpoint.records`` is used. ``global_record`` and ``values`` are ignored: LMDrive ships a
``statistics_manager.py`` whose per-km infraction rates lack the ``/ 100`` on ``score_route`` (100x too small),
and the global record sums per-route rates rather than dividing totals. :func:`check_global_record` tells
which formula a file's global record was written with, for a note only.

Per route: RC = ``score_route`` (%), IS = ``score_penalty`` (factor), DS = RC x IS (%), recomputed here;
a stored ``score_composed`` that disagrees gives a warning and the recomputed value is used.

Nothing here raises on a bad file: :func:`load_results` collects :class:`Problem` entries. A file with any
``error`` problem (unreadable, truncated JSON, missing keys, an unfinished ``_checkpoint``) has ``ok == False``
and contributes no routes; ``warning`` problems leave the file usable.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Infraction lists of a leaderboard 1.0 record, in the leaderboard's order.
INFRACTION_KEYS: tuple[str, ...] = (
    "collisions_pedestrian",
    "collisions_vehicle",
    "collisions_layout",
    "red_light",
    "stop_infraction",
    "outside_route_lanes",
    "route_dev",
    "route_timeout",
    "vehicle_blocked",
)

#: Types reported in the tables, each the sum of the lengths of these leaderboard lists.
INFRACTION_TYPES: dict[str, tuple[str, ...]] = {
    "red_light": ("red_light",),
    "stop_sign": ("stop_infraction",),
    "collisions": ("collisions_pedestrian", "collisions_vehicle", "collisions_layout"),
    "route_deviation": ("route_dev",),
    "timeouts": ("route_timeout",),
    "blocked": ("vehicle_blocked",),
}

#: Absolute tolerance (DS in %) between stored ``score_composed`` and RC x IS.
DS_TOLERANCE = 0.01
_EPS = 1e-6


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file; ``str()`` gives the one line printed on stderr."""

    path: str
    message: str
    severity: str = "error"  # "error": file skipped; "warning": file used; "note": information only
    file_skipped: bool = False  # the file contributes nothing (said at the end of the line)

    def __str__(self) -> str:
        tail = "; file skipped" if self.file_skipped else ""
        return f"{self.path}: {self.severity}: {self.message}{tail}"


@dataclass(frozen=True)
class RouteRecord:
    """One route run. ``rc`` and ``ds`` in %, ``is_factor`` in [0, 1]."""

    route_id: str
    index: int | None
    status: str
    rc: float
    is_factor: float
    ds: float
    score_composed: float | None
    route_length_m: float | None
    duration_game_s: float | None
    duration_system_s: float | None
    infractions: dict[str, tuple[str, ...]]

    def count(self, key: str) -> int:
        """Length of one leaderboard infraction list (``red_light``) or one reported type (``collisions``)."""
        if key in INFRACTION_TYPES:
            return sum(len(self.infractions.get(k, ())) for k in INFRACTION_TYPES[key])
        return len(self.infractions.get(key, ()))

    @property
    def driven_km(self) -> float | None:
        """``route_length`` x RC in km; 0 when RC is 0; ``None`` without a route length."""
        if self.rc == 0:
            return 0.0
        if self.route_length_m is None:
            return None
        return self.route_length_m / 1000.0 * self.rc / 100.0


@dataclass
class ResultsFile:
    path: str
    records: list[RouteRecord] = field(default_factory=list)
    progress: tuple[int, int] | None = None
    entry_status: str | None = None
    problems: list[Problem] = field(default_factory=list)

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def ok(self) -> bool:
        return not self.errors

    def _add(self, message: str, severity: str = "error") -> None:
        self.problems.append(Problem(self.path, message, severity, file_skipped=severity == "error"))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _optional_number(value: Any) -> float | None:
    return float(value) if _is_number(value) else None


def load_results(path: str | Path) -> ResultsFile:
    """Read and validate one results file; never raises for a bad file."""
    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        result = ResultsFile(name)
        result._add("file not found")
        return result
    except (OSError, UnicodeDecodeError) as exc:
        result = ResultsFile(name)
        result._add(f"cannot read file ({exc.__class__.__name__}: {exc})")
        return result
    if not text.strip():
        result = ResultsFile(name)
        result._add("empty file (the leaderboard truncates the checkpoint before a run; no results written)")
        return result
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        result = ResultsFile(name)
        where = f"line {exc.lineno} column {exc.colno}"
        if _looks_truncated(text):
            result._add(f"truncated JSON: the file ends before the document is complete ({where}: {exc.msg})")
        else:
            result._add(f"invalid JSON at {where}: {exc.msg}")
        return result
    return parse_results(data, name)


def _looks_truncated(text: str) -> bool:
    """True when the text ends inside a string or with an unclosed object/array (a cut-off write)."""
    depth, in_string, escape = 0, False, False
    for ch in text:
        if in_string:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "{[":
            depth += 1
        elif ch in "}]":
            depth -= 1
    return in_string or depth > 0


def parse_results(data: Any, path: str = "<results>") -> ResultsFile:
    """Validate an already decoded results document."""
    result = ResultsFile(path)
    if not isinstance(data, dict):
        result._add(f"top level is a JSON {type(data).__name__}, expected an object with '_checkpoint'")
        return result
    if isinstance(data.get("entry_status"), str):
        result.entry_status = data["entry_status"]
    checkpoint = data.get("_checkpoint")
    if checkpoint is None:
        result._add("missing key '_checkpoint' (not a leaderboard results file?)")
        return result
    if not isinstance(checkpoint, dict):
        result._add(f"'_checkpoint' is a {type(checkpoint).__name__}, expected an object")
        return result

    records = checkpoint.get("records")
    if records is None:
        result._add("missing key '_checkpoint.records'")
    elif not isinstance(records, list):
        result._add(f"'_checkpoint.records' is a {type(records).__name__}, expected a list")
        records = None

    progress = checkpoint.get("progress")
    if progress is None:
        result._add("missing key '_checkpoint.progress'")
    elif (not isinstance(progress, list) or len(progress) != 2
          or not all(isinstance(v, int) and not isinstance(v, bool) for v in progress)):
        result._add(f"'_checkpoint.progress' is {json.dumps(progress)}, expected [done, total]")
    else:
        done, total = progress
        result.progress = (done, total)
        if done < total:
            result._add(f"unfinished run: '_checkpoint.progress' is [{done}, {total}] "
                        f"(only {done} of {total} routes done)")
        elif done > total or total <= 0:
            result._add(f"'_checkpoint.progress' is [{done}, {total}], expected 0 < done == total")

    if records is None:
        return result
    if not records:
        result._add("'_checkpoint.records' is empty")
        return result
    if result.progress is not None and result.progress[0] == result.progress[1] \
            and len(records) != result.progress[1]:
        result._add(f"'_checkpoint.records' has {len(records)} entries but '_checkpoint.progress' is "
                    f"[{result.progress[0]}, {result.progress[1]}]")

    missing_lists: dict[str, int] = {}
    for position, raw in enumerate(records):
        record = _parse_record(raw, position, result, missing_lists)
        if record is not None:
            result.records.append(record)
    for key, n in missing_lists.items():
        result._add(f"{n} record(s) lack 'infractions.{key}' (counted as 0)", "warning")
    repeated = Counter((r.route_id, r.index) for r in result.records)
    for (route_id, index), n in repeated.items():
        if n > 1:
            result._add(f"route {route_id} (index {index}) has {n} records in this file (two runs merged into one "
                        "file?); each is counted as a route", "warning")
    if not result.ok:
        result.records = []
        return result
    verdict = check_global_record(data, result.records)
    if verdict == "buggy_per_km":
        result._add("global_record per-km infraction values use LMDrive's pre-fix formula (100x too small); "
                    "ignored, everything is recomputed from records", "note")
    elif verdict == "mismatch":
        result._add("global_record infraction values disagree with records; ignored, everything is "
                    "recomputed from records", "note")
    return result


def _parse_record(raw: Any, position: int, result: ResultsFile, missing_lists: dict[str, int]) -> RouteRecord | None:
    where = f"records[{position}]"
    if not isinstance(raw, dict):
        result._add(f"{where} is a {type(raw).__name__}, expected an object")
        return None
    route_id = raw.get("route_id")
    if route_id is not None and not isinstance(route_id, (str, int)):
        route_id = None
    label = f"{where} ({route_id})" if route_id is not None else where
    missing = [k for k in ("route_id", "status", "scores", "infractions") if k not in raw]
    scores = raw.get("scores")
    if isinstance(scores, dict):
        missing += [f"scores.{k}" for k in ("score_route", "score_penalty") if k not in scores]
    if missing:
        result._add(f"{label} missing key(s) {', '.join(repr(m) for m in missing)}")
        return None
    if not isinstance(scores, dict):
        result._add(f"{label} 'scores' is a {type(scores).__name__}, expected an object")
        return None
    status = raw["status"]
    if not isinstance(status, str):
        result._add(f"{label} 'status' is {json.dumps(status)}, expected a string")
        return None
    rc, is_factor = scores["score_route"], scores["score_penalty"]
    if not _is_number(rc) or not -_EPS <= rc <= 100 + _EPS:
        result._add(f"{label} 'scores.score_route' is {json.dumps(rc)}, expected a number in [0, 100]")
        return None
    if not _is_number(is_factor) or not -_EPS <= is_factor <= 1 + _EPS:
        result._add(f"{label} 'scores.score_penalty' is {json.dumps(is_factor)}, expected a number in [0, 1]")
        return None
    rc, is_factor = min(max(float(rc), 0.0), 100.0), min(max(float(is_factor), 0.0), 1.0)
    ds = rc * is_factor
    composed = _optional_number(scores.get("score_composed"))
    if composed is not None and abs(composed - ds) > DS_TOLERANCE:
        result._add(f"{label} 'scores.score_composed' is {composed:g} but score_route x score_penalty is "
                    f"{ds:g}; using the recomputed value", "warning")

    raw_infractions = raw["infractions"]
    if not isinstance(raw_infractions, dict):
        result._add(f"{label} 'infractions' is a {type(raw_infractions).__name__}, expected an object of lists")
        return None
    infractions: dict[str, tuple[str, ...]] = {}
    for key in INFRACTION_KEYS:
        value = raw_infractions.get(key)
        if value is None:
            missing_lists[key] = missing_lists.get(key, 0) + 1
            infractions[key] = ()
        elif not isinstance(value, list):
            result._add(f"{label} 'infractions.{key}' is {json.dumps(value)}, expected a list of messages")
            return None
        else:
            infractions[key] = tuple(str(v) for v in value)

    meta = raw.get("meta") if isinstance(raw.get("meta"), dict) else {}
    index = raw.get("index")
    length = _optional_number(meta.get("route_length"))
    if length is not None and length < 0:
        result._add(f"{label} 'meta.route_length' is {length:g} m, below 0; this route's km driven are left out",
                    "warning")
        length = None
    return RouteRecord(
        route_id=str(route_id),
        index=index if isinstance(index, int) and not isinstance(index, bool) else None,
        status=status,
        rc=rc,
        is_factor=is_factor,
        ds=ds,
        score_composed=composed,
        route_length_m=length,
        duration_game_s=_optional_number(meta.get("duration_game")),
        duration_system_s=_optional_number(meta.get("duration_system")),
        infractions=infractions,
    )


def per_km_global(records: list[RouteRecord], *, buggy: bool) -> dict[str, float] | None:
    """The global record's infraction values as the leaderboard computes them (sum of per-route rates).

    ``buggy=True`` is LMDrive's formula (``score_route`` not divided by 100), ``False`` the upstream fix.
    ``None`` when a record has no route length.
    """
    if any(r.route_length_m is None for r in records):
        return None
    out = {key: 0.0 for key in INFRACTION_KEYS}
    for r in records:
        rc = r.rc if buggy else r.rc / 100.0
        km = max(rc * r.route_length_m / 1000.0, 0.001)
        for key in INFRACTION_KEYS:
            out[key] += len(r.infractions[key]) / km
    return out


def check_global_record(data: Any, records: list[RouteRecord]) -> str:
    """Which formula wrote ``_checkpoint.global_record.infractions``.

    Returns ``"absent"``, ``"buggy_per_km"`` (LMDrive's, 100x too small), ``"per_km"`` (upstream),
    ``"counts"`` (pre-per-km leaderboard: plain counts) or ``"mismatch"``.
    """
    try:
        stored = data["_checkpoint"]["global_record"]["infractions"]
    except (KeyError, TypeError):
        return "absent"
    if not isinstance(stored, dict) or not records:
        return "absent"
    keys = [k for k in INFRACTION_KEYS if _is_number(stored.get(k))]
    if not keys:
        return "absent"

    def close(expected: dict[str, float] | None) -> bool:
        return expected is not None and all(
            math.isclose(float(stored[k]), expected[k], rel_tol=1e-3, abs_tol=1e-3) for k in keys)

    if all(float(stored[k]) == 0 for k in keys) and all(r.count(k) == 0 for r in records for k in keys):
        return "per_km"  # nothing to tell apart
    if close(per_km_global(records, buggy=False)):
        return "per_km"
    if close(per_km_global(records, buggy=True)):
        return "buggy_per_km"
    if close({k: float(sum(r.count(k) for r in records)) for k in INFRACTION_KEYS}):
        return "counts"
    return "mismatch"

