// End-to-end test of the browser demo: serve the page on 127.0.0.1 (next to the data, as a user
// would), run a real trial in headless Chromium on WebGPU (SwiftShader), and check that every
// sample's label equals the native engine's and the logits agree within 1e-4; run one's own
// files and weights file as `mrgnet predict` runs them; replay trials live as the native stream.
// Then check that a browser without WebGPU gets the explanation instead of a blank page.
import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, readFileSync, mkdirSync, existsSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { gzipSync, gunzipSync } from 'node:zlib';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const here = path.dirname(fileURLToPath(import.meta.url));
const repo = path.resolve(here, '../..');
const parent = path.dirname(repo);
const trial = process.env.MRGNET_WEB_TRIAL || 'Suturing_B001';
const port = 8000 + Math.floor(Math.random() * 1000);
const chromiumPath = process.env.CHROMIUM || '/usr/bin/chromium';
// Cargo's output folder: CARGO_TARGET_DIR when set, as cargo run from the repo root uses it.
const cargoTarget = path.resolve(repo, process.env.CARGO_TARGET_DIR || 'target');
const engine = process.env.MRGNET_BIN
  || [path.join(cargoTarget, 'release/mrgnet'), path.join(cargoTarget, 'debug/mrgnet')].find(existsSync);
