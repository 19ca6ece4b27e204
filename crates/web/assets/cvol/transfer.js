// @ts-check
/**
 * The transfer function of the 3-D view: the ramps a user picks in units of the cube's noise σ
 * (a threshold, a top and a colour map) as the Image request's `transfer_function`; the
 * histogram editor (log counts on an axis in σ, the ramp's ends as markers to drag) and the
 * colour bar (colours, opacity and their values in the cube's unit and in σ). It knows nothing
 * of the server or of the page around it.
 * @module
 */
import { colourOf, valueLabel } from "./slices.js";

/**
 * @typedef {object} TransferFunction the Image request's `transfer_function`
 * @property {number[][]} colors `[value, r, g, b]` points, values rising
 * @property {number[][]} opacity `[value, alpha]` points, values rising
 * @property {number} [unit_distance] the distance over which an opacity is reached (world units)
 */

/** Colour maps: colours at the threshold, the knee and the top of the ramp. */
export const COLOUR_MAPS = Object.freeze({
  fire: [[0.15, 0.3, 0.9], [0.95, 0.6, 0.2], [1, 1, 1]],
  ice: [[0.05, 0.1, 0.35], [0.3, 0.7, 0.95], [0.9, 1, 1]],
  grey: [[0.25, 0.25, 0.25], [0.7, 0.7, 0.7], [1, 1, 1]],
  viridis: [[0.27, 0.0, 0.33], [0.13, 0.57, 0.55], [0.99, 0.91, 0.14]],
});
/** @typedef {keyof typeof COLOUR_MAPS} ColourMap */

/**
 * The ramp from `threshold` σ (transparent) to `top` σ (0.9 opaque), its knee a quarter of the
 * way up at half opacity, in `colours`.
 * @param {{sigma: number, threshold: number, top: number, colours?: string, unitDistance: number}} ramp
 * @returns {TransferFunction}
 */
export function rampTransferFunction({ sigma, threshold, top, colours = "fire", unitDistance }) {
  const map = COLOUR_MAPS[/** @type {ColourMap} */ (colours)];
  if (!map) throw new RangeError(`colour map ${JSON.stringify(colours)}: not one of ${Object.keys(COLOUR_MAPS).join(", ")}`);
  if (![sigma, threshold, top, unitDistance].every(Number.isFinite) || !(sigma > 0) || !(top > threshold)) {
    throw new RangeError(`ramp from ${threshold}σ to ${top}σ (σ = ${sigma}): the top must be above the threshold, σ positive`);
  }
  const [low, high] = [threshold * sigma, top * sigma];
  const knee = low + 0.25 * (high - low);
  return {
    colors: [[low, ...map[0]], [knee, ...map[1]], [high, ...map[2]]],
    opacity: [[low, 0], [knee, 0.5], [high, 0.9]],
    unit_distance: unitDistance,
  };
}

/**
 * Whether `tf` is a transfer function the server accepts (points with rising values), or why not.
 * @param {unknown} tf @returns {string | null} the reason it is not, or null
 */
export function transferFunctionProblem(tf) {
  const t = /** @type {any} */ (tf);
  if (!t || typeof t !== "object") return "not an object";
  for (const [field, width] of /** @type {const} */ ([["colors", 4], ["opacity", 2]])) {
    const points = t[field];
    if (!Array.isArray(points) || points.length < 1) return `${field}: at least one point`;
    for (const [i, point] of points.entries()) {
      if (!Array.isArray(point) || point.length !== width || !point.every(Number.isFinite)) return `${field}[${i}]: ${width} finite numbers`;
      if (i > 0 && point[0] < points[i - 1][0]) return `${field}[${i}]: values must not fall`;
    }
  }
  if (t.unit_distance !== undefined && !(t.unit_distance > 0)) return "unit_distance: positive";
  return null;
}

/** The ramp's ends in σ: the lowest and highest values the transfer function names. */
export function rampOf(/** @type {TransferFunction} */ tf, /** @type {number} */ sigma) {
  const values = [...tf.colors, ...tf.opacity].map((p) => p[0]);
  const s = sigma || 1;
  return { threshold: Math.min(...values) / s, top: Math.max(...values) / s };
}

/** The strip under the histogram that holds its axis, in canvas pixels. */
const AXIS = 12;
const axisOf = (/** @type {number} */ s) => Math.asinh(s / 2);

/**
 * @typedef {object} HistogramStatistics
 * @property {number | null} [noise_sigma]
 * @property {number | null} [min]
 * @property {number | null} [max]
 * @property {{min: number, max: number, counts: number[]} | null} [histogram]
 */

/**
 * The histogram editor on `canvas`: drawn by `draw(tf)`; a drag near one of the ramp's ends
 * moves it (`onRamp`, in σ rounded to 0.1).
 */
