import numpy as np
import pytest

from tls_assist.config import RigConfig
from tls_assist.preprocessing.rig import Camera, focal_from_fov, intrinsics, rig_cameras, yaw_rotation


@pytest.mark.parametrize("width, focal", [(1200, 503.46), (400, 167.82)])
def test_focal_lengths_of_the_lmdrive_rig(width, focal):
    assert focal_from_fov(width, 100.0) == pytest.approx(focal, abs=0.01)


def test_intrinsics_principal_point_at_the_centre():
    K = intrinsics(1200, 900, 100.0)
    assert K[0, 2] == 600.0 and K[1, 2] == 450.0 and K[0, 0] == K[1, 1]


@pytest.mark.parametrize("yaw, axis", [(0, (0, 0, 1)), (60, (0.866, 0, 0.5)), (-60, (-0.866, 0, 0.5)), (90, (1, 0, 0))])
def test_positive_yaw_turns_the_camera_right(yaw, axis):
    np.testing.assert_allclose(yaw_rotation(yaw) @ [0, 0, 1], axis, atol=1e-3)
    np.testing.assert_allclose(yaw_rotation(yaw) @ [0, 1, 0], [0, 1, 0])  # image y stays down


def test_cameras_from_rig_config():
    cams = rig_cameras(RigConfig())
    assert list(cams) == ["left", "front", "right"]
    assert (cams["left"].yaw_deg, cams["front"].width, cams["right"].height) == (-60.0, 1200, 300)


def test_project_inverts_rays():
    cam = Camera("right", 400, 300, 100.0, 60.0)
    x, y, seen = cam.project(cam.rays())
    assert seen.all()
    np.testing.assert_allclose(x, np.broadcast_to(np.arange(400) + 0.5, (300, 400)), atol=1e-9)
    np.testing.assert_allclose(y, np.broadcast_to(np.arange(300)[:, None] + 0.5, (300, 400)), atol=1e-9)


def test_resized_camera_keeps_fov_and_scales_focal():
    cam = Camera("front", 1200, 900, 100.0, 0.0)
    half = cam.resized(600, 450)
    assert half.focal == pytest.approx(cam.focal / 2) and cam.aspect_matches(600, 450)
    assert not cam.aspect_matches(1280, 720)
