// The dashboard's shell: sign-in with a token, the caller's role and permissions (from
// `GET /api/v1/me`: the server's policy decides which controls show), the banner for aborts
// and safety trips, and a hash router over the pages in pages/.
//
// Each visit of a page draws into a view of its own: a page still loading when the user
// moves on keeps drawing into its detached view, never over the page moved to, and is
// cleaned up (its cleanup function, its charts and their ResizeObservers) as soon as it
// finishes loading.

import { session, setToken, whoami, loadMeta, ApiError } from './lib/api.js';
import { h, problem } from './lib/dom.js';
import { releaseCharts } from './lib/plot.js';
import * as live from './pages/live.js';
import * as runs from './pages/runs.js';
import * as run from './pages/run.js';
import * as scenarios from './pages/scenarios.js';
import * as controllers from './pages/controllers.js';
import * as trends from './pages/trends.js';
import * as campaign from './pages/campaign.js';

const main = document.getElementById('main');
/** The page shown: its view and its cleanup function (a page may return one). */
let current = null;
/** Counts navigations; a page that finishes loading after a newer one started is stale. */
let visit = 0;

function leave(page) {
  if (!page) return;
  if (page.cleanup) { try { page.cleanup(); } catch { /* page already gone */ } }
  releaseCharts(page.view);
}


const ROUTES = [
  [/^#\/live(?:\/(\d+))?$/, (m, view) => live.render(view, { run: m[1] ? Number(m[1]) : null })],
  [/^#\/runs\/(\d+)$/, (m, view) => run.render(view, { ids: [Number(m[1])] })],
  [/^#\/compare\/([\d,]+)$/, (m, view) => run.render(view, { ids: m[1].split(',').filter(Boolean).map(Number) })],
  [/^#\/runs(?:\?(.*))?$/, (m, view) => runs.render(view, new URLSearchParams(m[1] || ''))],
  [/^#\/campaigns\/(\d+)$/, (m, view) => campaign.render(view, { id: Number(m[1]) })],
  [/^#\/scenarios$/, (m, view) => scenarios.render(view)],
  [/^#\/controllers(?:\/(.+))?$/, (m, view) => controllers.render(view, { id: m[1] ? decodeURIComponent(m[1]) : null })],
  [/^#\/trends(?:\?(.*))?$/, (m, view) => trends.render(view, new URLSearchParams(m[1] || ''))],
  [/^#\/help$/, (m, view) => help(view)],
];

/** The help text with this server's own address (from `location`) in every example. */
function help(view) {
  view.replaceChildren(document.getElementById('help').content.cloneNode(true));
  const ws = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}`;
  const walk = document.createTreeWalker(view, NodeFilter.SHOW_TEXT);
  for (let n = walk.nextNode(); n; n = walk.nextNode()) {
    n.nodeValue = n.nodeValue.replaceAll('ws://HOST:PORT', ws).replaceAll('http://HOST:PORT', location.origin);
  }
}

async function route() {
  leave(current);
  current = null;
  const mine = ++visit;
  const hash = location.hash || '#/live';
  for (const a of document.querySelectorAll('#nav a')) {
    a.classList.toggle('active', hash.startsWith(a.getAttribute('href')));
  }
  const view = h('div', { class: 'view' });
  main.replaceChildren(view);
  for (const [re, page] of ROUTES) {
    const m = hash.match(re);
    if (m) {
      document.body.dataset.page = hash.split(/[/?]/)[1] || 'live';
      const shown = { view, cleanup: null };
      try {
        shown.cleanup = (await page(m, view)) || null;
      } catch (e) {
        if (mine !== visit) return leave(shown);
        if (e instanceof ApiError && e.status === 401) return signIn('Your token was refused; sign in again.');
        if (!view.querySelector('h1')) view.append(h('h1', {}, 'This page could not be shown'));
        view.append(problem(e));
      }
      // The user moved on while this page loaded: it is not shown, so it goes at once.
      if (mine !== visit) return leave(shown);
      current = shown;
      return;
    }
  }
  view.replaceChildren(h('h1', {}, 'No such page'), problem(`No page ${hash}`));
}

function showWho() {
  const who = document.getElementById('who');
  const me = session.me;
  who.replaceChildren(h('span', { 'data-testid': 'role' }, `${me.name} · ${me.role}`));
  if (me.auth) who.append(h('button', { id: 'logout', onclick: () => { setToken(''); location.reload(); } }, 'Sign out'));
  document.body.dataset.role = me.role;
  document.body.dataset.permissions = (me.permissions || []).join(' ');
}

function signIn(message) {
  document.getElementById('login').hidden = false;
  main.hidden = true;
  document.getElementById('login-error').textContent = message || '';
}

document.getElementById('login-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  setToken(document.getElementById('login-token').value.trim());
  await start();
});

async function start() {
  try {
    session.me = await whoami();
    await loadMeta();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) return signIn(session.token ? 'That token was refused.' : '');
    main.replaceChildren(problem(e));
    return;
  }
  document.getElementById('login').hidden = true;
  main.hidden = false;
  showWho();
  await route();
}

window.addEventListener('hashchange', () => { if (session.me) route(); });
start();
