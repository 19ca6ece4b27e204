// @ts-check
// The hybrid viewer: the proxy drawn locally (cvol/proxy.js) while the user drags, zooms or
// changes the transfer function; 200 ms after the last input, one Image request for exactly
// the view on screen at the canvas's device-pixel size, shown with a short crossfade when it
// arrives, unless the view changed meanwhile. `?file=NAME` opens a cube at load;
// `?maxTexture=N` lowers the 3-D texture limit and `?maxVoxels=N` the voxels of one texture
// (to see how a small device copes).
import { CvolClient, DecoderPool, Superseded } from "./cvol/index.js";
import { ProxyRenderer } from "./cvol/proxy.js";
import { HybridStills } from "./cvol/hybrid.js";
import { LevelLoader } from "./cvol/loader.js";
import { WorldAxes, SPECTRAL_NAMES, spectralChoices, projector } from "./cvol/axes.js";
import { SlicePanel, colourOf, valueLabel } from "./cvol/slices.js";

const IDLE_MS = 200;
/** While the user moves, the proxy's pixel grid is coarsened until a frame takes about this. */
const FRAME_TARGET_MS = 40;
const MAX_COST = 64;
/** Colour maps: colours at the threshold, the knee and the top of the ramp. */
const COLOUR_MAPS = {
  fire: [[0.15, 0.3, 0.9], [0.95, 0.6, 0.2], [1, 1, 1]],
  ice: [[0.05, 0.1, 0.35], [0.3, 0.7, 0.95], [0.9, 1, 1]],
  grey: [[0.25, 0.25, 0.25], [0.7, 0.7, 0.7], [1, 1, 1]],
  viridis: [[0.27, 0.0, 0.33], [0.13, 0.57, 0.55], [0.99, 0.91, 0.14]],
};
/** A finer level is streamed when the streams so far say it arrives in about this long. */
const FINER_LEVEL_SECONDS = 2;
/** At most this many voxels in one texture (`?maxVoxels=N` lowers it, as a small device would). */
const MAX_FINER_VOXELS = Math.min(1 << 24, Number(new URLSearchParams(location.search).get("maxVoxels") ?? Infinity) || Infinity);
/** The codec's tolerance for the first level, in units of the cube's noise σ: a quarter of the
 * noise, invisible under any transfer function that starts at or above 1σ. Finer levels may
 * take up to 1σ when that is what lets them arrive within the budget. */
const ACCURACY_SIGMAS = [0.25, 0.5, 1];

const params = new URLSearchParams(location.search);
/** @param {string} id */
const element = (id) => /** @type {HTMLElement} */ (document.getElementById(id));
/** @param {string} id */
const input = (id) => /** @type {HTMLInputElement} */ (document.getElementById(id));
const canvas = /** @type {HTMLCanvasElement} */ (element("proxy"));
const still = /** @type {HTMLImageElement} */ (element("still"));
const status = element("status");
const message = element("message");
const progress = /** @type {HTMLProgressElement} */ (element("progress"));
const histogramCanvas = /** @type {HTMLCanvasElement} */ (element("histogram"));
const colourBarCanvas = /** @type {HTMLCanvasElement} */ (element("colour-bar"));
const axesCanvas = /** @type {HTMLCanvasElement} */ (element("axes"));


/** For tests and the curious: what the viewer did. */
const state = {
  ready: false,
  connected: false,
  reconnects: 0,
  errors: /** @type {string[]} */ ([]),
  /** Messages shown to the user (server errors, limits), newest last. */
  messages: /** @type {string[]} */ ([]),
  imageRequests: 0,
  stillsShown: 0,
  level: /** @type {string | null} */ (null),
  /** Whether the cube's statistics are estimates still (a big FITS cube being read). */
  estimated: false,
  /** What the level loader is doing (cvol/loader.js's states). */
  loading: /** @type {string} */ ("idle"),
  /** The levels streamed, in order: `{level, crop, accuracySigma, bytes, seconds, approximate}`. */
  streams: /** @type {any[]} */ ([]),
  /** Payload bytes of bricks and stills received. */
  bytesReceived: 0,
  /** What the proxy's frames cost below a full frame while moving (see `drawProxy`). */
  cost: 16,
  /** Whether moving frames draw the coarsest level instead (the one shown is too slow even at
   * the largest cost factor), and their own cost factor. */
  motionFallback: false,
  motionCost: 4,
  /** @type {any} */ renderer: null,
  /** @type {any} */ view: null,
  /** @type {((cost?: number) => void) | null} */ redraw: null,
  /** @type {any} */ lastRequest: null,
  /** What the colour bar shows: `{unit, ticks: [{value, sigma, y}], top, bottom, barWidth}`. */
  /** @type {any} */ colourBar: null,
  /** The last figure saved: `{width, height, bytes, request, markers, dataUrl}`. */
  /** @type {any} */ figure: null,
  /** The catalogue loaded: `{sources, rejected}`; its markers drawn, `{line, x, y, voxel,
   * hidden, depth, shownAt}`, over the still or the proxy (`markersOver`). */
  /** @type {any} */ catalogue: null,
  /** @type {any[]} */ markers: [],
  /** @type {"still" | "proxy"} */ markersOver: "proxy",
  /** @type {number | null} */ hovered: null,
  /** @type {[number, number, number] | null} */ cubeDimensions: null,
  /** Timings (ms): selection (and the page's navigation) to the first proxy frame drawn; each proxy frame (to a pixel read
   * back, since `finish` returns early on some drivers); each final still's request to its
   * being on screen, beside the server's time for that request (render, readback and encode of
   * its preview and its final still). */
  timings: { firstProxy: /** @type {number | null} */ (null), firstProxyFromLoad: /** @type {number | null} */ (null),
    /** selection to the loader's last level shown (its state "ready") */
    finestProxy: /** @type {number | null} */ (null), frames: /** @type {number[]} */ ([]),
    requestToStill: /** @type {number[]} */ ([]), stillServer: /** @type {number[]} */ ([]) },
  noiseSigma: 1,
};
Object.assign(window, { cvolViewer: state });
window.addEventListener("error", (event) => state.errors.push(String(event.message)));
window.addEventListener("unhandledrejection", (event) => state.errors.push(String(event.reason)));

