// Run detail: whole-run plots with the nonlinear prediction overlaid as the paper's
// Figs. 13–15 (pitch and reference, pitch rate, cavitator deflection with the cavitator
// force scaled to it, fin force), linked (one cursor, one zoom) and marked with the plan's
// steps, gusts and segments and the run's trips; metrics, checks with measured value and
// bound, every setting that made the run and where it came from, controller version, the
// crew's notes written during it, MCAP and CSV (with the prediction) downloads. With several ids: those runs on one plot each,
// the settings that differ between them in the legends and the table.

import { api, download, isFinal } from '../lib/api.js';
import { h, fmt, badge, table, when, problem, num, metricLabel, byCatalogue, loopFigure, loopLevel, loopLimitText } from '../lib/dom.js';
import { chart, COLORS, heightFor, matchedRanges, planMarks } from '../lib/plot.js';

/** Rate the whole-run plots are decimated to, Hz. */
const PLOT_RATE_HZ = 50;

function plotEl(parent, testid) {
  const el = h('div', { class: 'chart', 'data-testid': testid });
  parent.append(el);
  return el;
}

function details(r) {
  const kv = (k, v) => [h('dt', {}, k), h('dd', {}, v)];
  return h('dl', { class: 'kv', 'data-testid': 'run-params' },
    kv('scenario', `${r.scenario.name} (version ${r.scenario.version})`),
    kv('backend', `${r.backend}${r.realtime ? ', real time' : ''}`),
    kv('vehicle', r.vehicle),
    kv('controller', r.controller),
    kv('controller version', h('code', { 'data-testid': 'controller-hash' }, r.controller_hash || '—')),
    kv('settings', settingsTable(r)),
    kv('campaign', r.campaign_id ?? '—'),
    kv('submitted / started / finished', `${when(r.submitted_at)} / ${when(r.started_at)} / ${when(r.finished_at)}`),
    r.error ? kv('error', h('span', { class: 'error' }, r.error)) : null,
    r.abort_reason ? kv('abort reason', h('span', { class: 'error' }, r.abort_reason)) : null);
}

/** A setting's value as text (numbers as they are, anything else as JSON). */
const valueText = (v) => (typeof v === 'string' ? v : JSON.stringify(v));

/** Every setting of the run (`settings` of GET /runs/{id}) with where it came from. */
function settingsTable(r) {
  const rows = (r.settings || []).map((x) => h('tr', { 'data-testid': 'setting', 'data-name': x.name },
    h('td', {}, h('code', {}, x.name)), h('td', { class: 'num' }, valueText(x.value)),
    h('td', {}, x.source === 'measured'
      ? h('span', { 'data-testid': 'setting-file-value' }, `measured in the tunnel (vehicle file: ${valueText(x.file_value)})`)
      : { script: 'the script', override: 'override at submission', sweep: 'sweep point' }[x.source] || x.source)));
  if (!rows.length) return h('span', { class: 'muted' }, 'none recorded');
  return table(['name', 'value', 'set by'], rows, { 'data-testid': 'run-settings' });
}

/** The bands Fig. 13 draws about each step's reference θ_ref (from the samples, in degrees):
 *  the settling band of the step's metrics (docs/model.md §12: θ stays within ±`band_deg` from
 *  its settling time, ticked, to the step's end) and the tolerance of each `settles_within`
 *  check (its stored bound, |θ_ref − θ| below it from `after_s` after each step), so a reader
 *  sees which criterion a step met. Returns the boxes and their key. */
