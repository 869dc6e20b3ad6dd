// The viewer page (web/) in headless Chromium against a real `mipcast serve phantom:96`.
// Run by tests/browser/run.sh (ctest Browser.Viewer). Environment: MIPCAST_EXE (the mipcast binary, required),
// CHROMIUM (default /usr/bin/chromium), MIPCAST_BROWSER_OUT (where the screenshot goes, default: the cwd).
import assert from 'node:assert/strict';
import {execFileSync, spawn} from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import {after, before, describe, it} from 'node:test';
import puppeteer from 'puppeteer-core';

const exe = process.env.MIPCAST_EXE;
const out = process.env.MIPCAST_BROWSER_OUT || process.cwd();
const INPUT = 'phantom:96';
let server, browser, page, base, origin;
const external = [];  // requests to anything but the server
// Render requests (HTTP or WebSocket messages) and WebSocket messages received, as the network sees them.
const net = {renders: 0, frames: 0};
const sockets = [];        // the URLs of the WebSockets the page opened

// ---- helpers -----------------------------------------------------------------------------------------------

function startServer(ports = ['--port', '0']) {
  return new Promise((resolve, reject) => {
    const p = spawn(exe, ['serve', INPUT, ...ports], {stdio: ['ignore', 'pipe', 'pipe']});
    let text = '', err = '';
    const timer = setTimeout(() => reject(new Error(`no URL from mipcast serve within 60 s: ${text}${err}`)), 60000);
    p.stdout.on('data', (d) => {
      text += d;
      const m = /mipcast serve: (http:\/\/\S+\/)/.exec(text);
      if (m) {
        clearTimeout(timer);
        resolve({proc: p, url: m[1]});
      }
    });
    p.stderr.on('data', (d) => (err += d));
    p.on('exit', (code) => reject(new Error(`mipcast serve exited (${code}): ${err}`)));
  });
}

// On the page `p` (default: the test's page).
const viewer = (expr, p = page) => p.evaluate(`window.mipcastViewer.${expr}`);
const settle = (p = page) =>
    p.waitForFunction('window.mipcastViewer && window.mipcastViewer.settled', {timeout: 30000});
async function get(url) {
  const res = await fetch(new URL(url, base));
  return {status: res.status, headers: res.headers, body: Buffer.from(await res.arrayBuffer())};
}
async function shownBytes(p = page) {
  return Buffer.from(await viewer('shownBytes()', p), 'base64');
}
const params = (query) => Object.fromEntries(new URLSearchParams(query));

// A .npy file (version 1, 2-D, little-endian 16-bit) as {h, w, at(c, r)}.
function parseNpy(buf) {
  assert.equal(buf.subarray(0, 6).toString('latin1'), '\x93NUMPY');
  const hlen = buf.readUInt16LE(8);
  const header = buf.subarray(10, 10 + hlen).toString('latin1');
  const descr = /'descr':\s*'([<|]?[iu]2)'/.exec(header)[1];
  const [h, w] = /'shape':\s*\((\d+),\s*(\d+)\)/.exec(header).slice(1).map(Number);
  const data = buf.subarray(10 + hlen);
  assert.equal(data.length, 2 * w * h, 'npy data size');
  const read = descr.endsWith('i2') ? (o) => data.readInt16LE(o) : (o) => data.readUInt16LE(o);
  return {w, h, at: (c, r) => read(2 * (r * w + c))};
}

// Presses `button` (selector) and waits for the page to settle on the new view.
async function click(selector) {
  await page.click(selector);
  await settle();
}

async function viewBox(p = page) {
  const b = await (await p.$('#view')).boundingBox();
  return {...b, cx: b.x + b.width / 2, cy: b.y + b.height / 2};
}

