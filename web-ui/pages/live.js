// Live: the running run's strip charts at 50 Hz over the WebSocket (θ and θ_ref, q, commanded
// and actual cavitator deflection, cavitator and fin forces, gust state), elapsed and remaining
// time from the plan, the queue, the abort button (operators) and the abort banner.

import { api, can, liveSocket, isFinal } from '../lib/api.js';
import { h, fmt, badge, banner } from '../lib/dom.js';
import { chart, COLORS, heightFor } from '../lib/plot.js';

/** Telemetry rate asked for, Hz, and the strip charts' window, s. */
const RATE_HZ = 50;
const WINDOW_S = 20;
const RECONNECT_MS = 2000;

// Each strip chart: title, axis label, and the telemetry fields it draws.
const STRIPS = [
  { title: 'Pitch θ and reference θ_ref', y: 'pitch [deg]', series: [
    { key: 'theta_ref_deg', label: 'θ_ref [deg]', color: COLORS.ref, dash: [6, 4] },
    { key: 'theta_deg', label: 'θ [deg]', color: COLORS.run, width: 2 }] },
  { title: 'Pitch rate q', y: 'pitch rate [deg/s]', series: [
    { key: 'q_ref_deg_s', label: 'q_ref [deg/s]', color: COLORS.ref, dash: [6, 4] },
    { key: 'q_deg_s', label: 'q [deg/s]', color: COLORS.run, width: 2 }] },
  { title: 'Cavitator deflection δc', y: 'deflection [deg]', series: [
    { key: 'cav_cmd_deg', label: 'commanded [deg]', color: COLORS.cmd, dash: [6, 4] },
    { key: 'cav_deg', label: 'actual [deg]', color: COLORS.cav, width: 2 }] },
  { title: 'Decomposed surface forces', y: 'force rel. trim [N]', series: [
    { key: 'cav_n', label: 'cavitator [N]', color: COLORS.cav },
    { key: 'fin_n', label: 'fin [N]', color: COLORS.fin }] },
  { title: 'Gust generator', y: 'flow angle [deg]', range: (u, lo, hi) => [Math.min(lo ?? 0, -1.2), Math.max(hi ?? 0, 1.2)], series: [
    { key: 'gust_angle_deg', label: 'gust angle [deg]', color: COLORS.gust },
    { key: 'gust_on', label: 'on (1) / off (0)', color: COLORS.ref, step: true, dash: [3, 3] }] },
];

