// @ts-check
// The hybrid viewer: the proxy drawn locally (cvol/proxy.js) while the user drags, zooms or
// changes the transfer function; 200 ms after the last input, one Image request for exactly
// the view on screen at the canvas's device-pixel size, shown with a short crossfade when it
// arrives, unless the view changed meanwhile. `?file=NAME` opens a cube at load.
import { CvolClient, DecoderPool, Superseded } from "./cvol/index.js";
import { ProxyRenderer, placeBrick } from "./cvol/proxy.js";

const IDLE_MS = 200;

/** Colour maps: colours at the threshold, the knee and the top of the ramp. */
const COLOUR_MAPS = {
  fire: [[0.15, 0.3, 0.9], [0.95, 0.6, 0.2], [1, 1, 1]],
  ice: [[0.05, 0.1, 0.35], [0.3, 0.7, 0.95], [0.9, 1, 1]],
  grey: [[0.25, 0.25, 0.25], [0.7, 0.7, 0.7], [1, 1, 1]],
  viridis: [[0.27, 0.0, 0.33], [0.13, 0.57, 0.55], [0.99, 0.91, 0.14]],
};
/** The finer level's budget: what the streams so far move in about this long. */
const FINER_LEVEL_SECONDS = 2;
const MAX_FINER_VOXELS = 1 << 24;

const params = new URLSearchParams(location.search);
/** @param {string} id */
const element = (id) => /** @type {HTMLElement} */ (document.getElementById(id));
const canvas = /** @type {HTMLCanvasElement} */ (element("proxy"));
const still = /** @type {HTMLImageElement} */ (element("still"));
const status = element("status");
const progress = /** @type {HTMLProgressElement} */ (element("progress"));

/** For tests and the curious: what the viewer did. */
const state = {
  ready: false,
  errors: /** @type {string[]} */ ([]),
  imageRequests: 0,
  stillsShown: 0,
  stillsDropped: 0,
  level: /** @type {string | null} */ (null),
  /** @type {any} */ renderer: null,
  /** @type {any} */ view: null,
  /** @type {(() => void) | null} */ redraw: null,
  /** @type {any} */ lastRequest: null,
  /** @type {[number, number, number] | null} */ cubeDimensions: null,
  /** Timings (ms): selection to the first proxy frame drawn; each proxy frame (to a pixel read
   * back, since `finish` returns early on some drivers); the last input to each final still on
   * screen, beside the server's time for that still (render, readback, encode). */
  timings: { firstProxy: /** @type {number | null} */ (null), frames: /** @type {number[]} */ ([]),
    inputToStill: /** @type {number[]} */ ([]), stillServer: /** @type {number[]} */ ([]) },
  noiseSigma: 1,
};
Object.assign(window, { cvolViewer: state });
window.addEventListener("error", (event) => state.errors.push(String(event.message)));
window.addEventListener("unhandledrejection", (event) => state.errors.push(String(event.reason)));

