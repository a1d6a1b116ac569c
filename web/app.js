// The browser demo: fetch the weights, run trials with the wasm engine, draw the results.
// Query parameters: data=URL of a JIGSAWS folder (default ../../shared/jigsaws, the data served
// next to the repository), weights=URL (or a weights file chosen on the page), trial=NAME, autorun=1 (runs that trial at once);
// live_weights=URL (a causal model for live mode, zero-delay or delayed; or a file chosen on the page), live_kin_weights=URL
// (the kinematics-only live model), live_model=mrgnet or kin (which live model Live takes), delay=SECONDS (the latency budget),
// live=1 (replays the trial live at once), speed=N or max, live_samples=N (stop after N samples).
import init, { load_weights, run_trial, load_live_weights, live_start, live_step, live_result, max_input_mib } from './pkg/mrgnet_web.js';

const params = new URLSearchParams(location.search);
const DATA = (params.get('data') || '../../shared/jigsaws').replace(/\/$/, '');
const WEIGHTS = params.get('weights') || '../weights/mrgnet_suturing_features.safetensors';
// The live models the page offers: MRG-Net (kinematics and video features) and Pure-Kin (a
// robot's kinematics only).
const LIVE_MODELS = {
  mrgnet: params.get('live_weights') || '../weights/mrgnet_suturing_causal_features.safetensors',
  kin: params.get('live_kin_weights') || '../weights/pure_kin_suturing_live.safetensors',
};
let liveWeights = LIVE_MODELS.mrgnet;
const PALETTE = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22', '#17becf',
  '#aec7e8', '#ffbb78', '#98df8a', '#ff9896', '#c5b0d5', '#c49c94'];
const $ = (id) => document.getElementById(id);
let info = null;
let descriptions = {};
let busy = false;
// Set once the engine has trapped: the module cannot run again, so nothing is enabled again.
let dead = false;

function status(text, fraction) {
  $('status').textContent = text;
  $('status').classList.remove('error');
  if (fraction !== undefined) $('progress').value = fraction;
}

function fail(text) {
  window.mrgnetError = text;
  status('Error: ' + text, 0);
  $('status').classList.add('error');
}

// What an exception says. A panic in the engine (a bug) ends as a WebAssembly trap, and the
// module cannot be used after it: its message is in the console (the engine's panic hook).
function errText(e) {
  if (e instanceof WebAssembly.RuntimeError) {
    dead = true;
    setControls(false);
    return `the engine stopped on an internal error (${e.message}; the browser console has its message): reload the page`;
  }
  return String(e.message || e);
}

// A trap inside an async export is thrown from the microtask that polls its future, not into
// the promise the page awaits (which then never settles): it is caught here instead.
for (const [event, error] of [['error', (ev) => ev.error], ['unhandledrejection', (ev) => ev.reason]]) {
  window.addEventListener(event, (ev) => {
    if (error(ev) instanceof WebAssembly.RuntimeError) fail(errText(error(ev)));
  });
}

function noWebGpu(reason) {
  const m = $('message');
  m.hidden = false;
  m.innerHTML = `<b>This browser cannot run the engine: ${esc(reason)}.</b><br>
    mrgnet runs on WebGPU compute shaders (WebGL has no compute, so there is no fallback).
    Use a browser with WebGPU: Chrome or Edge 113 or newer (on Linux, start it with
    <code>--enable-unsafe-webgpu</code> or enable <code>chrome://flags/#enable-unsafe-webgpu</code>),
    Safari 18 or newer, or Firefox with <code>dom.webgpu.enabled</code>. Without a GPU, Chrome's
    software adapter (SwiftShader) works too, slowly.`;
  $('controls').hidden = true;
  window.mrgnetNoWebGpu = reason;
}

// Text from files and weights (gesture names, descriptions, adapter names) as HTML shows it
// literally: a weights file named in the URL must not be able to put markup in the page.
function esc(v) {
  return String(v).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
}

