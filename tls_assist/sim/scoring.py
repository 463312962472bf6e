"""Leaderboard-1.0 scores of one route from a list of events: pure, no simulator.

- RC (route completion, %): 100 when the route was completed, else the furthest progress along the route.
- IS (infraction score, 0..1): the product of one factor per penalised event: pedestrian collision 0.50, vehicle
  collision 0.60, static/layout collision 0.65, red light 0.70, stop sign 0.80, and once per route the off-lane
  factor (1 - % of the driven distance outside the route lanes / 100).
- Route deviation, blocked and timeout end the route and carry no factor (their effect is the lost RC).
- DS = RC x IS per route; global DS, RC and IS are plain means over routes (never DS = mean RC x mean IS).
- Speeding is counted (``speeding``) but not scored, as on the leaderboard.

The record written is a leaderboard ``_checkpoint.records`` entry, so ``tls-assist report`` reads bench files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

#: event type -> (leaderboard infraction list, IS factor or None when not penalised by a factor)
EVENT_TYPES: dict[str, tuple[str, float | None]] = {
    "collision_pedestrian": ("collisions_pedestrian", 0.50),
    "collision_vehicle": ("collisions_vehicle", 0.60),
    "collision_layout": ("collisions_layout", 0.65),
    "red_light": ("red_light", 0.70),
    "stop_sign": ("stop_infraction", 0.80),
    "route_dev": ("route_dev", None),
    "timeout": ("route_timeout", None),
    "blocked": ("vehicle_blocked", None),
    "speeding": ("speeding", None),
}
LEADERBOARD_KEYS = ("collisions_pedestrian", "collisions_vehicle", "collisions_layout", "red_light",
                    "stop_infraction", "outside_route_lanes", "route_dev", "route_timeout", "vehicle_blocked")
#: events that end the route, with the leaderboard status string
TERMINAL = {"route_dev": "Failed - Agent deviated from the route", "timeout": "Failed - Agent timed out",
            "blocked": "Failed - Agent got blocked"}
STATUS_COMPLETED = "Completed"
STATUS_FAILED = "Failed"
#: the counts the CLI reports: name -> event types summed
COUNT_TYPES: dict[str, tuple[str, ...]] = {
    "red_light": ("red_light",),
    "stop_sign": ("stop_sign",),
    "speeding": ("speeding",),
    "collisions": ("collision_pedestrian", "collision_vehicle", "collision_layout"),
    "route_dev": ("route_dev",),
    "timeout": ("timeout", "blocked"),
}


@dataclass(frozen=True)
class Event:
    """One infraction: its type (a key of EVENT_TYPES), simulated time in s, and words for the record."""

    type: str
    t: float = 0.0
    detail: str = ""

    def __post_init__(self) -> None:
        if self.type not in EVENT_TYPES:
            raise ValueError(f"unknown event type {self.type!r}; expected one of {', '.join(EVENT_TYPES)}")

    def message(self) -> str:
        return f"{self.type} at t={self.t:.1f}s" + (f": {self.detail}" if self.detail else "")


@dataclass
class RouteScore:
    route_id: str
    rc: float  # %
    is_: float  # 0..1
    ds: float  # %
    status: str
    counts: dict[str, int]
    events: list[Event] = field(default_factory=list)
    outside_route_pct: float = 0.0
    route_length: float = 0.0
    duration_game: float = 0.0
    duration_system: float = 0.0

    def record(self, index: int = 0) -> dict[str, Any]:
        """The leaderboard-1.0 record of this route (``speeding`` is an extra list, ignored by the leaderboard)."""
        infractions: dict[str, list[str]] = {key: [] for key in LEADERBOARD_KEYS}
        infractions["speeding"] = []
        for event in self.events:
            infractions[EVENT_TYPES[event.type][0]].append(event.message())
        if self.outside_route_pct > 0:
            infractions["outside_route_lanes"].append(
                f"Agent went outside its route lanes for {self.outside_route_pct:.2f}% of the route")
        return {
            "route_id": self.route_id, "index": index, "status": self.status,
            "scores": {"score_route": round(self.rc, 4), "score_penalty": round(self.is_, 6),
                       "score_composed": round(self.ds, 4)},
            "meta": {"duration_system": round(self.duration_system, 3), "duration_game": round(self.duration_game, 3),
                     "route_length": round(self.route_length, 3)},
            "infractions": infractions,
        }


def infraction_score(events: Iterable[Event], outside_route_pct: float = 0.0) -> float:
    score = 1.0
    for event in events:
        factor = EVENT_TYPES[event.type][1]
        if factor is not None:
            score *= factor
    if outside_route_pct > 0:
        score *= max(0.0, 1.0 - min(outside_route_pct, 100.0) / 100.0)
    return score


def counts(events: Iterable[Event]) -> dict[str, int]:
    events = list(events)
    return {name: sum(1 for e in events if e.type in types) for name, types in COUNT_TYPES.items()}


def score_route(route_id: str, events: Sequence[Event], progress: float, completed: bool,
                outside_route_pct: float = 0.0, route_length: float = 0.0, duration_game: float = 0.0,
                duration_system: float = 0.0) -> RouteScore:
    """Scores of one route. ``progress`` is the completed fraction of the route (0..1) at its end; ``completed``
    says the target was reached (RC 100). Events after the first terminal one are ignored (the route ended)."""
    kept: list[Event] = []
    status = STATUS_COMPLETED if completed else STATUS_FAILED
    for event in sorted(events, key=lambda e: e.t):
        kept.append(event)
        if event.type in TERMINAL:
            status = TERMINAL[event.type]
            completed = False
            break
    rc = 100.0 if completed else 100.0 * min(max(progress, 0.0), 1.0)
    is_ = infraction_score(kept, outside_route_pct)
    return RouteScore(route_id, rc, is_, rc * is_, status, counts(kept), kept, outside_route_pct, route_length,
                      duration_game, duration_system)


def global_scores(scores: Sequence[RouteScore]) -> dict[str, Any]:
    """Plain means over routes (the leaderboard's global record) and summed counts."""
    n = len(scores)
    if n == 0:
        return {"RC": 0.0, "IS": 0.0, "DS": 0.0, "routes": 0, "infractions": counts([])}
    total = {name: sum(s.counts[name] for s in scores) for name in COUNT_TYPES}
    return {"RC": sum(s.rc for s in scores) / n, "IS": sum(s.is_ for s in scores) / n,
            "DS": sum(s.ds for s in scores) / n, "routes": n, "infractions": total}


def results_document(scores: Sequence[RouteScore], entry_status: str = "Finished") -> dict[str, Any]:
    """A leaderboard-1.0 results file (``_checkpoint`` with records and global_record)."""
    g = global_scores(scores)
    records = [s.record(i) for i, s in enumerate(scores)]
    inf_totals = {key: float(sum(len(r["infractions"][key]) for r in records)) for key in LEADERBOARD_KEYS}
    global_record = {
        "route_id": -1, "index": -1, "status": "Completed" if all(s.status == STATUS_COMPLETED for s in scores)
        else "Failed",
        "scores": {"score_route": g["RC"], "score_penalty": g["IS"], "score_composed": g["DS"]},
        "infractions": inf_totals,
        "meta": {"exceptions": []},
    }
    return {"_checkpoint": {"global_record": global_record, "progress": [len(scores), len(scores)],
                            "records": records},
            "entry_status": entry_status, "eligible": True,
            "values": [f"{g['DS']:.3f}", f"{g['RC']:.3f}", f"{g['IS']:.3f}"],
            "labels": ["Avg. driving score", "Avg. route completion", "Avg. infraction penalty"]}
