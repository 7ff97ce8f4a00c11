// A tunnel session's report (GET /api/v1/sessions/{id}/report.html) in Debian's headless
// Chromium, driven by playwright-core. tests/it/sessions.rs flies the session and runs this with:
//   REPORT_URL   the report page
//   RUNS         the session's run ids, in order (comma-separated)
//   CONDITIONED  the runs that measured the tunnel's conditions
//   NOTES        the crew's notes, a JSON array of their texts
//   ARTIFACTS    folder for the screenshot and the printed PDF
//   CHROMIUM     the browser (default /usr/bin/chromium)
// It checks: every run's row is shown, in order, and each conditioned run's measured
// conditions; each of those runs' pitch against its prediction is plotted; every figure is drawn (a plotted line with extent in both directions); every
// note is on the page; the browser prints it to PDF; and the page asked for nothing but itself.

import assert from 'node:assert/strict';
import { writeFile } from 'node:fs/promises';
import { join } from 'node:path';
import { launch, screenshots } from './browser.mjs';

const url = process.env.REPORT_URL;
const runs = process.env.RUNS.split(',');
const conditioned = process.env.CONDITIONED.split(',');
const notes = JSON.parse(process.env.NOTES);
const out = process.env.ARTIFACTS;
const shot = screenshots(out);

const browser = await launch();
try {
  const ctx = await browser.newContext({ viewport: { width: 1440, height: 900 } });
  const page = await ctx.newPage();
  const requests = [];
  const errors = [];
  page.on('request', (r) => requests.push(r.url()));
  page.on('pageerror', (e) => errors.push(e.message));
  // A failed load is in `requests` too; the browser's own favicon look-up (not the page's) is
  // only a console line, so such lines are left to that check.
  page.on('console', (m) => { if (m.type() === 'error' && !m.text().startsWith('Failed to load resource')) errors.push(m.text()); });
  const reply = await page.goto(url, { waitUntil: 'networkidle' });
  assert.equal(reply.status(), 200, `the report answers: ${reply.status()}`);

  const rows = await page.$$eval('tr[id^="run-"]', (trs) => trs.map((t) => ({ id: t.id.slice(4), shown: t.getBoundingClientRect().height > 0 })));
  assert.deepEqual(rows.map((r) => r.id), runs, 'every run, in order');
  assert.ok(rows.every((r) => r.shown), `every run's row is shown: ${JSON.stringify(rows)}`);
  const measured = await page.$$eval('tr[id^="conditions-"]', (trs) => trs.map((t) => ({ id: t.id.slice(11), cells: [...t.cells].map((c) => c.textContent) })));
  assert.deepEqual(measured.map((r) => r.id), conditioned, `each measured run's conditions: ${JSON.stringify(measured)}`);
  for (const r of measured) assert.ok(r.cells.some((c) => /^established/.test(c)), `the cavity's state: ${JSON.stringify(r)}`);

  const figures = await page.$$eval('svg', (svgs) => svgs.map((s) => {
    const box = s.getBoundingClientRect();
    const lines = [...s.querySelectorAll('polyline')].map((p) => {
      const b = p.getBBox();
      return { w: b.width, h: b.height, points: (p.getAttribute('points') || '').trim().split(/\s+/).length };
    });
    return { label: s.getAttribute('aria-label'), w: box.width, h: box.height, lines };
  }));
  console.log(`figures: ${JSON.stringify(figures)}`);
  assert.ok(figures.length >= 2 + conditioned.length, `the day's speed and σ and each flown run are plotted: ${figures.length} figures`);
  for (const id of conditioned) {
    const drawn = await page.$$eval(`#figure-${id} svg polyline`, (ps) => ps.filter((p) => { const b = p.getBBox(); return b.width > 10; }).length);
    assert.ok(drawn >= 3, `run ${id}: its pitch, its prediction and the reference drawn (${drawn} curves)`);
  }
  for (const f of figures) {
    assert.ok(f.w > 200 && f.h > 100, `a figure of readable size: ${JSON.stringify(f)}`);
    assert.ok(f.lines.some((l) => l.points >= 3 && l.w > 10 && l.h > 1), `a curve drawn in ${f.label}: ${JSON.stringify(f.lines)}`);
  }

  const text = await page.textContent('body');
  for (const n of notes) assert.ok(text.includes(n), `the note ${JSON.stringify(n)} is in the report`);
  await shot(page, 'session-report-1440x900');
  const pdf = await page.pdf({ format: 'A4', printBackground: true });
  await writeFile(join(out, 'session-report.pdf'), pdf);
  console.log(`printed ${pdf.length} bytes of PDF`);

  assert.deepEqual(requests, [url], 'the page asks for nothing but itself');
  assert.deepEqual(errors, [], `page errors:\n${errors.join('\n')}`);
  console.log('session report: ok');
} finally {
  await browser.close();
}