const renderer = new ProxyRenderer(canvas);
state.renderer = renderer;
const token = params.has("token") ? `?token=${encodeURIComponent(params.get("token") ?? "")}` : "";
const pool = await DecoderPool.create();
const client = await CvolClient.connect(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/${token}`, { decoder: pool });
element("connection").textContent = `connected to ${location.host}`;

/** @type {import("./cvol/client.js").BigFileDimensions | null} */
let cube = null;
/** Orbit state: angles in radians around the crop's centre, distance in world units. */
const orbit = { azimuth: -0.6, elevation: 0.45, distance: 0 };
let viewVersion = 0;
/** @type {ReturnType<typeof setTimeout> | undefined} */
let idleTimer;

/** @param {string} id */
const number = (id) => Number(/** @type {HTMLInputElement} */ (element(id)).value);

function currentView() {
  if (!cube) return null;
  const [x, y, z] = cube.dimensions;
  // The spectral axis stretched by 2^stretch (world z = channel · sz), and cropped to the
  // channels chosen: the proxy and the still both take `spacing` and `crop` as they are.
  const sz = 2 ** number("stretch");
  const z0 = Math.max(0, Math.min(z - 1, Math.floor(number("z0"))));
  const z1 = Math.max(z0 + 1, Math.min(z, Math.floor(number("z1"))));
  const centre = [(x - 1) / 2, (y - 1) / 2, ((z0 + z1 - 1) / 2) * sz];
  const { azimuth, elevation, distance } = orbit;
  const position = [
    centre[0] + distance * Math.cos(elevation) * Math.cos(azimuth),
    centre[1] + distance * Math.cos(elevation) * Math.sin(azimuth),
    centre[2] + distance * Math.sin(elevation),
  ];
  const sigma = cube.statistics.noise_sigma ?? 1;
  const max = cube.statistics.max ?? 1;
  const threshold = Number(/** @type {HTMLInputElement} */ (element("threshold")).value) * sigma;
  const top = Math.max(max, threshold * 1.01);
  const knee = threshold + 0.25 * (top - threshold);
  const map = COLOUR_MAPS[/** @type {keyof typeof COLOUR_MAPS} */ (/** @type {HTMLSelectElement} */ (element("colours")).value)] ?? COLOUR_MAPS.fire;
  const scale = window.devicePixelRatio || 1;
  return {
    width: Math.round(canvas.clientWidth * scale),
    height: Math.round(canvas.clientHeight * scale),
    mode: /** @type {HTMLSelectElement} */ (element("mode")).value,
    camera: { position, focal_point: centre, view_up: [0, 0, 1], view_angle: 30 },
    spacing: [1, 1, sz],
    crop: [0, x, 0, y, z0, z1],
    transfer_function: {
      colors: [[threshold, ...map[0]], [knee, ...map[1]], [top, ...map[2]]],
      opacity: [[threshold, 0], [knee, 0.5], [top, 0.9]],
      unit_distance: Math.max(x, y, z) / 100,
    },
  };
}

/** When the current cube was selected, until its first proxy frame. */
let selectedAt = 0;
/** When the last input came. */
let lastInputAt = 0;

function drawProxy() {
  const view = currentView();
  if (!view || !cube || !renderer.level) return;
  state.view = view;
  canvas.width = view.width;
  canvas.height = view.height;
  const started = performance.now();
  renderer.render(view, cube.dimensions);
  const gl = renderer.gl;
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  const now = performance.now();
  state.timings.frames.push(now - started);
  if (state.timings.firstProxy === null && selectedAt > 0) state.timings.firstProxy = now - selectedAt;
}
state.redraw = drawProxy;

let drawPending = false;
/** Where the pointer was while a button is held, else null. */
/** @type {{x: number, y: number} | null} */
let drag = null;

/** Any input: the proxy at once, the still hidden, a new still asked for after the pause. */
function changed() {
  viewVersion++;
  lastInputAt = performance.now();
  still.classList.remove("shown");
  // One proxy frame per display frame, however many events arrive meanwhile.
  if (!drawPending) {
    drawPending = true;
    requestAnimationFrame(() => {
      drawPending = false;
      drawProxy();
    });
  }
  clearTimeout(idleTimer);
  // A button held down is a drag in progress, however slowly the pointer moves (a slow GPU's
  // frames can space its events more than the pause apart): the still waits for its release.
  if (!drag) idleTimer = setTimeout(askForStill, IDLE_MS);
}

async function askForStill() {
  const view = currentView();
  if (!view) return;
  const version = viewVersion;
  state.imageRequests++;
  state.lastRequest = view;
  const asked = performance.now();
  try {
    // Progressive: a preview on a grid half as fine first, shown as soon as it comes, then the
    // full still (the server cancels the latter when a newer request comes first).
    const show = (/** @type {import("./cvol/client.js").ImageReply} */ image, /** @type {boolean} */ final) => {
      const url = URL.createObjectURL(new Blob([image.data], { type: "image/jpeg" }));
      still.onload = () => {
        URL.revokeObjectURL(url);
        if (version !== viewVersion) return;
        still.classList.add("shown");
        if (!final) return;
        state.stillsShown++;
        const t = image.timings;
        state.timings.inputToStill.push(performance.now() - lastInputAt);
        state.timings.stillServer.push((t.render_ms ?? 0) + (t.readback_ms ?? 0) + (t.encode_ms ?? 0));
        status.textContent = `still: level ${image.level.xy}×${image.level.xy}×${image.level.z}, ${image.width}×${image.height}, ` +
          `render ${t.render_ms?.toFixed(0)} ms, on screen ${(performance.now() - asked).toFixed(0)} ms after the request`;
      };
      still.src = url;
    };
    const image = await client.requestImage({ ...view, format: "jpeg", quality: 92, progressive: true }, {
      onPreview: (preview) => {
        if (version === viewVersion) show(preview, false);
      },
    });
    if (version !== viewVersion) {
      state.stillsDropped++; // the user moved on: never show a still of a view left behind
      return;
    }
    show(image, true);
  } catch (error) {
    // Superseded: the server drew the newer request instead; never shown either way.
    if (error instanceof Superseded) state.stillsDropped++;
    else showError(error);
  }
}

Object.assign(state, { askForStill, changed, currentView, orbit });

/** @param {unknown} error */
function showError(error) {
  const message = error instanceof Error ? `${error.name}: ${error.message}` : String(error);
  state.errors.push(message);
  status.textContent = message;
}

/** Cancels the streams of the cube opened before. */
let opening = new AbortController();

/** @param {string} file */
async function open(file) {
  opening.abort();
  opening = new AbortController();
  const signal = opening.signal;
  selectedAt = performance.now();
  state.timings.firstProxy = null;
  const selected = await client.selectFile(file);
  if (signal.aborted) return;
  cube = selected;
  state.cubeDimensions = cube.dimensions;
  state.noiseSigma = cube.statistics.noise_sigma ?? 1;
  const [x, y, z] = cube.dimensions;
  orbit.distance = 1.5 * Math.max(x, y, z);
  const [first, last] = [/** @type {HTMLInputElement} */ (element("z0")), /** @type {HTMLInputElement} */ (element("z1"))];
  first.max = last.max = String(z);
  first.value = "0";
  last.value = String(z);
  const voxels = (/** @type {import("./cvol/client.js").Level} */ l) => l.dimensions[0] * l.dimensions[1] * l.dimensions[2];
  const coarsest = cube.levels[cube.levels.length - 1];
  const started = performance.now();
  const bytes = await stream(coarsest, signal);
  if (signal.aborted) return;
  const seconds = (performance.now() - started) / 1000;
  // Budget from what the first stream achieved (payload bytes per voxel and bytes per second).
  const bytesPerVoxel = bytes / voxels(coarsest);
  const budget = Math.min(MAX_FINER_VOXELS, (FINER_LEVEL_SECONDS * bytes) / Math.max(seconds, 1e-3) / bytesPerVoxel);
  const finer = cube.levels.find((l) => l !== coarsest && voxels(l) <= budget && renderer.fits(l.dimensions));
  if (finer && voxels(finer) > voxels(coarsest)) await stream(finer, signal);
  if (!signal.aborted) state.ready = true;
}

/**
 * Streams one level into the proxy; returns the payload bytes.
 * @param {import("./cvol/client.js").Level} level
 * @param {AbortSignal} signal
 */
async function stream(level, signal) {
  const values = new Float32Array(level.dimensions[0] * level.dimensions[1] * level.dimensions[2]);
  const proxy = { xy: level.xy, z: level.z, dimensions: level.dimensions, values };
  let bytes = 0;
  progress.value = 0;
  for await (const brick of client.streamVolume({ level: { xy: level.xy, z: level.z } }, { signal })) {
    placeBrick(proxy, brick);
    bytes += brick.bytes;
    progress.max = brick.count;
    progress.value = brick.index;
  }
  if (signal.aborted) return bytes;
  renderer.setLevel(proxy);
  state.level = `${level.xy}×${level.xy}×${level.z}`;
  status.textContent = `proxy: level ${state.level} (${level.dimensions.join("×")}), ${(bytes / 1024).toFixed(0)} KiB`;
  changed();
  return bytes;
}

// Orbit with one pointer (mouse, pen, a finger), pinch with two fingers, zoom with the wheel.
/** The pointers down, by id: where each was last. */
const pointers = new Map();
const spread = () => {
  const [a, b] = [...pointers.values()];
  return Math.hypot(a.x - b.x, a.y - b.y);
};
let pinch = 0;
canvas.addEventListener("pointerdown", (event) => {
  pointers.set(event.pointerId, { x: event.clientX, y: event.clientY });
  canvas.setPointerCapture(event.pointerId);
  drag = { x: event.clientX, y: event.clientY };
  pinch = pointers.size === 2 ? spread() : 0;
});
canvas.addEventListener("pointermove", (event) => {
  const last = pointers.get(event.pointerId);
  if (!last) return;
  const [dx, dy] = [event.clientX - last.x, event.clientY - last.y];
  pointers.set(event.pointerId, { x: event.clientX, y: event.clientY });
  if (pointers.size === 1) {
    orbit.azimuth -= dx * 0.01;
    orbit.elevation = Math.max(-1.5, Math.min(1.5, orbit.elevation + dy * 0.01));
  } else if (pointers.size === 2 && pinch > 0) {
    const now = spread();
    if (now > 0) orbit.distance *= pinch / now; // fingers apart: closer
    pinch = now;
  }
  changed();
});
const lifted = (/** @type {PointerEvent} */ event) => {
  if (!pointers.delete(event.pointerId)) return;
  pinch = 0;
  if (pointers.size === 0) {
    drag = null;
    changed();
  }
};
canvas.addEventListener("pointerup", lifted);
canvas.addEventListener("pointercancel", lifted);
canvas.addEventListener("wheel", (event) => {
  event.preventDefault();
  orbit.distance *= Math.exp(event.deltaY * 0.001);
  changed();
}, { passive: false });
element("mode").addEventListener("change", changed);
element("colours").addEventListener("change", changed);
for (const id of ["stretch", "z0", "z1"]) element(id).addEventListener("input", changed);
element("threshold").addEventListener("input", () => {
  element("threshold-value").textContent = `${/** @type {HTMLInputElement} */ (element("threshold")).value}σ`;
  changed();
});

const list = await client.listFiles("");
for (const entry of list.entries.filter((e) => e.kind === "file")) {
  const item = document.createElement("li");
  const button = document.createElement("button");
  button.textContent = entry.name;
  button.addEventListener("click", () => open(entry.name).catch(showError));
  item.append(button);
  element("entries").append(item);
}
const wanted = params.get("file");
if (wanted) await open(wanted).catch(showError);
else state.ready = true;
