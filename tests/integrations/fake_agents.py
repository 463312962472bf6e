"""Sources of small leaderboard agents written to a temporary folder and wrapped by TlsAssistAgent. They follow
the real agents where it matters: LMDrive's notice rule (a notice is (re)inserted when its non-empty string
changes), BEVDriver's ``text_input = [curr_instruction]`` and ``net(input_data)`` call, the leaderboard's
``(frame, data)`` input tuples and ``carla.VehicleControl`` controls."""

from __future__ import annotations

from pathlib import Path

from integration_helpers import write_agent

_CAMERA = """{{"type": "sensor.camera.rgb", "x": 1.3, "y": 0.0, "z": 2.3, "roll": 0.0, "pitch": 0.0,
              "yaw": {yaw}, "width": {w}, "height": {h}, "fov": 100, "id": "{id}"}}"""
RIG_SENSORS = "[" + ",\n".join([
    _CAMERA.format(yaw=0.0, w=1200, h=900, id="rgb_front"),
    _CAMERA.format(yaw=-60.0, w=400, h=300, id="rgb_left"),
    _CAMERA.format(yaw=60.0, w=400, h=300, id="rgb_right"),
    """{"type": "sensor.camera.rgb", "x": -1.3, "y": 0.0, "z": 2.3, "roll": 0.0, "pitch": 0.0, "yaw": 180.0,
        "width": 400, "height": 300, "fov": 100, "id": "rgb_rear"}""",
    """{"type": "sensor.lidar.ray_cast", "x": 1.3, "y": 0.0, "z": 2.5, "roll": 0.0, "pitch": 0.0, "yaw": -90.0,
        "id": "lidar"}""",
    """{"type": "sensor.speedometer", "reading_frequency": 20, "id": "speed"}""",
]) + "]"

GENERIC = '''
import carla
from tls_assist.integrations.agent import AutonomousAgent, Track

def get_entry_point():
    return "PlainAgent"

class PlainAgent(AutonomousAgent):
    def setup(self, path_to_conf_file):
        self.track = Track.SENSORS
        self.conf = path_to_conf_file
        self.seen_keys = []
        self.notices = []
        self.hooked = []
        self.plans = 0
        self.destroyed = False

    def sensors(self):
        return [
            {"type": "sensor.camera.rgb", "x": 1.5, "y": 0.0, "z": 2.4, "roll": 0.0, "pitch": 0.0, "yaw": 0.0,
             "width": 800, "height": 600, "fov": 90, "id": "Center"},
            {"type": "sensor.lidar.ray_cast", "x": 1.3, "y": 0.0, "z": 2.5, "roll": 0.0, "pitch": 0.0,
             "yaw": -90.0, "id": "LIDAR"},
        ]

    def on_tls_assist_notice(self, message, notice):
        self.hooked.append((message, notice.light, notice.sign, notice.ok))

    def set_global_plan(self, gps, world):
        self.plans += 1
        self._global_plan = list(gps)
        self._global_plan_world_coord = list(world)

    def run_step(self, input_data, timestamp):
        self.seen_keys.append(sorted(input_data))
        self.notices.append(input_data.get("tls_assist_notice"))
        control = carla.VehicleControl()
        control.throttle = 0.5
        return control

    def destroy(self):
        self.destroyed = True
'''

LMDRIVE = '''
import carla
import cv2
from tls_assist.integrations.agent import AutonomousAgent, Track

def get_entry_point():
    return "LMDriveAgent"

class InstructionPlanner(object):
    """The simulator's planner: ground-truth light notices."""
    def __init__(self, name):
        self.name = name
    def traffic_notice(self, tick_data):
        return "GROUND TRUTH red light"
    def pos2notice(self, scenarios, tick_data):
        return ""

class LMDriveAgent(AutonomousAgent):
    def setup(self, path_to_conf_file):
        self.track = Track.SENSORS
        self.agent_use_notice = True
        self.initialized = False
        self.step = -1
        self.curr_notice = ""
        self.insertions = []
        self.tick_shapes = []

    def _init(self):
        self._instruction_planner = InstructionPlanner(self.scenario_cofing_name)
        self.initialized = True

    def sensors(self):
        return ''' + RIG_SENSORS + '''

    def tick(self, input_data):
        out = {}
        for key in ("rgb_front", "rgb_left", "rgb_right"):
            out[key] = cv2.cvtColor(input_data[key][1][:, :, :3], cv2.COLOR_BGR2RGB)
        self.tick_shapes.append(sorted(input_data))
        return out

    def run_step(self, input_data, timestamp):
        if not self.initialized:
            self._init()
        self.step += 1
        tick_data = self.tick(input_data)
        last_notice = self._instruction_planner.pos2notice(self.sampled_scenarios, tick_data)
        last_traffic_light_notice = self._instruction_planner.traffic_notice(tick_data)
        if last_notice == "":
            last_notice = last_traffic_light_notice
        if last_notice != "" and last_notice != self.curr_notice:
            self.curr_notice = last_notice
            self.insertions.append((self.step, last_notice))
        return carla.VehicleControl()
'''

BEVDRIVER = '''
import carla
from tls_assist.integrations.agent import AutonomousAgent, Track

def get_entry_point():
    return "BEVDriverAgent"

class Planner(object):
    def traffic_notice(self, tick_data):
        return "GROUND TRUTH"
    def pos2notice(self, scenarios, tick_data):
        return ""

class Net(object):
    max_txt_len = 64
    def __init__(self):
        self.calls = []
        self.encoded = 0
    def visual_encoder(self, input_data):
        self.encoded += 1
        return "embeds"
    def __call__(self, input_data, inference_mode=False, image_embeds=None):
        self.calls.append(list(input_data["text_input"]))
        return "waypoints", "is_end"

class BEVDriverAgent(AutonomousAgent):
    def setup(self, path_to_conf_file):
        self.track = Track.SENSORS
        self.net = Net()
        self.curr_instruction = INSTRUCTION
        self.initialized = False
        self.notices = []

    def _init(self):
        self._instruction_planner = Planner()
        self.initialized = True

    def sensors(self):
        return ''' + RIG_SENSORS + '''

    def run_step(self, input_data, timestamp):
        if not self.initialized:
            self._init()
        tick_data = {"rgb_front": input_data["rgb_front"][1]}
        self.notices.append(self._instruction_planner.traffic_notice(tick_data))
        data = {}
        data["text_input"] = [self.curr_instruction]
        self.net.visual_encoder(data)
        self.net(data, inference_mode=True, image_embeds=None)
        return carla.VehicleControl()
'''


INSTRUCTION = "Turn left at the next intersection."


def write(folder: Path, kind: str, instruction: str = INSTRUCTION) -> Path:
    source = {"generic": GENERIC, "lmdrive": LMDRIVE, "bevdriver": BEVDRIVER}[kind]
    source = source.replace("INSTRUCTION", repr(instruction))
    return write_agent(folder, f"{kind}_agent_{abs(hash(str(folder))) % 10**8}", source)
