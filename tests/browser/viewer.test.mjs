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

// ---- volume rendering, the transfer function editor, picking and depth colour ------------------------------

// The PNG shown equals `mipcast render` with the query's options, a tf-json given to it as the file `--tf` reads.
async function sameAsRenderCommandWithTf(label) {
  const shown = await viewer('shown');
  const q = params(shown.query);
  const opts = [];
  for (const [k, v] of Object.entries(q)) {
    if (k !== 'tf-json') {
      opts.push(`--${k}=${v}`);
      continue;
    }
    const tf = path.join(out, `viewer-${label}.json`);
    fs.writeFileSync(tf, v);
    opts.push(`--tf=${tf}`);
  }
  const file = path.join(out, `viewer-${label}.png`);
  execFileSync(exe, ['render', INPUT, ...opts, '-o', file, '-q'], {stdio: 'pipe'});
  assert.ok(fs.readFileSync(file).equals(await shownBytes()), `page PNG = mipcast render ${opts.join(' ')}`);
}

// The editor's canvas position of value v and opacity a (as the page draws it), in page coordinates.
async function editorPoint(v, a, id = 'tf-editor') {
  const b = await (await page.$(`#${id}`)).boundingBox();
  const [lo, hi] = (await viewer('histogram')).range;
  const inner = {x: b.x + 1, y: b.y + 1, w: b.width - 2, h: b.height - 2};  // the canvas's 1 px border
  return [inner.x + ((v - lo) / (hi - lo)) * inner.w, inner.y + inner.h - 2 - a * (inner.h - 4)];
}

// Points of `rows` inside the editor's value range.
async function visible(rows) {
  const [lo, hi] = (await viewer('histogram')).range;
  return rows.filter(([v]) => v >= lo && v <= hi);
}

const near = (a, b, tol, what) => assert.ok(Math.abs(a - b) <= tol, `${what}: ${a} vs ${b} (within ${tol})`);

