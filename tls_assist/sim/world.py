"""The thin MetaDrive wrapper: one route's map, the lights and signs the test bed places, the ego camera and the
simulator's own signals (red-light wall contact, crashes, out of road, arrival).

Rendering fixes for a CPU-only machine (Mesa llvmpipe through EGL) are applied by :func:`patch_metadrive`: no
MSAA (llvmpipe refuses 16x multisample buffers), no shadow pass, no skybox, no anisotropic filtering on the
terrain and a coarser terrain mesh.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tls_assist.sim import textures
from tls_assist.sim.routes import LightSpec, RouteSpec, SignSpec, light_state

_PATCHED = False

#: where the placed objects go, relative to the stop line / the route, metres
NEAR_HEAD_SIDE = 1.4  # beyond the lane's right edge
FAR_HEAD_ACROSS = 24.0  # far-side head: this far past the stop line along the approach direction
HEAD_BOTTOM = 3.0  # height of the head's lower edge
HEAD_W, HEAD_H = 0.55, 1.2
SIGN_SIDE = 1.2
SIGN_BOTTOM = 1.6
SIGN_SIZE = 0.9


#: GLSL for the placed cards: draws the texture so that it comes out of MetaDrive's filmic tone mapping
#: (Hejl-Burgess-Dawson, in the RGB camera's post pass) with its own pixel values: the inverse of that curve.
CARD_VERT = """#version 120
uniform mat4 p3d_ModelViewProjectionMatrix;
attribute vec4 p3d_Vertex;
attribute vec2 p3d_MultiTexCoord0;
varying vec2 uv;
void main() { gl_Position = p3d_ModelViewProjectionMatrix * p3d_Vertex; uv = p3d_MultiTexCoord0; }
"""
CARD_FRAG = """#version 120
uniform sampler2D p3d_Texture0;
varying vec2 uv;
vec3 inv_tonemap(vec3 y) {
    y = clamp(y, 0.0, 0.995);
    vec3 a = 6.2 * (y - 1.0);
    vec3 b = 1.7 * y - 0.5;
    vec3 c = 0.06 * y;
    vec3 x = (-b - sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a);
    return max(x, 0.0) + 0.004;
}
void main() {
    vec4 t = texture2D(p3d_Texture0, uv);
    if (t.a < 0.5) discard;
    gl_FragColor = vec4(inv_tonemap(t.rgb), 1.0);
}
"""


def patch_metadrive() -> None:
    """Make MetaDrive start headless on llvmpipe; idempotent. Call before the first env is built."""
    global _PATCHED
    if _PATCHED:
        return
    from panda3d.core import loadPrcFileData

    import metadrive.engine.core.engine_core as engine_core
    from metadrive.engine.core.terrain import Terrain

    for line in ("framebuffer-multisample 0", "multisamples 0", "sync-video 0", "audio-library-name null"):
        loadPrcFileData("", line)
    original_init = engine_core.init

    def init_without_msaa(*args: Any, **kwargs: Any) -> Any:
        kwargs["msaa_samples"] = 0
        return original_init(*args, **kwargs)

    engine_core.init = init_without_msaa
    original_mesh = Terrain._generate_mesh_vis_terrain

    def coarse_mesh(self, size, heightfield, attribute_tex, target_triangle_width=10, engine=None):
        return original_mesh(self, size, heightfield, attribute_tex, target_triangle_width=150, engine=engine)

    Terrain._generate_mesh_vis_terrain = coarse_mesh
    original_textures = Terrain._load_mesh_terrain_textures

    def plain_textures(self, engine, anisotropic_degree=16, filter_type=None):
        if filter_type is None:
            return original_textures(self, engine, anisotropic_degree=0)
        return original_textures(self, engine, anisotropic_degree=0, filter_type=filter_type)

    Terrain._load_mesh_terrain_textures = plain_textures
    _PATCHED = True


#: the sky (camera clear colour) as displayed: a CARLA-like blue. On MetaDrive's flat grey (215, 215, 215) the
#: CARLA-trained detector scores our light heads ~0.1; on this blue ~0.8 at 20 m (measured on the same frames).
SKY_RGB = (120, 160, 200)


def inverse_tonemap(rgb: tuple[int, int, int]) -> tuple[float, ...]:
    """Linear colour that MetaDrive's tone mapping shows as ``rgb`` (0-255); the same curve as CARD_FRAG."""
    out = []
    for v in rgb:
        y = min(max(v / 255.0, 0.0), 0.995)
        a, b, c = 6.2 * (y - 1.0), 1.7 * y - 0.5, 0.06 * y
        x = (-b - math.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)
        out.append(max(x, 0.0) + 0.004)
    return tuple(out)


