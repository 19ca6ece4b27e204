// @ts-check
/**
 * The level loader: which levels of a cube the proxy shows, as a piece a 3-D widget embeds.
 * The coarsest level first; then the finest whole level whose bytes the streams so far say
 * arrive in about two seconds (and that the device's 3-D texture holds); after a pause, a finer
 * level of just the crop when it fits that budget, and back to the whole level when the crop
 * outgrows the part shown. A big FITS cube described with estimates (its host still reading
 * the file) gets no finer level until the host's exact pass is done; its coarsest level is then
 * streamed again, exact.
 *
 * One state says what it is doing (`LevelLoader.state`), written in one place (`enter`):
 * - `idle`: no cube;
 * - `coarsest`: streaming the coarsest level (at open, or again once exact);
 * - `finer`: streaming a finer whole level (a crop is not refined meanwhile: it would choose
 *   from the coarser level and stream what is coming anyway);
 * - `awaiting-exact`: the host is reading a big cube for its exact statistics; finer levels wait;
 * - `ready`: showing a level; a pause may refine the crop;
 * - `refining`: streaming a finer part of the level for the crop.
 * It knows nothing of the page: the widget is told each level to show (`onLevel`) and what to
 * say; requests go through a CvolClient.
 * @module
 */

import { placeBrick } from "./proxy.js";

/** @typedef {import("./client.js").Level} Level */
/** @typedef {import("./client.js").BigFileDimensions} BigFileDimensions */
/** @typedef {import("./proxy.js").ProxyLevel} ProxyLevel */
/** @typedef {"idle" | "coarsest" | "finer" | "awaiting-exact" | "ready" | "refining"} LoaderState */
/** @typedef {[number, number, number, number, number, number]} Crop */

/**
 * @typedef {object} LevelShown
 * @property {Level} level
 * @property {boolean} whole the whole level (not a part of it for a crop)
 * @property {boolean} approximate its bricks approximated (a big cube before its exact pass)
 * @property {boolean} fallback the whole level shown again because the crop outgrew the part
 */

/**
 * @typedef {object} StreamRecord
 * @property {string} level `XY×XY×Z`
 * @property {Crop | null} crop
 * @property {"zfp" | "sz3"} kind the codec kind asked for
 * @property {number | null} accuracySigma the codec's tolerance in σ (null: lossless default)
 * @property {number} bytes payload bytes
 * @property {number} seconds
 * @property {boolean} approximate
 */

/**
 * @typedef {object} LoaderOptions
 * @property {() => import("./client.js").CvolClient} client the client now (a widget may
 *   reconnect)
 * @property {{fits: (dimensions: [number, number, number]) => boolean, maxTextureSize: number}} renderer the
 *   proxy renderer (what its 3-D texture holds)
 * @property {() => Crop} crop the crop box now, full-resolution voxels
 * @property {(proxy: ProxyLevel, shown: LevelShown) => void} onLevel show this level
 * @property {number} [fileId] the image's file id (inside CARTA), sent with every request
 * @property {() => boolean} [labels] whether the selection has a mask: its labels then come
 *   with every brick
 * @property {(text: string) => void} [say] a message for the user
 * @property {(text: string) => void} [note] a passing status (the exact pass's progress)
 * @property {(record: StreamRecord) => void} [onStream] a stream ended
 * @property {(bytes: number, index: number, count: number) => void} [onBrick] a brick arrived
 * @property {(state: LoaderState) => void} [onState] the state changed
 * @property {(cube: BigFileDimensions) => void} [onExact] the exact statistics and levels
 *   replaced the estimates (in `cube`)
 * @property {() => void} [onFirstLevel] the coarsest level is shown: the first frame (and the
 *   first still after the pause); also once the exact coarsest level replaced the estimate's
 * @property {(error: unknown) => void} [failed] a background step failed
 * @property {number} [finerLevelSeconds] the budget's horizon (default 2 s)
 * @property {number} [maxFinerVoxels] the most voxels one finer level may have (default 2²⁴)
 * @property {number[]} [accuracySigmas] the codec's tolerances tried, finest first (σ)
 * @property {"zfp" | "sz3"} [codecKind] the codec asked for: "zfp" always, or (the default) SZ3
 *   where the host lists it in `codecs`
 */

const voxels = (/** @type {number[]} */ d) => d[0] * d[1] * d[2];

