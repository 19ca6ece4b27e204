// @ts-check
/**
 * World-coordinate axes over a 3-D view: the crop's box, ticks and labels on three of its edges
 * (RA/Dec in sexagesimal, galactic or other angles in degrees, the spectral axis in frequency,
 * radio or optical velocity, or wavelength), edges behind the volume dimmed, and an orientation
 * indicator (north, east, the spectral axis). Drawn on a 2-D canvas over the proxy and the
 * still with the Image request's own camera, so it lines up with both.
 *
 * The world coordinates come from the server (`CvolClient.coordinates`, wcslib): positions
 * along the box's twelve edges are converted once per crop; ticks are placed where the world
 * value along an edge crosses a round number, between those samples. Only the drawing
 * follows the camera, so orbiting asks the server for nothing.
 * @module
 */

const C = 299792458; // m/s
/** Samples per edge converted by the server; ticks interpolate between them. */
const SAMPLES = 17;

/** @param {number[]} a @param {number[]} b */
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
/** @param {number[]} a @param {number[]} b */
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
/** @param {number[]} a */
const normalise = (a) => {
  const length = Math.hypot(a[0], a[1], a[2]) || 1;
  return a.map((v) => v / length);
};

/**
 * Where world point `p` is in a frame of `view` (an Image request: camera, width, height), in
 * the frame's pixels from its top left, with its distance along the view direction (`depth`,
 * negative behind the camera): the projection the renderers' rays invert.
 * @param {any} view
 * @returns {(p: number[]) => {x: number, y: number, depth: number}}
 */
export function projector(view) {
  const camera = view.camera;
  const forward = normalise(camera.focal_point.map((/** @type {number} */ v, /** @type {number} */ i) => v - camera.position[i]));
  const along = dot(camera.view_up, forward);
  const up = normalise(camera.view_up.map((/** @type {number} */ v, /** @type {number} */ i) => v - along * forward[i]));
  const right = cross(forward, up);
  const aspect = view.width / view.height;
  const halfTan = Math.tan(((camera.view_angle ?? 30) * Math.PI) / 360);
  return (p) => {
    const d = p.map((v, i) => v - camera.position[i]);
    const depth = dot(d, forward);
    const scale = camera.parallel ? camera.parallel_scale ?? 1 : depth * halfTan;
    const ndcX = dot(d, right) / (scale * aspect);
    const ndcY = dot(d, up) / scale;
    return { x: ((ndcX + 1) / 2) * view.width, y: ((1 - ndcY) / 2) * view.height, depth };
  };
}

/**
 * The twelve edges of the crop's box (voxel centres, as the renderers bound it): for each, the
 * axis it runs along (0 x, 1 y, 2 z) and its two ends in voxels.
 * @param {number[]} crop [x0, x1, y0, y1, z0, z1], half-open
 */
export function boxEdges(crop) {
  const low = [crop[0], crop[2], crop[4]];
  const high = [crop[1] - 1, crop[3] - 1, crop[5] - 1];
  /** @type {{axis: number, from: number[], to: number[]}[]} */
  const edges = [];
  for (let axis = 0; axis < 3; axis++) {
    const [a, b] = [0, 1, 2].filter((k) => k !== axis);
    for (const [ua, ub] of [[0, 0], [1, 0], [0, 1], [1, 1]]) {
      const from = [0, 0, 0];
      from[a] = ua ? high[a] : low[a];
      from[b] = ub ? high[b] : low[b];
      from[axis] = low[axis];
      const to = from.slice();
      to[axis] = high[axis];
      edges.push({ axis, from, to });
    }
  }
  return edges;
}

/** Round steps for a sexagesimal axis, in seconds (of time for RA, of arc for Dec). */
const SEXAGESIMAL_STEPS = [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600, 7200, 10800, 21600, 43200];

/** Of `steps`, the one nearest `rough` on a log scale. */
const nearest = (/** @type {number[]} */ steps, /** @type {number} */ rough) =>
  steps.reduce((best, s) => (Math.abs(Math.log(s / rough)) < Math.abs(Math.log(best / rough)) ? s : best));

