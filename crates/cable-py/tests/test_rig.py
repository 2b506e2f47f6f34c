"""cable.connect / cable.Rig against simulated boards: the built-in simulator, and the
thesis firmware in simavr when CABLE_TEST_THESIS=1 (scripts/test.sh sets it once
scripts/firmware-setup.sh built the emulator)."""

import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

import cable
from cable.errors import (
    ArgumentTypeError,
    BoardSilentError,
    DomainError,
    SettleWarning,
    CommandError,
    GotoError,
    LimitError,
    PortError,
    RigError,
    RigTimeoutError,
    UnknownNameError,
)

from conftest import REPO

THESIS = os.environ.get("CABLE_TEST_THESIS") == "1"
CALIB = os.path.join(REPO, "data", "calibration", "thesis_robot.json")
FIRMWARES = ["builtin", pytest.param("thesis", marks=pytest.mark.skipif(not THESIS, reason="CABLE_TEST_THESIS=1 not set"))]

GOTO_KEYS = {
    "board", "elapsed_s", "firmware", "moves", "outcome", "position", "position_error_counts", "reached",
    "target", "tip", "tolerance",
}
XYZ_KEYS = {
    "elapsed_s", "firmware", "ik_converged", "ik_residual_m", "moves", "planned_tip_m", "position",
    "position_error_counts", "reached", "target_counts", "target_m", "tip_error_m", "tip_m", "tip_tolerance_m",
}


@pytest.fixture(autouse=True)
def state_dir(tmp_path, monkeypatch):
    d = tmp_path / "state"
    monkeypatch.setenv("CABLE_STATE_DIR", str(d))
    return d


def test_sim_kinds_are_cable_serials():
    assert cable.rig.SIM_KINDS[0] == "builtin"
    assert "thesis" in cable.rig.SIM_KINDS


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_sample_and_stream(firmware):
    with cable.connect(sim_boards=2, firmware=firmware) as rig:
        assert rig.n_boards == 2 and rig.sim_kind == firmware
        s = rig.sample()
        assert set(s) == {"t_s", "counts", "position", "tip_m"}
        assert s["counts"].shape == (2, 3) and s["counts"].dtype == np.int64
        assert s["position"].shape == (2, 3) and s["position"].dtype == np.int64
        # the synthetic calibration of simulated boards places the tip: straight up at zero
        np.testing.assert_allclose(s["tip_m"], rig.robot.tip(s["position"].reshape(-1).astype(float)), atol=1e-9)
        samples = list(rig.stream(duration_s=0.6))
        # 9600 baud, ~8-byte lines: about 120 lines/s per board at full speed (an
        # emulator on a busy machine runs slower); one sample per line
        assert len(samples) > 10, len(samples)
        t = [x["t_s"] for x in samples]
        assert all(b >= a for a, b in zip(t, t[1:]))
        assert t[-1] - t[0] > 0.3
    assert rig.closed
    with pytest.raises(RigError, match="closed"):
        rig.sample()


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_goto_reaches_and_reports_the_cli_keys(firmware):
    with cable.connect(sim_boards=1, firmware=firmware) as rig:
        r = rig.goto([30, 0, 15])
        assert set(r) == GOTO_KEYS
        assert r["firmware"] == "D.9"  # the built-in simulator and the thesis sketch both
        assert r["position_error_counts"] == (np.array(r["target"]) - r["position"]).tolist()
        assert r["reached"] is True and r["outcome"] == {"kind": "reached"}
        assert r["board"] == 0 and r["target"] == [30, 0, 15]
        err = np.abs(np.array(r["position"]) - [30, 0, 15])
        assert np.all(err <= np.array(r["tolerance"])), r
        assert r["moves"] >= 6  # ~5 counts per move: 30 + 15 counts need at least 6
        # the tip reported is the model's at the final positions, and the sample agrees
        s = rig.sample()
        np.testing.assert_array_equal(s["position"][0], r["position"])
        np.testing.assert_allclose(r["tip"], rig.robot.tip(np.array(r["position"], dtype=float)), atol=1e-9)


