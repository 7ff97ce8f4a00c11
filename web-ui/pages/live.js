// Live: the running run's strip charts at 50 Hz over the WebSocket (θ and θ_ref, q, commanded
// and actual cavitator deflection, cavitator and fin forces, gust state), elapsed and remaining
// time from the plan, the latest values, the queue, the events, and the abort (with a
// confirmation naming the run and a reason) for callers whose role may cancel the run.
//
// The charts keep the whole run: a client that joins late gets the run so far from the server
// (`history` messages) before the live frames, so a reload mid-run shows the same picture.
// Following live, the charts show the last `window` seconds; Pause (or a drag-zoom, or the
// scrub slider) holds the view on any part of the run while data keeps arriving; Resume
// follows live again. A zoom on one chart zooms them all.
//
// What the page says about the run is the server's word, never the page's own data: the
// status, verdict and abort control follow the server's status messages (and a fresh read
// of the run on every (re)connect); "elapsed" is the server's clock (the run's start on the
// wall clock, from the frames' `due_us`); how far the charts are behind the server (the
// frames' `sent_us` against the wall clock) shows whenever it passes a second. Moving to
// another run blanks every readout and legend first.

import { api, mayCancel, liveSocket, isFinal } from '../lib/api.js';
import { h, fmt, num, badge, banner, clearBanner, loopFigure, loopLevel, loopLimitText } from '../lib/dom.js';
import { chart, COLORS, heightFor, widthIn } from '../lib/plot.js';

/** Telemetry rate asked for, Hz, and the default window while following live, s. */
const RATE_HZ = 50;
const WINDOW_S = 20;
const WINDOWS = [[10, '10 s'], [20, '20 s'], [60, '60 s'], [Infinity, 'whole run']];
const RECONNECT_MS = 2000;
/** Behind the server by more than this, s, the page says so; and reads the run's status by
 *  HTTP every BEHIND_POLL_MS (the status messages queue behind the late frames). */
const BEHIND_S = 1;
const BEHIND_POLL_MS = 2000;
/** Falling behind, the page asks for half the rate (down to RATE_HZ / 8) every RATE_STEP_MS
 *  while the lag does not shrink; caught up (under a second) for RATE_BACK_MS, double again. */
const RATE_STEP_MS = 3000;
const RATE_BACK_MS = 10000;
/** The chart layouts: all five on one screen, or fewer and taller (indices into STRIPS). */
const LAYOUTS = [['all', 'all five charts', [0, 1, 2, 3, 4]], ['main', 'θ, q, δc: taller', [0, 1, 2]], ['pitch', 'θ only: tallest', [0]]];
/** From this window width up the charts share the screen's height (below it they stack). */
const FIT_MIN_PX = 900;
/** Points kept per chart; a longer run keeps every other one (the whole run, half the rate). */
const MAX_POINTS = 120000;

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

// The latest-value readout: label, field, digits.
const LATEST = [
  ['θ [deg]', 'theta_deg', 2], ['θ_ref [deg]', 'theta_ref_deg', 2], ['q [deg/s]', 'q_deg_s', 2],
  ['δc [deg]', 'cav_deg', 2], ['δc cmd [deg]', 'cav_cmd_deg', 2], ['δf [deg]', 'fin_deg', 2],
  ['cavitator [N]', 'cav_n', 2], ['fin [N]', 'fin_n', 2], ['gust [deg]', 'gust_angle_deg', 2],
];

