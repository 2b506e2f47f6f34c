"""How fast the live view keeps up: `python -m cable.view` on N simulated boards with the
page open in headless Chromium.

Measured over a window of WINDOW seconds while the cable moves (jog buttons pressed on
the page, a move every 0.5 s on each board):

* lines/s: count lines received by the driver (every board's, as the boards send them);
* redraws/s: scene updates the server made (each draws the latest state; lines that
  arrived during a redraw are coalesced into the next one);
* latency: from a line's arrival at the host (the driver's read, Rust) to the scene
  update for it handed to viser's websocket (Python), per redraw: median, 95th
  percentile, max;
* page: websocket messages the page received per second and frames it rendered per
  second (requestAnimationFrame), from a hook injected before the page's own scripts.

Usage (from the repository, with .venv built: maturin develop, pip install viser
websocket-client; Chromium from scripts/view-setup.sh):

    .venv/bin/python crates/cable-py/benchmarks/bench_view.py [--boards 1 2 3] [--window 10]
        [--screenshot docs/figures/live_view.png]
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import browser  # noqa: E402

# In the page: frames rendered (requestAnimationFrame) and, for every redraw, when the
# page showed it: the readout names the line each redraw drew ("line N"), and a
# MutationObserver notes the wall-clock time (the host's clock, as the server's) at which
# each N first appeared in the page.
HOOK = """
window.__cable = {frames: 0, shown: {}};
(function tick() { window.__cable.frames += 1; requestAnimationFrame(tick); })();
new MutationObserver((muts) => {
  const now = Date.now() / 1000;
  for (const m of muts) {
    const t = (m.target.textContent || '');
    const hit = /· line (\\d+)/.exec(t);
    if (hit && !(hit[1] in window.__cable.shown)) window.__cable.shown[hit[1]] = now;
  }
}).observe(document.body, {subtree: true, childList: true, characterData: true});
true
"""


def read_state(path):
    for _ in range(100):
        try:
            with open(path, encoding="utf-8") as f:
                return json.load(f)
        except (OSError, ValueError):
            time.sleep(0.05)
    raise RuntimeError(f"no state in {path}")


def measure(boards, window, screenshot=None, calib=None):
    tmp = tempfile.mkdtemp(prefix="cable-bench-view-")
    state = os.path.join(tmp, "state.json")
    port = browser.free_port()
    flags = ["--calib", calib] if calib else ["--sim-boards", str(boards)]
    view = subprocess.Popen(
        [sys.executable, "-m", "cable.view", *flags, "--http-port", str(port), "--state-file", state],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    address = view.stdout.readline().split()[2]
    try:
        with browser.Chromium() as page:
            page.navigate(address)
            page.wait_for("document.querySelectorAll('button').length >= 9")
            page.evaluate(HOOK)
            time.sleep(2.0)
            stop = threading.Event()
            keys = ["z wind T1", "x wind T2", "c wind T3", "a unwind T1", "s unwind T2", "d unwind T3"]

            def jog():
                # a press every 0.5 s, cycling the tendons (the first board's buttons)
                i = 0
                while not stop.is_set():
                    page_lock.acquire()
                    try:
                        page.click_button(keys[(i // 2) % len(keys)])
                    finally:
                        page_lock.release()
                    i += 1
                    stop.wait(0.5)

            page_lock = threading.Lock()
            t = threading.Thread(target=jog, daemon=True)
            t.start()
            s0, t0 = read_state(state), time.monotonic()
            with page_lock:
                p0 = page.evaluate("({frames: window.__cable.frames, shown: Object.keys(window.__cable.shown).length})")
            time.sleep(window)
            with page_lock:
                p1 = page.evaluate("({frames: window.__cable.frames, shown: Object.keys(window.__cable.shown).length})")
                shown = page.evaluate("window.__cable.shown")
            s1, t1 = read_state(state), time.monotonic()
            stop.set()
            t.join()
            if screenshot:
                # bend every section: each board's tendons 1 and 2, a few moves each
                for b in range(boards):
                    for label, n in (("z wind T1", 5), ("x wind T2", 2)):
                        for _ in range(n):
                            page.click_button(label, nth=b)
                            time.sleep(0.45)
                # the page may lag on a busy machine: wait until it shows the last redraw
                last = read_state(state)["drawn"]["lines"]
                page.wait_for(f"(window.__cable.shown['{last}'] !== undefined) || "
                              f"Object.keys(window.__cable.shown).some(k => +k >= {last})", timeout_s=60)
                time.sleep(1.0)
                page.evaluate(
                    "document.querySelectorAll('.mantine-Notification-root, .mantine-Notifications-root')"
                    ".forEach(e => e.remove()); true"
                )
                time.sleep(0.5)
                page.screenshot(screenshot)
    finally:
        view.send_signal(signal.SIGINT)
        view.wait(15)
    dt = t1 - t0
    # the server's rates on the boards' own clock (t_s of the lines drawn): the state file
    # may be written late on a busy machine
    dt_board = s1["drawn"]["t_s"] - s0["drawn"]["t_s"]
    # line received -> shown in the page, for the redraws the page showed in the window
    received = {int(n): r for n, r, _ in s1["recent"]}
    lat = sorted(shown[k] - received[int(k)] for k in shown if int(k) in received)
    q = (lambda f: 1e3 * lat[min(int(f * len(lat)), len(lat) - 1)]) if lat else (lambda f: float("nan"))
    return {
        "boards": boards,
        "window_s": round(dt, 2),
        "lines_per_s": (s1["drawn"]["lines"] - s0["drawn"]["lines"]) / dt_board,
        "redraws_per_s": (s1["draws"] - s0["draws"]) / dt_board,
        "latency_ms": {k: 1e3 * s1["latency_s"][k] for k in ("median", "p95", "max")},
        "page_redraws_per_s": (p1["shown"] - p0["shown"]) / dt,
        "page_frames_per_s": (p1["frames"] - p0["frames"]) / dt,
        "page_latency_ms": {"median": q(0.5), "p95": q(0.95), "max": q(1.0), "n": len(lat)},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--boards", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--window", type=float, default=10.0, help="seconds measured per run")
    ap.add_argument("--screenshot", help="save a screenshot of the last run's page (PNG)")
    ap.add_argument("--calib", help="a calibration file instead of --sim-boards N (its sections)")
    args = ap.parse_args()
    if browser.chromium_path() is None:
        sys.exit("no Chromium: bash scripts/view-setup.sh")
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    for i, n in enumerate(args.boards):
        shot = args.screenshot if i == len(args.boards) - 1 else None
        r = measure(n, args.window, shot, args.calib)
        lat, pl = r["latency_ms"], r["page_latency_ms"]
        print(
            f"{n} board(s): {r['lines_per_s']:.0f} lines/s, server {r['redraws_per_s']:.0f} redraws/s "
            f"(line -> scene sent: median {lat['median']:.1f} ms, p95 {lat['p95']:.1f} ms); "
            f"page {r['page_redraws_per_s']:.0f} redraws/s shown, {r['page_frames_per_s']:.0f} frames/s "
            f"(line -> shown: median {pl['median']:.1f} ms, p95 {pl['p95']:.1f} ms, max {pl['max']:.1f} ms, "
            f"n {pl['n']})"
        )
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
