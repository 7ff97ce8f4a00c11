// Scenarios: a Rhai editor with line numbers (a click or Enter starts editing, then Tab
// indents; Escape, then Tab, leaves it),
// validation on demand with each error marked at its line, a plan preview (timeline of the
// pitch reference and the gust; cleared when a validation fails), and submit.

import { api, allowed, session, ApiError } from '../lib/api.js';
import { h, fmt, table } from '../lib/dom.js';
import { chart, COLORS } from '../lib/plot.js';

const DEG = 180 / Math.PI;
const STARTER = `// A short maneuver: settle, one pitch step, a gust.
describe("one +5° step, then a 1° gust at 0.5 Hz");
vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

settle(1.0);
segment("step");
pitch_to(deg(5.0));  hold(3.0);
pitch_to(deg(0.0));  hold(3.0);
segment("gust");
gust_on(0.5, deg(1.0));  hold(6.0);  gust_off();

expect("overshoot_pct_max", "<", 20.0);
`;

/** The plan as the loop will fly it: θ_ref (deg) and the gust flow angle (deg, a sine while
 *  on) on a time grid fine enough for the fastest gust (20 points a period). */
function timelineSeries(plan) {
  const tl = plan.timeline;
  const fastest = Math.max(1, ...tl.events.filter((e) => e.kind === 'gust_on').map((e) => e.freq_hz));
  const dt = Math.min(0.05, 1 / (20 * fastest));
  const n = Math.min(20000, Math.ceil(tl.duration_s / dt) + 1);
  const xs = [], ref = [], gust = [];
  let k = 0, r = 0, g = null;
  for (let i = 0; i < n; i++) {
    const t = Math.min(tl.duration_s, i * dt);
    while (k < tl.events.length && tl.events[k].t_s <= t + 1e-9) {
      const e = tl.events[k++];
      if (e.kind === 'pitch_ref') r = e.theta_ref_rad * DEG;
      else if (e.kind === 'gust_on') g = { a: (e.amplitude_rad ?? 0) * DEG, f: e.freq_hz, t0: e.t_s };
      else if (e.kind === 'gust_off') g = null;
    }
    xs.push(t);
    ref.push(r);
    gust.push(g ? g.a * Math.sin(2 * Math.PI * g.f * (t - g.t0)) : 0);
  }
  return [xs, ref, gust];
}