export async function render(main, { run }) {
  const state = {
    run: null, info: null, plan: null, points: 0, t: 0, ended: false, dirty: false, closed: false,
    // The view: following live (the last `width` s), or held at [min, max].
    follow: true, width: WINDOW_S, min: 0, max: WINDOW_S, history: false, latest: null,
    // The server's word: the run's status, its start on the wall clock (µs, from `due_us`),
    // when the newest frame shown left the server (µs), and the run time it ended at.
    status: null, originUs: null, sentUs: null, endT: null, behind: 0,
    // The live rate asked for, Hz, and when (and at what lag) it last changed.
    rateHz: RATE_HZ, rateAt: 0, rateLag: 0,
  };
  const data = STRIPS.map((s) => [[], ...s.series.map(() => [])]);
  const title = h('h1', { 'data-testid': 'live-title' }, 'Live — waiting for a run');
  const verdict = h('span', { 'data-testid': 'live-verdict' });
  const elapsed = h('span', { class: 'big', 'data-testid': 'elapsed' }, '—');
  const remaining = h('span', { class: 'big', 'data-testid': 'remaining' }, '—');
  const remainingBox = h('span', {}, h('span', { class: 'label' }, 'remaining [s]'), remaining);
  // Its own row of fixed height: the text changes every second and must not move the controls.
  const timing = h('span', { class: 'muted live-timing', 'data-testid': 'loop-timing' });
  const abortSlot = h('span', {});
  // How far behind the server the charts are: hidden within BEHIND_S, loud beyond it.
  const behind = h('div', { class: 'behind', role: 'status', 'data-testid': 'behind', hidden: true });
  // The live rate the server sends while this client falls behind.
  const rateNote = h('span', { class: 'muted', 'data-testid': 'live-rate' });
  // A run that ended before the page reached it: where its whole record is.
  const ended = h('p', { class: 'panel', 'data-testid': 'ended', hidden: true });
  const queue = h('div', { 'data-testid': 'queue' });
  const events = h('ul', { class: 'muted live-events', 'data-testid': 'events' });
  const grid = h('div', { class: 'charts', 'data-testid': 'live-charts', title: 'drag on a chart to zoom (all follow), double-click for the whole run', dataset: { points: '0', paused: 'false', layout: 'all' } });
  const latestAt = h('span', { class: 'muted', 'data-testid': 'latest-t' }, '');
  const latestCells = LATEST.map(() => h('td', { class: 'num' }, '—'));
  const latest = h('table', { class: 'latest', 'data-testid': 'latest' },
    h('tbody', {}, LATEST.map(([label], i) => h('tr', {}, h('th', {}, label), latestCells[i]))));

  // The view controls: pause/resume, the window while following, the scrub slider over the run.
  const pause = h('button', { 'data-testid': 'pause', onclick: () => (state.follow ? hold() : resume()) }, 'Pause');
  const windowSel = h('select', { 'data-testid': 'window', 'aria-label': 'window while following live', onchange: () => {
    state.width = Number(windowSel.value);
    if (state.follow) state.dirty = true;
    else { const end = state.max; setView(Number.isFinite(state.width) ? end - state.width : 0, end); }
  } }, WINDOWS.map(([w, label]) => h('option', { value: String(w), selected: w === WINDOW_S }, label)));
  const scrub = h('input', { type: 'range', min: '0', max: '0', step: '0.05', value: '0', 'data-testid': 'scrub',
    'aria-label': 'scrub back over the run: end of the view [s]', class: 'scrub', oninput: () => {
      const end = Math.max(Number(scrub.value), 0.5);
      hold();
      setView(Number.isFinite(state.width) ? Math.max(0, end - state.width) : 0, end);
    } });
  const viewText = h('span', { class: 'muted', 'data-testid': 'view-range' });
  const layoutSel = h('select', { 'data-testid': 'layout', 'aria-label': 'chart layout', onchange: () => fit() },
    LAYOUTS.map(([v, label]) => h('option', { value: v }, label)));
  // One row, so the charts keep the screen's height (the zoom's hint is the grid's title).
  const controls = h('div', { class: 'panel live-controls' }, pause, ' window ', windowSel, ' ', layoutSel, ' ', scrub, ' ', viewText);

  main.append(
    h('div', { class: 'row' },
      h('div', { class: 'grow' },
        h('div', { class: 'panel stats' }, title, verdict,
          h('span', {}, h('span', { class: 'label' }, 'elapsed [s]'), elapsed),
          remainingBox,
          abortSlot,
          timing),
        behind,
        ended,
        controls,
        grid),
      h('div', { class: 'side' },
        h('div', { class: 'panel' }, h('h3', {}, 'Latest values ', latestAt), latest),
        h('div', { class: 'panel' }, h('h3', {}, 'Queue'), queue),
        h('div', { class: 'panel' }, h('h3', {}, 'Events'), events))));

  const charts = STRIPS.map((s, i) => {
    const el = h('div', { class: 'chart', 'data-strip': String(i) });
    grid.append(el);
    return chart(el, {
      title: s.title, y: { label: s.y, range: s.range }, height: heightFor(3),
      series: s.series.map((x) => ({ label: x.label, color: x.color, dash: x.dash, width: x.width, step: x.step })),
    }, data[i]);
  });

  /** Shows the layout's charts; on a wide screen sizes them so they all fit under the
   *  controls in the window's height, each as tall as that allows. */
  function fit() {
    const shown = LAYOUTS.find(([v]) => v === layoutSel.value)[2];
    grid.dataset.layout = layoutSel.value;
    charts.forEach((c, i) => { c.root.parentElement.hidden = !shown.includes(i); });
    if (window.innerWidth < FIT_MIN_PX) {
      charts.forEach((c) => c.setSize({ width: widthIn(c.root.parentElement), height: heightFor(3) }));
      return;
    }
    const els = shown.map((i) => charts[i].root.parentElement);
    const cols = new Set(els.map((e) => e.offsetLeft)).size || 1;
    const rows = Math.ceil(els.length / cols);
    const top = grid.getBoundingClientRect().top + window.scrollY;
    state.gridTop = top;
    const gap = parseFloat(getComputedStyle(grid).rowGap) || 0;
    const overhead = Math.max(...shown.map((i) => charts[i].root.parentElement.offsetHeight - charts[i].height));
    const each = Math.floor((window.innerHeight - top - 8 - gap * (rows - 1)) / rows - overhead);
    const height = Math.max(120, Math.min(700, each));
    for (const i of shown) charts[i].setSize({ width: widthIn(els[shown.indexOf(i)]), height });
    state.fitting = true;
    // What the estimate missed (a legend that wrapped anew), taken off each row once the
    // charts have their size (uPlot applies it on the next frame).
    requestAnimationFrame(() => requestAnimationFrame(() => {
      state.fitting = false;
      if (state.closed) return;
      const over = Math.max(...els.map((e) => e.getBoundingClientRect().bottom + window.scrollY)) - (window.innerHeight - 8);
      if (!(over > 0) || height <= 120) return;
      const less = Math.max(120, height - Math.ceil(over / rows));
      for (const i of shown) charts[i].setSize({ width: widthIn(els[shown.indexOf(i)]), height: less });
    }));
  }
  /** Whether a fitted layout's charts now reach past the window (a legend that wrapped with
   *  longer values), while they could still shrink. */
  function overflows() {
    if (state.fitting || window.innerWidth < FIT_MIN_PX) return false;
    const shown = charts.filter((c) => !c.root.parentElement.hidden);
    if (!shown.length || shown.every((c) => c.height <= 120)) return false;
    return Math.max(...shown.map((c) => c.root.parentElement.getBoundingClientRect().bottom)) > window.innerHeight - 6;
  }
  const refit = () => requestAnimationFrame(() => { if (!state.closed) fit(); });
  window.addEventListener('resize', refit);
  refit();

  // A drag-zoom or double-click on one chart (a new x range right after the user's hand was
  // on it) holds the view there on every chart.
  const set = charts.map(() => ({ min: null, max: null }));
  const near = (a, b) => a !== null && Math.abs(a - b) < 1e-6;
  charts.forEach((c, i) => {
    let touched = -Infinity;
    for (const ev of ['mousedown', 'mouseup', 'dblclick']) c.over.addEventListener(ev, () => { touched = performance.now(); });
    c.hooks.setScale = (c.hooks.setScale || []).concat([(u, key) => {
      if (key !== 'x' || state.closed || performance.now() - touched > 1000) return;
      const { min, max } = u.scales.x;
      if (min === null || max === null || (near(set[i].min, min) && near(set[i].max, max))) return;
      touched = -Infinity;
      hold();
      setView(min, max);
    }]);
  });

  /** Shows [min, max] s on every chart with the data so far. */
  function setView(min, max) {
    if (!(max > min)) max = min + 1;
    state.min = min;
    state.max = max;
    charts.forEach((c, i) => {
      set[i] = { min, max };
      c.setData(data[i], false);
      c.setScale('x', { min, max });
    });
    grid.dataset.xmin = fmt(min, 3);
    grid.dataset.xmax = fmt(max, 3);
    viewText.textContent = `view ${fmt(min, 1)}–${fmt(max, 1)} s of ${fmt(state.t, 1)} s`;
    if (!state.follow) scrub.value = String(Math.min(max, state.t));
  }

  function hold() {
    state.follow = false;
    pause.textContent = 'Resume live';
    grid.dataset.paused = 'true';
  }

  function resume() {
    state.follow = true;
    pause.textContent = 'Pause';
    grid.dataset.paused = 'false';
    state.dirty = true;
  }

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

  /** Run time on the server's clock, s: real time since the run's start while it runs (a
   *  real-time run's frames give the start), where it ended once it has; otherwise the data's. */
  function serverT() {
    if (state.endT !== null) return state.endT;
    if (state.originUs !== null && state.status === 'running') return Math.max(state.t, (Date.now() * 1000 - state.originUs) / 1e6);
    return state.t;
  }

  function showTimes() {
    const d = state.plan && state.plan.timeline ? state.plan.timeline.duration_s : null;
    const t = d === null ? serverT() : Math.min(serverT(), d);
    elapsed.textContent = state.run === null ? '—' : fmt(t, 1);
    remaining.textContent = d === null ? '—' : fmt(Math.max(0, d - t), 1);
    // Once the server says the run has ended there is nothing remaining to show.
    remainingBox.hidden = state.status === null || isFinal(state.status);
  }

  /** How far the charts are behind the server: the newest frame's send time against the
   *  wall clock, while the server says the run is running; loud beyond BEHIND_S. */
  function showBehind() {
    const live = state.status === 'running' && state.sentUs !== null;
    state.behind = live ? Math.max(0, (Date.now() * 1000 - state.sentUs) / 1e6) : 0;
    grid.dataset.behind = fmt(state.behind, 2);
    const far = live && state.behind > BEHIND_S;
    behind.hidden = !far;
    if (!far) return;
    const why = state.history ? 'the link or this screen is slow' : 'the run so far is still arriving';
    behind.textContent = `BEHIND LIVE by ${fmt(state.behind, 1)} s: the charts show t = ${fmt(state.t, 1)} s, the run is at ${fmt(serverT(), 1)} s (${why})`;
  }

  function showLatest() {
    const m = state.latest;
    latestAt.textContent = m ? `at t = ${fmt(m.t, 2)} s` : '';
    LATEST.forEach(([, key, digits], i) => { latestCells[i].textContent = m ? fmt(m[key], digits) : '—'; });
  }

  /** Who aborted a run and why, as the banner says it. */
  function abortText(r, t) {
    const who = r.cancelled_by ? ` by ${r.cancelled_by}` : '';
    const at = Number.isFinite(t) ? ` at t = ${fmt(t, 2)} s` : '';
    const why = r.cancel_reason || r.abort_reason || (r.cancelled_by ? 'no reason given' : '');
    const name = r.scenario && r.scenario.name ? ` (${r.scenario.name})` : '';
    return `Run ${r.id} ABORTED${who}${at}${why ? `: ${why}` : ''}${name}`;
  }

  /** The banner for a run the server says has ended: an alarm for an abort or an
   *  interruption, a notice (gone with the page) for a run done. */
  function endBanner(r) {
    const name = r.scenario && r.scenario.name ? ` (${r.scenario.name})` : '';
    if (r.status === 'interrupted') {
      const why = r.error || 'the server stopped while it ran';
      banner(`Run ${r.id} INTERRUPTED at t ≈ ${fmt(serverT(), 1)} s: ${why}; it will not resume${name}`);
    } else if (r.status === 'aborted' || r.status === 'cancelled' || r.verdict === 'aborted') {
      const note = (r.events || []).filter((e) => e.kind === 'cancel').pop();
      banner(abortText(r, note ? note.t_s : NaN));
    } else if (r.status === 'done') {
      banner(`Run ${r.id} ended: ${r.verdict || 'done'}${name}`, 'end');
    }
  }

  /** Shows what the server says of the run watched: `r` is a read of the run, or the
   *  status and verdict of a status message (merged into what the page knows of it). */
  function showRun(r) {
    if (r.id !== undefined && r.id !== state.run) return;
    state.info = { ...(state.info || { id: state.run }), ...r };
    const info = state.info;
    if (info.plan) state.plan = info.plan;
    state.status = info.status;
    if (info.scenario) title.textContent = `Live — run ${info.id}: ${info.scenario.name} (${info.backend}${info.realtime ? ', real time' : ''})`;
    // The status as the server has it, and the verdict beside it when that says otherwise
    // (an interrupted run's verdict is aborted).
    const shownStatus = info.status === 'done' || !info.status ? [] : [badge({ status: info.status })];
    if (info.verdict && info.verdict !== info.status) shownStatus.push(badge({ verdict: info.verdict }));
    verdict.replaceChildren(...(shownStatus.length ? shownStatus : [badge(info)]));
    // The abort control exists only while the server says the run is running, for a caller
    // whose role may cancel this run.
    const has = abortSlot.querySelector('[data-testid=abort]');
    if (mayCancel(info) && info.status === 'running') {
      if (!has) abortSlot.append(h('button', { class: 'danger', 'data-testid': 'abort', onclick: () => confirmAbort() }, 'ABORT RUN'));
    } else abortSlot.replaceChildren();
    if (isFinal(info.status)) {
      if (state.endT === null && state.originUs !== null && info.finished_at) {
        state.endT = Math.max(state.t, (Date.parse(info.finished_at) * 1000 - state.originUs) / 1e6);
      }
      // The banner from a read of the run (a status message alone lacks who and why).
      if (r.scenario) endBanner(info);
    }
    showTimes();
    showBehind();
  }

  /** Reads the run watched again and shows it; a failed read leaves the page as it is (the
   *  next status message or reconnect reads it again). */
  async function reread() {
    const id = state.run;
    const r = await api(`/api/v1/runs/${id}`).catch(() => null);
    if (!r || state.closed || state.run !== id) return null;
    showRun(r);
    return r;
  }

  /** The confirmation (the browser's own prompt: modal, keyboard-ready, never styled away):
   *  names the run and takes a reason; only OK asks the server to stop it. */
  async function confirmAbort() {
    const r = state.info;
    if (!r || state.status !== 'running') return;
    const what = r.backend === 'rig' ? 'The surfaces go to neutral and the rig run ends aborted.' : 'The run stops now and ends cancelled (verdict aborted).';
    const reason = window.prompt(`Abort run ${r.id}: ${r.scenario.name}?\n${what} Queued by ${r.owner || 'nobody'}.\n\nReason (stored with the run's events):`, '');
    if (reason === null) return;
    const b = abortSlot.querySelector('[data-testid=abort]');
    if (b) b.disabled = true;
    try {
      const body = reason.trim() ? { reason: reason.trim().slice(0, 500) } : {};
      await api(`/api/v1/runs/${r.id}/cancel`, { method: 'POST', body });
    } catch (e) {
      banner(`Abort of run ${r.id} failed: ${e.message}`);
      if (b) b.disabled = false;
    }
  }

  function clear() {
    for (const d of data) for (const col of d) col.length = 0;
    state.points = 0;
    state.latest = null;
  }

  /** Forgets everything shown of the run before: readouts, legends, events, timing, the
   *  charts' data, so nothing of it stands under the next run's title. */
  function blank(id) {
    clear();
    Object.assign(state, { fitted: false, info: null, plan: null, t: 0, ended: false, history: false, status: null, originUs: null, sentUs: null, endT: null, behind: 0, rateHz: RATE_HZ, rateAt: 0, rateLag: 0 });
    title.textContent = `Live — run ${id}`;
    verdict.replaceChildren();
    abortSlot.replaceChildren();
    events.replaceChildren();
    timing.textContent = '';
    timing.dataset.worst = '';
    timing.classList.add('muted');
    rateNote.textContent = '';
    ended.hidden = true;
    ended.replaceChildren();
    charts.forEach((c, i) => { c.setData(data[i]); c.setLegend({ idx: null }); });
    clearBanner('end');
    showLatest();
    showTimes();
    showBehind();
  }

  /** A run that ended before the page reached it: its samples from the recording (or, if
   *  they cannot be read, only the link to its run detail, which is always there). */
  async function showEnded(id) {
    ended.replaceChildren(`Run ${id} ended before this page reached it: `, h('a', { href: `#/runs/${id}`, 'data-testid': 'ended-link' }, `its run detail (checks, metrics, recording)`));
    ended.hidden = false;
    const s = await api(`/api/v1/runs/${id}/series?rate_hz=${RATE_HZ}`).catch(() => null);
    if (!s || state.closed || state.run !== id || state.points) return;
    const cols = s.sample || {};
    (cols.t_s || []).forEach((t, k) => {
      const m = { t };
      for (const st of STRIPS) for (const f of st.series) m[f.key] = cols[f.key] ? cols[f.key][k] : null;
      for (const [, key] of LATEST) m[key] = cols[key] ? cols[key][k] : null;
      push(m);
    });
    for (const e of s.events || []) if (Number.isFinite(e.t_s)) addEvent({ t: e.t_s, message: e.message, kind: e.kind });
    state.history = true;
    grid.dataset.history = 'recorded';
  }

  async function watch(id) {
    if (state.run === id) return;
    if (state.run !== null && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ op: 'unsubscribe', channel: 'telemetry', run: state.run }));
    state.run = id;
    grid.dataset.history = 'pending';
    blank(id);
    state.dirty = true;
    ws.send(JSON.stringify({ op: 'subscribe', channel: 'telemetry', run: id, rate_hz: RATE_HZ, coarse_first: true }));
    const r = await reread();
    if (r && isFinal(r.status)) showEnded(id);
  }

  function push(m) {
    // A new run time before the last one means the stream restarted: start again.
    const x = data[0][0];
    if (x.length && m.t < x[x.length - 1]) clear();
    STRIPS.forEach((s, i) => {
      data[i][0].push(m.t);
      s.series.forEach((f, j) => {
        const v = m[f.key];
        data[i][j + 1].push(typeof v === 'boolean' ? Number(v) : v);
      });
      if (data[i][0].length > MAX_POINTS) data[i] = data[i].map((col) => col.filter((_, k) => k % 2 === 0));
    });
    state.points += 1;
    state.t = m.t;
    state.latest = m;
    state.dirty = true;
    // The server's clock: when the frame left, and (real time) when the run started.
    if (Number.isFinite(m.sent_us)) state.sentUs = m.sent_us;
    if (Number.isFinite(m.due_us)) state.originUs = m.due_us - m.t * 1e6;
  }

  /** Samples of the history that go between those already shown (a coarse-first history's
   *  second part), merged in by time. */
  function refine(frames) {
    const add = frames.filter((f) => f.type === 'telemetry' && Number.isFinite(f.t));
    if (!add.length) return;
    STRIPS.forEach((s, i) => {
      const old = data[i], xs = old[0];
      const cols = old.map(() => []);
      let a = 0, b = 0;
      while (a < xs.length || b < add.length) {
        if (b >= add.length || (a < xs.length && xs[a] <= add[b].t)) {
          old.forEach((c, j) => cols[j].push(c[a]));
          a += 1;
        } else {
          cols[0].push(add[b].t);
          s.series.forEach((f, j) => { const v = add[b][f.key]; cols[j + 1].push(typeof v === 'boolean' ? Number(v) : v); });
          b += 1;
        }
      }
      data[i] = cols;
    });
    state.points += add.length;
    state.dirty = true;
  }

  function addEvent(m) {
    const cancel = m.kind === 'cancel';
    events.append(h('li', { class: cancel ? 'cancel' : null, 'data-kind': m.kind || 'loop' }, `${fmt(m.t, 2)} s  ${m.message}`));
    if (cancel) banner(abortText({ ...(state.info || { id: m.run }), cancelled_by: m.by, cancel_reason: m.reason }, m.t));
  }

  /** One frame of the run watched, live or from its history. */
  function frame(m) {
    if (m.type === 'telemetry') push(m);
    else if (m.type === 'event') addEvent(m);
    else if (m.type === 'abort') {
      events.append(h('li', { class: 'cancel', 'data-kind': 'trip' }, `${fmt(m.t, 2)} s  safety trip: ${m.reason}`));
      banner(`Run ${m.run} ABORTED at t = ${fmt(m.t, 2)} s: ${m.reason}`);
    } else if (m.type === 'loop_timing') {
      showTiming(m);
    }
  }

  /** The loop's timing, each figure coloured by the limits the message carries (the rig's
   *  `[rig.limits]` and the loop's period): amber past the period or for any overrun, red at
   *  the rig's trip limit; the line plain only while every figure is clean. */
  function showTiming(m) {
    const fig = (label, name, value, unit) => {
      const f = loopFigure(name), level = loopLevel(f, value, m.limits);
      return h('span', { class: 'loop-fig', 'data-figure': name, 'data-level': level, title: level ? `${level}: ${loopLimitText(f, m.limits)}` : null },
        `${label} ${num(value, { count: !unit })}${unit ? ` ${unit}` : ''}`);
    };
    const figs = [
      fig('late p99', 'loop_late_p99_us', m.late_p99_us, 'µs'), fig('late max', 'loop_late_max_us', m.late_max_us, 'µs'),
      fig('jitter p50', 'loop_jitter_p50_us', m.jitter_p50_us, 'µs'), fig('p99', 'loop_jitter_p99_us', m.jitter_p99_us, 'µs'),
      fig('max', 'loop_jitter_max_us', m.jitter_max_us, 'µs'), fig('overruns', 'loop_overruns', m.overruns, ''),
      fig('in a row', 'loop_overruns_in_row_max', m.overruns_in_row_max ?? 0, ''),
    ];
    const worst = figs.map((f) => f.dataset.level).find((l) => l === 'alarm') || figs.map((f) => f.dataset.level).find((l) => l === 'warning') || (m.limits ? 'ok' : '');
    timing.dataset.worst = worst;
    timing.classList.toggle('muted', !worst || worst === 'ok');
    timing.replaceChildren('loop ', ...figs.flatMap((f, i) => (i ? [' · ', f] : [f])));
  }

  /** Asks the server for fewer samples while the page falls further behind (the kernel's
   *  buffers hide a slow link from the server), and for more once it has caught up. */
  function adaptRate() {
    if (!state.history || state.status !== 'running' || ws.readyState !== WebSocket.OPEN) return;
    const now = Date.now();
    let next = state.rateHz;
    if (state.behind > 2 * BEHIND_S && now - state.rateAt > RATE_STEP_MS && state.behind > state.rateLag - 1) next = Math.max(RATE_HZ / 8, state.rateHz / 2);
    else if (state.behind > BEHIND_S) state.rateAt = Math.max(state.rateAt, now - RATE_BACK_MS + RATE_STEP_MS);
    else if (now - state.rateAt > RATE_BACK_MS) next = Math.min(RATE_HZ, state.rateHz * 2);
    if (next === state.rateHz) return;
    Object.assign(state, { rateHz: next, rateAt: now, rateLag: state.behind });
    ws.send(JSON.stringify({ op: 'rate', channel: 'telemetry', run: state.run, rate_hz: next }));
    rateNote.textContent = next < RATE_HZ ? `live at ${fmt(next, 1)} Hz of ${RATE_HZ} Hz: the link is slow` : '';
  }

  /** Follows the first running run of the queue (no run given, nothing running watched). */
  async function followNext() {
    const q = await refreshQueue();
    if (run !== null || state.closed || !q || !q.running.length) return;
    if (state.run === null || isFinal(state.status)) {
      const next = q.running.map((r) => r.id).find((i) => i !== state.run);
      if (next !== undefined) watch(next);
    }
  }

  // The connection; a lost one (server restart) is reopened after RECONNECT_MS. On every
  // (re)connect the run shown is read again: it may have ended while the page was cut off.
  let ws = null;
  const connect = () => {
    ws = liveSocket('status=true');
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === 'subscribed' && m.channel === 'telemetry' && m.run === state.run && isFinal(m.status)) {
        // An ended run has no live history to send.
        if (grid.dataset.history === 'pending') grid.dataset.history = 'ended';
      } else if (m.type === 'history' && m.run === state.run) {
        if (m.refine) refine(m.frames);
        else for (const f of m.frames) frame(f);
        // Marked done when drawn (below), so what the page says it has is what it shows.
        if (m.done) { state.history = true; state.dirty = true; }
      } else if (m.type === 'abort' && m.run !== state.run) banner(`Run ${m.run} ABORTED at t = ${fmt(m.t, 2)} s: ${m.reason}`);
      else if (m.run === state.run && ['telemetry', 'event', 'abort', 'loop_timing'].includes(m.type)) frame(m);
      else if (m.type === 'end' && m.run === state.run) { state.ended = true; state.dirty = true; }
      else if (m.type === 'rate' && m.run === state.run) {
        // The server sends fewer samples while this client falls behind.
        rateNote.textContent = m.rate_hz < m.asked_hz ? `live at ${fmt(m.rate_hz, 1)} Hz of ${fmt(m.asked_hz, 0)} Hz: the link is slow` : '';
      }
      else if (m.type === 'status') {
        refreshQueue();
        if (m.run === state.run) {
          // The message is the server's word: shown at once, the details read after.
          showRun({ status: m.status, verdict: m.verdict, finished_at: isFinal(m.status) ? m.at : undefined });
          reread().then(() => { if (isFinal(state.status)) followNext(); });
        } else if (m.status === 'running' && run === null && (state.run === null || isFinal(state.status))) watch(m.run);
      }
    };
    ws.onopen = async () => {
      link.textContent = '';
      const again = state.run;
      if (run !== null && again !== run) return watch(run);
      if (again === null) return followNext();
      // The same run: a running one is subscribed again (its history refills the charts);
      // an ended one keeps its data and shows how it ended.
      const r = await reread();
      if (!r || state.run !== again) return;
      if (isFinal(r.status)) {
        if (!state.points) showEnded(again);
        return followNext();
      }
      state.run = null;
      watch(again);
    };
    ws.onclose = () => {
      if (state.closed) return;
      link.textContent = 'live connection lost; reconnecting…';
      setTimeout(() => { if (!state.closed) connect(); }, RECONNECT_MS);
    };
  };
  const link = h('span', { class: 'error', 'data-testid': 'link-state' });
  title.after(link, rateNote);
  connect();

  // Redraw at most 25 times a second, on an animation frame, whatever the message rate (a
  // loaded control-room PC keeps up). Paused, the charts keep their view (the data still
  // arrives and the readouts still move).
  let drawn = 0;
  const redraw = (now) => {
    if (state.closed) return;
    if (state.dirty && now - drawn >= 40) {
      drawn = now;
      state.dirty = false;
      if (state.follow) {
        // The last `width` seconds, ending at the newest sample.
        const w = state.width;
        setView(Number.isFinite(w) ? Math.max(0, state.t - w) : 0, Math.max(state.t, 0.5));
        scrub.value = String(state.t);
      } else {
        viewText.textContent = `view ${fmt(state.min, 1)}–${fmt(state.max, 1)} s of ${fmt(state.t, 1)} s (paused)`;
      }
      scrub.max = String(Math.max(state.t, 0));
      grid.dataset.points = String(state.points);
      if (state.history && grid.dataset.history === 'pending') grid.dataset.history = 'done';
      // The legends take their size with the first data: the charts are fitted again.
      if (!state.fitted && state.points > 0) { state.fitted = true; refit(); }
      // Whatever above the charts changed height since (a banner, a readout that wrapped):
      // fitted again, so the charts stay on the screen.
      else if (state.fitted && (Math.abs(grid.getBoundingClientRect().top + window.scrollY - state.gridTop) > 2 || overflows())) refit();
      grid.dataset.first = data[0][0].length ? String(data[0][0][0]) : '';
      showTimes();
      showLatest();
    }
    requestAnimationFrame(redraw);
  };
  requestAnimationFrame(redraw);
  // The server's clock moves without data: elapsed and the lag are shown four times a
  // second; while far behind, the run's status is read by HTTP too.
  let polled = 0;
  const tick = setInterval(() => {
    showTimes();
    showBehind();
    adaptRate();
    if (state.behind > BEHIND_S && state.run !== null && Date.now() - polled > BEHIND_POLL_MS) {
      polled = Date.now();
      reread();
    }
  }, 250);
  window.hssvLive = state;
  /** Each chart's x range, for the browser tests (linked zoom). */
  state.scales = () => charts.map((c) => [c.scales.x.min, c.scales.x.max]);

  return () => {
    state.closed = true;
    clearInterval(tick);
    window.removeEventListener('resize', refit);
    clearBanner('end');
    ws.close();
    charts.forEach((c) => { c.stopResize(); c.destroy(); });
  };
}
