// @ts-check
/**
 * The slice panel: a plane through the full-resolution cube beside the 3-D view (the server's
 * `Slice`: an XY plane is a channel, XZ is RA–velocity, YZ velocity–Dec, the last two
 * position–velocity diagrams), drawn in the view's colour map and limits, with its world axes
 * labelled from the reply, the value and voxel under the pointer, and a spaxel's spectrum (the
 * server's `Spectrum`) plotted when the slice is clicked (a box dragged on it: the box's mean
 * spectrum; a click in the 3-D view: the spaxel it shows), the channel shown marked, and the
 * plane outlined over the 3-D view. It owns its
 * canvases' drawing and its state; the page gives it the client, the elements and the transfer
 * function. No module-level state.
 * @module
 */

import { formatDec, formatRa } from "./axes.js";

/** @typedef {"XY" | "XZ" | "YZ" | "PV"} Orientation PV: a position–velocity cut at `angle` */

/**
 * @typedef {object} SliceState
 * @property {Orientation} orientation
 * @property {number} position the stepped axis's voxel (z for XY, y for XZ, x for YZ; for PV
 *   the cut's offset from the cube's centre across it, in voxels)
 * @property {number} angle a PV cut's direction on the sky, degrees from +x towards +y
 * @property {Record<string, any> | null} header the last Slice reply's header
 * @property {Float32Array | null} values its values, row-major from the top row
 * @property {{x: number, y: number, values: (number | null)[], world: (number | null)[], unit: string, axis: any, first: number, mark: number | null} | null} spectrum
 *   `mark`: the channel marked (the XY slice's, or the picked point's)
 * @property {{value: number, voxel: number[]} | null} hovered
 * @property {number} drawn slices drawn so far
 * @property {string[]} ticks the axes' ranges, in words
 * @property {{edge: "u" | "v", axis: number, pixel: number, value: number, text: string, at: number}[]} axisTicks
 *   the ticks drawn: along the bottom (`u`) or left (`v`), at a slice pixel, the WCS axis
 *   labelled and its world value there (the reply's), its label and where on the canvas
 * @property {{x: number, y: number}[]} outline the plane's corners where the 3-D view drew them
 * @property {number[] | null} picked the voxel a click in the 3-D view picked
 * @property {number[] | null} box the last box drawn on the slice: `[x0, x1, y0, y1, z0, z1]`
 * @property {(number | null)[] | null} hoveredWorld the world coordinates under the pointer
 */

/**
 * The ray through pixel (`column`, `row`) of a frame of `view` (an Image request), as the
 * renderers cast it: origin and unit direction, with the view direction `forward`.
 * @param {any} view @param {number} column @param {number} row
 */
export function rayThrough(view, column, row) {
  const camera = view.camera;
  const unit = (/** @type {number[]} */ v) => { const n = Math.hypot(...v); return v.map((c) => c / n); };
  const forward = unit(camera.focal_point.map((/** @type {number} */ v, /** @type {number} */ i) => v - camera.position[i]));
  const along = camera.view_up.reduce((/** @type {number} */ sum, /** @type {number} */ v, /** @type {number} */ i) => sum + v * forward[i], 0);
  const up = unit(camera.view_up.map((/** @type {number} */ v, /** @type {number} */ i) => v - along * forward[i]));
  const right = [forward[1] * up[2] - forward[2] * up[1], forward[2] * up[0] - forward[0] * up[2], forward[0] * up[1] - forward[1] * up[0]];
  const ndcX = (2 * (column + 0.5)) / view.width - 1;
  const ndcY = 1 - (2 * (row + 0.5)) / view.height;
  const aspect = view.width / view.height;
  const across = [0, 1, 2].map((k) => ndcY * up[k] + ndcX * aspect * right[k]);
  if (camera.parallel) {
    return { origin: camera.position.map((/** @type {number} */ v, /** @type {number} */ k) => v + (camera.parallel_scale ?? 1) * across[k]), direction: forward, forward };
  }
  const halfTan = Math.tan(((camera.view_angle ?? 30) * Math.PI) / 360);
  return { origin: camera.position, direction: unit(forward.map((v, k) => v + halfTan * across[k])), forward };
}