export class HistogramEditor {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{onRamp: (ramp: {threshold?: number, top?: number}) => void, onDrag: (dragging: boolean) => void, signal: AbortSignal}} options
   */
  constructor(canvas, options) {
    this.canvas = canvas;
    /** @private */ this.options = options;
    /** @private @type {HistogramStatistics | null} */ this.statistics = null;
    /** @private @type {{threshold: number, top: number}} */ this.ramp = { threshold: 0, top: 1 };
    /** @private @type {"threshold" | "top" | null} */ this.marker = null;
    const { signal } = options;
    canvas.addEventListener("pointerdown", (event) => {
      if (!this.statistics) return;
      const x = this.canvasX(event.offsetX);
      const { toX } = this.axis();
      this.marker = Math.abs(x - toX(this.ramp.threshold)) <= Math.abs(x - toX(this.ramp.top)) ? "threshold" : "top";
      canvas.setPointerCapture?.(event.pointerId);
      options.onDrag(true);
      this.move(event);
    }, { signal });
    canvas.addEventListener("pointermove", (event) => { if (this.marker) this.move(event); }, { signal });
    const release = () => {
      if (!this.marker) return;
      this.marker = null;
      options.onDrag(false);
    };
    canvas.addEventListener("pointerup", release, { signal });
    canvas.addEventListener("pointercancel", release, { signal });
  }

  /** The cube's statistics (its histogram, σ, range); null: nothing to draw. */
  setStatistics(/** @type {HistogramStatistics | null} */ statistics) {
    this.statistics = statistics;
  }

  /** @private */
  canvasX(/** @type {number} */ offsetX) {
    return (offsetX / Math.max(1, this.canvas.clientWidth)) * this.canvas.width;
  }

  /** @private */
  move(/** @type {PointerEvent} */ event) {
    const s = Math.round(this.axis().toSigma(this.canvasX(event.offsetX)) * 10) / 10;
    const { threshold, top } = this.ramp;
    if (this.marker === "threshold") this.options.onRamp({ threshold: Math.max(0, Math.min(s, top - 0.1)) });
    else this.options.onRamp({ top: Math.max(s, threshold + 0.1) });
  }

  /** The histogram's axis: σ to canvas x and back (compressed beyond a few σ, asinh). */
  axis() {
    const stats = this.statistics;
    const sigma = stats?.noise_sigma || 1;
    const low = axisOf(Math.max((stats?.min ?? -5) / sigma, -10));
    const high = axisOf(Math.max((stats?.max ?? 10) / sigma, 1));
    const width = this.canvas.width;
    return {
      toX: (/** @type {number} */ s) => ((axisOf(s) - low) / (high - low)) * width,
      toSigma: (/** @type {number} */ x) => 2 * Math.sinh(low + (x / width) * (high - low)),
    };
  }

  /** Where `s` σ is on the histogram, in CSS pixels from its left edge. */
  cssX(/** @type {number} */ s) {
    return (this.axis().toX(s) / this.canvas.width) * this.canvas.clientWidth;
  }

  /** Draws the histogram under `tf`'s opacity curve, its two ends marked. */
  draw(/** @type {TransferFunction} */ tf) {
    const context = this.canvas.getContext("2d");
    const stats = this.statistics;
    if (!context || !stats) return;
    const { width, height } = this.canvas;
    context.fillStyle = "#10131a";
    context.fillRect(0, 0, width, height);
    const histogram = stats.histogram;
    const sigma = stats.noise_sigma || 1;
    const { toX } = this.axis();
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
    this.ramp = rampOf(tf, sigma);
    context.strokeStyle = "#ffb347";
    context.lineWidth = 2;
    context.beginPath();
    const base = height - AXIS;
    tf.opacity.forEach(([value, alpha], i) => {
      const [x, y] = [toX(value / sigma), base - alpha * (base - 14)];
      if (i === 0) context.moveTo(x, y);
      else context.lineTo(x, y);
    });
    context.stroke();
    context.fillStyle = "#fff";
    context.font = "11px system-ui, sans-serif";
    const label = (/** @type {number} */ s) => `${Math.round(s * 100) / 100}σ`;
    for (const s of [this.ramp.threshold, this.ramp.top]) {
      const x = toX(s);
      context.fillRect(x - 1, 0, 2, height - AXIS);
      context.fillText(label(s), Math.min(width - 40, x + 3), 11);
    }
  }
}

/**
 * Paints the colour bar of `transfer` on the whole of `canvas`, its lettering and strokes
 * `scale` times the screen's (a figure's bar is as tall as the figure): its colours from its
 * first point (bottom) to its last (top), its opacity as the white curve across the bar, and
 * each point labelled in the cube's unit and in σ. Returns where it put the ticks.
 * @param {HTMLCanvasElement} canvas @param {TransferFunction} transfer @param {number} scale
 * @param {{sigma: number, unit: string}} cube
 */
export function paintColourBar(canvas, transfer, scale, { sigma, unit }) {
  const context = /** @type {CanvasRenderingContext2D} */ (canvas.getContext("2d"));
  const { width, height } = canvas;
  const { colors, opacity } = transfer;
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
  const ticks = colors.map(([value]) => ({ value, sigma: value / (sigma || 1), y: yOf(value) }));
  for (const tick of ticks) {
    context.fillRect(barWidth, tick.y, 4 * scale, scale);
    context.fillText(valueLabel(tick.value), barWidth + 6 * scale, tick.y + scale);
    context.fillText(`${tick.sigma.toPrecision(3)}σ`, barWidth + 6 * scale, tick.y + 11 * scale);
  }
  return { unit, ticks, top, bottom, barWidth };
}
