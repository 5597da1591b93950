"""The studio in Chromium (issue #17): Generate → first playback, and IK updates a second while a joint is dragged.

    .venv/bin/python benchmarks/studio.py [--model default] [--frames 120] [--runs 3] [--drag-seconds 3]
        [--out docs/assets/benchmark-studio.json]

Serves the studio in this process (uvicorn on a free localhost port, the model loaded before the first
measure: a warm server), opens the page in headless Chromium (Playwright, /usr/bin/chromium or PATH's),
then for each run: clicks Generate (1 sample, the page's default steps) and times, in the page, the
click to the first animation frame drawn of the new take, beside the server's generation time
(settings.seconds_taken: the model and the solve alone); then drags the right wrist of the take at its
middle frame with the mouse moving at 60 Hz for --drag-seconds and counts the IK'd poses drawn
(studio.lastReach.updates over the drag's duration), with the server's time per /api/pose/reach.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync"]  # fmt: skip

PROMPT = "a person walks forward and waves with the right hand"


def task(frames: int) -> dict:
    """The issue's task, shortened, as a keyframe file: a root target at both ends, the right hand up midway."""
    return {
        "format": "keytween-keyframes/1",
        "units": "m",
        "length": frames,
        "text": PROMPT,
        "keyframes": [
            {"frame": 0, "joints": {"pelvis": [0.0, 0.93, 0.0]}, "facing_deg": 0},
            {"frame": frames // 2, "joints": {"right_wrist": [-0.3, 1.7, 1.0]}},
            {"frame": frames - 1, "joints": {"pelvis": [0.0, 0.93, 2.0]}},
        ],
    }


def serve(model: str | None, results: Path) -> tuple[str, object]:
    """The studio on a free localhost port (the model loaded now); returns its URL and the server."""
    import uvicorn

    from keytween.pipeline import MotionGenerator
    from keytween.studio.app import create_app

    generator = MotionGenerator(model)
    app = create_app(lambda: generator, results, library=lambda: [])
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    return f"http://127.0.0.1:{port}", server


# The page's requests of one generation, from the click (performance.now() milliseconds): when the job was
# posted, when a poll first saw it done, when the result had come, and the result's size.
GENERATION_REQUESTS = """(start) => {
    const entries = performance.getEntriesByType('resource').filter((e) => e.startTime >= start);
    const last = (part) => entries.filter((e) => e.name.includes(part)).pop();
    const since = (entry) => entry ? (entry.responseEnd - start) / 1000 : null;
    return { posted_s: since(last('/api/generate')), seen_done_s: since(last('/api/jobs/')),
             result_s: since(last('/api/results/')), result_bytes: (last('/api/results/') || {}).encodedBodySize };
}"""


def generate_once(page, frames: int) -> dict:
    """Click Generate; seconds to the first frame drawn of the new take, and where they went."""
    page.fill("#length", str(frames))
    page.keyboard.press("Tab")
    before = json.dumps(page.evaluate("studio.state.result ? studio.state.result.id : null"))
    page.evaluate("""() => { document.querySelector('#generate').addEventListener('click',
        () => { window.benchmarkStart = performance.now(); }, { once: true, capture: true }); }""")
    page.click("#generate")
    page.wait_for_function(f"studio.state.result && studio.state.result.id !== {before} && studio.state.playing")
    seconds = page.evaluate("""() => new Promise((resolve) => requestAnimationFrame(() =>
        resolve((performance.now() - window.benchmarkStart) / 1000)))""")
    if page.locator("#dialog:not(.hidden)").count():
        page.click("#dialog button[data-choice=keep]")
    steps = page.evaluate(GENERATION_REQUESTS, page.evaluate("window.benchmarkStart"))
    settings = page.evaluate("studio.state.result.settings")
    rounded = {key: round(value, 3) if isinstance(value, float) else value for key, value in steps.items()}
    return {"click_to_playback_s": round(seconds, 3), "generation_s": settings["seconds_taken"], **rounded}


# Pointer moves at 60 Hz on the view for `seconds`, a 30 x 40 px loop up from (x, y); resolves to how
# many were sent and where the last one was.
POINTER_LOOP = """([x, y, seconds]) => new Promise((resolve) => {
    const canvas = document.querySelector('#viewport'), start = performance.now();
    let moves = 0, last = [x, y];
    const timer = setInterval(() => {
        const t = (performance.now() - start) / 1000, turn = 2 * Math.PI * t / 1.5;
        if (t > seconds) { clearInterval(timer); resolve([moves, last]); return; }
        last = [x + 6 + 30 * Math.sin(turn), y - 6 - 40 * (1 - Math.cos(turn))];
        canvas.dispatchEvent(new PointerEvent('pointermove', { pointerId: 1, pointerType: 'mouse', bubbles: true,
                                                             clientX: last[0], clientY: last[1], buttons: 1 }));
        moves += 1;
    }, 1000 / 60);
})"""


def median(values: list[float]) -> float | None:
    """The median to 0.1, None for no values."""
    return round(statistics.median(values), 1) if values else None


def drag_once(page, seconds: float) -> dict:
    """Drag the right wrist of the take's middle frame along a loop, the pointer moving at 60 Hz (events
    sent in the page: Playwright's own mouse moves come at ~35 Hz on a busy 2-core machine); IK'd poses a
    second, and the round trip and server time of each /api/pose/reach."""
    if page.evaluate("studio.state.playing"):
        page.keyboard.press(" ")
    page.fill("#timeline", str(page.evaluate("studio.state.doc.length") // 2))
    box = page.locator("#viewport").bounding_box()
    hand = page.evaluate("studio.main.screenPosition('right_wrist')")
    x, y = box["x"] + hand["x"], box["y"] + hand["y"]
    page.evaluate("studio.lastReach = null; performance.clearResourceTimings()")
    page.mouse.move(x, y)
    page.mouse.down()
    moves, last = page.evaluate(POINTER_LOOP, [x, y, seconds])
    page.mouse.move(*last)
    page.mouse.up()
    page.wait_for_function("studio.lastReach !== null", timeout=30_000)
    reach = page.evaluate("studio.lastReach")
    timings = page.evaluate("""performance.getEntriesByType('resource')
        .filter((e) => e.name.endsWith('/api/pose/reach')).map((e) => ({ trip: e.responseEnd - e.startTime,
            server: (e.serverTiming.find((s) => s.name === 'reach') || {}).duration, bytes: e.encodedBodySize }))""")
    page.keyboard.press("Control+z")
    return {
        "pointer_moves_per_s": round(moves / seconds, 1),
        "updates": reach["updates"],
        "updates_per_s": round(reach["updates"] / reach["seconds"], 1),
        "round_trip_ms": median([t["trip"] for t in timings]),
        "server_ms": median([t["server"] for t in timings if t["server"] is not None]),
        "response_bytes": median([t["bytes"] for t in timings]),
    }


def main() -> None:
    """Run the measures and print (or write) them as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="model (default: the shipped one)")
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--drag-seconds", type=float, default=3.0)
    parser.add_argument("--out", type=Path, help="write the figures here as JSON")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    executable = shutil.which("chromium") or shutil.which("chromium-browser")
    with tempfile.TemporaryDirectory() as results:
        url, server = serve(args.model, Path(results))
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url + "/")
            page.wait_for_function("document.querySelector('#status').textContent === 'ready'")
            page.fill("#samples", "1")
            page.fill("#prompt", PROMPT)
            keys = Path(results) / "keys.json"
            keys.write_text(json.dumps(task(args.frames)))
            page.set_input_files("#load-keyframes", str(keys))
            page.wait_for_function("studio.state.doc.keyframes.length === 3")
            generate_once(page, args.frames)  # warm-up: the first generation pays for lazy imports
            runs = [generate_once(page, args.frames) for _ in range(args.runs)]
            drags = [drag_once(page, args.drag_seconds) for _ in range(args.runs)]
            browser.close()
        server.should_exit = True
    figures = {
        "frames": args.frames,
        "samples": 1,
        "steps": 50,
        "cpus": os.cpu_count(),
        "load_average": os.getloadavg(),
        "runs": runs,
        "drags": drags,
        "click_to_playback_median_s": statistics.median(r["click_to_playback_s"] for r in runs),
        "generation_median_s": statistics.median(r["generation_s"] for r in runs),
        "drag_updates_per_s_median": statistics.median(d["updates_per_s"] for d in drags),
    }
    text = json.dumps(figures, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
