// uPlot charts with units on every axis (vendored: web-ui/vendor/uplot, a global `uPlot`).
// `chart(el, spec, data)`: spec = {title, x: {label, log, time}, y: {label, range, digits, extra},
// y2: {label, range}, series: [{label, color, dash, width, scale: 'y'|'y2', step, points, fill}],
// height, link: 'key', marks: {events: [{t_s, label, kind}], segments: [{from_s, to_s, label}]},
// levels: [{value, color, dash, label}] (horizontal lines: bounds), bands: [{low, high, color, label}],
// boxes: [{kind, from_s, to_s, low, high, fill, stroke, dash, at_s}] (a band over a time span: a
// step's settling band; `at_s` a tick across it), key: [{color, outline, label}] (their key)}.
//
// Charts given the same `link` key share their cursor (a hover on one sets the legend of all)
// and their x range (a zoom on one zooms all; a double click resets all). A legend shows the
// latest value while the cursor is off the plot. Every chart carries a summary table of its
// series (first, last, min, max) as its text alternative.

/** Curve colours: the Okabe–Ito palette (told apart with the common colour-vision
 *  deficiencies), each a style.css variable so the dark theme has its own shade; the
 *  measured trace (`run`) is blue and drawn widest. */
export const COLORS = {
  run: 'var(--c-run)', ref: 'var(--fg)', pred: 'var(--c-pred)', cmd: 'var(--c-cmd)', cav: 'var(--c-run)', fin: 'var(--c-fin)',
  gust: 'var(--c-gust)', force: 'var(--c-force)', spec: '#c62828', fail: '#c62828', bound: '#c62828', baseline: '#0b7a4a',
  palette: ['var(--c-run)', 'var(--c-pred)', 'var(--c-fin)', 'var(--c-gust)', 'var(--c-cmd)', 'var(--c-sky)', 'var(--c-yellow)'],
};

/** A chart height that suits the screen: taller on a wall display, never below 180 px. */
export function heightFor(rows = 2) {
  return Math.max(180, Math.min(520, Math.round((window.innerHeight - 220) / rows)));
}

/** Every chart on the page; the router releases a page's charts when the page is left. */
const active = new Set();
/** Linked charts by key: a zoom on one is applied to the others. */
const groups = new Map();

/** Destroys the charts drawn inside `view` and disconnects their ResizeObservers. */
export function releaseCharts(view) {
  for (const u of [...active]) if (view.contains(u.root)) u.release();
}

/** The page's colours for what the canvas draws itself (axes, grid, marks), from style.css. */
function theme() {
  const css = getComputedStyle(document.documentElement);
  const v = (name, dflt) => (css.getPropertyValue(name) || '').trim() || dflt;
  return { fg: v('--fg', '#1d2330'), grid: v('--grid', '#e6e9ef'), mark: v('--mark', '#5b6475'), shade: v('--shade', 'rgba(36, 88, 179, 0.06)') };
}

/** A readable tick: at most 4 significant digits, no exponent for the usual ranges, so a log
 *  axis that starts at 0.01 Hz reads 0.01, never "0". */
export function tick(v) {
  if (v === null || v === undefined || !Number.isFinite(v)) return '';
  if (v === 0) return '0';
  const a = Math.abs(v);
  if (a >= 1e-4 && a < 1e6) return String(Number(v.toPrecision(4)));
  return v.toExponential(1);
}

/** A legend's value to the decimals its axis span `[min, max]` calls for (three
 *  significant digits of the span), never an exponent; a value that rounds to zero is 0. */
export function legendNum(v, min, max) {
  if (v === null || v === undefined || !Number.isFinite(v)) return '—';
  const span = Number.isFinite(min) && Number.isFinite(max) && max > min ? max - min : (Math.abs(v) || 1);
  const d = Math.min(6, Math.max(0, 3 - Math.floor(Math.log10(span))));
  const s = v.toFixed(d);
  return Number(s) === 0 ? '0' : s;
}

