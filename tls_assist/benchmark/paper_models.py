"""The paper's detectors, for timing only: YOLO11x (4 light states) + YOLO11l (5 sign classes), random weights.

The paper runs two separate Ultralytics detectors. Their speed does not depend on the weights, so they are built
from Ultralytics' model yamls with random (seeded) weights and exported to ONNX with a dynamic input, like the
shipped model, so that they run through the very same ``Pipeline`` / ``OnnxDetector`` code at the same input size.
Their classes are named with tls-assist's names (``red, yellow, green, off`` / ``stop, yield, speed_30, speed_60,
speed_90``), which ``OnnxDetector`` reads from the ONNX metadata.

Building needs the ``[train]`` extra (ultralytics + torch, imported here, in-process, only when building); the
ONNX files are cached (default ``runs/paper_models/``, never committed: yolo11x is about 220 MB) and later runs
need only onnxruntime. ``python -m tls_assist.benchmark.paper_models --out DIR`` builds them on any machine with
the extra; copy DIR and pass ``tls-assist bench --paper-models DIR``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from tls_assist.errors import ModelError
from tls_assist.types import LIGHT_STATES, SIGN_CLASSES

DEFAULT_DIR = Path("runs") / "paper_models"


@dataclass(frozen=True)
class PaperModel:
    family: str  # "lights" or "signs"
    arch: str  # Ultralytics model yaml
    classes: tuple[str, ...]
    filename: str


PAPER_MODELS: tuple[PaperModel, ...] = (
    PaperModel("lights", "yolo11x.yaml", LIGHT_STATES, "yolo11x_lights.onnx"),
    PaperModel("signs", "yolo11l.yaml", SIGN_CLASSES, "yolo11l_signs.onnx"),
)


def paper_model_paths(folder: str | Path = DEFAULT_DIR) -> dict[str, Path]:
    """{family: expected ONNX path} in ``folder``."""
    return {m.family: Path(folder) / m.filename for m in PAPER_MODELS}


def find_paper_models(folder: str | Path = DEFAULT_DIR) -> dict[str, Path] | None:
    """The cached ONNX files, or None if any is missing."""
    paths = paper_model_paths(folder)
    return paths if all(p.is_file() for p in paths.values()) else None


def training_extra_available() -> bool:
    """Whether ultralytics and torch can be imported (the ``[train]`` extra)."""
    return all(importlib.util.find_spec(name) is not None for name in ("ultralytics", "torch", "onnx"))


def missing_message(folder: str | Path = DEFAULT_DIR) -> str:
    """What to do when the paper's models are neither cached nor buildable here."""
    names = " / ".join(m.filename for m in PAPER_MODELS)
    if training_extra_available():
        how = "build them with `tls-assist bench --build-paper-models` (a few minutes, CPU is fine)"
    else:
        how = ("install the training extra and build them: `pip install -e '.[train]'` then "
               "`tls-assist bench --build-paper-models`")
    return (f"paper configuration not timed: its models ({names}) are not in {folder}. To get the paper row, "
            f"{how}; or build them on another machine (`python -m tls_assist.benchmark.paper_models --out DIR`) "
            f"and pass `tls-assist bench --paper-models DIR`.")


def _offline_env(config_dir: Path) -> None:
    """Ultralytics without network (see shared notes): no update checks, no auto-install, local fonts."""
    config_dir.mkdir(parents=True, exist_ok=True)
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ["YOLO_AUTOINSTALL"] = "0"
    os.environ.setdefault("YOLO_CONFIG_DIR", str(config_dir))
    os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")
    try:
        import matplotlib

        ttf = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        target = Path(os.environ["YOLO_CONFIG_DIR"])
        for name in ("Arial.ttf", "Arial.Unicode.ttf"):
            if ttf.exists() and not (target / name).exists():
                shutil.copy(ttf, target / name)
    except ImportError:
        pass


def build_onnx(arch: str, classes: Sequence[str], out_path: str | Path, imgsz: int = 1280, seed: int = 0,
               dynamic: bool = True, log=print) -> Path:
    """Export Ultralytics ``arch`` (e.g. ``yolo11x.yaml``) with random weights and ``classes`` to ONNX."""
    out_path = Path(out_path).resolve()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    _offline_env(out_path.parent / ".yolo_config")
    try:
        import torch
        from ultralytics import YOLO
        from ultralytics.nn.tasks import DetectionModel
        from ultralytics.utils import SETTINGS
    except ImportError as exc:
        raise ModelError(f"building the paper's models needs the [train] extra ({exc}); "
                         "`pip install -e '.[train]'`") from None
    try:
        SETTINGS.update({"sync": False})
    except Exception:  # noqa: BLE001 - a settings file we cannot write does not stop an export
        pass
    torch.manual_seed(seed)
    start = time.perf_counter()
    wrapper = YOLO("yolo11n.yaml", task="detect")  # a cheap shell whose model is replaced below
    model = DetectionModel(arch, nc=len(classes), verbose=False)
    model.names = {i: str(n) for i, n in enumerate(classes)}
    model.args = {**wrapper.model.args, "model": arch}
    model.task = "detect"
    model.pt_path = str(out_path.with_suffix(".pt"))  # the exporter names its output after this
    wrapper.model, wrapper.overrides["model"] = model, arch
    exported = Path(wrapper.export(format="onnx", imgsz=imgsz, dynamic=dynamic, simplify=True, opset=17,
                                   device="cpu", half=False, batch=1, verbose=False))
    if exported.resolve() != out_path:
        shutil.move(str(exported), out_path)
    log(f"built {out_path.name} ({arch}, {len(classes)} classes, random weights, seed {seed}) in "
        f"{time.perf_counter() - start:.0f} s, {out_path.stat().st_size / 2**20:.0f} MB")
    return out_path


def build_paper_models(folder: str | Path = DEFAULT_DIR, imgsz: int = 1280, seed: int = 0, force: bool = False,
                       log=print) -> dict[str, Path]:
    """Build (or reuse) both paper models in ``folder``; returns {family: path}."""
    paths = paper_model_paths(folder)
    for m in PAPER_MODELS:
        if force or not paths[m.family].is_file():
            build_onnx(m.arch, m.classes, paths[m.family], imgsz=imgsz, seed=seed, log=log)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tls_assist.benchmark.paper_models",
                                     description="Build the paper's detectors (random weights) as ONNX for timing.")
    parser.add_argument("--out", type=Path, default=DEFAULT_DIR, help=f"folder for the ONNX files ({DEFAULT_DIR})")
    parser.add_argument("--imgsz", type=int, default=1280, help="trace size of the export (the input is dynamic)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--force", action="store_true", help="rebuild even if the files exist")
    args = parser.parse_args(argv)
    try:
        for family, path in build_paper_models(args.out, args.imgsz, args.seed, args.force).items():
            print(f"{family}: {path}")
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
