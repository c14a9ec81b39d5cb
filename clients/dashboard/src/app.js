// The WiKaF operator dashboard: sign-in, the live sessions list and map, one session's playback
// with charts and the prefilter's explanation, buildings, the rule base. Plain ES modules.
import { api, auth, checkKey, download, fetchTrack, LiveFeed, ApiError } from './api.js';
import { detectTiles, L, MapView } from './map.js';
import { TimeChart, xyPlot } from './charts.js';
import { pairingPanel } from './pairing.js';
import { agoText, clockText, clusterPoints, distanceM, explainReading, fmt, gnssClasses, gnssShare, isRejected, h, esc, kGnssWindowS, readingSigma } from './util.js';

const $ = (sel, root = document) => root.querySelector(sel);
const appEl = $('#app');

// ---------------------------------------------------------------- live state (all sessions)

const kOverviewTrackPoints = 120;
const sessions = new Map();  // id -> {meta, last, track: [[lat, lon]], gnss: [[t_s, class]], seen: ms}
const liveListeners = new Set();
let feed = null;
let mapOnline = false;

function sessionEntry(id) {
  let s = sessions.get(id);
  if (!s) {
    s = { meta: { id, state: 'open', user: '' }, last: null, track: [], gnss: [], seen: null };
    sessions.set(id, s);
  }
  return s;
}

let listRefresh = null;
// Counters for tests and the curious (window.wikafStats in the console).
const stats = { live: 0, renders: 0, renderMs: 0, maxRenderMs: 0 };
window.wikafStats = stats;

function onLive(msg) {
  ++stats.live;
  if (!sessions.has(msg.session_id) && !listRefresh)  // a new session: fetch its details soon
    listRefresh = setTimeout(() => { listRefresh = null; refreshSessionList().then(() => { for (const f of liveListeners) f({ type: 'refresh' }, null); }, () => {}); }, 300);
  const s = sessionEntry(msg.session_id);
  if (msg.user) s.meta.user = msg.user;
  s.meta.state = s.meta.state || 'open';
  const e = msg.estimate;
  s.last = e;
  s.seen = Date.now();
  s.rev = (s.rev || 0) + 1;
  s.meta.epochs = Math.max(s.meta.epochs || 0, (e.seq ?? -1) + 1);
  if (e.valid && Number.isFinite(e.lat_deg)) {
    s.track.push([e.lat_deg, e.lon_deg]);
    if (s.track.length > kOverviewTrackPoints) s.track.splice(0, s.track.length - kOverviewTrackPoints);
  }
  pushGnss(s, e);
  for (const f of liveListeners) f(msg, s);
}

/** Keeps the GNSS classes of the session's last kGnssWindowS seconds (and a little more). */
function pushGnss(s, e) {
  if (!Number.isFinite(e.t_s)) return;
  s.gnss.push([e.t_s, e.situation?.gnss_class || '']);
  let drop = 0;
  while (drop < s.gnss.length && s.gnss[drop][0] < e.t_s - 2 * kGnssWindowS) ++drop;
  if (drop) s.gnss.splice(0, drop);
}

/** When the session was last heard of, ms since 1970: its last live estimate, else its last update. */
function seenMs(s) {
  if (s.seen !== null) return s.seen;
  const t = Date.parse(s.meta.updated || '');
  return Number.isFinite(t) ? t : null;
}

/** The wall-clock time of the last estimate, unix s: t0_unix_s + t_s when the session has a t0. */
function lastEstimateUnixS(s) {
  if (s.last && Number.isFinite(s.meta.t0_unix_s)) return s.meta.t0_unix_s + s.last.t_s;
  const seen = seenMs(s);
  return seen === null ? null : seen / 1000;
}

function setLiveBadge(state, detail) {
  const b = $('#live-badge');
  b.textContent = `live: ${state}`;
  b.dataset.state = state;
  b.title = detail || 'WebSocket subscription';
}

async function refreshSessionList() {
  let cursor = '';
  for (let pages = 0; pages < 10; ++pages) {
    const page = await api(`/v1/sessions?limit=1000${cursor ? `&cursor=${encodeURIComponent(cursor)}` : ''}`);
    for (const m of page.items) {
      const s = sessionEntry(m.id);
      s.meta = { ...s.meta, ...m };
    }
    cursor = page.next_cursor || '';
    if (!cursor) break;
  }
}

/** The last estimate of the first few sessions that have none yet (the feed brings the rest). */
async function fillLastEstimates(limit = 30) {
  const todo = [...sessions.values()].filter((s) => !s.last && s.meta.epochs > 0 && s.meta.last_t_s !== undefined).slice(0, limit);
  await Promise.all(todo.map(async (s) => {
    try {
      // the last estimate and the recent track (up to kOverviewTrackPoints epochs)
      const base = `/v1/sessions/${encodeURIComponent(s.meta.id)}/track`;
      const [last, page] = await Promise.all([api(`${base}?from=${s.meta.last_t_s}&limit=1`),
        api(`${base}?from=${Math.max(0, s.meta.last_t_s - 120)}&limit=${kOverviewTrackPoints}`)]);
      const recent = page.items;
      if (last.items.length && !s.last) s.last = last.items[0];
      if (!s.track.length) s.track = recent.filter((e) => e.valid && Number.isFinite(e.lat_deg)).map((e) => [e.lat_deg, e.lon_deg]);
      if (!s.gnss.length) for (const e of recent) pushGnss(s, e);
      s.rev = (s.rev || 0) + 1;
    } catch { /* shown on the next refresh */ }
  }));
}

// ---------------------------------------------------------------- shell, sign-in, routing

let current = null;  // the view shown: {destroy()}

