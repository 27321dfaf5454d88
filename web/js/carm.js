// The C-arm the trainee moves (docs/web.md, "C-arm controls"): orbital and
// angular by dragging on the image, by the arrow keys or by two sliders, and
// the presets. While it moves, small previews come from
// GET /api/views/render.json (256^2); when it stops, the full image. Each
// image comes with its own P (render.json), and the caller swaps both in at
// once, so the tool is always drawn with the P of the image shown.
//
// Pure parts (limits, drag and key steps, the request coalescing) are
// exported for tests; CarmControl wires them to the DOM.

export const LIMITS = { orbital: [-90, 90], angular: [-45, 45] };
export const PREVIEW_SIDE = 256;
export const DRAG_DEG_PER_PX = 0.25;   // CSS px of the image: a 512 px drag turns 128 degrees
export const KEY_STEP_DEG = 1;         // arrow key; with Shift 5 degrees
export const SETTLE_MS = 350;          // no movement this long = the C-arm stopped: full image

const clamp = (x, [lo, hi]) => Math.min(hi, Math.max(lo, x));
const round1 = (x) => Math.round(x * 10) / 10;   // the server renders at 0.1 degree steps

/** Angles within the C-arm's travel, rounded as the server renders them. */
export function clampAngles({ orbital, angular }) {
  return { orbital: round1(clamp(orbital, LIMITS.orbital)), angular: round1(clamp(angular, LIMITS.angular)) };
}

/** Angles after dragging (dx, dy) CSS px from `start`: right = towards LAO, up = towards cranial. */
export function dragAngles(start, dx, dy, degPerPx = DRAG_DEG_PER_PX) {
  return clampAngles({ orbital: start.orbital + dx * degPerPx, angular: start.angular - dy * degPerPx });
}

/** Angles after an arrow key (null: not an arrow key). */
export function keyAngles(angles, key, shift = false) {
  const step = shift ? 5 * KEY_STEP_DEG : KEY_STEP_DEG;
  const d = { ArrowRight: [step, 0], ArrowLeft: [-step, 0], ArrowUp: [0, step], ArrowDown: [0, -step] }[key];
  if (!d) return null;
  return clampAngles({ orbital: angles.orbital + d[0], angular: angles.angular + d[1] });
}

/** The render.json URL of a position at `side`^2 (0: the server's full size). */
export function renderJsonUrl({ orbital, angular }, side = 0) {
  const size = side ? `&width=${side}&height=${side}` : '';
  return `/api/views/render.json?orbital=${orbital}&angular=${angular}${size}`;
}

/**
 * Latest-wins request coalescing: at most one request in flight; a position
 * asked for meanwhile replaces any earlier waiting one, so a fast drag never
 * queues stale renders (the server's render queue answers 429 when full).
 * `run(job)` returns a promise; `onDone(job, result)` sees each finished job.
 */
export class Coalescer {
  constructor(run, onDone) {
    this.run = run;
    this.onDone = onDone;
    this.busy = false;
    this.waiting = null;
  }

  push(job) {
    this.waiting = job;
    if (!this.busy) this._next();
  }

  async _next() {
    const job = this.waiting;
    this.waiting = null;
    if (!job) return;
    this.busy = true;
    let result = null;
    try { result = await this.run(job); } catch { result = null; }
    this.busy = false;
    this.onDone(job, result);
    this._next();
  }
}

/**
 * Angle between two positions' beam directions, degrees (ct/carm_geometry.h:
 * d = (sin o cos a, -cos o cos a, sin a)); the sessions score target views so.
 */
export function beamAngleDeg(a, b) {
  const d = ({ orbital, angular }) => {
    const o = (orbital * Math.PI) / 180, g = (angular * Math.PI) / 180;
    return [Math.sin(o) * Math.cos(g), -Math.cos(o) * Math.cos(g), Math.sin(g)];
  };
  const p = d(a), q = d(b);
  const cross = [p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0]];
  const dot = p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
  return (Math.atan2(Math.hypot(...cross), dot) * 180) / Math.PI;
}

/** Same position (to the server's 0.1 degree). */
export function sameAngles(a, b) {
  return !!a && !!b && round1(a.orbital) === round1(b.orbital) && round1(a.angular) === round1(b.angular);
}

/**
 * Drag, keys and sliders on the trainee view. Callbacks:
 *  - onMove(angles): the C-arm moved (readout, orientation letters);
 *  - onImage(view, final): a rendered position is ready to show ({id:'custom', angles, width, height, P, image});
 *  - onSettled(angles): the C-arm stopped at a position (a session event).
 */