const renderer = new ProxyRenderer(canvas, { maxTextureSize: params.has("maxTexture") ? Number(params.get("maxTexture")) : undefined });
state.renderer = renderer;
const token = params.has("token") ? `?token=${encodeURIComponent(params.get("token") ?? "")}` : "";
const address = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/${token}`;
const pool = await DecoderPool.create();
/** @type {CvolClient} */
let client = await connect();

/** @returns {Promise<CvolClient>} */
async function connect() {
  const connected = await CvolClient.connect(address, { decoder: pool });
  connected.addEventListener("close", () => lostConnection(connected));
  state.connected = true;
  element("connection").textContent = `connected to ${location.host}`;
  element("connection").classList.remove("error");
  return connected;
}

/** The host went away: say so, try again with growing pauses, then reopen what was open. */
async function lostConnection(/** @type {CvolClient} */ lost) {
  if (lost !== client) return;
  state.connected = false;
  loader.begin();
  element("connection").textContent = `connection to ${location.host} lost; reconnecting…`;
  element("connection").classList.add("error");
  for (let wait = 250; ; wait = Math.min(4000, wait * 2)) {
    await new Promise((resolve) => setTimeout(resolve, wait));
    try {
      client = await connect();
      break;
    } catch {
      // not back yet
    }
  }
  state.reconnects++;
  await showFolder(folder).catch(showError);
  if (cube) await open(cube.file, { keepView: true }).catch(showError);
}

/** @type {import("./cvol/client.js").BigFileDimensions | null} */
let cube = null;
/** Orbit state: angles in radians around the crop's centre (moved by `pan`, world units along
 * the screen's right and up), distance in world units. */
const orbit = { azimuth: -0.6, elevation: 0.45, distance: 0, pan: [0, 0] };

/** @param {string} id */
const number = (id) => Number(input(id).value);

/** The crop box from the inputs, clamped to the cube: [x0, x1, y0, y1, z0, z1], half-open. */
function cropBox() {
  const dimensions = cube?.dimensions ?? [1, 1, 1];
  /** @type {number[]} */
  const box = [];
  ["x", "y", "z"].forEach((axis, i) => {
    const n = dimensions[i];
    const low = Math.max(0, Math.min(n - 1, Math.floor(number(`${axis}0`)) || 0));
    const high = Math.max(low + 1, Math.min(n, Math.floor(number(`${axis}1`)) || n));
    box.push(low, high);
  });
  return /** @type {[number, number, number, number, number, number]} */ (box);
}

/** The camera's direction from the focal point, and the screen's right and up, in world space. */
function cameraBasis() {
  const { azimuth, elevation } = orbit;
  const back = [Math.cos(elevation) * Math.cos(azimuth), Math.cos(elevation) * Math.sin(azimuth), Math.sin(elevation)];
  // right = forward × z and up = right × forward, with forward = −back.
  const norm = Math.hypot(back[0], back[1]) || 1;
  const right = [-back[1] / norm, back[0] / norm, 0];
  const up = [-right[1] * back[2], right[0] * back[2], right[1] * back[0] - right[0] * back[1]];
  return { back, right, up };
}

/** The transfer function's ramp, in units of σ: from `threshold` to `top`. */
function ramp() {
  const sigma = cube?.statistics.noise_sigma || 1;
  const threshold = Math.max(0, number("threshold"));
  const top = Math.max(threshold + 0.01, number("top") || (cube?.statistics.max ?? 1) / sigma);
  return { sigma, threshold, top };
}

function currentView() {
  if (!cube) return null;
  // The spectral axis stretched by 2^stretch (world z = channel · sz), and the crop box: the
  // proxy and the still both take `spacing` and `crop` as they are.
  const sz = 2 ** number("stretch");
  const crop = cropBox();
  const { back, right, up } = cameraBasis();
  const centre = [(crop[0] + crop[1] - 1) / 2, (crop[2] + crop[3] - 1) / 2, ((crop[4] + crop[5] - 1) / 2) * sz];
  const focal = centre.map((c, i) => c + orbit.pan[0] * right[i] + orbit.pan[1] * up[i]);
  const position = focal.map((c, i) => c + orbit.distance * back[i]);
  const { sigma, threshold, top } = ramp();
  const [low, high] = [threshold * sigma, top * sigma];
  const knee = low + 0.25 * (high - low);
  const map = COLOUR_MAPS[/** @type {keyof typeof COLOUR_MAPS} */ (/** @type {HTMLSelectElement} */ (element("colours")).value)] ?? COLOUR_MAPS.fire;
  const scale = window.devicePixelRatio || 1;
  const [x, y, z] = cube.dimensions;
  return {
    width: Math.round(canvas.clientWidth * scale),
    height: Math.round(canvas.clientHeight * scale),
    mode: /** @type {HTMLSelectElement} */ (element("mode")).value,
    camera: { position, focal_point: focal, view_up: [0, 0, 1], view_angle: 30 },
    spacing: [1, 1, sz],
    crop,
    transfer_function: {
      colors: [[low, ...map[0]], [knee, ...map[1]], [high, ...map[2]]],
      opacity: [[low, 0], [knee, 0.5], [high, 0.9]],
      unit_distance: Math.max(x, y, z) / 100,
    },
  };
}

/** When the current cube was selected, until its first proxy frame. */
let selectedAt = 0;
let lastFrameMs = 0;

/**
 * Draws the proxy of the current view, at a cost factor `cost` (≥ 1) below a full frame's: first
 * a pixel grid up to 4× coarser per axis than the canvas's (the page scales it up, smoothed),
 * then rays sampled up to 4× more sparsely (the opacity correction keeps the brightness). By
 * default the factor that kept the last frames near FRAME_TARGET_MS, so that motion stays fluid
 * on a slow device (SwiftShader: seconds per full frame) and the still, when it comes, never
 * waits long for the GPU.
 * @param {number} [cost]
 */
function drawProxy(cost) {
  const view = currentView();
  if (!view || !cube || !renderer.level) return;
  state.view = view;
  // Level of detail as a last resort: the coarsest level while moving, when the level shown
  // takes more than twice the target even on the coarsest pixel grid and sparsest step.
  const motion = cost === undefined && state.motionFallback && renderer.motion !== null;
  const c = Math.max(1, cost ?? (motion ? state.motionCost : state.cost));
  const k = Math.min(4, Math.sqrt(c));
  const stepScale = Math.min(4, c / (k * k));
  canvas.width = Math.max(1, Math.round(view.width / k));
  canvas.height = Math.max(1, Math.round(view.height / k));
  const started = performance.now();
  renderer.render({ ...view, step: 0.5 * stepScale }, cube.dimensions, { motion });
  const gl = renderer.gl;
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  const now = performance.now();
  lastFrameMs = now - started;
  state.timings.frames.push(lastFrameMs);
  if (cost === undefined) {
    // Half-way (in log) to the factor that would have hit the target.
    const next = Math.max(1, Math.min(MAX_COST, c * Math.sqrt(lastFrameMs / FRAME_TARGET_MS)));
    if (motion) state.motionCost = next;
    else {
      state.cost = next;
      if (c >= MAX_COST && lastFrameMs > 2 * FRAME_TARGET_MS) state.motionFallback = true;
    }
  }
  if (state.timings.firstProxy === null && selectedAt > 0) {
    state.timings.firstProxy = now - selectedAt;
    state.timings.firstProxyFromLoad = now; // performance.now() counts from the navigation
  }
  const level = motion && renderer.motion ? renderer.motion.level : renderer.level;
  const part = level.origin ? ` of the crop (${level.dimensions.join("×")})` : "";
  const name = motion ? `${level.xy}×${level.xy}×${level.z} while moving` : state.level;
  status.textContent = `proxy: level ${name}${part}, ${canvas.width}×${canvas.height} px` +
    `${stepScale > 1.01 ? `, ${stepScale.toFixed(1)}× the still's step` : ""}, ${lastFrameMs.toFixed(0)} ms per frame, ` +
    `${(state.bytesReceived / 1024).toFixed(0)} KiB received`;
}
state.redraw = drawProxy;

let drawPending = false;

/** One proxy frame per display frame, however many events arrive meanwhile. */
function scheduleDraw() {
  if (drawPending) return;
  drawPending = true;
  requestAnimationFrame(() => {
    drawPending = false;
    drawProxy();
  });
}

/** The view a still was last asked for (its HybridStills version). */
let stillVersion = -1;

/** The pause → still policy (cvol/hybrid.js): stale stills never shown, progressive stills. */
const stills = new HybridStills({
  // Through `client` as it is now: a reconnect replaces it.
  client: { requestImage: (request, options) => client.requestImage(request, options) },
  idleMs: IDLE_MS,
  view: () => {
    const view = currentView();
    if (!view) return view;
    stillVersion = stills.version;
    state.imageRequests++;
    writeViewToAddress();
    // With markers to place, the still brings its depth image.
    state.lastRequest = sources.length > 0 ? { ...view, depth: true } : view;
    return state.lastRequest;
  },
  show: ({ image, final, requestedAt, serverMs, current }) => {
    state.bytesReceived += image.data.length;
    const t = image.timings;
    const url = URL.createObjectURL(new Blob([image.data], { type: "image/jpeg" }));
    still.onload = () => {
      URL.revokeObjectURL(url);
      if (!current()) return;
      still.classList.add("shown");
      stillDepth = image.depth ? { depth: image.depth, width: image.width, height: image.height } : null;
      if (sources.length > 0) drawAxes();
      if (!final) return;
      state.stillsShown++;
      const onScreen = performance.now() - requestedAt;
      state.timings.requestToStill.push(onScreen);
      state.timings.stillServer.push(serverMs);
      status.textContent = `still: level ${image.level.xy}×${image.level.xy}×${image.level.z}, ${image.width}×${image.height} px, ` +
        `render ${t.render_ms?.toFixed(0)} ms, on screen ${onScreen.toFixed(0)} ms after the request`;
    };
    still.src = url;
  },
  hide: () => {
    still.classList.remove("shown");
    stillDepth = null;
  },
  // The user stopped: a finer level of the crop too, when it now fits the budget.
  settled: () => loader.refine().catch(showError),
  failed: showError,
});
// Stills dropped: of a view left behind, or superseded by a newer request.
Object.defineProperty(state, "stillsDropped", { get: () => stills.counts.dropped, enumerable: true });

/** Any input: the proxy at once, the still hidden, a new still asked for after the pause. */
function changed() {
  // The still is leaving: markers are drawn over the proxy from now on.
  stillDepth = null;
  scheduleDraw();
  drawHistogram();
  drawColourBar();
  drawAxes();
  // A button held down is a drag in progress, however slowly the pointer moves (a slow GPU's
  // frames can space its events more than the pause apart): the still waits for its release.
  stills.changed();
}

const askForStill = () => stills.ask().catch(showError);

Object.assign(state, { askForStill, changed, currentView, orbit });

/** @param {unknown} error */
function showError(error) {
  const text = error instanceof Error ? `${error.name}: ${error.message}` : String(error);
  if (!(error instanceof Superseded)) state.errors.push(text);
  say(text);
}

/** A message on screen (server errors, limits met), kept for the tests. */
function say(/** @type {string} */ text) {
  if (state.messages[state.messages.length - 1] !== text) state.messages.push(text);
  message.textContent = text;
}

/** Which levels the proxy shows (cvol/loader.js): the coarsest, a finer one within the byte
 * budget, the crop's, a big cube's exact pass awaited. */
const loader = new LevelLoader({
  client: () => client,
  renderer,
  crop: cropBox,
  maxFinerVoxels: MAX_FINER_VOXELS,
  finerLevelSeconds: FINER_LEVEL_SECONDS,
  accuracySigmas: ACCURACY_SIGMAS,
  // `?codec=zfp` keeps the proxy on ZFP; otherwise SZ3 where the host offers it.
  codecKind: params.get("codec") === "zfp" ? "zfp" : "sz3",
  say,
  note: (text) => { message.textContent = text; },
  onBrick: (bytes, index, count) => {
    state.bytesReceived += bytes;
    progress.max = count;
    progress.value = index;
  },
  onStream: (record) => state.streams.push(record),
  onState: (loading) => {
    state.loading = loading;
    if (loading === "ready" && state.timings.finestProxy === null && selectedAt > 0) {
      state.timings.finestProxy = performance.now() - selectedAt;
    }
    if (loading === "awaiting-exact") state.estimated = true;
  },
  onLevel: (proxy, shown) => {
    renderer.setLevel(proxy);
    const { level } = shown;
    if (shown.fallback) {
      state.level = `${level.xy}×${level.xy}×${level.z}`;
    } else {
      // The first level of a cube, its coarsest, is what moving frames fall back to; a new
      // level shown is tried at full detail again.
      if (shown.whole && renderer.motion === null) renderer.setMotionLevel(proxy);
      else state.motionFallback = false;
      state.level = `${level.xy}×${level.xy}×${level.z}${shown.approximate ? " (approximate)" : ""}`;
    }
    // A finer proxy changes nothing the still shows: no new request, and no frame drawn beneath
    // a still that is coming or shown (the next input draws it).
    if (stillVersion !== stills.version) scheduleDraw();
  },
  onExact: (opened) => {
    state.noiseSigma = opened.statistics.noise_sigma ?? 1;
    state.estimated = false;
    say("exact statistics");
    updateThresholdLabel();
    drawHistogram();
    drawColourBar();
  },
  // The first frame, and the first still after the pause (again once a big cube is exact: the
  // threshold in σ means another value then).
  onFirstLevel: () => changed(),
  failed: showError,
});

/**
 * @param {string} file
 * @param {{keepView?: boolean, fromAddress?: boolean}} [options] a reopen after a reconnect keeps
 *   the view and crop; the file a link names takes the view the link carries
 */
async function open(file, options = {}) {
  const signal = loader.begin();
  selectedAt = performance.now();
  state.timings.firstProxy = null;
  state.timings.finestProxy = null;
  state.ready = false;
  state.estimated = false;
  progress.value = 0;
  const selected = await client.selectFile(file);
  if (signal.aborted) return;
  cube = selected;
  state.cubeDimensions = cube.dimensions;
  state.noiseSigma = cube.statistics.noise_sigma ?? 1;
  // Nothing of the cube shown before is drawn with this one's view.
  renderer.level = null;
  renderer.setMotionLevel(null);
  state.motionFallback = false;
  for (const button of element("entries").querySelectorAll("button")) button.classList.toggle("selected", button.dataset.file === file);
  if (!options.keepView) resetView();
  // A new cube: its own axes (the edges' world coordinates are the cube's).
  worldAxes = new WorldAxes({ coordinates: (points) => client.coordinates(points) });
  if (!options.keepView) fillSpectralChoices();
  if (options.fromAddress) readViewFromAddress();
  describeUnits();
  drawHistogram();
  drawColourBar();
  slicePanel.setCube(cube.dimensions, { file });
  showSlice("XY", Math.floor((cube.dimensions[2] - 1) / 2));
  const coarsest = cube.levels[cube.levels.length - 1];
  if (!renderer.fits(coarsest.dimensions)) {
    say(`even the coarsest level (${coarsest.dimensions.join("×")}) exceeds this device's 3-D texture limit (${renderer.maxTextureSize}); nothing to draw locally, stills only`);
    state.ready = true;
    changed();
    return;
  }
  // A cube still being read for its exact statistics has no finer level to give soon (each is
  // averaged from the whole file on demand, beside the host's own pass): the loader holds those.
  await loader.load(cube, signal);
  if (signal.aborted) return;
  state.ready = true;
  loader.refine().catch(showError);
}

