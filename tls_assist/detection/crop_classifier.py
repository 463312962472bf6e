"""Second stage: re-classify each detected sign (and optionally light) from a crop of the frame (a detector +
classifier split, as Autoware does for traffic lights).

The fused detector localises signs well but, trained from scratch on little data, confuses the digits of speed
limits (a 30 read as 90 at 80 px) and fires on red patches of walls. A small classifier that sees only the
sign, at a fixed resolution, with a ``background`` class, settles both: each detection of the classifier's
family is relabelled with the classifier's class (or dropped as background) and scored with the geometric mean
of the two confidences. A light box the light classifier rejects is tried as the lamp of a whole head first
(:mod:`tls_assist.detection.light_heads`), and a sign on the lamp of a head so completed is that lamp. The
classifier's ONNX metadata carries its class names, crop size and context.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path
from typing import Mapping, Sequence

import cv2
import numpy as np

from tls_assist.detection.base import detect_explained
from tls_assist.detection.light_heads import MAX_COMPLETIONS, MIN_HEAD_PROB, head_hypotheses
from tls_assist.errors import ModelError
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, SIGN_CLASSES, Detection, inside_share, iou

BACKGROUND = "background"


def crop_batch(image: np.ndarray, boxes: Sequence[Sequence[float]], size: int, context: float) -> np.ndarray:
    """(N, 3, size, size) float32 in [0, 1]: a square around each box, ``context`` times its longer side,
    edges replicated where it leaves the image. The same function cuts the training crops."""
    out = np.empty((len(boxes), 3, size, size), np.float32)
    for i, (x1, y1, x2, y2) in enumerate(boxes):
        side = max(x2 - x1, y2 - y1, 1.0) * context
        scale = size / side
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        m = np.array([[scale, 0, size / 2 - scale * cx], [0, scale, size / 2 - scale * cy]], np.float32)
        crop = cv2.warpAffine(image, m, (size, size), flags=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
        out[i] = crop.transpose(2, 0, 1) * np.float32(1 / 255)
    return out


class CropClassifier:
    """An ONNX image classifier over crops: input (N, 3, S, S) RGB in [0, 1], output (N, K) probabilities."""

    def __init__(self, model_path: str | Path) -> None:
        from tls_assist.detection.onnx_detector import not_a_file, open_session

        self.path = Path(model_path)
        if not self.path.is_file():
            raise ModelError(f"crop classifier {self.path} {not_a_file(self.path)}; point "
                             "detection.sign_classifier / light_classifier at an ONNX file, set it to none, or "
                             "reinstall tls-assist to restore the shipped one")
        # one thread, no pool: a few crops need no parallelism, and a pool's spinning threads would steal the
        # cores from the detector's session right after each call (measured: the detector 55 -> 80 ms)
        self.session = open_session(self.path, 1, ["CPUExecutionProvider"], "crop classifier")
        meta = self.session.get_modelmeta().custom_metadata_map
        try:
            self.classes = [str(c) for c in ast.literal_eval(meta["names"])]
            self.size = int(meta["imgsz"])
            self.context = float(meta["context"])
        except (KeyError, ValueError, SyntaxError):
            raise ModelError(f"crop classifier {self.path} lacks the names / imgsz / context metadata that "
                             "`tls-assist train-classifier` writes") from None
        unknown = [c for c in self.classes if c not in ALL_CLASSES and c != BACKGROUND]
        if unknown:
            raise ModelError(f"crop classifier {self.path} has classes tls-assist does not know: {unknown}")
        #: the detector classes this classifier decides between
        self.family = frozenset(c for c in self.classes if c != BACKGROUND)
        self.input_name = self.session.get_inputs()[0].name

    def probabilities(self, image: np.ndarray, boxes: Sequence[Sequence[float]]) -> np.ndarray:
        if not len(boxes):
            return np.zeros((0, len(self.classes)), np.float32)
        return self.session.run(None, {self.input_name: crop_batch(image, boxes, self.size, self.context)})[0]


class TwoStageDetector:
    """A detector whose detections of each classifier's family are relabelled (or dropped) by that classifier;
    everything else passes through unchanged. Same interface as the detector it wraps."""

    def __init__(self, detector, classifiers: Sequence[CropClassifier], thresholds: Mapping[str, float],
                 nms_iou: float = 0.5, operating: Mapping[str, float] | None = None) -> None:
        """``thresholds``: the confidence floor of each class in the output. A detection of a classifier's family
        scores sqrt(detector conf x classifier prob), so the wrapped detector should propose down to the square
        of these floors (:func:`proposal_thresholds`); any other class is held to its floor as it passes.
        ``operating``: the thresholds of actual use (default ``thresholds``), whose proposals are the rejected
        lamp boxes tried as heads; an evaluation that asks for everything down to a low floor for its AP passes
        them, so that it measures what the pipeline does."""
        self.inner = detector
        self.classifiers = list(classifiers)
        families = [c.family for c in self.classifiers]
        if sum(map(len, families)) != len(frozenset().union(*families)):
            raise ModelError("two crop classifiers decide between the same classes ("
                             + ", ".join(str(c.path) for c in self.classifiers) + "): give "
                             "detection.sign_classifier a sign classifier and light_classifier a light classifier")
        self.nms_iou = nms_iou
        self.class_names = detector.class_names
        self._floor = {c: float(thresholds.get(c, math.inf)) for f in families for c in f}
        # the proposals a pipeline at the operating thresholds makes: the lamp boxes tried as heads
        self._operating = {c: float(v) for c, v in (operating or thresholds).items()}
        self._completion_floor = proposal_thresholds(self._operating, self.classifiers)
        self._pass_floor = {c: float(v) for c, v in thresholds.items()}

    def __getattr__(self, name: str):  # session facts (provider, input shape) of the wrapped detector
        return getattr(self.inner, name)

    def detect(self, image: np.ndarray) -> list[Detection]:
        return self.detect_explained(image)[0]

    def detect_explained(self, image: np.ndarray) -> tuple[list[Detection], list[str]]:
        """The detections and what the second stage changed among those the detector alone would have reported
        (relabelled, or dropped as background), for the frame's reasons."""
        found, notes = detect_explained(self.inner, image)
        heads: list[Detection] = []
        for classifier in self.classifiers:
            found, completed = self._refine(image, found, classifier, notes)
            heads += completed
        sure = [d for d in found if d.cls == "yellow" and d.conf >= SURE_HEAD_CONF and d not in heads]
        found = _without_lamp_signs(found, heads, sure, notes)
        return [d for d in found if d.conf >= self._pass_floor.get(d.cls, 0.0)], notes

    def _refine(self, image: np.ndarray, found: list[Detection], classifier: CropClassifier,
                notes: list[str]) -> tuple[list[Detection], list[Detection]]:
        """``found`` with ``classifier``'s family relabelled, and the completed heads among them that are reported
        at the operating thresholds."""
        family = [d for d in found if d.cls in classifier.family]
        if not family:
            return found, []
        probs = classifier.probabilities(image, [d.box for d in family])
        lights = classifier.family <= frozenset(LIGHT_STATES)
        completed: set[int] = set()
        if lights:
            family, probs, completed = _complete_heads(image, family, probs, classifier, notes,
                                                       self._completion_floor)
        relabelled, heads = [], []
        for i, (d, p) in enumerate(zip(family, probs)):
            k = int(np.argmax(p))
            name = classifier.classes[k]
            reportable = d.conf >= self._floor[d.cls]
            if name == BACKGROUND:
                if reportable:
                    notes.append(f"{d.cls} {d.conf:.2f} at x={d.box[0]:.0f} dropped as background ({p[k]:.2f})")
                continue
            conf = math.sqrt(d.conf * float(p[k]))
            if reportable and name != d.cls:
                notes.append(f"{d.cls} {d.conf:.2f} at x={d.box[0]:.0f} relabelled {name} ({p[k]:.2f})")
            if conf >= self._floor[name]:
                relabelled.append(Detection(name, min(conf, 1.0), d.box))
                if i in completed and conf >= self._operating.get(name, math.inf):
                    heads.append(relabelled[-1])
        # one head shows one state: a lamp box inside a surer head box is that head, whatever state it was read
        kept = _nms(relabelled, self.nms_iou, across_classes=lights)
        return sorted([d for d in found if d.cls not in classifier.family] + kept, key=lambda d: -d.conf), heads


