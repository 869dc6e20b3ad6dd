// Interaction figures of the viewer (docs/performance.md), not a pass/fail test: the machine is shared.
//   MIPCAST_EXE=build/release/mipcast node tests/browser/perf.mjs [INPUT (phantom:512x512x376)] [SIDE (512)]
//     [TRANSPORT (websocket; http: the page's ?transport=http)]
// Drags like a hand for 6 s (a pointer move every 16 ms, sweeping azimuth and elevation over [-90, 90]),
// then lets go, and prints JSON: frames per second while dragging, input-to-image latency (for each move, until
// an image that includes it is shown), the lossless frame's delay after letting go, and the server's times.
import {spawn} from 'node:child_process';
import puppeteer from 'puppeteer-core';

const [input = 'phantom:512x512x376', side = '512', transport = 'websocket'] = process.argv.slice(2);
const server = spawn(process.env.MIPCAST_EXE, ['serve', input, '--port', '0'], {stdio: ['ignore', 'pipe', 'inherit']});
const url = await new Promise((resolve) => {
  let text = '';
  server.stdout.on('data', (d) => {
    const m = /mipcast serve: (http\S+)/.exec((text += d));
    if (m) resolve(m[1]);
  });
});
const args = ['--disable-gpu', '--no-first-run', '--disable-background-networking', '--disable-component-update'];
if (process.getuid() === 0) args.push('--no-sandbox');
const browser = await puppeteer.launch({executablePath: process.env.CHROMIUM || '/usr/bin/chromium', args});
try {
  const page = await browser.newPage();
  await page.setViewport({width: Number(side) + 290, height: Number(side)});  // the panel is 290 px wide
  await page.goto(transport === 'http' ? `${url}?transport=http` : url);
  await page.waitForFunction('window.mipcastViewer && mipcastViewer.settled', {timeout: 120000});
  await page.evaluate(() => {
    window.moves = [];
    document.getElementById('view').addEventListener('pointermove', () => window.moves.push(performance.now()));
  });
  const n0 = await page.evaluate('mipcastViewer.sent.length');
  const box = await (await page.$('#view')).boundingBox();
  const [cx, cy] = [box.x + box.width / 2, box.y + box.height / 2];
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  const t0 = Date.now();
  for (let i = 1; Date.now() - t0 < 6000; i++) {
    const next = t0 + 16 * i;
    await page.mouse.move(cx + 200 * Math.sin(i / 60), cy + 220 * Math.sin(i / 23));  // elevation +-88 deg
    await new Promise((r) => setTimeout(r, Math.max(0, next - Date.now())));
  }
  const up = await page.evaluate('performance.now()');
  await page.mouse.up();
  await page.waitForFunction('mipcastViewer.settled', {timeout: 60000});
  const r = await page.evaluate((n0, up) => {
    const sent = mipcastViewer.sent.slice(n0).filter((s) => s.ms !== undefined);
    const drag = sent.filter((s) => s.format === 'jpeg');
    const png = sent[sent.length - 1];
    const shownAt = drag.map((s) => s.t + s.ms);
    const lat = window.moves.filter((t) => t < up)
                    .map((t) => {
                      const f = drag.find((s) => s.since >= t);
                      return f ? f.t + f.ms - t : null;
                    })
                    .filter((x) => x !== null)
                    .sort((a, b) => a - b);
    const q = (a, p) => a[Math.min(a.length - 1, Math.floor(p * a.length))];
    const med = (a) => q([...a].sort((x, y) => x - y), 0.5);
    return {
      moves: window.moves.length,
      frames: drag.length,
      size: mipcastViewer.shown.size,
      fps: (drag.length - 1) * 1000 / (shownAt[shownAt.length - 1] - shownAt[0]),
      latency_ms: {median: q(lat, 0.5), p90: q(lat, 0.9)},
      frame_ms_median: {
        all: med(drag.map((s) => s.ms)),
        response: med(drag.map((s) => s.net)),
        render: med(drag.map((s) => s.renderMs)),
        encode: med(drag.map((s) => s.encodeMs))
      },
      lossless_after_release_ms: png.t + png.ms - up,
      png_request_ms: png.ms,
      via: [...new Set(drag.map((s) => s.via))],
    };
  }, n0, up);
  console.log(JSON.stringify({input, transport, ...r}, (k, v) => (typeof v === 'number' ? Math.round(v * 10) / 10 : v)));
} finally {
  await browser.close();
  server.kill('SIGTERM');
}
