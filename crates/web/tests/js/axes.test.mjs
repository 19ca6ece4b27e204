// The world axes' arithmetic (cvol/axes.js): projection, round ticks, sexagesimal labels and the
// spectral conversions, against their definitions. Placement over a real cube's WCS is checked
// in Chromium (crates/cli/tests/viewer.rs).
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { module } from "./fixtures.mjs";

const { projector, ticksBetween, formatRa, formatDec, spectralChoices, WorldAxes, CvolError } = await module("cvol/index.js");
const C = 299792458;

test("a point projects where the renderers' rays come from", () => {
  const view = { width: 400, height: 300, camera: { position: [0, 0, 100], focal_point: [0, 0, 0], view_up: [0, 1, 0], view_angle: 30 } };
  const project = projector(view);
  const centre = project([0, 0, 0]);
  assert.ok(Math.abs(centre.x - 200) < 1e-9 && Math.abs(centre.y - 150) < 1e-9 && centre.depth === 100);
  // Half the view's height away at the focal distance is the top edge (30° view angle).
  const top = project([0, 100 * Math.tan(Math.PI / 12), 0]);
  assert.ok(Math.abs(top.y) < 1e-9, `${top.y}`);
  // +x is to the right for a camera looking down −z with +y up.
  assert.ok(project([10, 0, 0]).x > 200);
});

test("ticks are round values inside the range, and sexagesimal ones round in time or arc", () => {
  for (const [low, high, count] of [[1.0, 1.9, 4], [-3.2e4, 7.1e4, 6], [1419.2, 1420.4, 5]]) {
    const { values, step } = ticksBetween(low, high, count, "linear");
    const mantissa = step / 10 ** Math.floor(Math.log10(step) + 1e-12);
    assert.ok([1, 2, 5].some((m) => Math.abs(mantissa - m) < 1e-9), `step ${step}`);
    assert.ok(values.length >= 1 && values.every((v) => v >= low - 1e-9 && v <= high + 1e-9), `${values}`);
    for (const v of values) assert.ok(Math.abs(v / step - Math.round(v / step)) < 1e-6, `${v} is a multiple of ${step}`);
  }
  // 0.05° of RA is 12 s of time, in about 5 steps 2.4 s each: a tick every 2 s (1/120°),
  // reversed ranges alike.
  const ra = ticksBetween(180.05, 180.0, 5, "ra");
  assert.ok(Math.abs(ra.step - 2 / 240) < 1e-12, `${ra.step}`);
  assert.deepEqual(ra.values.map((v) => formatRa(v, ra.step)), ["12h00m00s", "12h00m02s", "12h00m04s", "12h00m06s", "12h00m08s", "12h00m10s", "12h00m12s"]);
  // 0.2° in about 4 steps is 180″ each: the nearest round arc is 2′.
  const dec = ticksBetween(-30.6, -30.4, 4, "dec");
  assert.equal(dec.step, 120 / 3600);
  assert.deepEqual(dec.values.map((v) => formatDec(v, dec.step)), ["−30°36′", "−30°34′", "−30°32′", "−30°30′", "−30°28′", "−30°26′", "−30°24′"]);
  // RA counts on through 0h; fractions of a second where the step is.
  assert.equal(formatRa(-15, 1 / 240), "23h00m00s");
  assert.equal(formatRa(15.0001, 0.1 / 240), "1h00m00.0s");
  assert.equal(formatDec(0.5, 1 / 3600), "+0°30′00″");
});

test("the spectral axis reads in frequency, radio and optical velocity and wavelength", () => {
  const rest = 1.420405752e9;
  const fromFrequency = spectralChoices("FREQ", rest);
  assert.deepEqual(Object.keys(fromFrequency), ["frequency", "radio", "optical", "wavelength"]);
  const f = 1.4195e9;
  assert.equal(fromFrequency.frequency.convert(f), f / 1e9);
  assert.ok(Math.abs(fromFrequency.radio.convert(f) - (C * (1 - f / rest)) / 1e3) < 1e-9);
  assert.ok(Math.abs(fromFrequency.optical.convert(f) - (C * (rest / f - 1)) / 1e3) < 1e-9);
  assert.ok(Math.abs(fromFrequency.wavelength.convert(f) - (C / f) * 1e6) < 1e-12);
  // A radio-velocity axis shows its own velocities as they are, and the same frequency.
  const fromRadio = spectralChoices("VRAD", rest);
  const v = 1.5e5; // m/s
  assert.ok(Math.abs(fromRadio.radio.convert(v) - v / 1e3) < 1e-9);
  assert.ok(Math.abs(fromRadio.frequency.convert(v) * 1e9 - rest * (1 - v / C)) < 1e-3);
  assert.ok(Math.abs(fromRadio.optical.convert(v) - v / (1 - v / C) / 1e3) < 1e-9);
  const fromOptical = spectralChoices("VOPT", rest);
  assert.ok(Math.abs(fromOptical.optical.convert(v) - v / 1e3) < 1e-9);
  // Without a rest frequency a velocity axis has nothing to convert through; wavelengths in air
  // stay as they are.
  // A velocity axis without one still reads in km/s, as the velocity it is.
  assert.deepEqual(Object.keys(spectralChoices("VRAD", 0)), ["radio"]);
  assert.deepEqual(Object.keys(spectralChoices("AWAV", 0)), ["wavelength"]);
  assert.ok(Math.abs(spectralChoices("AWAV", 0).wavelength.convert(4.75e-7) - 4750) < 1e-9);
});

