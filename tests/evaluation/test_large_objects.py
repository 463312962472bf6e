"""The large-object measurement: held-out real signs and heads pasted far larger than any trained on, through the
pipeline's detection stage as the config builds it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tls_assist.evaluation.large_objects import main
from tls_assist.training.dataset import default_data_root

needs_data = pytest.mark.skipif(not (Path(default_data_root()) / "gtsrb_crops").is_dir(),
                                reason="the gtsrb_crops and tl_crops packs are not here")


@needs_data
def test_the_coarse_pass_finds_what_the_first_pass_cannot(tmp_path, capsys):
    found = {}
    for factor in (0, 8):
        out = tmp_path / f"large_{factor}.json"
        assert main(["--per-class", "1", "--heights", "480", "--set", f"detection.coarse_factor={factor}",
                     "--json", str(out)]) == 0
        found[factor] = json.loads(out.read_text())["table"]["480"]
    assert "| 480 |" in capsys.readouterr().out
    assert found[0]["signs"]["of"] == 4 and found[0]["lights"]["of"] == 2  # stop, yield, 30, 60; red, green
    assert found[8]["signs"]["found"] > found[0]["signs"]["found"]


def test_a_bad_config_value_is_a_message(capsys):
    assert main(["--set", "detection.coarse_factor=-1"]) == 2
    assert "coarse_factor must be >= 0" in capsys.readouterr().err
