// The Live page never shows a state that is not true, in Debian's headless Chromium driven by
// playwright-core. tests/it/dashboard.rs starts the real `hssv serve` (auth on, 2 simulation
// slots, no shutdown grace) and runs this with:
//   HSSV_URL       the server
//   ARTIFACTS      folder for screenshots (truth-*.png) and the restart hand-shake
//   CHROMIUM       the browser (default /usr/bin/chromium)
//   HSSV_TOKEN     operator token (named `admin`)
// The restart: this script writes ARTIFACTS/restart.request; the driver stops the server
// (SIGTERM: its running run ends `interrupted`), starts it again on the same address and
// answers with ARTIFACTS/restart.done.
// It checks: moving to the next run blanks every readout and legend (nothing of the run before
// stands under the new title), and a run that ended before the page reached it shows its data
// and a link to its run detail; after a server restart both a following page and one on the
// run show the run interrupted with the banner, no abort button and a stopped clock, with no
// page error; on a throttled link (600 ms, 30 kB/s through the DevTools protocol) the page
// says how far behind live it is, its first picture of the history spans the whole run so far
// (coarse first, then refined), it asks for a lower live rate while behind, and the run's end
// shows as soon as the server has it, while the charts are still behind. Every wait is on a condition with a deadline.

import { launch, screenshots, signIn } from './browser.mjs';
import { existsSync, mkdirSync, rmSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import assert from 'node:assert/strict';

const url = process.env.HSSV_URL;
const out = process.env.ARTIFACTS;
const token = process.env.HSSV_TOKEN;
assert.ok(url && out && token, 'HSSV_URL, ARTIFACTS and HSSV_TOKEN are needed');
mkdirSync(out, { recursive: true });
/** Scales every deadline (a loaded machine). */
const SLACK = Number(process.env.HSSV_TEST_SLACK || 1);

const browser = await launch();
const errors = [];
const step = (name) => console.log(`-- ${name}`);
const DESKTOP = { width: 1440, height: 900 };
const PHONE = { width: 390, height: 844 };
const shot = screenshots(out);

async function open(name, viewport = DESKTOP) {
  const ctx = await browser.newContext({ viewport });
  const page = await ctx.newPage();
  page.setDefaultTimeout(30000 * SLACK);
  return signIn(page, url, token, name, errors);
}

const auth = { authorization: `Bearer ${token}` };
/** Queues `source`; its run id. */
async function submit(name, source, realtime) {
  const r = await fetch(`${url}/api/v1/runs`, { method: 'POST', headers: { 'content-type': 'application/json', ...auth }, body: JSON.stringify({ name, source, realtime }) });
  const body = await r.text();
  assert.equal(r.status, 201, `submit ${name}: ${body}`);
  return JSON.parse(body).runs[0].id;
}
const getRun = async (id) => (await fetch(`${url}/api/v1/runs/${id}`, { headers: auth })).json();

/** Waits until `cond()` (async) holds, checking every 100 ms, failing after `ms`. */
async function until(cond, what, ms = 30000) {
  const deadline = Date.now() + ms * SLACK;
  while (!(await cond())) {
    assert.ok(Date.now() < deadline, `timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 100));
  }
}
const isFinal = (s) => ['done', 'cancelled', 'interrupted', 'aborted'].includes(s);
const untilFinal = (id, ms = 60000) => until(async () => isFinal((await getRun(id)).status), `run ${id} to end`, ms);

/** Stops the server and starts it again on the same address (the driver does it). */
async function restart() {
  const done = join(out, 'restart.done');
  rmSync(done, { force: true });
  writeFileSync(join(out, 'restart.request'), '');
  await until(() => existsSync(done), 'the driver to restart the server', 120000);
  rmSync(done, { force: true });
}

const text = (page, sel) => page.$eval(sel, (e) => e.textContent).catch(() => null);
const verdictOf = (page) => text(page, '[data-testid=live-verdict]');
const titleOf = (page) => text(page, '[data-testid=live-title]');
const legends = (page) => page.$$eval('[data-testid=live-charts] .u-legend', (l) => l.map((x) => x.textContent));

/** Asserts that nothing of the run before (its θ_ref of 4°, legends, events, loop timing)
 *  stood under the title of run `id` at any change of the page. */
async function nothingOfBefore(page, id, legendsBefore, timingBefore) {
  const shown = await page.evaluate(() => window.shown);
  const under = shown.filter((s) => s.title.startsWith(`Live — run ${id}`));
  assert.ok(under.length > 0, `the page showed run ${id}`);
  for (const s of under) {
    assert.notEqual(s.cells[1], '4.00', `run A's θ_ref under run ${id}'s title: ${JSON.stringify(s)}`);
    assert.ok(!s.legends.some((l, i) => l === legendsBefore[i]), `run A's legends under run ${id}'s title: ${JSON.stringify(s)}`);
    assert.ok(!s.events.some((e) => /\bup$/.test(e)), `run A's events under run ${id}'s title: ${JSON.stringify(s)}`);
    if (timingBefore) assert.notEqual(s.timing, timingBefore, `run A's loop timing under run ${id}'s title: ${JSON.stringify(s)}`);
  }
}

/** Records what the Live page shows under each title, at every change of the page. */
function record(page) {
  return page.evaluate(() => {
    window.shown = [];
    const q = (s) => document.querySelector(s);
    const snap = () => {
      const title = q('[data-testid=live-title]');
      if (!title) return;
      window.shown.push({
        title: title.textContent,
        at: q('[data-testid=latest-t]').textContent,
        cells: [...document.querySelectorAll('[data-testid=latest] td')].map((c) => c.textContent),
        legends: [...document.querySelectorAll('[data-testid=live-charts] .u-legend')].map((l) => l.textContent),
        timing: q('[data-testid=loop-timing]').textContent,
        events: [...document.querySelectorAll('[data-testid=events] li')].map((l) => l.textContent),
      });
    };
    new MutationObserver(snap).observe(document.body, { subtree: true, childList: true, characterData: true });
  });
}

// A: a real-time step to 4°; B: a fast (not real-time) run to -3° that ends before the
// page can follow it; C and D: real-time runs that last 10 min unless stopped.
const STEP_UP = 'describe("step up");\nsettle(0.3);\nsegment("up");\npitch_to(deg(4.0));  hold(2.5);\n';
const STEP_DOWN = 'describe("step down");\nsettle(0.3);\npitch_to(deg(-3.0));  hold(1.2);\n';
const LONG = 'describe("long hold");\nsettle(0.5);\nsegment("hold");\npitch_to(deg(1.0));  hold(590.0);\n';

try {
  const follow = await open('follower');
  await follow.goto(`${url}/#/live`);
  await follow.waitForSelector('[data-testid=live-charts]');
  await record(follow);

  step('run A: a real-time step the page follows');
  const a = await submit('step-up', STEP_UP, true);
  await follow.waitForFunction((id) => document.querySelector('[data-testid=live-title]').textContent.startsWith(`Live — run ${id}:`), a);
  await untilFinal(a);
  await follow.waitForFunction(() => !/running/.test(document.querySelector('[data-testid=live-verdict]').textContent));
  await follow.waitForFunction(() => [...document.querySelectorAll('[data-testid=latest] td')][1].textContent === '4.00');
  const legendsA = await legends(follow);
  const timingA = await text(follow, '[data-testid=loop-timing]');
  console.log(`run ${a} ended; its legends ${JSON.stringify(legendsA[0])}, timing ${JSON.stringify(timingA)}`);

  step('run B, fast: the page moves to it and shows nothing of run A under its title');
  const b = await submit('step-down', STEP_DOWN, false);
  await follow.waitForFunction((id) => document.querySelector('[data-testid=live-title]').textContent.startsWith(`Live — run ${id}`), b);
  await untilFinal(b);
  await follow.waitForFunction(() => [...document.querySelectorAll('[data-testid=latest] td')][1].textContent === '-3.00', null, { timeout: 30000 * SLACK })
    .catch(() => null);
  await nothingOfBefore(follow, b, legendsA, timingA);
  const cellsB = await follow.$$eval('[data-testid=latest] td', (c) => c.map((x) => x.textContent));
  assert.equal(cellsB[1], '-3.00', `run B's own latest θ_ref: ${cellsB}`);
  await shot(follow, 'truth-next-run-1440x900');

  step('a run that ended before the page reached it shows its data and a link to its detail');
  const late = await open('late', PHONE);
  await late.goto(`${url}/#/live/${a}`);
  await late.waitForSelector(`[data-testid=ended-link][href="#/runs/${a}"]`);
  await late.waitForFunction(() => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > 100);
  assert.match(await verdictOf(late), /^(pass|fail|inconclusive)$/);
  assert.equal(await late.$('[data-testid=abort]'), null, 'no abort for an ended run');
  await shot(late, 'truth-ended-390x844');

  step('run C: a server restart under two pages ends it interrupted on both');
  const c = await submit('long-hold', LONG, true);
  await follow.waitForFunction((id) => document.querySelector('[data-testid=live-title]').textContent.startsWith(`Live — run ${id}:`), c);
  // A long run's prediction is worked out before its first sample: the page shows run C
  // for a while with no data of its own yet.
  await follow.waitForFunction(() => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > 10);
  await nothingOfBefore(follow, c, legendsA, timingA);
  await late.goto(`${url}/#/live/${c}`);
  for (const p of [follow, late]) {
    await p.waitForSelector('[data-testid=abort]');
    await p.waitForFunction(() => Number(document.querySelector('[data-testid=elapsed]').textContent) > 2);
  }
  await restart();
  const stored = await getRun(c);
  assert.equal(stored.status, 'interrupted', `the server stored run C ${stored.status}`);
  for (const p of [follow, late]) {
    await p.waitForFunction(() => /^interrupted/.test(document.querySelector('[data-testid=live-verdict]').textContent), null, { timeout: 60000 * SLACK });
    await p.waitForFunction((id) => (document.querySelector('[data-testid=banner-text]')?.textContent || '').startsWith(`Run ${id} INTERRUPTED`), c);
    assert.equal(await p.$('[data-testid=abort]'), null, 'no abort button for an interrupted run');
    assert.ok(!(await p.isVisible('[data-testid=remaining]')), 'no "remaining" for an ended run');
    const e1 = await text(p, '[data-testid=elapsed]');
    await new Promise((r) => setTimeout(r, 1200));
    assert.equal(await text(p, '[data-testid=elapsed]'), e1, 'elapsed stops with the run');
  }
  await shot(follow, 'truth-interrupted-1440x900');
  await shot(late, 'truth-interrupted-390x844');
  await late.context().close();

  step('run D on a throttled link (600 ms, 30 kB/s): the page says how far behind it is');
  const d = await submit('long-hold-slow', LONG, true);
  await follow.waitForFunction((id) => document.querySelector('[data-testid=live-title]').textContent.startsWith(`Live — run ${id}:`), d);
  await follow.waitForFunction(() => Number(document.querySelector('[data-testid=elapsed]').textContent) > 8, null, { timeout: 60000 * SLACK });
  const slow = await open('slow link');
  const cdp = await slow.context().newCDPSession(slow);
  await cdp.send('Network.enable');
  await cdp.send('Network.emulateNetworkConditions', { offline: false, latency: 600, downloadThroughput: 30000, uploadThroughput: 30000 });
  const joinAt = Date.now();
  await slow.goto(`${url}/#/live/${d}`);
  await slow.waitForSelector('[data-testid=live-charts]');
  // The first picture drawn, and the history's end when it has all come.
  await slow.evaluate(() => {
    const g = document.querySelector('[data-testid=live-charts]');
    window.firstDrawn = null;
    window.historyEnd = null;
    new MutationObserver(() => {
      if (!window.firstDrawn && Number(g.dataset.points) > 0) window.firstDrawn = { points: Number(g.dataset.points), first: Number(g.dataset.first), t: window.hssvLive.t, at: Date.now() };
      if (!window.historyEnd && g.dataset.history === 'done') window.historyEnd = { t: window.hssvLive.t, points: Number(g.dataset.points), at: Date.now() };
    }).observe(g, { attributes: true });
  });
  await slow.waitForSelector('[data-testid=behind]:not([hidden])', { timeout: 60000 * SLACK });
  const behindText = await text(slow, '[data-testid=behind]');
  console.log(`behind after ${Date.now() - joinAt} ms: ${behindText}`);
  assert.match(behindText, /^BEHIND LIVE by \d+\.\d s/, behindText);
  const lag = Number(behindText.match(/by (\d+\.\d) s/)[1]);
  assert.ok(lag > 1, `behind by ${lag} s`);
  await shot(slow, 'truth-behind-1440x900');

  step('the history comes coarse first: the first picture spans the whole run so far');
  await slow.waitForFunction(() => window.historyEnd, null, { timeout: 120000 * SLACK });
  const [firstDrawn, historyEnd] = await slow.evaluate(() => [window.firstDrawn, window.historyEnd]);
  console.log(`first picture ${JSON.stringify(firstDrawn)}; history done ${JSON.stringify(historyEnd)} (${historyEnd.at - firstDrawn.at} ms later)`);
  assert.ok(firstDrawn.first < 0.1 && firstDrawn.t >= 0.95 * historyEnd.t, `the first picture spans t = ${firstDrawn.first}–${firstDrawn.t} s of the ${historyEnd.t} s the history had`);
  assert.ok(historyEnd.points > 2 * firstDrawn.points, `then refined: ${firstDrawn.points} → ${historyEnd.points} points`);
  step('still behind after the history: the page asks the server for fewer samples');
  await slow.waitForFunction(() => /^live at \d+\.\d Hz of 50 Hz: the link is slow$/.test(document.querySelector('[data-testid=live-rate]').textContent), null, { timeout: 30000 * SLACK });
  console.log(`slow page: ${JSON.stringify(await slow.evaluate(() => ({ behind: window.hssvLive.behind, t: window.hssvLive.t, rateHz: window.hssvLive.rateHz })))}`);

  step('the run ends on the server: the slow page shows it from the server, not from its data');
  const stop = await fetch(`${url}/api/v1/runs/${d}/cancel`, { method: 'POST', headers: { 'content-type': 'application/json', ...auth }, body: '{"reason":"slow link test"}' });
  assert.ok(stop.ok, `cancel: ${stop.status}`);
  await untilFinal(d);
  const endedAt = Date.now();
  await slow.waitForFunction(() => /aborted/.test(document.querySelector('[data-testid=live-verdict]').textContent), null, { timeout: 30000 * SLACK });
  console.log(`the slow page showed the end ${Date.now() - endedAt} ms after the server stored it`);
  assert.equal(await slow.$('[data-testid=abort]'), null, 'no abort once the server says the run ended');
  assert.ok(!(await slow.isVisible('[data-testid=remaining]')), 'no "remaining" once the server says the run ended');
  await shot(slow, 'truth-behind-ended-1440x900');

  assert.deepEqual(errors, [], `page errors:\n${errors.join('\n')}`);
  console.log('dashboard truth: ok');
} catch (e) {
  if (errors.length) console.log(`page errors:\n${errors.join('\n')}`);
  for (const ctx of browser.contexts()) {
    for (const p of ctx.pages()) {
      const st = await p.evaluate(() => window.hssvLive && { run: window.hssvLive.run, t: window.hssvLive.t, status: window.hssvLive.status, points: window.hssvLive.points, behind: window.hssvLive.behind, title: document.querySelector('[data-testid=live-title]')?.textContent, banner: document.querySelector('#banner')?.textContent }).catch((x) => String(x));
      console.log(`page ${p.url()}: ${JSON.stringify(st)}`);
    }
  }
  throw e;
} finally {
  await browser.close();
}