const baseArgs = ['--no-sandbox', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync', '--disable-quic'];
let passed = 0, failed = 0;

function check(name, ok, detail = '') {
  if (ok) { passed++; console.log(`ok   ${name}`); } else { failed++; console.log(`FAIL ${name} ${detail}`); }
}

if (!existsSync(path.join(parent, 'shared/jigsaws/Suturing'))) {
  console.log(`no JIGSAWS data at ${path.join(parent, 'shared/jigsaws')}: the browser test needs it`);
  process.exit(1);
}
if (!engine) { console.log('build the native engine first (cargo build)'); process.exit(1); }

// A safetensors file of `rows` first rows of `names` (each [T, ...]) of `file`, renamed by `rename`.
function firstRows(file, names, rows, rename) {
  const b = readFileSync(file);
  const n = Number(b.readBigUInt64LE(0));
  const header = JSON.parse(b.subarray(8, 8 + n).toString('utf8'));
  const size = { F16: 2, F32: 4, I32: 4, I64: 8 };
  const out = {}, parts = [];
  let offset = 0;
  for (const name of names) {
    const { dtype, shape, data_offsets: [from] } = header[name];
    const bytes = Math.min(rows, shape[0]) * shape.slice(1).reduce((a, d) => a * d, 1) * size[dtype];
    out[rename(name)] = { dtype, shape: [Math.min(rows, shape[0]), ...shape.slice(1)], data_offsets: [offset, offset + bytes] };
    parts.push(b.subarray(8 + n + from, 8 + n + from + bytes));
    offset += bytes;
  }
  let json = JSON.stringify(out);
  json += ' '.repeat((8 - (json.length % 8)) % 8);
  const len = Buffer.alloc(8);
  len.writeBigUInt64LE(BigInt(json.length));
  return Buffer.concat([len, Buffer.from(json), ...parts]);
}

// The native engine's answer for the same input.
const out = mkdtempSync(path.join(tmpdir(), 'mrgnet-web-'));
execFileSync(engine, ['predict', '--trial', trial, '--data', path.join(parent, 'shared/jigsaws'), '--out', out], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
const native = JSON.parse(readFileSync(path.join(out, 'predictions.json'), 'utf8'));

const server = spawn('python3', ['-m', 'http.server', String(port), '--bind', '127.0.0.1', '--directory', parent], { stdio: 'ignore' });
const url = `http://127.0.0.1:${port}/${path.basename(repo)}/web/index.html`;
try {
  for (let i = 0; i < 50; i++) {
    try { if ((await fetch(url)).ok) break; } catch { await new Promise((r) => setTimeout(r, 200)); }
  }
  const browser = await chromium.launch({ executablePath: chromiumPath, headless: true, args: [...baseArgs, '--enable-unsafe-webgpu'] });
  const page = await browser.newPage({ viewport: { width: 1300, height: 1000 } });
  page.on('console', (m) => { if (m.type() === 'error') console.log('  page:', m.text()); });
  const start = Date.now();
  await page.goto(`${url}?trial=${trial}&autorun=1`);
  await page.waitForFunction(() => window.mrgnetResult || window.mrgnetError || window.mrgnetNoWebGpu, null, { timeout: 15 * 60 * 1000 });
  const state = await page.evaluate(() => ({ result: window.mrgnetResult, error: window.mrgnetError, noGpu: window.mrgnetNoWebGpu }));
  check('the page ran the trial on WebGPU', !!state.result, state.error || state.noGpu || '');
  if (state.result) {
    const web = state.result;
    console.log(`     ${trial}: ${web.samples.length} samples in ${((Date.now() - start) / 1000).toFixed(0)} s (page load included) on ${web.adapter}`);
    check('same number of samples as the native engine', web.samples.length === native.samples.length, `${web.samples.length} vs ${native.samples.length}`);
    const n = Math.min(web.samples.length, native.samples.length);
    let sameLabels = 0, maxDiff = 0;
    for (let i = 0; i < n; i++) {
      if (web.samples[i].label === native.samples[i].label) sameLabels++;
      web.samples[i].logits.forEach((v, j) => { maxDiff = Math.max(maxDiff, Math.abs(v - native.samples[i].logits[j]) / Math.max(1, Math.abs(native.samples[i].logits[j]))); });
    }
    check('every sample has the native label', sameLabels === n, `${sameLabels}/${n}`);
    check('logits within 1e-4 of the native engine', maxDiff <= 1e-4, `max relative difference ${maxDiff.toExponential(2)}`);
    console.log(`     labels ${sameLabels}/${n} identical, max logit difference ${maxDiff.toExponential(2)}`);
    check('metrics shown match the native engine', Math.abs(web.metrics.accuracy - native.metrics.accuracy) < 1e-9, `${web.metrics.accuracy} vs ${native.metrics.accuracy}`);
    const shown = await page.textContent('#summary');
    check('the page shows accuracy, edit and the adapter', /accuracy/.test(shown) && /edit/.test(shown) && shown.includes(web.adapter), shown);
    mkdirSync(path.join(repo, 'out'), { recursive: true });
    await page.screenshot({ path: path.join(repo, 'out/web-demo.png'), fullPage: true });
    // The user's own files, read as `mrgnet predict` reads them: a features file of one tensor
    // (the trial's first 150 rows, named otherwise), taken whole with no trial name given, the
    // trial named after the kinematics file, a gzipped transcription cut to those rows. Then a
    // features file that is not one is refused on the page, naming it.
    const data = path.join(parent, 'shared/jigsaws/Suturing');
    const own = mkdtempSync(path.join(tmpdir(), 'mrgnet-own-'));
    const ownFeat = path.join(own, 'mine.safetensors'), ownTr = path.join(own, 'labels.txt.gz');
    const feats = firstRows(path.join(data, 'features/split_1.safetensors'), [trial, `${trial}.frames`], 150, (n) => n.replace(trial, 'x'));
    writeFileSync(ownFeat, feats);
    const header = JSON.parse(feats.subarray(8, 8 + Number(feats.readBigUInt64LE(0))).toString('utf8'));
    const lastFrame = feats.readInt32LE(8 + Number(feats.readBigUInt64LE(0)) + header['x.frames'].data_offsets[1] - 4);
    const cut = readFileSync(path.join(data, `transcriptions/${trial}.txt`), 'utf8').trim().split('\n').map((l) => l.trim().split(/\s+/))
      .filter(([start]) => Number(start) <= lastFrame).map(([start, end, g]) => `${start} ${Math.min(Number(end), lastFrame)} ${g}`);
    writeFileSync(ownTr, gzipSync(cut.join('\n') + '\n'));
    const ownKin = path.join(data, `kinematics/AllGestures/${trial}.txt.gz`);
    const ownOut = mkdtempSync(path.join(tmpdir(), 'mrgnet-own-out-'));
    execFileSync(engine, ['predict', '--kinematics', ownKin, '--features', ownFeat, '--transcription', ownTr, '--out', ownOut], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
    const nativeOwn = JSON.parse(readFileSync(path.join(ownOut, 'predictions.json'), 'utf8'));
    await page.click('details > summary');
    await page.setInputFiles('#f-kin', ownKin);
    await page.setInputFiles('#f-feat', ownFeat);
    await page.setInputFiles('#f-tr', ownTr);
    await page.evaluate(() => { window.mrgnetResult = undefined; window.mrgnetError = undefined; });
    await page.click('#run-files');
    await page.waitForFunction(() => window.mrgnetResult || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
    const mine = await page.evaluate(() => ({ result: window.mrgnetResult, error: window.mrgnetError }));
    const ownSame = mine.result ? mine.result.samples.filter((s, i) => s.label === nativeOwn.samples[i]?.label).length : 0;
    check('own files (one tensor, no trial name, a gzipped transcription) run as mrgnet predict runs them',
      !!mine.result && mine.result.trial === trial && mine.result.samples.length === nativeOwn.samples.length && ownSame === nativeOwn.samples.length
        && Math.abs(mine.result.metrics.accuracy - nativeOwn.metrics.accuracy) < 1e-9,
      mine.error || `${mine.result?.trial}: ${ownSame}/${nativeOwn.samples.length} labels of ${mine.result?.samples.length}`);
    writeFileSync(ownFeat, 'not a safetensors file');
    await page.setInputFiles('#f-feat', ownFeat);
    await page.evaluate(() => { window.mrgnetError = undefined; });
    await page.click('#run-files');
    await page.waitForFunction(() => window.mrgnetError, null, { timeout: 60000 });
    const said = await page.textContent('#status');
    check('a bad features file of one\'s own is refused on the page, naming it', /mine\.safetensors/.test(said), said);
    // A weights file of one's own, chosen on the page: the kinematics-only test model runs the
    // kinematics and the cut transcription with no features file, as `mrgnet predict` runs them.
    // Then a frames-mode model is refused at load, naming its file, and the model before stays.
    const pk = path.join(repo, 'tests/fixtures/features_pure_kin.weights.safetensors');
    const pkOut = mkdtempSync(path.join(tmpdir(), 'mrgnet-own-kin-'));
    execFileSync(engine, ['predict', '--weights', pk, '--kinematics', ownKin, '--transcription', ownTr, '--out', pkOut], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
    const nativePk = JSON.parse(readFileSync(path.join(pkOut, 'predictions.json'), 'utf8'));
    await page.evaluate(() => { window.mrgnetModel = undefined; window.mrgnetError = undefined; });
    await page.setInputFiles('#f-weights', pk);
    await page.waitForFunction(() => window.mrgnetModel || window.mrgnetError, null, { timeout: 60000 });
    await page.setInputFiles('#f-feat', []);
    await page.evaluate(() => { window.mrgnetResult = undefined; });
    await page.click('#run-files');
    await page.waitForFunction(() => window.mrgnetResult || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
    const kinOnly = await page.evaluate(() => ({ result: window.mrgnetResult, error: window.mrgnetError }));
    const pkSame = kinOnly.result ? kinOnly.result.samples.filter((s, i) => s.label === nativePk.samples[i]?.label).length : 0;
    check('own weights (a kinematics-only model) run own kinematics without features, as mrgnet predict runs them',
      !!kinOnly.result && kinOnly.result.samples.length === nativePk.samples.length && pkSame === nativePk.samples.length
        && Math.abs(kinOnly.result.metrics.accuracy - nativePk.metrics.accuracy) < 1e-9,
      kinOnly.error || `${pkSame}/${nativePk.samples.length} labels of ${kinOnly.result?.samples.length}`);
    await page.evaluate(() => { window.mrgnetError = undefined; });
    await page.setInputFiles('#f-weights', path.join(repo, 'tests/fixtures/frames_mrgnet.weights.safetensors'));
    await page.waitForFunction(() => window.mrgnetError, null, { timeout: 60000 });
    const refused = await page.textContent('#status'), kept = await page.textContent('#model');
    await page.evaluate(() => { window.mrgnetResult = undefined; window.mrgnetError = undefined; });
    await page.click('#run-files');
    await page.waitForFunction(() => window.mrgnetResult || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
    const after = await page.evaluate(() => ({ result: window.mrgnetResult, error: window.mrgnetError }));
    const keptSame = after.result ? after.result.samples.filter((s, i) => s.label === nativePk.samples[i]?.label).length : 0;
    check('a frames-mode weights file is refused at load, naming it, and the model before still runs',
      /frames_mrgnet\.weights\.safetensors: a frames-mode model/.test(refused) && /^pure_kin model/.test(kept) && !!after.result && keptSame === nativePk.samples.length
        && after.result.samples.length === nativePk.samples.length,
      `${refused} | ${kept} | ${after.error || `${keptSame}/${nativePk.samples.length} labels`}`);
    // Live mode over one's own files: the shipped zero-delay model streams the cut trial, each
    // label as `mrgnet predict` gives it with that model (a zero-delay stream is its offline run).
    writeFileSync(ownFeat, feats);
    const causal = path.join(repo, 'weights/mrgnet_suturing_causal_features.safetensors');
    const liveOwnOut = mkdtempSync(path.join(tmpdir(), 'mrgnet-own-live-'));
    execFileSync(engine, ['predict', '--weights', causal, '--kinematics', ownKin, '--features', ownFeat, '--transcription', ownTr, '--out', liveOwnOut], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
    const nativeLiveOwn = JSON.parse(readFileSync(path.join(liveOwnOut, 'predictions.json'), 'utf8'));
    await page.setInputFiles('#f-feat', ownFeat);
    await page.selectOption('#speed', 'max');
    await page.evaluate(() => { window.mrgnetLive = undefined; window.mrgnetError = undefined; });
    await page.click('#run-files-live');
    await page.waitForFunction(() => window.mrgnetLive || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
    const lo = await page.evaluate(() => ({ live: window.mrgnetLive, error: window.mrgnetError }));
    const loSame = lo.live ? lo.live.labels.filter((l, i) => l === nativeLiveOwn.samples[i]?.label).length : 0;
    check('own files replay live, every label as mrgnet predict gives it with the live model',
      !!lo.live && lo.live.trial === trial && lo.live.labels.length === nativeLiveOwn.samples.length && loSame === nativeLiveOwn.samples.length,
      lo.error || `${lo.live?.trial}: ${loSame}/${nativeLiveOwn.samples.length} of ${lo.live?.labels.length}`);
    // The offline and the live model share the page's one device.
    const devices = await page.evaluate(() => window.mrgnetLiveModel?.devices);
    check('the offline and the live model share one device', devices === 1, `${devices} devices created`);
    const whole = lo.live?.result, shownSegs = await page.locator('#segments tbody tr').count();
    check('a whole live replay ends with mrgnet predict\'s segments and metrics, shown',
      !!whole && JSON.stringify(whole.segments) === JSON.stringify(nativeLiveOwn.segments) && Math.abs(whole.metrics.edit - nativeLiveOwn.metrics.edit) < 1e-9
        && shownSegs === nativeLiveOwn.segments.length,
      `${whole?.segments.length} segments (${shownSegs} shown) against ${nativeLiveOwn.segments.length}, edit ${whole?.metrics?.edit} against ${nativeLiveOwn.metrics.edit}`);
    // A live model of one's own: an offline one is refused at load, naming its file; then the
    // kinematics-only zero-delay test model streams own kinematics, each label as `mrgnet
    // predict` gives it with that model.
    await page.evaluate(() => { window.mrgnetError = undefined; });
    await page.setInputFiles('#f-live-weights', pk);
    await page.waitForFunction(() => window.mrgnetError, null, { timeout: 60000 });
    const liveRefused = await page.textContent('#status');
    const pkzd = path.join(repo, 'tests/fixtures/features_pure_kin_zero_delay.weights.safetensors');
    const pkzdOut = mkdtempSync(path.join(tmpdir(), 'mrgnet-own-live-kin-'));
    execFileSync(engine, ['predict', '--weights', pkzd, '--kinematics', ownKin, '--transcription', ownTr, '--out', pkzdOut], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
    const nativePkzd = JSON.parse(readFileSync(path.join(pkzdOut, 'predictions.json'), 'utf8'));
    await page.evaluate(() => { window.mrgnetLiveModel = undefined; window.mrgnetError = undefined; });
    await page.setInputFiles('#f-live-weights', pkzd);
    await page.waitForFunction(() => window.mrgnetLiveModel || window.mrgnetError, null, { timeout: 60000 });
    await page.setInputFiles('#f-feat', []);
    await page.evaluate(() => { window.mrgnetLive = undefined; window.mrgnetError = undefined; });
    await page.click('#run-files-live');
    await page.waitForFunction(() => window.mrgnetLive || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
    const lk = await page.evaluate(() => ({ live: window.mrgnetLive, error: window.mrgnetError, shown: document.getElementById('live-model').textContent }));
    const lkSame = lk.live ? lk.live.labels.filter((l, i) => l === nativePkzd.samples[i]?.label).length : 0;
    check('an offline model is refused as the live model, naming it; a live model of one\'s own streams own files as mrgnet predict runs them',
      /features_pure_kin\.weights\.safetensors: streaming needs a causal model/.test(liveRefused) && !!lk.live && /^pure_kin causal model \(zero delay\)/.test(lk.shown)
        && lk.live.labels.length === nativePkzd.samples.length && lkSame === nativePkzd.samples.length,
      `${liveRefused} | ${lk.error || `${lk.shown}: ${lkSame}/${nativePkzd.samples.length} of ${lk.live?.labels.length}`}`);
    // Dropped files go to their inputs by what they hold, not their names (the inputs emptied
    // first): a short plain kinematics file, a gzipped transcription and a features file, none
    // named as their kind, then a weights file (loaded at once).
    const kinText = gunzipSync(readFileSync(ownKin)).toString().split('\n').slice(0, 40).join('\n');
    const dropped = await page.evaluate(async ([kin, tr, feat, w]) => {
      window.mrgnetDropped = false;
      window.mrgnetModel = undefined;
      for (const id of ['f-kin', 'f-feat', 'f-tr', 'f-weights']) document.getElementById(id).value = '';
      const dt = new DataTransfer();
      dt.items.add(new File([kin], 'a.dat'));
      dt.items.add(new File([new Uint8Array(tr)], 'b.dat'));
      dt.items.add(new File([new Uint8Array(feat)], 'c.dat'));
      dt.items.add(new File([new Uint8Array(w)], 'd.dat'));
      document.getElementById('drop').dispatchEvent(new DragEvent('drop', { dataTransfer: dt, bubbles: true, cancelable: true }));
      for (let i = 0; i < 600 && !window.mrgnetDropped; i++) await new Promise((r) => setTimeout(r, 100));
      const slot = (id) => document.getElementById(id).files[0]?.name;
      return { kin: slot('f-kin'), tr: slot('f-tr'), feat: slot('f-feat'), weights: slot('f-weights'), model: window.mrgnetModel?.variant };
    }, [kinText, [...readFileSync(ownTr)], [...feats], [...readFileSync(pk)]]);
    await page.screenshot({ path: path.join(repo, 'out/web-own-files.png'), fullPage: true });
    check('dropped files go to the input their contents say', dropped.kin === 'a.dat' && dropped.tr === 'b.dat' && dropped.feat === 'c.dat' && dropped.weights === 'd.dat' && dropped.model === 'pure_kin', JSON.stringify(dropped));
    // Without a live model the live buttons are off, and stay off after a run.
    const p5 = await browser.newPage();
    p5.on('console', (m) => { if (m.type() === 'error') console.log('  page:', m.text()); });
    await p5.goto(`${url}?weights=../tests/fixtures/features_pure_kin.weights.safetensors&live_weights=../missing.safetensors`);
    await p5.waitForFunction(() => /^Ready/.test(document.getElementById('status').textContent) || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
    await p5.click('details > summary');
    await p5.setInputFiles('#f-kin', ownKin);
    await p5.setInputFiles('#f-tr', ownTr);
    await p5.click('#run-files');
    await p5.waitForFunction(() => window.mrgnetResult || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
    const off = await p5.evaluate(() => ({ error: window.mrgnetError, ran: !!window.mrgnetResult,
      disabled: ['run-live', 'run-files-live', 'run-files'].map((id) => document.getElementById(id).disabled) }));
    check('without a live model the live buttons stay off after a run', off.ran && off.disabled.join() === 'true,true,false', off.error || JSON.stringify(off.disabled));
    await p5.close();
  }
  // Live mode: the shipped zero-delay causal model (both sides' default) streams the trial sample
  // by sample; its labels must be the native stream's (the first LIVE_SAMPLES samples:
  // SwiftShader is slow).
  const liveOut = mkdtempSync(path.join(tmpdir(), 'mrgnet-live-'));
  execFileSync(engine, ['stream', '--trial', trial, '--fast', '--data', path.join(parent, 'shared/jigsaws'), '--out', liveOut], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
  const nativeLive = JSON.parse(readFileSync(path.join(liveOut, 'predictions.json'), 'utf8'));
  const liveSamples = Number(process.env.MRGNET_WEB_LIVE_SAMPLES || 300);
  const p3 = await browser.newPage({ viewport: { width: 1300, height: 1000 } });
  p3.on('console', (m) => { if (m.type() === 'error') console.log('  page:', m.text()); });
  const liveStart = Date.now();
  await p3.goto(`${url}?trial=${trial}&live=1&speed=max&live_samples=${liveSamples}`);
  await p3.waitForFunction(() => window.mrgnetLive || window.mrgnetError, null, { timeout: 15 * 60 * 1000 });
  const live = await p3.evaluate(() => ({ live: window.mrgnetLive, error: window.mrgnetError }));
  check('the page replayed the trial live', !!live.live, live.error || '');
  if (live.live) {
    const want = nativeLive.samples.slice(0, liveSamples).map((s) => s.label);
    const same = live.live.labels.filter((l, i) => l === want[i]).length;
    check('every live label is the native stream\'s', live.live.labels.length === liveSamples && same === liveSamples, `${same}/${liveSamples} of ${live.live.labels.length}`);
    const stopped = await p3.textContent('#status');
    if (liveSamples < nativeLive.samples.length) check('a replay stopped early says so, with no segments or metrics', live.live.result === null && /stopped after/.test(stopped), stopped);
    console.log(`     live: ${liveSamples} samples in ${((Date.now() - liveStart) / 1000).toFixed(0)} s, slowest push ${live.live.slowestMs.toFixed(0)} ms`);
    await p3.screenshot({ path: path.join(repo, 'out/web-live.png'), fullPage: true });
  }
  // A causal model with decision delay up to 7 (a small test model): its labels come 8 at a
  // time. Of 43 samples, the first 40 are 5 whole groups, whose labels equal the whole trial's
  // native stream's; the last 3 come when the input ends.
  const delayed = 'tests/fixtures/features_mrgnet_causal.weights.safetensors';
  const delayedOut = mkdtempSync(path.join(tmpdir(), 'mrgnet-delayed-'));
  execFileSync(engine, ['stream', '--trial', trial, '--fast', '--weights', delayed, '--data', path.join(parent, 'shared/jigsaws'), '--out', delayedOut], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
  const nativeDelayed = JSON.parse(readFileSync(path.join(delayedOut, 'predictions.json'), 'utf8'));
  const p4 = await browser.newPage();
  p4.on('console', (m) => { if (m.type() === 'error') console.log('  page:', m.text()); });
  await p4.goto(`${url}?trial=${trial}&live=1&speed=max&live_samples=43&live_weights=../${delayed}`);
  await p4.waitForFunction(() => window.mrgnetLive || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
  const dl = await p4.evaluate(() => ({ live: window.mrgnetLive, error: window.mrgnetError }));
  const wantDelayed = nativeDelayed.samples.slice(0, 40).map((s) => s.label);
  const sameDelayed = dl.live ? wantDelayed.filter((l, i) => l === dl.live.labels[i]).length : 0;
  const ended = dl.live ? dl.live.labels.slice(40).filter((l) => l !== undefined).length : 0;
  check('a delayed model streams live, 8 labels at a time, as the native stream', !!dl.live && dl.live.labels.length === 43 && sameDelayed === 40 && ended === 3, dl.error || `${sameDelayed}/40 of ${dl.live?.labels.length}, ${ended} of 3 at the end`);
  // The kinematics-only live model, chosen on the page, with a latency budget of 1 s: its labels
  // come its look-ahead late and are the native stream's with the same budget (those of the
  // replay's last look-ahead samples, decided at its early end, excepted), and the ribbon names
  // the delay.
  const kinModel = 'weights/pure_kin_suturing_live.safetensors';
  const kinOut = mkdtempSync(path.join(tmpdir(), 'mrgnet-live-kin-'));
  execFileSync(engine, ['stream', '--trial', trial, '--fast', '--weights', kinModel, '--delay', '1', '--data', path.join(parent, 'shared/jigsaws'), '--out', kinOut], { cwd: repo, stdio: ['ignore', 'ignore', 'inherit'] });
  const nativeKin = JSON.parse(readFileSync(path.join(kinOut, 'predictions.json'), 'utf8'));
  const p6 = await browser.newPage({ viewport: { width: 1300, height: 1000 } });
  p6.on('console', (m) => { if (m.type() === 'error') console.log('  page:', m.text()); });
  await p6.goto(`${url}?trial=${trial}&live=1&speed=max&live_samples=120&live_model=kin&delay=1`);
  await p6.waitForFunction(() => window.mrgnetLive || window.mrgnetError, null, { timeout: 5 * 60 * 1000 });
  const kl = await p6.evaluate(() => ({ live: window.mrgnetLive, error: window.mrgnetError, shown: document.getElementById('live-model').textContent }));
  const decided = kl.live ? 120 - kl.live.lookahead : 0;
  const sameKin = kl.live ? nativeKin.samples.slice(0, decided).filter((s, i) => s.label === kl.live.labels[i]).length : 0;
  check('the kinematics-only live model streams with a 1 s budget as mrgnet stream --delay 1',
    !!kl.live && /^pure_kin causal model/.test(kl.shown) && kl.live.delay_s > 0 && kl.live.delay_s <= 1 && kl.live.lookahead > 0 && sameKin === decided && kl.live.labels.length === 120,
    kl.error || `${kl.shown}: delay ${kl.live?.delay_s} s, ${sameKin}/${decided} of ${kl.live?.labels.length}`);
  await p6.screenshot({ path: path.join(repo, 'out/web-live-kin-delay.png'), fullPage: true });
  await browser.close();

  const plain = await chromium.launch({ executablePath: chromiumPath, headless: true, args: baseArgs });
  const p2 = await plain.newPage();
  await p2.goto(url);
  await p2.waitForFunction(() => window.mrgnetNoWebGpu || window.mrgnetResult !== undefined || window.mrgnetError, null, { timeout: 60000 });
  const msg = await p2.textContent('#message');
  check('without WebGPU the page says so and how to enable it', /cannot run the engine/.test(msg) && /enable-unsafe-webgpu/.test(msg), msg);
  await p2.screenshot({ path: path.join(repo, 'out/web-no-webgpu.png') });
  await plain.close();
} finally {
  server.kill();
}
console.log(`${passed} passed, ${failed} failed`);
process.exit(failed ? 1 : 0);
