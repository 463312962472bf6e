"""Stitching geometry: points land where the rotation predicts, and the seams are invisible."""

import functools
import math

import numpy as np
import pytest
from preprocessing_scenes import centroid, direction, dot_world, pattern_world, render_panorama, render_rig

from tls_assist.config import PreprocessingConfig
from tls_assist.preprocessing import GeometricStitcher
from tls_assist.preprocessing.rig import VIEW_NAMES

F_FRONT = 1200 / (2 * math.tan(math.radians(50)))  # 503.46 px: the panorama keeps the front camera's scale


def predicted(projection, azimuth_deg, elevation_deg, width=1280, horizon=450):
    """Where a direction must land, from the projection's definition alone (independent of the stitcher)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    if projection == "cylindrical":
        return width / 2 + F_FRONT * az, horizon - F_FRONT * math.tan(el)
    return width / 2 + F_FRONT * math.tan(az), horizon - F_FRONT * math.tan(el) / math.cos(az)


@functools.cache
def rig_stitcher(projection="cylindrical"):
    """One stitcher per projection for the tests that only read it (building the maps takes ~0.3 s)."""
    return GeometricStitcher(PreprocessingConfig(projection=projection))


@pytest.fixture(params=["cylindrical", "planar"])
def stitcher(request):
    return rig_stitcher(request.param)


def stitch(stitcher, world, sizes=None):
    cams = stitcher.cameras if sizes is None else {
        n: stitcher.cameras[n].resized(w, h) for n, (h, w) in zip(VIEW_NAMES, sizes)
    }
    views = render_rig(cams, world)
    pano, reason = stitcher.stitch(views["front"], views["left"], views["right"])
    assert reason == "" and pano.shape == (720, 1280, 3) and pano.dtype == np.uint8
    return pano


# (projection, azimuth, elevation, view that must supply the dot); planar shows only |azimuth| < 51.8 deg
DOTS = [
    ("cylindrical", -55.0, 5.0, "left"),
    ("cylindrical", -35.0, -10.0, "left"),
    ("cylindrical", 0.0, 0.0, "front"),
    ("cylindrical", 12.0, 20.0, "front"),
    ("cylindrical", -27.0, -8.0, "front"),
    ("cylindrical", 33.0, 8.0, "right"),
    ("cylindrical", 62.0, -15.0, "right"),
    ("planar", -45.0, 5.0, "left"),
    ("planar", -33.0, -12.0, "left"),
    ("planar", 10.0, -20.0, "front"),
    ("planar", 27.0, 10.0, "front"),
    ("planar", 34.0, 3.0, "right"),
    ("planar", 46.0, -6.0, "right"),
]


@pytest.mark.parametrize("projection, azimuth, elevation, view", DOTS)
def test_dot_lands_where_the_rotation_predicts(projection, azimuth, elevation, view):
    st = rig_stitcher(projection)
    u, v = predicted(projection, azimuth, elevation)
    assert st.locate(u, v)[0] == view  # the dot really comes from the view this row means to test
    pano = stitch(st, dot_world(direction(azimuth, elevation)))
    cu, cv = centroid(pano)
    assert math.hypot(cu - u, cv - v) <= 1.5, f"dot at ({cu:.2f}, {cv:.2f}), predicted ({u:.2f}, {v:.2f})"


@pytest.mark.parametrize("projection", ["cylindrical", "planar"])
def test_panorama_point_matches_the_prediction(projection):
    st = rig_stitcher(projection)
    for az, el in [(-40, 10), (0, 0), (25, -15)]:
        np.testing.assert_allclose(st.panorama_point(direction(az, el)), predicted(projection, az, el), atol=1e-9)


def test_front_view_keeps_its_scale_and_position_on_the_horizon(stitcher):
    # the front camera's optical axis sits at (width / 2, horizon_row), 1 px of front image = 1 px of panorama there
    assert stitcher.locate(640.0, 450.0) == ("front", 600.0, 450.0)
    view, x, y = stitcher.locate(650.0, 450.0)
    assert view == "front" and x == pytest.approx(610.0, abs=0.01)


@pytest.mark.parametrize("sign, view", [(-1, "left"), (1, "right")])
def test_seams_lie_at_the_angular_midpoint(stitcher, sign, view):
    # the axes are 60 deg apart, so the seam is at azimuth +-30 deg
    az = math.radians(30.0)
    seam = 640 + sign * F_FRONT * (az if stitcher.projection == "cylindrical" else math.tan(az))
    assert stitcher.locate(seam - sign * 1.0, 450.0)[0] == "front"
    assert stitcher.locate(seam + sign * 1.0, 450.0)[0] == view


def test_stitched_scene_matches_the_scene_rendered_into_the_panorama(stitcher):
    pano = stitch(stitcher, pattern_world).astype(np.int16)
    truth = render_panorama(stitcher, pattern_world).astype(np.int16)
    covered = pano.any(axis=-1)
    # only corners no camera sees stay black (cylindrical: the top edge near the seams)
    assert covered.mean() > 0.97
    assert covered[100:620, :].all()
    diff = np.abs(pano - truth)[covered]
    assert diff.mean() < 1.0 and np.percentile(diff, 99.9) <= 4, (diff.mean(), np.percentile(diff, 99.9))


def test_no_step_at_the_seams(stitcher):
    pano = stitch(stitcher, pattern_world).astype(np.int16)
    truth = render_panorama(stitcher, pattern_world).astype(np.int16)
    for sign in (-1, 1):
        az = math.radians(30.0)
        seam = int(640 + sign * F_FRONT * (az if stitcher.projection == "cylindrical" else math.tan(az)))
        band = slice(seam - 3, seam + 4)
        rows = slice(100, 620)
        assert np.abs(pano[rows, band] - truth[rows, band]).max() <= 3
        # the jump across the seam is no bigger than the scene's own change between neighbouring columns
        jump = np.abs(np.diff(pano[rows, band], axis=1)).max()
        assert jump <= np.abs(np.diff(truth[rows, band], axis=1)).max() + 3


def test_pixels_no_view_sees_are_black():
    st = GeometricStitcher(PreprocessingConfig())
    u = 640 + F_FRONT * math.radians(30.0)  # top row at the seam: outside both neighbours' vertical FOV
    assert st.locate(u, 0.5) is None
    pano = stitch(st, lambda unit: np.full(unit.shape, 200.0))
    assert not pano[0, int(u)].any()
    assert (pano[360, :] == 200).all()


@pytest.mark.parametrize(
    "sizes",
    [
        ((150, 200), (900, 1200), (150, 200)),  # half-size side views
        ((300, 400), (450, 600), (300, 400)),  # half-size front view
        ((600, 800), (900, 1200), (600, 800)),  # double-size side views
    ],
)
@pytest.mark.parametrize("azimuth, elevation", [(-50.0, 6.0), (8.0, -5.0), (45.0, 4.0)])
def test_rescaled_views_keep_the_geometry(sizes, azimuth, elevation):
    st = GeometricStitcher(PreprocessingConfig())
    pano = stitch(st, dot_world(direction(azimuth, elevation), sigma_rad=0.015), sizes)
    u, v = predicted("cylindrical", azimuth, elevation)
    cu, cv = centroid(pano)
    assert math.hypot(cu - u, cv - v) <= 1.5


def test_maps_for_a_new_size_are_built_once_and_cached():
    st = GeometricStitcher(PreprocessingConfig())
    assert st.cached_sizes == (st.rig_sizes,)
    small = {"left": np.full((150, 200, 3), 50, np.uint8), "front": np.full((900, 1200, 3), 50, np.uint8),
             "right": np.full((150, 200, 3), 50, np.uint8)}
    for _ in range(3):
        st.stitch(small["front"], small["left"], small["right"])
    assert st.cached_sizes == (st.rig_sizes, ((150, 200), (900, 1200), (150, 200)))


@pytest.mark.parametrize(
    "name, shape, message",
    [
        ("left", (200, 400, 3), "left view is 400x200 but the rig's left camera is 400x300"),
        ("front", (720, 1280, 3), "front view is 1280x720 but the rig's front camera is 1200x900"),
        ("right", (300, 400, 4), "right view must be an H x W x 3 uint8 RGB array, got shape (300, 400, 4)"),
    ],
)
def test_unusable_view_is_a_reason_not_an_exception(name, shape, message):
    st = GeometricStitcher(PreprocessingConfig())
    views = {"left": np.zeros((300, 400, 3), np.uint8), "front": np.zeros((900, 1200, 3), np.uint8),
             "right": np.zeros((300, 400, 3), np.uint8)}
    views[name] = np.zeros(shape, np.uint8)
    pano, reason = st.stitch(views["front"], views["left"], views["right"])
    assert pano is None and message in reason


def test_out_buffer_is_filled_and_returned_and_results_are_independent():
    st = GeometricStitcher(PreprocessingConfig())
    views = render_rig(st.cameras, pattern_world)
    first, _ = st.stitch(views["front"], views["left"], views["right"])
    keep = first.copy()
    buffer = np.zeros((720, 1280, 3), np.uint8)
    again, _ = st.stitch(np.full((900, 1200, 3), 9, np.uint8), views["left"], views["right"], out=buffer)
    assert again is buffer
    np.testing.assert_array_equal(first, keep)  # an earlier panorama is not overwritten by the next call


@pytest.mark.parametrize("projection", ["cylindrical", "planar"])
def test_box_to_view_maps_a_panorama_box_back(projection):
    st = rig_stitcher(projection)
    # a box around a direction seen by the right camera: its view box must contain that direction's pixel
    d = direction(40.0, 10.0)
    u, v = st.panorama_point(d)
    name, (x1, y1, x2, y2) = st.box_to_view((u - 6, v - 6, u + 6, v + 6))
    x, y, _ = st.cameras["right"].project(d)
    assert name == "right" and x1 < x < x2 and y1 < y < y2
    assert 2 < x2 - x1 < 6  # the side view has a third of the panorama's scale


def test_rig_whose_side_views_see_higher_than_the_front_uses_masks():
    # square side views see further up and down than the front, so near the top of the front's strip the nearest
    # view that SEES the ray is a side view: view regions are no longer column strips
    from tls_assist.config import CameraConfig, RigConfig

    rig = RigConfig(left=CameraConfig(-60.0, 100.0, 400, 400), right=CameraConfig(60.0, 100.0, 400, 400))
    st = GeometricStitcher(PreprocessingConfig(rig=rig))
    assert any(part.mask is not None for part in st._plan(st.rig_sizes).parts)
    u, v = 640 + F_FRONT * math.radians(25.0), 10.5
    assert st.locate(u, v)[0] == "right"
    pano = stitch(st, pattern_world).astype(np.int16)
    truth = render_panorama(st, pattern_world).astype(np.int16)
    covered = pano.any(axis=-1)
    assert covered[int(v), int(u)]
    diff = np.abs(pano - truth)[covered]
    assert diff.mean() < 1.0 and np.percentile(diff, 99.9) <= 4
    az, el = 25.0, math.degrees(math.atan((450 - 25) / F_FRONT))  # lands on row 25, above the front FOV
    pano = stitch(st, dot_world(direction(az, el), sigma_rad=0.008))
    cu, cv = centroid(pano)
    pu, pv = predicted("cylindrical", az, el)
    assert st.locate(pu, pv)[0] == "right" and math.hypot(cu - pu, cv - pv) <= 1.5


def test_unknown_projection_is_a_config_error():
    from tls_assist.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown projection 'fisheye'"):
        GeometricStitcher(PreprocessingConfig(projection="fisheye"))
