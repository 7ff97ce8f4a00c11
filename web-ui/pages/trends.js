// Trends: a chosen metric across the runs of a scenario over time — failed runs marked, the
// runs' own bound on the metric and the nightly suite's baseline with its tolerance band
// drawn, a sane axis for one point — and the nightly suites (`/api/v1/suites`,
// server/README.md) with a failing night in red and the metric that moved.

import { api, ApiError } from '../lib/api.js';
import { h, fmt, badge, table, when, problem, metricLabel } from '../lib/dom.js';
import { chart, COLORS, heightFor } from '../lib/plot.js';

async function suites(box) {
  let s;
  try {
    s = await api('/api/v1/suites?limit=30');
  } catch (e) {
    if (e instanceof ApiError && e.status === 404) { box.append(h('p', { class: 'muted' }, 'This server keeps no nightly suites.')); return; }
    throw e;
  }
  const rows = s.suites.map((x) => h('tr', { class: x.status === 'failed' || x.status === 'error' ? 'failed' : '', 'data-testid': 'suite-row' },
    h('td', {}, `#${x.id}`), h('td', {}, when(x.started_at)), h('td', {}, x.trigger), h('td', {}, badge({ verdict: x.status === 'passed' ? 'pass' : x.status === 'failed' ? 'fail' : x.status })),
    h('td', { class: 'num' }, `${x.failed ?? 0} / ${x.total ?? 0}`),
    h('td', {}, (x.failures || []).map((f) => h('div', { class: 'error' },
      f.metric ? `${f.scenario}: ${f.metric} = ${fmt(f.measured, 4)} (baseline ${fmt(f.baseline, 4)}, bound ${f.bound ?? '—'})`
        : `${f.scenario}: ${f.message || f.kind}`)))));
  box.append(table(['suite', 'started', 'trigger', 'status', 'failed / total', 'what moved'], rows, { 'data-testid': 'suites' }));
}

export async function render(main, query) {
  const scenarios = await api('/api/v1/scenarios?limit=1000');
  const scenario = query.get('scenario') || (scenarios.scenarios[0] && scenarios.scenarios[0].name) || '';
  const t = scenario ? await api(`/api/v1/trends?${new URLSearchParams({ scenario, ...(query.get('metric') ? { metric: query.get('metric') } : {}) })}`) : { metrics: [], points: [] };
  const metric = query.get('metric') || (t.metrics.includes('tracking_rms_deg') ? 'tracking_rms_deg' : t.metrics[0]);
  const data = query.get('metric') || !metric ? t : await api(`/api/v1/trends?${new URLSearchParams({ scenario, metric })}`);
  const form = h('form', { class: 'filters panel', 'data-testid': 'trend-form' },
    h('label', {}, 'scenario', h('select', { name: 'scenario' }, scenarios.scenarios.map((s) => h('option', { value: s.name, selected: s.name === scenario }, s.name)))),
    h('label', {}, 'metric', h('select', { name: 'metric' }, t.metrics.map((m) => h('option', { value: m, selected: m === metric }, metricLabel(m).text)))),
    h('button', { type: 'submit', class: 'primary' }, 'Show'));
  form.addEventListener('change', (ev) => { if (ev.target.name === 'scenario') form.metric.value = ''; });
  form.addEventListener('submit', (ev) => {
    ev.preventDefault();
    const q = new URLSearchParams();
    for (const [k, v] of new FormData(form)) if (v) q.set(k, v);
    location.hash = `#/trends?${q}`;
  });
  main.append(h('h1', {}, 'Trends'), form);
  const pts = data.points || [];
  if (metric && pts.length) {
    const el = h('div', { class: 'chart', 'data-testid': 'trend-plot' });
    main.append(el);
    const m = metricLabel(metric);
    const u = m.symbol;
    const words = m.text.replace(/ \[.*\]$/, '');
    const label = m.text;
    const failed = (p) => p.verdict === 'fail' || p.verdict === 'error';
    // The newest run's bounds: the check the scenario holds its runs to now.
    const newest = pts[pts.length - 1].bounds || [];
    const levels = newest.map((b) => ({ value: b.value, color: COLORS.bound, dash: [8, 5], label: `bound: ${words} ${b.op} ${b.value}${u ? ` ${u}` : ''}` }));
    const bl = data.baseline;
    const bands = bl ? [{ low: bl.low, high: bl.high, color: 'rgba(11, 122, 74, 0.16)', label: `the suite's tolerance band ${bl.tolerance}` }] : [];
    if (bl) levels.push({ value: bl.value, color: COLORS.baseline, dash: [2, 3], label: `suite baseline ${fmt(bl.value, 4)}${u ? ` ${u}` : ''}` });
    chart(el, { title: `${words} across runs of ${scenario}`, x: { label: 'run finished (local time)', time: true }, y: { label, digits: 6 }, height: heightFor(2),
      levels, bands,
      series: [{ label, color: COLORS.run, points: true, width: 1 },
        { label: `failed runs [${u || 'value'}]`, color: COLORS.fail, points: 10, width: 0, gaps: true }] },
    [pts.map((p) => Date.parse(p.t) / 1000), pts.map((p) => p.value), pts.map((p) => (failed(p) ? p.value : null))]);
    main.append(h('div', { class: 'panel' }, table(['run', 'finished', 'value', 'bound', 'verdict'],
      pts.slice().reverse().map((p) => h('tr', { class: failed(p) ? 'failed' : '' }, [h('a', { href: `#/runs/${p.run_id}` }, `#${p.run_id}`), when(p.t), fmt(p.value, 4),
        (p.bounds || []).map((b) => `${b.op} ${b.value}`).join(', ') || '—', badge({ verdict: p.verdict })].map((c) => h('td', {}, c)))), { 'data-testid': 'trend-points' })));
  } else {
    main.append(h('p', { class: 'muted' }, scenario ? 'No finished run of this scenario recorded that metric yet.' : 'No scenarios yet.'));
  }
  const box = h('div', { class: 'panel' }, h('h2', {}, 'Nightly suites'));
  main.append(box);
  await suites(box).catch((e) => box.append(problem(e)));
}