export async function render(main, { run }) {
  const state = { run: null, plan: null, points: 0, t: 0, ended: false, dirty: false, closed: false };
  const data = STRIPS.map((s) => [[], ...s.series.map(() => [])]);
  const title = h('h2', { 'data-testid': 'live-title' }, 'Live — waiting for a run');
  const verdict = h('span', { 'data-testid': 'live-verdict' });
  const elapsed = h('span', { class: 'big', 'data-testid': 'elapsed' }, '—');
  const remaining = h('span', { class: 'big', 'data-testid': 'remaining' }, '—');
  const timing = h('span', { class: 'muted', 'data-testid': 'loop-timing' });
  const abort = can('operator')
    ? h('button', { class: 'danger', 'data-testid': 'abort', disabled: true, onclick: () => doAbort() }, 'ABORT RUN')
    : null;
  const queue = h('div', { 'data-testid': 'queue' });
  const events = h('ul', { class: 'muted', 'data-testid': 'events' });
  const grid = h('div', { class: 'charts', 'data-testid': 'live-charts', dataset: { points: '0' } });
  main.append(
    h('div', { class: 'row' },
      h('div', { class: 'grow' },
        h('div', { class: 'panel stats' }, title, verdict,
          h('span', {}, h('span', { class: 'label' }, 'elapsed [s]'), elapsed),
          h('span', {}, h('span', { class: 'label' }, 'remaining [s]'), remaining),
          timing,
          abort),
        grid),
      h('div', { class: 'side' },
        h('div', { class: 'panel' }, h('h3', {}, 'Queue'), queue),
        h('div', { class: 'panel' }, h('h3', {}, 'Events'), events))));
  const charts = STRIPS.map((s, i) => {
    const el = h('div', { class: 'chart' });
    grid.append(el);
    return chart(el, {
      title: s.title, y: { label: s.y, range: s.range }, height: heightFor(3),
      series: s.series.map((x) => ({ label: x.label, color: x.color, dash: x.dash, width: x.width, step: x.step })),
    }, data[i]);
  });

  async function refreshQueue() {
    const q = await api('/api/v1/queue').catch(() => null);
    if (!q) return;
    const item = (id, what) => h('li', {}, h('a', { href: `#/live/${id}` }, `run ${id}`), ` ${what}`);
    queue.replaceChildren(h('ul', {},
      q.running.map((r) => item(r.id, `running since ${new Date(r.started_at).toLocaleTimeString()}`)),
      q.queued.map((r) => item(r.id ?? r, 'queued'))));
    if (!q.running.length && !q.queued.length) queue.append(h('p', { class: 'muted' }, 'nothing queued'));
    return q;
  }

  function showTimes() {
    const d = state.plan && state.plan.timeline ? state.plan.timeline.duration_s : null;
    elapsed.textContent = fmt(state.t, 1);
    remaining.textContent = d === null ? '—' : fmt(Math.max(0, d - state.t), 1);
  }

  function showRun(r) {
    title.textContent = `Live — run ${r.id}: ${r.scenario.name} (${r.backend}${r.realtime ? ', real time' : ''})`;
    verdict.replaceChildren(badge(r));
    if (abort) abort.disabled = isFinal(r.status);
    if (r.status === 'aborted' || r.verdict === 'aborted') {
      banner(`Run ${r.id} ABORTED${r.abort_reason ? `: ${r.abort_reason}` : ''}`);
    }
  }

  async function watch(id) {
    if (state.run === id) return;
    if (state.run !== null && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ op: 'unsubscribe', channel: 'telemetry', run: state.run }));
    state.run = id;
    state.t = 0;
    state.ended = false;
    for (const d of data) for (const col of d) col.length = 0;
    state.dirty = true;
    events.replaceChildren();
    timing.textContent = '';
    ws.send(JSON.stringify({ op: 'subscribe', channel: 'telemetry', run: id, rate_hz: RATE_HZ }));
    const r = await api(`/api/v1/runs/${id}`);
    state.plan = r.plan;
    showRun(r);
    showTimes();
  }

  async function doAbort() {
    if (state.run === null) return;
    abort.disabled = true;
    await api(`/api/v1/runs/${state.run}/cancel`, { method: 'POST' }).catch((e) => banner(`Abort failed: ${e.message}`));
  }

  function push(m) {
    // A new run time before the last one means the stream restarted: start the window again.
    const x = data[0][0];
    if (x.length && m.t < x[x.length - 1]) for (const d of data) for (const col of d) col.length = 0;
    STRIPS.forEach((s, i) => {
      data[i][0].push(m.t);
      s.series.forEach((f, j) => {
        const v = m[f.key];
        data[i][j + 1].push(typeof v === 'boolean' ? Number(v) : v);
      });
      const cut = data[i][0].findIndex((t) => t >= m.t - WINDOW_S);
      if (cut > 0) for (const col of data[i]) col.splice(0, cut);
    });
    state.points += 1;
    state.t = m.t;
    state.dirty = true;
  }

  // The connection; a lost one (server restart) is reopened after RECONNECT_MS, re-watching the run.
  let ws = null;
  const connect = () => {
    ws = liveSocket('status=true');
    ws.onmessage = async (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === 'telemetry' && m.run === state.run) push(m);
      else if (m.type === 'event' && m.run === state.run) events.append(h('li', {}, `${fmt(m.t, 2)} s  ${m.message}`));
      else if (m.type === 'abort') banner(`Run ${m.run} ABORTED at t = ${fmt(m.t, 2)} s: ${m.reason}`);
      else if (m.type === 'end' && m.run === state.run) state.ended = true;
      else if (m.type === 'loop_timing' && m.run === state.run) {
        timing.textContent = `loop jitter p50 ${fmt(m.jitter_p50_us, 0)} µs, p99 ${fmt(m.jitter_p99_us, 0)} µs, max ${fmt(m.jitter_max_us, 0)} µs; ${m.overruns} overruns`;
      }
      else if (m.type === 'status') {
        refreshQueue();
        if (m.run === state.run) showRun(await api(`/api/v1/runs/${m.run}`));
        else if (m.status === 'running' && (state.run === null || state.ended) && run === null) watch(m.run);
      }
    };
    ws.onopen = async () => {
      link.textContent = '';
      const q = await refreshQueue();
      const again = state.run;
      state.run = null;
      if (run !== null) watch(run);
      else if (again !== null && !state.ended) watch(again);
      else if (q && q.running.length) watch(q.running[0].id);
    };
    ws.onclose = () => {
      if (state.closed) return;
      link.textContent = 'live connection lost; reconnecting…';
      setTimeout(() => { if (!state.closed) connect(); }, RECONNECT_MS);
    };
  };
  const link = h('span', { class: 'error', 'data-testid': 'link-state' });
  title.after(link);
  connect();

  // Redraw at most once per animation frame, whatever the message rate.
  const frame = () => {
    if (state.closed) return;
    if (state.dirty) {
      state.dirty = false;
      charts.forEach((c, i) => c.setData(data[i]));
      grid.dataset.points = String(state.points);
      showTimes();
    }
    requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
  window.hssvLive = state;

  return () => {
    state.closed = true;
    ws.close();
    charts.forEach((c) => { c.stopResize(); c.destroy(); });
  };
}
