"""What the dataset builder checks before it writes anything: its settings (:class:`DatasetConfig`'s fields,
checked when one is made, so a bad ``--set`` value is refused before the build), the data root it reads, and the
output folder it replaces (only an empty one, or a dataset it wrote; never the data root)."""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING

from tls_assist.cli.outputs import check_output_folder
from tls_assist.errors import InputError
from tls_assist.training import carla_lights, compose, corruptions
from tls_assist.types import LIGHT_STATES

if TYPE_CHECKING:
    from tls_assist.training.dataset import DatasetConfig


#: What each :class:`DatasetConfig` field may hold: kind, then the least value.
_SHARES = ("upscale_p", "downscale_p", "light_centre_p", "yellow_relight_p", "carla_sign_paste_p", "panorama_p",
           "low_res_p", "sign_exposure_p", "camera_corruption_p", "gtsrb_val_fraction", "min_visible")
_COUNTS = {"seed": 0, "split_seed": 0, "tile": 1, "variants_per_frame": 1, "tiles_per_variant": 1,
           "negative_tiles": 0, "val_tiles_per_frame": 0}
_RANGES = ("upscale_range", "downscale_range", "low_res_range", "sign_exposure_ratio")
_DRAWS = {"signs_per_frame": False, "real_lights_per_frame": True, "distractors_per_frame": True,
          "windows_per_frame": True}  # drawn uniformly: may the tuple be empty (= none)?
