"""Turns the per-tick simulator signals into leaderboard events. Pure: fed plain numbers, no simulator.

- red light: a rising edge of MetaDrive's ``red_light`` (the ego touching the invisible wall of a red light),
  once per light;
- stop sign: crossing a stop-sign line without having been below ``STOP_SPEED`` (0.1 m/s, the leaderboard's
  threshold) within ``STOP_ZONE_M`` before it;
- speeding: above the posted limit x ``SPEED_TOLERANCE`` for more than ``SPEEDING_MIN_S``; one event per stretch;
- collisions: rising edges of the crash flags (vehicle, pedestrian, layout = objects, buildings, kerb), one event
  per kind within ``COLLISION_DEBOUNCE_S``;
- route deviation: out of road, or further than ``ROUTE_DEV_M`` from the route; timeout: past the route's time
  budget; blocked: below 0.1 m/s for ``BLOCKED_S``. These three end the route.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tls_assist.sim.scoring import Event

STOP_SPEED = 0.1
STOP_ZONE_M = 8.0
SPEED_TOLERANCE = 1.10
SPEEDING_MIN_S = 1.0
COLLISION_DEBOUNCE_S = 3.0
ROUTE_DEV_M = 6.0
BLOCKED_S = 60.0
FRONT_M = 2.6  # ego centre to front bumper


@dataclass
class Tick:
    t: float
    s: float  # ego centre along the route, m
    lateral: float  # distance from the route, m
    speed: float  # m/s
    limit_kmh: float  # posted limit at s (ground truth)
    red_light: bool = False
    light_id: int | None = None  # the light whose wall was touched (nearest ahead)
    crash_vehicle: bool = False
    crash_human: bool = False
    crash_layout: bool = False
    out_of_road: bool = False


@dataclass
class Monitor:
    stop_sign_lines: list[float]  # s of each stop-sign line
    timeout_s: float
    events: list[Event] = field(default_factory=list)
    ended: str | None = None  # terminal event type
    _red_lights: set = field(default_factory=set)
    _prev: dict = field(default_factory=dict)
    _last_crash: dict = field(default_factory=dict)
    _min_speed: dict = field(default_factory=dict)
    _done_lines: set = field(default_factory=set)
    _over_since: float | None = None
    _speeding_counted: bool = False
    _still_since: float | None = None

    def update(self, tick: Tick) -> None:
        if self.ended:
            return
        if tick.red_light and not self._prev.get("red_light"):
            key = tick.light_id if tick.light_id is not None else len(self._red_lights)
            if key not in self._red_lights:
                self._red_lights.add(key)
                self.events.append(Event("red_light", tick.t, f"ran the red light #{key} at {tick.speed * 3.6:.0f} km/h"))
        for flag, kind in (("crash_vehicle", "collision_vehicle"), ("crash_human", "collision_pedestrian"),
                           ("crash_layout", "collision_layout")):
            on = getattr(tick, flag)
            if on and not self._prev.get(flag) and tick.t - self._last_crash.get(kind, -1e9) >= COLLISION_DEBOUNCE_S:
                self._last_crash[kind] = tick.t
                self.events.append(Event(kind, tick.t, f"at {tick.speed * 3.6:.0f} km/h"))
            self._prev[flag] = on
        self._prev["red_light"] = tick.red_light

        front = tick.s + FRONT_M
        for i, line in enumerate(self.stop_sign_lines):
            if i in self._done_lines:
                continue
            if line - STOP_ZONE_M <= front < line:
                self._min_speed[i] = min(self._min_speed.get(i, 1e9), tick.speed)
            elif front >= line:
                self._done_lines.add(i)
                if self._min_speed.get(i, 1e9) >= STOP_SPEED:
                    self.events.append(Event("stop_sign", tick.t, f"did not stop at stop sign #{i} "
                                                                  f"(lowest speed {self._min_speed.get(i, tick.speed):.2f} m/s)"))

        if tick.speed * 3.6 > tick.limit_kmh * SPEED_TOLERANCE:
            self._over_since = tick.t if self._over_since is None else self._over_since
            if not self._speeding_counted and tick.t - self._over_since >= SPEEDING_MIN_S:
                self._speeding_counted = True
                self.events.append(Event("speeding", tick.t, f"{tick.speed * 3.6:.0f} km/h in a {tick.limit_kmh:.0f} zone"))
        else:
            self._over_since, self._speeding_counted = None, False

        if tick.out_of_road or tick.lateral > ROUTE_DEV_M:
            self._end("route_dev", tick.t, f"{tick.lateral:.1f} m off the route")
        elif tick.t > self.timeout_s:
            self._end("timeout", tick.t, f"time budget {self.timeout_s:.0f} s")
        else:
            if tick.speed < STOP_SPEED:
                self._still_since = tick.t if self._still_since is None else self._still_since
                if tick.t - self._still_since >= BLOCKED_S:
                    self._end("blocked", tick.t, f"still for {BLOCKED_S:.0f} s")
            else:
                self._still_since = None

    def _end(self, kind: str, t: float, detail: str) -> None:
        self.events.append(Event(kind, t, detail))
        self.ended = kind