/** The round step nearest `rough` among 1, 2, 5 × 10ⁿ. */
function niceStep(/** @type {number} */ rough) {
  const power = 10 ** Math.floor(Math.log10(rough));
  return nearest([1, 2, 5, 10].map((m) => m * power), rough);
}

/**
 * Ticks between `low` and `high` (any order), about `count` of them (the round step nearest
 * the range's `count`th part), at round values of the
 * axis's kind: `ra` (degrees, ticks at round times), `dec` (degrees, round arc), `linear`.
 * @param {number} low @param {number} high @param {number} count @param {"ra" | "dec" | "linear"} kind
 * @returns {{values: number[], step: number}} step in the values' unit
 */
export function ticksBetween(low, high, count, kind) {
  const [a, b] = low <= high ? [low, high] : [high, low];
  const span = b - a;
  if (!(span > 0) || !Number.isFinite(span)) return { values: [], step: 0 };
  let step;
  if (kind === "linear") {
    step = niceStep(span / Math.max(1, count));
  } else {
    const secondsPerDegree = kind === "ra" ? 240 : 3600;
    const rough = (span * secondsPerDegree) / Math.max(1, count);
    const seconds = rough > SEXAGESIMAL_STEPS[SEXAGESIMAL_STEPS.length - 1] ? niceStep(rough) : nearest(SEXAGESIMAL_STEPS, rough);
    step = seconds / secondsPerDegree;
  }
  const values = [];
  // Multiples of the step, each computed anew (a running sum drifts).
  for (let k = Math.ceil(a / step - 1e-9); k * step <= b + step * 1e-9; k++) values.push(k * step);
  return { values, step };
}

/** `value` with as many decimals as `step` needs. */
function fixed(/** @type {number} */ value, /** @type {number} */ step) {
  const decimals = Math.max(0, Math.min(8, -Math.floor(Math.log10(step) + 1e-9)));
  return value.toFixed(decimals);
}

/** Sexagesimal text of `value` (hours or degrees) at a tick step of `stepSeconds`. */
function sexagesimal(/** @type {number} */ value, /** @type {number} */ stepSeconds, /** @type {string[]} */ marks, signed = false) {
  const sign = value < 0 ? "−" : signed ? "+" : "";
  const decimals = stepSeconds >= 1 ? 0 : Math.min(3, -Math.floor(Math.log10(stepSeconds) + 1e-9));
  let total = Math.round(Math.abs(value) * 3600 * 10 ** decimals) / 10 ** decimals;
  const whole = Math.floor(total / 3600);
  total -= whole * 3600;
  const minutes = Math.floor(total / 60);
  const seconds = total - minutes * 60;
  const two = (/** @type {number} */ n) => String(n).padStart(2, "0");
  if (stepSeconds >= 3600) return `${sign}${whole}${marks[0]}`;
  if (stepSeconds >= 60) return `${sign}${whole}${marks[0]}${two(minutes)}${marks[1]}`;
  const s = seconds.toFixed(decimals).padStart(decimals ? decimals + 3 : 2, "0");
  return `${sign}${whole}${marks[0]}${two(minutes)}${marks[1]}${s}${marks[2]}`;
}

/** Right ascension (degrees) as hours, minutes, seconds. */
export const formatRa = (/** @type {number} */ degrees, /** @type {number} */ stepDegrees) =>
  sexagesimal((((degrees % 360) + 360) % 360) / 15, stepDegrees * 240, ["h", "m", "s"]);
/** Declination (degrees) as degrees, arcminutes, arcseconds. */
export const formatDec = (/** @type {number} */ degrees, /** @type {number} */ stepDegrees) =>
  sexagesimal(degrees, stepDegrees * 3600, ["°", "′", "″"], true);

