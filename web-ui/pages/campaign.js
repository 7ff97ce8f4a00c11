// Campaign: a sweep's statistics (GET /api/v1/campaigns/{id}/stats) — each check's pass
// fraction with its 95% interval, each metric's distribution with a small histogram.

import { api } from '../lib/api.js';
import { h, fmt, table } from '../lib/dom.js';

const SVG = 'http://www.w3.org/2000/svg';

function svg(tag, attrs) {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  return el;
}

/** The histogram as bars, one per bin, with the bin edges and counts as the title. */
function histogram(hist, name) {
  const w = 160, ht = 28, n = hist.counts.length, top = Math.max(1, ...hist.counts);
  const el = svg('svg', { width: w, height: ht, viewBox: `0 0 ${w} ${ht}`, role: 'img', class: 'hist', 'data-testid': 'histogram' });
  el.append(Object.assign(svg('title', {}), { textContent: `${name}: ${hist.counts.join(', ')} runs in ${n} bins from ${fmt(hist.edges[0], 4)} to ${fmt(hist.edges[n], 4)}` }));
  hist.counts.forEach((c, i) => {
    const bh = Math.max(c ? 1 : 0, (c / top) * (ht - 2));
    el.append(svg('rect', { x: (i * w) / n + 0.5, y: ht - bh, width: Math.max(1, w / n - 1), height: bh }));
  });
  return el;
}

const pct = (x) => `${fmt(100 * x, 2)}%`;

export async function render(main, { id }) {
  const [c, s] = await Promise.all([api(`/api/v1/campaigns/${id}`), api(`/api/v1/campaigns/${id}/stats`)]);
  const st = s.stats;
  main.append(h('h1', {}, `Campaign ${id}: ${c.name}`),
    h('p', { class: 'muted', 'data-testid': 'campaign-summary' },
      `${st.runs} of ${c.run_count} runs ${s.complete ? 'ended' : 'ended so far'}; `,
      h('a', { href: `#/runs?campaign=${id}` }, 'the runs')));
  const checks = [st.passed, ...st.checks].map((k) => h('tr', { 'data-testid': 'check-stat' },
    h('td', {}, k.name), h('td', { class: 'num' }, `${k.passed} / ${k.runs}`), h('td', { class: 'num' }, pct(k.fraction)),
    h('td', { class: 'num' }, `${pct(k.ci95_low)} – ${pct(k.ci95_high)}`)));
  main.append(h('div', { class: 'panel' }, h('h2', {}, 'Checks passed'),
    table(['check', 'passed', 'fraction', '95% interval (Wilson)'], checks, { 'data-testid': 'campaign-checks' })));
  const metrics = Object.entries(st.metrics).map(([name, m]) => h('tr', { 'data-testid': 'metric-stat' },
    h('td', {}, name), ...[m.mean, m.std, m.min, m.p5, m.p50, m.p95, m.max].map((x) => h('td', { class: 'num' }, fmt(x, 4))),
    h('td', {}, histogram(m.histogram, name))));
  main.append(h('div', { class: 'panel' }, h('h2', {}, 'Metrics'),
    table(['metric', 'mean', 'std', 'min', 'p5', 'p50', 'p95', 'max', 'histogram'], metrics, { 'data-testid': 'campaign-metrics' })));
}
