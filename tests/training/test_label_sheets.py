"""Label sheets for the check by eye of the derived light states (real CARLA frames)."""

from pathlib import Path

import cv2
import pytest

from tls_assist.training import label_sheets
from tls_assist.training.dataset import default_data_root

DATA = Path(default_data_root())
needs_data = pytest.mark.skipif(not (DATA / "carla_od" / "images").is_dir(), reason=f"no CARLA pack at {DATA}")


@needs_data
def test_every_light_box_of_the_town_is_on_a_page(tmp_path):
    summary = label_sheets.write_label_sheets(tmp_path, DATA, ["Town02"])
    # the held-out town: the pack's 126 boxes and the 14 heads it does not box (carla_lights, both rounds: 2 read red)
    assert summary["counts"] == {"red": 93, "yellow": 3, "green": 13, "ignored": 31}
    pages = {Path(p).name for p in summary["sheets"]}
    assert pages == {"labels_red_1.png", "labels_yellow_1.png", "labels_green_1.png", "labels_ignored_1.png"}
    sheet = cv2.imread(str(tmp_path / "labels_red_1.png"))
    rows = -(-93 // 10)
    assert sheet.shape[0] == 30 + rows * (112 + 26) and sheet.shape[1] == 10 * 112


def test_caption_names_the_frame_and_the_label_line():
    case = label_sheets.LabelCase("Town03_014020.jpg", (1.0, 2.0, 10.0, 17.0), "red", 8)
    assert case.caption() == ("Town03_014020", "#8 h 15px")


@needs_data
def test_relit_sheets_show_the_synthetic_yellows_of_the_town(tmp_path):
    summary = label_sheets.write_label_sheets(tmp_path, DATA, ["Town02"], relit=True)
    relit = summary["counts"]["relit_yellow"]
    assert list(summary["counts"]) == ["relit_yellow"] and 0 < relit <= 93 + 13  # at most its red and green heads
    assert {Path(p).name for p in summary["sheets"]} == {f"labels_relit_yellow_{k + 1}.png"
                                                         for k in range(-(-relit // 100))}


@pytest.mark.parametrize("args, message_part", [
    (["--data-root", "{tmp}/nowhere"], "no CARLA frames in {tmp}/nowhere/carla_od/images: point --data-root"),
    (["--data-root", "{data}", "--towns", "Town99"], "--towns Town99: no frames of it; the data root has Town"),
])
def test_a_data_root_or_town_without_frames_is_a_usage_error(tmp_path, capsys, args, message_part):
    from tls_assist.training.__main__ import main

    (tmp_path / "nowhere").mkdir()
    fill = {"{tmp}": str(tmp_path), "{data}": str(DATA)}
    args = [next((a.replace(k, v) for k, v in fill.items() if k in a), a) for a in args]
    if str(DATA) in args and not (DATA / "carla_od" / "images").is_dir():
        pytest.skip(f"no CARLA pack at {DATA}")
    assert main(["label-sheets", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err
    assert message_part.replace("{tmp}", str(tmp_path)) in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing written
