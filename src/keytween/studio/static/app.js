// keytween studio: the page. A small Canvas-2D 3D viewer, keyframe authoring, jobs, results, edits.
"use strict";

const $ = (id) => document.getElementById(id);
const ROOT_AND_ENDS = ["pelvis", "left_wrist", "right_wrist", "left_foot", "right_foot"];
const COLORS = ["#4fb3ff", "#7be495", "#ff8fb1", "#c7a6ff", "#ffd36b", "#6be3e3", "#ff9f6b", "#b4c2d6"];

const state = {
  info: null,          // /api/info
  clip: null,          // the library motion picked: {id, caption, fps, frames, joints: Float32Array}
  keyframes: [],       // [{frame, joints: {name: [x, y, z]}}], world metres
  result: null,        // /api/results/{id} with samples[i].data: Float32Array
  selected: 0,
  view: "none",        // "library" | "result" | "none"
  frame: 0,
  playing: false,
  playStart: 0,
  playFrom: 0,
};

// ------------------------------------------------------------------------------------- helpers
async function api(path, options = {}) {
  const response = await fetch(path, options);
  const body = await response.json().catch(() => ({}));
  if (!response.ok) throw new Error(body.detail || `${response.status} ${response.statusText}`);
  return body;
}

function decodeArray(encoded) {
  const bytes = Uint8Array.from(atob(encoded.data), (c) => c.charCodeAt(0));
  return new Float32Array(bytes.buffer);
}

function setStatus(text, error = false) {
  const status = $("status");
  status.textContent = text;
  status.classList.toggle("error", error);
}

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => { const l = Math.hypot(...a) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };

// A motion shown in a viewer: {data: Float32Array (frames*22*3), frames, color}.
function jointAt(motion, frame, joint) {
  const i = (Math.min(frame, motion.frames - 1) * 22 + joint) * 3;
  return [motion.data[i], motion.data[i + 1], motion.data[i + 2]];
}

