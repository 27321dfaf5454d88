// Session records as the dashboard shows them: metrics read from the
// server's session objects (spec section 3, docs/sessions.md), tolerant of
// where a field sits (top level or under "metrics") and of its unit suffix,
// and tip speed computed from a recorded path.

function pick(obj, keys) {
  for (const src of [obj?.metrics, obj]) {
    if (!src || typeof src !== 'object') continue;
    for (const k of keys) {
      const v = src[k];
      if (v !== undefined && v !== null && v !== '' && Number.isFinite(Number(v))) return Number(v);
    }
  }
  return null;
}

/** Metrics of a session object: seconds, mm, mm/s; null when the server has none. */
export function metricsOf(s) {
  let duration = pick(s, ['duration_s', 'duration']);
  if (duration === null) {
    const us = pick(s, ['duration_us']);
    if (us !== null) duration = us / 1e6;
  }
  const started = pick(s, ['started_us', 'start_us']);
  const stopped = pick(s, ['stopped_us', 'stop_us', 'ended_us']);
  if (duration === null && started !== null && stopped !== null) duration = (stopped - started) / 1e6;
  let visible = pick(s, ['visible_s', 'time_visible_s', 'visible_time_s']);
  if (visible === null) {
    const f = pick(s, ['visible_fraction']);
    if (f !== null && duration !== null) visible = f * duration;
  }
  let closest = pick(s, ['closest_approach_mm', 'closest_mm', 'min_target_distance_mm']);
  const targets = s?.metrics?.targets;
  if (closest === null && targets && typeof targets === 'object') {
    const d = Object.values(targets).map((x) => Number(x?.closest_mm)).filter(Number.isFinite);
    if (d.length) closest = Math.min(...d);
  }
  const perView = s?.metrics?.time_per_view_s;
  return {
    duration,
    pathLength: pick(s, ['path_length_mm', 'path_mm', 'length_mm']),
    meanSpeed: pick(s, ['mean_speed_mm_s', 'mean_tip_speed_mm_s', 'speed_mean_mm_s']),
    peakSpeed: pick(s, ['peak_speed_mm_s', 'max_speed_mm_s', 'peak_tip_speed_mm_s', 'speed_peak_mm_s']),
    smoothness: pick(s, ['smoothness', 'log_dimensionless_jerk', 'ldlj', 'dimensionless_jerk', 'jerk', 'mean_jerk_mm_s3', 'jerk_rms_mm_s3']),
    shots: pick(s, ['shots', 'fluoro_shots', 'shot_count', 'view_changes']),
    exposure: pick(s, ['exposure_s', 'exposure_time_s', 'fluoro_time_s']),
    visible,
    samples: pick(s, ['samples', 'sample_count', 'n_samples']),
    closest,
    timePerView: perView && typeof perView === 'object' ? perView : null,
    interrupted: !!s?.metrics?.interrupted,
    started,
    stopped,
    created: pick(s, ['created_us', 'create_us']),
  };
}

/** "created" | "running" | "stopping" | "stopped" from whatever the server calls it. */
export function stateOf(s) {
  const raw = String(s?.state ?? s?.status ?? '').toLowerCase();
  // Stopped during a database outage: its samples wait for the database.
  if (raw === 'stopping') return 'stopping';
  if (/run|record|active|start/.test(raw)) return 'running';
  if (/stop|done|finish|end|complete/.test(raw)) return 'stopped';
  if (raw) return raw;
  const m = metricsOf(s);
  if (m.stopped) return 'stopped';
  if (m.started) return 'running';
  return 'created';
}

/** Path samples -> {t (s from the first), tip [[x,y,z]], speed (mm/s)}; speed by central differences over ~0.1 s. */
export function pathSeries(samples) {
  const rows = samples
    .filter((r) => Array.isArray(r.tip) && r.tip.length === 3 && Number.isFinite(Number(r.t_us)));
  rows.sort((a, b) => a.t_us - b.t_us);
  const t0 = rows.length ? Number(rows[0].t_us) : 0;
  const t = rows.map((r) => (Number(r.t_us) - t0) / 1e6);
  const tip = rows.map((r) => r.tip.map(Number));
  const speed = new Array(rows.length).fill(NaN);
  let j0 = 0, j1 = 0;
  for (let i = 0; i < rows.length; i++) {
    while (j0 < i && t[i] - t[j0] > 0.05) j0++;
    if (j1 < i) j1 = i;
    while (j1 + 1 < rows.length && t[j1 + 1] - t[i] <= 0.05) j1++;
    const a = Math.min(j0, Math.max(0, i - 1)), b = Math.max(j1, Math.min(rows.length - 1, i + 1));
    const dt = t[b] - t[a];
    if (dt > 1e-6) {
      const d = Math.hypot(tip[b][0] - tip[a][0], tip[b][1] - tip[a][1], tip[b][2] - tip[a][2]);
      speed[i] = d / dt;
    }
  }
  const views = rows.map((r) => r.view ?? r.view_id ?? null);
  return { t, tip, speed, views, t0_us: t0, rows };
}

/** Index of the last sample at or before time x (seconds), by bisection. */
export function indexAt(t, x) {
  let lo = 0, hi = t.length - 1;
  if (hi < 0) return -1;
  if (x <= t[0]) return 0;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (t[mid] <= x) lo = mid; else hi = mid - 1;
  }
  return lo;
}
