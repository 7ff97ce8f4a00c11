// The dashboard reads at a glance, in Debian's headless Chromium driven by playwright-core.
// tests/it/dashboard.rs starts the real `hssv serve` (auth on) and runs this with:
//   HSSV_URL     the server
//   ARTIFACTS    folder for screenshots (glance-*.png)
//   CHROMIUM     the browser (default /usr/bin/chromium)
//   HSSV_TOKEN   operator token
// It checks: the run detail's metrics as words with units and numbers by magnitude (counts as
// integers, nothing clipped, no raw snake_case), its legends without exponents or long tails,
// filled legend swatches in each curve's colour, curve colours with 3:1 contrast and told apart
// under protanopia, deuteranopia and tritanopia (the measured trace the widest) in both themes,
// and segment labels that never overlap (a
// phone draws fewer); the Live page's five strip charts all on a 1440×900 screen, and a layout
// of fewer, taller ones; the loop timing of a real-time run past the server's [rig.limits]
// (max_late_ms = 0.001) in red on Live and on the run detail, with the limits in the API;
// tabbing through the Scenarios page passes the editor without
// touching the script. Screenshots of both pages at 1440×900 and 390×844,
// light and dark.

import { launch, screenshots, signIn } from './browser.mjs';
import { mkdirSync } from 'node:fs';
import assert from 'node:assert/strict';

const url = process.env.HSSV_URL;
const out = process.env.ARTIFACTS;
const token = process.env.HSSV_TOKEN;
assert.ok(url && out && token, 'HSSV_URL, ARTIFACTS and HSSV_TOKEN are needed');
mkdirSync(out, { recursive: true });
const SLACK = Number(process.env.HSSV_TEST_SLACK || 1);

const browser = await launch();
const errors = [];
const step = (name) => console.log(`-- ${name}`);
const shot = screenshots(out);
const SIZES = [['1440x900', { width: 1440, height: 900 }], ['390x844', { width: 390, height: 844 }]];

async function open(name, viewport, colorScheme = 'light') {
  const ctx = await browser.newContext({ viewport, colorScheme });
  const page = await ctx.newPage();
  page.setDefaultTimeout(30000 * SLACK);
  return signIn(page, url, token, name, errors);
}

const auth = { authorization: `Bearer ${token}` };
async function submit(name, source, realtime = false) {
  const r = await fetch(`${url}/api/v1/runs`, { method: 'POST', headers: { 'content-type': 'application/json', ...auth }, body: JSON.stringify({ name, source, realtime }) });
  const body = await r.text();
  assert.equal(r.status, 201, `submit ${name}: ${body}`);
  return JSON.parse(body).runs[0].id;
}

const STEPS = `describe("five steps and a gust");
settle(0.5);
segment("step 1");  pitch_to(deg(1.0));  hold(0.8);
segment("step 2");  pitch_to(deg(2.0));  hold(0.8);
segment("step 3");  pitch_to(deg(1.0));  hold(0.8);
segment("step 4");  pitch_to(deg(2.0));  hold(0.8);
segment("step 5");  pitch_to(deg(0.0));  hold(0.8);
segment("gust");  gust_on(0.5, deg(1.0));  hold(1.5);  gust_off();
expect("overshoot_pct_max", "<", 80.0);
`;
/** A real-time run to watch live while the layout is checked (cancelled at the end). */
const LIVE = 'describe("live layout");\nsettle(0.5);\npitch_to(deg(1.0));  hold(120.0);\n';
/** A short real-time run whose loop timing the run detail judges. */
const TIMED = 'describe("loop timing");\nsettle(0.5);\npitch_to(deg(1.0));  hold(1.5);\n';

