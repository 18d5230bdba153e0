"""The HTML viewer, in a real browser (headless Chromium driven over the DevTools protocol).

Chromium comes from Debian's ``chromium`` package (``apt-get install -y chromium``); these
tests skip with that reason when it is absent. The DevTools client below is a minimal
RFC 6455 websocket over a plain socket, so no browser-automation package is needed.
"""
from __future__ import annotations

import base64
import io
import json
import os
import shutil
import socket
import struct
import subprocess
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from pcshape.cloud import PointCloud
from pcshape.errors import InputError
from pcshape.viewer import DEFAULT_MAX_POINTS, ViewerInfo, load_folder, write_viewer

CHROMIUM = next((p for p in (os.environ.get("PCSHAPE_CHROMIUM"), shutil.which("chromium"),
                             shutil.which("chromium-browser"), shutil.which("google-chrome"))
                 if p), None)
needs_browser = pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed "
                                   "(Debian: apt-get install -y chromium)")
BACKGROUND = np.array([246, 246, 246])
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


# ------------------------------------------------------------------------ a tiny CDP client
class DevTools:
    """Just enough of the Chrome DevTools protocol: send a command, wait for its reply."""

    def __init__(self, ws_url: str, timeout: float = 30.0):
        rest = ws_url.split("://", 1)[1]
        hostport, path = rest.split("/", 1)
        host, port = hostport.split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        response = b""
        while b"\r\n\r\n" not in response:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            response += chunk
        if b" 101 " not in response.split(b"\r\n", 1)[0]:
            raise ConnectionError(response.split(b"\r\n", 1)[0].decode())
        self.buffer = response.split(b"\r\n\r\n", 1)[1]
        self.next_id = 0

    def _recv_exact(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            self.buffer += chunk
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    def _send_text(self, text: str) -> None:
        payload = text.encode()
        header = bytes([0x81])
        n = len(payload)
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def _recv_message(self) -> str:
        parts = []
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._recv_exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._recv_exact(8))[0]
            data = self._recv_exact(n)
            opcode = b0 & 0x0F
            if opcode == 0x8:
                raise ConnectionError("DevTools closed the websocket")
            if opcode in (0x9, 0xA):  # ping/pong: ignore
                continue
            parts.append(data)
            if b0 & 0x80:
                return b"".join(parts).decode()

    def call(self, method: str, **params):
        self.next_id += 1
        my_id = self.next_id
        self._send_text(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._recv_message())
            if msg.get("id") == my_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def close(self) -> None:
        self.sock.close()


