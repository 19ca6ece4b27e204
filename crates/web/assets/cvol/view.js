// @ts-check
/**
 * `VolumeView`, the 3-D view as one component: mounted into a container element, it owns its
 * canvases (the proxy drawn locally while the user moves, the server's still of exactly the
 * view once they pause, the world axes and catalogue markers over both) and the optional
 * colour bar, histogram editor and slice panel the page gives it room for. It is made of
 * controllers that each own one concern: the orbit camera (camera.js), the level loader
 * (loader.js), the hybrid stills (hybrid.js), the transfer function, its histogram editor and
 * colour bar (transfer.js), the world axes (axes.js), the catalogue markers (markers.js), the
 * slice panel (slices.js) and the figure export here. Its state is one typed object
 * (`ViewState`) that changes only through its methods and is announced with each change
 * (`on("state", …)`), so that a MobX store can mirror it. It knows nothing of the page around
 * it: no globals, no address bar, no controls.
 * @module
 */
import { CvolClient, Superseded } from "./client.js";
import { DecoderPool } from "./pool.js";
import { ProxyRenderer } from "./proxy.js";
import { HybridStills } from "./hybrid.js";
import { LevelLoader } from "./loader.js";
import { WorldAxes, spectralChoices, defaultSpectral, projector } from "./axes.js";
import { SlicePanel, rayThrough } from "./slices.js";
import { OrbitCamera, orbitGestures } from "./camera.js";
import { HistogramEditor, paintColourBar, rampTransferFunction, rampOf, transferFunctionProblem } from "./transfer.js";
import { CatalogueMarkers, markerNear } from "./markers.js";
import { labelAt, labelCss } from "./sources.js";
import { boxEdges } from "./axes.js";
import { Emitter, Store } from "./store.js";

/** @typedef {import("./camera.js").Crop} Crop */
/** @typedef {import("./camera.js").Orbit} Orbit */
/** @typedef {import("./camera.js").ImageCamera} ImageCamera */
/** @typedef {import("./transfer.js").TransferFunction} TransferFunction */
/** @typedef {import("./client.js").BigFileDimensions} BigFileDimensions */
/** @typedef {import("./client.js").ImageReply} ImageReply */
/** @typedef {import("./loader.js").StreamRecord} StreamRecord */
/** @typedef {import("./loader.js").LoaderState} LoaderState */
/** @typedef {import("./markers.js").Marker} Marker */
/** @typedef {import("./slices.js").Orientation} Orientation */
/** @typedef {"composite" | "mip" | "iso"} Mode */

/**
 * @typedef {object} Timings milliseconds
 * @property {number | null} firstProxy the cube's selection to its first proxy frame
 * @property {number | null} firstProxyFromLoad the page's navigation to it
 * @property {number | null} finestProxy selection to the loader's last level shown
 * @property {number[]} frames each proxy frame (to a pixel read back), the last 5000
 * @property {number[]} requestToStill each final still's request to its being on screen
 * @property {number[]} stillServer the server's time for it (render, readback, encode)
 */

/**
 * @typedef {object} ViewState everything the view shows and did, replaced (never changed in
 *   place) with each change
 * @property {boolean} connected
 * @property {number} reconnects
 * @property {string | null} file the cube open (its path under the served root, or CARTA's name)
 * @property {number | null} fileId CARTA's file id, when opened by one
 * @property {[number, number, number] | null} cubeDimensions
 * @property {boolean} ready the cube's first levels are shown (or it is stills only)
 * @property {LoaderState} loading what the level loader is doing
 * @property {string | null} level the proxy level shown, `XY×XY×Z`
 * @property {boolean} estimated the cube's statistics are estimates still (a big FITS cube)
 * @property {number} noiseSigma
 * @property {number | null} peakSigma the cube's maximum in σ
 * @property {Orbit} orbit
 * @property {Crop} crop half-open voxel ranges
 * @property {number} stretch the spectral axis drawn 2^stretch voxels deep per channel
 * @property {Mode} mode
 * @property {number[][]} isoLevels the isosurfaces of mode "iso": `[σ, r, g, b, a]` each, the
 *   level in units of the noise σ
 * @property {TransferFunction | null} transferFunction
 * @property {{threshold: number, top: number}} ramp the transfer function's ends, in σ
 * @property {string | null} colours the colour map the ramp is drawn in (null: a transfer
 *   function given as it is)
 * @property {{kind: string, restFrequency: number}} spectral how the spectral axis is labelled
 *   (`spectralChoices` of axes.js) and the rest frequency in Hz (0: none)
 * @property {string[]} spectralChoices the kinds the cube's spectral axis offers
 * @property {boolean} showAxes
 * @property {{stretch: string, transfer: string}} units the units beside the controls
 * @property {string} status what the picture on screen is (level, size, timings)
 * @property {number} imageRequests
 * @property {number} stillsShown
 * @property {number} stillsDropped
 * @property {number} bytesReceived payload bytes of bricks and stills
 * @property {[number, number]} progress bricks of the stream now arrived, of how many
 * @property {StreamRecord[]} streams the levels streamed, in order
 * @property {number} cost what the proxy's frames cost below a full frame while moving
 * @property {boolean} motionFallback moving frames draw the coarsest level instead
 * @property {number} motionCost their own cost factor
 * @property {Record<string, any> | null} lastRequest the last still's Image request
 * @property {ReturnType<typeof paintColourBar> | null} colourBar where the colour bar put its ticks
 * @property {{width: number, height: number, bytes: number, request: any, markers: Marker[]} | null} figure the last figure saved
 * @property {{sources: number, rejected: {line: number, reason: string}[], list: {line: number, label: string, title: string}[]} | null} catalogue
 * @property {Marker[]} markers the catalogue's markers drawn
 * @property {"still" | "proxy"} markersOver what they were tested against
 * @property {number | null} hovered the catalogue line under the pointer
 * @property {string} hoveredText its row
 * @property {WorldAxes["drawn"]} axes what the world axes drew where
 * @property {string | null} pixelAxes why the axes are in pixels, if they are
 * @property {{orientation: Orientation, position: number, angle: number, min: number, max: number} | null} slice
 * @property {{frame: number, frames: number} | null} recording a movie being made, its frames drawn
 * @property {string | null} mask the source finder's mask opened with the cube
 * @property {SourceRow[] | null} sources the mask's sources (its Sources reply), once measured
 * @property {import("./sources.js").MaskView} maskView how they are shown
 * @property {number | null} selectedSource the label picked (in the view or the list)
 * @property {string} selectedText its row, and the catalogue's row of the same id
 * @property {{x: number, y: number}[][]} sourceBox its bounding box's edges where they were drawn
 * @property {string[]} messages messages for the user (server errors, limits), newest last
 * @property {string[]} errors errors (not supersessions), newest last
 * @property {Timings} timings
 */

/**
 * A source of the mask, as the Sources reply has it (`docs/protocol.md`).
 * @typedef {object} SourceRow
 * @property {number} id
 * @property {number} voxels
 * @property {number} sum
 * @property {number | null} peak
 * @property {number[] | null} centroid
 * @property {number[] | null} world
 * @property {number[]} bbox
 * @property {number} channels
 */

/**
 * @typedef {object} ViewSettings what a link or a saved session keeps of a view
 * @property {Orbit} [orbit]
 * @property {Crop} [crop]
 * @property {Mode} [mode]
 * @property {number[][]} [isoLevels]
 * @property {string} [colours]
 * @property {{threshold: number, top: number}} [ramp]
 * @property {number} [stretch]
 * @property {{kind: string, restFrequency: number}} [spectral]
 * @property {boolean} [showAxes]
 */

/**
 * @typedef {object} StillEvent
 * @property {Record<string, any>} request
 * @property {ImageReply} image
 * @property {number} onScreenMs the request to its being on screen
 * @property {number} serverMs
 */

/**
 * @typedef {object} ViewEvents
 * @property {ViewState} state
 * @property {{level: string, ms: number}} proxy a proxy frame drawn
 * @property {StillEvent} still a final still is on screen
 * @property {Error} error
 * @property {string} message
 */

/**
 * @typedef {object} VolumeViewOptions
 * @property {CvolClient} client a connected or attached client
 * @property {() => Promise<CvolClient>} [reconnect] when the client's connection closes, a new
 *   one (tried again with growing pauses); the cube open is reopened, its view kept
 * @property {import("./client.js").Decoder} [decoder] decodes bricks (default: a DecoderPool the
 *   view makes, and ends at dispose)
 * @property {HTMLElement} [colourBar] where the colour bar goes
 * @property {HTMLElement} [histogram] where the histogram editor goes
 * @property {{slice: HTMLCanvasElement, spectrum: HTMLCanvasElement, readout: HTMLElement}} [slices] the slice panel's elements
 * @property {HTMLElement} [sources] where the mask's source list goes (a table: a toggle, the
 *   colour and the row of each source; a click on a row selects it)
 * @property {number} [maxTextureSize] a lower 3-D texture limit than the device's
 * @property {number} [maxFinerVoxels] the most voxels of one proxy texture (default 2²⁴)
 * @property {number} [finerLevelSeconds] a finer level streams when it arrives in about this (2)
 * @property {number[]} [accuracySigmas] the codec's tolerances, in σ (0.25, 0.5, 1)
 * @property {"zfp" | "sz3"} [codecKind] the proxy's codec (default SZ3 where the host has it)
 * @property {number} [idleMs] the pause before a still (200)
 * @property {number} [frameTargetMs] moving frames are coarsened to about this (40)
 * @property {number} [devicePixelRatio] (default the window's)
 */

