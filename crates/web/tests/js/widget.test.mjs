// The 3-D view's controllers outside a browser, against a fake client (scripted replies) and
// Node's fake timers: the orbit camera, the state store, the hybrid stills' pause policy, the
// level loader's states and budget, the default spectral stretch, the world axes' labels (no
// two overlap) and the CARTA ICD messages. What needs WebGL or a page is tested in Chromium
// (crates/cli/tests/suite/viewer.rs).
import { test, mock } from "node:test";
import assert from "node:assert/strict";
import { module } from "./fixtures.mjs";

const cvol = await module("cvol/index.js");
const { OrbitCamera, projector, Store, Emitter, HybridStills, Superseded, LevelLoader, defaultStretch, WorldAxes, spectralChoices, defaultSpectral } = cvol;

const close = (a, b, what, tolerance = 1e-9) => assert.ok(Math.abs(a - b) <= tolerance * Math.max(1, Math.abs(b)), `${what}: ${a} against ${b}`);

test("the orbit camera frames the box, takes a camera back and centres a point", () => {
  const crop = [0, 96, 0, 80, 0, 40];
  const spacing = [1, 1, 2];
  const camera = new OrbitCamera();
  camera.fit([96, 80, 80], 4 / 3);
  const view = { width: 640, height: 480, camera: camera.camera(crop, spacing) };
  const project = projector(view);
  // Every corner of the box inside the frame (the fit leaves a margin of 15 %).
  for (let corner = 0; corner < 8; corner++) {
    const p = [0, 1, 2].map((k) => ((corner >> k) & 1 ? crop[2 * k + 1] - 0.5 : crop[2 * k] - 0.5) * spacing[k]);
    const at = project(p);
    assert.ok(at.x >= 0 && at.x <= 640 && at.y >= 0 && at.y <= 480, `corner ${corner} at ${at.x}, ${at.y}`);
  }
  // A camera given back (position and focal point) is the same camera.
  camera.rotate(40, -25);
  camera.panBy(30, 12, 480);
  camera.zoom(0.7);
  const before = camera.camera(crop, spacing);
  const other = new OrbitCamera();
  other.look(before, crop, spacing);
  const after = other.camera(crop, spacing);
  for (const field of ["position", "focal_point"]) before[field].forEach((v, k) => close(after[field][k], v, `${field}[${k}]`, 1e-9));
  // A point centred projects to the frame's centre.
  const target = [70, 20, 33 * spacing[2]];
  other.centreOn(target, crop, spacing);
  const centred = projector({ width: 640, height: 480, camera: other.camera(crop, spacing) })(target);
  close(centred.x, 320, "x", 1e-6);
  close(centred.y, 240, "y", 1e-6);
  // Refused: a camera at its own focal point, or with a non-finite field.
  assert.throws(() => other.look({ position: [1, 2, 3], focal_point: [1, 2, 3], view_up: [0, 0, 1], view_angle: 30 }, crop, spacing), /same point/);
  assert.throws(() => other.set({ distance: NaN }), /finite/);
  assert.ok(Math.abs(other.value.elevation) <= 1.5);
});

test("the store announces each change once, frozen, and a throwing listener stops no other", () => {
  const seen = [];
  const store = new Store({ a: 1, list: [] }, (state) => seen.push(state));
  store.update({ a: 1 });
  assert.equal(seen.length, 0, "an unchanged field announces nothing");
  store.update({ a: 2 });
  assert.equal(seen.length, 1);
  assert.ok(Object.isFrozen(store.state));
  const kept = store.state;
  store.update({ list: [1] });
  assert.equal(kept.a, 2, "a reader keeps the state it read");
  assert.notEqual(kept, store.state);
  const events = new Emitter();
  const heard = [];
  const error = console.error;
  console.error = () => {};
  try {
    events.on("x", () => { throw new Error("the host page's bug"); });
    const off = events.on("x", (v) => heard.push(v));
    events.emit("x", 1);
    off();
    events.emit("x", 2);
    events.on("x", (v) => heard.push(`again ${v}`));
    events.close();
    events.emit("x", 3);
  } finally {
    console.error = error;
  }
  assert.deepEqual(heard, [1]);
  assert.throws(() => events.on("x", 5), /function/);
});

/** A client whose Image requests the test answers (or supersedes) one by one. */
function scriptedImages() {
  const asked = [];
  return {
    asked,
    requestImage: (request, options) => new Promise((resolve, reject) => asked.push({ request, options, resolve, reject })),
    reply: (i, extra = {}) => asked[i].resolve({ width: 4, height: 4, format: "jpeg", level: { xy: 1, z: 1 }, timings: { render_ms: 5 }, data: new Uint8Array(3), ...extra }),
  };
}

