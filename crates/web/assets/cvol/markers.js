// @ts-check
/**
 * Catalogue markers over the 3-D view: the sources a `Catalogue` reply placed in the cube,
 * ringed at their projected positions, a source behind the emission the picture shows dimmed
 * and dashed (at its pixel the depth where the opacity reaches one half is nearer than the
 * source). It knows nothing of the server: it is given the reply and, per drawing, the depth
 * of a pixel of the picture under it.
 * @module
 */
import { projector } from "./axes.js";

/**
 * @typedef {object} Source
 * @property {number} line the catalogue's line
 * @property {number[]} voxel where it is in the cube (fractional voxels)
 * @property {string[]} fields the row's fields
 */

/**
 * @typedef {object} Marker a source as drawn
 * @property {number} line
 * @property {number} x the frame's pixels
 * @property {number} y
 * @property {number[]} voxel
 * @property {boolean} hidden behind the emission
 * @property {number} depth its distance along the view's axis
 * @property {number} shownAt the picture's depth at its pixel (Infinity: none tested)
 */

export class CatalogueMarkers {
  constructor() {
    /** @type {Source[]} */ this.sources = [];
    /** @type {string[]} */ this.columns = [];
  }

  /**
   * Takes a `Catalogue` reply's sources and columns.
   * @param {{sources: Source[], columns: {name: string}[]}} reply
   */
  load(reply) {
    this.sources = reply.sources;
    this.columns = reply.columns.map((c) => c.name);
  }

  /** A source's row as the catalogue has it: `column = value` pairs. */
  describe(/** @type {Source} */ source) {
    return `line ${source.line}: ` + source.fields.map((f, i) => `${this.columns[i] ?? i} = ${f}`).join(", ");
  }

  /** The source on `line`, if any. */
  find(/** @type {number} */ line) {
    return this.sources.find((s) => s.line === line) ?? null;
  }

  /**
   * Rings each source inside the view's crop on `context`, in the frame's pixels; returns where
   * each went and whether it is hidden.
   * @param {CanvasRenderingContext2D} context @param {any} view the Image request drawn under it
   * @param {((column: number, row: number) => number) | null} depthOf the depth of the view's pixel
   *   (its integer column and row), or null: none tested
   * @param {number} scale line widths and radii in CSS pixels times this
   * @returns {Marker[]}
   */
  paint(context, view, depthOf, scale) {
    const project = projector(view);
    const spacing = view.spacing ?? [1, 1, 1];
    const crop = view.crop;
    /** @type {Marker[]} */
    const markers = [];
    context.save();
    context.strokeStyle = "#5ce1e6";
    context.lineWidth = 1.5 * scale;
    for (const source of this.sources) {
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
}

/** The marker of `markers` within `radius` of the frame's pixel (`x`, `y`), the nearest. */
export function markerNear(/** @type {Marker[]} */ markers, /** @type {number} */ x, /** @type {number} */ y, /** @type {number} */ radius) {
  let best = null;
  let nearest = radius;
  for (const marker of markers) {
    const distance = Math.hypot(marker.x - x, marker.y - y);
    if (distance <= nearest) [best, nearest] = [marker, distance];
  }
  return best;
}