function showSignin(message = '') {
  $('#signin').hidden = false;
  appEl.hidden = true;
  $('#nav').hidden = true;
  $('#status').hidden = true;
  $('#signin-error').textContent = message;
  $('#key-input').focus();
}

async function enter() {
  $('#signin').hidden = true;
  appEl.hidden = false;
  $('#nav').hidden = false;
  $('#status').hidden = false;
  mapOnline = await detectTiles();
  const mb = $('#map-badge');
  mb.textContent = mapOnline ? 'map: OpenStreetMap' : 'map: local metres (offline)';
  mb.dataset.state = mapOnline ? 'osm' : 'local';
  if (!feed) {
    feed = new LiveFeed(onLive, setLiveBadge);
    feed.start();
  }
  try {
    await refreshSessionList();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) return signOut('The key is no longer valid.');
  }
  route();
}

function signOut(message = '') {
  auth.clear();
  if (feed) feed.stop();
  feed = null;
  if (current) current.destroy();
  current = null;
  appEl.replaceChildren();
  sessions.clear();
  showSignin(message);
}

$('#signin-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const key = $('#key-input').value.trim();
  $('#signin-error').textContent = '';
  try {
    await checkKey(key);
  } catch (e) {
    $('#signin-error').textContent =
      e.status === 403 ? 'This key may not read sessions: an operator or admin key is needed.'
        : e.status === 401 ? 'Unknown or revoked key.' : `Sign-in failed: ${e.message}`;
    return;
  }
  auth.set(key);
  $('#key-input').value = '';
  enter();
});
$('#sign-out').addEventListener('click', () => signOut());

function route() {
  if (!auth.key) return;
  const hash = location.hash || '#/sessions';
  const [, view, arg] = hash.split('/');
  if (current) current.destroy();
  appEl.replaceChildren();
  for (const a of document.querySelectorAll('#nav a')) a.classList.toggle('active', a.dataset.view === (view === 'session' ? 'sessions' : view));
  if (view === 'session' && arg) current = sessionView(decodeURIComponent(arg));
  else if (view === 'buildings') current = buildingsView(arg ? decodeURIComponent(arg) : '');
  else if (view === 'rules') current = rulesView();
  else current = sessionsView();
}
window.addEventListener('hashchange', route);

// ---------------------------------------------------------------- sessions: list + live map

const kColumns = [
  ['id', 'session', (s) => s.meta.id],
  ['user', 'user', (s) => s.meta.user || ''],
  ['device', 'device', (s) => s.meta.device_profile || ''],
  ['state', 'state', (s) => s.meta.state || ''],
  ['last', 'last seen', (s) => seenMs(s) ?? -1],
  ['floor', 'floor', (s) => s.last?.floor ?? null],
  ['gnss', `GNSS (${kGnssWindowS} s)`, (s) => gnssShare(s.gnss)?.cls || ''],
  ['mode', 'mode', (s) => s.last?.mode || ''],
  ['sigma', '1σ m', (s) => (s.last?.valid ? s.last.sigma_m : null)],
];
const kMaxRows = 200;
/** Sessions within this of each other share the overview map's view, m. */
const kClusterRadiusM = 20000;

function distanceKm(a, b) { return distanceM(a.lat, a.lon, b.lat, b.lon) / 1000; }

/** The GNSS class over the last kGnssWindowS seconds, with its share. */
function gnssCell(s) {
  const g = gnssShare(s.gnss);
  if (!g) return '–';
  return `<span class="gnss ${esc(g.cls)}" title="the most frequent GNSS class of the last ${kGnssWindowS} s">${esc(g.cls.replace('_', ' '))} ${Math.round(g.share * 100)} %</span>`;
}

