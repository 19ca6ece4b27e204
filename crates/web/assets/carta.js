// @ts-check
// The 3-D view as a CARTA frontend would embed it, on CARTA's one socket: the page speaks
// CARTA's ICD itself (REGISTER_VIEWER, OPEN_FILE under a file id it picks, binary protobuf
// frames with the 8-byte header) and hands the same socket to the carta-volume client
// (`CvolClient.attach`), offering it each frame before its own decoder. The widget is a canvas,
// the library's proxy renderer, level loader and hybrid policy, and a drag to orbit. Served by `cvol serve`
// at /carta.html; `?backend=ws://…` is the CARTA-shaped host (with its token), `file` the image
// to open (default radio.image), `fileId` its id (default 7).
import { CvolClient, HybridStills, LevelLoader, ProxyRenderer, isPluginFrame } from "./cvol/index.js";

const params = new URLSearchParams(location.search);
const backend = params.get("backend") ?? `ws://${location.hostname}:3002/`;
const fileName = params.get("file") ?? "radio.image";
const fileId = Number(params.get("fileId") ?? 7);

const canvas = /** @type {HTMLCanvasElement} */ (document.getElementById("proxy"));
const still = /** @type {HTMLImageElement} */ (document.getElementById("still"));
const status = /** @type {HTMLElement} */ (document.getElementById("status"));

/** What the tests read. */
const page = {
  /** CARTA event types the page's own decoder received, in order. */
  cartaEvents: /** @type {number[]} */ ([]),
  /** Plugin frames that reached the CARTA decoder (must stay 0). */
  pluginFramesInCartaDecoder: 0,
  /** CARTA frames the plugin's client claimed (must stay 0). */
  cartaFramesClaimed: 0,
  /** OPEN_FILE_ACK: {success, message}. */
  openFileAck: /** @type {{success: boolean, message: string} | null} */ (null),
  proxyFrames: 0,
  /** The levels the loader showed, in order. */
  levels: /** @type {string[]} */ ([]),
  ready: false,
  stills: /** @type {HybridStills | null} */ (null),
  stillsShown: 0,
  errors: /** @type {string[]} */ ([]),
};
Object.assign(window, { cartaPage: page });
const fail = (/** @type {unknown} */ error) => {
  const text = error instanceof Error ? `${error.name}: ${error.message}` : String(error);
  page.errors.push(text);
  status.textContent = text;
};

// CARTA's framing: {u16 event type, u16 ICD version, u32 request id} + protobuf.
const ICD_VERSION = 28;
/**
 * @param {number} type
 * @param {number} requestId
 * @param {number[]} body
 */
function cartaMessage(type, requestId, body = []) {
  const bytes = new Uint8Array(8 + body.length);
  const view = new DataView(bytes.buffer);
  view.setUint16(0, type, true);
  view.setUint16(2, ICD_VERSION, true);
  view.setUint32(4, requestId, true);
  bytes.set(body, 8);
  return bytes.buffer;
}
/**
 * A protobuf string field.
 * @param {number} field
 * @param {string} text
 */
