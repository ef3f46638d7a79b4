"""Meshcat replays: localhost only, written atomically, small, self-contained, and
showing the arm when headless Chromium renders them with the network cut off."""

import base64
import gc
import http.server
import ipaddress
import re
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from armstack import models
import armstack.models.files as files
import armstack.systems.replay as replay
from armstack.models.errors import OutputPathError
from armstack.systems.plant import add_arm_plant
from armstack.systems.replay import (
    add_meshcat_visualizer,
    atomic_write_text,
    camera_pose,
    check_writable,
    frame_camera,
    make_meshcat,
    start_recording,
    write_replay,
)

pytestmark = [pytest.mark.drake]

NAMES = models.registered_names()
MAX_REPLAY_BYTES = 10_000_000
# Recorded time (s): long enough for the arm to move visibly, short enough that
# it is still near the reference posture the camera frames.
DURATION = 0.25
# Screenshot window, and how long a replay may take to load and play its
# animation in Chromium (a 4 MB replay takes about 1.3 s on 2 cores).
WINDOW = (800, 600)
WAIT_MS = 30_000
# A pixel belongs to the arm when some channel differs by more than this (of 255)
# between the replay and the same replay with the arm's geometry deleted.
PIXEL_TOLERANCE = 24


@pytest.fixture(scope="module")
def meshcat():
    """One localhost Meshcat server for the module."""
    return make_meshcat()


def _record(meshcat, arm, path, cache_dir, *, duration=DURATION):
    """Simulate ``arm`` falling from near its reference posture with zero torque
    for ``duration`` s, recording it, and write the replay to ``path``."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    meshcat.Delete()
    meshcat.DeleteRecording()
    builder = DiagramBuilder()
    handles = add_arm_plant(builder, arm, cache_dir=cache_dir)
    visualizer = add_meshcat_visualizer(builder, handles.scene_graph, meshcat)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = handles.plant.GetMyContextFromRoot(context)
    # Off the reference, so that arms resting there in equilibrium (the upright
    # double pendulum) fall too.
    handles.plant.SetPositions(plant_context, arm.reference_q + 0.1)
    handles.plant.get_actuation_input_port().FixValue(plant_context, np.zeros(arm.nu))
    frame_camera(meshcat, arm)
    simulator = Simulator(diagram, context)
    start_recording(visualizer)
    simulator.AdvanceTo(duration)
    return write_replay(meshcat, visualizer, path)


# ------------------------------------------------------------------- meshcat
def _listening_addresses(port):
    """IP addresses with a TCP socket listening on ``port`` (from /proc/net/tcp{,6})."""
    found = []
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            local, state = fields[1], fields[3]
            address, _, port_hex = local.partition(":")
            if state != "0A" or int(port_hex, 16) != port or len(address) != width:
                continue
            # The kernel prints each 32-bit word of the address in host (little-endian) order.
            words = [bytes.fromhex(address[i : i + 8])[::-1] for i in range(0, width, 8)]
            found.append(ipaddress.ip_address(b"".join(words)))
    return found


def test_meshcat_listens_on_localhost_only(meshcat):
    url = urlparse(meshcat.web_url())
    assert url.hostname in ("localhost", "127.0.0.1", "::1"), f"web_url {meshcat.web_url()!r}"
    assert 7000 <= url.port <= 7999, f"web_url {meshcat.web_url()!r}: port outside 7000-7999"
    addresses = _listening_addresses(url.port)
    if not addresses and not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp to read listening sockets from")
    assert addresses, f"nothing listens on port {url.port} ({meshcat.web_url()})"
    assert all(a.is_loopback for a in addresses), f"port {url.port} listens on {addresses}"


# ---------------------------------------------------------------- the camera
def _look_at(p_WC, p_WT):
    """Rows: the camera's right, up and forward unit vectors in the world (z up)."""
    forward = (p_WT - p_WC) / np.linalg.norm(p_WT - p_WC)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return np.array([right, np.cross(right, forward), forward])