function sessionsView() {
  const root = h(`<section class="sessions-view">
      <div class="panel list-panel">
        <div class="toolbar">
          <input type="search" id="filter" placeholder="filter: id, user, device, mode, GNSS class" aria-label="filter">
          <select id="state-filter" aria-label="state">
            <option value="">all states</option><option value="open" selected>open</option><option value="closed">closed</option>
          </select>
        </div>
        <p class="count" id="count"></p>
        <div class="table-wrap"><table class="sessions" id="sessions-table">
          <thead><tr>${kColumns.map(([k, label]) => `<th data-sort="${k}" tabindex="0">${label}</th>`).join('')}</tr></thead>
          <tbody></tbody></table></div>
      </div>
      <div class="panel map-panel"><div class="map" id="overview-map"></div></div>
    </section>`);
  $('.toolbar', root).after(pairingPanel());
  appEl.append(root);
  const map = new MapView($('#overview-map', root), mapOnline);
  const layers = new Map();
  let sortKey = 'last', sortDir = -1, timer = null;
  const filterEl = $('#filter', root), stateEl = $('#state-filter', root);

  const visible = () => {
    const q = filterEl.value.trim().toLowerCase();
    const st = stateEl.value;
    const rows = [...sessions.values()].filter((s) => {
      if (st && s.meta.state !== st) return false;
      if (!q) return true;
      return [s.meta.id, s.meta.user, s.meta.device_profile, s.last?.mode, gnssShare(s.gnss)?.cls]
        .some((v) => v && String(v).toLowerCase().includes(q));
    });
    const col = kColumns.find((c) => c[0] === sortKey)[2];
    rows.sort((a, b) => {
      const va = col(a), vb = col(b);
      if (va === vb) return a.meta.id < b.meta.id ? -1 : 1;
      if (va === null || va === '') return 1;
      if (vb === null || vb === '') return -1;
      return (va < vb ? -1 : 1) * sortDir;
    });
    return rows;
  };

  const render = () => {
    const t0 = performance.now();
    renderNow();
    const ms = performance.now() - t0;
    ++stats.renders;
    stats.renderMs += ms;
    stats.maxRenderMs = Math.max(stats.maxRenderMs, ms);
  };
  const renderNow = () => {
    timer = null;
    const rows = visible();
    $('#count', root).textContent = `${rows.length} session${rows.length === 1 ? '' : 's'}${rows.length > kMaxRows ? `, first ${kMaxRows} shown` : ''} · ${sessions.size} known`;
    const tbody = $('tbody', root);
    tbody.replaceChildren(...rows.slice(0, kMaxRows).map((s) => {
      const tr = document.createElement('tr');
      tr.dataset.session = s.meta.id;
      const last = s.last;
      tr.innerHTML = `<td class="mono"><a href="#/session/${encodeURIComponent(s.meta.id)}">${esc(s.meta.id)}</a></td>
        <td>${esc(s.meta.user || '')}</td><td>${esc(s.meta.device_profile || '')}</td>
        <td><span class="pill ${esc(s.meta.state || '')}">${esc(s.meta.state || '')}</span></td>
        <td class="seen" title="the last estimate's wall-clock time (t0_unix_s + t_s), and when the session was last heard of">${clockText(lastEstimateUnixS(s))} · <span data-seen-ms="${seenMs(s) ?? ''}">${agoText(seenMs(s) ?? NaN)}</span></td>
        <td>${last?.floor ?? '–'}</td>
        <td>${gnssCell(s)}</td>
        <td>${esc(last?.mode || '–')}</td>
        <td>${last?.valid ? fmt(last.sigma_m, 1) : '–'}</td>`;
      return tr;
    }));
    for (const th of root.querySelectorAll('th')) th.dataset.dir = th.dataset.sort === sortKey ? (sortDir > 0 ? 'asc' : 'desc') : '';
    // map: every visible session (not only the listed rows); the view fits the largest cluster
    const shown = new Set();
    const located = rows.filter((s) => s.last?.valid && Number.isFinite(s.last.lat_deg));
    const clusters = clusterPoints(located.map((s) => ({ lat: s.last.lat_deg, lon: s.last.lon_deg, s })), kClusterRadiusM);
    const focus = clusters.find((c) => c.items.some((it) => it.s.meta.id === focusId)) || clusters[0];
    const inFocus = new Set(focus ? focus.items.map((it) => it.s.meta.id) : []);
    showFarClusters(clusters.filter((c) => c !== focus), focus);
    const points = [];
    for (const s of located) {
      shown.add(s.meta.id);
      const pos = map.ll(s.last.lat_deg, s.last.lon_deg);
      if (inFocus.has(s.meta.id)) points.push(pos);
      let l = layers.get(s.meta.id);
      if (!l) {
        l = {
          rev: -1,
          track: L.polyline([], { color: '#1f6feb', weight: 2, opacity: 0.55, interactive: false }).addTo(map.map),
          sigma: L.circle(pos, { radius: 1, color: '#1f6feb', weight: 1, fillOpacity: 0.12, interactive: false }).addTo(map.map),
          dot: L.circleMarker(pos, { radius: 5, color: '#fff', weight: 1.5, fillColor: '#1f6feb', fillOpacity: 1 }).addTo(map.map),
        };
        l.dot.on('click', () => { location.hash = `#/session/${encodeURIComponent(s.meta.id)}`; });
        l.dot.bindTooltip('', { direction: 'top' });
        layers.set(s.meta.id, l);
      }
      if (l.rev === s.rev) continue;  // unchanged since the last render
      l.rev = s.rev;
      l.track.setLatLngs(s.track.map(([la, lo]) => map.ll(la, lo)));
      l.sigma.setLatLng(pos).setRadius(Math.max(s.last.sigma_m, 0.1));
      l.dot.setLatLng(pos);
      l.dot.setTooltipContent(`${esc(s.meta.id)}<br>${esc(s.meta.user || '')} · ${esc(s.last.mode)} · 1σ ${fmt(s.last.sigma_m, 1)} m`);
    }
    for (const [id, l] of layers) {
      if (shown.has(id)) continue;
      for (const layer of [l.track, l.sigma, l.dot]) layer.remove();
      layers.delete(id);
    }
    if (points.length) {
      // the positions and, for a few sessions, their recent tracks
      if (inFocus.size <= 20)
        for (const [id, l] of layers) if (inFocus.has(id) && l.track.getLatLngs().length) points.push(...l.track.getLatLngs());
      const key = focus.items.map((it) => it.s.meta.id).sort()[0];  // another cluster in focus: fit afresh
      map.fit(points, key !== fittedFocus && !map.userMoved);
      fittedFocus = key;
    }
    const viewBounds = map.map.getBounds();  // for tests: the sessions whose dot is in the view
    stats.inView = located.filter((s) => viewBounds.contains(map.ll(s.last.lat_deg, s.last.lon_deg))).map((s) => s.meta.id);
  };
  // Sessions far from the ones in view (another city) are not fitted into one view, which would
  // shrink every track to a dot or leave the map empty: they are listed on the map instead, each
  // group with a button that moves the view there.
  let focusId = null, fittedFocus = null;
  const farEl = h('<div class="far-clusters" data-testid="far-clusters" hidden></div>');
  $('.map-panel', root).append(farEl);
  farEl.addEventListener('click', (ev) => {
    const b = ev.target.closest('button[data-focus]');
    if (!b) return;
    focusId = b.dataset.focus;
    map.userMoved = false;
    render();
  });
  const showFarClusters = (far, focus) => {
    farEl.hidden = !far.length;
    farEl.replaceChildren(...far.slice(0, 5).map((c) => {
      const n = c.items.length;
      const km = focus ? distanceKm(focus, c) : 0;
      return h(`<button type="button" data-focus="${esc(c.items[0].s.meta.id)}" title="${esc(c.items.map((it) => it.s.meta.id).join(', '))}">${n} session${n === 1 ? '' : 's'} ${fmt(km, 0)} km away: show</button>`);
    }));
  };
  const schedule = () => { if (!timer) timer = setTimeout(render, 300); };
  // "seen N s ago" moves on between renders.
  const ticker = setInterval(() => {
    for (const el of root.querySelectorAll('[data-seen-ms]')) el.textContent = agoText(el.dataset.seenMs === '' ? NaN : Number(el.dataset.seenMs));
  }, 1000);

  root.querySelector('thead').addEventListener('keydown', (ev) => { if (ev.key === 'Enter' || ev.key === ' ') { ev.preventDefault(); ev.target.click(); } });
  root.querySelector('thead').addEventListener('click', (ev) => {
    const k = ev.target.closest('th')?.dataset.sort;
    if (!k) return;
    if (k === sortKey) sortDir = -sortDir; else { sortKey = k; sortDir = k === 'last' || k === 'sigma' ? -1 : 1; }
    render();
  });
  filterEl.addEventListener('input', schedule);
  stateEl.addEventListener('change', render);
  root.querySelector('tbody').addEventListener('click', (ev) => {
    const tr = ev.target.closest('tr');
    if (tr && !ev.target.closest('a')) location.hash = `#/session/${encodeURIComponent(tr.dataset.session)}`;
  });
  const onMsg = () => schedule();
  liveListeners.add(onMsg);
  const poll = setInterval(async () => {
    try { await refreshSessionList(); await fillLastEstimates(); schedule(); } catch { /* next time */ }
  }, 5000);
  render();
  fillLastEstimates().then(schedule);
  setTimeout(() => map.invalidate(), 0);
  return {
    destroy() {
      liveListeners.delete(onMsg);
      clearInterval(poll);
      clearInterval(ticker);
      clearTimeout(timer);
      map.remove();
    },
  };
}