/**
 * How the spectral axis can be shown, from the world values wcslib gives (SI: FREQ in Hz,
 * VRAD/VOPT/VELO in m/s, WAVE/AWAV in m), with the rest frequency `rest` (Hz; 0 when unknown):
 * the choices this axis offers, each turning a world value into the shown one with its unit.
 * @param {string} name the axis's CTYPE
 * @param {number} rest
 * @returns {Record<string, {unit: string, convert: (world: number) => number}>}
 */
export function spectralChoices(name, rest) {
  const kind = name.slice(0, 4).replace(/-+$/, "");
  /** @type {((world: number) => number) | null} */
  let toFrequency = null;
  if (kind === "FREQ") toFrequency = (f) => f;
  else if (kind === "VRAD" && rest > 0) toFrequency = (v) => rest * (1 - v / C);
  else if ((kind === "VOPT" || kind === "VELO" || kind === "FELO") && rest > 0) toFrequency = (v) => rest / (1 + v / C);
  else if (kind === "WAVE") toFrequency = (l) => C / l;
  /** @type {Record<string, {unit: string, convert: (world: number) => number}>} */
  const choices = {};
  if (toFrequency) {
    const f = toFrequency;
    choices.frequency = { unit: "GHz", convert: (w) => f(w) / 1e9 };
    if (rest > 0) {
      choices.radio = { unit: "km/s", convert: (w) => (C * (1 - f(w) / rest)) / 1e3 };
      choices.optical = { unit: "km/s", convert: (w) => (C * (rest / f(w) - 1)) / 1e3 };
    }
    choices.wavelength = { unit: "µm", convert: (w) => (C / f(w)) * 1e6 };
  } else if (kind === "AWAV") {
    choices.wavelength = { unit: "Å (air)", convert: (w) => w * 1e10 };
  } else if (kind === "VRAD") {
    choices.radio = { unit: "km/s", convert: (w) => w / 1e3 };
  } else if (kind === "VOPT" || kind === "FELO") {
    choices.optical = { unit: "km/s", convert: (w) => w / 1e3 };
  } else if (kind === "VELO") {
    // Relativistic (apparent radial) velocity, in m/s as wcslib gives it.
    choices.native = { unit: "km/s", convert: (w) => w / 1e3 };
  } else {
    choices.native = { unit: "", convert: (w) => w };
  }
  return choices;
}

/**
 * The choice a spectral axis is first shown in: its own velocity where it is one (VRAD radio,
 * VOPT optical), radio velocity for a frequency axis with a rest frequency, else the first.
 * @param {string} name the axis's CTYPE @param {number} rest Hz (0: unknown)
 */
export function defaultSpectral(name, rest) {
  const kind = name.slice(0, 4).replace(/-+$/, "");
  const choices = Object.keys(spectralChoices(name, rest));
  const own = kind === "VRAD" ? "radio" : kind === "VOPT" || kind === "FELO" ? "optical" : "radio";
  return choices.includes(own) ? own : choices[0];
}

/** A spectral choice's label for people. */
export const SPECTRAL_NAMES = Object.freeze({ frequency: "frequency", radio: "radio velocity", optical: "optical velocity", wavelength: "wavelength", native: "as the file has it" });

/**
 * The axes of one cube over one client's views. `setCrop` converts the box's edges (one
 * Coordinates request); `draw` is synchronous.
 */
export class WorldAxes {
  /**
   * @param {{coordinates: (points: {pixels: number[][], fileId?: number}) => Promise<any>}} client
   * @param {{fileId?: number}} [options] the host's image, when the cube is one
   */
  constructor(client, options = {}) {
    this.client = client;
    this.fileId = options.fileId;
    /** @type {any} */
    this.converted = null;
    /** @type {number[] | null} */
    this.crop = null;
    /** What the last `draw` put where, for tests: ticks with their voxels and pixels. */
    /** @type {{ticks: any[], edges: any[], orientation: any, spectral?: string, labels?: {text: string, kind: string, box: number[]}[]}} */
    this.drawn = { ticks: [], edges: [], orientation: null, labels: [] };
    /**
     * Why some axes are in pixels (null when every axis has world coordinates): the server's
     * reason when the cube has none, or which voxel axes have no world axis.
     * @type {string | null}
     */
    this.pixelAxes = null;
  }

