"""Fine-tune stage (``--init``): argument parsing, fine-tune args, init / stage recording. No torch needed."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import pytest

from tls_assist.config import DEFAULT_MODEL
from tls_assist.errors import ConfigError, InputError
from tls_assist.training import train as tr


def _fake_run(tmp_path: Path, name: str = "first", stages=None) -> Path:
    """A finished run dir: weights file + its recipe.json + a minimal dataset stats.json."""
    run = tmp_path / name
    (run / "train" / "weights").mkdir(parents=True)
    (run / "train" / "weights" / "last.pt").write_bytes(b"not really torch")
    rec = {"preset": "cpu", "seed": 0, "command": f"tls-assist train --run-dir {name}", "epochs_completed": 25,
           "train_seconds": 3427, "metrics_onnx": {"val_full_frames": {"all": {"mAP50": 0.5933}}}}
    if stages is not None:
        rec["stages"] = stages
    (run / "recipe.json").write_text(json.dumps(rec))
    (run / "dataset").mkdir()
    (run / "dataset" / "stats.json").write_text(json.dumps({"images": {"train": 1}}))
    return run


def test_parse_init_and_command_line(tmp_path):
    run = _fake_run(tmp_path)
    w = run / "train" / "weights" / "last.pt"
    a = tr.parse_args(["--init", str(w), "--reuse-dataset", str(run / "dataset"), "--run-dir", "runs/ft",
                       "--time", "0.8"])
    assert a.init == w and a.time == 0.8 and a.preset == "cpu" and a.seed == 0
    cmd = tr.command_line(a)
    assert cmd.startswith("tls-assist train --preset cpu --seed 0")
    assert f"--init {w}" in cmd and "--run-dir runs/ft" in cmd and "--time 0.8" in cmd
    # without --init nothing changes (plain / resumed runs)
    b = tr.parse_args(["--run-dir", "runs/x"])
    assert b.init is None and b.reuse_dataset is None
    assert tr.command_line(b) == "tls-assist train --preset cpu --seed 0 --run-dir runs/x"


@pytest.mark.parametrize("argv, out, recipe", [
    (["--run-dir", "runs/x"], "runs/x/tls_detector.onnx", "runs/x/recipe.json"),
    (["--init", "SHIPPED", "--run-dir", "runs/ft"], "runs/ft/tls_detector.onnx", "runs/ft/recipe.json"),
    (["--run-dir", "runs/x", "--out", "c/m.onnx", "--recipe-out", "c/r.json"], "c/m.onnx", "c/r.json"),
])
def test_a_run_writes_into_its_own_directory(argv, out, recipe):
    """Without --out a run never overwrites the shipped model: a candidate is copied there by hand."""
    a = tr.parse_args([str(DEFAULT_MODEL) if v == "SHIPPED" else v for v in argv])
    assert (a.out, a.recipe_out) == (Path(out), Path(recipe))
    assert DEFAULT_MODEL.parent not in a.out.resolve().parents


def test_dataset_settings_reach_the_command_line():
    a = tr.parse_args(["--init", str(DEFAULT_MODEL), "--dataset-set", "downscale_p=0.3",
                       "--dataset-set", "rare_state_centre=true", "--run-dir", "runs/ms"])
    assert a.dataset_set == ["downscale_p=0.3", "rare_state_centre=true"]
    assert "--dataset-set downscale_p=0.3 --dataset-set rare_state_centre=true" in tr.command_line(a)


def test_prune_reaches_the_command_line():
    a = tr.parse_args(["--init", str(DEFAULT_MODEL), "--prune", "0.5", "--run-dir", "runs/pr"])
    assert a.prune == 0.5
    assert f"--init {DEFAULT_MODEL} --prune 0.5" in tr.command_line(a)
    assert "--prune" not in tr.command_line(tr.parse_args(["--init", str(DEFAULT_MODEL)]))


def test_distill_reaches_the_command_line():
    a = tr.parse_args(["--init", str(DEFAULT_MODEL), "--prune", "0.5", "--distill", str(DEFAULT_MODEL)])
    assert a.distill == DEFAULT_MODEL
    assert f"--prune 0.5 --distill {DEFAULT_MODEL}" in tr.command_line(a)


@pytest.mark.parametrize("argv, flag", [
    (["--distill", str(DEFAULT_MODEL)], "--distill"),  # no student
    (["--init", str(DEFAULT_MODEL), "--distill", "no/such/teacher.pt"], "--distill"),
])
def test_bad_distill_is_a_usage_error(argv, flag, capsys):
    with pytest.raises(SystemExit) as e:
        tr.parse_args(argv)
    assert e.value.code == 2 and flag in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["--prune", "0.5"],  # nothing to prune: pruning starts from trained weights
    ["--init", str(DEFAULT_MODEL), "--prune", "0"],
    ["--init", str(DEFAULT_MODEL), "--prune", "1"],
    ["--init", str(DEFAULT_MODEL), "--prune", "-0.2"],
])
def test_bad_prune_is_a_usage_error(argv, capsys):
    with pytest.raises(SystemExit) as e:
        tr.parse_args(argv)
    assert e.value.code == 2 and "--prune" in capsys.readouterr().err


def test_bad_dataset_setting_is_a_usage_error():
    with pytest.raises(ConfigError, match="--dataset-set"):
        tr.parse_args(["--dataset-set", "downscale=0.3"])


needs_ultralytics = pytest.mark.skipif(importlib.util.find_spec("ultralytics") is None,
                                       reason="the [train] extra (Ultralytics) is not installed")


@needs_ultralytics
def test_train_settings_reach_the_trainer_and_the_command_line():
    a = tr.parse_args(["--init", str(DEFAULT_MODEL), "--train-set", "lr0=0.0002", "--train-set", "classes=[1]"])
    assert a.train_overrides == {"lr0": 0.0002, "classes": (1,)}
    assert "--train-set lr0=0.0002 --train-set classes=[1]" in tr.command_line(a)
    assert tr.finetune_args("cpu", a.train_overrides)["lr0"] == 0.0002  # over train.FINETUNE's
    assert tr.parse_args([]).train_overrides == {}
    # the recipes' own settings pass the checks: no time limit, a zero bias warm-up
    recipe = tr.parse_args(["--train-set", "time=null", "--train-set", "warmup_bias_lr=0.0"])
    assert recipe.train_overrides == {"time": None, "warmup_bias_lr": 0.0}


@pytest.mark.parametrize("setting, said", [
    pytest.param("lr=0.1", "closest to 'lr': lrf, lr0", marks=needs_ultralytics),  # not an Ultralytics argument
    ("seed=3", "sets seed itself"),  # --seed's
    ("data=x.yaml", "sets data itself"),  # the run's own dataset
    pytest.param("lr0=[", "is not a YAML value", marks=needs_ultralytics),
    pytest.param("lr0", "expected KEY=VALUE", marks=needs_ultralytics),
])
def test_bad_train_setting_is_a_usage_error(setting, said):
    with pytest.raises(ConfigError, match="--train-set") as e:
        tr.parse_args(["--train-set", setting])
    assert said in str(e.value)


def test_parse_init_missing_file_errors(tmp_path):
    with pytest.raises(SystemExit):
        tr.parse_args(["--init", str(tmp_path / "nope.pt")])


def test_finetune_args_lower_lr_short_warmup():
    base = tr.PRESETS["cpu"]["train"]
    ft = tr.finetune_args("cpu", {"time": 0.5})
    assert ft["lr0"] < base["lr0"] and ft["warmup_epochs"] < base["warmup_epochs"]
    assert ft["time"] == 0.5
    # data / augmentation rules of the preset are kept
    for k in ("imgsz", "fliplr", "hsv_h", "mosaic", "optimizer", "batch"):
        assert ft[k] == base[k]
    assert tr.PRESETS["cpu"]["train"] == base  # preset not mutated


def test_init_record_and_stages(tmp_path):
    run = _fake_run(tmp_path)
    w = run / "train" / "weights" / "last.pt"
    rec = tr.init_record(w, 0, 0.8, "cpu", tr.finetune_args("cpu", {"time": 0.8}))
    assert rec["init_weights"] == str(w.resolve()) and len(rec["init_sha256"]) == 64
    assert rec["seed"] == 0 and rec["time_budget_h"] == 0.8
    ir = rec["init_recipe"]
    assert ir["path"] == str(run / "recipe.json") and len(ir["sha256"]) == 64
    assert ir["epochs_completed"] == 25 and ir["train_seconds"] == 3427
    assert ir["val_full_frames_all"] == {"mAP50": 0.5933}

    ft = tmp_path / "ft"
    tr.reuse_dataset(run / "dataset", ft)
    assert (ft / "dataset").is_symlink() and (ft / "dataset" / "stats.json").exists()
    tr.reuse_dataset(run / "dataset", ft)  # idempotent
    (ft / "init.json").write_text(json.dumps(rec))
    out = tmp_path / "recipe.json"
    tr.write_recipe(out, "cpu", 0, ft, {"epochs_completed": 7, "train_seconds": 2800}, "tls-assist train --init x")
    r = json.loads(out.read_text())
    assert r["init"]["init_sha256"] == rec["init_sha256"]
    assert [s["from"] for s in r["stages"]] == ["scratch", str(w.resolve())]
    assert r["stages"][0]["epochs_completed"] == 25 and r["stages"][1]["epochs_completed"] == 7
    assert r["stages"][1]["train_args"]["lr0"] == tr.FINETUNE["lr0"]
    assert r["command"] == "tls-assist train --init x"


def test_scratch_run_recipe_has_no_stages(tmp_path):
    run = _fake_run(tmp_path)
    out = tmp_path / "r.json"
    tr.write_recipe(out, "cpu", 0, run, {})
    r = json.loads(out.read_text())
    assert "stages" not in r and "init" not in r
    assert r["command"] == "tls-assist train --preset cpu --seed 0 --run-dir first"


def test_reuse_dataset_refuses_other_dataset(tmp_path):
    a, b = _fake_run(tmp_path, "a"), _fake_run(tmp_path, "b")
    ft = tmp_path / "ft"
    tr.reuse_dataset(a / "dataset", ft)
    with pytest.raises(InputError, match="already holds another dataset"):
        tr.reuse_dataset(b / "dataset", ft)
    with pytest.raises(InputError, match="not a built dataset"):
        tr.reuse_dataset(tmp_path / "missing", tmp_path / "ft2")


def test_reuse_dataset_refuses_a_moved_dataset_that_names_its_old_root(tmp_path):
    a = _fake_run(tmp_path, "a")
    (a / "dataset" / "data.yaml").write_text(f'path: "{tmp_path / "where_it_was_built"}"\ntrain: images/train\n')
    with pytest.raises(InputError, match="delete its 'path:' line"):
        tr.reuse_dataset(a / "dataset", tmp_path / "ft")
    (a / "dataset" / "data.yaml").write_text(f'path: "{a / "dataset"}"\ntrain: images/train\n')  # not moved
    assert tr.reuse_dataset(a / "dataset", tmp_path / "ft").resolve() == (a / "dataset").resolve()
    (a / "dataset" / "data_full.yaml").write_text("path: [unclosed\n")
    with pytest.raises(InputError, match="data_full.yaml is not valid YAML"):
        tr.reuse_dataset(a / "dataset", tmp_path / "ft3")


@pytest.mark.parametrize("args, message", [
    (["--skip-train", "--skip-eval"], "holds no trained weights"),
    (["--reuse-dataset", "{tmp}/not_a_dataset", "--skip-eval"], "not a built dataset"),
])
def test_train_command_mistakes_are_one_line_errors(tmp_path, monkeypatch, capsys, args, message):
    from tls_assist.cli.main import main as cli

    monkeypatch.setattr(os, "environ", os.environ.copy())  # the command's offline set-up writes variables
    argv = ["train", "--run-dir", str(tmp_path / "run"), *(a.format(tmp=tmp_path) for a in args)]
    assert cli(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    if "--reuse-dataset" not in args:
        assert not (tmp_path / "run").exists()  # a mistyped run folder is not created
