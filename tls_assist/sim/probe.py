"""How well the pipeline's detector sees what the test bed places: the ego stands at set distances before a
light (each state) or a sign, one frame is rendered per position, and the detections are counted.

A light counts as seen when a light box of the right state passes the pipeline's thresholds; ``wrong`` counts
frames with only other states. Distances are from the camera to the near-side head (the far-side head is
``FAR_HEAD_ACROSS`` m further); for signs from the camera to the sign.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

from tls_assist.sim.routes import get_route

DISTANCES = (10, 15, 20, 25, 30, 35, 40, 45, 50, 60)
JITTER = (-1.0, 0.0, 1.0)


def _frame_at(world: Any, s: float) -> Any:
    from tls_assist.sim.world import place_ego

    place_ego(world, s)
    for _ in range(2):
        world.env.step([0.0, -1.0])
    return world.frame()


def _force_light(world: Any, state: str) -> None:
    for placed in world.lights:
        placed.state = state
        getattr(placed.sim_light, f"set_{state}")()
        for node in placed.cards[1::2]:
            node.setTexture(world._light_tex[state], 1)


def probe(model: str, distances: Sequence[float] = DISTANCES, light_route: str = "tiny-1",
          sign_routes: Sequence[str] = ("tiny-2", "tiny-4", "short-3"), camera: Any = None,
          say: Callable[[str], None] = lambda m: None, save_dir: str | None = None) -> dict[str, Any]:
    from tls_assist.pipeline import Pipeline
    from tls_assist.sim.world import World

    pipeline = Pipeline.from_config(None, **{"detection.light_model": model, "detection.sign_model": model})
    if save_dir:
        from pathlib import Path

        Path(save_dir).mkdir(parents=True, exist_ok=True)  # cv2.imwrite writes nothing into a missing folder
    out: dict[str, Any] = {"model": model, "distances_m": list(distances), "frames_per_cell": len(JITTER),
                           "lights": {}, "signs": {}}
    t0 = time.perf_counter()
    n_frames = 0

    def detect(img: Any) -> list:
        pipeline.reset()
        left, right = world.side_frames()
        return pipeline.step(img, left, right).detections

    world = World(get_route(light_route), render=True, camera=camera)
    try:
        world.reset()
        stop = world.stop_lines[world.lights[0].spec.intersection] if world.lights else None
        if stop is None:
            raise ValueError(f"route {light_route} has no light")
        fwd = world.camera.forward
        for state in ("red", "yellow", "green"):
            _force_light(world, state)
            rows = []
            for d in distances:
                hit = wrong = 0
                confs, heights = [], []
                for j in JITTER:
                    img = _frame_at(world, stop.s - (d + j) - fwd)
                    n_frames += 1
                    dets = [x for x in detect(img) if x.is_light]
                    right = [x for x in dets if x.cls == state]
                    hit += bool(right)
                    wrong += bool(dets) and not right
                    if right:
                        best = max(right, key=lambda x: x.conf)
                        confs.append(best.conf)
                        heights.append(best.height)
                    if save_dir and j == 0:
                        import cv2

                        cv2.imwrite(f"{save_dir}/probe_{state}_{d}m.jpg", img[..., ::-1])
                rows.append({"distance_m": d, "detected": hit / len(JITTER), "wrong_state": wrong / len(JITTER),
                             "conf": round(sum(confs) / len(confs), 3) if confs else None,
                             "box_h_px": round(sum(heights) / len(heights), 1) if heights else None})
                say(f"light {state} at {d} m: {hit}/{len(JITTER)} seen, {wrong} wrong")
            out["lights"][state] = rows
    finally:
        world.close()

    for name in sign_routes:
        world = World(get_route(name), render=True, camera=camera)
        try:
            world.reset()
            for sign in world.signs:
                rows = []
                for d in distances:
                    hit = wrong = 0
                    for j in JITTER:
                        img = _frame_at(world, sign.s - (d + j) - world.camera.forward)
                        n_frames += 1
                        dets = [x for x in detect(img) if x.is_sign]
                        right = any(x.cls == sign.spec.kind for x in dets)
                        hit += right
                        wrong += bool(dets) and not right
                    rows.append({"distance_m": d, "detected": hit / len(JITTER), "wrong_class": wrong / len(JITTER)})
                    say(f"sign {sign.spec.kind} at {d} m: {hit}/{len(JITTER)} seen")
                out["signs"][sign.spec.kind] = rows
        finally:
            world.close()
    out["frames"] = n_frames
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def render_markdown(result: dict[str, Any]) -> str:
    ds = result["distances_m"]
    lines = [f"Detection rate of placed objects by distance (model `{result['model']}`, "
             f"{result['frames_per_cell']} frames per cell, distance ±1 m)", "",
             "| object | " + " | ".join(f"{d} m" for d in ds) + " |", "|---|" + "---:|" * len(ds)]
    for group in ("lights", "signs"):
        for name, rows in result[group].items():
            cells = []
            for r in rows:
                wrong = r.get("wrong_state", r.get("wrong_class", 0))
                cells.append(f"{r['detected']:.0%}" + (f" ({wrong:.0%} wrong)" if wrong else ""))
            label = f"light {name}" if group == "lights" else f"sign {name}"
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