/** A range with room around it that stays sane for one point or a flat series: a time axis
 *  gets ±1 h around a single instant, a value axis ±10 % (or ±1 at zero). */
export function saneRange(min, max, { time = false, pad = 0.05 } = {}) {
  if (!Number.isFinite(min) || !Number.isFinite(max)) return time ? [Date.now() / 1000 - 3600, Date.now() / 1000 + 3600] : [0, 1];
  if (max - min <= Math.abs(max) * 1e-9) {
    const d = time ? 3600 : (Math.abs(min) * 0.1 || 1);
    return [min - d, max + d];
  }
  const d = (max - min) * pad;
  return [min - d, max + d];
}

function finite(arr) {
  return (arr || []).filter((v) => v !== null && v !== undefined && Number.isFinite(v));
}

/** Vertical lines at events and shaded segments, drawn under the series; `el` records how
 *  many it drew (`data-marks`, lines and segments in view). A segment's label is drawn only
 *  where it fits inside its band and clear of the label before (a phone thins them out);
 *  `data-segment-labels` lists the drawn ones' boxes `[x0, x1, band0, band1]` in CSS px. */
function marksPlugin(marks, el) {
  return {
    hooks: {
      drawAxes: [(u) => {
        let drawn = 0;
        const labels = [];
        let labelEnd = -Infinity;
        const { ctx } = u;
        const { left, top, width, height } = u.bbox;
        const t = theme();
        const px = (x) => u.valToPos(x, 'x', true);
        const dpr = window.devicePixelRatio || 1;
        ctx.save();
        ctx.beginPath();
        ctx.rect(left, top, width, height);
        ctx.clip();
        (marks.segments || []).forEach((s, i) => {
          const a = Math.max(left, px(s.from_s)), b = Math.min(left + width, px(s.to_s));
          if (!(b > a)) return;
          drawn += 1;
          if (i % 2 === 0) { ctx.fillStyle = t.shade; ctx.fillRect(a, top, b - a, height); }
          ctx.fillStyle = t.mark;
          ctx.font = `${Math.round(11 * dpr)}px system-ui, sans-serif`;
          const x0 = a + 3 * dpr, x1 = x0 + ctx.measureText(s.label).width;
          if (x1 <= b - 2 * dpr && x0 >= labelEnd + 4 * dpr) {
            ctx.fillText(s.label, x0, top + 12 * dpr);
            labelEnd = x1;
            labels.push([x0, x1, a, b].map((v) => Math.round(v / dpr)));
          }
        });
        for (const e of marks.events || []) {
          const x = px(e.t_s);
          if (!(x >= left && x <= left + width)) continue;
          drawn += 1;
          ctx.strokeStyle = e.kind === 'trip' ? COLORS.fail : t.mark;
          ctx.lineWidth = (e.kind === 'trip' ? 2 : 1) * dpr;
          ctx.setLineDash(e.kind === 'gust_off' ? [3 * dpr, 3 * dpr] : []);
          ctx.beginPath();
          ctx.moveTo(x, top);
          ctx.lineTo(x, top + height);
          ctx.stroke();
        }
        ctx.restore();
        el.dataset.marks = String(drawn);
        el.dataset.segmentLabels = JSON.stringify(labels);
      }],
    },
  };
}

/** Horizontal lines (a check's bound) and bands (a baseline's tolerance) across the plot,
 *  drawn under the series, with a key of their own under the chart. */
function levelsPlugin(levels, bands) {
  return underSeries((u, ctx, { left, width }, dpr) => {
    const py = (v) => u.valToPos(v, 'y', true);
    for (const b of bands) {
      const y0 = py(b.high), y1 = py(b.low);
      ctx.fillStyle = b.color;
      ctx.fillRect(left, Math.min(y0, y1), width, Math.abs(y1 - y0) || dpr);
    }
    for (const l of levels) {
      const y = py(l.value);
      ctx.strokeStyle = l.color;
      ctx.lineWidth = 2 * dpr;
      ctx.setLineDash((l.dash || []).map((d) => d * dpr));
      ctx.beginPath();
      ctx.moveTo(left, y);
      ctx.lineTo(left + width, y);
      ctx.stroke();
    }
  });
}

