// node bench/transport/drive.mjs PORT fetch|ws: runs page.html's 300 frames in Debian's headless Chromium and prints
// the frame rate and Chromium's CPU per frame (all its processes, from /proc, ticks of 10 ms).
import fs from 'node:fs';
import puppeteer from '../../tests/browser/node_modules/puppeteer-core/lib/esm/puppeteer/puppeteer-core.js';

const [port, mode] = process.argv.slice(2);
const ticks = () => {
  let t = 0;
  for (const d of fs.readdirSync('/proc')) {
    if (!/^\d+$/.test(d)) continue;
    let s;
    try {
      s = fs.readFileSync(`/proc/${d}/stat`, 'utf8');
    } catch {
      continue;
    }
    if (!/^(chromium|ThreadPool|Compositor|Chrome|VizComp)/.test(s.slice(s.indexOf('(') + 1, s.lastIndexOf(')'))))
      continue;
    const f = s.slice(s.lastIndexOf(')') + 2).split(' ');
    t += Number(f[11]) + Number(f[12]);  // utime, stime
  }
  return t;
};
const args = ['--disable-gpu', '--no-first-run'];
if (process.getuid() === 0) args.push('--no-sandbox');
const browser = await puppeteer.launch({executablePath: process.env.CHROMIUM || '/usr/bin/chromium', args});
try {
  const page = await browser.newPage();
  await page.setViewport({width: 800, height: 512});
  await page.goto(`http://127.0.0.1:${port}/`);
  await new Promise((r) => setTimeout(r, 1500));  // the page settles
  const t0 = ticks();
  await page.evaluate((m) => window.start(m), mode);
  await page.waitForFunction('window.result', {timeout: 120000, polling: 200});
  const r = await page.evaluate('window.result');
  console.log(JSON.stringify({...r, chromium_cpu_ms_per_frame: ((ticks() - t0) * 10) / r.frames}));
} finally {
  await browser.close();
}
