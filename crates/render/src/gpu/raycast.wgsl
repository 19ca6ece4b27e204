// The ray caster: one invocation per pixel. Keep in sync with `Uniforms` (gpu/layout.rs) and with
// the semantics of the CPU reference (reference.rs): the same rays, the same NaN rule, the same
// opacity correction and the same jitter.
//
// Written for Mesa's software renderers as much as for GPUs. llvmpipe and lavapipe run eight
// invocations in the lanes of one vector and execute both sides of every branch under a lane
// mask, and the body of every loop at least once even when no lane enters it. So the cost of
// a code path is paid whether or not a lane takes it: composite and MIP are separate pipelines
// (the `MIP` override), a sample takes one path with no branch around its fetches, and empty
// space is skipped in a loop of its own, so that a skip costs no sample.

struct Params {
    eye: vec4<f32>,
    forward: vec4<f32>,
    right: vec4<f32>,
    up: vec4<f32>,
    // World box drawn: first to last full-resolution voxel centre of the crop.
    low: vec4<f32>,
    high: vec4<f32>,
    spacing: vec4<f32>,
    // Level factors along x, y, z.
    factors: vec4<f32>,
    // Level voxel index of texel (0, 0, 0).
    origin: vec4<f32>,
    background: vec4<f32>,
    // x: tan(view_angle / 2) or parallel_scale, y: aspect, z: world step, w: unit distance.
    projection: vec4<f32>,
    // x: value of the first LUT entry, y: of the last, z: 1 when the frame has a depth image,
    // w: 1 for parallel projection.
    lut_range: vec4<f32>,
    // width, height, jitter seed, LUT entries.
    size: vec4<u32>,
    // Texture extent x, y, z; w: 1 when empty-space skipping is on.
    dims: vec4<u32>,
    // Block grid extent x, y, z (blocks of SKIP_BLOCK voxels); w: for MIP, the bits of the
    // largest value the transfer function shows as fully transparent (+inf when it shows none).
    grid: vec4<u32>,
    // x: 1 when a mask's sources are shown (labels.rs), y: the opacity factor outside them.
    mask: vec4<f32>,
};

// Edge of an empty-space-skipping block in texels, set from `gpu::SKIP_BLOCK`.
override SKIP_BLOCK: f32 = 4.0;
// Set by gpu/mod.rs where R32Float textures can be filtered: `volume` then holds the values with NaN
// replaced by 0 (±Inf by ±FLT_MAX), `mask` 1 where the value is not NaN, and one filtered fetch
// of each gives the renormalised trilinear mean of the non-NaN corners. Where filtering is not
// available the eight corners are loaded one by one. Both give the same result.
override FILTERED: bool = false;
// Set by gpu/mod.rs for maximum-intensity frames; composite (front to back) otherwise.
override MIP: bool = false;
// Set by gpu/mod.rs for isosurfaces (iso.rs): `lut` then holds per level [value, opacity, _, _]
// and [r, g, b, _], `size.w` levels, and `blocks` the distance to a block a level crosses.
override ISO: bool = false;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var volume: texture_3d<f32>;
@group(0) @binding(2) var<storage, read> lut: array<vec4<f32>>;
// The frame's RGBA words, then (when the frame has a depth image) its depths' f32 bits.
@group(0) @binding(3) var<storage, read_write> pixels: array<u32>;
// One word per block. For composite frames: its Chebyshev distance in blocks to the nearest
// block where some sample can have a non-zero opacity (0: this block may be visible), see
// `BlockRanges::empty_distance`; for MIP: the bits of the block's largest finite value (apron
// included; -inf when it has none).
@group(0) @binding(4) var<storage, read> blocks: array<u32>;
@group(0) @binding(5) var mask: texture_3d<f32>;
@group(0) @binding(6) var trilinear: sampler;
// A mask's labels by rank over the same texels (1×1×1 when none), and per rank what a sample
// there becomes: [r, g, b, shown] (r < 0: the transfer function's colour), see labels.rs.
@group(0) @binding(7) var ranks: texture_3d<u32>;
@group(0) @binding(8) var<storage, read> entries: array<vec4<f32>>;