test("the spectral conversions equal astropy's equivalencies", () => {
  const astropy = JSON.parse(readFileSync(/** @type {string} */ (process.env.CVOL_WEB_SPECTRAL), "utf8"));
  const close = (a, b, what) => assert.ok(Math.abs(a - b) <= 1e-9 * Math.max(1, Math.abs(b)), `${what}: ours ${a}, astropy ${b}`);
  const fromFrequency = spectralChoices("FREQ", astropy.rest);
  astropy.frequency.forEach((f, i) => {
    close(fromFrequency.radio.convert(f), astropy.radio_kms[i], `radio velocity of ${f} Hz`);
    close(fromFrequency.optical.convert(f), astropy.optical_kms[i], `optical velocity of ${f} Hz`);
    close(fromFrequency.wavelength.convert(f), astropy.wavelength_um[i], `wavelength of ${f} Hz`);
  });
  astropy.velocity.forEach((v, i) => {
    close(spectralChoices("VRAD", astropy.rest).frequency.convert(v), astropy.radio_to_ghz[i], `frequency of radio ${v} m/s`);
    close(spectralChoices("VOPT", astropy.rest).frequency.convert(v), astropy.optical_to_ghz[i], `frequency of optical ${v} m/s`);
  });
});

/** A 2-D context that keeps the text drawn: enough of the canvas API for `WorldAxes.draw`. */
function recordingContext(width, height) {
  const texts = [];
  const ignore = () => {};
  return {
    texts,
    canvas: { width, height },
    clearRect: ignore, beginPath: ignore, moveTo: ignore, lineTo: ignore, stroke: ignore,
    fillText: (text) => texts.push(text),
    measureText: (text) => ({ width: 6 * text.length }),
  };
}

const boxView = {
  width: 640, height: 480, spacing: [1, 1, 1], crop: [0, 40, 0, 30, 0, 20],
  camera: { position: [100, 80, 70], focal_point: [19.5, 14.5, 9.5], view_up: [0, 0, 1], view_angle: 30 },
};

test("a cube without world coordinates gets a box in pixels, and says why", async () => {
  const reason = "cube.fits: the header has no world coordinates";
  const client = { coordinates: async () => { throw new CvolError("bad_file", reason, "Coordinates", 1); } };
  const axes = new WorldAxes(client);
  await axes.setCrop(boxView.crop);
  assert.equal(axes.pixelAxes, reason);
  const context = recordingContext(640, 480);
  axes.draw(context, boxView, { spectral: "radio", restFrequency: 1.4204e9 });
  const byAxis = (k) => axes.drawn.ticks.filter((t) => t.axis === k);
  for (const k of ["x", "y", "z"]) {
    assert.ok(byAxis(k).length >= 2, `${k}: ${JSON.stringify(axes.drawn.ticks)}`);
    // Each tick's value is the voxel coordinate it is drawn at.
    for (const tick of byAxis(k)) assert.ok(Math.abs(tick.value - tick.voxel["xyz".indexOf(k)]) < 1e-9, JSON.stringify(tick));
    assert.ok(context.texts.includes(`${k} (pixel)`), context.texts.join(" | "));
  }
  assert.equal(axes.drawn.orientation, null, "no north or east without a celestial WCS");
  // A connection lost is not a cube without coordinates: that error is the caller's.
  const lost = new WorldAxes({ coordinates: async () => { throw new TypeError("the socket closed"); } });
  await assert.rejects(lost.setCrop(boxView.crop), /socket closed/);
});

test("a voxel axis the header has no world axis for is labelled in pixels", async () => {
  // RA and Dec on x and y; the third axis not a WCS axis of the cube.
  const client = {
    coordinates: async ({ pixels }) => ({
      axes: [{ name: "RA---SIN", unit: "deg", voxel: "x" }, { name: "DEC--SIN", unit: "deg", voxel: "y" }],
      world: pixels.map(([x, y]) => [180 - x * 1e-3, -30 + y * 1e-3]),
    }),
  };
  const axes = new WorldAxes(client);
  await axes.setCrop(boxView.crop);
  assert.equal(axes.pixelAxes, "z has no world axis in the header");
  const context = recordingContext(640, 480);
  axes.draw(context, boxView, { spectral: "native", restFrequency: 0 });
  assert.ok(axes.drawn.ticks.some((t) => t.axis === "z" && t.worldAxis === -1), JSON.stringify(axes.drawn.ticks));
  assert.ok(axes.drawn.ticks.some((t) => t.axis === "x" && /h/.test(t.label)), "RA still in hours");
  assert.ok(context.texts.includes("z (pixel)"), context.texts.join(" | "));
});
