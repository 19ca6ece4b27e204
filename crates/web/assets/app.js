// @ts-check
// The dev server's first page: the file list, a selected cube streaming its coarsest level and
// then a finer one, per-brick progress, and the decoded proxy's maximum projection along the
// spectral axis, so a person can see that the data arrived right. `?file=NAME` selects a cube
// at load; `?verify` also reports a checksum per decoded brick (window.cvolReport, which the
// browser test compares with the Rust decoder's).
import { CvolClient, DecoderPool, Superseded, hostAddress } from "./cvol/index.js";

/** Voxels the finer level may hold (float32: 4 bytes each). */
const FINER_LEVEL_VOXELS = 1 << 23;

const params = new URLSearchParams(location.search);
const verify = params.has("verify");

/**
 * What the page did, for tests and for a person with the console open.
 * @type {{ready: boolean, errors: string[], file: string | null, coarsestOnScreenMs: number | null,
 *   streams: {level: string, count: number, received: number, bytes: number, decodeMs: number[],
 *   done: boolean, elapsedMs: number, hashes: Record<string, string>}[]}}
 */
const report = { ready: false, errors: [], file: null, coarsestOnScreenMs: null, streams: [] };
Object.assign(window, { cvolReport: report });
window.addEventListener("error", (event) => report.errors.push(String(event.message)));
window.addEventListener("unhandledrejection", (event) => report.errors.push(String(event.reason)));

/** @param {string} id */
const element = (id) => /** @type {HTMLElement} */ (document.getElementById(id));
const connection = element("connection");

/** FNV-1a over the voxels' 32-bit words: the same function as the Rust test client's. */
function checksum(/** @type {Float32Array} */ values) {
  const words = new Uint32Array(values.buffer, values.byteOffset, values.length);
  let hash = 0x811c9dc5;
  for (let i = 0; i < words.length; i++) hash = Math.imul(hash ^ words[i], 0x01000193);
  return (hash >>> 0).toString(16).padStart(8, "0");
}

/** @param {number} bytes */
function size(bytes) {
  if (bytes < 1024) return `${bytes} B`;
  if (bytes < 1 << 20) return `${(bytes / 1024).toFixed(1)} KiB`;
  if (bytes < 1 << 30) return `${(bytes / (1 << 20)).toFixed(1)} MiB`;
  return `${(bytes / (1 << 30)).toFixed(2)} GiB`;
}

/** @param {number[]} values */
function median(values) {
  if (values.length === 0) return 0;
  const sorted = [...values].sort((a, b) => a - b);
  return sorted[Math.floor(sorted.length / 2)];
}

const pool = await DecoderPool.create();
const client = await CvolClient.connect(hostAddress(location), {
  decoder: pool,
}).catch((error) => {
  connection.textContent = String(error.message);
  connection.classList.add("error");
  throw error;
});
connection.textContent = `connected to ${location.host} · ${pool.size} decoding workers`;
client.addEventListener("close", () => {
  connection.textContent = "disconnected";
  connection.classList.add("error");
});

/** Cancels the streams of the cube shown before. */
let current = new AbortController();

/** @param {string} directory */
async function showDirectory(directory) {
  const list = await client.listFiles(directory);
  element("directory").textContent = directory ? `/ ${directory}` : "";
  const entries = element("entries");
  entries.replaceChildren();
  /** @param {string} label @param {() => void} action @param {string} [note] */
  const add = (label, action, note) => {
    const item = document.createElement("li");
    const button = document.createElement("button");
    button.textContent = label;
    button.addEventListener("click", action);
    item.append(button);
    if (note) {
      const span = document.createElement("span");
      span.className = "size";
      span.textContent = note;
      item.append(span);
    }
    entries.append(item);
    return button;
  };
  if (directory) add("..", () => showDirectory(directory.split("/").slice(0, -1).join("/")));
  for (const entry of list.entries) {
    const path = directory ? `${directory}/${entry.name}` : entry.name;
    if (entry.kind === "directory") add(`${entry.name}/`, () => showDirectory(path));
    else {
      const button = add(entry.name, () => {
        for (const other of entries.querySelectorAll("button")) other.classList.remove("selected");
        button.classList.add("selected");
        select(path).catch(showError);
      }, `${entry.format} · ${size(entry.size ?? 0)}`);
    }
  }
  return list;
}

/** @param {unknown} error */
function showError(error) {
  if (error instanceof Superseded || (error instanceof DOMException && error.name === "AbortError")) return;
  const message = error instanceof Error ? `${error.name}: ${error.message}` : String(error);
  report.errors.push(message);
  const line = document.createElement("p");
  line.className = "error";
  line.textContent = message;
  element("streams").append(line);
}

/** @param {string} file */
async function select(file) {
  const link = /** @type {HTMLAnchorElement} */ (element("viewer-link"));
  const query = new URLSearchParams(params);
  query.set("file", file);
  query.delete("verify");
  link.href = `/?${query}`;
  current.abort();
  current = new AbortController();
  const signal = current.signal;
  report.file = file;
  report.streams = [];
  report.coarsestOnScreenMs = null;
  const dims = await client.selectFile(file);
  if (signal.aborted) return;
  element("cube").hidden = false;
  element("cube-name").textContent = dims.file;
  const [x, y, z] = dims.dimensions;
  const stats = dims.statistics;
  element("cube-summary").textContent =
    `${x} × ${y} × ${z} voxels (${dims.format}), ${dims.levels.length} levels; ` +
    `values ${stats.min?.toPrecision(4)} … ${stats.max?.toPrecision(4)}, noise σ ${stats.noise_sigma?.toPrecision(3)}, ` +
    `${stats.nan_count} NaN`;
  element("streams").replaceChildren();
  const coarsest = dims.levels.find((l) => l.xy === dims.coarsest.xy && l.z === dims.coarsest.z) ?? dims.levels[dims.levels.length - 1];
  await stream(coarsest, signal);
  if (signal.aborted) return;
  report.coarsestOnScreenMs = performance.now();
  const voxels = (/** @type {import("./cvol/client.js").Level} */ level) => level.dimensions[0] * level.dimensions[1] * level.dimensions[2];
  const finer = dims.levels.find((level) => level !== coarsest && voxels(level) <= FINER_LEVEL_VOXELS && voxels(level) > voxels(coarsest));
  if (finer) await stream(finer, signal);
  report.ready = true;
}