test("hybrid stills: asked after the pause, never shown for a view left behind or superseded", async () => {
  mock.timers.enable({ apis: ["setTimeout"] });
  try {
    const client = scriptedImages();
    const shown = [];
    let hidden = 0;
    let version = 0;
    const stills = new HybridStills({ client, idleMs: 200, view: () => ({ camera: version }), show: (s) => shown.push(s), hide: () => hidden++ });
    stills.changed();
    mock.timers.tick(199);
    assert.equal(client.asked.length, 0, "not before the pause");
    mock.timers.tick(1);
    assert.equal(client.asked.length, 1);
    assert.equal(client.asked[0].request.progressive, true);
    // The view moves on before the reply: the reply is dropped.
    version++;
    stills.changed();
    client.reply(0);
    await new Promise((resolve) => setImmediate(resolve));
    assert.equal(shown.length, 0);
    assert.equal(stills.counts.dropped, 1);
    // Its own still follows after its pause, and is shown.
    mock.timers.tick(200);
    assert.equal(client.asked.length, 2);
    assert.deepEqual(client.asked[1].request.camera, 1);
    client.reply(1);
    await new Promise((resolve) => setImmediate(resolve));
    assert.equal(shown.length, 1);
    assert.equal(shown[0].final, true);
    assert.ok(shown[0].current());
    // A drag holds the still until it ends, however long it lasts.
    stills.dragStarted();
    stills.changed();
    mock.timers.tick(5000);
    assert.equal(client.asked.length, 2);
    stills.dragEnded();
    mock.timers.tick(200);
    assert.equal(client.asked.length, 3);
    // Superseded by the server: dropped, not an error.
    const failed = [];
    client.asked[2].reject(new Superseded("a newer request"));
    await new Promise((resolve) => setImmediate(resolve));
    assert.equal(stills.counts.dropped, 2);
    assert.deepEqual(failed, []);
    // Stopped: no timer left to fire.
    stills.changed();
    stills.stop();
    mock.timers.tick(1000);
    assert.equal(client.asked.length, 3);
    assert.ok(hidden >= 4);
  } finally {
    mock.timers.reset();
  }
});

/** A level of a cube of `dims` at reduction (xy, z). */
const level = (dims, xy, z) => ({ xy, z, dimensions: [Math.ceil(dims[0] / xy), Math.ceil(dims[1] / xy), Math.ceil(dims[2] / z)] });

/**
 * A client whose streams send one brick of the level asked for, `bytesPerVoxel` bytes a voxel,
 * taking `seconds` each (performance.now() is moved on by hand).
 */
function scriptedStreams({ bytesPerVoxel, clock, seconds }) {
  const streams = [];
  return {
    streams,
    streamVolume(request, { signal }) {
      streams.push(request);
      return (async function* () {
        await Promise.resolve();
        if (signal.aborted) return;
        const l = request.level;
        const dims = request.dims;
        clock.now += seconds * 1000;
        yield { level: l, brick: 0, origin: [0, 0, 0], dimensions: dims, index: 1, count: 1, values: new Float32Array(dims[0] * dims[1] * dims[2]), bytes: bytesPerVoxel * dims[0] * dims[1] * dims[2], decodeMs: 0, approximate: false };
      })();
    },
  };
}