class Browser:
    """Headless Chromium with remote debugging on a free port, one page."""

    FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--enable-unsafe-swiftshader", "--hide-scrollbars", "--mute-audio",
             "--remote-debugging-port=0"]

    def __init__(self, profile: Path, width: int = 800, height: int = 600):
        self.proc = subprocess.Popen(
            [CHROMIUM, *self.FLAGS, f"--user-data-dir={profile}",
             f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (port_file.exists() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.quit()
                pytest.fail("Chromium did not start its DevTools server")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
        page = next(t for t in targets if t.get("type") == "page")
        self.cdp = DevTools(page["webSocketDebuggerUrl"])
        self.cdp.call("Page.enable")
        self.cdp.call("Runtime.enable")
        self.cdp.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                      deviceScaleFactor=1, mobile=False)

    def open(self, url: str, timeout: float = 60) -> None:
        self.cdp.call("Page.navigate", url="about:blank")  # so a new #hash loads afresh too
        self.cdp.call("Page.navigate", url=url)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = self.cdp.evaluate("document.body && document.body.getAttribute('data-ready')")
            if state == "1":
                return
            time.sleep(0.1)
        raise AssertionError(f"viewer did not become ready: {url}")

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        # two animation frames, so any requested redraw has reached the screen
        self.cdp.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
        png = base64.b64decode(self.cdp.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def quit(self) -> None:
        try:
            if hasattr(self, "cdp"):
                self.cdp.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if CHROMIUM is None:
        pytest.skip("headless Chromium not installed (Debian: apt-get install -y chromium)")
    b = Browser(tmp_path_factory.mktemp("chromium-profile"))
    yield b
    b.quit()


# ------------------------------------------------------------------------ test clouds
def two_colour_torus(n: int = 6000, seed: int = 0) -> PointCloud:
    """A torus with a smooth scalar field and six labelled sectors."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 2 * np.pi, (2, n))
    pts = np.c_[(1 + 0.4 * np.cos(v)) * np.cos(u), 0.4 * np.sin(v), (1 + 0.4 * np.cos(v)) * np.sin(u)]
    return PointCloud(pts, fields={"wave": np.cos(3 * u), "sector": (u // (np.pi / 3)).astype(np.int64)})


def drawn_mask(img: np.ndarray) -> np.ndarray:
    return np.abs(img.astype(int) - BACKGROUND).sum(axis=2) > 30


def canvas_region(img: np.ndarray) -> np.ndarray:
    """The middle of the page, clear of the panels in the corners."""
    h, w = img.shape[:2]
    return img[h // 4: 3 * h // 4, w // 3: 2 * w // 3]


# ------------------------------------------------------------------------ file-level tests
def test_page_is_self_contained(tmp_path):
    info = write_viewer(two_colour_torus(), tmp_path / "v.html")
    assert isinstance(info, ViewerInfo)
    assert info.fields == ("wave", "sector") and info.n_shown == info.n_points == 6000
    page = (tmp_path / "v.html").read_text()
    # nothing fetched at view time: no external scripts, styles, images or fetches
    for needle in ("src=\"http", "href=\"http", "<link", "fetch(", "XMLHttpRequest", "import("):
        assert needle not in page
    data = json.loads(page.split('id="pcshape-data">', 1)[1].split("</script>", 1)[0])
    pts = np.frombuffer(base64.b64decode(data["points"]), np.float32).reshape(-1, 3)
    np.testing.assert_allclose(pts * data["scale"] + np.array(data["offset"]),
                               two_colour_torus().points, atol=1e-6)
    kinds = {f["name"]: f["kind"] for f in data["fields"]}
    assert kinds == {"wave": "scalar", "sector": "categorical"}
    assert data["index"] is None and data["note"] == ""


@pytest.mark.parametrize("size", [1e300, 1e-300])
def test_clouds_beyond_float32_are_shown(tmp_path, capsys, size):
    # float32 overflows past 3e38: a sphere at 1e300, which every other command reads, failed
    # with "Out of range float values are not JSON compliant" and exit 1
    from pcshape.cli import main

    from pcshape import datasets

    cloud = datasets.sphere(n=500, seed=0)
    path = tmp_path / "far.xyz"
    np.savetxt(path, cloud.points * size)
    assert main(["view", str(path), "-o", str(tmp_path / "v.html")]) == 0
    page = (tmp_path / "v.html").read_text()
    data = json.loads(page.split('id="pcshape-data">', 1)[1].split("</script>", 1)[0])
    pts = np.frombuffer(base64.b64decode(data["points"]), np.float32).reshape(-1, 3)
    assert np.isfinite(pts).all() and 0.1 < np.abs(pts).max() < 10 and data["spacing"] > 0
    np.testing.assert_allclose(pts.astype(np.float64) * data["scale"] + np.array(data["offset"]),
                               cloud.points * size, rtol=1e-6, atol=1e-6 * size)


def test_large_cloud_is_subsampled_with_a_note(tmp_path):
    cloud = two_colour_torus(5000)
    info = write_viewer(cloud, tmp_path / "v.html", max_points=1000)
    assert info.n_shown == 1000 and info.n_points == 5000
    page = (tmp_path / "v.html").read_text()
    data = json.loads(page.split('id="pcshape-data">', 1)[1].split("</script>", 1)[0])
    index = np.frombuffer(base64.b64decode(data["index"]), np.uint32)
    pts = np.frombuffer(base64.b64decode(data["points"]), np.float32).reshape(-1, 3)
    np.testing.assert_allclose(pts * data["scale"] + np.array(data["offset"]), cloud.points[index],
                               atol=1e-6)
    assert "1,000 of 5,000" in data["note"]
    assert DEFAULT_MAX_POINTS >= 100_000


def test_script_breaking_names_are_escaped(tmp_path):
    cloud = PointCloud(np.random.default_rng(1).normal(size=(50, 3)),
                       fields={"</script><b>x": np.arange(50.0)})
    write_viewer(cloud, tmp_path / "v.html", title="<i>t</i>")
    page = (tmp_path / "v.html").read_text()
    assert page.count("</script>") == 2  # the data element's and the library's own
    assert "<i>t</i>" not in page


def test_bad_fields_are_input_errors(tmp_path):
    cloud = two_colour_torus(100)
    with pytest.raises(InputError, match="shape"):
        write_viewer(cloud, tmp_path / "v.html", fields={"short": np.zeros(10)})
    with pytest.raises(InputError, match="no field 'nope'"):
        write_viewer(cloud, tmp_path / "v.html", initial="nope")
    assert not (tmp_path / "v.html").exists()


def test_result_folder_collects_every_per_point_field(tmp_path):
    cloud = two_colour_torus(300)
    cloud.write(tmp_path / "cloud.ply", hks_t0_01=cloud.fields["wave"] * 2)
    np.savetxt(tmp_path / "labels.txt", cloud.fields["sector"], fmt="%d")
    np.save(tmp_path / "hks.npy", np.c_[cloud.fields["wave"], cloud.fields["wave"] ** 2])
    (tmp_path / "summary.txt").write_text("3 segments\n")
    loaded, extra, notes = load_folder(tmp_path)
    assert len(loaded) == 300
    assert {"labels", "hks[0]", "hks[1]"} <= set(extra)
    np.testing.assert_array_equal(extra["labels"], cloud.fields["sector"])
    assert any("summary.txt" in n for n in notes)
    info = write_viewer(tmp_path, tmp_path / "viewer.html")
    assert {"labels", "hks[0]", "hks_t0_01"} <= set(info.fields)


def test_the_first_view_is_a_result_not_a_constant_channel(tmp_path):
    # a segment PLY of an RGBA scan: its first property is the scan's alpha, 255 everywhere,
    # which the page showed first (one colour); the segments are the view a user asked for
    import json

    cloud = two_colour_torus(300)
    scan = PointCloud(cloud.points, colors=np.full((300, 3), 90, dtype=np.uint8),
                      fields={"alpha": np.full(300, 255.0), "segment": cloud.fields["sector"]})

    def first(page):
        text = page.read_text()
        payload = text.split('id="pcshape-data"')[1].split(">", 1)[1].split("</script>")[0]
        return json.loads(payload.replace("<\\/", "</"))["initial"]

    write_viewer(scan, tmp_path / "a.html")
    assert first(tmp_path / "a.html") == "segment"
    write_viewer(scan, tmp_path / "b.html", fields={"hks": cloud.fields["wave"]})
    assert first(tmp_path / "b.html") == "hks"  # the caller's own field first
    bare = PointCloud(cloud.points, colors=scan.colors, fields={"alpha": np.full(300, 255.0)})
    write_viewer(bare, tmp_path / "c.html")
    assert first(tmp_path / "c.html") == "colour (file)"


# ------------------------------------------------------------------------ in the browser
@needs_browser
@pytest.mark.parametrize("up,turn", [("-y", (1, -1, -1)), ("-z", (1, -1, -1)), ("-x", (-1, -1, 1))])
def test_a_negative_up_axis_shows_the_turned_cloud_upright(browser, tmp_path, up, turn):
    # a depth camera's frames have y down: --up=-y must draw them as the same cloud turned
    # upright is drawn with the plain axis
    cloud = two_colour_torus(400)
    plain_up = up[1]
    # the turn by half a revolution that takes the negative axis to the positive one
    turned = PointCloud(cloud.points * np.array(turn, dtype=float))
    screens = []
    for name, c, axis in (("neg", cloud, up), ("pos", turned, plain_up)):
        page = tmp_path / f"{name}.html"
        write_viewer(c, page, up=axis)
        browser.open(page.as_uri())
        screens.append(np.array([browser.cdp.evaluate(f"window.pcshapeViewer.project({i})")[:2]
                                 for i in range(0, 400, 40)]))
    np.testing.assert_allclose(screens[0], screens[1], atol=0.5)


@needs_browser
@pytest.mark.parametrize("renderer", ["webgl", "2d"])
def test_browser_draws_switches_fields_and_picks(browser, tmp_path, renderer):
    cloud = two_colour_torus()
    page = tmp_path / "viewer.html"
    write_viewer(cloud, page, initial="wave")
    suffix = "#renderer=2d" if renderer == "2d" else ""
    browser.open(page.as_uri() + suffix)
    cdp = browser.cdp
    used = cdp.evaluate("document.body.getAttribute('data-renderer')")
    if renderer == "webgl" and used != "webgl":
        pytest.skip("this Chromium offers no WebGL (the 2D fallback is tested separately)")
    assert used == renderer

    first = browser.screenshot()
    _save_png(first, tmp_path / f"viewer-{renderer}-wave.png")
    mask = drawn_mask(canvas_region(first))
    assert mask.mean() > 0.05, f"the canvas drew almost nothing ({mask.mean():.3f})"

    # switch the field through the menu, as a user would
    options = cdp.evaluate("Array.from(document.getElementById('field').options).map(o => o.value)")
    assert options == ["wave", "sector"]
    cdp.evaluate("var s = document.getElementById('field'); s.value = 'sector';"
                 "s.dispatchEvent(new Event('change'))")
    assert cdp.evaluate("document.body.getAttribute('data-field')") == "sector"
    second = browser.screenshot()
    _save_png(second, tmp_path / f"viewer-{renderer}-sector.png")
    region1, region2 = canvas_region(first), canvas_region(second)
    both = drawn_mask(region1) & drawn_mask(region2)
    changed = (np.abs(region1.astype(int) - region2.astype(int)).sum(axis=2) > 40)[both].mean()
    assert changed > 0.3, f"switching the field changed only {changed:.2f} of the drawn pixels"
    legend = cdp.evaluate("document.getElementById('legend').textContent")
    assert "sector" in legend and "5" in legend

    # the scalar field's colours are clipped at the percentiles until "full range" is ticked
    cdp.evaluate("window.pcshapeViewer.setField('wave')")
    assert "clipped" in cdp.evaluate("document.getElementById('legend').textContent")
    cdp.evaluate("var c = document.getElementById('full'); c.checked = true;"
                 "c.dispatchEvent(new Event('change'))")
    legend = cdp.evaluate("document.getElementById('legend').textContent")
    assert "clipped" not in legend and "-1" in legend
    cdp.evaluate("window.pcshapeViewer.setField('sector')")

    # pick: click where a known point is drawn, the panel names a point near it
    i = int(np.argmax(cloud.points[:, 1]))  # a point on the top rim, in front for this view
    x, y, depth, w = cdp.evaluate(f"window.pcshapeViewer.project({i})")
    for kind in ("mousePressed", "mouseReleased"):
        cdp.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)
    text = cdp.evaluate("document.getElementById('info').textContent")
    assert text.startswith("point "), text
    picked = int(text.split()[1])
    screen = np.array(cdp.evaluate(f"window.pcshapeViewer.project({picked})")[:2])
    assert np.hypot(*(screen - [x, y])) < 8  # a point drawn under the cursor
    assert "wave: " in text and "sector: " in text
    expected = cloud.fields["sector"][picked]
    assert f"sector: {expected}" in text
    # the point's own coordinates, not the stored (position - offset) / scale
    shown = text.splitlines()[1].split()
    xyz = [float(shown[1]), float(shown[3]), float(shown[5])]
    assert np.allclose(xyz, cloud.points[picked], rtol=1e-3, atol=1e-4), (xyz, cloud.points[picked])


@needs_browser
def test_url_hash_selects_field_and_file_colours(browser, tmp_path):
    cloud = two_colour_torus(2000)
    rgb = np.zeros((2000, 3), np.uint8)
    rgb[:, 0] = 230  # all red
    coloured = PointCloud(cloud.points, colors=rgb, fields=cloud.fields)
    page = tmp_path / "v.html"
    write_viewer(coloured, page)
    browser.open(page.as_uri() + "#field=colour%20(file)")
    assert browser.cdp.evaluate("document.body.getAttribute('data-field')") == "colour (file)"
    img = canvas_region(browser.screenshot())
    drawn = img[drawn_mask(img)]
    assert len(drawn) > 100
    # shaded red: red dominates every drawn pixel
    assert (drawn[:, 0] > drawn[:, 1] + 60).mean() > 0.9


def _save_png(img: np.ndarray, path: Path) -> None:
    from PIL import Image

    Image.fromarray(img).save(path)


def test_view_command(tmp_path, capsys):
    from pcshape.cli import main

    cloud = two_colour_torus(400)
    cloud.write(tmp_path / "c.ply")
    np.savetxt(tmp_path / "labels.txt", cloud.fields["sector"], fmt="%d")
    np.savetxt(tmp_path / "eigenvalues.txt", np.arange(10.0))
    assert main(["view", str(tmp_path), "--field", "labels"]) == 0
    out = capsys.readouterr().out
    assert "eigenvalues.txt: 10 rows for 400 points; left out" in out
    assert (tmp_path / "viewer.html").exists() and "labels" in out
    page = (tmp_path / "viewer.html").read_text()
    assert '"initial":"labels"' in page and "eigenvalues" not in page.split("pcshape-data")[1][:3000]
    assert main(["view", str(tmp_path / "c.ply"), "-o", str(tmp_path / "c.html"),
                 "--max-points", "100"]) == 0
    assert "100 of 400 points" in capsys.readouterr().out
    # bad input: one line, exit status 2
    assert main(["view", str(tmp_path / "missing.ply")]) == 2
    assert main(["view", str(tmp_path / "c.ply"), "-o", str(tmp_path / "c.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "missing.ply: no such file" in err and "must end with .html" in err
    (tmp_path / "bad.ply").write_text("not a ply\n")
    assert main(["view", str(tmp_path / "bad.ply"), "-o", str(tmp_path / "b.html")]) == 2


def test_new_results_remove_the_viewer_of_old_ones(tmp_path, capsys):
    """A viewer embeds its results: re-running segment into the folder removes the old one
    (with a note), and never a viewer.html pcshape did not write."""
    from pcshape import PointCloud, datasets
    from pcshape.cli import main

    src = tmp_path / "in.ply"
    PointCloud(datasets.load("sphere", n=400, seed=0).points).write(src)
    out = tmp_path / "seg"
    assert main(["segment", str(src), "-k", "20", "-o", str(out), "-q"]) == 0
    assert main(["view", str(out), "-q"]) == 0 and (out / "viewer.html").exists()
    assert main(["segment", str(src), "-k", "20", "-o", str(out)]) == 0
    assert "removed" in capsys.readouterr().out and not (out / "viewer.html").exists()
    (out / "viewer.html").write_text("<html>my own page</html>")
    assert main(["segment", str(src), "-k", "20", "-o", str(out), "-q"]) == 0
    assert (out / "viewer.html").read_text() == "<html>my own page</html>"


def test_a_bounding_box_that_overflows_is_refused(tmp_path, capsys):
    # finite coordinates near ±1.7e308 span an infinite box: the page drew nothing (a JSON
    # error before the scale was stored)
    from pcshape import datasets
    from pcshape.cli import main

    path = tmp_path / "huge.xyz"
    np.savetxt(path, np.vstack([datasets.sphere(n=100, seed=0).points, [[1.7e308, 0, 0],
                                                                       [-1.7e308, 0, 0]]]))
    assert main(["view", str(path), "-o", str(tmp_path / "v.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bounding box overflows" in err[0] and str(path) in err[0]
    assert not (tmp_path / "v.html").exists()


def test_a_segment_folder_of_a_scan_with_dropped_points_says_what_labels_txt_is(tmp_path, capsys):
    # labels.txt has a row per input point (dropped NaN rows as -1) beside a PLY of the valid
    # points: the viewer said "500 rows for 490 points; left out" as if something were lost
    from pcshape import datasets
    from pcshape.cli import main

    pts = datasets.sphere(500, seed=0).points
    pts[::50] = np.nan
    path = tmp_path / "scan.xyz"
    np.savetxt(path, pts)
    assert main(["segment", str(path), "-k", "30", "-q", "-o", str(tmp_path / "seg")]) == 0
    assert main(["view", str(tmp_path / "seg"), "-o", str(tmp_path / "v.html")]) == 0
    out = capsys.readouterr().out
    assert "labels.txt: one row per input point (500, dropped points included) for the 490 " \
           "shown; its labels are the 'segment' field" in out and "left out" not in out


# ----------------------------------------------------------------- argument checks
@pytest.mark.parametrize("kwargs, error, message", [
    (dict(max_points=float("nan")), ValueError, "max_points must be an integer"),  # accepted
    (dict(max_points=float("inf")), ValueError, "max_points must be an integer"),
    (dict(max_points="10"), ValueError, "max_points must be an integer"),
    (dict(max_points=None), ValueError, "max_points must be an integer"),
    (dict(max_points=True), ValueError, "max_points must be an integer"),
    (dict(max_points=2.5), ValueError, "max_points must be an integer"),
    (dict(max_points=0), ValueError, "max_points must be >= 1"),
    # "'list' object has no attribute 'items'"
    (dict(fields=[np.zeros(50)]), TypeError, "fields must be a mapping name -> "),
    (dict(fields={"c": np.ones(50, complex)}), InputError, "field 'c' must hold numbers"),
    (dict(up=None), ValueError, "up must be one of"),
    (dict(seed="x"), ValueError, "seed must be a non-negative integer or None"),
    (dict(initial=3), TypeError, "initial must be a str or None"),
    (dict(title=["t"]), TypeError, "title must be a str or None"),
])
def test_write_viewer_names_a_bad_argument(tmp_path, kwargs, error, message):
    pts = np.random.default_rng(0).normal(size=(50, 3))
    with pytest.raises(error, match=message):
        write_viewer(PointCloud(pts), tmp_path / "v.html", **kwargs)
    assert not (tmp_path / "v.html").exists()


def test_write_viewer_takes_numpy_scalars(tmp_path):
    pts = np.random.default_rng(0).normal(size=(50, 3))
    info = write_viewer(PointCloud(pts), tmp_path / "v.html", max_points=np.int64(20),
                        seed=np.int32(1), fields={"x": pts[:, 0]})
    assert info.n_shown == 20 and "x" in info.fields


def test_names_and_titles_that_are_not_utf8_are_shown_with_a_replacement(tmp_path):
    # os.fsdecode keeps the byte \xff as the surrogate \udcff, which UTF-8 cannot encode: the
    # page crashed with UnicodeEncodeError
    name = os.fsdecode(b"\xff.xyz")
    np.savetxt(tmp_path / name, two_colour_torus(300).points)
    write_viewer(tmp_path / name, tmp_path / "a.html")
    assert "<title>\ufffd.xyz" in (tmp_path / "a.html").read_text(encoding="utf-8")
    write_viewer(tmp_path / name, tmp_path / "b.html", title=os.fsdecode(b"t\xfe"))
    assert "<title>t\ufffd" in (tmp_path / "b.html").read_text(encoding="utf-8")


# ----------------------------------------------------------------- field values
def _page_data(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    return json.loads(text.split('id="pcshape-data">', 1)[1].split("</script>", 1)[0])


def _stored_fields(page: Path) -> dict[str, np.ndarray]:
    """Each field of the page decoded as the page does: scalars un-scaled, labels from codes."""
    out = {}
    for f in _page_data(page)["fields"]:
        raw = base64.b64decode(f["data"])
        if f["kind"] == "categorical":
            codes = np.frombuffer(raw, f["codes"]).astype(np.int64)
            table = np.array(f["labels"] + f["unassigned"][::-1], dtype=object)
            # code k >= 0 -> labels[k]; code -1 - j -> unassigned[j] (the reversed tail)
            out[f["name"]] = table[np.where(codes >= 0, codes, codes + len(table))]
        elif f["kind"] == "scalar":
            out[f["name"]] = np.frombuffer(raw, np.float32).astype(np.float64) * f["scale"] + f["offset"]
    return out


def _extreme_fields(n: int = 2000) -> dict[str, np.ndarray]:
    r = np.random.default_rng(0)
    return {"gps_time": 1.7e9 + np.sort(r.random(n)) * 100,
            "label_2p24": 16777216 + r.integers(0, 5, n),
            "ids": 2 ** 40 + r.integers(0, 50, n),
            "id64": 2 ** 62 + r.integers(0, 3, n),
            "huge": r.normal(size=n) * 1e300, "tiny": r.random(n) * 1e-50,
            "counts": r.integers(0, 5_000_000, n) + 10 ** 12}


def test_field_values_keep_their_precision(tmp_path):
    # fields were bare float32: GPS times 1.7e9 + 0..100 s fell on 2 values, labels at 2^24
    # merged (5 -> 3), 2^40 + k ids on 1, ±1e300 became inf and 1e-50 became 0
    fields = _extreme_fields()
    page = tmp_path / "v.html"
    write_viewer(PointCloud(np.random.default_rng(1).normal(size=(2000, 3))), page, fields=fields)
    kinds = {f["name"]: f["kind"] for f in _page_data(page)["fields"]}
    stored = _stored_fields(page)
    for name in ("gps_time", "huge", "tiny"):
        assert kinds[name] == "scalar"
        v = fields[name]
        half = (v.max() - v.min()) / 2
        assert np.abs(stored[name] - v).max() <= 1.2e-7 * half, name
        # two values closer than float32's step of the range may meet (1 pair in 2000)
        assert len(np.unique(stored[name])) >= 0.99 * len(np.unique(v)), name
    for name in ("label_2p24", "ids", "id64"):
        assert kinds[name] == "categorical"
        assert [int(x) for x in stored[name]] == fields[name].tolist(), name
    # integers spanning less than 2^24 are kept exactly even as a scalar
    assert kinds["counts"] == "scalar"
    assert np.array_equal(stored["counts"], fields["counts"])


def test_values_and_points_near_float64_s_limit(tmp_path):
    """A scale of 2.0 ** round(log2(x)) overflowed (OverflowError) from x ≈ 1.27e308: a field
    spanning ±1.7e308, or points spanning 1.5e308, made write_viewer die (D2 likewise)."""
    from pcshape import d2_distribution as pcshape_d2
    from pcshape.cloud import power_of_two_near

    rng = np.random.default_rng(0)
    v = np.r_[-1.7e308, 1.7e308, rng.random(98)]
    page = tmp_path / "v.html"
    write_viewer(PointCloud(rng.normal(size=(100, 3))), page, fields={"v": v})
    assert np.abs(_stored_fields(page)["v"] - v).max() <= 1.2e-7 * 1.7e308
    write_viewer(PointCloud(rng.random((20, 3)) * 1.5e308), tmp_path / "p.html")
    d2 = pcshape_d2(PointCloud(rng.random((200, 3)) * 1.5e308))
    assert np.isfinite(d2.values).all()
    assert power_of_two_near(1.7e308) == 2.0 ** 1023 and power_of_two_near(3.0) == 4.0


def test_normals_along_the_axes_are_scalars_not_labels(tmp_path):
    """Normals became fields; the viewer asked is_categorical without the field's name, so a
    cube's face normals (-1 / 0 / 1) were labels, and -1 drawn grey as "unassigned"."""
    n = 300
    normals = np.zeros((n, 3))
    normals[np.arange(n), np.arange(n) % 3] = np.where(np.arange(n) % 2, 1.0, -1.0)
    page = tmp_path / "v.html"
    write_viewer(PointCloud(np.random.default_rng(2).random((n, 3)), normals=normals), page,
                 fields={"segment": np.arange(n) % 4})
    kinds = {f["name"]: f["kind"] for f in _page_data(page)["fields"]}
    assert kinds["nx"] == kinds["ny"] == kinds["nz"] == "scalar"
    assert kinds["segment"] == "categorical"


@needs_browser
def test_pick_panel_and_legend_show_the_true_values(browser, tmp_path):
    fields = _extreme_fields(500)
    page = tmp_path / "v.html"
    write_viewer(PointCloud(np.random.default_rng(1).normal(size=(500, 3))), page, fields=fields)
    browser.open(page.as_uri() + "#field=label_2p24")
    cdp = browser.cdp
    legend = cdp.evaluate("document.getElementById('legend').textContent")
    assert all(str(16777216 + k) in legend for k in range(5)), legend
    # five labels drawn in five colours (the codes are the palette ranks)
    assert cdp.evaluate("new Set(window.pcshapeViewer.fields.find(f => f.name == 'label_2p24')"
                        ".values).size") == 5
    for i in (0, 137, 499):
        cdp.evaluate(f"window.pcshapeViewer.showPick({i})")
        lines = dict(line.split(": ", 1) for line in
                     cdp.evaluate("document.getElementById('info').textContent").splitlines()[2:])
        assert lines["label_2p24"] == str(fields["label_2p24"][i])
        assert lines["ids"] == str(fields["ids"][i])
        assert lines["id64"] == str(fields["id64"][i])  # past 2^53: sent as digits
        assert abs(float(lines["gps_time"]) - fields["gps_time"][i]) < 1e-4, lines["gps_time"]
        for name in ("huge", "tiny"):
            assert float(lines[name]) == pytest.approx(fields[name][i], rel=1e-6), lines[name]
        assert lines["counts"] == str(fields["counts"][i])
    cdp.evaluate("window.pcshapeViewer.setField('gps_time')")
    cdp.evaluate("var c = document.getElementById('full'); c.checked = true;"
                 "c.dispatchEvent(new Event('change'))")
    ticks = cdp.evaluate("Array.from(document.querySelectorAll('#legend .ticks span'))"
                         ".map(s => s.textContent)")
    # the range ends to 1/1000 of the range (both read "1.7000e+9")
    ends = np.array([fields["gps_time"].min(), fields["gps_time"].max()])
    assert np.abs(np.array([float(t) for t in ticks]) - ends).max() < 0.1, ticks


@needs_browser
def test_nan_labels_have_a_legend_entry(browser, tmp_path):
    # NaN labels were drawn grey, but only labels < 0 gave the legend its 'unassigned' entry
    seg = np.repeat(np.arange(4.0), 50)
    seg[::4] = np.nan
    page = tmp_path / "v.html"
    write_viewer(PointCloud(np.random.default_rng(1).normal(size=(200, 3))), page,
                 fields={"seg": seg})
    browser.open(page.as_uri())
    legend = browser.cdp.evaluate("document.getElementById('legend').textContent")
    assert "unassigned (NaN)" in legend, legend
    browser.cdp.evaluate("window.pcshapeViewer.showPick(0)")
    assert "seg: NaN" in browser.cdp.evaluate("document.getElementById('info').textContent")


@needs_browser
@pytest.mark.parametrize("text", ["<!--<script>", "<!--<script></script>-->x", "</script><b>"])
def test_titles_and_names_with_markup_open(browser, tmp_path, text):
    # a title or field name "<!--<script>" put the tokenizer in its double-escaped state: the
    # library's <script> was swallowed and the page never became ready (only "</" was escaped)
    page = tmp_path / "v.html"
    write_viewer(PointCloud(np.random.default_rng(1).normal(size=(50, 3))), page,
                 fields={text: np.arange(50.0)}, title=text)
    assert "<script>" not in page.read_text().split("</title>")[0]
    browser.open(page.as_uri())  # fails unless data-ready is set
    cdp = browser.cdp
    assert cdp.evaluate("document.getElementById('title').textContent") == text
    assert cdp.evaluate("document.title") == f"{text} — pcshape viewer"
    assert cdp.evaluate("document.body.getAttribute('data-field')") == text
    assert cdp.evaluate("document.scripts.length") == 2


def test_a_table_with_too_many_columns_is_noted(tmp_path, capsys):
    # a 100-column table was dropped with no note, though load_folder promises one
    from pcshape.cli import main

    cloud = two_colour_torus(300)
    cloud.write(tmp_path / "cloud.ply")
    rng = np.random.default_rng(0)
    np.save(tmp_path / "hks100.npy", rng.random((300, 100)))
    np.save(tmp_path / "hks10.npy", rng.random((300, 10)))
    _, extra, notes = load_folder(tmp_path)
    assert "hks10[9]" in extra and not any(k.startswith("hks100") for k in extra)
    note = "hks100.npy: 100 columns, more than the 64 shown as fields; left out"
    assert note in notes
    assert note in write_viewer(tmp_path, tmp_path / "v.html").notes
    assert main(["view", str(tmp_path), "-o", str(tmp_path / "w.html")]) == 0
    assert note in capsys.readouterr().out


def test_the_files_normals_are_fields(tmp_path):
    # nx ny nz of a PLY went to cloud.normals, which the page never showed
    cloud = two_colour_torus(300)
    normals = cloud.points / np.linalg.norm(cloud.points, axis=1, keepdims=True)
    PointCloud(cloud.points, normals=normals, fields={"wave": cloud.fields["wave"]}).write(
        tmp_path / "n.ply")
    info = write_viewer(tmp_path / "n.ply", tmp_path / "v.html")
    assert info.fields[:1] == ("wave",) and {"nx", "ny", "nz"} <= set(info.fields)
    stored = _stored_fields(tmp_path / "v.html")
    np.testing.assert_allclose(np.c_[stored["nx"], stored["ny"], stored["nz"]], normals, atol=1e-6)
    assert _page_data(tmp_path / "v.html")["initial"] == "wave"  # a result first, not a normal


@pytest.mark.parametrize("n", [1, 2, 3])
def test_view_draws_files_of_one_to_three_points(tmp_path, capsys, n):
    # "the file has 1 valid point(s); at least 4 are needed": drawing needs no operator
    from pcshape.cli import main

    path = tmp_path / "few.xyz"
    np.savetxt(path, np.arange(3.0 * n).reshape(n, 3))
    assert main(["view", str(path), "-o", str(tmp_path / "v.html")]) == 0
    assert f"{n} point{'s' if n > 1 else ''}," in capsys.readouterr().out
    pts = np.frombuffer(base64.b64decode(_page_data(tmp_path / "v.html")["points"]), np.float32)
    assert len(pts) == 3 * n
    np.savetxt(path, np.full((2, 3), np.nan))
    assert main(["view", str(path), "-o", str(tmp_path / "v.html")]) == 2  # none is still an error
    assert "0 valid point(s)" in capsys.readouterr().err
