"""Aggregate parsed results files into the paper's tables and render them (Markdown, CSV, JSON).

Definitions (all recomputed from ``_checkpoint.records``, see :mod:`tls_assist.report.results`):

* Per route: RC in %, IS as a factor, DS = RC x IS in %.
* Per track: the mean over the routes of one results file (one repetition), then the mean over the
  repetitions (the files given for that track that could be read; bad files are skipped).
* Overall, ``overall="routes"`` (default, the issue's definition): the mean over all routes, i.e. the track
  figures weighted by their number of routes per repetition (LangAuto: 16 Tiny, 16 Short, 32 Long). With the
  same routes in every repetition this equals averaging, over repetitions, the mean over all routes of a
  repetition; it stays well defined when the tracks have different numbers of good repetitions.
* Overall, ``overall="tracks"``: the plain mean of the three track figures. This is what the paper's
  "Overall" column actually is (LMDrive: (52.19 + 41.50 + 27.46) / 3 = 40.38), despite its caption.
* Infractions per type: the number of messages in the record's lists, summed over the routes of one
  repetition, then averaged over repetitions; Overall is the sum of the three tracks. Types:
  ``red_light`` (red_light), ``stop_sign`` (stop_infraction), ``collisions`` (collisions_pedestrian +
  collisions_vehicle + collisions_layout), ``route_deviation`` (route_dev), ``timeouts`` (route_timeout),
  ``blocked`` (vehicle_blocked). The nine raw lists are kept too (``infractions_raw``).
* Route statuses: the number of routes per repetition with each status string, averaged over repetitions.
* Per km (optional): infractions per km driven = count / sum over routes of (route_length / 1000 x RC / 100),
  as a ratio of totals (not the leaderboard's sum of per-route rates). ``route_length`` is the leaderboard's
  route length, not the distance actually driven off-route.
* Per route (``--per-route``, and always in JSON ``routes``): DS, RC, IS of each route id averaged over its runs,
  with the status of every run.
* Relative change against the baseline: (method - baseline) / baseline x 100 in %; ``None`` when the
  baseline value is 0 and the method's is not (0 when both are 0).
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any, Iterable

from tls_assist.report.results import INFRACTION_KEYS, INFRACTION_TYPES, Problem, ResultsFile

TRACKS: tuple[str, ...] = ("tiny", "short", "long")
SCOPES: tuple[str, ...] = TRACKS + ("overall",)
SCORES: tuple[str, ...] = ("DS", "RC", "IS")
OVERALL_MODES: tuple[str, ...] = ("routes", "tracks")

TRACK_TITLES = {"tiny": "Tiny", "short": "Short", "long": "Long", "overall": "Overall"}
TYPE_TITLES = {
    "red_light": "Red light",
    "stop_sign": "Stop sign",
    "collisions": "Collisions",
    "route_deviation": "Route dev.",
    "timeouts": "Timeouts",
    "blocked": "Blocked",
}
#: Status strings listed first, in this order; others follow alphabetically.
STATUS_ORDER = (
    "Completed",
    "Failed - Agent deviated from the route",
    "Failed - Agent timed out",
    "Failed - Agent got blocked",
    "Failed",
)


@dataclass
class ScopeSummary:
    """One track (or Overall) of one method."""

    scope: str
    repetitions: int  # good files (for Overall: the smallest count among the tracks included)
    routes: float  # routes per repetition (mean); Overall: the sum over tracks
    DS: float
    RC: float
    IS: float
    infractions: dict[str, float]
    infractions_raw: dict[str, float]
    statuses: dict[str, float]
    driven_km: float | None
    per_km: dict[str, float] | None
    files: list[str] = field(default_factory=list)
    tracks_included: list[str] = field(default_factory=list)

    def score(self, name: str) -> float:
        return {"DS": self.DS, "RC": self.RC, "IS": self.IS}[name]


@dataclass
class RouteSummary:
    """One route of one track over the repetitions: means of DS, RC, IS and the status of each run."""

    track: str
    route_id: str
    DS: float
    RC: float
    IS: float
    statuses: list[str]  # one per run, in the order the files were given
    files: list[str]


@dataclass
class MethodSummary:
    name: str
    scopes: dict[str, ScopeSummary | None]
    overall_mode: str = "routes"
    skipped: dict[str, list[str]] = field(default_factory=dict)  # track -> files skipped as bad
    routes: list[RouteSummary] = field(default_factory=list)


def _mean(values: Iterable[float]) -> float:
    values = list(values)
    return sum(values) / len(values)


def summarize_track(track: str, files: list[ResultsFile]) -> ScopeSummary | None:
    """Mean over repetitions of the per-file means; ``None`` when no file is usable."""
    good = [f for f in files if f.ok and f.records]
    if not good:
        return None
    per_rep = []
    for f in good:
        recs = f.records
        statuses: dict[str, int] = {}
        for r in recs:
            statuses[r.status] = statuses.get(r.status, 0) + 1
        km = [r.driven_km for r in recs]
        per_rep.append({
            "DS": _mean(r.ds for r in recs),
            "RC": _mean(r.rc for r in recs),
            "IS": _mean(r.is_factor for r in recs),
            "routes": len(recs),
            "types": {t: sum(r.count(t) for r in recs) for t in INFRACTION_TYPES},
            "raw": {k: sum(r.count(k) for r in recs) for k in INFRACTION_KEYS},
            "statuses": statuses,
            "km": None if any(k is None for k in km) else sum(km),
        })
    all_statuses = sorted({s for rep in per_rep for s in rep["statuses"]})
    kms = [rep["km"] for rep in per_rep]
    driven_km = None if any(k is None for k in kms) else _mean(kms)
    infractions = {t: _mean(rep["types"][t] for rep in per_rep) for t in INFRACTION_TYPES}
    raw = {k: _mean(rep["raw"][k] for rep in per_rep) for k in INFRACTION_KEYS}
    return ScopeSummary(
        scope=track,
        repetitions=len(good),
        routes=_mean(rep["routes"] for rep in per_rep),
        DS=_mean(rep["DS"] for rep in per_rep),
        RC=_mean(rep["RC"] for rep in per_rep),
        IS=_mean(rep["IS"] for rep in per_rep),
        infractions=infractions,
        infractions_raw=raw,
        statuses={s: _mean(rep["statuses"].get(s, 0) for rep in per_rep) for s in all_statuses},
        driven_km=driven_km,
        per_km=_per_km(infractions, driven_km),
        files=[f.path for f in good],
        tracks_included=[track],
    )


def _per_km(infractions: dict[str, float], km: float | None) -> dict[str, float] | None:
    if km is None or km <= 0:
        return None
    return {t: v / km for t, v in infractions.items()}


def summarize_overall(tracks: dict[str, ScopeSummary | None], mode: str = "routes") -> ScopeSummary | None:
    if mode not in OVERALL_MODES:
        raise ValueError(f"overall mode must be one of {OVERALL_MODES}, got {mode!r}")
    present = [tracks[t] for t in TRACKS if tracks.get(t) is not None]
    if not present:
        return None
    if mode == "routes":
        weight = sum(s.routes for s in present)
        score = {n: sum(s.score(n) * s.routes for s in present) / weight for n in SCORES}
    else:
        score = {n: _mean(s.score(n) for s in present) for n in SCORES}

    def total(attr: str) -> dict[str, float]:
        keys: list[str] = []
        for s in present:
            keys += [k for k in getattr(s, attr) if k not in keys]
        return {k: sum(getattr(s, attr).get(k, 0.0) for s in present) for k in keys}

    kms = [s.driven_km for s in present]
    driven_km = None if any(k is None for k in kms) else sum(kms)
    infractions, raw = total("infractions"), total("infractions_raw")
    return ScopeSummary(
        scope="overall",
        repetitions=min(s.repetitions for s in present),
        routes=sum(s.routes for s in present),
        DS=score["DS"], RC=score["RC"], IS=score["IS"],
        infractions=infractions,
        infractions_raw=raw,
        statuses=total("statuses"),
        driven_km=driven_km,
        per_km=_per_km(infractions, driven_km),
        files=[p for s in present for p in s.files],
        tracks_included=[s.scope for s in present],
    )


def _route_key(route_id: str) -> tuple:
    """Natural order: RouteScenario_2 before RouteScenario_10."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", route_id))