/** A plugin that draws `draw(u, ctx, bbox, dpr)` under the series, clipped to the plot area. */
function underSeries(draw) {
  return {
    hooks: {
      drawAxes: [(u) => {
        const { ctx } = u;
        const { left, top, width, height } = u.bbox;
        ctx.save();
        ctx.beginPath();
        ctx.rect(left, top, width, height);
        ctx.clip();
        draw(u, ctx, u.bbox, window.devicePixelRatio || 1);
        ctx.restore();
      }],
    },
  };
}

/** Bands over a time span (a step's settling band, a check's tolerance about the step's
 *  reference), drawn under the series: filled, outlined (dashed when asked) and with a tick
 *  across at `at_s`. The element lists them as drawn in `data-boxes` (`kind`, times, values,
 *  and the box in CSS px) for whoever reads the page. */
function boxesPlugin(boxes, el) {
  return underSeries((u, ctx, { left, width }, dpr) => {
    const px = (v) => u.valToPos(v, 'x', true), py = (v) => u.valToPos(v, 'y', true);
    const drawn = [];
    for (const b of boxes) {
      // x0..x1 in canvas px; `h` at least one device pixel so a thin band still shows.
      const x0 = px(b.from_s), x1 = px(b.to_s), y0 = py(b.high), y1 = py(b.low);
      if (!(x1 > left && x0 < left + width)) continue;
      const h = Math.max(y1 - y0, dpr);
      if (b.fill) { ctx.fillStyle = paint(b.fill); ctx.fillRect(x0, y0, x1 - x0, h); }
      if (b.stroke) {
        ctx.strokeStyle = paint(b.stroke);
        ctx.lineWidth = 1.5 * dpr;
        ctx.setLineDash((b.dash || []).map((d) => d * dpr));
        ctx.strokeRect(x0, y0, x1 - x0, h);
      }
      if (Number.isFinite(b.at_s)) {
        const xa = px(b.at_s);
        ctx.strokeStyle = paint(b.stroke || b.fill);
        ctx.lineWidth = 2 * dpr;
        ctx.setLineDash([]);
        ctx.beginPath();
        ctx.moveTo(xa, y0 - 6 * dpr);
        ctx.lineTo(xa, y0 + h + 6 * dpr);
        ctx.stroke();
      }
      drawn.push({ kind: b.kind, from_s: b.from_s, to_s: b.to_s, low: b.low, high: b.high, at_s: b.at_s ?? null, stroke: b.stroke ? paint(b.stroke) : null,
        px: [x0, y0, x1, y0 + h].map((v) => Math.round(v / dpr)) });
    }
    el.dataset.boxes = JSON.stringify(drawn);
  });
}

/** The key of the levels and bands (and boxes), as text under the chart. */
function levelsKey(levels, bands, extra = []) {
  const key = document.createElement('p');
  key.className = 'chart-key';
  key.dataset.testid = 'chart-key';
  for (const x of [...levels, ...bands, ...extra]) {
    const sw = document.createElement('span');
    sw.className = 'swatch';
    sw.style.background = x.color;
    if (x.outline) sw.style.border = `2px dashed ${x.outline}`;
    const t = document.createElement('span');
    t.textContent = x.label;
    key.append(sw, t, ' ');
  }
  return key;
}

/** Keeps the legend on the latest sample while the cursor is off the plot, and records the
 *  ranges on the element (`data-x-min`, `data-x-max`, `data-y-min`, `data-y-max`) and whether
 *  the cursor is on it (`data-hover`) for whoever reads the page. */
