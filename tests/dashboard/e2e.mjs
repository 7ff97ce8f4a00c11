// End-to-end test of the dashboard in Debian's headless Chromium, driven by playwright-core.
// tests/dashboard.rs starts the real `hssv serve` and runs this with:
//   HSSV_URL        the server
//   ARTIFACTS       folder for screenshots and the downloaded MCAP
//   CHROMIUM        the browser (default /usr/bin/chromium)
//   PAPER_SCENARIO  path of scenarios/paper/fig12_tracking_and_gust.rhai
//   HSSV_TOKEN      operator token (empty: the server runs --no-auth)
//   VIEWER_TOKEN    viewer token (required: the server runs with auth on)
// Every wait is on a selector or a condition with a deadline; nothing sleeps and hopes.
// Besides the workflow it checks the pages as a control-room screen: linked cursor and zoom,
// latest values in the legends, the CSV with the prediction, the editor's keyboard release,
// a sane trend axis for one point, an h1 and no sideways scroll on every page at 390×844;
// every page is kept as a screenshot at 1440×900 and 390×844.

import { launch, screenshots } from './browser.mjs';
import { readFileSync, mkdirSync } from 'node:fs';
import { join } from 'node:path';
import assert from 'node:assert/strict';

const url = process.env.HSSV_URL;
const out = process.env.ARTIFACTS;
const token = process.env.HSSV_TOKEN || '';
const viewerToken = process.env.VIEWER_TOKEN || '';
mkdirSync(out, { recursive: true });

const browser = await launch();
const errors = [];
const step = (name) => console.log(`-- ${name}`);

const shot = screenshots(out);

/** The pages' headings and sideways overflow, measured in the page. */
const layout = (page) => page.evaluate(() => ({
  h1: document.querySelectorAll('main h1, #login:not([hidden]) h1').length,
  scroll: document.documentElement.scrollWidth, width: document.documentElement.clientWidth,
}));

/** Text whose contrast with its ground is under 4.5:1 (WCAG AA): each visible element with
 *  text of its own, its colour blended by the opacities above it onto the first opaque
 *  background found up its ancestors. */
const lowContrast = (page) => page.evaluate(() => {
  const rgba = (c) => { const m = /rgba?\(([^)]+)\)/.exec(c); if (!m) return null; const p = m[1].split(',').map(Number); return [p[0], p[1], p[2], p.length > 3 ? p[3] : 1]; };
  const over = (top, under) => [0, 1, 2].map((i) => top[i] * top[3] + under[i] * (1 - top[3])).concat(1);
  const lum = (c) => { const f = (v) => { v /= 255; return v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4; }; return 0.2126 * f(c[0]) + 0.7152 * f(c[1]) + 0.0722 * f(c[2]); };
  const ground = (el) => {
    const layers = [];
    for (let e = el; e; e = e.parentElement) {
      const c = rgba(getComputedStyle(e).backgroundColor);
      if (c && c[3] > 0) { layers.push(c); if (c[3] >= 1) break; }
    }
    return layers.reverse().reduce((acc, c) => over(c, acc), [255, 255, 255, 1]);
  };
  const bad = [];
  for (const el of document.querySelectorAll('body *')) {
    if (!el.getClientRects().length || el.closest('[hidden], canvas, noscript, template')) continue;
    if (![...el.childNodes].some((n) => n.nodeType === 3 && n.textContent.trim())) continue;
    const cs = getComputedStyle(el);
    if (cs.visibility === 'hidden') continue;
    let alpha = 1;
    for (let e = el; e; e = e.parentElement) alpha *= Number(getComputedStyle(e).opacity);
    const bg = ground(el), c = rgba(cs.color);
    const fg = over([c[0], c[1], c[2], c[3] * alpha], bg);
    const [a, b] = [lum(fg), lum(bg)].sort((x, y) => y - x);
    const ratio = (a + 0.05) / (b + 0.05);
    if (ratio < 4.5) bad.push(`${el.tagName.toLowerCase()}.${el.className} "${el.textContent.trim().slice(0, 30)}" ${ratio.toFixed(2)}:1`);
  }
  return bad;
});

