// 1,000 live sessions: every one sends epochs while the dashboard is open; the page must list them
// all, receive every live estimate and stay responsive. Prints the figures (longest main-thread
// task, render times, the time a sort click takes to repaint).
import { join } from 'node:path';
import { check, parseArgs, run, screenshotDir, signIn } from './harness.mjs';

const args = parseArgs(process.argv);
const shots = screenshotDir(args.out);
const kSessions = Number(process.env.WIKAF_DASH_SESSIONS || 1000);
const kRounds = 2;

async function pool(items, width, fn) {
  let next = 0;
  await Promise.all(Array.from({ length: width }, async () => {
    while (next < items.length) { const i = next++; await fn(items[i], i); }
  }));
}

// The knowledge base is not what this measures: the pass-through prefilter keeps the service's share small.
await run(args, async (service, browser) => {
  const operatorKey = await service.createKey('operator', 'ops');
  const deviceKey = await service.createKey('device', 'crowd');
  const walk = service.simulate(5).slice(0, kRounds);
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await context.addInitScript(() => {
    window.longTasks = [];
    new PerformanceObserver((list) => { for (const e of list.getEntries()) window.longTasks.push(e.duration), (window.longTaskAt = window.longTaskAt || []).push(Math.round(e.startTime)); })
      .observe({ type: 'longtask', buffered: true });
  });
  const page = await context.newPage();
  await signIn(page, service.base, operatorKey);
  await page.waitForFunction(() => document.querySelector('#live-badge').dataset.state === 'live');

  const t0 = Date.now();
  const ids = [];
  await pool(Array.from({ length: kSessions }, (_, i) => i), 6, async (i) => {
    ids[i] = (await service.call('POST', '/v1/sessions', deviceKey, {})).id;
  });
  // each session walks the same few epochs, shifted onto a 32 x 32 grid 40 m apart
  for (let round = 0; round < kRounds; ++round) {
    await pool(ids, 6, async (id, i) => {
      const e = structuredClone(walk[round]);
      for (const g of e.gnss || []) { g.lat_deg += (Math.floor(i / 32) - 16) * 0.00036; g.lon_deg += ((i % 32) - 16) * 0.00054; }
      await service.postEpochs(id, deviceKey, [e]);
    });
  }
  const postSeconds = (Date.now() - t0) / 1000;
  const expected = kSessions * kRounds;
  await page.waitForFunction((n) => window.wikafStats.live >= n, expected, { timeout: 20000 });
  const liveSeconds = (Date.now() - t0) / 1000;
  await page.waitForFunction((n) => document.querySelector('#count').textContent.startsWith(`${n} sessions`), kSessions, { timeout: 10000 });
  check(true, `the list counts all ${kSessions} sessions and ${expected} live estimates arrived`);
  const rows = await page.locator('#sessions-table tbody tr').count();
  check(rows === 200, `the table shows the first 200 rows (${rows})`);

  await page.waitForTimeout(300);
  await page.screenshot({ path: join(shots, 'many-sessions-laptop.png') });
  // responsiveness: a sort click until the next frame
  const sortMs = await page.evaluate(() => new Promise((resolve) => {
    const t = performance.now();
    document.querySelector('th[data-sort="sigma"]').click();
    requestAnimationFrame(() => setTimeout(() => resolve(performance.now() - t), 0));
  }));
  const filterMs = await page.evaluate((id) => new Promise((resolve) => {
    const input = document.querySelector('#filter');
    const t = performance.now();
    input.value = id;
    input.dispatchEvent(new Event('input'));
    const poll = () => (document.querySelector('#count').textContent.startsWith('1 session') || performance.now() - t > 3000
      ? resolve(performance.now() - t) : requestAnimationFrame(poll));
    requestAnimationFrame(poll);
  }), ids[500]);
  const stats = await page.evaluate(() => ({ ...window.wikafStats, longTasks: window.longTasks }));
  const maxTask = Math.max(0, ...stats.longTasks);
  const sumTask = stats.longTasks.reduce((a, b) => a + b, 0);
  console.log(`figures: ${kSessions} sessions x ${kRounds} epochs posted in ${postSeconds.toFixed(1)} s, all live on the page after ${liveSeconds.toFixed(1)} s;`);
  console.log(`figures: list+map render mean ${(stats.renderMs / stats.renders).toFixed(1)} ms, max ${stats.maxRenderMs.toFixed(1)} ms over ${stats.renders} renders;`);
  console.log(`figures: long tasks: ${stats.longTasks.length}, longest ${maxTask.toFixed(0)} ms, total ${sumTask.toFixed(0)} ms; sort click to repaint ${sortMs.toFixed(0)} ms; filter (300 ms debounce) to repaint ${filterMs.toFixed(0)} ms`);
  check(sortMs < 1000, `a sort click repaints within 1 s (${sortMs.toFixed(0)} ms)`);
  check(filterMs < 1500 && (await page.textContent('#count')).startsWith('1 session'), `filtering 1,000 sessions down to one repaints in ${filterMs.toFixed(0)} ms (up to 300 ms of it the typing debounce)`);
  check(stats.maxRenderMs < 1000, `no render of the list and map takes 1 s (${stats.maxRenderMs.toFixed(0)} ms)`);
}, ['--prefilter', 'pass-through', '--http-threads', '16']);