// ------------------------------------------------------------------------------------- viewer
class Viewer {
  constructor(canvas, interactive) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.yaw = 0.7; this.pitch = 0.38; this.distance = 6; this.target = [0, 0.8, 0];
    this.motion = null; this.ghosts = []; this.frame = 0; this.lock = null;
    this.onGround = null;  // (point, phase) while dragging the root
    if (interactive) this.listen();
  }

  listen() {
    let last = null, groundDrag = false;
    this.canvas.addEventListener("pointerdown", (event) => {
      this.canvas.setPointerCapture(event.pointerId);
      last = [event.clientX, event.clientY];
      groundDrag = $("drag-root").checked && this.onGround !== null;
      if (groundDrag) this.groundEvent(event, "start");
    });
    this.canvas.addEventListener("pointermove", (event) => {
      if (last === null) return;
      if (groundDrag) { this.groundEvent(event, "move"); return; }
      this.yaw -= (event.clientX - last[0]) * 0.008;
      this.pitch = Math.min(1.45, Math.max(0.03, this.pitch + (event.clientY - last[1]) * 0.006));
      last = [event.clientX, event.clientY];
      this.draw();
    });
    const end = (event) => {
      if (groundDrag && last !== null) this.groundEvent(event, "end");
      last = null; groundDrag = false;
    };
    this.canvas.addEventListener("pointerup", end);
    this.canvas.addEventListener("pointercancel", end);
    this.canvas.addEventListener("wheel", (event) => {
      event.preventDefault();
      this.distance = Math.min(40, Math.max(1.2, this.distance * Math.exp(event.deltaY * 0.0012)));
      this.draw();
    }, { passive: false });
  }

  groundEvent(event, phase) {
    const rect = this.canvas.getBoundingClientRect();
    const point = this.unprojectGround(event.clientX - rect.left, event.clientY - rect.top, rect.width, rect.height);
    if (point) this.onGround(point, phase);
  }

  basis() {
    const c = Math.cos(this.pitch);
    const eye = [this.target[0] + this.distance * c * Math.sin(this.yaw), this.target[1] + this.distance * Math.sin(this.pitch),
      this.target[2] + this.distance * c * Math.cos(this.yaw)];
    const forward = norm(sub(this.target, eye));
    const right = norm(cross(forward, [0, 1, 0]));
    const up = cross(right, forward);
    return { eye, forward, right, up };
  }

  unprojectGround(x, y, width, height) {
    const { eye, forward, right, up } = this.basis();
    const focal = 0.9 * Math.min(width, height);
    const a = (x - width / 2) / focal, b = -(y - height / 2) / focal;
    const ray = norm([forward[0] + a * right[0] + b * up[0], forward[1] + a * right[1] + b * up[1],
      forward[2] + a * right[2] + b * up[2]]);
    if (ray[1] > -1e-3) return null;
    const t = -eye[1] / ray[1];
    return [eye[0] + t * ray[0], 0, eye[2] + t * ray[2]];
  }

  frameMotion(motion) {
    // Aim at the middle of the root path and back off far enough to see all of it.
    let minX = Infinity, maxX = -Infinity, minZ = Infinity, maxZ = -Infinity;
    const points = [];
    if (motion) for (let f = 0; f < motion.frames; f++) points.push(jointAt(motion, f, 0));
    for (const ghost of this.ghosts) for (const p of Object.values(ghost.joints)) points.push(p);
    if (!points.length) points.push([0, 0.9, 0]);
    for (const p of points) {
      minX = Math.min(minX, p[0]); maxX = Math.max(maxX, p[0]); minZ = Math.min(minZ, p[2]); maxZ = Math.max(maxZ, p[2]);
    }
    this.target = [(minX + maxX) / 2, 0.8, (minZ + maxZ) / 2];
    this.distance = Math.max(3.2, 1.3 * Math.hypot(maxX - minX, maxZ - minZ) + 2.2);
  }

  resize() {
    const ratio = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(this.canvas.clientWidth * ratio)), h = Math.max(1, Math.round(this.canvas.clientHeight * ratio));
    if (this.canvas.width !== w || this.canvas.height !== h) { this.canvas.width = w; this.canvas.height = h; }
    return ratio;
  }

  draw() {
    const ratio = this.resize();
    const ctx = this.ctx, width = this.canvas.width / ratio, height = this.canvas.height / ratio;
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.clearRect(0, 0, width, height);
    const { eye, forward, right, up } = this.basis();
    const focal = 0.9 * Math.min(width, height);
    const project = (p) => {
      const v = sub(p, eye), z = dot(v, forward);
      if (z < 0.05) return null;
      return [width / 2 + (dot(v, right) * focal) / z, height / 2 - (dot(v, up) * focal) / z, z];
    };
    const line = (a, b) => {
      const pa = project(a), pb = project(b);
      if (!pa || !pb) return;
      ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke();
    };
    const dotAt = (p, r) => {
      const q = project(p);
      if (!q) return;
      ctx.beginPath(); ctx.arc(q[0], q[1], r, 0, 2 * Math.PI); ctx.fill();
    };
    // Ground grid, 0.5 m cells around the target.
    const cx = Math.round(this.target[0]), cz = Math.round(this.target[2]), span = 6;
    ctx.lineWidth = 1;
    for (let i = -span; i <= span; i += 0.5) {
      ctx.strokeStyle = i % 1 === 0 ? "rgba(150,165,185,0.22)" : "rgba(150,165,185,0.09)";
      line([cx + i, 0, cz - span], [cx + i, 0, cz + span]);
      line([cx - span, 0, cz + i], [cx + span, 0, cz + i]);
    }
    ctx.strokeStyle = "rgba(255,90,90,0.45)"; line([cx - span, 0, 0], [cx + span, 0, 0]);
    ctx.strokeStyle = "rgba(90,140,255,0.45)"; line([0, 0, cz - span], [0, 0, cz + span]);
    const parents = state.info ? state.info.parents : [];
    const names = state.info ? state.info.joint_names : [];
    // Keyframe ghosts: translucent poses (full body) or pinned joints with a stem to the ground.
    for (const ghost of this.ghosts) {
      const current = ghost.frame === this.frame;
      const alpha = current ? 0.85 : 0.38;
      ctx.strokeStyle = `rgba(255,179,71,${alpha})`; ctx.fillStyle = `rgba(255,179,71,${alpha})`;
      ctx.lineWidth = current ? 3 : 2;
      for (let j = 1; j < parents.length; j++) {
        const a = ghost.joints[names[j]], b = ghost.joints[names[parents[j]]];
        if (a && b) line(a, b);
      }
      for (const p of Object.values(ghost.joints)) dotAt(p, current ? 4.5 : 3.5);
      const root = ghost.joints.pelvis;
      if (root) { ctx.setLineDash([4, 4]); ctx.lineWidth = 1; line(root, [root[0], 0, root[2]]); ctx.setLineDash([]); }
    }
    if (!this.motion) return;
    const motion = this.motion, frame = Math.min(this.frame, motion.frames - 1);
    // Trajectory trace: the root's path on the ground, brighter up to the current frame; locked frames purple.
    ctx.lineWidth = 2;
    for (let f = 1; f < motion.frames; f++) {
      const a = jointAt(motion, f - 1, 0), b = jointAt(motion, f, 0);
      const locked = this.lock && f - 1 >= this.lock[0] && f <= this.lock[1] - 1;
      ctx.strokeStyle = locked ? "rgba(160,130,255,0.9)" : f <= frame ? "rgba(79,179,255,0.85)" : "rgba(79,179,255,0.3)";
      line([a[0], 0.002, a[2]], [b[0], 0.002, b[2]]);
    }
    // Skeleton at the current frame, with its shadow.
    ctx.strokeStyle = "rgba(0,0,0,0.35)"; ctx.lineWidth = 3;
    for (let j = 1; j < parents.length; j++) {
      const a = jointAt(motion, frame, j), b = jointAt(motion, frame, parents[j]);
      line([a[0], 0, a[2]], [b[0], 0, b[2]]);
    }
    ctx.strokeStyle = motion.color || COLORS[0]; ctx.lineWidth = 3.2; ctx.lineCap = "round";
    for (let j = 1; j < parents.length; j++) line(jointAt(motion, frame, j), jointAt(motion, frame, parents[j]));
    ctx.fillStyle = "#ffffff";
    for (let j = 0; j < parents.length; j++) dotAt(jointAt(motion, frame, j), 2.2);
    const head = project(jointAt(motion, frame, 15));
    if (head) { ctx.beginPath(); ctx.arc(head[0], head[1], Math.max(3, (0.1 * focal) / head[2]), 0, 2 * Math.PI); ctx.stroke(); }
  }
}