/** The slice panel (cvol/slices.js): a plane through the cube, its spectra. */
const slicePanel = new SlicePanel(
  { slice: /** @type {HTMLCanvasElement} */ (element("slice")), spectrum: /** @type {HTMLCanvasElement} */ (element("spectrum")), readout: element("slice-readout") },
  { client: { slice: (/** @type {any} */ plane) => client.slice(plane), spectrum: (/** @type {any} */ asked) => client.spectrum(asked),
              coordinates: (/** @type {any} */ points) => client.coordinates(points) },
    transfer: () => currentView()?.transfer_function ?? { colors: [[0, 0, 0, 0], [1, 1, 1, 1]] },
    onError: (error) => showError(error), onShown: () => drawAxes(),
    spectral: () => {
      const spectral = cube?.axes?.spectral;
      if (!spectral) return null;
      const name = cube?.axes?.axes?.[spectral.axis ?? 2]?.ctype ?? "";
      const choice = /** @type {Record<string, {unit: string, convert: (world: number) => number}>} */ (spectralChoices(name, 1e9 * (number("rest-frequency") || 0)))[input("spectral").value];
      return choice?.unit ? choice : null;
    } },
);
Object.assign(state, { slicePanel });
const slicePosition = /** @type {HTMLInputElement} */ (element("slice-position"));

