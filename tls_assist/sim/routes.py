"""The named routes and the light timings: pure data and pure functions, no simulator.

A route is a MetaDrive procedural map (a block sequence: S straight, C curve, X 4-way and T 3-way intersection,
one lane each way) with a fixed seed, and what the test bed places on it: a light (with its timings) or a stop
sign at some of the intersections the route crosses, speed-limit signs at given distances along the route, and
optionally background traffic. Lengths follow LangAuto's tracks: tiny ~ 100-250 m, short ~ 250-450 m,
long ~ 450-900 m of driven route.
"""

from __future__ import annotations

from dataclasses import dataclass

LIGHT_STATES = ("red", "yellow", "green")


@dataclass(frozen=True)
class LightSpec:
    """A light at the route's ``intersection``-th intersection (0-based).

    ``cycle`` is a list of (state, seconds), repeated from t = 0 shifted by ``offset`` seconds. With
    ``turn_red_at`` set, the light shows its first state (green) until the ego is that many metres from the stop
    line, then goes through yellow (``yellow_s``) to red (``red_s``) and then back to green for good.
    """

    intersection: int
    cycle: tuple[tuple[str, float], ...] = (("red", 10.0), ("green", 15.0), ("yellow", 3.0))
    offset: float = 0.0
    turn_red_at: float | None = None
    yellow_s: float = 3.0
    red_s: float = 10.0

    def __post_init__(self) -> None:
        for state, seconds in self.cycle:
            if state not in LIGHT_STATES or seconds <= 0:
                raise ValueError(f"bad light phase ({state!r}, {seconds!r})")


@dataclass(frozen=True)
class SignSpec:
    """A sign: ``stop`` at the route's ``intersection``-th intersection (at its stop line), or a speed limit
    (``speed_30``/``speed_60``/``speed_90``) at ``s`` metres along the route, on the right."""

    kind: str
    intersection: int | None = None
    s: float | None = None

    def __post_init__(self) -> None:
        if self.kind == "stop" and self.intersection is None:
            raise ValueError("a stop sign needs an intersection")
        if self.kind.startswith("speed_") and self.s is None:
            raise ValueError("a speed-limit sign needs s (metres along the route)")
        if self.kind not in ("stop", "yield", "speed_30", "speed_60", "speed_90"):
            raise ValueError(f"unknown sign {self.kind!r}")

    @property
    def limit_kmh(self) -> float | None:
        return float(self.kind.split("_")[1]) if self.kind.startswith("speed_") else None


@dataclass(frozen=True)
class RouteSpec:
    name: str
    blocks: str  # MetaDrive block sequence
    seed: int
    lights: tuple[LightSpec, ...] = ()
    signs: tuple[SignSpec, ...] = ()
    traffic_density: float = 0.0
    default_limit_kmh: float = 50.0
    timeout_s: float | None = None  # None: from the route length (see runner.route_timeout)
    note: str = ""

    @property
    def track(self) -> str:
        return self.name.split("-")[0]


def light_state(spec: LightSpec, t: float, approach: dict) -> str:
    """The light's state at time ``t``. ``approach`` is per-light memory the caller keeps and passes back; set
    ``approach['distance']`` to the ego's distance to this light's stop line (None when unknown/passed)."""
    if spec.turn_red_at is not None:
        start = approach.get("triggered_at")
        dist = approach.get("distance")
        if start is None and dist is not None and 0 <= dist <= spec.turn_red_at:
            approach["triggered_at"] = start = t
        if start is None:
            return "green"
        dt = t - start
        if dt < spec.yellow_s:
            return "yellow"
        if dt < spec.yellow_s + spec.red_s:
            return "red"
        return "green"
    period = sum(s for _, s in spec.cycle)
    x = (t + spec.offset) % period
    for state, seconds in spec.cycle:
        if x < seconds:
            return state
        x -= seconds
    return spec.cycle[-1][0]


def _routes() -> dict[str, RouteSpec]:
    red10 = (("red", 16.0), ("green", 20.0), ("yellow", 3.0))
    green_first = (("green", 6.0), ("yellow", 3.0), ("red", 10.0))
    r = [
        # tiny: one intersection
        RouteSpec("tiny-1", "SXS", 11, lights=(LightSpec(0, red10),), note="light red at the start, green after 16 s"),
        RouteSpec("tiny-2", "SXS", 12, signs=(SignSpec("stop", intersection=0), SignSpec("speed_30", s=20.0)),
                  note="30 zone, stop sign"),
        RouteSpec("tiny-3", "SXS", 13, lights=(LightSpec(0, turn_red_at=45.0),),
                  note="light turns yellow then red as the ego comes within 45 m"),
        RouteSpec("tiny-4", "STS", 14, signs=(SignSpec("speed_60", s=15.0), SignSpec("stop", intersection=0)),
                  note="60 zone, stop sign at a T"),
        # short: two intersections
        RouteSpec("short-1", "SXSXS", 21, lights=(LightSpec(0, red10),),
                  signs=(SignSpec("speed_30", s=20.0), SignSpec("stop", intersection=1)),
                  note="red start, 30 zone, stop sign"),
        RouteSpec("short-2", "SXSTS", 22, lights=(LightSpec(0, turn_red_at=45.0), LightSpec(1, green_first, 4.0)),
                  traffic_density=0.08, note="light turning red on approach, cycling light, traffic"),
        RouteSpec("short-3", "SCXS", 23, lights=(LightSpec(0, red10, offset=3.0),),
                  signs=(SignSpec("speed_90", s=15.0),), note="90 zone, curve, red light"),
        # long: three or four intersections
        RouteSpec("long-1", "SXSXSTS", 31,
                  lights=(LightSpec(0, red10), LightSpec(2, turn_red_at=45.0)),
                  signs=(SignSpec("speed_30", s=20.0), SignSpec("stop", intersection=1), SignSpec("speed_60", s=260.0)),
                  traffic_density=0.08, note="two lights, stop sign, 30 and 60 zones, traffic"),
        RouteSpec("long-2", "SXSCXSXS", 32,
                  lights=(LightSpec(0, turn_red_at=45.0), LightSpec(1, red10, offset=5.0)),
                  signs=(SignSpec("stop", intersection=2), SignSpec("speed_60", s=15.0)),
                  note="two lights, stop sign, 60 zone"),
    ]
    return {route.name: route for route in r}


ROUTES: dict[str, RouteSpec] = _routes()
#: the routes CI runs (one short route per agent)
CI_ROUTE = "tiny-1"


def get_route(name: str) -> RouteSpec:
    if name not in ROUTES:
        raise KeyError(f"unknown route {name!r}; known: {', '.join(ROUTES)}")
    return ROUTES[name]