def summarize_routes(track: str, files: list[ResultsFile]) -> list[RouteSummary]:
    """Per route id: the mean over every run of it in the good files (a route run twice in a file counts twice)."""
    runs: dict[str, list[tuple[str, Any]]] = {}
    for f in files:
        if not (f.ok and f.records):
            continue
        for r in f.records:
            runs.setdefault(r.route_id, []).append((f.path, r))
    out = []
    for route_id in sorted(runs, key=_route_key):
        recs = [r for _, r in runs[route_id]]
        out.append(RouteSummary(track, route_id, _mean(r.ds for r in recs), _mean(r.rc for r in recs),
                                _mean(r.is_factor for r in recs), [r.status for r in recs],
                                [p for p, _ in runs[route_id]]))
    return out


def summarize(name: str, files_by_track: dict[str, list[ResultsFile]], overall: str = "routes") -> MethodSummary:
    scopes: dict[str, ScopeSummary | None] = {t: summarize_track(t, files_by_track.get(t, [])) for t in TRACKS}
    scopes["overall"] = summarize_overall(scopes, overall)
    skipped = {t: [f.path for f in files_by_track.get(t, []) if not f.ok] for t in TRACKS}
    routes = [r for t in TRACKS for r in summarize_routes(t, files_by_track.get(t, []))]
    return MethodSummary(name, scopes, overall, {t: v for t, v in skipped.items() if v}, routes)


