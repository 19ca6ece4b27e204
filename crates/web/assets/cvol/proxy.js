// @ts-check
/**
 * The local proxy renderer: the decoded bricks of one level in a WebGL2 3-D texture, ray
 * marched with exactly the conventions of the Image request (`docs/protocol.md`, "Image request
 * (renderer semantics)"): world space with full-resolution voxel (i, j, k) at (i·sx, j·sy,
 * k·sz), VTK's camera, the crop's first to last voxel centres, the transfer function with
 * clamping and the opacity unit distance, NaN transparent (nearest voxel NaN → no sample;
 * otherwise the trilinear weights of the non-NaN corners renormalised), composite and MIP, the
 * same per-pixel jitter hash. So the proxy and the server's still of the same level line up.
 *
 * Filtering is done in the shader from 8 `texelFetch`es of an R32F texture, so it needs no
 * OES_texture_float_linear (absent on many mobile GPUs: the black canvases of vtk.js #3117).
 * @module
 */

import { entryTable, rankLabels } from "./sources.js";

const MAX_POINTS = 16;

const VERTEX = `#version 300 es
in vec2 corner;
void main() { gl_Position = vec4(corner, 0.0, 1.0); }`;

const FRAGMENT = `#version 300 es
precision highp float;
precision highp int;
precision highp sampler3D;
uniform sampler3D volume;
uniform ivec3 extent;          // the level's voxels
uniform ivec3 origin;          // the level voxel of texel (0, 0, 0): a part of a level
uniform ivec3 texels;          // the texture's size
uniform vec3 factors;          // its xy, xy, z factors
uniform vec3 spacing;
uniform vec3 boxLow, boxHigh;  // world bounds of the crop
uniform vec3 eye, forward, up, right;
uniform float halfTan, parallelScale;
uniform bool parallel;
uniform vec2 size;             // frame width, height
uniform float worldStep;
uniform uint seed;
uniform bool mip;
uniform bool planar;           // a crop one plane thick: drawn as that plane (render/src/plane.rs)
uniform vec3 background;
uniform int colorCount, opacityCount;
uniform vec4 colors[${MAX_POINTS}];   // value, r, g, b
uniform vec2 opacities[${MAX_POINTS}]; // value, a
uniform float unitDistance;
uniform bool iso;              // isosurfaces (render/src/iso.rs) instead of compositing
uniform int isoCount;
uniform vec2 isoLevels[8];     // value, opacity
uniform vec3 isoColours[8];
uniform bool masked;           // a source finder's mask shown (render/src/labels.rs)
uniform highp usampler3D ranks; // per texel the rank of its label (0: no source)
uniform sampler2D entries;     // per rank [r, g, b, shown] (r < 0: the transfer function's)
uniform float dim;
out vec4 outColor;

uint pcg(uint x) {
  uint state = x * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}

vec3 colorOf(float v) {
  if (v <= colors[0].x) return colors[0].yzw;
  for (int i = 1; i < ${MAX_POINTS}; i++) {
    if (i >= colorCount) break;
    if (v < colors[i].x) {
      float span = colors[i].x - colors[i - 1].x;
      float t = span > 0.0 ? (v - colors[i - 1].x) / span : 1.0;
      return mix(colors[i - 1].yzw, colors[i].yzw, t);
    }
  }
  return colors[colorCount - 1].yzw;
}

float opacityOf(float v) {
  if (v <= opacities[0].x) return opacities[0].y;
  for (int i = 1; i < ${MAX_POINTS}; i++) {
    if (i >= opacityCount) break;
    if (v < opacities[i].x) {
      float span = opacities[i].x - opacities[i - 1].x;
      float t = span > 0.0 ? (v - opacities[i - 1].x) / span : 1.0;
      return mix(opacities[i - 1].y, opacities[i].y, t);
    }
  }
  return opacities[opacityCount - 1].y;
}

// The mask's entry at world point p: the label of the nearest voxel (the blank rule's).
vec4 entryAt(vec3 p) {
  vec3 u = (p / spacing - (factors - 1.0) * 0.5) / factors;
  vec3 position = clamp(u, vec3(0.0), vec3(extent - 1));
  ivec3 l = ivec3(floor(position));
  vec3 w = position - floor(position);
  ivec3 h = min(l + 1, extent - 1);
  ivec3 nearest = ivec3(w.x < 0.5 ? l.x : h.x, w.y < 0.5 ? l.y : h.y, w.z < 0.5 ? l.z : h.z);
  uint rank = texelFetch(ranks, clamp(nearest - origin, ivec3(0), texels - 1), 0).r;
  return texelFetch(entries, ivec2(int(rank % 1024u), int(rank / 1024u)), 0);
}

// A sample's colour and opacity (step-corrected by the caller) through the mask.
vec4 masking(vec3 p, vec3 c, float a) {
  if (!masked) return vec4(c, a);
  vec4 e = entryAt(p);
  if (e.w > 0.0) return vec4(e.x >= 0.0 ? e.rgb : c, a);
  return vec4(c, a * dim);
}

// The sample at world point p, or NaN (returned as a flag) by the protocol's rule.
bool sampleAt(vec3 p, out float value) {
  vec3 u = (p / spacing - (factors - 1.0) * 0.5) / factors;
  vec3 last = vec3(extent - 1);
  vec3 position = clamp(u, vec3(0.0), last);
  vec3 low = floor(position);
  vec3 w = position - low;
  ivec3 l = ivec3(low);
  ivec3 h = min(l + 1, extent - 1);
  ivec3 nearest = ivec3(w.x < 0.5 ? l.x : h.x, w.y < 0.5 ? l.y : h.y, w.z < 0.5 ? l.z : h.z);
  float centre = texelFetch(volume, clamp(nearest - origin, ivec3(0), texels - 1), 0).r;
  if (isnan(centre)) return false;
  float sum = 0.0, total = 0.0;
  for (int corner = 0; corner < 8; corner++) {
    ivec3 pick = ivec3(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
    ivec3 at = ivec3(pick.x == 1 ? h.x : l.x, pick.y == 1 ? h.y : l.y, pick.z == 1 ? h.z : l.z);
    vec3 f = mix(1.0 - w, w, vec3(pick));
    float weight = f.x * f.y * f.z;
    float v = texelFetch(volume, clamp(at - origin, ivec3(0), texels - 1), 0).r;
    if (weight > 0.0 && !isnan(v)) { sum += weight * v; total += weight; }
  }
  if (total <= 0.0) return false;
  value = sum / total;
  return true;
}

// The field's gradient at p by central differences half a voxel either way (one-sided where a
// side is blank), per world unit: the normal of an isosurface.
vec3 gradientAt(vec3 p) {
  vec3 half_ = 0.5 * factors * spacing;
  float centre;
  bool haveCentre = sampleAt(p, centre);
  vec3 g = vec3(0.0);
  for (int axis = 0; axis < 3; axis++) {
    vec3 offset = vec3(0.0);
    offset[axis] = half_[axis];
    float plus, minus;
    bool hasPlus = sampleAt(p + offset, plus), hasMinus = sampleAt(p - offset, minus);
    if (hasPlus && hasMinus) g[axis] = (plus - minus) / (2.0 * half_[axis]);
    else if (hasPlus && haveCentre) g[axis] = (plus - centre) / half_[axis];
    else if (hasMinus && haveCentre) g[axis] = (centre - minus) / half_[axis];
  }
  return g;
}

// Blinn–Phong with a headlight (iso.rs's weights).
vec3 lit(vec3 colour, vec3 g, vec3 direction) {
  float len = length(g);
  float facing = len > 0.0 ? abs(dot(g / len, -direction)) : 1.0;
  return colour * (0.25 + 0.75 * facing) + vec3(0.25 * pow(facing, 32.0));
}

void main() {
  float column = gl_FragCoord.x - 0.5;
  float row = size.y - gl_FragCoord.y - 0.5;   // row 0 at the top, as the server's frames
  float aspect = size.x / size.y;
  float ndcX = 2.0 * (column + 0.5) / size.x - 1.0;
  float ndcY = 1.0 - 2.0 * (row + 0.5) / size.y;
  vec3 origin, direction;
  if (parallel) {
    origin = eye + parallelScale * (ndcY * up + ndcX * aspect * right);
    direction = forward;
  } else {
    origin = eye;
    direction = normalize(forward + halfTan * (ndcY * up + ndcX * aspect * right));
  }
  vec3 inverse = 1.0 / direction;
  vec3 a = (boxLow - origin) * inverse, b = (boxHigh - origin) * inverse;
  vec3 near = min(a, b), far = max(a, b);
  float enter = max(max(max(near.x, near.y), near.z), 0.0);
  float leave = min(min(far.x, far.y), far.z);
  if (enter > leave) { outColor = vec4(background, 1.0); return; }
  if (planar) {
    float v;
    if (!sampleAt(origin + enter * direction, v)) { outColor = vec4(background, 1.0); return; }
    vec4 s = masking(origin + enter * direction, colorOf(v), opacityOf(v));
    outColor = vec4(s.a * s.rgb + (1.0 - s.a) * background, 1.0);
    return;
  }
  uint h = pcg(pcg(uint(column) ^ pcg(uint(row))) ^ seed);
  float t = enter + float(h >> 8u) / 16777216.0 * worldStep;
  if (iso) {
    vec3 color = vec3(0.0);
    float alpha = 0.0;
    bool havePrevious = false;
    float tBefore = 0.0, before = 0.0;
    vec3 voxel = factors * spacing;
    float stopT = 1e-3 * min(min(voxel.x, voxel.y), voxel.z);
    for (int i = 0; i < 16384; i++) {
      if (t > leave || alpha >= 0.995) break;
      float v;
      if (!sampleAt(origin + t * direction, v)) {
        havePrevious = false;
      } else {
        if (havePrevious) {
          float at[8];
          int which[8];
          int n = 0;
          for (int l = 0; l < 8; l++) {
            if (l >= isoCount) break;
            float level = isoLevels[l].x;
            if ((before >= level) == (v >= level)) continue;
            float a = tBefore, b = t;
            bool insideA = before >= level, blank = false;
            for (int k = 0; k < 40; k++) {
              if (b - a <= stopT) break;
              float m = 0.5 * (a + b), fm;
              if (!sampleAt(origin + m * direction, fm)) { blank = true; break; }
              if ((fm >= level) == insideA) a = m; else b = m;
            }
            if (blank) continue;
            // In the order the ray meets them.
            float crossing = 0.5 * (a + b);
            int j = n;
            while (j > 0 && at[j - 1] > crossing) { at[j] = at[j - 1]; which[j] = which[j - 1]; j--; }
            at[j] = crossing;
            which[j] = l;
            n++;
          }
          for (int c = 0; c < 8; c++) {
            if (c >= n) break;
            vec3 p = origin + at[c] * direction;
            float a = isoLevels[which[c]].y;
            color += (1.0 - alpha) * a * lit(isoColours[which[c]], gradientAt(p), direction);
            alpha += (1.0 - alpha) * a;
          }
        }
        havePrevious = true;
        tBefore = t;
        before = v;
      }
      t += worldStep;
    }
    outColor = vec4(color + (1.0 - alpha) * background, 1.0);
    return;
  }
  if (mip) {
    float maximum = -3.4e38;
    bool any = false;
    vec3 at = vec3(0.0);
    for (int i = 0; i < 16384; i++) {
      if (t > leave) break;
      float v;
      vec3 p = origin + t * direction;
      // With a mask, the maximum over the shown sources' samples only.
      if ((!masked || entryAt(p).w > 0.0) && sampleAt(p, v) && v > maximum) { maximum = v; any = true; at = p; }
      t += worldStep;
    }
    if (!any) { outColor = vec4(background, 1.0); return; }
    float alpha = opacityOf(maximum);
    vec3 c = colorOf(maximum);
    if (masked) { vec4 e = entryAt(at); if (e.x >= 0.0) c = e.rgb; }
    outColor = vec4(alpha * c + (1.0 - alpha) * background, 1.0);
    return;
  }
  vec3 color = vec3(0.0);
  float alpha = 0.0;
  float exponent = worldStep / unitDistance;
  for (int i = 0; i < 16384; i++) {
    if (t > leave || alpha >= 0.995) break;
    float v;
    if (sampleAt(origin + t * direction, v)) {
      vec4 s = masking(origin + t * direction, colorOf(v), 1.0 - pow(1.0 - opacityOf(v), exponent));
      color += (1.0 - alpha) * s.a * s.rgb;
      alpha += (1.0 - alpha) * s.a;
    }
    t += worldStep;
  }
  outColor = vec4(color + (1.0 - alpha) * background, 1.0);
}`;