/** Shows the slice panel's plane of `orientation` (its position kept within the cube). */
function showSlice(/** @type {import("./cvol/slices.js").Orientation} */ orientation, /** @type {number} */ position, angle = slicePanel.state.angle) {
  if (!cube) return;
  const [nx, ny] = cube.dimensions;
  const reach = Math.floor(Math.hypot(nx, ny) / 2);
  const axis = { XY: 2, XZ: 1, YZ: 0, PV: -1 }[orientation];
  slicePosition.min = String(axis < 0 ? -reach : 0);
  slicePosition.max = String(axis < 0 ? reach : cube.dimensions[axis] - 1);
  slicePosition.value = String(position);
  input("slice-angle").value = String(Math.round(angle));
  element("slice-position-value").textContent = axis < 0 ? `offset ${Math.round(position)}, at ${Math.round(angle)}°` : `${"xyz"[axis]} = ${Math.round(position)}`;
  slicePanel.show(orientation, position, angle);
}
for (const orientation of /** @type {const} */ (["XY", "XZ", "YZ", "PV"])) {
  element(`slice-${orientation.toLowerCase()}`).addEventListener("click", () => {
    if (!cube) return;
    const axis = { XY: 2, XZ: 1, YZ: 0, PV: -1 }[orientation];
    showSlice(orientation, axis < 0 ? 0 : Math.floor((cube.dimensions[axis] - 1) / 2));
  });
}
slicePosition.addEventListener("input", () => showSlice(slicePanel.state.orientation, Number(slicePosition.value)));
element("slice-angle").addEventListener("input", () => showSlice("PV", slicePanel.state.orientation === "PV" ? slicePanel.state.position : 0, Number(input("slice-angle").value)));
element("slice").tabIndex = 0;
element("slice").addEventListener("keydown", (/** @type {KeyboardEvent} */ event) => {
  const step = { ArrowUp: 1, ArrowRight: 1, ArrowDown: -1, ArrowLeft: -1 }[event.key];
  if (step === undefined) return;
  event.preventDefault();
  showSlice(slicePanel.state.orientation, slicePanel.state.position + step);
});
// Free rotation: shift-drag across the slice turns a position–velocity cut about the image's
// centre, a degree a pixel.
/** @type {number | null} */
let turningFrom = null;
element("slice").addEventListener("pointerdown", (event) => { turningFrom = event.shiftKey ? event.clientX : null; });
element("slice").addEventListener("pointermove", (event) => {
  if (turningFrom === null || !event.buttons) return;
  const turned = event.clientX - turningFrom;
  turningFrom = event.clientX;
  showSlice("PV", slicePanel.state.orientation === "PV" ? slicePanel.state.position : 0, slicePanel.state.angle + turned);
});

/** The world axes over the view (cvol/axes.js), in the frame's pixels. */
let worldAxes = new WorldAxes({ coordinates: (points) => client.coordinates(points) });
Object.defineProperty(state, "axes", { get: () => worldAxes.drawn, enumerable: true });
Object.assign(state, { coordinates: (/** @type {number[][]} */ pixels) => client.coordinates({ pixels }) });

/** The spectral choices the cube's axis offers, the rest frequency from its header. */
function fillSpectralChoices() {
  if (!cube) return;
  const spectral = cube.axes?.spectral;
  const name = cube.axes?.axes?.[spectral?.axis ?? 2]?.ctype ?? "";
  const rest = spectral?.rest_frequency_hz ?? (spectral?.rest_wavelength_m ? 299792458 / spectral.rest_wavelength_m : 0);
  input("rest-frequency").value = rest ? String(rest / 1e9) : "";
  const select = /** @type {HTMLSelectElement} */ (element("spectral"));
  const choices = Object.keys(spectralChoices(name, rest));
  select.replaceChildren(...choices.map((key) => new Option(SPECTRAL_NAMES[/** @type {keyof typeof SPECTRAL_NAMES} */ (key)], key)));
  // Velocity where the header makes one: what line astronomers read a cube in.
  select.value = choices.includes("radio") ? "radio" : choices[0];
}

/** The axes of the current view: the crop's edges converted once, drawn with every change. */
function drawAxes() {
  const view = currentView();
  const context = axesCanvas.getContext("2d");
  if (!context || !view) return;
  if (axesCanvas.width !== view.width || axesCanvas.height !== view.height) {
    axesCanvas.width = view.width;
    axesCanvas.height = view.height;
  }
  if (!input("show-axes").checked) {
    context.clearRect(0, 0, axesCanvas.width, axesCanvas.height);
    worldAxes.drawn = { ticks: [], edges: [], orientation: null };
  } else {
    const choice = { spectral: input("spectral").value, restFrequency: 1e9 * (number("rest-frequency") || 0) };
    const crop = view.crop;
    if (!worldAxes.crop || worldAxes.crop.some((v, i) => v !== crop[i])) {
      const axes = worldAxes;
      axes.setCrop(crop).then(() => {
        if (axes !== worldAxes) return;
        // Said once per crop converted: why the box counts voxels instead of world coordinates.
        if (axes.pixelAxes) say(`axes in pixels: ${axes.pixelAxes}`);
        drawAxes();
      }, showError);
    }
    worldAxes.draw(context, view, choice);
  }
  slicePanel.outline(context, view, projector(view));
  drawMarkers(context, view);
}

/** The catalogue's sources placed in the cube (`Catalogue` reply), for markers and the list. */
/** @type {{line: number, voxel: number[], fields: string[]}[]} */
let sources = [];
/** The catalogue's column names, for a source's description. */
/** @type {string[]} */
let sourceColumns = [];

/**
 * The depth image of the still on screen (`depth` of its Image reply, at its own size), or
 * null while the proxy shows: what decides which markers are behind the emission.
 * @type {{depth: Float32Array, width: number, height: number} | null}
 */
let stillDepth = null;

/** Over the proxy, markers tested against its emission per draw at most (each is one ray). */
const PROXY_DEPTH_TESTS = 200;

/**
 * Rings each source inside the crop at its projected position, in the frame's pixels; a source
 * behind the emission the picture shows (at its pixel, the depth where the opacity reaches one
 * half is nearer than the source) dimmed and dashed. Returns where each went and whether hidden.
 * @param {CanvasRenderingContext2D} context @param {any} view
 * @param {((column: number, row: number) => number) | null} depthOf the depth of the view's pixel
 *   (its integer column and row), or null: none tested
 * @param {number} scale line widths and radii in CSS pixels times this
 */
