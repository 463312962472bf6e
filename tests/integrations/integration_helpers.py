"""Shared builders for the integration tests: scripted detectors, three-view rig frames made from the recorded
CARLA frames, a service on a free port, and small leaderboard agent files."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from tls_assist.integrations.service import ServiceState, make_server
from tls_assist.types import Detection

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "carla"
CLASSES = ("red", "yellow", "green", "off", "stop", "yield", "speed_30", "speed_60", "speed_90")


def light(cls: str, x: float, conf: float = 0.9) -> Detection:
    return Detection(cls, conf, (x, 100, x + 10, 125))


def sign(cls: str, x: float = 600, conf: float = 0.9) -> Detection:
    return Detection(cls, conf, (x, 100, x + 30, 140))


class ScriptedDetector:
    """``detect`` returns ``script(call_index)`` (a function) or the next list of a script; counts calls."""

    class_names = CLASSES

    def __init__(self, script=None, delay_s: float = 0.0, fail: bool = False):
        self.script = script if callable(script) else list(script or [])
        self.delay_s = delay_s
        self.fail = fail
        self.calls = 0
        self.shapes: list[tuple[int, ...]] = []

    def detect(self, image):
        assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
        index = self.calls
        self.calls += 1
        self.shapes.append(image.shape)
        if self.delay_s:
            time.sleep(self.delay_s)
        if self.fail:
            raise RuntimeError("detector exploded")
        if callable(self.script):
            return list(self.script(index))
        return list(self.script.pop(0)) if self.script else []


def detectors(detector) -> dict:
    return {"lights": detector, "signs": detector}


def always(*found: Detection) -> ScriptedDetector:
    return ScriptedDetector(lambda i: found)


def example_paths() -> list[Path]:
    paths = sorted(EXAMPLES.glob("*.jpg"))
    assert paths, f"recorded CARLA frames missing from {EXAMPLES}"
    return paths


def rig_views(path: Path) -> dict[str, np.ndarray]:
    """BGR views of the LMDrive rig from one recorded 640x380 frame: front 1200x900, sides 400x300 (crops)."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, path
    h, w = image.shape[:2]
    return {
        "front": cv2.resize(image, (1200, 900), interpolation=cv2.INTER_LINEAR),
        "left": cv2.resize(image[:, : w // 2], (400, 300), interpolation=cv2.INTER_AREA),
        "right": cv2.resize(image[:, w // 2:], (400, 300), interpolation=cv2.INTER_AREA),
    }


def bgra(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2BGRA)


def rgb(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def leaderboard_input(path: Path, frame: int, ids=None, extra=None) -> dict:
    """``input_data`` as the leaderboard hands it: {id: (frame, BGRA array)} plus other sensors."""
    ids = ids or {"front": "rgb_front", "left": "rgb_left", "right": "rgb_right"}
    views = rig_views(path)
    data = {ids[v]: (frame, bgra(views[v])) for v in ids}
    data["speed"] = (frame, {"speed": 3.0})
    data.update(extra or {})
    return data


@contextmanager
def running_service(detector=None, **state_args):
    """A ServiceState on a free port in a thread; yields (address, state)."""
    state = ServiceState(detectors=detectors(detector) if detector is not None else None, **state_args)
    server = make_server(state, "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield "127.0.0.1:%d" % server.server_address[1], state
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


def write_agent(folder: Path, name: str, source: str) -> Path:
    path = folder / f"{name}.py"
    path.write_text(source)
    return path
