// @ts-check
/**
 * A source finder's mask in the view (`docs/protocol.md`, "Masks and sources"): the palette
 * the server's stills use (render/src/labels.rs), the table of a level's labels by rank that
 * the proxy's shader looks up, the label under a point of a level, and the source list a view
 * shows beside the cube.
 * @module
 */

/**
 * Colours of sources by `label % 12`, the server's (render/src/labels.rs `PALETTE`).
 * @type {ReadonlyArray<readonly number[]>}
 */
export const SOURCE_PALETTE = Object.freeze([
  [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [196, 156, 148],
  [227, 119, 194], [188, 189, 34], [23, 190, 207], [174, 199, 232], [255, 187, 120], [152, 223, 138],
].map((c) => Object.freeze(c)));

/** The colour (components 0–1) a source of `label` is drawn in. */
export function labelColour(/** @type {number} */ label) {
  return SOURCE_PALETTE[label % SOURCE_PALETTE.length].map((c) => c / 255);
}

/** A CSS colour for a label. */
export function labelCss(/** @type {number} */ label) {
  const [r, g, b] = SOURCE_PALETTE[label % SOURCE_PALETTE.length];
  return `rgb(${r}, ${g}, ${b})`;
}

/**
 * How the sources are shown: the Image request's `mask`.
 * @typedef {object} MaskView
 * @property {"labels" | "inside"} [style] a colour per source, or the transfer function's
 * @property {number[]} [hidden] labels drawn as no source
 * @property {number} [dim] the opacity of everything else, as a fraction (default 0.15)
 */

/**
 * A level's labels by rank: `ranks[i]` 0 outside every source, else 1 + the index of its
 * label in the sorted `labels`.
 * @param {Uint32Array} labels
 * @returns {{labels: number[], ranks: Uint32Array}}
 */
export function rankLabels(labels) {
  const present = [...new Set(labels)].filter((l) => l !== 0).sort((a, b) => a - b);
  const rankOf = new Map(present.map((label, index) => [label, index + 1]));
  const ranks = new Uint32Array(labels.length);
  for (let i = 0; i < labels.length; i++) if (labels[i] !== 0) ranks[i] = /** @type {number} */ (rankOf.get(labels[i]));
  return { labels: present, ranks };
}

/**
 * Per rank what the shader makes of a sample there under `view` (render/src/labels.rs
 * `LabelVolume::table`): `[r, g, b, shown]`, r < 0 to keep the transfer function's colour;
 * rank 0 first. Laid out 1024 entries a row, RGBA float.
 * @param {number[]} labels sorted, as rankLabels gives them
 * @param {MaskView} view
 * @returns {{data: Float32Array, width: number, height: number}}
 */
export function entryTable(labels, view) {
  const hidden = new Set(view.hidden ?? []);
  const width = 1024;
  const height = Math.ceil((labels.length + 1) / width);
  const data = new Float32Array(width * height * 4);
  data.set([-1, -1, -1, 0], 0);
  labels.forEach((label, index) => {
    const [r, g, b] = view.style === "inside" ? [-1, -1, -1] : labelColour(label);
    data.set([r, g, b, hidden.has(label) ? 0 : 1], (index + 1) * 4);
  });
  return { data, width, height };
}

/**
 * The label of the voxel nearest to full-resolution voxel position `at` in a proxy level (0
 * outside every source or the level's part).
 * @param {import("./proxy.js").ProxyLevel} level
 * @param {number[]} at `[x, y, z]`
 */
export function labelAt(level, at) {
  if (!level.labels) return 0;
  const factors = [level.xy, level.xy, level.z];
  const extent = level.levelDimensions ?? level.dimensions;
  const start = level.origin ?? [0, 0, 0];
  const voxel = [0, 1, 2].map((k) => {
    const u = Math.min(Math.max((at[k] - (factors[k] - 1) * 0.5) / factors[k], 0), extent[k] - 1);
    const floor = Math.floor(u);
    return Math.min(u - floor >= 0.5 ? floor + 1 : floor, extent[k] - 1) - start[k];
  });
  const [tx, ty, tz] = level.dimensions;
  if (voxel.some((v, k) => v < 0 || v >= [tx, ty, tz][k])) return 0;
  return level.labels[voxel[0] + tx * (voxel[1] + ty * voxel[2])];
}