/** While the user moves, the proxy's pixel grid is coarsened up to this factor below a full frame. */
const MAX_COST = 64;
/** Over the proxy, markers tested against its emission per draw at most (each is one ray). */
const PROXY_DEPTH_TESTS = 200;
const KEPT_FRAMES = 5000;

/** The view was disposed: what its promises reject with after `dispose()`. */
export class Disposed extends Error {
  constructor(/** @type {string} */ what) {
    super(`${what}: the view was disposed`);
    this.name = "Disposed";
  }
}

/**
 * The default spectral stretch of a cube (a power of two in quarter steps, from −6 to 3, a few channels drawn at most 8× deeper): the
 * spectral side drawn between half the longer and twice the shorter sky side, so that the box's
 * longest side is at most about twice its shortest (a 47 × 37 × 352 cube is not a thin column).
 * @param {number[]} dimensions @returns {number}
 */
export function defaultStretch([nx, ny, nz]) {
  if (!(nz > 1)) return 0;
  const [short, long] = [Math.min(nx, ny), Math.max(nx, ny)];
  let [low, high] = [long / 2, 2 * short];
  if (low > high) low = high = Math.sqrt(short * long);
  let power = 0;
  if (nz > high) power = Math.floor(4 * Math.log2(high / nz)) / 4;
  else if (nz < low) power = Math.ceil(4 * Math.log2(low / nz)) / 4;
  return Math.max(-6, Math.min(3, power));
}

/** A physical step for people: MHz, km/s, Å or the unit given. */
function physical(/** @type {number} */ v, /** @type {string | undefined} */ unit) {
  const a = Math.abs(v);
  if (unit === "Hz") return a >= 1e6 ? `${(a / 1e6).toPrecision(3)} MHz` : `${(a / 1e3).toPrecision(3)} kHz`;
  if (unit === "m/s") return `${(a / 1e3).toPrecision(3)} km/s`;
  if (unit === "m") return `${(a * 1e10).toPrecision(3)} Å`;
  return `${a.toPrecision(3)} ${unit ?? ""}`;
}

/**
 * A canvas filling `parent`, its pixels the parent's size (or `fallback` while it has none).
 * @param {HTMLElement} parent @param {string} className @param {[number, number]} fallback
 * @param {string} css @param {string} title
 */
function panelCanvas(parent, className, fallback, css, title) {
  const canvas = document.createElement("canvas");
  canvas.className = className;
  [canvas.width, canvas.height] = [parent.clientWidth || fallback[0], parent.clientHeight || fallback[1]];
  canvas.style.cssText = `width: 100%; height: 100%; ${css}`;
  canvas.title = title;
  parent.append(canvas);
  return canvas;
}

const sameCrop = (/** @type {number[] | null} */ a, /** @type {number[] | null} */ b) => !!a && !!b && a.every((v, i) => v === b[i]);

export class VolumeView {
  /**
   * @param {HTMLElement} container the view fills it (give it a size)
   * @param {VolumeViewOptions} options
   */
  constructor(container, options) {
    if (!(options?.client instanceof CvolClient)) throw new TypeError("new VolumeView(container, {client}): client must be a CvolClient");
    /** @private */ this.options = options;
    /** @private */ this.clientNow = options.client;
    /** @private */ this.container = container;
    /** @private */ this.abort = new AbortController();
    /** @private */ this.disposed = false;
    /** @private @type {Emitter<ViewEvents>} */ this.events = new Emitter();
    /** @private @type {Store<ViewState>} */
    this.store = new Store(VolumeView.initialState(), (state) => this.events.emit("state", state));
    /** @private */ this.camera3 = new OrbitCamera();
    /** @private @type {BigFileDimensions | null} */ this.cube = null;
    /** @private */ this.selectedAt = 0;
    /** @private */ this.drawPending = 0;
    /** @private */ this.stillVersion = -1;
    /** @private @type {{depth: Float32Array, width: number, height: number} | null} */ this.stillDepth = null;
    /** @private @type {DecoderPool | null} */ this.pool = null;
    /** @private @type {import("./client.js").Decoder | null} */ this.decoderBefore = null;
    /** @private */ this.zeroSizeSaid = false;
    /** @private */ this.isoSaid = false;
    /** @private @type {Set<ReturnType<typeof setTimeout>>} */ this.timers = new Set();
    const signal = this.abort.signal;

    const stage = document.createElement("div");
    stage.style.cssText = "position: relative; width: 100%; height: 100%; touch-action: none; overflow: hidden;";
    const layer = "position: absolute; inset: 0; width: 100%; height: 100%; max-width: none;";
    const canvas = document.createElement("canvas");
    canvas.className = "cvol-proxy";
    canvas.style.cssText = `${layer} image-rendering: auto;`;
    const still = document.createElement("img");
    still.className = "cvol-still";
    still.alt = "";
    still.style.cssText = `${layer} opacity: 0; transition: opacity 120ms linear; pointer-events: none;`;
    const axes = document.createElement("canvas");
    axes.className = "cvol-axes";
    axes.style.cssText = `${layer} pointer-events: none; background: transparent;`;
    stage.append(canvas, still, axes);
    container.append(stage);
    /** @private */ this.elements = { stage, canvas, still, axes, colourBar: /** @type {HTMLCanvasElement | null} */ (null) };
    if (options.colourBar) {
      this.elements.colourBar = panelCanvas(options.colourBar, "cvol-colour-bar", [120, 480], "",
        "the transfer function: colour and opacity (white curve) against the data value, in the cube's unit and in σ");
    }

    /** @private @type {ProxyRenderer | null} */ this.renderer = null;
    try {
      this.renderer = new ProxyRenderer(canvas, { maxTextureSize: options.maxTextureSize });
    } catch (error) {
      // No local proxy: the view still shows the server's stills.
      this.later(() => this.fail(new Error(`no local proxy (${error instanceof Error ? error.message : error}): the view shows the server's stills only`)));
    }

    /** @private */ this.markers = new CatalogueMarkers();
    /** @private */ this.worldAxes = new WorldAxes({ coordinates: (points) => this.client.coordinates(points) });
    /** @private @type {HistogramEditor | null} */ this.histogram = null;
    if (options.histogram) {
      const histogram = panelCanvas(options.histogram, "cvol-histogram", [640, 90], "display: block; cursor: ew-resize;",
        "the cube's histogram (log counts); drag the markers: opacity ramps from the left one to the right one");
      this.histogram = new HistogramEditor(histogram, {
        onRamp: (ramp) => this.setRamp(ramp),
        onDrag: (dragging) => {
          if (dragging) this.stills.dragStarted();
          else {
            this.stills.dragging = false;
            this.changed();
          }
        },
        signal,
      });
    }

    /** The pause → still policy: stale stills never shown, progressive stills. */
    /** @private */
    this.stills = new HybridStills({
      client: { requestImage: (request, imageOptions) => this.client.requestImage(request, imageOptions) },
      idleMs: options.idleMs ?? 200,
      view: () => this.askedView(),
      show: (shown) => this.showStill(shown),
      hide: () => {
        still.style.opacity = "0";
        this.stillDepth = null;
      },
      settled: () => this.loader.refine().catch((error) => this.fail(error)),
      dropped: () => this.update({ stillsDropped: this.stills.counts.dropped }),
      failed: (error) => this.fail(error),
    });

    /** @private */
    this.loader = new LevelLoader({
      client: () => this.client,
      renderer: this.renderer ?? { fits: () => false, maxTextureSize: 0 },
      crop: () => this.store.state.crop,
      labels: () => !!this.cube?.mask,
      maxFinerVoxels: options.maxFinerVoxels,
      finerLevelSeconds: options.finerLevelSeconds,
      accuracySigmas: options.accuracySigmas,
      codecKind: options.codecKind,
      say: (text) => this.say(text),
      note: (text) => this.events.emit("message", text),
      onBrick: (bytes, index, count) => this.update({ bytesReceived: this.state.bytesReceived + bytes, progress: [index, count] }),
      onStream: (record) => this.update({ streams: [...this.state.streams, record] }),
      onState: (loading) => {
        const timings = this.state.timings;
        const finest = loading === "ready" && timings.finestProxy === null && this.selectedAt > 0;
        this.update({
          loading,
          ...(loading === "awaiting-exact" ? { estimated: true } : {}),
          ...(finest ? { timings: { ...timings, finestProxy: performance.now() - this.selectedAt } } : {}),
        });
      },
      onLevel: (proxy, shown) => this.showLevel(proxy, shown),
      onExact: (opened) => {
        const sigma = opened.statistics.noise_sigma || 1;
        this.update({ noiseSigma: opened.statistics.noise_sigma ?? 1, peakSigma: (opened.statistics.max ?? 10 * sigma) / sigma, estimated: false });
        this.say("exact statistics");
        this.describe();
        this.drawPanels();
      },
      // The first frame, and the first still after the pause (again once a big cube is exact:
      // a threshold in σ means another value then).
      onFirstLevel: () => this.changed(),
      failed: (error) => this.fail(error),
    });

    /** @private @type {SlicePanel | null} */ this.slicePanel = null;
    if (options.slices) this.mountSlices(options.slices, signal);

    orbitGestures(stage, this.camera3, {
      changed: () => this.orbitMoved(),
      dragStarted: () => this.stills.dragStarted(),
      dragEnded: () => {
        this.stills.dragging = false;
        this.changed();
      },
      turn: (dx) => this.turnCut(dx),
    }, signal);
    this.bindPointing(stage, signal);
    if (typeof ResizeObserver !== "undefined") {
      const observer = new ResizeObserver(() => this.changed());
      observer.observe(stage);
      signal.addEventListener("abort", () => observer.disconnect());
    }
    this.watchClient(this.clientNow);
  }