export class CarmControl {
  constructor({ surface, orbitalInput, angularInput, onMove, onImage, onSettled, fetchJson }) {
    this.surface = surface;
    this.orbitalInput = orbitalInput;
    this.angularInput = angularInput;
    this.onMove = onMove;
    this.onImage = onImage;
    this.onSettled = onSettled;
    this.fetchJson = fetchJson || ((url) => fetch(url).then((r) => (r.ok ? r.json() : Promise.reject(new Error(String(r.status))))));
    this.angles = { orbital: 0, angular: 0 };
    this.enabled = false;
    this._drag = null;
    this._settleTimer = 0;
    this._dirty = false;      // moved since it last settled
    this.renders = new Coalescer(
      (job) => this.fetchJson(renderJsonUrl(job.angles, job.side)),
      (job, answer) => this._rendered(job, answer));
    this._wire();
  }

  /** Sets the position without rendering (a preset was chosen: its image comes from /api/views). */
  setAngles(angles) {
    this.angles = clampAngles(angles);
    this._dirty = false;
    clearTimeout(this._settleTimer);
    this._syncInputs();
  }

  /** Moves the C-arm: a preview now, the full image once it has stopped for SETTLE_MS. */
  moveTo(angles, { settleNow = false } = {}) {
    if (!this.enabled) return;
    const next = clampAngles(angles);
    const moved = !sameAngles(next, this.angles);
    this.angles = next;
    this._syncInputs();
    if (moved) {
      this._dirty = true;
      this.onMove(next);
      if (!settleNow) this.renders.push({ angles: next, side: PREVIEW_SIDE });
    }
    clearTimeout(this._settleTimer);
    if (settleNow) this._settle();
    else this._settleTimer = setTimeout(() => this._settle(), SETTLE_MS);
  }

  /** Renders the current position again in full (e.g. a new registration moved every P). */
  refresh() {
    this.renders.push({ angles: { ...this.angles }, side: 0, final: true });
  }

  _settle() {
    clearTimeout(this._settleTimer);
    if (this._drag || !this._dirty) return;   // still held (the release settles), or never moved
    this._dirty = false;
    const at = { ...this.angles };
    this.renders.push({ angles: at, side: 0, final: true });
    this.onSettled(at);
  }

  _rendered(job, answer) {
    if (!answer?.P || !answer.image) return;
    // A preview overtaken by a later position is dropped; the final image always shows.
    if (!job.final && !sameAngles(job.angles, this.angles)) return;
    // The server's angles are rounded to 0.1 degree in binary (0.30000000000000004): show them as such.
    const angles = { orbital: round1(answer.angles.orbital), angular: round1(answer.angles.angular) };
    const view = { id: 'custom', label: 'custom', angles, width: answer.width, height: answer.height, P: answer.P, image: answer.image };
    this.onImage(view, !!job.final);
  }

  _syncInputs() {
    if (this.orbitalInput) {
      this.orbitalInput.value = String(this.angles.orbital);
      this.orbitalInput.setAttribute('aria-valuetext', `${this.angles.orbital >= 0 ? 'LAO' : 'RAO'} ${Math.abs(this.angles.orbital)} degrees`);
    }
    if (this.angularInput) {
      this.angularInput.value = String(this.angles.angular);
      this.angularInput.setAttribute('aria-valuetext', `${this.angles.angular >= 0 ? 'cranial' : 'caudal'} ${Math.abs(this.angles.angular)} degrees`);
    }
  }

  _wire() {
    const s = this.surface;
    s.addEventListener('pointerdown', (e) => {
      if (!this.enabled || e.button !== 0) return;
      e.preventDefault();
      s.setPointerCapture?.(e.pointerId);
      this._drag = { id: e.pointerId, x: e.clientX, y: e.clientY, start: { ...this.angles } };
      s.classList.add('dragging');
    });
    s.addEventListener('pointermove', (e) => {
      const d = this._drag;
      if (!d || d.id !== e.pointerId) return;
      this.moveTo(dragAngles(d.start, e.clientX - d.x, e.clientY - d.y));
    });
    const release = (e) => {
      if (!this._drag || this._drag.id !== e.pointerId) return;
      this._drag = null;
      s.classList.remove('dragging');
      this._settle();
    };
    s.addEventListener('pointerup', release);
    s.addEventListener('pointercancel', release);
    for (const [input, axis] of [[this.orbitalInput, 'orbital'], [this.angularInput, 'angular']]) {
      if (!input) continue;
      input.min = String(LIMITS[axis][0]);
      input.max = String(LIMITS[axis][1]);
      input.step = '1';
      input.addEventListener('input', () => this.moveTo({ ...this.angles, [axis]: Number(input.value) }));
      // A focused slider's own keys move its axis; the page's arrow keys leave it alone.
      input.addEventListener('change', () => this.moveTo({ ...this.angles, [axis]: Number(input.value) }));
    }
  }
}
