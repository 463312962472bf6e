"""``tls-assist bench``: the speed benchmark (a benchmark, not a test: figures are measured, never asserted)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any, Sequence

from tls_assist.benchmark import paper_models
from tls_assist.benchmark.frames import METHODS, SOURCE_FOV_DEG
from tls_assist.cli.outputs import check_output_folder
from tls_assist.errors import ConfigError, InputError, TlsAssistError

EXIT_OK, EXIT_USAGE = 0, 2

EPILOG = """\
examples:
  tls-assist bench                                   # ours + paper (if its models are cached), table on stdout
  tls-assist bench --build-paper-models --json bench.json
  tls-assist bench --paper-models DIR --concurrent   # DIR holds yolo11x_lights.onnx / yolo11l_signs.onnx
  tls-assist bench --no-paper --size-study           # smaller inputs / crops of the panorama's upper part
  tls-assist bench --no-paper --variant detection.imgsz=640 --variant preprocessing.output_height=480
  tls-assist bench --json - > bench.json             # JSON on stdout, the table goes to stderr
"""


#: ``--size-study``: smaller detector inputs, and crops of the panorama's upper part (the default panorama is
#: 720 rows with the horizon at row 450; keeping its top 480 or 544 rows keeps everything above the horizon and
#: 30 / 94 rows, about 3.4 / 10.6 degrees, below it), alone and combined; and the panorama at full resolution
#: instead of the shipped coarse-to-fine (half size, small proposals at full resolution).
SIZE_STUDY = (
    "detection.imgsz=960",
    "detection.imgsz=640",
    "detection.panorama_focus_imgsz=0",
    "preprocessing.output_height=544",
    "preprocessing.output_height=480",
    "preprocessing.output_height=480,detection.imgsz=960",
)


def _threads(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers such as 1,2,0, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected at least one thread count >= 0, such as 1,2,0 (0 = the backend "
                                         f"chooses), got {text!r}")
    if any(v < 0 for v in values):
        raise argparse.ArgumentTypeError("thread counts must be >= 0 (0 = the backend chooses)")
    return values


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``KEY=VALUE[,KEY=VALUE...]`` -> (label, overrides); values are read as YAML."""
    import yaml

    overrides: dict[str, Any] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--variant needs KEY=VALUE[,KEY=VALUE...], got {text!r}")
        try:
            overrides[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--variant {key}: value {value!r} is not valid YAML ({exc})") from None
    return text, overrides


def check_paper_models_dir(folder: Path, build: bool) -> None:
    """``--paper-models DIR`` is a folder (or, with ``--build-paper-models``, one that can be created there)."""
    names = " and ".join(m.filename for m in paper_models.PAPER_MODELS)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--paper-models {folder} is a file, not a folder: give the folder that holds (or, with "
                         f"--build-paper-models, will hold) {names}")
    if not build or folder.is_dir() and paper_models.find_paper_models(folder) is not None:
        return
    check_output_folder("--paper-models", folder)  # --build-paper-models writes the models there


def bench_inputs(options: Any) -> list[tuple[str, Path | str]]:
    """Every file the benchmark reads, (what it is, path), for ``refuse_overwriting``: the config file, the
    frames and their folder, the paper's models and their folder, each run's detector and crop-classifier files."""
    from tls_assist.benchmark.frames import EXAMPLE_DIR, example_frames
    from tls_assist.benchmark.run import plan_configs
    from tls_assist.config import DEFAULT_MODEL, INT8_7BIT_MODEL, INT8_MODEL, SHIPPED, SHIPPED_CLASSIFIERS

    inputs: list[tuple[str, Path | str]] = []
    if options.config_path:
        inputs.append(("the --config file", options.config_path))
    folder = options.frames_dir if options.frames_dir is not None else EXAMPLE_DIR
    inputs.append(("the --frames-dir folder", folder))
    inputs += [("an input frame", f) for f in example_frames(options.frames_dir)]
    inputs.append(("the --paper-models folder", options.paper_models_dir))
    inputs += [("a paper model file", p) for p in paper_models.paper_model_paths(options.paper_models_dir).values()]
    inputs += [("a shipped model file", p) for p in (DEFAULT_MODEL, INT8_MODEL, INT8_7BIT_MODEL,
                                                     *SHIPPED_CLASSIFIERS.values())]
    plan = plan_configs(options)
    for config in (plan.base, *plan.threads.values(), *(c for _, _, c in plan.variants)):
        det = config.detection
        inputs += [("a detector model file", m) for m in (det.light_model, det.sign_model) if m != SHIPPED]
        inputs += [("a crop classifier file", c) for c in (det.classifier_file("signs"),
                                                           det.classifier_file("lights")) if c]
    return inputs


def build_parser() -> argparse.ArgumentParser:
    from tls_assist.cli.main import add_pipeline_options

    parser = argparse.ArgumentParser(
        prog="tls-assist bench", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG,
        description="Speed of the whole pipeline on the LMDrive three-view rig (real CARLA frames made into "
                    "BGRA three-view ticks): per-stage median / p95, end-to-end fps, peak memory, the paper's "
                    "configuration and the ratio paper / ours, backends and thread settings. Markdown on "
                    "stdout, JSON with --json.")
    g = parser.add_argument_group("what to time")
    g.add_argument("--frames", type=int, default=30, metavar="N", help="timed frames of ours (default 30)")
    g.add_argument("--warmup", type=int, default=5, metavar="N", help="untimed warm-up frames first (default 5)")
    g.add_argument("--paper-runs", type=int, default=5, metavar="N",
                   help="timed frames of the paper configuration (seconds each on a CPU; default 5)")
    g.add_argument("--paper-warmup", type=int, default=1, metavar="N", help="its warm-up frames (default 1)")
    g.add_argument("--no-paper", action="store_true", help="time ours only")
    g.add_argument("--paper-models", type=Path, default=paper_models.DEFAULT_DIR, metavar="DIR",
                   help="folder with yolo11x_lights.onnx / yolo11l_signs.onnx (default runs/paper_models)")
    g.add_argument("--build-paper-models", action="store_true",
                   help="build the missing paper models into --paper-models (needs the [train] extra)")
    g.add_argument("--concurrent", action="store_true",
                   help="also time the paper's light and sign detectors run concurrently")
    g.add_argument("--threads", type=_threads, default=(1, 2, 0), metavar="T,T,...",
                   help="detection.threads settings to sweep for ours (default 1,2,0; 0 = auto)")
    g.add_argument("--provider", default="CPUExecutionProvider", metavar="NAME",
                   help="onnxruntime provider of the main runs, e.g. CUDAExecutionProvider on a GPU machine "
                        "(default CPUExecutionProvider; every other local provider found is timed for ours too)")
    g.add_argument("--imgsz", type=int, metavar="PX", help="detection.imgsz for every configuration")
    g.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE...]",
                   help="an extra run of ours with these overrides (repeatable), e.g. detection.imgsz=960")
    g.add_argument("--size-study", action="store_true",
                   help="add the input-size variants: " + "; ".join(SIZE_STUDY))
    g.add_argument("--variant-frames", type=int, metavar="N", help="timed frames per thread/variant run")
    g.add_argument("--stitch-runs", type=int, default=200, metavar="N", help="runs of the stitching micro-bench")
    g.add_argument("--frames-dir", type=Path, metavar="DIR", help="CARLA frames (*.jpg; default examples/carla)")
    g.add_argument("--three-view", choices=METHODS, default="reproject",
                   help="how the three views are made from the single-camera frames: reproject (each from "
                        "the one frame), surround (the side views from the next two frames, so that they hold "
                        "real content), crop (default reproject; see tls_assist/benchmark/frames.py)")
    g.add_argument("--source-fov", type=float, default=SOURCE_FOV_DEG, metavar="DEG",
                   help=f"horizontal FOV assumed for the source frames (default {SOURCE_FOV_DEG:g})")
    o = parser.add_argument_group("output")
    o.add_argument("--json", nargs="?", const="-", metavar="FILE",
                   help="write the result as JSON to FILE (no FILE or '-': stdout, the table then goes to stderr)")
    o.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    add_pipeline_options(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from tls_assist.benchmark.run import BenchOptions, check_options, run_benchmark
    from tls_assist.benchmark.table import markdown
    from tls_assist.cli.main import pipeline_overrides
    from tls_assist.cli.outputs import check_output_file, refuse_overwriting

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    log = (lambda msg: None) if args.quiet else (lambda msg: print(f"[bench] {msg}", file=sys.stderr, flush=True))
    try:
        overrides = pipeline_overrides(args)
        if args.imgsz is not None:
            overrides["detection.imgsz"] = args.imgsz
        options = BenchOptions(
            frames=args.frames, warmup=args.warmup, paper=not args.no_paper, paper_runs=args.paper_runs,
            paper_warmup=args.paper_warmup, paper_models_dir=args.paper_models,
            build_paper_models=args.build_paper_models, concurrent=args.concurrent, threads=args.threads,
            variants=[parse_variant(v) for v in [*(SIZE_STUDY if args.size_study else ()), *args.variant]], variant_frames=args.variant_frames,
            stitch_runs=args.stitch_runs, config_path=args.config, overrides=overrides, frames_dir=args.frames_dir,
            method=args.three_view, source_fov_deg=args.source_fov, provider=args.provider,
            command="tls-assist bench " + " ".join(shlex.quote(a) for a in argv))
        # everything a typo can break, before the minutes of timing: ranges, outputs, inputs, every config
        check_options(options)
        if args.json not in (None, "-"):
            check_output_file("--json", args.json, "bench.json")
        refuse_overwriting({"--json": args.json}, bench_inputs(options))
        if not args.no_paper:
            check_paper_models_dir(args.paper_models, args.build_paper_models)
        if args.build_paper_models and not args.no_paper and not paper_models.training_extra_available() \
                and paper_models.find_paper_models(args.paper_models) is None:
            raise ConfigError("--build-paper-models needs the [train] extra (ultralytics, torch, onnx): "
                              "`pip install -e '.[train]'`, or build them elsewhere with "
                              "`python -m tls_assist.benchmark.paper_models --out DIR` and pass --paper-models DIR")
        result = run_benchmark(options, log)
    except TlsAssistError as exc:
        print(f"tls-assist bench: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    table = markdown(result)
    text = json.dumps(result, indent=2)
    if args.json in (None,):
        print(table)
    elif args.json == "-":
        print(table, file=sys.stderr)
        print(text)
    else:
        try:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(text + "\n", encoding="utf-8")
        except OSError as exc:
            print(table, flush=True)  # the finished run's figures are not lost with the file
            print(f"tls-assist bench: error: cannot write --json file {args.json}: {exc.strerror or exc}; the table "
                  "above holds the figures (rerun with --json - to get the JSON on stdout)", file=sys.stderr)
            return EXIT_USAGE
        print(table)
        log(f"JSON written to {args.json}")
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
