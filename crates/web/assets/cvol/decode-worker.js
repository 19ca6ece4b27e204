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
 * Answers the pool on `port`: the compiled decoder once, then payloads.
 * @param {Port} port @param {(handler: (data: any) => void) => void} listen
 */
function serve(port, listen) {
  /** The worker's decoder, once the module arrived, and the jobs that came before it. */
  const worker = { decoder: /** @type {BrickDecoder | null} */ (null), early: /** @type {any[]} */ ([]) };
  const decode = (/** @type {any} */ job) => {
    const payload = new Uint8Array(job.buffer, job.offset, job.length);
    const started = performance.now();
    try {
      const brick = /** @type {BrickDecoder} */ (worker.decoder).decode(payload, { labelsBytes: job.labelsBytes ?? 0 });
      const decodeMs = performance.now() - started;
      const transfer = brick.labels ? [brick.values.buffer, brick.labels.buffer] : [brick.values.buffer];
      port.postMessage(
        { id: job.id, ok: true, shape: brick.shape, values: brick.values, labels: brick.labels, kind: brick.kind, mode: brick.mode, parameter: brick.parameter, decodeMs },
        transfer,
      );
    } catch (error) {
      port.postMessage({ id: job.id, ok: false, message: /** @type {Error} */ (error).message });
    }
  };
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
}

// No top-level await: bundlers without that experiment (webpack before 5.83, as CARTA's
// react-scripts 5 build has) take the module as it is.
const scope = /** @type {any} */ (globalThis);
if (typeof scope.WorkerGlobalScope !== "undefined") {
  serve(scope, (handler) => scope.addEventListener("message", (/** @type {MessageEvent} */ event) => handler(event.data)));
} else {
  // Node's worker_threads: the same messages through parentPort. Not a literal, so that type
  // checkers for the browser do not look for Node's types; ignored by bundlers.
  const nodeModule = "node:worker_threads";
  import(/* webpackIgnore: true */ nodeModule).then(({ parentPort }) => {
    if (!parentPort) throw new Error("decode-worker.js runs as a worker");
    serve(parentPort, (handler) => parentPort.on("message", handler));
  });
}