// A fast drag of 150 pointer moves on page `p` and its checks common to both transports; the requests sent.
// `counter.renders`: the render requests the network saw (HTTP requests or WebSocket messages).
async function drag(p, transport, counter, countNetwork = true) {
  const call = (expr) => viewer(expr, p);
  const before = await call('view');
  const bytes0 = await shownBytes(p);
  const sent0 = await call('requests'), renders0 = counter.renders;
  const {cx, cy} = await viewBox(p);
  const moves = 150;
  await p.evaluate(() => {
    window.moveTimes = [];
    document.getElementById('view').addEventListener('pointermove', () => moveTimes.push(performance.now()));
  });
  await p.mouse.move(cx + 150, cy);
  await p.mouse.down();
  for (let i = 1; i <= moves; i++) await p.mouse.move(cx + 150 - 2 * i, cy + (i % 2));
  const during = (await call('sent')).slice(sent0);
  const moveTimes = await p.evaluate('moveTimes');
  await p.mouse.up();
  await settle(p);
  const sent = (await call('sent')).slice(sent0);
  const view = await call('view');
  console.log(
      `drag (${transport}): ${moves} moves, ${during.length} requests while moving, ${sent.length} in all, ` +
      `${sent.filter((s) => s.net !== undefined).length} answered, fps ${(await call('fps')).toFixed(1)}, ` +
      `request to image ms ${during.map((s) => `${Math.round(s.net)}/${Math.round(s.ms)}`).join(' ')}`);
  assert.ok(view.azimuth > before.azimuth + 100, `azimuth turned: ${view.azimuth}`);
  // The page's count is exact; the network's events arrive in no set order, so the network is checked for
  // requests the page did not count.
  if (countNetwork)
    assert.equal(counter.renders - renders0, (await call('requests')) - sent0, 'network: only the page\'s requests');
  // JPEG while moving; a PNG only after the pointer paused 150 ms (a loaded machine can stall a move).
  const paused = (t) => !moveTimes.some((m) => m < t && m > t - 150);
  const png = during.filter((s) => s.format !== 'jpeg');
  assert.ok(png.every((s) => paused(s.t)), `jpeg while moving: ${during.map((s) => s.format)}`);
  assert.ok(png.length <= during.length / 4, 'mostly jpeg');
  // Each request is the newest view when sent: azimuths only grow during a one-way drag.
  const az = sent.map((s) => Number(params(s.query).azimuth));
  assert.ok(az.every((a, i) => i === 0 || a >= az[i - 1]), `azimuths in order: ${az}`);
  const last = sent[sent.length - 1];
  assert.equal(last.format, 'png', 'lossless at rest');
  assert.equal(last.query, await call('query'), 'the last request is the newest view');
  assert.equal((await call('shown')).format, 'png');
  assert.ok(!bytes0.equals(await shownBytes(p)), 'the image changed');
  return {sent, during};
}

// The PNG shown on page `p` is byte for byte what `mipcast render` writes with the same options.
async function sameAsRenderCommand(p) {
  const shown = await viewer('shown', p);
  const file = path.join(out, 'viewer-cli.png');
  const opts = Object.entries(params(shown.query)).map(([k, v]) => `--${k}=${v}`);
  execFileSync(exe, ['render', INPUT, ...opts, '-o', file, '-q'], {stdio: 'pipe'});
  assert.ok(fs.readFileSync(file).equals(await shownBytes(p)), `page PNG = mipcast render ${opts.join(' ')}`);
}

// ---- setup -------------------------------------------------------------------------------------------------

before(async () => {
  assert.ok(exe, 'MIPCAST_EXE must name the mipcast binary');
  fs.mkdirSync(out, {recursive: true});
  ({proc: server, url: base} = await startServer());
  origin = new URL(base).origin;
  const args = [
    '--disable-gpu', '--no-first-run', '--disable-background-networking', '--disable-component-update',
    '--disable-sync', '--disable-quic', '--disable-extensions'
  ];
  if (process.getuid && process.getuid() === 0) args.push('--no-sandbox');
  browser = await puppeteer.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args,
    userDataDir: fs.mkdtempSync(path.join(os.tmpdir(), 'mipcast-chromium-')),
  });
  page = await browser.newPage();
  await page.setViewport({width: 1200, height: 800, deviceScaleFactor: 1});
  // Every request the page makes, watched (not paused, which would slow each frame): only the server's origin.
  page.on('request', (req) => {
    const u = req.url();
    if (u.startsWith('data:') || u.startsWith('blob:')) return;
    if (new URL(u).origin !== origin)
      external.push(u);
    else if (new URL(u).pathname === '/api/render')
      net.renders++;
  });
  // WebSocket messages are not requests: Chromium's DevTools protocol reports them.
  const cdp = await page.target().createCDPSession();
  await cdp.send('Network.enable');
  cdp.on('Network.webSocketCreated', (e) => sockets.push(e.url));
  cdp.on('Network.webSocketFrameSent', (e) => /(^|&)azimuth=/.test(e.response.payloadData) && net.renders++);
  cdp.on('Network.webSocketFrameReceived', () => net.frames++);
  page.on('pageerror', (e) => console.error('page error:', e.message));
  await page.goto(base, {waitUntil: 'load'});
  await settle();
});