function stepBands(r, s) {
  const x = s.sample.t_s, ref = s.sample.theta_ref_deg || [];
  const refIn = (t0, t1) => {
    let v = null;
    for (let i = 0; i < x.length && x[i] < t1; i += 1) if (x[i] >= t0 && Number.isFinite(ref[i])) v = ref[i];
    return v;
  };
  const boxes = [], key = [];
  const steps = Array.isArray(r.steps) ? r.steps : [];
  const widths = new Set();
  for (const st of steps) {
    const level = refIn(st.t0, st.end_s);
    if (level === null || !(st.band_deg > 0)) continue;
    widths.add(num(st.band_deg));
    const at = st.settled && Number.isFinite(st.settling_time_s) ? st.t0 + st.settling_time_s : undefined;
    boxes.push({ kind: 'settled', step: st.index, from_s: st.t0, to_s: st.end_s, low: level - st.band_deg, high: level + st.band_deg,
      fill: 'var(--band-settle)', stroke: st.settled ? 'var(--band-settle-line)' : 'var(--fail)', at_s: at });
  }
  if (widths.size) {
    key.push({ color: 'var(--band-settle)', label: `settled: θ within ±${[...widths].join('/')}° of θ_ref from the tick (its settling time) to the step's end (docs/model.md §12), outlined red where the step never settled` });
  }
  const plan = r.plan || {}, tl = plan.timeline || {};
  const duration = tl.duration_s || x[x.length - 1];
  const assertions = plan.assertions || [];
  const asserted = (r.checks || []).filter((c) => c.kind === 'assertion');
  assertions.forEach((a, k) => {
    const w = a.window || {};
    if (a.signal !== 'theta_err' || w.window !== 'each_step' || !/^abs/.test((a.bound || {}).op || '')) return;
    const c = asserted[k];
    const tol = c && c.limit && c.limit.unit === 'deg' ? c.limit.value : (a.bound.value * 180) / Math.PI;
    if (!(tol > 0)) return;
    for (const st of tl.steps || []) {
      const from = st.t_s + w.after_s;
      const to = Math.min(duration, Number.isFinite(w.for_s) ? Math.min(from + w.for_s, st.end_s) : st.end_s);
      const level = refIn(st.t_s, st.end_s);
      if (!(to - from > 1e-9) || level === null) continue;
      boxes.push({ kind: 'settles_within', step: st.index, from_s: from, to_s: to, low: level - tol, high: level + tol,
        stroke: 'var(--band-check)', dash: [5, 3] });
    }
    const line = a.at && a.at.line ? ` (line ${a.at.line})` : '';
    key.push({ color: 'transparent', outline: 'var(--band-check)',
      label: `settles_within${line}: |θ_ref − θ| ${a.bound.op.slice(3)} ${num(tol)}° from ${w.after_s} s after each step${Number.isFinite(w.for_s) ? ` for ${w.for_s} s` : ' to its end'}${c ? ` — ${c.verdict}` : ''}` });
  });
  return { boxes, key };
}

function figures(grid, s, r) {
  const link = `run-${r.id}`;
  const duration = (r.plan && r.plan.timeline && r.plan.timeline.duration_s) || s.sample.t_s[s.sample.t_s.length - 1];
  const marks = planMarks(r.plan, duration, r.events || []);
  const x = s.sample.t_s, p = s.prediction;
  // The prediction is recorded at the same sample times; align it by time all the same.
  const pred = (key) => {
    const m = new Map(p.t_s.map((t, i) => [t.toFixed(4), p[key] ? p[key][i] : null]));
    return x.map((t) => (m.has(t.toFixed(4)) ? m.get(t.toFixed(4)) : null));
  };
  const height = heightFor(2);
  const { boxes, key } = stepBands(r, s);
  chart(plotEl(grid, 'fig-pitch'), { title: 'Fig. 13 — pitch θ and reference', y: { label: 'pitch [deg]' }, height, link, marks, boxes, key, series: [
    { label: 'θ_ref [deg]', color: COLORS.ref, dash: [6, 4] },
    { label: 'θ hybrid run [deg]', color: COLORS.run, width: 2.5 },
    { label: 'θ nonlinear prediction [deg]', color: COLORS.pred }] },
  [x, s.sample.theta_ref_deg, s.sample.theta_deg, pred('theta_deg')]);
  chart(plotEl(grid, 'fig-rate'), { title: 'Fig. 14 — pitch rate q', y: { label: 'pitch rate [deg/s]' }, height, link, marks, series: [
    { label: 'q hybrid run [deg/s]', color: COLORS.run, width: 2.5 },
    { label: 'q nonlinear prediction [deg/s]', color: COLORS.pred }] },
  [x, s.sample.q_deg_s, pred('q_deg_s')]);
  const [rd, rf] = matchedRanges(s.sample.cav_deg, s.sample.cav_n);
  chart(plotEl(grid, 'fig-cavitator'), { title: 'Fig. 15 — cavitator deflection δc, with the cavitator force scaled to it',
    y: { label: 'deflection [deg]', range: rd }, y2: { label: 'cavitator force rel. trim [N]', range: rf }, height, link, marks, series: [
      { label: 'cavitator force [N]', color: COLORS.force, width: 1, scale: 'y2' },
      { label: 'δc commanded [deg]', color: COLORS.cmd, dash: [6, 4] },
      { label: 'δc hybrid run [deg]', color: COLORS.run, width: 2.5 },
      { label: 'δc nonlinear prediction [deg]', color: COLORS.pred, width: 1.5 }] },
  [x, s.sample.cav_n, s.sample.cav_cmd_deg, s.sample.cav_deg, pred('cav_deg')]);
  // The transducer on the static model measures the deflection-and-gust part of the fin
  // force only; the prediction's is the whole force, motion part included (docs/model.md §6).
  chart(plotEl(grid, 'fig-fin'), { title: 'Fig. 15 — fin force', y: { label: 'fin force rel. trim [N]' }, height, link, marks, series: [
    { label: 'fin force measured: deflection and gust part [N]', color: COLORS.fin, width: 2 },
    { label: 'fin force predicted: whole force, with the motion part [N]', color: COLORS.pred }] },
  [x, s.sample.fin_n, pred('fin_n')]);
}

