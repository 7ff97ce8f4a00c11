// uPlot charts with units on every axis (vendored: web-ui/vendor/uplot, a global `uPlot`).
// `chart(el, spec, data)`: spec = {title, x: {label, log, time}, y: {label, range, digits}, y2: {label, range},
// series: [{label, color, dash, width, scale: 'y'|'y2', step, points}], height}.

export const COLORS = {
  run: '#1f5fd1', ref: '#222222', pred: '#e0631a', cmd: '#7a7a7a', cav: '#1f5fd1', fin: '#2e9d4e',
  gust: '#8e44ad', spec: '#c62828', palette: ['#1f5fd1', '#e0631a', '#2e9d4e', '#8e44ad', '#c62828', '#0b8b8b', '#8a6d00'],
};

/** A chart height that suits the screen: taller on a wall display. */
export function heightFor(rows = 2) {
  return Math.max(180, Math.min(520, Math.round((window.innerHeight - 220) / rows)));
}

/** Every chart on the page; the router releases a page's charts when the page is left. */
const active = new Set();

/** Destroys the charts drawn inside `view` and disconnects their ResizeObservers. */
export function releaseCharts(view) {
  for (const u of [...active]) if (view.contains(u.root)) u.release();
}

export function chart(el, spec, data) {
  const axisFont = `${Math.round(parseFloat(getComputedStyle(document.documentElement).fontSize) * 0.8)}px system-ui, sans-serif`;
  const axis = (label, extra = {}) => ({ label, font: axisFont, labelFont: axisFont, stroke: '#333', grid: { stroke: '#e6e9ef' }, ...extra });
  const scales = { x: { time: !!(spec.x && spec.x.time) } };
  if (spec.x && spec.x.log) scales.x.distr = 3;
  if (spec.y && spec.y.range) scales.y = { range: spec.y.range };
  const yExtra = { scale: 'y' };
  if (spec.y.digits) {
    yExtra.values = (u, splits) => splits.map((v) => (v === null ? '' : Number(v.toPrecision(spec.y.digits)).toString()));
    yExtra.size = 30 + 9 * spec.y.digits;
  }
  const axes = [axis((spec.x && spec.x.label) || 'time [s]'), axis(spec.y.label, yExtra)];
  if (spec.y2) {
    scales.y2 = spec.y2.range ? { range: spec.y2.range } : {};
    axes.push(axis(spec.y2.label, { scale: 'y2', side: 1, grid: { show: false } }));
  }
  const series = [{ label: (spec.x && spec.x.label) || 'time [s]' }].concat(spec.series.map((s) => ({
    label: s.label,
    stroke: s.color,
    width: s.width || 1.5,
    dash: s.dash,
    scale: s.scale || 'y',
    spanGaps: true,
    points: { show: !!s.points, size: 6, fill: s.color },
    paths: s.step ? uPlot.paths.stepped({ align: 1 }) : undefined,
  })));
  const opts = {
    title: spec.title,
    width: Math.max(320, el.clientWidth - 8),
    height: spec.height || heightFor(3),
    scales,
    axes,
    series,
    cursor: { drag: { x: true, y: false } },
    legend: { live: true },
  };
  const u = new uPlot(opts, data, el);
  const ro = new ResizeObserver(() => u.setSize({ width: Math.max(320, el.clientWidth - 8), height: u.height }));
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