  /** Another drawing of the same axes (a figure's), sharing the edges already converted. */
  copy() {
    const copy = new WorldAxes(this.client, { fileId: this.fileId });
    copy.crop = this.crop;
    copy.converted = this.converted;
    copy.pixelAxes = this.pixelAxes;
    return copy;
  }

  /** The server's world coordinates along the crop's twelve edges (once per crop). */
  async setCrop(/** @type {number[]} */ crop) {
    if (this.crop && this.crop.every((v, i) => v === crop[i])) return;
    const edges = boxEdges(crop);
    const pixels = edges.flatMap((edge) =>
      Array.from({ length: SAMPLES }, (_, i) => edge.from.map((v, k) => v + ((edge.to[k] - v) * i) / (SAMPLES - 1))),
    );
    /** @type {any} */
    let reply;
    try {
      reply = await this.client.coordinates({ pixels, fileId: this.fileId });
      const missing = [0, 1, 2].filter((k) => !reply.axes.some((/** @type {any} */ a) => a.voxel === "xyz"[k]));
      this.pixelAxes = missing.length ? `${missing.map((k) => "xyz"[k]).join(" and ")} ${missing.length > 1 ? "have" : "has"} no world axis in the header` : null;
    } catch (error) {
      // Only the server's refusal (a CvolError: no world coordinates, or none it could read)
      // means a box in voxels; a connection that went away is not a cube without coordinates.
      if (!(error instanceof Error && error.name === "CvolError")) throw error;
      this.pixelAxes = error.message;
      reply = { axes: [0, 1, 2].map((k) => ({ name: "xyz"[k], unit: "pixel", voxel: "xyz"[k] })), world: pixels };
    }
    this.crop = crop.slice();
    this.converted = { edges, reply };
  }

