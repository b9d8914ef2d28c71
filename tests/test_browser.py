"""The recording opens in the real web viewer: ``rerun --web-viewer`` on loopback, headless Chromium, a screenshot.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: NUL-separated
JSON on file descriptors 3 and 4), so no extra Python package is needed.  Software rendering needs
``&renderer=webgl`` (WebGPU fails under SwiftShader).
"""

from __future__ import annotations

import base64
import io
import json
import os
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

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w_cmd, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"DevTools {method}: {reply['error']}")
                    return reply["result"]
            chunk = os.read(self._r_res, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self._buf += chunk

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


def test_web_viewer_shows_the_image_view(tmp_path):
    assert Path(CHROMIUM).exists(), "chromium is missing: install it with scripts/test.sh (apt-get install chromium)"
    dataset = make_dataset(tmp_path / "small.mcap", 2)
    rrd = tmp_path / "small.rrd"
    out = replay_dataset(dataset, ReplayOptions(), rrd=rrd, report_dir=tmp_path / "rep", progress=False, plots=False)
    assert out.result.usable
    web_port, grpc_port = _free_port(), _free_port()
    server = subprocess.Popen(
        ["rerun", "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), "--port", str(grpc_port), str(rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    browser = None
    try:
        _wait_http(f"http://127.0.0.1:{web_port}/", 60)
        proxy = quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        browser = DevTools(f"http://127.0.0.1:{web_port}/?url={proxy}&renderer=webgl", tmp_path / "chromium-profile")
        session = browser.page_session()
        # The viewer needs a few seconds (wasm download + compile under SwiftShader); poll until the image is drawn.
        deadline = time.monotonic() + 120
        while True:
            time.sleep(3)
            png = base64.b64decode(browser.call("Page.captureScreenshot", {"format": "png"}, session)["data"])
            shot = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float64)
            found = _image_in_view(shot[40:390, 0:640])  # the image view's panel in the default blueprint
            if found is not None or time.monotonic() > deadline:
                break
        (tmp_path / "viewer.png").write_bytes(png)
    finally:
        if browser is not None:
            browser.close()
        _stop_group(server)
    assert shot.std() > 10, f"blank page; screenshot {tmp_path / 'viewer.png'}"
    assert found is not None, f"no image in the image view; screenshot {tmp_path / 'viewer.png'}"
    dark, lit = found
    # the 256² frame: dark sky (~100 DN of 4095) with the bright, saturated planet disk (~40 px radius → ~8 %)
    assert dark > 0.6 and 0.02 < lit < 0.3, (dark, lit)
    # the rest of the viewer (3D view, plots, log) is drawn too, not just the image
    assert shot[400:, :].std() > 5
