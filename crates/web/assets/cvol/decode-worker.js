// @ts-check
/**
 * A decoding worker of pool.js: receives the compiled decoder once, then payloads (their
 * buffers transferred in), and answers each with the voxels (their buffer transferred back).
 * Runs as a browser module worker, or under Node's worker_threads for the tests.
 * @module
 */
import { BrickDecoder } from "./decoder.js";

/**
 * @typedef {{postMessage(message: any, transfer?: Transferable[]): void}} Port
 */

/**
 * Where messages come from and go: the browser worker's own scope, or Node's parentPort.
 * @returns {Promise<{port: Port, listen: (handler: (data: any) => void) => void}>}
 */
async function channel() {
  const scope = /** @type {any} */ (globalThis);
  if (typeof scope.WorkerGlobalScope !== "undefined") {
    return { port: scope, listen: (handler) => scope.addEventListener("message", (/** @type {MessageEvent} */ event) => handler(event.data)) };
  }
  // Node's worker_threads: the same messages through parentPort. Not a literal, so that type
  // checkers for the browser do not look for Node's types; ignored by bundlers.
  const nodeModule = "node:worker_threads";
  const { parentPort } = await import(/* webpackIgnore: true */ nodeModule);
  if (!parentPort) throw new Error("decode-worker.js runs as a worker");
  return { port: parentPort, listen: (handler) => parentPort.on("message", handler) };
}
const { port, listen } = await channel();

/**
 * The worker's decoder, once the module arrived, and the jobs that came before it.
 * @type {{decoder: BrickDecoder | null, early: any[]}}
 */
const worker = { decoder: null, early: [] };

/** @param {any} job */
function decode(job) {
  const payload = new Uint8Array(job.buffer, job.offset, job.length);
  const started = performance.now();
  try {
    const brick = /** @type {BrickDecoder} */ (worker.decoder).decode(payload);
    const decodeMs = performance.now() - started;
    port.postMessage(
      { id: job.id, ok: true, shape: brick.shape, values: brick.values, kind: brick.kind, mode: brick.mode, parameter: brick.parameter, decodeMs },
      [brick.values.buffer],
    );
  } catch (error) {
    port.postMessage({ id: job.id, ok: false, message: /** @type {Error} */ (error).message });
  }
}

listen(async (data) => {
  if (data.type === "init") {
    worker.decoder = await BrickDecoder.create(data.module);
    port.postMessage({ type: "ready" });
    worker.early.splice(0).forEach(decode);
  } else if (worker.decoder) {
    decode(data);
  } else {
    worker.early.push(data);
  }
});
