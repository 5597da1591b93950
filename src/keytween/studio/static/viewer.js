// keytween studio: a small Canvas-2D 3D viewer of a skeleton, its keyframes and its foot contacts.
"use strict";

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => { const l = Math.hypot(...a) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };

// The MP4 preview's colours, lightened for a dark background: left blue, right red, the spine grey.
export const SIDE_COLORS = { left: "#5aa2ff", right: "#ff6b6b", centre: "#d8dde6" };
// A take overlaid on the one shown, to compare them.
export const OVERLAY_COLOR = "#c9a8ff";
// The joints of Motion.contacts' four columns: left ankle, left toe, right ankle, right toe.
const CONTACT_JOINTS = ["left_ankle", "left_foot", "right_ankle", "right_foot"];
const PICK_PIXELS = 14;
// The selected joint's axis handles: world directions, colours, length on the screen, how near to pick.
const AXES = { x: [1, 0, 0], y: [0, 1, 0], z: [0, 0, 1] };
const AXIS_COLORS = { x: "#ff6161", y: "#7be07b", z: "#6a9bff" };
const HANDLE_PIXELS = 55, HANDLE_PICK_PIXELS = 8;
// A drag with Ctrl held moves the joint this share of the pointer's way (fine placement).
const FINE_DRAG = 0.1;
// The root's facing handle: a knob on the ground this far (metres) in front of the selected root.
const FACING_METRES = 0.6, FACING_COLOR = "#ffd36b";
// Radii (metres) of the capsules of the volume view, by the joint a bone ends at (its side left out).
const CAPSULE_RADII = { hip: 0.075, knee: 0.07, ankle: 0.05, foot: 0.04, spine1: 0.11, spine2: 0.11, spine3: 0.11,
  neck: 0.05, head: 0.05, collar: 0.055, shoulder: 0.05, elbow: 0.042, wrist: 0.034 };

// A motion shown in a viewer: {data: Float32Array (frames*22*3), frames, color, contacts?: Float32Array (frames*4),
// headings?: Float32Array (frames) of degrees, the server's (SampleOut.headings_deg)}.
export function jointAt(motion, frame, joint) {
  const i = (Math.max(0, Math.min(frame, motion.frames - 1)) * 22 + joint) * 3;
  return [motion.data[i], motion.data[i + 1], motion.data[i + 2]];
}

// The heading (degrees: 0 faces +Z, 90 faces +X) of a pose (22 points) by keytween.geometry's one rule, given
// as its joint weights (/api/info's heading_weights): across = the weighted sum of the joints, forward = up x
// across. Null where a weighted joint is missing.
export function headingOf(pose, weights) {
  const across = [0, 0, 0];
  for (let j = 0; j < weights.length; j++) {
    if (!weights[j]) continue;
    if (!pose[j]) return null;
    for (let d = 0; d < 3; d++) across[d] += weights[j] * pose[j][d];
  }
  return (Math.atan2(across[2], -across[0]) * 180) / Math.PI;
}

export function sideOf(name) {
  return name.startsWith("left_") ? "left" : name.startsWith("right_") ? "right" : "centre";
}

export class Viewer {
  // skeleton: {names, parents}; options.sides: colour bones by side (else by the motion's colour);
  // options.contacts: draw the planted feet.
  constructor(canvas, skeleton, { interactive = false, sides = false, contacts = true } = {}) {
    this.canvas = canvas;
    this.interactive = interactive;
    this.ctx = canvas.getContext("2d");
    this.skeleton = skeleton;
    this.sides = sides;
    this.contacts = contacts;
    this.yaw = 0.7; this.pitch = 0.38; this.distance = 6; this.target = [0, 0.8, 0];
    this.motion = null; this.ghosts = []; this.frame = 0; this.lock = null;
    this.selectedJoint = null; this.missed = new Set();  // "frame:joint" of keys the skeleton cannot meet
    this.onGround = null;  // (point, phase) while dragging on the ground; set to enable it
    this.onPick = null;    // (joint name) when a joint is clicked
    this.onJointDrag = null;  // (joint name, phase, point) while a joint is dragged; false at "start" refuses
    this.onFacingDrag = null;  // (degrees, phase) while the selected root's facing handle is dragged
    this.volume = false;   // draw the body as capsules instead of sticks
    this.overlay = null;   // another motion drawn thin and translucent at the same frame (a take to compare)
    this.posed = null;     // a pose (22 points) to draw over the rest, e.g. the IK's while a joint is dragged
    this.dragTarget = null;  // where the dragged joint is asked to go
    this.linked = null;    // a viewer drawn with this one's camera and frame after each draw (side by side)
    if (interactive) this.listen();
  }

