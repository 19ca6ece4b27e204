// @ts-check
/**
 * A carta-volume session in the browser: the requests of `docs/protocol.md` as promises, a
 * Volume request as an async iterator of decoded bricks, typed Error replies, client-side
 * cancellation, and CARTA's `PING` keep-alive. On a WebSocket of its own (`CvolClient.connect`,
 * the dev server) or on one a frontend owns (`CvolClient.attach`: CARTA's, beside its ICD).
 * @module
 */
import { isPluginFrame, parseBinaryFrame, parseTextFrame, FrameError } from "./frames.js";
import { BrickDecoder, payloadFromJson } from "./decoder.js";

/**
 * @typedef {object} FileEntry
 * @property {string} name
 * @property {"directory" | "file"} kind
 * @property {"fits" | "hdf5"} [format]
 * @property {number} [size] bytes
 */
/**
 * @typedef {object} FileList
 * @property {string} directory relative to the served root, "" for the root
 * @property {FileEntry[]} entries folders first, then cubes, each sorted by name
 */
/** @typedef {{xy: number, z: number}} LevelId */
/**
 * @typedef {object} Level
 * @property {number} xy
 * @property {number} z
 * @property {[number, number, number]} dimensions in the level's voxels
 * @property {[number, number, number]} bricks bricks per axis
 * @property {boolean} stored
 * @property {boolean} approximate its bricks approximated from one plane per slab (a big FITS
 *   cube's coarsest level until the host's exact pass has read the whole file)
 */
/**
 * @typedef {object} Statistics
 * @property {number | null} min
 * @property {number | null} max
 * @property {number | null} mean
 * @property {number | null} std_dev
 * @property {number | null} noise_sigma robust σ (1.4826 × MAD)
 * @property {number} finite_count
 * @property {number} nan_count
 * @property {number} infinite_count
 * @property {{min: number, max: number, counts: number[]}} histogram
 * @property {{planes: number, of_planes: number, voxels: number, noise_sigma_relative_error: number | null} | null} estimated
 *   null when exact; else how the estimate was made (counts scaled to the cube)
 */
/**
 * @typedef {object} BigFileDimensions
 * @property {string} file
 * @property {"fits" | "hdf5"} format
 * @property {[number, number, number]} dimensions full resolution
 * @property {number} brick_size
 * @property {Level[]} levels finest first
 * @property {LevelId} coarsest
 * @property {Statistics} statistics
 * @property {Record<string, any>} axes
 * @property {string[]} notes
 * @property {{kind: "zfp" | "sz3", modes: string[]}[]} [codecs] the codec kinds the host encodes
 *   (absent from hosts before protocol version 4: ZFP only)
 * @property {{file: string, file_id?: number, format: string}} [mask] the source finder's mask
 *   selected with it
 */
/**
 * @typedef {object} VolumeRequest
 * @property {[number, number, number, number, number, number]} [crop] half-open, full-resolution voxels
 * @property {LevelId} [level]
 * @property {number} [budget_voxels]
 * @property {number} [budget_bytes]
 * @property {number[]} [bricks]
 * @property {{kind?: "zfp" | "sz3", mode: string, value?: number}} [codec] `kind` among those
 *   `CubeDescription.codecs` lists (default zfp)
 * @property {boolean} [binary] bricks in binary frames (default true here)
 * @property {number} [file_id] the image the host registered under this id (selected with
 *   `selectFileId`), not the session's selected file
 * @property {boolean} [labels] each brick also brings the selection's mask labels (`labels`)
 */
/**
 * One decoded brick of a Volume stream.
 * @typedef {object} VolumeBrick
 * @property {LevelId} level
 * @property {number} brick id within the level
 * @property {[number, number, number]} origin in the level's voxels
 * @property {[number, number, number]} dimensions
 * @property {number} index 1-based position in the stream
 * @property {number} count bricks in the stream
 * @property {Float32Array} values x fastest, NaN and ±Inf exact
 * @property {number} bytes payload bytes on the wire
 * @property {number} decodeMs
 * @property {boolean} approximate see Level.approximate
 * @property {Uint32Array} [labels] the mask's labels over the brick, x fastest (a request with
 *   `labels`)
 */
/**
 * @typedef {object} VolumeDone
 * @property {LevelId} level
 * @property {number} bricks
 * @property {number} payload_bytes
 * @property {{kind: "zfp" | "sz3", mode: string, value: number}} codec
 * @property {boolean} approximate
 */
