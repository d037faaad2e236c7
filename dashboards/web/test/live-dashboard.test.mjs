// Headless-Chromium test of the live dashboard against a RUNNING bench (started by
// daemon/tests/live_browser.rs, which passes LIVE_URL, LIVE_RUN_NAME, LIVE_SCREENSHOT):
// the page loads with its six plots, a run started from the page's own form goes through the
// control API (it appears in GET /status), the plots receive data and their sample count grows,
// a screenshot is saved, and a second, long run is started and then stopped from the page.
// Exit status 0 = pass; the reason of a failure is printed.
import { chromium } from 'playwright-core';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join } from 'node:path';

const url = process.env.LIVE_URL;
const runName = process.env.LIVE_RUN_NAME || `browser-${process.pid}`;
const screenshot = process.env.LIVE_SCREENSHOT || 'live-dashboard.png';
const duration = process.env.LIVE_RUN_S || '3';
const rate = process.env.LIVE_RATE_HZ || '1000';
/** Generous: a loaded 2-core CI host. */
const TIMEOUT_MS = Number(process.env.LIVE_TIMEOUT_MS || 120000);
const executablePath = process.env.CHROMIUM || '/usr/bin/chromium';

if (!url) {
  console.error('LIVE_URL (the daemon API address, e.g. http://127.0.0.1:7878) is required');
  process.exit(2);
}

const log = (...a) => console.log('[live-dashboard]', ...a);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function status() {
  const r = await fetch(`${url}/status`);
  if (!r.ok) throw new Error(`GET /status: ${r.status}`);
  return r.json();
}

/** Polls `check` until it returns a truthy value or the timeout passes. */
async function until(what, check, timeoutMs = TIMEOUT_MS) {
  const end = Date.now() + timeoutMs;
  for (;;) {
    const v = await check();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await sleep(100);
  }
}