def test_goto_on_cable_fw_boards_is_exact():
    """Our firmware's simulated board moves by count: the goto ends on the target."""
    with cable.connect(sim_boards=1, firmware="cable-fw") as rig:
        assert rig.sim_kind == "cable-fw"
        r = rig.goto([30, 0, 15])
        assert set(r) == GOTO_KEYS
        assert r["firmware"] == "cable-fw" and r["reached"] is True
        assert r["position"] == [30, 0, 15] and r["position_error_counts"] == [0, 0, 0], r
        assert rig.sample()["position"][0].tolist() == [30, 0, 15]


def test_goto_xyz_runs_inverse_kinematics():
    robot = cable.Robot.load(CALIB)
    goal = np.array([0.05, 0.02, 0.75])
    with cable.connect(calib=CALIB) as rig:
        assert rig.n_boards == 2
        try:
            r = rig.goto(xyz=goal)
        except GotoError as e:
            # the tendons stop within their count tolerance; the tip may then miss its
            # tolerance in metres: not reached, with the distance in the message (as the CLI)
            r = e.report
            assert not r["reached"] and f"{r['tip_error_m'] * 1e3:.2f} mm from the target" in str(e), e
        else:
            assert r["reached"] and r["tip_error_m"] <= r["tip_tolerance_m"]
    assert set(r) == XYZ_KEYS
    assert r["ik_converged"] and r["ik_residual_m"] < 1e-4 and r["moves"] > 0
    assert np.linalg.norm(np.array(r["planned_tip_m"]) - goal) < 0.01
    assert 0 < r["tip_tolerance_m"] <= 0.010
    final = np.array(r["position"], dtype=float).reshape(-1)
    np.testing.assert_allclose(r["tip_m"], robot.tip(final), atol=1e-9)
    assert abs(np.linalg.norm(np.array(r["tip_m"]) - goal) - r["tip_error_m"]) < 1e-12


def test_goto_xyz_tolerance_mm_is_the_tip_tolerance():
    with cable.connect(calib=CALIB) as rig:
        r = rig.goto(xyz=[0.05, 0.02, 0.75], tolerance_mm=1000)
        assert r["reached"] and r["tip_tolerance_m"] == pytest.approx(1.0)
        with pytest.raises(GotoError) as e:
            rig.goto(xyz=[0.04, 0.02, 0.75], tolerance_mm=1e-6)
        r = e.value.report
        assert not r["reached"] and r["tip_tolerance_m"] == pytest.approx(1e-9) and r["tip_error_m"] > 1e-9


def test_send_and_record(tmp_path):
    path = tmp_path / "rec.csv"
    with cable.connect(sim_boards=1) as rig:
        rig.send("zz")
        p = rig.sample()["position"][0]
        # two 200 ms winds of tendon 1: ~5 counts each, nothing on the others
        assert 6 <= p[0] <= 16 and p[1] == 0 and p[2] == 0, p
        n = rig.record(path, 0.5)
    lines = path.read_text().splitlines()
    assert lines[0] == "t_s,board,c1,c2,c3,p1,p2,p3,x_m,y_m,z_m"
    assert len(lines) == n + 1 and n > 20
    last = lines[-1].split(",")
    assert [int(v) for v in last[5:8]] == list(p)


