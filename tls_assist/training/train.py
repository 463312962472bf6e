"""Train, export and evaluate the fused 9-class traffic-light / traffic-sign detector (YOLO11, Ultralytics).

Usage (the training venv needs torch, ultralytics, onnx, onnxslim, onnxruntime)::

    tls-assist train --preset cpu --run-dir runs/tls_cpu

Re-running the same command resumes from ``<run-dir>/train/weights/last.pt`` if that run is unfinished; a
finished run goes straight to export / evaluation.

Fine-tuning (a second stage from existing weights, as a *new* run in a new run dir)::

    tls-assist train --preset cpu --seed 0 --init runs/tls_cpu/train/weights/last.pt \
        --reuse-dataset runs/tls_cpu/dataset --run-dir runs/tls_cpu_ft --time 0.8

starts from those weights with the preset's data and augmentation but :data:`FINETUNE` (lower lr0, short
warm-up); the init weights, their sha256, their own run's recipe reference, the seed and the time budget are
written to ``<run-dir>/init.json`` at the start and copied into ``recipe.json`` (``stages``). Re-running the
same command resumes the fine-tune run like any other. Everything runs offline: the environment variables below are
set before Ultralytics is imported, fonts are copied into a config dir inside the run folder, settings sync is
off. Ultralytics (AGPL-3.0) is imported only inside functions, so the rest of ``tls_assist.training`` needs only
numpy / OpenCV / yaml.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import time
from pathlib import Path
from typing import Any, Sequence

from tls_assist.errors import ConfigError, InputError
from tls_assist.training.dataset import build_dataset, dataset_config
from tls_assist.training.val_sets import VAL_ORIGINS, build_val_variants
from tls_assist.types import ALL_CLASSES

#: Named recipes. ``train`` is passed to ``YOLO.train``; ``dataset`` overrides :class:`DatasetConfig`.
PRESETS: dict[str, dict[str, Any]] = {
    "cpu": {
        "model": "yolo11n.yaml",
        "threads": 2,
        "dataset": {"tile": 320},
        "train": dict(imgsz=320, epochs=40, time=0.95, batch=16, workers=1, cache="ram", device="cpu",
                      optimizer="AdamW", lr0=0.002, cos_lr=False, warmup_epochs=1, patience=100,
                      mosaic=0.5, close_mosaic=3, scale=0.3, translate=0.1, degrees=0.0, fliplr=0.0,
                      hsv_h=0.0, hsv_s=0.5, hsv_v=0.3, mixup=0.0, erasing=0.0, plots=True, amp=False),
        "eval_imgsz": 640,  # full 640x380 frames at native scale (the tiles were native or upscaled)
    },
    "gpu": {
        "model": "yolo11s.yaml",
        "threads": 8,
        "dataset": {"tile": 640, "variants_per_frame": 6, "tiles_per_variant": 2, "negative_tiles": 800},
        "train": dict(imgsz=640, epochs=200, batch=32, workers=8, cache="ram", device=0,
                      optimizer="AdamW", lr0=0.002, cos_lr=True, warmup_epochs=3, patience=50,
                      mosaic=0.7, close_mosaic=15, scale=0.3, translate=0.1, degrees=0.0, fliplr=0.0,
                      hsv_h=0.0, hsv_s=0.5, hsv_v=0.3, mixup=0.0, erasing=0.0, plots=True, amp=False),
        "eval_imgsz": 640,
    },
}


#: Overrides of the preset's ``train`` args for a fine-tune stage (``--init``): the weights are already trained,
#: so a lower peak learning rate and a short warm-up (no large warm-up bias lr).
FINETUNE: dict[str, Any] = dict(lr0=0.0005, warmup_epochs=0.5, warmup_bias_lr=0.0005)


def setup_offline(run_dir: Path) -> Path:
    """Environment for a fully offline Ultralytics run; returns the config dir. Call before importing it."""
    cfg_dir = run_dir / "yolo_config"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ["YOLO_AUTOINSTALL"] = "0"
    os.environ["YOLO_CONFIG_DIR"] = str(cfg_dir)
    os.environ["OPENVINO_TELEMETRY_OPTOUT"] = "1"
    os.environ.setdefault("WANDB_DISABLED", "true")
    os.environ.setdefault("COMET_MODE", "disabled")
    try:
        import matplotlib

        ttf = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        for name in ("Arial.ttf", "Arial.Unicode.ttf"):
            if ttf.exists() and not (cfg_dir / name).exists():
                shutil.copy(ttf, cfg_dir / name)
    except ImportError:
        pass
    return cfg_dir


def _import_ultralytics(threads: int, workdir: Path):
    """Ultralytics' YOLO class, offline; ``workdir`` holds its config unless a run (``setup_offline``) has already
    chosen one, so that the Python API (``export_onnx``, ``evaluate``) works outside ``tls-assist train`` too."""
    if "YOLO_CONFIG_DIR" not in os.environ:
        setup_offline(Path(workdir))
    from ultralytics import YOLO, settings
    import ultralytics.utils.torch_utils as tu
    import torch

    settings.update({"sync": False, "weights_dir": str(Path(os.environ["YOLO_CONFIG_DIR"]) / "weights")})
    tu.NUM_THREADS = threads
    torch.set_num_threads(threads)
    return YOLO


def _trainer():
    """Ultralytics' detection trainer, except that a pruned model (see ``prune.py``) is trained as the module it
    is: the stock trainer rebuilds every model from its yaml, which has the unpruned widths."""
    import torch
    from ultralytics.models.yolo.detect import DetectionTrainer

    from tls_assist.training.prune import is_pruned

    class Trainer(DetectionTrainer):
        def get_model(self, cfg=None, weights=None, verbose=True):
            if isinstance(weights, torch.nn.Module) and is_pruned(weights):
                return weights.float()
            return super().get_model(cfg=cfg, weights=weights, verbose=verbose)

    return Trainer


def _pruned_checkpoint(init: Path, ratio: float, run_dir: Path, preset: dict, rec: dict) -> Path:
    """``--prune``: the init weights pruned (``prune.py``), saved as ``<run-dir>/pruned_init.pt``; what was pruned
    goes into the run's init record."""
    from ultralytics.nn.tasks import load_checkpoint

    from tls_assist.training.onnx_weights import save_checkpoint
    from tls_assist.training.prune import prune

    model, _ = load_checkpoint(str(init))
    rec["pruned"] = prune(model, ratio, preset["train"]["imgsz"])
    out = save_checkpoint(model, run_dir / "pruned_init.pt", preset["train"]["imgsz"], preset["model"],
                          pruned_from=str(init))
    print(f"pruned {init} by {ratio:g}: GMACs {rec['pruned']['gmacs']}, M params {rec['pruned']['params_m']} -> "
          f"{out}", flush=True)
    return out