function resultTables(r) {
  // A loop-timing metric is coloured by the run's loop limits (a clean loop stays plain).
  const metrics = Object.entries(r.metrics || {}).sort(([a], [b]) => byCatalogue(a, b)).map(([k, v]) => {
    const m = metricLabel(k);
    const fig = loopFigure(k), level = loopLevel(fig, v, r.loop_limits);
    return [h('span', { title: k, 'data-metric': k }, m.text),
      h('span', { class: 'num', 'data-level': level, title: level ? `${level}: ${loopLimitText(fig, r.loop_limits)}` : null }, num(v, m))];
  });
  const checks = (r.checks || []).map((c) => h('tr', { class: c.verdict === 'fail' ? 'failed' : '', 'data-testid': 'check-row' },
    h('td', {}, c.name), h('td', {}, badge({ verdict: c.verdict })), h('td', { class: 'num' }, num(c.measured)),
    h('td', {}, c.bound), h('td', {}, c.first_failure_s !== null && c.first_failure_s !== undefined ? `${fmt(c.first_failure_s, 2)} s` : '—'),
    h('td', { class: 'muted' }, c.at ? `line ${c.at.split(':')[0]}` : '')));
  const steps = (Array.isArray(r.steps) ? r.steps : []).map((x) => [x.index + 1, fmt(x.rise_time_s, 3), fmt(x.overshoot_pct, 2),
    fmt(x.settling_time_s, 3), `${x.settled ? 'yes' : 'no'}${x.band_deg > 0 ? ` (±${num(x.band_deg)}°)` : ''}`, fmt(x.steady_state_error_deg, 4)]);
  return h('div', { class: 'row' },
    h('div', { class: 'panel grow' }, h('h2', {}, 'Checks'),
      table(['check', 'verdict', 'measured', 'bound', 'first failure', 'script'], checks, { 'data-testid': 'checks' }),
      steps.length ? [h('h2', {}, 'Pitch steps'), table(['step', 'rise 10–90% [s]', 'overshoot [%]', 'settling [s]', 'settled (band)', 'steady-state error [deg]'], steps, { 'data-testid': 'steps' })] : null),
    h('div', { class: 'panel side' }, h('h2', {}, 'Metrics'), table(['metric', 'value'], metrics, { 'data-testid': 'metrics' })));
}

/** The tunnel session's notes written while the run was running (`notes` of GET /runs/{id}). */
function notesPanel(r) {
  const notes = r.notes || [];
  if (!notes.length) return null;
  return h('div', { class: 'panel', 'data-testid': 'run-notes' }, h('h2', {}, 'Notes'),
    h('ul', {}, notes.map((n) => h('li', { 'data-testid': 'run-note' },
      h('span', { class: 'muted' }, `${when(n.at)} ${n.author}: `), h('span', { class: 'note-text' }, n.text)))));
}