  /** @private @returns {ViewState} */
  static initialState() {
    return {
      connected: true, reconnects: 0, file: null, fileId: null, cubeDimensions: null, ready: false, loading: "idle",
      level: null, estimated: false, noiseSigma: 1, peakSigma: null, orbit: new OrbitCamera().value, crop: [0, 1, 0, 1, 0, 1], stretch: 0,
      mode: "composite", isoLevels: [[3, 0.35, 0.6, 1, 0.3], [8, 1, 0.75, 0.3, 1]], transferFunction: null, ramp: { threshold: 2, top: 10 }, colours: "fire",
      spectral: { kind: "native", restFrequency: 0 }, spectralChoices: [], showAxes: true, units: { stretch: "", transfer: "" },
      status: "", progress: [0, 1], imageRequests: 0, stillsShown: 0, stillsDropped: 0, bytesReceived: 0, streams: [], cost: 16,
      motionFallback: false, motionCost: 4, lastRequest: null, colourBar: null, figure: null, catalogue: null, markers: [],
      markersOver: "proxy", hovered: null, hoveredText: "", axes: { ticks: [], edges: [], orientation: null }, pixelAxes: null,
      slice: null, messages: [], errors: [],
      recording: null, mask: null, sources: null, maskView: { style: "labels", hidden: [], dim: 0.15 }, selectedSource: null, selectedText: "", sourceBox: [],
      timings: { firstProxy: null, firstProxyFromLoad: null, finestProxy: null, frames: [], requestToStill: [], stillServer: [] },
    };
  }

  /** The view's state now (a frozen object; the next change replaces it). @returns {Readonly<ViewState>} */
  get state() {
    return this.store.state;
  }

  /**
   * Subscribes to `"state"` (each new state), `"proxy"` (a proxy frame drawn), `"still"` (a
   * final still is on screen), `"error"` or `"message"`.
   * @template {keyof ViewEvents} K
   * @param {K} name @param {(value: ViewEvents[K]) => void} listener
   * @returns {() => void} unsubscribes
   */
  on(name, listener) {
    return this.events.on(name, listener);
  }

  /** The client the view speaks through now (a reconnect replaces it). */
  get client() {
    return this.clientNow;
  }

  /** The proxy renderer (null without WebGL2). */
  get proxy() {
    return this.renderer;
  }

  /** The slice panel, when the view was given one. */
  get slices() {
    return this.slicePanel;
  }

  /** The Image request's camera of the view on screen. @returns {ImageCamera} */
  get camera() {
    return this.camera3.camera(this.state.crop, this.spacing());
  }

  /** @private @param {Partial<ViewState>} patch */
  update(patch) {
    if (!this.disposed) this.store.update(patch);
  }

  /** @private */
  later(/** @type {() => void} */ work, ms = 0) {
    const timer = setTimeout(() => {
      this.timers.delete(timer);
      if (!this.disposed) work();
    }, ms);
    this.timers.add(timer);
  }

  /** @private */
  spacing() {
    return [1, 1, 2 ** this.state.stretch];
  }

  // ---------------------------------------------------------------- opening a cube

  /**
   * Opens a cube: by its path under the served root (`{file}`) or by the file id CARTA opened
   * it under (`{fileId}`), with a source finder's mask beside it (`mask`, a file of the root, or
   * `maskFileId`). Resolves once its first levels are shown (or it is stills only); a mask's
   * sources are measured after (`state.sources`). `settings` (from `view.settings`) restores a
   * view; `keepView` keeps the one on screen.
   * @param {{file?: string, fileId?: number, mask?: string, maskFileId?: number}} source
   * @param {{settings?: ViewSettings, keepView?: boolean}} [options]
   */
  async open(source, options = {}) {
    this.alive("open");
    const { file, fileId, mask, maskFileId } = source ?? {};
    if ((file === undefined) === (fileId === undefined)) throw new TypeError(`open(${JSON.stringify(source)}): give one of file or fileId`);
    if (fileId !== undefined && !Number.isInteger(fileId)) throw new TypeError(`open: fileId ${JSON.stringify(fileId)} is not an integer`);
    await this.ensureDecoder();
    const signal = this.loader.begin();
    this.stills.stop();
    this.selectedAt = performance.now();
    this.update({ ready: false, estimated: false, timings: { ...this.state.timings, firstProxy: null, finestProxy: null } });
    const maskChoice = { ...(mask !== undefined ? { mask } : {}), ...(maskFileId !== undefined ? { maskFileId } : {}) };
    const selected = file !== undefined ? await this.client.selectFile(file, maskChoice) : await this.client.selectFileId(/** @type {number} */ (fileId), maskChoice);
    this.alive("open");
    if (signal.aborted) return;
    this.cube = selected;
    if (this.renderer) {
      // Nothing of the cube shown before is drawn with this one's view.
      this.renderer.level = null;
      this.renderer.setMotionLevel(null);
    }
    this.loader.setFileId(fileId);
    this.worldAxes = new WorldAxes({ coordinates: (points) => this.client.coordinates(points) }, { fileId });
    const dimensions = selected.dimensions;
    this.update({
      file: selected.file ?? file ?? null, fileId: fileId ?? null, cubeDimensions: dimensions,
      noiseSigma: selected.statistics.noise_sigma ?? 1, motionFallback: false, pixelAxes: null,
      mask: selected.mask?.file ?? null, sources: null, selectedSource: null, selectedText: "", sourceBox: [],
      peakSigma: (selected.statistics.max ?? 10 * (selected.statistics.noise_sigma || 1)) / (selected.statistics.noise_sigma || 1),
    });
    if (!options.keepView) this.resetView();
    if (options.settings) this.apply(options.settings, { quiet: true });
    this.histogram?.setStatistics(selected.statistics);
    this.describe();
    if (this.slicePanel) {
      this.slicePanel.setCube(dimensions, fileId !== undefined ? { fileId } : { file: selected.file ?? file });
      this.showSlice("XY", Math.floor((dimensions[2] - 1) / 2));
    }
    const coarsest = selected.levels[selected.levels.length - 1];
    if (!this.renderer || !this.renderer.fits(coarsest.dimensions)) {
      if (this.renderer) {
        this.say(`even the coarsest level (${coarsest.dimensions.join("×")}) exceeds this device's 3-D texture limit (${this.renderer.maxTextureSize}); nothing to draw locally, stills only`);
      }
      this.update({ ready: true });
      this.changed();
      return;
    }
    // A cube still being read for its exact statistics has no finer level to give soon: the
    // loader holds those.
    await this.loader.load(selected, signal);
    this.alive("open");
    if (signal.aborted) return;
    this.update({ ready: true });
    // After the first levels: the measure reads the whole cube, and the serial lane would
    // hold the proxy's bricks behind it.
    if (selected.mask) this.loadSources(signal).catch((error) => this.fail(error));
    this.loader.refine().catch((error) => this.fail(error));
  }

  /** @private The mask's sources, measured by the server, listed. @param {AbortSignal} signal */
  async loadSources(signal) {
    const reply = await this.client.sources(this.state.fileId ?? undefined);
    if (signal.aborted || this.disposed) return;
    this.update({ sources: reply.sources });
    for (const note of reply.notes ?? []) this.say(note);
    if (reply.sources.length > 12) this.say(`${reply.sources.length} sources: their colours repeat every 12 labels`);
    this.paintSourceList();
  }

  /**
   * Closes the cube shown (inside CARTA: its frame closed): its streams cancelled, no still
   * asked for, the picture cleared. The view stays, for the next `open`.
   */
  close() {
    this.alive("close");
    this.loader.begin();
    this.stills.stop();
    this.cube = null;
    if (this.renderer) {
      this.renderer.level = null;
      this.renderer.setMotionLevel(null);
    }
    const { canvas, still, axes } = this.elements;
    // Resizing a canvas clears it.
    [canvas.width, canvas.height, axes.width, axes.height] = [1, 1, 1, 1];
    still.style.opacity = "0";
    this.stillDepth = null;
    this.update({ file: null, fileId: null, cubeDimensions: null, ready: false, level: null, loading: "idle", status: "", markers: [], slice: null,
      mask: null, sources: null, selectedSource: null, selectedText: "", sourceBox: [] });
    this.paintSourceList();
  }

  /** @private A decoder pool for the client, unless the page gave one (or the client has one it chose). */
  async ensureDecoder() {
    if (this.options.decoder) {
      if (this.client.decoderInUse !== this.options.decoder) this.client.setDecoder(this.options.decoder);
      return;
    }
    if (!this.pool && typeof Worker !== "undefined") {
      const pool = await DecoderPool.create();
      if (this.disposed) {
        pool.close();
        this.alive("open");
      }
      this.pool = pool;
    }
    if (this.pool && this.client.decoderInUse !== this.pool) this.decoderBefore = this.client.setDecoder(this.pool);
  }

  /** @private The default view of the cube opened: fitted, the whole cube, its own ramp. */
  resetView() {
    const cube = /** @type {BigFileDimensions} */ (this.cube);
    const dimensions = cube.dimensions;
    const stretch = defaultStretch(dimensions);
    const crop = /** @type {Crop} */ ([0, dimensions[0], 0, dimensions[1], 0, dimensions[2]]);
    const spectral = cube.axes?.spectral;
    const name = cube.axes?.axes?.[spectral?.axis ?? 2]?.ctype ?? "";
    const rest = spectral?.rest_frequency_hz ?? (spectral?.rest_wavelength_m ? 299792458 / spectral.rest_wavelength_m : 0);
    const choices = Object.keys(spectralChoices(name, rest));
    this.update({ crop, stretch, spectral: { kind: defaultSpectral(name, rest), restFrequency: rest }, spectralChoices: choices });
    this.fitCamera();
    const sigma = cube.statistics.noise_sigma || 1;
    const top = Math.round((10 * (cube.statistics.max ?? 10 * sigma)) / sigma) / 10;
    const { threshold } = this.state.ramp;
    this.applyRamp({ threshold: Math.min(threshold, Math.max(0, top - 0.1)), top: Math.max(top, threshold + 0.1) }, this.state.colours ?? "fire");
  }

