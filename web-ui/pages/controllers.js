// Controllers: the presets and uploaded ones, upload (engineers), the versions with their
// promotion state (draft → verified → approved; failed_verification refused on the rig), an
// H∞ design form (engineers) with its |S|, |KS|, |T| against the inverse weights, and the
// loop analysis of docs/model.md §10 as plots — |S| and |T| with the spec lines (the paper's Fig. 11).

import { api, can } from '../lib/api.js';
import { h, fmt, table, problem, when } from '../lib/dom.js';
import { chart, COLORS, heightFor } from '../lib/plot.js';

const dB = (x) => (x > 0 ? 20 * Math.log10(x) : null);

/** One display name for a controller everywhere on the page: its own name and its version
 *  (the first 12 characters of its content hash). */
export function displayName(name, hash) {
  return hash ? `${name} @ ${hash.replace(/^[a-z0-9]+:/, '').slice(0, 12)}` : name;
}

const TWO_PI = 2 * Math.PI;

/** A frequency given in rad/s as the plots show it, in Hz, with rad/s in brackets. */
const hzOf = (radS) => (radS === null || radS === undefined || !Number.isFinite(radS) ? '—' : `${fmt(radS / TWO_PI, 3)} (${fmt(radS, 2)} rad/s)`);

function marginsTable(rep) {
  const row = (name, loop) => [name, loop.stable ? 'yes' : h('span', { class: 'error' }, 'NO'),
    loop.gain_margin ? `${fmt(loop.gain_margin, 2)} (${fmt(dB(loop.gain_margin), 1)} dB)` : '∞',
    hzOf(loop.gain_margin_rad_s), loop.phase_margin_deg !== null ? fmt(loop.phase_margin_deg, 1) : '∞', hzOf(loop.phase_margin_rad_s)];
  const i = rep.inner;
  return [
    table(['loop', 'stable', 'gain margin', 'at [Hz] (rad/s)', 'phase margin [deg]', 'at [Hz] (rad/s)'],
      [row('pitch rate (inner)', rep.inner), row('pitch (outer, broken at θ)', rep.outer)], { 'data-testid': 'margins' }),
    table(['figure (inner loop)', 'value'], [
      ['peak |S|', `${fmt(i.sensitivity_peak, 3)} (${fmt(dB(i.sensitivity_peak), 2)} dB)`], ['|S| at 0.01 rad/s (0.0016 Hz)', fmt(i.sensitivity_low, 4)],
      ['|S| first reaches 1 at [Hz] (rad/s)', hzOf(Number.isFinite(i.sensitivity_crossing_hz) ? i.sensitivity_crossing_hz * TWO_PI : null)], ['max |T| above 6 Hz', fmt(i.complementary_max_above_6hz, 3)],
      ['sample time [s] / delay [s] (samples)', `${rep.sample_time_s} / ${rep.delay_s} (${rep.delay_samples})`]]),
  ];
}

function specLine(freq, s) {
  return freq.map((f) => (f >= s.from_hz && f <= s.to_hz ? dB(s.max) : null));
}

async function showAnalysis(box, id) {
  box.replaceChildren(h('p', { class: 'muted' }, `analysing ${id}…`));
  const a = await api(`/api/v1/controllers/${encodeURIComponent(id)}/analysis`);
  box.replaceChildren(h('h2', { 'data-testid': 'analysis-title' }, `Loop analysis of ${displayName(a.controller, a.controller_hash)} on ${a.vehicle}`));
  const grid = h('div', { class: 'charts', 'data-testid': 'loop-plots' });
  box.append(grid);
  for (const [loop, title] of [['inner', 'Pitch-rate loop (Fig. 11): |S| and |T|'], ['outer', 'Pitch loop broken at θ: |S| and |T|']]) {
    const el = h('div', { class: 'chart', 'data-testid': `loop-${loop}` });
    grid.append(el);
    const specs = loop === 'inner' ? a.spec : [];
    chart(el, { title, x: { label: 'frequency [Hz]', log: true }, y: { label: 'magnitude [dB]' }, height: heightFor(2), series: [
      { label: '|S| [dB]', color: COLORS.run, width: 2 },
      { label: '|T| [dB]', color: COLORS.pred, width: 2 },
      ...specs.map((s) => ({ label: `spec: ${s.name} ≤ ${fmt(dB(s.max), 2)} [dB]`, color: COLORS.spec, dash: [8, 5], width: 2 }))] },
    [a.freq_hz, a[loop].sensitivity.map(dB), a[loop].complementary.map(dB), ...specs.map((s) => specLine(a.freq_hz, s))]);
  }
  box.append(h('div', { class: 'panel' }, h('h2', {}, 'Margins'), marginsTable(a.report)));
  grid.dataset.ready = 'true';
}