def consistency_warnings(files_by_track: dict[str, list[ResultsFile]]) -> list[Problem]:
    """Repetitions of a track that cover different routes, and files given more than once."""
    out: list[Problem] = []
    seen: dict[str, str] = {}
    for track in TRACKS:
        files = files_by_track.get(track, [])
        for f in files:
            if f.path in seen:
                out.append(Problem(f.path, f"given more than once (as {seen[f.path]} and {track}); "
                                           "each copy counts as a repetition", "warning"))
            else:
                seen[f.path] = track
        good = [f for f in files if f.ok and f.records]
        if len(good) < 2:
            continue
        ref = sorted(r.route_id for r in good[0].records)
        for f in good[1:]:
            ids = sorted(r.route_id for r in f.records)
            if ids != ref:
                extra = sorted(set(ids) - set(ref))
                lacking = sorted(set(ref) - set(ids))
                detail = []
                if lacking:
                    detail.append("lacks " + ", ".join(lacking[:5]) + (" ..." if len(lacking) > 5 else ""))
                if extra:
                    detail.append("adds " + ", ".join(extra[:5]) + (" ..." if len(extra) > 5 else ""))
                if not detail:
                    detail.append(f"{len(ids)} route runs instead of {len(ref)}")
                out.append(Problem(f.path, f"{track} repetition covers other routes than {good[0].path} "
                                           f"({'; '.join(detail)})", "warning"))
    return out


# ----------------------------------------------------------------------------- comparison


def relative_change(value: float, base: float) -> float | None:
    """(value - base) / base in %; 0 when both are 0, ``None`` when only the base is 0."""
    if base == 0:
        return 0.0 if value == 0 else None
    return (value - base) / base * 100.0


