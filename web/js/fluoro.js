// A virtual fluoroscopy monitor on a canvas: the view's image, each tool
// drawn from its definition (GET /api/tools) with the view's P (shaft as a
// dark line of the instrument's projected width, tip marked) and optional
// traced paths. Used by the trainee view,
// the dashboard's live panel and the session review.
//
// The canvas has the image's resolution, so a pixel (u, v) of P (OpenCV:
// origin at the centre of the top-left pixel) is canvas point (u + 0.5, v + 0.5).
// After each draw the canvas carries data-tip-px="u,v" (pixels of P, not
// canvas points) and data-tip-t-us (the pose drawn) of the primary tool (the
// server's first, else the only one drawn), and data-tools-drawn (the names
// of the tools drawn, comma separated) for tests and tools. In realistic mode
// showShot() puts the server's shot of the view (GET /api/views/shot.jpg:
// the tools composited in as metal) in place of the image; the canvas then
// carries data-shot (shots shown) and draws only the tip marks over it.

import { project, composeP, toolFor, toolInWorld, shaftWidthPx, add, scale, sub, toolNames } from './geometry.js';

// A circular collimator: black corners around a bright disc. Returns the
// disc in canvas points {cx, cy, r}, or null for a full-field image.
function findCollimator(img) {
  const W = img.naturalWidth, H = img.naturalHeight;
  if (!W || !H) return null;
  const c = document.createElement('canvas');
  c.width = W; c.height = H;
  const g = c.getContext('2d', { willReadFrequently: true });
  g.drawImage(img, 0, 0);
  const row = g.getImageData(0, Math.floor(H / 2), W, 1).data;
  const corner = g.getImageData(1, 1, 1, 1).data;
  if (corner[0] > 12) return null;
  let left = 0;
  while (left < W / 2 && row[4 * left] <= 12) left++;
  let right = W - 1;
  while (right > W / 2 && row[4 * right] <= 12) right--;
  if (left === 0 || right - left < W / 4) return null;
  return { cx: (left + right + 1) / 2, cy: H / 2, r: (right - left + 1) / 2 };
}

