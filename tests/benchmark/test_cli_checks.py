"""``tls-assist bench`` refuses bad arguments before any timing, never overwrites what it reads, and keeps a
finished run's figures when the JSON file cannot be written. No benchmark runs here beyond one stand-in run."""

import json
import shutil

import pytest

from tls_assist.benchmark import cli, paper_models
from tls_assist.benchmark import run as run_module
from tls_assist.benchmark.frames import three_view
from tls_assist.benchmark.run import BenchOptions, run_benchmark
from tls_assist.errors import ConfigError, InputError, TlsAssistError
from tls_assist.types import LIGHT_STATES, SIGN_CLASSES



class FakeDetector:
    """Stands in for the ONNX model: finds nothing."""

    def __init__(self, classes):
        self.class_names = list(classes)

    def detect(self, image):
        return []

CHEAP = ["--frames", "1", "--warmup", "0", "--no-paper", "--threads", "0", "--stitch-runs", "1", "--quiet"]


@pytest.fixture
def no_work(monkeypatch):
    """Any phase of the benchmark (or the frames it would build) starting is a test failure."""
    def started(*args, **kwargs):
        raise AssertionError("the benchmark started its work before refusing the arguments")

    for name in ("_phase", "bench_stitching", "load_three_views", "run_pipeline"):
        monkeypatch.setattr(run_module, name, started)
    monkeypatch.setattr(paper_models, "build_paper_models", started)


@pytest.fixture
def files(tmp_path, example_frames):
    """A config file, a folder of frames, and a plain file, with their contents to check afterwards."""
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("detection:\n  imgsz: 320\n", encoding="utf-8")
    fdir = tmp_path / "fdir"
    fdir.mkdir()
    for frame in example_frames[:3]:
        shutil.copy(frame, fdir / frame.name)
    paths = {"cfg": cfg, "fdir": fdir, "frame": fdir / example_frames[0].name, "tmp": tmp_path}
    before = {p: p.read_bytes() for p in [cfg, *fdir.iterdir()]}
    yield paths
    for path, content in before.items():
        assert path.read_bytes() == content, f"{path} was changed"


@pytest.mark.parametrize("args, expected", [
    # 1. an output that is an input
    (["--config", "{cfg}", "--json", "{cfg}"], "--json {cfg} is the --config file"),
    (["--frames-dir", "{fdir}", "--json", "{frame}"], "is an input frame"),
    (["--json", "{frame}"], None),  # not a frame of this run (default frames): allowed, checked below
    # 2. the --json target
    (["--json", "{fdir}"], "--json {fdir} is a folder: give a file path"),
    (["--json", "{cfg}/bench.json"], "{cfg} is a file, not a folder"),
    # 3. every variant's config
    (["--variant", "nokey=1"], "--variant nokey=1: unknown config key 'nokey'"),
    (["--variant", "detection.imgsz=640", "--variant", "detection.nokey=1"], "--variant detection.nokey=1: "),
    (["--set", "nokey=1"], "unknown config key 'nokey'"),
    # 4. the source FOV
    *([["--source-fov", v], "--source-fov must be "] for v in ("0", "180", "400", "-30", "nan", "inf")),
    # 5. counts
    (["--variant-frames", "-3"], "--variant-frames must be a whole number >= 1"),
    (["--variant-frames", "0"], "--variant-frames must be a whole number >= 1"),
    (["--stitch-runs", "-1"], "--stitch-runs must be a whole number >= 1"),
    (["--stitch-runs", "0"], "--stitch-runs must be a whole number >= 1"),
    (["--frames", "0"], "--frames must be a whole number >= 1"),
    (["--warmup", "-1"], "--warmup must be a whole number >= 0"),
    (["--paper-runs", "0"], "--paper-runs must be a whole number >= 1"),
    (["--paper-warmup", "-2"], "--paper-warmup must be a whole number >= 0"),
    (["--threads", ",,"], "argument --threads: expected at least one thread count >= 0"),
    (["--threads", "1,-1"], "argument --threads: thread counts must be >= 0"),
    # 6. the paper models' folder
    (["--paper-models", "{frame}", "--build-paper-models"], "--paper-models {frame} is a file, not a folder"),
    (["--paper-models", "{cfg}/models", "--build-paper-models"], "--paper-models {cfg}/models: {cfg} is a file"),
    (["--paper-models", "{frame}"], "--paper-models {frame} is a file, not a folder"),
])
def test_bad_arguments_are_refused_before_any_work(args, expected, files, no_work, monkeypatch, capsys):
    monkeypatch.setattr(paper_models, "training_extra_available", lambda: True)
    argv = [a.format(**files) for a in args]
    if "--paper-models" in args:  # the paper row is asked for
        argv = [a for a in CHEAP if a != "--no-paper"] + argv
    else:
        argv = CHEAP + ["--paper-models", str(files["tmp"] / "none")] + argv
    if expected is None:
        with pytest.raises(AssertionError, match="started its work"):  # passes the checks
            cli.main(argv)
        return
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("tls-assist bench: error: ") and expected.format(**files) in err[-1], err[-1]
    assert "Traceback" not in "\n".join(err)


