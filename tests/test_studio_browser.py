"""keytween studio in a real browser: the server on a free localhost port, the page in headless Chromium.

Set KEYTWEEN_STUDIO_SCREENSHOTS=DIR (e.g. docs/assets) to keep a screenshot of each stage of the task
there (studio-<stage>.jpg), made with the shipped model when it is installed; the checks are the same.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")
uvicorn = pytest.importorskip("uvicorn")
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")

from conftest import walking_clip  # noqa: E402
from keytween.bvh import load_bvh  # noqa: E402
from keytween.geometry import body_headings, rotate_y  # noqa: E402
from keytween.pipeline import MotionGenerator, default_model_path  # noqa: E402
from keytween.skeleton import JOINT_NAMES  # noqa: E402
from keytween.studio.app import LibraryClip, create_app  # noqa: E402
from studio_server import serving  # noqa: E402

# Slow as a whole: its fixtures train, build a corpus or start a server (make test-fast leaves it out).
pytestmark = pytest.mark.slow

SCREENSHOTS = "KEYTWEEN_STUDIO_SCREENSHOTS"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync"]  # fmt: skip


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return None


@pytest.fixture(scope="module")
def corpus_built():
    """Set to let the server's library finish building its corpus (until then the page shows it building)."""
    return threading.Event()


@pytest.fixture(scope="module")
def server(tiny_model, tmp_path_factory, corpus_built):
    shipped = default_model_path()
    screenshots_of_the_real_model = os.environ.get(SCREENSHOTS) and (shipped / "config.json").is_file()
    generator = MotionGenerator(shipped if screenshots_of_the_real_model else tiny_model)
    library = [
        LibraryClip("c0", "a person walks in a curve", walking_clip(frames=60, seed=0), 20.0, actions=("walk", "turn")),
        LibraryClip("c1", "a person walks straight", walking_clip(frames=60, seed=1, turn=0), 20.0, actions=("walk",)),
    ]

    def build_corpus() -> list[LibraryClip]:  # as slow as the test wants: minutes on a fresh machine
        corpus_built.wait(60)
        return library

    app = create_app(lambda: generator, tmp_path_factory.mktemp("studio"), library=build_corpus)
    with serving(app) as url:
        yield url


@pytest.fixture
def page(server):
    executable = chromium_path()
    if executable is None:
        pytest.skip("no chromium on PATH (apt-get install chromium); the studio's browser test needs it")
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        context = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.set_default_timeout(20_000)
        yield page
        browser.close()
        assert not errors, errors


def screenshot(page, stage: str) -> None:
    """Keep the page as it is now as studio-<stage>.jpg, when KEYTWEEN_STUDIO_SCREENSHOTS names a folder."""
    folder = os.environ.get(SCREENSHOTS)
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(folder) / f"studio-{stage}.jpg"), type="jpeg", quality=85)


def timeline(page) -> int:
    return int(page.input_value("#timeline"))


