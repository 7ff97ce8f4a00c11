// Campaign: a sweep's statistics (GET /api/v1/campaigns/{id}/stats) — what was swept, the
// script's campaign checks with their verdicts and bounds, each check's pass fraction with its
// 95% interval, each metric's distribution with a histogram on its own axes.

import { api } from '../lib/api.js';
import { h, fmt, num, metricLabel, byCatalogue, table } from '../lib/dom.js';

const SVG = 'http://www.w3.org/2000/svg';

function svg(tag, attrs, text) {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  if (text !== undefined) el.textContent = text;
  return el;
}

/** The unit of a metric from the API's catalogue ('' for none). */
function unitOf(name) {
  return metricLabel(name).symbol;
}

/** The histogram as bars, one per bin, on axes: the metric's values (first and last bin
 *  edge, with the unit) along x, the number of runs along y (0 and the tallest bin). */
function histogram(hist, name) {
  const unit = unitOf(name), n = hist.counts.length, top = Math.max(1, ...hist.counts);
  const left = 22, w = 200, plotW = w - left - 2, plotH = 30, ht = plotH + 14;
  const el = svg('svg', { width: w, height: ht, viewBox: `0 0 ${w} ${ht}`, role: 'img', class: 'hist', 'data-testid': 'histogram' });
  const u = unit ? ` ${unit}` : '';
  el.append(svg('title', {}, `${name}: ${hist.counts.join(', ')} runs in ${n} bins from ${num(hist.edges[0])}${u} to ${num(hist.edges[n])}${u}`));
  hist.counts.forEach((c, i) => {
    const bh = Math.max(c ? 1 : 0, (c / top) * (plotH - 2));
    el.append(svg('rect', { x: left + (i * plotW) / n + 0.5, y: plotH - bh, width: Math.max(1, plotW / n - 1), height: bh }));
  });
  el.append(svg('line', { x1: left, y1: plotH + 0.5, x2: left + plotW, y2: plotH + 0.5, class: 'axis' }));
  el.append(svg('line', { x1: left - 0.5, y1: 0, x2: left - 0.5, y2: plotH, class: 'axis' }));
  const label = (x, y, anchor, text, testid) =>
    svg('text', { x, y, 'text-anchor': anchor, class: 'axis-label', 'data-testid': testid }, text);
  el.append(label(left - 3, 8, 'end', num(top, { count: true }), 'hist-count-max'),
    label(left - 3, plotH, 'end', '0', 'hist-count-min'),
    label(left, ht - 1, 'start', `${num(hist.edges[0])}${u}`, 'hist-x-min'),
    label(left + plotW, ht - 1, 'end', `${num(hist.edges[n])}${u}`, 'hist-x-max'));
  return el;
}

const pct = (x) => `${fmt(100 * x, 2)}%`;

/** The swept names and their values (the campaign's axes), or what made the points. */
function swept(c, st) {
  const axes = Array.isArray(c.axes) ? c.axes : [];
  if (!axes.length) {
    return h('p', { class: 'muted', 'data-testid': 'campaign-axes' },
      `${c.run_count} points from a paired table or a Monte Carlo: each run's drawn values are on its page.`);
  }
  const show = (v) => (typeof v === 'number' ? num(v) : typeof v === 'string' ? v : JSON.stringify(v));
  const rows = axes.map((a) => h('tr', { 'data-testid': 'swept-axis' },
    h('td', {}, a.name), h('td', { class: 'num' }, String((a.values || []).length)),
    h('td', {}, (a.values || []).slice(0, 12).map(show).join(', ') + ((a.values || []).length > 12 ? ', …' : ''))));
  return table(['swept', 'points', 'values'], rows, { 'data-testid': 'campaign-axes' });
}

/** The script's campaign checks as judged: verdict, what, measured, bound, margin, place. */
function judged(st) {
  if (!st.judged || !st.judged.length) {
    return h('p', { class: 'muted', 'data-testid': 'campaign-judged' },
      'The script has no campaign checks: the campaign\'s verdict is its worst run\'s.');
  }
  const rows = st.judged.map((k) => h('tr', { 'data-testid': 'judged-check', class: k.verdict === 'pass' ? '' : 'failing' },
    h('td', {}, h('span', { class: `badge ${k.verdict}` }, k.verdict)), h('td', {}, k.name),
    h('td', { class: 'num' }, num(k.measured)), h('td', {}, k.bound || '—'),
    h('td', { class: 'num' }, k.margin === null || k.margin === undefined ? '—' : (k.margin > 0 ? '+' : '') + num(k.margin)),
    h('td', { class: 'muted' }, k.at ? `line ${k.at}` : ''), h('td', { class: 'muted' }, k.message)));
  return table(['verdict', 'campaign check', 'measured', 'bound', 'margin', 'where', 'why'], rows, { 'data-testid': 'campaign-judged' });
}

export async function render(main, { id }) {
  const [c, s] = await Promise.all([api(`/api/v1/campaigns/${id}`), api(`/api/v1/campaigns/${id}/stats`)]);
  const st = s.stats;
  main.append(h('h1', {}, `Campaign ${id}: ${c.name}`),
    h('p', { class: 'muted', 'data-testid': 'campaign-summary' },
      `${st.runs} of ${c.run_count} runs ${s.complete ? 'ended' : 'ended so far'}; `,
      h('a', { href: `#/runs?campaign=${id}` }, 'the runs')));
  main.append(h('div', { class: 'panel' }, h('h2', {}, 'Swept'), swept(c, st)));
  main.append(h('div', { class: 'panel' }, h('h2', {}, 'Campaign checks'), judged(st)));
  const checks = [st.passed, ...st.checks].map((k) => h('tr', { 'data-testid': 'check-stat' },
    h('td', {}, k.name), h('td', { class: 'num' }, `${k.passed} / ${k.runs}`), h('td', { class: 'num' }, pct(k.fraction)),
    h('td', { class: 'num' }, `${pct(k.ci95_low)} – ${pct(k.ci95_high)}`)));
  main.append(h('div', { class: 'panel' }, h('h2', {}, 'Checks passed'),
    table(['check', 'passed', 'fraction', '95% interval (Wilson)'], checks, { 'data-testid': 'campaign-checks' })));
  const metrics = Object.entries(st.metrics).sort(([a], [b]) => byCatalogue(a, b)).map(([name, m]) => h('tr', { 'data-testid': 'metric-stat' },
    h('td', { title: name }, metricLabel(name).text), ...[m.mean, m.std, m.min, m.p5, m.p50, m.p95, m.max].map((x) => h('td', { class: 'num' }, num(x))),
    h('td', {}, histogram(m.histogram, name))));
  main.append(h('div', { class: 'panel' }, h('h2', {}, 'Metrics'),
    table(['metric', 'mean', 'std', 'min', 'p5', 'p50', 'p95', 'max', 'histogram (runs per bin)'], metrics, { 'data-testid': 'campaign-metrics' })));
}