function stringField(field, text) {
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
/** OpenFile {directory 1, file 2, hdu 3, file_id 4 (sfixed32)}. */
function openFile(/** @type {string} */ file, /** @type {number} */ id) {
  const idBytes = [...new Uint8Array(new Int32Array([id]).buffer)];
  return cartaMessage(4, 2, [...stringField(1, ""), ...stringField(2, file), ...stringField(3, ""), (4 << 3) | 5, ...idBytes]);
}
/** OpenFileAck's success (1) and message (3); other fields skipped. */
function readOpenFileAck(/** @type {Uint8Array} */ body) {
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

const socket = new WebSocket(backend);
socket.binaryType = "arraybuffer";
/** @type {CvolClient | null} */
let client = null;
/** @type {Map<number, (body: Uint8Array) => void>} */
const awaitingEvent = new Map();

/** The frontend's own decoder (CARTA's BackendService.messageHandler). */
function cartaDecoder(/** @type {string | ArrayBuffer} */ data) {
  if (isPluginFrame(data)) {
    page.pluginFramesInCartaDecoder++;
    return;
  }
  if (typeof data === "string") return; // CARTA's PONG
  const type = new DataView(data).getUint16(0, true);
  page.cartaEvents.push(type);
  awaitingEvent.get(type)?.(new Uint8Array(data, 8));
  awaitingEvent.delete(type);
}

socket.addEventListener("message", (event) => {
  const data = event.data;
  const carta = data instanceof ArrayBuffer && !isPluginFrame(data);
  // The plugin's client first: it claims only its own frames.
  if (client?.offer(data)) {
    if (carta) page.cartaFramesClaimed++;
    return;
  }
  cartaDecoder(data);
});
socket.addEventListener("close", (event) => client?.transportClosed(event.code, event.reason));

const nextEvent = (/** @type {number} */ type) => new Promise((resolve) => awaitingEvent.set(type, resolve));
const renderer = new ProxyRenderer(canvas);
const orbit = { azimuth: -0.6, elevation: 0.45 };
/** @type {import("./cvol/client.js").BigFileDimensions | null} */
let cube = null;

/** The Image request of the view on screen. */
function currentView() {
  if (!cube) return null;
  const [x, y, z] = cube.dimensions;
  const centre = [(x - 1) / 2, (y - 1) / 2, (z - 1) / 2];
  const distance = 2.2 * Math.max(x, y, z);
  const back = [Math.cos(orbit.elevation) * Math.cos(orbit.azimuth), Math.cos(orbit.elevation) * Math.sin(orbit.azimuth), Math.sin(orbit.elevation)];
  const sigma = cube.statistics.noise_sigma || 1;
  const [low, high] = [3 * sigma, Math.max(4 * sigma, cube.statistics.max ?? 10 * sigma)];
  return {
    file_id: fileId,
    width: canvas.clientWidth,
    height: canvas.clientHeight,
    camera: { position: centre.map((c, i) => c + distance * back[i]), focal_point: centre, view_up: [0, 0, 1], view_angle: 30 },
    transfer_function: {
      colors: [[low, 0.1, 0.2, 0.8], [high, 1, 0.9, 0.6]],
      opacity: [[low, 0], [high, 0.9]],
      unit_distance: Math.max(x, y, z) / 100,
    },
  };
}

function draw() {
  const view = currentView();
  if (!view || !cube) return;
  canvas.width = view.width;
  canvas.height = view.height;
  renderer.render({ ...view, step: 0.5 }, cube.dimensions);
  page.proxyFrames++;
}

async function main() {
  await new Promise((resolve, reject) => {
    socket.addEventListener("open", resolve, { once: true });
    socket.addEventListener("error", () => reject(new Error(`cannot connect to ${backend}`)), { once: true });
  });
  const registered = nextEvent(18);
  socket.send(cartaMessage(1, 1));
  await registered;
  client = await CvolClient.attach({ send: (text) => socket.send(text), isOpen: () => socket.readyState === WebSocket.OPEN });
  const acknowledged = nextEvent(21);
  socket.send(openFile(fileName, fileId));
  page.openFileAck = readOpenFileAck(/** @type {Uint8Array} */ (await acknowledged));
  if (!page.openFileAck.success) throw new Error(`OPEN_FILE ${fileName}: ${page.openFileAck.message}`);
  cube = await client.selectFileId(fileId);
  const opened = cube;
  const loader = new LevelLoader({
    client: () => /** @type {CvolClient} */ (client),
    renderer,
    fileId,
    crop: () => [0, opened.dimensions[0], 0, opened.dimensions[1], 0, opened.dimensions[2]],
    onLevel: (proxy) => {
      renderer.setLevel(proxy);
      page.levels.push(`${proxy.xy}×${proxy.xy}×${proxy.z}`);
      draw();
    },
    say: (text) => { status.textContent = text; },
    failed: fail,
  });
  await loader.load(cube, loader.begin());
  const stills = new HybridStills({
    client,
    view: currentView,
    show: ({ image, final, current }) => {
      const url = URL.createObjectURL(new Blob([image.data], { type: "image/jpeg" }));
      still.onload = () => {
        URL.revokeObjectURL(url);
        if (!current()) return;
        still.classList.add("shown");
        if (final) page.stillsShown++;
      };
      still.src = url;
    },
    hide: () => still.classList.remove("shown"),
    settled: () => loader.refine().catch(fail),
    failed: fail,
  });
  page.stills = stills;
  /** @type {{x: number, y: number} | null} */
  let last = null;
  canvas.addEventListener("pointerdown", (event) => {
    last = { x: event.clientX, y: event.clientY };
    canvas.setPointerCapture(event.pointerId);
    stills.dragStarted();
  });
  canvas.addEventListener("pointermove", (event) => {
    if (!last) return;
    orbit.azimuth -= (event.clientX - last.x) * 0.01;
    orbit.elevation = Math.max(-1.5, Math.min(1.5, orbit.elevation + (event.clientY - last.y) * 0.01));
    last = { x: event.clientX, y: event.clientY };
    draw();
    stills.changed();
  });
  canvas.addEventListener("pointerup", () => {
    last = null;
    draw();
    stills.dragEnded();
  });
  page.ready = true;
  status.textContent = `${cube.file} (file_id ${fileId}): ${cube.dimensions.join("×")}, proxy levels ${page.levels.join(", ")}`;
}

main().catch(fail);