describe('volume rendering and picking', () => {
  before(async () => {
    await page.evaluate(() => window.mipcastViewer.setView(
        {azimuth: 20, elevation: 10, mode: 'mip', window: 'auto', slab: 0, crop: null, perspective: 0}, false));
    await settle();
  });

  it('VRT: the mode button and the preset buttons render the preset, as `mipcast render` does', async () => {
    await click('#modes [data-mode=vrt]');
    const info = await viewer('info');
    let q = params((await viewer('shown')).query);
    assert.equal(q.mode, 'vrt');
    assert.equal(q.tf, info.tf_default);
    assert.equal(q.window, undefined, 'no window in VRT');
    assert.ok(await page.$eval('#window-panel', (e) => e.hidden), 'the window controls are hidden');
    assert.ok(!(await page.$eval('#tf-panel', (e) => e.hidden)), 'the transfer function controls are shown');
    const presets = await page.$$eval('#tf-presets button', (bs) => bs.map((b) => b.dataset.tf));
    assert.deepEqual(presets, info.tf_presets.map((p) => p.name));
    await sameAsRenderCommand(page);
    const bone = await shownBytes();
    await click('#tf-presets [data-tf=ct-angio]');
    q = params((await viewer('shown')).query);
    assert.equal(q.tf, 'ct-angio');
    assert.equal(await page.$eval('#tf-presets [data-tf=ct-angio]', (b) => b.getAttribute('aria-pressed')), 'true');
    assert.ok(!bone.equals(await shownBytes()), 'another preset, another image');
    await sameAsRenderCommand(page);
    // The editor shows the preset's points.
    await page.waitForFunction(() => window.mipcastViewer.tf && window.mipcastViewer.histogram);
    const file = JSON.parse((await get('/api/tf?tf=ct-angio')).body.toString());
    assert.deepEqual((await viewer('tf')).opacity, file.opacity);
    await click('#tf-presets [data-tf=ct-bone]');
  });

  it('VRT: right-drag and shift-drag move and widen the transfer function, colour frames while moving', async () => {
    const box = await viewBox();
    const sent0 = (await viewer('sent')).length;
    await page.mouse.move(box.cx, box.cy);
    await page.mouse.down({button: 'right'});
    for (let i = 1; i <= 20; i++) await page.mouse.move(box.cx + 4 * i, box.cy + 2 * i);
    await page.mouse.up({button: 'right'});
    await settle();
    const v = await viewer('view');
    assert.ok(v.tfScale > 1.3, `right widens: scale ${v.tfScale}`);
    assert.ok(v.tfShift > 0, `down moves to higher values: shift ${v.tfShift}`);
    assert.equal(v.azimuth, 20, 'no rotation');
    const sent = (await viewer('sent')).slice(sent0);
    assert.ok(sent.some((e) => e.format === 'jpeg' && params(e.query).mode === 'vrt'), 'JPEG frames while moving');
    assert.equal(sent[sent.length - 1].format, 'png', 'lossless at rest');
    const q = params((await viewer('shown')).query);
    assert.equal(Number(q['tf-shift']), v.tfShift);
    assert.equal(Number(q['tf-scale']), v.tfScale);
    await sameAsRenderCommand(page);
    // The editor shows the function as rendered: the preset's points moved.
    const preset = JSON.parse((await get('/api/tf?tf=ct-bone')).body.toString());
    const moved = JSON.parse((await get(`/api/tf?tf=ct-bone&tf-shift=${v.tfShift}&tf-scale=${v.tfScale}`)).body);
    (await viewer('tf')).opacity.forEach(([x, a], i) => {
      near(x, moved.opacity[i][0], 1e-6, `point ${i}`);
      assert.equal(a, preset.opacity[i][1]);
    });
    // Shift-drag to the left narrows it.
    await page.keyboard.down('Shift');
    await page.mouse.move(box.cx, box.cy);
    await page.mouse.down();
    for (let i = 1; i <= 10; i++) await page.mouse.move(box.cx - 6 * i, box.cy);
    await page.mouse.up();
    await page.keyboard.up('Shift');
    await settle();
    assert.ok((await viewer('view')).tfScale < v.tfScale, 'shift-drag left narrows');
    await click('#tf-presets [data-tf=ct-bone]');  // back to the preset as it is
    assert.equal((await viewer('view')).tfScale, 1);
  });

  it('VRT: the curve editor adds, drags and removes points and edits colour stops', async () => {
    const before = (await viewer('tf')).opacity.length;
    const image0 = await shownBytes();
    // A click off the curve adds a point there.
    let [x, y] = await editorPoint(600, 0.8);
    await page.mouse.click(x, y);
    await settle();
    let tf = await viewer('tf');
    assert.equal(tf.opacity.length, before + 1, 'a point added');
    const added = tf.opacity.find(([v]) => Math.abs(v - 600) < 15);
    assert.ok(added, `a point near 600: ${JSON.stringify(tf.opacity)}`);
    near(added[1], 0.8, 0.02, 'its opacity');
    let q = params((await viewer('shown')).query);
    assert.equal(q.tf, undefined);
    assert.deepEqual(JSON.parse(q['tf-json']).opacity, tf.opacity, 'the request carries the function');
    assert.ok(!image0.equals(await shownBytes()), 'the image changed');
    await sameAsRenderCommandWithTf('added');
    // Dragged down: less opaque.
    [x, y] = await editorPoint(added[0], added[1]);
    const [, y2] = await editorPoint(added[0], 0.2);
    await page.mouse.move(x, y);
    await page.mouse.down();
    for (let i = 1; i <= 8; i++) await page.mouse.move(x, y + ((y2 - y) * i) / 8);
    await page.mouse.up();
    await settle();
    tf = await viewer('tf');
    const dragged = tf.opacity.find(([v]) => Math.abs(v - added[0]) < 1);
    assert.ok(dragged, `the point stays at its value: ${JSON.stringify(tf.opacity)}`);
    near(dragged[1], 0.2, 0.02, 'dragged opacity');
    await sameAsRenderCommandWithTf('dragged');
    // Double-click removes it; a right-click removes another point.
    [x, y] = await editorPoint(dragged[0], dragged[1]);
    await page.mouse.click(x, y, {count: 2});
    await settle();
    tf = await viewer('tf');
    assert.equal(tf.opacity.length, before, `double-click removed it: ${JSON.stringify(tf.opacity)}`);
    const other = (await visible(tf.opacity))[0];
    assert.ok(other, 'a point inside the value range');
    [x, y] = await editorPoint(other[0], other[1]);
    await page.mouse.click(x, y, {button: 'right'});
    await settle();
    assert.equal((await viewer('tf')).opacity.length, before - 1, 'right-click removed one');
    // A click on a colour stop opens its picker (replaced here by one that chooses green).
    await page.evaluate(() => window.mipcastViewer.setColorPicker((input) => {
      input.value = '#00ff00';
      input.dispatchEvent(new Event('input'));
      input.dispatchEvent(new Event('change'));
    }));
    tf = await viewer('tf');
    const stop = (await visible(tf.color))[0];
    assert.ok(stop, 'a colour stop inside the value range');
    const strip = await (await page.$('#tf-colors')).boundingBox();
    [x] = await editorPoint(stop[0], 0);
    await page.mouse.click(x, strip.y + strip.height / 2);
    await settle();
    tf = await viewer('tf');
    const green = tf.color.find(([v]) => v === stop[0]);
    assert.deepEqual(green.slice(1), [0, 1, 0], `the stop is green: ${JSON.stringify(tf.color)}`);
    assert.deepEqual(JSON.parse(params((await viewer('shown')).query)['tf-json']).color, tf.color);
    await sameAsRenderCommandWithTf('green');
    // A click between stops adds one.
    [x] = await editorPoint(stop[0] - 300, 0);
    await page.mouse.click(x, strip.y + strip.height / 2);
    await settle();
    assert.equal((await viewer('tf')).color.length, tf.color.length + 1, 'a stop added');
    // Shading off.
    const shaded = await shownBytes();
    await click('#shading');
    assert.equal(params((await viewer('shown')).query).shading, 'off');
    assert.ok(!shaded.equals(await shownBytes()));
    await sameAsRenderCommandWithTf('unshaded');
    await click('#shading');
  });

  it('VRT: the transfer function downloads as the file --tf reads, and a file uploads', async () => {
    const href = await page.$eval('#dl-tf', (a) => a.getAttribute('href'));
    const file = await get(href);
    assert.equal(file.status, 200);
    const doc = JSON.parse(file.body.toString());
    assert.deepEqual(doc.opacity, (await viewer('tf')).opacity);
    assert.deepEqual(doc.color, (await viewer('tf')).color);
    // `mipcast render --tf` reads the download and gives the page's image.
    const saved = path.join(out, 'viewer-download.json');
    fs.writeFileSync(saved, file.body);
    const q = params((await viewer('shown')).query);
    delete q['tf-json'];
    const png = path.join(out, 'viewer-download.png');
    const opts = [...Object.entries(q).map(([k, v]) => `--${k}=${v}`), `--tf=${saved}`];
    execFileSync(exe, ['render', INPUT, ...opts, '-o', png, '-q'], {stdio: 'pipe'});
    assert.ok(fs.readFileSync(png).equals(await shownBytes()), 'the download renders the page image');
    // Upload: a preset, renamed, as a file.
    const soft = JSON.parse((await get('/api/tf?tf=ct-soft')).body.toString());
    soft.name = 'uploaded';
    const up = path.join(out, 'viewer-upload.json');
    fs.writeFileSync(up, JSON.stringify(soft));
    await (await page.$('#tf-file')).uploadFile(up);
    await page.waitForFunction(() => window.mipcastViewer.tf && window.mipcastViewer.tf.name === 'uploaded');
    await settle();
    assert.deepEqual((await viewer('tf')).opacity, soft.opacity);
    await sameAsRenderCommandWithTf('uploaded');
    // A bad file: its message, and the function stays.
    const bad = path.join(out, 'viewer-bad.json');
    fs.writeFileSync(bad, '{"opacity": [[0, 2]], "color": [[0, 1, 1, 1]]}');
    await (await page.$('#tf-file')).uploadFile(bad);
    await page.waitForFunction(() => /viewer-bad\.json: tf-json: /.test(document.getElementById('status').textContent));
    assert.equal((await viewer('tf')).name, 'uploaded');
  });

  it('clicking a MIP or MinIP pixel reports the value and position of its sample', async () => {
    const info = await viewer('info');
    for (const mode of ['mip', 'minip']) {
      await page.evaluate((mode) => window.mipcastViewer.setView({mode, azimuth: 30, elevation: 15}, false), mode);
      await settle();
      const box = await viewBox();
      const [px, py] = [box.x + Math.round(box.width * 0.52), box.y + Math.round(box.height * 0.45)];
      await page.mouse.click(px, py);
      await page.waitForFunction(() => window.mipcastViewer.pick);
      const p = await viewer('pick');
      const shown = await viewer('shown');
      assert.equal(p.query, shown.query);
      const [x, y] = [px - Math.round(box.x), py - Math.round(box.y)];  // 1 image pixel per CSS pixel
      assert.deepEqual([p.x, p.y], [x, y]);
      assert.ok(p.hit, `a sample at (${x}, ${y})`);
      // The value is the pixel's (.npy), the depth that of the depth image, the position in the volume box.
      const img = parseNpy((await get(`/api/render?${shown.query}&format=npy`)).body);
      assert.equal(p.value, img.at(x, y));
      const depth = (await get(`/api/render?${shown.query}&display=depth&format=npy`)).body;
      const hlen = depth.readUInt16LE(8);
      assert.equal(Math.fround(p.depth), depth.readFloatLE(10 + hlen + 4 * (y * img.w + x)));
      const half = info.dims.map((n, a) => ((n - 1) * info.spacing[a]) / 2);
      p.position.forEach((c, a) => assert.ok(Math.abs(c) <= half[a] + 1e-6, `inside the box: ${p.position}`));
      const text = await page.$eval('#pick', (e) => e.textContent);
      assert.match(text, new RegExp(`^pick \\(${x}, ${y}\\): ${p.physical} HU at LPS \\(`));
      assert.ok(!(await page.$eval('#pick-mark', (e) => e.hidden)), 'marked');
      // A change of the view clears it.
      await page.evaluate(() => window.mipcastViewer.setView({azimuth: 31}, false));
      await settle();
      assert.equal(await viewer('pick'), null);
      assert.equal(await page.$eval('#pick', (e) => e.textContent), '');
    }
    // AIP has no sample per pixel: no pick.
    await page.evaluate(() => window.mipcastViewer.setView({mode: 'aip'}, false));
    await settle();
    const box = await viewBox();
    await page.mouse.click(box.cx, box.cy);
    await new Promise((r) => setTimeout(r, 300));
    assert.equal(await viewer('pick'), null);
  });

  it('depth colour shows the MIP coloured by depth, with its legend', async () => {
    await page.evaluate(() => window.mipcastViewer.setView({mode: 'mip', azimuth: 30, elevation: 15}, false));
    await settle();
    assert.ok(await page.$eval('#depth-legend', (e) => e.hidden), 'no legend for grey');
    await click('#depth-colour');
    const shown = await viewer('shown');
    assert.equal(params(shown.query).display, 'depth');
    const fresh = await get(`/api/render?${shown.query}&format=png`);
    assert.ok(fresh.body.equals(await shownBytes()), 'the image /api/render answers');
    assert.equal(fresh.body[25], 2, 'RGB');
    const range = fresh.headers.get('X-Depth-Range').split(',').map(Number);
    assert.deepEqual(shown.depthRange, range);
    assert.ok(!(await page.$eval('#depth-legend', (e) => e.hidden)), 'the legend is shown');
    const legend = await page.$eval('#depth-legend', (e) => e.textContent);
    assert.equal(legend, `${Math.round(range[0] * 10) / 10} mm${Math.round(range[1] * 10) / 10} mm`);
    // Not for AIP: the box is disabled and the image grey.
    await click('#modes [data-mode=aip]');
    assert.ok(await page.$eval('#depth-colour', (e) => e.disabled));
    assert.equal(params((await viewer('shown')).query).display, undefined);
    await click('#modes [data-mode=mip]');
    assert.equal(params((await viewer('shown')).query).display, 'depth');
    await click('#depth-colour');
  });

  it('screenshot of volume rendering', async () => {
    await page.evaluate(() => window.mipcastViewer.setView(
        {mode: 'vrt', tf: {preset: 'ct-bone'}, tfShift: 0, tfScale: 1, azimuth: 30, elevation: 15}, false));
    await settle();
    const file = path.join(out, 'viewer-vrt.png');
    await page.screenshot({path: file});
    console.log(`screenshot: ${file}`);
    assert.ok(fs.statSync(file).size > 10000);
  });
});