  listen() {
    // A press on a joint drags it (onJointDrag) or, without moving, selects it (onPick); elsewhere it orbits,
    // or moves the root on the ground while groundDragWanted().
    let last = null, start = null, groundDrag = false, joint = null, facing = false;
    const local = (event) => {
      const rect = this.canvas.getBoundingClientRect();
      return [event.clientX - rect.left, event.clientY - rect.top];
    };
    this.canvas.addEventListener("pointerdown", (event) => {
      this.canvas.setPointerCapture(event.pointerId);
      last = start = [event.clientX, event.clientY];
      groundDrag = this.onGround !== null && this.groundDragWanted();
      if (groundDrag) { this.groundEvent(event, "start"); return; }
      const [x, y] = local(event), picked = this.pick(x, y), handle = this.pickHandle(x, y), knob = this.facingHandle();
      facing = Boolean(knob && this.onFacingDrag && Math.hypot(x - knob.to[0], y - knob.to[1]) < HANDLE_PICK_PIXELS + 2);
      if (facing) { this.facingEvent(event, "start"); return; }
      if (handle && (picked === null || handle.distance < picked.distance)) {
        joint = { name: this.selectedJoint, origin: this.pose()[this.skeleton.names.indexOf(this.selectedJoint)], axis: handle.axis, started: false };
      } else {
        joint = picked === null ? null : { name: this.skeleton.names[picked.joint], origin: this.pose()[picked.joint], axis: null, started: false };
      }
      if (joint) joint.pressed = [x, y];
    });
    this.canvas.addEventListener("pointermove", (event) => {
      if (last === null) return;
      if (groundDrag) { this.groundEvent(event, "move"); return; }
      if (facing) { this.facingEvent(event, "move"); return; }
      if (joint) {
        if (!joint.started && Math.hypot(event.clientX - start[0], event.clientY - start[1]) < 4) return;
        const point = this.fineDragPoint(joint, local(event), event);
        if (!joint.started) {
          joint.started = true;
          if (!this.onJointDrag || this.onJointDrag(joint.name, "start", point) === false) { joint = null; return; }
        }
        if (point) this.onJointDrag(joint.name, "move", point);
        return;
      }
      this.yaw -= (event.clientX - last[0]) * 0.008;
      this.pitch = Math.min(1.45, Math.max(0.03, this.pitch + (event.clientY - last[1]) * 0.006));
      last = [event.clientX, event.clientY];
      this.draw();
    });
    const end = (event) => {
      if (last === null) return;
      if (groundDrag) this.groundEvent(event, "end");
      else if (facing) this.facingEvent(event, "end");
      else if (joint && joint.started) this.onJointDrag(joint.name, "end", this.fineDragPoint(joint, local(event), event));
      else if (joint && this.onPick) this.onPick(joint.name);
      last = null; groundDrag = false; joint = null; facing = false;
    };
    this.canvas.addEventListener("pointerup", end);
    this.canvas.addEventListener("pointercancel", end);
    this.canvas.addEventListener("wheel", (event) => {
      event.preventDefault();
      this.distance = Math.min(40, Math.max(1.2, this.distance * Math.exp(event.deltaY * 0.0012)));
      this.draw();
    }, { passive: false });
  }

