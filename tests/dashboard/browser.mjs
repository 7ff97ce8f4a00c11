// What the dashboard's browser scripts (e2e.mjs, live.mjs) share: Debian's headless Chromium
// launched for the closed network, and full-page screenshots into the artifacts folder.

import { chromium } from 'playwright-core';
import { join } from 'node:path';

/** Chromium from CHROMIUM (default /usr/bin/chromium): no background connections, no
 *  component updates, no sync. */
export const launch = () => chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync', '--disable-dev-shm-usage'],
});

/** A full-page screenshot of `page` as `out/NAME.png`, its path printed. */
export const screenshots = (out) => async (page, name) => {
  const path = join(out, `${name}.png`);
  await page.screenshot({ path, fullPage: true });
  console.log(`screenshot ${path}`);
};