/**
 * A level of the cube, assembled from its bricks.
 * @typedef {object} ProxyLevel
 * @property {number} xy
 * @property {number} z
 * @property {[number, number, number]} dimensions of `values`
 * @property {Float32Array} values x fastest
 * @property {[number, number, number]} [origin] the level voxel of `values[0]` when they
 *   are a part of the level (a crop's bricks), else (0, 0, 0)
 * @property {[number, number, number]} [levelDimensions] the whole level's, when a part
 * @property {Uint32Array} [labels] the selection's mask labels over the same voxels, when it
 *   has a mask
 */

/**
 * @param {number[]} a
 * @param {number[]} b
 */
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
/** @param {number[]} a @param {number[]} b */
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
/** @param {number[]} a */
const normalise = (a) => {
  const length = Math.hypot(a[0], a[1], a[2]);
  return a.map((v) => v / length);
};

/**
 * Where the ray of pixel (`column`, `row`) of `view` (an Image request) shows emission in
 * `level`: the distance along the view direction from the eye where the accumulated opacity
 * first reaches one half (MIP: where the maximum is, when it is at least half opaque), or
 * Infinity — what the server's depth image holds for that pixel (`depth` in the Image
 * request), marched here in the same way as the shader above marches the proxy, on the CPU
 * for the few pixels a client asks about (its markers).
 * @param {ProxyLevel} level
 * @param {Record<string, any>} view
 * @param {[number, number, number]} cube full-resolution dimensions (for the default crop)
 * @param {number} column @param {number} row integer pixel of the view's frame
 * @returns {number}
 */
