"""``tls-assist sim COMMAND``: setup | routes | run | bench | probe. ``main(argv) -> int`` (0 fine, 1 failed,
2 usage error)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Sequence

from tls_assist.errors import InputError, TlsAssistError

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
    """``--set KEY=VALUE`` items -> dotted overrides, read as the main CLI reads them (ConfigError on a malformed
    item or a value that is not YAML)."""
    from tls_assist.cli.main import pipeline_overrides

    return pipeline_overrides(argparse.Namespace(set=list(items), no_relevance=False, no_validation=False,
                                                 tlr_only=False, tsr_only=False, phrases=None))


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


def _at_least(option: str, value: int | None, low: int, meaning: str) -> None:
    if value is not None and value < low:
        raise InputError(f"{option} must be a whole number >= {low} ({meaning}), got {value}")


def _names(option: str, spec: str, known: str) -> list[str]:
    names = list(dict.fromkeys(x.strip() for x in spec.split(",") if x.strip()))
    if not names:
        raise InputError(f"{option} {spec!r} names nothing; give comma-separated names ({known})")
    return names


def _bench_routes(spec: str) -> list[str]:
    _names("--routes", spec, "routes or tracks: tiny, short, long, all; `tls-assist sim routes` lists the routes")
    try:
        return list(dict.fromkeys(_route_list(spec)))
    except KeyError as exc:
        raise InputError(f"--routes: {exc.args[0]}") from None


def _distances(spec: str) -> list[float]:
    hint = "comma-separated distances in metres, each > 0, e.g. 10,20,30"
    out = []
    for part in spec.split(","):
        try:
            d = float(part)
        except ValueError:
            raise InputError(f"--distances takes {hint}; got {part.strip()!r} in {spec!r}") from None
        if not math.isfinite(d) or d <= 0:
            raise InputError(f"--distances takes {hint}; got {part.strip()!r} in {spec!r}")
        out.append(d)
    return out


def _shipped_models() -> list[Path]:
    from tls_assist.config import DEFAULT_MODEL, INT8_7BIT_MODEL, INT8_MODEL

    return [DEFAULT_MODEL, INT8_MODEL, INT8_7BIT_MODEL]


def _config_inputs(config: Any) -> list[tuple[str, Path]]:
    """The model and classifier files a pipeline config reads."""
    from tls_assist.config import SHIPPED

    det = config.detection
    files: list[tuple[str, Path]] = []
    for value in (det.light_model, det.sign_model):
        files += [("the model file", m) for m in (_shipped_models() if value == SHIPPED else [Path(value)])]
    for family in ("signs", "lights"):
        c = det.classifier_file(family)
        if c is not None:
            files.append(("the crop classifier", Path(c)))
    return files


def _check_model(model: str | None) -> None:
    if model is not None and not Path(model).is_file():
        what = "a folder" if Path(model).is_dir() else "no such file"
        raise InputError(f"--model {model}: {what}; give an ONNX detector file, or leave --model out for the "
                         "shipped one")


def _check(args: argparse.Namespace) -> dict:
    """Every argument, before anything runs (a typo must not cost a finished episode): ranges, names, the
    config and ``--set`` keys, the model, and every output target (writable, and none of them an input).
    Returns the ``--set`` overrides. Raises InputError / ConfigError."""
    from tls_assist.cli.outputs import check_output_file, check_output_folder, refuse_overwriting
    from tls_assist.config import load_config
    from tls_assist.sim.agents import AGENTS

    if args.command in ("run", "bench"):
        _at_least("--steps", args.steps, 1, "steps of 0.1 s; leave it out to drive the whole route")
        _at_least("--perceive-every", args.perceive_every, 1, "1 = perceive every 0.1 s tick, 2 = every 2nd")
    if args.command == "bench":
        _at_least("--jobs", args.jobs, 1, "episodes run at once")
    extra = _overrides(getattr(args, "set", []))
    _check_model(args.model)
    inputs: list[tuple[str, Path | str]] = []
    if args.command in ("run", "bench"):
        model = {"detection.light_model": args.model, "detection.sign_model": args.model} if args.model else {}
        config = load_config(args.config, {**model, **extra})  # ConfigError names a bad file, key or value
        if args.config:
            inputs.append(("the --config file", args.config))
        inputs += _config_inputs(config)
    else:
        inputs += [("the model file", m) for m in ([Path(args.model)] if args.model else _shipped_models())]

    if args.command == "run":
        from tls_assist.sim.routes import get_route
        from tls_assist.sim.video import check_target

        try:
            get_route(args.route)
        except KeyError as exc:
            raise InputError(f"--route: {exc.args[0]}") from None
        outputs = {"--trace": args.trace, "--save-video": args.save_video}
        refuse_overwriting(outputs, inputs)
        if args.trace and args.save_video:
            refuse_overwriting({"--trace": args.trace}, [("the --save-video file", args.save_video)])
        if args.trace:
            check_output_file("--trace", args.trace, "trace.jsonl")
        if args.save_video:
            check_target(args.save_video)
            check_output_file("--save-video", args.save_video, "run.mp4")
            if Path(args.save_video).exists():
                raise InputError(f"--save-video {args.save_video} already exists and would be replaced; give a new "
                                 "file name, or delete the file first")
    elif args.command == "bench":
        args.routes = _bench_routes(args.routes)
        args.agents = _names("--agents", args.agents, f"known: {', '.join(AGENTS)}")
        unknown = [a for a in args.agents if a not in AGENTS]
        if unknown:
            raise InputError(f"--agents: unknown agent {unknown[0]!r}; known: {', '.join(AGENTS)}")
        out = Path(args.out)
        check_output_folder("--out", out)
        tracks = sorted({r.split("-")[0] for r in args.routes})
        files = {"bench.json": out / "bench.json", "bench.md": out / "bench.md",
                 **{f"{a}/{t}.json": out / a / f"{t}.json" for a in args.agents for t in tracks}}
        for name, f in files.items():
            if f.is_dir():
                raise InputError(f"--out {out}: {f} is a folder, where the bench writes its {name}; give another "
                                 "--out folder")
            if f.parent != out and f.parent.exists() and not f.parent.is_dir():
                raise InputError(f"--out {out}: {f.parent} is a file, where the bench writes the folder of agent "
                                 f"{f.parent.name}; give another --out folder")
        refuse_overwriting({f"--out (its {name})": str(f) for name, f in files.items()}, inputs)
    elif args.command == "probe":
        args.distances = _distances(args.distances)
        refuse_overwriting({"--out": args.out}, inputs)
        if args.out:
            check_output_file("--out", args.out, "probe.json")
        if args.save_frames:
            check_output_folder("--save-frames", Path(args.save_frames))
    return extra


def _error(message: object) -> int:
    """The one line of a usage error (a multi-line message, e.g. PyYAML's, is folded onto it)."""
    print(f"tls-assist sim: error: {' '.join(str(message).split())}", file=sys.stderr)
    return EXIT_USAGE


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
    try:
        extra = _check(args)
    except TlsAssistError as exc:
        return _error(exc)
    why = _require_sim()
    if why:
        print(f"tls-assist sim: error: simulator not ready: {why}; run `tls-assist sim setup`", file=sys.stderr)
        return EXIT_FAIL
    try:
        if args.command == "run":
            from tls_assist.sim.runner import run_episode

            result = run_episode(args.route, args.agent, steps=args.steps, model=args.model, config=args.config,
                                 camera=_camera(args.rig),
                                 render=args.render, video=args.save_video, pipeline_overrides=extra or None,
                                 keep_trace=bool(args.trace),
                                 perceive_every=args.perceive_every,
                                 progress=lambda m: print(m, file=sys.stderr, flush=True))
            summary = result.summary()
            if args.json:
                print(json.dumps(summary), flush=True)
            else:
                print(f"{summary['route']} / {summary['agent']}: DS {summary['DS']:.2f}  RC {summary['RC']:.2f}  "
                      f"IS {summary['IS']:.3f}  {summary['status']}  infractions {summary['infractions']}  "
                      f"{summary['frames']} frames, {summary['fps']:.1f} fps", flush=True)
            if args.trace:  # after the scores, so a failed write loses nothing that was printed
                Path(args.trace).parent.mkdir(parents=True, exist_ok=True)
                with open(args.trace, "w") as fh:
                    for rec in result.trace:
                        fh.write(json.dumps(rec) + "\n")
            return EXIT_OK
        if args.command == "bench":
            from tls_assist.sim.bench import render_markdown, run_bench

            doc = run_bench(args.routes, args.agents, args.out, say=lambda m: print(m, file=sys.stderr),
                            jobs=args.jobs, steps=args.steps, camera=_camera(args.rig),
                            perceive_every=args.perceive_every, model=args.model, config=args.config,
                            pipeline_overrides=extra or None)
            print(render_markdown(doc))
            return EXIT_OK
        if args.command == "probe":
            from tls_assist.config import SHIPPED
            from tls_assist.sim.probe import probe, render_markdown

            result = probe(args.model or SHIPPED, args.distances, save_dir=args.save_frames,
                           camera=_camera(args.rig), say=lambda m: print(m, file=sys.stderr))
            print(json.dumps(result) if args.json else render_markdown(result), flush=True)
            if args.out:
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                with open(args.out, "w") as fh:
                    json.dump(result, fh, indent=2)
            return EXIT_OK
    except TlsAssistError as exc:
        return _error(exc)
    except KeyError as exc:  # str(KeyError) would quote the message
        return _error(exc.args[0] if exc.args else exc)
    except (ValueError, FileNotFoundError) as exc:
        return _error(exc)
    return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
