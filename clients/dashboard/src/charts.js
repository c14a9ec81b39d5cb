// Small SVG time charts: one or two series over t_s, a cursor at the current epoch, optional
// vertical marks (floor changes) and categorical axes (GNSS class). Clicking picks a time.
const kNs = 'http://www.w3.org/2000/svg';

function el(name, attrs = {}, parent) {
  const e = document.createElementNS(kNs, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.append(e);
  return e;
}

function ticks(lo, hi, count = 4) {
  const span = hi - lo || 1;
  const raw = span / count;
  const p = 10 ** Math.floor(Math.log10(raw));
  let step = p;
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) { step = m * p; break; }
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(Number(v.toFixed(10)));
  return out;
}

export class TimeChart {
  /**
   * options: title, unit, series: [{name, color, points: [[t, v|null]], step?}], categories?
   * (labels for 0..n-1 on the value axis), marks: [{t, label}], onPick(t).
   */
  constructor(container, options) {
    this.o = options;
    this.box = document.createElement('figure');
    this.box.className = 'chart';
    if (options.id) this.box.dataset.chart = options.id;
    const cap = document.createElement('figcaption');
    cap.textContent = options.title;
    this.legend = document.createElement('span');
    this.legend.className = 'legend';
    cap.append(this.legend);
    this.box.append(cap);
    this.svg = el('svg', { class: 'chart-svg', preserveAspectRatio: 'none' });
    this.box.append(this.svg);
    container.append(this.box);
    this.svg.addEventListener('click', (ev) => {
      if (!this.scale || !this.o.onPick) return;
      const r = this.svg.getBoundingClientRect();
      this.o.onPick(this.scale.tOf(ev.clientX - r.left));
    });
    new ResizeObserver(() => this.draw()).observe(this.box);
  }

  update(series, marks = this.o.marks || []) {
    this.o.series = series;
    this.o.marks = marks;
    this.draw();
  }

  setCursor(t) {
    this.cursorT = t;
    this.drawCursor();
  }

  draw() {
    const svg = this.svg;
    const w = svg.clientWidth || 300, h = svg.clientHeight || 120;
    svg.setAttribute('viewBox', `0 0 ${w} ${h}`);
    svg.replaceChildren();
    const padL = this.o.categories ? 64 : 46, padR = 8, padT = 6, padB = 18;
    const all = this.o.series.flatMap((s) => s.points);
    this.legend.replaceChildren(...this.o.series.map((s) => {
      const sp = document.createElement('span');
      sp.innerHTML = `<i style="background:${s.color}"></i>`;
      sp.append(s.name);
      return sp;
    }));
    if (!all.length) {
      el('text', { x: w / 2, y: h / 2, 'text-anchor': 'middle', class: 'muted' }, svg).textContent = 'no data';
      this.scale = null;
      return;
    }
    let t0 = Infinity, t1 = -Infinity, v0 = Infinity, v1 = -Infinity;
    for (const [t, v] of all) {
      t0 = Math.min(t0, t); t1 = Math.max(t1, t);
      if (v !== null && Number.isFinite(v)) { v0 = Math.min(v0, v); v1 = Math.max(v1, v); }
    }
    if (this.o.categories) { v0 = -0.5; v1 = this.o.categories.length - 0.5; }
    if (!Number.isFinite(v0)) { v0 = 0; v1 = 1; }
    if (this.o.zero && v0 > 0) v0 = 0;
    if (v1 - v0 < 1e-9) { v0 -= 0.5; v1 += 0.5; }
    const pad = this.o.categories ? 0 : (v1 - v0) * 0.08;
    v0 -= pad; v1 += pad;
    if (t1 <= t0) t1 = t0 + 1;
    const x = (t) => padL + ((t - t0) / (t1 - t0)) * (w - padL - padR);
    const y = (v) => padT + (1 - (v - v0) / (v1 - v0)) * (h - padT - padB);
    this.scale = { x, tOf: (px) => t0 + ((px - padL) / (w - padL - padR)) * (t1 - t0), h, padT, padB };
    const axis = el('g', { class: 'axis' }, svg);
    const vt = this.o.categories ? this.o.categories.map((_, i) => i) : ticks(v0, v1, 3);
    for (const v of vt) {
      el('line', { x1: padL, x2: w - padR, y1: y(v), y2: y(v), class: 'grid' }, axis);
      el('text', { x: padL - 4, y: y(v) + 4, 'text-anchor': 'end' }, axis).textContent =
        this.o.categories ? this.o.categories[v] : `${v}`;
    }
    for (const t of ticks(t0, t1, 6))
      el('text', { x: x(t), y: h - 4, 'text-anchor': 'middle' }, axis).textContent = `${t} s`;
    for (const m of this.o.marks || []) {
      el('line', { x1: x(m.t), x2: x(m.t), y1: padT, y2: h - padB, class: 'mark' }, svg);
      if (m.label) el('text', { x: x(m.t) + 3, y: padT + 10, class: 'mark-label' }, svg).textContent = m.label;
    }
    for (const s of this.o.series) {
      let d = '', pen = false, lastY = 0;
      for (const [t, v] of s.points) {
        if (v === null || !Number.isFinite(v)) { pen = false; continue; }
        const px = x(t).toFixed(1), py = y(v).toFixed(1);
        if (!pen) d += `M${px},${py}`;
        else d += s.step ? `H${px}V${py}` : `L${px},${py}`;
        pen = true;
        lastY = py;
      }
      void lastY;
      el('path', { d, fill: 'none', stroke: s.color, 'stroke-width': 1.6, 'vector-effect': 'non-scaling-stroke' }, svg);
    }
    this.cursor = el('line', { class: 'cursor', y1: padT, y2: h - padB }, svg);
    this.drawCursor();
  }