/**
 * @typedef {object} ImageReply
 * @property {number} width
 * @property {number} height
 * @property {"jpeg" | "png"} format
 * @property {"preview" | "final" | undefined} stage
 * @property {LevelId} level
 * @property {Record<string, number>} timings
 * @property {Uint8Array} data the JPEG or PNG file
 * @property {Float32Array} [depth] when the request asked for `depth`: per pixel, rows top to
 *   bottom, the distance along the view direction from the eye where the accumulated opacity
 *   first reaches one half (MIP: where the half-opaque maximum is), `Infinity` where nothing
 *   is; compare with `projector(view)(p).depth` of a point to draw it in front or behind
 */
/**
 * @typedef {import("./decoder.js").DecodedBrick & {decodeMs?: number}} DecoderResult
 */
/**
 * @typedef {object} Decoder what decodes payloads: a DecoderPool, or one BrickDecoder
 * @property {(payload: Uint8Array, options?: {signal?: AbortSignal, labelsBytes?: number}) => Promise<DecoderResult> | DecoderResult} decode
 */

/** An Error reply: `code` is the protocol's (`bad_field`, `unknown_file`, …). */
export class CvolError extends Error {
  /**
   * @param {string} code
   * @param {string} message
   * @param {string | null} requestType
   * @param {number | null} requestId
   */
  constructor(code, message, requestType, requestId) {
    super(message);
    this.name = "CvolError";
    this.code = code;
    this.requestType = requestType;
    this.requestId = requestId;
  }
}

/** The bytes of a text frame's base64 field. */
const fromBase64 = (/** @type {string} */ text) => Uint8Array.from(atob(text), (c) => c.charCodeAt(0));

/**
 * A source finder's mask chosen with a cube: a file of the served root, or an image the host
 * opened.
 * @typedef {object} MaskChoice
 * @property {string} [mask]
 * @property {number} [maskFileId]
 */

/** @param {MaskChoice} choice @returns {Record<string, unknown>} */
function maskFields(choice) {
  /** @type {Record<string, unknown>} */
  const fields = {};
  if (choice.mask !== undefined) fields.mask = choice.mask;
  if (choice.maskFileId !== undefined) fields.mask_file_id = choice.maskFileId;
  return fields;
}

/**
 * An Image reply's encoded frame and, when it has one, its depth image: in a binary frame the
 * depths follow the `depth.image_bytes` of the frame, in a text frame they are `depth_data`.
 * @param {Record<string, any>} header
 * @param {Uint8Array | null | undefined} payload null or absent for a text frame
 * @returns {{data: Uint8Array, depth?: Float32Array}}
 */
export function imageParts(header, payload) {
  const layout = header.depth;
  if (!layout) return { data: payload ?? fromBase64(header.data) };
  if (layout.encoding !== "float32_le") throw new Error(`Image ${header.request_id}: depth encoding ${layout.encoding} is not float32_le`);
  const pixels = header.width * header.height;
  const data = payload ? payload.subarray(0, layout.image_bytes) : fromBase64(header.data);
  const bytes = payload ? payload.subarray(layout.image_bytes) : fromBase64(header.depth_data);
  if (bytes.length !== pixels * 4) throw new Error(`Image ${header.request_id}: ${bytes.length} bytes of depth for ${pixels} pixels`);
  // Through a DataView: the depths' offset in the frame need not be a multiple of 4 (as a
  // Float32Array view needs), and the order is little-endian whatever the platform's.
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const depth = new Float32Array(pixels);
  for (let i = 0; i < pixels; i++) depth[i] = view.getFloat32(4 * i, true);
  return { data, depth };
}

/** A request the client gave up on: a newer Image answered instead, a cancelled stream, a close. */
export class Superseded extends Error {
  /** @param {string} message */
  constructor(message) {
    super(message);
    this.name = "Superseded";
  }
}

/**
 * @typedef {object} Pending
 * @property {string} type
 * @property {(frame: import("./frames.js").Frame) => void} reply
 * @property {(error: Error) => void} fail
 */

/**
 * An async queue: the socket pushes, the iterator pulls.
 * @template T
 */
