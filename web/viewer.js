// mipcast viewer (docs/viewer.md): one page, plain ES2020, talking to `mipcast serve`'s API.
// A moving view is requested as JPEG; once it rests (the drag or slider is let go, or REST_MS without a change)
// the lossless PNG of the same view is requested and shown. Rendering is coalesced, so a drag never queues stale
// frames: over the server's WebSocket each change of the view is sent and the server renders the newest when it
// is free; over HTTP (before the socket opens, or ?transport=http) one request is in flight, and each reply
// triggers a request for the newest wanted view.

const REST_MS = 150;
const MAX_SIDE = 1024;  // request size cap (pixels on the longer side)
const JPEG_QUALITY = 80;
const BUDGET_MS = 10;  // a moving frame's render and encode time, to which the server adapts its resolution
const ROTATE_DEG_PER_PX = 0.4;
const PROBE_MS = 80;
const pageParams = new URLSearchParams(location.search);
// ?debug=1: the readout adds the median and p90 of each stage of the last 60 frames painted (stages()).
const debug = pageParams.get('debug') === '1';
// ?budget=MS: another budget for moving frames (0: none, every frame at full resolution).
const budget = pageParams.has('budget') ? Number(pageParams.get('budget')) : BUDGET_MS;

const $ = (id) => document.getElementById(id);
// DOM writes only when something changed (the controls are refreshed at every pointer move).
const setText = (e, text) => e.textContent !== text && (e.textContent = text);
const setValue = (input, v) => input.value !== String(v) && (input.value = v);
const setPressed = (b, on) => b.getAttribute('aria-pressed') !== String(on) && b.setAttribute('aria-pressed', on);
const el = {
  view: $('view'),
  image: $('image'),
  status: $('status'),
  probe: $('probe'),
  overlay: $('overlay-tl'),
  windowNow: $('window-now'),
  viewNow: $('view-now'),
  presets: $('presets'),
  slab: $('slab'),
  slabOffset: $('slab-offset'),
  perspective: $('perspective'),
  crop: $('crop'),
  dlPng: $('dl-png'),
  dlNpy: $('dl-npy'),
  dlMovie: $('dl-movie'),
  movieFormat: $('movie-format'),
  movieFrames: $('movie-frames'),
  pick: $('pick'),
  pickMark: $('pick-mark'),
  depthColour: $('depth-colour'),
  depthLegend: $('depth-legend'),
  tfPanel: $('tf-panel'),
  tfPresets: $('tf-presets'),
  tfNow: $('tf-now'),
  tfEditor: $('tf-editor'),
  tfColors: $('tf-colors'),
  tfColorInput: $('tf-color-input'),
  shading: $('shading'),
  dlTf: $('dl-tf'),
  tfFile: $('tf-file'),
  windowPanel: $('window-panel'),
};
// Modes drawn through a transfer function (the others through a window), and those whose pixels have a sample of
// their own (picking, depth colour; /api/info's depth_modes). A new mode's button goes in #modes of index.html.
const TF_MODES = new Set(['vrt', 'mida']);
const usesTf = (mode) => TF_MODES.has(mode);
const hasDepth = (mode) => !!info && info.depth_modes.includes(mode);
const orientEls = {
  top: $('orient-top'),
  bottom: $('orient-bottom'),
  left: $('orient-left'),
  right: $('orient-right')
};

// ---- geometry (docs/geometry.md) --------------------------------------------------------------------------

const rad = (d) => (d * Math.PI) / 180;
// The camera basis in LPS: right r, up u (the image's right and top edges), forward f.
export function camera(azimuth, elevation) {
  const t = rad(azimuth), e = rad(elevation);
  const [ct, st, ce, se] = [Math.cos(t), Math.sin(t), Math.cos(e), Math.sin(e)];
  return {r: [ct, st, 0], u: [-st * se, ct * se, ce], f: [-st * ce, ct * ce, -se]};
}

// The label of a direction in LPS: the letters of its axes with a component of at least sin 15 deg, the
// largest first (e.g. "L", "LA", "SPL").
export function orientationLabel(v) {
  const letters = [['R', 'L'], ['A', 'P'], ['I', 'S']];
  return [0, 1, 2]
      .filter((a) => Math.abs(v[a]) >= 0.258)
      .sort((a, b) => Math.abs(v[b]) - Math.abs(v[a]) || a - b)
      .map((a) => letters[a][v[a] > 0 ? 1 : 0])
      .join('');
}

export function orientationLabels(azimuth, elevation) {
  const {r, u} = camera(azimuth, elevation);
  const neg = (v) => v.map((x) => -x);
  return {
    top: orientationLabel(u),
    bottom: orientationLabel(neg(u)),
    left: orientationLabel(neg(r)),
    right: orientationLabel(r),
  };
}

// The zoom at which the volume box's projection fills a W x H image (the server's zoom=fit, as a number).
function fitZoom(v) {
  const C = info.dims.map((n, a) => ((n - 1) * info.spacing[a]) / 2);
  const diag = 2 * Math.hypot(...C);
  const {r, u} = camera(v.azimuth, v.elevation);
  const ea = C.reduce((s, c, a) => s + Math.abs(c * r[a]), 0);
  const eb = C.reduce((s, c, a) => s + Math.abs(c * u[a]), 0);
  const [w, h] = v.size;
  const pixel = Math.max((2 * ea) / w, (2 * eb) / h, 1e-9 * diag);
  return diag / (pixel * Math.max(w, h));
}

// ---- state -------------------------------------------------------------------------------------------------

let info = null;
const clientId = Math.random().toString(36).slice(2, 10);
const view = {
  azimuth: 0,
  elevation: 0,
  zoom: 1,
  // ?mode=M opens the page in that mode
  mode: ['mip', 'minip', 'aip', 'vrt', 'dmip', 'lmip', 'mida'].includes(pageParams.get('mode')) ? pageParams.get('mode')
                                                                                               : 'mip',
  slab: 0,
  slabOffset: 0,
  crop: null,
  perspective: 0,
  window: 'auto',  // 'auto' | {preset: NAME} | {center, width}
  size: null,      // [W, H], from the element's size
  tf: null,        // {preset: NAME} | {json: TEXT} (an edited or loaded function, sent as tf-json)
  tfShift: 0,      // the transfer function moved along the value axis (tf-shift) and widened (tf-scale)
  tfScale: 1,
  shading: true,
  depthColour: false,  // MIP and MinIP coloured by the depth of each pixel's sample (display=depth)
};
let homeZoom = 1;    // the first zoom: the volume's diagonal fits the view's shorter side
let moving = false;  // a movement is going on (see rest())
let restTimer = 0;
let changedAt = 0;      // time of the last view change (for latency)
let firstChange = 0;    // time of the first view change not yet in a request (0: none)
let inFlight = null;    // the render request out, if any
let decoding = null;    // the newest image received and not yet shown: {query, format, key, seq}
let toPaint = null;     // the newest image decoded, waiting for the next animation frame: {f, bitmap}
let sentSeq = 0;        // render requests sent, in order (seq)
let shownSeq = 0;       // seq of the image shown
let active = 0;         // render fetches not yet finished (the test hook checks it never exceeds 1)
let shown = null;       // what the image shows: {query, format, key, window, size, blob}
let failedKey = null;   // a request that answered 400: not repeated until the view changes
let lastWindow = null;  // [C, W] the server used for the image shown
const stats = {
  transport: 'http',  // of the last render request
  requests: 0,
  replies: 0,  // messages received on the WebSocket
  maxInFlight: 0,
  sent: [],
  socketOpens: 0,
  socketClose: null,  // the code of the last close of the WebSocket
  frames: [],
  latencies: [],
  renderMs: 0,
  encodeMs: 0,
  fps: 0
};