// ---------------------------------------------------------------- one session

function sessionView(id) {
  const root = h(`<section class="session-view">
      <div class="session-head">
        <a href="#/sessions" class="back">← sessions</a>
        <h1 class="mono" id="session-id"></h1>
        <span id="session-meta" class="muted"></span>
        <span class="spacer"></span>
        <span class="exports">export
          <button type="button" data-format="geojson">GeoJSON</button>
          <button type="button" data-format="gpx">GPX</button>
          <button type="button" data-format="csv">CSV</button>
          <label class="inline"><input type="checkbox" id="smoothed"> smoothed</label>
        </span>
      </div>
      <div class="session-main">
        <div class="panel map-panel"><div class="map" id="session-map"></div>
          <div class="map-legend"><span><i class="l-track"></i>filtered track</span><span><i class="l-raw0"></i>GNSS A</span><span><i class="l-raw1"></i>GNSS B</span><span><i class="l-rej"></i>rejected</span><span><i class="l-sigma"></i>1σ</span></div>
        </div>
        <aside class="panel epoch-panel" id="epoch-panel">
          <h2>Epoch <span id="epoch-title"></span></h2>
          <dl id="epoch-values" class="values"></dl>
          <button type="button" id="explain-btn">Explain this epoch</button>
          <div id="explanation" class="explanation" hidden></div>
        </aside>
      </div>
      <div class="panel playback">
        <button type="button" id="play" aria-label="play">▶</button>
        <input type="range" id="slider" min="0" max="0" value="0" aria-label="epoch">
        <select id="speed" aria-label="speed"><option value="1">1×</option><option value="5" selected>5×</option><option value="20">20×</option></select>
        <span id="slider-label" class="mono"></span>
        <label class="inline"><input type="checkbox" id="follow" checked> follow live</label>
      </div>
      <div class="charts" id="charts"></div>
    </section>`);
  appEl.append(root);
  $('#session-id', root).textContent = id;
  const map = new MapView($('#session-map', root), mapOnline);
  const slider = $('#slider', root);
  const items = [];   // track items with explanation and raw epoch
  let index = 0, playing = null, loading = false, again = false, destroyed = false;
  let explainOpen = false;
  let building = null;  // the session's building (levels), once loaded

  const layers = {
    full: L.polyline([], { color: '#1f6feb', weight: 2, opacity: 0.25, interactive: false }).addTo(map.map),
    played: L.polyline([], { color: '#1f6feb', weight: 3, opacity: 0.9, interactive: false }).addTo(map.map),
    raw: L.layerGroup().addTo(map.map),
    rejected: L.layerGroup().addTo(map.map),
    sigma: L.circle([0, 0], { radius: 1, color: '#1f6feb', weight: 1.5, fillOpacity: 0.15, interactive: false }),
    dot: L.circleMarker([0, 0], { radius: 6, color: '#fff', weight: 2, fillColor: '#0b3d91', fillOpacity: 1 }),
  };

  const charts = $('#charts', root);
  const pick = (t) => { setIndex(nearestIndex(t)); };
  const cs = {
    sigma: new TimeChart(charts, { id: 'sigma', title: '1-sigma (m)', zero: true, onPick: pick, series: [] }),
    speed: new TimeChart(charts, { id: 'speed', title: 'speed (m/s)', zero: true, onPick: pick, series: [] }),
    gnss: new TimeChart(charts, { id: 'gnss', title: 'GNSS class', categories: gnssClasses.map((c) => c.replace('_', ' ')), onPick: pick, series: [] }),
    height: new TimeChart(charts, { id: 'height', title: 'height (m) · floor', onPick: pick, series: [] }),
    pressure: new TimeChart(charts, { id: 'pressure', title: 'pressure (hPa)', onPick: pick, series: [] }),
  };

  function nearestIndex(t) {
    let best = 0;
    for (let i = 0; i < items.length; ++i) if (Math.abs(items[i].t_s - t) < Math.abs(items[best].t_s - t)) best = i;
    return best;
  }

  function drawStatic() {
    const ll = items.filter((e) => e.valid && Number.isFinite(e.lat_deg)).map((e) => map.ll(e.lat_deg, e.lon_deg));
    layers.full.setLatLngs(ll);
    layers.raw.clearLayers();
    layers.rejected.clearLayers();
    let rejectedCount = 0, rawCount = 0;
    for (const e of items) {
      const readings = e.explanation?.readings || [];
      for (const fix of e.epoch?.gnss || []) {
        const r = readings.find((x) => x.reading === `gnss[${fix.receiver}]`);
        const pos = map.ll(fix.lat_deg, fix.lon_deg);
        const rejected = r && isRejected(r);
        ++rawCount;
        L.circleMarker(pos, { radius: 2.2, weight: 0, fillColor: fix.receiver === 0 ? '#e8890c' : '#8e44ad', fillOpacity: 0.7, interactive: false }).addTo(layers.raw);
        if (rejected) {
          ++rejectedCount;
          L.circleMarker(pos, { radius: 5, color: '#d1242f', weight: 2, fill: false })
            .bindTooltip(`t ${fmt(e.t_s, 1)} s: ${esc(explainReading(r))}`).addTo(layers.rejected);
        }
      }
      // rejected non-GNSS readings: marked on the track
      const other = readings.filter((r) => !r.reading.startsWith('gnss') && isRejected(r));
      if (other.length && e.valid) {
        ++rejectedCount;
        L.circleMarker(map.ll(e.lat_deg, e.lon_deg), { radius: 4, color: '#d1242f', weight: 1.5, fillColor: '#fff', fillOpacity: 1 })
          .bindTooltip(`t ${fmt(e.t_s, 1)} s: ${esc(other.map(explainReading).join('; '))}`).addTo(layers.rejected);
      }
    }
    root.dataset.rejected = rejectedCount;
    root.dataset.rawFixes = rawCount;
    const pts = (f) => items.map((e) => [e.t_s, f(e)]);
    const floorMarks = [];
    for (let i = 1; i < items.length; ++i)
      if (items[i].floor !== undefined && items[i - 1].floor !== undefined && items[i].floor !== items[i - 1].floor)
        floorMarks.push({ t: items[i].t_s, label: `floor ${items[i].floor}` });
    cs.sigma.update([{ name: 'horizontal 1σ', color: '#1f6feb', points: pts((e) => (e.valid ? e.sigma_m : null)) }]);
    cs.speed.update([
      { name: 'speed', color: '#1a7f37', points: pts((e) => (e.valid ? e.speed_mps : null)) },
      { name: 'GNSS speed', color: '#e8890c', points: pts((e) => e.epoch?.gnss?.[0]?.speed_mps ?? null) },
    ]);
    cs.gnss.update([{ name: 'class', color: '#8250df', step: true, points: pts((e) => { const k = gnssClasses.indexOf(e.situation?.gnss_class); return k < 0 ? null : k; }) }]);
    const hasFloor = items.some((e) => e.floor !== undefined);
    const heightSeries = [{ name: 'height', color: '#0969da', points: pts((e) => e.height_m ?? null) }];
    if (hasFloor) {
      // the floor drawn at its level's height (the session's building), else at 3 m a floor
      const levelHeight = (f) => building?.levels?.find((l) => l.ordinal === f)?.height_m ?? f * (building?.default_floor_height_m ?? 3);
      heightSeries.push({ name: building ? `floor (level height, ${building.name})` : 'floor (× 3 m)', color: '#bf3989', step: true, points: pts((e) => (e.floor === undefined ? null : levelHeight(e.floor))) });
    }
    cs.height.update(heightSeries, floorMarks);
    cs.pressure.update([0, 1].map((k) => ({
      name: `barometer ${k ? 'B' : 'A'}`, color: k ? '#8e44ad' : '#e8890c',
      points: pts((e) => e.epoch?.pressure?.find((p) => p.sensor === k)?.pressure_hpa ?? null),
    })).filter((s) => s.points.some((p) => p[1] !== null)), floorMarks);
    if (ll.length) map.fit(ll);
  }

  function setIndex(i, fromSlider = false) {
    if (!items.length) return;
    index = Math.max(0, Math.min(items.length - 1, i));
    if (!fromSlider) slider.value = index;
    const e = items[index];
    $('#slider-label', root).textContent = `epoch ${index + 1} / ${items.length} · t = ${fmt(e.t_s, 1)} s`;
    $('#epoch-title', root).textContent = `${index + 1} (t = ${fmt(e.t_s, 1)} s${e.seq !== undefined ? `, seq ${e.seq}` : ''})`;
    const played = [];
    for (let k = 0; k <= index; ++k) if (items[k].valid && Number.isFinite(items[k].lat_deg)) played.push(map.ll(items[k].lat_deg, items[k].lon_deg));
    layers.played.setLatLngs(played);
    if (e.valid && Number.isFinite(e.lat_deg)) {
      const pos = map.ll(e.lat_deg, e.lon_deg);
      layers.sigma.setLatLng(pos).setRadius(Math.max(e.sigma_m, 0.1)).addTo(map.map);
      layers.dot.setLatLng(pos).addTo(map.map);
    }
    const values = [
      ['mode', e.mode], ['valid', e.valid ? 'yes' : 'no'],
      ['1σ', e.valid ? `${fmt(e.sigma_m, 2)} m` : '–'],
      ['speed', e.valid ? `${fmt(e.speed_mps, 2)} m/s` : '–'],
      ['height', e.height_m !== undefined ? `${fmt(e.height_m, 2)} m` : '–'],
      ['floor', e.floor !== undefined ? `${e.floor}${e.floor_probability !== undefined ? ` (p ${fmt(e.floor_probability, 2)})` : ''}` : '–'],
      ['GNSS class', (e.situation?.gnss_class || '–').replace('_', ' ')],
      ['gait', e.situation?.gait || '–'],
      ['vertical', e.situation?.vertical || '–'],
      ['heading', e.valid ? `${fmt(e.heading_deg, 1)}° ± ${fmt(e.heading_sigma_deg, 1)}°` : '–'],
      ['magnetic dist.', e.situation?.magnetic_disturbance ? 'yes' : 'no'],
      ['flags', (e.flags || []).join(', ') || '–'],
      ['position', e.valid ? `${fmt(e.lat_deg, 6)}, ${fmt(e.lon_deg, 6)}` : '–'],
    ];
    const wide = new Set(['flags', 'position', 'heading', 'magnetic dist.']);
    $('#epoch-values', root).innerHTML = values.map(([k, v]) => `<dt>${esc(k)}</dt><dd${wide.has(k) ? ' class="wide"' : ''}>${esc(String(v))}</dd>`).join('');
    for (const c of Object.values(cs)) c.setCursor(e.t_s);
    if (explainOpen) showExplanation();
  }

  function showExplanation() {
    const e = items[index];
    const box = $('#explanation', root);
    box.hidden = false;
    explainOpen = true;
    $('#explain-btn', root).textContent = 'Hide explanation';
    const ex = e.explanation;
    if (!ex) { box.innerHTML = '<p class="muted">No explanation stored for this epoch.</p>'; return; }
    const rows = ex.readings.map((r) => `<tr class="${isRejected(r) ? 'rejected' : r.verdict === 'downweight' ? 'down' : ''}">
        <td class="mono">${esc(r.reading)}</td><td>${esc(r.verdict)}</td><td>${esc(readingSigma(r) || '–')}</td>
        <td>${esc(r.filter || '–')}</td><td>${r.test_statistic !== undefined ? fmt(r.test_statistic, 2) : '–'}</td></tr>`).join('');
    const words = ex.readings.map((r) => `<li>${esc(explainReading(r))}</li>`).join('');
    const reasons = ex.reasons.length
      ? `<ul class="reasons">${ex.reasons.map((r) => `<li><b>${esc(r.reading || '')}</b> ${esc(r.text)} <span class="muted mono">${esc(r.code)}${r.rule ? ` · ${esc(r.rule)}` : ''}</span></li>`).join('')}</ul>`
      : '<p class="muted">The prefilter gave no reasons for this epoch (nothing out of the ordinary).</p>';
    box.innerHTML = `<h3>Prefilter verdicts</h3>
      <table class="verdicts"><thead><tr><th>reading</th><th>verdict</th><th>σ</th><th>filter</th><th>test</th></tr></thead><tbody>${rows}</tbody></table>
      <h3>In words</h3><ul class="words">${words}</ul><h3>Reasons</h3>${reasons}`;
  }

  $('#explain-btn', root).addEventListener('click', () => {
    if (explainOpen) {
      explainOpen = false;
      $('#explanation', root).hidden = true;
      $('#explain-btn', root).textContent = 'Explain this epoch';
    } else {
      showExplanation();
    }
  });
  slider.addEventListener('input', () => { stopPlay(); setIndex(Number(slider.value), true); });
  const stopPlay = () => { if (playing) { clearInterval(playing); playing = null; $('#play', root).textContent = '▶'; } };
  $('#play', root).addEventListener('click', () => {
    if (playing) return stopPlay();
    if (index >= items.length - 1) setIndex(0);
    $('#play', root).textContent = '❚❚';
    playing = setInterval(() => {
      const step = Number($('#speed', root).value);
      if (index >= items.length - 1) return stopPlay();
      setIndex(index + step);
    }, 100);
  });
  for (const b of root.querySelectorAll('.exports button')) {
    b.addEventListener('click', async () => {
      const format = b.dataset.format;
      const smoothed = $('#smoothed', root).checked ? '&smoothed=true' : '';
      const ext = { geojson: 'geojson', gpx: 'gpx', csv: 'csv' }[format];
      b.disabled = true;
      try {
        await download(`/v1/sessions/${encodeURIComponent(id)}/track?format=${format}${smoothed}`, `${id}${smoothed ? '.smoothed' : ''}.${ext}`);
      } catch (e) {
        alert(`Export failed: ${e.message}`);
      } finally {
        b.disabled = false;
      }
    });
  }

  async function load() {
    if (loading) { again = true; return; }
    loading = true;
    try {
      const meta = await api(`/v1/sessions/${encodeURIComponent(id)}`);
      $('#session-meta', root).textContent = `${meta.user} · ${meta.device_profile} · ${meta.motion_model} model · ${meta.state} · ${meta.epochs} epochs`;
      root.dataset.state = meta.state;
      if (meta.building_id && building === null) {
        try { building = await api(`/v1/buildings/${encodeURIComponent(meta.building_id)}`); } catch { building = undefined; }
      }
      const more = await fetchTrack(id, '&explain=true&raw=true', items.length);
      if (destroyed) return;
      const atEnd = index >= items.length - 1;
      items.push(...more);
      root.dataset.points = items.length;
      slider.max = Math.max(0, items.length - 1);
      if (more.length) drawStatic();
      if (more.length && (atEnd && $('#follow', root).checked && !playing)) setIndex(items.length - 1);
      else setIndex(index);
    } catch (e) {
      $('#session-meta', root).textContent = e.status === 404 ? 'no such session' : `cannot load: ${e.message}`;
    } finally {
      loading = false;
      if (again && !destroyed) { again = false; load(); }
    }
  }
  let liveTimer = null;
  const onMsg = (msg) => {
    if (msg.session_id !== id || liveTimer) return;
    liveTimer = setTimeout(() => { liveTimer = null; load(); }, 500);
  };
  liveListeners.add(onMsg);
  load();
  setTimeout(() => map.invalidate(), 0);
  return {
    destroy() {
      destroyed = true;
      stopPlay();
      clearTimeout(liveTimer);
      liveListeners.delete(onMsg);
      map.remove();
    },
  };
}