@pytest.mark.parametrize("name", NAMES)
def test_camera_sees_the_whole_arm(name, arms):
    arm = arms[name]
    p_WC, p_WT = camera_pose(arm)
    assert p_WC[2] > p_WT[2] and p_WC[0] > p_WT[0] and p_WC[1] < p_WT[1], f"{name}: camera {p_WC}"
    R_CW = _look_at(p_WC, p_WT)
    points = replay._posture_points(arm, arm.reference_q)
    x, y, depth = (R_CW @ (points - p_WC).T)
    assert np.all(depth > 0.05), f"{name}: a point of the arm is behind the camera"
    # Meshcat's camera: 75 deg vertical field of view; the 4:3 window is wider.
    tan_half = np.tan(np.radians(75.0 / 2))
    assert np.all(np.abs(y / depth) < 0.9 * tan_half), f"{name}: arm leaves the view vertically"
    assert np.all(np.abs(x / depth) < 0.9 * tan_half * 4 / 3), f"{name}: arm leaves the view sideways"
    # ... and fills a fair part of it.
    assert np.ptp(y / depth) > 0.3 * tan_half, f"{name}: arm is a speck in the view"


# --------------------------------------------------------- writing the file
class _FakeVisualizer:
    """Records the recording calls ``write_replay`` makes."""

    def __init__(self):
        self.calls = []

    def StopRecording(self):
        self.calls.append("StopRecording")

    def PublishRecording(self):
        self.calls.append("PublishRecording")


def _animated_page(body="x" * 100_000, frames=3):
    """A page shaped as Meshcat's ``StaticHtml``: a "set_animation" command (as
    a base64 msgpack blob) with one track of ``frames`` keys."""
    import base64

    command = b"\x83\xa4type\xadset_animation\xaaanimations\x91" + b"\xa4keys" + b"\x82\xa4time\x00" * frames
    return f'<html>{body}<script>fetch("data:application/octet-binary;base64,{base64.b64encode(command).decode()}")</script></html>'


class _FakeMeshcat:
    def __init__(self, html=None):
        self.html = _animated_page() if html is None else html

    def StaticHtml(self):
        return self.html


def test_write_replay_stops_publishes_and_creates_folders(tmp_path):
    visualizer = _FakeVisualizer()
    page = _animated_page("ok")
    path = write_replay(_FakeMeshcat(page), visualizer, tmp_path / "a" / "b" / "r.html")
    assert visualizer.calls == ["StopRecording", "PublishRecording"]
    assert path == tmp_path / "a" / "b" / "r.html" and path.read_text() == page
    assert sorted(p.name for p in path.parent.iterdir()) == ["r.html"], "temporary file left"
    assert path.stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("fail_at", ["write", "replace"])