async function one(main, id) {
  const r = await api(`/api/v1/runs/${id}`);
  const mcap = h('button', { 'data-testid': 'download-mcap', onclick: () => download(`/api/v1/runs/${id}/mcap`, `run-${id}.mcap`) }, 'Download MCAP');
  const csv = h('button', { 'data-testid': 'download-csv', title: 'the samples with the prediction beside them', onclick: () => download(`/api/v1/runs/${id}/csv`, `run-${id}.csv`) }, 'Download CSV');
  main.append(
    h('h1', {}, `Run ${r.id}: ${r.scenario.name} `, badge(r)),
    h('div', { class: 'row' },
      h('div', { class: 'panel grow' }, details(r)),
      h('div', { class: 'panel side' }, h('h2', {}, 'Downloads'), r.artifact ? [mcap, ' ', csv] : h('p', { class: 'muted', 'data-testid': 'no-recording' }, 'no recording yet'),
        isFinal(r.status) ? null : h('p', {}, h('a', { href: `#/live/${id}` }, 'watch live')))));
  if (r.artifact) {
    const grid = h('div', { class: 'charts', 'data-testid': 'run-figures' });
    main.append(grid);
    try {
      figures(grid, await api(`/api/v1/runs/${id}/series?rate_hz=${PLOT_RATE_HZ}`), r);
      grid.dataset.ready = 'true';
    } catch (e) { grid.append(problem(e)); }
  }
  main.append(resultTables(r));
  const notes = notesPanel(r);
  if (notes) main.append(notes);
}

async function compare(main, ids) {
  const runs = await Promise.all(ids.map((id) => api(`/api/v1/runs/${id}`)));
  const series = await Promise.all(ids.map((id) => api(`/api/v1/runs/${id}/series?rate_hz=${PLOT_RATE_HZ}`)));
  // The settings that tell the runs apart (a swept or overridden value): in the legends and the table.
  const valueOf = (r, name) => { const x = (r.settings || []).find((y) => y.name === name); return x ? valueText(x.value) : '—'; };
  const names = [...new Set(runs.flatMap((r) => (r.settings || []).map((x) => x.name)))].sort();
  const differ = names.filter((n) => new Set(runs.map((r) => valueOf(r, n))).size > 1 || runs.some((r) => (r.settings || []).some((x) => x.name === n && x.source === 'sweep')));
  const tag = (r) => (differ.length ? ` (${differ.map((n) => `${n}=${valueOf(r, n)}`).join(', ')})` : '');
  main.append(h('h1', {}, `Comparing runs ${ids.join(', ')}`));
  main.append(table(['run', 'scenario', 'controller', ...differ, 'verdict', 'tracking RMS [deg]', 'overshoot max [%]', 'gust pitch RMS [deg]'],
    runs.map((r, i) => [[h('span', { class: 'swatch', style: `background:${COLORS.palette[i % 7]}`, 'aria-hidden': 'true' }), h('a', { href: `#/runs/${r.id}` }, `#${r.id}`)], r.scenario.name, r.controller,
      ...differ.map((n) => h('code', { 'data-testid': 'compare-setting' }, valueOf(r, n))), badge(r),
      fmt(r.metrics.tracking_rms_deg), fmt(r.metrics.overshoot_pct_max, 2), fmt(r.metrics.gust_pitch_rms_deg)]), { 'data-testid': 'compare-table' }));
  const grid = h('div', { class: 'charts', 'data-testid': 'compare-figures' });
  main.append(grid);
  const quantities = [
    ['theta_deg', 'Pitch θ', 'pitch [deg]'], ['q_deg_s', 'Pitch rate q', 'pitch rate [deg/s]'],
    ['cav_deg', 'Cavitator deflection δc', 'deflection [deg]'], ['fin_n', 'Fin force (measured part)', 'fin force rel. trim [N]']];
  const link = `compare-${ids.join('-')}`;
  const longest = runs.reduce((a, r) => Math.max(a, (r.plan && r.plan.timeline && r.plan.timeline.duration_s) || 0), 0);
  // The plan's marks only when every run flew the same timeline (else they would mislead).
  const timeline = (r) => JSON.stringify(((r.plan && r.plan.timeline) || {}).events || []);
  const marks = runs.every((r) => timeline(r) === timeline(runs[0])) ? planMarks(runs[0].plan, longest) : undefined;
  for (const [key, title, label] of quantities) {
    const joined = uPlot.join(series.map((s) => [s.sample.t_s, s.sample[key]]));
    chart(plotEl(grid, `compare-${key}`), { title, y: { label }, height: heightFor(2), link, marks,
      series: ids.map((id, i) => ({ label: `run ${id}${tag(runs[i])} [${label.match(/\[(.*)\]/)[1]}]`, color: COLORS.palette[i % 7], width: 1.5 })) }, joined);
  }
  grid.dataset.ready = 'true';
}

export async function render(main, { ids }) {
  if (ids.length === 1) await one(main, ids[0]);
  else await compare(main, ids);
}
