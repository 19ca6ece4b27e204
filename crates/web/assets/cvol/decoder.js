// @ts-check
/**
 * The brick decoder: libzfp and the payload checks of `docs/protocol.md` ("Brick payload"),
 * compiled to WebAssembly (crates/web/wasm/decode.c). One decoder per thread; the pool in
 * pool.js runs one per Web Worker.
 * @module
 */

/** @typedef {"precision" | "accuracy" | "rate" | "reversible"} CodecMode */
/** @typedef {"zfp" | "sz3"} CodecKind */

/**
 * One decoded brick: float32 voxels, x fastest (`x + nx·(y + ny·z)`), NaN and ±Inf restored.
 * @typedef {object} DecodedBrick
 * @property {[number, number, number]} shape `[nx, ny, nz]`
 * @property {Float32Array} values
 * @property {CodecKind} kind the codec family the brick was compressed with
 * @property {CodecMode} mode its mode
 * @property {number} parameter its parameter (bits, tolerance, bits per voxel, or 0)
 * @property {Uint32Array} [labels] a source finder's mask labels over the same voxels, when
 *   the brick carried them (a Volume request with `labels`)
 */

/** A payload the decoder refuses; the message says which check failed. */
export class PayloadError extends Error {
  /** @param {string} message */
  constructor(message) {
    super(message);
    this.name = "PayloadError";
  }
}

/** @type {CodecMode[]} */
const MODES = ["precision", "accuracy", "rate", "reversible"];
/**
 * The payload's codec kinds by wire code − 1: ZFP, and SZ3 (accuracy only).
 * @type {CodecKind[]}
 */
const CODEC_KINDS = ["zfp", "sz3"];
const HEADER_BYTES = 44;

// libc's printf machinery references three WASI calls that the decoder never makes (it formats
// into a buffer only); each answers ENOSYS should it ever be called.
const ENOSYS = 52;
const IMPORTS = {
  wasi_snapshot_preview1: { fd_close: () => ENOSYS, fd_seek: () => ENOSYS, fd_write: () => ENOSYS },
};

/** Where the module lives beside this file (served as `application/wasm`). */
export const DECODER_URL = new URL("./cvol-decode.wasm", import.meta.url);

/**
 * Compiles the decoder once; the module can be posted to workers.
 * @param {WebAssembly.Module | BufferSource | URL | string} [source] the module, its bytes
 *   (Node: read the file), or its URL (browsers: compiled while it downloads)
 * @returns {Promise<WebAssembly.Module>}
 */
export async function compileDecoder(source = DECODER_URL) {
  if (source instanceof WebAssembly.Module) return source;
  if (source instanceof ArrayBuffer || ArrayBuffer.isView(source)) {
    return WebAssembly.compile(source);
  }
  const response = fetch(source);
  if (typeof WebAssembly.compileStreaming === "function") {
    return WebAssembly.compileStreaming(response);
  }
  return WebAssembly.compile(await (await response).arrayBuffer());
}

/**
 * @typedef {object} DecoderExports
 * @property {WebAssembly.Memory} memory
 * @property {(length: number) => number} malloc
 * @property {(pointer: number) => void} free
 * @property {(payload: number, length: number) => number} cvol_payload_voxels
 * @property {(payload: number, length: number, values: number, capacity: number) => number} cvol_decode
 * @property {(payload: number, length: number, labels: number, count: number) => number} cvol_decode_labels
 * @property {() => number} cvol_error_message
 */

export class BrickDecoder {
  /**
   * @param {WebAssembly.Module | BufferSource | URL | string} [source] see compileDecoder
   * @returns {Promise<BrickDecoder>}
   */
  static async create(source) {
    const module = await compileDecoder(source);
    const instance = await WebAssembly.instantiate(module, IMPORTS);
    return new BrickDecoder(/** @type {DecoderExports} */ (/** @type {unknown} */ (instance.exports)));
  }

  /** @param {DecoderExports} exports */
  constructor(exports) {
    /** @private */ this.wasm = exports;
    /** @private */ this.input = { pointer: 0, capacity: 0 };
    /** @private */ this.output = { pointer: 0, capacity: 0 };
  }

  /**
   * @private
   * @param {{pointer: number, capacity: number}} buffer
   * @param {number} bytes
   */
  reserve(buffer, bytes) {
    if (buffer.capacity < bytes) {
      if (buffer.pointer) this.wasm.free(buffer.pointer);
      const pointer = this.wasm.malloc(Math.max(bytes, 1));
      if (!pointer) throw new PayloadError(`no memory for ${bytes} bytes`);
      buffer.pointer = pointer;
      buffer.capacity = bytes;
    }
    return buffer.pointer;
  }

  /** @private */
  errorMessage() {
    const memory = new Uint8Array(this.wasm.memory.buffer);
    const start = this.wasm.cvol_error_message();
    let end = start;
    while (memory[end] !== 0) end++;
    return new TextDecoder().decode(memory.subarray(start, end));
  }

