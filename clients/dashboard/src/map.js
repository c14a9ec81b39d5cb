// The map: Leaflet with OpenStreetMap tiles when they can be reached, else a plain local-metres
// view (Leaflet's CRS.Simple in metres north/east of a reference point, with a grid and a scale
// bar), so that the dashboard works with no network beyond the service.
import * as L from './vendor/leaflet/leaflet-src.esm.js';

export { L };

const kTileUrl = 'https://tile.openstreetmap.org/{z}/{x}/{y}.png';
const kProbeTile = 'https://tile.openstreetmap.org/0/0/0.png';
const kMetresPerDegLat = 111320;

let tilesReachable = null;

/** Whether OSM tiles load (one probe tile, once per page; false after timeoutMs). */
export function detectTiles(timeoutMs = 2500) {
  if (!tilesReachable) {
    tilesReachable = new Promise((resolve) => {
      if (navigator.onLine === false) { resolve(false); return; }
      const img = new Image();
      const timer = setTimeout(() => { img.src = ''; resolve(false); }, timeoutMs);
      img.onload = () => { clearTimeout(timer); resolve(img.naturalWidth > 0); };
      img.onerror = () => { clearTimeout(timer); resolve(false); };
      img.src = `${kProbeTile}?probe=${Date.now()}`;
    });
  }
  return tilesReachable;
}

