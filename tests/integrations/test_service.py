"""``tls-assist serve`` and its client: sessions, validation of requests, statistics, and the client's fallback
when the service is down or slow. Frames are the recorded CARLA frames; decisions come from scripted detectors."""

from __future__ import annotations

import base64
import http.client
import json
import logging
import socket
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from integration_helpers import always, example_paths, light, rig_views, running_service, sign, ScriptedDetector
from tls_assist.detection.yolo_decode import plan_letterbox
from tls_assist.integrations.client import Notice, ServiceError, TlsAssistClient, encode_frame, parse_address
from tls_assist.integrations.service import serve_main

RED = (light("red", 100), light("red", 400))
#: socket timeout of the clients of tests that are not about timeouts: on a loaded machine a session's first
#: step (opening it) can take longer than the client's 1 s default, and that is not what they test
PATIENT_S = 10.0


def raw_request(address, method, path, body=None, headers=None):
    host, port = parse_address(address)
    conn = http.client.HTTPConnection(host, port, timeout=10)
    payload = body if isinstance(body, (bytes, type(None))) else json.dumps(body).encode()
    conn.request(method, path, body=payload, headers=headers or {"Content-Type": "application/json"})
    response = conn.getresponse()
    data = json.loads(response.read())
    conn.close()
    return response.status, data


def views():
    v = rig_views(example_paths()[0])
    return v["front"], v["left"], v["right"]


def test_session_lifecycle_statistics_and_health():
    detector = always(*RED, sign("speed_60"))
    with running_service(detector) as (address, state):
        client = TlsAssistClient(address, mode="tls", overrides={"messages.phrases": "lmdrive"},
                                 timeout_s=PATIENT_S)
        opened = client.open()
        assert opened["created"] is True and client.rig["front"] == {"yaw": 0.0, "fov": 100.0, "width": 1200,
                                                                     "height": 900}
        assert client.open()["created"] is False  # same settings: the same session, state kept
        front, left, right = views()
        notice = client.step(front, left, right, colour_order="bgr")
        assert isinstance(notice, Notice) and notice.ok
        assert notice.message == "Be mindful of the red light ahead. Limit speed to 60 km/h."
        assert (notice.light, notice.sign, notice.view) == ("red", "speed_60", "stitched")
        assert notice.parts[:2] == ("Red light ahead. Limit speed to 60 km/h.", "Be mindful of the red light ahead.")
        assert detector.shapes[-1] == (720, 1280, 3)
        client.step(front, colour_order="bgr")  # the front view alone
        stats = client.stats()
        assert stats["frames"] == 2 and stats["errors"] == 0 and stats["messages"] == 2
        assert stats["latency_ms"]["mean"] > 0 and stats["latency_ms"]["max"] >= stats["latency_ms"]["p50"]
        health = client.health()
        assert health["status"] == "ok" and health["sessions"] == 1 and health["frames"] == 2
        assert client.reset() is True and state.sessions[client.session].resets == 1
        status, listing = raw_request(address, "GET", "/v1/sessions")
        assert status == 200 and [s["session"] for s in listing["sessions"]] == [client.session]
        client.close()
        assert state.sessions == {}


def test_each_session_has_its_own_temporal_state():
    # session A sees red then nothing: validation holds red; session B only ever sees nothing
    script = {"a": [RED, (), ()], "b": [(), (), ()]}
    calls = {"a": 0, "b": 0}

    class PerSession:
        class_names = ScriptedDetector.class_names

        def __init__(self):
            self.current = "a"

        def detect(self, image):
            found = script[self.current][calls[self.current]]
            calls[self.current] += 1
            return list(found)

    detector = PerSession()
    with running_service(detector) as (address, _):
        a = TlsAssistClient(address, session="route-a", timeout_s=PATIENT_S)
        b = TlsAssistClient(address, session="route-b", timeout_s=PATIENT_S)
        front = views()[0]
        out = {"a": [], "b": []}
        for _ in range(3):
            for name, client in (("a", a), ("b", b)):
                detector.current = name
                out[name].append(client.step(front, colour_order="bgr").light)
        assert out["a"] == ["red", "red", "red"]  # buffer of 3 keeps the red
        assert out["b"] == ["none", "none", "none"]


def frame_object(**changes):
    frame = encode_frame(np.full((300, 400, 3), 128, np.uint8), "rgb")
    frame.update(changes)
    return frame


