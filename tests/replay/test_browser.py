"""The recording opens in the real web viewer: ``rerun --web-viewer`` on loopback, headless Chromium, a screenshot.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: NUL-separated
JSON on file descriptors 3 and 4), so no extra Python package is needed.  Software rendering needs
``&renderer=webgl`` (WebGPU fails under SwiftShader).
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import select
import shutil
import signal
import socket
import subprocess
import time
import urllib.request
from pathlib import Path
from urllib.parse import quote

import numpy as np
from PIL import Image
from replay_fixtures import make_dataset
from scipy import ndimage

from replay import rerun_log
from replay.replay_cmd import ReplayOptions, replay_dataset

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
    "--window-size=1280,800", "--remote-debugging-pipe",
]  # fmt: skip


def _stop_group(proc: subprocess.Popen) -> None:
    """Stop a process started with ``start_new_session=True`` and everything it spawned (its process group).

    ``rerun`` is a Python entry point that runs the real viewer binary as a child, and the
    ``chromium`` wrapper may do the same: terminating only the parent would leave them running.
    """
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    except ProcessLookupError:
        pass


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DevTools:
    """Minimal Chrome DevTools Protocol client over ``--remote-debugging-pipe``."""

    def __init__(self, url: str, user_data_dir: Path) -> None:
        r_cmd, self._w_cmd = os.pipe()
        self._r_res, w_res = os.pipe()

        def child_fds() -> None:  # Chromium reads commands on fd 3 and writes replies on fd 4
            a, b = os.dup(r_cmd), os.dup(w_res)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={user_data_dir}", url],
            preexec_fn=child_fds, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        os.close(r_cmd)
        os.close(w_res)
        self._buf = b""
        self._id = 0

    def call(self, method: str, params: dict | None = None, session: str | None = None, *, timeout_s: float = 120.0) -> dict:
        """Send one command and wait (at most ``timeout_s``: a screenshot at load 10 takes seconds) for its reply."""
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w_cmd, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"DevTools {method}: {reply['error']}")
                    return reply["result"]
            if not select.select([self._r_res], [], [], max(deadline - time.monotonic(), 0.0))[0]:
                raise AssertionError(f"chromium did not answer DevTools {method} within {timeout_s:.0f} s")
            chunk = os.read(self._r_res, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self._buf += chunk

    def evaluate(self, expression: str, session: str):
        """The value of a JavaScript expression in the page."""
        return self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True}, session)["result"].get("value")

    def page_session(self) -> str:
        pages = [t for t in self.call("Target.getTargets")["targetInfos"] if t["type"] == "page"]
        return self.call("Target.attachToTarget", {"targetId": pages[0]["targetId"], "flatten": True})["sessionId"]

    def close(self) -> None:
        _stop_group(self.proc)
        os.close(self._w_cmd)
        os.close(self._r_res)


def _image_in_view(panel: np.ndarray) -> tuple[float, float] | None:
    """Find the displayed frame in the image-view panel: the box of mostly-dark rows and columns.

    Returns (dark fraction, bright fraction) inside it, or None if there is no such box yet (the
    viewer's own background is light or mid grey, never the sky's near-black).
    """
    dark = panel < 40
    rows = np.flatnonzero(dark.mean(axis=1) > 0.3)
    cols = np.flatnonzero(dark.mean(axis=0) > 0.3)
    if rows.size < 50 or cols.size < 50:
        return None
    box = panel[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    return float((box < 40).mean()), float((box > 215).mean())


def _shows_frame(shot: np.ndarray, found: tuple[float, float] | None) -> bool:
    """The screenshot shows the recording: the image view holds the 256² frame — dark sky (~100 DN of
    4095) with the bright, saturated planet disk (~40 px radius → ~8 %) — and the rest of the viewer
    (3D view, plots, log) is drawn too."""
    if found is None or shot.std() <= 10:
        return False
    dark, lit = found
    return dark > 0.6 and 0.02 < lit < 0.3 and shot[400:, :].std() > 5


def frames_seen(cell: np.ndarray) -> int:
    """Distinct x positions of the series' dots in one plot's pixels (RGB): the frames the plot shows.

    Every series has a dot of its colour on each frame (``replay.rerun_log.MARKER_SIZE``): coloured
    pixels (not the greys of text, grid and bounds' lines) opened with a 3 × 3 square keep the dots and
    drop the 1–2 px lines; dots closer than 6 px in x are one frame.
    """
    coloured = (cell.max(axis=2) - cell.min(axis=2)) > 40
    dots = ndimage.binary_opening(coloured, structure=np.ones((3, 3)))
    labels, n = ndimage.label(dots)
    if n == 0:
        return 0
    xs = np.sort([c[1] for c in ndimage.center_of_mass(dots, labels, range(1, n + 1))])
    return 1 + int(np.sum(np.diff(xs) > 6))


def plot_cells(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """Title → the plotting area (below the title bar) of each view of the blueprint's grid of plots."""
    top, height, width = PLOT_GRID
    cells = {}
    for k, (_, title) in enumerate(rerun_log.PLOTS):
        r, c = divmod(k, 4)
        y0, x0 = top + r * height + 25, c * width
        cells[title] = rgb[y0 : y0 + height - 27, x0 + 5 : x0 + width - 5]
    return cells


def _wait_http(url: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.3)
    raise AssertionError(f"the web viewer did not answer at {url}")


def _wait_tcp(port: int, timeout_s: float) -> None:
    """Wait until something accepts connections on 127.0.0.1:``port``.

    The viewer connects to the recording's gRPC proxy once, when its app starts: if the proxy is not
    listening yet (the server starts it after its web port under load) it shows the welcome screen
    for good, so the browser is opened only once both ports answer.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=2):
                return
        except OSError:
            time.sleep(0.3)
    raise AssertionError(f"the recording's gRPC server did not listen on port {port} within {timeout_s:.0f} s")


N_FRAMES = 16
"""Frames of the browser test's dataset: 555 s apart (2.3 h), so a plot showing a one-minute window holds one frame."""

PLOT_GRID = (335, 147, 320)
"""Top row, row height and column width (px) of the default blueprint's 2 × 4 grid of plots in the screenshot."""

MIN_FRAMES_SEEN = 6
"""Distinct frame times a plot must show dots at: 5 gaps of 555 s, 46 min of the pass, where a
one-minute window shows one (the legend's swatches, in one column, add one more)."""

IMAGE_PANEL = np.s_[40:330, 0:430]
"""The image view's panel in the default blueprint at Chromium's 1280-px-wide window."""

APP_STATE_JS = (
    "(document.getElementById('center_text') || {innerText: ''}).innerText.trim() + '|' + "
    "!document.getElementById('the_canvas_id')?.classList.contains('hidden')"
)
"""The viewer page's loading text (``Loading Application Bundle… 63%`` while the wasm downloads and
compiles; empty once the app runs) and whether its canvas is shown."""

APP_START_S = 300
"""Bound on the wasm download + compile under SwiftShader: ~10 s here at load 9, minutes at heavier load."""

IMAGE_DRAWN_S = 180
"""Bound on the first drawn image once the app runs (the recording streams in from the gRPC proxy)."""


def _wait_app(browser: DevTools, session: str) -> None:
    """Wait (cheaply: no screenshots) until the viewer's app has started: no loading text, canvas shown."""
    deadline = time.monotonic() + APP_START_S
    state = ""
    while time.monotonic() < deadline:
        state = browser.evaluate(APP_STATE_JS, session) or ""
        text, _, canvas = state.rpartition("|")
        if canvas == "true" and not text:
            return
        time.sleep(2)
    raise AssertionError(f"the viewer app did not start within {APP_START_S} s; page state {state!r}")


@contextlib.contextmanager
def _viewer(rrd: Path, tmp_path: Path):
    """``rerun --web-viewer`` serving ``rrd`` and headless Chromium on it: yields (browser, page session) once
    the viewer app runs; stops both afterwards."""
    web_port, grpc_port = _free_port(), _free_port()
    server = subprocess.Popen(
        ["rerun", "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), "--port", str(grpc_port), str(rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    browser = None
    try:
        _wait_http(f"http://127.0.0.1:{web_port}/", 120)
        _wait_tcp(grpc_port, 120)
        proxy = quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        browser = DevTools(f"http://127.0.0.1:{web_port}/?url={proxy}&renderer=webgl", tmp_path / "chromium-profile")
        session = browser.page_session()
        _wait_app(browser, session)
        yield browser, session
    finally:
        if browser is not None:
            browser.close()
        _stop_group(server)


def _screenshot(browser: DevTools, session: str) -> tuple[bytes, np.ndarray]:
    """A PNG of the page and its RGB pixels (H, W, 3) as float64."""
    png = base64.b64decode(browser.call("Page.captureScreenshot", {"format": "png"}, session)["data"])
    return png, np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)


def test_web_viewer_shows_the_image_and_every_plot_over_the_whole_pass(tmp_path):
    """The default blueprint in the real viewer: the image view holds the frame, and each of the grid's plots
    (``--attitude stars``, so the attitude plot has data too) shows dots on most of the pass's frames
    — Rerun's own default x range, about a minute around the time cursor, would show one."""
    assert Path(CHROMIUM).exists(), "chromium is missing: install it with scripts/test.sh (apt-get install chromium)"
    dataset = make_dataset(tmp_path / "small.mcap", N_FRAMES)
    rrd = tmp_path / "small.rrd"
    out = replay_dataset(dataset, ReplayOptions(attitude="stars"), rrd=rrd, report_dir=tmp_path / "rep", progress=False, plots=False)
    assert out.result.usable
    with _viewer(rrd, tmp_path) as (browser, session):
        # poll screenshots (each one a software render: seconds under load) until the image and every plot are
        # drawn: a just-started canvas is black for a while, which must not pass for the dark sky
        deadline = time.monotonic() + IMAGE_DRAWN_S
        while True:
            png, rgb = _screenshot(browser, session)
            shot = rgb.mean(axis=2)
            found = _image_in_view(shot[IMAGE_PANEL])
            seen = {title: frames_seen(cell) for title, cell in plot_cells(rgb).items()}
            drawn = _shows_frame(shot, found) and min(seen.values()) >= MIN_FRAMES_SEEN
            if drawn or time.monotonic() > deadline:
                break
            time.sleep(3)
        (tmp_path / "viewer.png").write_bytes(png)
    where = f"{IMAGE_DRAWN_S} s after the app started; screenshot {tmp_path / 'viewer.png'}"
    assert shot.std() > 10, f"blank page {where}"
    assert found is not None, f"no image in the image view {where}"
    dark, lit = found
    assert _shows_frame(shot, found), f"the image view does not show the frame (dark {dark:.2f}, lit {lit:.3f}) {where}"
    short = {title: n for title, n in seen.items() if n < MIN_FRAMES_SEEN}
    assert not short, f"plots showing fewer than {MIN_FRAMES_SEEN} of {N_FRAMES} frames (not the whole pass): {short} {where}"
