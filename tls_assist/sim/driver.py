"""The driver every agent shares: notice text in, target speed and stop point out. Pure, no simulator.

The driver reads the notice through the pipeline's own phrase banks (``tls_assist.messages.phrases``), so the
loop tests that the messages are actionable: red -> stop at the next stop line (and wait for green), yellow ->
stop if it can do so comfortably, else go on, stop sign -> stop at the line, wait ``stop_hold_s``, go, speed limit
-> drive at that limit. It knows the route's geometry (where the next stop line is, as a driver sees the road) but
never the state of a light or where a sign is: those come only from the notice.

Plug in another driver (e.g. a language model) by implementing :class:`Driver`: ``reset()`` and
``act(DriverInput) -> DriverCommand``; the runner turns the command into steering and pedals.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Protocol

from tls_assist.messages.phrases import PHRASE_BANKS

KMH = 1 / 3.6


@dataclass(frozen=True)
class DriverInput:
    t: float  # simulated time, s
    speed: float  # m/s
    notice: str  # the notice text of this tick ("" = none)
    stop_line_distance: float | None = None  # m to the next stop line on the route (map), None if none ahead
    stop_line_id: int | None = None  # which stop line that is (stable while approaching it)


@dataclass(frozen=True)
class DriverCommand:
    target_speed: float  # m/s when nothing needs stopping for
    stop_distance: float | None = None  # stop this many metres ahead (None = no stop wanted)
    reason: str = ""


class Driver(Protocol):
    """What the runner needs from a driver; a language-model driver implements the same two methods."""

    def reset(self) -> None: ...

    def act(self, inp: DriverInput) -> DriverCommand: ...


@dataclass(frozen=True)
class Intent:
    light: str | None = None  # red | yellow | green | off
    sign: str | None = None  # stop | yield | speed_30 | speed_60 | speed_90
    unparsed: str = ""


def _phrase_index() -> list[tuple[str, str, str]]:
    """(phrase, table, class) for every phrase of every bank, longest first (so no phrase eats part of another)."""
    seen: dict[str, tuple[str, str]] = {}
    for bank in PHRASE_BANKS.values():
        for table, classes in bank.items():
            for cls, phrases in classes.items():
                for phrase in phrases:
                    seen.setdefault(phrase.lower(), (table, cls))
    return sorted(((p, t, c) for p, (t, c) in seen.items()), key=lambda x: -len(x[0]))


_PHRASES = _phrase_index()


def parse_notice(text: str) -> Intent:
    """What a notice asks for, read with the phrase banks; words no bank knows are returned in ``unparsed``."""
    rest = " ".join(text.strip().lower().split())
    light = sign = None
    for phrase, table, cls in _PHRASES:
        if phrase in rest:
            rest = rest.replace(phrase, " ", 1)
            if table == "lights" and light is None:
                light = cls
            elif table == "signs" and sign is None:
                sign = cls
    return Intent(light, sign, re.sub(r"\s+", " ", rest).strip())


@dataclass
class NoticeDriver:
    """The rule driver. ``default_limit_kmh`` is the speed it drives when no limit is known (urban default)."""

    default_limit_kmh: float = 50.0
    speed_margin: float = 0.95  # drive at this fraction of the limit
    comfort_decel: float = 3.0  # m/s^2, a stop needing more for a yellow light is not attempted
    max_decel: float = 7.0  # m/s^2, beyond this even a red cannot be stopped for
    light_memory_s: float = 2.0  # a red/yellow notice is remembered this long while approaching (flicker)
    give_up_s: float = 8.0  # stopped at a red line with no light notice for this long: go on
    stop_hold_s: float = 2.0  # wait at a stop sign's line
    stop_zone_m: float = 4.0  # within this of the line and still: stopped at it
    look_ahead_m: float = 60.0  # stop lines further than this are not acted on
    stopped_speed: float = 0.3  # m/s, below this the car counts as standing (MetaDrive's speed jitters at rest)
    limit_kmh: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.limit_kmh = self.default_limit_kmh
        self._light: str | None = None
        self._light_t = -math.inf
        self._light_line: int | None = None
        self._waiting_red_since: float | None = None
        self._stop_pending = False
        self._stop_line: int | None = None
        self._stopped_since: float | None = None
        self._served: set[int] = set()
        self._prev_line: int | None = None

    def act(self, inp: DriverInput) -> DriverCommand:
        intent = parse_notice(inp.notice) if inp.notice else Intent()
        d, line = inp.stop_line_distance, inp.stop_line_id
        if line != self._prev_line:  # passed a stop line: what was about it is over
            self._light, self._light_t, self._waiting_red_since = None, -math.inf, None
            self._stop_pending, self._stopped_since = False, None
            self._prev_line = line
        if intent.sign in ("speed_30", "speed_60", "speed_90"):
            self.limit_kmh = float(intent.sign.split("_")[1])
        if intent.sign == "stop" and line is not None and line not in self._served:
            self._stop_pending = True
        if intent.light is not None:
            self._light, self._light_t = intent.light, inp.t
        cruise = self.limit_kmh * KMH * self.speed_margin
        near = d is not None and d <= self.look_ahead_m
        at_line = near and d <= self.stop_zone_m and inp.speed < self.stopped_speed

        # traffic light
        if self._light in ("red", "yellow") and near:
            fresh = inp.t - self._light_t <= self.light_memory_s
            if at_line and self._light == "red":
                if self._waiting_red_since is None:
                    self._waiting_red_since = inp.t
            waiting = self._waiting_red_since is not None and inp.t - self._light_t <= self.give_up_s
            need = inp.speed ** 2 / (2 * max(d, 0.1))
            if waiting or (fresh and self._light == "red" and need <= self.max_decel):
                return DriverCommand(cruise, d, f"{self._light} light: stop at the line {d:.0f} m ahead")
            if fresh and self._light == "yellow" and need <= self.comfort_decel:
                return DriverCommand(cruise, d, f"yellow light: stop at the line {d:.0f} m ahead")
        if self._light == "green":
            self._waiting_red_since = None

        # stop sign
        if self._stop_pending and near and line not in self._served:
            if at_line:
                self._stopped_since = self._stopped_since if self._stopped_since is not None else inp.t
                if inp.t - self._stopped_since >= self.stop_hold_s:
                    self._served.add(line)
                    self._stop_pending = False
                    return DriverCommand(cruise, None, "stop sign: stopped, going on")
            else:
                self._stopped_since = None
            return DriverCommand(cruise, d, f"stop sign: stop at the line {d:.0f} m ahead")
        return DriverCommand(cruise, None, f"cruise at {self.limit_kmh:.0f} km/h")


@dataclass
class Controller:
    """Pedals from (target speed, stop distance); steering by pure pursuit. Pure: numbers in, numbers out."""

    stop_margin: float = 1.5  # m before the line where the front should come to rest
    brake_decel: float = 3.0  # m/s^2 planned when stopping
    lat_accel: float = 2.0  # m/s^2 allowed in curves
    wheelbase: float = 2.5
    max_steer_rad: float = math.radians(40)
    kp: float = 0.5

    def speed_reference(self, cmd: DriverCommand, curvature_ahead: float) -> float:
        v = cmd.target_speed
        if curvature_ahead > 1e-4:
            v = min(v, math.sqrt(self.lat_accel / curvature_ahead))
        if cmd.stop_distance is not None:
            room = max(cmd.stop_distance - self.stop_margin, 0.0)
            v = min(v, math.sqrt(2 * self.brake_decel * room))
        return v

    def pedal(self, v_ref: float, speed: float) -> float:
        """Throttle (>0) / brake (<0) in [-1, 1]."""
        if v_ref < 0.3:  # stopping: hold the brake (a small positive reference makes the car creep and rock)
            return -1.0
        return max(-1.0, min(1.0, self.kp * (v_ref - speed)))

    def steer(self, heading: float, position: tuple[float, float], target: tuple[float, float]) -> float:
        """Pure pursuit towards ``target`` (world x, y); returns MetaDrive's steering in [-1, 1] (left > 0)."""
        dx, dy = target[0] - position[0], target[1] - position[1]
        alpha = math.atan2(dy, dx) - heading
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        dist = max(math.hypot(dx, dy), 1.0)
        delta = math.atan2(2 * self.wheelbase * math.sin(alpha), dist)
        return max(-1.0, min(1.0, delta / self.max_steer_rad))