/**
 * The colour of `value` in a transfer function's colour points (`[v, r, g, b]`, sorted),
 * clamped at the ends as the renderer does.
 * @param {number[][]} points @param {number} value @returns {number[]}
 */
export function colourOf(points, value) {
  if (value <= points[0][0]) return points[0].slice(1);
  for (let i = 1; i < points.length; i++) {
    const [v0, ...c0] = points[i - 1];
    const [v1, ...c1] = points[i];
    if (value <= v1) {
      const t = v1 > v0 ? (value - v0) / (v1 - v0) : 1;
      return c0.map((c, k) => c + t * (c1[k] - c));
    }
  }
  return points[points.length - 1].slice(1);
}

/**
 * The plane of `orientation` at `position` through a cube of `dimensions`, a pixel a voxel.
 * @param {Orientation} orientation @param {number} position @param {number[]} dimensions
 */
export function planeOf(orientation, position, dimensions, angle = 0) {
  const [nx, ny, nz] = dimensions;
  switch (orientation) {
    case "XY": return { origin: [0, 0, position], u: [1, 0, 0], v: [0, 1, 0], width: nx, height: ny };
    case "XZ": return { origin: [0, position, 0], u: [1, 0, 0], v: [0, 0, 1], width: nx, height: nz };
    case "YZ": return { origin: [position, 0, 0], u: [0, 1, 0], v: [0, 0, 1], width: ny, height: nz };
    default: {
      // A cut through the sky along `angle`, a voxel a pixel, across the whole image: every
      // channel below it (the spectral axis down the plane), offset `position` across it.
      const [c, s] = [Math.cos((angle * Math.PI) / 180), Math.sin((angle * Math.PI) / 180)];
      const [cx, cy] = [(nx - 1) / 2 + position * -s, (ny - 1) / 2 + position * c];
      const width = Math.max(2, Math.ceil(Math.hypot(nx, ny)));
      const half = (width - 1) / 2;
      return { origin: [cx - half * c, cy - half * s, 0], u: [c, s, 0], v: [0, 0, 1], width, height: nz };
    }
  }
}

/**
 * A world value as a label on its axis: RA and Dec sexagesimal, a velocity in km/s, a
 * frequency in GHz, anything else with its unit.
 * @param {{name: string, unit: string, voxel?: string | null}} axis @param {number} value @param {number} step the axis's spacing, for the precision
 * @param {{unit: string, convert: (world: number) => number} | null} [spectral] the page's
 *   choice for the spectral axis (`spectralChoices` in axes.js: velocity, frequency …)
 */
export function worldLabel(axis, value, step, spectral = null) {
  if (spectral && axis.voxel === "z") return `${spectral.convert(value).toPrecision(5)} ${spectral.unit}`;
  if (/^RA/.test(axis.name)) return formatRa(value, step);
  if (/^DEC/.test(axis.name)) return formatDec(value, step);
  if (/^(VRAD|VOPT|VELO|FELO)/.test(axis.name) && axis.unit === "m/s") return `${(value / 1e3).toPrecision(5)} km/s`;
  if (/^FREQ/.test(axis.name) && axis.unit === "Hz") return `${(value / 1e9).toPrecision(7)} GHz`;
  return `${label(value)} ${axis.unit}`;
}

/** A value for a label: three significant digits, exponent form when far from 1. */
export const valueLabel = (/** @type {number} */ v) => (v !== 0 && (Math.abs(v) < 1e-2 || Math.abs(v) >= 1e4) ? v.toExponential(2) : v.toPrecision(3));
const label = valueLabel;

