"""The boards of one robot from Python: :func:`connect` returns a :class:`Rig`.

A :class:`Rig` talks to one board per section (listing D.9 firmware, base to tip) through
cable-serial's driver, the code ``cable-cli`` uses: the same position tracking, the same
session files (``CABLE_STATE_DIR``, else ``~/.cache/cable``: Python and ``cable-cli``
share positions across processes), the same recorder and the same goto. Without ports
it starts simulated boards of the kind ``firmware`` names (``cable-cli sim --firmware``
kinds: ``builtin``, ``thesis``, ...), whose positions start at zero and are not saved,
as with ``cable-cli`` without ``--port``.

Every wait releases the GIL. Ctrl-C (KeyboardInterrupt) stops as it does in the CLI:
nothing more is sent, the move in flight ends, the boards come to rest and the session
is saved, then the KeyboardInterrupt is raised.

Positions are signed counts (wind positive: the thesis' keys ``z``, ``x``, ``c`` wind
tendons 1-3, ``a``, ``s``, ``d`` unwind them, ``7`` stops and zeroes); tips are metres
in the base frame (eq. 5.46).
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from typing import Optional, TypedDict

import numpy as np

from cable import _cable
from cable._arrays import integer, scalar
from cable.errors import (
    ArgumentTypeError,
    DomainError,
    GotoError,
    NonFiniteError,
    RigTimeoutError,
    SettleWarning,
    ShapeError,
)

__all__ = ["Rig", "connect", "SIM_KINDS"]

#: The kinds of simulated board ``connect(firmware=...)`` accepts (cable-serial's
#: ``sim::KINDS``; the first is the default).
SIM_KINDS = tuple(_cable.RigCore.sim_kinds())


class Sample(TypedDict):
    """The state after a line: what :meth:`Rig.sample` and :meth:`Rig.stream` give."""

    t_s: float
    counts: np.ndarray
    position: np.ndarray
    tip_m: Optional[np.ndarray]


def _ports(ports):
    if ports is None:
        return None
    if isinstance(ports, (str, os.PathLike)):
        return [os.fspath(ports)]
    out = [os.fspath(p) for p in ports]
    return out or None


def _calibration(calib, name="calib"):
    """(JSON text, source name) of a calibration path or :class:`cable.Robot`."""
    if calib is None:
        return None, "<none>"
    from cable.robot import Robot

    if isinstance(calib, Robot):
        return calib.to_json(), f"<cable.Robot {calib.name or ''}>".replace(" >", ">")
    if isinstance(calib, (str, os.PathLike)):
        path = os.fspath(calib)
        with open(path, encoding="utf-8") as f:
            return f.read(), path
    raise ArgumentTypeError(f"{name}: expected a file path or a cable.Robot, got {type(calib).__name__}")


def _state(s):
    t, counts, position, tip = s
    return {
        "t_s": float(t),
        "counts": np.asarray(counts, dtype=np.int64).reshape(-1, 3),
        "position": np.asarray(position, dtype=np.int64).reshape(-1, 3),
        "tip_m": None if tip is None else np.asarray(tip, dtype=np.float64),
    }


def connect(ports=None, calib=None, *, sim_boards=None, firmware="builtin", settle_timeout_s=15.0, open_timeout_s=3.0,
            plant=None):
    """Opens the boards of one robot and returns a :class:`Rig` (a context manager).

    Args:
        ports: the serial ports, base to tip (a path or a list of paths). None: start
            simulated boards instead.
        calib: the calibration: a calibration file path or a :class:`cable.Robot`, one
            section per board. With it samples carry the tip and ``goto(xyz=...)``
            works. Simulated boards without one follow a synthetic calibration (counts
            0..100, not a fit), as ``cable-cli`` does.
        sim_boards: how many simulated boards (default: one per calibration section,
            else 1); only without ``ports``.
        firmware: the kind of simulated board, one of :data:`SIM_KINDS` (what
            ``cable-cli sim --firmware`` accepts; ``thesis`` needs
            ``bash scripts/build-firmware.sh``).
        settle_timeout_s: how long ``send``, ``goto`` and ``close`` wait for the boards
            they moved to come to rest before the session is saved (s; ``cable-cli
            --settle-timeout``); a board still moving then is a :class:`SettleWarning`
            naming it, and a ``7`` to it is refused (RigError). Raise it for an emulated
            board that runs far behind real time.
        plant: only for simulated boards: their true robot (a calibration path or a
            :class:`cable.Robot`, one section per board; ``cable-cli --plant``), which
            ``calib`` (the model the host uses) then differs from; ``goto(xyz=...,
            feedback="sim")`` measures its tip. Default: the simulated boards follow
            ``calib``.
        open_timeout_s: how long the open waits for every board's first lines (s;
            ``cable-cli --open-timeout``): an Uno is silent for about half a second after
            its port opens. Raise it for a board that starts slowly or an emulated board
            behind real time.

    Returns immediately after every board has sent its first line (an Uno resets when
    its port opens: about half a second).

    Raises:
        PortError: a port is missing or busy. BoardSilentError: a board sends nothing
        valid within ``open_timeout_s``. RigError: a board's valid lines came too slowly
        for the check at open. CommandError: the calibration does not have one section
        per board. DomainError: a timeout that is not a positive number of seconds.
        SimulatorError / UnknownNameError: simulated boards could not start / no such
        kind. OSError: the calibration file cannot be read; CalibrationError: it is
        invalid.
    """
    ports = _ports(ports)
    if sim_boards is not None:
        sim_boards = integer(sim_boards, "sim_boards")
    if not isinstance(firmware, str):
        raise ArgumentTypeError(f"firmware: expected a name such as {SIM_KINDS[0]!r}, got {type(firmware).__name__}")
    settle_timeout_s = scalar(settle_timeout_s, "settle_timeout_s")
    open_timeout_s = scalar(open_timeout_s, "open_timeout_s")
    text, source = _calibration(calib)
    plant_text, plant_source = _calibration(plant, "plant") if plant is not None else (None, "<plant>")
    return Rig(_cable.RigCore(ports, text, source, sim_boards, firmware, 1.0, settle_timeout_s, open_timeout_s,
                              plant_text, plant_source))


def _warn_unsettled(core):
    """A :class:`SettleWarning` for each board the core's last waits for rest gave up on,
    attributed to the caller of the :class:`Rig` method."""
    for message in core.take_settle_warnings():
        warnings.warn(message, SettleWarning, stacklevel=3)


class Rig:
    """The boards of one robot, open. Make one with :func:`connect`.

    Use it as a context manager (``with cable.connect() as rig: ...``) or call
    :meth:`close`: either waits for every board it moved to come to rest and saves the
    session.
    """

    def __init__(self, core):
        if not isinstance(core, _cable.RigCore):
            raise ArgumentTypeError("Rig: use cable.connect(...)")
        self._core = core
        j = core.calibration_json
        if j is None:
            self._robot = None
        else:
            from cable.robot import Robot

            self._robot = Robot.from_json(j, "<rig calibration>")

    @property
    def ports(self):
        """The ports, base to tip (the simulated boards' pseudo-terminals without ports)."""
        return list(self._core.ports)

    @property
    def n_boards(self):
        """How many boards (sections)."""
        return len(self._core.ports)

    @property
    def robot(self):
        """The calibration as a :class:`cable.Robot`, or None (real boards without one)."""
        return self._robot

    @property
    def sim_kind(self):
        """The kind of the simulated boards (``builtin``, ``thesis``, ...), or None on ports."""
        return self._core.sim_kind

    @property
    def closed(self):
        """Whether :meth:`close` was called."""
        return self._core.closed

    def sample(self):
        """The latest state, after every line received so far, as a dict.

        Returns:
            ``t_s`` (float, s since the boards were opened: the time of the last line),
            ``counts`` (B, 3) int: the counters as printed, ``position`` (B, 3) int: the
            signed positions (counts, wind positive), ``tip_m`` (3,) float: the tip (m,
            base frame, eq. 5.46) or None without a calibration.
        """
        return _state(self._core.sample())

    def stream(self, duration_s=None):
        """The state after every line received, as an iterator of :meth:`sample` dicts
        (one per line, as ``cable-cli monitor --format jsonl`` prints one per line).

        Args:
            duration_s: stop after this many seconds (s); None: until the caller stops
                iterating or Ctrl-C (KeyboardInterrupt).
        """
        if duration_s is not None:
            duration_s = scalar(duration_s, "duration_s")
            if not duration_s >= 0:
                raise DomainError(f"duration_s must be >= 0 s, not {duration_s}")
        return self._stream(duration_s)

    def _stream(self, duration_s):
        end = None if duration_s is None else time.monotonic() + duration_s
        while True:
            wait = 0.25 if end is None else min(0.25, end - time.monotonic())
            if end is not None and wait <= 0:
                return
            s = self._core.next_sample(wait)
            if s is not None:
                yield _state(s)

    def goto(self, position=None, *, xyz=None, board=None, tolerance=None, timeout_s=30, force=False,
             feedback=None, tolerance_mm=None, max_moves=30, registration=None, samples_out=None):
        """Moves tendons to target counts, or the tip to a point, by single moves; with
        ``feedback``, the tip to a point in closed loop on a measured tip.

        Args:
            position: (3,) int target counts of one board (``cable-cli goto --target``).
            xyz: (3,) float target of the tip (m, base frame): inverse kinematics, then
                a goto of every board to the solution rounded to whole counts
                (``cable-cli goto --xyz``); needs a calibration.
            board: the board of ``position`` (required when there are several).
            tolerance: counts each tendon may stay off (None: half of what one move of
                it achieves, 3 before a move was seen).
            timeout_s: give up after this long (s).
            force: go outside the calibration's count range.
            feedback: with ``xyz``, the tip measurements that close the loop
                (``cable-cli goto --xyz --feedback``, docs/tip-tracking.md): ``"sim"``
                (the simulated boards' true tip through the default simulated tracker:
                0.5 mm per axis, 40 Hz, 25 ms), ``"tcp://127.0.0.1:PORT"``,
                ``"udp://127.0.0.1:PORT"``, or a file of tip lines. Each measurement
                averages 8 samples after the boards came to rest.
            tolerance_mm: with ``xyz``: the tip tolerance (mm): open loop, how far the
                model's tip may end from the target (None: the goto's default); closed
                loop, how far the filtered measured tip may (None: 1.5 mm).
            max_moves: the most closed-loop moves, the return to the best configuration
                measured included.
            registration: a registration file (``cable-cli register --out``) mapping
                the tracker's frame to the base frame.
            samples_out: a tip-samples CSV (what :func:`cable.fit_robot` and ``cable-cli
                fit-robot`` read; ``--samples-out``) that every measurement of the loop is
                appended to (``iterations + 1`` rows), written whole when the loop ends,
                whatever ended it; refused before anything moves when it is not a
                tip-samples file of this robot or names one of the inputs.

        Returns:
            The dict ``cable-cli goto --format json`` prints, with the same keys (built
            from the same Rust struct): for ``position``: ``board``, ``elapsed_s``,
            ``firmware``, ``moves``, ``outcome``, ``position``, ``position_error_counts``,
            ``reached``, ``target``, ``tolerance`` and ``tip`` (m, with a calibration);
            for ``xyz``: ``elapsed_s``, ``firmware``, ``ik_converged``,
            ``ik_residual_m``, ``moves``, ``planned_tip_m``, ``position``,
            ``position_error_counts``, ``reached``, ``target_counts``, ``target_m``,
            ``tip_error_m``, ``tip_m``, ``tip_tolerance_m``; with ``feedback`` also
            ``error_m`` (the final filtered measured error, m), ``tip_measured_m``,
            ``iterations`` (closed-loop moves), ``outcome`` (``reached``,
            ``unreachable``, ``limits``, ``stalled``, ``move_limit``, ``tracker_silent``,
            ``tracker_lost``) and ``message``, as ``--feedback --format json`` prints.

        Raises:
            GotoError: not reached (a stalled tendon, the tip outside its tolerance; with
            ``feedback``, any outcome but ``reached``), with the CLI's message and the
            dict in ``report``; RigTimeoutError (also a
            TimeoutError) when ``timeout_s`` passed first. LimitError: a target outside
            the calibrated range without ``force``. KeyboardInterrupt: Ctrl-C (the move
            in flight ended, the session is saved).
        """
        pos = None
        target = None
        if position is not None:
            a = np.asarray(position)
            if a.shape != (3,):
                raise ShapeError(f"position: expected shape (3,) (counts of tendons 1-3), got shape {a.shape}")
            pos = tuple(integer(v.item(), f"position[{i}]") for i, v in enumerate(a))
        if xyz is not None:
            a = np.asarray(xyz, dtype=np.float64)
            if a.shape != (3,):
                raise ShapeError(f"xyz: expected shape (3,) (m), got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise NonFiniteError("xyz: the target must be finite")
            target = tuple(float(v) for v in a)
        if board is not None:
            board = integer(board, "board")
            if board < 0:
                raise ArgumentTypeError(f"board: expected a board number >= 0, got {board}")
        if tolerance is not None:
            tolerance = integer(tolerance, "tolerance")
        timeout_s = scalar(timeout_s, "timeout_s")
        if not math.isfinite(timeout_s):
            raise NonFiniteError(f"timeout_s must be finite, not {timeout_s}")
        if tolerance_mm is not None:
            tolerance_mm = scalar(tolerance_mm, "tolerance_mm")
        if feedback is not None:
            if target is None or pos is not None:
                raise ArgumentTypeError("feedback: a closed loop moves the tip: give xyz=(X, Y, Z), not position")
            if board is not None:
                raise ArgumentTypeError("board: a goto to xyz moves every board")
            if not isinstance(feedback, (str, os.PathLike)):
                raise ArgumentTypeError(f"feedback: expected a source such as 'sim' or 'tcp://127.0.0.1:PORT', "
                                        f"got {type(feedback).__name__}")
            max_moves = integer(max_moves, "max_moves")
            if max_moves < 1:
                raise DomainError(f"max_moves must be at least 1, not {max_moves}")
            if registration is not None:
                registration = os.fspath(registration)
            if samples_out is not None:
                samples_out = os.fspath(samples_out)
            try:
                text, failure, _ = self._core.goto_feedback(
                    target, os.fspath(feedback), 1.5 if tolerance_mm is None else tolerance_mm, max_moves,
                    tolerance, timeout_s, bool(force), registration, samples_out)
            finally:
                _warn_unsettled(self._core)
            report = json.loads(text)
            if failure is not None:
                raise GotoError(failure, report)
            return report
        try:
            text, failure, timed_out = self._core.goto(board, pos, target, tolerance, tolerance_mm, timeout_s,
                                                       bool(force))
        finally:
            _warn_unsettled(self._core)
        report = json.loads(text)
        if failure is not None:
            raise (RigTimeoutError if timed_out else GotoError)(failure, report)
        return report

    def send(self, commands, board=None):
        """Sends raw firmware commands such as ``"zz7"``, each after the previous ended
        (``cable-cli send``). Every byte is checked first; nothing is sent if one is not
        a command (CommandError). ``7`` re-zeroes the positions.

        Args:
            commands: the command bytes (``z x c`` wind, ``a s d`` unwind tendons 1-3,
                ``7`` stop and zero).
            board: the board (required when there are several).
        """
        if not isinstance(commands, str):
            raise ArgumentTypeError(f"commands: expected a str such as 'zz7', got {type(commands).__name__}")
        if board is not None:
            board = integer(board, "board")
            if board < 0:
                raise ArgumentTypeError(f"board: expected a board number >= 0, got {board}")
        try:
            self._core.send(commands, board, False)
        finally:
            _warn_unsettled(self._core)

    def record(self, path, duration_s):
        """Records every line to a CSV file, as ``cable-cli record --out PATH`` writes it
        (columns ``t_s,board,c1,c2,c3,p1,p2,p3`` and ``x_m,y_m,z_m`` with a calibration;
        flushed line by line).

        Args:
            path: the CSV file (created or truncated).
            duration_s: how long (s); None: until Ctrl-C (the file is complete, then
                KeyboardInterrupt is raised).

        Returns:
            The number of samples written.
        """
        if duration_s is not None:
            duration_s = scalar(duration_s, "duration_s")
            if not (math.isfinite(duration_s) and duration_s >= 0):
                raise DomainError(f"duration_s must be a finite number of seconds >= 0, not {duration_s}")
        return self._core.record(os.fspath(path), duration_s)

    def close(self):
        """Waits for every board it moved to come to rest, saves the session, closes the
        ports and stops simulated boards. Calling it again does nothing. A board still
        moving after ``settle_timeout_s`` is a :class:`SettleWarning` (the session is
        saved all the same)."""
        try:
            self._core.close()
        finally:
            _warn_unsettled(self._core)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        what = f"simulated {self.sim_kind}" if self.sim_kind else "ports"
        state = "closed" if self.closed else "open"
        return f"<cable.Rig {self.n_boards} board(s), {what} {self.ports}, {state}>"
