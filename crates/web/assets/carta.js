// @ts-check
// The 3-D view as a CARTA frontend embeds it, on CARTA's one socket: the page speaks CARTA's
// ICD itself (REGISTER_VIEWER, OPEN_FILE under a file id it picks; cvol/carta-icd.js stands in
// for CARTA's protobuf classes), hands the same socket to the carta-volume client
// (`CvolClient.attach`), offers it each frame before its own decoder, and shows `VolumeView`.
// Served by `cvol serve` at /carta.html; `?backend=ws://…` is the CARTA-shaped host (with its
// token), `file` the image to open (default radio.image), `fileId` its id (default 7).
import { CvolClient, VolumeView, isPluginFrame, registerViewerMessage, openFileMessage, readOpenFileAck, CARTA_EVENTS } from "./cvol/index.js";

const params = new URLSearchParams(location.search);
const backend = params.get("backend") ?? `ws://${location.hostname}:3002/`;
const fileName = params.get("file") ?? "radio.image";
const fileId = Number(params.get("fileId") ?? 7);
const status = /** @type {HTMLElement} */ (document.getElementById("status"));

/** What the tests read besides the view: what reached the page's own CARTA decoder. */
const page = {
  /** CARTA event types the page's own decoder received, in order. */
  cartaEvents: /** @type {number[]} */ ([]),
  /** Plugin frames that reached the CARTA decoder (must stay 0). */
  pluginFramesInCartaDecoder: 0,
  /** CARTA frames the plugin's client claimed (must stay 0). */
  cartaFramesClaimed: 0,
  /** OPEN_FILE_ACK: {success, message}. */
  openFileAck: /** @type {{success: boolean, message: string} | null} */ (null),
  /** The proxy frames the view drew and the levels it showed. */
  proxyFrames: 0,
  levels: /** @type {string[]} */ ([]),
  stillsShown: 0,
  ready: false,
  errors: /** @type {string[]} */ ([]),
  view: /** @type {VolumeView | null} */ (null),
};
Object.assign(window, { cartaPage: page });
const fail = (/** @type {unknown} */ error) => {
  const text = error instanceof Error ? `${error.name}: ${error.message}` : String(error);
  page.errors.push(text);
  status.textContent = text;
};

const socket = new WebSocket(backend);
socket.binaryType = "arraybuffer";
/** @type {{client: CvolClient | null}} */
const plugin = { client: null };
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
  if (plugin.client?.offer(data)) {
    if (carta) page.cartaFramesClaimed++;
    return;
  }
  cartaDecoder(data);
});
socket.addEventListener("close", (event) => plugin.client?.transportClosed(event.code, event.reason));
const nextEvent = (/** @type {number} */ type) => new Promise((resolve) => awaitingEvent.set(type, resolve));

async function main() {
  await new Promise((resolve, reject) => {
    socket.addEventListener("open", resolve, { once: true });
    socket.addEventListener("error", () => reject(new Error(`cannot connect to ${backend}`)), { once: true });
  });
  const registered = nextEvent(CARTA_EVENTS.REGISTER_VIEWER_ACK);
  socket.send(registerViewerMessage());
  await registered;
  const client = await CvolClient.attach({ send: (text) => socket.send(text), isOpen: () => socket.readyState === WebSocket.OPEN });
  plugin.client = client;
  const acknowledged = nextEvent(CARTA_EVENTS.OPEN_FILE_ACK);
  socket.send(openFileMessage({ file: fileName, fileId }));
  page.openFileAck = readOpenFileAck(/** @type {Uint8Array} */ (await acknowledged));
  if (!page.openFileAck.success) throw new Error(`OPEN_FILE ${fileName}: ${page.openFileAck.message}`);
  const view = new VolumeView(/** @type {HTMLElement} */ (document.getElementById("view")), { client });
  page.view = view;
  Object.assign(window, { cvolView: view });
  view.on("proxy", () => page.proxyFrames++);
  view.on("still", () => page.stillsShown++);
  view.on("error", (error) => fail(error));
  view.on("state", (state) => {
    if (state.level && page.levels[page.levels.length - 1] !== state.level) page.levels.push(state.level);
  });
  // CARTA's usual scene: 3σ to the cube's peak (the top is the peak's at open).
  view.setRamp({ threshold: 3 });
  await view.open({ fileId });
  page.ready = true;
  const dimensions = view.state.cubeDimensions ?? [];
  status.textContent = `${view.state.file} (file_id ${fileId}): ${dimensions.join("×")}, proxy levels ${page.levels.join(", ")}`;
}

main().catch(fail);
