"""One route, one agent: the closed loop (camera -> notice -> driver -> controller -> simulator) and its scores."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

from tls_assist.sim import scoring
from tls_assist.sim.agents import make_source
from tls_assist.sim.driver import Controller, Driver, DriverInput, NoticeDriver
from tls_assist.sim.monitor import FRONT_M, Monitor, Tick
from tls_assist.sim.routes import RouteSpec, get_route

SECONDS_PER_METRE = 0.4  # route time budget, as the leaderboard's RouteTimeoutTest (0.4 s/m) ...
TIMEOUT_MARGIN_S = 30.0  # ... plus this, for the waits at red lights and stop signs
ARRIVE_M = 6.0


def route_timeout(spec: RouteSpec, length: float) -> float:
    return spec.timeout_s if spec.timeout_s is not None else SECONDS_PER_METRE * length + TIMEOUT_MARGIN_S


@dataclass
class EpisodeResult:
    route: str
    agent: str
    seed: int
    score: scoring.RouteScore
    frames: int
    fps: float
    wall_s: float
    sim_s: float
    steps_limited: bool
    trace: list[dict] = field(default_factory=list)
    timing: dict = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "route": self.route, "agent": self.agent, "seed": self.seed,
            "RC": round(self.score.rc, 3), "IS": round(self.score.is_, 4), "DS": round(self.score.ds, 3),
            "status": self.score.status, "infractions": dict(self.score.counts),
            "frames": self.frames, "fps": round(self.fps, 2), "sim_s": round(self.sim_s, 1),
            "wall_s": round(self.wall_s, 1), "route_length": round(self.score.route_length, 1),
            "steps_limited": self.steps_limited, "timing": self.timing,
            "events": [e.message() for e in self.score.events],
        }


def _limit_at(world: Any, s: float) -> float:
    limit = world.spec.default_limit_kmh
    for sign in world.signs:
        if sign.limit_kmh is not None and sign.s <= s + FRONT_M:
            limit = sign.limit_kmh
    return limit


def run_episode(route: str | RouteSpec, agent: str, *, steps: int | None = None, model: str | None = None,
                config: str | None = None, render: bool | None = None, video: str | None = None,
                driver: Driver | None = None, camera: Any = None, pipeline_overrides: dict | None = None,
                keep_trace: bool = False, progress: Callable[[str], None] | None = None, perceive_every: int = 2,
                on_step: Callable[[Any, Any], None] | None = None) -> EpisodeResult:
    """Drive ``route`` with ``agent``. ``on_step(tick, signals)`` sees every tick the monitor sees and the
    simulator's raw signals (tests check the scores against them). The camera is rendered and the pipeline run
    every ``perceive_every``-th 0.1 s tick (default 2: 5 Hz perception, 10 Hz control; the notice is held in
    between), which halves the CPU cost of a camera agent."""
    from tls_assist.sim.world import World

    spec = get_route(route) if isinstance(route, str) else route
    source = make_source(agent, model, config, pipeline_overrides)
    want_frames = source.needs_camera or bool(video) or bool(render)
    world = World(spec, render=want_frames, camera=camera)
    drv = driver or NoticeDriver(default_limit_kmh=spec.default_limit_kmh)
    ctl = Controller()
    writer = None
    t_start = time.perf_counter()
    try:
        world.reset()
        drv.reset()
        source.reset()
        length = world.route.length
        stop_sign_lines = [line.s - 0.3 for line in world.stop_lines if line.kind == "stop"]
        monitor = Monitor(stop_sign_lines, route_timeout(spec, length))
        light_of_line = {placed.stop.index: i for i, placed in enumerate(world.lights)}
        if video:
            from tls_assist.sim.video import VideoSink

            writer = VideoSink(video, fps=10.0 / max(1, int(perceive_every)))  # real time
        t_loop = time.perf_counter()
        frames, progress_s, completed, n = 0, 0.0, False, 0
        trace: list[dict] = []
        notice = ""
        t_render = t_notice = 0.0
        every = max(1, int(perceive_every))
        while True:
            if steps is not None and n >= steps:
                break
            s, lateral = world.ego_s()
            stop = world.next_stop_line(s)
            perceive = n % every == 0
            t0 = time.perf_counter()
            frame = world.frame() if want_frames and perceive else None
            t1 = time.perf_counter()
            if perceive or not source.needs_camera:
                notice = source.notice(world, frame if source.needs_camera else None, s)
            t_notice += time.perf_counter() - t1
            t_render += t1 - t0
            d_line = None if stop is None else stop.s - 0.3 - (s + FRONT_M)
            cmd = drv.act(DriverInput(world.t, world.speed, notice, d_line, None if stop is None else stop.index))
            v_ref = ctl.speed_reference(cmd, world.route.curvature_ahead(s, 25.0))
            gap = world.lead_gap(s) if spec.traffic_density > 0 else None
            if gap is not None:
                v_ref = min(v_ref, max(0.0, 2 * 3.0 * max(gap - 4.0, 0.0)) ** 0.5)
            target = world.route.point_at(s + max(6.0, 0.8 * world.speed))
            steer = ctl.steer(world.heading, world.position, (float(target[0]), float(target[1])))
            pedal = ctl.pedal(v_ref, world.speed)
            if want_frames:
                world.set_camera_active((n + 1) % every == 0)  # render only for the ticks that perceive
            t2 = time.perf_counter()
            sig = world.step(steer, pedal)
            t_render += time.perf_counter() - t2
            n += 1
            if frame is not None:
                frames += 1
            s2, lateral2 = world.ego_s()
            progress_s = max(progress_s, s2)
            near_light = None
            if sig.red_light and stop is not None:
                near_light = light_of_line.get(stop.index)
            tick = Tick(world.t, s2, lateral2, world.speed, _limit_at(world, s2), sig.red_light, near_light,
                        sig.crash_vehicle, sig.crash_human,
                        sig.crash_object or sig.crash_building or sig.crash_sidewalk, sig.out_of_road)
            monitor.update(tick)
            if on_step is not None:
                on_step(tick, sig)
            if writer is not None and frame is not None:
                writer.add(frame, notice, cmd.reason, world, s)
            if keep_trace:
                rec = {"t": round(world.t, 2), "s": round(s2, 2), "v": round(world.speed, 2), "notice": notice,
                       "reason": cmd.reason, "lights": [p.state for p in world.lights],
                       "stop_d": None if d_line is None else round(d_line, 2)}
                last = getattr(source, "last", None)
                if last is not None and hasattr(last, "detections"):
                    rec["det"] = [d.to_dict() for d in last.detections]
                    rec["light"], rec["sign"] = last.light, last.sign
                trace.append(rec)
            if progress and n % 50 == 0:
                progress(f"{spec.name}/{agent}: t={world.t:.1f}s s={s2:.0f}/{length:.0f}m v={world.speed * 3.6:.0f}km/h")
            if sig.arrive_dest or s2 >= length - ARRIVE_M:
                completed = True
                break
            if monitor.ended:
                break
        loop_s = time.perf_counter() - t_loop
        wall = time.perf_counter() - t_start
        score = scoring.score_route(spec.name, monitor.events, progress_s / length, completed,
                                    route_length=length, duration_game=world.t, duration_system=wall)
        fps = (frames if frames else n) / loop_s if loop_s > 0 else 0.0
        result = EpisodeResult(spec.name, agent, spec.seed, score, frames, fps, wall, world.t,
                               steps is not None and n >= steps and not completed and not monitor.ended, trace)
        result.timing = {"steps": n, "sim_and_render_s": round(t_render, 2), "notice_s": round(t_notice, 2),
                         "loop_s": round(loop_s, 2), "setup_s": round(wall - loop_s, 2),
                         "perceive_every": every}
        return result
    finally:
        if writer is not None:
            writer.close()
        world.close()