function paintMarkers(context, view, depthOf, scale) {
  const project = projector(view);
  const spacing = view.spacing ?? [1, 1, 1];
  const crop = view.crop;
  /** @type {any[]} */
  const markers = [];
  context.save();
  context.strokeStyle = "#5ce1e6";
  context.lineWidth = 1.5 * scale;
  for (const source of sources) {
    const inside = [0, 1, 2].every((k) => source.voxel[k] >= crop[2 * k] - 0.5 && source.voxel[k] <= crop[2 * k + 1] - 0.5);
    if (!inside) continue;
    const at = project(source.voxel.map((v, k) => v * spacing[k]));
    if (at.depth <= 0) continue;
    const [column, row] = [Math.floor(at.x), Math.floor(at.y)];
    const onFrame = column >= 0 && row >= 0 && column < view.width && row < view.height;
    const shownAt = depthOf && onFrame ? depthOf(column, row) : Infinity;
    const hidden = shownAt < at.depth;
    context.globalAlpha = hidden ? 0.4 : 1;
    context.setLineDash(hidden ? [3 * scale, 3 * scale] : []);
    context.beginPath();
    context.arc(at.x, at.y, 6 * scale, 0, 2 * Math.PI);
    context.stroke();
    markers.push({ line: source.line, x: at.x, y: at.y, voxel: source.voxel, hidden, depth: at.depth, shownAt });
  }
  context.restore();
  return markers;
}

/**
 * The markers over the view on screen: tested against the still's depth image while a still
 * shows, else against the proxy level's own march of the same pixel's ray (`depthAt`), so
 * proxy and still hide the same sources. `state.markers` keeps them (hover, click, tests).
 * @param {CanvasRenderingContext2D} context @param {any} view
 */
function drawMarkers(context, view) {
  /** @type {((column: number, row: number) => number) | null} */
  let depthOf = null;
  /** @type {"still" | "proxy"} */
  let over = "proxy";
  if (stillDepth) {
    const { depth, width, height } = stillDepth;
    // A preview is half the size: its pixel under the view's.
    depthOf = (column, row) => depth[Math.floor((row * height) / view.height) * width + Math.floor((column * width) / view.width)];
    over = "still";
  } else if (cube && renderer.level) {
    let tests = 0;
    const dimensions = cube.dimensions;
    depthOf = (column, row) => (tests++ < PROXY_DEPTH_TESTS ? renderer.depthAt(view, dimensions, column, row) : Infinity);
  }
  state.markers = paintMarkers(context, view, depthOf, window.devicePixelRatio || 1);
  state.markersOver = over;
}
// For tests: the depth of a pixel of the view in the still on screen (null when none shows).
Object.assign(state, {
  stillDepthAt: (/** @type {number} */ column, /** @type {number} */ row) => (stillDepth ? stillDepth.depth[row * stillDepth.width + column] : null),
});

/** The marker within 8 CSS pixels of a pointer at (`x`, `y`) over the stage, if any. */
function markerAt(/** @type {number} */ x, /** @type {number} */ y) {
  const scale = window.devicePixelRatio || 1;
  let best = null;
  let nearest = 8 * scale;
  for (const marker of state.markers ?? []) {
    const distance = Math.hypot(marker.x - x * scale, marker.y - y * scale);
    if (distance <= nearest) [best, nearest] = [marker, distance];
  }
  return best;
}

/** A source's row as the catalogue has it: `column = value` pairs. */
function describeSource(/** @type {{line: number, fields: string[]}} */ source) {
  return `line ${source.line}: ` + source.fields.map((f, i) => `${sourceColumns[i] ?? i} = ${f}`).join(", ");
}

/** Turns the view so that the source's voxel is at the frame's centre (the orbit's pan). */
function centreOn(/** @type {number[]} */ voxel) {
  const view = currentView();
  if (!view) return;
  const spacing = view.spacing ?? [1, 1, 1];
  const crop = view.crop;
  const centre = [(crop[0] + crop[1] - 1) / 2, (crop[2] + crop[3] - 1) / 2, (crop[4] + crop[5] - 1) / 2].map((v, k) => v * spacing[k]);
  const target = voxel.map((v, k) => v * spacing[k]);
  const { right, up } = cameraBasis();
  const offset = target.map((v, k) => v - centre[k]);
  orbit.pan = [offset[0] * right[0] + offset[1] * right[1] + offset[2] * right[2], offset[0] * up[0] + offset[1] * up[1] + offset[2] * up[2]];
  changed();
}

/** Loads a catalogue of the served root and lists its sources; the rows not placed are said. */
async function loadCatalogue(/** @type {string} */ name) {
  const reply = await client.catalogue(name);
  sources = reply.sources;
  sourceColumns = reply.columns.map((/** @type {{name: string}} */ c) => c.name);
  state.catalogue = { sources: reply.sources.length, rejected: reply.rejected };
  const list = element("sources");
  list.replaceChildren(...sources.map((source) => {
    const item = document.createElement("li");
    const button = document.createElement("button");
    button.type = "button";
    button.textContent = `${source.fields[0] ?? ""} (line ${source.line})`;
    button.title = describeSource(source);
    button.addEventListener("click", () => centreOn(source.voxel));
    item.append(button);
    return item;
  }));
  const rejected = reply.rejected.map((/** @type {{line: number, reason: string}} */ r) => `line ${r.line}: ${r.reason}`);
  const rows = (/** @type {number} */ n) => (n === 1 ? "1 row" : `${n} rows`);
  say(`${name}: ${sources.length} placed` + (rejected.length ? `; ${rows(rejected.length)} not: ${rejected.slice(0, 5).join("; ")}${rejected.length > 5 ? "; …" : ""}` : "") +
    (reply.truncated ? `; ${reply.truncated}` : ""));
  changed();
}

/** The controls a link carries besides the orbit: the crop, the mode, the colour map, the ramp
 * in σ and the spectral stretch. */
const VIEW_CONTROLS = ["x0", "x1", "y0", "y1", "z0", "z1", "mode", "colours", "threshold", "top", "stretch", "spectral", "rest-frequency", "show-axes"];

/**
 * Writes the view into the page's address, so that a link reopens exactly it: the file as
 * `?file=`, the orbit and the controls after `#`. Called when a still is asked for (after the
 * pause), not on every move: browsers throttle address changes.
 */
function writeViewToAddress() {
  if (!cube) return;
  const view = new URLSearchParams();
  view.set("orbit", [orbit.azimuth, orbit.elevation, orbit.distance, ...orbit.pan].join(","));
  for (const id of VIEW_CONTROLS) view.set(id, input(id).type === "checkbox" ? String(input(id).checked) : input(id).value);
  const address = new URL(location.href);
  address.searchParams.set("file", cube.file);
  address.hash = view.toString();
  history.replaceState(null, "", address);
}

/** Applies the view the page's address carries (see `writeViewToAddress`); false without one. */
function readViewFromAddress() {
  const view = new URLSearchParams(location.hash.slice(1));
  const saved = (view.get("orbit") ?? "").split(",").map(Number);
  if (saved.length !== 5 || saved.some((v) => !Number.isFinite(v)) || saved[2] <= 0) return false;
  [orbit.azimuth, orbit.elevation, orbit.distance, orbit.pan[0], orbit.pan[1]] = saved;
  for (const id of VIEW_CONTROLS) {
    const value = view.get(id);
    if (value === null) continue;
    if (input(id).type === "checkbox") input(id).checked = value === "true";
    else input(id).value = value;
  }
  return true;
}