def _finished(last_pt: Path) -> bool:
    import torch

    ck = torch.load(last_pt, map_location="cpu", weights_only=False)
    return ck.get("optimizer") is None


def _sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def init_record(init: Path, seed: int, time_h: float | None, preset: str, args: dict | None = None) -> dict:
    """What a fine-tune stage started from: the weights (path, sha256) and their own run's recipe reference
    (``<init run dir>/recipe.json`` for ``<run>/train/weights/x.pt``: path, sha256, command, seed, epochs,
    training seconds), plus this stage's seed, time budget and fine-tune args. Needs no torch."""
    init = Path(init).resolve()
    rec: dict[str, Any] = {"init_weights": str(init), "init_sha256": _sha256(init), "seed": seed,
                           "time_budget_h": time_h, "preset": preset,
                           "finetune_overrides": dict(FINETUNE), "train_args": args}
    init_run = init.parents[2] if len(init.parents) > 2 and init.parent.name == "weights" else init.parent
    recipe = init_run / "recipe.json"
    if recipe.exists():
        r = json.loads(recipe.read_text())
        rec["init_recipe"] = {"path": str(recipe), "sha256": _sha256(recipe),
                              **{k: r.get(k) for k in ("preset", "seed", "command", "epochs_completed",
                                                       "train_seconds")},
                              "stages": r.get("stages")}
        if r.get("metrics_onnx", {}).get("val_full_frames"):
            rec["init_recipe"]["val_full_frames_all"] = r["metrics_onnx"]["val_full_frames"]["all"]
    else:
        rec["init_recipe"] = None
    return rec


def _check_yaml_roots(src: Path) -> None:
    """Datasets built before the data.yaml files lost their ``path`` key name the folder they were built in;
    moved, Ultralytics would look for the images there and fail deep inside training."""
    import yaml

    for data_yaml in sorted(src.glob("data*.yaml")):
        try:
            data = yaml.safe_load(data_yaml.read_text(encoding="utf-8"))
        except yaml.YAMLError as exc:
            raise InputError(f"--reuse-dataset {src}: {data_yaml.name} is not valid YAML ({exc}); rebuild the "
                             "dataset") from None
        root = data.get("path") if isinstance(data, dict) else None
        if root and Path(str(root)).resolve() != src:
            raise InputError(f"--reuse-dataset {src}: {data_yaml.name} names another root ({root}), where it was "
                             "built; delete its 'path:' line (its own folder is then the root) or rebuild the dataset")


