"""multigrasp view: the recall's scene read back, and served to a real headless browser."""

import json
import os
import shutil
import signal
import socket
import subprocess
from pathlib import Path

import numpy as np
import pytest

from multigrasp.assets import SAMPLES
from multigrasp.cli import main
from multigrasp.errors import MultigraspError
from multigrasp.recall.view import load_views, serve

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FRAME = sorted(SAMPLES.glob("*_depth.png"))[0]


@pytest.fixture(scope="module")
def recalled(tmp_path_factory):
    out = tmp_path_factory.mktemp("view")
    assert main(["recall", str(FRAME), "--out", str(out)]) == 0
    return out


def _graspable(recall_json):
    return [m for m in json.loads(recall_json.read_text())["methods"] if m["graspable"]]


def test_every_graspable_method_is_a_posed_hand_with_its_certainty(recalled):
    frames = load_views(recalled)
    assert list(frames) == [FRAME.stem]
    (view,) = frames[FRAME.stem]
    methods = _graspable(next(recalled.rglob("recall.json")))
    assert len(view.hands) == len(methods) >= 1
    for (label, mesh, _), m in zip(view.hands, methods):  # in recall.json's order
        assert label.startswith(f"channel {m['channel']}: certainty {m['certainty']:.2f}")
        # the hand lies at the method's grasp point (scene.glb is y-up: y and z turned)
        point = np.array(m["point_m"]) * [1, -1, -1]
        assert np.linalg.norm(mesh.vertices - point, axis=1).min() < 0.03
    assert len(view.points) > 100


def test_a_hand_recall_could_not_clear_says_so(recalled, tmp_path):
    copy = tmp_path / "out"
    shutil.copytree(recalled, copy)
    path = next(copy.rglob("recall.json"))
    data = json.loads(path.read_text())
    first = _graspable(path)[0]
    for m in data["methods"]:
        if m["channel"] == first["channel"]:
            m["configuration"]["clear"] = False
    path.write_text(json.dumps(data))
    labels = [label for label, *_ in load_views(copy)[FRAME.stem][0].hands]
    said = [x for x in labels if x.endswith("not clear of what the camera sees")]
    assert len(said) == 1 and said[0].startswith(f"channel {first['channel']}:")


def test_a_folder_without_a_scene_is_a_clear_error(tmp_path):
    with pytest.raises(MultigraspError, match="multigrasp recall"):
        load_views(tmp_path)
    (tmp_path / "object_0").mkdir()
    (tmp_path / "object_0" / "scene.glb").write_bytes(b"glTF not really")
    with pytest.raises(MultigraspError, match="not a readable glTF"):
        load_views(tmp_path)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _chromium(url: str, profile: Path, *args: str) -> str | None:
    """Headless Chromium on ``url``: its stdout, or None when it hung. Each call has its
    own profile (a second call on the default one can wait on the first's lock) and its
    own process group, so a hung browser is killed with its renderers."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--use-gl=swiftshader"]
    cmd += ["--enable-unsafe-swiftshader", "--window-size=1200,800", f"--user-data-dir={profile}"]
    cmd += ["--virtual-time-budget=20000", *args, url]
    with subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True
    ) as browser:
        try:
            return browser.communicate(timeout=90)[0]
        except subprocess.TimeoutExpired:
            os.killpg(browser.pid, signal.SIGKILL)
            browser.communicate()
            return None


@pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (Debian package chromium)")
def test_the_page_loads_in_a_browser_with_every_hand_in_the_scene(recalled, tmp_path):
    import cv2

    labels = [
        f"channel {m['channel']}: certainty {m['certainty']:.2f}"
        for m in _graspable(next(recalled.rglob("recall.json")))
    ]
    (view,) = load_views(recalled)[FRAME.stem]
    hues = [
        cv2.cvtColor(np.uint8([[rgb[::-1]]]), cv2.COLOR_BGR2HSV)[0, 0, 0] for *_, rgb in view.hands
    ]

    def drawn(shot) -> list[int]:
        """Pixels of each method's colour (shaded: its hue, saturated)."""
        hsv = cv2.cvtColor(cv2.imread(str(shot)), cv2.COLOR_BGR2HSV)
        coloured = hsv[..., 1] > 120
        return [
            int((coloured & (np.abs(hsv[..., 0].astype(int) - int(h)) <= 6)).sum()) for h in hues
        ]

    server = serve(recalled, port=_free_port())
    try:
        url = f"http://127.0.0.1:{server.get_port()}"
        # a loaded machine can take the page's picture before the scene has arrived over
        # its websocket, and a headless browser now and then hangs: a few tries
        dom, shot = "", tmp_path / "view.png"
        for attempt in range(3):
            dom = _chromium(url, tmp_path / f"dom{attempt}", "--dump-dom") or ""
            dom = dom.replace("<wbr>", "")  # breaks in labels
            shot.unlink(missing_ok=True)
            _chromium(url, tmp_path / f"shot{attempt}", f"--screenshot={shot}")
            if shot.exists() and all(x in dom for x in labels) and min(drawn(shot)) > 300:
                break
    finally:
        server.stop()
    for label in labels:  # each hand's toggle
        assert label in dom
    assert shot.exists(), "Chromium took no screenshot in 3 tries"
    assert min(drawn(shot)) > 300, drawn(shot)  # each hand in the picture