export class FluoroView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.view = null;
    this.image = null;        // HTMLImageElement once loaded
    this.imageOk = false;
    this.pose = null;         // the primary tool's pose (null: none)
    this.poses = new Map();   // tool name -> {pose, at}: one pose per tool to draw
    this.showImage = true;    // false: dark screen (realistic mode before a shot)
    this.paths = [];          // [{points: [[x,y,z],...], color, width}]
    this.extraMarks = [];     // [{x:[x,y,z], color, label}]
    this.viewsFromWorld = null; // 4x4 from the reference tool (reference.js); null: none
    this._loadToken = 0;
    this._frame = 0;
    this.shotShown = false;   // the image is a shot with the metal in it: no shaft overlay
    this._shots = 0;
    // cacheStatic: paths do not change after setView, so image + paths are
    // drawn once into an offscreen canvas (the review's per-view thumbnails).
    this.cacheStatic = false;
    this._base = null;
  }

  /** Selects a view (an entry of GET /api/views); resolves when its image is loaded or failed. */
  setView(view) {
    this.view = view;
    this._base = null;
    const w = Math.max(1, Math.round(view?.width || 512));
    const h = Math.max(1, Math.round(view?.height || 512));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
    this.canvas.dataset.view = view ? view.id : '';
    this.canvas.dataset.angles = view?.angles ? `${view.angles.orbital},${view.angles.angular}` : '';
    this.imageOk = false;
    this.shotShown = false;
    const token = ++this._loadToken;
    this.requestDraw();
    if (!view) return Promise.resolve(false);
    return new Promise((resolve) => {
      const img = new Image();
      img.decoding = 'async';
      img.onload = () => {
        if (token !== this._loadToken) return resolve(false);
        this.image = img;
        this.imageOk = true;
        this._base = null;
        this.collimator = findCollimator(img);
        this.canvas.dataset.imageLoaded = view.id;
        this.requestDraw();
        resolve(true);
      };
      let attempt = 0;
      img.onerror = () => {
        if (token !== this._loadToken) return resolve(false);
        this.image = null;
        this.canvas.dataset.imageLoaded = '';
        this.requestDraw();
        // The server renders its views at start-up: keep asking while this view is selected.
        attempt += 1;
        setTimeout(() => {
          if (token === this._loadToken) img.src = `/api/views/${encodeURIComponent(view.id)}/image.jpg?retry=${attempt}`;
        }, Math.min(5000, 500 * attempt));
        if (attempt === 1) resolve(false);
      };
      img.src = `/api/views/${encodeURIComponent(view.id)}/image.jpg`;
    });
  }

  /**
   * Realistic mode: the server's fluoroscopy shot of the current view, the
   * tracked tools in it as metal (a preset by id; a view from render.json,
   * which carries "image", by its angles and size). Resolves true once shown;
   * on failure the view's image and the drawn tools stay.
   */
  showShot() {
    const view = this.view;
    if (!view) return Promise.resolve(false);
    const a = view.angles || {};
    const query = view.image
      ? `orbital=${a.orbital ?? 0}&angular=${a.angular ?? 0}&width=${view.width}&height=${view.height}`
      : `view=${encodeURIComponent(view.id)}`;
    // Each shot is a new image: never a cached one.
    return this._swapInImage(`/api/views/shot.jpg?${query}&n=${Date.now()}`, (img) => {
      this.image = img;
      this.imageOk = true;
      this.shotShown = true;
      this._base = null;
      this.canvas.dataset.shot = String(++this._shots);
    });
  }

  /**
   * Shows a rendered C-arm position (GET /api/views/render.json: {angles, width,
   * height, P, image}): the image is loaded first and the view (its P) and the
   * image are swapped in together, so the tool is never drawn with one
   * position's P over another's image. Resolves true when shown, false when a
   * later setView / showRendered replaced it or the image failed.
   */
  showRendered(view) {
    return this._swapInImage(view.image, (img) => {
      this.view = view;
      this._base = null;
      this.shotShown = false;
      if (this.canvas.width !== view.width || this.canvas.height !== view.height) {
        this.canvas.width = view.width;
        this.canvas.height = view.height;
      }
      this.image = img;
      this.imageOk = true;
      this.collimator = findCollimator(img);
      this.canvas.dataset.view = view.id;
      this.canvas.dataset.imageLoaded = view.id;
      this.canvas.dataset.angles = `${view.angles.orbital},${view.angles.angular}`;
    });
  }

  /**
   * Loads `src` and, unless a later load replaced it, calls `show(img)` and
   * redraws. Resolves true when shown, false when replaced or failed (the
   * image on screen then stays).
   */
  _swapInImage(src, show) {
    const token = ++this._loadToken;
    return new Promise((resolve) => {
      const img = new Image();
      img.decoding = 'async';
      img.onload = () => {
        if (token !== this._loadToken) return resolve(false);
        show(img);
        this.requestDraw();
        resolve(true);
      };
      img.onerror = () => resolve(false);
      img.src = src;
    });
  }

  /** Draws only `pose` (null: no tool): a held shot, a review, a single-tool panel. */
  setPose(pose) {
    this.poses = new Map();
    if (pose) this.poses.set(pose.tool ?? '', { pose, at: performance.now() });
    this.pose = pose;
    this.requestDraw();
  }

  /** A live pose of one tool (spec section 6): replaces that tool's; a visible:false one removes it. */
  updatePose(pose) {
    if (!pose) return;
    const name = pose.tool ?? '';
    if (pose.visible) this.poses.set(name, { pose, at: performance.now() });
    else this.poses.delete(name);
    this._pickPrimary();
    this.requestDraw();
  }

  /** Drops tools whose last pose is older than `maxAgeMs` (no news = not seen). */
  dropStalePoses(maxAgeMs, now = performance.now()) {
    let dropped = false;
    for (const [name, entry] of this.poses) {
      if (now - entry.at > maxAgeMs) { this.poses.delete(name); dropped = true; }
    }
    if (!dropped) return;
    this._pickPrimary();
    this.requestDraw();
  }

  /** Every pose drawn now (visible, one per tool). */
  drawnPoses() {
    return [...this.poses.values()].map((e) => e.pose);
  }

  _pickPrimary() {
    const first = toolNames()[0];
    const entry = (first !== undefined && this.poses.get(first)) || this.poses.values().next().value;
    this.pose = entry ? entry.pose : null;
  }

  requestDraw() {
    if (this._frame) return;
    this._frame = requestAnimationFrame(() => {
      this._frame = 0;
      this.draw();
    });
  }

  /** Pixel of a world point in the current view (null when none or behind the source). */
  pixelOf(x) {
    const P = this._toolP();
    return P ? project(P, x) : null;
  }

  /**
   * The view's P for tracked (live world) points: with a reference tool,
   * P * viewsFromWorld (reference.js), so tools stay on the CT when the
   * phantom moves; else the view's P.
   */
  _toolP() {
    const P = this.view?.P;
    return P && this.viewsFromWorld ? composeP(P, this.viewsFromWorld) : P;
  }

  draw() {
    const { ctx, canvas } = this;
    const W = canvas.width, H = canvas.height;
    ctx.save();
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = '#000';
    ctx.fillRect(0, 0, W, H);
    const P = this.view?.P;
    const toolP = this._toolP();
    if (this.cacheStatic && this.showImage && this._base) {
      ctx.drawImage(this._base, 0, 0);
      ctx.translate(0.5, 0.5);
    } else if (this.showImage) {
      if (this.imageOk && this.image) {
        ctx.drawImage(this.image, 0, 0, W, H);
      } else {
        // No image (yet): a neutral fluoro grey so the tool still reads.
        ctx.fillStyle = '#9a9a9a';
        ctx.fillRect(0, 0, W, H);
      }
      // Canvas point of pixel (u, v): (u + 0.5, v + 0.5).
      ctx.translate(0.5, 0.5);
      if (P) for (const path of this.paths) this._drawPath(toolP, path);
      if (this.cacheStatic && this.imageOk) {
        this._base = document.createElement('canvas');
        this._base.width = W;
        this._base.height = H;
        this._base.getContext('2d').drawImage(canvas, 0, 0);
      }
    }
    if (P && this.showImage) for (const m of this.extraMarks) this._drawMark(P, m);
    let tipPx = null;
    const drawn = [];
    if (P && this.showImage && this.poses.size) {
      // Like the real image, the tool shows only inside the collimated field.
      ctx.save();
      if (this.collimator && this.imageOk) {
        const c = this.collimator;
        ctx.beginPath();
        ctx.arc(c.cx - 0.5, c.cy - 0.5, c.r, 0, 2 * Math.PI);
        ctx.clip();
      }
      for (const { pose } of this.poses.values()) {
        if (toolFor(pose.tool).role === 'reference') continue;  // on the phantom, off the image
        const px = this._drawTool(toolP, pose);
        if (px) drawn.push(pose.tool ?? '');
        if (pose === this.pose) tipPx = px;
      }
      ctx.restore();
    }
    ctx.restore();
    canvas.dataset.toolsDrawn = drawn.join(',');
    if (tipPx) {
      canvas.dataset.tipPx = `${tipPx[0].toFixed(2)},${tipPx[1].toFixed(2)}`;
      canvas.dataset.tipTUs = String(this.pose.t_us ?? '');
    } else {
      delete canvas.dataset.tipPx;
      delete canvas.dataset.tipTUs;
    }
  }

  _drawTool(P, pose) {
    const tool = toolInWorld(pose);
    if (!tool) return null;
    const tip = project(P, tool.tip);
    if (!tip) return null;
    const { ctx } = this;
    const scalePx = this.canvas.width / 512;
    if (tool.end && !this.shotShown) {
      // (A shot has the shaft in the image itself.) The shaft at the tool's length (GET /api/tools; PROBE beyond marker 1):
      // a real instrument leaves the field. Near the source, fall back to a short segment of the shaft.
      const end = project(P, tool.end) || project(P, add(tool.tip, scale(sub(tool.end, tool.tip), 0.4)));
      if (end) {
        const width = Math.max(2, shaftWidthPx(P, tool.tip, tool.axis, tool.tool.shaftDiameterMm));
        ctx.lineCap = 'round';
        // Metal is radio-opaque: near-black core with a soft darker halo.
        ctx.strokeStyle = 'rgba(0,0,0,0.35)';
        ctx.lineWidth = width + 2 * scalePx;
        ctx.beginPath(); ctx.moveTo(tip[0], tip[1]); ctx.lineTo(end[0], end[1]); ctx.stroke();
        ctx.strokeStyle = '#0b0b0b';
        ctx.lineWidth = width;
        ctx.beginPath(); ctx.moveTo(tip[0], tip[1]); ctx.lineTo(end[0], end[1]); ctx.stroke();
      }
    }
    // Tip mark: a thin bright ring around a dark dot.
    const r = Math.max(4, 7 * scalePx);
    ctx.fillStyle = '#050505';
    ctx.beginPath(); ctx.arc(tip[0], tip[1], Math.max(2, 2.5 * scalePx), 0, 2 * Math.PI); ctx.fill();
    ctx.strokeStyle = '#ffb020';
    ctx.lineWidth = Math.max(1.5, 2 * scalePx);
    ctx.beginPath(); ctx.arc(tip[0], tip[1], r, 0, 2 * Math.PI); ctx.stroke();
    return tip;
  }

  _drawPath(P, path) {
    const { ctx } = this;
    const pts = path.points;
    if (!pts || pts.length < 2) return;
    ctx.strokeStyle = path.color || 'rgba(0, 200, 255, 0.9)';
    ctx.lineWidth = (path.width || 2) * (this.canvas.width / 512);
    ctx.lineJoin = 'round';
    ctx.lineCap = 'round';
    ctx.beginPath();
    let pen = false;
    for (const x of pts) {
      const p = x ? project(P, x) : null;
      if (!p) { pen = false; continue; }
      if (pen) ctx.lineTo(p[0], p[1]); else ctx.moveTo(p[0], p[1]);
      pen = true;
    }
    ctx.stroke();
  }

  _drawMark(P, m) {
    const p = project(P, m.x);
    if (!p) return;
    const { ctx } = this;
    const s = this.canvas.width / 512;
    ctx.fillStyle = m.color || '#ff4d4d';
    ctx.beginPath(); ctx.arc(p[0], p[1], (m.radius || 5) * s, 0, 2 * Math.PI); ctx.fill();
    if (m.label) {
      ctx.font = `${Math.round(14 * s)}px system-ui, sans-serif`;
      ctx.fillStyle = '#fff';
      ctx.strokeStyle = '#000';
      ctx.lineWidth = 3 * s;
      ctx.strokeText(m.label, p[0] + 8 * s, p[1] - 8 * s);
      ctx.fillText(m.label, p[0] + 8 * s, p[1] - 8 * s);
    }
  }
}