  /** @private */
  fitCamera() {
    const [x0, x1, y0, y1, z0, z1] = this.state.crop;
    const { clientWidth, clientHeight } = this.elements.stage;
    this.camera3.fit([x1 - x0, y1 - y0, (z1 - z0) * this.spacing()[2]], clientWidth / Math.max(1, clientHeight));
    this.update({ orbit: this.camera3.value });
  }

  // ---------------------------------------------------------------- the view's settings

  /**
   * Moves the camera to an Image request's camera (position, focal point; +z stays up).
   * @param {ImageCamera} camera
   */
  setCamera(camera) {
    this.alive("setCamera");
    this.camera3.look(camera, this.state.crop, this.spacing());
    this.orbitMoved();
  }

  /**
   * Changes the orbit's angles, distance or pan.
   * @param {Partial<Orbit>} orbit
   */
  setOrbit(orbit) {
    this.alive("setOrbit");
    this.camera3.set(orbit);
    this.orbitMoved();
  }

  /** @private */
  orbitMoved() {
    this.update({ orbit: this.camera3.value });
    this.changed();
  }

  /** Fits the crop in the frame again (the default view's distance and angles). */
  resetCamera() {
    this.alive("resetCamera");
    this.fitCamera();
    this.changed();
  }

  /**
   * The Image request's transfer function, as it is; refused (RangeError) with the field that is wrong.
   * @param {TransferFunction} tf
   */
  setTransferFunction(tf) {
    this.alive("setTransferFunction");
    const problem = transferFunctionProblem(tf);
    if (problem) throw new RangeError(`setTransferFunction: ${problem}`);
    const dimensions = this.state.cubeDimensions ?? [100, 100, 100];
    const transferFunction = { unit_distance: Math.max(...dimensions) / 100, ...tf };
    this.update({ transferFunction, ramp: rampOf(transferFunction, this.state.noiseSigma), colours: null });
    this.describe();
    this.changed();
  }

  /**
   * The ramp in σ of the cube's noise: opacity from `threshold` to `top`, in `colours` (a name
   * of COLOUR_MAPS); fields not given are kept.
   * @param {{threshold?: number, top?: number, colours?: string}} ramp
   */
  setRamp(ramp) {
    this.alive("setRamp");
    const next = { ...this.state.ramp, ...Object.fromEntries(Object.entries(ramp).filter(([k, v]) => k !== "colours" && v !== undefined)) };
    this.applyRamp(next, ramp.colours ?? this.state.colours ?? "fire");
    this.changed();
  }

  /** @private @param {{threshold: number, top: number}} ramp @param {string} colours */
  applyRamp(ramp, colours) {
    const sigma = this.cube?.statistics.noise_sigma || 1;
    const dimensions = this.state.cubeDimensions ?? [100, 100, 100];
    const transferFunction = rampTransferFunction({ sigma, threshold: ramp.threshold, top: ramp.top, colours, unitDistance: Math.max(...dimensions) / 100 });
    this.update({ transferFunction, ramp: { threshold: ramp.threshold, top: ramp.top }, colours });
    this.describe();
  }

  /**
   * Crops the cube to half-open voxel ranges `[x0, x1, y0, y1, z0, z1]` (clamped to it).
   * @param {number[]} crop
   */
  setCrop(crop) {
    this.alive("setCrop");
    if (!Array.isArray(crop) || crop.length !== 6 || !crop.every(Number.isFinite)) throw new RangeError(`setCrop(${JSON.stringify(crop)}): six finite numbers, [x0, x1, y0, y1, z0, z1]`);
    const dimensions = this.state.cubeDimensions ?? [1, 1, 1];
    /** @type {number[]} */
    const box = [];
    for (let k = 0; k < 3; k++) {
      const n = dimensions[k];
      const low = Math.max(0, Math.min(n - 1, Math.floor(crop[2 * k])));
      const high = Math.max(low + 1, Math.min(n, Math.floor(crop[2 * k + 1])));
      box.push(low, high);
    }
    if (sameCrop(box, this.state.crop)) return;
    this.update({ crop: /** @type {Crop} */ (box) });
    this.changed();
  }

  /** @param {Mode} mode */
  setMode(mode) {
    this.alive("setMode");
    if (mode !== "composite" && mode !== "mip" && mode !== "iso") throw new RangeError(`setMode(${JSON.stringify(mode)}): "composite", "mip" or "iso"`);
    this.update({ mode });
    this.changed();
  }

  /**
   * The isosurfaces mode "iso" draws: up to 8 levels `[σ, r, g, b, a]`, the level in units of
   * the noise σ (as the ramp), colour and opacity 0–1.
   * @param {number[][]} levels
   */
  setIsoLevels(levels) {
    this.alive("setIsoLevels");
    if (!Array.isArray(levels) || levels.length < 1 || levels.length > 8) throw new RangeError("setIsoLevels: give 1 to 8 levels");
    levels.forEach((level, i) => {
      if (!Array.isArray(level) || level.length !== 5 || !level.every(Number.isFinite) || level.slice(1).some((c) => c < 0 || c > 1)) {
        throw new RangeError(`setIsoLevels: level ${i} is not [σ, r, g, b, a] with colour and opacity 0–1: ${JSON.stringify(level)}`);
      }
    });
    this.update({ isoLevels: levels.map((level) => [...level]) });
    this.changed();
  }

  /**
   * The spectral axis drawn 2^`power` voxels deep per channel (from −6 to 3).
   * @param {number} power
   */
  setStretch(power) {
    this.alive("setStretch");
    if (!Number.isFinite(power)) throw new RangeError(`setStretch(${power}): a finite number`);
    this.update({ stretch: Math.max(-6, Math.min(3, power)) });
    this.describe();
    this.changed();
  }

  /**
   * How the spectral axis is labelled (a kind of `state.spectralChoices`) and the rest
   * frequency (Hz) velocities need; a velocity without one reads in frequency, and says why.
   * @param {{kind?: string, restFrequency?: number}} spectral
   */
  setSpectral(spectral) {
    this.alive("setSpectral");
    const next = { ...this.state.spectral, ...spectral };
    if (!Number.isFinite(next.restFrequency) || next.restFrequency < 0) next.restFrequency = 0;
    const velocity = ["radio", "optical"].includes(next.kind);
    const cube = this.cube;
    const name = cube?.axes?.axes?.[cube.axes?.spectral?.axis ?? 2]?.ctype ?? "";
    // A velocity axis shows its own velocity without one; any other needs a rest frequency.
    if (velocity && !(next.kind in spectralChoices(name, next.restFrequency))) {
      this.say(`rest frequency ${spectral.restFrequency ?? "(none)"}: a velocity needs a positive rest frequency; the spectral axis shows frequency until one is given`);
    }
    this.update({ spectral: next });
    this.changed();
  }

  /** @param {boolean} shown */
  setShowAxes(shown) {
    this.alive("setShowAxes");
    this.update({ showAxes: !!shown });
    this.changed();
  }

  /** What a link keeps of this view (see `apply`). @returns {ViewSettings} */
  get settings() {
    const s = this.state;
    return { orbit: s.orbit, crop: s.crop, mode: s.mode, isoLevels: s.isoLevels, colours: s.colours ?? "fire", ramp: s.ramp, stretch: s.stretch, spectral: s.spectral, showAxes: s.showAxes };
  }

  /**
   * Applies settings (from `settings`, perhaps of a link); fields that are missing or not
   * valid are left as they are, and said.
   * @param {ViewSettings} settings @param {{quiet?: boolean}} [options]
   */
  apply(settings, options = {}) {
    this.alive("apply");
    /** @type {string[]} */
    const refused = [];
    const attempt = (/** @type {string} */ name, /** @type {() => void} */ step) => {
      try {
        step();
      } catch (error) {
        refused.push(`${name} (${error instanceof Error ? error.message : error})`);
      }
    };
    const { orbit, crop, mode, isoLevels, colours, ramp, stretch, spectral, showAxes } = settings ?? {};
    if (isoLevels !== undefined) attempt("isoLevels", () => this.setIsoLevels(isoLevels));
    if (stretch !== undefined) attempt("stretch", () => this.setStretch(stretch));
    if (crop !== undefined) attempt("crop", () => this.setCrop(crop));
    if (orbit !== undefined) attempt("orbit", () => this.setOrbit(orbit));
    if (mode !== undefined) attempt("mode", () => this.setMode(mode));
    if (ramp !== undefined || colours !== undefined) attempt("ramp", () => this.setRamp({ ...ramp, colours }));
    if (spectral !== undefined) attempt("spectral", () => this.setSpectral(spectral));
    if (showAxes !== undefined) attempt("showAxes", () => this.setShowAxes(showAxes));
    if (refused.length && !options.quiet) this.say(`settings not applied: ${refused.join("; ")}`);
    else if (refused.length) this.say(`the link's view was not all applied: ${refused.join("; ")}`);
  }

  // ---------------------------------------------------------------- drawing