function resetView() {
  if (!cube) return;
  const [x, y, z] = cube.dimensions;
  Object.assign(orbit, { azimuth: -0.6, elevation: 0.45, distance: 0, pan: [0, 0] });
  // The whole box in the frame with a margin, so that the axes of the default view are on
  // screen: the least distance at which every corner projects inside 85 % of the 30° view.
  const { back, right, up } = cameraBasis();
  const half = [x / 2, y / 2, (z * 2 ** number("stretch")) / 2];
  const tan = 0.85 * Math.tan(Math.PI / 12);
  const aspect = canvas.clientWidth / Math.max(1, canvas.clientHeight) || 4 / 3;
  let distance = 0;
  for (let corner = 0; corner < 8; corner++) {
    const c = half.map((h, k) => ((corner >> k) & 1 ? h : -h));
    const along = (/** @type {number[]} */ axis) => c[0] * axis[0] + c[1] * axis[1] + c[2] * axis[2];
    distance = Math.max(distance, along(back) + Math.abs(along(up)) / tan, along(back) + Math.abs(along(right)) / (tan * aspect));
  }
  orbit.distance = distance;
  ["x", "y", "z"].forEach((axis, i) => {
    input(`${axis}0`).max = input(`${axis}1`).max = String(cube?.dimensions[i]);
    input(`${axis}0`).value = "0";
    input(`${axis}1`).value = String(cube?.dimensions[i]);
  });
  const sigma = cube.statistics.noise_sigma || 1;
  input("top").value = String(Math.round((10 * (cube.statistics.max ?? 10 * sigma)) / sigma) / 10);
  updateThresholdLabel();
}

/** The units beside the controls: σ in the cube's unit, a channel's width, a pixel's size. */
function describeUnits() {
  if (!cube) return;
  const axes = cube.axes ?? {};
  const spectral = axes.axes?.[2];
  const pixel = axes.celestial?.pixel_scale?.[0];
  const stretch = 2 ** number("stretch");
  /** @param {number} v @param {string} unit */
  const physical = (v, unit) => {
    const a = Math.abs(v);
    if (unit === "Hz") return a >= 1e6 ? `${(a / 1e6).toPrecision(3)} MHz` : `${(a / 1e3).toPrecision(3)} kHz`;
    if (unit === "m/s") return `${(a / 1e3).toPrecision(3)} km/s`;
    if (unit === "m") return `${(a * 1e10).toPrecision(3)} Å`;
    return `${a.toPrecision(3)} ${unit ?? ""}`;
  };
  const channel = spectral && Number.isFinite(spectral.cdelt) ? `1 channel = ${physical(spectral.cdelt, spectral.cunit)}` : "";
  const size = Number.isFinite(pixel) ? `, 1 pixel = ${(pixel * 3600).toPrecision(3)}″` : "";
  element("stretch-value").textContent = `${channel}${size}; shown ${stretch.toPrecision(3)}× as deep as a pixel is wide`;
  updateThresholdLabel();
}

function updateThresholdLabel() {
  if (!cube) return;
  const { sigma, threshold, top } = ramp();
  element("threshold-value").textContent = `${threshold}σ`;
  const unit = cube.axes?.bunit ?? "";
  element("tf-units").textContent = `σ = ${sigma.toPrecision(3)} ${unit}: opacity from ${(threshold * sigma).toPrecision(3)} to ${(top * sigma).toPrecision(3)} ${unit}`;
}

// The transfer function editor: the histogram (log counts) on an axis in σ, compressed beyond a
// few σ (asinh), with the ramp's two ends as markers to drag.
const axisOf = (/** @type {number} */ s) => Math.asinh(s / 2);
function histogramAxis() {
  const stats = cube?.statistics;
  const sigma = stats?.noise_sigma || 1;
  const low = axisOf(Math.max((stats?.min ?? -5) / sigma, -10));
  const high = axisOf(Math.max((stats?.max ?? 10) / sigma, 1));
  const width = histogramCanvas.width;
  return {
    toX: (/** @type {number} */ s) => ((axisOf(s) - low) / (high - low)) * width,
    toSigma: (/** @type {number} */ x) => 2 * Math.sinh(low + (x / width) * (high - low)),
  };
}

/** Where `s` σ is on the histogram, in CSS pixels from its left edge. */
const histogramX = (/** @type {number} */ s) => (histogramAxis().toX(s) / histogramCanvas.width) * histogramCanvas.clientWidth;
Object.assign(state, { histogramX });

/** The strip under the histogram that holds its axis, in canvas pixels. */
const AXIS = 12;

function drawHistogram() {
  const context = histogramCanvas.getContext("2d");
  if (!context || !cube) return;
  const { width, height } = histogramCanvas;
  context.fillStyle = "#10131a";
  context.fillRect(0, 0, width, height);
  const histogram = cube.statistics.histogram;
  const sigma = cube.statistics.noise_sigma || 1;
  const { toX } = histogramAxis();
  if (histogram && histogram.counts.length > 0) {
    const most = Math.log10(1 + Math.max(...histogram.counts));
    const bin = (histogram.max - histogram.min) / histogram.counts.length;
    context.fillStyle = "#5d6b86";
    histogram.counts.forEach((count, i) => {
      const x0 = toX((histogram.min + i * bin) / sigma);
      const x1 = toX((histogram.min + (i + 1) * bin) / sigma);
      const h = (Math.log10(1 + count) / most) * (height - 26);
      context.fillRect(x0, height - AXIS - h, Math.max(1, x1 - x0), h);
    });
  }
  // The axis: ticks at round numbers of σ (the axis is compressed beyond a few σ).
  context.fillStyle = "#c3cad8";
  context.font = "10px system-ui, sans-serif";
  for (const s of [-5, 0, 1, 2, 3, 5, 10, 20, 50, 100, 200, 500, 1000]) {
    const x = toX(s);
    if (x < 0 || x > width - 16) continue;
    context.fillRect(x, height - AXIS, 1, 3);
    context.fillText(`${s}σ`, x + 2, height - 2);
  }
  const { threshold, top } = ramp();
  const knee = threshold + 0.25 * (top - threshold);
  context.strokeStyle = "#ffb347";
  context.lineWidth = 2;
  context.beginPath();
  const base = height - AXIS;
  context.moveTo(toX(threshold), base);
  context.lineTo(toX(knee), base - 0.5 * (base - 14));
  context.lineTo(toX(top), base - 0.9 * (base - 14));
  context.stroke();
  context.fillStyle = "#fff";
  context.font = "11px system-ui, sans-serif";
  for (const [s, label] of [[threshold, `${threshold}σ`], [top, `${top}σ`]]) {
    const x = toX(/** @type {number} */ (s));
    context.fillRect(x - 1, 0, 2, height - AXIS);
    context.fillText(String(label), Math.min(width - 40, x + 3), 11);
  }
}


/**
 * The colour bar beside the view: the transfer function's colours from its first point (bottom)
 * to its last (top), its opacity as the white curve across the bar, and each point labelled in
 * the cube's unit (BUNIT) and in σ. Drawn from the view the next request sends, so it shows
 * what the proxy and the still show.
 */
function drawColourBar() {
  const view = currentView();
  if (!view) return;
  state.colourBar = paintColourBar(colourBarCanvas, view.transfer_function, 1);
  // The slice shares the view's colour map and limits.
  slicePanel.draw();
}

/**
 * Paints the colour bar of `transfer` on the whole of `canvas`, its lettering and strokes `scale`
 * times the screen's (a figure's bar is as tall as the figure). Returns where it put the ticks.
 * @param {HTMLCanvasElement} canvas
 * @param {{colors: number[][], opacity: number[][]}} transfer
 * @param {number} scale
 */