const modeOf = (query) => new URLSearchParams(query).get('mode');
const round = (x, d = 2) => Math.round(x * 10 ** d) / 10 ** d;
const num = (x) => String(Number(x.toPrecision(6)));
const wrap360 = (a) => round(((a % 360) + 360) % 360);

// The query of a view, in a fixed order: the key by which requests and images are compared.
export function viewQuery(v) {
  const q = [`azimuth=${num(v.azimuth)}`, `elevation=${num(v.elevation)}`];
  if (v.size) q.push(`size=${v.size[0]}x${v.size[1]}`);
  q.push(`zoom=${num(v.zoom)}`, `mode=${v.mode}`);
  if (v.slab > 0) q.push(`slab=${num(v.slab)}`, `slab-offset=${num(v.slabOffset)}`);
  if (v.crop) q.push(`crop=${v.crop.join(',')}`);
  if (v.perspective > 0) q.push(`perspective=${num(v.perspective)}`);
  if (usesTf(v.mode)) {
    q.push(tfQuery(v));
    if (!v.shading) q.push('shading=off');
  } else {
    if (v.window.preset)
      q.push(`preset=${encodeURIComponent(v.window.preset)}`);
    else if (v.window !== 'auto')
      q.push(`window=${num(v.window.center)},${num(v.window.width)}`);
    if (v.depthColour && hasDepth(v.mode)) q.push('display=depth');
  }
  return q.join('&');
}

// The transfer function's parameters: a preset or the function itself, and its shift and scale.
function tfQuery(v) {
  const q = [v.tf && v.tf.json ? `tf-json=${encodeURIComponent(v.tf.json)}`
                               : `tf=${encodeURIComponent(v.tf ? v.tf.preset : info.tf_default)}`];
  if (v.tfShift) q.push(`tf-shift=${num(v.tfShift)}`);
  if (v.tfScale !== 1) q.push(`tf-scale=${num(v.tfScale)}`);
  return q.join('&');
}

// Every change of the view goes through here. `continuous`: part of a movement (drag, wheel, slider, key
// repeat): requested as JPEG until it rests. A discrete change (a button) is requested lossless at once.
function change(patch, continuous = true) {
  Object.assign(view, patch);
  view.azimuth = wrap360(view.azimuth);
  view.elevation = round(Math.max(-90, Math.min(90, view.elevation)));
  view.zoom = Math.max(0.01, Math.min(100, view.zoom));
  changedAt = performance.now();
  if (!firstChange) firstChange = changedAt;
  if (failedKey) {  // the error was about the previous view
    failedKey = null;
    setStatus('');
  }
  clearTimeout(restTimer);
  moving = continuous;
  if (continuous) restTimer = setTimeout(rest, REST_MS);
  updateControls();
  if (continuous)
    pumpSoon();
  else
    pump();
}

// The changes of a movement go out as one view per animation frame, the newest: the first change of a frame at
// once, later ones at the next frame.
let frameGen = 0, frameBusy = false, frameWants = false;
function pumpSoon() {
  if (frameBusy) {
    frameWants = true;
    return;
  }
  pump();
  frameBusy = true;
  const gen = ++frameGen;
  const next = () => {
    if (gen !== frameGen || !frameBusy) return;
    frameBusy = false;
    if (frameWants) {
      frameWants = false;
      pumpSoon();
    }
  };
  requestAnimationFrame(next);
  setTimeout(next, 50);  // a hidden page has no animation frames
}

// The view comes to rest: REST_MS after its last change, or at once when a drag or a slider is let go. A moving
// frame still out over HTTP is given up (its render is superseded on the server), so the lossless frame goes out at
// once; on the WebSocket the lossless request itself supersedes it.
function rest() {
  clearTimeout(restTimer);
  if (!moving) return;
  moving = false;
  if (inFlight && inFlight.format === 'jpeg') inFlight.abort.abort();  // its end pumps (finally)
  pump();
}

// ---- rendering ---------------------------------------------------------------------------------------------

// Two ways to the server, the same images:
// - The WebSocket, once open: each change of the wanted view goes out at once as a request message, and the
//   server renders the newest when it is free (a moving frame being rendered finishes; anything else is
//   superseded and gets no reply). A drag streams frames at the render rate with no round trip between them.
// - HTTP, before it opens, if it closes, or with ?transport=http: one request in flight; the next goes out as
//   soon as the reply's body has arrived, and the image is decoded meanwhile.
let socket = null;        // the open WebSocket
let lastSent = null;      // WebSocket: the newest request sent: {id (its seq), query, format, key, seq, entry}
const awaited = new Map();  // WebSocket: id -> request, those sent and not yet answered nor superseded
let nextFrame = null;     // WebSocket: the newest image received while another was being decoded
// A closed socket (the server stopped, the connection broke, or it never opened) is opened again after this
// many ms, doubled at each failure up to SOCKET_RETRY_MAX, and reset once open; HTTP serves meanwhile.
const SOCKET_RETRY_MS = 250, SOCKET_RETRY_MAX = 4000;
let socketRetry = SOCKET_RETRY_MS;