export class LevelLoader {
  /** @param {LoaderOptions} options */
  constructor(options) {
    /** @private */ this.options = options;
    /** @type {LoaderState} */ this.state = "idle";
    /** @type {BigFileDimensions | null} */ this.cube = null;
    /** The finest whole level streamed (what a crop falls back to). @type {ProxyLevel | null} */
    this.whole = null;
    /** The level shown. @type {ProxyLevel | null} */ this.shown = null;
    /** @private */ this.measured = { bytes: 0, seconds: 0, voxels: 0 };
    /** @private */ this.approximateShown = false;
    /** @private */ this.refines = 0;
    /** @private */ this.controller = new AbortController();
    /** @private */ this.finerLevelSeconds = options.finerLevelSeconds ?? 2;
    /** @private */ this.maxFinerVoxels = options.maxFinerVoxels ?? 1 << 24;
    /** @private */ this.sigmas = options.accuracySigmas ?? [0.25, 0.5, 1];
  }

  /**
   * @private
   * @param {LoaderState} state
   */
  enter(state) {
    if (this.state === state) return;
    this.state = state;
    this.options.onState?.(state);
  }

  /** The file id sent with every request from now on (undefined: the session's selected file). */
  setFileId(/** @type {number | undefined} */ fileId) {
    this.options = { ...this.options, fileId };
  }

  /**
   * Gives up what was loading (another cube is being selected): its streams are cancelled.
   * @returns {AbortSignal} aborted when the next `begin` comes
   */
  begin() {
    this.controller.abort();
    this.controller = new AbortController();
    this.enter("idle");
    return this.controller.signal;
  }

  /**
   * Loads `cube` (a BigFileDimensions just selected): the coarsest level, then a finer whole
   * one within the budget; resolves once those are shown, with the exact pass (a big cube)
   * awaited in the background.
   * @param {BigFileDimensions} cube
   * @param {AbortSignal} signal from `begin`
   */
  async load(cube, signal) {
    this.cube = cube;
    this.whole = null;
    this.shown = null;
    this.approximateShown = false;
    Object.assign(this.measured, { bytes: 0, seconds: 0, voxels: 0 });
    const coarsest = cube.levels[cube.levels.length - 1];
    this.enter("coarsest");
    await this.stream(coarsest, null, this.sigmas[0], signal);
    if (signal.aborted) return;
    this.options.onFirstLevel?.();
    if (!cube.statistics.estimated) await this.streamFiner(signal);
    if (signal.aborted) return;
    if (cube.statistics.estimated) {
      this.enter("awaiting-exact");
      this.awaitExact(cube, signal).catch((error) => this.options.failed?.(error));
    } else {
      this.enter("ready");
    }
  }

  /**
   * The budget: payload bytes the streams so far say arrive in `finerLevelSeconds`, and the
   * bytes per voxel they took at the first accuracy; each doubling of the codec's tolerance
   * saves about one bit per voxel (ZFP's fixed-accuracy mode drops one bit plane per doubling).
   * The finest of `levels` whose `region` fits it and the texture limit, with the finest
   * accuracy that makes it fit, or null.
   * @private
   * @param {Level[]} levels finest first
   * @param {(level: Level) => [number, number, number]} region the voxels a level would send
   */
  withinBudget(levels, region) {
    const { bytes, seconds, voxels: streamed } = this.measured;
    if (seconds <= 0 || streamed <= 0) return null;
    const budgetBytes = (this.finerLevelSeconds * bytes) / seconds;
    const bytesPerVoxel = bytes / streamed;
    const renderer = this.options.renderer;
    for (const level of levels) {
      const dims = region(level);
      if (voxels(dims) > this.maxFinerVoxels) continue;
      if (!renderer.fits(dims)) {
        this.options.say?.(`level ${level.xy}×${level.xy}×${level.z} (${dims.join("×")}) exceeds this device's 3-D texture limit (${renderer.maxTextureSize}); showing a coarser one`);
        continue;
      }
      for (const sigmas of this.sigmas) {
        const perVoxel = Math.max(bytesPerVoxel / 8, bytesPerVoxel - Math.log2(sigmas / this.sigmas[0]) / 8);
        if (voxels(dims) * perVoxel <= budgetBytes) return { level, accuracySigma: sigmas };
      }
    }
    return null;
  }

  /**
   * The finest whole level within the budget, if finer than the coarsest.
   * @private
   * @param {AbortSignal} signal
   */
  async streamFiner(signal) {
    const cube = this.cube;
    if (!cube) return;
    const coarsest = cube.levels[cube.levels.length - 1];
    const finer = this.withinBudget(cube.levels.filter((l) => voxels(l.dimensions) > voxels(coarsest.dimensions)), (l) => l.dimensions);
    if (!finer) return;
    this.enter("finer");
    await this.stream(finer.level, null, finer.accuracySigma, signal);
  }

