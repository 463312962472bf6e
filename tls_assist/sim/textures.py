"""Textures of the objects the test bed places: traffic-light heads per state and roadside sign faces.

The detector was trained on CARLA frames, so the light heads are CARLA's own look: the red head is a crop of a lit
CARLA 0.9.5 light (carla_od dataset, Town02 frame 007860), the green head a crop of another (Town02 frame 005520);
yellow and the dark "off" head are built from the red crop by moving its lamps (the dataset has no large lit yellow
light). ``build_light_textures`` regenerates the shipped PNGs from that dataset; at run time only the PNGs in
``assets/`` are read. Sign faces are the German pictograms in ``assets/`` (Public Domain, see assets/README.md).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

ASSETS = Path(__file__).resolve().parent / "assets"
LIGHT_STATES = ("red", "yellow", "green", "off")
SIGN_FILES = {"stop": "DE_206.png", "yield": "DE_205.png", "speed_30": "DE_274_30.png",
              "speed_60": "DE_274_60.png", "speed_90": "DE_274_90.png"}
#: (frame, box x1, y1, x2, y2) of the crops in carla_od/images
RED_SOURCE = ("Town02_007860", (566, 26, 626, 158))
GREEN_SOURCE = ("Town02_005520", (578, 35, 636, 167))
#: lamp centres (x, y) and radius in the red crop's pixels, top to bottom
LAMPS = ((36, 35), (36, 69), (36, 104))
LAMP_RADIUS = 19


def light_texture_path(state: str) -> Path:
    return ASSETS / f"light_{state}.png"


def sign_texture_path(sign: str) -> Path:
    return ASSETS / SIGN_FILES[sign]


def _move_lamp(img: np.ndarray, src: tuple[int, int], dst: tuple[int, int], hue_shift: int = 0) -> None:
    r = LAMP_RADIUS
    patch = img[src[1] - r:src[1] + r, src[0] - r:src[0] + r].copy()
    if hue_shift:
        hsv = cv2.cvtColor(patch, cv2.COLOR_BGR2HSV).astype(np.int16)
        lit = hsv[..., 2] > 120
        hsv[..., 0] = np.where(lit, (hsv[..., 0] + hue_shift) % 180, hsv[..., 0])
        patch = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)
    mask = np.zeros((2 * r, 2 * r), np.float32)
    cv2.circle(mask, (r, r), r - 1, 1.0, -1)
    mask = cv2.GaussianBlur(mask, (5, 5), 0)[..., None]
    region = img[dst[1] - r:dst[1] + r, dst[0] - r:dst[0] + r]
    region[:] = (mask * patch + (1 - mask) * region).astype(np.uint8)


def build_light_textures(carla_od_dir: str | Path, out_dir: str | Path = ASSETS) -> list[Path]:
    """Regenerate light_{red,yellow,green,off}.png (BGR PNGs, 4x upscaled) from the carla_od dataset."""
    root, out = Path(carla_od_dir), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def crop(source: tuple[str, tuple[int, int, int, int]]) -> np.ndarray:
        name, (x1, y1, x2, y2) = source
        img = cv2.imread(str(root / "images" / f"{name}.jpg"))
        if img is None:
            raise FileNotFoundError(root / "images" / f"{name}.jpg")
        return img[y1:y2, x1:x2].copy()

    red = crop(RED_SOURCE)
    off = red.copy()
    _move_lamp(off, LAMPS[1], LAMPS[0])  # the unlit middle lamp over the lit top one
    yellow = off.copy()
    _move_lamp(yellow, LAMPS[0], LAMPS[1], hue_shift=0)
    yellow_lamp = red.copy()
    _move_lamp(yellow_lamp, LAMPS[0], LAMPS[1], hue_shift=11)  # orange-red lamp -> amber
    r = LAMP_RADIUS
    cx, cy = LAMPS[1]
    yellow[cy - r:cy + r, cx - r:cx + r] = yellow_lamp[cy - r:cy + r, cx - r:cx + r]
    green = cv2.resize(crop(GREEN_SOURCE), (red.shape[1], red.shape[0]))
    paths = []
    for state, img in (("red", red), ("yellow", yellow), ("green", green), ("off", off)):
        path = out / f"light_{state}.png"
        cv2.imwrite(str(path), cv2.resize(img, None, fx=4, fy=4, interpolation=cv2.INTER_CUBIC))
        paths.append(path)
    return paths


def draw_light_head(state: str, width: int = 60, height: int = 132) -> np.ndarray:
    """A CARLA-like three-lamp head drawn with OpenCV (BGR), for when the shipped PNGs are absent."""
    img = np.full((height, width, 3), (58, 52, 48), np.uint8)
    cv2.rectangle(img, (2, 2), (width - 3, height - 3), (40, 36, 34), 2)
    lit = {"red": 0, "yellow": 1, "green": 2}.get(state)
    colours = ((60, 110, 255), (40, 200, 255), (120, 255, 110))
    r = int(min(width * 0.32, height / 7.5))
    for i in range(3):
        c = (width // 2, int(height * (i + 0.5) / 3))
        cv2.circle(img, c, r, colours[i] if i == lit else (45, 45, 45), -1)
    return img


def load_light_texture(state: str) -> np.ndarray:
    """BGR image of the light head in ``state`` (the shipped CARLA-look PNG, else a drawn one)."""
    img = cv2.imread(str(light_texture_path(state)))
    return img if img is not None else draw_light_head(state)


def load_sign_texture(sign: str) -> np.ndarray:
    """BGRA image of the sign face (transparent around the sign)."""
    img = cv2.imread(str(sign_texture_path(sign)), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"sign texture {sign_texture_path(sign)} is missing")
    if img.shape[2] == 3:
        img = np.dstack([img, np.full(img.shape[:2], 255, np.uint8)])
    return img