def _stand_in(monkeypatch, after=None):
    original = run_module.run_benchmark
    fused = FakeDetector(LIGHT_STATES + SIGN_CLASSES)

    def run(options, log):
        result = original(options, log, ours_detectors={"lights": fused, "signs": fused})
        if after is not None:
            after()
        return result

    monkeypatch.setattr(run_module, "run_benchmark", run)


def test_a_json_file_that_cannot_be_written_at_the_end_keeps_the_table(tmp_path, monkeypatch, capsys):
    out = tmp_path / "bench.json"
    _stand_in(monkeypatch, after=out.mkdir)  # the path turns into a folder while the benchmark runs
    code = cli.main(["--frames", "2", "--warmup", "0", "--stitch-runs", "2", "--threads", "0",
                     "--paper-models", str(tmp_path / "none"), "--json", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert code == 2
    assert "# tls-assist bench" in captured.out and "| preprocess" in captured.out  # the figures are printed
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"tls-assist bench: error: cannot write --json file {out}")


def test_the_json_folder_is_still_created(tmp_path, monkeypatch, capsys):
    out = tmp_path / "new" / "sub" / "bench.json"
    _stand_in(monkeypatch)
    code = cli.main(["--frames", "2", "--warmup", "0", "--stitch-runs", "2", "--threads", "0",
                     "--paper-models", str(tmp_path / "none"), "--json", str(out), "--quiet"])
    assert code == 0 and isinstance(json.loads(out.read_text())["pipeline_ms_p50"], float)
    assert "# tls-assist bench" in capsys.readouterr().out


@pytest.mark.parametrize("options, error, expected", [
    (dict(variants=[("nokey=1", {"nokey": 1})]), ConfigError, "--variant nokey=1: unknown config key"),
    (dict(variant_frames=-3), ConfigError, "--variant-frames"),
    (dict(stitch_runs=-1), ConfigError, "--stitch-runs"),
    (dict(threads=()), ConfigError, "--threads needs at least one"),
    (dict(threads=(2, -1)), ConfigError, "--threads must be"),
    (dict(source_fov_deg=0.0), InputError, "--source-fov"),
    (dict(source_fov_deg=float("nan")), InputError, "--source-fov"),
    (dict(method="warp"), ConfigError, "--three-view"),
])
def test_run_benchmark_checks_its_options_first(options, error, expected, tmp_path, no_work):
    fused = FakeDetector(LIGHT_STATES + SIGN_CLASSES)
    with pytest.raises(error, match=expected):
        run_benchmark(BenchOptions(**{**dict(frames=1, warmup=0, stitch_runs=1, threads=(0,), paper=False),
                                      **options}), ours_detectors={"lights": fused, "signs": fused})


@pytest.mark.parametrize("fov", [0, 180, 400.0, -30, float("nan"), float("inf"), "x"])
def test_the_synthetic_views_refuse_a_source_fov_outside_0_180(fov):
    import numpy as np

    with pytest.raises(TlsAssistError, match="strictly between 0 and 180"):
        three_view(np.zeros((380, 640, 3), np.uint8), source_fov_deg=fov)