const userDataDir = mkdtempSync(join(tmpdir(), 'spoolbench-chromium-'));
// a fresh profile (playwright passes it as --user-data-dir); without the background-networking
// flags Chromium keeps trying to reach Google's services on a closed network
const browser = await chromium.launchPersistentContext(userDataDir, {
  executablePath,
  headless: true,
  viewport: { width: 1400, height: 1100 },
  args: [
    '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync',
  ],
});
let failed = false;
try {
  const page = browser.pages()[0] ?? await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });

  // 1. the page loads with its plots and connects
  await page.goto(`${url}/`, { timeout: TIMEOUT_MS });
  const title = await page.title();
  if (title !== 'spoolbench live') throw new Error(`title ${JSON.stringify(title)}`);
  const plots = await page.locator('#plots .uplot').count();
  if (plots !== 6) throw new Error(`${plots} plots on the page, expected 6`);
  await page.waitForFunction(() => document.getElementById('run-state').dataset.state === 'idle', null, { timeout: TIMEOUT_MS });
  await page.waitForFunction(() => window.spoolbenchLive.connected, null, { timeout: TIMEOUT_MS });
  log(`page loaded: ${plots} plots`);

  // 2. start a run from the page's own controls
  await page.selectOption('#case', '3');
  await page.selectOption('#controller', 'C1-pred');
  await page.fill('#rate_hz', rate);
  await page.fill('#delay_periods', '1');
  await page.fill('#duration_s', duration);
  await page.fill('#name', runName);
  await page.click('#start');
  await page.waitForFunction((n) => {
    const text = document.getElementById('message').textContent;
    return text.startsWith(`started ${n}`) || text.startsWith(`run ${n} ended`);
  }, runName, { timeout: TIMEOUT_MS })
    .catch(async () => { throw new Error(`start: ${await page.textContent('#message')}`); });
  log(await page.textContent('#message'));

  // 3. the run appears in GET /status (in progress, or already ended on a slow host)
  const st = await until('the run in GET /status', async () => {
    const s = await status();
    return (s.current === runName || s.last_result?.name === runName) && s;
  });
  log(`GET /status: state ${st.state}, current ${st.current}`);

  // 4. the plots receive data and the count grows
  const count = () => page.evaluate(() => Number(document.getElementById('sample-count').dataset.count));
  const first = await until('the first live samples', async () => { const n = await count(); return n > 0 && n; });
  const later = await until('more live samples', async () => { const n = await count(); return n > first && n; });
  log(`samples: ${first} then ${later}`);

  // 5. the run ends; its result is in GET /status; screenshot of the whole run
  const done = await until('the end of the run', async () => {
    const s = await status();
    return s.state === 'idle' && s.last_result?.name === runName && s;
  });
  await page.waitForFunction((n) => document.getElementById('message').textContent.includes(`run ${n} ended`), runName, { timeout: TIMEOUT_MS });
  await page.waitForFunction(() => document.getElementById('last-result').textContent !== '–', null, { timeout: TIMEOUT_MS });
  const shown = await page.evaluate(() => {
    const live = window.spoolbenchLive;
    return { samples: live.samples, plotLength: live.plotLength(), lastCycle: live.lastCycle, run: live.run?.name };
  });
  log(`run ended (${done.last_result.end_reason}, ${done.last_result.cycles_logged} cycles logged); page: ${JSON.stringify(shown)}`);
  if (shown.run !== runName) throw new Error(`the page shows run ${shown.run}`);
  if (!(shown.plotLength > 1 && shown.plotLength <= shown.samples)) throw new Error(`plot holds ${shown.plotLength} points of ${shown.samples} samples`);
  // decimated to <= 1 kHz: never more samples than logged cycles, at least one per window
  const cycles = done.last_result.cycles_logged;
  if (shown.samples > cycles) throw new Error(`${shown.samples} samples for ${cycles} cycles`);
  // every plot holds finite values of its first series (the disturbance estimate only if the
  // controller has an observer: its samples are null otherwise)
  const withData = await page.evaluate(() => window.spoolbenchLive.plotsWithData());
  log(`plots with data: ${JSON.stringify(withData)}`);
  for (const p of withData) {
    if (!p.series[0] && !p.title.startsWith('Disturbance')) throw new Error(`plot "${p.title}" has no data`);
  }
  mkdirSync(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: true });
  log(`screenshot: ${screenshot}`);

  // 6. a long run started and stopped from the page's controls ends as "stopped"
  const stopName = `${runName}-stop`;
  await page.fill('#duration_s', '600');
  await page.fill('#name', stopName);
  await page.click('#start');
  await page.waitForFunction((n) => document.getElementById('message').textContent.startsWith(`started ${n}`), stopName, { timeout: TIMEOUT_MS })
    .catch(async () => { throw new Error(`start: ${await page.textContent('#message')}`); });
  await until(`run ${stopName} in GET /status`, async () => (await status()).current === stopName);
  await until('samples of the long run', async () => {
    const live = await page.evaluate(() => ({ run: window.spoolbenchLive.run?.name, n: window.spoolbenchLive.samples }));
    return live.run === stopName && live.n > 0;
  });
  await page.click('#stop');
  // the API's answer ("stopping ...") or, on a fast host, already the end of the run
  await page.waitForFunction((n) => {
    const text = document.getElementById('message').textContent;
    return text.startsWith(`stopping ${n}`) || text.startsWith(`run ${n} ended`);
  }, stopName, { timeout: TIMEOUT_MS })
    .catch(async () => { throw new Error(`stop: ${await page.textContent('#message')}`); });
  const stopped = await until(`the end of ${stopName}`, async () => {
    const s = await status();
    return s.state === 'idle' && s.last_result?.name === stopName && s.last_result;
  });
  log(`stopped from the page: ${stopped.name} (${stopped.end_reason}, ${stopped.cycles_logged} cycles)`);
  if (!stopped.end_reason.startsWith('stopped')) throw new Error(`end reason ${stopped.end_reason}`);
  if (errors.length) throw new Error(`page errors: ${errors.join('; ')}`);
} catch (e) {
  failed = true;
  console.error('[live-dashboard] FAILED:', e.message);
  try {
    const pages = browser.pages();
    if (pages[0]) await pages[0].screenshot({ path: screenshot.replace(/\.png$/, '-failed.png'), fullPage: true });
  } catch { /* the failure itself is what matters */ }
} finally {
  await browser.close();
  rmSync(userDataDir, { recursive: true, force: true });
}
process.exit(failed ? 1 : 0);