// The reference controller's weights (scenarios/design/reference-weights.toml) as JSON.
const REFERENCE_WEIGHTS = {
  sample_time_s: 0.025, outer_kp: 2.0, pade_order: 4, delay_s: 0.1, gamma_tolerance: 1e-4, controller_gamma_factor: 1.1,
  w1: { m: 2.5, omega_rad_s: 4.6, a: 0.01 }, w2: { gain: 0.02 }, w3: { m: 2.0, omega_rad_s: 4.0, a: 0.02 },
};

function stateBadge(v) {
  const cls = { approved: 'pass', failed_verification: 'fail', verified: 'running' }[v.state] || '';
  return h('span', { class: `badge ${cls}`, 'data-testid': `state-${v.id}` }, v.state);
}

function versionsPanel(list) {
  const rows = list.controllers.map((v) => [h('code', {}, v.id), stateBadge(v), v.origin,
    v.verified_suite_id ? h('a', { href: '#/trends' }, `suite ${v.verified_suite_id}`) : '—',
    v.approved_by ? `${v.approved_by}${v.approved_at ? ` (${when(v.approved_at)})` : ''}` : '—',
    v.failed_suite_id ? h('span', { class: 'error' }, `suite ${v.failed_suite_id} failed`) : '',
    v.missing || 'may fly the rig']);
  return h('div', { class: 'panel', 'data-testid': 'controller-versions' }, h('h2', {}, 'Versions and promotion'),
    table(['version', 'state', 'origin', 'verified by', 'approved by', 'last failure', 'rig'], rows));
}

function designPlots(box, d) {
  const hz = d.curves.freq_rad_s.map((w) => w / (2 * Math.PI));
  const grid = h('div', { class: 'charts', 'data-testid': 'design-plots' });
  box.append(grid);
  for (const [f, inv, name, w] of [['sensitivity', 'inv_w1', '|S|', '1/|W1|'], ['control_sensitivity', 'inv_w2', '|KS|', '1/|W2|'], ['complementary', 'inv_w3', '|T|', '1/|W3|']]) {
    const el = h('div', { class: 'chart', 'data-testid': `design-${f}` });
    grid.append(el);
    const series = [{ label: `${name} [dB]`, color: COLORS.run, width: 2 }];
    const data = [hz, d.curves[f].map(dB)];
    if (d.curves[inv]) { series.push({ label: `${w} [dB]`, color: COLORS.spec, dash: [8, 5], width: 2 }); data.push(d.curves[inv].map(dB)); }
    chart(el, { title: `${name} against ${w}`, x: { label: 'frequency [Hz]', log: true }, y: { label: 'magnitude [dB]' }, height: heightFor(3), series }, data);
  }
  grid.dataset.ready = 'true';
}