export function depthAt(level, view, cube, column, row) {
  const spacing = view.spacing ?? [1, 1, 1];
  const crop = view.crop ?? [0, cube[0], 0, cube[1], 0, cube[2]];
  const factors = [level.xy, level.xy, level.z];
  const camera = view.camera;
  const { forward, up, right } = cameraFrame(camera);
  const { width, height } = view;
  const ndcX = (2 * (column + 0.5)) / width - 1;
  const ndcY = 1 - (2 * (row + 0.5)) / height;
  const aspect = width / height;
  const across = [0, 1, 2].map((k) => ndcY * up[k] + ndcX * aspect * right[k]);
  /** @type {number[]} */ let origin;
  /** @type {number[]} */ let direction;
  if (camera.parallel) {
    origin = camera.position.map((/** @type {number} */ v, /** @type {number} */ k) => v + (camera.parallel_scale ?? 1) * across[k]);
    direction = forward;
  } else {
    const halfTan = Math.tan(((camera.view_angle ?? 30) * Math.PI) / 360);
    origin = camera.position;
    direction = normalise(forward.map((v, k) => v + halfTan * across[k]));
  }
  const low = [crop[0] * spacing[0], crop[2] * spacing[1], crop[4] * spacing[2]];
  const high = [(crop[1] - 1) * spacing[0], (crop[3] - 1) * spacing[1], (crop[5] - 1) * spacing[2]];
  let enter = 0;
  let leave = Infinity;
  for (let k = 0; k < 3; k++) {
    if (Math.abs(direction[k]) < 1e-300) {
      if (origin[k] < low[k] || origin[k] > high[k]) return Infinity;
      continue;
    }
    const a = (low[k] - origin[k]) / direction[k];
    const b = (high[k] - origin[k]) / direction[k];
    enter = Math.max(enter, Math.min(a, b));
    leave = Math.min(leave, Math.max(a, b));
  }
  if (enter > leave) return Infinity;
  const extent = level.levelDimensions ?? level.dimensions;
  const start = level.origin ?? [0, 0, 0];
  const [tx, ty, tz] = level.dimensions;
  const texel = (/** @type {number} */ x, /** @type {number} */ y, /** @type {number} */ z) => {
    const [cx, cy, cz] = [Math.min(Math.max(x - start[0], 0), tx - 1), Math.min(Math.max(y - start[1], 0), ty - 1), Math.min(Math.max(z - start[2], 0), tz - 1)];
    return level.values[cx + tx * (cy + ty * cz)];
  };
  const sample = (/** @type {number[]} */ p) => {
    const position = [0, 1, 2].map((k) => Math.min(Math.max((p[k] / spacing[k] - (factors[k] - 1) * 0.5) / factors[k], 0), extent[k] - 1));
    const l = position.map(Math.floor);
    const h = l.map((v, k) => Math.min(v + 1, extent[k] - 1));
    const w = position.map((v, k) => v - l[k]);
    const pick = (/** @type {number} */ k, /** @type {boolean} */ upper) => (upper ? h[k] : l[k]);
    if (Number.isNaN(texel(pick(0, w[0] >= 0.5), pick(1, w[1] >= 0.5), pick(2, w[2] >= 0.5)))) return NaN;
    let sum = 0;
    let total = 0;
    for (let corner = 0; corner < 8; corner++) {
      const bits = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
      const weight = bits.reduce((product, bit, k) => product * (bit ? w[k] : 1 - w[k]), 1);
      const v = texel(pick(0, bits[0] === 1), pick(1, bits[1] === 1), pick(2, bits[2] === 1));
      if (weight > 0 && !Number.isNaN(v)) {
        sum += weight * v;
        total += weight;
      }
    }
    return total > 0 ? sum / total : NaN;
  };
  const side = Math.min(factors[0] * spacing[0], factors[1] * spacing[1], factors[2] * spacing[2]);
  const step = (view.step ?? 0.5) * side;
  const seed = view.jitter_seed ?? 0;
  const hash = (/** @type {number} */ x) => {
    const state = (Math.imul(x >>> 0, 747796405) + 2891336453) >>> 0;
    const word = Math.imul(((state >>> ((state >>> 28) + 4)) ^ state) >>> 0, 277803737) >>> 0;
    return ((word >>> 22) ^ word) >>> 0;
  };
  let t = enter + ((hash(hash(column ^ hash(row)) ^ seed) >>> 8) / 16777216) * step;
  const transfer = view.transfer_function;
  const opacityAt = (/** @type {number} */ v) => pointsAt(transfer.opacity, v);
  const depthOf = (/** @type {number} */ at) => dot([0, 1, 2].map((k) => origin[k] + at * direction[k] - camera.position[k]), forward);
  if (isPlane(crop)) {
    const v = sample([0, 1, 2].map((k) => origin[k] + enter * direction[k]));
    return !Number.isNaN(v) && opacityAt(v) >= 0.5 ? depthOf(enter) : Infinity;
  }
  if (view.mode === "iso") {
    // The first crossing that brings the opacity to one half (render/src/iso.rs), found as
    // the shader finds it.
    const levels = (view.iso?.levels ?? []).slice(0, 8);
    const stop = 1e-3 * side;
    let alpha = 0;
    /** @type {[number, number] | null} */
    let previous = null;
    for (; t <= leave; t += step) {
      const v = sample([0, 1, 2].map((k) => origin[k] + t * direction[k]));
      if (Number.isNaN(v)) {
        previous = null;
        continue;
      }
      if (previous) {
        const [before, valueBefore] = previous;
        /** @type {[number, number][]} */
        const crossings = [];
        for (const level of levels) {
          if ((valueBefore >= level[0]) === (v >= level[0])) continue;
          let [a, b] = [before, t];
          let blank = false;
          while (b - a > stop) {
            const m = 0.5 * (a + b);
            const fm = sample([0, 1, 2].map((k) => origin[k] + m * direction[k]));
            if (Number.isNaN(fm)) { blank = true; break; }
            if ((fm >= level[0]) === (valueBefore >= level[0])) a = m;
            else b = m;
          }
          if (!blank) crossings.push([0.5 * (a + b), level[4]]);
        }
        crossings.sort((p, q) => p[0] - q[0]);
        for (const [at, opacity] of crossings) {
          alpha += (1 - alpha) * opacity;
          if (alpha >= 0.5) return depthOf(at);
        }
      }
      previous = [t, v];
    }
    return Infinity;
  }
  if (view.mode === "mip") {
    const last = Math.max(transfer.colors[transfer.colors.length - 1][0], transfer.opacity[transfer.opacity.length - 1][0]);
    let maximum = -Infinity;
    let foundAt = -1;
    let saturatedAt = -1;
    for (; t <= leave; t += step) {
      const v = sample([0, 1, 2].map((k) => origin[k] + t * direction[k]));
      if (Number.isNaN(v)) continue;
      if (foundAt < 0 || v > maximum) [maximum, foundAt] = [v, t];
      if (v >= last && saturatedAt < 0) saturatedAt = t;
    }
    if (foundAt < 0 || opacityAt(maximum) < 0.5) return Infinity;
    return depthOf(saturatedAt >= 0 ? Math.min(foundAt, saturatedAt) : foundAt);
  }
  const exponent = step / (transfer.unit_distance ?? 1);
  let alpha = 0;
  for (; t <= leave; t += step) {
    const v = sample([0, 1, 2].map((k) => origin[k] + t * direction[k]));
    if (Number.isNaN(v)) continue;
    alpha += (1 - alpha) * (1 - Math.pow(1 - opacityAt(v), exponent));
    if (alpha >= 0.5) return depthOf(t);
  }
  return Infinity;
}

