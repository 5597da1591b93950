// keytween studio: the page. Keys authored with undo, a dope sheet, jobs, results and edits.
import { KeysTrack } from "./dopesheet.js";
import { MEASURES, difference, drawCurve, perFrame } from "./graph.js";
import { History } from "./history.js";
import { Viewer, jointAt } from "./viewer.js";

const $ = (id) => document.getElementById(id);
const ROOT_AND_ENDS = ["pelvis", "left_wrist", "right_wrist", "left_foot", "right_foot"];
const COLORS = ["#4fb3ff", "#7be495", "#ff8fb1", "#c7a6ff", "#ffd36b", "#6be3e3", "#ff9f6b", "#b4c2d6"];
const SHORTCUTS = [
  ["Space", "play / pause"], ["← →", "previous / next frame (with Shift: 10 frames)"], ["Home End", "first / last frame"],
  [", .", "previous / next key"], ["K", "key the ticked joints of the pose shown (the take, or the library clip)"],
  ["Delete", "delete the key at this frame"], ["Ctrl+C Ctrl+V", "copy / paste the key at this frame"],
  ["drag a joint", "pose it in the plane facing you, the body following by IK (with Shift: its height only; with Alt: level)"],
  ["drag an X / Y / Z arrow", "move the selected joint along that world axis only"],
  ["drag the facing knob", "turn the key's facing at this frame (the root selected: the knob on the ground in front of it)"],
  ["Ctrl+Z", "undo"], ["Ctrl+Shift+Z  Ctrl+Y", "redo"], ["?", "this help"], ["Esc", "close a dialog or this help"],
];
const round5 = (v) => Math.round(v * 1e5) / 1e5;

const state = {
  info: null,          // /api/info
  skeleton: null,      // {names, parents, headingWeights}
  doc: { keyframes: [], lock: null, length: 120 },  // what the animator authors; every change is undoable
  clip: null,          // the library motion picked: {id, caption, fps, frames, motion}
  sourceFrame: 0,      // the library clip's frame, scrubbed apart from the timeline
  result: null,        // the take shown: /api/results/{id} with samples[i].motion
  takes: [],           // [{id, number, title}], oldest first
  selected: 0,
  frame: 0,
  joint: null,         // the selected joint's name
  clipboard: null,
  posed: null,         // {frame, joints}: the body the last joint drag posed, shown at its frame until keys change
  compare: null,       // {id, side}: the take compared with the one shown, overlaid or side by side
  keyWarnings: [],     // /api/keyframes/check's implausible keys for the keys as they are
  playing: false, playStart: 0, playFrom: 0,
};
const history = new History();
let main = null, preview = null, compareView = null, keysTrack = null, thumbnails = [];

// ------------------------------------------------------------------------------------- helpers
async function api(path, options = {}) {
  const response = await fetch(path, options);
  const body = await response.json().catch(() => ({}));
  if (!response.ok) throw new Error(body.detail || `${response.status} ${response.statusText}`);
  return body;
}

const postJson = (path, body) => api(path, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) });

function decodeArray(encoded) {
  const bytes = Uint8Array.from(atob(encoded.data), (c) => c.charCodeAt(0));
  return new Float32Array(bytes.buffer);
}

function setStatus(text, error = false) {
  const status = $("status");
  status.textContent = text;
  status.classList.toggle("error", error);
}

