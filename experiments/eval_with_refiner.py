"""python experiments/eval_with_refiner.py REFINER.onnx MAX_PX -- <tls-assist eval args>

`tls-assist eval` with every detection stage wrapped by the light box refiner, redrawing the light boxes under
MAX_PX tall (inf = all). Needs experiments/light_box_refiner.patch applied."""
import sys

from tls_assist import detection
from tls_assist.detection import box_refiner, stage
from tls_assist.evaluation.cli import main

refiner = box_refiner.BoxRefiner(sys.argv[1])
box_refiner.REFINE_BELOW_PX = float(sys.argv[2])
plain = stage.detection_stage


def refined_stage(*args, **kwargs):
    return box_refiner.BoxRefiningDetector(plain(*args, **kwargs), refiner)


detection.detection_stage = stage.detection_stage = refined_stage
sys.exit(main(sys.argv[4:]))
