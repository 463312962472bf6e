"""Bad input to the training commands (dataset, train, train-classifier, quantize): a one-line error before any
work, and nothing of the user's overwritten or deleted. No training, no real data needed."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tls_assist.cli.main import main as cli
from tls_assist.errors import ModelError
from tls_assist.training import dataset as ds
from tls_assist.training import dataset_checks as checks
from tls_assist.training.__main__ import main as training_main


def _fake_root(root: Path) -> Path:
    """A data root holding every file the builder checks for (empty files: nothing is built from it here)."""
    for need in checks.DATA_ROOT_NEEDS:
        (root / need).parent.mkdir(parents=True, exist_ok=True)
    for need in checks.DATA_ROOT_NEEDS:
        if "." in Path(need).name:
            (root / need).write_text("x")
        else:
            (root / need).mkdir(parents=True, exist_ok=True)
    (root / "carla_od" / "images" / "Town01_0001.jpg").write_bytes(b"x")
    return root


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line_error(capsys, *said: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "error:" in err and all(s in err for s in said), err
    return err


def _built_dataset(folder: Path) -> Path:
    (folder / "images" / "train").mkdir(parents=True)
    (folder / "stats.json").write_text('{"config": {}}')
    (folder / "data.yaml").write_text("train: images/train\n")
    return folder


# --- dataset: OUT -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("out, said", [
    ("user", "holds files that are not a dataset this builder wrote"),  # a user folder with notes.txt
    ("root", "is the data root"),
    ("root/carla_od", "is inside the data root"),
    (".", "holds the data root"),  # tmp_path itself holds the data root
    ("afile", "is a file, not a folder"),
    ("afile/ds", "is a file, not a folder"),
    ("partial_user", "are not an unfinished build"),  # OUT.partial holding a user's file
    ("half_dataset", "holds files that are not a dataset"),  # stats.json and data.yaml plus the user's notes
])
def test_dataset_refuses_an_out_it_would_delete(tmp_path, capsys, out, said):
    root = _fake_root(tmp_path / "root")
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes.txt").write_text("mine")
    (tmp_path / "afile").write_text("mine")
    (tmp_path / "partial_user.partial").mkdir()
    (tmp_path / "partial_user.partial" / "notes.txt").write_text("mine")
    (_built_dataset(tmp_path / "half_dataset") / "notes.txt").write_text("mine")
    before = _snapshot(tmp_path)
    assert training_main(["dataset", str(tmp_path / out), "--data-root", str(root)]) == 2
    _one_line_error(capsys, "python -m tls_assist.training dataset: error:", said)
    assert _snapshot(tmp_path) == before  # nothing deleted, nothing written


@pytest.mark.parametrize("make", ["new", "empty", "built", "built_with_partial"])
def test_dataset_may_replace_only_what_it_wrote(tmp_path, make):
    root = _fake_root(tmp_path / "root")
    out = tmp_path / "ds"
    if make == "empty":
        out.mkdir()
    elif make.startswith("built"):
        _built_dataset(out)
        (tmp_path / "ds_val_x0.5.yaml").write_text("")  # beside it: none of the build's business
        (out / "data_val_x0.5.yaml").write_text("")
        if make == "built_with_partial":
            (tmp_path / "ds.partial" / "images" / "train").mkdir(parents=True)
    checks.check_output_dir(out, root)  # no error


def test_the_partial_folder_is_never_the_data_root(tmp_path, capsys):
    root = _fake_root(tmp_path / "packs.partial")
    assert training_main(["dataset", str(tmp_path / "packs"), "--data-root", str(root)]) == 2
    _one_line_error(capsys, "which is or holds the data root")
    assert (root / "gtsrb_crops" / "labels.csv").is_file()


# --- dataset: data root and --set ---------------------------------------------------------------------------------

@pytest.mark.parametrize("remove, said", [
    ("", "is not a folder"),  # the whole data root missing
    ("gtsrb_crops/labels.csv", "has no gtsrb_crops/labels.csv"),
    ("carla_od/labels", "has no carla_od/labels"),
    ("icons/DE_206.png", "has no icons/DE_206.png"),
    ("carla_od/images/Town01_0001.jpg", "carla_od/images holds no .jpg frames"),
])
def test_dataset_names_what_the_data_root_lacks(tmp_path, capsys, remove, said):
    import shutil

    root = _fake_root(tmp_path / "root")
    target = root / remove
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    assert training_main(["dataset", str(tmp_path / "ds"), "--data-root", str(root)]) == 2
    _one_line_error(capsys, said, "--data-root")
    assert not (tmp_path / "ds").exists() and not (tmp_path / "ds.partial").exists()


@pytest.mark.parametrize("argv, said", [
    (["--seed", "-1"], "--seed -1"),
    (["--set", "tile=abc"], "tile='abc'"),
    (["--set", "tile=0"], "tile=0"),
    (["--set", "upscale_p=.nan"], "upscale_p=nan"),
    (["--set", "upscale_p=1.5"], "a share between 0 and 1"),
    (["--set", "signs_per_frame=[]"], "signs_per_frame=()"),
    (["--set", "upscale_range=3"], "upscale_range=3"),
    (["--set", "upscale_range=[2, 1]"], "low <= high"),
    (["--set", "negative_tiles=-1"], "negative_tiles=-1"),
    (["--set", "rare_state_variants={purple: 2}"], "rare_state_variants"),
    (["--set", "jpeg_quality=101"], "jpeg_quality"),
    (["--set", "no_such=1"], "dataset setting 'no_such=1'"),
])
def test_dataset_bad_settings_are_one_line_errors(tmp_path, capsys, argv, said):
    root = _fake_root(tmp_path / "root")
    assert training_main(["dataset", str(tmp_path / "ds"), "--data-root", str(root), *argv]) == 2
    _one_line_error(capsys, said)
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("values, said", [
    ({"seed": -1}, "seed=-1"),
    ({"tile": 0}, "tile=0"),
    ({"variants_per_frame": 1.5}, "variants_per_frame=1.5"),
    ({"downscale_p": float("inf")}, "downscale_p=inf"),
    ({"upscale_p": 0.6, "downscale_p": 0.6}, "at most 1 - upscale_p"),
    ({"low_res_range": (0.0, 0.5)}, "low_res_range"),
    ({"windows_per_frame": (1, -2)}, "windows_per_frame"),
    ({"carla_sign_types": "yes"}, "carla_sign_types='yes'"),
    ({"unboxed_heads": True}, "unboxed_heads=True"),  # a round number since the second round, not a switch
    ({"unboxed_heads": 3}, "from 0 (none) to 2"),
    ({"camera_corruption_p": 0.5, "camera_corruption_kinds": ()}, "at least one name"),
])
def test_dataset_config_refuses_what_the_builder_cannot_use(values, said):
    with pytest.raises(ValueError, match="dataset setting") as e:
        ds.DatasetConfig(**values)
    assert said in str(e.value)


@pytest.mark.parametrize("values", [{}, {"real_lights_per_frame": ()}, {"upscale_p": 0.5, "downscale_p": 0.5},
                                    {"signs_per_frame": (0,)}, {"rare_state_variants": {}}, {"unboxed_heads": 2}])
def test_dataset_config_accepts_the_edges(values):
    ds.DatasetConfig(**values)


# --- train ----------------------------------------------------------------------------------------------------

@pytest.fixture
def offline_env(monkeypatch):
    monkeypatch.setattr(os, "environ", os.environ.copy())  # the command's offline set-up writes variables


@pytest.mark.parametrize("args, said", [
    (["--epochs", "0"], "--epochs 0"),
    (["--epochs", "-1"], "--epochs -1"),
    (["--seed", "-1"], "--seed -1"),
    (["--time", "-1"], "--time -1"),
    (["--threads", "0"], "--threads 0"),
    (["--train-set", "lr0=abc"], "lr0='abc'"),
    (["--train-set", "lr0=.nan"], "lr0=nan"),
    (["--train-set", "epochs=0"], "epochs=0"),
    (["--train-set", "mosaic=2"], "a share between 0 and 1"),
    (["--init", "{tmp}/w.txt"], "expected a .pt checkpoint or an Ultralytics .onnx export"),
    (["--init", "{tmp}/w.pt"], "not a torch checkpoint"),
    (["--init", "{tmp}/cls.onnx"], "is a crop classifier"),
    (["--init", "{tmp}/w.onnx", "--out", "{tmp}/w.onnx"], "--out {tmp}/w.onnx is the --init weights"),
    (["--init", "{tmp}/w_int8.onnx", "--out", "{tmp}/w.onnx"], "--out's int8 build"),
    (["--init", "{tmp}/w.pt", "--distill", "{tmp}/w.onnx", "--recipe-out", "{tmp}/w.onnx"], "the --distill teacher"),
    (["--out", "{tmp}/m.onnx", "--recipe-out", "{tmp}/m.onnx"], "is the model --out writes"),
    (["--data-root", "{tmp}/nowhere"], "data root {tmp}/nowhere is not a folder"),
    (["--run-dir", "{tmp}/user_run"], "holds files that are not a dataset this builder wrote"),
])
def test_train_mistakes_are_one_line_errors_before_any_work(tmp_path, capsys, offline_env, classifier_onnx,
                                                           args, said):
    root = _fake_root(tmp_path / "root")
    for name in ("w.txt", "w.pt", "w.onnx", "w_int8.onnx"):
        (tmp_path / name).write_text("the user's")
    (tmp_path / "cls.onnx").write_bytes(classifier_onnx)
    (tmp_path / "user_run" / "dataset").mkdir(parents=True)
    (tmp_path / "user_run" / "dataset" / "notes.txt").write_text("mine")
    before = _snapshot(tmp_path)
    argv = ["train", "--run-dir", str(tmp_path / "run"), "--data-root", str(root),
            *(a.format(tmp=tmp_path) for a in args)]
    assert cli(argv) == 2
    _one_line_error(capsys, "tls-assist train: error:", said.format(tmp=tmp_path))
    assert _snapshot(tmp_path) == before
    assert not (tmp_path / "run").exists()


@pytest.fixture
def classifier_onnx() -> bytes:
    """A tiny ONNX model shaped like a crop classifier: input ``crops``, class names as a list."""
    pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    graph = helper.make_graph([helper.make_node("Identity", ["crops"], ["probs"])], "cls",
                              [helper.make_tensor_value_info("crops", TensorProto.FLOAT, ["n", 3, 40, 40])],
                              [helper.make_tensor_value_info("probs", TensorProto.FLOAT, ["n", 3, 40, 40])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.metadata_props.add(key="names", value=repr(["stop", "yield", "background"]))
    return model.SerializeToString()


@pytest.mark.parametrize("names, said", [
    ("['stop', 'background']", "is a crop classifier"),
    ("not python", "is not a class table"),
    ("{0: 'red', 1: 'green'}", None),
])
def test_class_names_refuse_what_is_no_detector(names, said):
    from tls_assist.training.onnx_weights import _class_names

    if said is None:
        assert _class_names({"names": names}) == {0: "red", 1: "green"}
        return
    with pytest.raises(ModelError, match=said):
        _class_names({"names": names})


# --- train-classifier -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("args, said", [
    (["--epochs", "0"], "--epochs 0"),
    (["--seed", "-1"], "--seed -1"),
    (["--random-backgrounds", "-1"], "--random-backgrounds -1"),
    (["--family", "lights", "--background-hue", "nan"], "--background-hue nan"),
    (["--context", "0.9"], "--context 0.9"),
    (["--context", "nan"], "--context nan"),
    (["--context", "5"], "from 1 to 4.0"),
    (["--crop-size", "4"], "--crop-size 4"),
    (["--detector", "{tmp}/det.onnx", "--out", "{tmp}/det.onnx"], "is the detector"),
    (["--report", "{tmp}/ds/stats.json"], "is the dataset's stats.json"),
    (["--out", "{tmp}/o.onnx", "--report", "{tmp}/o.onnx"], "is the model --out writes"),
    (["--out", "{tmp}/o.json"], "is the model --out writes"),  # the default report, <out stem>.json
    (["--out", "{tmp}/ds"], "is a folder"),
    (["--family", "lights", "--data-root", "{tmp}/nowhere"], "tl_crops/manifest.csv"),
])
def test_train_classifier_mistakes_are_refused_before_any_crop(tmp_path, capsys, args, said):
    (tmp_path / "det.onnx").write_text("the user's detector")
    _built_dataset(tmp_path / "ds")
    before = _snapshot(tmp_path)
    argv = ["train-classifier", "--dataset", str(tmp_path / "ds"), "--detector", str(tmp_path / "det.onnx"),
            *(a.format(tmp=tmp_path) for a in args)]
    assert cli(argv) == 2
    _one_line_error(capsys, "tls-assist train-classifier: error:", said)
    assert _snapshot(tmp_path) == before


# --- quantize ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("args, said", [
    (["{tmp}/m.onnx", "--out", "{tmp}/m.onnx"], "is the float model"),
    (["{tmp}/m.onnx", "--json", "{tmp}/m.onnx"], "is the float model"),
    (["{tmp}/m.onnx", "--out", "{tmp}/q.onnx", "--json", "{tmp}/q.onnx"], "is the int8 model --out writes"),
    (["{tmp}/m.onnx", "--frames", "0"], "--frames 0"),
    (["{tmp}/m.onnx", "--frames", "-1"], "--frames -1"),
    (["{tmp}/m.onnx", "--imgsz", "0"], "--imgsz 0"),
    (["{tmp}/m.onnx", "--imgsz", "1000"], "multiple of 32"),
    (["{tmp}/m.onnx"], "is not a readable ONNX model"),  # a text file
    (["{tmp}/cls.onnx"], "it is a crop classifier"),
])
def test_quantize_mistakes_are_one_line_errors(tmp_path, capsys, classifier_onnx, args, said):
    (tmp_path / "m.onnx").write_text("not a model")
    (tmp_path / "cls.onnx").write_bytes(classifier_onnx)
    before = _snapshot(tmp_path)
    assert cli(["quantize", *(a.format(tmp=tmp_path) for a in args), "--calib", str(tmp_path)]) == 2
    _one_line_error(capsys, "tls-assist quantize: error:", said)
    assert _snapshot(tmp_path) == before