def check_reuse_source(src: Path) -> Path:
    """``src`` resolved, or ``InputError`` when it is no dataset that ``--reuse-dataset`` can use."""
    src = Path(src).resolve()
    if not (src / "stats.json").exists():
        raise InputError(f"--reuse-dataset {src}: not a built dataset (no stats.json); give the folder that "
                         "`python -m tls_assist.training dataset` or an earlier run wrote, or leave the option out")
    _check_yaml_roots(src)
    return src


def check_before_work(a: argparse.Namespace) -> None:
    """Every mistake of a ``tls-assist train`` command line that can be seen before anything is written: an
    output that is an input or another output, unusable init / teacher weights, a data root without what the
    run reads, a ``<run-dir>/dataset`` that holds something other than a dataset (the build would replace it)."""
    from tls_assist.cli.outputs import refuse_overwriting
    from tls_assist.training.dataset import default_data_root
    from tls_assist.training.dataset_checks import check_data_root, check_output_dir
    from tls_assist.training.onnx_weights import check_detector_weights
    from tls_assist.training.quantize import int8_path

    written = {"--out": a.out, "--out's int8 build": int8_path(a.out),
               "--out's 7-bit int8 build": int8_path(a.out, True)}
    refuse_overwriting({**written, "--recipe-out": a.recipe_out},
                       [(what, path) for what, path in (("the --init weights", a.init),
                                                        ("the --distill teacher", a.distill)) if path is not None])
    refuse_overwriting({"--recipe-out": a.recipe_out}, [(f"the model {option} writes", path)
                                                        for option, path in written.items()])
    for option, weights in (("--init", a.init), ("--distill", a.distill)):
        if weights is not None:
            check_detector_weights(weights, option)
    if a.reuse_dataset is not None:
        check_reuse_source(a.reuse_dataset)
    cfg = dataset_config(a.seed, PRESETS[a.preset]["dataset"], a.dataset_set, a.data_root or default_data_root())
    check_data_root(cfg)  # the run reads it to build the dataset, and always for the int8 build's calibration
    ds_dir = a.run_dir.resolve() / "dataset"
    if not a.skip_train and a.reuse_dataset is None and not (ds_dir / "stats.json").exists():
        check_output_dir(ds_dir, cfg.data_root, "--run-dir: the dataset folder")


def reuse_dataset(src: Path, run_dir: Path) -> Path:
    """Symlink an existing (seeded) dataset into ``run_dir/dataset`` so it is not rebuilt."""
    src = check_reuse_source(src)
    dst = run_dir / "dataset"
    if dst.is_symlink() or dst.exists():
        if dst.resolve() != src:
            raise InputError(f"--reuse-dataset {src}: {dst} already holds another dataset ({dst.resolve()}); "
                             "use a new --run-dir, or remove that folder")
        return dst
    run_dir.mkdir(parents=True, exist_ok=True)
    dst.symlink_to(src, target_is_directory=True)
    return dst


def _checkpoint_from_export(onnx_path: Path, run_dir: Path, preset: dict, rec: dict, role: str = "init") -> Path:
    """``--init`` (or ``--distill``) with an exported ONNX model: rebuild its trainable checkpoint (BatchNorms
    calibrated on every sixth training tile) as ``<run-dir>/<role>_from_onnx.pt`` and note it in the run's init
    record (``converted``, or ``teacher_converted``)."""
    from tls_assist.training.onnx_weights import checkpoint_from_onnx

    out = run_dir / f"{role}_from_onnx.pt"
    tiles = sorted((run_dir / "dataset" / "images" / "train").glob("*.jpg"))[::6]
    key = "converted" if role == "init" else f"{role}_converted"
    rec[key] = checkpoint_from_onnx(onnx_path, out, tiles, preset["model"], preset["train"]["imgsz"])
    print(f"rebuilt a trainable checkpoint from {onnx_path}: {out}", flush=True)
    return out


#: Ultralytics arguments that this command sets itself (from its own options, or fixed) and --train-set cannot.
_TRAIN_ARGS_SET_HERE = frozenset({"mode", "task", "model", "cfg", "data", "project", "name", "exist_ok", "resume",
                                  "seed", "deterministic", "pretrained", "verbose"})


