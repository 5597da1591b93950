// keytween studio: a per-frame curve under the timeline (joint speed, foot glide, keyframe error, the
// distance from the take compared) of the take shown, so a spike or a sliding foot can be found by frame. The report holds the same measures over
// the whole take, computed by the server (keytween.outputs); these are per frame and for the eye only.
"use strict";

import { jointAt } from "./viewer.js";

const INSET = 8;  // as the timeline's: frame 0 and the last frame sit this far in
// Motion.contacts' columns and the joints they plant: left ankle, left toe, right ankle, right toe.
const CONTACT_JOINTS = ["left_ankle", "left_foot", "right_ankle", "right_foot"];

// floor: the smallest full scale, so that near-zero values draw as near-zero bars.
export const MEASURES = {
  speed: { label: "peak joint speed", unit: "m/s", floor: 1 },
  glide: { label: "planted-foot glide", unit: "cm/s", floor: 5 },
  error: { label: "distance from your keys", unit: "cm", floor: 1 },
  difference: { label: "distance from the take compared", unit: "cm", floor: 1 },
};

// Per frame, the largest distance (cm) of a joint of `motion` from the same joint of `other` at the same
// frame (an edit against the take it started from: 0 wherever the edit kept the frame); NaN past either's end.
export function difference(motion, other, names) {
  const values = new Float64Array(motion.frames).fill(NaN);
  for (let f = 0; f < Math.min(motion.frames, other.frames); f++) {
    let worst = 0;
    for (let j = 0; j < names.length; j++) {
      const a = jointAt(motion, f, j), b = jointAt(other, f, j);
      worst = Math.max(worst, 100 * Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]));
    }
    values[f] = worst;
  }
  return values;
}

// One value a frame: (motion, fps, keys, names, the take compared or null) → Float64Array(frames), NaN
// where there is none.
export function perFrame(kind, motion, fps, keys, names, other = null) {
  const frames = motion.frames, values = new Float64Array(frames).fill(NaN);
  const distance = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
  if (kind === "speed") {
    for (let f = 1; f < frames; f++) {
      let peak = 0;
      for (let j = 0; j < names.length; j++) peak = Math.max(peak, distance(jointAt(motion, f, j), jointAt(motion, f - 1, j)) * fps);
      values[f] = peak;
    }
  } else if (kind === "glide" && motion.contacts) {
    CONTACT_JOINTS.forEach((name, c) => {
      const j = names.indexOf(name);
      for (let f = 1; f < frames; f++) {
        if (!motion.contacts[f * 4 + c] || !motion.contacts[(f - 1) * 4 + c]) continue;
        const a = jointAt(motion, f, j), b = jointAt(motion, f - 1, j);
        const glide = 100 * Math.hypot(a[0] - b[0], a[2] - b[2]) * fps;
        values[f] = Number.isNaN(values[f]) ? glide : Math.max(values[f], glide);
      }
    });
  } else if (kind === "difference") {
    return other ? difference(motion, other, names) : values;
  } else if (kind === "error") {
    for (const key of keys) {
      if (key.frame >= frames) continue;
      let worst = 0;
      for (const [name, target] of Object.entries(key.joints)) worst = Math.max(worst, 100 * distance(jointAt(motion, key.frame, names.indexOf(name)), target));
      values[key.frame] = worst;
    }
  }
  return values;
}

// Draw values (one a frame) as bars on the canvas scaled to at least `floor`, the current frame marked;
// returns the largest value (null when there is none).
export function drawCurve(canvas, values, current, color, floor) {
  const ratio = window.devicePixelRatio || 1, width = canvas.clientWidth, height = canvas.clientHeight;
  const w = Math.max(1, Math.round(width * ratio)), h = Math.max(1, Math.round(height * ratio));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }  // a resize reallocates
  const ctx = canvas.getContext("2d");
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, width, height);
  const finite = [...values].filter((v) => !Number.isNaN(v)), top = Math.max(floor, ...finite);
  const x = (f) => INSET + ((width - 2 * INSET) * f) / Math.max(1, values.length - 1);
  const bar = Math.max(1, (width - 2 * INSET) / Math.max(1, values.length) - 0.5);
  ctx.fillStyle = color;
  values.forEach((v, f) => {
    if (Number.isNaN(v)) return;
    const h = Math.max(1, ((height - 4) * v) / top);
    ctx.fillRect(x(f) - bar / 2, height - h, bar, h);
  });
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(x(current) - 0.75, 0, 1.5, height);
  return finite.length ? Math.max(...finite) : null;
}
