"""The camera rig as CARLA leaderboard sensor specs, and merging it into another agent's ``sensors()``.

LMDrive and BEVDriver already mount the rig (``rgb_front`` 1200x900, ``rgb_left``/``rgb_right`` 400x300 at yaw
-/+60, FOV 100, all at x=1.3, z=2.3), so for them nothing is added. For another agent, a camera that matches a
view's geometry (type, position, yaw, FOV, size) is reused whatever its id; a missing one is added under the id
``tls_assist_<view>`` and stripped from ``input_data`` before the wrapped agent sees it. The leaderboard allows at
most 4 RGB cameras (``SENSORS_LIMITS`` of leaderboard 1.0): the front view is added first, then the sides while
room is left; a side that does not fit is simply missing (the pipeline falls back to the front view).

Python 3.7 syntax, standard library + numpy.
"""

import numpy as np

DEFAULT_POSITION = (1.3, 0.0, 2.3)
DEFAULT_RIG = {
    "front": {"yaw": 0.0, "fov": 100.0, "width": 1200, "height": 900},
    "left": {"yaw": -60.0, "fov": 100.0, "width": 400, "height": 300},
    "right": {"yaw": 60.0, "fov": 100.0, "width": 400, "height": 300},
}
VIEWS = ("front", "left", "right")
RGB_CAMERA = "sensor.camera.rgb"
RGB_CAMERA_LIMIT = 4
ADDED_PREFIX = "tls_assist_"
_POS_TOL = 0.05
_ANGLE_TOL = 0.5


def camera_spec(view, rig=None, position=DEFAULT_POSITION, sensor_id=None):
    """The leaderboard sensor dict of one rig view."""
    cam = dict(DEFAULT_RIG[view])
    cam.update((rig or {}).get(view, {}))
    x, y, z = (float(v) for v in position)
    return {"type": RGB_CAMERA, "x": x, "y": y, "z": z, "roll": 0.0, "pitch": 0.0, "yaw": float(cam["yaw"]),
            "width": int(cam["width"]), "height": int(cam["height"]), "fov": float(cam["fov"]),
            "id": sensor_id or ADDED_PREFIX + view}


def _close(a, b, tol):
    try:
        return abs(float(a) - float(b)) <= tol
    except (TypeError, ValueError):
        return False


def matches(sensor, spec):
    """True when ``sensor`` delivers exactly the view ``spec`` describes (its id does not matter)."""
    if sensor.get("type") != RGB_CAMERA:
        return False
    for key in ("x", "y", "z"):
        if not _close(sensor.get(key, 0.0), spec[key], _POS_TOL):
            return False
    for key in ("roll", "pitch", "yaw"):
        if not _close(sensor.get(key, 0.0), spec[key], _ANGLE_TOL):
            return False
    if not _close(sensor.get("fov", 90.0), spec["fov"], _ANGLE_TOL):  # CARLA's default FOV is 90
        return False
    return int(sensor.get("width", 800)) == spec["width"] and int(sensor.get("height", 600)) == spec["height"]


class SensorPlan(object):
    """``sensors``: the merged list; ``ids``: view -> sensor id used for it; ``added``: ids this wrapper added
    (stripped from input_data); ``missing``: views that could not be mounted; ``notes``: what was done."""

    def __init__(self, sensors, ids, added, missing, notes):
        self.sensors, self.ids, self.added, self.missing, self.notes = sensors, ids, added, missing, notes


def merge_sensors(sensors, rig=None, position=DEFAULT_POSITION, views=VIEWS, limit=RGB_CAMERA_LIMIT):
    """Add the rig's cameras to ``sensors`` (a list of leaderboard sensor dicts) where missing."""
    merged = [dict(s) for s in (sensors or [])]
    ids, added, missing, notes = {}, [], [], []
    used_ids = set(s.get("id") for s in merged)
    for view in views:
        spec = camera_spec(view, rig, position)
        found = [s["id"] for s in merged if matches(s, spec)]
        if found:
            ids[view] = found[0]
            continue
        cameras = sum(1 for s in merged if s.get("type") == RGB_CAMERA)
        if cameras >= limit:
            missing.append(view)
            notes.append("%s camera not added: the agent already mounts %d RGB cameras (limit %d)"
                         % (view, cameras, limit))
            continue
        sensor_id = spec["id"]
        while sensor_id in used_ids:
            sensor_id += "_"
        spec["id"] = sensor_id
        used_ids.add(sensor_id)
        merged.append(spec)
        ids[view] = sensor_id
        added.append(sensor_id)
        notes.append("%s camera added as %r" % (view, sensor_id))
    return SensorPlan(merged, ids, added, missing, notes)


def view_array(input_data, sensor_id, spec=None):
    """The H x W x 4 BGRA array of one camera from leaderboard ``input_data`` ({id: (frame, data)}), or None when
    absent or unusable. A flat buffer (``carla.Image.raw_data``) is reshaped with the spec's size."""
    item = input_data.get(sensor_id) if sensor_id else None
    if item is None:
        return None
    data = item[1] if isinstance(item, tuple) and len(item) == 2 else item
    if hasattr(data, "raw_data") and hasattr(data, "height"):  # a carla.Image
        try:
            data = np.frombuffer(data.raw_data, dtype=np.uint8).reshape(data.height, data.width, 4)
        except (ValueError, TypeError):
            return None
    if isinstance(data, (bytes, bytearray, memoryview)):
        data = np.frombuffer(data, dtype=np.uint8)
    if not isinstance(data, np.ndarray):
        return None
    if data.ndim == 1 and spec is not None and data.size == spec["width"] * spec["height"] * 4:
        data = data.reshape(spec["height"], spec["width"], 4)
    return data


def frame_id(input_data, sensor_id):
    item = input_data.get(sensor_id) if sensor_id else None
    if isinstance(item, tuple) and len(item) == 2:
        try:
            return int(item[0])
        except (TypeError, ValueError):
            return -1
    return -1