def test_errors_are_typed_with_the_cli_messages(cable_cli, tmp_path):
    missing = str(tmp_path / "no-such-port")
    with pytest.raises(PortError) as e:
        cable.connect(missing)
    assert isinstance(e.value, OSError) and isinstance(e.value, cable.CableError)
    cli = subprocess.run([cable_cli, "send", "--port", missing, "z"], capture_output=True, text=True)
    assert cli.returncode == 1
    assert cli.stderr.strip() == f"error: {e.value}"
    with pytest.raises(UnknownNameError, match="the kinds are builtin, thesis"):
        cable.connect(firmware="nope")
    with cable.connect(sim_boards=1) as rig:
        with pytest.raises(LimitError, match=r"board 0 tendon 1: 200 counts is outside the calibrated range \[0, 100\]"):
            rig.goto([200, 0, 0])
        with pytest.raises(CommandError, match="not a firmware command"):
            rig.send("zq")
        assert rig.sample()["position"][0].tolist() == [0, 0, 0], "nothing sent when a byte is bad"
        with pytest.raises(RigTimeoutError) as t:
            rig.goto([100, 0, 0], timeout_s=0.5)
        assert isinstance(t.value, TimeoutError) and isinstance(t.value, GotoError)
        assert t.value.report["outcome"] == {"kind": "timed_out"} and not t.value.report["reached"]
        assert str(t.value).startswith("goto did not reach [100, 0, 0] on board 0: timed out after 0.5 s")


def test_goto_xyz_with_feedback_closes_the_loop_on_the_simulated_tracker(tmp_path):
    # the simulated robot's truth is the other calibration of the thesis robot, 20-40 mm
    # from the model here: the loop reaches what the model alone misses
    model = CALIB
    plant = os.path.join(REPO, "data", "calibration", "thesis_robot_selected.json")
    target = [0.0615, 0.0585, 0.7585]
    samples = tmp_path / "samples.csv"
    with cable.connect(calib=model, plant=plant, firmware="cable-fw") as rig:
        report = rig.goto(xyz=target, feedback="sim", tolerance_mm=2, samples_out=samples)
    assert report["reached"] and report["outcome"] == "reached", report["message"]
    # the keys of `cable-cli goto --xyz --feedback --format json`
    assert set(report) == XYZ_KEYS | {"error_m", "tip_measured_m", "iterations", "outcome", "message"}
    # every measurement kept, in the file fit-robot reads: the first at zero, the last
    # where the loop ended
    rows = samples.read_text().splitlines()
    assert rows[0].split(",")[:9] == ["sigma1", "sigma2", "sigma3", "sigma4", "sigma5", "sigma6", "x_m", "y_m", "z_m"]
    assert len(rows) == 1 + report["iterations"] + 1
    assert [float(v) for v in rows[1].split(",")[:6]] == [0.0] * 6
    assert [int(float(v)) for v in rows[-1].split(",")[:6]] == sum(report["position"], [])
    assert report["error_m"] <= 2e-3
    assert np.linalg.norm(np.subtract(report["tip_measured_m"], target)) == pytest.approx(report["error_m"])
    assert 1 <= report["iterations"] <= 30 and report["moves"] >= report["iterations"]
    assert report["tip_tolerance_m"] == pytest.approx(2e-3)
    counts = np.asarray(report["position"], dtype=np.float64).reshape(1, -1)
    # the true tip (the plant's, at the final counts) is where the tracker saw it, within
    # its noise; the model's tip there is not
    true_tip = cable.Robot.load(plant).tip(counts)[0]
    assert np.linalg.norm(true_tip - target) <= 2e-3 + 1e-3
    assert report["tip_error_m"] > 10e-3
    assert np.linalg.norm(np.subtract(report["tip_m"], true_tip)) > 10e-3
    assert report["firmware"] == ["cable-fw", "cable-fw"] and report["position_error_counts"] == [[0, 0, 0]] * 2


