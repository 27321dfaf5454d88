// The reference tool fixed to the phantom (a dynamic reference frame): the
// server's `reference` messages on /ws/live (docs/interfaces.md) say whether
// it is seen and carry views_from_world, the transform from today's tracking
// world to the world the views' P were computed in. Tools drawn through
// P * views_from_world stay on the CT when the phantom is moved or bumped.

// While it tracks, the server sends at least once a second: silence longer
// than this means the reference (or the tracking) is gone.
const SILENT_MS = 2500;

/** The words for a reference state ('' when there is nothing to say). */
export function referenceText(state, pending = false) {
  if (state === 'not_seen') return 'reference not seen: the CT stays where the phantom was last seen';
  if (state === 'not_registered' && pending) return 'reference not seen yet: the registration is anchored to it when it is first seen';
  if (state === 'not_registered') return 'reference tool not in the registration: solve the registration again';
  return '';
}

/**
 * Follows `live`'s reference messages: `onChange({state, viewsFromWorld,
 * tool, pending})` on each message and when the messages stop (state 'not_seen',
 * the last transform kept). Returns a stop function.
 */
export function watchReference(live, onChange) {
  let last = null;
  let at = 0;
  let silent = false;
  const report = () => onChange({
    state: silent && last?.state === 'tracking' ? 'not_seen' : (last?.state ?? 'none'),
    viewsFromWorld: Array.isArray(last?.views_from_world) ? last.views_from_world : null,
    tool: last?.tool ?? '',
    pending: last?.pending === true,
  });
  const onMessage = (e) => {
    last = e.detail;
    at = performance.now();
    silent = false;
    report();
  };
  live.addEventListener('reference', onMessage);
  const timer = setInterval(() => {
    const quiet = !!last && performance.now() - at > SILENT_MS;
    if (quiet === silent) return;
    silent = quiet;
    report();
  }, 500);
  return () => {
    clearInterval(timer);
    live.removeEventListener('reference', onMessage);
  };
}
