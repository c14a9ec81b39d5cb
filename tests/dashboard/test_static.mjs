// Static serving of the dashboard by `wikaf serve` (no browser): content types, index.html, the
// redirect, the generated config.json with the WebSocket port, and no way out of the folder;
// `--dashboard-dir off` turns it off.
import { mkdirSync, symlinkSync, writeFileSync } from 'node:fs';
import http from 'node:http';
import { join } from 'node:path';
import { check, parseArgs, Service } from './harness.mjs';

const args = parseArgs(process.argv);

/** One GET with the path sent exactly as given (no URL normalisation). */
function rawGet(port, path) {
  return new Promise((resolve, reject) => {
    const req = http.request({ host: '127.0.0.1', port, path, method: 'GET' }, (res) => {
      let body = '';
      res.on('data', (d) => { body += d; });
      res.on('end', () => resolve({ status: res.statusCode, type: res.headers['content-type'] || '', location: res.headers.location, body }));
    });
    req.on('error', reject);
    req.end();
  });
}

let failed = false;
for (const mode of ['built', 'folder', 'off']) {
  const service = new Service(args.wikaf);
  try {
    if (mode === 'folder') {
      // --dashboard-dir with a folder holding a link that leads out of it
      const dir = join(service.dir, 'dash');
      mkdirSync(join(dir, 'sub'), { recursive: true });
      writeFileSync(join(dir, 'index.html'), '<!doctype html><title>custom</title>');
      writeFileSync(join(dir, 'sub', 'index.html'), 'sub');
      writeFileSync(join(service.dir, 'secret.txt'), 'secret outside the folder');
      symlinkSync(join(service.dir, 'secret.txt'), join(dir, 'leak.txt'));
      await service.start(['--dashboard-dir', dir]);
      const index = await rawGet(service.port, '/dashboard/');
      check(index.status === 200 && index.body.includes('custom'), '--dashboard-dir serves the given folder');
      const sub = await rawGet(service.port, '/dashboard/sub/');
      check(sub.status === 200 && sub.body === 'sub', 'a sub-folder gives its index.html');
      const leak = await rawGet(service.port, '/dashboard/leak.txt');
      check(leak.status === 404 && !leak.body.includes('secret'), `a link leading out of the folder is refused (${leak.status})`);
      continue;
    }
    await service.start(mode === 'off' ? ['--dashboard-dir', 'off'] : []);
    const port = service.port;
    if (mode === 'off') {
      const r = await rawGet(port, '/dashboard/');
      check(r.status === 404, `--dashboard-dir off: /dashboard/ is 404 (${r.status})`);
      check(/dashboard_off/.test(service.stderr), 'the log says the dashboard is off');
      continue;
    }
    const index = await rawGet(port, '/dashboard/');
    check(index.status === 200 && index.type.startsWith('text/html') && index.body.includes('WiKaF dashboard'), 'GET /dashboard/ is index.html');
    const redirect = await rawGet(port, '/dashboard');
    check(redirect.status === 301 && redirect.location === '/dashboard/', 'GET /dashboard redirects to /dashboard/');
    for (const [path, type] of [['/dashboard/app.js', 'text/javascript'], ['/dashboard/app.css', 'text/css'],
      ['/dashboard/vendor/leaflet/leaflet-src.esm.js', 'text/javascript'], ['/dashboard/vendor/leaflet/images/layers.png', 'image/png'],
      ['/dashboard/index.html', 'text/html']]) {
      const r = await rawGet(port, path);
      check(r.status === 200 && r.type.startsWith(type), `${path} is ${type} (${r.status} ${r.type})`);
    }
    const config = await rawGet(port, '/dashboard/config.json');
    check(config.status === 200 && JSON.parse(config.body).ws_port === service.wsPort, `config.json gives the WebSocket port ${service.wsPort}`);
    for (const path of ['/dashboard/../../../../etc/passwd', '/dashboard/%2e%2e/%2e%2e/%2e%2e/etc/passwd', '/dashboard/..%2f..%2f..%2fetc/passwd',
      '/dashboard/vendor/../../server/wikaf', '/dashboard/vendor/../index.html', '/dashboard/.hidden', '/dashboard/nope.js', '/dashboard/vendor/leaflet/..%5c..%5cindex.html']) {
      const r = await rawGet(port, path);
      check(r.status === 404 || r.status === 400, `${path} is refused (${r.status})`);
      check(!r.body.includes('root:') && !r.body.includes('WiKaF dashboard'), `${path} gives nothing away`);
    }
    const api = await rawGet(port, '/v1/sessions');
    check(api.status === 401, 'the API beside it still wants a key');
  } catch (e) {
    console.error(`FAILED: ${e.stack || e}\n${service.stderr.slice(-2000)}`);
    failed = true;
  } finally {
    await service.stop();
  }
}
if (failed) process.exitCode = 1;