function openSocket() {
  if (!info.websocket || pageParams.get('transport') === 'http') return;
  const ws = new WebSocket(`ws://${location.hostname}:${info.websocket}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => {
    socket = ws;
    socketRetry = SOCKET_RETRY_MS;
    stats.socketOpens++;
    pump();
  };
  ws.onmessage = (e) => received_(new Uint8Array(e.data));
  ws.onclose = (e) => {  // on by HTTP until it opens again
    stats.socketClose = e.code;
    setTimeout(openSocket, socketRetry);
    socketRetry = Math.min(SOCKET_RETRY_MAX, 2 * socketRetry);
    if (socket !== ws) return;
    socket = null;
    lastSent = null;
    awaited.clear();
    pump();
  };
}

const socketAwaits = () => !!lastSent && awaited.has(lastSent.id);

function pump() {
  if (!view.size || !info) return;
  const query = viewQuery(view);
  const format = moving ? 'jpeg' : 'png';
  const key = `${query}&format=${format}`;
  const have = decoding || (toPaint && toPaint.f) || shown;  // the newest image received, decoded or shown
  if (key === failedKey || (format === 'jpeg' && have && have.query === query)) return;
  if (socket) {
    if (lastSent ? lastSent.key === key : have && have.key === key) return;
    sendMessage(query, format, key);
  } else if (!inFlight && !(have && have.key === key)) {
    send(query, format, key);
  }
}

function record(query, format, via) {
  stats.requests++;
  stats.transport = via;
  // t: sent, since: the view's last change, first: its first change since the last request; later, in ms after t:
  // net (the reply arrived), decoded, and ms (painted: the animation frame after the image was put in).
  const entry = {query, format, via, t: performance.now(), since: changedAt, first: firstChange || changedAt};
  firstChange = 0;
  stats.sent.push(entry);
  if (stats.sent.length > 2000) stats.sent.shift();
  return entry;
}

// A moving frame's quality, and the budget to which the server adapts its resolution and quality.
const jpegQuality = (format) =>
    (format === 'jpeg' ? `&quality=${JPEG_QUALITY}${budget > 0 ? `&budget=${budget}` : ''}` : '');

function sendMessage(query, format, key) {
  const seq = ++sentSeq, id = String(seq);
  lastSent = {id, query, format, key, seq, entry: record(query, format, 'websocket')};
  awaited.set(id, lastSent);
  socket.send(`${query}&format=${format}${jpegQuality(format)}&id=${id}`);
}

// A reply on the WebSocket: one line of JSON ({id, status, error} or {id, status, type, headers}), a newline,
// the image. Requests older than the one answered will not be answered.
function received_(bytes) {
  stats.replies++;
  const nl = bytes.indexOf(10);
  const head = JSON.parse(new TextDecoder().decode(bytes.subarray(0, nl)));
  const req = awaited.get(head.id);
  if (!req) return;
  for (const id of awaited.keys()) {
    awaited.delete(id);
    if (id === head.id) break;
  }
  req.entry.net = performance.now() - req.entry.t;
  if (head.headers) req.entry.renderMs = Number(head.headers['X-Render-Ms']) || 0;
  if (head.timing) req.entry.server = head.timing;
  if (head.status !== 200) {
    if (req === lastSent) {
      failedKey = req.key;
      setStatus(`render: ${head.error || head.status}`);
    }
    return;
  }
  const headers = head.headers || {};
  const frame = {
    query: req.query,
    format: req.format,
    key: req.key,
    seq: req.seq,
    entry: req.entry,
    blob: new Blob([bytes.subarray(nl + 1)], {type: head.type}),
    header: (name) => (name in headers ? headers[name] : null),
  };
  if (displaying) {
    nextFrame = decoding = frame;  // shown after the one being decoded, unless a newer one comes first
    return;
  }
  displayLoop(frame);
}

let displaying = false;
async function displayLoop(frame) {
  displaying = true;
  for (let f = frame; f;) {
    decoding = f;
    try {
      await display(f);
    } catch (err) {
      setStatus(`render: ${err.message || err}`);
    }
    if (decoding === f) decoding = null;  // (else a newer image waits, or an HTTP one is being decoded)
    f = nextFrame;
    nextFrame = null;
  }
  displaying = false;
  pump();
}

// One render request over HTTP. The next one goes out as soon as this one's body has arrived, so that the server
// renders while the page decodes; an image decoded after a newer one was shown is dropped.
async function send(query, format, key) {
  const mine = {query, format, abort: new AbortController()};
  const seq = ++sentSeq;
  inFlight = mine;
  const entry = record(query, format, 'http');
  stats.maxInFlight = Math.max(stats.maxInFlight, ++active);
  let fetched = false;
  const release = () => {  // the request is over: the next may go out
    if (fetched) return;
    fetched = true;
    active--;
    if (inFlight === mine) inFlight = null;
  };
  let arrived = null;
  try {
    const res = await fetch(`/api/render?${query}&format=${format}${jpegQuality(format)}&client=${clientId}`,
                            {cache: 'no-store', signal: mine.abort.signal});
    if (res.status === 409) return;  // superseded on the server (another tab with our id): ask again
    if (!res.ok) {
      failedKey = key;
      setStatus(`render: ${(await res.text()).trim() || res.status}`);
      return;
    }
    const blob = await res.blob();
    entry.net = performance.now() - entry.t;
    arrived = decoding = {query, format, key, seq};
    release();
    pump();
    await display({...arrived, entry, blob, header: (name) => res.headers.get(name)});
  } catch (err) {
    if (err.name === 'AbortError') return;  // given up at rest (rest())
    failedKey = key;
    setStatus(`render: ${err.message || err}`);
    setTimeout(() => {
      if (failedKey === key) failedKey = null;
      pump();
    }, 1000);
  } finally {
    release();
    if (arrived && decoding === arrived) decoding = null;
    pump();
  }
}

// Decodes a received image (off the main thread) and has it painted at the next animation frame, unless the image
// of a newer request is shown or waits there already (seq: the order of the requests, on either transport).
async function display(f) {
  const bitmap = await createImageBitmap(f.blob, {colorSpaceConversion: 'none', premultiplyAlpha: 'none'});
  f.entry.decoded = performance.now() - f.entry.t;
  if (f.seq < shownSeq || (toPaint && f.seq < toPaint.f.seq)) {
    bitmap.close();
    return;
  }
  if (toPaint) toPaint.bitmap.close();  // decoded, never painted: a newer one came within the frame
  toPaint = {f, bitmap};
  requestAnimationFrame(paint);
  setTimeout(paint, 100);  // a hidden page has no animation frames
}

// Puts the newest decoded image in the canvas (without a copy), at an animation frame.
function paint() {
  if (!toPaint) return;
  const {f, bitmap} = toPaint;
  toPaint = null;
  shownSeq = f.seq;
  [el.image.width, el.image.height] = [bitmap.width, bitmap.height];
  el.image.getContext('bitmaprenderer').transferFromImageBitmap(bitmap);
  el.image.classList.add('ready');
  const now = performance.now();
  f.entry.ms = now - f.entry.t;  // painted
  const win = (f.header('X-Window') || '').split(',').map(Number);
  if (win.length === 2 && win.every(Number.isFinite)) lastWindow = win;
  const range = (f.header('X-Depth-Range') || '').split(',').map(Number);
  shown = {query: f.query, format: f.format, key: f.key, window: lastWindow, size: parseSize(f.header('X-Image-Size')),
           blob: f.blob, via: f.entry.via, depthRange: range.length === 2 && range.every(Number.isFinite) ? range : null};
  if (stats.pick && stats.pick.query !== f.query) clearPick();
  if (stats.probe && stats.probe.query !== f.query) {  // the readout was about another image
    stats.probe = null;
    el.probe.textContent = '';
  }
  if (failedKey === f.key) failedKey = null;
  f.entry.renderMs = stats.renderMs = Number(f.header('X-Render-Ms')) || 0;
  f.entry.encodeMs = stats.encodeMs = Number(f.header('X-Encode-Ms')) || 0;
  f.entry.size = shown.size.join('x');
  if (f.format === 'jpeg') {  // frames per second while moving, over the last second
    stats.frames.push(now);
    while (stats.frames[0] < now - 1000) stats.frames.shift();
    if (stats.frames.length > 1) stats.fps = ((stats.frames.length - 1) * 1000) / (now - stats.frames[0]);
  }
  stats.latencies.push(now - f.entry.since);
  if (stats.latencies.length > 2000) stats.latencies.shift();
  if (!failedKey) setStatus('');
  updateReadouts();
  if (f.format === 'png' && probeAt && shown.query === viewQuery(view)) probe();  // the value under a resting cursor
}

// The stages of the frames of requests `entries` (those painted), in ms: input (the oldest view change in the
// request until it was sent), network (the request's and the reply's travel: the reply's arrival less the server's
// time), wait (on the server, until its render started), render, encode (the rest of the answer), hold (the reply
// ready until its write started: the previous reply was being written), decode, paint (until the animation
// frame), and total (the oldest change until painted). The server's stages are known over the WebSocket only.
export function stages(entries) {
  return entries.filter((e) => e.ms !== undefined && e.decoded !== undefined).map((e) => {
    const s = e.server;
    const st = {input: e.t - e.first};
    if (s) {
      Object.assign(st, {
        network: e.net - s.wait - s.answer - s.hold,
        wait: s.wait,
        render: e.renderMs,
        encode: s.answer - e.renderMs,
        hold: s.hold,
      });
    } else {
      Object.assign(st, {network: e.net - e.renderMs - e.encodeMs, render: e.renderMs, encode: e.encodeMs});
    }
    return Object.assign(st, {decode: e.decoded - e.net, paint: e.ms - e.decoded, total: e.ms + e.t - e.first});
  });
}

// The median and 90th percentile of each stage of `list` (from stages()).
export function stageSummary(list) {
  const out = {};
  for (const k of list.length ? Object.keys(list[0]) : []) {
    const v = list.map((x) => x[k]).filter((x) => x !== undefined).sort((a, b) => a - b);
    const q = (p) => v[Math.min(v.length - 1, Math.floor(p * v.length))];
    out[k] = {median: q(0.5), p90: q(0.9)};
  }
  return out;
}

function parseSize(s) {
  const m = /^(\d+)x(\d+)$/.exec(s || '');
  return m ? [Number(m[1]), Number(m[2])] : view.size;
}

function setStatus(text) {
  el.status.textContent = text;
}

// ---- readouts ----------------------------------------------------------------------------------------------

function effectiveWindow() {
  if (view.window === 'auto') return lastWindow;
  if (view.window.preset) {
    const p = info.presets.find((x) => x.name === view.window.preset);
    return p ? [p.center, p.width] : lastWindow;
  }
  return [view.window.center, view.window.width];
}

function updateReadouts() {
  const tf = usesTf(modeOf(shown.query));
  const w = !tf && shown && shown.window;
  const units = info.units ? ` ${info.units}` : '';
  setText(el.windowNow, w ? `C ${num(w[0])} W ${num(w[1])}${units}` : '');
  const what = tf ? `  ${tfLabel()}` : w ? `  C ${num(w[0])} W ${num(w[1])}` : '';
  const range = shown.depthRange;
  el.depthLegend.hidden = !range;
  if (range) {
    setText($('depth-near'), `${num(round(range[0], 1))} mm`);
    setText($('depth-far'), `${num(round(range[1], 1))} mm`);
  }
  setText(
      el.overlay,
      `${view.mode.toUpperCase()}${what}\n` +
          `render ${stats.renderMs.toFixed(1)} ms · encode ${stats.encodeMs.toFixed(1)} ms · ${
              stats.fps ? stats.fps.toFixed(1) : '–'} fps\n` +
          `${shown.format} ${shown.size.join('×')} · ${shown.via === 'websocket' ? 'WebSocket' : 'HTTP'}` +
          (debug ? debugText() : ''));
}

function debugText() {
  const sum = stageSummary(stages(stats.sent.slice(-60)));
  return Object.entries(sum).map(([k, v]) => `\n${k.padEnd(8)} ${v.median.toFixed(1).padStart(6)} · p90 ${
                                    v.p90.toFixed(1).padStart(6)} ms`).join('');
}

// The transfer function shown: its name, shift and scale.
function tfLabel() {
  const name = view.tf && view.tf.json ? (tfDoc && tfDoc.name) || 'edited' : view.tf ? view.tf.preset : '';
  return `${name}${view.tfShift ? ` shift ${num(round(view.tfShift, 1))}` : ''}${
      view.tfScale !== 1 ? ` scale ${num(round(view.tfScale, 3))}` : ''}${view.shading ? '' : ' unshaded'}`;
}

function updateControls() {
  const labels = orientationLabels(view.azimuth, view.elevation);
  for (const k in orientEls) setText(orientEls[k], labels[k]);
  setText(
      el.viewNow,
      `azimuth ${view.azimuth.toFixed(1)}° · elevation ${view.elevation.toFixed(1)}° · ` +
          `zoom ${num(round(view.zoom, 3))}`);
  for (const b of document.querySelectorAll('#modes button')) setPressed(b, b.dataset.mode === view.mode);
  const tf = usesTf(view.mode);
  el.tfPanel.hidden = !tf;
  el.windowPanel.hidden = tf;
  el.depthColour.checked = view.depthColour;
  el.depthColour.disabled = !hasDepth(view.mode);
  el.shading.checked = view.shading;
  for (const b of el.tfPresets.querySelectorAll('button'))
    setPressed(b, !!view.tf && !view.tf.json && b.dataset.tf === view.tf.preset);
  setText(el.tfNow, tf ? tfLabel() : '');
  if (tf) drawTf();
  const wname = view.window === 'auto' ? 'auto' : view.window.preset || '';
  for (const b of el.presets.querySelectorAll('button')) setPressed(b, b.dataset.window === wname);
  setValue(el.slab, view.slab);
  setValue(el.slabOffset, view.slabOffset);
  setValue(el.perspective, view.perspective);
  const box = view.crop || info.dims.flatMap((n) => [0, n - 1]);
  el.crop.querySelectorAll('input').forEach((input, i) => setValue(input, box[i]));
  updateCropOutputs();
  setText($('slab-out'), view.slab > 0 ? `${view.slab} mm` : 'off');
  setText($('slab-offset-out'), `${view.slabOffset} mm`);
  el.slabOffset.disabled = !(view.slab > 0);
  setText($('perspective-out'), view.perspective > 0 ? `${view.perspective}°` : 'off');
  updateLinks();
}

// Download links: the wanted view, without the client id (a plain, repeatable URL).
function updateLinks() {
  if (!view.size) return;
  const q = viewQuery(view);
  el.dlPng.href = `/api/render?${q}&format=png`;
  el.dlNpy.href = `/api/render?${q}&format=npy`;
  const fmt = el.movieFormat.value;
  const frames = Math.max(2, Math.min(720, Math.round(Number(el.movieFrames.value) || 72)));
  el.dlMovie.href = `/api/movie?${q}&frames=${frames}&format=${fmt}`;
  el.dlMovie.download = `mipcast.${fmt}`;
  el.dlTf.href = `/api/tf?${tfQuery(view)}`;
  el.dlTf.download = `${(shownTf() && shownTf().name) || 'transfer-function'}.json`;
}

// ---- the value under the cursor (at rest, throttled, one probe in flight) --------------------------------

let probeAt = null, probeTimer = 0, probing = false;

function scheduleProbe(ev) {
  const rect = el.view.getBoundingClientRect();
  probeAt = [(ev.clientX - rect.left) / rect.width, (ev.clientY - rect.top) / rect.height];
  clearTimeout(probeTimer);
  probeTimer = setTimeout(probe, PROBE_MS);
}

async function probe() {
  if (probing || !probeAt || !shown || moving || drag || usesTf(modeOf(shown.query))) return;
  const [w, h] = shown.size;
  const c = Math.floor(probeAt[0] * w), r = Math.floor(probeAt[1] * h);
  if (c < 0 || r < 0 || c >= w || r >= h) return;
  const asked = probeAt, query = shown.query;
  probing = true;
  try {
    const res = await fetch(`/api/probe?${query}&c=${c}&r=${r}`, {cache: 'no-store'});
    if (!res.ok) throw new Error((await res.text()).trim());
    const p = await res.json();
    if (shown.query !== query) return;  // the image changed meanwhile: probed again below
    const units = p.units ? ` ${p.units}` : '';
    el.probe.textContent = p.inside ? `(${c}, ${r}) ${num(p.physical)}${units}` : '';
    stats.probe = {...p, c, r, query};
  } catch (err) {
    el.probe.textContent = `probe: ${err.message || err}`;
  } finally {
    probing = false;
    if (probeAt !== asked || shown.query !== query) probe();
  }
}


// ---- the transfer function (VRT) -----------------------------------------------------------------------------
// view.tf names a preset (its points from /api/tf) or carries a function (tf-json). The editor shows the function
// as rendered (moved by tf-shift and tf-scale, as the server moves it); an edit bakes the shift and scale into the
// points, so the request carries the edited function with shift 0 and scale 1.

const tfPresets = new Map();  // name -> the preset's JSON form, from /api/tf
let tfDoc = null;             // the function of view.tf.json, parsed
let histogram = null;         // /api/histogram: {range, counts}

async function loadPreset(name) {
  if (tfPresets.has(name)) return tfPresets.get(name);
  const res = await fetch(`/api/tf?tf=${encodeURIComponent(name)}`, {cache: 'no-store'});
  if (!res.ok) throw new Error((await res.text()).trim());
  tfPresets.set(name, await res.json());
  return tfPresets.get(name);
}

// The function before its shift and scale, if known yet.
function baseTf() {
  if (view.tf && view.tf.json) return tfDoc;
  return tfPresets.get(view.tf ? view.tf.preset : info.tf_default) || null;
}

// Every point value v moved to c + (v - c) * scale + shift, c the midpoint of the opacity curve's ends (vrt.hpp).
export function movedTf(tf, shift, scale) {
  const o = tf.opacity, c = (o[0][0] + o[o.length - 1][0]) / 2;
  const move = (v) => c + (v - c) * scale + shift;
  return {...tf, opacity: o.map(([v, a]) => [move(v), a]), color: tf.color.map(([v, ...rgb]) => [move(v), ...rgb])};
}

// The function rendered.
function shownTf() {
  const b = baseTf();
  return b && movedTf(b, view.tfShift, view.tfScale);
}

function selectPreset(name) {
  loadPreset(name).then(() => updateControls(), (err) => setStatus(`tf: ${err.message || err}`));
  change({mode: 'vrt', tf: {preset: name}, tfShift: 0, tfScale: 1}, false);
}

// Sets the function to `doc` (an edit, or a loaded file), with shift 0 and scale 1.
function setTf(doc, continuous) {
  tfDoc = doc;
  change({tf: {json: JSON.stringify(doc)}, tfShift: 0, tfScale: 1}, continuous);
}

// A copy of the function rendered, to edit (named as edited once).
function editableTf() {
  const t = structuredClone(shownTf());
  if (!(view.tf && view.tf.json)) t.name = `${t.name || 'function'}-edited`;
  return t;
}

// Linear interpolation of rows [[v, ...y]] at x (constant beyond the ends).
function interpolate(rows, x) {
  if (x <= rows[0][0]) return rows[0].slice(1);
  for (let i = 1; i < rows.length; i++) {
    if (x <= rows[i][0]) {
      const [a, b] = [rows[i - 1], rows[i]], t = (x - a[0]) / (b[0] - a[0] || 1);
      return a.slice(1).map((y, k) => y + (b[k + 1] - y) * t);
    }
  }
  return rows[rows.length - 1].slice(1);
}

const toHex = (rgb) => '#' + rgb.map((c) => Math.round(255 * Math.min(1, Math.max(0, c))).toString(16).padStart(2, '0')).join('');
const fromHex = (h) => [1, 3, 5].map((i) => round(parseInt(h.slice(i, i + 2), 16) / 255, 4));

// The editor's value axis: the volume's range; x in CSS pixels of the canvas.
function tfAxis(canvas) {
  const [lo, hi] = histogram ? histogram.range : info.range;
  const w = canvas.clientWidth || canvas.width, span = hi > lo ? hi - lo : 1;
  return {lo, hi, w, h: canvas.clientHeight || canvas.height, x: (v) => ((v - lo) / span) * w,
          v: (x) => lo + (x / w) * span};
}

function prepare(canvas) {
  const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr)) canvas.width = Math.round(w * dpr);
  if (canvas.height !== Math.round(h * dpr)) canvas.height = Math.round(h * dpr);
  const g = canvas.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  return g;
}

const POINT_R = 4;  // px: a point's radius; a pointer within 2 radii grabs it

// Draws the opacity curve over the histogram (log counts), and the colour stops.
function drawTf() {
  const tf = shownTf();
  if (!tf || el.tfPanel.hidden) return;
  const g = prepare(el.tfEditor), ax = tfAxis(el.tfEditor);
  if (histogram && histogram.counts.length) {
    const top = Math.log1p(Math.max(...histogram.counts)), n = histogram.counts.length;
    g.fillStyle = '#4a4d55';
    histogram.counts.forEach((c, i) => {
      const bh = (Math.log1p(c) / top) * (ax.h - 4);
      g.fillRect((i / n) * ax.w, ax.h - bh, ax.w / n + 0.5, bh);
    });
  }
  const y = (a) => ax.h - 2 - a * (ax.h - 4);
  const inside = tf.opacity.filter(([v]) => v >= ax.lo && v <= ax.hi);
  const line = [[ax.lo, interpolate(tf.opacity, ax.lo)[0]], ...inside, [ax.hi, interpolate(tf.opacity, ax.hi)[0]]];
  g.beginPath();
  line.forEach(([v, a], i) => (i ? g.lineTo : g.moveTo).call(g, ax.x(v), y(a)));
  g.strokeStyle = '#e6e6e6';
  g.lineWidth = 1.5;
  g.stroke();
  g.lineTo(ax.w, ax.h);
  g.lineTo(0, ax.h);
  g.fillStyle = 'rgb(230 230 230 / 12%)';
  g.fill();
  for (const [v, a] of inside) {
    g.beginPath();
    g.arc(ax.x(v), y(a), POINT_R, 0, 2 * Math.PI);
    g.fillStyle = toHex(interpolate(tf.color, v));
    g.fill();
    g.strokeStyle = '#fff';
    g.lineWidth = 1;
    g.stroke();
  }
  const c = prepare(el.tfColors), cx = tfAxis(el.tfColors);
  for (let x = 0; x < cx.w; x++) {
    c.fillStyle = toHex(interpolate(tf.color, cx.v(x + 0.5)));
    c.fillRect(x, 0, 1, cx.h);
  }
  for (const [v] of tf.color.filter(([v]) => v >= cx.lo && v <= cx.hi)) {
    c.strokeStyle = '#000';
    c.lineWidth = 3;
    c.strokeRect(cx.x(v) - 3, 1, 6, cx.h - 2);
    c.strokeStyle = '#fff';
    c.lineWidth = 1.5;
    c.strokeRect(cx.x(v) - 3, 1, 6, cx.h - 2);
  }
}

// The index of the row of `rows` whose handle is nearest (x, y) within reach, else -1 (y: null for the colour strip).
function nearest(rows, ax, x, y, yOf) {
  let best = -1, bestD = 2 * POINT_R;
  rows.forEach((row, i) => {
    if (row[0] < ax.lo || row[0] > ax.hi) return;
    const d = Math.hypot(ax.x(row[0]) - x, y === null ? 0 : yOf(row[1]) - y);
    if (d <= bestD) [best, bestD] = [i, d];
  });
  return best;
}

// A point's value stays strictly between its neighbours' (the file's rule: values increase).
function clampBetween(rows, i, v, ax) {
  const eps = (ax.hi - ax.lo) * 1e-4 || 1e-4;
  const lo = i > 0 ? rows[i - 1][0] + eps : -Infinity, hi = i < rows.length - 1 ? rows[i + 1][0] - eps : Infinity;
  return round(Math.min(hi, Math.max(lo, v)), 3);
}

let tfDrag = null;  // {kind: 'opacity'|'color', i, moved, x}

// The pointer in the canvas's drawing (CSS pixels of its content box).
function pointerAt(canvas, ev) {
  const r = canvas.getBoundingClientRect();
  return [ev.clientX - r.left - canvas.clientLeft, ev.clientY - r.top - canvas.clientTop];
}

el.tfEditor.addEventListener('contextmenu', (ev) => ev.preventDefault());
el.tfEditor.addEventListener('pointerdown', (ev) => {
  if (!shownTf()) return;
  const ax = tfAxis(el.tfEditor), [x, y] = pointerAt(el.tfEditor, ev);
  const yOf = (a) => ax.h - 2 - a * (ax.h - 4), aOf = (py) => Math.min(1, Math.max(0, (ax.h - 2 - py) / (ax.h - 4)));
  const tf = editableTf();
  const i = nearest(tf.opacity, ax, x, y, yOf);
  ev.preventDefault();
  if (ev.button === 2) {  // right-click removes a point (two stay)
    if (i >= 0 && tf.opacity.length > 2) {
      tf.opacity.splice(i, 1);
      setTf(tf, false);
    }
    return;
  }
  if (ev.button !== 0) return;
  let at = i;
  if (at < 0) {  // a click off the points adds one there
    const v = ax.v(x);
    at = tf.opacity.findIndex(([pv]) => pv > v);
    if (at < 0) at = tf.opacity.length;
    tf.opacity.splice(at, 0, [0, round(aOf(y), 4)]);
    tf.opacity[at][0] = clampBetween(tf.opacity, at, v, ax);
    setTf(tf, true);
  }
  tfDrag = {kind: 'opacity', i: at, aOf};
  el.tfEditor.setPointerCapture(ev.pointerId);
});
el.tfEditor.addEventListener('pointermove', (ev) => {
  if (!tfDrag || tfDrag.kind !== 'opacity') return;
  const ax = tfAxis(el.tfEditor), [x, y] = pointerAt(el.tfEditor, ev);
  const tf = editableTf(), i = tfDrag.i;
  tf.opacity[i] = [clampBetween(tf.opacity, i, ax.v(x), ax), round(tfDrag.aOf(y), 4)];
  setTf(tf, true);
});
el.tfEditor.addEventListener('dblclick', (ev) => {  // removes the point under the pointer (two stay)
  const ax = tfAxis(el.tfEditor), [x, y] = pointerAt(el.tfEditor, ev);
  const tf = editableTf(), i = nearest(tf.opacity, ax, x, y, (a) => ax.h - 2 - a * (ax.h - 4));
  if (i >= 0 && tf.opacity.length > 2) {
    tf.opacity.splice(i, 1);
    setTf(tf, false);
  }
});

el.tfColors.addEventListener('contextmenu', (ev) => ev.preventDefault());
el.tfColors.addEventListener('pointerdown', (ev) => {
  if (!shownTf()) return;
  const ax = tfAxis(el.tfColors), [x] = pointerAt(el.tfColors, ev);
  const tf = editableTf(), i = nearest(tf.color, ax, x, null);
  ev.preventDefault();
  if (ev.button === 2) {  // right-click removes a stop (one stays)
    if (i >= 0 && tf.color.length > 1) {
      tf.color.splice(i, 1);
      setTf(tf, false);
    }
    return;
  }
  if (ev.button !== 0) return;
  if (i < 0) {  // a click between stops adds one of the colour there
    const v = ax.v(x);
    let at = tf.color.findIndex(([cv]) => cv > v);
    if (at < 0) at = tf.color.length;
    tf.color.splice(at, 0, [0, ...interpolate(tf.color, v).map((c) => round(c, 4))]);
    tf.color[at][0] = clampBetween(tf.color, at, v, ax);
    setTf(tf, false);
    return;
  }
  tfDrag = {kind: 'color', i, moved: false, x};
  el.tfColors.setPointerCapture(ev.pointerId);
});
el.tfColors.addEventListener('pointermove', (ev) => {
  if (!tfDrag || tfDrag.kind !== 'color') return;
  const ax = tfAxis(el.tfColors), [x] = pointerAt(el.tfColors, ev);
  if (!tfDrag.moved && Math.abs(x - tfDrag.x) < 3) return;
  tfDrag.moved = true;
  const tf = editableTf();
  tf.color[tfDrag.i][0] = clampBetween(tf.color, tfDrag.i, ax.v(x), ax);
  setTf(tf, true);
});
el.tfColors.addEventListener('dblclick', (ev) => {
  const ax = tfAxis(el.tfColors), [x] = pointerAt(el.tfColors, ev);
  const tf = editableTf(), i = nearest(tf.color, ax, x, null);
  if (i >= 0 && tf.color.length > 1) {
    tf.color.splice(i, 1);
    setTf(tf, false);
  }
});
let colorStop = -1;  // the stop whose colour the picker edits
for (const canvas of [el.tfEditor, el.tfColors]) {
  const end = () => {
    if (!tfDrag) return;
    const d = tfDrag;
    tfDrag = null;
    if (d.kind === 'color' && !d.moved) {  // a click on a stop: its colour
      colorStop = d.i;
      el.tfColorInput.value = toHex(shownTf().color[d.i].slice(1));
      openColorPicker();
      return;
    }
    rest();
  };
  canvas.addEventListener('pointerup', end);
  canvas.addEventListener('pointercancel', end);
}
// The colour picker of a stop (a test replaces it to choose a colour without the system's dialog).
let openColorPicker = () => el.tfColorInput.click();
el.tfColorInput.addEventListener('input', () => {
  const tf = editableTf();
  if (colorStop < 0 || colorStop >= tf.color.length) return;
  tf.color[colorStop] = [tf.color[colorStop][0], ...fromHex(el.tfColorInput.value)];
  setTf(tf, true);
});
el.tfColorInput.addEventListener('change', rest);
el.shading.addEventListener('change', () => change({shading: el.shading.checked}, false));
el.depthColour.addEventListener('change', () => change({depthColour: el.depthColour.checked}, false));

// A transfer function file: checked and written back in the command's form by the server (/api/tf), then used.
el.tfFile.addEventListener('change', async () => {
  const file = el.tfFile.files[0];
  el.tfFile.value = '';
  if (!file) return;
  try {
    const text = await file.text();
    const res = await fetch(`/api/tf?tf-json=${encodeURIComponent(text)}`, {cache: 'no-store'});
    if (res.status === 414) throw new Error('too large');
    if (!res.ok) throw new Error((await res.text()).trim());
    tfDoc = await res.json();
    change({mode: 'vrt', tf: {json: JSON.stringify(tfDoc)}, tfShift: 0, tfScale: 1}, false);
  } catch (err) {
    setStatus(`${file.name}: ${err.message || err}`);
  }
});

// ---- picking: the sample that gave a MIP or MinIP pixel ------------------------------------------------------

let pickSeq = 0;

function clearPick() {
  stats.pick = null;
  el.pick.textContent = '';
  el.pickMark.hidden = true;
}

// Picks the pixel at (cx, cy) CSS pixels of the view, whose size is w x h.
async function pick(cx, cy, w, h) {
  if (!hasDepth(view.mode) || !view.size) return;
  const query = viewQuery(view), seq = ++pickSeq;
  const x = Math.max(0, Math.min(view.size[0] - 1, Math.floor((cx * view.size[0]) / w)));
  const y = Math.max(0, Math.min(view.size[1] - 1, Math.floor((cy * view.size[1]) / h)));
  try {
    const res = await fetch(`/api/pick?${query}&x=${x}&y=${y}`, {cache: 'no-store'});
    if (!res.ok) throw new Error((await res.text()).trim());
    const p = await res.json();
    if (seq !== pickSeq || query !== viewQuery(view)) return;  // another pick, or the view changed
    stats.pick = {...p, query};
    const units = p.units ? ` ${p.units}` : '';
    const f = (v) => num(round(v, 1));
    el.pick.textContent = p.hit
        ? `pick (${x}, ${y}): ${num(p.physical)}${units} at LPS (${p.position.map(f).join(', ')}) mm · voxel (${
              p.index.map(f).join(', ')}) · depth ${f(p.depth)} mm`
        : `pick (${x}, ${y}): no sample`;
    el.pickMark.style.left = `${(100 * cx) / w}%`;
    el.pickMark.style.top = `${(100 * cy) / h}%`;
    el.pickMark.hidden = false;
  } catch (err) {
    el.pick.textContent = `pick: ${err.message || err}`;
  }
}

// ---- input -------------------------------------------------------------------------------------------------

let drag = null;  // {kind: 'rotate'|'window'|'tf', x, y, start, moved}
const CLICK_PX = 3;  // a press that moves less is a click (a pick), not a drag

el.view.addEventListener('contextmenu', (ev) => ev.preventDefault());
el.view.addEventListener('pointerdown', (ev) => {
  if (ev.button !== 0 && ev.button !== 2) return;
  el.view.focus();
  el.view.setPointerCapture(ev.pointerId);
  const kind = ev.button === 2 || ev.shiftKey ? (usesTf(view.mode) ? 'tf' : 'window') : 'rotate';
  const w = effectiveWindow() || [(info.range[0] + info.range[1]) / 2, info.range[1] - info.range[0]];
  // The transfer function moves by its own width (within the volume's range) as the window does.
  const tf = shownTf(), o = tf && tf.opacity;
  const span = Math.min(o ? o[o.length - 1][0] - o[0][0] : Infinity, info.range[1] - info.range[0]) || 1;
  drag = {kind, x: ev.clientX, y: ev.clientY, moved: false,
          start: {azimuth: view.azimuth, elevation: view.elevation, w, shift: view.tfShift, scale: view.tfScale, span}};
  el.view.classList.add(kind === 'rotate' ? 'dragging' : 'windowing');
  ev.preventDefault();
});
el.view.addEventListener('pointermove', (ev) => {
  if (!drag) {
    scheduleProbe(ev);
    return;
  }
  // The latest position counts; the first of the moves the browser coalesced into this event is when the input
  // began to wait (for the latency's measure).
  const coalesced = ev.getCoalescedEvents ? ev.getCoalescedEvents() : [];
  if (!firstChange && coalesced.length) firstChange = Math.min(performance.now(), coalesced[0].timeStamp);
  const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
  if (!drag.moved && Math.hypot(dx, dy) < CLICK_PX) return;
  drag.moved = true;
  if (drag.kind === 'tf') {
    // As the window: right widens the function (scale by e^(dx/200)), down moves it to higher values (fewer opaque).
    const {shift, scale, span} = drag.start;
    change({tfScale: Number((scale * Math.exp(dx / 200)).toPrecision(6)),
            tfShift: Number((shift + (dy * span * scale) / 400).toPrecision(6))});
  } else if (drag.kind === 'rotate') {
    // The volume follows the pointer: dragging right turns its front to the right (azimuth decreases),
    // dragging down tilts its top toward the viewer (looking more from above).
    change({
      azimuth: drag.start.azimuth - dx * ROTATE_DEG_PER_PX,
      elevation: drag.start.elevation + dy * ROTATE_DEG_PER_PX
    });
  } else {
    // As in PACS viewers: right widens the window, down raises the centre (darker); both scale with the width.
    const [c0, w0] = drag.start.w;
    const width = Math.max(1e-3 * Math.max(1, info.range[1] - info.range[0]), w0 * Math.exp(dx / 200));
    change({window: {center: Number((c0 + (dy * w0) / 400).toPrecision(6)), width: Number(width.toPrecision(6))}});
  }
});
const endDrag = () => {
  if (!drag) return;
  const d = drag;
  drag = null;
  el.view.classList.remove('dragging', 'windowing');
  if (!d.moved && d.kind === 'rotate') {  // a click: the sample under it
    const r = el.view.getBoundingClientRect();
    pick(d.x - r.left, d.y - r.top, r.width, r.height);
  }
  rest();
};
el.view.addEventListener('pointerup', endDrag);
el.view.addEventListener('pointercancel', endDrag);
el.view.addEventListener('pointerleave', () => {
  probeAt = null;
  el.probe.textContent = '';
});
el.view.addEventListener('wheel', (ev) => {
  ev.preventDefault();
  const dy = ev.deltaMode === 1 ? ev.deltaY * 40 : ev.deltaY;  // lines to pixels
  change({zoom: view.zoom * Math.exp(-dy * 0.002)});
}, {passive: false});

document.addEventListener('keydown', (ev) => {
  if (/^(INPUT|SELECT|TEXTAREA)$/.test(ev.target.tagName) || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  const step = ev.shiftKey ? 1 : 5;
  const keys = {
    ArrowLeft: {azimuth: view.azimuth + step},
    ArrowRight: {azimuth: view.azimuth - step},
    ArrowUp: {elevation: view.elevation - step},
    ArrowDown: {elevation: view.elevation + step},
    '+': {zoom: view.zoom * 1.1},
    '=': {zoom: view.zoom * 1.1},
    '-': {zoom: view.zoom / 1.1},
  };
  if (!keys[ev.key]) return;
  ev.preventDefault();
  change(keys[ev.key]);
});

for (const b of document.querySelectorAll('#modes button')) b.addEventListener('click', () => setMode(b.dataset.mode));

function setMode(mode) {
  if (usesTf(mode) && !view.tf) return selectPreset(info.tf_default);
  change({mode}, false);
}
for (const b of document.querySelectorAll('[data-view]')) {
  b.addEventListener('click', () => {
    const [azimuth, elevation] = b.dataset.view.split(',').map(Number);
    change({azimuth, elevation}, false);
  });
}
$('fit').addEventListener('click', () => change({zoom: round(fitZoom(view), 4), perspective: 0}, false));
$('reset').addEventListener('click', () => change({azimuth: 0, elevation: 0, zoom: homeZoom}, false));
el.slab.addEventListener('input', () => change({slab: Number(el.slab.value)}));
el.slabOffset.addEventListener('input', () => change({slabOffset: Number(el.slabOffset.value)}));
el.perspective.addEventListener('input', () => change({perspective: Number(el.perspective.value)}));
for (const slider of [el.slab, el.slabOffset, el.perspective]) slider.addEventListener('change', rest);
el.movieFormat.addEventListener('change', updateLinks);
el.movieFrames.addEventListener('input', updateLinks);
$('crop-reset').addEventListener('click', () => change({crop: null}, false));

function setWindow(w) {
  change({window: w}, false);
}

// ---- setup -------------------------------------------------------------------------------------------------

function buildControls() {
  for (const p of info.presets) {
    const b = document.createElement('button');
    b.type = 'button';
    b.textContent = p.name;
    b.dataset.window = p.name;
    b.title = `${p.use} (C ${p.center}, W ${p.width})`;
    b.addEventListener('click', () => setWindow({preset: p.name}));
    el.presets.append(b);
  }
  el.presets.querySelector('[data-window=auto]').addEventListener('click', () => setWindow('auto'));
  const stops = info.depth_colors.map((c) => `rgb(${c.map((x) => Math.round(255 * x)).join(' ')})`);
  $('depth-bar').style.background = `linear-gradient(to right, ${stops.join(', ')})`;
  el.depthLegend.title = 'depth from the viewer: near (orange) to far (blue), the 1st to 99th percentile of the image';
  for (const p of info.tf_presets) {
    const b = document.createElement('button');
    b.type = 'button';
    b.textContent = p.name;
    b.dataset.tf = p.name;
    b.title = p.suits ? `transfer function ${p.name}` : `${p.name}: for CT in HU; this volume's values do not look so`;
    b.addEventListener('click', () => selectPreset(p.name));
    el.tfPresets.append(b);
  }
  fetch('/api/histogram?bins=256', {cache: 'no-store'})
      .then((res) => (res.ok ? res.json() : null))
      .then((h) => {
        histogram = h;
        drawTf();
      }, () => {});

  const C = info.dims.map((n, a) => ((n - 1) * info.spacing[a]) / 2);
  const diag = Math.ceil(2 * Math.hypot(...C));
  el.slab.max = diag;
  el.slabOffset.min = -Math.ceil(diag / 2);
  el.slabOffset.max = Math.ceil(diag / 2);

  // Crop: two sliders per index axis (i toward L, j toward P, k toward S).
  const names = [['i', 'R → L'], ['j', 'A → P'], ['k', 'I → S']];
  info.dims.forEach((n, a) => {
    const box = document.createElement('div');
    box.className = 'axis';
    const out = document.createElement('output');
    const label = document.createElement('label');
    label.textContent = `${names[a][0]} (${names[a][1]}) `;
    label.append(out);
    box.append(label);
    for (const side of ['lo', 'hi']) {
      const input = document.createElement('input');
      Object.assign(input, {type: 'range', min: 0, max: n - 1, step: 1, value: side === 'lo' ? 0 : n - 1});
      input.dataset.axis = a;
      input.dataset.side = side;
      input.setAttribute('aria-label', `crop ${names[a][0]} ${side === 'lo' ? 'first' : 'last'} voxel`);
      input.addEventListener('input', () => cropInput(input));
      input.addEventListener('change', rest);
      box.append(input);
    }
    el.crop.append(box);
  });
  updateCropOutputs();
}

