// The dashboard with no network beyond 127.0.0.1: every other request is aborted by the browser
// (route interception), so no map tiles load and the page shows its local-metres view (grid,
// scale bar) with the live session on it; every local asset still loads.
import { join } from 'node:path';
import { check, parseArgs, run, screenshotDir, signIn } from './harness.mjs';

const args = parseArgs(process.argv);
const shots = screenshotDir(args.out);

await run(args, async (service, browser) => {
  const operatorKey = await service.createKey('operator', 'ops');
  const deviceKey = await service.createKey('device', 'walker');
  const epochs = service.simulate(11).slice(0, 200);

  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  const blocked = [], localFailures = [], pageErrors = [];
  await context.route('**/*', (route) => {
    const url = new URL(route.request().url());
    if (url.hostname === '127.0.0.1') return route.continue();
    blocked.push(url.href);
    return route.abort('internetdisconnected');
  });
  const page = await context.newPage();
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('requestfailed', (r) => { if (new URL(r.url()).hostname === '127.0.0.1') localFailures.push(r.url()); });
  const sockets = [];
  page.on('websocket', (ws) => sockets.push(ws.url()));

  await signIn(page, service.base, operatorKey);
  await page.waitForFunction(() => document.querySelector('#map-badge').dataset.state === 'local', null, { timeout: 6000 });
  check((await page.textContent('#map-badge')).includes('local metres'), 'the header says the map is in local metres');
  await page.waitForSelector('#overview-map[data-map-mode="local-metres"]');
  check(true, 'the sessions map is the local-metres view');
  await page.waitForFunction(() => document.querySelector('#live-badge').dataset.state === 'live');

  const session = await service.call('POST', '/v1/sessions', deviceKey, {});
  for (let i = 0; i < epochs.length; i += 50) await service.postEpochs(session.id, deviceKey, epochs.slice(i, i + 50));
  await page.locator(`tr[data-session="${session.id}"]`).waitFor({ timeout: 4000 });
  check(true, 'the session appears live with no network beyond 127.0.0.1');
  check(await page.locator('#overview-map canvas.metre-grid').count() === 1, 'the grid canvas is drawn');
  const scale = await page.textContent('#overview-map [data-testid=scale-bar]');
  check(/^\d+(\.\d+)? k?m$/.test(scale.trim()), `the scale bar reads "${scale.trim()}"`);
  check((await page.textContent('#overview-map [data-testid=local-metres-note]')).includes('local metres from'), 'the map names its local origin');
  check(await page.locator('#overview-map .leaflet-tile').count() === 0, 'no map tiles are shown');
  await page.waitForTimeout(400);
  await page.screenshot({ path: join(shots, 'offline-sessions-laptop.png') });

  await page.click(`tr[data-session="${session.id}"]`);
  await page.waitForFunction((n) => Number(document.querySelector('.session-view')?.dataset.points) === n, epochs.length);
  check(await page.locator('#session-map[data-map-mode="local-metres"]').count() === 1, 'the session map is in local metres too');
  await page.locator('#slider').fill('120');
  check((await page.textContent('#slider-label')).startsWith(`epoch 121 / ${epochs.length}`), 'the slider works offline');
  await page.screenshot({ path: join(shots, 'offline-session-laptop.png'), fullPage: true });

  check(blocked.length > 0 && blocked.every((u) => u.startsWith('https://tile.openstreetmap.org/')), `only the tile probe tried to leave 127.0.0.1 (${blocked.length} aborted)`);
  check(sockets.length > 0 && sockets.every((u) => new URL(u).hostname === '127.0.0.1'), `the WebSocket goes to 127.0.0.1 (${sockets.join(', ')})`);
  check(localFailures.length === 0, `every local asset loaded${localFailures.length ? `: ${localFailures.join(', ')}` : ''}`);
  check(pageErrors.length === 0, `no script errors${pageErrors.length ? `: ${pageErrors.join('; ')}` : ''}`);
});