// Colour: sRGB ↔ linear, WCAG contrast, CIE Lab, and the Machado et al. (2009) simulations of
// protanopia, deuteranopia and tritanopia (severity 1) in linear RGB.
const parse = (c) => {
  const m = c.match(/rgba?\(([\d.]+),\s*([\d.]+),\s*([\d.]+)(?:,\s*([\d.]+))?\)/) || [];
  if (m.length) return [Number(m[1]), Number(m[2]), Number(m[3]), m[4] === undefined ? 1 : Number(m[4])];
  const hex = c.replace('#', '');
  return [0, 2, 4].map((i) => parseInt(hex.slice(i, i + 2), 16)).concat([1]);
};
const over = ([r, g, b, a], [R, G, B]) => [r * a + R * (1 - a), g * a + G * (1 - a), b * a + B * (1 - a)];
const lin = (v) => { const x = v / 255; return x <= 0.04045 ? x / 12.92 : ((x + 0.055) / 1.055) ** 2.4; };
const luminance = (rgb) => { const [r, g, b] = rgb.map(lin); return 0.2126 * r + 0.7152 * g + 0.0722 * b; };
const contrast = (a, b) => { const [x, y] = [luminance(a), luminance(b)].sort((p, q) => q - p); return (x + 0.05) / (y + 0.05); };
const CVD = {
  normal: [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
  protan: [[0.152286, 1.052583, -0.204868], [0.114503, 0.786281, 0.099216], [-0.003882, -0.048116, 1.051998]],
  deutan: [[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413], [-0.01182, 0.04294, 0.968881]],
  tritan: [[1.255528, -0.076749, -0.178779], [-0.078411, 0.930809, 0.147602], [0.004733, 0.691367, 0.3039]],
};
function lab(rgb, m) {
  const l = rgb.map(lin);
  const [r, g, b] = m.map((row) => Math.min(1, Math.max(0, row[0] * l[0] + row[1] * l[1] + row[2] * l[2])));
  const xyz = [0.4124 * r + 0.3576 * g + 0.1805 * b, 0.2126 * r + 0.7152 * g + 0.0722 * b, 0.0193 * r + 0.1192 * g + 0.9505 * b];
  const f = (t) => (t > 0.008856 ? Math.cbrt(t) : 7.787 * t + 16 / 116);
  const [fx, fy, fz] = [xyz[0] / 0.95047, xyz[1], xyz[2] / 1.08883].map(f);
  return [116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)];
}
const deltaE = (a, b, m) => Math.hypot(...lab(a, m).map((v, i) => v - lab(b, m)[i]));
/** Least ΔE (CIE76) any two of the solid curves of a figure keep, with and without each
 *  colour-vision deficiency; a dashed curve is told by its dash. */
const DISTINCT = 20;

/** Asserts each figure's curves: 3:1 against the plot's ground, told apart by everyone, and the
 *  measured trace the widest. */
function colorsHold(figs, scheme) {
  for (const f of figs) {
    const ground = parse(f.ground);
    const curves = f.series.map((c) => ({ ...c, rgb: over(parse(c.color), ground) }));
    for (const c of curves) {
      const k = contrast(c.rgb, ground);
      assert.ok(k >= 3, `${scheme} ${f.id}: ${c.label} (${c.color}) has contrast ${k.toFixed(2)} against ${f.ground}`);
    }
    const solid = curves.filter((c) => !c.dash);
    for (const [name, m] of Object.entries(CVD)) {
      for (let i = 0; i < solid.length; i += 1) {
        for (let j = i + 1; j < solid.length; j += 1) {
          const d = deltaE(solid[i].rgb, solid[j].rgb, m);
          assert.ok(d >= DISTINCT, `${scheme} ${f.id} (${name}): ${solid[i].label} and ${solid[j].label} are ΔE ${d.toFixed(1)} apart`);
        }
      }
    }
    const measured = curves.find((c) => /hybrid run|measured/.test(c.label));
    assert.ok(measured, `${f.id} has a measured trace: ${JSON.stringify(f.series)}`);
    for (const c of curves) if (c !== measured) assert.ok(measured.width > c.width, `${scheme} ${f.id}: the measured trace is the widest (${measured.width} vs ${c.label} ${c.width})`);
  }
}
const figureColors = (page) => page.$$eval('[data-testid=run-figures] [data-series]', (els) => els.map((e) => ({
  id: e.dataset.testid, series: JSON.parse(e.dataset.series), ground: getComputedStyle(e).backgroundColor,
})));