/**
 * Whether a crop is one plane thick along z (a 2-D image, one channel): the proxy draws it as
 * that plane, by the server's rule (`render/src/plane.rs`), instead of marching a box with no
 * depth.
 * @param {number[]} crop
 */
export function isPlane(crop) {
  return crop[5] - crop[4] === 1 && (crop[1] - crop[0] > 1 || crop[3] - crop[2] > 1);
}

/** A piecewise-linear function of `[value, …, y]` points at `v`, clamped (the last component). */
function pointsAt(/** @type {number[][]} */ points, /** @type {number} */ v) {
  const y = (/** @type {number[]} */ p) => p[p.length - 1];
  if (v <= points[0][0]) return y(points[0]);
  for (let i = 1; i < points.length; i++) {
    if (v < points[i][0]) {
      const span = points[i][0] - points[i - 1][0];
      const f = span > 0 ? (v - points[i - 1][0]) / span : 1;
      return y(points[i - 1]) + f * (y(points[i]) - y(points[i - 1]));
    }
  }
  return y(points[points.length - 1]);
}

/**
 * The camera's orthonormal frame as the renderers make it (VTK's: view up made orthogonal to
 * the view direction).
 * @param {{position: number[], focal_point: number[], view_up: number[]}} camera
 */
function cameraFrame(camera) {
  const forward = normalise(camera.focal_point.map((v, i) => v - camera.position[i]));
  const along = dot(camera.view_up, forward);
  const up = normalise(camera.view_up.map((v, i) => v - along * forward[i]));
  return { forward, up, right: cross(forward, up) };
}

