"""A live 3D view of the robot in the browser, on viser (``pip install "cable[view]"``).

Run ``python -m cable.view`` (simulated boards), ``python -m cable.view --port
/dev/ttyACM0 --port /dev/ttyACM1 --calib robot.json`` (a real robot, base to tip) or
``python -m cable.view --replay run.csv --calib robot.json`` (a ``cable-cli record``
CSV). It serves a page on 127.0.0.1 and prints its address.

The page shows the backbone of every section as a tube in the section's colour (from
:meth:`cable.Robot.backbone`, eqs. 5.44-5.46), the tip and its trail, the base frame
and a ground grid; the tendon positions of every board as a live plot and the tip in
mm; jog buttons per tendon with the thesis' keys (``z``/``a``, ``x``/``s``, ``c``/``d``
wind/unwind tendons 1-3), a target to drag in 3D with "go" (inverse kinematics, then
goto: :meth:`cable.Rig.goto` with ``xyz``), zero (``7``) and stop. ``--replay`` plays a
recording with a time slider and play/pause.

Updates never fall behind the line rate: the boards are read in one thread, and each
redraw draws the latest state, skipping the lines that arrived meanwhile.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import threading
import time

import numpy as np

__all__ = ["View", "Recording", "tube_mesh", "SECTION_COLORS", "JOG_KEYS", "main"]

#: Section colours (RGB), base to tip (matplotlib's tab10, as the plots use by default).
SECTION_COLORS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
)

#: The thesis' keyboard commands per tendon: (wind, unwind) for tendons 1-3.
JOG_KEYS = (("z", "a"), ("x", "s"), ("c", "d"))

_TUBE_RADIUS_M = 0.007
_TUBE_SIDES = 12


def tube_mesh(points, radius=_TUBE_RADIUS_M, sides=_TUBE_SIDES):
    """A closed-side tube of ``radius`` (m) around a polyline.

    Args:
        points: (M, 3) points (m), M >= 2.
        radius: the tube's radius (m).
        sides: vertices per ring.

    Returns:
        ``(vertices (M sides, 3) float32, faces (2 (M - 1) sides, 3) uint32)``: rings at
        the points, each in the plane normal to the polyline's tangent there (frames
        carried along the curve by parallel transport, so the tube does not twist).
    """
    p = np.asarray(points, dtype=np.float64)
    m = len(p)
    t = np.gradient(p, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    ref = np.array([1.0, 0.0, 0.0]) if abs(t[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n = np.empty_like(p)
    n[0] = np.cross(t[0], ref)
    n[0] /= np.linalg.norm(n[0])
    for i in range(1, m):
        v = n[i - 1] - t[i] * (n[i - 1] @ t[i])
        norm = np.linalg.norm(v)
        n[i] = v / norm if norm > 1e-12 else n[i - 1]
    b = np.cross(t, n)
    a = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    ring = np.cos(a)[None, :, None] * n[:, None, :] + np.sin(a)[None, :, None] * b[:, None, :]
    vertices = (p[:, None, :] + radius * ring).reshape(-1, 3).astype(np.float32)
    i = np.arange(m - 1)[:, None] * sides
    j = np.arange(sides)[None, :]
    a0, a1 = i + j, i + (j + 1) % sides
    b0, b1 = a0 + sides, a1 + sides
    faces = np.concatenate(
        [np.stack([a0, b0, a1], -1).reshape(-1, 3), np.stack([a1, b0, b1], -1).reshape(-1, 3)]
    ).astype(np.uint32)
    return vertices, faces


class Recording:
    """A ``cable-cli record`` CSV (``t_s,board,c1,c2,c3,p1,p2,p3[,x_m,y_m,z_m]``) as the
    robot's state over time: after each line, every board's last positions.

    Attributes:
        t_s: (L,) the time of every line (s).
        position: (L, B, 3) int, every board's signed positions after each line.
        counts: (L, B, 3) int, the counters likewise.
    """

    def __init__(self, path):
        from cable.errors import CalibrationError

        with open(path, encoding="utf-8") as f:
            header = f.readline().strip()
            cols = header.split(",")
            if cols[:8] != ["t_s", "board", "c1", "c2", "c3", "p1", "p2", "p3"]:
                raise CalibrationError(f"{path}: line 1: not a cable-cli record CSV (header {header!r})")
            rows = []
            for n, line in enumerate(f, start=2):
                fields = line.strip().split(",")
                if len(fields) != len(cols):
                    raise CalibrationError(f"{path}: line {n}: {len(fields)} fields, expected {len(cols)}")
                try:
                    rows.append([float(fields[0])] + [int(v) for v in fields[1:8]])
                except ValueError:
                    raise CalibrationError(f"{path}: line {n}: not a number in {line.strip()!r}") from None
        if not rows:
            raise CalibrationError(f"{path}: no samples")
        a = np.array(rows, dtype=np.float64)
        boards = int(a[:, 1].max()) + 1
        self.t_s = a[:, 0]
        self.position = np.zeros((len(a), boards, 3), dtype=np.int64)
        self.counts = np.zeros((len(a), boards, 3), dtype=np.int64)
        cur_p = np.zeros((boards, 3), dtype=np.int64)
        cur_c = np.zeros((boards, 3), dtype=np.int64)
        for k, row in enumerate(a):
            b = int(row[1])
            cur_c[b] = row[2:5]
            cur_p[b] = row[5:8]
            self.counts[k] = cur_c
            self.position[k] = cur_p

    @property
    def n_boards(self):
        """Boards in the recording."""
        return self.position.shape[1]

    def at(self, t_s):
        """The index of the last line at or before ``t_s`` (s)."""
        return max(int(np.searchsorted(self.t_s, t_s, side="right")) - 1, 0)


class View:
    """The viser scene and controls of one robot. Build it with a :class:`cable.Rig`
    (live) or a :class:`Recording` (replay); :meth:`run` serves until stopped.

    Args:
        robot: the :class:`cable.Robot` the shapes come from.
        n_boards: boards (sections).
        rig: the live boards, or None.
        recording: a :class:`Recording` to replay, or None.
        host, port: where to serve (http).
        points_per_section: backbone points per section.
        trail: how many tip positions the trail keeps.
        state_file: write the drawn scene's state as JSON here after redraws (at most
            every 0.1 s): node names, the drawn tip, positions, redraw statistics; for
            tests and tools.
        max_redraws_per_s: the most redraws a second (a screen shows 60 frames a second;
            the boards together send up to ~120 lines a second each): lines in between
            are drawn as the latest state at the next redraw.
    """

    def __init__(
        self,
        robot,
        n_boards,
        *,
        rig=None,
        recording=None,
        host="127.0.0.1",
        port=8080,
        points_per_section=16,
        trail=300,
        state_file=None,
        max_redraws_per_s=30.0,
    ):
        import viser

        self.robot = robot
        self.n_boards = n_boards
        self.rig = rig
        self.recording = recording
        self.k = points_per_section
        self.state_file = state_file
        self._min_redraw_s = 1.0 / max_redraws_per_s
        # viser prints its own banner; it goes to stderr, so that stdout's first line is
        # the address this module prints
        with contextlib.redirect_stdout(sys.stderr):
            self.server = viser.ViserServer(host=host, port=port, label="cable", verbose=False)
        self.host, self.port = host, self.server.get_port()
        self._stop = threading.Event()
        self._trail = np.zeros((0, 3))
        self._trail_len = trail
        self._draws = 0
        self._lines_drawn = -1
        self._latency = []
        self._recent = []
        self._last_state_write = 0.0
        self._last_gui = 0.0
        self._history = []
        self._status = ""
        self._busy = threading.Lock()
        self._drawn = {}
        self._build_scene()
        self._build_gui()

    # -- scene
    def _build_scene(self):
        s = self.server.scene
        s.set_up_direction("+z")
        s.add_grid("/grid", width=1.0, height=1.0, cell_size=0.05, section_size=0.25, plane="xy")
        s.add_frame("/base", axes_length=0.06, axes_radius=0.002)
        zero = np.zeros(3 * self.n_boards)
        pts = self.robot.backbone(zero, self.k)
        self.tubes = []
        for j in range(self.n_boards):
            v, f = tube_mesh(pts[j * self.k : (j + 1) * self.k + 1])
            color = SECTION_COLORS[j % len(SECTION_COLORS)]
            self.tubes.append(s.add_mesh_simple(f"/cable/section{j}", v, f, color=color))
        self.tip = s.add_icosphere("/tip", radius=0.007, color=(220, 30, 30), position=tuple(pts[-1]))
        self.trail = s.add_point_cloud(
            "/trail", points=pts[-1:].astype(np.float32), colors=(220, 30, 30), point_size=0.003
        )
        self.target = None
        if self.rig is not None:
            self.target = s.add_transform_controls(
                "/target", scale=0.08, position=tuple(pts[-1] + np.array([0.03, 0.0, -0.01])),
                disable_rotations=True,
            )
        reach = float(pts[-1, 2]) or 0.5
        self.server.initial_camera.position = (0.8 * reach, -0.8 * reach, 0.8 * reach)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.45 * reach)

    def _build_gui(self):
        g = self.server.gui
        self.readout = g.add_markdown("**tip** -")
        self.status = g.add_markdown("")
        t = np.zeros(2)
        series = [{"label": "t (s)"}]
        data = [t]
        for b in range(self.n_boards):
            for i in range(3):
                c = SECTION_COLORS[b % len(SECTION_COLORS)]
                dash = [[], [6, 3], [2, 2]][i]
                series.append({"label": f"b{b} p{i + 1}", "stroke": f"rgb{c}", "width": 1.5, "dash": dash})
                data.append(np.zeros(2))
        self.plot = g.add_uplot(
            tuple(data), tuple(series), title="tendon positions (counts) against t (s)", aspect=1.6,
            scales={"x": {"time": False}},
        )
        if self.rig is not None:
            self._build_controls()
        if self.recording is not None:
            self._build_replay()

    def _build_controls(self):
        g = self.server.gui
        for b in range(self.n_boards):
            with g.add_folder(f"Board {b} jog"):
                for i, (wind, unwind) in enumerate(JOG_KEYS):
                    for key, what in ((wind, "wind"), (unwind, "unwind")):
                        btn = g.add_button(f"{key}  {what} T{i + 1}", hint=f"board {b}: send '{key}'")
                        btn.on_click(self._sender(key, b))
        with g.add_folder("Target"):
            go = g.add_button("go", hint="inverse kinematics to the dragged target, then goto")
            go.on_click(lambda _: self._background(self._go))
            zero = g.add_button("zero", hint="send '7' to every board: stop and zero")
            zero.on_click(lambda _: self._background(self._zero))
            stop = g.add_button("stop", color="red", hint="stop the goto (the move in flight ends)")
            stop.on_click(lambda _: self.rig._core.cancel())

    def _build_replay(self):
        g = self.server.gui
        rec = self.recording
        with g.add_folder("Replay"):
            self.slider = g.add_slider("t (s)", min=float(rec.t_s[0]), max=float(rec.t_s[-1]), step=0.01,
                                       initial_value=float(rec.t_s[0]))
            self.playing = g.add_checkbox("play", initial_value=True)
            self.slider.on_update(lambda _: self._draw_replay())

    def _sender(self, key, board):
        return lambda _: self._background(lambda: self.rig.send(key, board=board))

    def _background(self, f):
        def run():
            with self._busy:
                try:
                    f()
                except Exception as e:  # shown on the page, the view keeps running
                    self._set_status(f"**error**: {e}")

        threading.Thread(target=run, daemon=True).start()

    def _set_status(self, text):
        self._status = text
        self.status.content = text

    def _go(self):
        xyz = np.asarray(self.target.position, dtype=np.float64)
        self._set_status(f"going to {np.round(xyz * 1e3, 1).tolist()} mm ...")
        r = self.rig.goto(xyz=xyz)
        self._set_status(f"reached: tip {r['tip_error_m'] * 1e3:.1f} mm from the target in {r['moves']} moves")

    def _zero(self):
        for b in range(self.n_boards):
            self.rig.send("7", board=b)
        self._trail = np.zeros((0, 3))
        self._set_status("zeroed")

    # -- drawing
    def draw(self, position, t_s=None, received_unix_s=None, lines=None):
        """Redraws the cable for the signed positions (B, 3) (counts)."""
        pos = np.asarray(position, dtype=np.float64).reshape(-1)
        pts = self.robot.backbone(pos, self.k)
        for j, tube in enumerate(self.tubes):
            v, _ = tube_mesh(pts[j * self.k : (j + 1) * self.k + 1])
            tube.vertices = v
        tip = pts[-1]
        self.tip.position = tuple(tip)
        self._trail = np.vstack([self._trail, tip[None]])[-self._trail_len :]
        self.trail.points = self._trail.astype(np.float32)
        self._draws += 1
        now = time.time()
        if received_unix_s:
            self._latency.append(now - received_unix_s)
            self._latency = self._latency[-1000:]
            self._recent.append((lines, received_unix_s, now))
            self._recent = self._recent[-1000:]
        # the readout follows every redraw (a short message), naming the line drawn
        line = "" if lines is None else f" · line {lines}"
        self.readout.content = (
            f"**tip** x {tip[0] * 1e3:.1f} mm, y {tip[1] * 1e3:.1f} mm, z {tip[2] * 1e3:.1f} mm{line}"
        )
        if t_s is not None:
            self._history.append((t_s, pos.copy()))
            self._history = self._history[-600:]
        self._drawn = {"position": pos.astype(int).tolist(), "tip_m": tip.tolist(), "lines": lines, "t_s": t_s}
        if now - self._last_gui >= 0.1:
            self._last_gui = now
            if len(self._history) >= 2:
                h = np.array([p for _, p in self._history])
                ts = np.array([t for t, _ in self._history])
                self.plot.data = (ts,) + tuple(h[:, c] for c in range(h.shape[1]))
        self._write_state(now)

    def scene_nodes(self):
        """The names of the nodes in the server's scene."""
        return sorted(self.server.scene._handle_from_node_name.keys())

    def _write_state(self, now, force=False):
        if self.state_file is None or (not force and now - self._last_state_write < 0.1):
            return
        self._last_state_write = now
        lat = np.array(self._latency) if self._latency else np.zeros(1)
        state = {
            "address": self.address,
            "nodes": self.scene_nodes(),
            "drawn": self._drawn,
            "tip_node_m": [float(v) for v in self.tip.position],
            "readout": self.readout.content,
            "status": self._status,
            "draws": self._draws,
            "latency_s": {"median": float(np.median(lat)), "p95": float(np.percentile(lat, 95)),
                          "max": float(lat.max()), "n": len(self._latency)},
            "clients": len(self.server.get_clients()),
            "recent": self._recent[-500:],
        }
        tmp = self.state_file + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(state, f)
        os.replace(tmp, self.state_file)

    def _draw_replay(self):
        k = self.recording.at(self.slider.value)
        self.draw(self.recording.position[k], t_s=float(self.recording.t_s[k]), lines=k + 1)

    @property
    def address(self):
        """The page's address."""
        return f"http://{self.host}:{self.port}/"

    def run(self, duration_s=None):
        """Serves and redraws until Ctrl-C, :meth:`stop` or ``duration_s`` (s)."""
        end = None if duration_s is None else time.monotonic() + duration_s
        try:
            if self.rig is not None:
                self._run_live(end)
            else:
                self._run_replay(end)
        finally:
            self._write_state(time.time(), force=True)

    def _expired(self, end):
        return self._stop.is_set() or (end is not None and time.monotonic() >= end)

    def _run_live(self, end):
        core = self.rig._core
        last = 0.0
        while not self._expired(end):
            # read the boards until the next redraw is due (at once when one is)
            core.pump(max(0.0, min(0.01, last + self._min_redraw_s - time.monotonic())))
            lines, received, (t, _counts, position, _tip) = core.latest()
            if lines != self._lines_drawn and time.monotonic() >= last + self._min_redraw_s:
                last = time.monotonic()
                self._lines_drawn = lines
                self.draw(position, t_s=t, received_unix_s=received, lines=lines)
            else:
                self._write_state(time.time())

    def _run_replay(self, end):
        rec = self.recording
        self._draw_replay()
        last = time.monotonic()
        while not self._expired(end):
            time.sleep(1 / 60)
            now = time.monotonic()
            if self.playing.value:
                t = self.slider.value + (now - last)
                if t > rec.t_s[-1]:
                    t = float(rec.t_s[0])
                    self._trail = np.zeros((0, 3))
                self.slider.value = t
                self._draw_replay()
            last = now

    def stop(self):
        """Makes :meth:`run` return."""
        self._stop.set()


