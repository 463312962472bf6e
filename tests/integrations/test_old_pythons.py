"""The client side on a real Python 3.7 / 3.8 (the agents' environments): the client, the LMDrive drop-in and the
wrapper agent, talking to a service run here. Runs for each interpreter listed in ``TLSA_TEST_PYTHONS``
(colon-separated paths of interpreters that have numpy, e.g. ``/tmp/py37/bin/python:/tmp/py38/bin/python``);
skipped when none is given."""

from __future__ import annotations

import os
import subprocess
import textwrap
from pathlib import Path

import pytest

from integration_helpers import always, light, running_service, sign

REPO = Path(__file__).resolve().parents[2]
PYTHONS = [p for p in os.environ.get("TLSA_TEST_PYTHONS", "").split(":") if p]

SCRIPT = textwrap.dedent('''
    import os, sys
    import numpy as np
    address, folder = sys.argv[1], sys.argv[2]
    rng = np.random.RandomState(0)
    front = rng.randint(0, 255, (900, 1200, 3)).astype(np.uint8)
    side = rng.randint(0, 255, (300, 400, 3)).astype(np.uint8)

    from tls_assist.integrations.client import TlsAssistClient
    from tls_assist.integrations.settings import Settings
    from tls_assist.integrations.lmdrive import LMDriveNotice
    from tls_assist.integrations import bevdriver, sensors
    client = TlsAssistClient(address, session="old-python")
    notice = client.step(front, side, side, colour_order="rgb")
    assert notice.ok and notice.light == "red", notice
    drop_in = LMDriveNotice(Settings(service=address))
    text = drop_in.traffic_notice({"rgb_front": front, "rgb_left": side, "rgb_right": side})
    assert text == "Be mindful of the red light ahead. Please halt your vehicle immediately.", text
    assert bevdriver.compose_text("Drive safely.", [text, "Red light ahead."])[1] == "Red light ahead."

    agent_file = os.path.join(folder, "old_python_agent.py")
    with open(agent_file, "w") as handle:
        handle.write(
            "from tls_assist.integrations.agent import AutonomousAgent\\n"
            "def get_entry_point():\\n    return 'OldAgent'\\n"
            "class Control(object):\\n    pass\\n"
            "class OldAgent(AutonomousAgent):\\n"
            "    def setup(self, conf):\\n        self.seen = []\\n"
            "    def sensors(self):\\n        return []\\n"
            "    def run_step(self, input_data, timestamp):\\n"
            "        self.seen.append(input_data.get('tls_assist_notice'))\\n        return Control()\\n")
    os.environ["TLS_ASSIST_AGENT"] = agent_file
    os.environ["TLS_ASSIST_SERVICE"] = address
    sys.path.insert(0, os.path.join("tls_assist", "integrations", "entry"))
    import tls_assist_agent
    agent = getattr(tls_assist_agent, tls_assist_agent.get_entry_point())(os.path.join(folder, "conf.py"))
    ids = [s["id"] for s in agent.sensors()]
    assert ids == ["tls_assist_front", "tls_assist_left", "tls_assist_right"], ids
    bgra = lambda a: np.concatenate([a[:, :, ::-1], np.full(a.shape[:2] + (1,), 255, np.uint8)], axis=2)
    data = {"tls_assist_front": (7, bgra(front)), "tls_assist_left": (7, bgra(side)),
            "tls_assist_right": (7, bgra(side))}
    agent.run_step(data, 0.0)
    assert agent._tls_wrapped.seen == [(7, "Red light ahead, stop the vehicle! Stop sign ahead, come to a "
                                           "complete stop.")], agent._tls_wrapped.seen
    agent.destroy()
    core = [m for m in sys.modules if m in ("cv2", "onnxruntime", "yaml", "tls_assist.pipeline")]
    assert not core, core
    print("OK", sys.version.split()[0])
''')


@pytest.mark.skipif(not PYTHONS, reason="no old interpreters given in TLSA_TEST_PYTHONS")
@pytest.mark.parametrize("python", PYTHONS)
def test_client_side_on_an_old_python(python, tmp_path):
    with running_service(always(light("red", 100), light("red", 400), sign("stop"))) as (address, state):
        env = {k: v for k, v in os.environ.items() if not k.startswith(("TLS_ASSIST_", "PYTHON"))}
        env["PYTHONPATH"] = str(REPO)
        out = subprocess.run([python, "-c", SCRIPT, address, str(tmp_path)], cwd=str(REPO), env=env,
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr[-3000:]
        assert out.stdout.startswith("OK 3."), out.stdout
