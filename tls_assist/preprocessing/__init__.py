"""Preprocessing: colour conversion and optional stitching of the left/front/right views into one panorama."""

from tls_assist.preprocessing.colour import to_rgb
from tls_assist.preprocessing.feature import FeatureStitcher
from tls_assist.preprocessing.geometric import GeometricStitcher
from tls_assist.preprocessing.preprocessor import Preprocessor

__all__ = ["Preprocessor", "to_rgb", "GeometricStitcher", "FeatureStitcher"]