class Channel {
  constructor() {
    /** @type {Promise<IteratorResult<T>>[]} */ this.items = [];
    /** @type {((value: Promise<IteratorResult<T>>) => void)[]} */ this.waiting = [];
    this.ended = false;
  }
  /** @param {Promise<IteratorResult<T>>} item */
  push(item) {
    const waiter = this.waiting.shift();
    if (waiter) waiter(item);
    else this.items.push(item);
  }
  /** @returns {Promise<IteratorResult<T>>} */
  pull() {
    const item = this.items.shift();
    if (item) return item;
    if (this.ended) return Promise.resolve({ done: true, value: undefined });
    return new Promise((resolve) => this.waiting.push(resolve)).then((p) => /** @type {Promise<IteratorResult<T>>} */ (p));
  }
}

/**
 * A Volume request in flight: iterate it for bricks (in stream order, decoded in parallel),
 * await `done` for the VolumeDone reply. `cancel()` stops it on this side: bricks still on
 * their way are dropped unread, queued decodes are dropped, the iterator ends and `done`
 * rejects with Superseded. (The protocol has no cancel message; the server finishes sending.)
 * @implements {AsyncIterable<VolumeBrick>}
 */
export class VolumeStream {
  /**
   * @param {number} requestId
   * @param {() => void} detach
   */
  constructor(requestId, detach) {
    this.requestId = requestId;
    /** @private */ this.detach = detach;
    /** @private @type {Channel<VolumeBrick>} */ this.channel = new Channel();
    /** @private */ this.abort = new AbortController();
    /** @private @type {Promise<unknown>} */ this.settled = Promise.resolve();
    /** @type {(value: VolumeDone) => void} */ let resolve = () => {};
    /** @type {(error: Error) => void} */ let reject = () => {};
    /** @type {Promise<VolumeDone>} */
    this.done = new Promise((res, rej) => { resolve = res; reject = rej; });
    this.done.catch(() => {}); // a caller that only iterates is told through the iterator
    /** @private */ this.resolveDone = resolve;
    /** @private */ this.rejectDone = reject;
    this.cancelled = false;
  }

  /** Stops the stream on the client side. */
  cancel() {
    if (this.cancelled) return;
    this.cancelled = true;
    this.abort.abort();
    this.detach();
    this.channel.ended = true;
    for (const waiter of this.channel.waiting.splice(0)) waiter(Promise.resolve({ done: true, value: undefined }));
    this.channel.items.length = 0;
    this.rejectDone(new Superseded(`Volume request ${this.requestId} was cancelled`));
  }

  /** @returns {AsyncIterator<VolumeBrick>} */
  [Symbol.asyncIterator]() {
    return {
      next: () => this.channel.pull(),
      return: async () => {
        this.cancel();
        return { done: true, value: undefined };
      },
    };
  }

  /**
   * @internal
   * @param {Promise<VolumeBrick>} brick
   */
  brick(brick) {
    if (this.cancelled) return;
    const next = brick.then((value) => /** @type {IteratorResult<VolumeBrick>} */ ({ done: false, value }));
    next.catch(() => {});
    this.settled = Promise.allSettled([this.settled, next]);
    this.channel.push(next);
  }

  /**
   * @internal
   * @param {VolumeDone | null} done
   * @param {Error | null} error
   */
  finish(done, error) {
    if (this.cancelled) return;
    // After every brick's decode, so `done` never overtakes the last brick.
    this.settled.then(() => {
      if (error) this.rejectDone(error);
      else this.resolveDone(/** @type {VolumeDone} */ (done));
    });
    if (error) {
      // Rejected before anyone pulls it (the consumer may be busy when the socket closes):
      // marked handled here, so that the page is not told of an unhandled rejection; the
      // consumer's next pull still rejects with it.
      const failed = Promise.reject(error);
      failed.catch(() => {});
      this.channel.push(failed);
    }
    this.channel.push(Promise.resolve({ done: true, value: undefined }));
    this.channel.ended = true;
  }

  /** @internal */
  get signal() {
    return this.abort.signal;
  }
}

/**
 * @param {Record<string, any>} header
 * @returns {CvolError}
 */
function errorOf(header) {
  return new CvolError(header.code, header.message, header.request_type ?? null, header.request_id ?? null);
}

/**
 * Where a client's requests go: a WebSocket of its own, or a frontend's socket it shares.
 * @typedef {object} Transport
 * @property {(text: string) => void} send sends one text frame
 * @property {() => boolean} isOpen whether a frame sent now can arrive
 * @property {(code: number, reason: string) => void} close ends the client's use of it
 */

