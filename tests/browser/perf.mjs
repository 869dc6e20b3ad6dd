// Interaction figures of the viewer (docs/performance.md), not a pass/fail test: the machine is shared.
//   MIPCAST_EXE=build/release/mipcast node tests/browser/perf.mjs [INPUT (phantom:512x512x376)] [SIDE (512)]
//     [TRANSPORT (websocket; http: the page's ?transport=http)] [ROUNDS (1)] [PAGE QUERIES (e.g. budget=0)]
// Each round opens the page, drags like a hand for 6 s (a pointer move every 16 ms, sweeping azimuth and elevation
// over -88..88), then lets go, and prints one line of JSON: frames per second shown while dragging (in all and by
// elevation), input-to-image latency (for each move, until an image that includes it is painted), each stage of
// the frames (the page's stages(): median and p90), and the lossless frame's delay after letting go. With several
// rounds a last line gives each figure's median and min..max over the rounds. PAGE QUERIES separated by '|' (e.g.
// '|pace=0': the page as it is, then with ?pace=0) are an A/B in one run: each round opens the page with each in
// turn, and a summary line is printed for each.
import {spawn} from 'node:child_process';
import puppeteer from 'puppeteer-core';

const [input = 'phantom:512x512x376', side = '512', transport = 'websocket', rounds = '1', extra = ''] =
    process.argv.slice(2);
const server = spawn(process.env.MIPCAST_EXE, ['serve', input, '--port', '0'], {stdio: ['ignore', 'pipe', 'inherit']});
const url = await new Promise((resolve, reject) => {
  let text = '';
  server.stdout.on('data', (d) => {
    const m = /mipcast serve: (http\S+)/.exec((text += d));
    if (m) resolve(m[1]);
  });
  server.on('exit', (code) => reject(new Error(`mipcast serve exited (${code})`)));
});
const args = ['--disable-gpu', '--no-first-run', '--disable-background-networking', '--disable-component-update'];
if (process.getuid() === 0) args.push('--no-sandbox');
const browser = await puppeteer.launch({executablePath: process.env.CHROMIUM || '/usr/bin/chromium', args});
const round1 = (k, v) => (typeof v === 'number' ? Math.round(v * 10) / 10 : v);

async function round(extra) {
  const page = await browser.newPage();
  try {
    await page.setViewport({width: Number(side) + 290, height: Number(side)});  // the panel is 290 px wide
    const query = [transport === 'http' ? 'transport=http' : '', extra].filter((x) => x).join('&');
    await page.goto(query ? `${url}?${query}` : url);
    await page.waitForFunction('window.mipcastViewer && mipcastViewer.settled', {timeout: 300000});
    if (transport !== 'http') await page.waitForFunction('mipcastViewer.socketOpen', {timeout: 10000});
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
    await new Promise((r) => setTimeout(r, 150));  // the last frames' paint times
    return await page.evaluate((n0, up) => {
      const V = window.mipcastViewer;
      const sent = V.sent.slice(n0).filter((s) => s.ms !== undefined);
      const drag = sent.filter((s) => s.format === 'jpeg' && s.t < up);
      const png = sent[sent.length - 1];
      const shownAt = drag.map((s) => s.t + s.ms);
      const q = (a, p) => a[Math.min(a.length - 1, Math.floor(p * a.length))];
      const lat = window.moves.filter((t) => t < up)
                      .map((t) => {
                        const f = drag.find((s) => s.since >= t);
                        return f ? f.t + f.ms - t : null;
                      })
                      .filter((x) => x !== null)
                      .sort((a, b) => a - b);
      // Frames per second by the elevation of the frame shown: each frame counts with the time until the next.
      const bands = {'0-30': [0, 0], '30-60': [0, 0], '60-90': [0, 0]};
      for (let i = 0; i + 1 < drag.length; i++) {
        const e = Math.abs(Number(new URLSearchParams(drag[i].query).get('elevation')));
        const b = bands[e < 30 ? '0-30' : e < 60 ? '30-60' : '60-90'];
        b[0]++;
        b[1] += shownAt[i + 1] - shownAt[i];
      }
      const st = V.stageSummary(V.stages(drag));
      const sizes = {};
      for (const s of drag) sizes[s.size] = (sizes[s.size] || 0) + 1;
      return {
        moves: window.moves.length,
        frames: drag.length,
        fps: (drag.length - 1) * 1000 / (shownAt[shownAt.length - 1] - shownAt[0]),
        fps_by_elevation: Object.fromEntries(Object.entries(bands).map(([k, [n, ms]]) => [k, ms ? n * 1000 / ms : 0])),
        latency_ms: {median: q(lat, 0.5), p90: q(lat, 0.9)},
        stages_ms: st,
        lossless_after_release_ms: png.t + png.ms - up,
        lossless: png.format === 'png' && V.shown.format === 'png',
        sizes,
        via: [...new Set(drag.map((s) => s.via))],
      };
    }, n0, up);
  } finally {
    await page.close();
  }
}

try {
  const variants = extra.split('|');
  const results = variants.map(() => []);
  for (let i = 0; i < Number(rounds); i++) {
    for (const [j, x] of variants.entries()) {
      const r = await round(x);
      results[j].push(r);
      console.log(JSON.stringify({input, transport, extra: x, round: i + 1, ...r}, round1));
    }
  }
  for (const [j, all] of results.entries()) {
    if (all.length < 2) continue;
    // Each figure's median (min..max) over the rounds.
    const pick = {
      fps: (r) => r.fps,
      fps_min_band: (r) => Math.min(...Object.values(r.fps_by_elevation)),
      ...Object.fromEntries(Object.keys(all[0].fps_by_elevation).map((b) => [`fps_${b}`, (r) => r.fps_by_elevation[b]])),
      latency_median: (r) => r.latency_ms.median,
      latency_p90: (r) => r.latency_ms.p90,
      lossless_after_release_ms: (r) => r.lossless_after_release_ms,
    };
    for (const k of Object.keys(all[0].stages_ms)) {
      pick[`${k}_median`] = (r) => r.stages_ms[k].median;
      pick[`${k}_p90`] = (r) => r.stages_ms[k].p90;
    }
    const summary = {};
    for (const [k, f] of Object.entries(pick)) {
      const v = all.map(f).sort((a, b) => a - b);
      summary[k] = `${round1(0, v[Math.floor(v.length / 2)])} (${round1(0, v[0])}..${round1(0, v[v.length - 1])})`;
    }
    console.log(JSON.stringify({input, transport, extra: variants[j], rounds: all.length, summary}));
  }
} finally {
  await browser.close();
  server.kill('SIGTERM');
}