  /**
   * Draws the box, the ticks of three edges and the orientation indicator for `view` on
   * `context` (whose canvas may be smaller or larger than the view: scaled to it).
   * @param {CanvasRenderingContext2D} context
   * @param {any} view the Image request drawn under it
   * @param {{spectral: string, restFrequency: number}} choice
   * @param {number} [lettering] the size of text and marks against the screen's (a figure
   *   larger than the view on screen draws them larger)
   */
  draw(context, view, choice, lettering = 1) {
    const canvas = context.canvas;
    context.clearRect(0, 0, canvas.width, canvas.height);
    this.drawn = { ticks: [], edges: [], orientation: null, labels: [] };
    if (!this.converted || !view) return;
    const { edges, reply } = this.converted;
    const labels = /** @type {NonNullable<typeof this.drawn.labels>} */ (this.drawn.labels);
    /**
     * Writes `text` at (x, y) unless its box would overlap a label already written (labels
     * never overlap: a tick's label that would is left out, its tick stays).
     * @returns {number[] | null} the box written, [left, top, right, bottom]
     */
    const write = (/** @type {string} */ text, /** @type {number} */ x, /** @type {number} */ y, /** @type {string} */ kind) => {
      const metrics = context.measureText(text);
      const size = Number(/(\d+(?:\.\d+)?)px/.exec(context.font)?.[1] ?? 11);
      const ascent = metrics.actualBoundingBoxAscent || 0.75 * size;
      const descent = metrics.actualBoundingBoxDescent || 0.25 * size;
      const pad = 2 * mark;
      const box = [x - pad, y - ascent - pad, x + metrics.width + pad, y + descent + pad];
      if (labels.some(({ box: b }) => box[0] < b[2] && b[0] < box[2] && box[1] < b[3] && b[1] < box[3])) return null;
      context.fillText(text, x, y);
      labels.push({ text, kind, box });
      return box;
    };
    const sx = canvas.width / view.width;
    const sy = canvas.height / view.height;
    const mark = Math.max(sx, 1) * lettering;
    const spacing = view.spacing ?? [1, 1, 1];
    const project = projector(view);
    const world = (/** @type {number[]} */ voxel) => voxel.map((v, k) => v * spacing[k]);
    const onCanvas = (/** @type {number[]} */ voxel) => {
      const p = project(world(voxel));
      return { x: p.x * sx, y: p.y * sy, depth: p.depth };
    };
    const crop = this.crop ?? [0, 1, 0, 1, 0, 1];
    const centre = onCanvas([(crop[0] + crop[1] - 1) / 2, (crop[2] + crop[3] - 1) / 2, (crop[4] + crop[5] - 1) / 2]);
    // An edge is behind the volume when its middle is farther than the box's centre.
    const placed = edges.map((/** @type {any} */ edge, /** @type {number} */ index) => {
      const a = onCanvas(edge.from);
      const b = onCanvas(edge.to);
      const middle = onCanvas(edge.from.map((/** @type {number} */ v, /** @type {number} */ k) => (v + edge.to[k]) / 2));
      const behind = middle.depth > centre.depth;
      return { ...edge, index, a, b, middle, behind, visible: 0, shownMiddle: middle, shownEnd: b };
    });
    context.lineWidth = mark;
    for (const edge of placed) {
      context.strokeStyle = edge.behind ? "rgba(200, 210, 230, 0.25)" : "rgba(200, 210, 230, 0.8)";
      context.beginPath();
      context.moveTo(edge.a.x, edge.a.y);
      context.lineTo(edge.b.x, edge.b.y);
      context.stroke();
      this.drawn.edges.push({ axis: edge.axis, from: edge.a, to: edge.b, behind: edge.behind });
    }
    // How much of each edge is on screen (and in front of the camera), in canvas pixels.
    const inside = (/** @type {{x: number, y: number, depth: number}} */ p) => p.depth > 0 && p.x >= 0 && p.y >= 0 && p.x <= canvas.width && p.y <= canvas.height;
    for (const edge of placed) {
      const points = Array.from({ length: 21 }, (_, i) => onCanvas(edge.from.map((/** @type {number} */ v, /** @type {number} */ k) => v + ((edge.to[k] - v) * i) / 20)));
      const shown = points.filter(inside);
      edge.visible = (shown.length / points.length) * Math.hypot(edge.b.x - edge.a.x, edge.b.y - edge.a.y);
      edge.shownMiddle = shown.length ? shown[Math.floor(shown.length / 2)] : edge.middle;
      edge.shownEnd = shown.length ? shown[shown.length - 1] : edge.b;
    }
    // One labelled edge per axis: of the edges in front with enough of them on screen, the one
    // farthest out from the centre; else the one most on screen.
    const axesNames = reply.axes.map((/** @type {any} */ a) => a.name);
    const labelAxis = [0, 1, 2].map((voxelAxis) => reply.axes.findIndex((/** @type {any} */ a) => a.voxel === "xyz"[voxelAxis]));
    context.font = `${Math.round(11 * mark)}px system-ui, sans-serif`;
    /** @type {{tick: any, x: number, y: number}[]} */
    const tickLabels = [];
    /** @type {{title: string, x: number, y: number, away: number[]}[]} */
    const titles = [];
    /** The spectral choice the z axis is labelled in (`choice.spectral` when it can be). */
    let spectralShown = choice.spectral;
    for (let axis = 0; axis < 3; axis++) {
      const worldAxis = labelAxis[axis];
      const candidates = placed.filter((/** @type {any} */ e) => e.axis === axis);
      const enough = 60 * mark;
      const front = candidates.filter((/** @type {any} */ e) => !e.behind && e.visible >= enough);
      const out = (/** @type {any} */ e) => Math.hypot(e.shownMiddle.x - centre.x, e.shownMiddle.y - centre.y);
      const edge = front.length
        ? front.reduce((/** @type {any} */ best, /** @type {any} */ e) => (out(e) > out(best) ? e : best))
        : candidates.reduce((/** @type {any} */ best, /** @type {any} */ e) => (e.visible > best.visible ? e : best));
      if (edge.visible <= 0) continue;
      // A voxel axis without a world axis is labelled in voxels (0-based, as the protocol).
      const inPixels = worldAxis < 0 || reply.axes[worldAxis].unit === "pixel";
      const samples = inPixels
        ? Array.from({ length: SAMPLES }, (_, i) => edge.from.map((/** @type {number} */ v, /** @type {number} */ k) => v + ((edge.to[k] - v) * i) / (SAMPLES - 1)))
        : reply.world.slice(edge.index * SAMPLES, (edge.index + 1) * SAMPLES);
      if (samples.some((/** @type {any} */ s) => s === null)) continue;
      const name = inPixels ? "xyz"[axis] : axesNames[worldAxis];
      const celestial = !inPixels && reply.axes[worldAxis].unit === "deg";
      let values = samples.map((/** @type {number[]} */ s) => s[inPixels ? axis : worldAxis]);
      /** @type {(v: number, step: number) => string} */
      let format;
      /** @type {"ra" | "dec" | "linear"} */
      let kind = "linear";
      let unit = "";
      if (inPixels) {
        format = (v, step) => fixed(v, step);
        unit = "pixel";
      } else if (celestial) {
        // Unwrapped along the edge, so that a box across RA 0° counts on.
        for (let i = 1; i < values.length; i++) values[i] += 360 * Math.round((values[i - 1] - values[i]) / 360);
        if (/^RA/.test(name)) [kind, format] = ["ra", formatRa];
        else if (/^DEC/.test(name)) [kind, format] = ["dec", formatDec];
        else [format, unit] = [(v, step) => `${fixed(v, step)}°`, ""];
      } else if (axis === 2) {
        const choices = spectralChoices(name, choice.restFrequency);
        // A choice this axis cannot show (velocity without a rest frequency): its first one.
        spectralShown = choice.spectral in choices ? choice.spectral : Object.keys(choices)[0];
        const picked = choices[spectralShown];
        values = values.map(picked.convert);
        unit = picked.unit;
        format = (v, step) => fixed(v, step);
      } else {
        format = (v, step) => fixed(v, step);
        unit = reply.axes[worldAxis].unit;
      }
      const length = Math.hypot(edge.b.x - edge.a.x, edge.b.y - edge.a.y);
      // About one tick per 90 pixels of the edge on screen: the spacing follows the zoom.
      const count = Math.max(2, Math.min(8, edge.visible / (90 * mark))) * (length / Math.max(edge.visible, 1));
      const { values: ticks, step } = ticksBetween(values[0], values[values.length - 1], count, kind);
      // Labels on the side of the edge away from the box's centre.
      const normal = [-(edge.b.y - edge.a.y) / (length || 1), (edge.b.x - edge.a.x) / (length || 1)];
      const outward = (edge.middle.x - centre.x) * normal[0] + (edge.middle.y - centre.y) * normal[1] >= 0 ? 1 : -1;
      context.fillStyle = "#e4e8f0";
      context.strokeStyle = "rgba(228, 232, 240, 0.9)";
      for (const tick of ticks) {
        const t = crossing(values, tick);
        if (t === null) continue;
        const voxel = edge.from.map((/** @type {number} */ v, /** @type {number} */ k) => v + (edge.to[k] - v) * t);
        const at = onCanvas(voxel);
        if (!inside(at)) continue;
        const [nx, ny] = [normal[0] * outward, normal[1] * outward];
        context.beginPath();
        context.moveTo(at.x, at.y);
        context.lineTo(at.x + 5 * nx * mark, at.y + 5 * ny * mark);
        context.stroke();
        const label = format(tick, step);
        const width = context.measureText(label).width;
        const gap = 8 * mark;
        const lx = at.x + gap * nx - (nx < -0.3 ? width : nx > 0.3 ? 0 : width / 2);
        const ly = at.y + gap * ny + (ny > 0.3 ? 9 * mark : ny < -0.3 ? 0 : 4);
        const drawnTick = { axis: "xyz"[axis], worldAxis: inPixels ? -1 : worldAxis, value: tick, label, labelled: false, box: /** @type {number[] | null} */ (null), voxel, x: at.x, y: at.y, canvas: [canvas.width, canvas.height] };
        this.drawn.ticks.push(drawnTick);
        tickLabels.push({ tick: drawnTick, x: lx, y: ly });
      }
      // The axis's name at the far end of its edge.
      const spectralName = spectralShown === "native" ? null : SPECTRAL_NAMES[/** @type {keyof typeof SPECTRAL_NAMES} */ (spectralShown)];
      const title = `${(axis === 2 && !inPixels && spectralName) || name.replace(/-.*$/, "")}${unit ? ` (${unit})` : ""}`;
      const far = edge.shownEnd;
      const [tx, ty] = [far.x + 10 * normal[0] * outward, far.y + 10 * normal[1] * outward + 16 * mark * (normal[1] * outward > 0 ? 1 : -0.2)];
      titles.push({ title, x: tx, y: ty, away: [14 * mark * normal[0] * outward, 14 * mark * (normal[1] * outward >= 0 ? 1 : -1)] });
    }
    // The axes' names first (beside each edge's end, or further out where another name is),
    // then the ticks' labels where they overlap nothing written.
    context.fillStyle = "#9fb4d8";
    for (const { title, x, y, away } of titles) {
      const width = context.measureText(title).width;
      // Beside the edge's end, then a line further out each time, then the same ending there.
      const spots = [0, 1, 2, 3].flatMap((n) => [[x + n * away[0], y + n * away[1]], [x + n * away[0] - width, y + n * away[1]]]);
      spots.some(([sx, sy]) => write(title, sx, sy, "title") !== null);
    }
    context.fillStyle = "#e4e8f0";
    for (const { tick, x, y } of tickLabels) {
      tick.box = write(tick.label, x, y, "tick");
      tick.labelled = tick.box !== null;
    }
    this.drawn.spectral = spectralShown;
    this.drawOrientation(context, reply, placed, onCanvas, mark, { ...choice, spectral: spectralShown }, spacing, write);
  }

