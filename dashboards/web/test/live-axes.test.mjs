// Headless-Chromium test of the live page on a run of two axes (started by
// daemon/tests/live_page_axes.rs, which serves the page and feeds the daemon's live hub a run
// of axes `hp` and `lp`; it passes LIVE_PAGE_URL and LIVE_SCREENSHOT): the page names the
// run's axes, every per-axis plot has one named series per axis in its legend, and each
// axis's series holds that axis's own values (the harness gives axis 1 other values than
// axis 0's). Exit status 0 = pass; the reason of a failure is printed.
import { chromium } from 'playwright-core';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join } from 'node:path';

const url = process.env.LIVE_PAGE_URL;
const screenshot = process.env.LIVE_SCREENSHOT || 'live-dashboard-two-axes.png';
const TIMEOUT_MS = Number(process.env.LIVE_TIMEOUT_MS || 120000);
const executablePath = process.env.CHROMIUM || '/usr/bin/chromium';
if (!url) {
  console.error('LIVE_PAGE_URL (the page the harness serves) is required');
  process.exit(2);
}
const log = (...a) => console.log('[live-axes]', ...a);

const userDataDir = mkdtempSync(join(tmpdir(), 'spoolbench-chromium-'));
const browser = await chromium.launchPersistentContext(userDataDir, {
  executablePath,
  headless: true,
  viewport: { width: 1400, height: 900 },
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
let failed = null;
try {
  const page = browser.pages()[0] || await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(url, { timeout: TIMEOUT_MS });
  // enough of both axes' samples on the plots
  await page.waitForFunction(() => {
    const live = window.spoolbenchLive;
    return live && live.axisSamples.length === 2 && live.axisSamples[1] > 200;
  }, null, { timeout: TIMEOUT_MS });
  const shown = await page.evaluate(() => {
    const live = window.spoolbenchLive;
    return {
      axes: live.axes(),
      axisSamples: live.axisSamples,
      series: live.plotSeries(),
      withData: live.plotsWithData(),
      runName: document.getElementById('run-name').textContent,
      plots: document.querySelectorAll('#plots .uplot').length,
    };
  });
  log(JSON.stringify(shown));
  if (JSON.stringify(shown.axes) !== '["hp","lp"]') throw new Error(`axes ${shown.axes}`);
  if (!shown.runName.includes('axes hp + lp')) throw new Error(`run name "${shown.runName}"`);
  if (shown.plots !== 6) throw new Error(`${shown.plots} plots, expected 6`);
  const labels = (title) => shown.series.find((p) => p.title.startsWith(title))?.labels || [];
  for (const [title, quantity] of [
    ['Reference vs position', 'position, mm'], ['Reference vs position', 'reference, mm'],
    ['Tracking error', 'error, µm'], ['Disturbance', 'x̂4, m/s³'], ['Pilot command', 'command, V'],
  ]) {
    for (const axis of ['hp', 'lp']) {
      if (!labels(title).includes(`${axis} ${quantity}`)) {
        throw new Error(`plot "${title}" has no series "${axis} ${quantity}": ${labels(title)}`);
      }
    }
  }
  // every series of every plot holds finite values: both axes' samples reached their columns
  for (const p of shown.withData) {
    if (!p.series.every(Boolean)) throw new Error(`plot "${p.title}" has an empty series: ${p.series}`);
  }
  // axis 1's pilot column is its own (the harness: axis 0 +1 V, axis 1 -1 V)
  const pilots = await page.evaluate(() => {
    const live = window.spoolbenchLive;
    return live.pilotRange();
  });
  log(`pilot ranges per axis: ${JSON.stringify(pilots)}`);
  if (!(pilots[0][0] > 0 && pilots[1][1] < 0)) throw new Error(`pilot columns mixed: ${JSON.stringify(pilots)}`);
  if (errors.length) throw new Error(`page errors: ${errors.join('; ')}`);
  mkdirSync(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: true });
  log(`screenshot: ${screenshot}`);
} catch (e) {
  failed = e;
} finally {
  await browser.close();
  rmSync(userDataDir, { recursive: true, force: true });
}
if (failed) {
  console.error(`FAILED: ${failed.message}`);
  process.exit(1);
}
log('passed');