def encoded(hw, suffix):
    """A PNG / JPEG frame object of a black image of ``hw`` pixels."""
    ok, data = cv2.imencode(suffix, np.zeros((*hw, 3), np.uint8))
    return {"encoding": suffix.lstrip("."), "data": base64.b64encode(data.tobytes()).decode()}


BAD_STEPS = [
    (b"not json", 400, "bad_json"),
    (b"[1, 2]", 400, "bad_json"),
    ({"frames": {}}, 400, "bad_request"),
    ({"frames": {"front": None}}, 400, "bad_request"),
    ({"frames": {"front": frame_object(), "rear": frame_object()}}, 400, "bad_request"),
    ({"frames": {"front": "pixels"}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object(data="!!!")}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object(shape=[300, 400])}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object(shape=[300, 401, 3])}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object(order="bgra")}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object(dtype="float32")}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object(encoding="webp")}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object(encoding="png")}}, 400, "bad_frame"),
    ({"frames": {"front": frame_object()}, "source": 5}, 400, "bad_request"),
    # a small file that declares more pixels than a frame may have is refused before it is decoded
    ({"frames": {"front": encoded((100, 9000), ".png")}}, 400, "bad_frame"),
    ({"frames": {"front": encoded((9000, 100), ".jpeg")}}, 400, "bad_frame"),
]


def test_bad_requests_get_clear_errors_and_the_service_keeps_running():
    with running_service(always(*RED), max_body_bytes=8 << 20) as (address, state):
        assert raw_request(address, "POST", "/v1/sessions/s1", {"mode": "tls"})[0] == 200
        for body, status, code in BAD_STEPS:
            got_status, reply = raw_request(address, "POST", "/v1/sessions/s1/step", body)
            assert (got_status, reply["error"]["code"]) == (status, code), body
            assert reply["error"]["message"]
        assert state.sessions["s1"].rejected == len(BAD_STEPS) - 2  # the two bad_json never reached the session
        others = [
            ("POST", "/v1/sessions/nope/step", {"frames": {"front": frame_object()}}, 404, "unknown_session"),
            ("POST", "/v1/sessions/bad%20id", {}, 400, "bad_session_id"),
            ("POST", "/v1/sessions/s2", {"mode": "off"}, 400, "bad_request"),
            ("POST", "/v1/sessions/s2", {"mode": ["tls"]}, 400, "bad_request"),
            ("POST", "/v1/sessions/s2", {"mode": {"a": 1}}, 400, "bad_request"),
            ("PUT", "/v1/sessions/s1", {}, 501, "not_implemented"),
            ("POST", "/v1/sessions/s2", {"mode": "tls", "overrides": ["x"]}, 400, "bad_request"),
            ("POST", "/v1/sessions/s2", {"mode": "tls", "overrides": {"lights.nope": 1}}, 400, "bad_config"),
            ("POST", "/v1/sessions/s1", {"mode": "tsr"}, 409, "session_conflict"),
            ("GET", "/v1/sessions/s1/step", None, 405, "method_not_allowed"),
            ("GET", "/v2/everything", None, 404, "not_found"),
            ("GET", "/v1/sessions/zzz/stats", None, 404, "unknown_session"),
        ]
        for method, path, body, status, code in others:
            got_status, reply = raw_request(address, method, path, body)
            assert (got_status, reply["error"]["code"]) == (status, code), path
        big = {"frames": {"front": encode_frame(np.zeros((2000, 2000, 3), np.uint8))}}
        assert raw_request(address, "POST", "/v1/sessions/s1/step", big)[1]["error"]["code"] == "too_large"
        # a blank front view is a valid request with an unusable frame: answered, counted as an error
        blank = {"frames": {"front": encode_frame(np.zeros((900, 1200, 3), np.uint8))}}
        status, reply = raw_request(address, "POST", "/v1/sessions/s1/step", blank)
        assert status == 200 and "blank" in reply["error"] and reply["message"] == ""
        # and after all that, the service still works
        status, reply = raw_request(address, "POST", "/v1/sessions/s1/step",
                                    {"frames": {"front": encode_frame(views()[0], "bgr")}})
        assert status == 200 and reply["message"] == "Red light ahead, stop the vehicle!"
        assert raw_request(address, "GET", "/health")[1]["status"] == "ok"