  /**
   * A big cube is described with estimated statistics and an approximate coarsest level while
   * the host reads the whole file once: ask how far it is every second, and when it is done
   * take the exact statistics and levels, stream the coarsest level again if the approximate
   * one is shown, then the finer level and the crop's.
   * @private
   * @param {BigFileDimensions} opened
   * @param {AbortSignal} signal
   */
  async awaitExact(opened, signal) {
    const e = opened.statistics.estimated;
    if (!e) return;
    const error = e.noise_sigma_relative_error === null ? "" : ` (σ ±${(100 * e.noise_sigma_relative_error).toFixed(1)} %)`;
    this.options.say?.(`statistics estimated from ${e.planes} of ${e.of_planes} planes${error}; the host is reading the whole file for the exact ones`);
    for (;;) {
      await new Promise((resolve) => setTimeout(resolve, 1000));
      if (signal.aborted || this.cube !== opened) return;
      const status = await this.options.client().fileStatus(this.options.fileId);
      if (signal.aborted || this.cube !== opened) return;
      if (status.error) {
        // Finer levels are exact reads of the file whatever became of the pass: no longer held.
        this.enter("ready");
        this.options.say?.(`the exact statistics failed: ${status.error}; the estimates stay`);
        return;
      }
      if (!status.exact) {
        this.options.note?.(`statistics estimated; the host has read ${(100 * status.progress).toFixed(0)} % for the exact ones`);
        continue;
      }
      opened.statistics = status.statistics;
      opened.levels = status.levels;
      this.options.onExact?.(opened);
      const coarsest = opened.levels[opened.levels.length - 1];
      const whole = this.whole;
      if (whole && whole.xy === coarsest.xy && whole.z === coarsest.z && this.approximateShown) {
        this.enter("coarsest");
        await this.stream(coarsest, null, this.sigmas[0], signal);
        if (signal.aborted) return;
      }
      this.options.onFirstLevel?.();
      await this.streamFiner(signal);
      if (signal.aborted) return;
      this.enter("ready");
      await this.refine();
      return;
    }
  }

  /** Whether a part of a level holds every voxel the crop's samples read (one voxel of margin). */
  static covers(/** @type {ProxyLevel} */ proxy, /** @type {number[]} */ crop) {
    if (!proxy.origin || !proxy.levelDimensions) return true;
    const factors = [proxy.xy, proxy.xy, proxy.z];
    return [0, 1, 2].every((i) => {
      const low = Math.max(0, Math.floor(crop[2 * i] / factors[i]) - 1);
      const high = Math.min(/** @type {number[]} */ (proxy.levelDimensions)[i], Math.ceil(crop[2 * i + 1] / factors[i]) + 1);
      const origin = /** @type {number[]} */ (proxy.origin)[i];
      return low >= origin && high <= origin + proxy.dimensions[i];
    });
  }

  /**
   * After a pause (the crop may have changed): a finer level of just the crop if it fits the
   * budget now; back to the whole level when the crop outgrew the part shown. Does nothing
   * while the coarsest or a finer whole level streams, or a big cube's exact pass is awaited
   * (it refines when that is done).
   */
  async refine() {
    const cube = this.cube;
    if (!cube || !this.whole || (this.state !== "ready" && this.state !== "refining")) return;
    const crop = this.options.crop();
    const shown = this.shown;
    if (shown && !LevelLoader.covers(shown, crop)) {
      const whole = this.whole;
      this.show(whole, { level: /** @type {Level} */ (cube.levels.find((l) => l.xy === whole.xy && l.z === whole.z)), whole: true, approximate: false, fallback: true });
    }
    const current = /** @type {ProxyLevel} */ (this.shown);
    const dims = cube.dimensions;
    /** The level voxels, brick-aligned, that the crop (with a voxel of margin) touches. */
    const region = (/** @type {Level} */ level) => {
      const factors = [level.xy, level.xy, level.z];
      return /** @type {[number, number, number]} */ ([0, 1, 2].map((i) => {
        const low = Math.max(0, Math.floor(crop[2 * i] / factors[i]) - 1);
        const high = Math.min(level.dimensions[i], Math.ceil(crop[2 * i + 1] / factors[i]) + 1);
        return Math.min(level.dimensions[i], Math.ceil(high / 64) * 64) - Math.floor(low / 64) * 64;
      }));
    };
    const finer = cube.levels.filter((l) => l.xy * l.xy * l.z < current.xy * current.xy * current.z);
    if (finer.length === 0) return;
    const choice = this.withinBudget(finer, region);
    if (!choice) return;
    const level = choice.level;
    const factors = [level.xy, level.xy, level.z];
    const margin = /** @type {Crop} */ ([0, 1, 2].flatMap((i) => [
      Math.max(0, crop[2 * i] - factors[i]), Math.min(dims[i], crop[2 * i + 1] + factors[i]),
    ]));
    this.refines++;
    this.enter("refining");
    const signal = this.controller.signal;
    try {
      await this.stream(level, margin, choice.accuracySigma, signal);
    } finally {
      this.refines--;
      if (this.refines === 0 && this.state === "refining" && !signal.aborted) this.enter("ready");
    }
  }