  /**
   * The Image request of the view on screen (camera, size at the device's pixels, transfer
   * function, crop, spacing), or null before a cube or while the container has no size.
   * @returns {Record<string, any> | null}
   */
  request() {
    if (!this.cube || this.disposed) return null;
    const s = this.state;
    const scale = this.options.devicePixelRatio ?? (globalThis.devicePixelRatio || 1);
    const { clientWidth, clientHeight } = this.elements.stage;
    const [width, height] = [Math.round(clientWidth * scale), Math.round(clientHeight * scale)];
    if (width < 1 || height < 1) {
      if (!this.zeroSizeSaid) {
        this.zeroSizeSaid = true;
        this.later(() => this.fail(new Error(`the view's container is ${clientWidth}×${clientHeight} CSS pixels: nothing is drawn or asked for until it has a size`)));
      }
      return null;
    }
    this.zeroSizeSaid = false;
    return {
      width, height, mode: s.mode, camera: this.camera, spacing: this.spacing(), crop: s.crop,
      transfer_function: s.transferFunction, ...(s.fileId !== null ? { file_id: s.fileId } : {}),
      ...(s.mask ? { mask: s.maskView } : {}),
      ...(s.mode === "iso" ? { iso: { levels: this.isoInData() } } : {}),
    };
  }

  /**
   * @private The iso levels in data units, those the cube's values reach (a level outside them
   * would be refused: said once instead).
   */
  isoInData() {
    const s = this.state;
    const statistics = this.cube?.statistics;
    const inside = s.isoLevels
      .map(([sigma, ...rest]) => [sigma * s.noiseSigma, ...rest])
      .filter(([value]) => !statistics || statistics.min === null || statistics.max === null || (value >= statistics.min && value <= statistics.max));
    if (inside.length < s.isoLevels.length && !this.isoSaid) {
      this.isoSaid = true;
      this.later(() => this.say(`iso: ${s.isoLevels.length - inside.length} level(s) beyond the cube's values (${s.peakSigma?.toFixed(1)}σ at most) are not drawn`));
    }
    if (inside.length === s.isoLevels.length) this.isoSaid = false;
    // The highest level the cube reaches at least, so that the request is never empty.
    return inside.length > 0 ? inside : [[Math.min(s.isoLevels[0][0] * s.noiseSigma, statistics?.max ?? 0), ...s.isoLevels[0].slice(1)]];
  }

  /** @private The still's request: with markers to place, it brings its depth image. */
  askedView() {
    const view = this.request();
    // A still asked for would stop the movie being made (the frame lane draws the newest).
    if (!view || this.state.recording) return null;
    this.stillVersion = this.stills.version;
    const request = this.markers.sources.length > 0 ? { ...view, depth: true } : view;
    this.update({ imageRequests: this.state.imageRequests + 1, lastRequest: request });
    return request;
  }

  /** Any change of the view: the proxy at once, the still hidden, a new still after the pause. @private */
  changed() {
    if (this.disposed) return;
    // The still is leaving: markers are drawn over the proxy from now on.
    this.stillDepth = null;
    this.scheduleDraw();
    this.drawPanels();
    this.drawAxes();
    this.stills.changed();
  }

  /** Draws the view again and asks for its still after the pause, as any change of it does. */
  refresh() {
    this.alive("refresh");
    this.changed();
  }

  /** Asks for the still of the view now, without waiting for the pause. */
  requestStill() {
    this.alive("requestStill");
    return this.stills.ask().catch((error) => this.fail(error));
  }

  /** @private One proxy frame per display frame, however many events arrive meanwhile. */
  scheduleDraw() {
    if (this.drawPending || typeof requestAnimationFrame === "undefined") return;
    this.drawPending = requestAnimationFrame(() => {
      this.drawPending = 0;
      if (!this.disposed) this.redraw();
    });
  }

  /**
   * Draws the proxy of the view now, at a cost factor `cost` (≥ 1) below a full frame's: first
   * a pixel grid up to 4× coarser per axis (scaled up, smoothed), then rays sampled up to 4×
   * more sparsely. By default the factor that kept the last frames near the frame target, so
   * that motion stays fluid on a slow device and the still, when it comes, never waits long
   * for the GPU.
   * @param {number} [cost]
   */
  redraw(cost) {
    const view = this.request();
    const renderer = this.renderer;
    if (!view || !this.cube || !renderer?.level) return;
    const s = this.state;
    const target = this.options.frameTargetMs ?? 40;
    // The coarsest level while moving, when the level shown takes more than twice the target
    // even on the coarsest pixel grid and sparsest step.
    const motion = cost === undefined && s.motionFallback && renderer.motion !== null;
    const c = Math.max(1, cost ?? (motion ? s.motionCost : s.cost));
    const k = Math.min(4, Math.sqrt(c));
    const stepScale = Math.min(4, c / (k * k));
    const canvas = this.elements.canvas;
    canvas.width = Math.max(1, Math.round(view.width / k));
    canvas.height = Math.max(1, Math.round(view.height / k));
    const started = performance.now();
    renderer.render({ ...view, step: 0.5 * stepScale }, this.cube.dimensions, { motion });
    const gl = renderer.gl;
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
    const now = performance.now();
    const ms = now - started;
    /** @type {Partial<ViewState>} */
    const patch = {};
    if (cost === undefined) {
      // Half-way (in log) to the factor that would have hit the target.
      const next = Math.max(1, Math.min(MAX_COST, c * Math.sqrt(ms / target)));
      if (motion) patch.motionCost = next;
      else {
        patch.cost = next;
        if (c >= MAX_COST && ms > 2 * target) patch.motionFallback = true;
      }
    }
    const timings = { ...s.timings, frames: [...s.timings.frames.slice(-(KEPT_FRAMES - 1)), ms] };
    if (timings.firstProxy === null && this.selectedAt > 0) {
      timings.firstProxy = now - this.selectedAt;
      timings.firstProxyFromLoad = now; // performance.now() counts from the navigation
    }
    const level = motion && renderer.motion ? renderer.motion.level : renderer.level;
    const part = level.origin ? ` of the crop (${level.dimensions.join("×")})` : "";
    const name = motion ? `${level.xy}×${level.xy}×${level.z} while moving` : s.level;
    const status = `proxy: level ${name}${part}, ${canvas.width}×${canvas.height} px` +
      `${stepScale > 1.01 ? `, ${stepScale.toFixed(1)}× the still's step` : ""}, ${ms.toFixed(0)} ms per frame, ` +
      `${(s.bytesReceived / 1024).toFixed(0)} KiB received`;
    this.update({ ...patch, timings, status });
    this.events.emit("proxy", { level: String(name), ms });
  }

  /** Forces moving frames onto the coarsest level (as a device too slow for the level shown would). */
  fallBackWhileMoving() {
    this.alive("fallBackWhileMoving");
    this.update({ motionFallback: true });
    this.changed();
  }

  /** @private @param {import("./proxy.js").ProxyLevel} proxy @param {import("./loader.js").LevelShown} shown */
  showLevel(proxy, shown) {
    const renderer = /** @type {ProxyRenderer} */ (this.renderer);
    renderer.setLevel(proxy);
    const { level } = shown;
    const name = `${level.xy}×${level.xy}×${level.z}`;
    if (shown.fallback) this.update({ level: name });
    else {
      // The first level of a cube, its coarsest, is what moving frames fall back to; a new
      // level shown is tried at full detail again.
      if (shown.whole && renderer.motion === null) renderer.setMotionLevel(proxy);
      else this.update({ motionFallback: false });
      this.update({ level: `${name}${shown.approximate ? " (approximate)" : ""}` });
    }
    // A finer proxy changes nothing the still shows: no frame drawn beneath a still that is
    // coming or shown (the next input draws it).
    if (this.stillVersion !== this.stills.version) this.scheduleDraw();
  }

  /** @private @param {import("./hybrid.js").StillShown} shown */
  showStill({ image, final, requestedAt, serverMs, current }) {
    this.update({ bytesReceived: this.state.bytesReceived + image.data.length });
    const request = this.state.lastRequest ?? {};
    const url = URL.createObjectURL(new Blob([image.data], { type: image.format === "png" ? "image/png" : "image/jpeg" }));
    const still = this.elements.still;
    still.onload = () => {
      URL.revokeObjectURL(url);
      if (this.disposed || !current()) return;
      still.style.opacity = "1";
      this.stillDepth = image.depth ? { depth: image.depth, width: image.width, height: image.height } : null;
      if (this.markers.sources.length > 0) this.drawAxes();
      if (!final) return;
      const onScreen = performance.now() - requestedAt;
      const t = image.timings ?? {};
      const timings = this.state.timings;
      this.update({
        stillsShown: this.state.stillsShown + 1,
        timings: { ...timings, requestToStill: [...timings.requestToStill, onScreen], stillServer: [...timings.stillServer, serverMs] },
        status: `still: level ${image.level.xy}×${image.level.xy}×${image.level.z}, ${image.width}×${image.height} px, ` +
          `render ${t.render_ms?.toFixed(0)} ms, on screen ${onScreen.toFixed(0)} ms after the request`,
      });
      this.events.emit("still", { request, image, onScreenMs: onScreen, serverMs });
    };
    still.src = url;
  }

  /**
   * @private The depth image's value under the view's pixel (`column`, `row`): a preview is
   * half the view's size, its pixel the one under the view's.
   * @param {{depth: Float32Array, width: number, height: number}} still @param {Record<string, any>} view
   * @param {number} column @param {number} row
   */
  stillDepthUnder(still, view, column, row) {
    const { depth, width, height } = still;
    return depth[Math.floor((row * height) / view.height) * width + Math.floor((column * width) / view.width)];
  }