function paintColourBar(canvas, transfer, scale) {
  const context = /** @type {CanvasRenderingContext2D} */ (canvas.getContext("2d"));
  const { width, height } = canvas;
  const { colors, opacity } = transfer;
  const { sigma } = ramp();
  const unit = cube?.axes?.bunit || "(no unit)";
  const [low, high] = [colors[0][0], colors[colors.length - 1][0]];
  const [top, bottom, barWidth] = [24 * scale, height - 12 * scale, 18 * scale];
  const yOf = (/** @type {number} */ v) => bottom - ((v - low) / (high - low || 1)) * (bottom - top);
  context.fillStyle = "#10131a";
  context.fillRect(0, 0, width, height);
  for (let y = Math.round(top); y <= bottom; y++) {
    const value = low + ((bottom - y) / (bottom - top)) * (high - low);
    const [r, g, b] = colourOf(colors, value).map((c) => Math.round(Math.min(1, Math.max(0, c)) * 255));
    context.fillStyle = `rgb(${r}, ${g}, ${b})`;
    context.fillRect(0, y, barWidth, 1);
  }
  context.strokeStyle = "#ffffff";
  context.lineWidth = 1.5 * scale;
  context.beginPath();
  opacity.forEach(([value, alpha], i) => {
    const [x, y] = [alpha * barWidth, yOf(value)];
    if (i === 0) context.moveTo(x, y);
    else context.lineTo(x, y);
  });
  context.stroke();
  context.fillStyle = "#c3cad8";
  context.font = `${11 * scale}px system-ui, sans-serif`;
  context.fillText(unit, 0, 12 * scale);
  context.font = `${10 * scale}px system-ui, sans-serif`;
  const ticks = colors.map(([value]) => ({ value, sigma: value / sigma, y: yOf(value) }));
  for (const tick of ticks) {
    context.fillRect(barWidth, tick.y, 4 * scale, scale);
    context.fillText(valueLabel(tick.value), barWidth + 6 * scale, tick.y + scale);
    context.fillText(`${tick.sigma.toPrecision(3)}σ`, barWidth + 6 * scale, tick.y + 11 * scale);
  }
  return { unit, ticks, top, bottom, barWidth };
}

/**
 * "Save image": the still of the current view at `width` × `height` (the server draws it, as
 * PNG), with the world axes and the colour bar composited at that size, as a PNG download.
 * `state.figure` keeps what was saved (size, bytes, the image as a data URL) for tests.
 * @param {number} width @param {number} height
 */
async function saveFigure(width, height) {
  const view = currentView();
  if (!view || !cube) return;
  const scale = height / Math.max(1, view.height);
  const request = { ...view, width, height, format: "png", depth: sources.length > 0 };
  say(`drawing a ${width}×${height} figure…`);
  // The server draws the newest Image request: a still of the view asked for meanwhile (the
  // pause after the click) supersedes the figure, which is then asked for again.
  const droppedBefore = stills.counts.dropped;
  let image = null;
  for (let tries = 1; !image; tries++) {
    image = await client.requestImage(request).catch((error) => {
      if (error instanceof Superseded && tries < 5) return null;
      throw error;
    });
  }
  const bitmap = await createImageBitmap(new Blob([image.data], { type: "image/png" }));
  const barWidth = Math.round(120 * scale);
  const figure = document.createElement("canvas");
  [figure.width, figure.height] = [width + barWidth, height];
  const context = /** @type {CanvasRenderingContext2D} */ (figure.getContext("2d"));
  context.drawImage(bitmap, 0, 0);
  if (input("show-axes").checked) {
    const overlay = document.createElement("canvas");
    [overlay.width, overlay.height] = [width, height];
    const choice = { spectral: input("spectral").value, restFrequency: 1e9 * (number("rest-frequency") || 0) };
    // The screen's conversion of the crop's edges serves the figure too (same crop).
    const axes = worldAxes.copy();
    await axes.setCrop(request.crop);
    axes.draw(/** @type {CanvasRenderingContext2D} */ (overlay.getContext("2d")), request, choice, scale);
    context.drawImage(overlay, 0, 0);
  }
  /** @type {any[]} */
  let markers = [];
  if (sources.length > 0) {
    // The catalogue too, hidden sources dimmed by the figure's own depth image.
    const depth = image.depth;
    const depthOf = depth ? (/** @type {number} */ column, /** @type {number} */ row) => depth[row * width + column] : null;
    markers = paintMarkers(context, request, depthOf, scale);
  }
  const bar = document.createElement("canvas");
  [bar.width, bar.height] = [barWidth, height];
  paintColourBar(bar, request.transfer_function, scale);
  context.drawImage(bar, width, 0);
  const blob = await new Promise((resolve) => figure.toBlob(resolve, "image/png"));
  if (!blob) throw new Error("the browser could not encode the figure as PNG");
  const url = URL.createObjectURL(blob);
  const link = document.createElement("a");
  link.href = url;
  link.download = `${cube.file.split("/").pop()?.replace(/\.[^.]*$/, "") ?? "cube"}-view.png`;
  link.click();
  setTimeout(() => URL.revokeObjectURL(url), 60_000);
  // A still the figure superseded in turn is asked for again (the view on screen is unchanged).
  if (stills.counts.dropped > droppedBefore && !still.classList.contains("shown")) askForStill();
  state.figure = { width: figure.width, height: figure.height, bytes: blob.size, request, markers, dataUrl: figure.toDataURL("image/png") };
  say(`saved ${link.download}: ${figure.width}×${figure.height} px`);
}

/** Which marker a drag on the histogram moves. */
/** @type {"threshold" | "top" | null} */
let marker = null;
histogramCanvas.addEventListener("pointerdown", (event) => {
  if (!cube) return;
  const { toX } = histogramAxis();
  const x = (event.offsetX / histogramCanvas.clientWidth) * histogramCanvas.width;
  const { threshold, top } = ramp();
  marker = Math.abs(x - toX(threshold)) <= Math.abs(x - toX(top)) ? "threshold" : "top";
  histogramCanvas.setPointerCapture(event.pointerId);
  stills.dragging = true;
  moveMarker(event);
});
histogramCanvas.addEventListener("pointermove", (event) => { if (marker) moveMarker(event); });
const releaseMarker = () => {
  if (!marker) return;
  marker = null;
  stills.dragging = false;
  changed();
};
histogramCanvas.addEventListener("pointerup", releaseMarker);
histogramCanvas.addEventListener("pointercancel", releaseMarker);
function moveMarker(/** @type {PointerEvent} */ event) {
  const x = (event.offsetX / histogramCanvas.clientWidth) * histogramCanvas.width;
  const s = Math.round(histogramAxis().toSigma(x) * 10) / 10;
  const { threshold, top } = ramp();
  if (marker === "threshold") input("threshold").value = String(Math.max(0, Math.min(s, top - 0.1)));
  else input("top").value = String(Math.max(s, threshold + 0.1));
  (/** @type {HTMLSelectElement} */ (element("preset"))).value = "";
  updateThresholdLabel();
  changed();
}

