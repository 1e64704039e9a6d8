"""A real Label Studio server: pre-labels in as predictions, accepted as annotations, exported,
imported back — the masks sent come back pixel for pixel.

Label Studio is not in any extra (about 1 GB of Django and friends); the test finds it as
``$EDGESEG_LABEL_STUDIO`` (the ``label-studio`` executable), on ``PATH``, or in
``.venv/label-studio/`` (a venv of its own, docs/real-data.md), and is skipped without it.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgeseg.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
FRAMES = ROOT / "tests" / "data" / "warehouse"
TOKEN = "0123456789abcdef0123456789abcdef01234567"
START_TIMEOUT_S = 900  # first start migrates a fresh database: minutes on a busy machine

pytestmark = pytest.mark.slow


def _label_studio() -> str | None:
    for candidate in (os.environ.get("EDGESEG_LABEL_STUDIO"), shutil.which("label-studio"),
                      str(ROOT / ".venv" / "label-studio" / "bin" / "label-studio")):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Api:
    """The few Label Studio REST calls the loop needs (token auth, JSON in and out)."""

    def __init__(self, base: str) -> None:
        self.base = base

    def call(self, method: str, path: str, body: object = None) -> object:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.base + path, data=data, method=method, headers={
            "Authorization": f"Token {TOKEN}", "Content-Type": "application/json"})
        with urllib.request.urlopen(request, timeout=120) as response:
            text = response.read()
        return json.loads(text) if text else None


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    executable = _label_studio()
    if executable is None:
        pytest.skip("Label Studio not installed (set EDGESEG_LABEL_STUDIO or see docs/real-data.md)")
    data_dir = tmp_path_factory.mktemp("label-studio")
    port = _free_port()
    env = {**os.environ, "LABEL_STUDIO_DISABLE_SIGNUP_WITHOUT_LINK": "true",
           "LABEL_STUDIO_ENABLE_LEGACY_API_TOKEN": "true"}
    log = open(data_dir / "server.log", "wb")  # noqa: SIM115 (closed below)
    process = subprocess.Popen(
        [executable, "start", "--no-browser", "--internal-host", "127.0.0.1", "-p", str(port),
         "--data-dir", str(data_dir / "data"), "--username", "edgeseg@example.com",
         "--password", "edgeseg-test", "--user-token", TOKEN],
        stdout=log, stderr=subprocess.STDOUT, env=env, cwd=data_dir)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if process.poll() is not None:
                pytest.fail(f"Label Studio exited with {process.returncode}: "
                            f"{(data_dir / 'server.log').read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(base + "/health", timeout=5) as response:
                    if response.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"Label Studio did not answer on {base} in {START_TIMEOUT_S} s")
            time.sleep(2)
        yield Api(base)
    finally:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
        log.close()


def test_label_studio_round_trip(server, tmp_path):
    pre = tmp_path / "pre"
    assert main(["prelabel", str(FRAMES), "--format", "label-studio", "--out", str(pre),
                 "--threads", "1", "--no-progress"]) == 0
    project = server.call("POST", "/api/projects", {
        "title": "edgeseg round trip", "label_config": (pre / "label_config.xml").read_text()})
    tasks = json.loads((pre / "tasks.json").read_text())
    server.call("POST", f"/api/projects/{project['id']}/import", tasks)
    stored = server.call("GET", f"/api/tasks?project={project['id']}&page_size=100")
    stored = stored["tasks"] if isinstance(stored, dict) else stored
    assert len(stored) == len(tasks)
    # The annotator accepts every prediction, except one frame left for later.
    for task in stored[:-1]:
        prediction = server.call("GET", f"/api/predictions?task={task['id']}")
        prediction = prediction[0] if isinstance(prediction, list) else prediction["results"][0]
        server.call("POST", f"/api/tasks/{task['id']}/annotations",
                    {"result": prediction["result"], "parent_prediction": prediction["id"]})
    export = server.call("GET", f"/api/projects/{project['id']}/export?exportType=JSON")
    (tmp_path / "export.json").write_text(json.dumps(export))
    out = tmp_path / "dataset"
    assert main(["import-labels", str(tmp_path / "export.json"), "--format", "label-studio",
                 "--frames", str(FRAMES), "--out", str(out)]) == 0
    skipped = stored[-1]["data"]["frame"]
    names = sorted(p.stem for p in (out / "label").glob("*.png"))
    assert names == sorted(t["data"]["frame"] for t in tasks if t["data"]["frame"] != skipped)
    for name in names:
        sent = cv2.imread(str(pre / "masks" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        back = cv2.imread(str(out / "label" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(back, sent)
