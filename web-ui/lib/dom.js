// Small DOM helpers shared by the pages: element building, number formatting, verdict badges.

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

/** A number to `digits` decimals, '—' when missing or not finite. */
export function fmt(x, digits = 3) {
  if (x === null || x === undefined || !Number.isFinite(Number(x))) return '—';
  return Number(x).toFixed(digits);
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

/** Units by the suffix convention of the metric names (`_deg`, `_pct`, `_us`, …). */
const UNIT_WORDS = [['deg_s', 'deg/s'], ['deg', 'deg'], ['pct', '%'], ['us', 'µs'], ['ms', 'ms'], ['s', 's'], ['n', 'N'], ['hz', 'Hz'], ['db', 'dB'], ['rad', 'rad']];
/** Metric words that name a count (shown as integers). */
const COUNT_WORDS = ['overruns', 'count', 'steps', 'samples', 'trips', 'faults', 'dropped', 'runs'];

/** A metric's name as words with its unit (`overshoot_pct_max` → `overshoot max [%]`), and
 *  whether it is a count. */
export function metricLabel(name) {
  let rest = `_${name}_`, unit = '';
  for (const [suffix, u] of UNIT_WORDS) {
    const at = rest.indexOf(`_${suffix}_`);
    if (at >= 0) { unit = u; rest = rest.slice(0, at) + rest.slice(at + suffix.length + 1); break; }
  }
  const words = rest.split('_').filter(Boolean);
  return { text: `${words.join(' ')}${unit ? ` [${unit}]` : ''}`, count: words.some((w) => COUNT_WORDS.includes(w)) };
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