/**
 * One session with a carta-volume host.
 * Events: `filelist` (a FileList nobody asked for: the one sent on connect; `detail` is it),
 * `error` (an Error reply to no request, e.g. an unreadable frame; `detail` is a CvolError),
 * `close` (`detail`: {code, reason}).
 */
/**
 * The address of the host that served `page` (ws or wss, as the page's scheme), with the
 * page's `?token=` passed on: what a page `cvol serve` serves connects to.
 * @param {{protocol: string, host: string, search: string}} page a Location
 */
export function hostAddress(page) {
  const token = new URLSearchParams(page.search).get("token");
  return `${page.protocol === "https:" ? "wss" : "ws"}://${page.host}/${token !== null ? `?token=${encodeURIComponent(token)}` : ""}`;
}

export class CvolClient extends EventTarget {
  /**
   * Opens a connection of its own (the dev server, `cvol serve`).
   * @param {string} url `ws://host:port/` (add `?token=…` where the host requires one)
   * @param {object} [options]
   * @param {Decoder} [options.decoder] decodes bricks (a DecoderPool; default one BrickDecoder
   *   on this thread)
   * @param {number} [options.pingIntervalMs] keep-alive period (default 20 s; 0: none)
   * @returns {Promise<CvolClient>}
   */
  static async connect(url, options = {}) {
    const socket = new WebSocket(url);
    socket.binaryType = "arraybuffer";
    await new Promise((resolve, reject) => {
      socket.addEventListener("open", resolve, { once: true });
      socket.addEventListener("error", () => reject(new Error(`cannot connect to ${url}`)), { once: true });
    });
    const decoder = options.decoder ?? (await BrickDecoder.create());
    const transport = {
      send: (/** @type {string} */ text) => socket.send(text),
      isOpen: () => socket.readyState === WebSocket.OPEN,
      close: (/** @type {number} */ code, /** @type {string} */ reason) => socket.close(code, reason),
    };
    const client = new CvolClient(transport, decoder, options.pingIntervalMs ?? 20000);
    // Every frame on its own socket is the client's (PONG included).
    socket.addEventListener("message", (event) => client.received(event.data));
    socket.addEventListener("close", (event) => client.transportClosed(event.code, event.reason));
    return client;
  }

  /**
   * A session on a socket the frontend owns (CARTA's one connection, which also carries its
   * ICD): the client sends through `send` and never reads the socket itself; the frontend
   * offers it every incoming frame (`offer`, before its own decoder) and tells it when the
   * socket closed (`transportClosed`). The frontend keeps the socket alive (CARTA pings), so
   * this client does not ping. `close()` detaches the client and leaves the socket open.
   * @param {{send: (text: string) => void, isOpen?: () => boolean}} socket
   * @param {object} [options]
   * @param {Decoder} [options.decoder] as for `connect`
   * @returns {Promise<CvolClient>}
   */
  static async attach(socket, options = {}) {
    const decoder = options.decoder ?? (await BrickDecoder.create());
    let attached = true;
    /** @type {CvolClient} */
    let client;
    const transport = {
      send: (/** @type {string} */ text) => socket.send(text),
      isOpen: () => attached && (socket.isOpen?.() ?? true),
      close: (/** @type {number} */ code, /** @type {string} */ reason) => {
        attached = false;
        client.transportClosed(code, reason);
      },
    };
    client = new CvolClient(transport, decoder, 0);
    client.shared = true;
    return client;
  }

  /**
   * @param {Transport} transport
   * @param {Decoder} decoder
   * @param {number} pingIntervalMs
   */
  constructor(transport, decoder, pingIntervalMs) {
    super();
    /** @private */ this.transport = transport;
    /** @private */ this.decoder = decoder;
    /** @private */ this.nextRequestId = 1;
    /** @private @type {Map<number, Pending>} */ this.pending = new Map();
    /** @private */ this.shared = false;
    /** @private */ this.ended = false;
    /** The FileList the host sent on connect, once it has (null inside CARTA: ask for it). */
    /** @type {FileList | null} */ this.initialFileList = null;
    /** When the last PONG arrived (performance.now()), null before any. */
    /** @type {number | null} */ this.lastPong = null;
    /** @private */
    this.pinger = pingIntervalMs > 0 ? setInterval(() => this.ping(), pingIntervalMs) : undefined;
  }