async function fetchBytes(url, what, from, to) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${what}: ${url} answered ${r.status}`);
  // Content-Length is for progress only: a server that compresses the transfer sends fewer
  // bytes than the body has, so the chunks are kept as they come and joined at the end.
  const total = Number(r.headers.get('content-length')) || 0;
  if (!r.body || !total) return new Uint8Array(await r.arrayBuffer());
  const reader = r.body.getReader();
  const chunks = [];
  let got = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    chunks.push(value);
    got += value.length;
    status(`Loading ${what}… ${(got / 1e6).toFixed(1)} MB`, from + (to - from) * Math.min(1, got / total));
  }
  const out = new Uint8Array(got);
  let at = 0;
  for (const c of chunks) {
    out.set(c, at);
    at += c.length;
  }
  return out;
}

async function fetchText(url) {
  const r = await fetch(url);
  return r.ok ? r.text() : null;
}

// `rate`: the model's samples per second, for the time axis.
// `live`, during a live replay: { pushed, delay_s }, the samples pushed so far (those not yet
// final drawn hatched: each waits out the delay) and the delay, named on the prediction's row.
function drawRibbon(result, rate, live) {
  const c = $('ribbon');
  const rows = [];
  if (result.truth) rows.push(['Ground truth', result.truth]);
  const prediction = live && live.delay_s ? `Prediction, ${live.delay_s.toFixed(1)} s` : 'Prediction';
  rows.push([prediction, result.samples.map((s) => s.label)]);
  c.height = 30 + rows.length * 52;
  const g = c.getContext('2d');
  g.fillStyle = '#fff';
  g.fillRect(0, 0, c.width, c.height);
  const left = 120, width = c.width - left - 10, n = result.samples.length;
  g.font = '14px system-ui';
  rows.forEach(([name, labels], r) => {
    const y = 8 + r * 52;
    g.fillStyle = '#222';
    g.fillText(name, 8, y + 27, left - 12);
    for (let px = 0; px < width; px++) {
      const i = Math.floor(px * n / width), l = labels[i];
      // A sample pushed whose label waits for the delay: grey stripes.
      const waiting = live && l === undefined && i < live.pushed && r === rows.length - 1;
      g.fillStyle = l === undefined ? (waiting ? (px % 4 < 2 ? '#bbb' : '#ddd') : '#eee') : PALETTE[l % PALETTE.length];
      g.fillRect(left + px, y, 1, 42);
    }
  });
  const seconds = n / rate, step = seconds > 300 ? 60 : 10, y = 8 + rows.length * 52;
  g.fillStyle = '#222';
  g.font = '12px system-ui';
  for (let s = 0; s <= seconds; s += step) {
    const x = left + s / seconds * width;
    g.fillRect(x, y, 1, 5);
    g.fillText(String(s), x - 4, y + 17);
  }
  g.fillText('time (s)', 8, y + 17);
}

// A run's result (run_trial's or live_result's) on the page; `how` ends the summary line.
function render(result, title, how) {
  $('results').hidden = false;
  $('title').textContent = title;
  const m = result.metrics;
  $('summary').innerHTML = (m ? `accuracy <b>${m.accuracy.toFixed(1)}%</b> · edit <b>${m.edit.toFixed(1)}</b> · F1@10/25/50 ${m.f1_10.toFixed(1)} / ${m.f1_25.toFixed(1)} / ${m.f1_50.toFixed(1)} · ` : '')
    + `${result.samples.length} samples ${how} on ${esc(result.adapter)}`;
  drawRibbon(result, result.rate_hz);
  showLegend(result.gestures);
  showSegments(result.segments, result.source_rate_hz);
}

function showLegend(gestures) {
  $('legend').innerHTML = gestures.map((g, i) => `<span><i style="background:${PALETTE[i % PALETTE.length]}"></i>${esc(g)} ${esc(descriptions[g] || '')}</span>`).join('');
}

// `rate`: source frames per second (the segments' start and end are 30 Hz frame numbers).
function showSegments(segments, rate) {
  $('segments').querySelector('tbody').innerHTML = segments.map((s) =>
    `<tr><td>${s.start}</td><td>${s.end}</td><td>${((s.end + 1 - s.start) / rate).toFixed(1)}</td><td>${esc(s.gesture)} ${esc(descriptions[s.gesture] || '')}</td></tr>`).join('');
}

// One run or load at a time: the buttons and file inputs are off while `task` runs (a drop
// meanwhile is not taken), its error is shown, and they come back on after it.
async function exclusive(task) {
  if (busy || dead) return;
  busy = true;
  setControls(false);
  try {
    await task();
  } catch (e) {
    fail(errText(e));
  } finally {
    busy = false;
    setControls(true);
  }
}

// `trial` names the tensor of a split features file; null takes a one-tensor file whole and
// names the trial after the kinematics file, as `mrgnet predict` does. `kin` and `feat` are
// { name, bytes }, or null where the model does without; `tr`, the transcription, likewise.
async function run(trial, kin, feat, tr) {
  status(`Running ${trial ?? (kin ?? feat)?.name ?? 'your files'} on ${info.adapter}…`, 0.9);
  const start = performance.now();
  const result = await run_trial(trial ?? undefined, kin?.name, kin?.bytes, feat?.name, feat?.bytes, tr?.name, tr?.bytes);
  const ms = performance.now() - start;
  window.mrgnetResult = result;
  render(result, result.trial, `in ${(ms / 1000).toFixed(1)} s`);
  status(`Done: ${result.trial} in ${(ms / 1000).toFixed(1)} s.`, 1);
}

// Live mode's model: 'none' (no causal model to stream), 'available' (not fetched yet) or
// 'loaded'.
let liveState = 'none';
// What load_live_weights said of the live model (its variant, gestures, rate, features split,
// decision delay).
let liveInfo = null;

const LIVE_BUTTONS = ['run-live', 'run-files-live'];
// The live buttons' own titles, given back when a live model comes after none.
const LIVE_TITLES = Object.fromEntries(LIVE_BUTTONS.map((id) => [id, $(id).title]));

function noLive(e) {
  liveState = 'none';
  $('live-model').textContent = `none (${e.message || e})`;
  for (const id of LIVE_BUTTONS) {
    $(id).disabled = true;
    $(id).title = `live mode needs a causal model: ${e.message || e}`;
  }
}

// The live model is `li` (what load_live_weights said), from `source`.
function liveLoaded(li, source) {
  liveInfo = li;
  liveState = 'loaded';
  window.mrgnetLiveModel = li;
  for (const id of LIVE_BUTTONS) $(id).title = LIVE_TITLES[id];
  const delay = li.decision_delay ? `labels final ${li.decision_delay} samples late at most` : 'zero delay';
  $('live-model').textContent = `${li.variant} causal model (${delay}), ${li.sample_rate_hz.toFixed(1)} Hz, from ${source}`;
}

// Live mode's model, one of LIVE_MODELS, in place of the one before (a file of one's own
// included). It is fetched on its first use; here, only whether it is there.
async function chooseLive(which) {
  liveWeights = LIVE_MODELS[which];
  liveInfo = null;
  try {
    const head = await fetch(liveWeights, { method: 'HEAD' });
    if (!head.ok) throw new Error(`${liveWeights} answered ${head.status}`);
    liveState = 'available';
    for (const id of LIVE_BUTTONS) $(id).title = LIVE_TITLES[id];
    $('live-model').textContent = `${liveWeights} (fetched on the first live run)`;
  } catch (e) {
    noLive(e);
  }
}

// The buttons and file inputs off, or back on: the live buttons only where there is a live
// model, and nothing once the engine has trapped.
function setControls(on) {
  document.querySelectorAll('button, input[type=file], select').forEach((b) => (b.disabled = !on || dead || (liveState === 'none' && LIVE_BUTTONS.includes(b.id))));
}

// Live mode: the trial's samples arrive at the live model's sample rate (10 Hz; or faster),
// each pushed into the engine's stream; the prediction row of the ribbon grows as the labels
// come back. `source(liveInfo)` gives the trial's files: { trial (a name, or null as for own
// files), kin, feat, tr }, each file { name, bytes } or null.
function runLive(source) {
  return exclusive(async () => {
    if (liveState === 'none') throw new Error($('run-live').title || 'live mode needs a causal model');
    if (liveState === 'available') {
      const bytes = await fetchBytes(liveWeights, 'the live model', 0, 0.5);
      status('Uploading the live model to the GPU…', 0.5);
      let li;
      try {
        li = await load_live_weights(liveWeights, bytes);
      } catch (e) {
        noLive(e);
        throw e;
      }
      liveLoaded(li, liveWeights);
    }
    const { trial: wanted, kin, feat, tr } = await source(liveInfo);
    const limit = Number(params.get('live_samples')) || undefined;
    const trial = live_start(wanted ?? undefined, kin?.name, kin?.bytes, feat?.name, feat?.bytes, tr?.name, tr?.bytes, limit, $('delay').value === '' ? undefined : Number($('delay').value));
    const name = trial.trial;
    const speed = $('speed').value === 'max' ? Infinity : Number($('speed').value);
    const labels = [], period = 1000 / (liveInfo.sample_rate_hz * speed), start = performance.now();
    // The ribbon so far: the samples not yet final are left blank.
    let pushed = 0;
    const ribbon = () => drawRibbon({ truth: trial.truth, samples: Array.from({ length: trial.samples }, (_, i) => ({ label: labels[i] })) }, liveInfo.sample_rate_hz,
      { pushed, delay_s: trial.delay_s });
    // What an earlier run left (its segments) goes: this run's come when the input ends.
    $('results').hidden = false;
    $('title').textContent = `${name} (live)`;
    showLegend(trial.gestures);
    showSegments([], 1);
    let worst = 0;
    for (let t = 0; t < trial.samples; t++) {
      // Sample t arrives t periods after the start, not earlier.
      const wait = start + t * period - performance.now();
      if (wait > 0) await new Promise((r) => setTimeout(r, wait));
      // A delayed model's labels come a group at a time, drawn as they come; the summary names
      // the newest final label and how many samples ago it was.
      const began = performance.now();
      const finals = await live_step();
      pushed = t + 1;
      for (const f of finals) labels[f.sample] = f.label;
      worst = Math.max(worst, performance.now() - began);
      if (t % 5 === 0 || finals.length > 1 || t + 1 === trial.samples) {
        ribbon();
        const g = trial.gestures[labels[labels.length - 1]] ?? '…';
        const behind = labels.length ? t + 1 - labels.length : 0;
        const when = behind ? ` (${behind} sample${behind > 1 ? 's' : ''} ago)` : '';
        const delay = trial.delay_s ? ` · delay ${trial.delay_s.toFixed(1)} s` : '';
        $('summary').innerHTML = `sample ${t + 1} of ${trial.samples} · now <b>${esc(g)} ${esc(descriptions[g] || '')}</b>${when}${delay} · slowest push ${worst.toFixed(0)} ms`;
        status(`Live: ${name}, ${speed === Infinity ? 'as fast as possible' : speed + 'x real time'}…`, (t + 1) / trial.samples);
      }
    }
    // The end of the input: the labels a delayed model still owes (none at zero delay). Then
    // the replay as a whole, its segments and metrics (none for one stopped early).
    for (const f of (await live_step()) ?? []) labels[f.sample] = f.label;
    const whole = live_result();
    const how = `live in ${((performance.now() - start) / 1000).toFixed(1)} s, slowest push ${worst.toFixed(0)} ms,`;
    if (whole) render(whole, `${name} (live)`, how);
    else ribbon();
    window.mrgnetLive = { trial: name, labels, adapter: info.adapter, slowestMs: worst, result: whole, delay_s: trial.delay_s, lookahead: trial.lookahead };
    status(`Live replay of ${name} done: ${labels.length} labels, slowest push ${worst.toFixed(0)} ms${whole ? '' : ` (stopped after ${labels.length} of the trial's samples: no segments or metrics)`}.`, 1);
  });
}

// A data-folder trial's live replay: the live model's features are of the split it was trained
// with, as for the offline model.
function liveDataTrial(name) {
  return runLive(async (li) => ({ trial: name, ...(await trialFiles(name, li.features_split)) }));
}

// A data-folder trial's kinematics, features (of the weights' fold, else the one testing it)
// and transcription.
async function trialFiles(name, featuresSplit = info.features_split) {
  const entry = trials.find((t) => t.name === name);
  const split = featuresSplit || entry.test_split;
  const kinUrl = `${DATA}/Suturing/kinematics/AllGestures/${name}.txt.gz`;
  const featUrl = `${DATA}/Suturing/features/split_${split}.safetensors`;
  const kin = { name: kinUrl, bytes: await fetchBytes(kinUrl, 'kinematics', 0.5, 0.6) };
  const feat = { name: featUrl, bytes: await fetchBytes(featUrl, 'features', 0.6, 0.85) };
  // The transcription's bytes, decoded (and checked) by the engine as the CLI decodes them.
  const trUrl = `${DATA}/Suturing/transcriptions/${name}.txt`;
  const r = await fetch(trUrl);
  const tr = r.ok ? { name: trUrl, bytes: new Uint8Array(await r.arrayBuffer()) } : null;
  return { kin, feat, tr };
}

function runDataTrial(name) {
  return exclusive(async () => {
    const { kin, feat, tr } = await trialFiles(name);
    await run(name, kin, feat, tr);
  });
}

// A file of the user's: { name, bytes }, or null for none. It is checked against the engine's
// input cap before it is read (a file past it would take the page's memory), and a file that
// cannot be read says so.
async function ownFile(file) {
  if (!file) return null;
  const cap = max_input_mib();
  if (file.size > cap * 2 ** 20) throw new Error(`${file.name}: ${(file.size / 2 ** 20).toFixed(1)} MiB, more than the ${cap} MiB the page reads; run the mrgnet CLI on inputs this large`);
  try {
    return { name: file.name, bytes: new Uint8Array(await file.arrayBuffer()) };
  } catch (e) {
    throw new Error(`${file.name}: cannot be read (${e.message || e})`);
  }
}

// The user's own files, as chosen: which of them `model` needs (`uses_kinematics`,
// `uses_video`), the engine checks; a video-only model's trial is still named after the
// kinematics file, and features place a kinematics-only model's samples.
async function ownFiles() {
  const [k, f, t] = ['f-kin', 'f-feat', 'f-tr'].map((id) => $(id).files[0]);
  return { trial: $('f-name').value.trim() || null, kin: await ownFile(k), feat: await ownFile(f), tr: await ownFile(t) };
}

function runFiles() {
  return exclusive(async () => {
    const { trial, kin, feat, tr } = await ownFiles();
    await run(trial, kin, feat, tr);
  });
}

// What the page says of a loaded model, and which of the own-files inputs it takes.
function describe(info, source) {
  const speeds = info.speeds.length > 1 ? `run at speeds ${info.speeds.join(', ')}` : '';
  const parts = [info.members > 1 ? `an ensemble of ${info.members}` : '', speeds, info.min_segment > 1 ? `segments under ${info.min_segment} samples merged` : ''].filter(Boolean);
  const kind = parts.length ? `${info.variant} model (${parts.join(', ')})` : `${info.variant} model`;
  $('model').textContent = `${kind}, ${info.sample_rate_hz.toFixed(1)} Hz, from ${source}`;
  $('need-kin').textContent = info.uses_kinematics ? '' : ' (not used by this model)';
  $('need-feat').textContent = info.uses_video ? '' : ' (optional for this model: without them the kinematics place the samples)';
  return `Ready: ${kind}, ${info.gestures.length} gestures, on ${info.adapter}.`;
}

// A weights file of the user's (a training-tool .safetensors), in place of the page's model for
// every run until the page is reloaded; where it is refused, the model before stays and the
// input is cleared (so that choosing the same file again, mended, loads it).
function loadOwnWeights(file) {
  if (!file) return;
  return exclusive(async () => {
    try {
      const w = await ownFile(file);
      status(`Uploading ${w.name} to the GPU…`, 0.3);
      info = await load_weights(w.name, w.bytes);
    } catch (e) {
      $('f-weights').value = '';
      throw e;
    }
    window.mrgnetModel = info;
    status(describe(info, file.name), 0.5);
  });
}

// A causal weights file of the user's for live mode, in place of the live model for every live
// run until the page is reloaded; where it is refused, the live model before stays.
function loadOwnLiveWeights(file) {
  if (!file) return;
  return exclusive(async () => {
    let li;
    try {
      const w = await ownFile(file);
      status(`Uploading ${w.name} to the GPU (live model)…`, 0.3);
      li = await load_live_weights(w.name, w.bytes);
    } catch (e) {
      $('f-live-weights').value = '';
      throw e;
    }
    liveLoaded(li, file.name);
    status(`Ready for live mode: ${$('live-model').textContent}.`, 0.5);
  });
}

// The input a dropped file goes to, by what it holds, whatever its name: a safetensors file to
// the (offline) weights where its header has the training tool's `mrgnet` metadata (a live
// model is chosen in its own input: a causal model runs offline too), else to features, as an
// .npy file; a text file, plain or gzipped, by its first line: a transcription's is
// `start end G#`, a kinematics row 76 numbers.
async function slotOf(file) {
  const header = await safetensorsHeader(file);
  if (header) return typeof header.__metadata__?.mrgnet === 'string' ? 'f-weights' : 'f-feat';
  try {
    const magic = new Uint8Array(await file.slice(0, 6).arrayBuffer());
    if (String.fromCharCode(...magic) === '\x93NUMPY') return 'f-feat';
    const gzip = magic[0] === 0x1f && magic[1] === 0x8b;
    const reader = (gzip ? file.stream().pipeThrough(new DecompressionStream('gzip')) : file.stream()).getReader();
    const text = new TextDecoder();
    let head = '';
    while (head.length < 65536 && !/\S.*\n/.test(head)) {
      const { done, value } = await reader.read();
      if (done) break;
      head += text.decode(value, { stream: true });
    }
    reader.cancel();
    const fields = head.trim().split('\n')[0].trim().split(/\s+/);
    return fields.length === 3 && /^G\d+$/i.test(fields[2]) ? 'f-tr' : 'f-kin';
  } catch {
    return 'f-kin';
  }
}

