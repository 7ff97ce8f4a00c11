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

/** What the browser itself logs of a request or a WebSocket the server refused or did not
 *  answer (a restart under the page): the network's doing, not the page's. A WebSocket refused
 *  in its handshake (a wrong path, a bad token) is still an error. */
const transportError = (text) =>
  text.startsWith('Failed to load resource') || /^WebSocket connection to .* failed: Error in connection establishment: net::ERR_CONNECTION_REFUSED$/.test(text);

/** Watches `page` for page errors and console errors (pushed to `errors` under `name`), then
 *  signs in at `url` with `token` and waits for the role to show. */
export async function signIn(page, url, token, name, errors) {
  page.on('pageerror', (e) => errors.push(`${name}: ${e.message}`));
  page.on('console', (m) => { if (m.type() === 'error' && !transportError(m.text())) errors.push(`${name} console: ${m.text()}`); });
  await page.goto(`${url}/#/help`);
  await page.waitForSelector('#login:not([hidden])');
  await page.fill('#login-token', token);
  await page.click('#login-submit');
  await page.waitForSelector('[data-testid=role]');
  return page;
}