function legendPlugin(el) {
  const off = (u) => u.cursor.idx === null || u.cursor.idx === undefined;
  const showLatest = (u) => {
    const n = (u.data[0] || []).length;
    if (n) u.setLegend({ idx: n - 1 }, false);
  };
  return {
    hooks: {
      ready: [showLatest],
      setData: [(u) => { if (off(u)) showLatest(u); }],
      setCursor: [(u) => {
        el.dataset.hover = off(u) ? '' : 'true';
        if (off(u)) showLatest(u);
      }],
      setScale: [(u, key) => {
        if (key === 'x') { el.dataset.xMin = String(u.scales.x.min); el.dataset.xMax = String(u.scales.x.max); }
        if (key === 'y') { el.dataset.yMin = String(u.scales.y.min); el.dataset.yMax = String(u.scales.y.max); }
      }],
    },
  };
}

/** Links the x range of the charts of `key`: a zoom (a drag over the plot) on one applies
 *  to all; only the user's zoom is shared, so a chart drawn later never moves the others. */
function linkPlugin(key) {
  return {
    hooks: {
      init: [(u) => { if (!groups.has(key)) groups.set(key, new Set()); groups.get(key).add(u); }],
      setSelect: [(u) => {
        if (u.select.width <= 0) return;
        const min = u.posToVal(u.select.left, 'x'), max = u.posToVal(u.select.left + u.select.width, 'x');
        u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
        if (!(max > min)) return;
        for (const o of groups.get(key) || []) o.setScale('x', { min, max });
      }],
      destroy: [(u) => { const g = groups.get(key); if (g) { g.delete(u); if (!g.size) groups.delete(key); } }],
    },
  };
}

/** The rows of a chart's text alternative: for each curve its point count, first, last, min
 *  and max (the x row gives the span). */
function summaryRows(spec, data) {
  const xs = data[0] || [];
  const xFmt = spec.x && spec.x.time ? (v) => (Number.isFinite(v) ? new Date(v * 1000).toLocaleString() : '') : tick;
  const rows = [[(spec.x && spec.x.label) || 'time [s]', String(xs.length), xFmt(xs[0]), xFmt(xs[xs.length - 1]), '', '']];
  spec.series.forEach((s, i) => {
    const col = data[i + 1] || [];
    const v = finite(col);
    rows.push([s.label, String(v.length), tick(v[0]), tick(v[v.length - 1]),
      v.length ? tick(v.reduce((a, b) => Math.min(a, b))) : '', v.length ? tick(v.reduce((a, b) => Math.max(a, b))) : '']);
  });
  return rows;
}

/** The text alternative of a chart: a table of its curves in a <details> under it, filled
 *  when opened and kept current while open (a live chart's data moves). */
function summaryTable(spec, u) {
  const cell = (tag, text) => { const c = document.createElement(tag); c.textContent = text; return c; };
  const t = document.createElement('table');
  t.className = 'chart-summary';
  t.dataset.testid = 'chart-summary';
  const fill = () => {
    const cap = document.createElement('caption');
    cap.textContent = `${spec.title || 'chart'}: values of each curve`;
    const head = document.createElement('tr');
    for (const x of ['curve', 'points', 'first', 'last', 'min', 'max']) head.append(cell('th', x));
    t.replaceChildren(cap, head, ...summaryRows(spec, u.data).map((r) => {
      const tr = document.createElement('tr');
      for (const x of r) tr.append(cell('td', x));
      return tr;
    }));
  };
  fill();
  const d = document.createElement('details');
  d.className = 'chart-text';
  const sum = document.createElement('summary');
  sum.textContent = 'table of this chart';
  const box = document.createElement('div');
  box.className = 'scroll';
  box.append(t);
  d.append(sum, box);
  d.addEventListener('toggle', () => { if (d.open) fill(); });
  return { el: d, refresh: () => { if (d.open) fill(); } };
}

/** The width a chart may take inside `el` (the element's own, never wider than the window). */
export function widthIn(el) {
  return Math.max(200, Math.min(el.clientWidth, document.documentElement.clientWidth - 16) - 8);
}