def camera_class():
    """RGBCamera without multisampling (MetaDrive's asks for 16 samples)."""
    import panda3d.core as p3d
    from direct.filter.FilterManager import FilterManager

    from metadrive.component.sensors.rgb_camera import RGBCamera
    from metadrive.constants import CameraTagStateKey, Semantics
    from metadrive.engine.core.terrain import Terrain
    from metadrive.third_party.simplepbr import _load_shader_str

    class SimRGBCamera(RGBCamera):
        BKG_COLOR = (*inverse_tonemap(SKY_RGB), 1.0)

        def _setup_effect(self):
            cam = self.get_cam().node()
            cam.setTagStateKey(CameraTagStateKey.RGB)
            cam.setTagState(Semantics.TERRAIN.label,
                            Terrain.make_render_state(self.engine, "terrain.vert.glsl", "terrain.frag.glsl"))
            self.manager = FilterManager(self.buffer, self.cam)
            fbprops = p3d.FrameBufferProperties()
            fbprops.float_color = True
            fbprops.set_rgba_bits(16, 16, 16, 16)
            fbprops.set_depth_bits(24)
            fbprops.set_multisamples(0)
            self.scene_tex = p3d.Texture()
            self.scene_tex.set_format(p3d.Texture.F_rgba16)
            self.scene_tex.set_component_type(p3d.Texture.T_float)
            self.tonemap_quad = self.manager.render_scene_into(colortex=self.scene_tex, fbprops=fbprops)
            shader = p3d.Shader.make(p3d.Shader.SL_GLSL, vertex=_load_shader_str("post.vert", {}),
                                     fragment=_load_shader_str("tonemap.frag", {}))
            self.tonemap_quad.set_shader(shader)
            self.tonemap_quad.set_shader_input("tex", self.scene_tex)
            self.tonemap_quad.set_shader_input("exposure", 1.0)

    return SimRGBCamera


@dataclass(frozen=True)
class CameraSpec:
    """The ego's front camera: LMDrive's mount (1.3 m forward, 2.3 m up), a narrower field of view than LMDrive's
    100 degrees so that a light 40 m away is visible (f = 831 px at 960 px / 60 deg: a 1.2 m head is 25 px)."""

    width: int = 960
    height: int = 540
    fov_deg: float = 60.0
    forward: float = 1.3
    up: float = 2.3
    rig: str = "front"  # "front": this camera alone; "lmdrive": LMDrive's front 1200x900 + sides 400x300, FOV 100

    @classmethod
    def lmdrive(cls) -> "CameraSpec":
        """LMDrive's rig: front 1200x900 and left/right (yaw -60/+60) 400x300, all FOV 100, one optical centre."""
        return cls(width=1200, height=900, fov_deg=100.0, rig="lmdrive")

    @property
    def focal_px(self) -> float:
        return self.width / (2 * math.tan(math.radians(self.fov_deg) / 2))


@dataclass
class StopLine:
    index: int  # order along the route
    s: float  # metres along the route
    position: np.ndarray  # (x, y)
    heading: float  # approach direction, rad
    lane: Any  # the entry lane (MetaDrive)
    kind: str = "none"  # light | stop | none


@dataclass
class PlacedLight:
    spec: LightSpec
    stop: StopLine
    memory: dict = field(default_factory=dict)
    state: str = "unknown"
    sim_light: Any = None
    cards: list = field(default_factory=list)  # [(node, {state: texture})]