// The mask's entry at a world point: the label of the nearest texel (the blank rule's).
fn entry_at(world: vec3<f32>) -> vec4<f32> {
    let last = vec3<f32>(params.dims.xyz) - vec3<f32>(1.0);
    let position = clamp(local_index(world), vec3<f32>(0.0), last);
    let nearest = min(vec3<i32>(floor(position + vec3<f32>(0.5))), vec3<i32>(params.dims.xyz) - vec3<i32>(1));
    return entries[textureLoad(ranks, nearest, 0).r];
}

// NaN by its bits: `v != v` may be folded away by shader compilers.
fn is_nan(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7fffffffu) > 0x7f800000u;
}

// Continuous texel index of a world point (texel centres at integers).
fn local_index(world: vec3<f32>) -> vec3<f32> {
    let f = params.factors.xyz;
    return (world / params.spacing.xyz - (f - vec3<f32>(1.0)) * 0.5) / f - params.origin.xyz;
}

// x: the sample, y: 1 when valid (0 for NaN): the trilinear mean of the non-NaN corners with a
// non-zero weight, or invalid when the nearest corner is NaN.
fn sample_at(world: vec3<f32>) -> vec2<f32> {
    let u = local_index(world);
    let last = vec3<f32>(params.dims.xyz) - vec3<f32>(1.0);
    let position = clamp(u, vec3<f32>(0.0), last);
    if (FILTERED) {
        // Round half up, as the corner selection below picks the upper corner at weight 0.5.
        let nearest = vec3<i32>(floor(position + vec3<f32>(0.5)));
        let coordinate = (position + vec3<f32>(0.5)) / vec3<f32>(params.dims.xyz);
        let valid = textureLoad(mask, nearest, 0).r;
        let weight = textureSampleLevel(mask, trilinear, coordinate, 0.0).r;
        let sum = textureSampleLevel(volume, trilinear, coordinate, 0.0).r;
        if (valid < 0.5 || weight <= 0.0) {
            return vec2<f32>(0.0, 0.0);
        }
        return vec2<f32>(sum / weight, 1.0);
    }
    let low = vec3<i32>(floor(position));
    let high = min(low + vec3<i32>(1), vec3<i32>(params.dims.xyz) - vec3<i32>(1));
    let w = position - floor(position);
    let values = array<f32, 8>(
        textureLoad(volume, vec3<i32>(low.x, low.y, low.z), 0).r,
        textureLoad(volume, vec3<i32>(high.x, low.y, low.z), 0).r,
        textureLoad(volume, vec3<i32>(low.x, high.y, low.z), 0).r,
        textureLoad(volume, vec3<i32>(high.x, high.y, low.z), 0).r,
        textureLoad(volume, vec3<i32>(low.x, low.y, high.z), 0).r,
        textureLoad(volume, vec3<i32>(high.x, low.y, high.z), 0).r,
        textureLoad(volume, vec3<i32>(low.x, high.y, high.z), 0).r,
        textureLoad(volume, vec3<i32>(high.x, high.y, high.z), 0).r,
    );
    let v = vec3<f32>(1.0) - w;
    let weights = array<f32, 8>(
        v.x * v.y * v.z, w.x * v.y * v.z, v.x * w.y * v.z, w.x * w.y * v.z,
        v.x * v.y * w.z, w.x * v.y * w.z, v.x * w.y * w.z, w.x * w.y * w.z,
    );
    // Corner index bits: x 1, y 2, z 4; the nearest picks the upper corner at weight 0.5.
    let upper = w >= vec3<f32>(0.5);
    let nearest = u32(upper.x) | (u32(upper.y) << 1u) | (u32(upper.z) << 2u);
    var sum = 0.0;
    var total = 0.0;
    for (var corner = 0u; corner < 8u; corner++) {
        // A corner of weight 0 is left out even when NaN (0 · NaN would spread).
        let counted = weights[corner] > 0.0 && !is_nan(values[corner]);
        sum += select(0.0, weights[corner] * values[corner], counted);
        total += select(0.0, weights[corner], counted);
    }
    if (is_nan(values[nearest]) || total <= 0.0) {
        return vec2<f32>(0.0, 0.0);
    }
    return vec2<f32>(sum / total, 1.0);
}

