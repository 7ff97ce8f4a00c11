// The server's API as the pages use it: the token (Authorization: Bearer, or ?token= on the
// WebSocket, which browsers cannot give headers), JSON requests, problems as errors,
// authorised downloads, and the API's closed lists (`GET /api/v1/meta`: run statuses,
// verdicts, backends, roles), read once after sign-in so no page keeps its own copy.

const KEY = 'hssv.token';
export const session = { token: localStorage.getItem(KEY) || '', me: null, meta: null };

/** Reads the API's lists (`session.meta`); the pages take statuses, verdicts, roles and backends from it. */
export async function loadMeta() {
  session.meta = await api('/api/v1/meta');
  return session.meta;
}

/** The run statuses a run never leaves. */
export function isFinal(status) {
  return session.meta.final_run_statuses.includes(status);
}

export function setToken(token) {
  session.token = token || '';
  if (session.token) localStorage.setItem(KEY, session.token);
  else localStorage.removeItem(KEY);
}

/** A problem answered by the server: HTTP status, `code`, `message` and the whole body. */
export class ApiError extends Error {
  constructor(status, body) {
    super((body && body.message) || `HTTP ${status}`);
    this.status = status;
    this.code = body && body.code;
    this.body = body || {};
  }
}

function headers(extra) {
  const h = { ...extra };
  if (session.token) h.authorization = `Bearer ${session.token}`;
  return h;
}

/** `api(path)` GETs JSON; `{method, body}` sends JSON (a string body is sent as it is). */
export async function api(path, { method = 'GET', body, raw = false } = {}) {
  const init = { method, headers: headers({}) };
  if (body !== undefined) {
    init.headers['content-type'] = 'application/json';
    init.body = typeof body === 'string' ? body : JSON.stringify(body);
  }
  const r = await fetch(path, init);
  if (!r.ok) {
    let j = null;
    try { j = await r.json(); } catch { /* not JSON */ }
    throw new ApiError(r.status, j);
  }
  return raw ? r : r.json();
}

/** Who the token belongs to and what its role may do (`permissions`, from the server's
 *  policy); a server without `/api/v1/me` is the local operator with no known permissions. */
export async function whoami() {
  try {
    return await api('/api/v1/me');
  } catch (e) {
    if (e.status === 404) return { name: 'local', role: 'operator', auth: false, permissions: [] };
    throw e;
  }
}

/** The signed-in caller may take `action` (a name of `GET /api/v1/me`'s `permissions`,
 *  e.g. `validate`, `submit`, `cancel_own`, `cancel_any`): the server's policy decides. */
export function allowed(action) {
  return !!session.me && (session.me.permissions || []).includes(action);
}

/** The caller may cancel or abort `run` (its own with `cancel_own`, anyone's with `cancel_any`). */
export function mayCancel(run) {
  return allowed('cancel_any') || (allowed('cancel_own') && !!run && run.owner === session.me.name);
}

/** The signed-in role is at least `role`. */
export function can(role) {
  const roles = session.meta.roles;
  return !!session.me && roles.indexOf(session.me.role) >= roles.indexOf(role);
}

/** The live WebSocket with the query `q` (and the token: browsers cannot set WS headers). */
export function liveSocket(q) {
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  const token = session.token ? `&token=${encodeURIComponent(session.token)}` : '';
  return new WebSocket(`${proto}://${location.host}/api/v1/live?${q}${token}`);
}

/** Downloads `path` as `filename` with the token (a plain link could not send it). */
export async function download(path, filename) {
  const r = await api(path, { raw: true });
  const blob = await r.blob();
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = filename;
  document.body.append(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 60000);
}