@dataclass
class PlacedSign:
    spec: SignSpec
    s: float
    position: np.ndarray
    limit_kmh: float | None = None


@dataclass
class Signals:
    """The simulator's own signals after one step."""

    red_light: bool = False
    crash_vehicle: bool = False
    crash_object: bool = False
    crash_building: bool = False
    crash_human: bool = False
    crash_sidewalk: bool = False
    out_of_road: bool = False
    arrive_dest: bool = False
    route_completion: float = 0.0


class Route:
    """The route as a polyline with arc length; projection of a point to (s, lateral offset)."""

    def __init__(self, lanes: list[Any], step: float = 1.0) -> None:
        pts, lane_ends = [], []
        for lane in lanes:
            n = max(int(lane.length / step), 1)
            for i in range(n):
                pts.append(np.asarray(lane.position(lane.length * i / n, 0.0), float)[:2])
            lane_ends.append(len(pts))
        pts.append(np.asarray(lanes[-1].position(lanes[-1].length, 0.0), float)[:2])
        self.points = np.array(pts)
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.s[-1])
        self.lanes = lanes
        self.lane_start_s = [0.0] + [float(self.s[i]) for i in lane_ends[:-1]]
        self._last = 0

    def project(self, xy: Any, window: int = 60) -> tuple[float, float, int]:
        """(s, distance to the polyline, index) near the last projection (the ego moves forward)."""
        lo = max(self._last - window, 0)
        hi = min(self._last + window, len(self.points) - 1)
        p = np.asarray(xy, float)[:2]
        seg_a, seg_b = self.points[lo:hi], self.points[lo + 1:hi + 1]
        d = seg_b - seg_a
        t = np.clip(np.einsum("ij,ij->i", p - seg_a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-9), 0, 1)
        proj = seg_a + d * t[:, None]
        dist = np.linalg.norm(proj - p, axis=1)
        k = int(np.argmin(dist))
        self._last = lo + k
        return float(self.s[lo + k] + t[k] * np.linalg.norm(d[k])), float(dist[k]), lo + k

    def point_at(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length)
        i = int(np.searchsorted(self.s, s, side="right") - 1)
        i = min(i, len(self.points) - 2)
        f = (s - self.s[i]) / max(self.s[i + 1] - self.s[i], 1e-9)
        return self.points[i] * (1 - f) + self.points[i + 1] * f

    def heading_at(self, s: float) -> float:
        a, b = self.point_at(s - 0.5), self.point_at(s + 0.5)
        return math.atan2(b[1] - a[1], b[0] - a[0])

    def curvature_ahead(self, s: float, horizon: float) -> float:
        """Largest curvature (1/m) on [s, s + horizon], from heading change over 4 m pieces."""
        best = 0.0
        x = s
        while x < min(s + horizon, self.length - 4):
            dh = self.heading_at(x + 4) - self.heading_at(x)
            dh = math.atan2(math.sin(dh), math.cos(dh))
            best = max(best, abs(dh) / 4.0)
            x += 2.0
        return best


def _right(heading: float) -> np.ndarray:
    return np.array([math.sin(heading), -math.cos(heading)])