test("the level loader: coarsest, a finer level within the budget, then ready; abandoned on begin", async () => {
  const dims = [256, 256, 128];
  const levels = [level(dims, 1, 1), level(dims, 2, 2), level(dims, 4, 4)];
  const cube = { file: "a.fits", dimensions: dims, levels, statistics: { noise_sigma: 1 }, codecs: [] };
  const clock = { now: 0 };
  const realNow = performance.now;
  performance.now = () => clock.now;
  try {
    // Fast: 64³ voxels at 1 byte in 10 ms → the 2× level (128²×64 = 1 MiB) fits 2 s; the
    // full one (8 Mi voxels) is over the 2²² voxel limit given.
    const fast = scriptedStreams({ bytesPerVoxel: 1, clock, seconds: 0.01 });
    fast.streamVolume = ((inner) => (request, options) => inner({ ...request, dims: levels.find((l) => l.xy === request.level.xy).dimensions }, options))(fast.streamVolume.bind(fast));
    const states = [];
    const shownLevels = [];
    const loader = new LevelLoader({
      client: () => fast, renderer: { fits: () => true, maxTextureSize: 2048 }, crop: () => [0, 256, 0, 256, 0, 128],
      onLevel: (proxy) => shownLevels.push(`${proxy.xy}×${proxy.xy}×${proxy.z}`), onState: (s) => states.push(s), maxFinerVoxels: 1 << 22,
    });
    await loader.load(cube, loader.begin());
    assert.deepEqual(shownLevels, ["4×4×4", "2×2×2"]);
    assert.deepEqual(states, ["coarsest", "finer", "ready"]);
    assert.equal(fast.streams[0].codec.mode, "accuracy_sigma");
    assert.equal(fast.streams[0].codec.value, 0.25, "a quarter σ for the first level");
    // Slow: the same level would take far over 2 s → nothing finer.
    const slow = scriptedStreams({ bytesPerVoxel: 4, clock, seconds: 3 });
    slow.streamVolume = ((inner) => (request, options) => inner({ ...request, dims: levels.find((l) => l.xy === request.level.xy).dimensions }, options))(slow.streamVolume.bind(slow));
    const slowShown = [];
    const slowLoader = new LevelLoader({ client: () => slow, renderer: { fits: () => true, maxTextureSize: 2048 }, crop: () => [0, 256, 0, 256, 0, 128], onLevel: (p) => slowShown.push(p.xy) });
    await slowLoader.load(cube, slowLoader.begin());
    assert.deepEqual(slowShown, [4]);
    assert.equal(slowLoader.state, "ready");
    // Another cube selected meanwhile: what was loading is never shown.
    const abandoned = [];
    const third = new LevelLoader({ client: () => fast, renderer: { fits: () => true, maxTextureSize: 2048 }, crop: () => [0, 256, 0, 256, 0, 128], onLevel: (p) => abandoned.push(p.xy) });
    const loading = third.load(cube, third.begin());
    third.begin();
    await loading;
    assert.deepEqual(abandoned, []);
    assert.equal(third.state, "idle");
    // A device whose texture holds nothing finer: said, and the coarsest stays.
    const said = [];
    const small = new LevelLoader({ client: () => fast, renderer: { fits: (d) => d.every((n) => n <= 64), maxTextureSize: 64 }, crop: () => [0, 256, 0, 256, 0, 128], onLevel: () => {}, say: (t) => said.push(t) });
    await small.load(cube, small.begin());
    assert.ok(said.some((t) => t.includes("texture limit (64)")), said.join("; "));
  } finally {
    performance.now = realNow;
  }
});

test("the default spectral stretch keeps the box at most about twice as long as wide", () => {
  for (const dims of [[47, 37, 352], [256, 256, 64], [64, 64, 2048], [400, 100, 50], [128, 128, 128], [300, 300, 8]]) {
    const sides = [dims[0], dims[1], dims[2] * 2 ** defaultStretch(dims)];
    const ratio = Math.max(...sides) / Math.min(...sides);
    // Sky sides alone more than 4 apart cannot be helped: the spectral side between them.
    // A few channels are drawn at most 8× deeper (a slab, not a cube of made-up depth).
    const sky = Math.max(dims[0], dims[1]) / Math.min(dims[0], dims[1]);
    if (defaultStretch(dims) === 3) assert.ok(dims[2] * 8 < Math.max(dims[0], dims[1]) / 2, dims.join("×"));
    else assert.ok(ratio <= Math.max(2.4, sky), `${dims.join("×")}: stretch ${defaultStretch(dims)}, sides ${sides.join(", ")}`);
  }
  assert.equal(defaultStretch([128, 128, 128]), 0, "a cube needs none");
  assert.equal(defaultStretch([47, 37, 352]), -2.25);
  assert.equal(defaultStretch([512, 512, 1]), 0, "one plane is not stretched");
});

test("velocity axes read in km/s without a rest frequency; each axis first shows its own kind", () => {
  for (const [name, kind] of [["VELO-HEL", "native"], ["VOPT", "optical"], ["VRAD", "radio"]]) {
    const choices = spectralChoices(name, 0);
    assert.deepEqual(Object.keys(choices), [kind], name);
    assert.equal(choices[kind].unit, "km/s");
    close(choices[kind].convert(412000), 412, name);
    assert.equal(defaultSpectral(name, 0), kind);
  }
  assert.equal(defaultSpectral("VOPT", 1.4204e9), "optical");
  assert.equal(defaultSpectral("FREQ", 1.4204e9), "radio");
  assert.equal(defaultSpectral("FREQ", 0), "frequency");
});