after(async () => {
  if (browser) await browser.close();
  if (server) server.kill('SIGTERM');
});

// ---- tests -------------------------------------------------------------------------------------------------

describe('viewer', () => {
  it('shows the image /api/render answers for the same view', async () => {
    const shown = await viewer('shown');
    assert.equal(shown.format, 'png');
    const box = await viewBox();
    assert.deepEqual(shown.size, [Math.round(box.width), Math.round(box.height)], 'image size = element size');
    const fresh = await get(`/api/render?${shown.query}&format=png`);
    assert.equal(fresh.status, 200);
    assert.ok(fresh.body.equals(await shownBytes()), 'page image bytes = /api/render bytes');
    // What the canvas displays decodes to the same pixels.
    const same = await page.evaluate(async (url) => {
      const shown = document.getElementById('image');
      const ref = await createImageBitmap(await (await fetch(url)).blob(), {colorSpaceConversion: 'none'});
      const pixels = (src) => {
        const c = new OffscreenCanvas(ref.width, ref.height);
        const g = c.getContext('2d');
        g.drawImage(src, 0, 0);
        return g.getImageData(0, 0, ref.width, ref.height).data;
      };
      const [a, b] = [pixels(shown), pixels(ref)];
      return shown.width === ref.width && shown.height === ref.height && a.every((v, i) => v === b[i]);
    }, `/api/render?${shown.query}&format=png`);
    assert.ok(same, 'displayed pixels = /api/render pixels');
    const info = await viewer('info');
    assert.deepEqual(info.dims, [96, 96, 96]);
    assert.match(await page.$eval('#input', (e) => e.textContent), /phantom:96/);
  });

  it('coalesces a fast drag over the WebSocket: one render at a time, newest view last, lossless at rest',
     async () => {
       const {sent, during} = await drag(page, 'websocket', net);
       // Every message is a newer view (at most one per move); the server renders one at a time, the newest
       // first, so the frames it answered took no more render time than the drag's wall time.
       const answered = sent.filter((s) => s.net !== undefined);
       assert.ok(sent.length <= 150 + 2, `messages ${sent.length} for 150 moves`);
       assert.ok(answered.length >= 2, `frames ${answered.length}`);
       const rendering = answered.reduce((a, s) => a + s.renderMs, 0);
       const wall = answered[answered.length - 1].t + answered[answered.length - 1].net - sent[0].t;
       assert.ok(rendering <= wall + 1, `render ms ${rendering.toFixed(1)} in ${wall.toFixed(1)} ms`);
       const keys = sent.map((s) => `${s.query}&${s.format}`);
       assert.ok(keys.every((k, i) => i === 0 || k !== keys[i - 1]), 'each message a new view');
       assert.ok(during.every((s) => s.via === 'websocket'), `over the WebSocket: ${during.map((s) => s.via)}`);
       // Every WebSocket message the network delivered reached the page (its events may come a little later).
       for (let i = 0; i < 20 && net.frames !== (await viewer('replies')); i++) await new Promise((r) => setTimeout(r, 50));
       assert.equal(net.frames, await viewer('replies'), 'network: every frame received reached the page');
     });

  it('coalesces a fast drag over HTTP: few requests, one in flight, newest view last, lossless at rest',
     async () => {
       const other = await browser.newPage();
       const counted = {renders: 0};
       try {
         other.on('request', (req) => new URL(req.url()).pathname === '/api/render' && counted.renders++);
         await other.setViewport({width: 1200, height: 800, deviceScaleFactor: 1});
         // Full-resolution moving frames (budget=0), which take longer than the moves come: reduced ones may not.
         await other.goto(`${base}?transport=http&budget=0`, {waitUntil: 'load'});
         await settle(other);
         assert.equal(await viewer('socketOpen', other), false);
         const {sent} = await drag(other, 'http', counted);
         // Fewer requests than moves (how many fewer depends on how fast this machine renders), and each request
         // left only once the one before had its answer (the page decodes an image while the next is rendered).
         assert.ok(sent.length >= 2 && sent.length <= 150 * 0.85, `requests ${sent.length} for 150 moves`);
         const answered = sent.filter((s) => s.net !== undefined);
         assert.ok(answered.every((s, i) => i === 0 || s.t >= answered[i - 1].t + answered[i - 1].net - 0.5),
                   'each request after the answer of the one before');
         assert.equal(await viewer('maxInFlight', other), 1, 'page: at most one render in flight');
         assert.ok(sent.every((s) => s.via === 'http'), `via ${sent.map((s) => s.via)}`);
         const shown = await viewer('shown', other);
         assert.ok((await shownBytes(other)).equals((await get(`/api/render?${shown.query}&format=png`)).body),
                   'page PNG = /api/render');
       } finally {
         await other.close();
       }
     });

  it('at rest equals `mipcast render` with the same options', async () => {
    await sameAsRenderCommand(page);
  });

  it('a fast drag with reduced moving frames ends on the exact full-resolution image', async () => {
    // A budget no frame meets: the server renders moving frames at 1/2 and 1/4 of the pixels per axis.
    const other = await browser.newPage();
    try {
      await other.setViewport({width: 1200, height: 800, deviceScaleFactor: 1});
      await other.goto(`${base}?budget=0.0001&debug=1`, {waitUntil: 'load'});
      await settle(other);
      await other.waitForFunction('mipcastViewer.socketOpen', {timeout: 10000});
      const {during} = await drag(other, 'websocket, reduced', {renders: 0}, false);
      const full = (await viewer('shown', other)).size.join('x');
      const sizes = [...new Set(during.filter((s) => s.size).map((s) => s.size))];
      assert.ok(sizes.length >= 1 && sizes.every((z) => z !== full), `moving frames reduced: ${sizes} (view ${full})`);
      // Each painted frame's stages, from the server's times and the page's; the readout shows them with ?debug=1.
      const names = ['input', 'network', 'wait', 'render', 'encode', 'hold', 'decode', 'paint', 'total'];
      const stages = await other.evaluate((d) => window.mipcastViewer.stages(d), during);
      assert.ok(stages.length >= 1, 'stages of the painted frames');
      for (const st of stages) {
        assert.deepEqual(Object.keys(st).sort(), [...names].sort(), JSON.stringify(st));
        for (const k of names) assert.ok(Number.isFinite(st[k]) && st[k] >= -1, `${k}: ${JSON.stringify(st)}`);
        const parts = names.slice(0, -1).reduce((a, k) => a + st[k], 0);
        assert.ok(Math.abs(parts - st.total) < 1, `the stages add up to the total: ${JSON.stringify(st)}`);
      }
      const readout = await other.$eval('#overlay-tl', (e) => e.textContent);
      for (const k of names) assert.match(readout, new RegExp(`\\n${k} +-?[0-9.]+ · p90 +-?[0-9.]+ ms`), readout);
      await sameAsRenderCommand(other);
    } finally {
      await other.close();
    }
  });

  it('wheel zooms', async () => {
    const z0 = (await viewer('view')).zoom;
    const box = await viewBox();
    await page.mouse.move(box.cx, box.cy);
    await page.mouse.wheel({deltaY: -300});
    await settle();
    const z1 = (await viewer('view')).zoom;
    assert.ok(z1 > z0 * 1.5, `zoom in: ${z0} -> ${z1}`);
    assert.equal(Number(params((await viewer('shown')).query).zoom).toPrecision(4), z1.toPrecision(4));
    await page.mouse.wheel({deltaY: 300});
    await settle();
    assert.ok(Math.abs((await viewer('view')).zoom - z0) < 1e-3 * z0, 'zoom back out');
  });

  it('shift-drag and right-drag change the window', async () => {
    const w0 = (await viewer('shown')).window;
    assert.equal(w0.length, 2, 'X-Window header read');
    const box = await viewBox();
    await page.keyboard.down('Shift');
    await page.mouse.move(box.cx, box.cy);
    await page.mouse.down();
    for (let i = 1; i <= 20; i++) await page.mouse.move(box.cx + 5 * i, box.cy + 3 * i);
    await page.mouse.up();
    await page.keyboard.up('Shift');
    await settle();
    const v = await viewer('view');
    assert.ok(v.window.width > w0[1] * 1.5, `wider: ${w0[1]} -> ${v.window.width}`);
    assert.ok(v.window.center > w0[0], `higher centre: ${w0[0]} -> ${v.window.center}`);
    assert.equal(v.azimuth, (await viewer('view')).azimuth);
    const shown = await viewer('shown');
    assert.equal(params(shown.query).window, `${v.window.center},${v.window.width}`);
    assert.deepEqual(shown.window, [v.window.center, v.window.width], 'X-Window = the window asked');
    // Right button: narrower (drag left).
    await page.mouse.move(box.cx, box.cy);
    await page.mouse.down({button: 'right'});
    for (let i = 1; i <= 10; i++) await page.mouse.move(box.cx - 8 * i, box.cy);
    await page.mouse.up({button: 'right'});
    await settle();
    assert.ok((await viewer('view')).window.width < v.window.width, 'right-drag left narrows');
  });

  it('window presets and auto', async () => {
    await click('#presets [data-window=angio]');
    assert.equal(params((await viewer('shown')).query).preset, 'angio');
    assert.deepEqual((await viewer('shown')).window, [300, 600]);
    assert.equal(await page.$eval('#presets [data-window=angio]', (b) => b.getAttribute('aria-pressed')), 'true');
    await click('#presets [data-window=auto]');
    const q = params((await viewer('shown')).query);
    assert.ok(!('window' in q) && !('preset' in q), 'auto: no window parameter');
  });

  it('mode buttons change the mode of the next request', async () => {
    for (const mode of ['minip', 'aip', 'mip']) {
      const n = await viewer('requests');
      await click(`#modes [data-mode=${mode}]`);
      const next = (await viewer('sent'))[n];
      assert.equal(params(next.query).mode, mode);
      assert.equal(next.format, 'png', 'a button asks for the lossless image at once');
      assert.equal(await page.$eval(`#modes [data-mode=${mode}]`, (b) => b.getAttribute('aria-pressed')), 'true');
    }
  });

  it('slab, crop and perspective controls reach the request', async () => {
    const setRange = (sel, value) => page.$eval(sel, (e, v) => {
      e.value = v;
      e.dispatchEvent(new Event('input', {bubbles: true}));
    }, value);
    await setRange('#slab', 20);
    await setRange('#slab-offset', -10);
    await settle();
    let q = params((await viewer('shown')).query);
    assert.equal(q.slab, '20');
    assert.equal(q['slab-offset'], '-10');
    await setRange('#slab', 0);
    await setRange('#crop input[data-axis="2"][data-side=lo]', 40);
    await settle();
    q = params((await viewer('shown')).query);
    assert.ok(!('slab' in q), 'slab 0 is off');
    assert.equal(q.crop, '0,95,0,95,40,95');
    await click('#crop-reset');
    await setRange('#perspective', 40);
    await settle();
    q = params((await viewer('shown')).query);
    assert.ok(!('crop' in q));
    assert.equal(q.perspective, '40');
    await setRange('#perspective', 0);
    await settle();
  });

  it('a rejected view shows the server message and recovers', async () => {
    await page.evaluate(() => window.mipcastViewer.setView({perspective: 175}));
    await page.waitForFunction(() => /perspective/.test(document.getElementById('status').textContent));
    await page.evaluate(() => window.mipcastViewer.setView({perspective: 0}));
    await settle();
    assert.equal(await page.$eval('#status', (e) => e.textContent), '');
  });

  it('orientation labels match the camera at the axis views', async () => {
    // Hand-derived from docs/geometry.md: [azimuth, elevation, top, bottom, left, right].
    const table = [
      [0, 0, 'S', 'I', 'R', 'L'],     // anterior: patient left on the image right
      [90, 0, 'S', 'I', 'A', 'P'],    // from the patient's left
      [180, 0, 'S', 'I', 'L', 'R'],   // posterior
      [270, 0, 'S', 'I', 'P', 'A'],   // from the patient's right
      [0, 90, 'P', 'A', 'R', 'L'],    // from the head
      [0, -90, 'A', 'P', 'R', 'L'],   // from the feet (radiological axial)
      [45, 0, 'S', 'I', 'RA', 'LP'],  // oblique: two letters
      [0, 30, 'SP', 'IA', 'R', 'L'],
    ];
    const half = {
      L: [48, 95, 0, 95, 0, 95],
      R: [0, 47, 0, 95, 0, 95],
      P: [0, 95, 48, 95, 0, 95],
      A: [0, 95, 0, 47, 0, 95],
      S: [0, 95, 0, 95, 48, 95],
      I: [0, 95, 0, 95, 0, 47]
    };
    for (const [azimuth, elevation, top, bottom, left, right] of table) {
      await page.evaluate((a, e) => window.mipcastViewer.setView({azimuth: a, elevation: e}), azimuth, elevation);
      await settle();
      const labels = await viewer('labels');
      assert.deepEqual(labels, {top, bottom, left, right}, `labels at azimuth ${azimuth}, elevation ${elevation}`);
      if (azimuth % 90 || elevation % 90) continue;
      // The renderer agrees: the half of the volume named by an edge's letter projects onto that edge's side.
      for (const [edge, letter] of Object.entries(labels)) {
        const q = `azimuth=${azimuth}&elevation=${elevation}&size=64x64&zoom=1&crop=${half[letter]}&format=npy`;
        const img = parseNpy((await get(`/api/render?${q}`)).body);
        const empty = img.at(0, 0) === img.at(63, 63) && img.at(0, 63) === img.at(63, 0) ? img.at(0, 0) : null;
        let sx = 0, sy = 0, n = 0;
        for (let r = 0; r < 64; r++) {
          for (let c = 0; c < 64; c++) {
            if (img.at(c, r) === empty) continue;
            sx += c - 31.5;
            sy += 31.5 - r;
            n++;
          }
        }
        assert.ok(n > 0, `some samples in the ${letter} half`);
        const [dx, dy] = [sx / n, sy / n];
        const seen = Math.abs(dx) > Math.abs(dy) ? (dx > 0 ? 'right' : 'left') : (dy > 0 ? 'top' : 'bottom');
        assert.equal(seen, edge, `azimuth ${azimuth}, elevation ${elevation}: the ${letter} half is on the ${seen}`);
      }
    }
  });

  it('arrow keys rotate a step, elevation clamps at 90', async () => {
    await page.evaluate(() => window.mipcastViewer.setView({azimuth: 0, elevation: 0}));
    await settle();
    await page.focus('#view');
    await page.keyboard.press('ArrowLeft');
    await settle();
    assert.equal((await viewer('view')).azimuth, 5);
    for (let i = 0; i < 20; i++) await page.keyboard.press('ArrowDown');
    await settle();
    assert.equal((await viewer('view')).elevation, 90);
    assert.equal(params((await viewer('shown')).query).elevation, '90');
  });

  it('the probe shows the value under the cursor', async () => {
    await page.evaluate(() => window.mipcastViewer.setView({azimuth: 30, elevation: 10}));
    await settle();
    const box = await viewBox();
    await page.mouse.move(box.cx + 3, box.cy + 5);
    await page.mouse.move(box.cx + 4, box.cy + 5);
    const [c, r] = [Math.floor(box.width / 2 + 4), Math.floor(box.height / 2 + 5)];  // 1 image pixel per CSS pixel
    await page.waitForFunction((c, r) => {
      const p = window.mipcastViewer.probe;
      return p && p.query === window.mipcastViewer.shown.query && p.c === c && p.r === r;
    }, {timeout: 10000}, c, r);
    const text = await page.$eval('#probe', (e) => e.textContent);
    const probe = await viewer('probe');
    assert.equal(text, `(${c}, ${r}) ${probe.physical} HU`);
    assert.equal(probe.units, 'HU');
    // The value is the exact pixel of the view shown (its .npy).
    const shown = await viewer('shown');
    const img = parseNpy((await get(`/api/render?${shown.query}&format=npy`)).body);
    assert.equal(probe.value, img.at(c, r), `probe (${c}, ${r}) = npy pixel`);
  });

  it('download links name the current view', async () => {
    const q = await viewer('query');
    await page.$eval('#movie-frames', (e) => {
      e.value = 8;
      e.dispatchEvent(new Event('input'));
    });
    const href = (id) => page.$eval(id, (a) => a.getAttribute('href'));
    assert.equal(await href('#dl-png'), `/api/render?${q}&format=png`);
    assert.equal(await href('#dl-npy'), `/api/render?${q}&format=npy`);
    assert.equal(await href('#dl-movie'), `/api/movie?${q}&frames=8&format=mp4`);
    const pngRes = await get(await href('#dl-png'));
    assert.ok(pngRes.body.equals(await shownBytes()), 'PNG link = the image shown');
    const npy = parseNpy((await get(await href('#dl-npy'))).body);
    assert.deepEqual([npy.w, npy.h], (await viewer('shown')).size);
    const movie = await get(await href('#dl-movie'));
    assert.equal(movie.status, 200, `movie: ${movie.body.subarray(0, 200)}`);
    assert.match(movie.headers.get('content-disposition') || '', /attachment/);
    assert.equal(movie.body.subarray(4, 8).toString('latin1'), 'ftyp', 'an MP4 file');
  });

  it('shows render and encode times and frames per second', async () => {
    const text = await page.$eval('#overlay-tl', (e) => e.textContent);
    assert.match(text, /render \d+\.\d ms · encode \d+\.\d ms/);
    assert.match(text, /\d+\.\d fps/);
    assert.match(text, /· (WebSocket|HTTP)$/);
    assert.ok((await viewer('renderMs')) > 0);
  });

  // After the socket opens again: a view change goes over it and shows the image /api/render answers.
  async function overTheSocketAgain(azimuth) {
    await page.waitForFunction('mipcastViewer.socketOpen', {timeout: 20000});
    const n = await viewer('requests');
    await page.evaluate((a) => mipcastViewer.setView({azimuth: a, elevation: 10}), azimuth);
    await settle();
    const sent = (await viewer('sent')).slice(n);
    assert.ok(sent.length >= 1 && sent.every((s) => s.via === 'websocket'), `via ${sent.map((s) => s.via)}`);
    const shown = await viewer('shown');
    assert.equal(params(shown.query).azimuth, String(azimuth));
    assert.ok((await shownBytes()).equals((await get(`/api/render?${shown.query}&format=png`)).body));
  }

  it('goes on over HTTP when the WebSocket closes, and opens it again', async () => {
    assert.equal(await viewer('socketOpen'), true);
    const opens = await viewer('socketOpens');
    const n = await viewer('requests');
    await page.evaluate('mipcastViewer.closeSocket()');
    await page.waitForFunction('!mipcastViewer.socketOpen', {timeout: 10000});
    await page.evaluate('mipcastViewer.setView({azimuth: 123, elevation: -35})');
    const first = (await viewer('sent'))[n];
    assert.equal(first.via, 'http', 'the next request goes by HTTP');
    await settle();
    const shown = await viewer('shown');
    assert.equal(params(shown.query).azimuth, '123');
    assert.ok((await shownBytes()).equals((await get(`/api/render?${shown.query}&format=png`)).body));
    await overTheSocketAgain(124);
    assert.equal(await viewer('socketOpens'), opens + 1);
  });

  it('recovers from a server that stops and comes back on the same ports', async () => {
    const info = await viewer('info');
    const port = new URL(base).port;
    const stopped = new Promise((resolve) => server.once('exit', resolve));
    server.kill('SIGTERM');
    assert.equal(await stopped, 0, 'a clean stop');
    // The server said goodbye (close code 1001), rather than the connection just breaking (1006).
    await page.waitForFunction('!mipcastViewer.socketOpen', {timeout: 10000});
    assert.equal(await viewer('socketClose'), 1001);
    await page.evaluate('mipcastViewer.setView({azimuth: 200, elevation: 0})');  // fails: nothing listens
    ({proc: server} = await startServer(['--port', port, '--ws-port', String(info.websocket)]));
    await overTheSocketAgain(201);
  });

  it('loads nothing from outside the server', async () => {
    assert.deepEqual(external, []);
    const info = await viewer('info');
    assert.ok(info.websocket > 0, 'the server has a WebSocket');
    const ws = `ws://${new URL(base).hostname}:${info.websocket}/ws`;
    assert.ok(sockets.length >= 1 && sockets.every((u) => u === ws), `WebSockets ${sockets} (expected ${ws})`);
  });

  it('screenshot', async () => {
    await page.evaluate(() => window.mipcastViewer.setView({azimuth: 30, elevation: 20, mode: 'mip', window: 'auto'}));
    await settle();
    const file = path.join(out, 'viewer.png');
    await page.screenshot({path: file});
    console.log(`screenshot: ${file}`);
    assert.ok(fs.statSync(file).size > 10000);
  });
});