def _complete_heads(image: np.ndarray, family: list[Detection], probs: np.ndarray, classifier: CropClassifier,
                    notes: list[str], floors: Mapping[str, float]) -> tuple[list[Detection], np.ndarray, set[int]]:
    """Each lamp-only light box the classifier calls background is replaced by the head around it that the
    classifier reads as a light with the highest probability, if that is at least ``MIN_HEAD_PROB``
    (:mod:`tls_assist.detection.light_heads`); the ``MAX_COMPLETIONS`` surest such boxes of a frame are tried,
    among the proposals at or above ``floors`` (the pipeline's proposal floors, whatever lower floor an
    evaluation proposes at). Also returns the indices of the boxes completed."""
    background = classifier.classes.index(BACKGROUND)
    candidates = [(i, heads) for i, d in enumerate(family)
                  if d.conf >= floors.get(d.cls, math.inf) and int(np.argmax(probs[i])) == background
                  for heads in [head_hypotheses(d.box, image.shape[0])] if heads]
    candidates = sorted(candidates, key=lambda c: -family[c[0]].conf)[:MAX_COMPLETIONS]
    if not candidates:
        return family, probs, set()
    head_probs = classifier.probabilities(image, [h for _, heads in candidates for h in heads])
    family, probs = list(family), probs.copy()
    completed = set()
    start = 0
    for i, heads in candidates:
        rows = head_probs[start:start + len(heads)]
        start += len(heads)
        light = np.delete(rows, background, axis=1).max(axis=1)
        best = int(np.argmax(light))
        if light[best] < MIN_HEAD_PROB:
            continue
        d = family[i]
        family[i], probs[i] = Detection(d.cls, d.conf, heads[best]), rows[best]
        completed.add(i)
        notes.append(f"{d.cls} {d.conf:.2f} at x={d.box[0]:.0f} was a lamp only: completed to its head "
                     f"({classifier.classes[int(np.argmax(rows[best]))]} {light[best]:.2f})")
    return family, probs, completed