  /**
   * @private
   * @param {ProxyLevel} proxy
   * @param {LevelShown} shown
   */
  show(proxy, shown) {
    this.shown = proxy;
    if (shown.whole) this.whole = proxy;
    this.options.onLevel(proxy, shown);
  }

  /**
   * Streams one level (or the part of it a crop touches) and shows it.
   * @private
   * @param {Level} level
   * @param {Crop | null} crop full-resolution voxels
   * @param {number} accuracySigma
   * @param {AbortSignal} signal
   */
  async stream(level, crop, accuracySigma, signal) {
    const cube = this.cube;
    if (!cube) return;
    const started = performance.now();
    /** @type {import("./client.js").VolumeBrick[]} */
    const bricks = [];
    let bytes = 0;
    // SZ3 where the host offers it: a third to a tenth of ZFP's bytes at the same bound on
    // noise-dominated cubes (docs/benchmarks.md); the budget learns its bytes per voxel from
    // what arrives, so it needs no figure of its own.
    const sz3 = cube.codecs?.some((c) => c.kind === "sz3" && c.modes.includes("accuracy_sigma"));
    const codec = (cube.statistics.noise_sigma ?? 0) > 0
      ? { ...(sz3 && this.options.codecKind !== "zfp" ? { kind: /** @type {const} */ ("sz3") } : {}), mode: "accuracy_sigma", value: accuracySigma }
      : undefined;
    const request = {
      level: { xy: level.xy, z: level.z },
      ...(crop ? { crop } : {}),
      ...(codec ? { codec } : {}),
      ...(this.options.fileId !== undefined ? { file_id: this.options.fileId } : {}),
      ...(this.options.labels?.() ? { labels: true } : {}),
    };
    for await (const brick of this.options.client().streamVolume(request, { signal })) {
      bricks.push(brick);
      bytes += brick.bytes;
      this.options.onBrick?.(brick.bytes, brick.index, brick.count);
    }
    if (signal.aborted || bricks.length === 0) return;
    const seconds = (performance.now() - started) / 1000;
    // The part of the level the bricks cover (all of it without a crop).
    const low = [0, 1, 2].map((i) => Math.min(...bricks.map((b) => b.origin[i])));
    const high = [0, 1, 2].map((i) => Math.max(...bricks.map((b) => b.origin[i] + b.dimensions[i])));
    const dimensions = /** @type {[number, number, number]} */ (high.map((h, i) => h - low[i]));
    const values = new Float32Array(voxels(dimensions)).fill(NaN);
    const whole = dimensions.every((d, i) => d === level.dimensions[i]);
    /** @type {ProxyLevel} */
    const proxy = whole
      ? { xy: level.xy, z: level.z, dimensions, values }
      : { xy: level.xy, z: level.z, dimensions, values, origin: /** @type {[number, number, number]} */ (low), levelDimensions: level.dimensions };
    if (bricks.every((b) => b.labels)) proxy.labels = new Uint32Array(voxels(dimensions));
    for (const brick of bricks) placeBrick(proxy, brick);
    Object.assign(this.measured, {
      bytes: this.measured.bytes + bytes,
      seconds: this.measured.seconds + seconds,
      voxels: this.measured.voxels + voxels(dimensions),
    });
    const approximate = bricks.some((b) => b.approximate);
    if (whole) this.approximateShown = approximate;
    this.options.onStream?.({ level: `${level.xy}×${level.xy}×${level.z}`, crop, kind: codec?.kind ?? "zfp", accuracySigma: codec ? accuracySigma : null, bytes, seconds, approximate });
    this.show(proxy, { level, whole, approximate, fallback: false });
  }
}