def go_to(page, frame: int) -> None:
    """Go to a frame of the timeline with the keyboard: Home, Shift+→ for tens, → for ones."""
    page.keyboard.press("Home")
    for _ in range(frame // 10):
        page.keyboard.press("Shift+ArrowRight")
    for _ in range(frame % 10):
        page.keyboard.press("ArrowRight")
    assert timeline(page) == frame


def keys(page) -> list[dict]:
    return page.evaluate("studio.state.doc.keyframes")


def keep_going_past_misses(page) -> None:
    """Close the dialog that lists keys the take cannot meet, if the generation raised one."""
    if page.locator("#dialog:not(.hidden)").count():
        page.click("#dialog button[data-choice=keep]")


def generate_take(page, length: int, samples: int, steps: int = 3) -> None:
    """Generate a take from the form (its length, sample count and steps set first) and wait until it is
    done, past the dialog of keys it cannot meet."""
    page.fill("#length", str(length))
    page.keyboard.press("Tab")
    page.fill("#samples", str(samples))
    page.fill("#steps", str(steps))
    page.click("#generate")
    page.wait_for_function("document.querySelector('#status').textContent.includes('done')")
    keep_going_past_misses(page)


def drag_key(page, frame: int, to: int, frames: int) -> None:
    """Drag the diamond of the key at `frame` on the dope sheet to frame `to` of a `frames`-frame timeline."""
    track = page.locator("#keys-track").bounding_box()
    diamond = page.locator(f".kf-marker[data-frame='{frame}']").bounding_box()
    x = track["x"] + 8 + (track["width"] - 16) * to / (frames - 1)
    page.mouse.move(diamond["x"] + diamond["width"] / 2, diamond["y"] + diamond["height"] / 2)
    page.mouse.down()
    page.mouse.move(x, diamond["y"] + diamond["height"] / 2, steps=5)
    page.mouse.up()


def test_animator_task_by_mouse_and_keyboard(page, server, tmp_path, corpus_built):
    """Load keys, key a library pose at another frame, retime it, undo, pose a joint, generate, download."""
    page.goto(server + "/")
    # The library answers while the corpus is built, says so, and lists the clips once it is ready.
    page.wait_for_selector("#library-count:has-text('building the built-in corpus')")
    assert "building the built-in corpus" in page.text_content("#library option")
    corpus_built.set()
    page.wait_for_function("document.querySelectorAll('#library option').length === 3")
    assert "building" not in page.text_content("#library-count")
    page.select_option("#library-action", "turn")
    assert page.locator("#library option").count() == 2 and "1 of 2 clips" in page.text_content("#library-count")
    page.select_option("#library-action", "")
    page.fill("#prompt", "a person walks in a curve")
    page.fill("#samples", "2")
    page.fill("#steps", "3")
    # 1. Load a keyframe file (centimetres, a facing key): the length and the keys come from it.
    path = tmp_path / "keys.json"
    path.write_text(
        json.dumps(
            {
                "format": "keytween-keyframes/1",
                "units": "cm",
                "length": 40,
                "keyframes": [
                    {"frame": 0, "joints": {"pelvis": [0, 89, 0]}},
                    {"frame": 30, "joints": {"pelvis": [40, 88, 120]}, "facing_deg": 90},
                ],
            }
        )
    )
    page.set_input_files("#load-keyframes", str(path))
    page.wait_for_function("studio.state.doc.keyframes.length === 2")
    assert page.input_value("#length") == "40" and page.locator(".kf-marker").count() == 2
    assert keys(page)[1] == {"frame": 30, "joints": {"pelvis": [0.4, 0.88, 1.2]}, "facing_deg": 90}
    # 2. A library pose (clip frame 20) keyed at timeline frame 15 with the keyboard.
    page.fill("#library-filter", "CURVE walks")
    assert page.locator("#library option").count() == 2 and "1 of 2 clips" in page.text_content("#library-count")
    page.select_option("#library", "c0")
    page.wait_for_function("!document.querySelector('#library-preview').classList.contains('hidden')")
    page.locator("#source-frame").scroll_into_view_if_needed()
    slider = page.locator("#source-frame").bounding_box()  # the clip's own frame 20 (of 0-59), by mouse
    page.mouse.click(slider["x"] + 8 + (slider["width"] - 16) * 20 / 59, slider["y"] + slider["height"] / 2)
    source = int(page.input_value("#source-frame"))
    assert abs(source - 20) <= 1 and page.evaluate("studio.state.sourceFrame") == source
    page.click("#pin-full")
    go_to(page, 15)
    page.keyboard.press("k")
    assert [k["frame"] for k in keys(page)] == [0, 15, 30] and len(keys(page)[1]["joints"]) == 22
    clip_pose = page.evaluate(f"studio.state.clip.motion.data.slice({source} * 66, {source} * 66 + 3)")
    assert keys(page)[1]["joints"]["pelvis"] == pytest.approx(clip_pose, abs=1e-4)
    # ... and the same pose dropped on the dope sheet at frame 35, then undone.
    track = page.locator("#keys-track").bounding_box()
    at_35 = {"x": 8 + (track["width"] - 16) * 35 / 39, "y": 10}
    page.drag_and_drop("#library-canvas", "#keys-track", target_position=at_35)
    assert [k["frame"] for k in keys(page)] == [0, 15, 30, 35] and timeline(page) == 35
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [0, 15, 30]
    # Copy the key at frame 30, paste it at the last frame, undo.
    page.keyboard.press(",")
    page.keyboard.press("Control+c")
    page.keyboard.press("End")
    page.keyboard.press("Control+v")
    assert keys(page)[3] == {**keys(page)[2], "frame": 39}
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [0, 15, 30]
    screenshot(page, "keys")
    # 3. Retime it by dragging its diamond, undo and redo with the keyboard.
    drag_key(page, 15, 22, 40)
    assert [k["frame"] for k in keys(page)] == [0, 22, 30]
    screenshot(page, "retime")
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [0, 15, 30]
    assert page.text_content("#status") == "undid: moved the key at frame 15 to 22"
    screenshot(page, "undo")
    page.keyboard.press("Control+Shift+z")
    assert [k["frame"] for k in keys(page)] == [0, 22, 30]
    page.keyboard.press("Control+z")
    # 4. Pose a joint: click the right wrist of the key shown at frame 15, type its height.
    page.keyboard.press(",")  # from frame 22 back to the previous key: frame 15
    assert timeline(page) == 15
    wrist = page.evaluate("studio.main.screenPosition('right_wrist')")
    box = page.locator("#viewport").bounding_box()
    page.mouse.click(box["x"] + wrist["x"], box["y"] + wrist["y"])
    assert page.text_content("#joint-name") == "right_wrist" and page.is_checked("#joint-pin")
    page.fill("#joint-y", "1.6")
    page.keyboard.press("Tab")
    assert keys(page)[1]["joints"]["right_wrist"][1] == 1.6
    # ... and drag the left wrist up by IK: the hand follows the mouse, the feet stay where they were keyed.
    before = keys(page)[1]["joints"]
    hand = page.evaluate("studio.main.screenPosition('left_wrist')")
    page.mouse.move(box["x"] + hand["x"], box["y"] + hand["y"])
    page.mouse.down()
    page.mouse.move(box["x"] + hand["x"] + 10, box["y"] + hand["y"] - 40, steps=8)
    page.mouse.up()
    page.wait_for_function("document.querySelector('#status').textContent.startsWith('placed left_wrist')")
    after = keys(page)[1]["joints"]
    screenshot(page, "wrist-drag")
    assert after["left_wrist"][1] > before["left_wrist"][1] + 0.05
    assert after["left_foot"] == pytest.approx(before["left_foot"], abs=1e-4)
    assert page.evaluate("studio.lastReach.updates") >= 1
    page.keyboard.press("Control+z")
    assert keys(page)[1]["joints"] == before
    page.keyboard.press("Control+Shift+z")
    # With Shift the wrist only rises: its x and z stay.
    placed = keys(page)[1]["joints"]["left_wrist"]
    page.evaluate("studio.lastReach = null")
    hand = page.evaluate("studio.main.screenPosition('left_wrist')")
    page.mouse.move(box["x"] + hand["x"], box["y"] + hand["y"])
    page.mouse.down()
    page.keyboard.down("Shift")
    page.mouse.move(box["x"] + hand["x"] + 25, box["y"] + hand["y"] - 20, steps=5)
    page.mouse.up()
    page.keyboard.up("Shift")
    page.wait_for_function("studio.lastReach !== null")
    risen = keys(page)[1]["joints"]["left_wrist"]
    assert risen[1] > placed[1] + 0.03 and risen[0] == pytest.approx(placed[0], abs=2e-3)
    assert risen[2] == pytest.approx(placed[2], abs=2e-3)
    # 5. A shorter length would leave the key at frame 30 out: asked, and kept.
    page.fill("#length", "20")
    page.keyboard.press("Tab")
    page.wait_for_selector("#dialog:not(.hidden)")
    assert "frame 30" in page.text_content("#dialog-items")
    page.click("#dialog button[data-choice=keep]")
    assert page.input_value("#length") == "40" and len(keys(page)) == 3
    # 6. The shortcuts are listed in the help overlay.
    page.keyboard.press("?")
    assert page.is_visible("#help") and "Ctrl+Shift+Z" in page.text_content("#help-table")
    screenshot(page, "help")
    page.keyboard.press("Escape")
    assert not page.is_visible("#help")
    # 7. Generate: the take plays with its figures; Space pauses it.
    page.click("#generate")
    page.wait_for_function("document.querySelector('#status').textContent.includes('done')")
    keep_going_past_misses(page)
    assert page.locator("#status.error").count() == 0
    page.wait_for_selector(".sample canvas >> nth=1")
    first = timeline(page)
    page.wait_for_function(f"Number(document.querySelector('#timeline').value) !== {first}")
    report = page.text_content("#report")
    assert "keyframe error max" in report and "in the BVH" in report and "facing error max" in report, report
    assert page.evaluate("studio.state.result.samples[0].motion.contacts.length") == 40 * 4
    page.keyboard.press(" ")
    assert page.evaluate("studio.state.playing") is False
    assert "peak joint speed: max" in page.text_content("#graph-label")
    page.select_option("#measure", "error")
    assert "distance from your keys: max" in page.text_content("#graph-label")
    screenshot(page, "generate")
    page.check("#volume")
    assert page.evaluate("studio.main.volume") is True
    screenshot(page, "volume")
    # 8. Download the take's BVH and the keys as JSON.
    with page.expect_download() as download:
        page.click("#dl-bvh")
    download.value.save_as(tmp_path / "sample.bvh")
    assert load_bvh(tmp_path / "sample.bvh", preset="keytween", retarget=False).num_frames == 40
    assert page.text_content("#status").startswith("downloading sample 0's BVH")
    screenshot(page, "download")
    with page.expect_download() as download:
        page.click("#save-keyframes")
    download.value.save_as(tmp_path / "saved.json")
    saved = json.loads((tmp_path / "saved.json").read_text())
    assert saved["length"] == 40 and [k["frame"] for k in saved["keyframes"]] == [0, 15, 30]
    assert saved["keyframes"][2]["facing_deg"] == 90 and saved["keyframes"][1]["joints"]["right_wrist"][1] == 1.6


def turn_degrees(a, b):
    """The turn (degrees, 0..180) between headings a and b (degrees)."""
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


def test_drag_root_and_edit(page, server, corpus_built):
    corpus_built.set()
    page.goto(server + "/")
    page.wait_for_function("document.querySelectorAll('#library option').length === 3")
    generate_take(page, 40, samples=2)
    page.click("#play")
    # Drag the root on the ground at frame 30: a root keyframe appears there; undo takes it away.
    go_to(page, 30)
    page.check("#drag-root")
    box = page.locator("#viewport").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.75)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.8, steps=4)
    page.mouse.up()
    assert "frame 30" in page.text_content("#keyframe-list")
    page.click("#undo")
    assert keys(page) == []
    page.click("#redo")
    assert [k["frame"] for k in keys(page)] == [30]
    # The X arrow of a selected joint: dragged along it, the right wrist at frame 20 moves in x only.
    page.uncheck("#drag-root")
    go_to(page, 20)
    wrist = page.evaluate("studio.main.screenPosition('right_wrist')")
    page.mouse.click(box["x"] + wrist["x"], box["y"] + wrist["y"])
    assert page.evaluate("studio.state.joint") == "right_wrist"
    before = page.evaluate("studio.main.pose()[studio.state.skeleton.names.indexOf('right_wrist')]")
    arrow = page.evaluate("studio.main.handlePosition('x')")
    run = [arrow["x"] - arrow["fromX"], arrow["y"] - arrow["fromY"]]
    run = [25 * v / (run[0] ** 2 + run[1] ** 2) ** 0.5 for v in run]
    page.mouse.move(box["x"] + arrow["x"] - run[0] * 0.3, box["y"] + arrow["y"] - run[1] * 0.3)
    page.mouse.down()
    page.mouse.move(box["x"] + arrow["x"] + run[0], box["y"] + arrow["y"] + run[1], steps=5)
    page.mouse.up()
    page.wait_for_function("document.querySelector('#status').textContent.startsWith('placed right_wrist')")
    slid = keys(page)[0]["joints"]["right_wrist"]
    assert keys(page)[0]["frame"] == 20 and slid[0] > before[0] + 0.05, (before, slid)
    assert slid[1:] == pytest.approx(before[1:], abs=2e-3), (before, slid)
    screenshot(page, "axis-drag")
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [30]
    # With Ctrl the same drag moves the wrist a tenth of the pointer's way; the status says the scale.
    page.mouse.move(box["x"] + arrow["x"] - run[0] * 0.3, box["y"] + arrow["y"] - run[1] * 0.3)
    page.keyboard.down("Control")
    page.mouse.down()
    page.mouse.move(box["x"] + arrow["x"] + run[0], box["y"] + arrow["y"] + run[1], steps=5)
    assert "cm a pixel here (Ctrl: a tenth" in page.text_content("#status")
    page.mouse.up()
    page.keyboard.up("Control")
    page.wait_for_function("document.querySelector('#status').textContent.startsWith('placed right_wrist')")
    fine = next(k for k in keys(page) if k["frame"] == 20)["joints"]["right_wrist"]
    assert 0.0 < fine[0] - before[0] < 0.25 * (slid[0] - before[0]), (before, fine, slid)
    assert fine[1:] == pytest.approx(before[1:], abs=2e-3), (before, fine)
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [30]
    # The root's facing knob: dragged round on the ground, the key at frame 20 faces where it points.
    root = page.evaluate("studio.main.screenPosition('pelvis')")
    page.mouse.click(box["x"] + root["x"], box["y"] + root["y"])
    knob = page.evaluate("studio.main.facingHandlePosition()")
    assert page.evaluate("studio.state.joint") == "pelvis" and knob is not None
    # Its heading is the take's own, computed by keytween.geometry's rule on the server and sent with the take;
    # the viewer's rule for poses the browser holds (the weights /api/info sends) agrees on every frame.
    served = np.array(page.evaluate("Array.from(studio.main.motion.headings)"))
    joints = np.array(page.evaluate("Array.from(studio.main.motion.data)"), np.float64).reshape(-1, 22, 3)
    assert len(served) == 40 and turn_degrees(knob["degrees"], served[20]) < 1e-4
    assert turn_degrees(served, np.degrees(body_headings(joints))).max() < 1e-3
    in_browser = page.evaluate(
        "import('/static/viewer.js').then(({ headingOf, jointAt }) => { const m = studio.main.motion; "
        "return Array.from({ length: m.frames }, (_, f) => headingOf(Array.from({ length: 22 }, (_, j) => "
        "jointAt(m, f, j)), studio.state.skeleton.headingWeights)); })"
    )
    assert turn_degrees(np.array(in_browser), served).max() < 1e-3
    # A key pinning the hips and shoulders (a pose the browser holds): the rule on that pose, here turned 90°.
    face = [JOINT_NAMES.index(name) for name in ("right_hip", "left_hip", "right_shoulder", "left_shoulder")]
    turned_pose = joints[20].copy()
    turned_pose[face] = rotate_y(turned_pose[face] - turned_pose[0], np.pi / 2) + turned_pose[0]
    key_heading = page.evaluate(
        "(points) => { const v = studio.main, ghosts = v.ghosts, names = studio.state.skeleton.names; "
        "v.ghosts = [{ frame: v.frame, joints: Object.fromEntries(points.map(([j, p]) => [names[j], p])) }]; "
        "const heading = v.poseHeading(); v.ghosts = ghosts; return heading; }",
        [[j, turned_pose[j].tolist()] for j in face],
    )
    assert turn_degrees(key_heading, np.degrees(body_headings(turned_pose))) < 1e-3
    assert turn_degrees(key_heading, served[20] + 90) < 1e-3
    turned = (knob["fromX"] - (knob["y"] - knob["fromY"]), knob["fromY"] + (knob["x"] - knob["fromX"]))  # 90° on screen
    page.mouse.move(box["x"] + knob["x"], box["y"] + knob["y"])
    page.mouse.down()
    page.mouse.move(box["x"] + turned[0], box["y"] + turned[1], steps=4)
    page.mouse.up()
    aim = page.evaluate(
        "([x, y]) => { const c = studio.main.canvas, r = studio.main.pose()[0]; "
        "const g = studio.main.unprojectGround(x, y, c.clientWidth, c.clientHeight); "
        "return Math.round(Math.atan2(g[0] - r[0], g[2] - r[2]) * 180 / Math.PI); }",
        list(turned),
    )
    assert keys(page)[0] == {"frame": 20, "joints": {}, "facing_deg": aim} and abs(aim - knob["degrees"]) > 30
    assert page.text_content("#status") == f"facing {aim}° at frame 20" and page.input_value("#facing") == str(aim)
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [30]
    # A key inside the locked range cannot apply to the edit: asked about, and kept in the keys.
    go_to(page, 5)
    page.keyboard.press("k")
    page.fill("#lock-from", "0")
    page.fill("#lock-to", "10")
    page.keyboard.press("Tab")
    assert page.evaluate("studio.state.doc.lock") == [0, 10]
    assert "covers the key(s) at 5" in page.text_content("#status")
    first_take = page.evaluate("studio.state.result.id")
    first_motion = page.evaluate("Array.from(studio.state.result.samples[0].motion.data)")
    page.fill("#edit-window", "0.5")  # the changed key at 30 reaches 0.5 s (10 frames) either side
    page.click("#edit")
    page.wait_for_selector("#dialog:not(.hidden)")
    assert "frame 5 (inside the lock 0–9)" in page.text_content("#dialog-items")
    page.click("#dialog button[data-choice=without]")
    page.wait_for_function("document.querySelector('#report').textContent.startsWith('edit')")
    keep_going_past_misses(page)
    assert page.locator("#status.error").count() == 0, page.text_content("#status")
    screenshot(page, "edit")
    assert [k["frame"] for k in keys(page)] == [5, 30]  # nothing vanished
    # The edit's lock stays (the fields too), the frames it changed are banded on the timeline, and the
    # status says which of the take's keys it kept.
    assert page.evaluate("studio.state.doc.lock") == [0, 10] and page.is_visible("#lock-band")
    assert page.input_value("#lock-from") == "0" and page.input_value("#lock-to") == "10"
    windows = page.evaluate("studio.state.result.edit.windows")
    assert windows == [[20, 40]] and page.evaluate("studio.state.result.edit.window_s") == 0.5
    assert page.locator("#edit-bands .edit-band").count() == len(windows)
    assert "kept" in page.text_content("#status")
    # The edit is a second take; the first is still there, can be shown, overlaid, and survives a reload.
    assert page.locator("#take-list button").count() == 2
    assert "edit of take 1 (sample 0), lock 0–9" in page.text_content("#take-title")
    edited = page.evaluate("studio.state.result.id")
    edited_start = page.evaluate("Array.from(studio.state.result.samples[0].motion.data.slice(0, 66))")
    page.click("#take-list button[data-take] >> nth=0")
    assert page.evaluate("studio.state.result.kind") == "generate"
    # The edit started from take 1 and left it as it was, in the page and on the server.
    assert page.evaluate("Array.from(studio.state.result.samples[0].motion.data)") == first_motion
    served = page.evaluate(f"fetch('/api/results/{first_take}').then((r) => r.json())")
    assert served["kind"] == "generate" and served["keyframes"]["keyframes"] == []  # made before any key
    joints = np.frombuffer(base64.b64decode(served["samples"][0]["joints"]["data"]), "<f4")
    assert joints.tolist() == pytest.approx(first_motion, abs=0)
    # Compare: the edit overlaid on take 1 as a second body at the same frame...
    page.select_option("#compare", edited)
    page.wait_for_function("studio.main.overlay !== null")
    assert page.evaluate("Array.from(studio.main.overlay.data.slice(0, 66))") == edited_start
    assert "take 2" in page.text_content("#compare-label") and not page.is_visible("#viewport-b")
    # The two read frame by frame: the same wherever the edit kept the frame (the lock 0-9, frames
    # before the window), apart inside the window, as the graph's "vs take compared" shows.
    shown = np.array(first_motion).reshape(40, 22, 3)
    other = np.array(page.evaluate("Array.from(studio.main.overlay.data)")).reshape(40, 22, 3)
    apart = 100 * np.linalg.norm(shown - other, axis=-1).max(-1)
    page.evaluate("document.activeElement.blur()")  # the arrows go to the timeline, not the select
    go_to(page, 3)
    assert page.evaluate("studio.main.frame") == 3
    label = page.text_content("#compare-label")
    assert f"{apart[3]:.1f} cm apart here" in label and apart[:10].max() < 0.01
    assert f"the same (< 0.01 cm) in {int((apart < 0.01).sum())} of 40 frames" in label, label
    assert f"at most {apart.max():.1f} cm (frame {int(apart.argmax())})" in label, label
    page.select_option("#measure", "difference")
    assert f"distance from the take compared: max {apart.max():.1f} cm" in page.text_content("#graph-label")
    page.select_option("#measure", "speed")
    # ... or side by side: a second view of the edit that follows the first's frame and camera.
    page.check("#side-by-side")
    page.wait_for_function("studio.main.linked !== null")
    assert page.is_visible("#viewport-b") and page.evaluate("studio.main.overlay") is None
    assert page.evaluate("Array.from(studio.compareView.motion.data.slice(0, 66))") == edited_start
    page.keyboard.press("End")
    page.keyboard.press("ArrowLeft")
    assert page.evaluate("[studio.main.frame, studio.compareView.frame]") == [38, 38]
    box = page.locator("#viewport").bounding_box()
    page.mouse.move(box["x"] + 20, box["y"] + box["height"] - 20)
    page.mouse.down()
    page.mouse.move(box["x"] + 80, box["y"] + box["height"] - 30, steps=3)
    page.mouse.up()
    assert page.evaluate("studio.compareView.yaw === studio.main.yaw && studio.main.yaw !== 0.7")
    screenshot(page, "compare")
    page.uncheck("#side-by-side")
    page.wait_for_function("studio.main.linked === null && studio.main.overlay !== null")
    assert not page.is_visible("#viewport-b")
    page.click("#take-keys")
    assert keys(page) == []  # take 1 was made without keys
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [5, 30]
    # The edit shown, take 1 compared: its second sample chosen beside it.
    page.click("#take-list button[data-take] >> nth=1")
    page.select_option("#compare", first_take)
    page.wait_for_function("studio.main.overlay !== null")
    page.select_option("#compare-sample", "1")
    page.wait_for_function("studio.state.compare.sample === 1")
    second = page.evaluate("Array.from(studio.main.overlay.data.slice(0, 66))")
    assert second == page.evaluate(
        f"fetch('/api/results/{first_take}').then((r) => r.json()).then((r) => "
        "Array.from(new Float32Array(Uint8Array.from(atob(r.samples[1].joints.data), "
        "(c) => c.charCodeAt(0)).buffer).slice(0, 66)))"
    )
    assert "take 1 (sample 1)" in page.text_content("#compare-label")
    page.reload()
    page.wait_for_function("document.querySelectorAll('#take-list button').length === 2")


