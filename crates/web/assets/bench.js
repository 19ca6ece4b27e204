// @ts-check
// Decode throughput in this browser on one level of a served cube: the WebAssembly decoder on
// the main thread (the figure to set against native libzfp), then the worker pool with 1 and 2
// workers (its scaling). Results in window.benchReport; `cvol bench client` reads them.
import { BrickDecoder, CvolClient, DecoderPool, hostAddress } from "./cvol/index.js";

const params = new URLSearchParams(location.search);
const rounds = Number(params.get("rounds") ?? 5);
// Each timed round decodes the set this many times, so that rounds of a few bricks are long
// enough to time and to share between workers.
const passes = Number(params.get("passes") ?? 1);
/** @type {Record<string, any>} */
const report = { done: false, error: null };
Object.assign(window, { benchReport: report });

/** @param {number[]} values */
const median = (values) => [...values].sort((a, b) => a - b)[Math.floor(values.length / 2)];

try {
  const single = await BrickDecoder.create();
  /** @type {Uint8Array[]} */
  const payloads = [];
  const capture = {
    /** @param {Uint8Array} payload */
    decode: async (payload) => {
      payloads.push(payload.slice());
      return single.decode(payload);
    },
  };
  const client = await CvolClient.connect(hostAddress(location), { decoder: capture, pingIntervalMs: 0 });
  await client.selectFile(params.get("file") ?? "");
  const level = { xy: Number(params.get("xy")), z: Number(params.get("z")) };
  // `?codec=sz3&sigma=a`: SZ3 at a·σ; `?precision=p`: ZFP precision p; else the host's default.
  const codec = params.get("codec") === "sz3"
    ? { kind: /** @type {const} */ ("sz3"), mode: "accuracy_sigma", value: Number(params.get("sigma") ?? 1) }
    : params.has("precision") ? { mode: "precision", value: Number(params.get("precision")) } : undefined;
  const bricks = params.has("bricks") ? (params.get("bricks") ?? "").split(",").map(Number) : undefined;
  for await (const _brick of client.streamVolume({ level, codec, bricks })) { /* collected by capture */ }
  client.close();
  const voxels = payloads.reduce((sum, p) => {
    const view = new DataView(p.buffer, p.byteOffset, 44);
    return sum + view.getUint32(16, true) * view.getUint32(20, true) * view.getUint32(24, true);
  }, 0);
  const megabytes = (passes * voxels * 4) / 1e6;
  // Warm-up: the engine's optimising tier needs ~100 calls.
  for (let done = 0; done < 100;) for (const p of payloads) { single.decode(p); done++; }
  const singleRates = [];
  for (let round = 0; round < rounds; round++) {
    const started = performance.now();
    for (let pass = 0; pass < passes; pass++) for (const p of payloads) single.decode(p);
    singleRates.push(megabytes / ((performance.now() - started) / 1000));
  }
  report.bricks = payloads.length;
  report.voxels = voxels;
  report.payloadBytes = payloads.reduce((sum, p) => sum + p.length, 0);
  report.mainThreadMBps = median(singleRates);
  report.pool = {};
  for (const size of [1, 2]) {
    const pool = await DecoderPool.create({ size });
    const rates = [];
    for (let round = 0; round < rounds + 3; round++) {
      const copies = Array.from({ length: passes }, () => payloads.map((p) => p.slice())).flat(); // transferred away by decode
      const started = performance.now();
      await Promise.all(copies.map((p) => pool.decode(p)));
      if (round >= 3) rates.push(megabytes / ((performance.now() - started) / 1000));
    }
    pool.close();
    report.pool[size] = median(rates);
  }
  report.done = true;
} catch (error) {
  report.error = String(error);
  report.done = true;
}
/** @type {HTMLElement} */ (document.getElementById("out")).textContent = JSON.stringify(report, null, 2);
