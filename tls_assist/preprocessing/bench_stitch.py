"""Median time of geometric stitching of the LMDrive views: ``python -m tls_assist.preprocessing.bench_stitch``.

A script, not a timed test: timings depend on the machine. It reports the stitch alone (RGB views in), the
whole ``Preprocessor.prepare`` on CARLA-style BGRA views (conversion, blank checks, stitch), and the one-off
map construction.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tls_assist.config import PreprocessingConfig
from tls_assist.preprocessing.geometric import PROJECTIONS, GeometricStitcher
from tls_assist.preprocessing.preprocessor import Preprocessor


def _median_ms(fn, runs: int) -> float:
    fn()  # warm-up: first-touch page faults, OpenCV thread pool start
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    rig = PreprocessingConfig().rig
    bgra = {n: rng.integers(0, 256, (c.height, c.width, 4), dtype=np.uint8)
            for n, c in (("left", rig.left), ("front", rig.front), ("right", rig.right))}
    rgb = {n: np.ascontiguousarray(v[..., 2::-1]) for n, v in bgra.items()}
    for projection in PROJECTIONS:
        config = PreprocessingConfig(projection=projection)
        start = time.perf_counter()
        stitcher = GeometricStitcher(config)
        build_ms = (time.perf_counter() - start) * 1e3
        out = np.empty((config.output_height, config.output_width, 3), np.uint8)
        fresh = _median_ms(lambda: stitcher.stitch(rgb["front"], rgb["left"], rgb["right"]), args.runs)
        reused = _median_ms(lambda: stitcher.stitch(rgb["front"], rgb["left"], rgb["right"], out=out), args.runs)
        pre = Preprocessor(PreprocessingConfig(projection=projection, colour_order="bgra"))
        pre.prepare(bgra["front"], bgra["left"], bgra["right"])
        prepare = _median_ms(lambda: pre.prepare(bgra["front"], bgra["left"], bgra["right"]), args.runs)
        print(f"{projection:12s} stitch {fresh:.2f} ms (into a reused buffer {reused:.2f} ms), "
              f"prepare from BGRA {prepare:.2f} ms, maps built once in {build_ms:.0f} ms "
              f"(median of {args.runs} runs)")


if __name__ == "__main__":
    main()