def _parser():
    p = argparse.ArgumentParser(
        prog="python -m cable.view",
        description="A live 3D view of the robot in the browser (viser): the backbone of every section, "
        "the tip and its trail, tendon plots, jog buttons, a draggable target with go, zero and stop.",
    )
    p.add_argument("--port", action="append", default=[], metavar="PATH",
                   help="a board's serial port, base to tip (repeat per section); none: simulated boards")
    p.add_argument("--sim-boards", type=int, metavar="N", help="how many simulated boards (without --port)")
    p.add_argument("--firmware", default="builtin", help="the kind of simulated board (cable-cli sim --firmware)")
    p.add_argument("--calib", metavar="FILE", help="the calibration file (one section per board)")
    p.add_argument("--replay", metavar="FILE.csv", help="play a cable-cli record CSV instead of live boards")
    p.add_argument("--http-port", type=int, default=8080, help="the page's port on 127.0.0.1 (default 8080)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--state-file", metavar="FILE", help="write the drawn scene's state as JSON (tests, tools)")
    return p


def main(argv=None):
    """``python -m cable.view``: parses the flags, opens the boards (or the recording),
    prints the page's address and serves until Ctrl-C. Returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        import viser  # noqa: F401
    except ImportError:
        print('error: the view needs viser: pip install "cable[view]"', file=sys.stderr)
        return 2
    import cable
    from cable import _cable

    rig = None
    recording = None
    try:
        if args.replay:
            if args.port or args.sim_boards:
                print("error: --replay plays a file: no --port or --sim-boards", file=sys.stderr)
                return 2
            recording = Recording(args.replay)
            if args.calib:
                robot = cable.Robot.load(args.calib)
            else:
                robot = cable.Robot.from_json(_cable.RigCore.demo_calibration_json(recording.n_boards))
            if len(robot) != recording.n_boards:
                print(f"error: --calib has {len(robot)} section(s), the recording {recording.n_boards} board(s)",
                      file=sys.stderr)
                return 2
            n = recording.n_boards
        else:
            rig = cable.connect(args.port or None, args.calib, sim_boards=args.sim_boards, firmware=args.firmware)
            robot, n = rig.robot, rig.n_boards
            if robot is None:
                print("error: the view needs a calibration for real boards: --calib FILE", file=sys.stderr)
                rig.close()
                return 2
    except (cable.CableError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if isinstance(e, (ValueError, LookupError)) else 1
    view = View(robot, n, rig=rig, recording=recording, port=args.http_port, state_file=args.state_file)
    what = f"replaying {args.replay}" if recording is not None else (
        f"{n} simulated {rig.sim_kind} board(s)" if rig.sim_kind else f"{n} board(s) on {', '.join(rig.ports)}")
    print(f"cable view: {view.address} ({what}); Ctrl-C stops", flush=True)
    try:
        view.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        with contextlib.redirect_stdout(sys.stderr):
            view.server.stop()
        if rig is not None:
            rig.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