@pytest.mark.parametrize("existing", [False, True])
def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch, fail_at, existing):
    path = tmp_path / "out" / "replay.html"
    if existing:
        path.parent.mkdir()
        path.write_text("old replay")

    def half_then_interrupt(f, data):
        f.write(data[: len(data) // 2])
        raise KeyboardInterrupt

    def interrupt(*args):
        raise KeyboardInterrupt

    if fail_at == "write":
        monkeypatch.setattr(files, "_write_bytes", half_then_interrupt)
    else:
        monkeypatch.setattr(files.os, "replace", interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_replay(_FakeMeshcat(), _FakeVisualizer(), path)
    left = sorted(p.name for p in path.parent.iterdir())
    assert left == (["replay.html"] if existing else []), f"interrupted at {fail_at}: left {left}"
    if existing:
        assert path.read_text() == "old replay", f"interrupted at {fail_at}: old replay changed"


def test_unwritable_paths_raise_before_anything_runs(tmp_path):
    (tmp_path / "a_file").write_text("")
    cases = {
        "a directory": tmp_path,
        "under a file": tmp_path / "a_file" / "replay.html",
        "deep under a file": tmp_path / "a_file" / "sub" / "replay.html",
    }
    for what, path in cases.items():
        with pytest.raises(OutputPathError, match=re.escape(str(path))):
            check_writable(path)
        visualizer = _FakeVisualizer()
        with pytest.raises(OutputPathError, match=re.escape(str(path))):
            write_replay(_FakeMeshcat(), visualizer, path)
        assert visualizer.calls == [], f"{what}: recording touched before the path check"
    with pytest.raises(OutputPathError, match="not a regular file"):
        check_writable("/dev/null")


def test_check_writable_creates_nothing(tmp_path):
    path = tmp_path / "new" / "deeper" / "replay.html"
    assert check_writable(path) == path
    assert list(tmp_path.iterdir()) == []
    assert atomic_write_text(path, "<html/>").read_text() == "<html/>"


# ---------------------------------------------------------------- the replay
# A replay loads nothing by URL: no <script src> at all, no <link href> but inline
# data, and no src=, CSS url(), ES import or fetch() of an http(s) or //host URL.
_EXTERNAL_LOAD = re.compile(
    r"""<script[^>]*\ssrc\s*=|<link[^>]*\shref\s*=\s*(?!["']?data:)"""
    r"""|\ssrc\s*=\s*["']?(?:https?:)?//|url\(\s*["']?(?:https?:)?//"""
    r"""|\b(?:from|import|fetch)\s*\(?\s*["'](?:https?:)?//""",
    re.IGNORECASE,
)


@pytest.mark.parametrize("name", NAMES)
def test_replay_is_small_and_self_contained(name, arms, meshcat, tmp_path, cache_dir):
    path = _record(meshcat, arms[name], tmp_path / "replays" / f"{name}.html", cache_dir)
    assert path.is_file()
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name], "temporary file left"
    size = path.stat().st_size
    assert size < MAX_REPLAY_BYTES, f"{name}: replay is {size / 1e6:.1f} MB"
    html = path.read_text()
    loads = sorted({m.group(0) for m in _EXTERNAL_LOAD.finditer(html)})
    assert not loads, f"{name}: replay loads external resources: {loads}"
    # The scene arrives as msgpack'd commands in base64 data: URLs.
    commands = b"".join(base64.b64decode(c) for c in re.findall(r'"data:[^;"]*;base64,([^"]*)"', html))
    assert b"set_animation" in commands, f"{name}: no recorded animation"
    assert b"/drake/visualizer/" in commands and commands.count(b"meshfile") >= 2, f"{name}: no arm meshes"


# ------------------------------------------------------- replays without a recipe
def _falling_loop(arm, meshcat):
    """The arm under a zero-gain PD (it falls), built with ``meshcat``."""
    from armstack.stack.pid import PID
    from armstack.systems.controllers import PIDController
    from armstack.systems.diagram import build_closed_loop

    block = PIDController(PID.for_arm(arm, 0.01, kp=0.0, kd=0.0, gravity_compensation=False))
    return build_closed_loop(arm, block, reference=np.zeros(arm.nq + arm.nv), meshcat=meshcat)


def _camera_target(html):
    msgpack = pytest.importorskip("msgpack")
    for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
        raw = base64.b64decode(blob)
        if b"set_target" in raw[:32]:
            return np.array(msgpack.unpackb(raw, strict_map_key=False)["value"])
    return None


def test_closed_loop_with_meshcat_frames_the_arm_and_records_each_run(arms, tmp_path):
    from armstack.systems.diagram import simulate
    from armstack.systems.replay import recorded_frames

    arm = arms["double_pendulum"]
    meshcat = make_meshcat()  # a fresh scene: no camera target yet
    assert _camera_target(meshcat.StaticHtml()) is None
    loop = _falling_loop(arm, meshcat)
    _, p_WT = camera_pose(arm)
    # Meshcat's scene is y-up: the target (x, y, z) of Drake's z-up world is sent as (x, z, -y).
    np.testing.assert_allclose(_camera_target(meshcat.StaticHtml()), [p_WT[0], p_WT[2], -p_WT[1]])
    x0 = np.r_[0.3, 0.0, 0.0, 0.0]
    frames = []
    for k, duration in enumerate((2 * DURATION, DURATION)):  # a long run, then a short one
        simulate(loop, x0=x0, duration=duration, html=tmp_path / f"run{k}.html")
        frames.append(recorded_frames((tmp_path / f"run{k}.html").read_text()))
    assert frames[0] >= 2 * DURATION * 64 and DURATION * 64 <= frames[1] < frames[0], (
        f"frames per replay {frames}: each replay should hold its own run only")


def test_a_built_loop_records_under_a_users_own_simulator(arms, tmp_path):
    from pydrake.systems.analysis import Simulator

    from armstack.systems.replay import recorded_frames

    arm = arms["double_pendulum"]
    meshcat = make_meshcat()
    loop = _falling_loop(arm, meshcat)
    simulator = Simulator(loop.diagram)
    loop.plant.SetPositions(loop.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), [0.3, 0.0])
    simulator.AdvanceTo(DURATION)
    path = write_replay(meshcat, loop.visualizer, tmp_path / "own.html")
    assert recorded_frames(path.read_text()) >= DURATION * 64


def _own_diagram(arm, meshcat, cache_dir, *, recorder):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from armstack.systems.replay import add_replay_recorder

    builder = DiagramBuilder()
    handles = add_arm_plant(builder, arm, cache_dir=cache_dir)
    if recorder:
        visualizer = add_replay_recorder(builder, handles.scene_graph, meshcat, arm=arm)
    else:
        visualizer = add_meshcat_visualizer(builder, handles.scene_graph, meshcat)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = handles.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    handles.plant.get_actuation_input_port().FixValue(plant_context, np.zeros(arm.nu))
    handles.plant.SetPositions(plant_context, arm.reference_q + 0.1)
    simulator.AdvanceTo(DURATION)
    return visualizer


def test_a_users_own_diagram_records_with_one_call_before_build(arms, tmp_path, cache_dir):
    from armstack.systems.replay import recorded_frames

    arm = arms["double_pendulum"]
    meshcat = make_meshcat()
    visualizer = _own_diagram(arm, meshcat, cache_dir, recorder=True)
    path = write_replay(meshcat, visualizer, tmp_path / "two_lines.html")
    assert recorded_frames(path.read_text()) >= DURATION * 64
    assert _camera_target(path.read_text()) is not None


def test_write_replay_refuses_a_recording_without_frames(arms, tmp_path, cache_dir):
    from armstack.models.errors import SimulationError

    arm = arms["double_pendulum"]
    meshcat = make_meshcat()
    visualizer = _own_diagram(arm, meshcat, cache_dir, recorder=False)  # never started recording
    path = tmp_path / "still.html"
    with pytest.raises(SimulationError, match=r"write_replay: the recording has no frames, so .*still\.html.* "
                                              r"expected start_recording\(visualizer\) before simulating"):
        write_replay(meshcat, visualizer, path)
    assert not path.exists()


def test_visualizers_of_two_scene_graphs_get_their_own_names(arms, cache_dir, meshcat):
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    first = add_arm_plant(builder, arms["double_pendulum"], cache_dir=cache_dir)
    second = add_arm_plant(builder, arms["double_pendulum"], cache_dir=cache_dir)
    names = [add_meshcat_visualizer(builder, h.scene_graph, meshcat).get_name() for h in (first, second)]
    assert names == ["visualizer", "visualizer_2"]
    builder.Build()


# ------------------------------------------------------------------ Chromium
@pytest.fixture(scope="module")
def browser():
    """The tests' Chromium helper (tests/browser.py); skips when there is no Chromium."""
    import browser as helper

    if helper.chromium() is None:
        pytest.skip(
            f"chromium not available: none of {helper.CHROMIUM_CANDIDATES} is installed "
            "(`make browser` installs Debian's chromium as root)"
        )
    return helper


def _load_rgb(path):
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"), dtype=np.int16)


@pytest.mark.browser
def test_browser_has_no_network(browser, tmp_path):
    """The control: under the test flags a page's requests, to loopback or beyond, fail."""
    hits = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            hits.append(self.path)
            self.send_response(200)
            self.end_headers()
            self.wfile.write(b"reached")

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        local = f"http://127.0.0.1:{server.server_address[1]}/probe"
        page = tmp_path / "probe.html"
        page.write_text(f"""<html><body><script>
const out = (id, v) => document.body.insertAdjacentHTML("beforeend", `<p id="${{id}}">${{v}}</p>`);
for (const [id, url] of [["local", "{local}"], ["remote", "http://network-probe.invalid/x"]]) {{
  fetch(url, {{mode: "no-cors"}}).then(() => out(id, "reached"), () => out(id, "blocked"));
}}
</script></body></html>""")
        with browser.open_page() as chrome:
            chrome.open(page)
            chrome.wait_for('document.querySelectorAll("p").length === 2', timeout_s=20)
            outcome = chrome.evaluate(
                'Object.fromEntries([...document.querySelectorAll("p")].map(p => [p.id, p.textContent]))'
            )
            requested = list(chrome.requests)
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
    assert local in requested, f"the page did not even try: {requested}"
    assert outcome == {"local": "blocked", "remote": "blocked"}, outcome
    assert hits == [], f"the page reached the loopback server: {hits}"


@pytest.mark.browser
@pytest.mark.parametrize("name", NAMES)
def test_replay_shows_the_arm_in_chromium(name, arms, meshcat, browser, tmp_path, cache_dir):
    arm_html = _record(meshcat, arms[name], tmp_path / f"{name}.html", cache_dir)
    # The same replay, camera and animation with the arm's geometry deleted.
    meshcat.Delete("/drake/visualizer")
    empty_html = atomic_write_text(tmp_path / f"{name}_empty.html", meshcat.StaticHtml())
    shots = [(arm_html, tmp_path / f"{name}.png"), (empty_html, tmp_path / f"{name}_empty.png")]
    # The recorded diagram's pydrake objects are garbage by now: collected here, in
    # the main thread, and not by a collection that a screenshot thread happens to
    # trigger (a pydrake destructor run there aborts the process).
    gc.collect()
    gc.disable()
    try:
        with ThreadPoolExecutor(2) as pool:
            rendered = list(pool.map(lambda s: browser.screenshot(*s, size=WINDOW, wait_ms=WAIT_MS), shots))
    finally:
        gc.enable()
    for shot in rendered:
        assert not shot.external_requests, f"{name}: {shot.png.name} requested {shot.external_requests}"
        assert not shot.errors, f"{name}: JavaScript errors in {shot.png.name}: {shot.errors}"
    with_arm, without = (_load_rgb(shot.png) for shot in rendered)
    assert with_arm.shape == without.shape == (WINDOW[1], WINDOW[0], 3)
    # WebGL drew the scene: Meshcat's gradient background and grid, not a blank page.
    assert np.ptp(without.reshape(-1, 3), axis=0).max() > 40, f"{name}: nothing rendered ({shots[1][1]})"
    arm = np.abs(with_arm - without).max(axis=2) > PIXEL_TOLERANCE
    rows, cols = np.nonzero(arm)
    where = f"{name}: see {shots[0][1]} vs {shots[1][1]}"
    assert arm.mean() > 0.005, f"{where}: only {arm.mean():.2%} of the pixels show the arm"
    height, width = arm.shape
    # Framed: the arm's pixels stay off the window's edges and centre near the middle.
    assert rows.min() > 2 and cols.min() > 2 and rows.max() < height - 3 and cols.max() < width - 3, (
        f"{where}: the arm is cut off (rows {rows.min()}-{rows.max()}, cols {cols.min()}-{cols.max()})"
    )
    assert 0.25 < cols.mean() / width < 0.75 and 0.2 < rows.mean() / height < 0.8, (
        f"{where}: the arm is off centre (centroid {cols.mean():.0f}, {rows.mean():.0f})"
    )
    extent = max(rows.max() - rows.min(), cols.max() - cols.min())
    assert extent > 0.2 * min(height, width), f"{where}: the arm is a speck ({extent} px across)"


@pytest.mark.parametrize(
    "text, external",
    [
        ('<script src="https://cdn.example/three.js"></script>', True),
        ('<script type="module" src="main.js"></script>', True),
        ('<img src="//cdn.example/a.png">', True),
        ('<link rel="stylesheet" href="https://cdn.example/a.css">', True),
        ("body { background: url(http://cdn.example/a.png) }", True),
        ('import * as THREE from "https://esm.example/three";', True),
        ('fetch("https://cdn.example/scene.bin")', True),
        ('fetch("data:application/octet-binary;base64,AAAA")', False),
        ('<link rel="icon" href="data:,">', False),
        ("// see https://immersiveweb.dev/ for WebXR", False),
    ],
)
def test_external_load_pattern(text, external):
    assert bool(_EXTERNAL_LOAD.search(text)) == external, text


# ------------------------------------------------------------- goal, paths
def _scene_commands(html):
    msgpack = pytest.importorskip("msgpack")
    cmds = []
    for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
        try:
            cmd = msgpack.unpackb(base64.b64decode(blob), strict_map_key=False)
        except Exception:  # noqa: BLE001 - the viewer's own assets
            continue
        if isinstance(cmd, dict):
            cmds.append(cmd)
    return cmds


def test_goal_marker_is_recorded_into_the_replay_at_the_goal(arms, tmp_path):
    from armstack.systems.diagram import simulate
    from armstack.systems.replay import add_goal_marker

    arm = arms["double_pendulum"]
    meshcat = make_meshcat()
    loop = _falling_loop(arm, meshcat)
    p_WG = np.array([0.03, -0.02, 0.34])
    add_goal_marker(meshcat, p_WG, radius=0.01)
    simulate(loop, x0=np.r_[0.3, 0.0, 0.0, 0.0], duration=DURATION, html=tmp_path / "goal.html")
    cmds = _scene_commands((tmp_path / "goal.html").read_text())
    objects = {c["path"] for c in cmds if c.get("type") == "set_object"}
    assert {"/goal/sphere", "/goal/x", "/goal/y", "/goal/z"} <= objects, objects
    pose = [c for c in cmds if c.get("type") == "set_transform" and c.get("path") == "/goal"]
    assert pose, "the goal marker has no pose in the replay"
    # A column-major 4x4 transform in Drake's z-up world (the viewer turns its root).
    m = np.asarray(pose[-1]["matrix"], dtype=float).reshape(4, 4).T
    np.testing.assert_allclose(m[:3, 3], p_WG, atol=1e-9)


@pytest.mark.parametrize("points", [[[0, 0], [1.5, 1.0]], [[-3, 2], [-2.5, 2.2], [-2.0, 1.0]]])
def test_path_camera_frames_the_bounding_box(points):
    from armstack.systems.replay import path_camera_pose

    p_WC, p_WT = path_camera_pose(points, margin=0.25)
    pts = np.asarray(points, dtype=float)
    np.testing.assert_allclose(p_WT[:2], 0.5 * (pts.min(0) + pts.max(0)))
    assert p_WT[2] == 0 and p_WC[2] > 0  # above the ground, looking down at the path's centre
    half = 0.5 * np.max(pts.max(0) - pts.min(0)) + 0.25
    distance = np.linalg.norm(p_WC - p_WT)
    # Close enough that the box fills the view (a 75 deg field of view fits
    # 2 * half at 1.3 * half), not so close that it is cut off.
    assert 0.9 * half < distance < 1.3 * half, (distance, half)
    far_p_WC, _ = path_camera_pose(pts * 4, margin=0.25)
    assert np.linalg.norm(far_p_WC - path_camera_pose(pts * 4)[1]) > 3 * distance  # scales with the path


# ------------------------------------------------------ framing a whole run
def _in_view(p_WC, p_WT, points, fill=0.95):
    """(x, y) of ``points`` over depth, and whether all are inside ``fill`` of Meshcat's 75 deg 4:3 view."""
    R_CW = _look_at(p_WC, p_WT)
    x, y, depth = (R_CW @ (np.asarray(points) - p_WC).T)
    tan_half = np.tan(np.radians(75.0 / 2))
    inside = np.all(depth > 0.05) and np.all(np.abs(y / depth) < fill * tan_half) and np.all(
        np.abs(x / depth) < fill * tan_half * 4 / 3)
    return y / depth, inside


def test_frame_run_keeps_every_logged_posture_the_goal_and_the_scene_in_view(arms):
    from armstack.systems.replay import add_goal_marker, add_scene_points, frame_run, scene_points, swept_points

    arm = arms["double_pendulum"]
    # A swing-up: hanging (pi, 0) through a full turn to upright (0, 0), as scripts/swingup.py does.
    qs = np.c_[np.linspace(np.pi, 0.0, 200), 0.5 * np.sin(np.linspace(0, 6, 200))]
    meshcat = make_meshcat()
    goal, obstacle = np.array([0.0, 0.0, 0.34]), np.array([[0.3, -0.2, 0.1]])
    add_goal_marker(meshcat, goal, radius=0.01)
    add_scene_points(meshcat, obstacle)
    assert any(np.allclose(p, goal) for p in scene_points(meshcat)) and len(scene_points(make_meshcat())) == 0
    p_WC, p_WT = frame_run(meshcat, arm, qs)
    everything = np.vstack([swept_points(arm, qs), goal, obstacle])
    _, inside = _in_view(p_WC, p_WT, everything)
    assert inside, f"camera {p_WC} -> {p_WT}: part of the run is out of view"
    hanging = replay._posture_points(arm, np.array([np.pi, 0.0]))
    upright = replay._posture_points(arm, np.zeros(2))
    assert _in_view(p_WC, p_WT, hanging)[1] and _in_view(p_WC, p_WT, upright)[1]
    # ... and fills the view: the swept box spans a fair part of its height.
    y, _ = _in_view(p_WC, p_WT, everything)
    assert np.ptp(y) > 0.6 * np.tan(np.radians(75.0 / 2)), f"the run is a speck in the view ({np.ptp(y):.2f})"
    # The replay written holds that camera target (Meshcat's y-up frame: (x, z, -y)).
    np.testing.assert_allclose(_camera_target(meshcat.StaticHtml()), [p_WT[0], p_WT[2], -p_WT[1]])