def test_goto_feedback_refuses_what_it_cannot_do(tmp_path):
    model = CALIB
    with cable.connect(calib=model) as rig:
        with pytest.raises(ArgumentTypeError, match="give xyz"):
            rig.goto([1, 2, 3], board=0, feedback="sim")
        with pytest.raises(ArgumentTypeError, match="give xyz"):
            rig.goto([1, 2, 3], xyz=[0.0, 0.0, 0.75], feedback="sim")
        with pytest.raises(ArgumentTypeError, match="moves every board"):
            rig.goto(xyz=[0.0, 0.0, 0.75], board=1, feedback="sim")
        with pytest.raises(DomainError, match="max_moves must be at least 1"):
            rig.goto(xyz=[0.0, 0.0, 0.75], feedback="sim", max_moves=0)
        with pytest.raises(CommandError, match="nope"):
            rig.goto(xyz=[0.0, 0.0, 0.75], feedback="nope://x")
        lines = tmp_path / "feed.jsonl"
        lines.write_text('{"t_s": 0.0, "tip_m": [0.0, "x", 0.75]}\n')
        with pytest.raises(CommandError, match=r"feed\.jsonl: line 1: `tip_m`"):
            rig.goto(xyz=[0.0, 0.0, 0.75], feedback=lines)
        with pytest.raises(CommandError, match="samples_out: .*the output is the input"):
            rig.goto(xyz=[0.0, 0.0, 0.75], feedback="sim", samples_out=model)
        assert rig.sample()["position"].tolist() == [[0, 0, 0]] * 2, "nothing moved"
    with pytest.raises(ArgumentTypeError, match="plant is the truth of simulated boards"):
        cable.connect("/dev/null", calib=model, plant=model)
    with pytest.raises(CommandError, match="plant: .* has 2 section"):
        cable.connect(sim_boards=1, plant=model)


def test_a_silent_board_is_board_silent(tmp_path):
    import pty

    master, slave = pty.openpty()
    try:
        with pytest.raises(BoardSilentError, match="has sent no valid line"):
            cable.connect(os.ttyname(slave))
    finally:
        os.close(master)
        os.close(slave)


def _sim(cable_cli, tmp_path, boards=1, truth=None, extra=()):
    args = [cable_cli, "sim", "--boards", str(boards), *extra]
    if truth:
        args += ["--truth", str(truth)]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         env={**os.environ, "CABLE_STATE_DIR": str(tmp_path / "state")})
    ports = [p.stdout.readline().split()[2] for _ in range(boards)]
    return p, ports


def test_open_timeout_s_is_how_long_the_open_waits_for_the_first_lines(cable_cli, tmp_path, monkeypatch):
    monkeypatch.setenv("CABLE_STATE_DIR", str(tmp_path / "state"))
    # the board resets when its port opens and is silent for about 0.5 s, as an Uno is
    sim, (port,) = _sim(cable_cli, tmp_path)
    try:
        with pytest.raises(BoardSilentError, match=r"has sent no valid line for 0\.2 s"):
            cable.connect(port, open_timeout_s=0.2)
        with cable.connect(port) as rig:
            assert rig.sample()["position"][0].tolist() == [0, 0, 0]
        for bad in (0, -1.0, float("nan")):
            with pytest.raises(DomainError, match="open_timeout_s must be a positive number of seconds"):
                cable.connect(port, open_timeout_s=bad)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(10)


def test_positions_shared_with_cable_cli_across_processes(cable_cli, tmp_path):
    sim, (port,) = _sim(cable_cli, tmp_path)
    try:
        with cable.connect(port) as rig:
            rig.send("zzc")
            after_py = rig.sample()["position"][0].tolist()
        assert after_py[0] > 5 and after_py[2] > 0
        state = tmp_path / "state" / (port.lstrip("/").replace("/", "_") + ".json")
        assert json.loads(state.read_text())["position"] == after_py
        # cable-cli continues from where Python left the tendons...
        cli = subprocess.run([cable_cli, "send", "--port", port, "x"], capture_output=True, text=True,
                             env={**os.environ, "CABLE_STATE_DIR": str(tmp_path / "state")})
        assert cli.returncode == 0, cli.stderr
        pos = json.loads(cli.stdout.split("position ")[1].split(" counts")[0])
        assert pos[0] == after_py[0] and pos[2] == after_py[2] and pos[1] > 0, (cli.stdout, after_py)
        # ...and Python from where cable-cli left them (its session, saved at rest: a
        # coasting count may have come after it printed)
        saved = json.loads(state.read_text())["position"]
        assert saved[0] == pos[0] and saved[2] == pos[2] and 0 <= saved[1] - pos[1] <= 2, (saved, pos)
        with cable.connect(port) as rig:
            assert rig.sample()["position"][0].tolist() == saved
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(10)