// ---------------------------------------------------------------- buildings

function characteristicCurve(c, dh) {
  const [b, a, cc] = c.coefficients;
  if (c.model === 'parabolic') return b + a * dh + cc * dh * dh;
  if (c.model === 'hyperbolic') return b + (a * dh) / (1 + cc * dh);
  return b + a * dh;
}

function buildingsView(selected) {
  const root = h(`<section class="buildings-view">
      <div class="panel"><h2>Buildings</h2><ul class="building-list" id="building-list"><li class="muted">loading…</li></ul></div>
      <div class="panel" id="building-detail"><p class="muted">Choose a building.</p></div>
    </section>`);
  appEl.append(root);
  (async () => {
    let list;
    try { list = (await api('/v1/buildings')).items || []; } catch (e) {
      $('#building-list', root).innerHTML = `<li class="error">${esc(e.message)}</li>`;
      return;
    }
    $('#building-list', root).innerHTML = list.length
      ? list.map((b) => `<li><a href="#/buildings/${encodeURIComponent(b.id)}" class="${b.id === selected ? 'active' : ''}">${esc(b.name)}</a> <span class="muted mono">${esc(b.id)}</span></li>`).join('')
      : '<li class="muted">No buildings yet (admins create them with POST /v1/buildings).</li>';
    if (!selected && list.length) selected = list[0].id;
    if (!selected) return;
    const detail = $('#building-detail', root);
    try {
      const [b, hist] = await Promise.all([api(`/v1/buildings/${encodeURIComponent(selected)}`),
        api(`/v1/buildings/${encodeURIComponent(selected)}/characteristics`)]);
      const c = b.active_characteristic || b.characteristic || (hist.items || []).find((x) => x.active);
      detail.innerHTML = `<h2>${esc(b.name)}</h2>
        <p class="muted">default floor height ${fmt(b.default_floor_height_m, 2)} m</p>
        <h3>Levels</h3>
        <table class="levels"><thead><tr><th>ordinal</th><th>name</th><th>height m</th></tr></thead>
        <tbody>${(b.levels || []).map((l) => `<tr><td>${l.ordinal}</td><td>${esc(l.name || '')}</td><td>${fmt(l.height_m, 2)}</td></tr>`).join('')}</tbody></table>
        <h3>Active characteristic</h3><div id="char-summary"></div><div id="char-plot"></div>
        <h3>History</h3>
        <table class="history"><thead><tr><th>created</th><th>model</th><th>coefficients [b, a, c]</th><th>r.m.s. hPa</th><th>dof</th><th></th></tr></thead>
        <tbody>${(hist.items || []).map((x) => `<tr><td>${esc(x.created)}</td><td>${esc(x.model)}</td><td class="mono">${x.coefficients.map((v) => fmt(v, 5)).join(', ')}</td><td>${fmt(x.residual_rms_hpa, 4)}</td><td>${x.degrees_of_freedom}</td><td>${x.active ? '<b>active</b>' : ''}</td></tr>`).join('') || '<tr><td colspan="6" class="muted">no calibration yet</td></tr>'}</tbody></table>`;
      if (!c) { $('#char-summary', detail).innerHTML = '<p class="muted">No characteristic yet: the default floor height is used.</p>'; return; }
      $('#char-summary', detail).innerHTML = `<p><b>${esc(c.model)}</b> · b ${fmt(c.coefficients[0], 4)} hPa · a ${fmt(c.coefficients[1], 5)} hPa/m · c ${fmt(c.coefficients[2], 6)}
        · t-values ${c.t_values.map((v) => fmt(v, 1)).join(' / ')} (t<sub>crit</sub> ${fmt(c.t_critical, 2)}) · residual r.m.s. ${fmt(c.residual_rms_hpa, 4)} hPa
        · σ0 ${fmt(c.sigma0_hpa, 4)} hPa · ${c.readings} readings on ${c.levels} levels</p>`;
      // Calibration readings: from the campaign when the server gives them, else the levels.
      const readings = c.calibration?.readings || c.calibration_readings || [];
      const hRef = c.reference_height_m, pRef = c.reference_pressure_hpa;
      const points = readings.filter((r) => r.height_m !== undefined).map((r) => [r.height_m - hRef, pRef - r.pressure_hpa]);
      const residuals = points.map(([dh, dp]) => dp - characteristicCurve(c, dh));
      const heights = (b.levels || []).map((l) => l.height_m - hRef);
      const lo = Math.min(0, ...heights, ...points.map((p) => p[0])), hi = Math.max(1, ...heights, ...points.map((p) => p[0]));
      const curve = Array.from({ length: 41 }, (_, i) => { const dh = lo + ((hi - lo) * i) / 40; return [dh, characteristicCurve(c, dh)]; });
      xyPlot($('#char-plot', detail), { title: points.length ? 'dp against dh: fitted curve, calibration readings, residuals (whiskers, scaled)' : 'dp against dh: fitted curve at the levels (this server does not list the campaign readings)', xLabel: 'dh = h − h_ref (m)', yLabel: 'dp = p_ref − p (hPa)', points: points.length ? points : heights.map((dh) => [dh, characteristicCurve(c, dh)]), curve, residuals });
      if (points.length)
        $('#char-plot', detail).insertAdjacentHTML('beforeend', `<p class="muted">residuals (hPa): ${residuals.map((r) => fmt(r, 4)).join(', ')}</p>`);
    } catch (e) {
      detail.innerHTML = `<p class="error">${esc(e.message)}</p>`;
    }
  })();
  return { destroy() {} };
}