/** A colour for the canvas: `var(--name)` resolved from the stylesheet (it follows the theme). */
function paint(c) {
  const m = typeof c === 'string' && c.match(/^var\((--[\w-]+)\)$/);
  return m ? (getComputedStyle(document.documentElement).getPropertyValue(m[1]).trim() || '#888') : c;
}

export function chart(el, spec, data) {
  const th = theme();
  const axisFont = `${Math.round(parseFloat(getComputedStyle(document.documentElement).fontSize) * 0.8)}px system-ui, sans-serif`;
  const axis = (label, extra = {}) => ({ label, font: axisFont, labelFont: axisFont, stroke: th.fg, grid: { stroke: th.grid }, ticks: { stroke: th.grid }, ...extra });
  const time = !!(spec.x && spec.x.time);
  const scales = { x: { time } };
  if (spec.x && spec.x.log) {
    scales.x.distr = 3;
  } else {
    // uPlot widens one instant (or none) to its default span before asking (years of a
    // time axis): judge by the data itself and give it a sane span; otherwise the range
    // asked for (the data's, or a zoom). Checked on every update, so live data is followed.
    scales.x.range = (u, min, max) => {
      const xs = u.data[0] || [];
      const first = xs.length ? xs[0] : NaN, last = xs.length ? xs[xs.length - 1] : NaN;
      if (!(last > first)) return saneRange(first, last, { time });
      return [min, max];
    };
  }
  if (spec.y && spec.y.range) scales.y = { range: spec.y.range };
  else {
    // The data's own range with room, widened to take in extra values (bounds, baselines).
    const extra = [...((spec.y && spec.y.extra) || []), ...(spec.levels || []).map((l) => l.value),
      ...(spec.bands || []).flatMap((b) => [b.low, b.high]), ...(spec.boxes || []).flatMap((b) => [b.low, b.high])];
    scales.y = { range: (u, min, max) => {
      const vals = finite([min, max, ...extra]);
      return saneRange(Math.min(...vals), Math.max(...vals));
    } };
  }
  const yExtra = { scale: 'y', values: (u, splits) => splits.map(tick) };
  if (spec.y.digits) {
    yExtra.values = (u, splits) => splits.map((v) => (v === null ? '' : Number(v.toPrecision(spec.y.digits)).toString()));
    yExtra.size = 30 + 9 * spec.y.digits;
  }
  const xAxis = axis((spec.x && spec.x.label) || 'time [s]', time ? {} : { values: (u, splits) => splits.map(tick) });
  const axes = [xAxis, axis(spec.y.label, yExtra)];
  if (spec.y2) {
    scales.y2 = spec.y2.range ? { range: spec.y2.range } : {};
    axes.push(axis(spec.y2.label, { scale: 'y2', side: 1, grid: { show: false }, values: (u, splits) => splits.map(tick) }));
  }
  const series = [{ label: (spec.x && spec.x.label) || 'time [s]', value: time ? undefined : (u, v) => tick(v) }].concat(spec.series.map((s) => ({
    label: s.label,
    stroke: paint(s.color),
    width: s.width === 0 ? 0 : (s.width || 1.5),
    dash: s.dash,
    fill: s.fill,
    scale: s.scale || 'y',
    spanGaps: !s.gaps,
    value: (u, v) => { const sc = u.scales[s.scale || 'y'] || {}; return legendNum(v, sc.min, sc.max); },
    points: { show: !!s.points, size: s.points === true ? 6 : (s.points || 6), fill: paint(s.color), stroke: paint(s.color) },
    paths: s.step ? uPlot.paths.stepped({ align: 1 }) : (s.width === 0 ? () => null : undefined),
  })));
  // The text alternative follows the data (made once the chart exists).
  let summary = null;
  const plugins = [legendPlugin(el), { hooks: { setData: [() => { if (summary) summary.refresh(); }] } }];
  if (spec.marks) plugins.push(marksPlugin(spec.marks, el));
  const levels = spec.levels || [], bands = spec.bands || [], boxes = spec.boxes || [], boxKey = spec.key || [];
  if (levels.length || bands.length) plugins.push(levelsPlugin(levels, bands));
  if (boxes.length) plugins.push(boxesPlugin(boxes, el));
  const cursor = { drag: { x: true, y: false, setScale: !spec.link } };
  if (spec.link) {
    cursor.sync = { key: spec.link, setSeries: false };
    plugins.push(linkPlugin(spec.link));
  }
  const opts = {
    title: spec.title,
    width: widthIn(el),
    height: spec.height || heightFor(3),
    scales,
    axes,
    series,
    cursor,
    plugins,
    // Filled swatches in each curve's own colour (a hollow square hides it).
    legend: { live: true, markers: { fill: (u, i) => (i === 0 ? 'transparent' : paint(spec.series[i - 1].color)) } },
  };
  // The curves as drawn (colour resolved for the theme, width, dash), for whoever reads the page.
  el.dataset.series = JSON.stringify(series.slice(1).map((s) => ({ label: s.label, color: s.stroke, width: s.width, dash: !!(s.dash && s.dash.length) })));
  el.setAttribute('role', 'figure');
  if (spec.title) el.setAttribute('aria-label', spec.title);
  const u = new uPlot(opts, data, el);
  if (spec.link) {
    // A double click resets the zoom of every linked chart to the whole run.
    u.over.addEventListener('dblclick', () => {
      const xs = u.data[0];
      if (xs && xs.length) for (const o of groups.get(spec.link) || []) o.setScale('x', { min: xs[0], max: xs[xs.length - 1] });
    });
  }
  if (levels.length || bands.length || boxKey.length) el.append(levelsKey(levels, bands, boxKey));
  summary = summaryTable(spec, u);
  el.append(summary.el);
  const ro = new ResizeObserver(() => u.setSize({ width: widthIn(el), height: u.height }));
  ro.observe(el);
  u.stopResize = () => ro.disconnect();
  u.release = () => {
    if (!active.delete(u)) return;
    ro.disconnect();
    u.destroy();
  };
  active.add(u);
  return u;
}