  // Where a joint dragged from `origin` goes for a canvas point (CSS pixels): on the plane through origin
  // that faces the camera (the view-aligned handle: the joint itself); along one axis through origin
  // for an axis handle ("x", "y", "z"), or "y" with Shift (its height only); with Alt, on the level plane
  // through origin (the ground's directions only). Null when the ray misses.
  dragPoint(x, y, origin, event, axis = null) {
    const { eye, forward, right, up } = this.basis();
    const width = this.canvas.clientWidth, height = this.canvas.clientHeight, focal = 0.9 * Math.min(width, height);
    const a = (x - width / 2) / focal, b = -(y - height / 2) / focal;
    const ray = [forward[0] + a * right[0] + b * up[0], forward[1] + a * right[1] + b * up[1], forward[2] + a * right[2] + b * up[2]];
    const at = (t) => (t > 0 ? [eye[0] + t * ray[0], eye[1] + t * ray[1], eye[2] + t * ray[2]] : null);
    const along = axis || (event.shiftKey ? "y" : null);
    if (along) {
      // The point of the line origin + t u nearest to the ray.
      const u = AXES[along], w = sub(eye, origin), d = dot(ray, ray), e = dot(ray, u), f = dot(ray, w), g = dot(u, w);
      const denominator = d - e * e;
      if (Math.abs(denominator) < 1e-9) return null;
      const t = (d * g - e * f) / denominator;
      return [origin[0] + t * u[0], origin[1] + t * u[1], origin[2] + t * u[2]];
    }
    if (event.altKey) return Math.abs(ray[1]) < 1e-6 ? null : at((origin[1] - eye[1]) / ray[1]);
    return at(dot(sub(origin, eye), forward) / dot(ray, forward));
  }

  // Where a dragged joint goes: dragPoint's; with Ctrl (fine), its origin moved a tenth of the way the
  // pointer's own point has moved since the press, so a far view still places a joint to the millimetre.
  fineDragPoint(joint, [x, y], event) {
    const point = this.dragPoint(x, y, joint.origin, event, joint.axis);
    if (!event.ctrlKey || !point) return point;
    const pressed = this.dragPoint(...joint.pressed, joint.origin, event, joint.axis);
    return pressed ? joint.origin.map((value, i) => value + FINE_DRAG * (point[i] - pressed[i])) : point;
  }

  // How far (metres) a joint at `point` moves for a pixel of the pointer on the plane facing the camera.
  metresPerPixel(point) {
    const { project, focal } = this.projector(this.canvas.clientWidth, this.canvas.clientHeight);
    const q = point && project(point);
    return q ? q[2] / focal : null;
  }

  // The selected joint's axis handles: for each axis, the canvas points (CSS pixels) of the joint and of
  // the arrow's tip, HANDLE_PIXELS away along that world axis. Empty when no joint is selected or shown.
  handles() {
    if (!this.interactive || this.selectedJoint === null) return [];
    const p = this.pose()[this.skeleton.names.indexOf(this.selectedJoint)];
    const { project, focal } = this.projector(this.canvas.clientWidth, this.canvas.clientHeight);
    const q = p && project(p);
    if (!q) return [];
    const length = (HANDLE_PIXELS * q[2]) / focal;
    return Object.entries(AXES).flatMap(([axis, u]) => {
      const tip = project([p[0] + length * u[0], p[1] + length * u[1], p[2] + length * u[2]]);
      return tip ? [{ axis, from: q, to: tip }] : [];
    });
  }

  // The axis handle under a canvas point: {axis, distance} (pixels from its arrow, the part beyond the
  // joint's own circle), or null.
  pickHandle(x, y) {
    let best = null;
    for (const { axis, from, to } of this.handles()) {
      const dx = to[0] - from[0], dy = to[1] - from[1], span = Math.hypot(dx, dy);
      if (span < 12) continue;  // seen end-on: that axis cannot be dragged from here
      const t = Math.max(10 / span, Math.min(1, ((x - from[0]) * dx + (y - from[1]) * dy) / (span * span)));
      const distance = Math.hypot(x - from[0] - t * dx, y - from[1] - t * dy);
      if (distance < HANDLE_PICK_PIXELS && (!best || distance < best.distance)) best = { axis, distance };
    }
    return best;
  }

