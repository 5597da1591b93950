// keytween studio: undo and redo over snapshots of what the animator authors (keys, lock, length).
"use strict";

const LIMIT = 200;

export class History {
  constructor() { this.past = []; this.future = []; }

  // Remember `snapshot` (the state before a change) under a label; a new change forgets what was undone.
  record(snapshot, label) {
    this.past.push({ snapshot: JSON.stringify(snapshot), label });
    if (this.past.length > LIMIT) this.past.shift();
    this.future = [];
  }

  // The state to go back to and the change undone, or null; `current` is kept for redo.
  undo(current) {
    const step = this.past.pop();
    if (!step) return null;
    this.future.push({ snapshot: JSON.stringify(current), label: step.label });
    return { snapshot: JSON.parse(step.snapshot), label: step.label };
  }

  redo(current) {
    const step = this.future.pop();
    if (!step) return null;
    this.past.push({ snapshot: JSON.stringify(current), label: step.label });
    return { snapshot: JSON.parse(step.snapshot), label: step.label };
  }
}