export async function render(main) {
  const stored = await api('/api/v1/scenarios?limit=1000');
  const ta = h('textarea', { spellcheck: 'false', 'data-testid': 'editor', 'aria-label': 'scenario script', 'aria-describedby': 'editor-keys' });
  ta.value = STARTER;
  const gutter = h('div', { class: 'gutter mono', 'data-testid': 'gutter' });
  const errorsAt = new Map();
  const numbers = () => {
    const n = ta.value.split('\n').length;
    gutter.replaceChildren(...Array.from({ length: n }, (_, i) => h('div', {
      class: errorsAt.has(i + 1) ? 'err' : null, title: errorsAt.get(i + 1), 'data-line': i + 1,
    }, i + 1)));
    gutter.scrollTop = ta.scrollTop;
  };
  ta.addEventListener('input', () => { errorsAt.clear(); numbers(); });
  ta.addEventListener('scroll', () => { gutter.scrollTop = ta.scrollTop; });
  // Editing begins only by a click in the editor or an explicit key (Enter, or typing):
  // tabbing through the page passes the editor without touching the script. While editing,
  // Tab indents (Shift+Tab outdents the line); Escape ends editing, so the next Tab or
  // Shift+Tab leaves the editor as anywhere else on the page and the keyboard is never trapped.
  let editing = false;
  let pointer = false;
  const mode = (on) => { editing = on; ta.dataset.editing = String(on); if (on) delete ta.dataset.released; else ta.dataset.released = 'true'; };
  ta.addEventListener('mousedown', () => { pointer = true; });
  ta.addEventListener('focus', () => { mode(pointer); pointer = false; });
  ta.addEventListener('keydown', (ev) => {
    if (ev.key === 'Escape') { mode(false); return; }
    if (!editing && ev.key === 'Enter' && !ev.ctrlKey && !ev.metaKey && !ev.altKey) { ev.preventDefault(); mode(true); return; }
    if (ev.key === 'Tab' && editing) {
      ev.preventDefault();
      if (ev.shiftKey) {
        const start = ta.value.lastIndexOf('\n', ta.selectionStart - 1) + 1;
        const n = (ta.value.slice(start).match(/^ {1,4}/) || [''])[0].length;
        if (n) ta.setRangeText('', start, start + n, 'end');
      } else {
        ta.setRangeText('    ', ta.selectionStart, ta.selectionEnd, 'end');
      }
      ta.dispatchEvent(new Event('input'));
      return;
    }
    // Typing is editing too.
    if (!editing && ev.key.length === 1 && !ev.ctrlKey && !ev.metaKey && !ev.altKey) mode(true);
  });
  ta.addEventListener('blur', () => { mode(false); pointer = false; });

  const name = h('input', { name: 'name', value: 'dashboard', size: 24, 'data-testid': 'scenario-name', 'aria-label': 'scenario name' });
  const backend = h('select', { 'aria-label': 'backend', 'data-testid': 'backend' },
    [''].concat(session.meta.backends).map((b) => h('option', { value: b }, b || "script's backend")));
  const realtime = h('input', { type: 'checkbox', 'data-testid': 'realtime' });
  const load = h('select', { 'aria-label': 'load a stored scenario' }, h('option', { value: '' }, 'load a stored scenario…'),
    stored.scenarios.map((s) => h('option', { value: s.id }, `${s.name} (v${s.version})`)));
  load.addEventListener('change', async () => {
    if (!load.value) return;
    const s = await api(`/api/v1/scenarios/${load.value}`);
    ta.value = s.source; name.value = s.name; errorsAt.clear(); numbers();
  });
  const result = h('div', { 'data-testid': 'validation' });
  const preview = h('div', { class: 'chart', 'data-testid': 'plan-preview' });
  let previewChart = null;

  const body = () => {
    const b = { source: ta.value, name: name.value || 'dashboard' };
    if (backend.value) b.backend = backend.value;
    return b;
  };
  const showErrors = (e) => {
    const errs = (e instanceof ApiError && e.body.errors) || [];
    for (const x of errs) errorsAt.set(x.line, x.message);
    numbers();
    result.replaceChildren(h('p', { class: 'error' }, e.message),
      h('ul', { class: 'errors' }, errs.map((x) => h('li', { 'data-testid': 'script-error', 'data-line': x.line, onclick: () => goTo(x.line) },
        `line ${x.line}, column ${x.column}: ${x.message}`))));
  };
  const goTo = (line) => {
    const lines = ta.value.split('\n');
    const start = lines.slice(0, line - 1).reduce((a, l) => a + l.length + 1, 0);
    ta.focus();
    ta.setSelectionRange(start, start + (lines[line - 1] || '').length);
  };

  const clearPreview = () => {
    if (previewChart) { previewChart.release(); previewChart = null; }
    preview.replaceChildren();
  };

  async function validate() {
    errorsAt.clear();
    clearPreview();
    result.replaceChildren(h('p', { class: 'muted' }, 'validating…'));
    try {
      const v = await api('/api/v1/validate', { method: 'POST', body: body() });
      numbers();
      const p = v.plan;
      result.replaceChildren(h('p', { 'data-testid': 'valid' }, `Valid: ${p.run_count} run(s) of ${fmt(p.duration_s, 1)} s, vehicle ${p.vehicle}, controller ${p.controller}, backend ${p.backend}.`),
        table(['t [s]', 'event', 'script line'], v.plan_json.timeline.events.map((e) => [fmt(e.t_s, 2),
          e.kind === 'pitch_ref' ? `θ_ref → ${fmt(e.theta_ref_rad * DEG, 2)}°` : e.kind === 'gust_on' ? `gust on, ${fmt((e.amplitude_rad ?? 0) * DEG, 2)}° at ${e.freq_hz} Hz` : `${e.kind}${e.label ? ` '${e.label}'` : ''}`,
          e.at ? e.at.line : '']), { 'data-testid': 'timeline' }));
      previewChart = chart(preview, { title: 'Plan preview: pitch reference and gust', y: { label: 'angle [deg]' }, height: 260, series: [
        { label: 'θ_ref [deg]', color: COLORS.ref, width: 2 },
        { label: 'gust flow angle [deg]', color: COLORS.gust }] }, timelineSeries(v.plan_json));
      return true;
    } catch (e) {
      showErrors(e);
      return false;
    }
  }

  async function submit() {
    try {
      const b = body();
      b.realtime = realtime.checked;
      const r = await api('/api/v1/runs', { method: 'POST', body: b });
      const id = r.runs[0].id;
      location.hash = realtime.checked ? `#/live/${id}` : `#/runs/${id}`;
    } catch (e) { showErrors(e); }
  }

  main.append(h('h1', {}, 'Scenarios'),
    h('div', { class: 'row' },
      h('div', { class: 'grow' },
        h('div', { class: 'panel filters' }, load, h('label', {}, 'name ', name), h('label', {}, 'backend ', backend),
          allowed('submit') ? h('label', {}, realtime, ' real time (watch it live)') : null),
        h('div', { class: 'editor' }, gutter, ta),
        h('p', { class: 'muted small', id: 'editor-keys' }, 'Click in the editor or press Enter on it to edit; then Tab indents and Shift+Tab outdents, and Escape, then Tab, leaves it.'),
        // Only the controls the caller's role may use (GET /api/v1/me's permissions).
        h('p', {}, allowed('validate') ? h('button', { 'data-testid': 'validate', onclick: validate }, 'Validate') : null, ' ',
          allowed('submit') ? h('button', { class: 'primary', 'data-testid': 'submit', onclick: submit }, 'Submit run')
            : h('span', { class: 'muted', 'data-testid': 'read-only' }, allowed('validate') ? 'Your role may validate but not submit.' : 'Your role may read scenarios; validating and submitting need an engineer token.'))),
      h('div', { class: 'grow' }, h('div', { class: 'panel' }, h('h2', {}, 'Validation and plan'), result), preview)));
  numbers();
  return clearPreview;
}