/** Copies a decoded brick into its level. */
export function placeBrick(/** @type {ProxyLevel} */ level, /** @type {import("./client.js").VolumeBrick} */ brick) {
  const [X, Y] = level.dimensions;
  const [nx, ny, nz] = brick.dimensions;
  const start = level.origin ?? [0, 0, 0];
  const [ox, oy, oz] = [0, 1, 2].map((i) => brick.origin[i] - start[i]);
  for (let z = 0; z < nz; z++) {
    for (let y = 0; y < ny; y++) {
      const from = nx * (y + ny * z);
      level.values.set(brick.values.subarray(from, from + nx), ox + X * (oy + y + Y * (oz + z)));
      if (level.labels && brick.labels) level.labels.set(brick.labels.subarray(from, from + nx), ox + X * (oy + y + Y * (oz + z)));
    }
  }
}

/**
 * The textures of a level's mask: its labels by rank (R32UI) and, for the mask view last drawn,
 * the rank table.
 * @typedef {object} MaskTextures
 * @property {WebGLTexture | null} ranks
 * @property {number[]} labels sorted, the rank table's order
 * @property {WebGLTexture | null} entries
 * @property {string} drawn the mask view the table was made for (JSON)
 */

export class ProxyRenderer {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{maxTextureSize?: number}} [options] a lower 3-D texture limit than the device's
   *   (to try how a viewer copes with a small device)
   */
  constructor(canvas, options = {}) {
    const gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
    if (!gl) throw new Error("this browser has no WebGL2");
    this.gl = gl;
    this.canvas = canvas;
    /** The largest 3-D texture side this device takes. */
    this.maxTextureSize = Math.min(/** @type {number} */ (gl.getParameter(gl.MAX_3D_TEXTURE_SIZE)), options.maxTextureSize ?? Infinity);
    const compile = (/** @type {number} */ type, /** @type {string} */ source) => {
      const shader = /** @type {WebGLShader} */ (gl.createShader(type));
      gl.shaderSource(shader, source);
      gl.compileShader(shader);
      if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(`shader: ${gl.getShaderInfoLog(shader)}`);
      return shader;
    };
    const program = /** @type {WebGLProgram} */ (gl.createProgram());
    gl.attachShader(program, compile(gl.VERTEX_SHADER, VERTEX));
    gl.attachShader(program, compile(gl.FRAGMENT_SHADER, FRAGMENT));
    gl.linkProgram(program);
    if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(`program: ${gl.getProgramInfoLog(program)}`);
    this.program = program;
    const buffer = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 3, -1, -1, 3]), gl.STATIC_DRAW);
    const corner = gl.getAttribLocation(program, "corner");
    gl.enableVertexAttribArray(corner);
    gl.vertexAttribPointer(corner, 2, gl.FLOAT, false, 0, 0);
    this.texture = gl.createTexture();
    /** @type {ProxyLevel | null} */
    this.level = null;
    /** A coarser level to draw while the user moves, when the level above is too slow. */
    /** @type {{level: ProxyLevel, texture: WebGLTexture | null, mask: MaskTextures | null} | null} */
    this.motion = null;
    /** The shown level's mask textures, when it has labels. @type {MaskTextures | null} */
    this.mask = null;
    // Sampler units of other types than the volume's need textures of their own kind bound,
    // masked or not.
    /** @private */ this.blank = {
      ranks: this.integerTexture(new Uint32Array(1), [1, 1, 1]),
      entries: this.tableTexture(null, { data: new Float32Array(4), width: 1, height: 1 }),
    };
  }

  /**
   * @private
   * @param {Uint32Array} values @param {[number, number, number]} dimensions
   * @param {WebGLTexture | null} [reuse]
   */
  integerTexture(values, dimensions, reuse) {
    const gl = this.gl;
    const texture = reuse ?? gl.createTexture();
    gl.bindTexture(gl.TEXTURE_3D, texture);
    gl.texParameteri(gl.TEXTURE_3D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_3D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texImage3D(gl.TEXTURE_3D, 0, gl.R32UI, dimensions[0], dimensions[1], dimensions[2], 0, gl.RED_INTEGER, gl.UNSIGNED_INT, values);
    return texture;
  }

  /**
   * @private
   * @param {WebGLTexture | null} reuse
   * @param {{data: Float32Array, width: number, height: number}} table
   */
  tableTexture(reuse, table) {
    const gl = this.gl;
    const texture = reuse ?? gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, texture);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, table.width, table.height, 0, gl.RGBA, gl.FLOAT, table.data);
    return texture;
  }

  /**
   * The mask textures of `level` (made again in `reuse`'s textures), or null without labels.
   * @private
   * @param {ProxyLevel} level @param {MaskTextures | null} reuse
   * @returns {MaskTextures | null}
   */
  maskTextures(level, reuse) {
    if (!level.labels) return reuse;
    const { labels, ranks } = rankLabels(level.labels);
    return {
      ranks: this.integerTexture(ranks, level.dimensions, reuse?.ranks),
      labels,
      entries: reuse?.entries ?? this.gl.createTexture(),
      drawn: "",
    };
  }

  /** Whether a level fits this device's 3-D texture limit. */
  fits(/** @type {[number, number, number]} */ dimensions) {
    return dimensions.every((d) => d <= this.maxTextureSize);
  }

  /** Uploads a level (replacing the one shown). */
  setLevel(/** @type {ProxyLevel} */ level) {
    this.upload(this.texture, level);
    this.mask = this.maskTextures(level, this.mask);
    this.level = level;
  }

  /** Uploads the level `render(…, {motion: true})` draws (null: none). */
  setMotionLevel(/** @type {ProxyLevel | null} */ level) {
    if (!level) {
      this.motion = null;
      return;
    }
    const texture = this.motion?.texture ?? this.gl.createTexture();
    this.upload(texture, level);
    this.motion = { level, texture, mask: this.maskTextures(level, this.motion?.mask ?? null) };
  }

  /**
   * @param {WebGLTexture | null} texture
   * @param {ProxyLevel} level
   */
  upload(texture, level) {
    if (!this.fits(level.dimensions)) throw new Error(`a ${level.dimensions.join("×")} level exceeds this device's 3-D texture limit (${this.maxTextureSize})`);
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_3D, texture);
    gl.texParameteri(gl.TEXTURE_3D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_3D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    const [x, y, z] = level.dimensions;
    gl.texImage3D(gl.TEXTURE_3D, 0, gl.R32F, x, y, z, 0, gl.RED, gl.FLOAT, level.values);
  }

  /**
   * Draws `view` (an Image request: width/height, camera, transfer_function, mode, crop,
   * spacing, background, step, jitter_seed) of the level uploaded, at the canvas's size.
   * @param {Record<string, any>} view
   * @param {[number, number, number]} cube full-resolution dimensions (for the default crop)
   * @param {{motion?: boolean}} [options] draw the motion level (`setMotionLevel`) if there is one
   */
  render(view, cube, options = {}) {
    const chosen = options.motion && this.motion ? this.motion : { level: this.level, texture: this.texture, mask: this.mask };
    const level = chosen.level;
    if (!level) return;
    const gl = this.gl;
    const { width, height } = this.canvas;
    gl.viewport(0, 0, width, height);
    gl.useProgram(this.program);
    const u = (/** @type {string} */ name) => gl.getUniformLocation(this.program, name);
    const spacing = view.spacing ?? [1, 1, 1];
    const crop = view.crop ?? [0, cube[0], 0, cube[1], 0, cube[2]];
    const factors = [level.xy, level.xy, level.z];
    const camera = view.camera;
    const { forward, up, right } = cameraFrame(camera);
    const transfer = view.transfer_function;
    const colors = transfer.colors.slice(0, MAX_POINTS);
    const opacities = transfer.opacity.slice(0, MAX_POINTS);
    gl.uniform1i(u("volume"), 0);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_3D, chosen.texture);
    gl.uniform3i(u("extent"), ...(level.levelDimensions ?? level.dimensions));
    gl.uniform3i(u("origin"), ...(level.origin ?? [0, 0, 0]));
    gl.uniform3i(u("texels"), ...level.dimensions);
    gl.uniform3f(u("factors"), factors[0], factors[1], factors[2]);
    gl.uniform3f(u("spacing"), spacing[0], spacing[1], spacing[2]);
    gl.uniform3f(u("boxLow"), crop[0] * spacing[0], crop[2] * spacing[1], crop[4] * spacing[2]);
    gl.uniform3f(u("boxHigh"), (crop[1] - 1) * spacing[0], (crop[3] - 1) * spacing[1], (crop[5] - 1) * spacing[2]);
    gl.uniform3f(u("eye"), camera.position[0], camera.position[1], camera.position[2]);
    gl.uniform3f(u("forward"), forward[0], forward[1], forward[2]);
    gl.uniform3f(u("up"), up[0], up[1], up[2]);
    gl.uniform3f(u("right"), right[0], right[1], right[2]);
    gl.uniform1f(u("halfTan"), Math.tan(((camera.view_angle ?? 30) * Math.PI) / 360));
    gl.uniform1i(u("parallel"), camera.parallel ? 1 : 0);
    gl.uniform1f(u("parallelScale"), camera.parallel_scale ?? 1);
    gl.uniform2f(u("size"), width, height);
    const side = Math.min(factors[0] * spacing[0], factors[1] * spacing[1], factors[2] * spacing[2]);
    gl.uniform1f(u("worldStep"), (view.step ?? 0.5) * side);
    gl.uniform1ui(u("seed"), view.jitter_seed ?? 0);
    gl.uniform1i(u("mip"), view.mode === "mip" ? 1 : 0);
    const levels = view.mode === "iso" ? (view.iso?.levels ?? []).slice(0, 8) : [];
    gl.uniform1i(u("iso"), view.mode === "iso" ? 1 : 0);
    gl.uniform1i(u("isoCount"), levels.length);
    const pad = (/** @type {number[]} */ values, /** @type {number} */ width) => new Float32Array([...values, ...Array(width * 8 - values.length).fill(0)]);
    gl.uniform2fv(u("isoLevels"), pad(levels.flatMap((/** @type {number[]} */ l) => [l[0], l[4]]), 2));
    gl.uniform3fv(u("isoColours"), pad(levels.flatMap((/** @type {number[]} */ l) => [l[1], l[2], l[3]]), 3));
    gl.uniform1i(u("planar"), isPlane(crop) ? 1 : 0);
    const background = view.background ?? [0, 0, 0];
    gl.uniform3f(u("background"), background[0], background[1], background[2]);
    gl.uniform1i(u("colorCount"), colors.length);
    gl.uniform1i(u("opacityCount"), opacities.length);
    gl.uniform4fv(u("colors"), new Float32Array(colors.flat().concat(Array(4 * (MAX_POINTS - colors.length)).fill(0))));
    gl.uniform2fv(u("opacities"), new Float32Array(opacities.flat().concat(Array(2 * (MAX_POINTS - opacities.length)).fill(0))));
    gl.uniform1f(u("unitDistance"), transfer.unit_distance ?? 1);
    const mask = view.mask && level.labels ? chosen.mask : null;
    if (mask) {
      const drawn = JSON.stringify(view.mask);
      if (mask.drawn !== drawn) {
        this.tableTexture(mask.entries, entryTable(mask.labels, view.mask));
        mask.drawn = drawn;
      }
    }
    gl.uniform1i(u("masked"), mask ? 1 : 0);
    gl.uniform1f(u("dim"), view.mask?.dim ?? 0.15);
    gl.uniform1i(u("ranks"), 1);
    gl.activeTexture(gl.TEXTURE1);
    gl.bindTexture(gl.TEXTURE_3D, mask ? mask.ranks : this.blank.ranks);
    gl.uniform1i(u("entries"), 2);
    gl.activeTexture(gl.TEXTURE2);
    gl.bindTexture(gl.TEXTURE_2D, mask ? mask.entries : this.blank.entries);
    gl.activeTexture(gl.TEXTURE0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  /**
   * The depth of pixel (`column`, `row`) of `view` in the level shown ({@link depthAt}).
   * @param {Record<string, any>} view @param {[number, number, number]} cube
   * @param {number} column @param {number} row
   */
  depthAt(view, cube, column, row) {
    return this.level ? depthAt(this.level, view, cube, column, row) : Infinity;
  }

  /** The frame drawn, RGBA rows top to bottom (as the server's). */
  pixels() {
    const gl = this.gl;
    const { width, height } = this.canvas;
    const data = new Uint8Array(width * height * 4);
    gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, data);
    const flipped = new Uint8Array(data.length);
    for (let row = 0; row < height; row++) {
      flipped.set(data.subarray((height - 1 - row) * width * 4, (height - row) * width * 4), row * width * 4);
    }
    return flipped;
  }

  /** Lets the GPU's textures and program go (the view is disposed). */
  dispose() {
    const gl = this.gl;
    gl.deleteTexture(this.texture);
    if (this.motion?.texture) gl.deleteTexture(this.motion.texture);
    for (const mask of [this.mask, this.motion?.mask, this.blank]) {
      if (mask) for (const texture of [mask.ranks, mask.entries]) gl.deleteTexture(texture);
    }
    this.mask = null;
    gl.deleteProgram(this.program);
    this.level = null;
    this.motion = null;
    gl.getExtension("WEBGL_lose_context")?.loseContext();
  }
}
