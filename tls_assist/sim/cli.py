"""``tls-assist sim COMMAND``: setup | routes | run | bench | probe. ``main(argv) -> int`` (0 fine, 1 failed,
2 usage error)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    from tls_assist.sim.agents import AGENTS

    p = argparse.ArgumentParser(prog="tls-assist sim", description="closed-loop test bed on MetaDrive")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("setup", help="install MetaDrive 0.4.3 with offline assets and headless rendering")
    s.add_argument("--check", action="store_true", help="also render one frame headless to prove it works")

    r = sub.add_parser("routes", help="list the named routes")
    r.add_argument("--json", action="store_true")

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--rig", choices=["front", "lmdrive"], default="front",
                       help="front: one 960x540 60-degree camera (default); lmdrive: LMDrive's three cameras "
                            "(1200x900 + 2 x 400x300, FOV 100), stitched by the pipeline (about 1.4x slower on 2 cores)")
        q.add_argument("--model", metavar="FILE", help="ONNX detector (default: the shipped model)")
        q.add_argument("--config", metavar="FILE", help="pipeline YAML config for the tls-assist agents")
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="pipeline config key for the tls-assist agents (repeatable), e.g. detection.imgsz=960")

    run = sub.add_parser("run", help="one route, one agent; prints the scores")
    run.add_argument("--route", required=True)
    run.add_argument("--agent", required=True, choices=AGENTS)
    run.add_argument("--steps", type=int, help="stop after N steps of 0.1 s (RC is then partial)")
    run.add_argument("--save-video", metavar="FILE", help=".mp4/.avi video, or .png/.jpg strip, with the notice drawn")
    run.add_argument("--render", action="store_true", help="render the camera even for agents that need no frames")
    run.add_argument("--trace", metavar="FILE", help="write one JSON line per step (notice, speed, detections)")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    run.add_argument("--perceive-every", type=int, default=2,
                     help="render + run the pipeline every N-th 0.1 s tick (default 2: 5 Hz perception)")
    common(run)

    b = sub.add_parser("bench", help="every agent on a set of routes; Markdown + JSON comparison")
    b.add_argument("--routes", default="tiny", help="comma-separated route names or tracks (tiny,short,long,all)")
    b.add_argument("--agents", default=",".join(AGENTS), help="comma-separated agents")
    b.add_argument("--out", default="sim_bench", help="output folder (bench.md, bench.json, <agent>/<track>.json)")
    b.add_argument("--steps", type=int)
    b.add_argument("--jobs", type=int, default=1, help="episodes run at once, each in its own process")
    b.add_argument("--perceive-every", type=int, default=2)
    common(b)

    pr = sub.add_parser("probe", help="detection rate of the placed lights and signs by distance")
    pr.add_argument("--distances", default="10,15,20,25,30,35,40,45,50,60")
    pr.add_argument("--json", action="store_true")
    pr.add_argument("--out", metavar="FILE", help="also write the JSON here")
    pr.add_argument("--save-frames", metavar="DIR")
    pr.add_argument("--model", metavar="FILE")
    pr.add_argument("--rig", choices=["front", "lmdrive"], default="front")
    return p


def _overrides(items: Sequence[str]) -> dict:
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set needs KEY=VALUE, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def _route_list(spec: str) -> list[str]:
    from tls_assist.sim.routes import ROUTES

    names: list[str] = []
    for part in (x.strip() for x in spec.split(",") if x.strip()):
        if part == "all":
            names += list(ROUTES)
        elif part in ("tiny", "short", "long"):
            names += [n for n in ROUTES if n.startswith(part + "-")]
        elif part in ROUTES:
            names.append(part)
        else:
            raise KeyError(f"unknown route or track {part!r}; known: {', '.join(ROUTES)}, tiny, short, long, all")
    return names


def _camera(rig: str):
    from tls_assist.sim.world import CameraSpec

    return CameraSpec.lmdrive() if rig == "lmdrive" else CameraSpec()


def _require_sim() -> str | None:
    from tls_assist.sim.install import is_ready

    ok, why = is_ready()
    return None if ok else why


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return EXIT_OK if exc.code == 0 else EXIT_USAGE
    if args.command == "setup":
        from tls_assist.sim.install import run_setup

        return run_setup(check=args.check)
    if args.command == "routes":
        from tls_assist.sim.routes import ROUTES

        if args.json:
            print(json.dumps([{"name": r.name, "track": r.track, "blocks": r.blocks, "seed": r.seed,
                               "lights": len(r.lights), "signs": [s.kind for s in r.signs],
                               "traffic_density": r.traffic_density, "note": r.note} for r in ROUTES.values()]))
        else:
            for r in ROUTES.values():
                print(f"{r.name:8} seed {r.seed:3}  blocks {r.blocks:10} lights {len(r.lights)}  "
                      f"signs {','.join(s.kind for s in r.signs) or '-':22} traffic {r.traffic_density:.2f}  {r.note}")
        return EXIT_OK
    why = _require_sim()
    if why:
        print(f"error: simulator not ready: {why}", file=sys.stderr)
        return EXIT_FAIL
    try:
        extra = _overrides(getattr(args, "set", []))
        if args.command == "run":
            from tls_assist.sim.runner import run_episode

            result = run_episode(args.route, args.agent, steps=args.steps, model=args.model, config=args.config,
                                 camera=_camera(args.rig),
                                 render=args.render, video=args.save_video, pipeline_overrides=extra or None,
                                 keep_trace=bool(args.trace),
                                 perceive_every=args.perceive_every,
                                 progress=lambda m: print(m, file=sys.stderr, flush=True))
            if args.trace:
                with open(args.trace, "w") as fh:
                    for rec in result.trace:
                        fh.write(json.dumps(rec) + "\n")
            summary = result.summary()
            if args.json:
                print(json.dumps(summary))
            else:
                print(f"{summary['route']} / {summary['agent']}: DS {summary['DS']:.2f}  RC {summary['RC']:.2f}  "
                      f"IS {summary['IS']:.3f}  {summary['status']}  infractions {summary['infractions']}  "
                      f"{summary['frames']} frames, {summary['fps']:.1f} fps")
            return EXIT_OK
        if args.command == "bench":
            from tls_assist.sim.bench import render_markdown, run_bench

            routes = _route_list(args.routes)
            agents = [a.strip() for a in args.agents.split(",") if a.strip()]
            doc = run_bench(routes, agents, args.out, say=lambda m: print(m, file=sys.stderr), jobs=args.jobs,
                            steps=args.steps, camera=_camera(args.rig), perceive_every=args.perceive_every,
                            model=args.model, config=args.config, pipeline_overrides=extra or None)
            print(render_markdown(doc))
            return EXIT_OK
        if args.command == "probe":
            from tls_assist.config import SHIPPED
            from tls_assist.sim.probe import probe, render_markdown

            dists = [float(x) for x in args.distances.split(",")]
            result = probe(args.model or SHIPPED, dists, save_dir=args.save_frames, camera=_camera(args.rig),
                           say=lambda m: print(m, file=sys.stderr))
            if args.out:
                with open(args.out, "w") as fh:
                    json.dump(result, fh, indent=2)
            print(json.dumps(result) if args.json else render_markdown(result))
            return EXIT_OK
    except (KeyError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
