// Runs: the history with filters (scenario, verdict, backend, campaign, date), verdict badges,
// links to each run, and a comparison of the runs ticked.

import { api, session } from '../lib/api.js';
import { h, badge, table, when } from '../lib/dom.js';

const PAGE = 50;

function select(name, options, value, labels = {}) {
  return h('select', { name, 'aria-label': name },
    options.map(([v, text]) => h('option', { value: v, selected: String(v) === String(value || '') }, labels[v] || text)));
}

export async function render(main, query) {
  const scenarios = await api('/api/v1/scenarios?limit=1000');
  const VERDICTS = [''].concat(session.meta.verdicts);
  const BACKENDS = [''].concat(session.meta.backends);
  const form = h('form', { class: 'filters panel', 'data-testid': 'run-filters' },
    h('label', {}, 'scenario', select('scenario', [['', 'any']].concat(scenarios.scenarios.map((s) => [s.id, s.name])), query.get('scenario'))),
    h('label', {}, 'verdict', select('verdict', VERDICTS.map((v) => [v, v || 'any']), query.get('verdict'))),
    h('label', {}, 'backend', select('backend', BACKENDS.map((v) => [v, v || 'any']), query.get('backend'))),
    h('label', {}, 'campaign', h('input', { name: 'campaign', type: 'number', min: 1, value: query.get('campaign') || '', size: 6 })),
    h('label', {}, 'from (date)', h('input', { name: 'since', type: 'date', value: (query.get('since') || '').slice(0, 10) })),
    h('label', {}, 'to (date, inclusive)', h('input', { name: 'until', type: 'date', value: (query.get('until') || '').slice(0, 10) })),
    h('button', { type: 'submit', class: 'primary' }, 'Filter'));
  form.addEventListener('submit', (ev) => {
    ev.preventDefault();
    const q = new URLSearchParams();
    for (const [k, v] of new FormData(form)) if (v) q.set(k, v);
    location.hash = `#/runs?${q}`;
  });
  const compare = h('button', { 'data-testid': 'compare', disabled: true }, 'Compare ticked runs');
  main.append(h('h1', {}, 'Runs'), form, h('p', {}, compare));

  const q = new URLSearchParams({ limit: String(PAGE), offset: query.get('offset') || '0' });
  for (const k of ['scenario', 'verdict', 'backend', 'campaign']) if (query.get(k)) q.set(k, query.get(k));
  if (query.get('since')) q.set('since', `${query.get('since')}T00:00:00Z`);
  if (query.get('until')) {
    const next = new Date(`${query.get('until')}T00:00:00Z`);
    next.setUTCDate(next.getUTCDate() + 1);
    q.set('until', next.toISOString());
  }
  const list = await api(`/api/v1/runs?${q}`);
  const ticked = new Set();
  compare.addEventListener('click', () => { location.hash = `#/compare/${[...ticked].join(',')}`; });
  const rows = list.runs.map((r) => h('tr', { 'data-testid': 'run-row' },
    h('td', {}, h('input', { type: 'checkbox', 'aria-label': `compare run ${r.id}`, onchange: (ev) => {
      if (ev.target.checked) ticked.add(r.id); else ticked.delete(r.id);
      compare.disabled = ticked.size < 2;
    } })),
    h('td', {}, h('a', { href: `#/runs/${r.id}` }, `#${r.id}`)),
    h('td', {}, r.scenario.name, h('span', { class: 'muted' }, ` v${r.scenario.version}`)),
    h('td', {}, r.backend, r.realtime ? ' (real time)' : ''),
    h('td', {}, r.campaign_id ? h('a', { href: `#/campaigns/${r.campaign_id}` }, `campaign ${r.campaign_id}`) : '—'),
    h('td', {}, r.status),
    h('td', {}, badge(r)),
    h('td', {}, r.controller),
    h('td', {}, when(r.submitted_at))));
  main.append(table(['', 'run', 'scenario', 'backend', 'campaign', 'status', 'verdict', 'controller', 'submitted'], rows, { 'data-testid': 'runs-table' }));
  const off = list.offset;
  const pager = h('p', {}, `${list.total} runs; showing ${off + 1}–${off + list.runs.length}. `);
  const link = (o, text) => { const p = new URLSearchParams(query); p.set('offset', String(o)); return h('a', { href: `#/runs?${p}` }, text); };
  if (off > 0) pager.append(link(Math.max(0, off - PAGE), '← newer'), ' ');
  if (list.next_offset !== null && list.next_offset !== undefined) pager.append(link(list.next_offset, 'older →'));
  main.append(pager);
}