export class SlicePanel {
  /**
   * @param {{slice: HTMLCanvasElement, spectrum: HTMLCanvasElement, readout: HTMLElement}} elements
   * @param {{client: {slice: Function, spectrum: Function, coordinates?: Function}, transfer: () => {colors: number[][]}, onError?: (error: unknown) => void, onShown?: () => void, spectral?: () => ({unit: string, convert: (world: number) => number} | null)}} options
   *   `onShown` runs once a new plane is shown: the page redraws the 3-D view's outline of it;
   *   `spectral` is how the page shows the spectral axis (the axes' choice), for labels
   */
  constructor(elements, options) {
    /** @private */ this.elements = elements;
    /** @private */ this.options = options;
    /** @private @type {number[] | null} */ this.dimensions = null;
    /** @private @type {{file?: string, fileId?: number}} */ this.source = {};
    /** @private */ this.generation = 0;
    /** @type {SliceState} */
    this.state = { axisTicks: [], orientation: "XY", position: 0, angle: 0, header: null, values: null, spectrum: null, hovered: null, drawn: 0, ticks: [], outline: [], picked: null, box: null, hoveredWorld: null };
    /** @private @type {{offsetX: number, offsetY: number} | null} */ this.pressed = null;
    /** The slice a pixel a value, before it is scaled onto the panel (for tests). */
    this.imageCanvas = document.createElement("canvas");
    /** @private */ this.hovers = 0;
    /** @private */ this.listeners = [
      /** @type {[string, (event: any) => void]} */ (["pointermove", (event) => this.hover(event)]),
      /** @type {[string, (event: any) => void]} */ (["pointerdown", (event) => { this.pressed = { offsetX: event.offsetX, offsetY: event.offsetY }; }]),
      /** @type {[string, (event: any) => void]} */ (["pointerup", (event) => this.released(event)]),
    ];
    for (const [name, listener] of this.listeners) elements.slice.addEventListener(name, listener);
  }

  /**
   * The cube the panel slices: its full-resolution dimensions and how requests name it.
   * @param {number[]} dimensions @param {{file?: string, fileId?: number}} source
   */
  setCube(dimensions, source) {
    this.dimensions = dimensions;
    this.source = source;
    this.state.header = null;
    this.state.values = null;
    this.state.spectrum = null;
  }

  /**
   * Shows the plane of `orientation` at `position` (clamped to the cube), replacing the one
   * shown; a reply that arrives after a newer request is dropped.
   * @param {Orientation} orientation @param {number} position
   */
  async show(orientation, position, angle = this.state.angle) {
    if (!this.dimensions) return;
    const [nx, ny] = this.dimensions;
    const clamped = orientation === "PV"
      ? Math.max(-Math.hypot(nx, ny) / 2, Math.min(Math.hypot(nx, ny) / 2, Math.round(position)))
      : Math.max(0, Math.min(this.dimensions[{ XY: 2, XZ: 1, YZ: 0 }[orientation]] - 1, Math.round(position)));
    this.state.orientation = orientation;
    this.state.position = clamped;
    this.state.angle = ((angle % 360) + 360) % 360;
    const generation = ++this.generation;
    try {
      const plane = planeOf(orientation, clamped, this.dimensions, this.state.angle);
      const { header, values } = await this.options.client.slice({ ...plane, ...this.source });
      if (generation !== this.generation) return;
      this.state.header = header;
      this.state.values = values;
      this.draw();
      this.options.onShown?.();
    } catch (error) {
      if (generation === this.generation) this.options.onError?.(error);
    }
  }