def test_a_negative_content_length_and_a_fallback_are_answered_in_json():
    with running_service(always(*RED)) as (address, state):
        assert raw_request(address, "POST", "/v1/sessions/s1", {"mode": "tls"})[0] == 200
        status, reply = raw_request(address, "POST", "/v1/sessions/s1/step", b"{}",
                                    headers={"Content-Length": "-5"})
        assert (status, reply["error"]["code"]) == (400, "bad_request") and "negative" in reply["error"]["message"]
        front, left, right = views()
        frames = {"front": encode_frame(front, "bgr"), "left": encode_frame(left[:200], "bgr"),
                  "right": encode_frame(right, "bgr")}
        status, reply = raw_request(address, "POST", "/v1/sessions/s1/step", {"frames": frames})
        assert status == 200 and reply["view"] == "fallback" and reply["error"] is None
        assert any("left" in reason for reason in reply["reasons"])  # why it was not stitched


def test_a_model_the_request_names_that_cannot_load_is_the_requests_mistake(tmp_path):
    from tls_assist.integrations.service import RequestError, ServiceState

    with pytest.raises(RequestError) as info:
        ServiceState().open("s1", {"overrides": {"detection.light_model": str(tmp_path / "none.onnx"),
                                                 "detection.sign_model": str(tmp_path / "none.onnx")}})
    assert (info.value.status, info.value.code) == (400, "model_error") and "none.onnx" in info.value.message