// rgb: colour, a: opacity (over one step for composite frames, see `gpu::lookup_table`);
// piecewise linear between LUT entries, clamped.
fn transfer(value: f32) -> vec4<f32> {
    let entries = params.size.w;
    let span = params.lut_range.y - params.lut_range.x;
    var position = 0.0;
    if (span > 0.0) {
        position = clamp((value - params.lut_range.x) / span, 0.0, 1.0) * f32(entries - 1u);
    } else if (value >= params.lut_range.x) {
        position = f32(entries - 1u);
    }
    let i0 = u32(floor(position));
    let i1 = min(i0 + 1u, entries - 1u);
    return mix(lut[i0], lut[i1], position - floor(position));
}

fn hash(x: u32) -> u32 {
    // PCG output function (Jarzynski & Olano): the same on the CPU side.
    let state = x * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

fn jitter(column: u32, row: u32, seed: u32) -> f32 {
    let h = hash(hash(column ^ hash(row)) ^ seed);
    return f32(h >> 8u) / 16777216.0;
}

fn block_of(index_origin: vec3<f32>, index_direction: vec3<f32>, t: f32) -> vec3<u32> {
    let last = vec3<f32>(params.dims.xyz) - vec3<f32>(1.0);
    let u = clamp(index_origin + t * index_direction, vec3<f32>(0.0), last);
    return vec3<u32>(floor(floor(u) / SKIP_BLOCK));
}

// Index of the block's word in `blocks`.
fn block_index(block: vec3<u32>) -> u32 {
    return (block.z * params.grid.y + block.y) * params.grid.x + block.x;
}

// The ray parameter of the first sample (on the grid `t + k · step`) past the cube of blocks
// `reach` blocks around `block` (1: the block itself). Samples stay on the same grid, so a skip
// changes nothing but the work.
fn skip_past(block: vec3<u32>, reach: u32, t: f32, step: f32, index_origin: vec3<f32>,
             index_direction: vec3<f32>) -> f32 {
    let extent = f32(reach) * SKIP_BLOCK;
    var exit = 3.0e38;
    for (var axis = 0u; axis < 3u; axis++) {
        let d = index_direction[axis];
        let start = f32(block[axis]) * SKIP_BLOCK;
        if (d > 1e-30) {
            exit = min(exit, (start + extent - index_origin[axis]) / d);
        } else if (d < -1e-30) {
            exit = min(exit, (start + SKIP_BLOCK - extent - index_origin[axis]) / d);
        }
    }
    return t + max(1.0, ceil((exit - t) / step)) * step;
}

// The field's gradient at world point p, per world unit, by central differences half a voxel
// (`voxel`: the level's voxel in world units) either way, one-sided beside a blank (iso.rs).
fn gradient_at(p: vec3<f32>, voxel: vec3<f32>) -> vec3<f32> {
    let centre = sample_at(p);
    var g = vec3<f32>(0.0);
    for (var axis = 0u; axis < 3u; axis++) {
        var offset = vec3<f32>(0.0);
        offset[axis] = 0.5 * voxel[axis];
        let span = 0.5 * voxel[axis];
        let plus = sample_at(p + offset);
        let minus = sample_at(p - offset);
        if (plus.y > 0.5 && minus.y > 0.5) {
            g[axis] = (plus.x - minus.x) / (2.0 * span);
        } else if (plus.y > 0.5 && centre.y > 0.5) {
            g[axis] = (plus.x - centre.x) / span;
        } else if (minus.y > 0.5 && centre.y > 0.5) {
            g[axis] = (centre.x - minus.x) / span;
        }
    }
    return g;
}

// A surface of `colour` lit from the eye (Blinn–Phong with a headlight, iso.rs's weights).
fn lit(colour: vec3<f32>, g: vec3<f32>, direction: vec3<f32>) -> vec3<f32> {
    let len = length(g);
    var facing = 1.0;
    if (len > 0.0) {
        facing = abs(dot(g / len, -direction));
    }
    return colour * (0.25 + 0.75 * facing) + vec3<f32>(0.25 * pow(facing, 32.0));
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let width = params.size.x;
    let height = params.size.y;
    if (id.x >= width || id.y >= height) {
        return;
    }
    let ndc_x = 2.0 * (f32(id.x) + 0.5) / f32(width) - 1.0;
    let ndc_y = 1.0 - 2.0 * (f32(id.y) + 0.5) / f32(height);
    let across = ndc_y * params.up.xyz + ndc_x * params.projection.y * params.right.xyz;
    var origin = params.eye.xyz;
    var direction = params.forward.xyz;
    if (params.lut_range.w > 0.5) {
        origin = origin + params.projection.x * across;
    } else {
        direction = normalize(direction + params.projection.x * across);
    }

    // Slab intersection with the drawn box.
    var enter = 0.0;
    var leave = 3.0e38;
    var hit = true;
    for (var axis = 0u; axis < 3u; axis++) {
        let d = direction[axis];
        let o = origin[axis];
        if (abs(d) < 1e-30) {
            if (o < params.low[axis] || o > params.high[axis]) {
                hit = false;
            }
        } else {
            let a = (params.low[axis] - o) / d;
            let b = (params.high[axis] - o) / d;
            enter = max(enter, min(a, b));
            leave = min(leave, max(a, b));
        }
    }
    var color = params.background.rgb;
    // The ray parameter of what the depth image holds (see `Frame::depth`); negative: nothing
    // (samples start at t ≥ 0; an infinite constant would be a shader-creation error).
    var shown_at = -1.0;
    if (hit && enter <= leave) {
        let step = params.projection.z;
        var t = enter + jitter(id.x, id.y, params.size.z) * step;
        // The ray in texel-index space, to find the block a sample falls in and where the ray
        // leaves it.
        let index_origin = local_index(origin);
        let index_direction = direction / (params.spacing.xyz * params.factors.xyz);
        let skipping = params.dims.w == 1u;
        if (ISO) {
            var accumulated = vec3<f32>(0.0);
            var alpha = 0.0;
            var have_before = false;
            var t_before = 0.0;
            var before = 0.0;
            let levels = params.size.w;
            let voxel = params.spacing.xyz * params.factors.xyz;
            let stop = 1e-3 * min(min(voxel.x, voxel.y), voxel.z);
            loop {
                var block = block_of(index_origin, index_direction, t);
                if (skipping) {
                    var jumped = false;
                    loop {
                        // Every block closer than `distance` lies on one side of every level.
                        let distance = blocks[block_index(block)];
                        if (distance == 0u || t > leave) {
                            break;
                        }
                        t = skip_past(block, distance, t, step, index_origin, index_direction);
                        block = block_of(index_origin, index_direction, t);
                        jumped = true;
                    }
                    if (jumped) {
                        // The last sample jumped over is what the next is compared with.
                        let s = sample_at(origin + (t - step) * direction);
                        have_before = s.y > 0.5;
                        t_before = t - step;
                        before = s.x;
                    }
                }
                if (t > leave || alpha >= 0.995) {
                    break;
                }
                let s = sample_at(origin + t * direction);
                if (s.y < 0.5) {
                    have_before = false;
                } else {
                    if (have_before) {
                        var at = array<f32, 8>();
                        var which = array<u32, 8>();
                        var n = 0u;
                        for (var l = 0u; l < levels; l++) {
                            let level = lut[2u * l].x;
                            if ((before >= level) == (s.x >= level)) {
                                continue;
                            }
                            var a = t_before;
                            var b = t;
                            let inside_a = before >= level;
                            var blank = false;
                            for (var k = 0u; k < 40u; k++) {
                                if (b - a <= stop) {
                                    break;
                                }
                                let m = 0.5 * (a + b);
                                let fm = sample_at(origin + m * direction);
                                if (fm.y < 0.5) {
                                    blank = true;
                                    break;
                                }
                                if ((fm.x >= level) == inside_a) {
                                    a = m;
                                } else {
                                    b = m;
                                }
                            }
                            if (blank) {
                                continue;
                            }
                            // In the order the ray meets them.
                            let crossing = 0.5 * (a + b);
                            var j = n;
                            loop {
                                if (j == 0u || at[j - 1u] <= crossing) {
                                    break;
                                }
                                at[j] = at[j - 1u];
                                which[j] = which[j - 1u];
                                j--;
                            }
                            at[j] = crossing;
                            which[j] = l;
                            n++;
                        }
                        for (var c = 0u; c < n; c++) {
                            let p = origin + at[c] * direction;
                            let a = lut[2u * which[c]].y;
                            let lit_colour = lit(lut[2u * which[c] + 1u].rgb, gradient_at(p, voxel), direction);
                            accumulated += (1.0 - alpha) * a * lit_colour;
                            alpha += (1.0 - alpha) * a;
                            if (alpha >= 0.5 && shown_at < 0.0) {
                                shown_at = at[c];
                            }
                        }
                    }
                    have_before = true;
                    t_before = t;
                    before = s.x;
                }
                t += step;
            }
            color = accumulated + (1.0 - alpha) * params.background.rgb;
        } else if (!MIP) {
            var accumulated = vec3<f32>(0.0);
            var alpha = 0.0;
            loop {
                // Looked up with skipping off too, so that skipping changes nothing but the work.
                var block = block_of(index_origin, index_direction, t);
                if (skipping) {
                    loop {
                        // Every block closer than `distance` is transparent (its value range,
                        // apron included, is outside the opacity ramp).
                        let distance = blocks[block_index(block)];
                        if (distance == 0u || t > leave) {
                            break;
                        }
                        t = skip_past(block, distance, t, step, index_origin, index_direction);
                        block = block_of(index_origin, index_direction, t);
                    }
                }
                // Early ray termination: what is left behind 99.5 % opacity cannot change a
                // byte by more than about one level.
                if (t > leave || alpha >= 0.995) {
                    break;
                }
                let s = sample_at(origin + t * direction);
                if (s.y > 0.5) {
                    // The LUT's opacity is already corrected for the step.
                    let mapped = transfer(s.x);
                    var a = mapped.a;
                    var rgb = mapped.rgb;
                    if (params.mask.x > 0.5) {
                        let e = entry_at(origin + t * direction);
                        if (e.w > 0.5) {
                            rgb = select(rgb, e.rgb, e.x >= 0.0);
                        } else {
                            a *= params.mask.y;
                        }
                    }
                    accumulated += (1.0 - alpha) * a * rgb;
                    alpha += (1.0 - alpha) * a;
                    if (alpha >= 0.5 && shown_at < 0.0) {
                        shown_at = t;
                    }
                }
                t += step;
            }
            color = accumulated + (1.0 - alpha) * params.background.rgb;
        } else {
            var maximum = -3.0e38;
            var found = false;
            var found_at = -1.0;
            // Past the function's last point every value is drawn alike (see `Frame::depth`).
            var saturated_at = -1.0;
            let transparent_up_to = bitcast<f32>(params.grid.w);
            loop {
                var block = block_of(index_origin, index_direction, t);
                if (skipping) {
                    loop {
                        // A block none of whose samples can exceed the maximum so far, or the
                        // largest value drawn transparent, cannot change the pixel.
                        let largest = bitcast<f32>(blocks[block_index(block)]);
                        let needed = select(transparent_up_to, max(maximum, transparent_up_to), found);
                        if (largest > needed || t > leave) {
                            break;
                        }
                        t = skip_past(block, 1u, t, step, index_origin, index_direction);
                        block = block_of(index_origin, index_direction, t);
                    }
                }
                if (t > leave) {
                    break;
                }
                let s = sample_at(origin + t * direction);
                // With a mask, the maximum over the shown sources' samples only.
                let counted = params.mask.x < 0.5 || entry_at(origin + t * direction).w > 0.5;
                if (s.y > 0.5 && counted && (!found || s.x > maximum)) {
                    maximum = s.x;
                    found = true;
                    found_at = t;
                }
                if (s.y > 0.5 && counted && s.x >= params.lut_range.y && saturated_at < 0.0) {
                    saturated_at = t;
                }
                t += step;
            }
            if (found) {
                let mapped = transfer(maximum);
                var rgb = mapped.rgb;
                if (params.mask.x > 0.5) {
                    let e = entry_at(origin + found_at * direction);
                    rgb = select(rgb, e.rgb, e.x >= 0.0);
                }
                color = mapped.a * rgb + (1.0 - mapped.a) * params.background.rgb;
                if (mapped.a >= 0.5) {
                    shown_at = select(found_at, min(found_at, saturated_at), saturated_at >= 0.0);
                }
            }
        }
    }
    pixels[id.y * width + id.x] = pack4x8unorm(vec4<f32>(clamp(color, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0));
    if (params.lut_range.z > 0.5) {
        // +inf where nothing is shown.
        var depth_bits = 0x7f800000u;
        if (shown_at >= 0.0) {
            depth_bits = bitcast<u32>(dot(origin - params.eye.xyz, params.forward.xyz)
                + shown_at * dot(direction, params.forward.xyz));
        }
        pixels[width * height + id.y * width + id.x] = depth_bits;
    }
}