  /** Draws the slice shown again (the transfer function changed). */
  draw() {
    const { header, values } = this.state;
    if (!header || !values) return;
    // The plane a pixel a value, then scaled into the plot area beside its axes.
    const image = this.imageCanvas;
    image.width = header.width;
    image.height = header.height;
    const raw = /** @type {CanvasRenderingContext2D} */ (image.getContext("2d"));
    const pixels = raw.createImageData(header.width, header.height);
    const colors = this.options.transfer().colors;
    for (let i = 0; i < values.length; i++) {
      const v = values[i];
      // Rows from the top in the reply; drawn with v upwards, as the 3-D view's axes run.
      const row = header.height - 1 - Math.floor(i / header.width);
      const at = 4 * (row * header.width + (i % header.width));
      const [r, g, b] = Number.isFinite(v) ? colourOf(colors, v).map((c) => Math.round(Math.min(1, Math.max(0, c)) * 255)) : [16, 19, 26];
      pixels.data.set([r, g, b, 255], at);
    }
    raw.putImageData(pixels, 0, 0);
    const canvas = this.elements.slice;
    const context = /** @type {CanvasRenderingContext2D} */ (canvas.getContext("2d"));
    const area = this.area();
    context.fillStyle = "#10131a";
    context.fillRect(0, 0, canvas.width, canvas.height);
    context.imageSmoothingEnabled = false;
    context.drawImage(image, area.x, area.y, area.width, area.height);
    this.state.ticks = this.axisLabels();
    this.drawTicks(context, area);
    this.state.drawn++;
  }

  /** Where the slice is drawn on its canvas, the rest its axes' margins. */
  area() {
    const canvas = this.elements.slice;
    return { x: 84, y: 8, width: canvas.width - 92, height: canvas.height - 38 };
  }

  /** @private The page's choice for the spectral axis, if it gave one. */
  spectral() {
    return this.options.spectral?.() ?? null;
  }

  /**
   * Ticks along the slice's bottom (its top row's world coordinates, the reply's `along_u`) and
   * left (`along_v`), five each, labelled in the axis that varies along each.
   * @private @param {CanvasRenderingContext2D} context @param {{x: number, y: number, width: number, height: number}} area
   */
  drawTicks(context, area) {
    const header = this.state.header;
    const world = header?.world;
    /** @type {{edge: "u" | "v", axis: number, pixel: number, value: number, text: string, at: number}[]} */
    const ticks = [];
    if (world) {
      for (const edge of /** @type {const} */ (["u", "v"])) {
        const points = edge === "u" ? world.along_u : world.along_v;
        const where = edge === "u" ? world.along_u_pixels : world.along_v_pixels;
        const first = points[0], last = points[points.length - 1];
        if (!first || !last) continue;
        let axis = 0;
        for (let k = 1; k < first.length; k++) if (Math.abs(last[k] - first[k]) > Math.abs(last[axis] - first[axis])) axis = k;
        if (edge === "u" && /^DEC/.test(world.axes[axis].name) && /^RA/.test(world.axes[axis - 1]?.name ?? "")) {
          // Across the sky both change; RA's arc is the longer unless the cut runs north.
          const ra = Math.abs(last[axis - 1] - first[axis - 1]) * Math.cos((first[axis] * Math.PI) / 180);
          if (ra > Math.abs(last[axis] - first[axis])) axis -= 1;
        }
        const step = Math.abs(last[axis] - first[axis]) / Math.max(1, where[where.length - 1] - where[0]);
        const count = Math.min(5, points.length);
        for (let n = 0; n < count; n++) {
          const index = Math.round((n * (points.length - 1)) / Math.max(1, count - 1));
          const point = points[index];
          if (!point) continue;
          const pixel = where[index];
          const size = edge === "u" ? header.width : header.height;
          const at = edge === "u" ? area.x + ((pixel + 0.5) / size) * area.width : area.y + area.height - ((pixel + 0.5) / size) * area.height;
          ticks.push({ edge, axis, pixel, value: point[axis], text: worldLabel(world.axes[axis], point[axis], step * 4, this.spectral()), at });
        }
      }
    }
    context.strokeStyle = "#c9d1e0";
    context.fillStyle = "#c9d1e0";
    context.font = "10px sans-serif";
    for (const tick of ticks) {
      context.beginPath();
      if (tick.edge === "u") {
        context.moveTo(tick.at, area.y + area.height);
        context.lineTo(tick.at, area.y + area.height + 4);
        context.stroke();
        context.textAlign = "center";
        context.fillText(tick.text, tick.at, area.y + area.height + 15);
      } else {
        context.moveTo(area.x - 4, tick.at);
        context.lineTo(area.x, tick.at);
        context.stroke();
        context.textAlign = "right";
        context.fillText(tick.text, area.x - 6, tick.at + 3);
      }
    }
    context.textAlign = "start";
    this.state.axisTicks = ticks;
  }