function designPanel() {
  const vehicle = h('input', { value: 'tunnel-scale-2015', 'data-testid': 'design-vehicle', 'aria-label': 'vehicle' });
  const weights = h('textarea', { rows: 8, class: 'mono wide', 'data-testid': 'design-weights', 'aria-label': 'weights (JSON)' });
  weights.value = JSON.stringify(REFERENCE_WEIGHTS, null, 1);
  const out = h('div', { 'data-testid': 'design-result' });
  const go = async () => {
    out.replaceChildren(h('p', { class: 'muted' }, 'designing…'));
    try {
      const body = JSON.stringify({ vehicle: vehicle.value.trim(), weights: JSON.parse(weights.value) });
      const d = await api('/api/v1/controllers/design', { method: 'POST', body });
      const s = d.summary, m = s.margins, p = s.maneuver || {};
      out.replaceChildren(
        h('p', {}, 'Stored ', h('a', { href: `#/controllers/${encodeURIComponent(d.controller.hash)}` }, h('code', {}, d.controller.id)), ' as ', stateBadge(d.controller),
          ` — γ = ${fmt(s.gamma, 4)} (controller at ${fmt(s.controller_gamma, 4)}), order ${s.controller_order}`),
        table(['inner GM', 'inner PM [deg]', 'outer GM', 'outer PM [deg]', 'peak |S|', 'overshoot [%]', 'rise [s]', 'gust pitch RMS [deg]'],
          [[fmt(m.inner_gain_margin, 2), fmt(m.inner_phase_margin_deg, 1), fmt(m.outer_gain_margin, 2), fmt(m.outer_phase_margin_deg, 1),
            fmt(m.sensitivity_peak, 3), fmt(p.overshoot_pct, 1), fmt(p.rise_time_s, 3), fmt(p.gust_pitch_rms_deg, 3)]], { 'data-testid': 'design-figures' }));
      designPlots(out, d);
    } catch (e) { out.replaceChildren(e instanceof SyntaxError ? h('p', { class: 'error' }, `weights: ${e.message}`) : problem(e)); }
  };
  return h('div', { class: 'panel', 'data-testid': 'design' }, h('h2', {}, 'Design an H∞ controller'),
    h('p', {}, 'vehicle (preset or stored name@version) ', vehicle), weights, h('p', {},
      h('button', { class: 'primary', onclick: go, 'data-testid': 'design-button' }, 'Design')), out);
}

export async function render(main, { id }) {
  const list = await api('/api/v1/controllers');
  const box = h('div', {});
  const rows = list.controllers.map((c) => [
    h('a', { href: `#/controllers/${encodeURIComponent(c.origin === 'preset' ? c.name : c.hash)}`, 'data-testid': 'controller-name' }, displayName(c.display_name || c.name, c.hash)),
    c.origin === 'preset' && c.display_name && c.display_name !== c.name ? `preset (ask for it as “${c.name}”)` : c.origin,
    h('code', { class: 'hash' }, c.hash), c.description || '', c.created_at ? when(c.created_at) : '']);
  const upload = can('engineer') ? (() => {
    const file = h('input', { type: 'file', accept: '.json,application/json', 'data-testid': 'controller-file', 'aria-label': 'controller file' });
    const msg = h('span', { 'data-testid': 'upload-result' });
    const go = async () => {
      if (!file.files.length) { msg.textContent = 'choose a controller JSON file first'; return; }
      try {
        const r = await api('/api/v1/controllers', { method: 'POST', body: await file.files[0].text() });
        location.hash = `#/controllers/${encodeURIComponent(r.hash)}`;
      } catch (e) { msg.replaceChildren(problem(e)); }
    };
    return h('div', { class: 'panel', 'data-testid': 'upload' }, h('h2', {}, 'Upload a controller'), file, ' ',
      h('button', { class: 'primary', onclick: go, 'data-testid': 'upload-button' }, 'Upload'), ' ', msg);
  })() : null;
  const versions = await api('/api/v1/controller-versions');
  main.append(h('h1', {}, 'Controllers'), h('div', { class: 'panel' }, table(['name @ version', 'origin', 'content hash (version)', 'description', 'uploaded'], rows, { 'data-testid': 'controllers' })),
    versionsPanel(versions), upload, can('engineer') ? designPanel() : null, box);
  const chosen = id || (list.controllers[0] && list.controllers[0].name);
  if (chosen) await showAnalysis(box, chosen).catch((e) => box.replaceChildren(problem(e)));
}