class World:
    """One route in MetaDrive. ``render=False`` runs physics only (no camera, ~hundreds of steps/s)."""

    def __init__(self, route: RouteSpec, render: bool = True, camera: CameraSpec | None = None,
                 flat_ground: bool = True) -> None:
        self.spec = route
        self.render = render
        self.flat_ground = flat_ground
        self.camera = camera or CameraSpec()
        self.env: Any = None
        self.t = 0.0
        self.dt = 0.1
        self.lights: list[PlacedLight] = []
        self.signs: list[PlacedSign] = []
        self.stop_lines: list[StopLine] = []

    # --- set-up ----------------------------------------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        cfg: dict[str, Any] = dict(
            map_config={"type": "block_sequence", "config": self.spec.blocks, "lane_num": 1, "lane_width": 3.5,
                        "exit_length": 50},
            start_seed=self.spec.seed, num_scenarios=1, traffic_density=self.spec.traffic_density,
            random_traffic=False, accident_prob=0.0, use_render=False, disable_model_compression=True,
            log_level=logging.ERROR, horizon=None, crash_vehicle_done=False, crash_object_done=False,
            out_of_road_done=True, on_continuous_line_done=False, show_interface=False, show_logo=False, show_fps=False, show_skybox=False,
            random_lane_width=False, random_agent_model=False, preload_models=False,
            vehicle_config={"show_navi_mark": False, "show_line_to_navi_mark": False, "show_dest_mark": False},
        )
        if self.render:
            # MetaDrive's terrain (roads are painted by its splatting shader) costs ~3-5 s per frame on llvmpipe;
            # without it a frame takes ~0.1 s. The ground and the road surfaces are drawn by _draw_ground instead.
            cfg["show_terrain"] = not self.flat_ground
            cfg["multi_thread_render"] = False
            cam = camera_class()
            sensors = {"rgb": (cam, self.camera.width, self.camera.height)}
            if self.camera.rig == "lmdrive":
                sensors.update(rgb_left=(cam, 400, 300), rgb_right=(cam, 400, 300))
            cfg.update(image_observation=True, norm_pixel=False, stack_size=1, window_size=(64, 64), sensors=sensors)
            cfg["vehicle_config"]["image_source"] = "rgb"
        return cfg

    def reset(self) -> None:
        if self.render:
            patch_metadrive()
        from metadrive.envs.metadrive_env import MetaDriveEnv

        self.env = MetaDriveEnv(self.config())
        self.env.reset()
        engine = self.env.engine
        if self.render:
            try:
                engine.pssm.buffer.setActive(False)  # no shadow pass
            except AttributeError:
                pass
            mounts = [("rgb", 0.0, self.camera.width, self.camera.height)]
            if self.camera.rig == "lmdrive":
                mounts += [("rgb_left", 60.0, 400, 300), ("rgb_right", -60.0, 400, 300)]  # panda H > 0 = left
            for name, yaw, w, h in mounts:
                sensor = engine.get_sensor(name)
                fov = self.camera.fov_deg
                sensor.lens.setFov(fov, math.degrees(2 * math.atan(math.tan(math.radians(fov) / 2) * h / w)))
                sensor.track(self.env.agent.origin, (0.0, self.camera.forward, self.camera.up), (yaw, 0.0, 0.0))
        self._build_route()
        if self.render and self.flat_ground:
            self._draw_ground()
        self._place_objects()
        self.t = 0.0
        self._speeds: list[float] = []
        self.update_lights()

    def _build_route(self) -> None:
        nav = self.env.agent.navigation
        graph = self.env.current_map.road_network.graph
        cps = list(nav.checkpoints)
        lanes, owners = [], []
        blocks = self.env.current_map.blocks
        for a, b in zip(cps[:-1], cps[1:]):
            lanes.append(graph[a][b][0])
            owner = next((blk for blk in blocks if b in blk.block_network.graph.get(a, {})), None)
            owners.append(owner)
        self.route = Route(lanes)
        self.stop_lines = []
        for k in range(len(lanes) - 1):
            nxt, cur = owners[k + 1], owners[k]
            if nxt is not None and nxt is not cur and getattr(nxt, "ID", "") in ("X", "T"):
                lane = lanes[k]
                s = self.route.lane_start_s[k] + lane.length
                pos = np.asarray(lane.position(lane.length, 0.0), float)[:2]
                self.stop_lines.append(StopLine(len(self.stop_lines), s, pos, lane.heading_theta_at(lane.length), lane))

    def _place_objects(self) -> None:
        engine = self.env.engine
        self.lights, self.signs = [], []
        for spec in self.spec.lights:
            if spec.intersection >= len(self.stop_lines):
                raise ValueError(f"route {self.spec.name}: no intersection #{spec.intersection} on the route "
                                 f"({len(self.stop_lines)} found)")
            stop = self.stop_lines[spec.intersection]
            stop.kind = "light"
            from metadrive.component.traffic_light.base_traffic_light import BaseTrafficLight

            wall = stop.position - 0.3 * np.array([math.cos(stop.heading), math.sin(stop.heading)])
            sim_light = engine.spawn_object(BaseTrafficLight, lane=stop.lane, position=wall, show_model=False,
                                            force_spawn=True)
            placed = PlacedLight(spec, stop, sim_light=sim_light)
            if self.render:
                self._light_cards(placed)
            self.lights.append(placed)
        for spec in self.spec.signs:
            if spec.kind == "stop":
                stop = self.stop_lines[spec.intersection]
                stop.kind = "stop"
                s = stop.s - 1.0
            else:
                s = float(spec.s)
            pos = self.route.point_at(s)
            self.signs.append(PlacedSign(spec, s, pos, spec.limit_kmh))
            if self.render:
                self._sign_card(spec.kind, s)
        self.signs.sort(key=lambda x: x.s)

    def _draw_ground(self) -> None:
        """A flat grass plane and every lane of the map as a flat asphalt strip with its centre/edge lines."""
        from panda3d.core import Geom, GeomNode, GeomTriangles, GeomVertexData, GeomVertexFormat, GeomVertexWriter

        render = self.env.engine.render

        def strips(name: str, quads: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], z: float,
                   rgb: tuple[int, int, int]) -> None:
            vdata = GeomVertexData(name, GeomVertexFormat.get_v3(), Geom.UH_static)
            vw = GeomVertexWriter(vdata, "vertex")
            tris = GeomTriangles(Geom.UH_static)
            for i, (a, b, c, d) in enumerate(quads):
                for p in (a, b, c, d):
                    vw.addData3(float(p[0]), float(p[1]), z)
                k = 4 * i
                tris.addVertices(k, k + 1, k + 2)
                tris.addVertices(k, k + 2, k + 3)
            geom = Geom(vdata)
            geom.addPrimitive(tris)
            node = GeomNode(name)
            node.addGeom(geom)
            np_ = render.attachNewNode(node)
            np_.setShaderOff(1)
            np_.setLightOff(1)
            np_.setTwoSided(True)
            np_.setColor(*inverse_tonemap(rgb), 1.0)
            self._ground_nodes.append(np_)

        self._ground_nodes: list = []
        c = self.route.points.mean(axis=0)
        big = 1500.0
        strips("grass", [(c + (-big, -big), c + (big, -big), c + (big, big), c + (-big, big))], -0.05, (92, 112, 72))
        road, lines, centre = [], [], []
        graph = self.env.current_map.road_network.graph
        for a in graph:
            for b in graph[a]:
                for lane in graph[a][b]:
                    n = max(int(lane.length / 2.0), 1)
                    w = lane.width_at(0) / 2
                    for i in range(n):
                        s0, s1 = lane.length * i / n, lane.length * (i + 1) / n
                        road.append((np.asarray(lane.position(s0, -w))[:2], np.asarray(lane.position(s1, -w))[:2],
                                     np.asarray(lane.position(s1, w))[:2], np.asarray(lane.position(s0, w))[:2]))
                        for lat, out in ((w - 0.1, lines), (-w + 0.1, centre)):
                            out.append((np.asarray(lane.position(s0, lat - 0.07))[:2],
                                        np.asarray(lane.position(s1, lat - 0.07))[:2],
                                        np.asarray(lane.position(s1, lat + 0.07))[:2],
                                        np.asarray(lane.position(s0, lat + 0.07))[:2]))
        strips("road", road, 0.0, (72, 72, 76))
        strips("lines", lines, 0.01, (200, 200, 190))
        strips("centre", centre, 0.012, (190, 160, 60))

    # --- cards (rendered objects) ------------------------------------------------------------------------------
    def _texture(self, path: str) -> Any:
        from panda3d.core import Filename, SamplerState

        tex = self.env.engine.loader.loadTexture(Filename.from_os_specific(path))
        tex.setMinfilter(SamplerState.FT_linear_mipmap_linear)
        tex.setMagfilter(SamplerState.FT_linear)
        return tex

    def _card_shader(self) -> Any:
        if getattr(self, "_shader", None) is None:
            from panda3d.core import Shader

            self._shader = Shader.make(Shader.SL_GLSL, vertex=CARD_VERT, fragment=CARD_FRAG)
        return self._shader

    def _card(self, name: str, width: float, height: float, xy: np.ndarray, bottom: float, facing: float,
              texture: Any = None, colour: tuple[float, float, float, float] | None = None,
              alpha: bool = False) -> Any:
        """A flat quad standing at ``xy`` (its bottom edge ``bottom`` m up), its face towards ``facing`` + pi."""
        from panda3d.core import CardMaker, TransparencyAttrib

        cm = CardMaker(name)
        cm.setFrame(-width / 2, width / 2, 0, height)
        node = self.env.engine.render.attachNewNode(cm.generate())
        node.setPos(float(xy[0]), float(xy[1]), bottom)
        node.setH(math.degrees(facing) - 90.0)  # the card's front (-Y) faces the approaching ego
        node.setLightOff(1)
        if texture is not None:
            node.setTexture(texture, 1)
            node.setShader(self._card_shader(), 2)
        else:
            node.setShaderOff(1)
        if colour is not None:
            node.setColor(*colour)
        if alpha:
            node.setTransparency(TransparencyAttrib.M_alpha)
        return node

    def _light_cards(self, placed: PlacedLight) -> None:
        stop = placed.stop
        if not hasattr(self, "_light_tex"):
            self._light_tex = {state: self._texture(str(textures.light_texture_path(state)))
                               for state in textures.LIGHT_STATES}
        h = stop.heading
        fwd = np.array([math.cos(h), math.sin(h)])
        side = 3.5 / 2 + NEAR_HEAD_SIDE
        for i, base in enumerate((stop.position + side * _right(h),
                                  stop.position + FAR_HEAD_ACROSS * fwd + side * _right(h))):
            pole = self._card(f"pole{i}", 0.15, HEAD_BOTTOM + 0.2, base + 0.05 * fwd, 0.0, h,
                              colour=(0.25, 0.25, 0.27, 1.0))
            head = self._card(f"head{i}", HEAD_W, HEAD_H, base, HEAD_BOTTOM, h, texture=self._light_tex["off"])
            placed.cards.extend([pole, head])

    def _sign_card(self, kind: str, s: float) -> None:
        h = self.route.heading_at(s)
        base = self.route.point_at(s) + (3.5 / 2 + SIGN_SIDE) * _right(h)
        self._card("signpole", 0.08, SIGN_BOTTOM + 0.1, base + 0.05 * np.array([math.cos(h), math.sin(h)]), 0.0, h,
                   colour=(0.55, 0.55, 0.58, 1.0))
        tex = self._texture(str(textures.sign_texture_path(kind)))
        img = textures.load_sign_texture(kind)
        w = SIGN_SIZE * img.shape[1] / img.shape[0]
        self._card(f"sign_{kind}", w, SIGN_SIZE, base, SIGN_BOTTOM, h, texture=tex, alpha=True)

    # --- per step ----------------------------------------------------------------------------------------------
    def ego_s(self) -> tuple[float, float]:
        s, off, _ = self.route.project(self.env.agent.position)
        return s, off

    def update_lights(self) -> None:
        s, _ = self.ego_s()
        for light in self.lights:
            dist = light.stop.s - s
            light.memory["distance"] = dist if dist >= -2 else None
            state = light_state(light.spec, self.t, light.memory)
            if state != light.state:
                light.state = state
                getattr(light.sim_light, f"set_{state}")()
                for node in light.cards[1::2]:
                    node.setTexture(self._light_tex[state], 1)

    def step(self, steer: float, pedal: float) -> Signals:
        _, _, terminated, truncated, info = self.env.step([steer, pedal])
        self.t += self.dt
        agent = self.env.agent
        sig = Signals(red_light=bool(agent.red_light), crash_vehicle=bool(agent.crash_vehicle),
                      crash_object=bool(agent.crash_object), crash_building=bool(agent.crash_building),
                      crash_human=bool(agent.crash_human), crash_sidewalk=bool(agent.crash_sidewalk),
                      out_of_road=bool(info.get("out_of_road", False)), arrive_dest=bool(info.get("arrive_dest", False)),
                      route_completion=float(info.get("route_completion", 0.0)))
        self._sample_speed()
        self.update_lights()
        return sig

    def frame(self, name: str = "rgb") -> np.ndarray:
        """A camera image, RGB uint8 (H x W x 3): ``rgb`` (front), ``rgb_left``, ``rgb_right`` (LMDrive rig)."""
        img = self.env.engine.get_sensor(name).get_rgb_array_cpu()
        return np.ascontiguousarray(img[..., ::-1])  # the buffer is BGR

    def set_camera_active(self, active: bool) -> None:
        """Switch the camera buffers' rendering on or off for the next steps (off: physics only, ~100x faster)."""
        if not self.render:
            return
        for name in (("rgb", "rgb_left", "rgb_right") if self.camera.rig == "lmdrive" else ("rgb",)):
            sensor = self.env.engine.get_sensor(name)
            sensor.buffer.setActive(active)
            manager = getattr(sensor, "manager", None)
            for buf in getattr(manager, "buffers", []) if manager is not None else []:
                buf.setActive(active)

    def side_frames(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        if self.camera.rig != "lmdrive":
            return None, None
        return self.frame("rgb_left"), self.frame("rgb_right")

    @property
    def speed(self) -> float:
        """Forward speed in m/s, averaged over the last 0.5 s: a braked car standing still rocks on its springs
        (MetaDrive's ``speed`` then jitters around 0.2 m/s), which the signed average cancels."""
        return max(0.0, float(np.mean(self._speeds))) if self._speeds else 0.0

    def _sample_speed(self) -> None:
        agent = self.env.agent
        v = np.asarray(agent.velocity, float)[:2]  # m/s
        h = agent.heading_theta
        self._speeds.append(float(v[0] * math.cos(h) + v[1] * math.sin(h)))
        del self._speeds[:-5]

    @property
    def position(self) -> tuple[float, float]:
        p = self.env.agent.position
        return float(p[0]), float(p[1])

    @property
    def heading(self) -> float:
        return float(self.env.agent.heading_theta)

    def next_stop_line(self, s: float) -> StopLine | None:
        for stop in self.stop_lines:
            if stop.s - s > -1.0:
                return stop
        return None

    def lead_gap(self, s: float, horizon: float = 60.0) -> float | None:
        """Distance along the route to the nearest other vehicle on it ahead (bumper to bumper, roughly)."""
        from metadrive.component.vehicle.base_vehicle import BaseVehicle

        ego = self.env.agent
        best = None
        for obj in self.env.engine.get_objects(lambda o: isinstance(o, BaseVehicle)).values():
            if obj is ego:
                continue
            p = np.asarray(obj.position, float)[:2]
            d = np.linalg.norm(self.route.points - p, axis=1)
            k = int(np.argmin(d))
            if d[k] > 2.5:
                continue
            gap = float(self.route.s[k]) - s - 4.5
            if -2.0 < gap < horizon and (best is None or gap < best):
                best = gap
        return best

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None


def render_smoke_test() -> tuple[tuple[int, ...], float]:
    """Build a tiny rendered scene and return (frame shape, mean pixel)."""
    from tls_assist.sim.routes import get_route

    world = World(get_route("tiny-1"), render=True, camera=CameraSpec(320, 180))
    try:
        world.reset()
        world.step(0.0, 0.0)
        img = world.frame()
        return img.shape, float(img.mean())
    finally:
        world.close()


def place_ego(world: World, s: float) -> None:
    """Put the ego, standing, at ``s`` along the route, facing along it (for probes of what the camera sees)."""
    agent = world.env.agent
    p = world.route.point_at(s)
    agent.set_position((float(p[0]), float(p[1])))
    agent.set_heading_theta(world.route.heading_at(s))
    agent.set_velocity((0.0, 0.0))
    world.route._last = int(np.searchsorted(world.route.s, s))