/** The x value a chart's legend shows (its first row). */
const legendX = (page, id) => page.$eval(`[data-testid=${id}] .u-legend .u-series:first-child .u-value`, (e) => e.textContent);
/** The end of a run's x range (its last sample time). */
const overlayEnd = (range) => range[1];
const xRange = (page, id) => page.$eval(`[data-testid=${id}]`, (e) => [Number(e.dataset.xMin), Number(e.dataset.xMax)]);

async function open(tok, name) {
  const ctx = await browser.newContext({ viewport: { width: 1600, height: 1000 }, acceptDownloads: true });
  const page = await ctx.newPage();
  page.setDefaultTimeout(30000);
  // A confirmation the page asks natively (abort) is answered yes, with a reason.
  page.on('dialog', (d) => d.accept(d.type() === 'prompt' ? 'browser test' : undefined));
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

  step('the editor: Tab indents, Escape then Tab leaves it, with a focus ring');
  const editor = '[data-testid=editor]';
  await page.click(editor);
  await page.$eval(editor, (e) => e.setSelectionRange(0, 0));
  await page.keyboard.press('Tab');
  assert.ok((await page.$eval(editor, (e) => e.value)).startsWith('    '), 'Tab indents');
  assert.equal(await page.evaluate(() => document.activeElement.dataset.testid), 'editor', 'Tab alone stays in the editor');
  const ring = await page.$eval('.editor', (e) => getComputedStyle(e).outlineStyle + ' ' + getComputedStyle(e).outlineWidth);
  assert.match(ring, /^solid [1-9]/, `focus ring ${ring}`);
  await page.keyboard.press('Escape');
  await page.keyboard.press('Tab');
  const left = await page.evaluate(() => document.activeElement && (document.activeElement.dataset.testid || document.activeElement.tagName));
  assert.notEqual(left, 'editor', 'Escape then Tab leaves the editor');
  console.log(`after Escape, Tab moved to ${left}`);

  step('a failed validation clears the old plan preview');
  await setScript(page, `${short}\nno_such_call(1);\n`);
  await page.click('[data-testid=validate]');
  await page.waitForSelector('[data-testid=script-error]');
  assert.equal(await page.$('[data-testid=plan-preview] canvas'), null, 'the old preview is gone with the error');
  await setScript(page, short);
  await page.click('[data-testid=validate]');
  await page.waitForSelector('[data-testid=plan-preview] canvas');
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
  // The time axis follows the data (a chart begun with no data keeps no axis of its own).
  const liveEnd = await page.$eval('[data-testid=live-charts] .chart', (e) => Number(e.dataset.xMax));
  assert.ok(liveEnd > 2 && Math.abs(liveEnd - laterElapsed) < 3, `the live axis ends at ${liveEnd} s at ${laterElapsed} s elapsed`);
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

  step('the run detail\'s plots are linked: one cursor, one zoom, latest values off the plot');
  const runEnd = overlayEnd(await xRange(page, 'fig-pitch'));
  assert.equal(Number(await legendX(page, 'fig-rate')), runEnd, 'off the plot, the legend shows the latest sample');
  const over = await (await page.$('[data-testid=fig-pitch] .u-over')).boundingBox();
  await page.mouse.move(over.x + over.width * 0.3, over.y + over.height / 2);
  await page.waitForFunction(() => document.querySelector('[data-testid=fig-rate]').dataset.hover === 'true');
  const hovered = await legendX(page, 'fig-pitch');
  for (const other of ['fig-rate', 'fig-cavitator', 'fig-fin']) {
    assert.equal(await legendX(page, other), hovered, `a hover on Fig. 13 sets ${other}'s legend`);
  }
  assert.ok(Number(hovered) < runEnd * 0.5, `hovered at ${hovered} s of ${runEnd} s`);
  await page.mouse.move(over.x + over.width * 0.2, over.y + over.height / 2);
  await page.mouse.down();
  await page.mouse.move(over.x + over.width * 0.5, over.y + over.height / 2, { steps: 5 });
  await page.mouse.up();
  await page.waitForFunction((end) => {
    const x = (id) => document.querySelector(`[data-testid=${id}]`).dataset.xMax;
    return Number(x('fig-pitch')) < end && x('fig-fin') === x('fig-pitch');
  }, runEnd);
  const zoomed = await xRange(page, 'fig-pitch');
  assert.ok(zoomed[0] > 0 && zoomed[1] < runEnd * 0.75, `zoomed to ${zoomed}`);
  for (const other of ['fig-rate', 'fig-cavitator', 'fig-fin']) {
    assert.deepEqual(await xRange(page, other), zoomed, `a zoom on Fig. 13 zooms ${other}`);
  }
  await shot(page, 'run-zoomed');
  await page.dblclick('[data-testid=fig-rate] .u-over');
  await page.waitForFunction((end) => Number(document.querySelector('[data-testid=fig-pitch]').dataset.xMax) === end, runEnd);
  await page.mouse.move(2, 2);
  const summaries = await page.$$eval('[data-testid=run-figures] [data-testid=chart-summary]', (t) => t.length);
  assert.equal(summaries, 4, 'each chart has its summary table');
  // The plan's step, gust on and off are lines and its two segments bands, on every plot.
  const marks = await page.$$eval('[data-testid=run-figures] .chart', (c) => c.map((e) => Number(e.dataset.marks)));
  assert.ok(marks.length === 4 && marks.every((n) => n >= 5), `event marks drawn: ${marks}`);

  step('Fig. 13 draws each step\'s settling band and the settles_within band about its reference');
  const stored = await page.evaluate(async (id) => {
    const tok = localStorage.getItem('hssv.token');
    const r = await (await fetch(`/api/v1/runs/${id}`, { headers: tok ? { authorization: `Bearer ${tok}` } : {} })).json();
    const s = await (await fetch(`/api/v1/runs/${id}/series?rate_hz=50`, { headers: tok ? { authorization: `Bearer ${tok}` } : {} })).json();
    // θ_ref halfway through each step, as the samples carry it.
    const refs = r.plan.timeline.steps.map((st) => s.sample.theta_ref_deg[s.sample.t_s.findIndex((t) => t >= (st.t_s + st.end_s) / 2)]);
    return { steps: r.steps, check: r.checks.find((c) => c.kind === 'assertion'), tl: r.plan.timeline.steps, refs };
  }, runId);
  const boxes = await page.$eval('[data-testid=fig-pitch]', (e) => JSON.parse(e.dataset.boxes || '[]'));
  // The plot area in the canvas's CSS px (where the boxes are recorded).
  const plot = await page.$eval('[data-testid=fig-pitch] .u-over', (e) => { const b = e.getBoundingClientRect(), c = e.parentElement.querySelector('canvas').getBoundingClientRect(); return [b.left - c.left, b.top - c.top, b.right - c.left, b.bottom - c.top]; });
  const settledBoxes = boxes.filter((b) => b.kind === 'settled'), withinBoxes = boxes.filter((b) => b.kind === 'settles_within');
  // The short scenario: a step to 5° at 2 s and back to 0° at 6 s, settles_within(2.0, deg(0.5)).
  assert.equal(stored.steps.length, 2, JSON.stringify(stored.steps));
  assert.equal(settledBoxes.length, 2, JSON.stringify(boxes));
  assert.equal(withinBoxes.length, 2, JSON.stringify(boxes));
  const { op, value, unit } = stored.check.limit;
  assert.deepEqual({ op, value, unit }, { op: 'abs<', value: 0.5, unit: 'deg' }, JSON.stringify(stored.check));
  assert.ok(Math.abs(stored.refs[0] - stored.refs[1] - 5) < 1e-6, `θ_ref of the two steps: ${stored.refs}`);
  const failColour = await page.evaluate(() => getComputedStyle(document.documentElement).getPropertyValue('--fail').trim());
  const close = (a, b, tol, what) => assert.ok(Math.abs(a - b) <= tol, `${what}: ${a} against ${b}`);
  stored.steps.forEach((st, i) => {
    const b = settledBoxes[i], level = stored.refs[i];
    close(b.from_s, st.t0, 1e-9, `settled band ${i} start`);
    close(b.to_s, st.end_s, 1e-9, `settled band ${i} end`);
    close(b.high - b.low, 2 * st.band_deg, 1e-9, `settled band ${i} width`);
    close((b.high + b.low) / 2, level, 1e-6, `settled band ${i} about θ_ref`);
    assert.ok(st.settled ? Math.abs(b.at_s - (st.t0 + st.settling_time_s)) < 1e-9 : b.at_s === null, `settling tick ${i}: ${b.at_s}`);
    // A step that never settled in its band is outlined in the failure colour.
    assert.equal(b.stroke === failColour, !st.settled, `step ${i} settled ${st.settled}, outline ${b.stroke}`);
    const w = withinBoxes[i];
    close(w.from_s, stored.tl[i].t_s + 2.0, 1e-9, `settles_within band ${i} start`);
    close(w.to_s, stored.tl[i].end_s, 1e-9, `settles_within band ${i} end`);
    close(w.high - w.low, 2 * stored.check.limit.value, 1e-9, `settles_within band ${i} width`);
    close((w.high + w.low) / 2, level, 1e-6, `settles_within band ${i} about θ_ref`);
    // Drawn inside the plot, the check's band taller than the settling band.
    for (const x of [b, w]) assert.ok(x.px[0] >= plot[0] - 1 && x.px[2] <= plot[2] + 1 && x.px[1] >= plot[1] - 1 && x.px[3] <= plot[3] + 1, `${x.kind} ${i} ${x.px} inside ${plot}`);
    assert.ok(w.px[3] - w.px[1] > b.px[3] - b.px[1], `the check's band ${w.px} taller than the settling band ${b.px}`);
  });
  const bandKey = await page.textContent('[data-testid=fig-pitch] [data-testid=chart-key]');
  assert.match(bandKey, /settled: θ within ±[\d.]+° of θ_ref .* outlined red where the step never settled/, bandKey);
  assert.match(bandKey, new RegExp(`settles_within \\(line \\d+\\): \\|θ_ref − θ\\| < 0\\.5° from 2 s after each step to its end — ${stored.check.verdict}`), bandKey);
  const settledCells = await page.$$eval('[data-testid=steps] tbody tr', (r) => r.map((x) => x.children[4].textContent));
  assert.deepEqual(settledCells, stored.steps.map((st) => `${st.settled ? 'yes' : 'no'} (±${Number(st.band_deg.toPrecision(4))}°)`), `the steps table names each step's band: ${settledCells}`);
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

  step('the CSV has the prediction beside the measured samples');
  const [csvDl] = await Promise.all([page.waitForEvent('download'), page.click('[data-testid=download-csv]')]);
  const csvPath = join(out, `run-${runId}.csv`);
  await csvDl.saveAs(csvPath);
  const csvLines = readFileSync(csvPath, 'utf8').trim().split('\n');
  const header = csvLines[0].split(',');
  for (const f of ['theta_deg', 'q_deg_s', 'cav_deg', 'cav_n', 'fin_n']) {
    const i = header.indexOf(`/sample.${f}`);
    assert.ok(i > 0 && header[i + 1] === `/prediction.${f}`, `prediction of ${f} beside it: ${csvLines[0]}`);
  }
  assert.ok(csvLines.length > 1000, `${csvLines.length} CSV lines`);
  const mid = csvLines[Math.floor(csvLines.length / 2)].split(',');
  const pTheta = Number(mid[header.indexOf('/prediction.theta_deg')]);
  assert.ok(Number.isFinite(pTheta) && mid[header.indexOf('/prediction.theta_deg')] !== '', `a predicted θ mid-run: ${mid.join(',')}`);

  step('two runs compared on one plot');
  const second = await page.evaluate(async (src) => {
    const tok = localStorage.getItem('hssv.token');
    const h = { 'content-type': 'application/json', ...(tok ? { authorization: `Bearer ${tok}` } : {}) };
    const r = await fetch('/api/v1/runs', { method: 'POST', headers: h, body: JSON.stringify({ source: `set("controller.outer_kp", 2.5);\n${src}`, name: 'paper-fig12-short', overrides: { seed: 2 } }) });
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
  step('the run detail shows every setting with where it came from');
  const settings = await page.$$eval('[data-testid=setting]', (r) => Object.fromEntries(r.map((x) => [x.dataset.name, x.textContent])));
  assert.match(settings['controller.outer_kp'] || '', /2\.5the script/, JSON.stringify(settings));
  assert.match(settings.seed || '', /2override/, JSON.stringify(settings));
  await page.goto(`${url}/#/compare/${runId},${second}`);
  await page.waitForSelector('[data-testid=compare-figures][data-ready=true]');
  const compareLegend = await page.textContent('[data-testid=compare-theta_deg]');
  assert.match(compareLegend, new RegExp(`run ${runId}.*run ${second}`, 's'));
  assert.match(compareLegend, new RegExp(`run ${second} \\(controller\\.outer_kp=2\\.5, seed=2\\)`), compareLegend);
  const compared = await page.$$eval('[data-testid=compare-setting]', (c) => c.map((x) => x.textContent));
  assert.deepEqual(compared, ['—', '1', '2.5', '2'], `settings in the compare table: ${compared}`);
  step('the compare plots are linked too');
  const cover = await (await page.$('[data-testid=compare-theta_deg] .u-over')).boundingBox();
  await page.mouse.move(cover.x + cover.width * 0.4, cover.y + cover.height / 2);
  await page.waitForFunction(() => document.querySelector('[data-testid=compare-fin_n]').dataset.hover === 'true');
  assert.equal(await legendX(page, 'compare-fin_n'), await legendX(page, 'compare-theta_deg'));
  await page.mouse.move(2, 2);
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
    const body = { source: `${src}\nsweep("seed", [1, 2, 3]);\nexpect("overshoot_pct_max", "<", 1000.0);\nexpect_campaign("overshoot_pct_max", "max", "<", 1000.0);\nexpect_campaign("overshoot_pct_max", "max", "<", 0.0001);`, name: 'seeds', record: 'none' };
    const r = await fetch('/api/v1/runs', { method: 'POST', headers: h, body: JSON.stringify(body) });
    return (await r.json()).campaign.id;
  }, short);
  const statsDeadline = Date.now() + 60000;
  await page.goto(`${url}/#/campaigns/${campaignId}`);
  await page.waitForSelector('[data-testid=campaign-summary]');
  // Ended, and its stored statistics with the campaign checks judged (the server stores them
  // just after the last run's end; until then it counts the ended runs on the fly).
  while (!/3 of 3 runs ended;/.test(await page.textContent('[data-testid=campaign-summary]')) || !(await page.$('[data-testid=judged-check]'))) {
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
  const overshoot = await page.$$eval('[data-testid=metric-stat]', (r) => r.map((x) => x.textContent).filter((t) => t.startsWith('largest overshoot [%]')));
  assert.equal(overshoot.length, 1, 'one row for overshoot_pct_max, named in words with its unit');
  // What was swept, with its values.
  const axes = await page.$$eval('[data-testid=swept-axis]', (r) => r.map((x) => x.textContent));
  assert.deepEqual(axes, ['seed31, 2, 3'], axes.join(' | '));
  // The campaign checks with their verdicts, bounds (with the unit) and margins.
  const judged = await page.$$eval('[data-testid=judged-check]', (r) => r.map((x) => [...x.children].map((td) => td.textContent)));
  assert.equal(judged.length, 2, JSON.stringify(judged));
  assert.deepEqual([judged[0][0], judged[0][3]], ['pass', '< 1000 %'], JSON.stringify(judged[0]));
  assert.ok(judged[0][4].startsWith('+'), `a passing check's margin is positive: ${judged[0]}`);
  assert.deepEqual([judged[1][0], judged[1][3]], ['fail', '< 0.0001 %'], JSON.stringify(judged[1]));
  assert.match(judged[1][6], /max overshoot_pct_max over 3 runs = /, judged[1][6]);
  // Each histogram has its axes: the value range with the unit, and the count of runs.
  const hist = await page.$eval('[data-testid=metric-stat]:has([title=overshoot_pct_max]) [data-testid=histogram]', (e) =>
    Object.fromEntries(['hist-x-min', 'hist-x-max', 'hist-count-max', 'hist-count-min'].map((t) => [t, e.querySelector(`[data-testid=${t}]`).textContent])));
  assert.match(hist['hist-x-min'], /^[\d.]+ %$/, JSON.stringify(hist));
  assert.match(hist['hist-x-max'], /^[\d.]+ %$/, JSON.stringify(hist));
  assert.ok(['1', '2', '3'].includes(hist['hist-count-max']) && hist['hist-count-min'] === '0', JSON.stringify(hist));
  const bars = await page.$$eval('[data-testid=metric-stat] [data-testid=histogram]', (e) => e.map((x) => x.querySelectorAll('rect').length));
  assert.ok(bars.length > 5 && bars.every((n) => n >= 1 && n <= 2), `histogram bars ${bars}`);
  await shot(page, 'campaign');

  step('the suite scenario\'s trend: its bound and the suite baseline with its band');
  await page.goto(`${url}/#/trends?scenario=step&metric=overshoot_pct_max`);
  await page.waitForSelector('[data-testid=trend-plot] canvas');
  const key = await page.textContent('[data-testid=trend-plot] [data-testid=chart-key]');
  assert.match(key, /bound: largest overshoot < 200 %/, key);
  assert.match(key, /suite baseline [\d.]+ %.*tolerance band ±/, key);
  const stepRows = await page.$$eval('[data-testid=trend-points] tbody tr', (r) => r.length);
  assert.equal(stepRows, 2, 'the two nights ran the step scenario on this server');
  await shot(page, 'trends-suite');

  step('a trend of one point has a sane axis, and its failed run is marked');
  const lonely = await page.evaluate(async (src) => {
    const tok = localStorage.getItem('hssv.token');
    const h = { 'content-type': 'application/json', ...(tok ? { authorization: `Bearer ${tok}` } : {}) };
    const body = { source: `${src}\nexpect("overshoot_pct_max", "<", 0.001);`, name: 'one-point', record: 'none' };
    return (await (await fetch('/api/v1/runs', { method: 'POST', headers: h, body: JSON.stringify(body) })).json()).runs[0].id;
  }, short);
  const oneDeadline = Date.now() + 60000;
  await page.goto(`${url}/#/trends?scenario=one-point&metric=overshoot_pct_max`);
  // The run may still be flying: reload the page until its point is there.
  for (;;) {
    await page.waitForSelector('[data-testid=trend-plot] canvas, main p.muted');
    if (await page.$('[data-testid=trend-plot] canvas')) break;
    assert.ok(Date.now() < oneDeadline, `run ${lonely} never finished`);
    await page.reload();
  }
  const axis = await page.$eval('[data-testid=trend-plot]', (e) => ({ ...e.dataset }));
  const trend = await page.evaluate(async () => {
    const tok = localStorage.getItem('hssv.token');
    const r = await fetch('/api/v1/trends?scenario=one-point&metric=overshoot_pct_max', { headers: tok ? { authorization: `Bearer ${tok}` } : {} });
    return r.json();
  });
  assert.equal(trend.points.length, 1, JSON.stringify(trend));
  const [pt] = trend.points;
  const span = Number(axis.xMax) - Number(axis.xMin);
  assert.ok(span > 0 && span <= 2 * 3600, `one point spans ${span} s of time axis, not years: ${JSON.stringify(axis)}`);
  const t0 = Date.parse(pt.t) / 1000;
  assert.ok(Number(axis.xMin) < t0 && t0 < Number(axis.xMax), `the point's time inside the axis: ${JSON.stringify(axis)}`);
  // The value axis holds the value and the bounds drawn, with a margin, and no more.
  const ys = [pt.value, ...pt.bounds.map((b) => b.value)];
  const lo = Math.min(...ys), hi = Math.max(...ys);
  assert.ok(Number(axis.yMin) < pt.value && pt.value < Number(axis.yMax), `the value ${pt.value} inside ${axis.yMin}..${axis.yMax}`);
  assert.ok(Number(axis.yMax) - Number(axis.yMin) <= 1.2 * (hi - lo) + 0.2 * Math.abs(pt.value) + 1e-6,
    `a value axis of ${axis.yMin}..${axis.yMax} for ${ys}`);
  assert.equal(pt.verdict, 'fail', JSON.stringify(pt));
  assert.ok(await page.$('[data-testid=trend-points] tbody tr.failed'), 'the failed run is red in the table');
  const failedSeries = await page.$eval('[data-testid=trend-plot] table.chart-summary', (t) => [...t.querySelectorAll('tr')].find((r) => /failed runs/.test(r.textContent)).children[1].textContent);
  assert.equal(failedSeries, '1', 'the failed run is drawn as a failed-run mark');
  await shot(page, 'trends-one-point');

  step('every page: an h1, no sideways scroll at 390×844, screenshots at 1440×900 and 390×844, light and dark');
  const screens = [
    ['live', `#/live/${runId}`, '[data-testid=live-title]'],
    ['runs', '#/runs', '[data-testid=runs-table]'],
    ['run', `#/runs/${runId}`, '[data-testid=run-figures][data-ready=true]'],
    ['compare', `#/compare/${runId},${second}`, '[data-testid=compare-figures][data-ready=true]'],
    ['scenarios', '#/scenarios', '[data-testid=editor]'],
    ['controllers', '#/controllers', '[data-testid=loop-plots][data-ready=true]'],
    ['trends', '#/trends?scenario=step&metric=overshoot_pct_max', '[data-testid=suites]'],
    ['campaign', `#/campaigns/${campaignId}`, '[data-testid=campaign-metrics]'],
    ['help', '#/help', 'main h1'],
  ];
  const screensFrom = Date.now(), spent = {};
  // Both screens in both themes (the system's setting).
  for (const [w, hgt, scheme] of [[1440, 900, 'light'], [1440, 900, 'dark'], [390, 844, 'light'], [390, 844, 'dark']]) {
    await page.setViewportSize({ width: w, height: hgt });
    await page.emulateMedia({ colorScheme: scheme });
    for (const [name, hash, ready] of screens) {
      let t = Date.now();
      const lap = (k) => { spent[k] = (spent[k] || 0) + Date.now() - t; t = Date.now(); };
      await page.goto(`${url}/${hash}`);
      await page.waitForSelector(ready);
      // The charts take their new width through a ResizeObserver: wait for it, with a deadline.
      await page.waitForFunction(() => document.documentElement.scrollWidth <= document.documentElement.clientWidth, null, { timeout: 5000 }).catch(() => null);
      lap('render');
      const l = await layout(page);
      if (w === 390) assert.ok(l.scroll <= l.width, `${name} scrolls sideways at 390 px: ${l.scroll} > ${l.width}`);
      // The Live page's heading is live.js's own.
      assert.ok(l.h1 >= 1, `${name} has an h1`);
      const faint = await lowContrast(page);
      assert.deepEqual(faint, [], `${name} (${scheme}) has text under 4.5:1`);
      lap('checks');
      await shot(page, `${name}-${w}x${hgt}-${scheme}`);
      lap('screenshot');
    }
  }
  console.log(`every page at both sizes in both themes: ${((Date.now() - screensFrom) / 1000).toFixed(1)} s (ms: ${JSON.stringify(spent)})`);
  if (process.env.HSSV_URL.startsWith('http://')) {
    const help = await page.textContent('main');
    assert.ok(help.includes(`curl -s -X POST ${url}/api/v1/validate`) && !help.includes('HOST:PORT'), 'the help shows this server\'s address');
  }
  await page.setViewportSize({ width: 1600, height: 1000 });
  await page.emulateMedia({ colorScheme: 'light' });

  step('a viewer sees no submit, abort or upload controls');
  assert.ok(viewerToken, 'VIEWER_TOKEN: the viewer checks need a server with auth on');
  const v = await open(viewerToken, 'viewer');
  assert.match(await v.textContent('[data-testid=role]'), /viewer/);
  await v.goto(`${url}/#/scenarios`);
  await v.waitForSelector('[data-testid=editor]');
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