const main = new Viewer($("viewport"), true);
let thumbnails = [];

// ------------------------------------------------------------------------------------- view state
function displayed() {
  if (state.view === "result" && state.result) return state.result.samples[state.selected].motion;
  if (state.view === "library" && state.clip) return state.clip.motion;
  return null;
}

function timelineFrames() {
  const motion = displayed();
  return motion ? motion.frames : Math.max(2, Number($("length").value) || 2);
}

function lockRange() {
  const a = Number($("lock-from").value), b = Number($("lock-to").value);
  return state.result && b > a ? [a, b] : null;
}

function refresh() {
  const frames = timelineFrames();
  state.frame = Math.min(state.frame, frames - 1);
  const timeline = $("timeline");
  timeline.max = String(frames - 1);
  timeline.value = String(state.frame);
  $("frame-label").textContent = `${state.frame} / ${frames - 1}`;
  // Keyframe markers on the timeline.
  const markers = $("markers");
  markers.replaceChildren();
  for (const key of state.keyframes) {
    if (key.frame >= frames) continue;
    const marker = document.createElement("div");
    marker.className = "kf-marker";
    marker.style.left = `${(100 * key.frame) / Math.max(1, frames - 1)}%`;
    marker.title = `keyframe at frame ${key.frame}`;
    markers.appendChild(marker);
  }
  const band = $("lock-band"), lock = state.view === "result" ? lockRange() : null;
  band.style.display = lock ? "block" : "none";
  if (lock) {
    const full = timeline.clientWidth - 16;
    band.style.left = `${(full * lock[0]) / Math.max(1, frames - 1)}px`;
    band.style.width = `${(full * (Math.min(lock[1], frames) - 1 - lock[0])) / Math.max(1, frames - 1) + 4}px`;
  }
  main.motion = displayed();
  main.ghosts = state.keyframes;
  main.frame = state.frame;
  main.lock = state.view === "result" ? lockRange() : null;
  main.draw();
  for (const thumb of thumbnails) { thumb.frame = state.frame; thumb.draw(); }
  renderKeyframeList();
}

function setFrame(frame) {
  state.frame = Math.max(0, Math.min(timelineFrames() - 1, Math.round(frame)));
  refresh();
}