  /** Whether requests can go out now (not closed, its socket open). */
  get connected() {
    return !this.ended && this.transport.isOpen();
  }

  /** What decodes this client's bricks now. */
  get decoderInUse() {
    return this.decoder;
  }

  /**
   * Decodes bricks with `decoder` from now on (a widget's DecoderPool); returns the one before.
   * @param {Decoder} decoder @returns {Decoder}
   */
  setDecoder(decoder) {
    const before = this.decoder;
    this.decoder = decoder;
    return before;
  }

  /**
   * Offers a frame from a shared socket: true when it was the plugin's (a JSON text frame or
   * a `CVOL` binary frame) and the client took it; false for anything else (CARTA's
   * protobuf messages, `PONG`), which the frontend then decodes itself.
   * @param {string | ArrayBuffer} data the WebSocket message's data (binaryType "arraybuffer")
   * @returns {boolean}
   */
  offer(data) {
    if (this.ended || !isPluginFrame(data)) return false;
    this.received(data);
    return true;
  }

  /**
   * The socket closed (called by the frontend for a shared one): requests in flight reject
   * with Superseded, and a `close` event follows.
   * @param {number} code
   * @param {string} reason
   */
  transportClosed(code, reason) {
    if (this.ended) return;
    this.ended = true;
    clearInterval(this.pinger);
    const error = new Superseded(`the connection closed (${code}${reason ? ": " + reason : ""})`);
    for (const pending of this.pending.values()) pending.fail(error);
    this.pending.clear();
    this.dispatchEvent(new CustomEvent("close", { detail: { code, reason } }));
  }

  /** Sends CARTA's keep-alive `PING` (answered with `PONG`). */
  ping() {
    if (this.transport.isOpen()) this.transport.send("PING");
  }

  /** Closes the connection (detaches from a shared one); requests in flight reject with Superseded. */
  close() {
    this.transport.close(1000, this.shared ? "detached" : "done");
  }

  /**
   * A frame of this client's own.
   * @private
   * @param {string | ArrayBuffer} data
   */
  received(data) {
    let frame;
    try {
      frame = typeof data === "string" ? parseTextFrame(data) : parseBinaryFrame(data);
    } catch (error) {
      this.dispatchEvent(new CustomEvent("error", { detail: error }));
      return;
    }
    if (frame === null) {
      this.lastPong = performance.now();
      return;
    }
    const id = frame.header.request_id;
    const pending = typeof id === "number" ? this.pending.get(id) : undefined;
    if (pending) {
      pending.reply(frame);
    } else if (frame.header.type === "FileList" && id == null) {
      this.initialFileList = /** @type {FileList} */ (frame.header);
      this.dispatchEvent(new CustomEvent("filelist", { detail: frame.header }));
    } else if (frame.header.type === "Error" && id == null) {
      this.dispatchEvent(new CustomEvent("error", { detail: errorOf(frame.header) }));
    }
    // Anything else belongs to a request given up on (a cancelled stream): dropped.
  }

  /**
   * @private
   * @param {Record<string, any>} request
   * @param {Pending} pending
   * @returns {number} the request's id
   */
  send(request, pending) {
    if (this.ended || !this.transport.isOpen()) {
      pending.fail(new Superseded("the connection is closed"));
      return -1;
    }
    const id = this.nextRequestId++;
    this.pending.set(id, pending);
    this.transport.send(JSON.stringify({ ...request, request_id: id }));
    return id;
  }

  /**
   * @private
   * @param {Record<string, any>} request
   * @param {string} replyType
   * @returns {Promise<Record<string, any>>}
   */
  call(request, replyType) {
    return new Promise((resolve, reject) => {
      /** @type {number} */
      let id = 0;
      id = this.send(request, {
        type: request.type,
        reply: (frame) => {
          this.pending.delete(id);
          if (frame.header.type === replyType) resolve(frame.header);
          else if (frame.header.type === "Error") reject(errorOf(frame.header));
          else reject(new FrameError(`a ${frame.header.type} reply to ${request.type}`));
        },
        fail: reject,
      });
    });
  }

  /**
   * Lists a folder of the served root.
   * @param {string} [directory] relative to the root ("" is the root)
   * @returns {Promise<FileList>}
   */
  async listFiles(directory = "") {
    return /** @type {FileList} */ (await this.call({ type: "FileList", directory }, "FileList"));
  }

