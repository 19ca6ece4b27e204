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
