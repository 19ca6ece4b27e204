import { test } from "node:test";
import assert from "node:assert/strict";
import { cases, module, wasmBytes, payload, expected, jsonPayload, bytesOf } from "./fixtures.mjs";

const { BrickDecoder, PayloadError, payloadFromJson } = await module("cvol/decoder.js");
const decoder = await BrickDecoder.create(wasmBytes());
const valid = cases.filter((c) => c.valid);
const refused = cases.filter((c) => !c.valid);

test("the module imports nothing but three WASI calls it never makes", () => {
  const imports = WebAssembly.Module.imports(new WebAssembly.Module(wasmBytes()));
  assert.deepEqual(imports.map((i) => i.name).sort(), ["fd_close", "fd_seek", "fd_write"]);
});

test("every payload the Rust decoder accepts decodes to the same bits", () => {
  assert.ok(valid.length > 100, `${valid.length} valid cases`);
  for (const { name } of valid) {
    const brick = decoder.decode(payload(name));
    const want = expected(name);
    assert.equal(brick.values.length * 4, want.length, name);
    assert.ok(bytesOf(brick.values).equals(want), `${name}: voxels differ from the Rust decoder's`);
  }
});

test("the JSON form decodes to the same bits", () => {
  for (const { name } of valid.filter((_, i) => i % 3 === 0)) {
    const brick = decoder.decode(payloadFromJson(jsonPayload(name)));
    assert.ok(bytesOf(brick.values).equals(expected(name)), name);
  }
});

test("shape, mode and parameter come from the header", () => {
  const name = valid.find((c) => c.name.startsWith("63x64x17-accuracy")).name;
  const brick = decoder.decode(payload(name));
  assert.deepEqual(brick.shape, [63, 64, 17]);
  assert.equal(brick.mode, "accuracy");
  assert.ok(brick.parameter > 0);
});

test("every payload the Rust decoder refuses is refused, and the decoder goes on", () => {
  assert.ok(refused.length > 30, `${refused.length} refused cases`);
  const sample = valid[0].name;
  for (const { name, error } of refused) {
    assert.throws(() => decoder.decode(payload(name)), PayloadError, `${name} (Rust: ${error})`);
    assert.ok(bytesOf(decoder.decode(payload(sample)).values).equals(expected(sample)));
  }
});

test("refusals say why, as the Rust decoder does", () => {
  const messages = Object.fromEntries(refused.map(({ name }) => {
    try {
      decoder.decode(payload(name));
      return [name, null];
    } catch (error) {
      return [name, error.message];
    }
  }));
  assert.match(messages["bad-magic"], /not CVBK/);
  assert.match(messages["bad-precision-33"], /precision 33/);
  assert.match(messages["bad-lengths-long"], /add up to/);
  assert.match(messages["bad-run-negative"], /negative/);
  assert.match(messages["bad-nan-and-infinite"], /both NaN and infinite/);
  assert.match(messages["bad-stream-too-long"], /longer than ZFP can produce/);
  assert.match(messages["bad-stream-truncated"], /truncated/);
  assert.match(messages["bad-kind-3"], /codec kind 3 is not one this decoder reads/);
  assert.match(messages["bad-sz3-precision"], /sz3 has no precision mode/);
  assert.match(messages["bad-sz3-cut-1"], /SZ3/);
  assert.match(messages["bad-sz3-magic"], /not an SZ3 stream/);
  assert.match(messages["bad-runs-frame-broken"], /not a zstd frame/);
  assert.match(messages["bad-runs-count-lies"], /inflate to/);
  assert.match(messages["bad-zfp-flag"], /flags 1/);
  assert.match(messages["bad-sz3-larger-brick"], /x of 16, the brick has 17/);
});

test("malformed JSON forms are refused", () => {
  const good = jsonPayload(valid[0].name);
  const broken = [
    { ...good, version: 2 },
    { ...good, codec: "sz" },
    { ...good, mode: "lossless" },
    { ...good, dimensions: [4, 4] },
    { ...good, dimensions: [4, 4, -1] },
    { ...good, data: "not base64!" },
    { ...good, nan_runs: "AAA=" },
    { ...good, dimensions: [4, 4, 4] },
    null,
  ];
  for (const json of broken) {
    assert.throws(() => decoder.decode(payloadFromJson(json)), PayloadError, JSON.stringify(json)?.slice(0, 80));
  }
});
