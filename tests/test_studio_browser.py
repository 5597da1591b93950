"""keytween studio in a real browser: the server on a free localhost port, the page in headless Chromium.

Set KEYTWEEN_STUDIO_SCREENSHOTS=DIR to keep the page's screenshots (idle and with a result) there.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
uvicorn = pytest.importorskip("uvicorn")
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")

from conftest import walking_clip  # noqa: E402
from keytween.bvh import load_bvh  # noqa: E402
from keytween.pipeline import Generator  # noqa: E402
from keytween.studio.app import LibraryClip, create_app  # noqa: E402
from studio_server import serving  # noqa: E402

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync"]  # fmt: skip


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return None


@pytest.fixture(scope="module")
def server(tiny_model, tmp_path_factory):
    generator = Generator(tiny_model)
    library = [
        LibraryClip("c0", "a person walks in a curve", walking_clip(frames=60, seed=0), 20.0),
        LibraryClip("c1", "a person walks straight", walking_clip(frames=60, seed=1, turn=0.0), 20.0),
    ]
    app = create_app(lambda: generator, tmp_path_factory.mktemp("studio"), library=lambda: library)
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


def screenshot(page, name: str, tmp_path: Path) -> None:
    folder = Path(os.environ.get("KEYTWEEN_STUDIO_SCREENSHOTS", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(folder / f"studio-{name}.png"))


def timeline(page) -> int:
    return int(page.input_value("#timeline"))


def keys(page) -> list[dict]:
    return page.evaluate("studio.state.doc.keyframes")


def keep_going_past_misses(page) -> None:
    """Close the dialog that lists keys the take cannot meet, if the generation raised one."""
    if page.locator("#dialog:not(.hidden)").count():
        page.click("#dialog button[data-choice=keep]")


def drag_key(page, frame: int, to: int, frames: int) -> None:
    """Drag the diamond of the key at `frame` on the dope sheet to frame `to` of a `frames`-frame timeline."""
    track = page.locator("#keys-track").bounding_box()
    diamond = page.locator(f".kf-marker[data-frame='{frame}']").bounding_box()
    x = track["x"] + 8 + (track["width"] - 16) * to / (frames - 1)
    page.mouse.move(diamond["x"] + diamond["width"] / 2, diamond["y"] + diamond["height"] / 2)
    page.mouse.down()
    page.mouse.move(x, diamond["y"] + diamond["height"] / 2, steps=5)
    page.mouse.up()


def test_animator_task_by_mouse_and_keyboard(page, server, tmp_path):
    """Load keys, key a library pose at another frame, retime it, undo, pose a joint, generate, download."""
    page.goto(server + "/")
    page.wait_for_function("document.querySelectorAll('#library option').length === 3")
    page.fill("#prompt", "a person walks in a curve")
    page.fill("#samples", "2")
    page.fill("#steps", "3")
    # 1. Load a keyframe file (centimetres, a facing key): the length and the keys come from it.
    path = tmp_path / "keys.json"
    path.write_text(json.dumps({"format": "keytween-keyframes/1", "units": "cm", "length": 40, "keyframes": [
        {"frame": 0, "joints": {"pelvis": [0, 93, 0]}}, {"frame": 30, "joints": {"pelvis": [40, 92, 120]},
                                                         "facing_deg": 90}]}))  # fmt: skip
    page.set_input_files("#load-keyframes", str(path))
    page.wait_for_function("studio.state.doc.keyframes.length === 2")
    assert page.input_value("#length") == "40" and page.locator(".kf-marker").count() == 2
    assert keys(page)[1] == {"frame": 30, "joints": {"pelvis": [0.4, 0.92, 1.2]}, "facing_deg": 90}
    # 2. A library pose (clip frame 20) keyed at timeline frame 15 with the keyboard.
    page.fill("#library-filter", "CURVE walks")
    assert page.locator("#library option").count() == 2 and "1 of 2 clips" in page.text_content("#library-count")
    page.select_option("#library", "c0")
    page.wait_for_function("!document.querySelector('#library-preview').classList.contains('hidden')")
    page.fill("#source-frame", "20")
    page.click("#pin-full")
    page.keyboard.press("Home")
    page.keyboard.press("Shift+ArrowRight")
    for _ in range(5):
        page.keyboard.press("ArrowRight")
    assert timeline(page) == 15
    page.keyboard.press("k")
    assert [k["frame"] for k in keys(page)] == [0, 15, 30] and len(keys(page)[1]["joints"]) == 22
    pose_at_20 = page.evaluate("studio.state.clip.motion.data.slice(20 * 66, 20 * 66 + 3)")
    assert keys(page)[1]["joints"]["pelvis"] == pytest.approx(pose_at_20, abs=1e-4)
    # ... and the same pose dropped on the dope sheet at frame 35, then undone.
    track = page.locator("#keys-track").bounding_box()
    at_35 = {"x": 8 + (track["width"] - 16) * 35 / 39, "y": 10}
    page.drag_and_drop("#library-canvas", "#keys-track", target_position=at_35)
    assert [k["frame"] for k in keys(page)] == [0, 15, 30, 35] and timeline(page) == 35
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [0, 15, 30]
    screenshot(page, "keyed", tmp_path)
    # 3. Retime it by dragging its diamond, undo and redo with the keyboard.
    drag_key(page, 15, 22, 40)
    assert [k["frame"] for k in keys(page)] == [0, 22, 30]
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [0, 15, 30]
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
    screenshot(page, "result", tmp_path)
    page.check("#volume")
    assert page.evaluate("studio.main.volume") is True
    screenshot(page, "volume", tmp_path)
    # 8. Download the take's BVH and the keys as JSON.
    with page.expect_download() as download:
        page.click("#dl-bvh")
    download.value.save_as(tmp_path / "sample.bvh")
    assert load_bvh(tmp_path / "sample.bvh", preset="keytween", retarget=False).num_frames == 40
    with page.expect_download() as download:
        page.click("#save-keyframes")
    download.value.save_as(tmp_path / "saved.json")
    saved = json.loads((tmp_path / "saved.json").read_text())
    assert saved["length"] == 40 and [k["frame"] for k in saved["keyframes"]] == [0, 15, 30]
    assert saved["keyframes"][2]["facing_deg"] == 90 and saved["keyframes"][1]["joints"]["right_wrist"][1] == 1.6


def test_drag_root_and_edit(page, server, tmp_path):
    page.goto(server + "/")
    page.wait_for_function("document.querySelectorAll('#library option').length === 3")
    page.fill("#length", "40")
    page.keyboard.press("Tab")
    page.fill("#samples", "1")
    page.fill("#steps", "3")
    page.click("#generate")
    page.wait_for_function("document.querySelector('#status').textContent.includes('done')")
    keep_going_past_misses(page)
    page.click("#play")
    # Drag the root on the ground at frame 30: a root keyframe appears there; undo takes it away.
    page.fill("#timeline", "30")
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
    # A key inside the locked range cannot apply to the edit: asked about, and kept in the keys.
    page.fill("#timeline", "5")
    page.uncheck("#drag-root")
    page.keyboard.press("k")
    page.fill("#lock-from", "0")
    page.fill("#lock-to", "10")
    page.keyboard.press("Tab")
    assert page.evaluate("studio.state.doc.lock") == [0, 10]
    assert "covers the key(s) at 5" in page.text_content("#status")
    page.click("#edit")
    page.wait_for_selector("#dialog:not(.hidden)")
    assert "frame 5 (inside the lock 0–9)" in page.text_content("#dialog-items")
    page.click("#dialog button[data-choice=without]")
    page.wait_for_function("document.querySelector('#report').textContent.startsWith('edit')")
    keep_going_past_misses(page)
    assert page.locator("#status.error").count() == 0, page.text_content("#status")
    assert [k["frame"] for k in keys(page)] == [5, 30]  # nothing vanished
    assert page.evaluate("studio.state.doc.lock") is None and not page.is_visible("#lock-band")
    # The edit is a second take; the first is still there, can be shown, overlaid, and survives a reload.
    assert page.locator("#take-list button").count() == 2
    assert "edit of take 1 (sample 0), lock 0–9" in page.text_content("#take-title")
    edited = page.evaluate("studio.state.result.id")
    page.click("#take-list button[data-take] >> nth=0")
    assert page.evaluate("studio.state.result.kind") == "generate"
    page.select_option("#compare", edited)
    page.wait_for_function("studio.main.overlay !== null")
    page.click("#take-keys")
    assert keys(page) == []  # take 1 was made without keys
    page.keyboard.press("Control+z")
    assert [k["frame"] for k in keys(page)] == [5, 30]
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