def train_overrides(settings: Sequence[str]) -> dict[str, Any]:
    """``--train-set KEY=VALUE`` items as ``YOLO.train`` args; a key Ultralytics does not know raises
    ``ValueError`` (Ultralytics would stop with its own error only once the dataset is built)."""
    if not settings:
        return {}
    import importlib.util

    import yaml

    from tls_assist.training.settings import parse_settings

    for item in settings:
        key = item.partition("=")[0]
        if key in _TRAIN_ARGS_SET_HERE:
            raise ValueError(f"train setting {item!r}: tls-assist train sets {key} itself (see --seed, --run-dir, "
                             "--init)")
    # Ultralytics' argument list read from its default.yaml: importing the package would write its settings
    # file before setup_offline() points it at the run directory
    spec = importlib.util.find_spec("ultralytics")
    if spec is None or not spec.submodule_search_locations:
        raise ValueError("needs Ultralytics: pip install -e '.[train]'")
    defaults = yaml.safe_load((Path(spec.submodule_search_locations[0]) / "cfg" / "default.yaml").read_text())
    values = parse_settings(settings, set(defaults) - _TRAIN_ARGS_SET_HERE, "train")
    for key, value in values.items():
        wanted = _train_value_problem(key, value, defaults.get(key))
        if wanted:
            raise ValueError(f"train setting {key}={value!r}: expected {wanted}")
    return values


#: Ultralytics arguments that are shares in [0, 1] (its cfg.CFG_FRACTION_KEYS), whole numbers (CFG_INT_KEYS),
#: and numbers that may be negative (-1 = auto / never; an angle).
_TRAIN_SHARES = frozenset({"dropout", "lr0", "lrf", "cls_pw", "momentum", "weight_decay", "warmup_momentum",
                           "warmup_bias_lr", "hsv_h", "hsv_s", "hsv_v", "translate", "perspective", "flipud",
                           "fliplr", "bgr", "mosaic", "mixup", "cutmix", "copy_paste", "erasing", "conf", "iou",
                           "multi_scale", "dlam"})
_TRAIN_WHOLE = frozenset({"epochs", "patience", "workers", "close_mosaic", "mask_ratio", "max_det", "vid_stride",
                          "line_width", "nbs", "save_period", "opset"})
_TRAIN_MAY_BE_NEGATIVE = frozenset({"save_period", "batch", "degrees", "shear"})


def _train_value_problem(key: str, value: Any, default: Any) -> str | None:
    """What a ``--train-set`` value should be, where it is not (checked here: Ultralytics checks only once the
    dataset is built); None when it will do. Only the numeric arguments are checked."""
    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    if value is None and default is None:  # Ultralytics' own "unset" (time=null: no time limit)
        return None
    if key == "time":
        return None if number(value) and value > 0 else "a number of hours > 0, or null for no limit"
    if key == "imgsz" and isinstance(value, tuple):
        return None if value and all(number(v) and v > 0 for v in value) else "a size > 0 or [height, width]"
    if not number(default) and key not in _TRAIN_SHARES | _TRAIN_WHOLE:
        return None
    if not number(value):
        return "a whole number" if key in _TRAIN_WHOLE else "a finite number"
    if key in _TRAIN_WHOLE and not isinstance(value, int):
        return "a whole number"
    if key in _TRAIN_SHARES and not 0.0 <= value <= 1.0:
        return "a share between 0 and 1"
    least = {"epochs": 1, "nbs": 1, "max_det": 1, "vid_stride": 1, "imgsz": 1}.get(key, 0)
    if key not in _TRAIN_MAY_BE_NEGATIVE and value < least:
        return f"a number >= {least}"
    return None


def finetune_args(preset: str, overrides: dict | None = None) -> dict:
    """The ``YOLO.train`` args of a fine-tune stage: preset, then :data:`FINETUNE`, then CLI overrides."""
    args = dict(PRESETS[preset]["train"])
    args.update(FINETUNE)
    args.update(overrides or {})
    return args