// Orbit with one pointer (mouse, pen, a finger), pan with shift or two fingers moving together,
// pinch with two fingers, zoom with the wheel.
/** The pointers down, by id: where each was last. */
const pointers = new Map();
const spread = () => {
  const [a, b] = [...pointers.values()];
  return Math.hypot(a.x - b.x, a.y - b.y);
};
const middle = () => {
  const [a, b] = [...pointers.values()];
  return { x: (a.x + b.x) / 2, y: (a.y + b.y) / 2 };
};
let pinch = 0;
/** @type {{x: number, y: number} | null} */
let lastMiddle = null;
/** World units per CSS pixel at the focal point. */
const worldPerPixel = () => (2 * orbit.distance * Math.tan(Math.PI / 12)) / Math.max(1, canvas.clientHeight);
/** Moves the focal point with the screen: a pointer moving right drags the cube right. */
const pan = (/** @type {number} */ dx, /** @type {number} */ dy) => {
  orbit.pan[0] -= dx * worldPerPixel();
  orbit.pan[1] += dy * worldPerPixel();
};
canvas.addEventListener("pointerdown", (event) => {
  pointers.set(event.pointerId, { x: event.clientX, y: event.clientY });
  canvas.setPointerCapture(event.pointerId);
  stills.dragging = true;
  pinch = pointers.size === 2 ? spread() : 0;
  lastMiddle = pointers.size === 2 ? middle() : null;
});
canvas.addEventListener("pointermove", (event) => {
  const last = pointers.get(event.pointerId);
  if (!last) return;
  const [dx, dy] = [event.clientX - last.x, event.clientY - last.y];
  pointers.set(event.pointerId, { x: event.clientX, y: event.clientY });
  if (pointers.size === 1 && event.altKey) {
    // Alt-drag turns the slice's position–velocity cut about the image's centre, a degree a
    // pixel, its outline turning in the view: the view itself stays.
    showSlice("PV", slicePanel.state.orientation === "PV" ? slicePanel.state.position : 0, slicePanel.state.angle + dx);
    return;
  }
  if (pointers.size === 1 && (event.shiftKey || event.buttons === 4)) {
    pan(dx, dy);
  } else if (pointers.size === 1) {
    orbit.azimuth -= dx * 0.01;
    orbit.elevation = Math.max(-1.5, Math.min(1.5, orbit.elevation + dy * 0.01));
  } else if (pointers.size === 2 && pinch > 0) {
    const now = spread();
    if (now > 0) orbit.distance *= pinch / now; // fingers apart: closer
    pinch = now;
    const centre = middle();
    if (lastMiddle) pan(centre.x - lastMiddle.x, centre.y - lastMiddle.y);
    lastMiddle = centre;
  }
  changed();
});
const lifted = (/** @type {PointerEvent} */ event) => {
  if (!pointers.delete(event.pointerId)) return;
  pinch = 0;
  lastMiddle = null;
  if (pointers.size === 0) {
    stills.dragging = false;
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
for (const id of ["spectral", "show-axes"]) element(id).addEventListener("change", changed);
element("rest-frequency").addEventListener("input", () => {
  // Velocities need a rest frequency: without a positive one the axis reads in frequency (or
  // wavelength), and the page says why instead of labelling GHz as km/s.
  const rest = number("rest-frequency");
  const velocity = ["radio", "optical"].includes(input("spectral").value);
  if (velocity && !(rest > 0)) say(`rest frequency ${input("rest-frequency").value || "(empty)"}: a velocity needs a positive rest frequency in GHz; the spectral axis shows frequency until one is given`);
  changed();
});
element("load-catalogue").addEventListener("click", () => loadCatalogue(input("catalogue").value.trim()).catch(showError));
// Hover over a marker: its row; a click on one (a press and release without a drag) centres it.
canvas.addEventListener("pointermove", (event) => {
  if (event.buttons) return;
  const marker = markerAt(event.offsetX, event.offsetY);
  const source = marker && sources.find((s) => s.line === marker.line);
  element("marker-info").textContent = source ? describeSource(source) : "";
  state.hovered = source ? source.line : null;
});
/** @type {{x: number, y: number} | null} */
let pressedAt = null;
canvas.addEventListener("pointerdown", (event) => { pressedAt = { x: event.offsetX, y: event.offsetY }; });
canvas.addEventListener("pointerup", (event) => {
  if (!pressedAt || Math.hypot(event.offsetX - pressedAt.x, event.offsetY - pressedAt.y) > 3) return;
  const marker = markerAt(event.offsetX, event.offsetY);
  if (marker) {
    centreOn(marker.voxel);
    return;
  }
  // A click on the emission: its spaxel's spectrum, at the depth the still's depth image (or,
  // where no still is current, the proxy's own march) gives the pixel, or where the ray is
  // brightest when nothing there is half opaque.
  const view = currentView();
  if (!view || !state.cubeDimensions) return;
  const [column, row] = [Math.floor((event.offsetX / canvas.clientWidth) * view.width), Math.floor((event.offsetY / canvas.clientHeight) * view.height)];
  let depth = stillDepth
    ? stillDepth.depth[Math.floor((row * stillDepth.height) / view.height) * stillDepth.width + Math.floor((column * stillDepth.width) / view.width)]
    : renderer.depthAt(view, state.cubeDimensions, column, row);
  // Faint emission that never turns half opaque along the ray: its brightest point instead.
  if (!Number.isFinite(depth)) depth = renderer.depthAt({ ...view, mode: "mip" }, state.cubeDimensions, column, row);
  slicePanel.pick(view, column, row, depth).catch(showError);
});
element("save-image").addEventListener("click", () => saveFigure(number("figure-width"), number("figure-height")).catch(showError));
element("colours").addEventListener("change", changed);
for (const id of ["x0", "x1", "y0", "y1", "z0", "z1"]) element(id).addEventListener("input", changed);
element("stretch").addEventListener("input", () => {
  describeUnits();
  changed();
});
for (const id of ["threshold", "top"]) {
  element(id).addEventListener("input", () => {
    (/** @type {HTMLSelectElement} */ (element("preset"))).value = "";
    updateThresholdLabel();
    changed();
  });
}
element("preset").addEventListener("change", () => {
  const [from, to] = /** @type {HTMLSelectElement} */ (element("preset")).value.split(",");
  if (!from || !cube) return;
  const sigma = cube.statistics.noise_sigma || 1;
  input("threshold").value = from;
  input("top").value = to === "max" ? String(Math.round((10 * (cube.statistics.max ?? 10 * sigma)) / sigma) / 10) : to;
  updateThresholdLabel();
  changed();
});
element("reset-crop").addEventListener("click", () => {
  if (!cube) return;
  ["x", "y", "z"].forEach((axis, i) => {
    input(`${axis}0`).value = "0";
    input(`${axis}1`).value = String(cube?.dimensions[i]);
  });
  changed();
});

/** The folder listed (relative to the served root, "" for the root). */
let folder = "";
async function showFolder(/** @type {string} */ directory) {
  const list = await client.listFiles(directory);
  folder = list.directory;
  element("path").textContent = folder ? `/${folder}` : "/";
  const entries = element("entries");
  entries.replaceChildren();
  const item = (/** @type {string} */ label, /** @type {() => void} */ action, /** @type {string} */ file) => {
    const li = document.createElement("li");
    const button = document.createElement("button");
    button.textContent = label;
    button.dataset.file = file;
    button.classList.toggle("selected", cube?.file === file);
    button.addEventListener("click", action);
    li.append(button);
    entries.append(li);
  };
  const join = (/** @type {string} */ name) => (folder ? `${folder}/${name}` : name);
  if (folder) item("↑ ..", () => showFolder(folder.split("/").slice(0, -1).join("/")).catch(showError), "");
  for (const entry of list.entries) {
    if (entry.kind === "directory") item(`${entry.name}/`, () => showFolder(join(entry.name)).catch(showError), "");
    else item(entry.name, () => open(join(entry.name)).catch(showError), join(entry.name));
  }
}

await showFolder("");
const wanted = params.get("file");
if (wanted) await open(wanted, { fromAddress: true }).catch(showError);
else state.ready = true;