  /**
   * Selects a cube; Volume and Image requests then concern it.
   * @param {string} file relative to the root
   * @param {MaskChoice} [options] a source finder's mask beside it
   * @returns {Promise<BigFileDimensions>}
   */
  async selectFile(file, options = {}) {
    return /** @type {BigFileDimensions} */ (await this.call({ type: "FileSelect", file, ...maskFields(options) }, "BigFileDimensions"));
  }

  /**
   * Selects an image the host opened and registered under `fileId` (inside CARTA: the
   * `file_id` of its OPEN_FILE); Volume and Image requests naming the same `file_id` concern it.
   * @param {number} fileId
   * @param {MaskChoice} [options] a source finder's mask beside it
   * @returns {Promise<BigFileDimensions>}
   */
  async selectFileId(fileId, options = {}) {
    return /** @type {BigFileDimensions} */ (await this.call({ type: "FileSelect", file_id: fileId, ...maskFields(options) }, "BigFileDimensions"));
  }

  /**
   * The sources of the selection's mask, measured over the full resolution (`docs/protocol.md`,
   * "Sources"): `sources` by label (`id`, `voxels`, `sum`, `peak`, `centroid`, `world`, `bbox`,
   * `channels`), `axes`, `notes`.
   * @param {number} [fileId] the host's image whose mask is meant, not the selection
   * @returns {Promise<any>}
   */
  async sources(fileId) {
    const request = fileId === undefined ? { type: "Sources" } : { type: "Sources", file_id: fileId };
    return /** @type {any} */ (await this.call(request, "Sources"));
  }

  /**
   * How far the selected cube's exact statistics and coarsest level are (a big FITS cube is
   * described with estimates first): `exact`, `progress` (0–1), `error`, `statistics`,
   * `levels`. Answered at once; ask again (e.g. every second) until `exact`.
   * @param {number} [fileId] the image a host registered under this id, not the selected file
   * @returns {Promise<{file: string, exact: boolean, progress: number, error: string | null, statistics: Statistics, levels: Level[]}>}
   */
  async fileStatus(fileId) {
    const request = fileId === undefined ? { type: "FileStatus" } : { type: "FileStatus", file_id: fileId };
    return /** @type {any} */ (await this.call(request, "FileStatus"));
  }

  /**
   * Converts points between 0-based full-resolution voxel positions and world coordinates
   * through the cube's WCS (the server's wcslib): give `pixels` (`[[x, y, z], …]`) or `world`
   * (every WCS axis of the cube, or the served axes' alone), not both. The reply has `axes`
   * (`{name, unit, voxel}` per WCS axis, the header's order; degrees on celestial axes, SI on
   * spectral ones), then `world` or `pixels` in the request's order, `null` where a point did
   * not convert, and `failures` (`{index, reason}`) for those.
   * @param {{pixels?: number[][], world?: number[][], fileId?: number, file?: string}} points
   * @returns {Promise<{file: string, axes: {name: string, unit: string, voxel: string | null}[], world?: (number[] | null)[], pixels?: (number[] | null)[], failures: {index: number, reason: string}[]}>}
   */
  async coordinates({ pixels, world, fileId, file }) {
    /** @type {Record<string, unknown>} */
    const request = { type: "Coordinates" };
    if (pixels !== undefined) request.pixels = pixels;
    if (world !== undefined) request.world = world;
    if (fileId !== undefined) request.file_id = fileId;
    if (file !== undefined) request.file = file;
    return /** @type {any} */ (await this.call(request, "Coordinates"));
  }