def test_a_board_still_moving_is_a_settle_warning(cable_cli, tmp_path):
    # cable-cli sim --chatter-hz: the encoders chatter at rest, so a board that was moved
    # never comes to rest
    sim, (port,) = _sim(cable_cli, tmp_path, extra=["--chatter-hz", "30"])
    try:
        rig = cable.connect(port, settle_timeout_s=1.0)
        head = rf"board 0 \({port}\) was not at rest after 1\.0 s: tendon \d changed by \d+ count"
        with pytest.warns(SettleWarning, match=head) as w:
            rig.send("z")
        assert "the session was saved while it still moved" in str(w[0].message)
        assert w[0].filename == __file__, "attributed to the caller"
        state = tmp_path / "state" / (port.lstrip("/").replace("/", "_") + ".json")
        still = json.loads(state.read_text())["still_moving"]
        assert sum(still["counts_changed"]) > 0 and 1000 <= still["waited_ms"] < 1500, still
        # a reset of the board still moving is refused (and the wait after it warns again)
        with pytest.warns(SettleWarning, match=head):
            with pytest.raises(RigError, match="the reset was not sent"):
                rig.send("7")
        assert rig.sample()["position"][0].tolist() != [0, 0, 0]
        with pytest.warns(SettleWarning, match=head):
            rig.close()
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(10)


def test_a_board_at_rest_gives_no_settle_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error", SettleWarning)
        with cable.connect(sim_boards=1, settle_timeout_s=5.0) as rig:
            rig.send("zx7c")
            rig.goto([20, 10, 5])
        assert rig.closed


_INTERRUPTED = """
import sys, cable
rig = cable.connect(sys.argv[1])
print("moving", flush=True)
try:
    rig.goto([100, 100, 100], timeout_s=60)
except KeyboardInterrupt:
    print("interrupted", rig.sample()["position"][0].tolist(), flush=True)
    rig.close()
    raise
"""


def test_keyboard_interrupt_stops_as_the_cli_does(cable_cli, tmp_path):
    truth = tmp_path / "truth"
    sim, (port,) = _sim(cable_cli, tmp_path, truth=truth)
    try:
        child = subprocess.Popen([sys.executable, "-c", _INTERRUPTED, port], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True,
                                 env={**os.environ, "CABLE_STATE_DIR": str(tmp_path / "state")})
        assert child.stdout.readline().strip() == "moving"
        time.sleep(1.5)
        sent = time.monotonic()
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=15)
        stopped_after = time.monotonic() - sent
        assert child.returncode != 0 and "KeyboardInterrupt" in err, err
        assert "interrupted" in out, out
        # it stopped promptly: the move in flight (0.2 s) and settling (0.25 s + coasting), not the goto
        assert stopped_after < 5.0, stopped_after
        # nothing more was sent: the board is idle, and the saved session is the truth
        time.sleep(0.3)
        p1, p2, p3, moving = (int(v) for v in (truth / "board0.txt").read_text().split()[:4])
        assert moving == 0
        saved = json.loads((tmp_path / "state" / (port.lstrip("/").replace("/", "_") + ".json")).read_text())
        assert saved["position"] == [p1, p2, p3], (saved, p1, p2, p3)
        assert 0 < p1 + p2 + p3 < 300, "it moved, and stopped well before the target"
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(10)


def test_waits_release_the_gil():
    import threading

    with cable.connect(sim_boards=1) as rig:
        done = threading.Event()

        def move():
            rig.send("zzz")  # three 200 ms moves, each waited for: ~1 s
            done.set()

        ticks = 0
        t = threading.Thread(target=move)
        start = time.monotonic()
        t.start()
        while not done.is_set():
            ticks += 1
            time.sleep(0.005)
        t.join()
        elapsed = time.monotonic() - start
    assert elapsed > 0.5, elapsed
    # the main thread kept running Python while the send waited on the board
    assert ticks > 0.25 * elapsed / 0.005, (ticks, elapsed)