  /**
   * The labels of the slice's axes, from the reply's world coordinates: the first and last of
   * the top edge and the left edge, in each's varying axis, with its unit.
   * @private @returns {string[]}
   */
  axisLabels() {
    const world = this.state.header?.world;
    if (!world) return [];
    const varying = (/** @type {(number[] | null)[]} */ points) => {
      const first = points[0], last = points[points.length - 1];
      if (!first || !last) return null;
      let best = 0;
      const spread = (/** @type {number} */ k) => Math.abs(last[k] - first[k]) * (/^RA/.test(world.axes[k].name) ? Math.cos((first[k + 1] ?? 0) * Math.PI / 180) : 1);
      for (let k = 1; k < first.length; k++) if (spread(k) > spread(best)) best = k;
      const axis = world.axes[best];
      const step = Math.abs(last[best] - first[best]) / Math.max(1, points.length - 1);
      return `${axis.name} ${worldLabel(axis, first[best], step, this.spectral())} … ${worldLabel(axis, last[best], step, this.spectral())}`;
    };
    const labels = [varying(world.along_u), varying(world.along_v)].filter((text) => text !== null);
    this.elements.readout.title = labels.join("; ");
    return /** @type {string[]} */ (labels);
  }

  /**
   * The voxel shown at a pointer position over the slice's canvas.
   * @param {{offsetX: number, offsetY: number}} event @returns {{i: number, j: number, voxel: number[]} | null}
   */
  voxelAt(event) {
    const header = this.state.header;
    if (!header) return null;
    const canvas = this.elements.slice;
    // Pointer positions in CSS pixels, the plot area in the canvas's.
    const scale = canvas.width / (canvas.clientWidth || canvas.width);
    const area = this.area();
    const [x, y] = [event.offsetX * scale, event.offsetY * scale];
    const i = Math.floor(((x - area.x) / area.width) * header.width);
    const j = Math.floor(((area.y + area.height - y) / area.height) * header.height);
    if (i < 0 || j < 0 || i >= header.width || j >= header.height) return null;
    const voxel = [0, 1, 2].map((k) => header.origin[k] + i * header.u[k] + j * header.v[k]);
    return { i, j, voxel };
  }

  /** @private @param {{offsetX: number, offsetY: number}} event */
  hover(event) {
    const at = this.voxelAt(event);
    if (!at || !this.state.values || !this.state.header) return;
    const value = this.state.values[at.j * this.state.header.width + at.i];
    this.state.hovered = { value, voxel: at.voxel };
    const text = `voxel (${at.voxel.join(", ")}): ${Number.isFinite(value) ? label(value) : "blank"}`;
    this.elements.readout.textContent = text;
    // The world coordinates under the pointer, the server's conversion; the latest hover wins.
    const hover = ++this.hovers;
    const coordinates = /** @type {any} */ (this.options.client).coordinates;
    if (!coordinates) return;
    coordinates({ pixels: [at.voxel], ...this.source }).then((/** @type {any} */ reply) => {
      if (hover !== this.hovers) return;
      const world = reply.world?.[0] ?? null;
      this.state.hoveredWorld = world;
      if (world) {
        const names = reply.axes.map((/** @type {any} */ axis, /** @type {number} */ k) => `${axis.name} ${worldLabel(axis, world[k], 1e-4, this.spectral())}`);
        this.elements.readout.textContent = `${text} · ${names.join(", ")}`;
      }
    }, () => {});
  }