  // Where an axis handle's tip is drawn (CSS pixels), for tests and tools.
  handlePosition(axis) {
    const handle = this.handles().find((h) => h.axis === axis);
    return handle ? { x: handle.to[0], y: handle.to[1], fromX: handle.from[0], fromY: handle.from[1] } : null;
  }

  // The heading (degrees) of the pose shown: the take's own (the server's, by keytween.geometry's rule) where
  // the key at this frame pins none of the joints the rule weighs; else the rule (skeleton.headingWeights)
  // on the pose as the browser holds it, the key's joints over the take's. Null where the pose lacks them.
  poseHeading() {
    const names = this.skeleton.names, weights = this.skeleton.headingWeights;
    const key = this.ghosts.find((g) => g.frame === this.frame);
    const own = !key || weights.every((weight, j) => !weight || !key.joints[names[j]]);
    if (own && this.motion && this.motion.headings) return this.motion.headings[Math.max(0, Math.min(this.frame, this.motion.frames - 1))];
    return headingOf(this.pose(), weights);
  }

  // The selected root's facing handle: {from, to} canvas points (CSS pixels) of the ground under the
  // root and of the knob FACING_METRES in front of it, and its heading (degrees: 0 faces +Z, 90 faces
  // +X), the key's facing at this frame or else the pose's (poseHeading). Null unless the root is selected.
  facingHandle() {
    if (!this.interactive || this.selectedJoint !== "pelvis") return null;
    const root = this.pose()[0], key = this.ghosts.find((g) => g.frame === this.frame);
    const degrees = key && key.facing_deg !== undefined ? key.facing_deg : this.poseHeading();
    if (!root || degrees === null) return null;
    const a = (degrees * Math.PI) / 180;
    const { project } = this.projector(this.canvas.clientWidth, this.canvas.clientHeight);
    const from = project([root[0], 0.01, root[2]]);
    const to = project([root[0] + FACING_METRES * Math.sin(a), 0.01, root[2] + FACING_METRES * Math.cos(a)]);
    return from && to ? { from, to, degrees } : null;
  }

  // Where the facing handle's knob is drawn (CSS pixels), for tests and tools.
  facingHandlePosition() {
    const handle = this.facingHandle();
    return handle ? { x: handle.to[0], y: handle.to[1], fromX: handle.from[0], fromY: handle.from[1], degrees: handle.degrees } : null;
  }

  // The facing handle dragged: the heading (whole degrees) from the root to the ground under the
  // pointer, null where the pointer is off the ground or on the root.
  facingEvent(event, phase) {
    const rect = this.canvas.getBoundingClientRect();
    const point = this.unprojectGround(event.clientX - rect.left, event.clientY - rect.top, rect.width, rect.height);
    const root = this.pose()[0], off = !point || !root || Math.hypot(point[0] - root[0], point[2] - root[2]) < 1e-3;
    this.onFacingDrag(off ? null : Math.round((Math.atan2(point[0] - root[0], point[2] - root[2]) * 180) / Math.PI), phase);
  }

  groundDragWanted() { return false; }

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