/** A 2-D context that records text and measures 6 px a character at 11 px. */
function recordingContext(width, height) {
  const texts = [];
  const context = {
    canvas: { width, height }, font: "11px system-ui", texts,
    fillText: (text, x, y) => texts.push({ text, x, y }),
    measureText: (text) => ({ width: text.length * 6, actualBoundingBoxAscent: 8, actualBoundingBoxDescent: 3 }),
    clearRect() {}, beginPath() {}, moveTo() {}, lineTo() {}, stroke() {}, fillRect() {}, save() {}, restore() {}, setLineDash() {}, arc() {},
  };
  return context;
}

test("the world axes' labels never overlap, on a box seen edge on and far away", async () => {
  // A galactic cube (GLON, GLAT, VRAD): linear world axes, so the edges' samples are exact.
  const coordinates = async ({ pixels }) => ({
    axes: [{ name: "GLON-CAR", unit: "deg", voxel: "x" }, { name: "GLAT-CAR", unit: "deg", voxel: "y" }, { name: "VRAD", unit: "m/s", voxel: "z" }],
    world: pixels.map(([x, y, z]) => [120 - x * 0.01, -1.1 + y * 0.01, -50000 + z * 1000]),
  });
  const crop = [0, 40, 0, 30, 0, 100];
  let dropped = 0;
  for (const [azimuth, elevation, distance] of [[-0.6, 0.45, 260], [0, 1.45, 900], [1.57, 0.02, 1400], [-2.2, -0.6, 600]]) {
    const axes = new WorldAxes({ coordinates });
    await axes.setCrop(crop);
    const camera = new OrbitCamera({ azimuth, elevation, distance });
    const view = { width: 320, height: 240, spacing: [1, 1, 1], crop, camera: camera.camera(crop, [1, 1, 1]) };
    const context = recordingContext(320, 240);
    axes.draw(context, view, { spectral: "radio", restFrequency: 0 });
    const boxes = axes.drawn.labels.map((l) => l.box);
    assert.ok(boxes.length >= 3, `labels drawn: ${JSON.stringify(axes.drawn.labels)}`);
    for (let i = 0; i < boxes.length; i++) {
      for (let j = i + 1; j < boxes.length; j++) {
        const [a, b] = [boxes[i], boxes[j]];
        const overlap = a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
        assert.ok(!overlap, `"${axes.drawn.labels[i].text}" and "${axes.drawn.labels[j].text}" overlap at (${azimuth}, ${elevation}, ${distance})`);
      }
    }
    // Every text written is a label with its box, and the spectral axis is in km/s.
    assert.equal(context.texts.length, boxes.length);
    if (axes.drawn.ticks.some((t) => t.axis === "z" && t.labelled)) {
      assert.ok(axes.drawn.labels.some((l) => l.text === "radio velocity (km/s)"), JSON.stringify(axes.drawn.labels.map((l) => l.text)));
    }
    dropped += axes.drawn.ticks.filter((t) => !t.labelled).length;
  }
  // The far views crowd the labels: some are left out (their ticks stay), none overlaps.
  assert.ok(dropped > 0, "no view crowded its labels: the test shows nothing");
});

test("CARTA's OPEN_FILE and its ack, as the CARTA-shaped page sends and reads them", () => {
  const message = new Uint8Array(cvol.openFileMessage({ file: "radio.image", fileId: 7 }, 2));
  const view = new DataView(message.buffer);
  assert.equal(view.getUint16(0, true), cvol.CARTA_EVENTS.OPEN_FILE);
  assert.equal(view.getUint16(2, true), 28);
  assert.equal(view.getUint32(4, true), 2);
  const body = [...message.subarray(8)];
  // file_id, field 4 as sfixed32, last.
  assert.deepEqual(body.slice(-5), [(4 << 3) | 5, 7, 0, 0, 0]);
  assert.ok(new TextDecoder().decode(message).includes("radio.image"));
  const text = [...new TextEncoder().encode("no such file")];
  const ack = readAck([8, 0, 18, 0, 26, text.length, ...text]);
  assert.deepEqual(ack, { success: false, message: "no such file" });
  assert.deepEqual(readAck([8, 1]), { success: true, message: "" });
  assert.throws(() => cvol.openFileMessage({ file: "a", fileId: 1.5 }), /integer/);
  function readAck(bytes) {
    return cvol.readOpenFileAck(new Uint8Array(bytes));
  }
});
