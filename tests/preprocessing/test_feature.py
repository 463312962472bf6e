import numpy as np
import pytest
from preprocessing_scenes import render_rig, texture_world

from tls_assist.config import PreprocessingConfig
from tls_assist.preprocessing import FeatureStitcher
from tls_assist.preprocessing.rig import rig_cameras


def _gradient(h, w):
    return np.tile(np.linspace(0, 255, w).astype(np.uint8)[None, :, None], (h, 1, 3))


@pytest.mark.parametrize(
    "make",
    [
        lambda h, w: np.full((h, w, 3), 128, np.uint8),  # flat grey
        _gradient,  # smooth, no corners to match
    ],
    ids=["flat", "gradient"],
)
def test_featureless_views_give_a_reason_not_an_exception(make):
    fs = FeatureStitcher(PreprocessingConfig())
    pano, reason = fs.stitch(make(900, 1200), make(300, 400), make(300, 400))
    assert pano is None and reason == "ERR_NEED_MORE_IMGS"


def test_textured_rig_views_stitch_to_the_output_size():
    cams = rig_cameras(PreprocessingConfig().rig)
    views = render_rig(cams, texture_world())
    pano, reason = FeatureStitcher(PreprocessingConfig()).stitch(views["front"], views["left"], views["right"])
    assert reason == "" and pano.shape == (720, 1280, 3) and pano.dtype == np.uint8 and pano.flags.c_contiguous


def test_fit_covers_the_output_and_keeps_the_centre():
    fs = FeatureStitcher(PreprocessingConfig())
    wide = np.zeros((500, 3000, 3), np.uint8)
    wide[:, 1400:1600] = 255  # a bright band in the middle
    out = fs._fit(wide, None)
    assert out.shape == (720, 1280, 3)
    assert out[:, 640].min() == 255 and out[:, 0].max() == 0