@pytest.mark.parametrize("args, message", [
    (["--port", "99999"], "--port must lie in 0..65535"),
    (["--port", "-1"], "--port must lie in 0..65535"),
    (["--max-sessions", "0"], "--max-sessions must be >= 1"),
    (["--idle-timeout", "nan"], "--idle-timeout must be a number > 0"),
    (["--max-body-mb", "-1"], "--max-body-mb must be a number > 0"),
])
def test_serve_refuses_unusable_settings_before_starting(capsys, args, message):
    from tls_assist.cli.main import main

    assert main(["serve", "--no-preload", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_png_frames_and_a_failing_detector():
    detector = ScriptedDetector(lambda i: RED)
    with running_service(detector) as (address, state):
        raw_request(address, "POST", "/v1/sessions/p", {"mode": "tlr"})
        ok, png = cv2.imencode(".png", views()[0])
        frame = {"encoding": "png", "data": base64.b64encode(png.tobytes()).decode()}
        status, reply = raw_request(address, "POST", "/v1/sessions/p/step", {"frames": {"front": frame}})
        assert status == 200 and reply["light"] == "red" and reply["view"] == "single"
        detector.fail = True  # the pipeline answers a failing detector with an error for that frame
        status, reply = raw_request(address, "POST", "/v1/sessions/p/step", {"frames": {"front": frame}})
        assert status == 200 and "detection failed" in reply["error"] and reply["message"] == ""
        assert state.sessions["p"].errors == 1
        detector.fail = False
        assert raw_request(address, "POST", "/v1/sessions/p/step", {"frames": {"front": frame}})[0] == 200


def test_client_falls_back_when_the_service_is_down(caplog):
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    client = TlsAssistClient("127.0.0.1:%d" % port, timeout_s=0.5, retry_s=60)
    with pytest.raises(ServiceError):
        client.health()
    caplog.set_level(logging.WARNING)
    front = views()[0]
    first = client.step(front, colour_order="bgr")
    assert not first.ok and first.message == "" and "refused" in first.error.lower()
    started = time.monotonic()
    for _ in range(5):
        assert client.step(front, colour_order="bgr").message == ""
    assert time.monotonic() - started < 0.2  # not asked again within retry_s
    assert client.failures["down"] == 1
    assert sum("unreachable" in r.getMessage() for r in caplog.records) == 1
    assert client.reset() in (True, False) and client.stats() is None
    client.close()


def test_client_times_out_on_a_service_that_never_answers():
    with socket.socket() as silent:  # accepts connections, never replies
        silent.bind(("127.0.0.1", 0))
        silent.listen(5)
        client = TlsAssistClient("127.0.0.1:%d" % silent.getsockname()[1], timeout_s=0.3)
        started = time.monotonic()
        notice = client.step(views()[0], colour_order="bgr")
        assert time.monotonic() - started < 1.5
        assert not notice.ok and client.failures["timeout"] == 1


def test_client_rejects_unusable_frames_without_asking():
    client = TlsAssistClient("127.0.0.1:9")
    notice = client.step(np.zeros((10, 10), np.uint8))
    assert not notice.ok and "frame not sent" in notice.error and client.failures["bad_frame"] == 1
    assert client.requests == 0


def test_client_reopens_a_session_the_service_lost():
    with running_service(always(*RED)) as (address, state):
        client = TlsAssistClient(address, session="lost", timeout_s=PATIENT_S)
        front = views()[0]
        assert client.step(front, colour_order="bgr").ok
        state.sessions.clear()  # e.g. the service was restarted
        notice = client.step(front, colour_order="bgr")
        assert notice.ok and notice.light == "red" and "lost" in state.sessions


def test_encode_frame_drops_alpha_and_parse_address():
    bgra = np.zeros((2, 3, 4), np.uint8)
    bgra[..., 0] = 7
    frame = encode_frame(bgra, "bgra")
    assert frame["shape"] == [2, 3, 3] and frame["order"] == "bgr"
    assert base64.b64decode(frame["data"])[:3] == bytes([7, 0, 0])
    assert parse_address("http://localhost:9000/") == ("localhost", 9000)
    assert parse_address(":7000") == ("127.0.0.1", 7000)


def test_serve_main_fails_fast_on_a_missing_model_or_busy_port(tmp_path, capsys):
    config = tmp_path / "c.yaml"
    missing = tmp_path / "missing.onnx"
    config.write_text(f"detection:\n  light_model: {missing}\n  sign_model: {missing}\n")
    assert serve_main(["--config", str(config), "--port", "0"]) == 2
    assert "missing.onnx" in capsys.readouterr().err
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        assert serve_main(["--no-preload", "--port", str(busy.getsockname()[1])]) == 2
        assert "cannot listen" in capsys.readouterr().err


def test_the_service_process_starts_answers_and_stops_on_ctrl_c():
    import re
    import signal
    import subprocess
    import sys

    from tls_assist.config import DEFAULT_MODEL

    process = subprocess.Popen([sys.executable, "-m", "tls_assist.integrations.service", "--port", "0",
                                "--no-preload", "--log-level", "warning"],
                               stderr=subprocess.PIPE, text=True, cwd=str(Path(__file__).resolve().parents[2]),
                               # a non-interactive shell starts background jobs with SIGINT ignored, and a child
                               # inherits that: the service gets the Ctrl-C a terminal would deliver
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = process.stderr.readline()
        match = re.search(r"listening on http://([\d.]+):(\d+)", line)
        assert match, line
        address = "%s:%s" % match.groups()
        status, health = raw_request(address, "GET", "/health")
        assert status == 200 and health["status"] == "ok" and health["sessions"] == 0
        status, reply = raw_request(address, "POST", "/v1/sessions/route-1", {"mode": "tls"})
        if DEFAULT_MODEL.is_file():
            assert status == 200 and reply["created"] is True
        else:  # no model yet: a clear error, and the service goes on
            assert status == 500 and reply["error"]["code"] == "model_error"
            assert raw_request(address, "GET", "/health")[0] == 200
    finally:
        process.send_signal(signal.SIGINT)
        try:
            _, err = process.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()  # never leave a listening service behind a failed test
            raise
    assert process.returncode == 0 and "stopped" in err


@pytest.mark.parametrize("int8_dot_product, builds", [
    (True, 1),  # one int8 build for single frames and the panorama
    (False, 2),  # float for single frames, the 7-bit build for the panorama (detection.int8: auto)
])
def test_sessions_share_the_loaded_model(monkeypatch, int8_dot_product, builds):
    import tls_assist.pipeline as pipeline_module
    from tls_assist.detection import cpu_features

    monkeypatch.setattr(cpu_features, "has_int8_dot_product", lambda flags=None: int8_dot_product)
    loaded = []

    class FakeOnnx:
        class_names = ScriptedDetector.class_names

        def __init__(self, path, thresholds, *settings):
            loaded.append(sorted(thresholds))
            self.model_classes = list(self.class_names)  # what coarse-to-fine asks: the classes and their floors
            self.thresholds = np.full(len(self.class_names), 0.25, np.float32)

        def detect(self, image):
            return list(RED)

        def detect_at(self, image, floors):  # the frame's pass with the small lights' windows proposed lower
            return list(RED)

        def detect_windows(self, image, corners, size, side):  # the second look finds nothing more
            return []

        fixed_hw = None  # what the coarse pass asks of a session: input shape, rows seen, letterbox

        def seen_height(self, height):
            return height

        def plan(self, hw):
            return plan_letterbox(hw, 1280, None)

    classifiers = []

    class FakeCrop:
        """Agrees with a red light / a stop sign, whatever it is shown."""

        def __init__(self, path):
            self.classes = ["red", "background"] if "light" in str(path) else ["stop", "background"]
            self.family = frozenset(self.classes[:1])
            self.path = path
            classifiers.append(path)

        def probabilities(self, image, boxes):
            return np.tile(np.array([[1.0, 0.0]], np.float32), (len(boxes), 1))

    monkeypatch.setattr(pipeline_module, "OnnxDetector", FakeOnnx)
    monkeypatch.setattr(pipeline_module, "CropClassifier", FakeCrop)
    with running_service() as (address, state):
        for session in ("r1", "r2", "r3"):
            assert raw_request(address, "POST", "/v1/sessions/" + session, {"mode": "tls"})[0] == 200
        assert len(loaded) == builds  # one fused model, loaded once per build, for lights and signs of every session
        assert len(classifiers) == 2  # and one light and one sign crop classifier
        assert raw_request(address, "POST", "/v1/sessions/t1", {"mode": "tlr"})[0] == 200
        assert len(loaded) == 2 * builds and all("stop" not in t for t in loaded[builds:])  # TLR: no sign classes
        first, second = state.sessions["r1"].pipeline, state.sessions["r2"].pipeline
        assert first.detectors["lights"] is second.detectors["lights"] is first.detectors["signs"]
        # the panorama's coarse-to-fine stage is shared too, and runs one inference at a time with the single-frame
        # stage where both run over the same session (one input buffer)
        pano = first.panorama_detectors["lights"]
        assert pano is second.panorama_detectors["lights"] and pano is not first.detectors["lights"]
        assert (pano._lock is first.detectors["lights"]._lock) == (builds == 1)
        frame = {"frames": {"front": encode_frame(views()[0], "bgr")}}
        status, reply = raw_request(address, "POST", "/v1/sessions/r2/step", frame)
        assert status == 200 and reply["light"] == "red"


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("bad", ["grayscale", "ragged"])
def test_client_drops_an_unusable_side_view_and_the_service_uses_the_front_view(side, bad, caplog):
    with running_service(always(*RED)) as (address, state):
        client = TlsAssistClient(address, mode="tlr", timeout_s=PATIENT_S)
        front, left, right = views()
        given = {"left": left, "right": right}
        given[side] = given[side][:, :, 0] if bad == "grayscale" else (7, given[side])
        caplog.set_level(logging.WARNING)
        notice = client.step(front, given["left"], given["right"], colour_order="bgr")
        assert notice.ok and notice.message == "Red light ahead, stop the vehicle!" and notice.view == "fallback"
        assert len(notice.notes) == 1 and notice.notes[0].startswith(side + " view dropped")
        assert client.dropped_views[side] == 1 and client.failures["bad_frame"] == 0
        client.step(front, given["left"], given["right"], colour_order="bgr")
        assert sum((side + " view dropped") in r.getMessage() for r in caplog.records) == 1  # logged once
        # a bad FRONT view is still an error for that tick, and nothing is sent
        requests = client.requests
        failed = client.step(front[:, :, 0], left, right, colour_order="bgr")
        assert not failed.ok and "front view unusable" in failed.error and client.requests == requests
        client.close()


@pytest.mark.parametrize("timeout_s", [float("inf"), float("nan"), 0, -1, 1e10, True, "soon"])
def test_client_refuses_an_unusable_timeout(timeout_s):
    with pytest.raises(ValueError, match="timeout_s must be a number of seconds > 0 and at most 86400"):
        TlsAssistClient("127.0.0.1:9", timeout_s=timeout_s)


def test_a_request_that_fails_in_the_client_leaves_no_half_sent_connection():
    with running_service(always(*RED)) as (address, _):
        client = TlsAssistClient(address, timeout_s=PATIENT_S)
        with pytest.raises(ServiceError) as failure:  # not OverflowError from socket.py
            client.open(timeout_s=float("inf"))
        assert failure.value.kind == "client_error" and client._conn is None
        notice = client.step(views()[0], colour_order="bgr")  # starts clean: no CannotSendRequest
        assert notice.ok and notice.light == "red"
        client.close()


def test_client_step_never_raises_on_a_fault_in_the_client(monkeypatch):
    with running_service(always(*RED)) as (address, _):
        client = TlsAssistClient(address, timeout_s=PATIENT_S)

        def broken(data):
            raise KeyError("client bug")

        with monkeypatch.context() as patch:
            patch.setattr(Notice, "from_record", staticmethod(broken))
            notice = client.step(views()[0], colour_order="bgr")
        assert not notice.ok and "client bug" in notice.error and client.failures["client_error"] == 1
        assert client.step(views()[0], colour_order="bgr").ok
        client.close()