def train(preset: str, run_dir: Path, seed: int, overrides: dict | None = None, threads: int | None = None,
          data_root: str | None = None, init: Path | None = None, dataset_settings: Sequence[str] = (),
          prune_ratio: float | None = None, teacher: Path | None = None) -> Path:
    """Build the dataset if missing, train (or resume) and return the path of best.pt. With ``init`` a new run
    fine-tunes from those weights (see :data:`FINETUNE`), pruned first by ``prune_ratio`` if given and distilled
    from ``teacher`` if given (Ultralytics' ``distill_model``); an unfinished run in ``run_dir`` is resumed as
    usual."""
    p = PRESETS[preset]
    run_dir.mkdir(parents=True, exist_ok=True)
    setup_offline(run_dir)
    ds_dir = run_dir / "dataset"
    if not (ds_dir / "stats.json").exists():
        t0 = time.time()
        cfg = dataset_config(seed, p["dataset"], dataset_settings, data_root)
        build_dataset(ds_dir, cfg)
        print(f"dataset built in {time.time() - t0:.0f}s -> {ds_dir}", flush=True)
    YOLO = _import_ultralytics(threads or p["threads"], run_dir)
    wdir = run_dir / "train" / "weights"
    last = wdir / "last.pt"
    if last.exists():
        if _finished(last):
            print(f"training already finished: {wdir / 'best.pt'}", flush=True)
            return wdir / "best.pt"
        # On resume Ultralytics accepts only a few overrides (time, batch, workers, ...). Note that `time` counts
        # again from the resume, so pass the remaining budget with --time.
        allowed = {k: v for k, v in (overrides or {}).items() if k in ("time", "batch", "workers")}
        print(f"resuming from {last} {allowed}", flush=True)
        YOLO(str(last)).train(resume=True, trainer=_trainer(), **allowed)
        return wdir / "best.pt"
    if init is not None:
        args = finetune_args(preset, overrides)
        rec = init_record(Path(init), seed, args.get("time"), preset, args)
        if Path(init).suffix == ".onnx":
            init = _checkpoint_from_export(Path(init), run_dir, p, rec)
        if prune_ratio is not None:
            init = _pruned_checkpoint(Path(init), prune_ratio, run_dir, p, rec)
        if teacher is not None:
            rec["teacher"] = {"weights": str(Path(teacher).resolve()), "sha256": _sha256(Path(teacher))}
            if Path(teacher).suffix == ".onnx":
                teacher = _checkpoint_from_export(Path(teacher), run_dir, p, rec, role="teacher")
            args["distill_model"] = str(Path(teacher).resolve())
        (run_dir / "init.json").write_text(json.dumps(rec, indent=2, default=str))
        print(f"fine-tuning from {init} {FINETUNE}", flush=True)
        model = YOLO(str(Path(init).resolve()))
        model.train(data=str(ds_dir / "data.yaml"), project=str(run_dir), name="train", exist_ok=True, seed=seed,
                    deterministic=True, pretrained=True, verbose=True, trainer=_trainer(), **args)
        return wdir / "best.pt"
    args = dict(p["train"])
    args.update(overrides or {})
    model = YOLO(p["model"])
    model.train(data=str(ds_dir / "data.yaml"), project=str(run_dir), name="train", exist_ok=True, seed=seed,
                deterministic=True, pretrained=False, verbose=True, **args)
    return wdir / "best.pt"


def export_onnx(best_pt: Path, out_onnx: Path, imgsz: int, threads: int = 2) -> Path:
    YOLO = _import_ultralytics(threads, Path(out_onnx).parent)
    f = YOLO(str(best_pt)).export(format="onnx", opset=17, dynamic=True, simplify=True, imgsz=imgsz,
                                  device="cpu", half=False)
    out_onnx.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(f, out_onnx)
    return out_onnx


def _metrics_table(metrics) -> dict:
    names = metrics.names
    box = metrics.box
    per = {}
    for j, ci in enumerate(box.ap_class_index):
        p, r, ap50, ap = box.class_result(j)
        per[names[int(ci)]] = {"precision": round(float(p), 4), "recall": round(float(r), 4),
                               "mAP50": round(float(ap50), 4), "mAP50-95": round(float(ap), 4)}
    return {"all": {"precision": round(float(box.mp), 4), "recall": round(float(box.mr), 4),
                    "mAP50": round(float(box.map50), 4), "mAP50-95": round(float(box.map), 4)},
            "per_class": per}


def _count_instances(label_dir: Path) -> dict:
    c = {k: 0 for k in ALL_CLASSES}
    n_img = 0
    for f in label_dir.glob("*.txt"):
        n_img += 1
        for line in f.read_text().splitlines():
            if line.strip():
                c[ALL_CLASSES[int(line.split()[0])]] += 1
    return {"images": n_img, "instances": c}