/** Each of the run detail's figures: the boxes of the segment labels it drew. */
const segmentLabels = (page) => page.$$eval('[data-testid=run-figures] [data-segment-labels]', (els) => els.map((e) => JSON.parse(e.dataset.segmentLabels)));
/** Asserts that no drawn label overlaps the one before or leaves its band. */
function labelsFit(figs, where) {
  assert.ok(figs.length >= 4, `${where}: ${figs.length} figures with segment labels`);
  for (const boxes of figs) {
    assert.ok(boxes.length >= 1, `${where}: some labels drawn`);
    boxes.forEach(([x0, x1, , b], i) => {
      assert.ok(x1 <= b + 1, `${where}: label ${i} leaves its band: ${JSON.stringify(boxes)}`);
      if (i) assert.ok(x0 >= boxes[i - 1][1], `${where}: label ${i} overlaps the one before: ${JSON.stringify(boxes)}`);
    });
  }
}

try {
  const id = await submit('glance', STEPS);
  const page = await open('run detail', SIZES[0][1]);
  await page.goto(`${url}/#/runs/${id}`);
  await page.waitForSelector('[data-testid=run-figures][data-ready=true]', { timeout: 120000 * SLACK });

  step('metrics: words with units, numbers by magnitude, counts as integers');
  const rows = await page.$$eval('[data-testid=metrics] tbody tr', (r) => r.map((x) => {
    const [name, value] = x.querySelectorAll('td');
    return { key: name.querySelector('[data-metric]')?.dataset.metric, name: name.textContent, value: value.textContent, clipped: value.scrollWidth > value.clientWidth + 1 };
  }));
  assert.ok(rows.length > 5, `${rows.length} metrics`);
  // One catalogue: every metric's words and unit are the API's (`GET /api/v1/meta`).
  const meta = await (await fetch(`${url}/api/v1/meta`, { headers: auth })).json();
  const catalogue = new Map((meta.metrics || []).map((m) => [m.name, m]));
  assert.ok(catalogue.size >= 30 && catalogue.get('loop_overruns')?.count === true, `the metric catalogue: ${JSON.stringify(meta.metrics)}`);
  for (const r of rows) {
    const m = catalogue.get(r.key);
    assert.ok(m, `${r.key} is in the API's catalogue`);
    assert.equal(r.name, `${m.label}${m.symbol ? ` [${m.symbol}]` : ''}`, `named from the catalogue: ${JSON.stringify(r)}`);
    if (m.count) assert.match(r.value, /^(—|-?\d{1,3}(,\d{3})*)$/, `a count as an integer: ${JSON.stringify(r)}`);
  }
  for (const r of rows) {
    assert.ok(r.key, `each metric keeps its API name: ${JSON.stringify(r)}`);
    assert.ok(!r.name.includes('_'), `a metric named in words, not snake_case: ${JSON.stringify(r)}`);
    assert.ok(r.value.length <= 9 && !r.clipped, `a value read at a glance, not clipped: ${JSON.stringify(r)}`);
    assert.match(r.value, /^(—|0|-?\d{1,3}(,\d{3})*|-?\d+\.\d+|-?\d\.\d\de[+-]\d+)$/, JSON.stringify(r));
    if (/overruns|steps|count/.test(r.key)) assert.match(r.value, /^-?\d{1,3}(,\d{3})*$/, `a count as an integer: ${JSON.stringify(r)}`);
  }
  const order = (meta.metrics || []).map((m) => m.name);
  const known = rows.map((r) => order.indexOf(r.key));
  assert.ok(known.every((i, k) => i >= 0 && (k === 0 || i > known[k - 1])), `the metrics in the catalogue's order: ${rows.map((r) => r.key)}`);
  const over = rows.find((r) => r.key === 'overshoot_pct_max');
  assert.equal(over?.name, 'largest overshoot [%]', JSON.stringify(over));

  step('legends: values to the axis, no exponents; filled swatches in the curve colour');
  const values = await page.$$eval('[data-testid=run-figures] .u-legend .u-series:not(:first-child) .u-value', (v) => v.map((x) => x.textContent));
  assert.ok(values.length >= 8, `${values.length} legend values`);
  for (const v of values) assert.match(v, /^(—|0|-?\d+(\.\d{1,4})?)$/, `legend value to its axis, no exponent, no long tail: ${JSON.stringify(v)}`);
  const markers = await page.$$eval('[data-testid=run-figures] .u-legend .u-series:not(:first-child) .u-marker', (m) => m.map((x) => {
    const cs = getComputedStyle(x);
    return { fill: cs.backgroundColor, line: cs.borderTopColor };
  }));
  assert.ok(markers.length >= 8, `${markers.length} swatches`);
  for (const m of markers) {
    assert.ok(!/rgba\(0, 0, 0, 0\)|transparent/.test(m.fill), `a filled swatch: ${JSON.stringify(m)}`);
    assert.equal(m.fill, m.line, `the swatch is the curve's colour: ${JSON.stringify(m)}`);
  }
  await shot(page, 'glance-run-1440x900-light');
  const wideLabels = await segmentLabels(page);
  labelsFit(wideLabels, '1440 px');

  step('the Live page at 1440×900: all five strip charts on one screen, or fewer and taller');
  const liveId = await submit('live-layout', LIVE, true);
  await page.goto(`${url}/#/live/${liveId}`);
  await page.waitForFunction(() => Number(document.querySelector('[data-testid=live-charts]').dataset.points) > 25, null, { timeout: 60000 * SLACK });
  const boxes = () => page.$$eval('[data-testid=live-charts] .chart', (cs) => cs.filter((c) => !c.hidden).map((c) => {
    const r = c.getBoundingClientRect();
    return { bottom: Math.round(r.bottom), plot: Math.round(c.querySelector('canvas').getBoundingClientRect().height), inner: window.innerHeight };
  }));
  await page.waitForFunction(() => [...document.querySelectorAll('[data-testid=live-charts] .chart')].every((c) => c.getBoundingClientRect().bottom <= window.innerHeight));
  const five = await boxes();
  console.log(`five charts: ${JSON.stringify(five)}`);
  assert.equal(five.length, 5);
  for (const b of five) assert.ok(b.bottom <= b.inner && b.plot >= 120, `each chart on the screen, readable: ${JSON.stringify(five)}`);
  await shot(page, 'glance-live-1440x900-five');
  await page.selectOption('[data-testid=layout]', 'main');
  await page.waitForFunction((h) => {
    const cs = [...document.querySelectorAll('[data-testid=live-charts] .chart')].filter((c) => !c.hidden);
    return cs.length === 3 && cs.every((c) => c.querySelector('canvas').getBoundingClientRect().height > h);
  }, five[0].plot);
  const three = await boxes();
  console.log(`three charts: ${JSON.stringify(three)}`);
  for (const b of three) assert.ok(b.bottom <= b.inner, `each on the screen: ${JSON.stringify(three)}`);
  await shot(page, 'glance-live-1440x900-three');

  step("loop timing past the rig's limits is coloured on Live, never muted grey");
  // The server's [rig.limits] max_late_ms is 1 µs: every real-time loop starts a step later.
  await page.waitForSelector('[data-testid=loop-timing] [data-figure=loop_late_max_us][data-level=alarm]', { timeout: 60000 * SLACK });
  const liveTiming = await page.$eval('[data-testid=loop-timing]', (e) => ({
    text: e.textContent, muted: e.classList.contains('muted'), worst: e.dataset.worst,
    late: (() => { const f = e.querySelector('[data-figure=loop_late_max_us]'); const cs = getComputedStyle(f); return { bg: cs.backgroundColor, fg: cs.color, title: f.title }; })(),
  }));
  console.log(`live loop timing: ${JSON.stringify(liveTiming)}`);
  assert.equal(liveTiming.worst, 'alarm', JSON.stringify(liveTiming));
  assert.ok(!liveTiming.muted, `trouble is not muted: ${JSON.stringify(liveTiming)}`);
  assert.equal(liveTiming.late.bg, 'rgb(198, 40, 40)', `late max in red: ${JSON.stringify(liveTiming)}`);
  assert.match(liveTiming.late.title, /alarm from max_late 1 µs \(the rig's limits\)/, JSON.stringify(liveTiming));
  assert.match(liveTiming.text, /late max [\d,.]+ µs/, JSON.stringify(liveTiming));
  const latestCells = await page.$$eval('[data-testid=latest] td', (c) => c.map((x) => x.textContent));
  for (const v of latestCells) assert.doesNotMatch(v, /^-0(\.0+)?$|e[+-]/, `a latest value at a glance: ${latestCells}`);
  await shot(page, 'glance-live-loop-timing-1440x900');
  await fetch(`${url}/api/v1/runs/${liveId}/cancel`, { method: 'POST', headers: { 'content-type': 'application/json', ...auth }, body: '{}' });

  step("the run detail colours the loop-timing metrics by the same limits");
  const timedId = await submit('loop-timing', TIMED, true);
  for (const until = Date.now() + 120000 * SLACK; ;) {
    const r = await (await fetch(`${url}/api/v1/runs/${timedId}`, { headers: auth })).json();
    if (['done', 'error', 'aborted', 'cancelled', 'interrupted'].includes(r.status)) {
      assert.equal(r.status, 'done', JSON.stringify(r).slice(0, 2000));
      assert.deepEqual(r.loop_limits, { period_us: 1000, max_late_us: 1, max_overruns_in_row: 50, source: 'rig' }, JSON.stringify(r.loop_limits));
      break;
    }
    assert.ok(Date.now() < until, `run ${timedId} never ended: ${r.status}`);
    await page.waitForTimeout(250);
  }
  await page.goto(`${url}/#/runs/${timedId}`);
  await page.waitForSelector('[data-testid=metrics] [data-metric=loop_late_max_us]');
  const loopRows = await page.$$eval('[data-testid=metrics] tbody tr', (r) => r.map((x) => {
    const [name, value] = x.querySelectorAll('td');
    const v = value.querySelector('[data-level]');
    return { key: name.querySelector('[data-metric]')?.dataset.metric, name: name.textContent, value: value.textContent, level: v?.dataset.level, bg: v && getComputedStyle(v).backgroundColor };
  }).filter((x) => /^loop_/.test(x.key)));
  console.log(`run detail loop timing: ${JSON.stringify(loopRows)}`);
  const lateMax = loopRows.find((x) => x.key === 'loop_late_max_us');
  assert.equal(lateMax?.level, 'alarm', JSON.stringify(loopRows));
  assert.equal(lateMax.bg, 'rgb(198, 40, 40)', JSON.stringify(lateMax));
  assert.equal(lateMax.name, 'step start late max [µs]', JSON.stringify(lateMax));
  for (const x of loopRows) {
    const m = catalogue.get(x.key);
    assert.ok(m, `${x.key} is in the API's catalogue`);
    assert.equal(x.name, `${m.label}${m.symbol ? ` [${m.symbol}]` : ''}`, `named from the catalogue: ${JSON.stringify(x)}`);
    if (m.count) assert.match(x.value, /^\d{1,3}(,\d{3})*$/, `a count as an integer: ${JSON.stringify(x)}`);
    // Every figure the limits judge (lateness, jitter, overruns) has a level; the histogram's bins have none.
    if (/^loop_((late|jitter)_(p\d+|max)_us|overruns(_in_row_max)?)$/.test(x.key)) assert.ok(['ok', 'warning', 'alarm'].includes(x.level), `every loop figure judged: ${JSON.stringify(x)}`);
    else assert.equal(x.level, undefined, JSON.stringify(x));
  }
  const overruns = loopRows.find((x) => x.key === 'loop_overruns');
  assert.match(overruns?.value || '', /^\d{1,3}(,\d{3})*$/, `overruns as an integer: ${JSON.stringify(overruns)}`);
  await shot(page, 'glance-run-loop-timing-1440x900');

  step('tabbing through the Scenarios page passes the editor and leaves the script as it was');
  await page.goto(`${url}/#/scenarios`);
  await page.waitForSelector('[data-testid=editor]');
  const before = await page.$eval('[data-testid=editor]', (e) => e.value);
  await page.evaluate(() => document.activeElement && document.activeElement.blur());
  const visited = [];
  for (let i = 0; i < 40; i += 1) {
    await page.keyboard.press('Tab');
    visited.push(await page.evaluate(() => document.activeElement && (document.activeElement.dataset.testid || document.activeElement.getAttribute('aria-label') || document.activeElement.tagName)));
    if (visited.at(-2) === 'editor' && visited.at(-1) !== 'editor') break;
  }
  console.log(`tab order: ${visited.join(' → ')}`);
  const at = visited.indexOf('editor');
  assert.ok(at >= 0, `Tab reaches the editor: ${visited}`);
  assert.notEqual(visited[at + 1], 'editor', `the next Tab leaves it: ${visited}`);
  assert.equal(await page.$eval('[data-testid=editor]', (e) => e.value), before, 'tabbing through never edits the script');
  step('Enter on the editor starts editing: then Tab indents');
  await page.focus('[data-testid=editor]');
  await page.$eval('[data-testid=editor]', (e) => e.setSelectionRange(0, 0));
  await page.keyboard.press('Enter');
  await page.keyboard.press('Tab');
  assert.ok((await page.$eval('[data-testid=editor]', (e) => e.value)).startsWith('    '), 'Tab indents once editing');
  assert.equal(await page.$eval('[data-testid=editor]', (e) => e.value).then((v) => v.slice(4)), before, 'Enter itself adds nothing');
  await page.keyboard.press('Escape');
  await page.keyboard.press('Tab');
  assert.notEqual(await page.evaluate(() => document.activeElement.dataset.testid), 'editor', 'Escape, then Tab leaves');
  await page.context().close();

  step('screenshots: the run detail and Scenarios at 1440×900 and 390×844, light and dark');
  for (const scheme of ['light', 'dark']) {
    for (const [size, viewport] of SIZES) {
      const p = await open(`${scheme} ${size}`, viewport, scheme);
      await p.goto(`${url}/#/runs/${id}`);
      await p.waitForSelector('[data-testid=run-figures][data-ready=true]', { timeout: 120000 * SLACK });
      await shot(p, `glance-run-${size}-${scheme}`);
      if (size === '1440x900') colorsHold(await figureColors(p), scheme);
      if (size === '390x844' && scheme === 'light') {
        const narrow = await segmentLabels(p);
        labelsFit(narrow, '390 px');
        const count = (figs) => figs.reduce((n, f) => n + f.length, 0);
        console.log(`segment labels drawn: ${count(wideLabels)} at 1440 px, ${count(narrow)} at 390 px`);
        assert.ok(count(narrow) < count(wideLabels), 'the phone thins the labels out');
      }
      await p.goto(`${url}/#/scenarios`);
      await p.waitForSelector('[data-testid=editor]');
      await shot(p, `glance-scenarios-${size}-${scheme}`);
      await p.context().close();
    }
  }

  assert.deepEqual(errors, [], `page errors:\n${errors.join('\n')}`);
  console.log('dashboard glance: ok');
} catch (e) {
  if (errors.length) console.log(`page errors:\n${errors.join('\n')}`);
  for (const ctx of browser.contexts()) {
    for (const p of ctx.pages()) {
      const st = await p.evaluate(() => ({ fitLog: window.fitLog, inner: window.innerHeight, points: document.querySelector('[data-testid=live-charts]')?.dataset.points, charts: [...document.querySelectorAll('[data-testid=live-charts] .chart')].map((c) => [c.hidden, Math.round(c.getBoundingClientRect().top), Math.round(c.getBoundingClientRect().bottom)]) })).catch((x) => String(x));
      console.log(`page ${p.url()}: ${JSON.stringify(st)}`);
    }
  }
  throw e;
} finally {
  await browser.close();
}
