import json

import pytest

from tls_assist.cli.main import main


def write_jsonl(path, records):
    path.write_text("\n".join(r if isinstance(r, str) else json.dumps(r) for r in records) + "\n")
    return path


def light(cls, x=10, conf=0.9):
    return {"cls": cls, "conf": conf, "box": [x, 10, x + 8, 30]}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, [json.loads(line) for line in out.splitlines()], err


def test_replay_runs_the_decision_stages(tmp_path, capsys):
    path = write_jsonl(tmp_path / "d.jsonl", [
        {"detections": [light("red"), light("green", 40)], "image_size": [720, 1280], "source": "a"},
        {"detections": [light("green")], "image_size": [720, 1280]},
        {"detections": [light("green"), {"cls": "speed_30", "conf": 0.8, "box": [300, 10, 320, 40]}],
         "image_size": [720, 1280]},
    ])
    code, records, _ = run(capsys, "replay", str(path))
    assert code == 0
    assert [(r["light_raw"], r["light"], r["sign"]) for r in records] == [
        ("red", "red", "none"),  # 1 red vs 1 green: priority
        ("green", "red", "none"),  # buffer [green, red]: 6 vs 6, tie to red
        ("green", "green", "speed_30"),  # [green, green, red]: 10 vs 3
    ]
    assert records[2]["message"] == "Green light ahead, proceed with caution. Limit speed to 30 km/h."
    assert records[0]["source"] == "a" and [r["frame"] for r in records] == [0, 1, 2]


@pytest.mark.parametrize(
    "flags, expected_lights, expected_signs",
    [
        ([], ["red", "red"], ["none", "speed_30"]),
        (["--no-validation"], ["red", "green"], ["none", "speed_30"]),
        (["--tlr-only"], ["red", "red"], ["none", "none"]),
        (["--tsr-only"], ["none", "none"], ["none", "speed_30"]),
    ],
)
def test_replay_ablation_switches(tmp_path, capsys, flags, expected_lights, expected_signs):
    path = write_jsonl(tmp_path / "d.jsonl", [
        {"detections": [light("red")], "image_size": [380, 640]},
        {"detections": [light("green"), {"cls": "speed_30", "conf": 0.8, "box": [300, 10, 320, 40]}],
         "image_size": [380, 640]},
    ])
    code, records, _ = run(capsys, "replay", str(path), *flags)
    assert code == 0
    assert [r["light"] for r in records] == expected_lights
    assert [r["sign"] for r in records] == expected_signs


def test_replay_phrase_bank_and_config_file(tmp_path, capsys):
    path = write_jsonl(tmp_path / "d.jsonl", [{"detections": [light("red")], "image_size": [380, 640]}])
    config = tmp_path / "c.yaml"
    config.write_text("messages:\n  separator: ' / '\n")
    code, records, _ = run(capsys, "replay", str(path), "--phrases", "lmdrive", "--config", str(config))
    assert code == 0 and records[0]["message"] == "Be mindful of the red light ahead."


def test_bad_lines_become_error_records_and_the_run_goes_on(tmp_path, capsys):
    path = write_jsonl(tmp_path / "d.jsonl", [
        {"detections": [light("red")], "image_size": [380, 640]},
        '{"detections": [',
        {"detections": [light("purple")], "image_size": [380, 640]},
        {"image_size": [380, 640]},
        {"detections": [light("red")], "image_size": [380, 640]},
    ])
    code, records, err = run(capsys, "replay", str(path))
    assert code == 1
    assert len(records) == 5
    assert "error" not in records[0] and "error" not in records[4]
    assert "line 2 is not valid JSON" in records[1]["error"]
    assert "unknown detection class 'purple'" in records[2]["error"]
    assert "lacks 'detections'" in records[3]["error"]
    assert records[4]["light"] == "red"
    assert "3 line(s) failed" in err


@pytest.mark.parametrize("line, message_part", [
    (b'\xff\xfe{"detections": []}', "line 1 is not UTF-8 text"),
    (b'{"detections": [], "image_size": [1e400, 200]}', "positive finite numbers"),
    (b'{"detections": [], "image_size": [380, 640], "view": 5}', "view must be one of single, stitched, fallback"),
    (b'{"detections": [], "image_size": [380, 640], "view": "bogus"}', "view must be one of"),
])
def test_a_bad_line_costs_its_line_not_the_file(tmp_path, capsys, line, message_part):
    good = json.dumps({"detections": [light("red")], "image_size": [380, 640]}).encode()
    path = tmp_path / "d.jsonl"
    path.write_bytes(line + b"\n" + good + b"\n")
    code, records, err = run(capsys, "replay", str(path))
    assert code == 1 and "Traceback" not in err
    assert message_part in records[0]["error"]
    assert records[1]["light"] == "red"


@pytest.mark.parametrize("text", ["", "\n\n  \n"])
def test_a_file_without_records_is_a_usage_error(tmp_path, capsys, text):
    path = tmp_path / "empty.jsonl"
    path.write_text(text)
    code, records, err = run(capsys, "replay", str(path))
    assert code == 2 and records == []
    assert "holds no records" in err


def test_out_naming_the_input_is_refused_and_the_input_kept(tmp_path, capsys):
    path = write_jsonl(tmp_path / "d.jsonl", [{"detections": [light("red")], "image_size": [380, 640]}])
    before = path.read_bytes()
    code, _, err = run(capsys, "replay", str(path), "--out", str(tmp_path / "." / "d.jsonl"))
    assert code == 2 and "writing there would overwrite it" in err
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    "argv, message_part",
    [
        (["replay", "/nonexistent/file.jsonl"], "cannot read"),
        (["replay", "FILE", "--config", "/nonexistent.yaml"], "cannot read config file"),
        (["replay", "FILE", "--set", "lights.buffer_size=0"], "buffer_size must be >= 1"),
        (["replay", "FILE", "--set", "nonsense"], "--set needs KEY=VALUE"),
        (["frobnicate"], "unknown command"),
    ],
)
def test_usage_errors_exit_2_with_a_message(tmp_path, capsys, argv, message_part):
    good = write_jsonl(tmp_path / "d.jsonl", [{"detections": [], "image_size": [1, 1]}])
    argv = [str(good) if a == "FILE" else a for a in argv]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert message_part in err
    assert "Traceback" not in err


def test_run_output_replays_to_the_same_decisions(tmp_path, capsys):
    """`run` records are valid `replay` input (checked here on hand-made records in run's schema)."""
    records = [{"frame": i, "source": f"f{i}", "light": "x", "light_raw": "x", "sign": "none", "message": "",
                "detections": [light(c)], "view": "stitched", "image_size": [720, 1280], "timings_ms": {}}
               for i, c in enumerate(["green", "green", "yellow"])]
    path = write_jsonl(tmp_path / "run.jsonl", records)
    code, out, _ = run(capsys, "replay", str(path))
    assert code == 0
    assert [r["light"] for r in out] == ["green", "green", "green"]  # [yellow, green, green]: 3 vs 6
    assert all(r["view"] == "stitched" for r in out)
