// The Live page of a tunnel session in Debian's headless Chromium, driven by playwright-core.
// tests/it/dashboard.rs starts the real `hssv serve` (auth on) and runs this with:
//   HSSV_URL         the server
//   ARTIFACTS        folder for screenshots (live-*.png)
//   CHROMIUM         the browser (default /usr/bin/chromium)
//   HSSV_TOKEN       operator token (named `admin`)
//   VIEWER_TOKEN     viewer token
//   ENGINEER_TOKEN   engineer token
// It checks: a client that joins mid-run (and a reload) gets the run from t ≈ 0 and the events
// so far; Pause holds the view while data arrives, the scrub slider and a drag-zoom move every
// chart together, Resume follows live; the latest values show without the cursor; a viewer
// sees no Validate, submit or abort; an engineer gets the abort for its own runs only; the
// abort confirmation names the run and its reason shows in the banner and the run's events;
// "remaining" goes when the run ends. Every wait is on a condition with a deadline.

import { launch, screenshots, signIn } from './browser.mjs';
import { mkdirSync } from 'node:fs';
import { join } from 'node:path';
import assert from 'node:assert/strict';

const url = process.env.HSSV_URL;
const out = process.env.ARTIFACTS;
const operatorToken = process.env.HSSV_TOKEN;
const viewerToken = process.env.VIEWER_TOKEN;
const engineerToken = process.env.ENGINEER_TOKEN;
assert.ok(url && out && operatorToken && viewerToken && engineerToken, 'HSSV_URL, ARTIFACTS and the three tokens are needed');
mkdirSync(out, { recursive: true });

const browser = await launch();
const errors = [];
const step = (name) => console.log(`-- ${name}`);
const DESKTOP = { width: 1440, height: 900 };
const PHONE = { width: 390, height: 844 };

const shot = screenshots(out);

/** Each page's answer to the abort prompt (a reason to accept with, or null to dismiss), and
 *  the prompts it saw with the run's status while each was open (asked from here: the page's
 *  script waits on the prompt). */
const answers = new Map();
const prompts = new Map();

async function open(token, name, viewport = DESKTOP) {
  const ctx = await browser.newContext({ viewport });
  const page = await ctx.newPage();
  page.setDefaultTimeout(30000);
  prompts.set(page, []);
  page.on('dialog', async (d) => {
    const run = (d.message().match(/^Abort run (\d+)/) || [])[1];
    const status = run ? (await (await fetch(`${url}/api/v1/runs/${run}`, { headers: { authorization: `Bearer ${token}` } })).json()).status : null;
    prompts.get(page).push({ type: d.type(), message: d.message(), status });
    const answer = answers.get(page);
    if (answer === undefined || answer === null) await d.dismiss();
    else await d.accept(answer);
  });
  return signIn(page, url, token, name, errors);
}

/** Queues `source` as `token`'s real-time run; its id. */
async function submit(page, name, source) {
  return page.evaluate(async ([n, src]) => {
    const tok = localStorage.getItem('hssv.token');
    const r = await fetch('/api/v1/runs', { method: 'POST', headers: { 'content-type': 'application/json', authorization: `Bearer ${tok}` }, body: JSON.stringify({ name: n, source: src, realtime: true }) });
    if (r.status !== 201) throw new Error(`submit: ${r.status} ${await r.text()}`);
    return (await r.json()).runs[0].id;
  }, [name, source]);
}

/** The run as the API has it. */
async function getRun(page, id) {
  return page.evaluate(async (i) => {
    const tok = localStorage.getItem('hssv.token');
    return (await fetch(`/api/v1/runs/${i}`, { headers: { authorization: `Bearer ${tok}` } })).json();
  }, id);
}

