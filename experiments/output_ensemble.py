"""python experiments/output_ensemble.py OUT.onnx A.onnx B.onnx [C.onnx ...]

One ONNX graph that runs each detector on the same input and outputs the mean of their raw outputs, anchor by
anchor (the detectors must share the architecture, so that anchor i is the same place in each; their boxes and
class scores are averaged before the decoding and NMS, as in a test-time ensemble of YOLO models). Class names
and the other metadata are A's, so `tls-assist eval --model OUT.onnx` runs it as one detector. Tried on the shipped
detector with stage 17's seeds (twenty-second session, WHAT_WAS_TRIED.md). The quantizer's float exceptions go by
node name and the merge renames every node, so merge the int8 builds for an int8 ensemble
instead of quantizing OUT.onnx."""
import sys

import onnx
from onnx import TensorProto, helper

if len(sys.argv) < 4:
    sys.exit(__doc__.splitlines()[0])
out, paths = sys.argv[1], sys.argv[2:]
models = [onnx.load(p) for p in paths]
first = models[0]
input_name = first.graph.input[0].name
if any([i.name for i in m.graph.input] != [input_name] or len(m.graph.output) != 1 for m in models):
    sys.exit("each model needs the one input and one output of a YOLO export")
nodes, initializers, outputs = [], [], []
for k, model in enumerate(models):
    prefix = f"m{k}_"

    def renamed(name: str) -> str:
        return name if name in (input_name, "") else prefix + name

    for node in model.graph.node:
        copy = onnx.NodeProto()
        copy.CopyFrom(node)
        copy.name = prefix + node.name
        copy.input[:] = [renamed(n) for n in node.input]
        copy.output[:] = [renamed(n) for n in node.output]
        nodes.append(copy)
    for init in model.graph.initializer:
        copy = onnx.TensorProto()
        copy.CopyFrom(init)
        copy.name = prefix + init.name
        initializers.append(copy)
    outputs.append(prefix + model.graph.output[0].name)
initializers.append(helper.make_tensor("ensemble_scale", TensorProto.FLOAT, [], [1.0 / len(models)]))
nodes += [helper.make_node("Sum", outputs, ["ensemble_sum"], name="ensemble_sum"),
          helper.make_node("Mul", ["ensemble_sum", "ensemble_scale"], [first.graph.output[0].name],
                           name="ensemble_mean")]
graph = helper.make_graph(nodes, "output_ensemble", list(first.graph.input), list(first.graph.output), initializers)
merged = helper.make_model(graph, opset_imports=first.opset_import)
merged.ir_version = first.ir_version
for prop in first.metadata_props:
    merged.metadata_props.add(key=prop.key, value=prop.value)
onnx.checker.check_model(merged)
onnx.save(merged, out)