  /**
   * North, east and the direction in which the spectral value shown grows, at the box's first
   * corner, from the edge samples there (the local Jacobian of the celestial axes), as arrows
   * in the frame's lower left.
   * @param {CanvasRenderingContext2D} context @param {any} reply @param {any[]} placed
   * @param {(voxel: number[]) => {x: number, y: number}} onCanvas @param {number} scale
   * @param {{spectral: string, restFrequency: number}} choice @param {number[]} spacing
   * @param {(text: string, x: number, y: number, kind: string) => number[] | null} write a label, unless it overlaps one
   */
  drawOrientation(context, reply, placed, onCanvas, scale, choice, spacing, write) {
    const lng = reply.axes.findIndex((/** @type {any} */ a) => /^(RA|GLON|ELON)/.test(a.name));
    const lat = reply.axes.findIndex((/** @type {any} */ a) => /^(DEC|GLAT|ELAT)/.test(a.name));
    const first = (/** @type {number} */ axis) => placed.find((e) => e.axis === axis);
    const [ex, ey, ez] = [first(0), first(1), first(2)];
    if (lng < 0 || lat < 0 || !ex || !ey) return;
    const sample = (/** @type {any} */ edge, /** @type {number} */ i) => reply.world[edge.index * SAMPLES + i];
    const [origin, alongX, alongY] = [sample(ex, 0), sample(ex, 1), sample(ey, 1)];
    if (!origin || !alongX || !alongY) return;
    const dx = (ex.to[0] - ex.from[0]) / (SAMPLES - 1);
    const dy = (ey.to[1] - ey.from[1]) / (SAMPLES - 1);
    const cosLat = Math.cos((origin[lat] * Math.PI) / 180);
    const wrap = (/** @type {number} */ d) => d - 360 * Math.round(d / 360);
    // J: world change (east on the sky, north) per voxel of x and of y.
    const j = [
      [(wrap(alongX[lng] - origin[lng]) * cosLat) / dx, (wrap(alongY[lng] - origin[lng]) * cosLat) / dy],
      [(alongX[lat] - origin[lat]) / dx, (alongY[lat] - origin[lat]) / dy],
    ];
    const det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    if (!det) return;
    // Voxel directions of east (1, 0) and north (0, 1) on the sky: J⁻¹ applied to them.
    const east = [j[1][1] / det, -j[1][0] / det];
    const north = [-j[0][1] / det, j[0][0] / det];
    // Each direction as it looks at the box's first corner, drawn from a fixed spot in the
    // frame's lower left so that it never covers the labels.
    const corner = placed[0].from;
    const at = onCanvas(corner);
    const base = { x: 34 * scale, y: context.canvas.height - 34 * scale };
    // A voxel direction's look on screen: one world unit along it, from the corner.
    const onScreen = (/** @type {number[]} */ d) => {
      const world = d.map((v, k) => v * spacing[k]);
      const length = Math.hypot(world[0], world[1], world[2]) || 1;
      const q = onCanvas(corner.map((/** @type {number} */ v, /** @type {number} */ k) => v + d[k] / length));
      return [q.x - at.x, q.y - at.y];
    };
    const longest = Math.max(...[[1, 0, 0], [0, 1, 0], [0, 0, 1]].map((e) => Math.hypot(...onScreen(e)))) || 1;
    // Foreshortened directions draw shorter: a direction along the line of sight is a stub.
    const tip = (/** @type {number[]} */ d) => {
      const [px, py] = onScreen(d);
      const screen = Math.hypot(px, py) || 1;
      const size = 26 * scale * Math.max(0.25, Math.min(1, screen / longest));
      return { x: base.x + (px / screen) * size, y: base.y + (py / screen) * size };
    };
    /** @type {[string, number[]][]} */
    const arrows = [["N", [north[0], north[1], 0]], ["E", [east[0], east[1], 0]]];
    if (ez) {
      const spectral = reply.axes.findIndex((/** @type {any} */ a) => a.voxel === "z");
      const [s0, s1] = [sample(ez, 0), sample(ez, 1)];
      if (spectral >= 0 && s0 && s1) {
        // The way the value shown grows: velocity grows against frequency.
        const choices = spectralChoices(reply.axes[spectral].name, choice.restFrequency);
        const picked = choices[choice.spectral] ?? Object.values(choices)[0];
        const growing = picked.convert(s1[spectral]) >= picked.convert(s0[spectral]) ? 1 : -1;
        const symbol = { radio: "v", optical: "v", frequency: "ν", wavelength: "λ" }[choice.spectral] ?? reply.axes[spectral].name.replace(/-.*$/, "");
        arrows.push([symbol, [0, 0, growing]]);
      }
    }
    context.strokeStyle = context.fillStyle = "#ffd27a";
    context.lineWidth = 1.5 * Math.max(scale, 1);
    /** @type {any} */
    const drawnArrows = {};
    for (const [label, direction] of arrows) {
      const end = tip(direction);
      context.beginPath();
      context.moveTo(base.x, base.y);
      context.lineTo(end.x, end.y);
      context.stroke();
      write(label, end.x + 3, end.y - 3, "orientation");
      drawnArrows[label] = { from: [base.x, base.y], to: [end.x, end.y], voxel: direction };
    }
    this.drawn.orientation = drawnArrows;
  }
}

/** Where along piecewise-linear samples `values` (at evenly spaced t from 0 to 1) `v` is. */
function crossing(/** @type {number[]} */ values, /** @type {number} */ v) {
  for (let i = 1; i < values.length; i++) {
    const [a, b] = [values[i - 1], values[i]];
    if ((a <= v && v <= b) || (b <= v && v <= a)) {
      const t = b !== a ? (v - a) / (b - a) : 0;
      return (i - 1 + t) / (values.length - 1);
    }
  }
  return null;
}