def test_api_docs_render_offline(page, server):
    """/docs renders with every request to another host refused."""
    outside: list[str] = []

    def only_the_studio(route) -> None:
        if route.request.url.startswith(server):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    page.route("**/*", only_the_studio)
    page.goto(server + "/docs")
    page.wait_for_selector(".swagger-ui .info .title")
    assert "keytween studio" in page.text_content(".swagger-ui .info .title")
    page.wait_for_selector(".opblock-summary-path[data-path='/api/keyframes/check']")
    page.click(".opblock-summary-path[data-path='/api/keyframes/check']")
    page.wait_for_selector("text=Read a keyframe file the way generate and edit will")
    assert outside == []


def test_keys_survive_a_reload_with_aliases_defaults_and_warnings(page, server, corpus_built):
    """A keyframe file naming joints by aliases loads; its implausible key is listed under the keys; a
    press on the empty view says what a drag needs; the steps are the CLI's; a reload finds the keys,
    the length and the prompt as they were."""
    from keytween.defaults import DEFAULT_STEPS

    corpus_built.set()
    page.goto(server + "/")
    page.wait_for_function("document.querySelector('#status').textContent.startsWith('ready')")
    assert page.input_value("#steps") == str(DEFAULT_STEPS)
    box = page.locator("#viewport").bounding_box()
    page.mouse.click(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    assert "nothing to drag yet" in page.text_content("#status")
    data = {"format": "keytween-keyframes/1", "fps": 20, "length": 50, "units": "m", "keyframes": [
        {"frame": 10, "joints": {"hips": [0.0, 0.9, 0.0]}},
        {"frame": 11, "joints": {"Hips": [0.0, 0.9, 5.0]}},
        {"frame": 30, "joints": {"right_hand": [0.3, 1.2, 0.1], "pelvis": [0.0, 0.9, 0.2]}},
    ]}  # fmt: skip
    page.set_input_files(
        "#load-keyframes",
        files=[{"name": "k.json", "mimeType": "application/json", "buffer": json.dumps(data).encode()}],
    )
    page.wait_for_selector("#dialog:not(.hidden)")
    assert "frames 10 and 11" in page.text_content("#dialog-items")
    page.click("#dialog button[data-choice=load]")
    page.wait_for_function("studio.state.doc.keyframes.length === 3")
    loaded = keys(page)
    assert [sorted(k["joints"]) for k in loaded] == [["pelvis"], ["pelvis"], ["pelvis", "right_wrist"]]
    # The pelvis 5 m away one frame later: too fast, and (with the key after) too sudden a turn.
    page.wait_for_function("document.querySelectorAll('#key-warnings li').length === 2")
    assert [w["kind"] for w in page.evaluate("studio.state.keyWarnings")] == ["speed", "acceleration"]
    assert "frames 10 and 11: pelvis" in page.text_content("#key-warnings")
    page.fill("#prompt", "a person runs and waves")
    page.reload()
    page.wait_for_function("document.querySelector('#status').textContent.includes('3 key(s) of the last session')")
    assert keys(page) == loaded and page.evaluate("studio.state.doc.length") == 50
    assert page.input_value("#prompt") == "a person runs and waves" and page.input_value("#length") == "50"
    assert len(page.locator(".kf-marker").all()) == 3
    page.wait_for_function("document.querySelectorAll('#key-warnings li').length === 2")
    # A click on the warning goes to its frame.
    page.click("#key-warnings li >> nth=0")
    assert timeline(page) == 11


def test_a_new_prompt_over_the_frames_given(page, server, corpus_built):
    """An edit with a new prompt and the frames it applies over: frames before the range are the take's
    exactly, the take's title says where the prompt applied; a range outside the take is refused in words."""
    corpus_built.set()
    page.goto(server + "/")
    page.wait_for_function("document.querySelector('#status').textContent.startsWith('ready')")
    page.fill("#prompt", "a person walks")
    generate_take(page, 40, samples=1)
    source = np.array(page.evaluate("Array.from(studio.state.result.samples[0].motion.data)")).reshape(40, 22, 3)
    page.fill("#prompt", "a person jumps")
    page.fill("#text-from", "30")
    page.fill("#text-to", "10")
    page.click("#edit")
    assert "are not a range of the take's 40 frames" in page.text_content("#status.error")
    assert page.locator("#take-list button").count() == 1  # nothing was sent
    page.fill("#text-from", "20")
    page.fill("#text-to", "")  # to the end
    page.click("#edit")
    page.wait_for_function("document.querySelector('#report').textContent.startsWith('edit')")
    keep_going_past_misses(page)
    assert page.locator("#status.error").count() == 0, page.text_content("#status")
    plan = page.evaluate("studio.state.result.edit")
    assert plan["text_range"] == [20, 40] and plan["windows"] == [[20, 40]]
    assert "the new prompt over frames 20–39" in page.text_content("#status")
    assert "the new prompt over frames 20–39" in page.text_content("#take-title")
    edited = np.array(page.evaluate("Array.from(studio.state.result.samples[0].motion.data)")).reshape(40, 22, 3)
    apart = np.linalg.norm(edited - source, axis=-1).max(-1)
    assert apart[:20].max() == 0.0 and apart[20:].max() > 1e-3
    assert page.locator("#edit-bands .edit-band").count() == 1