function tick(now) {
  if (state.playing) {
    const motion = displayed();
    const fps = state.info ? state.info.fps : 20;
    const frames = timelineFrames();
    const frame = (state.playFrom + Math.floor(((now - state.playStart) / 1000) * fps)) % frames;
    if (frame !== state.frame) { state.frame = frame; refresh(); }
    if (!motion) setPlaying(false);
  }
  requestAnimationFrame(tick);
}

function setPlaying(playing) {
  state.playing = playing;
  state.playStart = performance.now();
  state.playFrom = state.frame;
  $("play").textContent = playing ? "❚❚" : "▶";
  $("play").setAttribute("aria-label", playing ? "pause" : "play");
}

// ------------------------------------------------------------------------------------- keyframes
function selectedJoints() {
  return [...document.querySelectorAll("#joints input:checked")].map((box) => box.value);
}

function pin(names) {
  for (const box of document.querySelectorAll("#joints input")) box.checked = names.includes(box.value);
}

function keyframeAt(frame) { return state.keyframes.find((key) => key.frame === frame); }

function putKeyframe(frame, joints) {
  const existing = keyframeAt(frame);
  if (existing) Object.assign(existing.joints, joints);
  else state.keyframes.push({ frame, joints });
  state.keyframes.sort((a, b) => a.frame - b.frame);
}

function addKeyframeFromClip() {
  if (!state.clip || state.view !== "library") { setStatus("pick a library motion first (its pose at the current frame is pinned)", true); return; }
  const names = selectedJoints();
  if (!names.length) { setStatus("tick at least one joint to pin", true); return; }
  const length = Number($("length").value);
  if (state.frame >= length) { setStatus(`frame ${state.frame} is past the motion's length (${length} frames)`, true); return; }
  const joints = {};
  for (const name of names) {
    joints[name] = jointAt(state.clip.motion, state.frame, state.info.joint_names.indexOf(name)).map((v) => Math.round(v * 1e5) / 1e5);
  }
  putKeyframe(state.frame, joints);
  setStatus(`keyframe at frame ${state.frame}: ${names.length === 22 ? "full body" : names.join(", ")}`);
  refresh();
}

function renderKeyframeList() {
  const list = $("keyframe-list");
  list.replaceChildren();
  for (const key of state.keyframes) {
    const item = document.createElement("li");
    const names = Object.keys(key.joints);
    item.innerHTML = `<span class="frame">frame ${key.frame}</span><span class="what"></span>`;
    item.querySelector(".what").textContent = names.length === 22 ? "full body" : names.join(", ");
    const go = document.createElement("button"); go.textContent = "go"; go.onclick = () => setFrame(key.frame);
    const remove = document.createElement("button"); remove.textContent = "✕"; remove.title = "remove";
    remove.onclick = () => { state.keyframes = state.keyframes.filter((k) => k !== key); refresh(); };
    item.append(go, remove);
    list.appendChild(item);
  }
}

// Dragging the root on the ground: moves the keyframe at the current frame (the whole pinned pose with it),
// or makes a root keyframe there at the shown motion's pelvis height.
let dragStart = null;
main.onGround = (point, phase) => {
  if (phase === "start") {
    let key = keyframeAt(state.frame);
    if (!key || !key.joints.pelvis) {
      const motion = displayed();
      const height = motion ? jointAt(motion, state.frame, 0)[1] : 0.93;
      putKeyframe(state.frame, { pelvis: [point[0], height, point[2]] });
      key = keyframeAt(state.frame);
    }
    dragStart = { key, point, joints: JSON.parse(JSON.stringify(key.joints)) };
  }
  if (!dragStart) return;
  const dx = point[0] - dragStart.point[0], dz = point[2] - dragStart.point[2];
  for (const [name, p] of Object.entries(dragStart.joints)) {
    dragStart.key.joints[name] = [Math.round((p[0] + dx) * 1e5) / 1e5, p[1], Math.round((p[2] + dz) * 1e5) / 1e5];
  }
  if (phase === "end") { setStatus(`moved the keyframe at frame ${state.frame}`); dragStart = null; }
  refresh();
};

function keyframeFile(length, skip = null) {
  const keyframes = state.keyframes
    .filter((key) => key.frame < length && !(skip && key.frame >= skip[0] && key.frame < skip[1]))
    .map((key) => ({ frame: key.frame, joints: key.joints }));
  return { format: "keytween-keyframes/1", fps: state.info.fps, length, units: "m", keyframes };
}