def evaluate(weights: Path, run_dir: Path, imgsz: int, tile_imgsz: int, threads: int = 2) -> dict:
    """Held-out metrics (Town02 frames + held-out-track sign composites) with Ultralytics' validator.
    ``weights`` may be the .pt or the .onnx (then onnxruntime runs it through Ultralytics' AutoBackend)."""
    YOLO = _import_ultralytics(threads, run_dir)
    ds = run_dir / "dataset"
    out = {}
    sets = [("val_full_frames", ds / "data_full.yaml", imgsz, "val"),
            ("val_tiles", ds / "data.yaml", tile_imgsz, "val_tiles")]
    for origin in VAL_ORIGINS:  # pasted objects of one origin only (built by val_sets.build_val_variant)
        if (ds / f"data_val_{origin}.yaml").exists():
            what = {"tl_real": "_lights", "carla_signs": ""}.get(origin, "_signs")
            sets.append((f"val_full_frames_{origin}{what}", ds / f"data_val_{origin}.yaml", imgsz, f"val_{origin}"))
    # the same full frames upscaled 1.6x (imgsz 1024): objects about as large as in a 1200x900 LMDrive frame
    sets.append(("val_full_frames_at_1024", ds / "data_full.yaml", int(round(imgsz * 1.6 / 32)) * 32, "val"))
    for key, data, sz, split in sets:
        m = YOLO(str(weights), task="detect").val(data=str(data), imgsz=sz, batch=1, device="cpu", plots=False,
                                                  project=str(run_dir), name=f"eval_{key}_{Path(weights).suffix[1:]}",
                                                  exist_ok=True, verbose=False, conf=0.001, iou=0.7)
        out[key] = {"imgsz": sz, **_count_instances(ds / "labels" / split), **_metrics_table(m)}
    return out


# --------------------------------------------------------------------------------------------------------------
# onnxruntime check: the runtime's own detector (tls_assist.detection), compared with the torch model.

def onnx_consistency(onnx_path: Path, best_pt: Path, images: Sequence[Path], size: int, threads: int = 2) -> dict:
    """Compare the shipped runtime's detections (OnnxDetector) with the torch model's on a few frames."""
    import cv2

    from tls_assist.detection import OnnxDetector

    YOLO = _import_ultralytics(threads, Path(onnx_path).parent)
    detector = OnnxDetector(onnx_path, {name: 0.25 for name in ALL_CLASSES}, imgsz=size, nms_iou=0.7,
                            threads=threads)
    model = YOLO(str(best_pt))
    rows, max_dev, n_match, n_total = [], 0.0, 0, 0
    for p in images:
        img = cv2.imread(str(p))
        d_ort = [(ALL_CLASSES.index(d.cls), d.conf, list(d.box))
                 for d in detector.detect(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))]
        res = model.predict(img, imgsz=size, conf=0.25, iou=0.7, device="cpu", verbose=False)[0]
        d_pt = [(int(c), float(s), [float(v) for v in b]) for c, s, b in
                zip(res.boxes.cls.tolist(), res.boxes.conf.tolist(), res.boxes.xyxy.tolist())]
        for c, s, b in d_pt:
            n_total += 1
            best = None
            for c2, s2, b2 in d_ort:
                if c2 == c:
                    dev = max(abs(u - v) for u, v in zip(b, b2))
                    best = dev if best is None else min(best, dev)
            if best is not None and best < 2.0:
                n_match += 1
                max_dev = max(max_dev, best)
        rows.append({"image": p.name, "torch": len(d_pt), "onnxruntime": len(d_ort)})
    return {"names_metadata": str(dict(enumerate(detector.model_classes))), "frames": rows, "torch_dets": n_total,
            "matched_by_onnxruntime": n_match, "max_box_dev_px": round(max_dev, 3)}


def _versions() -> dict:
    v = {"python": platform.python_version(), "platform": platform.platform()}
    for mod in ("torch", "torchvision", "ultralytics", "onnx", "onnxslim", "onnxruntime", "cv2", "numpy"):
        try:
            v[mod] = __import__(mod).__version__
        except Exception:  # pragma: no cover - optional
            pass
    return v


def stage_records(run_dir: Path) -> dict:
    """``init`` (what a fine-tune run started from, from ``<run-dir>/init.json``) and ``stages`` (the chain of
    runs behind the weights, oldest first), or {} for a run trained from scratch."""
    f = run_dir / "init.json"
    if not f.exists():
        return {}
    init = json.loads(f.read_text())
    prev = init.get("init_recipe") or {}
    stages = list(prev.get("stages") or [])
    if not stages and prev:
        stages = [{k: prev.get(k) for k in ("command", "seed", "epochs_completed", "train_seconds")}
                  | {"recipe": prev.get("path"), "from": "scratch"}]
    return {"init": init, "stages": stages}