  /**
   * A press and release on the slice: a click (the pointer still) plots that spaxel's
   * spectrum; a drag draws a box whose region's mean spectrum is plotted.
   * @private @param {{offsetX: number, offsetY: number}} event
   */
  released(event) {
    // A shift-drag turns a PV cut (the page's), it draws no box.
    if (/** @type {any} */ (event).shiftKey) {
      this.pressed = null;
      return;
    }
    const from = this.pressed && this.voxelAt(this.pressed);
    const to = this.voxelAt(event);
    this.pressed = null;
    if (!from || !to) return;
    const fail = (/** @type {unknown} */ error) => this.options.onError?.(error);
    if (from.i === to.i && from.j === to.j) {
      this.spectrumAt(to.voxel[0], to.voxel[1]).catch(fail);
      return;
    }
    const [x0, x1] = [Math.min(from.voxel[0], to.voxel[0]), Math.max(from.voxel[0], to.voxel[0]) + 1];
    const [y0, y1] = [Math.min(from.voxel[1], to.voxel[1]), Math.max(from.voxel[1], to.voxel[1]) + 1];
    const [z0, z1] = [Math.min(from.voxel[2], to.voxel[2]), Math.max(from.voxel[2], to.voxel[2]) + 1];
    this.boxSpectrum([x0, x1, y0, y1, z0, z1]).catch(fail);
  }

  /**
   * Plots the mean spectrum of the box `[x0, x1, y0, y1, z0, z1]` (half-open): its spaxels over
   * its channels, or every channel for an XY slice's box (one channel thick).
   * @param {number[]} box
   */
  async boxSpectrum(box) {
    const [x0, x1, y0, y1, z0, z1] = box;
    this.state.box = box;
    /** @type {Record<string, unknown>} */
    const asked = { region: { box: [x0, x1, y0, y1] }, statistic: "mean", ...this.source };
    if (this.state.orientation !== "XY") asked.channels = [z0, z1];
    const reply = await this.options.client.spectrum(asked);
    const first = reply.channels?.[0] ?? 0;
    this.state.spectrum = { x: (x0 + x1 - 1) / 2, y: (y0 + y1 - 1) / 2, values: reply.values, world: reply.world, unit: reply.unit, axis: reply.spectral_axis, first, mark: this.state.orientation === "XY" ? this.state.position : null };
    this.plot();
    return reply;
  }

  /**
   * Picks the point the 3-D view shows at pixel (`column`, `row`) of `view`, `depth` along the
   * view direction (the still's depth image, or the proxy's own march), and plots the spectrum
   * of its spaxel. Nothing when the pixel shows no emission (an infinite depth).
   * @param {any} view @param {number} column @param {number} row @param {number} depth
   */
  async pick(view, column, row, depth) {
    if (!Number.isFinite(depth) || !this.dimensions) return null;
    const { origin, direction, forward } = rayThrough(view, column, row);
    const t = depth / direction.reduce((sum, v, k) => sum + v * forward[k], 0);
    const spacing = view.spacing ?? [1, 1, 1];
    const voxel = [0, 1, 2].map((k) => (origin[k] + t * direction[k]) / spacing[k]);
    this.state.picked = voxel;
    const [x, y] = [0, 1].map((k) => Math.max(0, Math.min(/** @type {number[]} */ (this.dimensions)[k] - 1, Math.round(voxel[k]))));
    const reply = await this.spectrumAt(x, y);
    if (this.state.spectrum) this.state.spectrum.mark = Math.round(voxel[2]);
    this.plot();
    return reply;
  }