// ------------------------------------------------------------------------------------- library
async function loadLibrary(selectId = null) {
  const entries = await api("/api/library");
  const select = $("library");
  select.replaceChildren(new Option("— pick a clip to take poses from —", ""));
  for (const entry of entries) {
    const label = `${entry.source === "upload" ? "⬆ " : ""}${entry.caption} (${entry.frames} f)`;
    select.appendChild(new Option(label, entry.id));
  }
  if (selectId) { select.value = selectId; await pickClip(selectId); }
}

async function pickClip(id) {
  if (!id) { state.clip = null; if (state.view === "library") state.view = state.result ? "result" : "none"; refresh(); return; }
  const clip = await api(`/api/library/${id}`);
  state.clip = { ...clip, motion: { data: decodeArray(clip.joints), frames: clip.frames, color: "#b4c2d6" } };
  state.view = "library";
  $("view-label").textContent = `library: ${clip.caption} — pick a frame, tick joints, “Add keyframe”`;
  main.ghosts = state.keyframes;
  main.frameMotion(state.clip.motion);
  refresh();
}

async function upload(file) {
  const form = new FormData();
  form.append("file", file);
  setStatus(`uploading ${file.name}…`);
  try {
    const entry = await api("/api/upload", { method: "POST", body: form });
    await loadLibrary(entry.id);
    setStatus(`added ${file.name} to the library`);
  } catch (error) { setStatus(error.message, true); }
}

// ------------------------------------------------------------------------------------- jobs and results
async function runJob(path, body, what) {
  $("generate").disabled = true; $("edit").disabled = true;
  $("progress-bar").style.width = "0%";
  try {
    let job = await api(path, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) });
    while (job.state === "queued" || job.state === "running") {
      setStatus(job.state === "queued" ? `${what}: waiting in the queue…` : `${what}: ${Math.round(job.progress * 100)}%`);
      $("progress-bar").style.width = `${job.progress * 100}%`;
      await new Promise((resolve) => setTimeout(resolve, 250));
      job = await api(`/api/jobs/${job.id}`);
    }
    if (job.state === "failed") throw new Error(job.error);
    $("progress-bar").style.width = "100%";
    await showResult(job.result_id);
    setStatus(`${what}: done`);
  } catch (error) {
    setStatus(error.message, true);
  } finally {
    $("generate").disabled = false; $("edit").disabled = false;
  }
}

function generate() {
  const length = Number($("length").value);
  const body = {
    text: $("prompt").value, length, samples: Number($("samples").value), seed: Number($("seed").value),
    steps: Number($("steps").value), keyframes: keyframeFile(length),
  };
  runJob("/api/generate", body, "generating");
}

function edit() {
  if (!state.result) return;
  const lock = lockRange();
  const body = {
    result_id: state.result.id, sample: state.selected, text: $("prompt").value, steps: Number($("steps").value),
    keyframes: keyframeFile(state.result.length, lock), locked: lock ? [lock] : [],
  };
  runJob("/api/edit", body, "editing");
}

async function showResult(id) {
  const result = await api(`/api/results/${id}`);
  result.samples.forEach((sample, i) => {
    sample.motion = { data: decodeArray(sample.joints), frames: sample.frames, color: COLORS[i % COLORS.length] };
  });
  state.result = result; state.selected = 0; state.view = "result";
  state.keyframes = (result.keyframes.keyframes || []).map((key) => ({ frame: key.frame, joints: key.joints || {} }));
  $("length").value = result.length;
  $("edit-section").classList.remove("disabled");
  $("lock-to").max = $("lock-from").max = String(result.length);
  // One small viewport per sample; clicking one shows it in the big one.
  const list = $("sample-list");
  list.replaceChildren();
  thumbnails = result.samples.map((sample, i) => {
    const box = document.createElement("div");
    box.className = "sample" + (i === 0 ? " selected" : "");
    box.dataset.index = String(i);
    const canvas = document.createElement("canvas");
    const label = document.createElement("span"); label.textContent = `sample ${i}`;
    box.append(canvas, label);
    box.onclick = () => selectSample(i);
    list.appendChild(box);
    const viewer = new Viewer(canvas, false);
    viewer.motion = sample.motion; viewer.ghosts = state.keyframes;
    viewer.frameMotion(sample.motion);
    return viewer;
  });
  $("samples-wrap").classList.remove("hidden");
  main.ghosts = state.keyframes;
  main.frameMotion(result.samples[0].motion);
  selectSample(0);
  state.frame = 0;
  setPlaying(true);
}

