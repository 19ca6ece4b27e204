// @ts-check
/**
 * Bricks decoded in a pool of Web Workers: each payload's buffer is transferred to a worker and
 * the voxels' buffer transferred back, so nothing is copied between threads.
 * @module
 */
import { compileDecoder, PayloadError } from "./decoder.js";

/**
 * What a pool needs of a worker: a Web Worker, or an adapter around Node's worker_threads.
 * @typedef {object} WorkerLike
 * @property {(message: any, transfer?: Transferable[]) => void} postMessage
 * @property {((event: {data: any}) => void) | null} onmessage
 * @property {((event: any) => void) | null} onerror
 * @property {() => void} terminate
 */

/**
 * @typedef {import("./decoder.js").DecodedBrick & {decodeMs: number}} PooledBrick
 * `decodeMs`: the decode's time inside its worker.
 */

/**
 * @typedef {object} Job
 * @property {number} id
 * @property {ArrayBuffer} buffer
 * @property {number} offset
 * @property {number} length
 * @property {number} labelsBytes
 * @property {(brick: PooledBrick) => void} resolve
 * @property {(error: Error) => void} reject
 * @property {AbortSignal | undefined} signal
 */

/** Browsers: module workers running decode-worker.js beside this file. */
export function browserWorker() {
  return /** @type {WorkerLike} */ (/** @type {unknown} */ (
    new Worker(new URL("./decode-worker.js", import.meta.url), { type: "module" })
  ));
}

export class DecoderPool {
  /**
   * @param {object} [options]
   * @param {number} [options.size] workers (default: the machine's cores, at most 8)
   * @param {WebAssembly.Module | BufferSource | URL | string} [options.decoder] see compileDecoder
   * @param {() => WorkerLike} [options.createWorker] (default: browserWorker)
   * @param {number} [options.inFlight] payloads queued per worker, so that none waits idle
   *   for its next message (default 2)
   * @returns {Promise<DecoderPool>}
   */
  static async create(options = {}) {
    const cores = typeof navigator !== "undefined" ? navigator.hardwareConcurrency || 2 : 2;
    const size = options.size ?? Math.min(8, cores);
    const module = await compileDecoder(options.decoder);
    const create = options.createWorker ?? browserWorker;
    const workers = await Promise.all(
      Array.from({ length: size }, () => new Promise((resolve, reject) => {
        const worker = create();
        worker.onmessage = (event) => {
          if (event.data?.type === "ready") resolve(worker);
        };
        worker.onerror = (event) => reject(new Error(`a decoding worker failed to start: ${event?.message ?? event}`));
        worker.postMessage({ type: "init", module });
      })),
    );
    return new DecoderPool(/** @type {WorkerLike[]} */ (workers), options.inFlight ?? 2);
  }

  /**
   * @param {WorkerLike[]} workers started and initialised
   * @param {number} inFlight
   */
  constructor(workers, inFlight) {
    /** @private */ this.workers = workers.map((worker) => ({ worker, busy: /** @type {Map<number, Job>} */ (new Map()) }));
    /** @private @type {Job[]} */ this.queue = [];
    /** @private */ this.inFlight = inFlight;
    /** @private */ this.nextId = 1;
    /** @private */ this.closed = false;
    for (const slot of this.workers) {
      slot.worker.onmessage = (event) => this.finished(slot, event.data);
      slot.worker.onerror = (event) => {
        const error = new Error(`a decoding worker failed: ${event?.message ?? event}`);
        for (const job of slot.busy.values()) job.reject(error);
        slot.busy.clear();
      };
    }
  }

  /** Number of workers. */
  get size() {
    return this.workers.length;
  }

  /**
   * Decodes one payload. Its buffer is transferred to a worker: it is unusable here afterwards
   * (pass a copy to keep it). A job still queued when `signal` aborts is dropped (AbortError).
   * @param {Uint8Array} payload
   * @param {{signal?: AbortSignal, labelsBytes?: number}} [options] `labelsBytes`: the
   *   payload ends with the brick's labels (see BrickDecoder.decode)
   * @returns {Promise<PooledBrick>}
   */
  decode(payload, options = {}) {
    if (this.closed) return Promise.reject(new Error("the decoder pool is closed"));
    return new Promise((resolve, reject) => {
      const job = {
        id: this.nextId++,
        buffer: /** @type {ArrayBuffer} */ (payload.buffer),
        offset: payload.byteOffset,
        length: payload.length,
        labelsBytes: options.labelsBytes ?? 0,
        resolve,
        reject,
        signal: options.signal,
      };
      options.signal?.addEventListener("abort", () => {
        const index = this.queue.indexOf(job);
        if (index >= 0) {
          this.queue.splice(index, 1);
          reject(new DOMException("the decode was cancelled", "AbortError"));
        }
      }, { once: true });
      this.queue.push(job);
      this.dispatch();
    });
  }

  /** @private */
  dispatch() {
    while (this.queue.length > 0) {
      // The least loaded worker, so a slow brick does not hold others behind it.
      let best = this.workers[0];
      for (const slot of this.workers) if (slot.busy.size < best.busy.size) best = slot;
      if (best.busy.size >= this.inFlight) return;
      const job = /** @type {Job} */ (this.queue.shift());
      best.busy.set(job.id, job);
      best.worker.postMessage({ id: job.id, buffer: job.buffer, offset: job.offset, length: job.length, labelsBytes: job.labelsBytes }, [job.buffer]);
    }
  }

  /**
   * @private
   * @param {{worker: WorkerLike, busy: Map<number, Job>}} slot
   * @param {any} reply
   */
  finished(slot, reply) {
    const job = slot.busy.get(reply.id);
    if (!job) return;
    slot.busy.delete(reply.id);
    if (reply.ok) {
      job.resolve({ shape: reply.shape, values: reply.values, labels: reply.labels, kind: reply.kind, mode: reply.mode, parameter: reply.parameter, decodeMs: reply.decodeMs });
    } else {
      job.reject(new PayloadError(reply.message));
    }
    this.dispatch();
  }

  /** Stops the workers; queued and running decodes are rejected. */
  close() {
    this.closed = true;
    const error = new Error("the decoder pool is closed");
    for (const job of this.queue.splice(0)) job.reject(error);
    for (const slot of this.workers) {
      for (const job of slot.busy.values()) job.reject(error);
      slot.busy.clear();
      slot.worker.terminate();
    }
  }
}
