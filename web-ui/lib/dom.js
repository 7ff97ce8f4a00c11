// Small DOM helpers shared by the pages: element building, number formatting, metric names from
// the API's catalogue, loop-timing levels, verdict badges.

import { session } from './api.js';

/** `h('div', {class: 'x', onclick}, child, ...)`; children are nodes, text or arrays of them. */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else el.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat(Infinity)) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** A number to `digits` decimals, '—' when missing or not finite; never "-0.00". */
export function fmt(x, digits = 3) {
  if (x === null || x === undefined || !Number.isFinite(Number(x))) return '—';
  const s = Number(x).toFixed(digits);
  return /^-0(\.0*)?$/.test(s) ? s.slice(1) : s;
}

/** A number as a reader takes it in at a glance: a count as an integer, anything else to
 *  4 significant digits, thousands grouped from 10 000 up, no exponent between 0.001 and
 *  10^9, and a value within 1e-9 of zero as 0 (no "-1.2e-14"). */
export function num(x, { count = false } = {}) {
  if (x === null || x === undefined || !Number.isFinite(Number(x))) return '—';
  const v = Number(x), a = Math.abs(v);
  if (count) return Math.round(v).toLocaleString('en-US');
  if (a < 1e-9) return '0';
  if (a >= 1e4 && a < 1e9) return Math.round(v).toLocaleString('en-US');
  if (a >= 1e-3 && a < 1e4) return String(Number(v.toPrecision(4)));
  return v.toExponential(2);
}

/** A metric's catalogue entry (`GET /api/v1/meta`'s `metrics`: label, unit, symbol, count), or
 *  null for a name the server does not list. */
export function metricInfo(name) {
  return ((session.meta && session.meta.metrics) || []).find((m) => m.name === name) || null;
}

/** Orders metric names as the catalogue lists them (tracking first, the loop's figures
 *  together), names it lacks last by name. */
export function byCatalogue(a, b) {
  const list = (session.meta && session.meta.metrics) || [];
  const at = (n) => { const i = list.findIndex((m) => m.name === n); return i < 0 ? list.length : i; };
  return at(a) - at(b) || (a < b ? -1 : a > b ? 1 : 0);
}

/** A metric's name as words with its unit from the API's catalogue (`overshoot_pct_max` →
 *  `largest overshoot [%]`), and whether it is a count; a name the catalogue lacks reads as
 *  its words. */
export function metricLabel(name) {
  const m = metricInfo(name);
  if (!m) return { text: String(name).split('_').filter(Boolean).join(' '), count: false, symbol: '' };
  return { text: `${m.label}${m.symbol ? ` [${m.symbol}]` : ''}`, count: m.count, symbol: m.symbol };
}

/** What a loop-timing figure measures, by its stored metric name: `us` (a lateness or a
 *  jitter), `overruns`, `in_row` (the longest run of overruns), or null. */
export function loopFigure(name) {
  if (name === 'loop_overruns') return 'overruns';
  if (name === 'loop_overruns_in_row_max') return 'in_row';
  return /^loop_(late|jitter)_.*_us$/.test(name) ? 'us' : null;
}

/** How a loop-timing figure stands against the run's `loop_limits` (the server's rule,
 *  api::LoopLimits::level): `warning` past the loop's period or for any overrun, `alarm` at
 *  the rig's max_late or past its overruns in a row; `ok` otherwise, null without limits. */
export function loopLevel(figure, value, limits) {
  if (!limits || !figure) return null;
  const v = Number(value);
  if (!Number.isFinite(v)) return 'alarm';
  if (figure === 'us') return v >= limits.max_late_us ? 'alarm' : v >= limits.period_us ? 'warning' : 'ok';
  if (figure === 'in_row' && v > limits.max_overruns_in_row) return 'alarm';
  return v > 0 ? 'warning' : 'ok';
}

/** The words of a figure's level against its limits, for its title. */
export function loopLimitText(figure, limits) {
  if (!limits) return '';
  const src = limits.source === 'rig' ? "the rig's limits" : "the rig limits' defaults";
  if (figure === 'us') return `warning from the loop's period ${num(limits.period_us)} µs, alarm from max_late ${num(limits.max_late_us)} µs (${src})`;
  if (figure === 'in_row') return `warning from one, alarm above max_overruns_in_row ${limits.max_overruns_in_row} (${src})`;
  return 'warning from one overrun (a step a whole period late)';
}

/** A run's verdict (or its status while it has none) as a coloured badge. */
export function badge(run) {
  const v = run.verdict || run.status || 'unknown';
  return h('span', { class: `badge ${v}`, 'data-testid': 'verdict' }, v);
}

/** A table from header names and rows of cells (cells are nodes or text), in a box that
 *  scrolls sideways on a narrow screen so the page itself never does. */
export function table(headers, rows, attrs = {}) {
  return h('div', { class: 'scroll' }, h('table', attrs,
    h('thead', {}, h('tr', {}, headers.map((x) => h('th', {}, x)))),
    h('tbody', {}, rows.map((r) => (r instanceof Node ? r : h('tr', {}, r.map((c) => h('td', {}, c))))))));
}

/** An error message in place of a page's content. */
export function problem(e) {
  return h('p', { class: 'error', 'data-testid': 'problem' }, e && e.message ? e.message : String(e));
}

/** A local date-time of an RFC 3339 text. */
export function when(t) {
  return t ? new Date(t).toLocaleString() : '—';
}

/** Shows the page-wide banner until dismissed: red for an abort, a safety trip or an
 *  interruption; `kind` `end` is a notice (a run done) its page clears when it goes. */
export function banner(text, kind = 'alarm') {
  const b = document.getElementById('banner');
  b.replaceChildren(h('span', { 'data-testid': 'banner-text' }, text),
    h('button', { onclick: () => { b.hidden = true; } }, 'Dismiss'));
  b.dataset.kind = kind;
  b.hidden = false;
}

/** Hides the banner if it is of `kind`. */
export function clearBanner(kind) {
  const b = document.getElementById('banner');
  if (b.dataset.kind === kind) b.hidden = true;
}
