// A small canvas line plot (tip speed over time): axes with round ticks,
// one or more series, a movable cursor. Crisp on high-DPI screens.

function niceStep(range, target = 5) {
  const raw = range / target;
  const mag = 10 ** Math.floor(Math.log10(raw || 1));
  const f = raw / mag;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
}

export class LinePlot {
  /** series: [{x: number[], y: number[], color, label}] */
  constructor(canvas, { xLabel = '', yLabel = '', series = [] } = {}) {
    this.canvas = canvas;
    this.xLabel = xLabel;
    this.yLabel = yLabel;
    this.series = series;
    this.cursorX = null;
    this.onSeek = null;
    const seek = (e) => {
      if (!this.onSeek || !this._map) return;
      const r = canvas.getBoundingClientRect();
      const x = this._map.invX(e.clientX - r.left);
      this.onSeek(Math.max(this._map.x0, Math.min(this._map.x1, x)));
    };
    canvas.addEventListener('pointerdown', (e) => { seek(e); canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener('pointermove', (e) => { if (e.buttons) seek(e); });
    new ResizeObserver(() => this.draw()).observe(canvas);
  }

  setSeries(series) { this.series = series; this.draw(); }
  setCursor(x) { this.cursorX = x; this.draw(); }

  draw() {
    const { canvas } = this;
    const dpr = window.devicePixelRatio || 1;
    const cssW = canvas.clientWidth || 600, cssH = canvas.clientHeight || 200;
    if (canvas.width !== Math.round(cssW * dpr) || canvas.height !== Math.round(cssH * dpr)) {
      canvas.width = Math.round(cssW * dpr);
      canvas.height = Math.round(cssH * dpr);
    }
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, cssW, cssH);
    const pad = { l: 56, r: 14, t: 12, b: 36 };
    const all = this.series.filter((s) => s.x.length);
    let x0 = Infinity, x1 = -Infinity, y1 = 0;
    for (const s of all) {
      x0 = Math.min(x0, s.x[0]); x1 = Math.max(x1, s.x[s.x.length - 1]);
      for (const y of s.y) if (Number.isFinite(y)) y1 = Math.max(y1, y);
    }
    ctx.font = '13px system-ui, sans-serif';
    ctx.fillStyle = '#8d99a6';
    if (!all.length) {
      ctx.fillText('no samples', pad.l, cssH / 2);
      this._map = null;
      return;
    }
    if (x1 <= x0) x1 = x0 + 1;
    const yStep = niceStep(y1 || 1, 4);
    y1 = Math.max(yStep, Math.ceil((y1 || 1) / yStep) * yStep);
    const W = cssW - pad.l - pad.r, H = cssH - pad.t - pad.b;
    const X = (x) => pad.l + ((x - x0) / (x1 - x0)) * W;
    const Y = (y) => pad.t + H - (y / y1) * H;
    this._map = { x0, x1, invX: (px) => x0 + ((px - pad.l) / W) * (x1 - x0) };
    ctx.strokeStyle = '#2a323d';
    ctx.lineWidth = 1;
    ctx.textAlign = 'right';
    ctx.textBaseline = 'middle';
    for (let y = 0; y <= y1 + 1e-9; y += yStep) {
      ctx.beginPath(); ctx.moveTo(pad.l, Y(y)); ctx.lineTo(pad.l + W, Y(y)); ctx.stroke();
      ctx.fillText(String(+y.toFixed(3)), pad.l - 6, Y(y));
    }
    const xStep = niceStep(x1 - x0, 6);
    ctx.textAlign = 'center';
    ctx.textBaseline = 'top';
    for (let x = Math.ceil(x0 / xStep) * xStep; x <= x1 + 1e-9; x += xStep) {
      ctx.fillText(String(+x.toFixed(2)), X(x), pad.t + H + 6);
    }
    ctx.fillText(this.xLabel, pad.l + W / 2, pad.t + H + 20);
    ctx.save();
    ctx.translate(14, pad.t + H / 2); ctx.rotate(-Math.PI / 2);
    ctx.fillText(this.yLabel, 0, -6);
    ctx.restore();
    for (const s of all) {
      ctx.strokeStyle = s.color || '#3fb6ff';
      ctx.lineWidth = 2;
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < s.x.length; i++) {
        if (!Number.isFinite(s.y[i])) { pen = false; continue; }
        const px = X(s.x[i]), py = Y(Math.min(s.y[i], y1));
        if (pen) ctx.lineTo(px, py); else ctx.moveTo(px, py);
        pen = true;
      }
      ctx.stroke();
    }
    if (this.cursorX !== null && Number.isFinite(this.cursorX)) {
      ctx.strokeStyle = '#ffb020';
      ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(X(this.cursorX), pad.t); ctx.lineTo(X(this.cursorX), pad.t + H); ctx.stroke();
    }
  }
}