def _without_lamp_signs(found: list[Detection], heads: Sequence[Detection], sure: Sequence[Detection],
                        notes: list[str]) -> list[Detection]:
    """``found`` less the signs lying inside (``SAME_OBJECT_INSIDE``) a completed head, or a yellow head reported
    at ``SURE_HEAD_CONF`` or more and surer than the sign (``sure``): the detector proposed the head's lamp as a
    sign too (a round amber lamp read as a speed limit), and the light classifier, seeing the whole head, is
    sure it is a light. A red or green box around a sign, or a less sure one, can be the sign on its pole (or a
    photo's red rim) boxed as a head, so it proves nothing (measured with the stage-8 detector: the rule over
    all lights and over yellow ones dropped the same signs on the held-out sets)."""
    if not heads and not sure:
        return found
    kept = []
    for d in found:
        on = []
        if d.cls in SIGN_CLASSES:
            on = [(h, "completed around it") for h in heads if inside_share(d.box, h.box) >= SAME_OBJECT_INSIDE]
            on += [(h, f"reported at {h.conf:.2f}") for h in sure
                   if h.conf > d.conf and inside_share(d.box, h.box) >= SAME_OBJECT_INSIDE]
        if not on:
            kept.append(d)
        else:
            head, why = on[0]
            notes.append(f"{d.cls} {d.conf:.2f} at x={d.box[0]:.0f} dropped: the lamp of the {head.cls} head {why}")
    return kept


def proposal_thresholds(thresholds: Mapping[str, float], classifiers: Sequence[CropClassifier]) -> dict[str, float]:
    """The detector thresholds under a two-stage detector with ``classifiers``: a refined class scores
    sqrt(c x p) >= t only if c >= t^2 (p <= 1), so it is proposed down to t^2; the other classes keep t. The
    output then equals running the detector at those floors and filtering at ``thresholds``."""
    refined = frozenset().union(*(c.family for c in classifiers))
    return {c: float(t) ** 2 if c in refined else float(t) for c, t in thresholds.items()}


#: share of the smaller of two boxes of one class inside the larger above which they are one object, whatever
#: their IoU: a lamp-only box inside its head's box, or a loose box around a head (IoU < 0.5 with the tight one)
SAME_OBJECT_INSIDE = 0.8
#: A yellow head reported at this confidence or more (sqrt of detector x classifier) takes the sign boxed on its
#: lamp with it (see :func:`_without_lamp_signs`).
SURE_HEAD_CONF = 0.8


def _same_object(a: Sequence[float], b: Sequence[float], nms_iou: float) -> bool:
    return iou(a, b) > nms_iou or inside_share(a, b) >= SAME_OBJECT_INSIDE


def _nms(detections: list[Detection], threshold: float, across_classes: bool = False) -> list[Detection]:
    """Per-class greedy NMS (across all classes with ``across_classes``): two boxes of a sign the detector gave
    two classes may now share one, and a box mostly inside a more confident box of its class (or around one) is
    that object (``SAME_OBJECT_INSIDE``)."""
    kept: list[Detection] = []
    for d in sorted(detections, key=lambda d: -d.conf):
        if all((k.cls != d.cls and not across_classes) or not _same_object(k.box, d.box, threshold) for k in kept):
            kept.append(d)
    return kept