def write_recipe(path: Path, preset: str, seed: int, run_dir: Path, extra: dict, command: str | None = None) -> None:
    stats = json.loads((run_dir / "dataset" / "stats.json").read_text())
    rec = {"preset": preset, "recipe": PRESETS[preset], "seed": seed, "classes": list(ALL_CLASSES),
           "dataset_stats": stats, "versions": _versions(),
           "command": command or f"tls-assist train --preset {preset} --seed {seed} --run-dir {run_dir.name}",
           **extra}
    st = stage_records(run_dir)
    if st:
        rec["init"] = st["init"]
        rec["stages"] = st["stages"] + [{"command": rec["command"], "seed": seed,
                                         "epochs_completed": extra.get("epochs_completed"),
                                         "train_seconds": extra.get("train_seconds"),
                                         "recipe": str(run_dir / "recipe.json"),
                                         "from": st["init"].get("init_weights"),
                                         "train_args": st["init"].get("train_args")}]
    path.write_text(json.dumps(rec, indent=2, default=str))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tls-assist train", description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    ap.add_argument("--run-dir", type=Path, default=Path("runs/tls_cpu"))
    ap.add_argument("--data-root", default=None, help="the data packs (default: $TLS_ASSIST_DATA or shared/data beside the checkout)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None,
                    help="where to write the ONNX model (default: <run-dir>/tls_detector.onnx; a candidate replaces "
                         "the shipped model only when copied into tls_assist/models/)")
    ap.add_argument("--recipe-out", type=Path, default=None, help="where to write recipe.json (default: <run-dir>/)")
    ap.add_argument("--time", type=float, default=None, help="override the preset's training time (hours)")
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: the preset's)")
    ap.add_argument("--skip-train", action="store_true", help="export/evaluate an existing run only")
    ap.add_argument("--skip-eval", action="store_true")
    ap.add_argument("--init", type=Path, default=None, metavar="WEIGHTS",
                    help="fine-tune from these weights as a new run in --run-dir (lower lr0, short warm-up): a .pt "
                         "checkpoint, or an Ultralytics ONNX export such as the shipped model (its checkpoint is "
                         "rebuilt first); an unfinished run there is resumed instead")
    ap.add_argument("--prune", type=float, default=None, metavar="RATIO",
                    help="with --init: prune this share of the channels of each prunable layer (torch-pruning, "
                         "channel counts rounded to 16) before fine-tuning; see tls_assist/training/prune.py")
    ap.add_argument("--distill", type=Path, default=None, metavar="TEACHER",
                    help="with --init: distil from this teacher while fine-tuning (Ultralytics' distill_model: the "
                         "student's neck features and head outputs pulled toward the teacher's), a .pt or an "
                         "Ultralytics ONNX export such as the shipped model; e.g. a pruned network from the full one")
    ap.add_argument("--dataset-set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a field of the preset's dataset (DatasetConfig), e.g. downscale_p=0.3; repeatable")
    ap.add_argument("--train-set", action="append", default=[], metavar="KEY=VALUE",
                    help="override an Ultralytics train argument of the preset (after train.FINETUNE with --init), "
                         "e.g. lr0=0.0002; repeatable")
    ap.add_argument("--reuse-dataset", type=Path, default=None, metavar="DIR",
                    help="symlink this already built dataset as <run-dir>/dataset instead of building one")
    return ap


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = build_parser()
    a = ap.parse_args(list(argv) if argv is not None else None)
    if a.__dict__.get("preset") is None:
        a.preset = "cpu"
    # a run writes into its own directory: one started without --out must not overwrite the shipped model
    a.out = a.out if a.out is not None else a.run_dir / "tls_detector.onnx"
    a.recipe_out = a.recipe_out if a.recipe_out is not None else a.run_dir / "recipe.json"
    if a.init is not None and not a.init.is_file():
        ap.error(f"--init: no such weights file: {a.init}")
    if a.distill is not None and (a.init is None or not a.distill.is_file()):
        ap.error(f"--distill needs --init (the student) and an existing teacher weights file, got {a.distill}")
    if a.prune is not None and (a.init is None or not 0.0 < a.prune < 1.0):
        ap.error("--prune needs --init (the weights to prune) and a ratio between 0 and 1, e.g. --prune 0.5")
    for option, value, least in (("--seed", a.seed, 0), ("--epochs", a.epochs, 1), ("--threads", a.threads, 1)):
        if value is not None and value < least:
            raise ConfigError(f"{option} {value}: expected a whole number >= {least}")
    if a.time is not None and not (math.isfinite(a.time) and a.time > 0):
        raise ConfigError(f"--time {a.time:g}: expected a training time in hours > 0, e.g. --time 0.5")
    try:
        dataset_config(a.seed, PRESETS[a.preset]["dataset"], a.dataset_set)
    except ValueError as e:
        raise ConfigError(f"--dataset-set: {e}") from None
    try:
        a.train_overrides = train_overrides(a.train_set)
    except ValueError as e:
        raise ConfigError(f"--train-set: {e}") from None
    return a