function escapeHtml(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

function describeKey(key) {
  const names = Object.keys(key.joints);
  const what = names.length === 22 ? "full body" : names.join(", ");
  const facing = key.facing_deg !== undefined ? `facing ${key.facing_deg}°` : "";
  return [what, facing].filter(Boolean).join(" · ") || "nothing";
}

// Ask the animator: resolves to the value of the choice clicked (Esc: the last choice).
function ask(text, items, choices) {
  $("dialog-text").textContent = text;
  $("dialog-items").replaceChildren(...items.map((item) => Object.assign(document.createElement("li"), { textContent: item })));
  return new Promise((resolve) => {
    const finish = (value) => { $("dialog").classList.add("hidden"); dialogClose = null; resolve(value); };
    $("dialog-choices").replaceChildren(...choices.map(([value, label]) => {
      const button = Object.assign(document.createElement("button"), { type: "button", textContent: label });
      button.dataset.choice = value;
      button.onclick = () => finish(value);
      return button;
    }));
    dialogClose = () => finish(choices[choices.length - 1][0]);
    $("dialog").classList.remove("hidden");
    $("dialog-choices").firstChild.focus();
  });
}
let dialogClose = null;

// ------------------------------------------------------------------------------------- authoring, with undo
function change(label, mutate) {
  state.posed = null;
  history.record(state.doc, label);
  mutate(state.doc);
  state.doc.keyframes.sort((a, b) => a.frame - b.frame);
  setStatus(label);
  refresh();
}

// Undo or redo one change: back = true undoes.
function travel(back) {
  const step = back ? history.undo(state.doc) : history.redo(state.doc);
  if (!step) { setStatus(back ? "nothing to undo" : "nothing to redo"); return; }
  state.doc = step.snapshot;
  state.posed = null;
  setStatus(`${back ? "undid" : "redid"}: ${step.label}`);
  refresh();
}

const undo = () => travel(true);
const redo = () => travel(false);

const keyAt = (frame, doc = state.doc) => doc.keyframes.find((key) => key.frame === frame);

function withKey(doc, frame) {
  let key = keyAt(frame, doc);
  if (!key) { key = { frame, joints: {} }; doc.keyframes.push(key); }
  return key;
}

function dropIfEmpty(doc, key) {
  if (!Object.keys(key.joints).length && key.facing_deg === undefined) doc.keyframes = doc.keyframes.filter((k) => k !== key);
}

function tickedJoints() {
  return [...document.querySelectorAll("#joints input:checked")].map((box) => box.value);
}

function tickJoints(names) {
  for (const box of document.querySelectorAll("#joints input")) box.checked = names.includes(box.value);
}

function putPose(frame, pose, names, from) {
  const joints = Object.fromEntries(names.map((name) => [name, pose[state.skeleton.names.indexOf(name)].map(round5)]));
  change(`keyed ${names.length === 22 ? "the full body" : names.join(", ")} at frame ${frame} from ${from}`, (doc) => {
    Object.assign(withKey(doc, frame).joints, joints);
  });
}

function clipPose() {
  return state.skeleton.names.map((_, j) => jointAt(state.clip.motion, state.sourceFrame, j));
}

function keyFromClip() {
  if (!state.clip) { setStatus("pick a library motion first", true); return; }
  const names = tickedJoints();
  if (!names.length) { setStatus("tick at least one joint to key", true); return; }
  putPose(state.frame, clipPose(), names, `clip frame ${state.sourceFrame}`);
}

// K: the ticked joints of the pose shown, the take's at this frame, else the library clip's.
function keySelection() {
  const names = tickedJoints().length ? tickedJoints() : state.joint ? [state.joint] : [];
  if (!names.length) { setStatus("tick the joints to key (or select one in the view)", true); return; }
  if (state.result) putPose(state.frame, state.skeleton.names.map((_, j) => jointAt(displayed(), state.frame, j)), names, "the take");
  else if (state.clip) putPose(state.frame, clipPose(), names, `clip frame ${state.sourceFrame}`);
  else setStatus("no pose to key: pick a library motion or generate first", true);
}

function deleteKey(frame) {
  if (!keyAt(frame)) { setStatus(`no key at frame ${frame}`, true); return; }
  change(`deleted the key at frame ${frame}`, (doc) => { doc.keyframes = doc.keyframes.filter((k) => k.frame !== frame); });
}

function retime(from, to) {
  if (keyAt(to)) { setStatus(`frame ${to} already has a key: delete it first, or drop on a free frame`, true); refresh(); return; }
  state.frame = to;
  change(`moved the key at frame ${from} to ${to}`, (doc) => { keyAt(from, doc).frame = to; });
}

async function paste() {
  if (!state.clipboard) { setStatus("nothing copied: Ctrl+C copies the key at the current frame", true); return; }
  const frame = state.frame;
  if (keyAt(frame)) {
    const choice = await ask(`Frame ${frame} already has a key (${describeKey(keyAt(frame))}).`, [],
      [["replace", "Replace it with the copied key"], ["cancel", "Cancel"]]);
    if (choice !== "replace") return;
  }
  change(`pasted the key from frame ${state.clipboard.frame} at frame ${frame}`, (doc) => {
    doc.keyframes = doc.keyframes.filter((k) => k.frame !== frame);
    doc.keyframes.push({ ...JSON.parse(JSON.stringify(state.clipboard)), frame });
  });
}

// A new length: the keys and the lock past it are shown and asked about, never dropped silently.
let lengthAsked = null;
function requestLength(length) {
  if (!lengthAsked) lengthAsked = askLength(length).finally(() => { lengthAsked = null; });
  return lengthAsked;
}

async function askLength(length) {
  const max = state.info.limits.max_frames;
  if (!Number.isInteger(length) || length < 2 || length > max) {
    setStatus(`the length must be a whole number of frames from 2 to ${max}`, true);
    $("length").value = String(state.doc.length);
    return false;
  }
  if (length === state.doc.length) return true;
  const past = state.doc.keyframes.filter((key) => key.frame >= length);
  if (past.length) {
    const choice = await ask(`${past.length} key(s) lie past the last frame (${length - 1}) of a ${length}-frame motion:`,
      past.map((key) => `frame ${key.frame}: ${describeKey(key)}`),
      [["delete", `Delete them and make ${length} frames`], ["keep", `Keep ${state.doc.length} frames`]]);
    if (choice !== "delete") { $("length").value = String(state.doc.length); setStatus(`kept ${state.doc.length} frames`); return false; }
  }
  const lock = state.doc.lock, lockCut = lock && lock[1] > length;
  change(`length ${length} frames` + (past.length ? `; deleted the key(s) at ${past.map((k) => k.frame).join(", ")}` : "")
    + (lockCut ? `; the lock now ends at ${length}` : ""), (doc) => {
    doc.length = length;
    doc.keyframes = doc.keyframes.filter((key) => key.frame < length);
    if (lockCut) doc.lock = lock[0] < length ? [lock[0], length] : null;
  });
  return true;
}

function setLock() {
  const a = Number($("lock-from").value), b = Number($("lock-to").value);
  const lock = b > a ? [Math.max(0, a), Math.min(b, state.doc.length)] : null;
  if (JSON.stringify(lock) === JSON.stringify(state.doc.lock)) return;
  const covered = lock ? state.doc.keyframes.filter((key) => key.frame >= lock[0] && key.frame < lock[1]) : [];
  const note = covered.length ? ` — it covers the key(s) at ${covered.map((k) => k.frame).join(", ")}, which an edit cannot apply` : "";
  change(lock ? `locked frames ${lock[0]}–${lock[1] - 1}${note}` : "unlocked", (doc) => { doc.lock = lock; });
}

function keyframeFile(keys, length) {
  const keyframes = keys.map((key) => ({
    frame: key.frame,
    ...(Object.keys(key.joints).length ? { joints: key.joints } : {}),
    ...(key.facing_deg !== undefined ? { facing_deg: key.facing_deg } : {}),
  }));
  const text = $("prompt").value;
  return { format: "keytween-keyframes/1", fps: state.info.fps, length, units: "m", ...(text ? { text } : {}), keyframes };
}

function saveKeyframes() {
  const data = JSON.stringify(keyframeFile(state.doc.keyframes, state.doc.length), null, 2) + "\n";
  const link = Object.assign(document.createElement("a"), {
    href: URL.createObjectURL(new Blob([data], { type: "application/json" })), download: "keyframes.json",
  });
  document.body.appendChild(link);
  link.click();
  link.remove();
  setStatus(`saved ${state.doc.keyframes.length} key(s) as keyframes.json`);
}

// Load a keyframe file: the server reads it as generate will; what it would change is asked about first.
async function loadKeyframes(file) {
  let checked;
  try {
    checked = await postJson("/api/keyframes/check", JSON.parse(await file.text()));
  } catch (error) {
    setStatus(`${file.name}: ${error instanceof SyntaxError ? "not valid JSON: " : ""}${error.message}`, true);
    return;
  }
  const data = checked.keyframes;
  const keys = data.keyframes.map((entry) => ({ frame: entry.frame, joints: entry.joints || {},
    ...(entry.facing_deg !== undefined ? { facing_deg: entry.facing_deg } : {}) }));
  const last = keys.length ? keys[keys.length - 1].frame : -1;
  let length = data.length ?? state.doc.length;
  const questions = [];
  if (state.doc.keyframes.length) questions.push(`it replaces your ${state.doc.keyframes.length} key(s) (undo brings them back)`);
  if (data.length === undefined && last >= length) {
    length = last + 1;
    questions.push(`its key at frame ${last} lies past this ${state.doc.length}-frame motion: the length becomes ${length}`);
  }
  if (length > state.info.limits.max_frames) { setStatus(`${file.name}: a key at frame ${last} is past this model's ${state.info.limits.max_frames} frames`, true); return; }
  for (const warning of checked.warnings) questions.push(`warning: ${warning}`);
  const prompt = $("prompt"), text = data.text || "";
  if (text && prompt.value && prompt.value !== text) questions.push(`its prompt “${text}” is not used: the prompt box has text`);
  if (questions.length) {
    const choice = await ask(`Loading ${file.name} (${keys.length} key(s)):`, questions, [["load", "Load it"], ["cancel", "Cancel"]]);
    if (choice !== "load") { setStatus(`did not load ${file.name}`); return; }
  }
  if (text && !prompt.value) prompt.value = text;
  state.frame = keys.length ? keys[0].frame : 0;
  change(`loaded ${keys.length} key(s) from ${file.name}; ${length} frames`, (doc) => {
    doc.keyframes = keys;
    doc.length = length;
    if (doc.lock && doc.lock[1] > length) doc.lock = null;
  });
}

// ------------------------------------------------------------------------------------- the selected joint
function selectJoint(name) {
  state.joint = name;
  setStatus(`selected ${name}`);
  refresh();
}

function shownPosition(name) {
  return main.pose()[state.skeleton.names.indexOf(name)];
}

function renderJointPanel() {
  const name = state.joint, key = keyAt(state.frame);
  $("joint-name").textContent = name || "— click a joint in the view";
  const pinned = name && key && key.joints[name];
  const value = name ? shownPosition(name) : null;
  $("joint-pin").disabled = !value;
  $("joint-pin").checked = Boolean(pinned);
  ["x", "y", "z"].forEach((axis, i) => {
    const input = $(`joint-${axis}`);
    input.disabled = !value;
    if (document.activeElement !== input) input.value = value ? value[i].toFixed(3) : "";
    input.classList.toggle("free", !pinned);
  });
  const facing = $("facing");
  if (document.activeElement !== facing) facing.value = key && key.facing_deg !== undefined ? String(key.facing_deg) : "";
}

function setJointValue() {
  const name = state.joint, value = ["x", "y", "z"].map((axis) => Number($(`joint-${axis}`).value));
  if (!name || value.some((v) => !Number.isFinite(v)) || ["x", "y", "z"].some((a) => $(`joint-${a}`).value === "")) return;
  change(`set ${name} to (${value.map((v) => v.toFixed(3)).join(", ")}) at frame ${state.frame}`, (doc) => {
    withKey(doc, state.frame).joints[name] = value.map(round5);
  });
}

function setJointPinned(pinned) {
  const name = state.joint, frame = state.frame;
  if (!name) return;
  if (pinned) {
    const value = shownPosition(name);
    change(`pinned ${name} at frame ${frame}`, (doc) => { withKey(doc, frame).joints[name] = value.map(round5); });
  } else {
    if (!keyAt(frame)?.joints[name]) return;
    change(`unpinned ${name} at frame ${frame}`, (doc) => {
      const key = keyAt(frame, doc);
      delete key.joints[name];
      dropIfEmpty(doc, key);
    });
  }
}

function setFacing() {
  const text = $("facing").value.trim(), frame = state.frame;
  if (text === "") {
    if (keyAt(frame)?.facing_deg === undefined) return;
    change(`freed the facing at frame ${frame}`, (doc) => { const key = keyAt(frame, doc); delete key.facing_deg; dropIfEmpty(doc, key); });
    return;
  }
  const degrees = Number(text);
  if (!Number.isFinite(degrees)) { setStatus("the facing is a number of degrees (0 faces +Z, 90 faces +X)", true); return; }
  change(`facing ${degrees}° at frame ${frame}`, (doc) => { withKey(doc, frame).facing_deg = degrees; });
}

// Dragging the root on the ground moves the key at the current frame (its whole pinned pose with it),
// or makes a root key there at the shown pose's pelvis height.
let dragStart = null;
function onGround(point, phase) {
  if (phase === "start") {
    const frame = state.frame, height = shownPosition("pelvis")?.[1] ?? 0.93;
    history.record(state.doc, `moved the key at frame ${frame} on the ground`);
    const key = withKey(state.doc, frame);
    if (!key.joints.pelvis) key.joints.pelvis = [point[0], height, point[2]].map(round5);
    state.doc.keyframes.sort((a, b) => a.frame - b.frame);
    dragStart = { key, point, joints: JSON.parse(JSON.stringify(key.joints)) };
  }
  if (!dragStart) return;
  const dx = point[0] - dragStart.point[0], dz = point[2] - dragStart.point[2];
  for (const [name, p] of Object.entries(dragStart.joints)) dragStart.key.joints[name] = [round5(p[0] + dx), p[1], round5(p[2] + dz)];
  if (phase === "end") { setStatus(`moved the key at frame ${state.frame} on the ground`); dragStart = null; }
  refresh();
}

// Dragging the selected root's facing handle round: the key at this frame faces where it points (one
// undoable change for the whole drag). The pose shown turns when the take is generated, not now.
let facingDrag = null;
function onFacingDrag(degrees, phase) {
  if (phase === "start") {
    facingDrag = { frame: state.frame, before: JSON.parse(JSON.stringify(state.doc)), recorded: false };
    setPlaying(false);
  }
  if (!facingDrag) return;
  const frame = facingDrag.frame;
  if (degrees !== null && keyAt(frame)?.facing_deg !== degrees) {
    if (!facingDrag.recorded) { history.record(facingDrag.before, `facing at frame ${frame}`); facingDrag.recorded = true; }
    withKey(state.doc, frame).facing_deg = degrees;
    state.doc.keyframes.sort((a, b) => a.frame - b.frame);
  }
  if (phase === "end") {
    if (facingDrag.recorded) setStatus(`facing ${keyAt(frame).facing_deg}° at frame ${frame}`);
    facingDrag = null;
    refresh();
  } else redrawSoon();
}

// Dragging a joint: the pose follows by the skeleton solve's IK (/api/pose/reach) from the pose shown,
// the key's other end joints held, its inner ones kept near; the key stores what the drag placed.
// One request in flight, always for the latest pointer position; while dragging each is a preview (a
// few steps from the last pose reached, every target soft), and the release asks for the full solve.
// The answer is drawn on the next animation frame while the next request is already on its way.
const HELD = new Set(ROOT_AND_ENDS.concat(["head"]));
let ik = null;
function onJointDrag(name, phase, point) {
  if (phase === "start") {
    const pose = main.pose();
    if (pose.some((p) => !p)) { setStatus("a joint drags on a full pose: generate a take, or key the full body first", true); return false; }
    const key = keyAt(state.frame);
    history.record(state.doc, `placed ${name} at frame ${state.frame}`);
    ik = { name, frame: state.frame, pose: pose.map((p) => [...p]), pinned: Object.keys(key ? key.joints : {}),
      facing: key ? key.facing_deg : undefined, target: point, busy: false, dirty: true, ending: false, final: false,
      updates: 0, started: performance.now(), missed: [] };
    state.joint = name;
    setPlaying(false);
    const scale = main.metresPerPixel(point);
    ik.note = scale ? ` · ${(100 * scale).toFixed(1)} cm a pixel here (Ctrl: a tenth; zoom in for finer)` : "";
    setStatus(`placing ${name} at frame ${state.frame}${ik.note}`);
    return true;
  }
  if (!ik) return;
  if (point) { ik.target = point; ik.dirty = true; }
  if (phase === "end") { ik.ending = true; ik.dirty = true; }
  main.dragTarget = ik.target;
  redrawSoon();
  pumpReach();
}

async function pumpReach() {
  if (!ik || ik.busy || !ik.dirty) return;
  const preview = !ik.ending, drag = ik;
  drag.busy = true; drag.dirty = false;
  const hard = { [drag.name]: drag.target }, soft = {};
  for (const pinned of drag.pinned) if (pinned !== drag.name) (HELD.has(pinned) ? hard : soft)[pinned] = drag.pose[state.skeleton.names.indexOf(pinned)];
  try {
    const reached = await postJson("/api/pose/reach", { joints: drag.pose, hard, soft, facing_deg: drag.facing ?? null, preview });
    drag.busy = false;
    if (!preview && !drag.dirty) drag.final = true;
    pumpReach();  // the next pose is asked for before this one is drawn
    const key = withKey(state.doc, drag.frame);
    for (const joint of new Set([...drag.pinned, drag.name])) key.joints[joint] = reached.joints[state.skeleton.names.indexOf(joint)].map(round5);
    state.doc.keyframes.sort((a, b) => a.frame - b.frame);
    if (reached.missed.length && !drag.final) setStatus(`out of reach: ${reached.missed.join(", ")} stops as near as the body gets (release to keep it there)`, true);
    else if (drag.missed.length && !reached.missed.length) setStatus(`placing ${drag.name} at frame ${drag.frame}${drag.note}`);
    drag.missed = reached.missed;
    drag.updates += 1;
    state.posed = { frame: drag.frame, joints: reached.joints };
    // While dragging only the view and the joint's fields change: the rest of the page is left as it is.
    if (drag.final) finishReach(); else if (drag.updates === 1) refreshSoon(); else poseSoon();
  } catch (error) {
    setStatus(error.message, true);
    drag.busy = false;
    if (drag.ending) finishReach(); else pumpReach();
  }
}

function finishReach() {
  const seconds = (performance.now() - ik.started) / 1000;
  window.studio.lastReach = { updates: ik.updates, seconds };
  const missed = ik.missed.length ? ` — out of reach: ${ik.missed.join(", ")} placed as near as the body gets` : "";
  setStatus(`placed ${ik.name} at frame ${ik.frame} (${(ik.updates / Math.max(seconds, 1e-3)).toFixed(0)} poses/s)${missed}`, Boolean(missed));
  ik = null;
  main.dragTarget = null;
  refresh();
}

// On the next animation frame, however often asked for before it: a refresh of the page ("all"), the
// view and the joint's fields with the pose a drag reached ("pose"), or the view alone ("view").
const REDRAWS = ["view", "pose", "all"];
let redrawWanted = null;
const refreshSoon = () => scheduleRedraw("all");
const poseSoon = () => scheduleRedraw("pose");
const redrawSoon = () => scheduleRedraw("view");
function scheduleRedraw(what) {
  if (redrawWanted === null) {
    requestAnimationFrame(() => {
      const wanted = redrawWanted;
      redrawWanted = null;
      if (wanted === "all") { refresh(); return; }
      if (wanted === "pose" && state.posed) { main.posed = state.posed.joints; renderJointPanel(); }
      main.draw();
    });
  }
  if (REDRAWS.indexOf(what) > REDRAWS.indexOf(redrawWanted)) redrawWanted = what;
}

// ------------------------------------------------------------------------------------- view state
function displayed() {
  return state.result ? state.result.samples[state.selected].motion : null;
}

function missedJoints() {
  const report = state.result ? state.result.samples[state.selected].report : null;
  return (report && report.misses) || [];
}

// The frames the shown edit changed, as bands on the timeline (the others are the source's, as they were).
function drawEditWindows(frames) {
  const plan = state.result && state.result.length === frames ? state.result.edit : null;
  const windows = plan ? plan.windows : [];
  const holder = $("edit-bands"), span = Math.max(1, frames - 1);
  const stamp = JSON.stringify([windows, frames]);
  if (holder.dataset.stamp === stamp) return;
  holder.dataset.stamp = stamp;
  holder.replaceChildren(...windows.map(([a, b]) => {
    const band = Object.assign(document.createElement("div"), { className: "edit-band", title: `the edit changed frames ${a}–${b - 1}` });
    band.style.left = `calc(8px + (100% - 16px) * ${a / span})`;
    band.style.width = `calc((100% - 16px) * ${(Math.min(b, frames) - 1 - a) / span} + 4px)`;
    return band;
  }));
}

// The keys, the length, the lock and the prompt are kept in the browser's local storage, so a reload
// (or a crash) finds them as they were; undo history is not kept.
const DOC_KEY = "keytween-studio-doc";
let savedDoc = null;
function saveDoc() {
  const text = JSON.stringify({ doc: state.doc, prompt: $("prompt").value });
  if (text === savedDoc) return;
  try { localStorage.setItem(DOC_KEY, text); savedDoc = text; } catch { /* storage full or off: keys live in the page */ }
}

// The saved keys, checked as the page would have made them; anything else is dropped, with a note.
function restoreDoc() {
  let saved = null;
  try { saved = JSON.parse(localStorage.getItem(DOC_KEY) || "null"); } catch { saved = null; }
  const doc = saved && saved.doc, max = state.info.limits.max_frames, names = new Set(state.skeleton.names);
  if (!doc || !Array.isArray(doc.keyframes) || !Number.isInteger(doc.length) || doc.length < 2 || doc.length > max) return 0;
  const point = (p) => Array.isArray(p) && p.length === 3 && p.every(Number.isFinite);
  const keys = doc.keyframes.filter((key) => key && Number.isInteger(key.frame) && key.frame >= 0 && key.frame < doc.length
    && key.joints && typeof key.joints === "object" && Object.entries(key.joints).every(([name, p]) => names.has(name) && point(p))
    && (key.facing_deg === undefined || Number.isFinite(key.facing_deg)));
  const lock = Array.isArray(doc.lock) && doc.lock.length === 2 && doc.lock.every(Number.isInteger)
    && doc.lock[0] >= 0 && doc.lock[0] < doc.lock[1] && doc.lock[1] <= doc.length ? doc.lock : null;
  state.doc = { keyframes: keys.sort((a, b) => a.frame - b.frame), lock, length: doc.length };
  if (typeof saved.prompt === "string" && !$("prompt").value) $("prompt").value = saved.prompt;
  return keys.length;
}

// The plausibility check of the keys (the one generate runs: keytween.plausibility), asked for a moment
// after the keys change; each warning is listed under the keys, a click goes to its frame.
let checkedStamp = null, checkTimer = null;
function checkKeysSoon() {
  const stamp = JSON.stringify([state.doc.keyframes, state.doc.length]);
  if (stamp === checkedStamp) return;
  checkedStamp = stamp;
  clearTimeout(checkTimer);
  checkTimer = setTimeout(async () => {
    let warnings = [];
    if (state.doc.keyframes.length) {
      try { warnings = (await postJson("/api/keyframes/check", keyframeFile(state.doc.keyframes, state.doc.length))).implausible; }
      catch (error) { warnings = [{ message: error.message, frame: null }]; }
    }
    if (stamp !== checkedStamp) return;  // the keys changed meanwhile: that check is on its way
    state.keyWarnings = warnings;
    $("key-warnings").replaceChildren(...warnings.map((warning) => {
      const item = Object.assign(document.createElement("li"), { textContent: `⚠ ${warning.message}` });
      if (warning.frame !== null) item.onclick = () => { setPlaying(false); setFrame(warning.frame); };
      return item;
    }));
  }, 300);
}

function refresh() {
  saveDoc();
  checkKeysSoon();
  const frames = state.doc.length;
  state.frame = Math.max(0, Math.min(state.frame, frames - 1));
  if (document.activeElement !== $("length")) $("length").value = String(frames);
  const lock = state.doc.lock;
  if (document.activeElement !== $("lock-from")) $("lock-from").value = String(lock ? lock[0] : 0);
  if (document.activeElement !== $("lock-to")) $("lock-to").value = String(lock ? lock[1] : 0);
  const timeline = $("timeline");
  timeline.max = String(frames - 1);
  timeline.value = String(state.frame);
  $("frame-label").textContent = `${state.frame} / ${frames - 1}`;
  const misses = missedJoints();
  // The keys' diamonds and list are built again only when the keys change, not for each frame played.
  const keysStamp = JSON.stringify([state.doc.keyframes, frames, misses]);
  const rebuild = keysStamp !== builtKeys;
  if (rebuild) keysTrack.render(state.doc.keyframes, frames, state.frame, new Set(misses.map((m) => m.frame)));
  else keysTrack.mark(state.frame);
  builtKeys = keysStamp;
  const band = $("lock-band");
  band.style.display = lock ? "block" : "none";
  if (lock) {
    const span = Math.max(1, frames - 1);
    band.style.left = `calc(8px + (100% - 16px) * ${lock[0] / span})`;
    band.style.width = `calc((100% - 16px) * ${(Math.min(lock[1], frames) - 1 - lock[0]) / span} + 4px)`;
  }
  drawEditWindows(frames);
  main.motion = displayed();
  main.ghosts = compareView.ghosts = state.doc.keyframes;
  main.frame = state.frame;
  main.lock = lock;
  main.selectedJoint = state.joint;
  main.posed = state.posed && state.posed.frame === state.frame ? state.posed.joints : null;
  main.missed = new Set(misses.map((m) => `${m.frame}:${m.joint}`));
  if (!state.result) {
    $("view-label").textContent = state.doc.keyframes.length
      ? `${state.doc.keyframes.length} key(s), no take yet: key more (K, or drag the clip's pose onto the dope sheet), then Generate`
      : "no motion yet: key poses from a library clip, load keyframes, or generate";
  }
  main.draw();
  for (const thumb of thumbnails) { thumb.frame = state.frame; thumb.ghosts = state.doc.keyframes; thumb.draw(); }
  if (state.clip) { preview.frame = state.sourceFrame; preview.draw(); }
  renderGraph();
  compareReadout();
  $("add-keyframe").textContent = `Put the clip's pose at frame ${state.frame}`;
  $("undo").disabled = !history.past.length;
  $("redo").disabled = !history.future.length;
  if (rebuild) renderKeyframeList();
  else for (const item of $("keyframe-list").children) item.classList.toggle("current", Number(item.dataset.frame) === state.frame);
  renderJointPanel();
}
let builtKeys = null;

let graphCache = null;
function renderGraph() {
  const motion = displayed();
  $("graph-row").classList.toggle("hidden", !motion);
  if (!motion) return;
  const kind = $("measure").value, measure = MEASURES[kind];
  // Measured again only when the take, the measure or (for the distances) the keys or the take compared
  // change, not per frame.
  const other = state.compare ? state.compare.motion : null;
  const stamp = kind === "error" ? JSON.stringify(state.doc.keyframes) : "";
  if (!graphCache || graphCache.motion !== motion || graphCache.kind !== kind || graphCache.stamp !== stamp
      || graphCache.other !== other) {
    graphCache = { motion, kind, stamp, other,
      values: perFrame(kind, motion, state.info.fps, state.doc.keyframes, state.skeleton.names, other) };
  }
  const values = graphCache.values;
  const color = kind === "error" ? "#ffb347" : kind === "difference" ? "#c9a8ff" : "#4fb3ff";
  const top = drawCurve($("graph"), values, state.frame, color, measure.floor);
  const now = values[Math.min(state.frame, values.length - 1)];
  $("graph-label").textContent = kind === "difference" && !other ? `${measure.label}: choose a take to compare`
    : top === null ? `${measure.label}: none in this take`
    : `${measure.label}: max ${top.toFixed(kind === "speed" ? 2 : 1)} ${measure.unit}` + (Number.isNaN(now) ? "" : ` · here ${now.toFixed(kind === "speed" ? 2 : 1)}`);
}

function renderKeyframeList() {
  const list = $("keyframe-list");
  list.replaceChildren();
  for (const key of state.doc.keyframes) {
    const item = document.createElement("li");
    item.classList.toggle("current", key.frame === state.frame);
    item.dataset.frame = String(key.frame);
    item.innerHTML = `<span class="frame">frame ${key.frame}</span><span class="what"></span>`;
    item.querySelector(".what").textContent = describeKey(key);
    const go = Object.assign(document.createElement("button"), { type: "button", textContent: "go", onclick: () => setFrame(key.frame) });
    const remove = Object.assign(document.createElement("button"), { type: "button", textContent: "✕", title: "delete" });
    remove.onclick = () => deleteKey(key.frame);
    item.append(go, remove);
    list.appendChild(item);
  }
}

function dropClipPose(event) {
  event.preventDefault();
  $("keys-track").classList.remove("drop");
  if (!state.clip) return;
  const names = tickedJoints();
  if (!names.length) { setStatus("tick at least one joint to key", true); return; }
  const frame = keysTrack.frameAt(event.clientX);
  state.frame = frame;
  putPose(frame, clipPose(), names, `clip frame ${state.sourceFrame}`);
}

function setFrame(frame) {
  state.frame = Math.max(0, Math.min(state.doc.length - 1, Math.round(frame)));
  refresh();
}

function stepKey(direction) {
  const frames = state.doc.keyframes.map((k) => k.frame);
  const next = direction > 0 ? frames.find((f) => f > state.frame) : frames.reverse().find((f) => f < state.frame);
  if (next !== undefined) setFrame(next);
}

function tick(now) {
  if (state.playing) {
    const frames = state.doc.length, fps = state.info ? state.info.fps : 20;
    const frame = (state.playFrom + Math.floor(((now - state.playStart) / 1000) * fps)) % frames;
    if (frame !== state.frame) { state.frame = frame; refresh(); }
    if (!displayed()) setPlaying(false);
  }
  requestAnimationFrame(tick);
}

function setPlaying(playing) {
  state.playing = playing && Boolean(displayed());
  state.playStart = performance.now();
  state.playFrom = state.frame;
  $("play").textContent = state.playing ? "❚❚" : "▶";
  $("play").setAttribute("aria-label", state.playing ? "pause" : "play");
}

// ------------------------------------------------------------------------------------- library
let library = { corpus: "building", corpus_seconds: 0, corpus_error: null, actions: [], clips: [] };
let libraryWaiting = false;
// The library answers at once: while the server builds the corpus it lists the uploads alone, and the
// page asks again (each answered when the build is over, or after a second) until the corpus is listed.
async function loadLibrary(selectId = null) {
  library = await api("/api/library");
  showLibrary();
  if (selectId) { $("library").value = selectId; await pickClip(selectId); }
  if (library.corpus === "building" && !libraryWaiting) {
    libraryWaiting = true;
    try {
      while (library.corpus === "building") { library = await api("/api/library?wait=1"); showLibrary(); }
    } finally { libraryWaiting = false; }
  }
}

// The lists are built again only when what they list changes: a poll while the corpus is built
// must not close a list the animator has open.
let libraryStamp = null, actionsStamp = null;
function showLibrary() {
  const action = $("library-action"), chosen = action.value, stamp = library.actions.join("\n");
  if (stamp !== actionsStamp) {
    action.replaceChildren(new Option("any action", ""), ...library.actions.map((name) => new Option(name.replaceAll("_", " "), name)));
    action.value = library.actions.includes(chosen) ? chosen : "";
    actionsStamp = stamp;
  }
  filterLibrary();
}

// The clips of the action chosen whose caption or actions hold every word typed (any order, any case).
function filterLibrary() {
  const words = $("library-filter").value.toLowerCase().split(/\s+/).filter(Boolean), action = $("library-action").value;
  const select = $("library"), picked = select.value, entries = library.clips;
  const shown = entries.filter((entry) => (!action || entry.actions.includes(action))
    && words.every((word) => `${entry.caption} ${entry.actions.join(" ").replaceAll("_", " ")}`.toLowerCase().includes(word)));
  const building = library.corpus === "building";
  const empty = building && !entries.length ? `— building the built-in corpus… ${Math.round(library.corpus_seconds)} s —`
    : shown.length ? "— pick a clip —" : "— no clip matches —";
  const stamp = shown.map((entry) => entry.id).join(" ");
  if (stamp !== libraryStamp || !select.options.length) {
    select.replaceChildren(new Option(empty, ""), ...shown.map((entry) =>
      new Option(`${entry.source === "upload" ? "⬆ " : ""}${entry.caption} (${entry.frames} f)`, entry.id)));
    if (shown.some((entry) => entry.id === picked)) select.value = picked;
    libraryStamp = stamp;
  } else select.options[0].textContent = empty;
  const count = words.length || action ? `${shown.length} of ${entries.length} clips` : `${entries.length} clips`;
  const corpus = building ? `building the built-in corpus… ${Math.round(library.corpus_seconds)} s (each clip listed as it is built; uploads work meanwhile)`
    : library.corpus === "failed" ? library.corpus_error : "";
  $("library-count").textContent = [count, corpus].filter(Boolean).join(" · ");
  $("library-count").classList.toggle("error", library.corpus === "failed");
}

async function pickClip(id) {
  if (!id) { state.clip = null; $("library-preview").classList.add("hidden"); refresh(); return; }
  const clip = await api(`/api/library/${id}`);
  state.clip = { ...clip, motion: { data: decodeArray(clip.joints), frames: clip.frames, color: "#b4c2d6" } };
  state.sourceFrame = 0;
  $("library-preview").classList.remove("hidden");
  $("source-frame").max = String(clip.frames - 1);
  $("source-frame").value = "0";
  $("source-frame-label").textContent = "0";
  preview.motion = state.clip.motion;
  preview.frameMotion(state.clip.motion);
  setStatus(`library: ${clip.caption} — scrub the clip, tick joints, then put its pose at a frame (or K)`);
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
  const started = performance.now();
  // The take shown stops playing while the job runs: drawing it took a third of a core in Chromium,
  // 15 % longer generations on two cores (docs/performance.md). The new take starts playing.
  const wasPlaying = state.playing;
  setPlaying(false);
  try {
    let job = await postJson(path, body);
    while (job.state === "queued" || job.state === "running") {
      setStatus(job.state === "queued" ? `${what}: waiting in the queue…` : `${what}: ${Math.round(job.progress * 100)}%`);
      $("progress-bar").style.width = `${job.progress * 100}%`;
      // Answered when the job finishes, or after a quarter of a second with its progress.
      job = await api(`/api/jobs/${job.id}?wait=0.25`);
    }
    if (job.state === "failed") throw new Error(job.error);
    $("progress-bar").style.width = "100%";
    await showResult(job.result_id);
    const seconds = (performance.now() - started) / 1000;
    document.body.dataset.lastJobSeconds = seconds.toFixed(3);
    setStatus(`${what}: done in ${seconds.toFixed(1)} s${state.result.edit ? ` — ${describeEdit(state.result.edit)}` : ""}`);
    await askAboutMisses();
  } catch (error) {
    setStatus(error.message, true);
    if (wasPlaying) setPlaying(true);
  } finally {
    $("generate").disabled = false; $("edit").disabled = false;
  }
}

async function generate() {
  if (Number($("length").value) !== state.doc.length && !(await requestLength(Number($("length").value)))) return;
  const length = state.doc.length;
  runJob("/api/generate", {
    text: $("prompt").value, length, samples: Number($("samples").value), seed: Number($("seed").value),
    steps: Number($("steps").value), keyframes: keyframeFile(state.doc.keyframes, length),
  }, "generating");
}

// What an edit kept and changed, in words (the status line and the take's title).
function describeEdit(plan) {
  const frames = (list) => list.join(", ");
  const kept = plan.kept_keys.length ? `kept the take's keys at ${frames(plan.kept_keys)}` : "kept no keys of the take";
  const dropped = plan.dropped_keys.length ? `, dropped those at ${frames(plan.dropped_keys)}` : "";
  const changed = plan.windows.length
    ? `changed frames ${plan.windows.map(([a, b]) => `${a}–${b - 1}`).join(", ")} only` : "changed nothing";
  const text = plan.text_range ? `, the new prompt over frames ${plan.text_range[0]}–${plan.text_range[1] - 1}` : "";
  return `${kept}${dropped}${text}; ${changed}`;
}

// An edit keeps the take's frames in the lock, so keys there cannot apply: they are shown and asked about.
// The take's own keys are kept unless removed from the timeline (those are dropped).
async function edit() {
  if (!state.result) return;
  const length = state.result.length, lock = state.doc.lock;
  const past = state.doc.keyframes.filter((key) => key.frame >= length);
  const locked = lock ? state.doc.keyframes.filter((key) => key.frame >= lock[0] && key.frame < lock[1]) : [];
  if (past.length || locked.length) {
    const items = [...past.map((key) => `frame ${key.frame} (past the take's ${length} frames): ${describeKey(key)}`),
      ...locked.map((key) => `frame ${key.frame} (inside the lock ${lock[0]}–${lock[1] - 1}): ${describeKey(key)}`)];
    const choice = await ask(`${items.length} key(s) cannot apply to this edit:`, items,
      [["without", "Edit without them (they stay in your keys)"], ["cancel", "Cancel"]]);
    if (choice !== "without") { setStatus("edit cancelled"); return; }
  }
  const textRange = promptRange(length);
  if (textRange === undefined) return;
  const used = state.doc.keyframes.filter((key) => !past.includes(key) && !locked.includes(key));
  const own = state.result.samples[state.selected].keyframes;
  const onTimeline = new Set(state.doc.keyframes.map((key) => key.frame));
  const dropKeys = ((own && own.keyframes) || []).map((key) => key.frame).filter((frame) => !onTimeline.has(frame));
  runJob("/api/edit", {
    result_id: state.result.id, sample: state.selected, text: $("prompt").value, steps: Number($("steps").value),
    keyframes: keyframeFile(used, length), locked: lock ? [lock] : [], window: Number($("edit-window").value),
    drop_keys: dropKeys, text_range: textRange,
  }, "editing");
}

// The frames [from, to) a changed prompt applies over: null (both fields empty) for the whole clip,
// undefined (said on the status line) when they are not a range of the take's frames.
function promptRange(length) {
  const from = $("text-from").value.trim(), to = $("text-to").value.trim();
  if (from === "" && to === "") return null;
  const a = from === "" ? 0 : Number(from), b = to === "" ? length : Number(to);
  if (!Number.isInteger(a) || !Number.isInteger(b) || a < 0 || b <= a || b > length) {
    setStatus(`the new prompt's frames ${from || 0} to ${to || length} are not a range of the take's ${length} frames`, true);
    return undefined;
  }
  return [a, b];
}

// ------------------------------------------------------------------------------------- takes
// Every generation and edit is a take, listed with what made it and kept in this browser across reloads;
// an edit starts from the take shown and never replaces it. Another take can be overlaid on the view.
const TAKES_KEY = "keytween-studio-takes", MAX_TAKES = 40;
const takeCache = new Map();  // result id → the result with decoded motions

async function fetchTake(id) {
  if (takeCache.has(id)) return takeCache.get(id);
  const result = await api(`/api/results/${id}`);
  result.samples.forEach((sample, i) => {
    sample.motion = { data: decodeArray(sample.joints), frames: sample.frames, color: COLORS[i % COLORS.length],
      contacts: sample.contacts ? decodeArray(sample.contacts) : null, headings: decodeArray(sample.headings_deg) };
  });
  takeCache.set(id, result);
  return result;
}

function takeLabel(result) {
  const number = state.takes.length + 1, settings = result.settings || {};
  const parent = result.parent && state.takes.find((take) => take.id === result.parent.result_id);
  const what = result.kind === "edit"
    ? `edit of ${parent ? `take ${parent.number}` : "a take"} (sample ${result.parent ? result.parent.sample : 0})`
      + (result.locked.length ? `, lock ${result.locked.map(([a, b]) => `${a}–${b - 1}`).join(", ")}` : "")
      + (result.edit ? `, ${describeEdit(result.edit)}` : "")
    : `${result.samples.length} sample(s), seed ${settings.seed}`;
  const keys = (result.keyframes.keyframes || []).length;
  return { number, title: `take ${number}: ${what} · ${settings.steps} steps · ${keys} key(s) · “${result.text || "no prompt"}”` };
}

function saveTakes() {
  localStorage.setItem(TAKES_KEY, JSON.stringify(state.takes.slice(-MAX_TAKES)));
}

function renderTakes() {
  $("takes").classList.toggle("hidden", !state.takes.length);
  const list = $("take-list"), compare = $("compare"), chosen = compare.value;
  list.replaceChildren(...state.takes.map((take) => {
    const button = Object.assign(document.createElement("button"), { type: "button", textContent: `take ${take.number}`, title: take.title });
    button.dataset.take = take.id;
    button.classList.toggle("selected", state.result !== null && state.result.id === take.id);
    button.onclick = () => showTake(take.id).catch((error) => setStatus(error.message, true));
    return button;
  }));
  compare.replaceChildren(new Option("— none —", ""), ...state.takes
    .filter((take) => !state.result || take.id !== state.result.id)
    .map((take) => new Option(`take ${take.number}`, take.id)));
  compare.value = [...compare.options].some((option) => option.value === chosen) ? chosen : "";
  if (compare.value !== chosen) applyCompare();  // the take compared is now the one shown
  const shown = state.result && state.takes.find((take) => take.id === state.result.id);
  $("take-title").textContent = shown ? shown.title : "";
}

// The take compared with the one shown (the select lists the others): overlaid as a second, translucent
// body at the same frame, or side by side in a second view that follows the first's camera.
async function applyCompare() {
  const id = $("compare").value, side = $("side-by-side").checked;
  const other = id ? await fetchTake(id) : null;
  if ($("compare").value !== id) return;  // chosen again meanwhile
  const take = other && state.takes.find((t) => t.id === id);
  // Which of its samples: chosen in the list beside it (shown when it has more than one).
  const pick = $("compare-sample"), count = other ? other.samples.length : 0;
  if (pick.options.length !== count || pick.dataset.take !== id) {
    const kept = pick.dataset.take === id ? Number(pick.value) : 0;
    pick.replaceChildren(...Array.from({ length: count }, (_, i) => new Option(`sample ${i}`, String(i))));
    pick.value = String(Math.min(kept, Math.max(0, count - 1)));
    pick.dataset.take = id;
  }
  pick.classList.toggle("hidden", count < 2);
  const index = other ? Number(pick.value) : 0, motion = other ? other.samples[index].motion : null;
  // The take shown against the one compared, frame by frame (largest joint distance, cm): an edit against
  // the take it started from reads 0 wherever the edit kept the frame.
  const shown = displayed();
  const apart = other && shown ? difference(shown, motion, state.skeleton.names) : null;
  state.compare = other ? { id, side, sample: index, motion, shown, apart } : null;
  main.overlay = other && !side ? motion : null;
  compareView.motion = motion;
  main.linked = other && side ? compareView : null;
  $("viewport-b").classList.toggle("hidden", !main.linked);
  document.querySelector(".viewport-wrap").classList.toggle("split", Boolean(main.linked));
  const label = $("compare-label");
  label.classList.toggle("hidden", !other);
  label.classList.toggle("side", Boolean(main.linked));
  label.dataset.base = take ? `${side ? "" : "violet: "}take ${take.number} (sample ${index}), same frame` : "";
  refresh();
}

// The compare label: the take compared and, at the frame shown, how far apart the two are (the largest
// joint distance), with the frames where they are the same and the largest distance over the take.
function compareReadout() {
  const label = $("compare-label"), compared = state.compare;
  if (!compared) { label.textContent = ""; return; }
  if (compared.shown !== displayed()) {  // another sample or take shown since: measured again
    compared.shown = displayed();
    compared.apart = compared.shown ? difference(compared.shown, compared.motion, state.skeleton.names) : null;
  }
  const apart = compared.apart;
  if (!apart) { label.textContent = label.dataset.base; return; }
  const measured = [...apart].filter((v) => !Number.isNaN(v));
  const same = measured.filter((v) => v < 0.01).length, worst = Math.max(0, ...measured);
  const worstFrame = [...apart].indexOf(worst), here = apart[Math.min(state.frame, apart.length - 1)];
  label.textContent = `${label.dataset.base} · ${Number.isNaN(here) ? "no frame here" : `${here.toFixed(1)} cm apart here`}`
    + ` · the same (< 0.01 cm) in ${same} of ${measured.length} frames, at most ${worst.toFixed(1)} cm (frame ${worstFrame})`;
  label.dataset.here = Number.isNaN(here) ? "" : here.toFixed(4);
}

function useTakeKeys() {
  const result = state.result;
  if (!result) return;
  const keys = (result.keyframes.keyframes || []).map((entry) => ({ frame: entry.frame, joints: entry.joints || {},
    ...(entry.facing_deg !== undefined ? { facing_deg: entry.facing_deg } : {}) }));
  const take = state.takes.find((t) => t.id === result.id);
  change(`the keys of take ${take ? take.number : ""} (${keys.length})`, (doc) => { doc.keyframes = keys; doc.length = result.length; doc.lock = null; });
}

async function showResult(id) {
  const result = await fetchTake(id);
  if (!state.takes.some((take) => take.id === id)) {
    state.takes.push({ id, ...takeLabel(result) });
    saveTakes();
  }
  await showTake(id);
}

async function showTake(id) {
  const result = await fetchTake(id);
  state.result = result;
  state.posed = null;
  $("edit-section").classList.remove("disabled");
  $("lock-to").max = $("lock-from").max = String(result.length);
  // The take's length becomes the motion being made; an edit's take brings back the lock it was made with
  // (the animator edits on from there), a lock drawn on another take does not carry over.
  const keptLock = result.kind === "edit" && result.locked.length ? result.locked[0] : null;
  if (result.length !== state.doc.length || JSON.stringify(state.doc.lock) !== JSON.stringify(keptLock)) {
    const note = keptLock ? `; the lock ${keptLock[0]}–${keptLock[1] - 1} kept` : state.doc.lock ? "; the lock cleared" : "";
    change(`showing a ${result.length}-frame take${note}`, (doc) => {
      doc.length = result.length;
      doc.lock = keptLock;
    });
  }
  const list = $("sample-list");
  list.replaceChildren();
  thumbnails = result.samples.map((sample, i) => {
    const box = document.createElement("div");
    box.className = "sample";
    const canvas = document.createElement("canvas");
    const label = Object.assign(document.createElement("span"), { textContent: `sample ${i}` });
    box.append(canvas, label);
    box.onclick = () => selectSample(i);
    list.appendChild(box);
    const viewer = new Viewer(canvas, state.skeleton, { contacts: false });
    viewer.motion = sample.motion; viewer.ghosts = state.doc.keyframes;
    viewer.frameMotion(sample.motion);
    return viewer;
  });
  $("samples-wrap").classList.remove("hidden");
  main.ghosts = state.doc.keyframes;
  main.frameMotion(result.samples[0].motion);
  state.frame = 0;
  renderTakes();
  selectSample(0);
  setPlaying(true);
}

async function restoreTakes() {
  let saved = [];
  try { saved = JSON.parse(localStorage.getItem(TAKES_KEY) || "[]"); } catch { saved = []; }
  // Takes whose results the server has deleted (age, quota) are left out.
  const kept = await Promise.all(saved.map((take) => api(`/api/results/${take.id}`).then(() => take, () => null)));
  state.takes = kept.filter(Boolean);
  saveTakes();
  renderTakes();
}

function figure(value, digits, unit) {
  return `<b>${Number(value).toFixed(digits)} ${unit}</b>`;
}

function selectSample(index) {
  state.selected = index;
  document.querySelectorAll(".sample").forEach((box, i) => box.classList.toggle("selected", i === index));
  const result = state.result, sample = result.samples[index];
  const base = `/api/results/${result.id}/files/`;
  $("dl-npz").href = base + `sample_${index}.npz`;
  $("dl-bvh").href = base + `sample_${index}.bvh`;
  $("dl-mp4").href = base + `sample_${index}.mp4`;
  $("dl-keyframes").href = base + "keyframes.json";
  const r = sample.report, parts = [];
  // The figures of the BVH the download holds (what an animator imports), beside the joints'.
  if (r.bvh_keyframe_error_max_cm !== undefined) parts.push(`keyframe error max ${figure(r.bvh_keyframe_error_max_cm, 2, "cm")} in the BVH (${figure(r.keyframe_error_max_cm, 2, "cm")} in the joints)`);
  if (r.bvh_facing_error_max_deg !== undefined) parts.push(`facing error max ${figure(r.bvh_facing_error_max_deg, 1, "°")} in the BVH`);
  else if (r.facing_error_max_deg !== undefined) parts.push(`facing error max ${figure(r.facing_error_max_deg, 1, "°")}`);
  if (r.bone_length_deviation_cm !== undefined) parts.push(`bones ±${figure(r.bone_length_deviation_cm, 2, "cm")}`);
  if (r.foot_glide_cm_per_s !== undefined) {
    parts.push(`toes on the floor glide ${figure(r.floor_glide_median_cm_per_s, 1, "cm/s")} median, ${figure(r.floor_glide_p90_cm_per_s, 1, "cm/s")} 90th percentile,`
      + ` longest slide ${figure(r.longest_foot_slide_cm, 1, "cm")}`);
  }
  if (r.feet_off_floor_pct !== undefined) parts.push(`feet off the floor ${figure(r.feet_off_floor_pct, 1, "%")}`);
  if (r.jitter_m_per_s3 !== undefined) parts.push(`jerk ${figure(r.jitter_m_per_s3, 0, "m/s³")}`);
  if (r.peak_joint_speed_m_per_s !== undefined) parts.push(`peak speed ${figure(r.peak_joint_speed_m_per_s, 1, "m/s")}`);
  if (r.floor_penetration_cm !== undefined && r.floor_penetration_cm > 0.05) parts.push(`feet ${figure(r.floor_penetration_cm, 1, "cm")} below the floor`);
  const warnings = (r.warnings || []).map((w) => `<div class="warning">⚠ ${escapeHtml(w)}</div>`).join("");
  // The interpolation floor (keytween.pipeline.floor): say when this sample is the interpolation of the keys.
  const check = (result.interpolation_floor || [])[index];
  const floor = !check || check.chosen !== "interpolation" ? ""
    : check.led  // keyed wrists led along the straight line between their keys
      ? `<div class="notice">${check.led.map(escapeHtml).join(" and ")} along the straight line between its keys: it met keys held out of a second pass more closely than the model</div>`
      : `<div class="notice">the interpolation of your keys, stepping where the model's take stood: it met keys held out of a second pass to ${figure(check.interpolation_cm, 1, "cm")}, the model to ${figure(check.model_cm, 1, "cm")}</div>`;
  $("report").innerHTML = `${result.kind === "edit" ? "edit · " : ""}sample ${index} · ${sample.frames} frames @ ${sample.fps} fps<br>`
    + parts.map((p) => `<span class="figure">${p}</span>`).join(" · ") + floor + warnings;
  $("view-label").textContent = `${result.kind}: “${result.text || "(no prompt)"}” — sample ${index} · left blue, right red, planted feet on the ground`;
  refresh();
}

// The keys a take cannot meet are marked red on the dope sheet, and asked about once.
async function askAboutMisses() {
  const misses = missedJoints();
  if (!misses.length) return;
  const describe = (m) => m.joint === "facing" ? `frame ${m.frame}: the facing, missed by ${(m.distance * 180 / Math.PI).toFixed(1)}°`
    : `frame ${m.frame}: ${m.joint}, missed by ${(100 * m.distance).toFixed(1)} cm${m.reason ? ` because ${m.reason}` : ""}`;
  const choice = await ask(`The skeleton cannot meet ${misses.length} keyed joint(s) of sample ${state.selected} (marked red):`,
    misses.map(describe), [["go", `Go to frame ${misses[0].frame}`], ["keep", "Keep the keys as they are"]]);
  if (choice === "go") { setPlaying(false); state.joint = misses[0].joint === "facing" ? "pelvis" : misses[0].joint; setFrame(misses[0].frame); }
}

// ------------------------------------------------------------------------------------- keyboard
function typing(target) {
  return target.tagName === "TEXTAREA" || target.tagName === "SELECT"
    || (target.tagName === "INPUT" && !["range", "checkbox", "button", "file"].includes(target.type));
}

function toggleHelp(show = $("help").classList.contains("hidden")) {
  $("help").classList.toggle("hidden", !show);
}

function onKey(event) {
  if (dialogClose) { if (event.key === "Escape") dialogClose(); return; }
  if (event.key === "Escape") { toggleHelp(false); if (typing(event.target)) event.target.blur(); return; }
  if (typing(event.target)) return;
  const ctrl = event.ctrlKey || event.metaKey, key = event.key;
  const actions = {
    " ": () => { if (event.target.tagName === "BUTTON") event.target.blur(); setPlaying(!state.playing); },
    ArrowLeft: () => { setPlaying(false); setFrame(state.frame - (event.shiftKey ? 10 : 1)); },
    ArrowRight: () => { setPlaying(false); setFrame(state.frame + (event.shiftKey ? 10 : 1)); },
    Home: () => { setPlaying(false); setFrame(0); },
    End: () => { setPlaying(false); setFrame(state.doc.length - 1); },
    ",": () => { setPlaying(false); stepKey(-1); },
    ".": () => { setPlaying(false); stepKey(1); },
    k: () => keySelection(),
    Delete: () => deleteKey(state.frame),
    Backspace: () => deleteKey(state.frame),
    "?": () => toggleHelp(),
  };
  const ctrlActions = {
    z: () => (event.shiftKey ? redo() : undo()),
    y: () => redo(),
    c: () => {
      const copied = keyAt(state.frame);
      if (!copied) { setStatus(`no key at frame ${state.frame} to copy`, true); return; }
      state.clipboard = JSON.parse(JSON.stringify(copied));
      setStatus(`copied the key at frame ${state.frame}`);
    },
    v: () => paste(),
  };
  const action = ctrl ? ctrlActions[key.toLowerCase()] : actions[key.length === 1 && key !== "?" ? key.toLowerCase() : key];
  if (!action || event.altKey) return;
  event.preventDefault();
  action();
}

// ------------------------------------------------------------------------------------- wiring
async function start() {
  state.info = await api("/api/info");
  const { limits, joint_names: names, parents, heading_weights: headingWeights } = state.info;
  state.skeleton = { names, parents, headingWeights };
  main = new Viewer($("viewport"), state.skeleton, { interactive: true, sides: true });
  main.onGround = onGround;
  main.groundDragWanted = () => $("drag-root").checked;
  main.onPick = selectJoint;
  main.onJointDrag = onJointDrag;
  main.onFacingDrag = onFacingDrag;
  $("viewport").addEventListener("pointerdown", () => {
    if (!displayed() && !$("drag-root").checked && main.pose().some((p) => !p)) {
      setStatus(state.doc.keyframes.length
        ? "dragging a joint needs a take: Generate one (or key the full body from a library clip), then drag its joints"
        : "nothing to drag yet: Generate a take (or key poses from a library clip), then drag its joints");
    }
  });
  preview = new Viewer($("library-canvas"), state.skeleton, { sides: true });
  compareView = new Viewer($("viewport-b"), state.skeleton, { sides: true });
  keysTrack = new KeysTrack($("keys-track"), { onGo: (frame) => { setPlaying(false); setFrame(frame); }, onRetime: retime });
  window.studio = { state, main, compareView, history };  // for the browser tests and the console
  $("length").max = String(limits.max_frames);
  state.doc.length = Math.min(120, limits.max_frames);
  $("samples").max = String(limits.max_samples);
  $("steps").max = String(limits.max_steps);
  $("steps").value = String(state.info.defaults.steps);  // the CLI's, from the server (keytween.defaults)
  for (const name of names) {
    const label = document.createElement("label");
    label.innerHTML = `<input type="checkbox" value="${name}"> ${name}`;
    $("joints").appendChild(label);
  }
  tickJoints(["pelvis"]);
  const restored = restoreDoc();
  $("prompt").addEventListener("input", saveDoc);
  $("help-table").replaceChildren(...SHORTCUTS.map(([keys, what]) => {
    const row = document.createElement("tr");
    row.innerHTML = `<td><kbd></kbd></td><td></td>`;
    row.querySelector("kbd").textContent = keys;
    row.children[1].textContent = what;
    return row;
  }));
  $("pin-full").onclick = () => tickJoints(names);
  $("pin-root").onclick = () => tickJoints(["pelvis"]);
  $("pin-ends").onclick = () => tickJoints(ROOT_AND_ENDS);
  $("pin-none").onclick = () => tickJoints([]);
  $("add-keyframe").onclick = keyFromClip;
  $("clear-keyframes").onclick = () => { if (state.doc.keyframes.length) change("cleared the keys", (doc) => { doc.keyframes = []; }); };
  $("undo").onclick = undo;
  $("redo").onclick = redo;
  $("save-keyframes").onclick = saveKeyframes;
  $("load-keyframes").onchange = (event) => {
    const file = event.target.files[0];
    event.target.value = "";
    if (file) loadKeyframes(file);
  };
  $("library-filter").addEventListener("input", filterLibrary);
  $("library-action").onchange = (event) => { event.target.blur(); filterLibrary(); };
  // A select keeps the keyboard (its arrows change it): after a choice the shortcuts are the page's again.
  $("library").onchange = (event) => { event.target.blur(); pickClip(event.target.value).catch((error) => setStatus(error.message, true)); };
  $("upload").onchange = (event) => { if (event.target.files[0]) upload(event.target.files[0]); };
  $("source-frame").addEventListener("input", (event) => {
    state.sourceFrame = Number(event.target.value);
    $("source-frame-label").textContent = event.target.value;
    refresh();
  });
  $("library-canvas").addEventListener("dragstart", (event) => event.dataTransfer.setData("text/plain", "keytween-clip-pose"));
  $("keys-track").addEventListener("dragover", (event) => { event.preventDefault(); $("keys-track").classList.add("drop"); });
  $("keys-track").addEventListener("dragleave", () => $("keys-track").classList.remove("drop"));
  $("keys-track").addEventListener("drop", dropClipPose);
  $("compare").onchange = (event) => { event.target.blur(); applyCompare().catch((error) => setStatus(error.message, true)); };
  $("side-by-side").onchange = () => applyCompare().catch((error) => setStatus(error.message, true));
  $("compare-sample").onchange = (event) => { event.target.blur(); applyCompare().catch((error) => setStatus(error.message, true)); };
  $("take-keys").onclick = useTakeKeys;
  $("measure").onchange = (event) => { event.target.blur(); refresh(); };
  $("volume").onchange = (event) => { main.volume = compareView.volume = event.target.checked; refresh(); };
  for (const [id, what] of [["dl-npz", "NPZ"], ["dl-bvh", "BVH"], ["dl-mp4", "MP4 (made now, the first time)"], ["dl-keyframes", "keyframes"]]) {
    $(id).addEventListener("click", () => setStatus(`downloading sample ${state.selected}'s ${what}: the figures beside it are the file's`));
  }
  $("generate").onclick = generate;
  $("edit").onclick = edit;
  $("play").onclick = () => setPlaying(!state.playing);
  $("help-button").onclick = () => toggleHelp();
  $("help").onclick = () => toggleHelp(false);
  $("timeline").addEventListener("input", (event) => { setPlaying(false); setFrame(Number(event.target.value)); });
  $("length").addEventListener("change", () => requestLength(Number($("length").value)));
  $("lock-from").addEventListener("change", setLock);
  $("lock-to").addEventListener("change", setLock);
  for (const axis of ["x", "y", "z"]) $(`joint-${axis}`).addEventListener("change", setJointValue);
  $("joint-pin").addEventListener("change", (event) => setJointPinned(event.target.checked));
  $("facing").addEventListener("change", setFacing);
  $("drag-root").addEventListener("change", (event) => $("viewport").classList.toggle("dragging-root", event.target.checked));
  document.addEventListener("keydown", onKey);
  window.addEventListener("resize", refresh);
  refresh();
  requestAnimationFrame(tick);
  await restoreTakes();
  setStatus(restored ? `ready: ${restored} key(s) of the last session restored (undo history starts here)` : "ready");
  await loadLibrary();
}

start().catch((error) => setStatus(error.message, true));