function niceStep(span) {
  const raw = span / 8;
  const p = 10 ** Math.floor(Math.log10(raw));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

/** Grid lines in local metres, drawn on a canvas under Leaflet's panes. */
class MetreGrid {
  constructor(view) {
    this.view = view;
    const map = view.map;
    this.canvas = document.createElement('canvas');
    this.canvas.className = 'metre-grid';
    map.getContainer().prepend(this.canvas);
    map.on('move zoom resize viewreset', () => this.draw());
  }

  draw() {
    const map = this.view.map;
    const size = map.getSize();
    const dpr = window.devicePixelRatio || 1;
    const c = this.canvas;
    c.width = size.x * dpr;
    c.height = size.y * dpr;
    c.style.width = `${size.x}px`;
    c.style.height = `${size.y}px`;
    const g = c.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = '#f6f7f4';
    g.fillRect(0, 0, size.x, size.y);
    const b = map.getBounds();
    const south = b.getSouth(), north = b.getNorth(), west = b.getWest(), east = b.getEast();
    const step = niceStep(Math.max(north - south, east - west));
    g.font = '11px system-ui, sans-serif';
    g.lineWidth = 1;
    const toPx = (n, e) => map.latLngToContainerPoint([n, e]);
    for (let e = Math.ceil(west / step) * step; e <= east; e += step) {
      const x = Math.round(toPx(0, e).x) + 0.5;
      g.strokeStyle = Math.abs(e) < step / 2 ? '#8a8f99' : '#d9dcd3';
      g.beginPath(); g.moveTo(x, 0); g.lineTo(x, size.y); g.stroke();
      g.fillStyle = '#5b616b';
      if (x < size.x - 150) g.fillText(`${Math.round(e)} m E`, x + 3, size.y - 6);  // not under the scale bar
    }
    for (let n = Math.ceil(south / step) * step; n <= north; n += step) {
      const y = Math.round(toPx(n, 0).y) + 0.5;
      g.strokeStyle = Math.abs(n) < step / 2 ? '#8a8f99' : '#d9dcd3';
      g.beginPath(); g.moveTo(0, y); g.lineTo(size.x, y); g.stroke();
      g.fillStyle = '#5b616b';
      if (y > 84 && y < size.y - 20) g.fillText(`${Math.round(n)} m N`, 4, y - 3);  // not under the zoom buttons
    }
  }
}

/** A metric scale bar for any CRS: the longest round length under 120 px. */
const ScaleBar = L.Control.extend({
  options: { position: 'bottomright' },
  onAdd(map) {
    this.el = L.DomUtil.create('div', 'scale-bar');
    this.el.setAttribute('data-testid', 'scale-bar');
    map.on('move zoom resize', () => this.update());
    this._map = map;
    setTimeout(() => this.update(), 0);
    return this.el;
  },
  update() {
    const map = this._map;
    const y = map.getSize().y / 2;
    const a = map.containerPointToLatLng([0, y]), b = map.containerPointToLatLng([120, y]);
    const metresPer120 = Math.abs(b.lng - a.lng);
    if (!(metresPer120 > 0)) return;
    const p = 10 ** Math.floor(Math.log10(metresPer120));
    let len = p;
    for (const m of [1, 2, 5]) if (m * p <= metresPer120) len = m * p;
    this.el.style.width = `${Math.round((120 * len) / metresPer120)}px`;
    this.el.textContent = len >= 1000 ? `${len / 1000} km` : `${len} m`;
  },
});

export class MapView {
  /** online: OSM tiles (Web Mercator); else local metres around the first point shown. */
  constructor(el, online) {
    this.online = online;
    this.ref = null;
    this.map = L.map(el, {
      crs: online ? L.CRS.EPSG3857 : L.CRS.Simple,
      preferCanvas: true,
      zoomSnap: 0.25,
      minZoom: online ? 2 : -8,
      maxZoom: online ? 20 : 6,
      attributionControl: online,
    });
    el.dataset.mapMode = online ? 'osm' : 'local-metres';
    if (online) {
      L.tileLayer(kTileUrl, { maxZoom: 19, attribution: '&copy; OpenStreetMap contributors' }).addTo(this.map);
      L.control.scale({ imperial: false, position: 'bottomleft' }).addTo(this.map);
    } else {
      this.grid = new MetreGrid(this);
      new ScaleBar().addTo(this.map);
      const note = L.control({ position: 'topright' });
      note.onAdd = () => {
        const d = L.DomUtil.create('div', 'map-note');
        d.setAttribute('data-testid', 'local-metres-note');
        d.textContent = 'local metres (no map tiles reachable)';
        this.noteEl = d;
        return d;
      };
      note.addTo(this.map);
    }
    this.map.setView(online ? [48.2, 16.37] : [0, 0], online ? 15 : 0);
    // Views follow the data until the user pans or zooms.
    this.userMoved = false;
    const moved = () => { this.userMoved = true; };
    this.map.on('dragstart', moved);
    el.addEventListener('wheel', moved, { passive: true });
    el.addEventListener('dblclick', moved);
    el.addEventListener('click', (ev) => { if (ev.target.closest('.leaflet-control-zoom')) moved(); });
    if (this.grid) this.grid.draw();
  }

  /** The Leaflet position of a WGS84 point (local mode: metres [north, east] of the reference). */
  ll(lat, lon) {
    if (this.online) return [lat, lon];
    if (!this.ref) {
      this.ref = { lat, lon, cos: Math.cos((lat * Math.PI) / 180) };
      if (this.noteEl) this.noteEl.textContent = `local metres from ${lat.toFixed(5)}, ${lon.toFixed(5)} (no map tiles reachable)`;
    }
    return [(lat - this.ref.lat) * kMetresPerDegLat, (lon - this.ref.lon) * kMetresPerDegLat * this.ref.cos];
  }

  /** Fits the view to Leaflet positions (at least 20 m across), unless the user moved the map. */
  fit(points, force = false) {
    if (!points.length || (this.userMoved && !force)) return;
    let bounds = L.latLngBounds(points);
    // after the first fit only zoom out, when something left the view (cheap with many sessions)
    if (this.fitted && !force && this.map.getBounds().contains(bounds)) return;
    this.fitted = true;
    if (!this.online) {
      const c = bounds.getCenter();
      bounds = bounds.extend([c.lat - 10, c.lng - 10]).extend([c.lat + 10, c.lng + 10]);
    }
    this.map.fitBounds(bounds, { paddingTopLeft: [24, 48], paddingBottomRight: [24, 28], maxZoom: this.online ? 19 : 4, animate: false });
  }

  invalidate() {
    this.map.invalidateSize();
    if (this.grid) this.grid.draw();
  }

  remove() { this.map.remove(); }
}