  drawCursor() {
    if (!this.cursor || !this.scale || this.cursorT === undefined) return;
    const px = this.scale.x(this.cursorT);
    this.cursor.setAttribute('x1', px);
    this.cursor.setAttribute('x2', px);
  }
}

/** A plain x/y scatter-and-curve plot (the building characteristic). */
export function xyPlot(container, { title, xLabel, yLabel, points = [], curve = [], residuals = [] }) {
  const fig = document.createElement('figure');
  fig.className = 'chart xy';
  const cap = document.createElement('figcaption');
  cap.textContent = title;
  fig.append(cap);
  const w = 520, h = 300, padL = 56, padR = 12, padT = 10, padB = 36;
  const svg = el('svg', { class: 'chart-svg', viewBox: `0 0 ${w} ${h}` });
  fig.append(svg);
  container.append(fig);
  const xs = [...points.map((p) => p[0]), ...curve.map((p) => p[0])];
  const ys = [...points.map((p) => p[1]), ...curve.map((p) => p[1])];
  if (!xs.length) {
    el('text', { x: w / 2, y: h / 2, 'text-anchor': 'middle', class: 'muted' }, svg).textContent = 'no data';
    return fig;
  }
  let x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  if (x1 - x0 < 1e-9) { x0 -= 1; x1 += 1; }
  if (y1 - y0 < 1e-9) { y0 -= 0.1; y1 += 0.1; }
  const px = (v) => padL + ((v - x0) / (x1 - x0)) * (w - padL - padR);
  const py = (v) => padT + (1 - (v - y0) / (y1 - y0)) * (h - padT - padB);
  const axis = el('g', { class: 'axis' }, svg);
  for (const v of ticks(y0, y1, 4)) {
    el('line', { x1: padL, x2: w - padR, y1: py(v), y2: py(v), class: 'grid' }, axis);
    el('text', { x: padL - 4, y: py(v) + 4, 'text-anchor': 'end' }, axis).textContent = `${v}`;
  }
  for (const v of ticks(x0, x1, 6)) el('text', { x: px(v), y: h - 20, 'text-anchor': 'middle' }, axis).textContent = `${v}`;
  el('text', { x: (w + padL) / 2, y: h - 4, 'text-anchor': 'middle' }, axis).textContent = xLabel;
  const yl = el('text', { x: 12, y: h / 2, 'text-anchor': 'middle', transform: `rotate(-90 12 ${h / 2})` }, axis);
  yl.textContent = yLabel;
  if (curve.length)
    el('path', { d: curve.map((p, i) => `${i ? 'L' : 'M'}${px(p[0]).toFixed(1)},${py(p[1]).toFixed(1)}`).join(''), fill: 'none', stroke: '#1f6feb', 'stroke-width': 2 }, svg);
  const scale = residuals.length ? Math.max(...residuals.map((r) => Math.abs(r))) || 1 : 1;
  points.forEach((p, i) => {
    if (residuals.length) {
      // residual whiskers, exaggerated to 30 px for the largest
      const dy = (residuals[i] / scale) * 30;
      el('line', { x1: px(p[0]) + 6, x2: px(p[0]) + 6, y1: py(p[1]), y2: py(p[1]) - dy, class: 'residual' }, svg);
    }
    el('circle', { cx: px(p[0]), cy: py(p[1]), r: 3.5, class: 'reading' }, svg);
  });
  return fig;
}