function cropInput(input) {
  const inputs = [...el.crop.querySelectorAll('input')];
  const a = Number(input.dataset.axis);
  const [lo, hi] = inputs.filter((x) => Number(x.dataset.axis) === a);
  if (Number(lo.value) > Number(hi.value)) (input === lo ? hi : lo).value = input.value;
  const box = inputs.map((x) => Number(x.value));
  const full = info.dims.every((n, i) => box[2 * i] === 0 && box[2 * i + 1] === n - 1);
  change({crop: full ? null : box});
}

function updateCropOutputs() {
  for (const box of el.crop.querySelectorAll('.axis')) {
    const [lo, hi] = box.querySelectorAll('input');
    setText(box.querySelector('output'), `${lo.value} – ${hi.value}`);
  }
}

function measure() {
  const r = el.view.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  let w = Math.round(r.width * dpr), h = Math.round(r.height * dpr);
  const s = Math.min(1, MAX_SIDE / Math.max(w, h, 1));
  w = Math.max(1, Math.round(w * s));
  h = Math.max(1, Math.round(h * s));
  if (view.size && view.size[0] === w && view.size[1] === h) return;
  // The first zoom fits the volume's diagonal into the shorter side: no view direction crops it.
  if (!view.size) {
    homeZoom = round(Math.min(w, h) / Math.max(w, h), 4);
    change({size: [w, h], zoom: homeZoom}, false);
  } else {
    change({size: [w, h]});
  }
}

