"""Structured channel pruning of a trained YOLO11 detector (torch-pruning), for CPUs that run it too slowly.

On a CPU without int8 dot-product instructions the 1280-wide YOLO11n spends ~2/3 of its time in convolutions,
so fewer channels is what makes it faster; a narrower network trained from scratch would need the whole CPU
recipe again, whereas the pruned one starts from the trained weights and needs a fine-tune only
(``tls-assist train --init WEIGHTS --prune RATIO``).

What is pruned: every convolution whose output channels a pruner can follow, ranked by the L2 norm of the
weights of each channel group (torch-pruning's ``MagnitudeImportance``), the same ratio everywhere, channel counts
rounded to multiples of 16 (onnxruntime's blocked NCHWc kernels pad to 16 channels on AVX-512, so a count of 8
costs what 16 costs). Not pruned: the attention block ``C2PSA`` (its heads split channels by count), the head's
last convolutions (their outputs are the box distribution and the class scores) and the DFL.

Ultralytics' ``C2f`` / ``C3k2`` blocks split the output of their first convolution with ``chunk``, which the
pruner cannot follow; :class:`SplitFreeC2f` computes the same function with two convolutions instead.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

#: onnxruntime's NCHWc block on AVX-512 (8 on AVX2): channel counts are rounded to a multiple of this.
ROUND_TO = 16


class SplitFreeC2f(nn.Module):
    """A ``C2f`` (or ``C3k2``) block whose first 1x1 convolution is two convolutions of half the width; same
    outputs (its weights are the two halves), but no ``chunk`` for a structural pruner to trip over."""

    def __init__(self, block: nn.Module):
        super().__init__()
        from ultralytics.nn.modules import Conv

        c, c_in = block.c, block.cv1.conv.in_channels
        self.c = c
        self.cv0, self.cv1 = Conv(c_in, c, 1, 1), Conv(c_in, c, 1, 1)
        with torch.no_grad():
            for half, dst in ((slice(0, c), self.cv0), (slice(c, 2 * c), self.cv1)):
                dst.conv.weight.copy_(block.cv1.conv.weight[half])
                for name in ("weight", "bias", "running_mean", "running_var"):
                    getattr(dst.bn, name).copy_(getattr(block.cv1.bn, name)[half])
                dst.bn.eps = block.cv1.bn.eps
        self.cv2, self.m = block.cv2, block.m
        for attr in ("f", "i", "type", "np"):  # Ultralytics' routing attributes of a layer
            if hasattr(block, attr):
                setattr(self, attr, getattr(block, attr))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = [self.cv0(x), self.cv1(x)]
        y.extend(m(y[-1]) for m in self.m)
        return self.cv2(torch.cat(y, 1))


def split_free(model: nn.Module) -> nn.Module:
    """Replace, in place, every top-level ``C2f`` / ``C3k2`` layer of an Ultralytics DetectionModel."""
    from ultralytics.nn.modules import C2f

    for i, layer in enumerate(model.model):
        if isinstance(layer, C2f):
            model.model[i] = SplitFreeC2f(layer)
    return model


def is_pruned(model: nn.Module) -> bool:
    """Whether ``model`` has the pruned (split-free) layout, which only its own pickled module describes."""
    return any(isinstance(m, SplitFreeC2f) for m in model.modules())


def _not_pruned(model: nn.Module) -> list[nn.Module]:
    from ultralytics.nn.modules import C2PSA, Detect

    keep: list[nn.Module] = []
    for m in model.modules():
        if isinstance(m, Detect):
            keep += [branch[-1] for branch in m.cv2] + [branch[-1] for branch in m.cv3] + [m.dfl]
        elif isinstance(m, C2PSA):
            keep.append(m)
    return keep


def prune(model: nn.Module, ratio: float, example_size: int = 320, round_to: int = ROUND_TO) -> dict[str, Any]:
    """Prune ``model`` (an Ultralytics DetectionModel, float) in place by ``ratio`` of the channels of each
    prunable layer; returns what was done (MACs and parameters before / after, at ``example_size``)."""
    import torch_pruning as tp

    if not 0.0 < ratio < 1.0:
        raise ValueError(f"pruning ratio must lie in (0, 1), got {ratio}")
    split_free(model)
    model.float().eval()
    for p in model.parameters():
        p.requires_grad_(True)
    example = torch.zeros(1, 3, example_size, example_size)
    macs0, params0 = tp.utils.count_ops_and_params(model, example)
    pruner = tp.pruner.MagnitudePruner(model, example, importance=tp.importance.MagnitudeImportance(p=2),
                                       pruning_ratio=ratio, ignored_layers=_not_pruned(model), round_to=round_to)
    pruner.step()
    macs1, params1 = tp.utils.count_ops_and_params(model, example)
    return {"ratio": ratio, "round_to": round_to, "importance": "L2 magnitude (torch-pruning)",
            "torch_pruning": getattr(tp, "__version__", "unknown"), "example_size": example_size,
            "gmacs": [round(macs0 / 1e9, 3), round(macs1 / 1e9, 3)],
            "params_m": [round(params0 / 1e6, 3), round(params1 / 1e6, 3)]}
