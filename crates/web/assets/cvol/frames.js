// @ts-check
/**
 * The protocol's framing (`docs/protocol.md`, "Connection and framing"): text frames hold one
 * JSON object (or `PONG`); binary frames are `CVOL`, a u32 little-endian header length, the
 * JSON header, then the payload (a brick payload or a JPEG/PNG file).
 * @module
 */

/** A frame that is not what the protocol says a server sends. */
export class FrameError extends Error {
  /** @param {string} message */
  constructor(message) {
    super(message);
    this.name = "FrameError";
  }
}

/**
 * @typedef {object} Frame
 * @property {Record<string, any>} header the reply's JSON object (`type`, `request_id`, …)
 * @property {Uint8Array | null} payload a binary frame's payload (a view of the frame's buffer,
 *   not a copy), null for text frames
 */

const MAGIC = [0x43, 0x56, 0x4f, 0x4c]; // "CVOL"
const utf8 = new TextDecoder("utf-8", { fatal: true });

/**
 * @param {string} text
 * @returns {Record<string, any>}
 */
function parseObject(text) {
  let value;
  try {
    value = JSON.parse(text);
  } catch (error) {
    throw new FrameError(`the header is not JSON: ${/** @type {Error} */ (error).message}`);
  }
  if (typeof value !== "object" || value === null || Array.isArray(value)) {
    throw new FrameError("the header is not a JSON object");
  }
  if (typeof value.type !== "string") throw new FrameError("the header has no type");
  return value;
}

/**
 * Splits one binary frame.
 * @param {ArrayBuffer} buffer
 * @returns {Frame}
 */
export function parseBinaryFrame(buffer) {
  const bytes = new Uint8Array(buffer);
  if (bytes.length < 8 || MAGIC.some((byte, i) => bytes[i] !== byte)) {
    throw new FrameError("a binary frame that does not start with CVOL and a length");
  }
  const headerLength = new DataView(buffer).getUint32(4, true);
  if (headerLength > bytes.length - 8) {
    throw new FrameError(`a header of ${headerLength} bytes in a frame of ${bytes.length}`);
  }
  let text;
  try {
    text = utf8.decode(bytes.subarray(8, 8 + headerLength));
  } catch {
    throw new FrameError("the header is not UTF-8");
  }
  return { header: parseObject(text), payload: bytes.subarray(8 + headerLength) };
}

/**
 * Whether a frame on a socket shared with another protocol is the plugin's: a text frame
 * holding a JSON object, or a binary frame starting with `CVOL`. CARTA's own frames are binary
 * with an 8-byte header whose first two bytes are its event type (1–89; "CV" would be 22083),
 * and its text replies are `PONG`, so neither is ever claimed.
 * @param {string | ArrayBuffer | ArrayBufferView} data a WebSocket message's data
 * @returns {boolean}
 */
export function isPluginFrame(data) {
  if (typeof data === "string") return data.trimStart().startsWith("{");
  const bytes = ArrayBuffer.isView(data) ? new Uint8Array(data.buffer, data.byteOffset, data.byteLength) : new Uint8Array(data);
  return bytes.length >= 8 && MAGIC.every((byte, i) => bytes[i] === byte);
}

/**
 * Parses a text frame; `PONG` (the keep-alive's answer) gives null.
 * @param {string} text
 * @returns {Frame | null}
 */
export function parseTextFrame(text) {
  if (text === "PONG") return null;
  return { header: parseObject(text), payload: null };
}