  /**
   * A plane through the full-resolution cube (docs/protocol.md, "Slice"): pixel `(i, j)`, row
   * `j` from the top, samples voxel position `origin + i·u + j·v` (trilinear, the renderer's
   * rule for blanks; the data's own values where positions are integral). Resolves with the
   * reply's header (`width`, `height`, `finite`, `all_nan`, `bricks`, `world`: the corners' and
   * edges' world coordinates for labels) and `values`, row-major from the top row, NaN for
   * blanks and outside the cube.
   * @param {{origin: number[], u: number[], v: number[], width: number, height: number, fileId?: number, file?: string}} plane
   * @returns {Promise<{header: Record<string, any>, values: Float32Array}>}
   */
  slice({ origin, u, v, width, height, fileId, file }) {
    /** @type {Record<string, unknown>} */
    const request = { type: "Slice", origin, u, v, width, height, binary: true };
    if (fileId !== undefined) request.file_id = fileId;
    if (file !== undefined) request.file = file;
    return new Promise((resolve, reject) => {
      /** @type {number} */
      let id = 0;
      id = this.send(request, {
        type: "Slice",
        reply: (frame) => {
          this.pending.delete(id);
          if (frame.header.type === "Slice" && frame.payload) {
            const bytes = frame.payload;
            // Copied out: the frame's bytes need not sit at a float's alignment.
            const values = new Float32Array(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength));
            resolve({ header: frame.header, values });
          } else if (frame.header.type === "Error") reject(errorOf(frame.header));
          else reject(new FrameError(`a ${frame.header.type} reply to Slice`));
        },
        fail: reject,
      });
    });
  }

  /**
   * The spectrum of a spaxel (`x`, `y`: integers, the voxel column exactly) or of a region
   * (`{box: [x0, x1, y0, y1]}`, `{ellipse: [cx, cy, a, b, angle_deg]}` or
   * `{polygon: [[x, y], …]}`), `statistic` `"mean"` (default), `"sum"` or `"max"` over each
   * channel's finite voxels inside, over `channels` `[z0, z1]` (half-open; default all). The
   * reply: `values` (one per channel, `null` where none is finite), `world` (each channel's
   * spectral world value, in `spectral_axis.unit`), `unit` (BUNIT), `spaxels`, `note`.
   * @param {{x?: number, y?: number, region?: Record<string, unknown>, statistic?: string, channels?: number[], fileId?: number, file?: string}} asked
   * @returns {Promise<any>}
   */
  async spectrum({ x, y, region, statistic, channels, fileId, file }) {
    /** @type {Record<string, unknown>} */
    const request = { type: "Spectrum" };
    if (x !== undefined) request.x = x;
    if (y !== undefined) request.y = y;
    if (region !== undefined) request.region = region;
    if (statistic !== undefined) request.statistic = statistic;
    if (channels !== undefined) request.channels = channels;
    if (fileId !== undefined) request.file_id = fileId;
    if (file !== undefined) request.file = file;
    return /** @type {any} */ (await this.call(request, "Spectrum"));
  }

  /**
   * Places a source catalogue of the served root (CSV with named columns, or SoFiA-2's text
   * catalogue) in the cube through its WCS: `sources` (`{line, voxel, fields}`), `rejected`
   * (`{line, reason}`), `columns`, `position_columns`.
   * @param {string} catalogue the file, relative to the root
   * @param {{fileId?: number, restFrequency?: number}} [options]
   * @returns {Promise<any>}
   */
  async catalogue(catalogue, options = {}) {
    /** @type {Record<string, unknown>} */
    const request = { type: "Catalogue", catalogue };
    if (options.fileId !== undefined) request.file_id = options.fileId;
    if (options.restFrequency !== undefined) request.rest_frequency = options.restFrequency;
    return /** @type {any} */ (await this.call(request, "Catalogue"));
  }

  /**
   * Streams bricks of the selected cube.
   * @param {VolumeRequest} request
   * @param {{signal?: AbortSignal}} [options] aborting it cancels the stream (see VolumeStream)
   * @returns {VolumeStream}
   */
  streamVolume(request, options = {}) {
    const binary = request.binary ?? true;
    // Made before the request is sent: a closed socket fails the request at once.
    /** @type {VolumeStream} */
    const stream = new VolumeStream(0, () => this.pending.delete(stream.requestId));
    stream.requestId = this.send({ ...request, type: "Volume", binary }, {
      type: "Volume",
      reply: (frame) => {
        const header = frame.header;
        if (header.type === "Volume") {
          stream.brick(this.decodeBrick(header, frame.payload, stream.signal));
        } else if (header.type === "VolumeDone") {
          this.pending.delete(stream.requestId);
          stream.finish(/** @type {VolumeDone} */ (header), null);
        } else {
          this.pending.delete(stream.requestId);
          stream.finish(null, header.type === "Error" ? errorOf(header) : new FrameError(`a ${header.type} reply to Volume`));
        }
      },
      fail: (error) => stream.finish(null, error),
    });
    options.signal?.addEventListener("abort", () => stream.cancel(), { once: true });
    return stream;
  }

  /**
   * @private
   * @param {Record<string, any>} header
   * @param {Uint8Array | null} payload
   * @param {AbortSignal} signal
   * @returns {Promise<VolumeBrick>}
   */
  async decodeBrick(header, payload, signal) {
    let bytes = payload ?? payloadFromJson(header.payload);
    // A brick's labels (a Volume request with `labels`) end a binary frame's payload, or come
    // as base64 in JSON: the decoder takes them at the end either way.
    const labelsBytes = header.labels?.bytes ?? 0;
    if (labelsBytes > 0 && !payload) {
      const labels = fromBase64(header.labels.data);
      const joined = new Uint8Array(bytes.length + labels.length);
      joined.set(bytes);
      joined.set(labels, bytes.length);
      bytes = joined;
    }
    const length = bytes.length;
    const started = performance.now();
    const brick = await this.decoder.decode(bytes, labelsBytes > 0 ? { signal, labelsBytes } : { signal });
    return {
      level: header.level,
      brick: header.brick,
      origin: header.origin,
      dimensions: header.dimensions,
      index: header.index,
      count: header.count,
      values: brick.values,
      bytes: length,
      decodeMs: brick.decodeMs ?? performance.now() - started,
      approximate: header.approximate === true,
      labels: brick.labels,
    };
  }

  /**
   * Asks for a movie (`docs/protocol.md`, "Movie"): the view of `movie.request` turned by
   * `movie.orbit` degrees about its up axis, or along `movie.path` (key cameras), `frames`
   * frames at `fps`, drawn as stills and encoded by the server as H.264 in MP4. Resolves with
   * the reply's header and the file; `onProgress(frame, frames)` hears of each frame. A newer
   * Image or Movie request stops it: it rejects with a CvolError of code `cancelled`.
   * @param {{request: Record<string, any>, orbit?: number, path?: Record<string, any>[], frames: number, fps?: number, file_id?: number}} movie
   * @param {{onProgress?: (frame: number, frames: number) => void}} [options]
   * @returns {Promise<{header: Record<string, any>, data: Uint8Array}>}
   */
  requestMovie(movie, options = {}) {
    return new Promise((resolve, reject) => {
      /** @type {number} */
      let id = 0;
      id = this.send({ ...movie, type: "Movie" }, {
        type: "Movie",
        reply: (frame) => {
          const header = frame.header;
          if (header.type === "MovieProgress") {
            options.onProgress?.(header.frame, header.frames);
            return;
          }
          this.pending.delete(id);
          if (header.type === "Movie" && frame.payload) resolve({ header, data: frame.payload.slice() });
          else reject(header.type === "Error" ? errorOf(header) : new FrameError(`a ${header.type} reply to Movie`));
        },
        fail: reject,
      });
    });
  }

  /**
   * Asks for a still. Resolves with the final frame; a progressive request's preview goes to
   * `onPreview` first. When a newer Image request is answered first (the server renders the
   * newest), this one rejects with Superseded.
   * @param {Record<string, any>} request the Image request of `docs/protocol.md`
   * @param {{onPreview?: (image: ImageReply) => void}} [options]
   * @returns {Promise<ImageReply>}
   */
  requestImage(request, options = {}) {
    const binary = request.binary ?? true;
    return new Promise((resolve, reject) => {
      /** @type {number} */
      let id = 0;
      id = this.send({ ...request, type: "Image", binary }, {
        type: "Image",
        reply: (frame) => {
          const header = frame.header;
          if (header.type === "Error") {
            this.pending.delete(id);
            reject(errorOf(header));
            return;
          }
          if (header.type !== "Image") return;
          this.supersedeImagesBefore(id);
          const image = /** @type {ImageReply} */ ({ ...header, ...imageParts(header, frame.payload) });
          if (header.stage === "preview") {
            options.onPreview?.(image);
          } else {
            this.pending.delete(id);
            resolve(image);
          }
        },
        fail: reject,
      });
    });
  }

  /**
   * The server answers only the newest Image request: older ones still pending never will be.
   * @private
   * @param {number} id
   */
  supersedeImagesBefore(id) {
    for (const [other, pending] of this.pending) {
      if (other < id && pending.type === "Image") {
        this.pending.delete(other);
        pending.fail(new Superseded(`Image request ${other} was superseded by ${id}`));
      }
    }
  }
}
