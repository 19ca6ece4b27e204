// The cases the Rust test wrote (crates/web/tests/common/mod.rs) and the built assets.
import { readFileSync } from "node:fs";
import { join } from "node:path";
import { pathToFileURL } from "node:url";

export const assets = process.env.CVOL_WEB_ASSETS;
export const casesDir = process.env.CVOL_WEB_CASES;
if (!assets || !casesDir) throw new Error("run through `cargo test -p carta-volume-web --test node`");

export const module = (path) => import(pathToFileURL(join(assets, path)).href);
export const assetUrl = (path) => pathToFileURL(join(assets, path));
export const wasmBytes = () => readFileSync(join(assets, "cvol/cvol-decode.wasm"));
export const cases = JSON.parse(readFileSync(join(casesDir, "index.json"), "utf8"));
/** A fresh buffer per call: the pool transfers it away. */
export const payload = (name) => new Uint8Array(readFileSync(join(casesDir, `${name}.payload`)));
export const expected = (name) => readFileSync(join(casesDir, `${name}.f32`));
export const jsonPayload = (name) => JSON.parse(readFileSync(join(casesDir, `${name}.json`), "utf8"));
/** The bytes of decoded voxels, to compare bit for bit (NaN payloads included). */
export const bytesOf = (values) => Buffer.from(values.buffer, values.byteOffset, values.byteLength);

/** A CVOL binary frame as the server writes it: magic, the header's length, the JSON header,
 * then `payload`'s bytes. */
export function cvolFrame(header, payload = []) {
  const json = new TextEncoder().encode(JSON.stringify(header));
  const bytes = new Uint8Array(8 + json.length + payload.length);
  bytes.set([0x43, 0x56, 0x4f, 0x4c]);
  new DataView(bytes.buffer).setUint32(4, json.length, true);
  bytes.set(json, 8);
  bytes.set(payload, 8 + json.length);
  return bytes.buffer;
}