  /**
   * Outlines the slice's plane over the 3-D view: its four corners projected by `project` (the
   * view's projector, world → frame pixels) into `context`.
   * @param {CanvasRenderingContext2D} context @param {any} view @param {(p: number[]) => {x: number, y: number, depth: number}} project
   */
  outline(context, view, project) {
    const header = this.state.header;
    if (!header) {
      this.state.outline = [];
      return;
    }
    const spacing = view.spacing ?? [1, 1, 1];
    const corner = (/** @type {number} */ i, /** @type {number} */ j) => project([0, 1, 2].map((k) => (header.origin[k] + i * header.u[k] + j * header.v[k]) * spacing[k]));
    const corners = [corner(0, 0), corner(header.width - 1, 0), corner(header.width - 1, header.height - 1), corner(0, header.height - 1)];
    this.state.outline = corners.map(({ x, y }) => ({ x, y }));
    if (corners.some((p) => p.depth <= 0)) return;
    context.save();
    context.strokeStyle = "rgba(143, 182, 255, 0.9)";
    context.setLineDash([6, 4]);
    context.lineWidth = 1.5;
    context.beginPath();
    corners.forEach((p, k) => (k === 0 ? context.moveTo(p.x, p.y) : context.lineTo(p.x, p.y)));
    context.closePath();
    context.stroke();
    context.restore();
  }

  /**
   * Plots the spectrum of spaxel (`x`, `y`), the channel of an XY slice marked.
   * @param {number} x @param {number} y
   */
  async spectrumAt(x, y) {
    const reply = await this.options.client.spectrum({ x, y, ...this.source });
    this.state.spectrum = { x, y, values: reply.values, world: reply.world, unit: reply.unit, axis: reply.spectral_axis, first: 0, mark: this.state.orientation === "XY" ? this.state.position : null };
    this.plot();
    return reply;
  }

  /** @private */
  plot() {
    const spectrum = this.state.spectrum;
    if (!spectrum) return;
    const canvas = this.elements.spectrum;
    const context = /** @type {CanvasRenderingContext2D} */ (canvas.getContext("2d"));
    const { width, height } = canvas;
    context.fillStyle = "#10131a";
    context.fillRect(0, 0, width, height);
    const finite = /** @type {number[]} */ (spectrum.values.filter((v) => v !== null));
    if (finite.length === 0) return;
    const [low, high] = [Math.min(...finite), Math.max(...finite)];
    const n = spectrum.values.length;
    const xOf = (/** @type {number} */ z) => 40 + ((width - 50) * z) / Math.max(1, n - 1);
    const yOf = (/** @type {number} */ v) => height - 20 - ((height - 30) * (v - low)) / (high - low || 1);
    context.strokeStyle = "#e8b04a";
    context.beginPath();
    let drawing = false;
    spectrum.values.forEach((v, z) => {
      if (v === null) { drawing = false; return; }
      if (drawing) context.lineTo(xOf(z), yOf(v)); else context.moveTo(xOf(z), yOf(v));
      drawing = true;
    });
    context.stroke();
    const marked = spectrum.mark === null ? -1 : spectrum.mark - spectrum.first;
    if (marked >= 0 && marked < n) {
      context.strokeStyle = "#8fb6ff";
      context.beginPath();
      context.moveTo(xOf(marked), 10);
      context.lineTo(xOf(marked), height - 20);
      context.stroke();
    }
    context.fillStyle = "#c9d1e0";
    context.font = "11px sans-serif";
    const [first, last] = [spectrum.world[0], spectrum.world[n - 1]];
    const axis = spectrum.axis;
    const step = first !== null && last !== null ? Math.abs(last - first) / Math.max(1, n - 1) : 1;
    const at = (/** @type {number | null} */ w, /** @type {number} */ z) => (axis && w !== null ? worldLabel(axis, w, step, this.spectral()) : `channel ${z}`);
    context.fillText(`${axis ? axis.name : "channel"}: ${at(first, spectrum.first)} … ${at(last, spectrum.first + n - 1)}`, 40, height - 5);
    context.fillText(`${label(high)} ${spectrum.unit}`, 2, 12);
    context.fillText(`${label(low)}`, 2, height - 22);
  }

  /** Ends the panel: its listeners go, a reply still on its way is dropped. */
  dispose() {
    this.generation++;
    for (const [name, listener] of this.listeners) this.elements.slice.removeEventListener(name, listener);
    this.dimensions = null;
  }
}