def compare(method: MethodSummary, baseline: MethodSummary) -> dict[str, dict[str, Any] | None]:
    """Per scope: relative change of DS, RC, IS and of each infraction type (``None`` where either side lacks it,
    and for Overall when the two cover different tracks, whose totals would not be comparable)."""
    out: dict[str, dict[str, Any] | None] = {}
    for scope in SCOPES:
        m, b = method.scopes.get(scope), baseline.scopes.get(scope)
        if m is None or b is None or sorted(m.tracks_included) != sorted(b.tracks_included):
            out[scope] = None
            continue
        out[scope] = {n: relative_change(m.score(n), b.score(n)) for n in SCORES}
        out[scope]["infractions"] = {t: relative_change(m.infractions[t], b.infractions[t]) for t in INFRACTION_TYPES}
    return out


# ----------------------------------------------------------------------------- rendering


def _fmt_change(pct: float | None) -> str:
    if pct is None:
        return "(n/a)"
    text = f"{pct:+.0f}"
    if text in ("-0", "+0"):
        text = "+0"
    return f"({text}%)"


def _fmt(value: float | None, decimals: int) -> str:
    return "–" if value is None else f"{value:.{decimals}f}"


def _ordered_statuses(methods: list[MethodSummary]) -> list[str]:
    found: set[str] = set()
    for m in methods:
        for s in m.scopes.values():
            if s is not None:
                found.update(s.statuses)
    return [s for s in STATUS_ORDER if s in found] + sorted(found - set(STATUS_ORDER))


def _md_table(header: list[str], rows: list[list[str]], align_left: int = 1, also_left: tuple[int, ...] = ()) -> list[str]:
    """Columns before ``align_left`` and those in ``also_left`` are left-aligned, the rest right-aligned."""
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join("---" if i < align_left or i in also_left else "---:" for i in range(len(header))) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def short_status(status: str) -> str:
    """``Failed - Agent deviated from the route`` -> ``deviated``; ``Completed`` -> ``completed``."""
    known = {"Completed": "completed", "Failed - Agent deviated from the route": "deviated",
             "Failed - Agent timed out": "timed out", "Failed - Agent got blocked": "blocked", "Failed": "failed"}
    if status in known:
        return known[status]
    return status[len("Failed - "):] if status.startswith("Failed - ") else status