  /**
   * Decodes one payload (the binary form). Throws PayloadError for anything the protocol's
   * "Limits and errors" list refuses. With `labelsBytes`, the payload's last that many bytes
   * are the brick's labels ("Masks and sources"), decoded into `labels`.
   * @param {Uint8Array} payload
   * @param {{labelsBytes?: number, signal?: AbortSignal}} [options] (`signal` is the Decoder
   *   interface's; one decode here is never interrupted)
   * @returns {DecodedBrick}
   */
  decode(payload, options = {}) {
    const labelsBytes = options.labelsBytes ?? 0;
    if (labelsBytes > 0) {
      if (labelsBytes >= payload.length) throw new PayloadError(`labels of ${labelsBytes} bytes in a payload of ${payload.length}`);
      const brick = this.decode(payload.subarray(0, payload.length - labelsBytes));
      const count = brick.shape[0] * brick.shape[1] * brick.shape[2];
      return { ...brick, labels: this.decodeLabels(payload.subarray(payload.length - labelsBytes), count) };
    }
    const input = this.reserve(this.input, payload.length);
    new Uint8Array(this.wasm.memory.buffer, input, payload.length).set(payload);
    const voxels = this.wasm.cvol_payload_voxels(input, payload.length);
    if (voxels < 0) throw new PayloadError(this.errorMessage());
    const output = this.reserve(this.output, voxels * 4);
    const status = this.wasm.cvol_decode(input, payload.length, output, voxels);
    if (status < 0) throw new PayloadError(this.errorMessage());
    // malloc may have grown the memory: views are taken after the calls.
    const values = new Float32Array(voxels);
    values.set(new Float32Array(this.wasm.memory.buffer, output, voxels));
    const header = new DataView(payload.buffer, payload.byteOffset, HEADER_BYTES);
    return {
      shape: [header.getUint32(16, true), header.getUint32(20, true), header.getUint32(24, true)],
      values,
      kind: CODEC_KINDS[payload[5] - 1],
      mode: MODES[payload[6] - 1],
      parameter: header.getFloat64(8, true),
    };
  }

  /**
   * A brick's labels payload decoded: `count` labels, x fastest.
   * @param {Uint8Array} payload
   * @param {number} count
   * @returns {Uint32Array}
   */
  decodeLabels(payload, count) {
    const input = this.reserve(this.input, payload.length);
    new Uint8Array(this.wasm.memory.buffer, input, payload.length).set(payload);
    const output = this.reserve(this.output, count * 4);
    const status = this.wasm.cvol_decode_labels(input, payload.length, output, count);
    if (status < 0) throw new PayloadError(this.errorMessage());
    const labels = new Uint32Array(count);
    labels.set(new Uint32Array(this.wasm.memory.buffer, output, count));
    return labels;
  }
}

/**
 * A brick payload's JSON form (inside a text frame's `payload`).
 * @typedef {object} JsonPayload
 * @property {number} version
 * @property {string} codec `"zfp"` or `"sz3"`
 * @property {string} mode
 * @property {number} parameter
 * @property {number[]} dimensions
 * @property {string} nan_runs base64
 * @property {string} infinity_runs base64
 * @property {string} infinity_signs base64
 * @property {string} data base64
 */

/**
 * @param {string} field
 * @param {unknown} text
 */
function base64Bytes(field, text) {
  if (typeof text !== "string") throw new PayloadError(`${field} is not a string`);
  let binary;
  try {
    binary = atob(text);
  } catch {
    throw new PayloadError(`${field} is not base64`);
  }
  const bytes = new Uint8Array(binary.length);
  for (let i = 0; i < binary.length; i++) bytes[i] = binary.charCodeAt(i);
  return bytes;
}

/**
 * The binary form of a JSON payload, so that both forms go through the same decoder and
 * checks. The JSON-only checks (version, codec, mode name, base64, whole int32 runs) are here.
 * @param {JsonPayload} json
 * @returns {Uint8Array}
 */
export function payloadFromJson(json) {
  if (typeof json !== "object" || json === null) throw new PayloadError("payload is not an object");
  if (json.version !== 1) throw new PayloadError(`version ${json.version} (this reader knows 1)`);
  const kind = CODEC_KINDS.indexOf(/** @type {CodecKind} */ (json.codec));
  if (kind < 0) {
    throw new PayloadError(`codec ${JSON.stringify(json.codec)} is not one this decoder reads ("zfp", "sz3")`);
  }
  const mode = MODES.indexOf(/** @type {CodecMode} */ (json.mode));
  if (mode < 0) {
    throw new PayloadError(`unknown mode ${JSON.stringify(json.mode)} (precision, accuracy, rate or reversible)`);
  }
  if (typeof json.parameter !== "number") throw new PayloadError("parameter is not a number");
  const dimensions = json.dimensions;
  const isU32 = (/** @type {unknown} */ v) =>
    typeof v === "number" && Number.isInteger(v) && v >= 0 && v <= 0xffffffff;
  if (!Array.isArray(dimensions) || dimensions.length !== 3 || !dimensions.every(isU32)) {
    throw new PayloadError("dimensions is not three whole numbers");
  }
  const nanRuns = base64Bytes("nan_runs", json.nan_runs);
  const infinityRuns = base64Bytes("infinity_runs", json.infinity_runs);
  for (const [field, bytes] of /** @type {const} */ ([["nan_runs", nanRuns], ["infinity_runs", infinityRuns]])) {
    if (bytes.length % 4 !== 0) throw new PayloadError(`${field} is ${bytes.length} bytes, not whole int32s`);
  }
  const signs = base64Bytes("infinity_signs", json.infinity_signs);
  const stream = base64Bytes("data", json.data);
  const total = HEADER_BYTES + nanRuns.length + infinityRuns.length + stream.length + signs.length;
  const out = new Uint8Array(total);
  const view = new DataView(out.buffer);
  out.set([0x43, 0x56, 0x42, 0x4b, 1, kind + 1, mode + 1, 0]);
  view.setFloat64(8, json.parameter, true);
  dimensions.forEach((extent, axis) => view.setUint32(16 + 4 * axis, extent, true));
  view.setUint32(28, nanRuns.length / 4, true);
  view.setUint32(32, infinityRuns.length / 4, true);
  view.setUint32(36, signs.length, true);
  view.setUint32(40, stream.length, true);
  let offset = HEADER_BYTES;
  for (const part of [nanRuns, infinityRuns, stream, signs]) {
    out.set(part, offset);
    offset += part.length;
  }
  return out;
}
