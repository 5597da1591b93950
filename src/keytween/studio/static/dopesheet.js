// keytween studio: the dope sheet's key track, keys as diamonds over the timeline that go to their
// frame when clicked and retime when dragged.
"use strict";

const INSET = 8;  // the range input's thumb half-width: frame 0 and the last frame sit this far in

export class KeysTrack {
  // onGo(frame): a diamond was clicked; onRetime(from, to): one was dragged to another frame.
  constructor(element, { onGo, onRetime }) {
    this.element = element;
    this.onGo = onGo;
    this.onRetime = onRetime;
    this.frames = 2;
  }

  frameAt(clientX) {
    const rect = this.element.getBoundingClientRect();
    const fraction = (clientX - rect.left - INSET) / Math.max(1, rect.width - 2 * INSET);
    return Math.max(0, Math.min(this.frames - 1, Math.round(fraction * (this.frames - 1))));
  }

  place(diamond, frame) {
    diamond.style.left = `calc(${INSET}px + (100% - ${2 * INSET}px) * ${frame / Math.max(1, this.frames - 1)})`;
  }

  // keys: [{frame, joints, facing_deg?}]; missed: frames with a key joint the take cannot meet.
  render(keys, frames, current, missed = new Set()) {
    this.frames = frames;
    this.element.replaceChildren();
    for (const key of keys) {
      const diamond = document.createElement("div");
      diamond.className = "kf-marker" + (key.frame === current ? " current" : "") + (missed.has(key.frame) ? " missed" : "");
      diamond.dataset.frame = String(key.frame);
      diamond.title = `key at frame ${key.frame}` + (missed.has(key.frame) ? " (not met: see the report)" : "");
      this.place(diamond, Math.min(key.frame, frames - 1));
      if (key.frame >= frames) diamond.classList.add("outside");
      this.listen(diamond, key.frame);
      this.element.appendChild(diamond);
    }
  }

  // Mark the diamond of the current frame (the others as not current), the diamonds as they are.
  mark(current) {
    for (const diamond of this.element.children) diamond.classList.toggle("current", Number(diamond.dataset.frame) === current);
  }

  listen(diamond, frame) {
    let target = null;
    diamond.addEventListener("pointerdown", (event) => {
      event.preventDefault();
      diamond.setPointerCapture(event.pointerId);
      target = frame;
      diamond.classList.add("dragging");
    });
    diamond.addEventListener("pointermove", (event) => {
      if (target === null) return;
      target = this.frameAt(event.clientX);
      this.place(diamond, target);
      diamond.dataset.to = String(target);
    });
    const end = (event, cancelled) => {
      if (target === null) return;
      const to = target;
      target = null;
      diamond.classList.remove("dragging");
      if (cancelled || to === frame) { this.place(diamond, frame); if (!cancelled) this.onGo(frame); return; }
      event.preventDefault();
      this.onRetime(frame, to);
    };
    diamond.addEventListener("pointerup", (event) => end(event, false));
    diamond.addEventListener("pointercancel", (event) => end(event, true));
  }
}