_SWITCHES = ("rare_state_centre", "carla_sign_types")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_count(v, least: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= least


def check_config(cfg: "DatasetConfig") -> None:
    """``ValueError`` naming the first field of ``cfg`` that the builder cannot use (wrong type, out of range)."""
    def bad(name: str, wanted: str) -> None:
        raise ValueError(f"dataset setting {name}={getattr(cfg, name)!r}: expected {wanted}")

    for name, least in _COUNTS.items():
        if not _is_count(getattr(cfg, name), least):
            bad(name, f"a whole number >= {least}")
    for name in _SHARES:
        v = getattr(cfg, name)
        if not (_is_number(v) and 0.0 <= v <= 1.0):
            bad(name, "a share between 0 and 1")
    if cfg.upscale_p + cfg.downscale_p > 1.0:
        bad("downscale_p", f"a share of at most 1 - upscale_p ({1.0 - cfg.upscale_p:g}): a tile is cut at one scale")
    for name in _RANGES:
        v = getattr(cfg, name)
        if not (isinstance(v, (tuple, list)) and len(v) == 2 and all(_is_number(x) and x > 0 for x in v)
                and v[0] <= v[1]):
            bad(name, "a pair [low, high] of positive numbers, low <= high, e.g. [1.5, 2.0]")
    for name, may_be_empty in _DRAWS.items():
        v = getattr(cfg, name)
        if not (isinstance(v, (tuple, list)) and (v or may_be_empty) and all(_is_count(x, 0) for x in v)):
            bad(name, "a list of whole numbers >= 0 to draw from" + (" ([] = none)" if may_be_empty else
                                                                      ", at least one, e.g. [0, 1, 2]"))
    for name in _SWITCHES:
        if not isinstance(getattr(cfg, name), bool):
            bad(name, "true or false")
    if not (_is_count(cfg.unboxed_heads, 0) and (cfg.unboxed_heads == 0
                                                 or cfg.unboxed_heads <= carla_lights.last_round())):
        bad("unboxed_heads", f"a search round of carla_light_gaps.json from 0 (none) to {carla_lights.last_round()}: "
                             "its heads of rounds 1 to it join the pack's boxes")
    if not (isinstance(cfg.rare_state_variants, dict) and all(k in LIGHT_STATES and _is_count(v, 0)
                                                             for k, v in cfg.rare_state_variants.items())):
        bad("rare_state_variants", f"a mapping of light states ({', '.join(LIGHT_STATES)}) to whole numbers >= 0, "
                                   "e.g. {yellow: 6}")
    if not (_is_number(cfg.downscale_min_px) and cfg.downscale_min_px > 0):
        bad("downscale_min_px", "a number of pixels > 0")
    if not (_is_number(cfg.min_box_px) and cfg.min_box_px >= 0):
        bad("min_box_px", "a number of pixels >= 0")
    if not (_is_count(cfg.jpeg_quality, 1) and cfg.jpeg_quality <= 100):
        bad("jpeg_quality", "a whole number from 1 to 100")
    kinds = cfg.camera_corruption_kinds
    if not isinstance(kinds, (tuple, list)) or not all(isinstance(k, str) for k in kinds):
        bad("camera_corruption_kinds", f"a list of names among {', '.join(corruptions.CORRUPTIONS)}")
    unknown = [k for k in kinds if k not in corruptions.CORRUPTIONS]
    if unknown:
        raise ValueError(f"camera_corruption_kinds: unknown {unknown}; known: {', '.join(corruptions.CORRUPTIONS)}")
    if not kinds and cfg.camera_corruption_p:
        bad("camera_corruption_kinds", "at least one name when camera_corruption_p > 0")
    if not isinstance(cfg.data_root, (str, os.PathLike)):
        bad("data_root", "a folder")


#: What the builder reads under the data root (``real_lights_per_frame`` needs ``tl_crops`` as well).
DATA_ROOT_NEEDS = ("carla_od/images", "carla_od/labels", "gtsrb_crops/labels.csv",
                   *(f"icons/{name}" for name in compose.ICON_FILES.values()))


def check_data_root(cfg: "DatasetConfig") -> None:
    """``InputError`` naming the first thing the build needs that ``cfg.data_root`` lacks, before any work."""
    root = Path(cfg.data_root)
    hint = "point --data-root (or $TLS_ASSIST_DATA) at the data packs"
    if not root.is_dir():
        raise InputError(f"data root {root} is not a folder; {hint}")
    needs = DATA_ROOT_NEEDS + (("tl_crops/manifest.csv",) if cfg.real_lights_per_frame else ())
    for need in needs:
        if not (root / need).exists():
            raise InputError(f"data root {root} has no {need}; {hint}")
    if not any((root / "carla_od" / "images").glob("*.jpg")):
        raise InputError(f"data root {root}: carla_od/images holds no .jpg frames; {hint}")


#: What the builder writes at the top of a dataset folder (and of its ``.partial`` while it works).
_BUILT_ENTRIES = re.compile(r"(images|labels|origins|stats\.json|data[\w.-]*\.yaml)")


def is_built_dataset(folder: Path) -> bool:
    """Whether ``folder`` is a dataset this builder wrote: its ``stats.json`` (with the build's config) and
    ``data.yaml``, and nothing at the top that the builder does not write."""
    folder = Path(folder)
    try:
        stats = json.loads((folder / "stats.json").read_text())
        return ((folder / "data.yaml").is_file() and isinstance(stats, dict) and "config" in stats
                and all(_BUILT_ENTRIES.fullmatch(p.name) for p in folder.iterdir()))
    except (OSError, ValueError):
        return False


def _is_partial_build(folder: Path) -> bool:
    """Whether ``folder`` (``OUT.partial``) holds only what an interrupted build writes."""
    try:
        return all(_BUILT_ENTRIES.fullmatch(p.name) and (p.is_file() or p.name not in ("images", "labels")
                                                         or all(q.is_dir() for q in p.iterdir()))
                   for p in folder.iterdir())
    except OSError:
        return False


def check_output_dir(out_dir: str | Path, data_root: str | Path, option: str = "OUT") -> None:
    """``InputError`` unless the build may write ``out_dir``: a new or empty folder, or a dataset this builder
    wrote (replaced), never the data root, a folder inside it or one that holds it; the same for the
    ``OUT.partial`` folder the build works in."""
    given = Path(out_dir)
    out = given.resolve()
    root = Path(data_root).resolve()
    yourself = "give an empty or new folder (or remove it yourself)"
    if out == root or root in out.parents or out in root.parents:
        where = "is" if out == root else "is inside" if root in out.parents else "holds"
        raise InputError(f"{option} {given} {where} the data root {root}: the build replaces its output folder; "
                         "give a folder outside the data packs")
    if not out.name:
        raise InputError(f"{option} {given}: {yourself}")
    tmp = out.with_name(out.name + ".partial")
    if tmp == root or tmp in root.parents:
        raise InputError(f"{option} {given}: the build works in {tmp}, which is or holds the data root {root}; "
                         "give another folder name")
    for folder, what in ((out, "a dataset this builder wrote"), (tmp, "an unfinished build")):
        if given.is_symlink() or folder.is_symlink():
            raise InputError(f"{option} {given}: {folder} is a link; {yourself}")
        if folder.exists() and not folder.is_dir():
            raise InputError(f"{option} {given}: {folder} is a file, not a folder; {yourself}")
        if folder.is_dir() and any(folder.iterdir()):
            ours = is_built_dataset(folder) if folder == out else _is_partial_build(folder)
            if not ours:
                raise InputError(f"{option} {given}: {folder} holds files that are not {what} (the build would "
                                 f"delete them); {yourself}")
    check_output_folder(option, out.parent, shown=given)  # its folder can be created and written