// ---------------------------------------------------------------- rule base

function rulesView() {
  const root = h(`<section class="rules-view">
      <div class="panel"><h2>Service</h2><dl class="values" id="readyz"></dl></div>
      <div class="panel" id="rules-panel"><h2>Rule base</h2><p class="muted">loading…</p></div>
    </section>`);
  appEl.append(root);
  (async () => {
    try {
      const r = await (await fetch('/readyz')).json();
      $('#readyz', root).innerHTML = Object.entries(r).map(([k, v]) => `<dt>${esc(k)}</dt><dd>${esc(typeof v === 'object' ? JSON.stringify(v) : String(v))}</dd>`).join('');
    } catch (e) {
      $('#readyz', root).innerHTML = `<dd class="error">${esc(e.message)}</dd>`;
    }
    const panel = $('#rules-panel', root);
    let rules;
    try {
      rules = await api('/v1/rules');
    } catch (e) {
      panel.innerHTML = `<h2>Rule base</h2><p class="muted" data-testid="rules-unavailable">${e.status === 404 ? 'This server does not offer GET /v1/rules; the active prefilter and its version are shown beside (from /readyz).' : esc(e.message)}</p>`;
      return;
    }
    const active = rules.active || {};
    const files = active.files || [];
    const firings = (rules.firings || []).map((f) => [f.rule, f.count]);
    const top = Math.max(1, ...firings.map((f) => f[1]));
    const history = rules.activations || [];
    panel.innerHTML = `<h2>Rule base <span class="mono" id="rules-version">${esc(active.version || '')}</span></h2>
      <p class="muted">prefilter ${esc(rules.prefilter || '')}${rules.swappable ? ' · can be swapped at run time' : ''}${active.activation ? ` · active since ${esc(active.activation.activated)} (${esc(active.activation.source)})` : ''}</p>
      <h3>Files (load order)</h3><ol class="files">${files.map((f) => `<li class="mono">${esc(typeof f === 'string' ? f : f.name)}</li>`).join('') || '<li class="muted">none (no knowledge base)</li>'}</ol>
      <h3>Firing counts since start</h3>
      <table class="firing"><thead><tr><th>rule</th><th>fired</th><th></th></tr></thead><tbody>
      ${firings.map(([rule, n]) => `<tr><td class="mono">${esc(rule)}</td><td>${n}</td><td><span class="bar" style="width:${Math.round((160 * n) / top)}px"></span></td></tr>`).join('') || '<tr><td colspan="3" class="muted">no rule has fired yet</td></tr>'}
      </tbody></table>
      <h3>Activations</h3>
      <table class="activations"><thead><tr><th>#</th><th>version</th><th>source</th><th>by</th><th>when</th></tr></thead><tbody>
      ${history.map((a) => `<tr><td>${a.n}</td><td class="mono">${esc(a.version)}</td><td>${esc(a.source)}</td><td class="mono">${esc(a.activated_by || '')}</td><td>${esc(a.activated)}</td></tr>`).join('') || '<tr><td colspan="5" class="muted">none recorded</td></tr>'}
      </tbody></table>
      <h3>Check a candidate</h3>
      <p class="muted">Admins: choose the candidate's <code>.clp</code> files (with <code>load-order.txt</code> to set their order) and its scenario tests (<code>.json</code>); the service checks them without activating (POST /v1/rules/check).</p>
      <input type="file" id="candidate-files" multiple accept=".clp,.json,.txt"> <button type="button" id="check-candidate">Check</button>
      <div id="candidate-report"></div>`;
    $('#check-candidate', panel).addEventListener('click', async () => {
      const out = $('#candidate-report', panel);
      const chosen = [...$('#candidate-files', panel).files];
      if (!chosen.length) { out.innerHTML = '<p class="error">Choose files first.</p>'; return; }
      const texts = await Promise.all(chosen.map(async (f) => [f.name, await f.text()]));
      const order = texts.find(([n]) => n === 'load-order.txt')?.[1].split('\n').map((l) => l.trim()).filter((l) => l && !l.startsWith('#')) || [];
      const rank = (n) => { const i = order.indexOf(n); return i < 0 ? order.length : i; };
      const clp = texts.filter(([n]) => n.endsWith('.clp')).sort((a, b) => rank(a[0]) - rank(b[0]));
      const tests = texts.filter(([n]) => n.endsWith('.json'));
      out.innerHTML = '<p class="muted">checking…</p>';
      try {
        const res = await fetch('/v1/rules/check', {
          method: 'POST',
          headers: { Authorization: `Bearer ${auth.key}`, 'Content-Type': 'application/json' },
          body: JSON.stringify({ files: clp.map(([name, text]) => ({ name, text })), tests: tests.map(([name, text]) => ({ name, text })) }),
        });
        const body = await res.json();
        out.innerHTML = res.status === 403 ? '<p class="error">Only admin keys may check candidates.</p>'
          : `<div class="candidate"><b>${esc(body.status || body.code || res.status)}</b> <span class="mono">${esc(body.version || '')}</span> ${esc(body.detail || '')}
             ${(body.problems || []).length ? `<ul>${body.problems.map((p) => `<li>${esc(typeof p === 'string' ? p : JSON.stringify(p))}</li>`).join('')}</ul>` : ''}
             <pre>${esc(JSON.stringify(body.report ?? body, null, 2))}</pre></div>`;
      } catch (e) {
        out.innerHTML = `<p class="error">${esc(e.message)}</p>`;
      }
    });
  })();
  return { destroy() {} };
}

// ---------------------------------------------------------------- start

if (auth.key) {
  checkKey(auth.key).then(enter, () => signOut('Please sign in again.'));
} else {
  showSignin();
}