  /** The depth (world units) of a pixel of the still on screen, or null when none shows. */
  stillDepthAt(/** @type {number} */ column, /** @type {number} */ row) {
    const d = this.stillDepth;
    return d ? d.depth[row * d.width + column] : null;
  }

  /** @private The colour bar, the histogram and the slice (they share the transfer function). */
  drawPanels() {
    const tf = this.state.transferFunction;
    if (!this.cube || !tf) return;
    this.histogram?.draw(tf);
    if (this.elements.colourBar) {
      this.update({ colourBar: paintColourBar(this.elements.colourBar, tf, 1, { sigma: this.cube.statistics.noise_sigma || 1, unit: this.cube.axes?.bunit || "(no unit)" }) });
    }
    this.slicePanel?.draw();
  }

  /** Where `s` σ is on the histogram editor, in CSS pixels from its left edge (null without one). */
  histogramX(/** @type {number} */ s) {
    return this.histogram ? this.histogram.cssX(s) : null;
  }

  /** @private The axes of the view: the crop's edges converted once, drawn with every change. */
  drawAxes() {
    const view = this.request();
    const canvas = this.elements.axes;
    const context = canvas.getContext("2d");
    if (!context || !view) return;
    if (canvas.width !== view.width || canvas.height !== view.height) [canvas.width, canvas.height] = [view.width, view.height];
    const s = this.state;
    if (!s.showAxes) {
      context.clearRect(0, 0, canvas.width, canvas.height);
      this.worldAxes.drawn = { ticks: [], edges: [], orientation: null };
    } else {
      if (!sameCrop(this.worldAxes.crop, view.crop)) {
        const axes = this.worldAxes;
        axes.setCrop(view.crop).then(() => {
          if (axes !== this.worldAxes || this.disposed) return;
          // Said once per crop converted: why the box counts voxels instead of world coordinates.
          if (axes.pixelAxes && axes.pixelAxes !== this.state.pixelAxes) this.say(`axes in pixels: ${axes.pixelAxes}`);
          this.update({ pixelAxes: axes.pixelAxes });
          this.drawAxes();
        }, (error) => this.fail(error));
      }
      this.worldAxes.draw(context, view, { spectral: s.spectral.kind, restFrequency: s.spectral.restFrequency });
    }
    this.slicePanel?.outline(context, view, projector(view));
    this.drawSourceBox(context, view);
    this.drawMarkers(context, view);
    this.update({ axes: this.worldAxes.drawn });
  }

  /**
   * @private The markers over the view: tested against the still's depth image while a still
   * shows, else against the proxy level's own march of the same pixel's ray (`depthAt`), so
   * proxy and still hide the same sources.
   */
  drawMarkers(/** @type {CanvasRenderingContext2D} */ context, /** @type {any} */ view) {
    /** @type {((column: number, row: number) => number) | null} */
    let depthOf = null;
    /** @type {"still" | "proxy"} */
    let over = "proxy";
    const renderer = this.renderer;
    const still = this.stillDepth;
    if (still) {
      depthOf = (column, row) => this.stillDepthUnder(still, view, column, row);
      over = "still";
    } else if (this.cube && renderer?.level) {
      let tests = 0;
      const dimensions = this.cube.dimensions;
      depthOf = (column, row) => (tests++ < PROXY_DEPTH_TESTS ? renderer.depthAt(view, dimensions, column, row) : Infinity);
    }
    const scale = this.options.devicePixelRatio ?? (globalThis.devicePixelRatio || 1);
    this.update({ markers: this.markers.paint(context, view, depthOf, scale), markersOver: over });
  }

  // ---------------------------------------------------------------- pointing, catalogue, slices

  /** @private Hover over a marker: its row; a click on one centres it; a click elsewhere: that spaxel's spectrum. */
  bindPointing(/** @type {HTMLElement} */ stage, /** @type {AbortSignal} */ signal) {
    const scale = () => this.options.devicePixelRatio ?? (globalThis.devicePixelRatio || 1);
    const near = (/** @type {PointerEvent} */ event) => markerNear(this.state.markers, event.offsetX * scale(), event.offsetY * scale(), 8 * scale());
    stage.addEventListener("pointermove", (event) => {
      if (event.buttons) return;
      const marker = near(event);
      const source = marker && this.markers.find(marker.line);
      this.update({ hovered: source ? source.line : null, hoveredText: source ? this.markers.describe(source) : "" });
    }, { signal });
    /** @type {{x: number, y: number} | null} */
    let pressedAt = null;
    stage.addEventListener("pointerdown", (event) => { pressedAt = { x: event.offsetX, y: event.offsetY }; }, { signal });
    stage.addEventListener("pointerup", (event) => {
      if (!pressedAt || Math.hypot(event.offsetX - pressedAt.x, event.offsetY - pressedAt.y) > 3) return;
      const marker = near(event);
      if (marker) {
        this.centreOn(marker.voxel);
        return;
      }
      if (this.pickSource(event.offsetX, event.offsetY)) return;
      this.pickSpectrum(event.offsetX, event.offsetY);
    }, { signal });
  }

  /**
   * @private A click on the emission: its spaxel's spectrum, at the depth the still's depth
   * image (or, where no still is current, the proxy's own march) gives the pixel, or where
   * the ray is brightest when nothing there is half opaque.
   */
  pickSpectrum(/** @type {number} */ x, /** @type {number} */ y) {
    if (!this.slicePanel) return;
    const point = this.pointUnder(x, y);
    if (!point) return;
    this.slicePanel.pick(point.view, point.column, point.row, point.depth).catch((error) => this.fail(error));
  }

  /**
   * @private The point the view shows at CSS pixel (`x`, `y`): at the depth the still's depth
   * image (or, where no still is current, the proxy's own march) gives, else where the ray is
   * brightest; full-resolution voxels, or null where the ray shows nothing.
   */
  pointUnder(/** @type {number} */ x, /** @type {number} */ y) {
    const view = this.request();
    const dimensions = this.state.cubeDimensions;
    if (!view || !dimensions) return null;
    const stage = this.elements.stage;
    const [column, row] = [Math.floor((x / stage.clientWidth) * view.width), Math.floor((y / stage.clientHeight) * view.height)];
    const still = this.stillDepth;
    let depth = still ? this.stillDepthUnder(still, view, column, row) : this.renderer?.depthAt(view, dimensions, column, row) ?? Infinity;
    if (!Number.isFinite(depth) && this.renderer) depth = this.renderer.depthAt({ ...view, mode: "mip" }, dimensions, column, row);
    if (!Number.isFinite(depth)) return null;
    const { origin, direction, forward } = rayThrough(view, column, row);
    const t = depth / direction.reduce((sum, v, k) => sum + v * forward[k], 0);
    const spacing = view.spacing ?? [1, 1, 1];
    return { view, column, row, depth, voxel: [0, 1, 2].map((k) => (origin[k] + t * direction[k]) / spacing[k]) };
  }

  /** @private A click on a source of the mask selects it; false where there is none. */
  pickSource(/** @type {number} */ x, /** @type {number} */ y) {
    const level = this.renderer?.level;
    if (!this.state.mask || !level?.labels) return false;
    const point = this.pointUnder(x, y);
    const label = point ? labelAt(level, point.voxel) : 0;
    if (!label || this.state.maskView.hidden?.includes(label)) return false;
    this.selectSource(label);
    return true;
  }

