// The /ws/live connection (spec section 2): reconnects by itself, hands
// pose / cameras / session messages to listeners and keeps the small
// statistics the status strip shows (pose rate, latency, last pose age).

export class LiveSocket extends EventTarget {
  constructor(url = LiveSocket.defaultUrl()) {
    super();
    this.url = url;
    this.ws = null;
    this.connected = false;
    this.lastPose = null;          // last pose message (any visibility)
    this.lastPoseByTool = new Map(); // tool name -> {pose, at}: each tool's last pose
    this.lastPoseAt = 0;           // performance.now() of its arrival
    this.lastVisiblePose = null;
    this.lastCameras = null;
    this.lastCamerasAt = 0;
    this.retryMs = 500;
    this._poseTimes = [];          // arrival times over the last second
    this._closedByUs = false;
    this._pending = [];            // messages to send once connected
    // Returns the instructor token (or null): sent as {"type":"auth"} on each
    // (re)connect, so that session events come in full (docs/interfaces.md).
    this.authToken = null;
  }

  static defaultUrl() {
    const proto = location.protocol === 'https:' ? 'wss' : 'ws';
    return `${proto}://${location.host}/ws/live`;
  }

  start() {
    this._closedByUs = false;
    this._open();
    return this;
  }

  stop() {
    this._closedByUs = true;
    if (this.ws) this.ws.close();
  }

  /** Sends a browser message ({type:"view"|"shot", ...}); queued while reconnecting. */
  send(message) {
    const text = JSON.stringify(message);
    if (this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(text);
    else {
      this._pending.push(text);
      if (this._pending.length > 16) this._pending.shift();
    }
  }

  /** Sends the instructor token (authToken) now, e.g. right after a login. */
  authenticate() {
    const token = this.authToken ? this.authToken() : null;
    if (token && this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify({ type: 'auth', token }));
  }

  /** Poses per second over the last second. */
  poseRate(now = performance.now()) {
    while (this._poseTimes.length && now - this._poseTimes[0] > 1000) this._poseTimes.shift();
    return this._poseTimes.length;
  }

  _open() {
    let ws;
    try {
      ws = new WebSocket(this.url);
    } catch (e) {
      this._scheduleRetry();
      return;
    }
    this.ws = ws;
    ws.onopen = () => {
      this.connected = true;
      this.retryMs = 500;
      this.authenticate();
      for (const text of this._pending.splice(0)) ws.send(text);
      this.dispatchEvent(new CustomEvent('open'));
    };
    ws.onclose = () => {
      const was = this.connected;
      this.connected = false;
      if (this.ws === ws) this.ws = null;
      if (was) this.dispatchEvent(new CustomEvent('close'));
      if (!this._closedByUs) this._scheduleRetry();
    };
    ws.onerror = () => { /* onclose follows and reconnects */ };
    ws.onmessage = (event) => {
      let m;
      try {
        m = JSON.parse(event.data);
      } catch {
        return;
      }
      const now = performance.now();
      if (m.type === 'pose') {
        this.lastPose = m;
        this.lastPoseAt = now;
        this.lastPoseByTool.set(m.tool ?? '', { pose: m, at: now });
        if (m.visible) this.lastVisiblePose = m;
        this._poseTimes.push(now);
        if (this._poseTimes.length > 2000) this._poseTimes.shift();
      } else if (m.type === 'cameras') {
        this.lastCameras = m;
        this.lastCamerasAt = now;
      }
      this.dispatchEvent(new CustomEvent(m.type, { detail: m }));
      this.dispatchEvent(new CustomEvent('message', { detail: m }));
    };
  }

  _scheduleRetry() {
    const delay = this.retryMs;
    this.retryMs = Math.min(this.retryMs * 2, 4000);
    setTimeout(() => { if (!this._closedByUs) this._open(); }, delay);
  }
}

/** Whether a camera in a `cameras` message is stale (disconnected or no frame for 1 s). */
export function cameraIsStale(c) {
  if (!c.connected) return true;
  const age = c.last_frame_age_ms;
  return typeof age === 'number' && (age < 0 || age > 1000);
}

/**
 * Why a `visible:false` pose is not drawn, in plain words for the people at
 * the station (spec section 6: `reason`, `markers_seen` per camera).
 * Returns null for a visible pose, else {reason, seen: [[camera, n], ...],
 * counts: "left camera sees 4 of 4 markers · right camera sees 3 of 4",
 * advice: what to do, or ''}. `markerCount` is how many markers the tool has.
 */
export function describeNotVisible(pose, markerCount = 4) {
  if (!pose || pose.visible) return null;
  const reason = typeof pose.reason === 'string' ? pose.reason.trim() : '';
  const raw = pose.markers_seen && typeof pose.markers_seen === 'object' ? pose.markers_seen : {};
  const seen = Object.entries(raw).filter(([, n]) => Number.isFinite(Number(n))).map(([c, n]) => [c, Number(n)])
    .sort((a, b) => a[0].localeCompare(b[0]));
  const of = markerCount > 0 ? ` of ${markerCount}` : '';
  const counts = seen.map(([c, n]) => `${c} camera sees ${n}${of} marker${n === 1 && !of ? '' : 's'}`).join(' · ');
  let advice = '';
  // "no frame from camera left for this instant" (docs/server.md): that
  // camera's count is 0 because its frame came late, not because it is blind.
  const late = reason.match(/^no frame from camera (.+) for this instant$/);
  if (late) {
    const names = late[1].split(', ');
    advice = names.length > 1
      ? `The ${names.join(' and ')} cameras\u2019 frames came too late: check their agents (network, load).`
      : `The ${names[0]} camera\u2019s frame came too late: check its agent (network, load).`;
  } else if (seen.length && seen.every(([, n]) => n === 0)) advice = 'Bring the tool into the cameras\u2019 view.';
  else {
    // A pose needs three markers seen by two cameras (spec section 2).
    const few = seen.filter(([, n]) => n < 3).map(([c]) => c);
    if (few.length) advice = `Turn the markers towards the ${few.join(' and ')} camera${few.length > 1 ? 's' : ''}, and keep hands out of the way.`;
  }
  return { reason, seen, counts, advice };
}
