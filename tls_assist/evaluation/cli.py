"""``tls-assist eval``: detector metrics (per class, per size bucket, light-state confusion), latency, size and
the issue's targets, as Markdown tables on stdout and as JSON.

Exit status: 0 = done, 1 = ``--check-targets`` and a target of the first model failed, 2 = usage error.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from tls_assist.cli.outputs import check_output_file, check_output_folder, refuse_overwriting
from tls_assist.errors import InputError, TlsAssistError

EXIT_OK, EXIT_TARGETS, EXIT_USAGE = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tls-assist eval",
        description="Evaluate detector models on a YOLO dataset: P/R/F1 at the operating thresholds, mAP50 and "
                    "mAP50-95 per class, by object height (<10, 10-15, 15-25, >=25 px), class-agnostic light "
                    "detection and the light-state confusion matrix, latency and model size, and the targets. "
                    "Several --model give one row each (the paper's Table I).")
    p.add_argument("--data", required=True, metavar="DATA",
                   help="Ultralytics data.yaml, or a folder of images + labels (images/, labels/)")
    p.add_argument("--split", default="val",
                   help="data.yaml key (train/val/test) or a folder under images/ (default: val)")
    p.add_argument("--model", action="append", metavar="M.onnx",
                   help="ONNX model (repeatable; default: detection.light_model of the config = the shipped model)")
    p.add_argument("--config", metavar="FILE", help="tls-assist YAML config: thresholds, imgsz, nms_iou, threads")
    _add_config_flags(p)
    p.add_argument("--conf", type=float, help="one operating confidence for every class (default: the config's "
                                               "light_conf / sign_conf)")
    p.add_argument("--nms-iou", type=float, help="NMS IoU (default: detection.nms_iou of the config)")
    p.add_argument("--min-conf", type=float, default=0.001,
                   help="confidence floor of the boxes AP is computed from (default 0.001, as Ultralytics)")
    p.add_argument("--max-det", type=int, default=300, help="boxes kept per image for AP (default 300)")
    p.add_argument("--ap-method", choices=["coco", "ultralytics"], default="coco",
                   help="coco: pycocotools' 101-point AP (default); ultralytics: Ultralytics' trapezoid variant "
                        "(max 0.995), to compare with training logs")
    p.add_argument("--names", nargs="+", metavar="NAME", help="class names of the label ids (folder datasets)")
    p.add_argument("--threads", type=int, nargs="+",
                   help="CPU thread settings to time (0 = onnxruntime's choice; default: detection.threads)")
    p.add_argument("--latency-runs", type=int, default=30, help="timed detect() calls per setting (0 = no latency)")
    p.add_argument("--latency-warmup", type=int, default=5, help="untimed calls before timing")
    p.add_argument("--limit", type=int, help="evaluate only the first N images (quick checks)")
    p.add_argument("--json", metavar="FILE", help="write all results as JSON here ('-' = stdout instead of tables)")
    for family in ("sign", "light"):
        p.add_argument(f"--{family}-classifier", metavar="C.onnx|shipped|none",
                       help=f"crop classifier re-labelling detected {family}s (default: detection.{family}_classifier "
                            "of the config; shipped = the shipped one, none = the detector's own classes)")
    p.add_argument("--contact-sheets", metavar="DIR",
                   help="write contact sheets of each model's misses and false alarms (lights, signs) here")
    p.add_argument("--check-targets", action="store_true",
                   help="exit 1 when a target of the first model fails (CI)")
    p.add_argument("--no-graph-optimisation", action="store_true",
                   help="run the model with onnxruntime's graph optimisations off: an int8 (QDQ) model then computes "
                        "as a CPU with int8 dot products (VNNI, AMX) does, up to rounding, whatever this CPU has; "
                        "slower, so no latency is measured")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


#: The flags that set the ``detection`` config entry of their name for this evaluation (checked as the config
#: checks it; their help is the config's meaning).
CONFIG_FLAGS = ("imgsz", "focus_imgsz", "panorama_focus_imgsz", "coarse_factor", "min_imgsz",
                "small_light_windows", "rows", "lamp_look_windows")


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per :data:`CONFIG_FLAGS` entry, typed and explained as ``config.DetectionConfig`` declares it."""
    from dataclasses import fields

    from tls_assist.config import DetectionConfig

    declared = {f.name: f for f in fields(DetectionConfig)}
    for key in CONFIG_FLAGS:
        kind = type(declared[key].default)
        p.add_argument(f"--{key.replace('_', '-')}", type=kind, metavar="N" if kind is int else "F",
                       help=declared[key].metadata["meaning"].replace("%", "%%")  # argparse formats help with %
                       + f" (default: detection.{key} of the config)")


def _with_flags(args: argparse.Namespace, config: Any) -> Any:
    """``config`` with the detection entries the flags set, each checked as the config checks it."""
    from dataclasses import replace

    from tls_assist.errors import ConfigError

    det = config.detection
    for key in CONFIG_FLAGS:
        value = getattr(args, key)
        if value is None:
            continue
        changes = {key: value}
        if key == "rows":  # the second look searches no lower than the detector sees
            changes["lamp_look_rows"] = min(det.lamp_look_rows, value)
        try:
            det = replace(config, detection=replace(det, **changes)).validate().detection
        except ConfigError as exc:
            raise InputError(f"--{key.replace('_', '-')}: {exc}") from None
    return replace(config, detection=det)