/** Waits until `cond()` holds, checking every 50 ms, failing after `ms`. */
async function until(cond, what, ms = 30000) {
  const deadline = Date.now() + ms;
  while (!cond()) {
    assert.ok(Date.now() < deadline, `timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

const charts = (page) => page.$eval('[data-testid=live-charts]', (e) => ({ ...e.dataset }));
const elapsed = async (page) => Number(await page.textContent('[data-testid=elapsed]'));
const eventTexts = (page) => page.$$eval('[data-testid=events] li', (l) => l.map((x) => x.textContent));

/** Opens Live on `id` and waits for the history to have arrived. */
async function joined(page, id) {
  await page.goto(`${url}/#/live/${id}`);
  await page.waitForFunction(() => {
    const g = document.querySelector('[data-testid=live-charts]');
    return g && g.dataset.history === 'done' && Number(g.dataset.points) > 0;
  });
  return charts(page);
}

// 0.5 s settle, a step, a gust, then a long hold: the run lasts 10 min unless aborted (the test aborts it).
const SESSION = `describe("live session");
settle(0.5);
segment("step");
pitch_to(deg(2.0));  hold(2.0);
segment("gust");
gust_on(0.5, deg(1.0));  hold(3.0);  gust_off();
pitch_to(deg(0.0));  hold(590.0);
`;

try {
  const op = await open(operatorToken, 'operator');
  const id = await submit(op, 'live-session', SESSION);
  step(`run ${id}: an early watcher sees it pass 6 s`);
  await op.goto(`${url}/#/live/${id}`);
  await op.waitForFunction(() => Number(document.querySelector('[data-testid=elapsed]').textContent) > 6, null, { timeout: 60000 });

  step('a client that joins mid-run gets the run from t ≈ 0 and the events so far');
  const late = await open(operatorToken, 'late joiner');
  const joinStart = Date.now();
  const j = await joined(late, id);
  const t = await elapsed(late);
  console.log(`joined at t = ${t} s: ${j.points} points from t = ${j.first} s in ${Date.now() - joinStart} ms (page load and history)`);
  assert.ok(Number(j.first) < 0.05, `the first sample is at ${j.first} s, not ≈ 0`);
  assert.ok(Number(j.points) >= 0.8 * 50 * 6, `${j.points} points for more than 6 s at 50 Hz`);
  const joinedEvents = await eventTexts(late);
  for (const want of [/^0\.50 s\s+step$/, /gust on/, /^[0-9.]+ s\s+gust$/]) {
    assert.ok(joinedEvents.some((e) => want.test(e)), `events on join: ${JSON.stringify(joinedEvents)} lack ${want}`);
  }
  assert.ok(t > 6, `elapsed ${t}`);

  // The early watcher has done its part: one page fewer to draw on a loaded machine.
  await op.context().close();

  step('a reload in the middle of the run shows the same picture');
  await late.reload();
  await late.waitForFunction(() => document.querySelector('[data-testid=live-charts]')?.dataset.history === 'done');
  const r2 = await charts(late);
  const reloadedEvents = await eventTexts(late);
  assert.ok(Number(r2.first) < 0.05 && Number(r2.points) >= Number(j.points), `after reload: ${JSON.stringify(r2)} vs ${JSON.stringify(j)}`);
  assert.deepEqual(reloadedEvents.slice(0, joinedEvents.length), joinedEvents, 'the same events after a reload');

  step('the latest values show without the cursor');
  const latest = await late.$$eval('[data-testid=latest] td', (c) => c.map((x) => x.textContent));
  assert.ok(latest.length >= 8 && latest.every((v) => /^-?\d+\.\d\d$/.test(v)), `latest values ${latest}`);
  const latestAt = await late.textContent('[data-testid=latest-t]');
  assert.match(latestAt, /^at t = \d+\.\d\d s$/, latestAt);

  step('Pause holds the view while data arrives');
  assert.equal(await late.textContent('[data-testid=pause]'), 'Pause', 'following live until paused');
  await late.click('[data-testid=pause]');
  await late.waitForFunction(() => document.querySelector('[data-testid=live-charts]').dataset.paused === 'true');
  const held = await charts(late);
  const heldScales = await late.evaluate(() => window.hssvLive.scales());
  await late.waitForFunction((n) => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > n + 50, Number(held.points));
  const after = await charts(late);
  const afterScales = await late.evaluate(() => window.hssvLive.scales());
  assert.deepEqual([after.xmin, after.xmax], [held.xmin, held.xmax], 'the view holds while paused');
  assert.deepEqual(afterScales, heldScales, 'every chart holds');
  assert.notEqual(await late.textContent('[data-testid=latest-t]'), latestAt, 'the latest values still move while paused');
  assert.equal(await late.textContent('[data-testid=pause]'), 'Resume live');

  step('the scrub slider goes back to the start of the run, on every chart');
  await late.$eval('[data-testid=scrub]', (s) => { s.value = '2'; s.dispatchEvent(new Event('input', { bubbles: true })); });
  const scrubbed = await late.evaluate(() => window.hssvLive.scales());
  for (const [lo, hi] of scrubbed) assert.ok(lo === 0 && Math.abs(hi - 2) < 1e-6, `scrubbed to ${lo}–${hi}`);
  await shot(late, 'live-scrubbed');

  step('a drag-zoom on one chart zooms them all, and holds');
  await late.selectOption('[data-testid=window]', 'Infinity');
  await late.click('[data-testid=pause]');
  await late.waitForFunction(() => document.querySelector('[data-testid=live-charts]').dataset.paused === 'false');
  const over = await late.$('[data-testid=live-charts] .chart:nth-child(2) .u-over');
  const box = await over.boundingBox();
  await late.mouse.move(box.x + box.width * 0.2, box.y + box.height / 2);
  await late.mouse.down();
  await late.mouse.move(box.x + box.width * 0.5, box.y + box.height / 2, { steps: 5 });
  await late.mouse.up();
  await late.waitForFunction(() => document.querySelector('[data-testid=live-charts]').dataset.paused === 'true');
  const zoomed = await late.evaluate(() => window.hssvLive.scales());
  for (const s of zoomed) assert.deepEqual(s, zoomed[1], `linked zoom: ${JSON.stringify(zoomed)}`);
  const [zlo, zhi] = zoomed[1];
  assert.ok(zlo > 0 && zhi - zlo < 0.5 * (await elapsed(late)), `zoomed to ${zlo}–${zhi}`);
  const before = await charts(late);
  await late.waitForFunction((n) => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > n + 25, Number(before.points));
  assert.deepEqual(await late.evaluate(() => window.hssvLive.scales()), zoomed, 'the zoom holds while data arrives');

  step('Resume follows live again');
  await late.click('[data-testid=pause]');
  await late.waitForFunction(() => {
    const g = document.querySelector('[data-testid=live-charts]');
    return g.dataset.paused === 'false' && Number(g.dataset.xmax) >= window.hssvLive.t - 0.5;
  });
  await late.selectOption('[data-testid=window]', '20');

  step('screenshots of Live at 1440×900 and 390×844');
  await shot(late, 'live-1440x900');
  // Three abreast at 1440 px, one at 390 px: each chart's own width follows its column.
  const canvasWidth = () => document.querySelector('[data-testid=live-charts] canvas').getBoundingClientRect().width;
  const fits = () => document.querySelector('[data-testid=live-charts] canvas').getBoundingClientRect().right <= document.documentElement.clientWidth;
  await late.setViewportSize(PHONE);
  // The charts follow the new width (a ResizeObserver redraws them).
  await late.waitForFunction(fits);
  const narrow = await late.evaluate(canvasWidth);
  assert.ok(narrow > 0.8 * (PHONE.width - 40), `a phone's chart takes its width: ${narrow} px`);
  await shot(late, 'live-390x844');

  step('a viewer sees no Validate, submit or abort');
  const v = await open(viewerToken, 'viewer', PHONE);
  assert.match(await v.textContent('[data-testid=role]'), /viewer/);
  await joined(v, id);
  await v.waitForFunction((i) => new RegExp(`run ${i}`).test(document.querySelector('[data-testid=live-title]').textContent), id);
  assert.equal(await v.$('[data-testid=abort]'), null, 'a viewer has no abort button');
  await shot(v, 'live-viewer-390x844');
  await v.goto(`${url}/#/scenarios`);
  await v.waitForSelector('[data-testid=editor]');
  await v.waitForSelector('[data-testid=read-only]');
  assert.equal(await v.$('[data-testid=validate]'), null, 'a viewer has no Validate button');
  assert.equal(await v.$('[data-testid=submit]'), null, 'a viewer has no submit button');

  step('an engineer gets the abort for its own run only');
  const eng = await open(engineerToken, 'engineer');
  await eng.goto(`${url}/#/scenarios`);
  await eng.waitForSelector('[data-testid=validate]');
  assert.ok(await eng.$('[data-testid=submit]'), 'an engineer may submit');
  await joined(eng, id);
  await eng.waitForFunction((i) => new RegExp(`run ${i}:`).test(document.querySelector('[data-testid=live-title]').textContent), id);
  assert.equal(await eng.$('[data-testid=abort]'), null, "no abort for the operator's run");
  step('the abort confirmation names the run; the reason shows in the banner and the events');
  await late.setViewportSize(DESKTOP);
  await late.click('#banner button').catch(() => null);
  const reason = 'cavity unstable at the fins';
  answers.set(late, reason);
  await late.click('[data-testid=abort]');
  await until(() => prompts.get(late).length === 1, 'the abort prompt');
  const asked = prompts.get(late);
  assert.equal(asked[0].type, 'prompt');
  assert.match(asked[0].message, new RegExp(`^Abort run ${id}: live-session\\?`), asked[0].message);
  assert.match(asked[0].message, /Reason/, asked[0].message);
  assert.equal(asked[0].status, 'running', 'nothing stops before the confirmation');
  await late.waitForFunction((r) => (document.querySelector('[data-testid=banner-text]')?.textContent || '').includes(r), reason);
  const bannerText = await late.textContent('[data-testid=banner-text]');
  assert.match(bannerText, new RegExp(`^Run ${id} ABORTED by admin at t = \\d+\\.\\d\\d s: ${reason} \\(live-session\\)$`), bannerText);
  await late.waitForFunction(() => /aborted/.test(document.querySelector('[data-testid=live-verdict]').textContent), null, { timeout: 30000 });
  assert.ok(!(await late.isVisible('[data-testid=remaining]')), '"remaining" goes when the run ends');
  const shown = await eventTexts(late);
  assert.ok(shown.some((e) => e.endsWith(`aborted by admin: ${reason}`)), `events list: ${JSON.stringify(shown)}`);
  const stored = await getRun(late, id);
  assert.equal(stored.cancelled_by, 'admin');
  assert.equal(stored.cancel_reason, reason);
  assert.ok(stored.events.some((e) => e.kind === 'cancel' && e.message === `aborted by admin: ${reason}`), JSON.stringify(stored.events));
  await shot(late, 'live-aborted-1440x900');

  step('an engineer may abort its own run');
  const own = await submit(eng, 'eng-own', 'settle(0.5); pitch_to(deg(1.0)); hold(590.0);');
  await joined(eng, own);
  await eng.waitForSelector('[data-testid=abort]:not([disabled])');
  answers.set(eng, null);
  await eng.click('[data-testid=abort]');
  await until(() => prompts.get(eng).length === 1, 'the abort prompt');
  assert.equal((await getRun(eng, own)).status, 'running', 'a dismissed prompt keeps the run running');
  answers.set(eng, 'my own test is done');
  await eng.click('[data-testid=abort]');
  await eng.waitForFunction(() => /ABORTED by eng-ann/.test(document.querySelector('[data-testid=banner-text]')?.textContent || ''));

  assert.deepEqual(errors, [], `page errors:\n${errors.join('\n')}`);
  console.log('dashboard live: ok');
} catch (e) {
  if (errors.length) console.log(`page errors:\n${errors.join('\n')}`);
  for (const ctx of browser.contexts()) {
    for (const p of ctx.pages()) {
      const st = await p.evaluate(() => window.hssvLive && { run: window.hssvLive.run, t: window.hssvLive.t, points: window.hssvLive.points, follow: window.hssvLive.follow, dirty: window.hssvLive.dirty, closed: window.hssvLive.closed, visible: document.visibilityState, grids: [...document.querySelectorAll('[data-testid=live-charts]')].map((g) => ({ ...g.dataset })), pause: [...document.querySelectorAll('[data-testid=pause]')].map((b) => b.textContent) }).catch((e) => String(e));
      console.log(`page ${p.url()}: ${JSON.stringify(st)}`);
    }
  }
  throw e;
} finally {
  await browser.close();
}