def command_line(a: argparse.Namespace) -> str:
    """The ``tls-assist train`` command that reproduces this invocation (recorded in recipe.json)."""
    parts = [f"tls-assist train --preset {a.preset} --seed {a.seed}"]
    if a.init is not None:
        parts.append(f"--init {a.init}")
    if a.prune is not None:
        parts.append(f"--prune {a.prune:g}")
    if a.distill is not None:
        parts.append(f"--distill {a.distill}")
    parts.extend(f"--dataset-set {item}" for item in a.dataset_set)
    parts.extend(f"--train-set {item}" for item in a.train_set)
    if a.reuse_dataset is not None:
        parts.append(f"--reuse-dataset {a.reuse_dataset}")
    parts.append(f"--run-dir {a.run_dir}")
    if a.time is not None:
        parts.append(f"--time {a.time:g}")
    if a.epochs is not None:
        parts.append(f"--epochs {a.epochs}")
    return " ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    a = parse_args(argv)
    p = PRESETS[a.preset]
    run_dir = a.run_dir.resolve()
    best = run_dir / "train" / "weights" / "best.pt"
    if a.skip_train and not best.is_file():  # before anything is written into a mistyped run folder
        raise InputError(f"--skip-train: {run_dir} holds no trained weights ({best}); give the --run-dir of a "
                         "finished run, or leave --skip-train out to train")
    check_before_work(a)
    setup_offline(run_dir)
    if a.reuse_dataset is not None:
        reuse_dataset(a.reuse_dataset, run_dir)
    overrides = {**a.train_overrides, **{k: v for k, v in (("time", a.time), ("epochs", a.epochs)) if v is not None}}
    t0 = time.time()
    if not a.skip_train:
        best = train(a.preset, run_dir, a.seed, overrides, a.threads, a.data_root, a.init, a.dataset_set,
                     a.prune, a.distill)
    train_s = time.time() - t0
    onnx_path = export_onnx(best, a.out, p["eval_imgsz"], p["threads"])
    size_mb = onnx_path.stat().st_size / 1e6
    print(f"exported {onnx_path} ({size_mb:.1f} MB)", flush=True)
    extra: dict[str, Any] = {"onnx": {"path": str(onnx_path), "size_mb": round(size_mb, 2), "opset": 17,
                                      "dynamic": True},
                             "wall_seconds_this_invocation": round(train_s)}
    # the CPU build the pipeline runs by default: last-axis DFL (in place) and its static int8 twin
    from tls_assist.training.dataset import VAL_TOWNS, default_data_root
    from tls_assist.training.quantize import calibration_frames, int8_path, optimize, quantize_int8

    calib = calibration_frames(Path(a.data_root or default_data_root()) / "carla_od" / "images", VAL_TOWNS, 75)
    extra["cpu_build"] = optimize(onnx_path, calib, imgsz=1280)
    # and the 7-bit build for CPUs without int8 dot products (detection.int8: always)
    extra["cpu_build"]["int8_7bit"] = quantize_int8(onnx_path, int8_path(onnx_path, True), calib, 1280,
                                                    reduce_range=True)
    print(f"wrote {extra['cpu_build']['int8']['path']} and {extra['cpu_build']['int8_7bit']['path']}", flush=True)
    results_csv = run_dir / "train" / "results.csv"
    if results_csv.exists():
        lines = results_csv.read_text().strip().splitlines()
        extra["epochs_completed"] = max(0, len(lines) - 1)
        if len(lines) > 1:  # Ultralytics' cumulative `time` column (seconds of training incl. per-epoch val)
            extra["train_seconds"] = round(float(lines[-1].split(",")[1]))
    if not a.skip_eval:
        build_val_variants(run_dir / "dataset", dataset_config(a.seed, p["dataset"], a.dataset_set, a.data_root),
                           only_missing=True)
        extra["metrics_onnx"] = evaluate(onnx_path, run_dir, p["eval_imgsz"], p["train"]["imgsz"], p["threads"])
        frames = sorted((run_dir / "dataset" / "images" / "val").glob("*.jpg"))[::40][:5]
        extra["onnx_check"] = onnx_consistency(onnx_path, best, frames, p["eval_imgsz"], p["threads"])
        print(json.dumps(extra["metrics_onnx"], indent=1), flush=True)
        print(json.dumps(extra["onnx_check"], indent=1), flush=True)
    write_recipe(a.recipe_out, a.preset, a.seed, run_dir, extra, command_line(a))
    (run_dir / "recipe.json").write_text(a.recipe_out.read_text())
    print(f"wrote {a.recipe_out}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
