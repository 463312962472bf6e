"""python experiments/weight_average.py A.onnx B.onnx ALPHA OUT.onnx

(1 - ALPHA) x A + ALPHA x B, initializer by initializer, for two exports of the same network (a model and its
fine-tuned descendant: WiSE-FT, Wortsman et al., CVPR 2022). Tried on stages 8 and 9, and on the shipped detector
and stage 17 (model card)."""
import sys

import onnx
from onnx import numpy_helper

if len(sys.argv) != 5:
    sys.exit(__doc__.splitlines()[0])
a, b, alpha, out = onnx.load(sys.argv[1]), onnx.load(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
theirs = {i.name: numpy_helper.to_array(i) for i in b.graph.initializer}
if set(theirs) != {i.name for i in a.graph.initializer}:
    sys.exit("the two models do not share their initializers: not exports of one network")
for init in a.graph.initializer:
    mine = numpy_helper.to_array(init)
    if mine.dtype.kind == "f":
        init.CopyFrom(numpy_helper.from_array(((1 - alpha) * mine + alpha * theirs[init.name]).astype(mine.dtype),
                                              init.name))
onnx.save(a, out)