def _check_values(args: argparse.Namespace) -> None:
    """The numeric options outside their range are usage errors, before any work (NaN is outside every range)."""
    if args.conf is not None and not 0.0 <= args.conf <= 1.0:
        raise InputError(f"--conf must lie in [0, 1], got {args.conf}")
    if args.nms_iou is not None and not 0.0 < args.nms_iou <= 1.0:
        raise InputError(f"--nms-iou must lie in (0, 1] (as detection.nms_iou), got {args.nms_iou}")
    if not 0.0 <= args.min_conf <= 1.0:
        raise InputError(f"--min-conf must lie in [0, 1], got {args.min_conf}")
    if args.max_det < 1:
        raise InputError(f"--max-det must be >= 1 (boxes kept per image), got {args.max_det}")
    if args.latency_runs < 0 or args.limit is not None and args.limit < 1:
        raise InputError("--latency-runs must be >= 0 and --limit >= 1")
    if args.latency_warmup < 0:
        raise InputError(f"--latency-warmup must be >= 0, got {args.latency_warmup}")
    if args.threads and min(args.threads) < 0:
        raise InputError(f"--threads must be >= 0 (0 = onnxruntime's choice), got {min(args.threads)}")


def _outputs(args: argparse.Namespace) -> list[tuple[str, Path]]:
    """(option, path) of the files and folders this run writes."""
    out = [("--json", Path(args.json))] if args.json and args.json != "-" else []
    return out + ([("--contact-sheets", Path(args.contact_sheets))] if args.contact_sheets else [])


def _classifier(arg: str | None, det: Any, family: str) -> str | None:
    path = det.classifier_file(family, arg)
    if path is not None and not Path(path).is_file():
        option = family[:-1]
        hint = f" (the configured detection.{option}_classifier; pass --{option}-classifier none)" if arg is None else ""
        raise InputError(f"crop classifier {path} not found{hint}")
    return path


def _panorama_model(args: argparse.Namespace, config: Any, model: str) -> str | None:
    """The build the default row's panorama runs in place of ``model``, as the pipeline's stitched panorama does
    (``detection.int8``); None where it runs ``model`` itself or the rows name their models (``--model``)."""
    if args.model:
        return None
    panorama = config.panorama_model_file(config.detection.light_model)
    return None if Path(panorama).resolve() == Path(model).resolve() else panorama


def _clean(obj: Any) -> Any:
    """JSON without NaN/inf (null instead) and with plain Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float):
        return None if math.isnan(obj) or math.isinf(obj) else round(obj, 6)
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalar
        return _clean(obj.item())
    return obj


def run(args: argparse.Namespace) -> int:
    from tls_assist.config import load_config
    from tls_assist.detection.stage import StageOptions
    from tls_assist.evaluation.dataset import load_dataset
    from tls_assist.evaluation.runner import EvalSettings, operating_thresholds, run_eval
    from tls_assist.evaluation.tables import render

    config = _with_flags(args, load_config(args.config))
    det = config.detection
    _check_values(args)
    models = args.model or [det.model_file(det.light_model)]
    classifiers = [c for c in (det.classifier_file("signs", args.sign_classifier),
                               det.classifier_file("lights", args.light_classifier)) if c]
    outputs = {option: str(path) for option, path in _outputs(args)}
    refuse_overwriting(outputs, [("the --data input", args.data), *(("the model file", m) for m in models),
                                 *([("the --config file", args.config)] if args.config else []),
                                 *(("the crop classifier", c) for c in classifiers)])
    for option, out in _outputs(args):  # writable, created (as before) only when written
        if option == "--json":
            check_output_file(option, str(out), "eval.json")
        else:
            check_output_folder(option, out)
    dataset = load_dataset(args.data, args.split, args.names)
    # only files named like an output can be it (a large dataset is not compared file by file)
    names = {out.name for _, out in _outputs(args)} | {Path(os.path.realpath(out)).name for _, out in _outputs(args)}
    refuse_overwriting(outputs, [("the dataset's file", f) for f in dataset.input_files() if f.name in names])
    for m in models:
        if not Path(m).is_file():
            hint = "" if args.model else " (the configured detection.light_model; pass --model M.onnx)"
            raise InputError(f"model file {m} not found{hint}")
    settings = EvalSettings(
        thresholds=operating_thresholds(det.light_conf, det.sign_conf, args.conf),
        imgsz=det.imgsz,
        stage=StageOptions.from_config(det),
        nms_iou=args.nms_iou if args.nms_iou is not None else det.nms_iou,
        threads=args.threads or [det.threads],
        min_conf=args.min_conf,
        max_det=args.max_det,
        ap_method=args.ap_method,
        latency_runs=0 if args.no_graph_optimisation else args.latency_runs,
        latency_warmup=args.latency_warmup,
        limit=args.limit,
        progress=not args.no_progress,
        contact_sheets=args.contact_sheets,
        rows=det.rows,
        dark_below=config.preprocessing.dark_below,
        optimise_graph=not args.no_graph_optimisation,
        classifiers=[c for c in (_classifier(args.sign_classifier, det, "signs"),
                                 _classifier(args.light_classifier, det, "lights")) if c],
        panorama_model=_panorama_model(args, config, models[0]),
    )
    results = _clean(run_eval(models, dataset, settings))
    if args.json == "-":
        json.dump(results, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(render(results))
        if args.json:
            try:
                Path(args.json).parent.mkdir(parents=True, exist_ok=True)
                Path(args.json).write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
            except OSError as exc:
                raise InputError(f"cannot write --json file {args.json}: {exc.strerror}") from None
    sys.stdout.flush()
    if args.check_targets and any(t["pass"] is False for t in results["models"][0]["targets"]):
        return EXIT_TARGETS
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:  # --help (0) or a usage error argparse already printed (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return run(args)
    except TlsAssistError as exc:
        print(f"tls-assist eval: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