function escapeHtml(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
}

function selectSample(index) {
  state.selected = index; state.view = "result";
  document.querySelectorAll(".sample").forEach((box, i) => box.classList.toggle("selected", i === index));
  const result = state.result, sample = result.samples[index];
  const base = `/api/results/${result.id}/files/`;
  $("dl-npz").href = base + `sample_${index}.npz`;
  $("dl-bvh").href = base + `sample_${index}.bvh`;
  $("dl-mp4").href = base + `sample_${index}.mp4`;
  $("dl-keyframes").href = base + "keyframes.json";
  const r = sample.report, parts = [];
  // The keyframe error of the BVH the download holds (what an animator imports), not only of the joints.
  if (r.bvh_keyframe_error_max_cm !== undefined) parts.push(`keyframe error max <b>${r.bvh_keyframe_error_max_cm.toFixed(3)} cm</b> in the BVH`);
  if (r.bone_length_deviation_cm !== undefined) parts.push(`bones ±<b>${r.bone_length_deviation_cm.toFixed(2)} cm</b>`);
  if (r.foot_glide_cm_per_s !== undefined) parts.push(`foot glide <b>${r.foot_glide_cm_per_s.toFixed(1)} cm/s</b>`);
  if (r.jitter_m_per_s3 !== undefined) parts.push(`jerk <b>${r.jitter_m_per_s3.toFixed(0)} m/s³</b>`);
  if (r.peak_joint_speed_m_per_s !== undefined) parts.push(`peak speed <b>${r.peak_joint_speed_m_per_s.toFixed(1)} m/s</b>`);
  if (r.floor_penetration_cm !== undefined && r.floor_penetration_cm > 0.05) parts.push(`feet <b>${r.floor_penetration_cm.toFixed(1)} cm</b> below the floor`);
  const warnings = (r.warnings || []).map((w) => `<div class="warning">⚠ ${escapeHtml(w)}</div>`).join("");
  $("report").innerHTML = `${result.kind === "edit" ? "edit · " : ""}sample ${index} · ${sample.frames} frames · ` + parts.join(" · ") + warnings;
  $("view-label").textContent = `${result.kind}: “${result.text || "(no prompt)"}” — sample ${index}`;
  refresh();
}

// ------------------------------------------------------------------------------------- wiring
async function start() {
  state.info = await api("/api/info");
  const { limits, joint_names: names } = state.info;
  $("length").max = String(limits.max_frames);
  $("length").value = String(Math.min(120, limits.max_frames));
  $("samples").max = String(limits.max_samples);
  $("steps").max = String(limits.max_steps);
  const joints = $("joints");
  for (const name of names) {
    const label = document.createElement("label");
    label.innerHTML = `<input type="checkbox" value="${name}"> ${name}`;
    joints.appendChild(label);
  }
  pin(["pelvis"]);
  $("pin-full").onclick = () => pin(names);
  $("pin-root").onclick = () => pin(["pelvis"]);
  $("pin-ends").onclick = () => pin(ROOT_AND_ENDS);
  $("pin-none").onclick = () => pin([]);
  $("add-keyframe").onclick = addKeyframeFromClip;
  $("clear-keyframes").onclick = () => { state.keyframes = []; refresh(); };
  $("library").onchange = (event) => pickClip(event.target.value).catch((error) => setStatus(error.message, true));
  $("upload").onchange = (event) => { if (event.target.files[0]) upload(event.target.files[0]); };
  $("generate").onclick = generate;
  $("edit").onclick = edit;
  $("play").onclick = () => setPlaying(!state.playing);
  $("timeline").addEventListener("input", (event) => { setPlaying(false); setFrame(Number(event.target.value)); });
  $("length").addEventListener("input", refresh);
  $("lock-from").addEventListener("input", refresh);
  $("lock-to").addEventListener("input", refresh);
  $("drag-root").addEventListener("change", (event) => $("viewport").classList.toggle("dragging-root", event.target.checked));
  window.addEventListener("resize", refresh);
  refresh();
  requestAnimationFrame(tick);
  setStatus("loading the library…");
  await loadLibrary();
  setStatus("ready");
}

start().catch((error) => setStatus(error.message, true));
