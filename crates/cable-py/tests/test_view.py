"""python -m cable.view as a user sees it: the view on simulated boards in a subprocess,
the page in headless Chromium (Debian's `chromium`, installed by scripts/view-setup.sh),
screenshots, and the scene the server holds (its state file).

Skipped without viser, websocket-client or Chromium, unless CABLE_TEST_VIEW=1 (set by
scripts/test.sh after scripts/view-setup.sh), which makes a missing piece a failure."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import cable
from conftest import REPO

REQUIRED = os.environ.get("CABLE_TEST_VIEW") == "1"
CALIB = os.path.join(REPO, "data", "calibration", "thesis_robot.json")


def _need():
    import importlib.util

    import browser

    missing = [m for m in ("viser", "websocket") if importlib.util.find_spec(m) is None]
    if browser.chromium_path() is None:
        missing.append("chromium")
    if missing:
        if REQUIRED:
            pytest.fail(f"CABLE_TEST_VIEW=1 but {missing} missing: bash scripts/view-setup.sh")
        pytest.skip(f"{missing} not installed (bash scripts/view-setup.sh)")


@pytest.fixture
def view(tmp_path):
    """Starts `python -m cable.view` with the given flags; yields (address, state())."""
    _need()
    import browser

    procs = []

    def start(*flags):
        state = tmp_path / f"state{len(procs)}.json"
        port = browser.free_port()
        p = subprocess.Popen(
            [sys.executable, "-m", "cable.view", *flags, "--http-port", str(port), "--state-file", str(state)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "CABLE_STATE_DIR": str(tmp_path / "cable-state")},
        )
        procs.append(p)
        line = p.stdout.readline()
        assert line.startswith("cable view: http://127.0.0.1:"), (line, p.stderr.read() if p.poll() else "")
        address = line.split()[2]
        assert address == f"http://127.0.0.1:{port}/"

        def read():
            deadline = time.monotonic() + 10
            while True:
                try:
                    return json.loads(state.read_text())
                except (OSError, ValueError):
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.05)

        return address, read

    yield start
    for p in procs:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
        p.stdout.close()
        p.stderr.close()


def _wait(read, pred, timeout_s=20):
    deadline = time.monotonic() + timeout_s
    while True:
        s = read()
        if pred(s):
            return s
        if time.monotonic() > deadline:
            raise AssertionError(f"view state never satisfied the condition: {s}")
        time.sleep(0.1)


def _pixels_near(png, rgb, tol=40):
    mpl = pytest.importorskip("matplotlib.image")
    img = (mpl.imread(png)[..., :3] * 255).astype(int)
    return int(np.sum(np.all(np.abs(img - np.array(rgb)) <= tol, axis=-1)))


def test_live_view_draws_the_cable_and_jogs_the_board(view, tmp_path):
    import browser
    from cable.view import SECTION_COLORS

    robot = cable.Robot.load(CALIB)
    address, read = view("--calib", CALIB)
    with browser.Chromium() as page:
        page.navigate(address)
        page.wait_for("document.querySelectorAll('button').length >= 15")
        s = _wait(read, lambda s: s["clients"] >= 1)
        # a backbone (tube) per section of the calibration, the tip, trail, frame, grid
        sections = sorted(n for n in s["nodes"] if re.fullmatch(r"/cable/section\d+", n))
        assert sections == [f"/cable/section{j}" for j in range(len(robot))]
        assert {"/tip", "/trail", "/base", "/grid", "/target"} <= set(s["nodes"])
        before = s["drawn"]["position"]
        assert before == [0] * 6
        # press board 0's "z" (wind tendon 1) and board 1's "x" (wind tendon 2) on the page
        for label, n in (("z wind T1", 3), ("x wind T2", 0)):
            for _ in range(n):
                assert page.click_button(label), label
                time.sleep(0.45)
        s = _wait(read, lambda s: s["drawn"]["position"][0] >= 10)
        # the status line stays clear of errors
        assert "error" not in s["status"], s["status"]
        # the drawn tip (the tip node of the server's scene) is robot.tip of the drawn counts
        drawn = np.array(s["drawn"]["position"], dtype=float)
        assert drawn[0] > 0 and np.all(drawn[1:] == 0), drawn
        expected = robot.tip(drawn)
        np.testing.assert_allclose(s["tip_node_m"], expected, atol=1e-6)
        # and the readout (written by the same redraw) says the same in mm, naming the line
        mm = [float(v) for v in re.findall(r"(-?\d+\.\d) mm", s["readout"])]
        np.testing.assert_allclose(mm, expected * 1e3, atol=0.051)
        assert s["readout"].endswith(f"line {s['drawn']['lines']}"), s["readout"]
        time.sleep(1.0)
        shot = tmp_path / "view.png"
        page.screenshot(str(shot))
    # the screenshot shows both sections' tubes in their colours
    assert _pixels_near(shot, SECTION_COLORS[0]) > 100
    assert _pixels_near(shot, SECTION_COLORS[1]) > 100


def test_replay_plays_a_recording(view, tmp_path):
    import browser

    rec = tmp_path / "run.csv"
    with cable.connect(sim_boards=1) as rig:
        rig.send("zzz")
        rig.record(rec, 0.3)
        rig.send("aaa")
        rig.record(tmp_path / "rest.csv", 0.0)
    address, read = view("--replay", str(rec))
    with browser.Chromium() as page:
        page.navigate(address)
        page.wait_for("[...document.querySelectorAll('input')].length > 0")
        s = _wait(read, lambda s: s["draws"] > 20)
        assert "/cable/section0" in s["nodes"] and "/target" not in s["nodes"]
        # it plays: the drawn time advances and wraps within the recording
        t0 = s["drawn"]["t_s"]
        s = _wait(read, lambda s: s["drawn"]["t_s"] != t0)
        rows = np.loadtxt(rec, delimiter=",", skiprows=1)
        assert rows[0, 0] <= s["drawn"]["t_s"] <= rows[-1, 0]
        k = np.searchsorted(rows[:, 0], s["drawn"]["t_s"], side="right") - 1
        assert s["drawn"]["position"] == rows[k, 5:8].astype(int).tolist()