def render_markdown(method: MethodSummary, baseline: MethodSummary | None = None, *,
                    decimals: int = 2, per_km: bool = False, per_route: bool = False) -> str:
    methods = [baseline, method] if baseline is not None else [method]
    change = compare(method, baseline) if baseline is not None else None
    overall_text = ("Overall = mean over all routes (tracks weighted by their route count)"
                    if method.overall_mode == "routes" else "Overall = mean of the three track figures")
    out = ["# Leaderboard results", "",
           "Recomputed from `_checkpoint.records` (the files' `global_record` is ignored). Per route DS = RC x IS; "
           "a track's figure is the mean over its routes, averaged over repetitions; " + overall_text + ". "
           "DS and RC in %, IS as a factor.", ""]

    out += ["## Runs", ""]
    rows = []
    for m in methods:
        for t in TRACKS:
            s = m.scopes[t]
            skipped = m.skipped.get(t, [])
            rows.append([m.name, TRACK_TITLES[t], str(s.repetitions if s else 0),
                         _fmt(s.routes if s else None, 1 if s and s.routes != int(s.routes) else 0),
                         str(len(skipped))])
    out += _md_table(["Method", "Track", "Repetitions", "Routes per run", "Files skipped"], rows, 2)

    out += ["", "## Driving score (DS), route completion (RC), infraction score (IS)", ""]
    header = ["Method"] + [f"{TRACK_TITLES[s]} {n}" for s in SCOPES for n in SCORES]
    rows = []
    for m in methods:
        row = [m.name]
        for scope in SCOPES:
            s = m.scopes[scope]
            for n in SCORES:
                row.append(_fmt(s.score(n) if s else None, decimals))
        rows.append(row)
    if change is not None:
        row = ["change vs. baseline"]
        for scope in SCOPES:
            for n in SCORES:
                c = change[scope]
                row.append(_fmt_change(c[n]) if c else "–")
        rows.append(row)
    out += _md_table(header, rows)

    out += ["", "## Infractions", "",
            "Count per type, summed over the routes of one run and averaged over repetitions; Overall = sum of "
            "the tracks. Collisions = pedestrian + vehicle + layout." +
            (" Change relative to the baseline in parentheses." if baseline is not None else ""), ""]
    header = ["Track", "Method"] + [TYPE_TITLES[t] for t in INFRACTION_TYPES]
    rows = []
    for scope in ("overall",) + TRACKS:
        for m in methods:
            s = m.scopes[scope]
            row = [TRACK_TITLES[scope], m.name]
            for t in INFRACTION_TYPES:
                cell = _fmt(s.infractions[t] if s else None, decimals)
                if m is method and change is not None and change[scope] is not None:
                    cell += " " + _fmt_change(change[scope]["infractions"][t])
                row.append(cell)
            rows.append(row)
    out += _md_table(header, rows, 2)

    out += ["", "## Route status", "", "Routes per run with each status, averaged over repetitions.", ""]
    rows = []
    for m in methods:
        for status in _ordered_statuses([m]):
            rows.append([m.name, status] + [
                _fmt(m.scopes[sc].statuses.get(status, 0.0) if m.scopes[sc] else None, decimals) for sc in SCOPES])
    out += _md_table(["Method", "Status"] + [TRACK_TITLES[s] for s in SCOPES], rows, 2)

    if per_km:
        out += ["", "## Infractions per km", "",
                "Count / km driven, km driven = sum over routes of route_length x RC (ratio of totals).", ""]
        rows = []
        for scope in ("overall",) + TRACKS:
            for m in methods:
                s = m.scopes[scope]
                rates = s.per_km if s else None
                rows.append([TRACK_TITLES[scope], m.name, _fmt(s.driven_km if s else None, 3)] +
                            [_fmt(rates[t] if rates else None, 3) for t in INFRACTION_TYPES])
        out += _md_table(["Track", "Method", "km driven"] + [TYPE_TITLES[t] for t in INFRACTION_TYPES], rows, 2)

    if per_route:
        out += ["", "## Routes", "", "Mean over the runs of each route; the status of every run in file order.", ""]
        rows = []
        for m in methods:
            for r in m.routes:
                rows.append([TRACK_TITLES[r.track], r.route_id, m.name, _fmt(r.DS, decimals), _fmt(r.RC, decimals),
                             _fmt(r.IS, decimals), ", ".join(short_status(st) for st in r.statuses)])
        out += _md_table(["Track", "Route", "Method", "DS", "RC", "IS", "Status per run"], rows, 3, (6,))
    return "\n".join(out) + "\n"


