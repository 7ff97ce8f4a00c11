// End-to-end test of the dashboard in Debian's headless Chromium, driven by playwright-core.
// tests/dashboard.rs starts the real `hssv serve` and runs this with:
//   HSSV_URL        the server
//   ARTIFACTS       folder for screenshots and the downloaded MCAP
//   CHROMIUM        the browser (default /usr/bin/chromium)
//   PAPER_SCENARIO  path of scenarios/paper/fig12_tracking_and_gust.rhai
//   HSSV_TOKEN      operator token (empty: the server runs --no-auth)
//   VIEWER_TOKEN    viewer token (required: the server runs with auth on)
// Every wait is on a selector or a condition with a deadline; nothing sleeps and hopes.

import { chromium } from 'playwright-core';
import { readFileSync, mkdirSync } from 'node:fs';
import { join } from 'node:path';
import assert from 'node:assert/strict';

const url = process.env.HSSV_URL;
const out = process.env.ARTIFACTS;
const token = process.env.HSSV_TOKEN || '';
const viewerToken = process.env.VIEWER_TOKEN || '';
mkdirSync(out, { recursive: true });

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  // The closed network: no background connections, no component updates, no sync.
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync', '--disable-dev-shm-usage'],
});
const errors = [];
const step = (name) => console.log(`-- ${name}`);

const shot = async (page, name) => {
  const path = join(out, `${name}.png`);
  await page.screenshot({ path, fullPage: true });
  console.log(`screenshot ${path}`);
};

async function open(tok, name) {
  const ctx = await browser.newContext({ viewport: { width: 1600, height: 1000 }, acceptDownloads: true });
  const page = await ctx.newPage();
  page.setDefaultTimeout(30000);
  page.on('pageerror', (e) => errors.push(`${name}: ${e.message}`));
  // HTTP problems the pages handle (404 /me before auth, 422 of an invalid script) log
  // "Failed to load resource"; anything else logged as an error is a fault.
  page.on('console', (m) => { if (m.type() === 'error' && !m.text().startsWith('Failed to load resource')) errors.push(`${name} console: ${m.text()}`); });
  // Any request that leaves loopback would be a CDN or font fetch: the page must not need one.
  page.on('request', (r) => { if (!r.url().startsWith(url) && !r.url().startsWith('ws://127.0.0.1') && !r.url().startsWith('blob:') && !r.url().startsWith('data:')) errors.push(`${name}: request off the server: ${r.url()}`); });
  await page.goto(`${url}/#/help`);
  if (tok) {
    await page.waitForSelector('#login:not([hidden])');
    if (name === 'operator') {
      // A wrong token is refused on the sign-in form, not with a broken page.
      await page.fill('#login-token', 'hssv_not-a-token');
      await page.click('#login-submit');
      await page.waitForFunction(() => /refused/.test(document.getElementById('login-error').textContent));
      await shot(page, 'login');
    }
    await page.fill('#login-token', tok);
    await page.click('#login-submit');
  }
  await page.waitForSelector('[data-testid=role]');
  return page;
}


async function setScript(page, text) {
  await page.fill('[data-testid=editor]', text);
}

// The paper's Fig. 12 maneuver, shortened to one step and 4 s of gust so it runs in ~14 s of real time.
const paper = readFileSync(process.env.PAPER_SCENARIO, 'utf8');
const short = paper.replace('for i in 0..5 {', 'for i in 0..1 {').replace('hold(20.0);  gust_off();', 'hold(4.0);  gust_off();');
assert.notEqual(short, paper, 'the paper scenario changed shape: update the shortening');