/** Ranges for two axes so that `b` is drawn scaled onto `a` (the cavitator force on its
 *  deflection): both symmetric about zero, each at its own largest magnitude. */
export function matchedRanges(a, b) {
  const top = (v) => 1.1 * Math.max(1e-9, ...v.filter(Number.isFinite).map(Math.abs));
  const ta = top(a), tb = top(b);
  return [[-ta, ta], [-tb, tb]];
}

/** The event markers and segments of a run's plan (docs/model.md's timeline: steps, gust on
 *  and off, segments) and of its event log (trips), for `spec.marks`. */
export function planMarks(plan, duration, events = []) {
  const tl = (plan && plan.timeline) || { events: [] };
  const evs = [], segs = [];
  let ref = 0;
  for (const e of tl.events || []) {
    if (e.kind === 'pitch_ref') {
      if (e.theta_ref_rad !== ref) evs.push({ t_s: e.t_s, kind: 'step', label: 'step' });
      ref = e.theta_ref_rad;
    } else if (e.kind === 'gust_on' || e.kind === 'gust_off') {
      evs.push({ t_s: e.t_s, kind: e.kind, label: e.kind.replace('_', ' ') });
    } else if (e.kind === 'segment') {
      if (segs.length) segs[segs.length - 1].to_s = e.t_s;
      segs.push({ from_s: e.t_s, to_s: duration, label: e.label });
    }
  }
  for (const e of events) {
    if ((e.level === 'error' || e.kind === 'trip') && Number.isFinite(e.t_s)) evs.push({ t_s: e.t_s, kind: 'trip', label: e.message });
  }
  return { events: evs, segments: segs };
}
