// The service's REST API (same origin) and WebSocket subscription, with the operator key from
// sessionStorage in the Authorization header (never in a URL).
const kKeyName = 'wikaf.operator_key';

export const auth = {
  get key() { return sessionStorage.getItem(kKeyName) || ''; },
  set(key) { sessionStorage.setItem(kKeyName, key); },
  clear() { sessionStorage.removeItem(kKeyName); },
};

export class ApiError extends Error {
  constructor(status, problem) {
    super(problem?.detail || problem?.title || `HTTP ${status}`);
    this.status = status;
    this.code = problem?.code || '';
  }
}

async function request(path, { method = 'GET', body, key = auth.key } = {}) {
  const headers = { Accept: 'application/json' };
  if (key) headers.Authorization = `Bearer ${key}`;
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  if (!res.ok) {
    let problem = null;
    try { problem = await res.json(); } catch { /* not JSON */ }
    throw new ApiError(res.status, problem);
  }
  return res;
}

/** GET/POST path, the answer's JSON. */
export async function api(path, options) { return (await request(path, options)).json(); }

/** The answer as a Blob (exports need the Authorization header, so no plain link). */
export async function apiBlob(path) { return (await request(path)).blob(); }

/** Checks a key: operators and admins may list sessions. */
export async function checkKey(key) {
  await request('/v1/sessions?limit=1', { key });
}

/** Every page of a track: GET /v1/sessions/{id}/track with query, following next_cursor. */
export async function fetchTrack(id, query = '', cursor = 0) {
  const items = [];
  for (let next = String(cursor); next !== '';) {
    const page = await api(`/v1/sessions/${encodeURIComponent(id)}/track?limit=5000&cursor=${next}${query}`);
    items.push(...page.items);
    next = page.next_cursor || '';
  }
  return items;
}

/** Saves the answer of path as a file (with the key in the header). */
export async function download(path, filename) {
  const blob = await apiBlob(path);
  const url = URL.createObjectURL(blob);
  const a = document.createElement('a');
  a.href = url;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  return blob;
}

/**
 * The operator subscription: ws://host:ws_port/v1/ws (the port from /dashboard/config.json),
 * {"type":"auth"}, {"type":"subscribe"}, then {"type":"live", session_id, user, estimate}.
 * Reconnects with a growing delay.
 */
export class LiveFeed {
  constructor(onLive, onState) {
    this.onLive = onLive;
    this.onState = onState;
    this.delayMs = 500;
    this.closed = false;
  }

  async start() {
    try {
      const config = await (await fetch('config.json', { cache: 'no-store' })).json();
      if (!config.ws_port) {
        this.onState('off', 'the server has no WebSocket');
        return;
      }
      this.url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.hostname}:${config.ws_port}${config.ws_path || '/v1/ws'}`;
    } catch (e) {
      this.onState('off', `no config.json: ${e.message}`);
      return;
    }
    this.connect();
  }

  connect() {
    if (this.closed) return;
    this.onState('connecting');
    const ws = new WebSocket(this.url);
    this.ws = ws;
    ws.onopen = () => ws.send(JSON.stringify({ type: 'auth', key: auth.key }));
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch { return; }
      if (msg.type === 'ready') ws.send(JSON.stringify({ type: 'subscribe' }));
      else if (msg.type === 'subscribed') { this.delayMs = 500; this.onState('live'); }
      else if (msg.type === 'live') this.onLive(msg);
      else if (msg.type === 'error') this.onState('error', msg.detail || msg.code || 'error');
    };
    ws.onclose = () => {
      if (this.closed) return;
      this.onState('reconnecting');
      setTimeout(() => this.connect(), this.delayMs);
      this.delayMs = Math.min(this.delayMs * 2, 10000);
    };
  }

  stop() {
    this.closed = true;
    if (this.ws) this.ws.close();
  }
}