try {
  const page = await open(token, 'operator');
  const role = await page.textContent('[data-testid=role]');
  assert.match(role, /operator/, role);

  step('an invalid script shows its error at its line');
  await page.goto(`${url}/#/scenarios`);
  await page.waitForSelector('[data-testid=editor]');
  await setScript(page, 'vehicle("tunnel-scale-2015");\nsettle(1.0);\n\npitch_to(deg(5.0));\nhold(1.0);\nno_such_call(3);\n');
  await page.click('[data-testid=validate]');
  const err = await page.waitForSelector('[data-testid=script-error]');
  const errLine = Number(await err.getAttribute('data-line'));
  const errText = await err.textContent();
  assert.equal(errLine, 6, `error at line ${errLine}: ${errText}`);
  assert.match(errText, /^line 6,/, errText);
  const marked = await page.$$eval('[data-testid=gutter] .err', (els) => els.map((e) => Number(e.dataset.line)));
  assert.deepEqual(marked, [6], `gutter marks ${marked}`);
  await shot(page, 'scenarios-invalid');

  step('the paper scenario validates with a plan preview, and is submitted in real time');
  await setScript(page, short);
  await page.fill('[data-testid=scenario-name]', 'paper-fig12-short');
  await page.click('[data-testid=validate]');
  await page.waitForSelector('[data-testid=valid]');
  await page.waitForSelector('[data-testid=plan-preview] canvas');
  const events = await page.$$eval('[data-testid=timeline] tbody tr', (r) => r.length);
  assert.ok(events >= 4, `timeline rows ${events}`);
  await shot(page, 'scenarios');
  await page.check('[data-testid=realtime]');
  await page.click('[data-testid=submit]');
  await page.waitForURL(/#\/live\/\d+$/);
  const runId = Number(page.url().match(/#\/live\/(\d+)$/)[1]);

  step(`run ${runId}: the live charts move`);
  const points = () => page.$eval('[data-testid=live-charts]', (e) => Number(e.dataset.points));
  await page.waitForFunction(() => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > 25, null, { timeout: 30000 });
  const first = await points();
  const firstElapsed = Number(await page.textContent('[data-testid=elapsed]'));
  await page.waitForFunction((n) => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > n + 100, first, { timeout: 30000 });
  const later = await points();
  const laterElapsed = Number(await page.textContent('[data-testid=elapsed]'));
  assert.ok(later > first && laterElapsed > firstElapsed, `points ${first} → ${later}, elapsed ${firstElapsed} → ${laterElapsed}`);
  const remaining = Number(await page.textContent('[data-testid=remaining]'));
  assert.ok(remaining > 0 && remaining < 14, `remaining ${remaining} s of a 14 s plan`);
  assert.ok(await page.isVisible('[data-testid=abort]'), 'an operator sees the abort button');
  await shot(page, 'live');

  step('the verdict shows when the run ends');
  await page.waitForFunction(() => /^(pass|fail|inconclusive)$/.test(document.querySelector('[data-testid=live-verdict]').textContent), null, { timeout: 60000 });
  const verdict = await page.textContent('[data-testid=live-verdict]');
  console.log(`run ${runId} verdict ${verdict}`);

  step('runs list, then the run detail with the prediction overlay');
  await page.goto(`${url}/#/runs`);
  await page.waitForSelector(`[data-testid=runs-table] a[href="#/runs/${runId}"]`);
  await shot(page, 'runs');
  await page.click(`[data-testid=runs-table] a[href="#/runs/${runId}"]`);
  await page.waitForSelector('[data-testid=run-figures][data-ready=true]');
  const legend = await page.textContent('[data-testid=fig-pitch]');
  assert.match(legend, /θ nonlinear prediction/, legend);
  assert.match(await page.textContent('[data-testid=fig-cavitator]'), /cavitator force \[N\]/);
  const overlay = await page.evaluate(async (id) => {
    const tok = localStorage.getItem('hssv.token');
    const r = await fetch(`/api/v1/runs/${id}/series?rate_hz=50`, { headers: tok ? { authorization: `Bearer ${tok}` } : {} });
    const s = await r.json();
    return { run: s.sample.theta_deg.filter(Number.isFinite).length, pred: s.prediction.theta_deg.filter(Number.isFinite).length };
  }, runId);
  assert.ok(overlay.run > 500 && overlay.pred > 500, JSON.stringify(overlay));
  const checks = await page.$$eval('[data-testid=check-row]', (r) => r.length);
  assert.ok(checks >= 3, `check rows ${checks}`);
  assert.match(await page.textContent('[data-testid=controller-hash]'), /:/);
  await shot(page, 'run');
  for (const [name, size] of [['run-laptop', { width: 1366, height: 768 }], ['run-wall', { width: 3840, height: 2160 }]]) {
    const canvasWidth = () => document.querySelector('[data-testid=fig-pitch] canvas').getBoundingClientRect().width;
    const before = await page.evaluate(canvasWidth);
    await page.setViewportSize(size);
    // The charts follow the new width (a ResizeObserver redraws them).
    await page.waitForFunction(([f, w]) => new Function(`return (${f})()`)() !== w, [canvasWidth.toString(), before]);
    await shot(page, name);
  }
  await page.setViewportSize({ width: 1600, height: 1000 });

  step('the MCAP downloads');
  const [dl] = await Promise.all([page.waitForEvent('download'), page.click('[data-testid=download-mcap]')]);
  const mcapPath = join(out, `run-${runId}.mcap`);
  await dl.saveAs(mcapPath);
  const magic = readFileSync(mcapPath).subarray(0, 8);
  assert.deepEqual([...magic], [0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a], `magic ${magic.toString('hex')}`);
  console.log(`mcap ${mcapPath} (${readFileSync(mcapPath).length} bytes)`);

  step('two runs compared on one plot');
  const second = await page.evaluate(async (src) => {
    const tok = localStorage.getItem('hssv.token');
    const h = { 'content-type': 'application/json', ...(tok ? { authorization: `Bearer ${tok}` } : {}) };
    const r = await fetch('/api/v1/runs', { method: 'POST', headers: h, body: JSON.stringify({ source: src, name: 'paper-fig12-short', overrides: { seed: 2 } }) });
    return (await r.json()).runs[0].id;
  }, short);
  await page.goto(`${url}/#/runs/${second}`);
  await page.waitForFunction(() => /pass|fail|inconclusive/.test((document.querySelector('h2 [data-testid=verdict]') || {}).textContent || ''), null, { timeout: 5000 }).catch(() => null);
  // The fast run may still be finishing: reload its page until it has a recording.
  const deadline = Date.now() + 60000;
  while (!(await page.$('[data-testid=run-figures][data-ready=true]'))) {
    assert.ok(Date.now() < deadline, `run ${second} never finished`);
    await page.reload();
    await page.waitForSelector('[data-testid=run-figures][data-ready=true], [data-testid=no-recording]');
  }
  await page.goto(`${url}/#/compare/${runId},${second}`);
  await page.waitForSelector('[data-testid=compare-figures][data-ready=true]');
  assert.match(await page.textContent('[data-testid=compare-theta_deg]'), new RegExp(`run ${runId}.*run ${second}`, 's'));
  await shot(page, 'compare');

  step('the abort button stops a real-time run and the banner says so');
  const third = await page.evaluate(async (src) => {
    const tok = localStorage.getItem('hssv.token');
    const h = { 'content-type': 'application/json', ...(tok ? { authorization: `Bearer ${tok}` } : {}) };
    const r = await fetch('/api/v1/runs', { method: 'POST', headers: h, body: JSON.stringify({ source: src, name: 'abort-me', realtime: true }) });
    return (await r.json()).runs[0].id;
  }, short);
  await page.goto(`${url}/#/live/${third}`);
  await page.waitForFunction(() => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > 25, null, { timeout: 30000 });
  await page.click('[data-testid=abort]');
  await page.waitForSelector('#banner:not([hidden])', { timeout: 30000 });
  const bannerText = await page.textContent('[data-testid=banner-text]');
  assert.match(bannerText, new RegExp(`Run ${third} ABORTED`), bannerText);
  await shot(page, 'live-aborted');
  await page.click('#banner button');

  step('controllers: loop analysis plots with spec lines, margins');
  await page.goto(`${url}/#/controllers`);
  await page.waitForSelector('[data-testid=loop-plots][data-ready=true]');
  assert.match(await page.textContent('[data-testid=loop-inner]'), /spec: peak \|S\|/);
  const margins = await page.$$eval('[data-testid=margins] tbody tr', (r) => r.map((x) => x.textContent));
  assert.equal(margins.length, 2, margins.join(' | '));
  assert.ok(await page.isVisible('[data-testid=upload]'), 'an operator may upload');
  await shot(page, 'controllers');

  step('trends of a metric across the runs of the scenario');
  await page.goto(`${url}/#/trends?scenario=paper-fig12-short&metric=tracking_rms_deg`);
  await page.waitForSelector('[data-testid=trend-plot] canvas');
  const trendRows = await page.$$eval('[data-testid=trend-points] tbody tr', (r) => r.length);
  assert.equal(trendRows, 2, `trend points ${trendRows}`);
  // The nightly suites: the newest night failed (red, with the metric that moved), the one before passed.
  await page.waitForSelector('[data-testid=suites]');
  const nights = await page.$$eval('[data-testid=suite-row]', (rows) => rows.map((r) => ({ failed: r.classList.contains('failed'), text: r.textContent })));
  assert.equal(nights.length, 2, JSON.stringify(nights));
  assert.ok(nights[0].failed && /step: overshoot_pct_max = /.test(nights[0].text), JSON.stringify(nights[0]));
  assert.ok(!nights[1].failed && /pass/.test(nights[1].text), JSON.stringify(nights[1]));
  await shot(page, 'trends');

  step('a sweep\'s campaign view: pass fractions with their interval, metric histograms');
  const campaignId = await page.evaluate(async (src) => {
    const tok = localStorage.getItem('hssv.token');
    const h = { 'content-type': 'application/json', ...(tok ? { authorization: `Bearer ${tok}` } : {}) };
    const body = { source: `${src}\nsweep("seed", [1, 2, 3]);\nexpect("overshoot_pct_max", "<", 1000.0);`, name: 'seeds', record: 'none' };
    const r = await fetch('/api/v1/runs', { method: 'POST', headers: h, body: JSON.stringify(body) });
    return (await r.json()).campaign.id;
  }, short);
  const statsDeadline = Date.now() + 60000;
  await page.goto(`${url}/#/campaigns/${campaignId}`);
  await page.waitForSelector('[data-testid=campaign-summary]');
  while (!/3 of 3 runs ended;/.test(await page.textContent('[data-testid=campaign-summary]'))) {
    assert.ok(Date.now() < statsDeadline, `campaign ${campaignId} never finished`);
    await page.reload();
    await page.waitForSelector('[data-testid=campaign-summary]');
  }
  const checkRows = await page.$$eval('[data-testid=check-stat]', (r) => r.map((x) => x.textContent));
  assert.match(checkRows[0], /^verdict pass3 \/ 3/, checkRows.join(' | '));
  const loose = checkRows.filter((t) => t.startsWith('overshoot_pct_max < 1000'));
  assert.equal(loose.length, 1, checkRows.join(' | '));
  // 3 of 3 pass: the 95% Wilson interval is [43.85%, 100%].
  assert.match(loose[0], /3 \/ 3100\.00%43\.85% – 100\.00%/, loose[0]);
  const overshoot = await page.$$eval('[data-testid=metric-stat]', (r) => r.map((x) => x.textContent).filter((t) => t.startsWith('overshoot_pct_max')));
  assert.equal(overshoot.length, 1, 'one row for overshoot_pct_max');
  const bars = await page.$$eval('[data-testid=metric-stat] [data-testid=histogram]', (e) => e.map((x) => x.querySelectorAll('rect').length));
  assert.ok(bars.length > 5 && bars.every((n) => n >= 1 && n <= 2), `histogram bars ${bars}`);
  await shot(page, 'campaign');

  step('a viewer sees no submit, abort or upload controls');
  assert.ok(viewerToken, 'VIEWER_TOKEN: the viewer checks need a server with auth on');
  const v = await open(viewerToken, 'viewer');
  assert.match(await v.textContent('[data-testid=role]'), /viewer/);
  await v.goto(`${url}/#/scenarios`);
  await v.waitForSelector('[data-testid=validate]');
  assert.equal(await v.$('[data-testid=submit]'), null, 'a viewer has no submit button');
  await v.goto(`${url}/#/live/${runId}`);
  await v.waitForFunction(() => /run \d+/.test(document.querySelector('[data-testid=live-title]').textContent));
  assert.equal(await v.$('[data-testid=abort]'), null, 'a viewer has no abort button');
  await shot(v, 'viewer-live');
  await v.goto(`${url}/#/controllers`);
  await v.waitForSelector('[data-testid=controllers]');
  assert.equal(await v.$('[data-testid=upload]'), null, 'a viewer has no upload');
  assert.deepEqual(errors, [], `page errors:\n${errors.join('\n')}`);
  console.log('dashboard e2e: ok');
} finally {
  await browser.close();
}
