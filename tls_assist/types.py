"""Typed values that flow between the pipeline stages.

Every stage takes and returns these small dataclasses, so a stage can be tested, replayed or replaced on its
own. Boxes are always ``(x1, y1, x2, y2)`` in pixels of the image the detector saw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from tls_assist.errors import InputError

#: Traffic-light states a detector can report.
LIGHT_STATES: tuple[str, ...] = ("red", "yellow", "green", "off")
#: Traffic-sign classes a detector can report.
SIGN_CLASSES: tuple[str, ...] = ("stop", "yield", "speed_30", "speed_60", "speed_90")
#: The fused class list of the shipped detector, in model output order.
ALL_CLASSES: tuple[str, ...] = LIGHT_STATES + SIGN_CLASSES
#: Label names that stand for a whole family: boxes that name no light state or sign type, as the CARLA
#: data pack's (and most CARLA object-detection sets') ``traffic_light`` / ``traffic_sign`` do. Evaluation
#: scores them class-agnostically against every class of the family.
GENERIC_CLASSES: dict[str, tuple[str, ...]] = {"traffic_light": LIGHT_STATES, "traffic_sign": SIGN_CLASSES}


def family(cls: str) -> str:
    """``"lights"`` for a light state (or the generic ``traffic_light``), ``"signs"`` for a sign class (or the
    generic ``traffic_sign``)."""
    return "lights" if cls in LIGHT_STATES or GENERIC_CLASSES.get(cls) == LIGHT_STATES else "signs"


#: Value of a light or sign field when nothing relevant was seen.
NONE = "none"

VIEW_SINGLE = "single"
VIEW_STITCHED = "stitched"
VIEW_FALLBACK = "fallback"
#: what a result's ``view`` can be
VIEWS = (VIEW_SINGLE, VIEW_STITCHED, VIEW_FALLBACK)


@dataclass(frozen=True)
class Detection:
    """One detected object: class name, confidence in [0, 1] and pixel box (x1, y1, x2, y2)."""

    cls: str
    conf: float
    box: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if self.cls not in ALL_CLASSES:
            raise InputError(f"unknown detection class {self.cls!r}; expected one of {', '.join(ALL_CLASSES)}")
        conf = float(self.conf)
        if not (0.0 <= conf <= 1.0) or math.isnan(conf):
            raise InputError(f"detection confidence must lie in [0, 1], got {self.conf!r}")
        if len(self.box) != 4:
            raise InputError(f"a box needs 4 numbers [x1, y1, x2, y2], got {list(self.box)!r}")
        box = tuple(float(v) for v in self.box)
        if not all(math.isfinite(v) for v in box) or box[2] < box[0] or box[3] < box[1]:
            raise InputError(f"a box must be finite with x2 >= x1 and y2 >= y1, got {list(self.box)!r}")
        object.__setattr__(self, "conf", conf)
        object.__setattr__(self, "box", box)

    @property
    def width(self) -> float:
        return self.box[2] - self.box[0]

    @property
    def height(self) -> float:
        return self.box[3] - self.box[1]

    @property
    def is_light(self) -> bool:
        return self.cls in LIGHT_STATES

    @property
    def is_sign(self) -> bool:
        return self.cls in SIGN_CLASSES

    def recorded(self) -> "Detection":
        """This detection at the precision of the output records (conf 4 decimals, box 0.1 px)."""
        return Detection(self.cls, round(self.conf, 4), tuple(round(v, 1) for v in self.box))

    def to_dict(self) -> dict[str, Any]:
        r = self.recorded()
        return {"cls": r.cls, "conf": r.conf, "box": list(r.box)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Detection":
        """Build from the JSON schema ``{cls, conf, box}``; raises InputError naming what is wrong."""
        if not isinstance(data, Mapping):
            raise InputError(f"a detection must be an object with cls, conf and box, got {type(data).__name__}")
        missing = [key for key in ("cls", "conf", "box") if key not in data]
        if missing:
            raise InputError(f"detection {dict(data)!r} lacks {', '.join(missing)}")
        box = data["box"]
        if not isinstance(box, Sequence) or isinstance(box, str):
            raise InputError(f"detection box must be a list [x1, y1, x2, y2], got {box!r}")
        try:
            return cls(cls=str(data["cls"]), conf=float(data["conf"]), box=tuple(float(v) for v in box))
        except (TypeError, ValueError) as exc:
            raise InputError(f"detection {dict(data)!r} has a non-numeric conf or box: {exc}") from None


def _intersection(a: Sequence[float], b: Sequence[float]) -> float:
    return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))


def iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two (x1, y1, x2, y2) boxes."""
    inter = _intersection(a, b)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def inside_share(a: Sequence[float], b: Sequence[float]) -> float:
    """The share of the smaller of two (x1, y1, x2, y2) boxes that lies inside the other."""
    smaller = min((a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1]))
    return _intersection(a, b) / smaller if smaller > 0 else 0.0


@dataclass(frozen=True)
class PreparedFrame:
    """Output of preprocessing: the RGB image the detectors see and how it was made."""

    image: Any  # np.ndarray, H x W x 3, uint8, RGB
    view: str  # VIEW_SINGLE, VIEW_STITCHED or VIEW_FALLBACK
    reasons: tuple[str, ...] = ()

    @property
    def size(self) -> tuple[int, int]:
        """(height, width) of the prepared image."""
        return int(self.image.shape[0]), int(self.image.shape[1])


@dataclass(frozen=True)
class LightDecision:
    """Output of relevance prediction and state validation for one frame."""

    raw: str  # this frame alone: a light state or NONE
    validated: str  # after the temporal buffer: a light state or NONE
    counted: tuple[Detection, ...] = ()  # the light detections that went into the decision
    reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class SignDecision:
    """Output of sign filtering and prioritisation for one frame."""

    sign: str  # a sign class or NONE
    kept: tuple[Detection, ...] = ()  # signs left after size filter and de-duplication
    reasons: tuple[str, ...] = ()


@dataclass
class FrameResult:
    """Everything the pipeline knows about one frame; ``to_record`` gives the JSON line of the CLI."""

    frame: int
    source: str = ""
    light: str = NONE
    light_raw: str = NONE
    sign: str = NONE
    message: str = ""
    light_message: str = ""  # the light part of ``message``
    sign_message: str = ""  # the sign part of ``message``
    detections: list[Detection] = field(default_factory=list)
    counted: list[Detection] = field(default_factory=list)  # the detections that decided light and sign
    view: str = VIEW_SINGLE
    image_size: tuple[int, int] | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    reasons: list[str] = field(default_factory=list)
    error: str | None = None
    image: Any = field(default=None, repr=False, compare=False)  # the RGB image the detector saw (not serialised)

    def to_record(self) -> dict[str, Any]:
        record: dict[str, Any] = {
            "frame": self.frame,
            "source": self.source,
            "light": self.light,
            "light_raw": self.light_raw,
            "sign": self.sign,
            "message": self.message,
            "detections": [d.to_dict() for d in self.detections],
            "counted": [d.to_dict() for d in self.counted],
            "view": self.view,
            "image_size": list(self.image_size) if self.image_size else None,
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
            "reasons": list(self.reasons),
        }
        if self.error is not None:
            record["error"] = self.error
        return record
