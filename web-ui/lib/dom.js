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
