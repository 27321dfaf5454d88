// Marker colour rules as the agent applies them (pi-agent/marker_config.h,
// color_lut.cc), for the dashboard's colour tuning: OpenCV's 8-bit BGR->HSV
// (H 0..179 = degrees / 2, S and V 0..255), the inclusive ranges with a hue
// range wrapping past 179 when h_min > h_max, the first matching marker
// taking the pixel, and a range learnt from the pixels of a clicked blob.
// Pure functions of pixel arrays: no DOM.

// OpenCV's cvtColor(COLOR_BGR2HSV) for 8-bit images, integer arithmetic and
// rounding included (modules/imgproc/src/color_hsv.simd.hpp, hsv_shift 12).
const SHIFT = 12;
const HDIV = new Int32Array(256);
const SDIV = new Int32Array(256);
for (let i = 1; i < 256; i += 1) {
  HDIV[i] = Math.round((180 << SHIFT) / (6 * i));
  SDIV[i] = Math.round((255 << SHIFT) / i);
}

/** [h, s, v] of one pixel, exactly as OpenCV computes it. */
export function rgbToHsv(r, g, b) {
  const v = Math.max(r, g, b);
  const diff = v - Math.min(r, g, b);
  const s = (diff * SDIV[v] + (1 << (SHIFT - 1))) >> SHIFT;
  let h;
  if (v === r) h = g - b;
  else if (v === g) h = b - r + 2 * diff;
  else h = r - g + 4 * diff;
  h = (h * HDIV[diff] + (1 << (SHIFT - 1))) >> SHIFT;
  if (h < 0) h += 180;
  return [h, s, v];
}

/** H, S, V planes (Uint8Array each) of RGBA image data. */
export function hsvPlanes(rgba, width, height) {
  const n = width * height;
  const h = new Uint8Array(n), s = new Uint8Array(n), v = new Uint8Array(n);
  for (let i = 0; i < n; i += 1) {
    const [hh, ss, vv] = rgbToHsv(rgba[4 * i], rgba[4 * i + 1], rgba[4 * i + 2]);
    h[i] = hh; s[i] = ss; v[i] = vv;
  }
  return { width, height, h, s, v };
}

/** Whether H lies in [hMin, hMax], wrapping past 179 when hMin > hMax (red: [170, 8]). */
export function hueIn(h, hMin, hMax) {
  return hMin <= hMax ? h >= hMin && h <= hMax : h >= hMin || h <= hMax;
}

/** A marker {h:[lo,hi], s:[lo,hi], v:[lo,hi]} contains the pixel. */
export function contains(m, h, s, v) {
  return hueIn(h, m.h[0], m.h[1]) && s >= m.s[0] && s <= m.s[1] && v >= m.v[0] && v <= m.v[1];
}

/**
 * Per pixel the index + 1 of the first marker whose ranges contain it, 0 for
 * background (the agent's rule: where ranges overlap, the first marker wins).
 */
export function labelPixels(planes, markers) {
  const n = planes.h.length;
  const labels = new Uint8Array(n);
  for (let i = 0; i < n; i += 1) {
    for (let k = 0; k < markers.length; k += 1) {
      if (contains(markers[k], planes.h[i], planes.s[i], planes.v[i])) { labels[i] = k + 1; break; }
    }
  }
  return labels;
}

/** Signed hue difference a - b on the 180-step circle, in [-90, 90). */
export function hueDelta(a, b) {
  return ((a - b + 270) % 180) - 90;
}

const percentile = (sorted, q) => sorted[Math.min(sorted.length - 1, Math.max(0, Math.floor(q * (sorted.length - 1))))];

/**
 * The blob around pixel (x, y): from the most colourful pixel within 3 px,
 * the 4-connected pixels of similar hue that are not much greyer or darker
 * (a shaded sphere keeps its hue from highlight to limb). Indices, or [] on
 * a grey or dark spot.
 */
export function growBlob(planes, x, y, { hueTol = 10, maxPixels = 40000 } = {}) {
  const { width, height, h, s, v } = planes;
  let seed = -1, best = -1;
  for (let dy = -3; dy <= 3; dy += 1) {
    for (let dx = -3; dx <= 3; dx += 1) {
      const xx = Math.round(x) + dx, yy = Math.round(y) + dy;
      if (xx < 0 || yy < 0 || xx >= width || yy >= height) continue;
      const i = yy * width + xx;
      const score = s[i] * v[i];
      if (score > best) { best = score; seed = i; }
    }
  }
  if (seed < 0 || s[seed] < 50 || v[seed] < 40) return [];
  const sMin = Math.max(40, 0.45 * s[seed]), vMin = Math.max(30, 0.35 * v[seed]);
  const seen = new Uint8Array(width * height);
  const out = [];
  const stack = [seed];
  seen[seed] = 1;
  while (stack.length && out.length < maxPixels) {
    const i = stack.pop();
    out.push(i);
    const px = i % width, py = (i - px) / width;
    const next = [px > 0 ? i - 1 : -1, px < width - 1 ? i + 1 : -1, py > 0 ? i - width : -1, py < height - 1 ? i + width : -1];
    for (const j of next) {
      if (j < 0 || seen[j]) continue;
      seen[j] = 1;
      if (Math.abs(hueDelta(h[j], h[seed])) <= hueTol && s[j] >= sMin && v[j] >= vMin) stack.push(j);
    }
  }
  return out;
}

/**
 * An HSV range around the pixels `indices`: hue from the 2nd to the 98th
 * percentile around the blob's own hue, widened by 4; S and V from below
 * their 2nd percentile (0.8x and 0.7x: JPEG previews and the rim's shading)
 * to 255 (highlights). null for fewer than 4 pixels.
 */
export function rangeOf(planes, indices) {
  if (indices.length < 4) return null;
  const ref = planes.h[indices[0]];
  const dh = indices.map((i) => hueDelta(planes.h[i], ref)).sort((a, b) => a - b);
  const ss = indices.map((i) => planes.s[i]).sort((a, b) => a - b);
  const vs = indices.map((i) => planes.v[i]).sort((a, b) => a - b);
  const wrap = (x) => ((x % 180) + 180) % 180;
  const lo = percentile(dh, 0.02) - 4, hi = percentile(dh, 0.98) + 4;
  return {
    h: [wrap(ref + lo), wrap(ref + hi)],
    s: [Math.max(0, Math.floor(percentile(ss, 0.02) * 0.8)), 255],
    v: [Math.max(0, Math.floor(percentile(vs, 0.02) * 0.7)), 255],
    pixels: indices.length,
  };
}

/** A display colour for a marker class: its hue range's middle, saturated. */
export function classColour(m) {
  const [a, b] = m.h;
  const mid = a <= b ? (a + b) / 2 : ((a + b + 180) / 2) % 180;
  return `hsl(${Math.round(mid * 2)}, 100%, 55%)`;
}
