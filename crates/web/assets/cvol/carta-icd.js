// @ts-check
/**
 * The few CARTA ICD messages a page needs to open an image by file id on CARTA's socket
 * without CARTA's generated protobuf classes: REGISTER_VIEWER, OPEN_FILE and OPEN_FILE_ACK's
 * success and message, in CARTA's framing (u16 event type, u16 ICD version, u32 request id,
 * then the protobuf body). CARTA's frontend has its own (protobufjs); this is for pages and
 * tests that stand in for it.
 * @module
 */

/** The ICD version CARTA 5 speaks. */
export const ICD_VERSION = 28;

/** The event types used here (carta-protobuf's `EventType`). */
export const CARTA_EVENTS = Object.freeze({ REGISTER_VIEWER: 1, OPEN_FILE: 4, REGISTER_VIEWER_ACK: 18, OPEN_FILE_ACK: 21 });

/**
 * A CARTA frame: the 8-byte header, then `body`.
 * @param {number} type @param {number} requestId @param {number[]} [body]
 * @returns {ArrayBuffer}
 */
export function cartaMessage(type, requestId, body = []) {
  const bytes = new Uint8Array(8 + body.length);
  const view = new DataView(bytes.buffer);
  view.setUint16(0, type, true);
  view.setUint16(2, ICD_VERSION, true);
  view.setUint32(4, requestId, true);
  bytes.set(body, 8);
  return bytes.buffer;
}

/** A protobuf length-delimited string field. */
function stringField(/** @type {number} */ field, /** @type {string} */ text) {
  const bytes = [...new TextEncoder().encode(text)];
  /** @type {number[]} */
  const length = [];
  for (let n = bytes.length; ; n >>>= 7) {
    if (n < 0x80) {
      length.push(n);
      break;
    }
    length.push((n & 0x7f) | 0x80);
  }
  return [(field << 3) | 2, ...length, ...bytes];
}

/** REGISTER_VIEWER with no session id (a new session). */
export const registerViewerMessage = (requestId = 1) => cartaMessage(CARTA_EVENTS.REGISTER_VIEWER, requestId);

/**
 * OPEN_FILE {directory 1, file 2, hdu 3, file_id 4 (sfixed32)}.
 * @param {{directory?: string, file: string, hdu?: string, fileId: number}} open
 * @param {number} [requestId]
 */
export function openFileMessage({ directory = "", file, hdu = "", fileId }, requestId = 2) {
  if (!Number.isInteger(fileId)) throw new TypeError(`openFileMessage: fileId ${fileId} is not an integer`);
  const idBytes = [...new Uint8Array(new Int32Array([fileId]).buffer)];
  return cartaMessage(CARTA_EVENTS.OPEN_FILE, requestId, [...stringField(1, directory), ...stringField(2, file), ...stringField(3, hdu), (4 << 3) | 5, ...idBytes]);
}

/**
 * OPEN_FILE_ACK's success (field 1) and message (field 3); other fields skipped.
 * @param {Uint8Array} body the frame after its 8-byte header
 */
export function readOpenFileAck(body) {
  let success = false;
  let message = "";
  for (let i = 0; i < body.length; ) {
    const key = body[i++];
    const [field, wire] = [key >> 3, key & 7];
    if (wire === 0) {
      if (field === 1) success = body[i] !== 0;
      while (body[i++] & 0x80);
    } else if (wire === 5) i += 4;
    else if (wire === 1) i += 8;
    else if (wire === 2) {
      let length = 0;
      for (let shift = 0; ; shift += 7) {
        const byte = body[i++];
        length |= (byte & 0x7f) << shift;
        if (!(byte & 0x80)) break;
      }
      if (field === 3) message = new TextDecoder().decode(body.subarray(i, i + length));
      i += length;
    } else break;
  }
  return { success, message };
}