/**
 * Streams one level, drawing its maximum projection along z as bricks arrive.
 * @param {import("./cvol/client.js").Level} level
 * @param {AbortSignal} signal
 */
async function stream(level, signal) {
  const name = `${level.xy}×${level.xy}×${level.z}`;
  const line = document.createElement("div");
  line.className = "stream";
  const progress = document.createElement("progress");
  const text = document.createElement("span");
  line.append(progress, text);
  element("streams").append(line);
  const entry = { level: name, count: 0, received: 0, bytes: 0, decodeMs: /** @type {number[]} */ ([]), done: false, elapsedMs: 0, hashes: /** @type {Record<string, string>} */ ({}) };
  report.streams.push(entry);
  const [width, height] = level.dimensions;
  const projection = new Float32Array(width * height).fill(-Infinity);
  const seen = new Uint8Array(width * height);
  const started = performance.now();
  const update = () => {
    progress.max = entry.count || 1;
    progress.value = entry.received;
    text.textContent = `level ${name}: ${entry.received}/${entry.count} bricks, ${size(entry.bytes)}, ` +
      `decode ${median(entry.decodeMs).toFixed(2)} ms median per brick, ${entry.elapsedMs.toFixed(0)} ms`;
  };
  let drawPending = false;
  const volume = client.streamVolume({ level: { xy: level.xy, z: level.z } }, { signal });
  for await (const brick of volume) {
    entry.count = brick.count;
    entry.received++;
    entry.bytes += brick.bytes;
    entry.decodeMs.push(brick.decodeMs);
    if (verify) entry.hashes[brick.brick] = checksum(brick.values);
    accumulate(projection, seen, width, brick);
    entry.elapsedMs = performance.now() - started;
    if (!drawPending) {
      drawPending = true;
      requestAnimationFrame(() => {
        drawPending = false;
        draw(projection, seen, width, height, name);
        update();
      });
    }
  }
  if (signal.aborted) return;
  await volume.done;
  entry.done = true;
  entry.elapsedMs = performance.now() - started;
  draw(projection, seen, width, height, name);
  update();
}

/**
 * @param {Float32Array} projection
 * @param {Uint8Array} seen
 * @param {number} width
 * @param {import("./cvol/client.js").VolumeBrick} brick
 */
function accumulate(projection, seen, width, brick) {
  const [nx, ny, nz] = brick.dimensions;
  const [ox, oy] = brick.origin;
  const values = brick.values;
  for (let y = 0; y < ny; y++) {
    const row = (oy + y) * width + ox;
    for (let x = 0; x < nx; x++) {
      let best = projection[row + x];
      for (let z = 0; z < nz; z++) {
        const v = values[x + nx * (y + ny * z)];
        if (v > best) best = v; // NaN compares false: blanks are skipped
      }
      projection[row + x] = best;
      seen[row + x] = 1;
    }
  }
}

/**
 * @param {Float32Array} projection
 * @param {Uint8Array} seen
 * @param {number} width
 * @param {number} height
 * @param {string} name
 */
function draw(projection, seen, width, height, name) {
  const canvas = /** @type {HTMLCanvasElement} */ (element("projection"));
  if (canvas.width !== width || canvas.height !== height) {
    canvas.width = width;
    canvas.height = height;
    const scale = Math.max(1, Math.floor(512 / Math.max(width, height)));
    canvas.style.width = `${width * scale}px`;
  }
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of projection) {
    if (Number.isFinite(v)) {
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  const span = hi > lo ? hi - lo : 1;
  const context = /** @type {CanvasRenderingContext2D} */ (canvas.getContext("2d"));
  const image = context.createImageData(width, height);
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      // Row 0 of the cube at the bottom, as astronomers draw images.
      const source = (height - 1 - y) * width + x;
      const target = 4 * (y * width + x);
      const v = projection[source];
      if (!seen[source]) {
        image.data.set([16, 19, 26, 255], target);
      } else if (!Number.isFinite(v)) {
        image.data.set([40, 48, 90, 255], target); // blank along the whole line of sight
      } else {
        const t = Math.sqrt(Math.min(1, Math.max(0, (v - lo) / span)));
        image.data.set([255 * Math.min(1, 1.6 * t), 255 * t * t, 255 * Math.max(0, 2 * t - 1), 255], target);
      }
    }
  }
  context.putImageData(image, 0, 0);
  element("projection-caption").textContent =
    `maximum along the spectral axis of level ${name} (${width} × ${height}), ${lo.toPrecision(3)} … ${hi.toPrecision(3)}, square-root stretch`;
}

const listing = await showDirectory("");
const wanted = params.get("file");
const cubes = listing.entries.filter((entry) => entry.kind === "file");
const initial = wanted ?? (cubes.length === 1 ? cubes[0].name : null);
if (initial) {
  const button = [...element("entries").querySelectorAll("button")].find((b) => b.textContent === initial);
  button?.classList.add("selected");
  await select(initial).catch(showError);
} else {
  report.ready = true;
}