// A safetensors file's header (its first 8 bytes are the JSON header's length), or null for a
// file that is not one.
async function safetensorsHeader(file) {
  try {
    const n = Number(new DataView(await file.slice(0, 8).arrayBuffer()).getBigUint64(0, true));
    if (n < 2 || n > 2 ** 24 || 8 + n > file.size) return null;
    const header = JSON.parse(await file.slice(8, 8 + n).text());
    return header && typeof header === 'object' && !Array.isArray(header) ? header : null;
  } catch {
    return null;
  }
}

let trials = [];

async function main() {
  // Nothing to choose or click until the model is up and the handlers are set.
  setControls(false);
  if (!navigator.gpu) return noWebGpu('navigator.gpu is missing (no WebGPU)');
  const adapter = await navigator.gpu.requestAdapter();
  if (!adapter) return noWebGpu('WebGPU is present but offered no adapter');
  status('Loading the engine…', 0.05);
  await init();
  const weights = await fetchBytes(WEIGHTS, 'weights', 0.05, 0.45);
  status('Uploading the weights to the GPU…', 0.45);
  info = await load_weights(WEIGHTS, weights);
  $('adapter').textContent = `${info.adapter} — ${info.selection}`;
  const defs = await fetchText(`${DATA}/gestures_definitions.txt`);
  if (defs) for (const m of defs.matchAll(/"([^"]+)"\s*:\s*"(G\d+)"/g)) descriptions[m[2]] = m[1];
  trials = (await (await fetch('trials.json')).json()).trials;
  $('trial').innerHTML = trials.map((t) => `<option>${esc(t.name)}</option>`).join('');
  const wanted = params.get('trial');
  if (wanted) $('trial').value = wanted;
  $('run-trial').onclick = () => runDataTrial($('trial').value);
  $('run-live').onclick = () => liveDataTrial($('trial').value);
  // A speed the menu lacks (speed=2) is added to it, rather than leaving it empty; one that is
  // not a positive number is ignored.
  const wantSpeed = params.get('speed');
  if (wantSpeed && (wantSpeed === 'max' || Number(wantSpeed) > 0)) {
    if (![...$('speed').options].some((o) => o.value === wantSpeed)) $('speed').add(new Option(`${wantSpeed}x`, wantSpeed));
    $('speed').value = wantSpeed;
  }
  const wantDelay = params.get('delay');
  if (wantDelay !== null && wantDelay !== '' && Number(wantDelay) >= 0) {
    const same = (o) => o.value !== '' && Number(o.value) === Number(wantDelay);
    if (![...$('delay').options].some(same)) $('delay').add(new Option(`${wantDelay} s`, wantDelay));
    $('delay').value = [...$('delay').options].find(same).value;
  }
  if (params.get('live_model') in LIVE_MODELS) $('live-choice').value = params.get('live_model');
  await chooseLive($('live-choice').value);
  $('live-choice').onchange = () => exclusive(() => chooseLive($('live-choice').value));
  $('run-files').onclick = runFiles;
  $('run-files-live').onclick = () => runLive(ownFiles);
  $('f-weights').onchange = () => loadOwnWeights($('f-weights').files[0]);
  $('f-live-weights').onchange = () => loadOwnLiveWeights($('f-live-weights').files[0]);
  const drop = $('drop');
  // While a run goes on (the file inputs are off), the zone takes no drop: the cursor says so.
  drop.ondragover = (e) => {
    e.preventDefault();
    e.dataTransfer.dropEffect = busy || dead ? 'none' : 'copy';
    if (!busy && !dead) drop.classList.add('over');
  };
  drop.ondragleave = () => drop.classList.remove('over');
  drop.ondrop = async (e) => {
    e.preventDefault();
    drop.classList.remove('over');
    if (busy || dead) return;
    // The list is read before the first await: the browser empties it once the handler yields.
    for (const file of [...e.dataTransfer.files]) {
      const id = await slotOf(file);
      // A run started meanwhile (a click while the file was read) takes the rest of the drop.
      if (busy || dead) return;
      const dt = new DataTransfer();
      dt.items.add(file);
      $(id).files = dt.files;
      if (id === 'f-weights') await loadOwnWeights(file);
    }
    window.mrgnetDropped = true;
  };
  status(describe(info, WEIGHTS), 0.5);
  setControls(true);
  if (params.get('autorun')) await runDataTrial($('trial').value);
  if (params.get('live')) await liveDataTrial($('trial').value);
}

main().catch((e) => fail(errText(e)));