def render_csv(method: MethodSummary, baseline: MethodSummary | None = None, *, per_km: bool = False,
               per_route: bool = False) -> str:
    """One tidy table: ``section,method,track,metric,value`` (values unrounded; empty where not available).

    Sections: ``score`` (DS, RC, IS), ``infractions`` (the six types), ``infractions_raw`` (the nine lists),
    ``status`` (status strings), ``runs`` (repetitions, routes), ``per_km`` (with ``per_km=True``),
    ``route_DS`` / ``route_RC`` / ``route_IS`` / ``route_completed`` (with ``per_route=True``; metric = route id,
    ``route_completed`` = share of its runs with status Completed) and, with a baseline, ``relative_change_pct``
    (method row, DS/RC/IS and the six types).
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["section", "method", "track", "metric", "value"])
    methods = [baseline, method] if baseline is not None else [method]
    for m in methods:
        for scope in SCOPES:
            s = m.scopes[scope]
            if s is None:
                continue
            writer.writerow(["runs", m.name, scope, "repetitions", s.repetitions])
            writer.writerow(["runs", m.name, scope, "routes", _num(s.routes)])
            for n in SCORES:
                writer.writerow(["score", m.name, scope, n, _num(s.score(n))])
            for t in INFRACTION_TYPES:
                writer.writerow(["infractions", m.name, scope, t, _num(s.infractions[t])])
            for k in INFRACTION_KEYS:
                writer.writerow(["infractions_raw", m.name, scope, k, _num(s.infractions_raw[k])])
            for status, v in s.statuses.items():
                writer.writerow(["status", m.name, scope, status, _num(v)])
            if per_km:
                writer.writerow(["per_km", m.name, scope, "driven_km", _num(s.driven_km)])
                for t in INFRACTION_TYPES:
                    writer.writerow(["per_km", m.name, scope, t, _num(s.per_km[t] if s.per_km else None)])
    if per_route:
        for m in methods:
            for r in m.routes:
                for n in SCORES:
                    writer.writerow([f"route_{n}", m.name, r.track, r.route_id, _num(getattr(r, n))])
                done = sum(st == "Completed" for st in r.statuses) / len(r.statuses)
                writer.writerow(["route_completed", m.name, r.track, r.route_id, _num(done)])
    if baseline is not None:
        for scope, c in compare(method, baseline).items():
            if c is None:
                continue
            for n in SCORES:
                writer.writerow(["relative_change_pct", method.name, scope, n, _num(c[n])])
            for t in INFRACTION_TYPES:
                writer.writerow(["relative_change_pct", method.name, scope, t, _num(c["infractions"][t])])
    return buf.getvalue()


def _num(value: float | int | None) -> str:
    if value is None:
        return ""
    if isinstance(value, int) or float(value).is_integer():
        return str(int(value))
    return repr(float(value))


def _scope_json(s: ScopeSummary | None) -> dict[str, Any] | None:
    if s is None:
        return None
    return {
        "DS": s.DS,
        "RC": s.RC,
        "IS": s.IS,
        "infractions": dict(s.infractions),
        "infractions_raw": dict(s.infractions_raw),
        "statuses": dict(s.statuses),
        "repetitions": s.repetitions,
        "routes": s.routes,
        "driven_km": s.driven_km,
        "per_km": s.per_km,
        "tracks_included": list(s.tracks_included),
        "files": list(s.files),
    }


def method_json(m: MethodSummary) -> dict[str, Any]:
    return {"name": m.name, "overall_mode": m.overall_mode,
            "tracks": {scope: _scope_json(m.scopes[scope]) for scope in SCOPES},
            "skipped_files": {t: list(v) for t, v in m.skipped.items()},
            "routes": [{"track": r.track, "route_id": r.route_id, "DS": r.DS, "RC": r.RC, "IS": r.IS,
                        "statuses": list(r.statuses), "files": list(r.files)} for r in m.routes]}


def to_json(method: MethodSummary, baseline: MethodSummary | None = None,
            problems: Iterable[Problem] = ()) -> dict[str, Any]:
    """``tracks`` (tiny/short/long/overall, each ``None`` when absent) with plain numbers, as the issue asks.

    Also ``name``, ``overall_mode``, ``skipped_files``, ``routes`` (per route: track, route_id, mean DS/RC/IS,
    statuses per run, files), ``baseline`` (same shape, or ``None``),
    ``relative_change`` (per scope, or ``None``) and ``problems`` (the stderr lines).
    """
    out = method_json(method)
    out["baseline"] = method_json(baseline) if baseline is not None else None
    out["relative_change"] = compare(method, baseline) if baseline is not None else None
    out["problems"] = [str(p) for p in problems]
    return out


def render_json(method: MethodSummary, baseline: MethodSummary | None = None,
                problems: Iterable[Problem] = ()) -> str:
    def clean(value: Any) -> Any:  # JSON has no NaN/inf; none are produced, but never emit invalid JSON
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(to_json(method, baseline, problems)), indent=2) + "\n"
