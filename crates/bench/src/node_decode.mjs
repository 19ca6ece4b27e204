// `cvol-bench client`, the Node part: the WebAssembly decoder on the main thread, then the
// worker pool (worker_threads) with 1 and 2 workers, on the payloads the bench fetched.
// Prints one JSON object. Environment: CVOL_WEB_ASSETS, CVOL_BENCH_PAYLOADS, CVOL_BENCH_ROUNDS.
import { readFileSync, readdirSync } from "node:fs";
import { join } from "node:path";
import { pathToFileURL } from "node:url";
import { Worker } from "node:worker_threads";

const assets = process.env.CVOL_WEB_ASSETS;
const dir = process.env.CVOL_BENCH_PAYLOADS;
const rounds = Number(process.env.CVOL_BENCH_ROUNDS ?? 5);
// Each timed round decodes the set this many times, so that rounds of a few bricks are long
// enough to time and to share between workers.
const passes = Number(process.env.CVOL_BENCH_PASSES ?? 1);
const load = (path) => import(pathToFileURL(join(assets, path)).href);
const { BrickDecoder } = await load("cvol/decoder.js");
const { DecoderPool } = await load("cvol/pool.js");
const wasm = readFileSync(join(assets, "cvol/cvol-decode.wasm"));
const payloads = readdirSync(dir).filter((n) => n.endsWith(".payload")).sort()
  .map((n) => new Uint8Array(readFileSync(join(dir, n))));
const median = (values) => [...values].sort((a, b) => a - b)[Math.floor(values.length / 2)];
const voxels = payloads.reduce((sum, p) => {
  const view = new DataView(p.buffer, p.byteOffset, 44);
  return sum + view.getUint32(16, true) * view.getUint32(20, true) * view.getUint32(24, true);
}, 0);
const megabytes = (passes * voxels * 4) / 1e6;

const single = await BrickDecoder.create(wasm);
for (let done = 0; done < 100;) for (const p of payloads) { single.decode(p); done++; }
const singleRates = [];
for (let round = 0; round < rounds; round++) {
  const started = performance.now();
  for (let pass = 0; pass < passes; pass++) for (const p of payloads) single.decode(p);
  singleRates.push(megabytes / ((performance.now() - started) / 1000));
}

const createWorker = () => {
  const worker = new Worker(pathToFileURL(join(assets, "cvol/decode-worker.js")));
  const adapter = { postMessage: (m, t) => worker.postMessage(m, t), onmessage: null, onerror: null, terminate: () => worker.terminate() };
  worker.on("message", (data) => adapter.onmessage?.({ data }));
  worker.on("error", (error) => adapter.onerror?.(error));
  return adapter;
};
const pool = {};
for (const size of [1, 2]) {
  const decoders = await DecoderPool.create({ size, decoder: wasm, createWorker });
  const rates = [];
  for (let round = 0; round < rounds + 3; round++) {
    const copies = Array.from({ length: passes }, () => payloads.map((p) => p.slice())).flat();
    const started = performance.now();
    await Promise.all(copies.map((p) => decoders.decode(p)));
    if (round >= 3) rates.push(megabytes / ((performance.now() - started) / 1000));
  }
  decoders.close();
  pool[size] = median(rates);
}
console.log(JSON.stringify({ bricks: payloads.length, voxels, mainThreadMBps: median(singleRates), pool }));