  /**
   * Selects the mask's source `label`: the view centres on it, its bounding box is drawn, its
   * row (and the loaded catalogue's row of the same id, a SoFiA-2 catalogue's `id`) is
   * `state.selectedText`, its row in the list is marked.
   * @param {number} label
   */
  selectSource(label) {
    this.alive("selectSource");
    const row = this.state.sources?.find((s) => s.id === label);
    if (!row) throw new RangeError(`selectSource(${label}): the mask has no source of that label${this.state.sources ? "" : " (its sources are not measured yet)"}`);
    const idColumn = this.markers.columns.findIndex((name) => name.trim().toLowerCase() === "id");
    const catalogue = idColumn >= 0 ? this.markers.sources.find((source) => Number(source.fields[idColumn]) === label) : undefined;
    const world = row.world ? ` at ${row.world.map((w) => w.toPrecision(8)).join(", ")}` : "";
    const text = `source ${label}: ${row.voxels} voxels, ${row.channels} channels, sum ${row.sum.toPrecision(5)}, ` +
      `peak ${row.peak === null ? "—" : row.peak.toPrecision(5)}${world}, box [${row.bbox.join(", ")}]` +
      (catalogue ? `; catalogue ${this.markers.describe(catalogue)}` : "");
    this.update({ selectedSource: label, selectedText: text });
    const [x0, x1, y0, y1, z0, z1] = row.bbox;
    this.centreOn(row.centroid ?? [(x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2, (z0 + z1 - 1) / 2]);
    this.paintSourceList();
  }

  /**
   * Shows or hides the mask's source `label` (in the proxy and the stills).
   * @param {number} label @param {boolean} shown
   */
  showSource(label, shown) {
    this.alive("showSource");
    const hidden = new Set(this.state.maskView.hidden ?? []);
    if (shown) hidden.delete(label);
    else hidden.add(label);
    this.setMaskView({ hidden: [...hidden].sort((a, b) => a - b) });
  }

  /**
   * How the mask's sources are shown: `style` ("labels": a colour per source; "inside": the
   * transfer function's), `hidden` labels, `dim` (the opacity left to everything else, 0–1).
   * @param {import("./sources.js").MaskView} view
   */
  setMaskView(view) {
    this.alive("setMaskView");
    const next = { ...this.state.maskView, ...view };
    if (next.style !== "labels" && next.style !== "inside") throw new RangeError(`setMaskView: style ${JSON.stringify(next.style)} is not "labels" or "inside"`);
    if (!(typeof next.dim === "number" && next.dim >= 0 && next.dim <= 1)) throw new RangeError(`setMaskView: dim ${next.dim} is not between 0 and 1`);
    if (!Array.isArray(next.hidden) || !next.hidden.every((l) => Number.isInteger(l) && l > 0)) throw new RangeError("setMaskView: hidden must list positive integer labels");
    this.update({ maskView: next });
    this.paintSourceList();
    this.changed();
  }

  /** @private The selected source's bounding box over the view. */
  drawSourceBox(/** @type {CanvasRenderingContext2D} */ context, /** @type {any} */ view) {
    const label = this.state.selectedSource;
    const row = label !== null ? this.state.sources?.find((s) => s.id === label) : null;
    if (!row) {
      if (this.state.sourceBox.length) this.update({ sourceBox: [] });
      return;
    }
    const project = projector(view);
    const spacing = view.spacing ?? [1, 1, 1];
    // The box around its voxels' centres, as the crop's box is drawn.
    const edges = boxEdges(row.bbox).map(({ from, to }) => [from, to].map((p) => project(p.map((v, k) => v * spacing[k]))));
    context.save();
    context.strokeStyle = labelCss(label ?? 0);
    context.lineWidth = 1.5 * (this.options.devicePixelRatio ?? (globalThis.devicePixelRatio || 1));
    context.beginPath();
    for (const [a, b] of edges) {
      if (a.depth <= 0 || b.depth <= 0) continue;
      context.moveTo(a.x, a.y);
      context.lineTo(b.x, b.y);
    }
    context.stroke();
    context.restore();
    this.update({ sourceBox: edges.map((edge) => edge.map(({ x, y }) => ({ x, y }))) });
  }

  /** @private The source list, where the page gave it room. */
  paintSourceList() {
    const element = this.options.sources;
    if (!element) return;
    const sources = this.state.sources ?? [];
    const hidden = new Set(this.state.maskView.hidden ?? []);
    const table = document.createElement("table");
    table.className = "cvol-sources";
    const head = table.createTHead().insertRow();
    for (const title of ["", "id", "voxels", "peak", "world", "channels"]) head.insertCell().textContent = title;
    const body = table.createTBody();
    for (const source of sources) {
      const row = body.insertRow();
      row.dataset.label = String(source.id);
      if (source.id === this.state.selectedSource) row.className = "cvol-source-selected";
      const toggle = document.createElement("input");
      toggle.type = "checkbox";
      toggle.checked = !hidden.has(source.id);
      toggle.title = "shown in the view";
      toggle.addEventListener("click", (event) => event.stopPropagation());
      toggle.addEventListener("change", () => this.showSource(source.id, toggle.checked));
      const swatch = row.insertCell();
      swatch.append(toggle);
      swatch.style.borderLeft = `6px solid ${labelCss(source.id)}`;
      row.insertCell().textContent = String(source.id);
      row.insertCell().textContent = String(source.voxels);
      row.insertCell().textContent = source.peak === null ? "—" : source.peak.toPrecision(4);
      row.insertCell().textContent = source.world ? source.world.slice(0, 3).map((w) => w.toPrecision(7)).join(", ") : "—";
      row.insertCell().textContent = String(source.channels);
      row.addEventListener("click", () => this.selectSource(source.id));
    }
    element.replaceChildren(table);
  }

  /**
   * Records a movie of the view on screen: the camera turned `orbit` degrees (default 360)
   * about the view's up axis over `frames` frames (default 120) at `fps` (30), each drawn by
   * the server as the still is, at `width` × `height` (default the view's, made even). Resolves
   * with an MP4 Blob; `state.recording` follows its progress. Meanwhile the view asks for no
   * still (one would stop the movie: the server draws the newest frame request); the still of
   * the view on screen follows the movie.
   * @param {{orbit?: number, frames?: number, fps?: number, width?: number, height?: number}} [options]
   * @returns {Promise<Blob>}
   */
  async recordMovie(options = {}) {
    this.alive("recordMovie");
    const view = this.request();
    if (!view) throw new Error("recordMovie: no cube is shown");
    const even = (/** @type {number} */ n) => Math.max(2, 2 * Math.round(n / 2));
    const frames = options.frames ?? 120;
    if (!Number.isInteger(frames) || frames < 1 || frames > 3600) throw new RangeError(`recordMovie: frames ${frames} is not 1 to 3600`);
    const request = { ...view, width: even(options.width ?? view.width), height: even(options.height ?? view.height), depth: false };
    this.update({ recording: { frame: 0, frames } });
    try {
      const { data } = await this.client.requestMovie(
        { request, orbit: options.orbit ?? 360, frames, fps: options.fps ?? 30, ...(this.state.fileId !== null ? { file_id: this.state.fileId } : {}) },
        { onProgress: (frame) => this.update({ recording: { frame, frames } }) },
      );
      this.alive("recordMovie");
      return new Blob([data], { type: "video/mp4" });
    } finally {
      if (!this.disposed) {
        this.update({ recording: null });
        this.changed();
      }
    }
  }

  /**
   * Pans the view so that the voxel (fractional, full resolution) is at the frame's centre.
   * @param {number[]} voxel
   */
  centreOn(voxel) {
    this.alive("centreOn");
    const spacing = this.spacing();
    this.camera3.centreOn(voxel.map((v, k) => v * spacing[k]), this.state.crop, spacing);
    this.orbitMoved();
  }

  /** Centres the catalogue's source on `line`. */
  centreOnSource(/** @type {number} */ line) {
    const source = this.markers.find(line);
    if (!source) throw new RangeError(`centreOnSource(${line}): no source of the catalogue is on that line`);
    this.centreOn(source.voxel);
  }

  /**
   * Loads a catalogue of the served root (CSV with named columns or SoFiA-2 text): its sources
   * ringed in the view; the rows not placed are said.
   * @param {string} name
   */
  async loadCatalogue(name) {
    this.alive("loadCatalogue");
    const reply = await this.client.catalogue(name, this.state.fileId !== null ? { fileId: this.state.fileId } : {});
    this.alive("loadCatalogue");
    this.markers.load(reply);
    const sources = this.markers.sources;
    const list = sources.map((source) => ({ line: source.line, label: `${source.fields[0] ?? ""} (line ${source.line})`, title: this.markers.describe(source) }));
    this.update({ catalogue: { sources: sources.length, rejected: reply.rejected, list } });
    const rejected = reply.rejected.map((/** @type {{line: number, reason: string}} */ r) => `line ${r.line}: ${r.reason}`);
    const rows = (/** @type {number} */ n) => (n === 1 ? "1 row" : `${n} rows`);
    this.say(`${name}: ${sources.length} placed` + (rejected.length ? `; ${rows(rejected.length)} not: ${rejected.slice(0, 5).join("; ")}${rejected.length > 5 ? "; …" : ""}` : "") +
      (reply.truncated ? `; ${reply.truncated}` : ""));
    this.changed();
  }

  /** @private */
  mountSlices(/** @type {NonNullable<VolumeViewOptions["slices"]>} */ elements, /** @type {AbortSignal} */ signal) {
    const panel = new SlicePanel(elements, {
      client: {
        slice: (/** @type {any} */ plane) => this.client.slice(plane),
        spectrum: (/** @type {any} */ asked) => this.client.spectrum(asked),
        coordinates: (/** @type {any} */ points) => this.client.coordinates(points),
      },
      transfer: () => this.state.transferFunction ?? { colors: [[0, 0, 0, 0], [1, 1, 1, 1]] },
      onError: (error) => this.fail(error),
      onShown: () => {
        this.drawAxes();
        this.sliceChanged();
      },
      spectral: () => {
        const cube = this.cube;
        const spectral = cube?.axes?.spectral;
        if (!spectral) return null;
        const name = cube?.axes?.axes?.[spectral.axis ?? 2]?.ctype ?? "";
        const choice = spectralChoices(name, this.state.spectral.restFrequency)[this.state.spectral.kind];
        return choice?.unit ? choice : null;
      },
    });
    this.slicePanel = panel;
    signal.addEventListener("abort", () => panel.dispose());
    const slice = elements.slice;
    slice.tabIndex = 0;
    slice.addEventListener("keydown", (event) => {
      const step = /** @type {Record<string, number>} */ ({ ArrowUp: 1, ArrowRight: 1, ArrowDown: -1, ArrowLeft: -1 })[event.key];
      if (step === undefined) return;
      event.preventDefault();
      this.showSlice(panel.state.orientation, panel.state.position + step);
    }, { signal });
    // Free rotation: shift-drag across the slice turns a position–velocity cut about the
    // image's centre, a degree a pixel.
    /** @type {number | null} */
    let turningFrom = null;
    slice.addEventListener("pointerdown", (event) => { turningFrom = event.shiftKey ? event.clientX : null; }, { signal });
    slice.addEventListener("pointermove", (event) => {
      if (turningFrom === null || !event.buttons) return;
      const turned = event.clientX - turningFrom;
      turningFrom = event.clientX;
      this.turnCut(turned);
    }, { signal });
  }

  /** @private Turns the position–velocity cut by `degrees` (an alt-drag in the view, a shift-drag on the slice). */
  turnCut(/** @type {number} */ degrees) {
    const panel = this.slicePanel;
    if (!panel) return;
    this.showSlice("PV", panel.state.orientation === "PV" ? panel.state.position : 0, panel.state.angle + degrees);
  }

  /**
   * Shows the slice panel's plane of `orientation` (XY a channel, XZ, YZ, or PV a cut at
   * `angle` degrees from +x) at `position` (kept within the cube).
   * @param {Orientation} orientation @param {number} position @param {number} [angle]
   */
  showSlice(orientation, position, angle) {
    this.alive("showSlice");
    const panel = this.slicePanel;
    if (!panel || !this.state.cubeDimensions) return;
    panel.show(orientation, position, angle ?? panel.state.angle);
    this.sliceChanged();
  }

  /** @private */
  sliceChanged() {
    const panel = this.slicePanel;
    const dimensions = this.state.cubeDimensions;
    if (!panel || !dimensions) return;
    const { orientation, position, angle } = panel.state;
    const reach = Math.floor(Math.hypot(dimensions[0], dimensions[1]) / 2);
    const axis = { XY: 2, XZ: 1, YZ: 0, PV: -1 }[orientation];
    this.update({ slice: { orientation, position, angle, min: axis < 0 ? -reach : 0, max: axis < 0 ? reach : dimensions[axis] - 1 } });
  }

  // ---------------------------------------------------------------- figure

  /**
   * The still of the view at `width` × `height` (the server draws it, as PNG) with the world
   * axes, the catalogue's markers and the colour bar composited at that size: a PNG Blob.
   * @param {{width: number, height: number}} size
   * @returns {Promise<Blob>}
   */
  async saveFigure({ width, height }) {
    this.alive("saveFigure");
    if (![width, height].every((n) => Number.isInteger(n) && n >= 16 && n <= 8192)) throw new RangeError(`saveFigure: ${width}×${height}: each side an integer from 16 to 8192 pixels`);
    const view = this.request();
    const cube = this.cube;
    if (!view || !cube) throw new Error("saveFigure: no cube is open");
    const scale = height / Math.max(1, view.height);
    // Every ray traced: a figure is kept, so no pixel is filled from its neighbours.
    const request = /** @type {Record<string, any>} */ ({ ...view, width, height, format: "png", depth: this.markers.sources.length > 0, trace_all: true });
    this.say(`drawing a ${width}×${height} figure…`);
    // The server draws the newest Image request: a still of the view asked for meanwhile (the
    // pause after the click) supersedes the figure, which is then asked for again.
    const droppedBefore = this.stills.counts.dropped;
    /** @type {ImageReply | null} */
    let image = null;
    for (let tries = 1; !image; tries++) {
      image = await this.client.requestImage(request).catch((error) => {
        if (error instanceof Superseded && tries < 5) return null;
        throw error;
      });
      this.alive("saveFigure");
    }
    const bitmap = await createImageBitmap(new Blob([image.data], { type: "image/png" }));
    this.alive("saveFigure");
    const barWidth = Math.round(120 * scale);
    const figure = document.createElement("canvas");
    [figure.width, figure.height] = [width + barWidth, height];
    const context = /** @type {CanvasRenderingContext2D} */ (figure.getContext("2d"));
    context.drawImage(bitmap, 0, 0);
    const s = this.state;
    if (s.showAxes) {
      const overlay = document.createElement("canvas");
      [overlay.width, overlay.height] = [width, height];
      // The screen's conversion of the crop's edges serves the figure too (same crop).
      const axes = this.worldAxes.copy();
      await axes.setCrop(request.crop);
      this.alive("saveFigure");
      axes.draw(/** @type {CanvasRenderingContext2D} */ (overlay.getContext("2d")), request, { spectral: s.spectral.kind, restFrequency: s.spectral.restFrequency }, scale);
      context.drawImage(overlay, 0, 0);
    }
    /** @type {Marker[]} */
    let markers = [];
    if (this.markers.sources.length > 0) {
      // The catalogue too, hidden sources dimmed by the figure's own depth image.
      const depth = image.depth;
      const depthOf = depth ? (/** @type {number} */ column, /** @type {number} */ row) => depth[row * width + column] : null;
      markers = this.markers.paint(context, request, depthOf, scale);
    }
    const bar = document.createElement("canvas");
    [bar.width, bar.height] = [barWidth, height];
    paintColourBar(bar, request.transfer_function, scale, { sigma: cube.statistics.noise_sigma || 1, unit: cube.axes?.bunit || "(no unit)" });
    context.drawImage(bar, width, 0);
    const blob = await new Promise((resolve) => figure.toBlob(resolve, "image/png"));
    this.alive("saveFigure");
    if (!blob) throw new Error("the browser could not encode the figure as PNG");
    // A still the figure superseded in turn is asked for again (the view on screen is unchanged).
    if (this.stills.counts.dropped > droppedBefore && this.elements.still.style.opacity !== "1") this.requestStill();
    this.update({ figure: { width: figure.width, height: figure.height, bytes: blob.size, request, markers } });
    this.say(`figure: ${figure.width}×${figure.height} px`);
    return blob;
  }

  // ---------------------------------------------------------------- words, errors, connection

  /** @private The units beside the controls: σ in the cube's unit, a channel's width, a pixel's size. */
  describe() {
    const cube = this.cube;
    if (!cube) return;
    const s = this.state;
    const axes = cube.axes ?? {};
    const spectral = axes.axes?.[2];
    const pixel = axes.celestial?.pixel_scale?.[0];
    const stretch = 2 ** s.stretch;
    const channel = spectral && Number.isFinite(spectral.cdelt) ? `1 channel = ${physical(spectral.cdelt, spectral.cunit)}` : "";
    const size = Number.isFinite(pixel) ? `, 1 pixel = ${(pixel * 3600).toPrecision(3)}″` : "";
    const [nx, ny, nz] = cube.dimensions;
    const own = s.stretch === defaultStretch(cube.dimensions) && s.stretch !== 0 ? ` (the default for ${nz} channels over ${nx}×${ny} pixels: the box at most about twice as long as wide)` : "";
    const sigma = cube.statistics.noise_sigma || 1;
    const unit = cube.axes?.bunit ?? "";
    const tf = s.transferFunction;
    const range = tf ? [Math.min(...tf.opacity.map((p) => p[0])), Math.max(...tf.opacity.map((p) => p[0]))] : [0, 0];
    this.update({
      units: {
        stretch: `${channel}${size}; shown ${stretch.toPrecision(3)}× as deep as a pixel is wide${own}`,
        transfer: `σ = ${sigma.toPrecision(3)} ${unit}: opacity from ${range[0].toPrecision(3)} to ${range[1].toPrecision(3)} ${unit}`,
      },
    });
  }

  /** @private A message for the user (server errors, limits met). */
  say(/** @type {string} */ text) {
    const messages = this.state.messages;
    if (messages[messages.length - 1] !== text) this.update({ messages: [...messages, text] });
    this.events.emit("message", text);
  }

  /** @private Reports an error (a superseded still is said, not an error). */
  fail(/** @type {unknown} */ error) {
    if (this.disposed || error instanceof Disposed) return;
    const text = error instanceof Error ? `${error.name}: ${error.message}` : String(error);
    if (!(error instanceof Superseded)) {
      this.update({ errors: [...this.state.errors, text] });
      this.events.emit("error", error instanceof Error ? error : new Error(text));
    }
    this.say(text);
  }

  /** @private Throws Disposed once the view is. */
  alive(/** @type {string} */ what) {
    if (this.disposed) throw new Disposed(what);
  }

  /** @private The client's connection closed: say so and, given `reconnect`, try again with growing pauses. */
  watchClient(/** @type {CvolClient} */ client) {
    client.addEventListener("close", () => {
      if (client !== this.clientNow || this.disposed) return;
      this.update({ connected: false });
      this.loader.begin();
      this.stills.stop();
      const reconnect = this.options.reconnect;
      if (!reconnect) {
        this.fail(new Error("the connection to the host closed"));
        return;
      }
      this.say("connection lost; reconnecting…");
      const attempt = (/** @type {number} */ wait) => this.later(() => {
        reconnect().then((next) => {
          if (this.disposed) {
            next.close();
            return;
          }
          // A client on a socket not open yet (a frontend reconnecting on its own): later.
          if (!next.connected) {
            attempt(Math.min(4000, wait * 2));
            return;
          }
          this.clientNow = next;
          this.watchClient(next);
          this.update({ connected: true, reconnects: this.state.reconnects + 1 });
          const { file, fileId } = this.state;
          if (file !== null || fileId !== null) {
            this.open(fileId !== null ? { fileId } : { file: /** @type {string} */ (file) }, { keepView: true }).catch((error) => this.fail(error));
          }
        }, () => attempt(Math.min(4000, wait * 2)));
      }, wait);
      attempt(250);
    }, { signal: this.abort.signal });
  }

  /**
   * Ends the view: every request, timer, worker, listener and animation frame it started; its
   * elements leave the container. The client stays open (the page's). Nothing runs after it.
   */
  dispose() {
    if (this.disposed) return;
    this.disposed = true;
    this.loader.begin();
    this.stills.stop();
    this.events.close();
    this.abort.abort();
    for (const timer of this.timers) clearTimeout(timer);
    this.timers.clear();
    if (this.drawPending) cancelAnimationFrame(this.drawPending);
    this.drawPending = 0;
    this.elements.still.onload = null;
    if (this.pool) {
      if (this.client.decoderInUse === this.pool && this.decoderBefore) this.client.setDecoder(this.decoderBefore);
      this.pool.close();
      this.pool = null;
    }
    this.renderer?.dispose();
    this.elements.stage.remove();
    this.elements.colourBar?.remove();
    this.histogram?.canvas.remove();
  }
}