  projector(width, height) {
    const { eye, forward, right, up } = this.basis();
    const focal = 0.9 * Math.min(width, height);
    const project = (p) => {
      const v = sub(p, eye), z = dot(v, forward);
      if (z < 0.05) return null;
      return [width / 2 + (dot(v, right) * focal) / z, height / 2 - (dot(v, up) * focal) / z, z];
    };
    return { project, focal };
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

  // The pose the viewer shows at its frame: the motion's, with the key's pinned joints over it.
  pose() {
    const names = this.skeleton.names, key = this.ghosts.find((g) => g.frame === this.frame);
    return names.map((name, j) => (key && key.joints[name]) || (this.motion ? jointAt(this.motion, this.frame, j) : null));
  }

  // The joint drawn nearest to a canvas point (CSS pixels): {joint, distance}, or null when none is
  // within PICK_PIXELS.
  pick(x, y) {
    const { project } = this.projector(this.canvas.clientWidth, this.canvas.clientHeight);
    let best = null;
    this.pose().forEach((p, j) => {
      const q = p && project(p);
      if (!q) return;
      const distance = Math.hypot(q[0] - x, q[1] - y);
      if (distance < (best ? best.distance : PICK_PIXELS)) best = { joint: j, distance };
    });
    return best;
  }

  // Where a joint is drawn (CSS pixels), for tests and tools.
  screenPosition(name) {
    const p = this.pose()[this.skeleton.names.indexOf(name)];
    const q = p && this.projector(this.canvas.clientWidth, this.canvas.clientHeight).project(p);
    return q ? { x: q[0], y: q[1] } : null;
  }

  frameMotion(motion) {
    // Aim at the middle of the root path and back off far enough to see all of it.
    let minX = Infinity, maxX = -Infinity, minZ = Infinity, maxZ = -Infinity;
    const points = [];
    if (motion) for (let f = 0; f < motion.frames; f++) points.push(jointAt(motion, f, 0));
    for (const ghost of this.ghosts) for (const p of Object.values(ghost.joints)) points.push(p);
    if (!points.length) points.push([0, 0, 0]);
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
    const { project, focal } = this.projector(width, height);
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
    const ring = (p, radius) => {  // a disc lying on the ground (radius in metres), foreshortened by the pitch
      const q = project([p[0], 0.003, p[2]]);
      if (!q) return;
      const r = (radius * focal) / q[2];
      ctx.beginPath(); ctx.ellipse(q[0], q[1], r, Math.max(0.5, r * Math.sin(this.pitch)), 0, 0, 2 * Math.PI); ctx.fill();
    };
    this.drawGrid(line);
    const { names, parents } = this.skeleton;
    // Keyframe ghosts: translucent poses (full body) or pinned joints with a stem to the ground; missed ones red.
    for (const ghost of this.ghosts) {
      const current = ghost.frame === this.frame;
      const alpha = current ? 0.85 : 0.38;
      ctx.strokeStyle = `rgba(255,179,71,${alpha})`; ctx.fillStyle = `rgba(255,179,71,${alpha})`;
      ctx.lineWidth = current ? 3 : 2;
      for (let j = 1; j < parents.length; j++) {
        const a = ghost.joints[names[j]], b = ghost.joints[names[parents[j]]];
        if (a && b) line(a, b);
      }
      for (const [name, p] of Object.entries(ghost.joints)) {
        ctx.fillStyle = this.missed.has(`${ghost.frame}:${name}`) ? "#ff4d4d" : `rgba(255,179,71,${alpha})`;
        dotAt(p, current ? 4.5 : 3.5);
      }
      const root = ghost.joints.pelvis;
      if (root) { ctx.setLineDash([4, 4]); ctx.lineWidth = 1; line(root, [root[0], 0, root[2]]); ctx.setLineDash([]); }
      if (root && ghost.facing_deg !== undefined) {  // the facing: an arrow on the ground from under the root
        const a = (ghost.facing_deg * Math.PI) / 180;
        ctx.strokeStyle = `rgba(255,179,71,${alpha})`; ctx.lineWidth = 2;
        line([root[0], 0.01, root[2]], [root[0] + 0.45 * Math.sin(a), 0.01, root[2] + 0.45 * Math.cos(a)]);
      }
    }
    const motion = this.motion, frame = motion ? Math.min(this.frame, motion.frames - 1) : 0;
    if (motion) {
      // Trajectory trace: the root's path on the ground, brighter up to the current frame; locked frames purple.
      ctx.lineWidth = 2;
      for (let f = 1; f < motion.frames; f++) {
        const a = jointAt(motion, f - 1, 0), b = jointAt(motion, f, 0);
        const locked = this.lock && f - 1 >= this.lock[0] && f <= this.lock[1] - 1;
        ctx.strokeStyle = locked ? "rgba(160,130,255,0.9)" : f <= frame ? "rgba(79,179,255,0.85)" : "rgba(79,179,255,0.3)";
        line([a[0], 0.002, a[2]], [b[0], 0.002, b[2]]);
      }
      this.drawContacts(motion, frame, ring);
      // Skeleton at the current frame, with its shadow.
      ctx.strokeStyle = "rgba(0,0,0,0.35)"; ctx.lineWidth = 3;
      for (let j = 1; j < parents.length; j++) {
        const a = jointAt(motion, frame, j), b = jointAt(motion, frame, parents[j]);
        line([a[0], 0, a[2]], [b[0], 0, b[2]]);
      }
      this.drawBody(motion, frame, project, focal, line, dotAt, this.sides ? null : motion.color);
    }
    if (this.overlay) {
      // Another take at the same frame: a second body, translucent and in one colour, with its root path.
      const other = this.overlay, f = Math.min(this.frame, other.frames - 1);
      ctx.globalAlpha = 0.5;
      ctx.strokeStyle = OVERLAY_COLOR; ctx.lineWidth = 1;
      for (let g = 1; g < other.frames; g++) {
        const a = jointAt(other, g - 1, 0), b = jointAt(other, g, 0);
        line([a[0], 0.002, a[2]], [b[0], 0.002, b[2]]);
      }
      this.drawBody(other, f, project, focal, line, dotAt, OVERLAY_COLOR);
      ctx.globalAlpha = 1;
    }
    if (this.posed) {
      ctx.strokeStyle = "rgba(255,255,255,0.9)"; ctx.lineWidth = 2;
      for (let j = 1; j < parents.length; j++) line(this.posed[j], this.posed[parents[j]]);
    }
    if (this.dragTarget) {
      const q = project(this.dragTarget);
      if (q) { ctx.strokeStyle = "#ffb347"; ctx.lineWidth = 2; ctx.strokeRect(q[0] - 6, q[1] - 6, 12, 12); }
    }
    if (this.linked) {  // a viewer beside this one (side by side): same camera, same frame
      Object.assign(this.linked, { yaw: this.yaw, pitch: this.pitch, distance: this.distance, target: this.target, frame: this.frame });
      this.linked.draw();
    }
    if (this.selectedJoint !== null) {
      // The selected joint: its circle (drag it: in the plane facing the camera) and its X/Y/Z arrows.
      const p = this.pose()[names.indexOf(this.selectedJoint)], q = p && project(p);
      if (q) { ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(q[0], q[1], 8, 0, 2 * Math.PI); ctx.stroke(); }
      const knob = this.facingHandle();
      if (knob) {  // the root's facing: a dashed line on the ground to a knob to drag round
        ctx.strokeStyle = ctx.fillStyle = FACING_COLOR; ctx.lineWidth = 2; ctx.setLineDash([5, 4]);
        ctx.beginPath(); ctx.moveTo(knob.from[0], knob.from[1]); ctx.lineTo(knob.to[0], knob.to[1]); ctx.stroke();
        ctx.setLineDash([]);
        ctx.beginPath(); ctx.arc(knob.to[0], knob.to[1], 6, 0, 2 * Math.PI); ctx.fill();
        ctx.font = "11px sans-serif";
        ctx.fillText("facing", knob.to[0] + 9, knob.to[1] + 4);
      }
      ctx.lineWidth = 2.5;
      for (const { axis, from, to } of this.handles()) {
        const span = Math.hypot(to[0] - from[0], to[1] - from[1]);
        if (span < 12) continue;
        const ux = (to[0] - from[0]) / span, uy = (to[1] - from[1]) / span;
        ctx.strokeStyle = ctx.fillStyle = AXIS_COLORS[axis];
        ctx.beginPath(); ctx.moveTo(from[0] + 10 * ux, from[1] + 10 * uy); ctx.lineTo(to[0], to[1]); ctx.stroke();
        ctx.beginPath();  // the arrowhead
        ctx.moveTo(to[0] + 7 * ux, to[1] + 7 * uy);
        ctx.lineTo(to[0] - 4 * uy, to[1] + 4 * ux); ctx.lineTo(to[0] + 4 * uy, to[1] - 4 * ux);
        ctx.fill();
        ctx.font = "11px sans-serif";
        ctx.fillText(axis.toUpperCase(), to[0] + 10 * ux - 3, to[1] + 10 * uy + 4);
      }
    }
  }

  // One body at a frame: sticks (or capsules with volume), joints and head; in the side colours when
  // color is null, else in that colour.
  drawBody(motion, frame, project, focal, line, dotAt, color) {
    const ctx = this.ctx, { names, parents } = this.skeleton;
    ctx.lineCap = "round";
    if (this.volume) this.drawCapsules(motion, frame, project, focal, color);
    ctx.lineWidth = this.volume ? 1.2 : 3.2;
    for (let j = 1; j < parents.length; j++) {
      ctx.strokeStyle = color || SIDE_COLORS[sideOf(names[j])];
      line(jointAt(motion, frame, j), jointAt(motion, frame, parents[j]));
    }
    ctx.fillStyle = "#ffffff";
    for (let j = 0; j < parents.length; j++) dotAt(jointAt(motion, frame, j), 2.2);
    const head = project(jointAt(motion, frame, names.indexOf("head")));
    ctx.strokeStyle = color || SIDE_COLORS.centre;
    if (head && !this.volume) { ctx.beginPath(); ctx.arc(head[0], head[1], Math.max(3, (0.1 * focal) / head[2]), 0, 2 * Math.PI); ctx.stroke(); }
  }

  // The body as capsules (a thick round-capped line a bone, as wide as its radius at its depth), the far
  // ones first so that the near ones cover them; the head a disc.
  drawCapsules(motion, frame, project, focal, color = null) {
    const ctx = this.ctx, { names, parents } = this.skeleton, bones = [];
    for (let j = 1; j < parents.length; j++) {
      const a = project(jointAt(motion, frame, j)), b = project(jointAt(motion, frame, parents[j]));
      if (a && b) bones.push({ j, a, b, depth: (a[2] + b[2]) / 2 });
    }
    const head = project(jointAt(motion, frame, names.indexOf("head")));
    if (head) bones.push({ j: -1, a: head, b: head, depth: head[2] });
    bones.sort((p, q) => q.depth - p.depth);
    for (const { j, a, b, depth } of bones) {
      const name = j < 0 ? "head" : names[j], side = sideOf(name);
      const radius = j < 0 ? 0.1 : CAPSULE_RADII[name.replace(/^(left|right)_/, "")] || 0.05;
      ctx.strokeStyle = color || (side === "left" ? "#3d6fb0" : side === "right" ? "#b04a4a" : "#7d8591");
      ctx.lineWidth = Math.max(2, (2 * radius * focal) / depth);
      ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0] + 0.01, b[1]); ctx.stroke();
    }
  }

  drawGrid(line) {
    // Ground grid, 0.5 m cells around the target; the X axis red, the Z axis blue.
    const ctx = this.ctx, cx = Math.round(this.target[0]), cz = Math.round(this.target[2]), span = 6;
    ctx.lineWidth = 1;
    for (let i = -span; i <= span; i += 0.5) {
      ctx.strokeStyle = i % 1 === 0 ? "rgba(150,165,185,0.22)" : "rgba(150,165,185,0.09)";
      line([cx + i, 0, cz - span], [cx + i, 0, cz + span]);
      line([cx - span, 0, cz + i], [cx + span, 0, cz + i]);
    }
    ctx.strokeStyle = "rgba(255,90,90,0.45)"; line([cx - span, 0, 0], [cx + span, 0, 0]);
    ctx.strokeStyle = "rgba(90,140,255,0.45)"; line([0, 0, cz - span], [0, 0, cz + span]);
  }

  drawContacts(motion, frame, ring) {
    // Every planted foot position faintly (the footprints), the ones planted now bright, in the foot's side colour.
    if (!motion.contacts || !this.contacts) return;
    const ctx = this.ctx, names = this.skeleton.names;
    CONTACT_JOINTS.forEach((name, c) => {
      const joint = names.indexOf(name), side = sideOf(name);
      for (let f = 0; f < motion.frames; f++) {
        if (!motion.contacts[f * 4 + c]) continue;
        const now = f === frame;
        ctx.fillStyle = side === "left" ? `rgba(90,162,255,${now ? 0.9 : 0.12})` : `rgba(255,107,107,${now ? 0.9 : 0.12})`;
        if (now || f % 2 === 0) ring(jointAt(motion, f, joint), now ? 0.07 : 0.04);
      }
    });
  }
}