async function start() {
  try {
    const res = await fetch('/api/info', {cache: 'no-store'});
    if (!res.ok) throw new Error(`${res.status} ${await res.text()}`);
    info = await res.json();
  } catch (err) {
    setStatus(`info: ${err.message || err}`);
    return;
  }
  $('input').textContent = info.input;
  document.title = `mipcast · ${info.input}`;
  $('dims').textContent = `${info.dims.join(' × ')} voxels · ${info.spacing.map((s) => num(s)).join(' × ')} mm · ` +
      `${info.type} · ${num(info.range[0])} … ${num(info.range[1])}${info.units ? ` ${info.units}` : ''}`;
  buildControls();
  openSocket();
  new ResizeObserver(measure).observe(el.view);
  measure();
}

// ---- the test hook -----------------------------------------------------------------------------------------

window.mipcastViewer = {
  get info() {
    return info;
  },
  get view() {
    return structuredClone(view);
  },
  get query() {
    return view.size ? viewQuery(view) : null;
  },
  get shown() {
    return shown && {query: shown.query, format: shown.format, window: shown.window, size: shown.size,
                     depthRange: shown.depthRange};
  },
  get moving() {
    return moving;
  },
  get inFlight() {
    return inFlight || socketAwaits() ? 1 : 0;
  },
  get requests() {
    return stats.requests;
  },
  get replies() {
    return stats.replies;
  },
  get transport() {
    return stats.transport;
  },
  get socketOpen() {
    return !!socket;
  },
  get socketOpens() {
    return stats.socketOpens;
  },
  get socketClose() {
    return stats.socketClose;
  },
  get maxInFlight() {
    return stats.maxInFlight;
  },
  get sent() {
    return stats.sent.slice();
  },
  get lastFormat() {
    return stats.sent.length ? stats.sent[stats.sent.length - 1].format : null;
  },
  get formats() {
    return stats.sent.map((s) => s.format);
  },
  get fps() {
    return stats.fps;
  },
  get renderMs() {
    return stats.renderMs;
  },
  get encodeMs() {
    return stats.encodeMs;
  },
  get latencies() {
    return stats.latencies.slice();
  },
  get pick() {
    return stats.pick || null;
  },
  // The transfer function rendered (points moved by the shift and scale), and the histogram under it.
  get tf() {
    return shownTf();
  },
  get histogram() {
    return histogram;
  },
  // Replaces the colour stop's picker (the system's dialog) by `fn(input)`, which sets input.value and fires 'input'.
  setColorPicker(fn) {
    openColorPicker = () => fn(el.tfColorInput);
  },
  get probe() {
    return stats.probe || null;
  },
  get labels() {
    return Object.fromEntries(Object.entries(orientEls).map(([k, e]) => [k, e.textContent]));
  },
  // At rest: no movement, nothing in flight, and the image shows the wanted view losslessly.
  get settled() {
    return !!shown && !moving && !inFlight && !socketAwaits() && !decoding && !toPaint && shown.format === 'png' &&
        shown.query === viewQuery(view);
  },
  // The bytes of the image shown, base64.
  shownBytes: async () => {
    if (!shown) return null;
    const bytes = new Uint8Array(await shown.blob.arrayBuffer());
    let s = '';
    for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
    return btoa(s);
  },
  setView: (patch, continuous = false) => change(patch, continuous),
  stages,
  stageSummary,
  closeSocket: () => socket && socket.close(),  // as if the connection broke: on over HTTP, then it opens again
  viewQuery,
  movedTf,
  orientationLabels,
  camera,
};

start();
