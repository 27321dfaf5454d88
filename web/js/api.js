// REST helpers (spec section 3): JSON in and out, the instructor token from
// sessionStorage on every request, readable errors with what to do next.

const TOKEN_KEY = 'station.token';
const USER_KEY = 'station.user';

export class ApiError extends Error {
  constructor(status, message, body) {
    super(message);
    this.status = status;
    this.body = body;
  }
}

export const auth = {
  get token() { return sessionStorage.getItem(TOKEN_KEY); },
  get user() { return sessionStorage.getItem(USER_KEY); },
  set(token, user) {
    sessionStorage.setItem(TOKEN_KEY, token);
    sessionStorage.setItem(USER_KEY, user);
  },
  clear() {
    sessionStorage.removeItem(TOKEN_KEY);
    sessionStorage.removeItem(USER_KEY);
  },
};

// Called with the ApiError on every 401 (the dashboard goes back to login).
let onUnauthorized = null;
export function setUnauthorizedHandler(fn) { onUnauthorized = fn; }

function explain(status, path, serverMessage) {
  const what = serverMessage ? `: ${serverMessage}` : '';
  if (status === 0) return `The station server does not answer (${path}). Check that station-server is running, then try again.`;
  if (status === 401) return `Not logged in or the login expired${what}. Log in again.`;
  if (status === 404) return `Not found (${path})${what}. This server may not have that feature yet, or the item was removed.`;
  if (status === 409) return `Not possible now${what}. Reload the page to see the current state, then try again.`;
  if (status === 429) return `Too many attempts${what}. Wait a minute, then try again.`;
  if (status >= 500) return `The server failed (${status})${what}. Try again; if it keeps failing, check the server log.`;
  return `Request refused (${status})${what}.`;
}

/**
 * fetch() with JSON and the bearer token; throws ApiError with a message a person can act on.
 * `textBody`: a body sent as it is (e.g. a file's content) instead of JSON.
 */
export async function api(path, { method = 'GET', body, textBody, raw = false, auth: useAuth = true } = {}) {
  const headers = {};
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  if (textBody !== undefined) headers['Content-Type'] = 'text/plain; charset=utf-8';
  if (useAuth && auth.token) headers.Authorization = `Bearer ${auth.token}`;
  const payload = textBody !== undefined ? textBody : body === undefined ? undefined : JSON.stringify(body);
  let res;
  try {
    res = await fetch(path, { method, headers, body: payload });
  } catch (e) {
    throw new ApiError(0, explain(0, path));
  }
  if (raw && res.ok) return res;
  const text = await res.text();
  let data = null;
  if (text) {
    try { data = JSON.parse(text); } catch { data = text; }
  }
  if (!res.ok) {
    const serverMessage = data && typeof data === 'object' ? data.error : '';
    const err = new ApiError(res.status, explain(res.status, path, serverMessage), data);
    if (res.status === 401 && useAuth && onUnauthorized) onUnauthorized(err);
    throw err;
  }
  return data;
}

/** GET /api/views; [] when the server has no CT views (404). */
export async function loadViews() {
  try {
    return await api('/api/views', { auth: false });
  } catch (e) {
    if (e.status === 404) return [];
    throw e;
  }
}
