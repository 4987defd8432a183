// Browser end-to-end check of hbeamd's web page: Debian's chromium, headless, driven by playwright-core
// (no browser download). Opens the page, waits (bounded) until the robots move and a plate turns done,
// checks that nothing on the page threw, and saves a screenshot.
//
//   node e2e.mjs URL SCREENSHOT.png [TIMEOUT_SECONDS=120]
//
// Environment: HBEAM_CHROMIUM overrides the browser path (default /usr/bin/chromium).
// Exit status 0 when every check passed; 1 with the reason otherwise; 2 on bad arguments.
import { chromium } from 'playwright-core';
import { mkdirSync } from 'node:fs';
import { dirname } from 'node:path';

const [url, screenshot, timeoutArg] = process.argv.slice(2);
if (!url || !screenshot) {
  console.error('usage: node e2e.mjs URL SCREENSHOT.png [TIMEOUT_SECONDS]');
  process.exit(2);
}
const timeoutS = Number(timeoutArg ?? 120);
if (!(timeoutS > 0)) {
  console.error(`e2e: bad timeout '${timeoutArg}' (seconds > 0)`);
  process.exit(2);
}
const executablePath = process.env.HBEAM_CHROMIUM || '/usr/bin/chromium';
const deadline = Date.now() + timeoutS * 1000;
const left = () => Math.max(1000, deadline - Date.now());

const checks = [];
const pageErrors = [];
let browser;
let failed = null;

function check(name, ok, detail = '') {
  checks.push({ name, ok, detail });
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${name}${detail ? ': ' + detail : ''}`);
  if (!ok && !failed) failed = name;
}

try {
  browser = await chromium.launch({
    executablePath,
    headless: true,
    timeout: 30000,
    // Root in CI containers: chromium's sandbox needs user namespaces it may not have.
    args: ['--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage'],
  });
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(`console: ${m.text()}`); });

  await page.goto(url, { waitUntil: 'load', timeout: left() });
  check('page loads', true, await page.title());

  await page.waitForFunction(() => window.hbeamTwin && window.hbeamTwin.connected, null, { timeout: left() });
  check('WebSocket connected', true);

  const layout = await page.waitForFunction(() => window.hbeamTwin.plates.length || false, null, { timeout: left() })
    .then((h) => h.jsonValue()).catch(() => 0);
  check('job layout known (status.job.plates)', layout > 0, `${layout} plates`);

  // The robots' positions when first seen, then wait until some robot has moved.
  await page.waitForFunction(() => [...window.hbeamTwin.robots.values()].some((r) => r.y != null), null,
    { timeout: left() });
  const start = await page.evaluate(() => [...window.hbeamTwin.robots.entries()].map(([n, r]) => [n, r.y]));
  const moved = await page.waitForFunction((s) => {
    const now = window.hbeamTwin.robots;
    const moved = s.filter(([n, y]) => now.get(n) && now.get(n).y != null && Math.abs(now.get(n).y - y) > 0.05)
      .map(([n]) => n);
    return moved.length ? moved : false;
  }, start, { timeout: left() }).then((h) => h.jsonValue()).catch(() => []);
  check('robots move', moved.length > 0, moved.length ? `moved: ${moved.join(', ')}` : 'no robot moved');

  const done = await page.waitForFunction(() => Number(document.body.dataset.platesDone || 0) >= 1, null,
    { timeout: left() }).then(() => true).catch(() => false);
  check('a plate turns done', done,
    done ? `${await page.evaluate(() => document.body.dataset.platesDone)} done` : 'no plate done in time');


  mkdirSync(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: true });
  check('screenshot saved', true, screenshot);
  check('no errors on the page', pageErrors.length === 0, pageErrors.slice(0, 5).join(' | '));
} catch (e) {
  check('run', false, String(e && e.message ? e.message.split('\n')[0] : e));
} finally {
  if (browser) await browser.close().catch(() => {});
}
const passed = checks.filter((c) => c.ok).length;
console.log(`e2e: ${passed} passed, ${checks.length - passed} failed`);
process.exit(failed ? 1 : 0);
