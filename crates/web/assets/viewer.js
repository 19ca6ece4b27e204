// @ts-check
// The hybrid viewer page: controls and layout over `VolumeView` (cvol/view.js), which does the
// rest. `?file=NAME` opens a cube at load (`&mask=MASK` with a source finder's mask), the view
// after `#view=` restores a link's view;
// `?maxTexture=N` lowers the 3-D texture limit and `?maxVoxels=N` the voxels of one texture
// (to see how a small device copes); `?codec=zfp` keeps the proxy on ZFP.
import { CvolClient, VolumeView, hostAddress, SPECTRAL_NAMES } from "./cvol/index.js";

const params = new URLSearchParams(location.search);
const element = (/** @type {string} */ id) => /** @type {HTMLInputElement} */ (document.getElementById(id));
/** Errors the page met outside the view (the tests read them beside the view's). */
const page = { errors: /** @type {string[]} */ ([]), view: /** @type {VolumeView | null} */ (null), ready: false, movie: /** @type {Blob | null} */ (null) };
Object.assign(window, { cvolPage: page });
window.addEventListener("error", (event) => page.errors.push(String(event.message)));
window.addEventListener("unhandledrejection", (event) => page.errors.push(String(event.reason)));

const connect = () => CvolClient.connect(hostAddress(location));
const number = (/** @type {string} */ id) => Number(element(id).value);
const limit = (/** @type {string} */ name) => (params.has(name) ? Number(params.get(name)) : undefined);
const view = new VolumeView(element("stage"), {
  client: await connect(),
  reconnect: connect,
  colourBar: element("colour-bar"),
  histogram: element("histogram"),
  slices: { slice: /** @type {any} */ (element("slice")), spectrum: /** @type {any} */ (element("spectrum")), readout: element("slice-readout") },
  sources: element("mask-sources"),
  maxTextureSize: limit("maxTexture"),
  maxFinerVoxels: Math.min(1 << 24, limit("maxVoxels") || Infinity),
  codecKind: params.get("codec") === "zfp" ? "zfp" : "sz3",
});
page.view = view;
Object.assign(window, { cvolView: view });

// The view's state shown in the controls: a control the user is editing keeps what they type.
/** @param {string} id @param {string} value */
const show = (id, value) => {
  const control = element(id);
  if (control.value !== value && document.activeElement !== control) control.value = value;
};
view.on("state", (state) => {
  element("connection").textContent = state.connected ? `connected to ${location.host}` : `connection to ${location.host} lost; reconnecting…`;
  element("connection").classList.toggle("error", !state.connected);
  element("status").textContent = state.status;
  const progress = /** @type {HTMLProgressElement} */ (/** @type {unknown} */ (element("progress")));
  [progress.max, progress.value] = [state.progress[1], state.progress[0]];
  if (!state.cubeDimensions) return;
  ["x", "y", "z"].forEach((axis, i) => {
    element(`${axis}0`).max = element(`${axis}1`).max = String(state.cubeDimensions?.[i]);
    show(`${axis}0`, String(state.crop[2 * i]));
    show(`${axis}1`, String(state.crop[2 * i + 1]));
  });
  show("threshold", String(state.ramp.threshold));
  show("top", String(state.ramp.top));
  element("threshold-value").textContent = `${state.ramp.threshold}σ`;
  element("tf-units").textContent = state.units.transfer;
  element("stretch-value").textContent = state.units.stretch;
  show("stretch", String(state.stretch));
  show("mode", state.mode);
  show("iso-levels", state.isoLevels.map((level) => level[0]).join(", "));
  show("mask-style", state.maskView.style ?? "labels");
  show("mask-dim", String(state.maskView.dim ?? 0.15));
  element("record").textContent = state.recording ? `recording ${state.recording.frame}/${state.recording.frames}` : "record";
  element("source-info").textContent = state.selectedText || (state.mask ? `${state.mask}: ${state.sources ? `${state.sources.length} sources` : "measuring its sources…"}` : "");
  if (state.colours) show("colours", state.colours);
  element("show-axes").checked = state.showAxes;
  const select = /** @type {HTMLSelectElement} */ (/** @type {unknown} */ (element("spectral")));
  if ([...select.options].map((o) => o.value).join() !== state.spectralChoices.join()) {
    select.replaceChildren(...state.spectralChoices.map((key) => new Option(SPECTRAL_NAMES[/** @type {keyof typeof SPECTRAL_NAMES} */ (key)] ?? key, key)));
  }
  show("spectral", state.spectral.kind);
  show("rest-frequency", state.spectral.restFrequency ? String(state.spectral.restFrequency / 1e9) : "");
  element("marker-info").textContent = state.hoveredText;
  if (state.slice) {
    const slice = state.slice;
    [element("slice-position").min, element("slice-position").max] = [String(slice.min), String(slice.max)];
    show("slice-position", String(slice.position));
    show("slice-angle", String(Math.round(slice.angle)));
    element("slice-position-value").textContent = slice.orientation === "PV" ? `offset ${Math.round(slice.position)}, at ${Math.round(slice.angle)}°` : `${{ XY: "z", XZ: "y", YZ: "x" }[slice.orientation]} = ${Math.round(slice.position)}`;
  }
});
view.on("message", (text) => { element("message").textContent = text; });
// A link reopens exactly this view: the file as `?file=`, the view's settings after `#view=`.
view.on("still", () => {
  if (!view.state.file) return;
  const address = new URL(location.href);
  address.searchParams.set("file", view.state.file);
  address.hash = new URLSearchParams({ view: JSON.stringify(view.settings) }).toString();
  history.replaceState(null, "", address);
});
const failed = (/** @type {unknown} */ error) => { element("message").textContent = String(error instanceof Error ? error.message : error); };

// Controls → the view's methods.
/** @param {string} id @param {string} event @param {() => void} action */
const bind = (id, event, action) => element(id).addEventListener(event, () => {
  try {
    action();
  } catch (error) {
    failed(error);
  }
});
bind("mode", "change", () => view.setMode(/** @type {any} */ (element("mode").value)));
bind("colours", "change", () => view.setRamp({ colours: element("colours").value }));
for (const id of ["threshold", "top"]) {
  bind(id, "input", () => {
    element("preset").value = "";
    view.setRamp({ [id]: number(id) });
  });
}
bind("preset", "change", () => {
  const [from, to] = element("preset").value.split(",");
  const peak = Math.round(10 * (view.state.peakSigma ?? 10)) / 10;
  if (from) view.setRamp({ threshold: Number(from), top: to === "max" ? peak : Number(to) });
});
const crop = () => ["x0", "x1", "y0", "y1", "z0", "z1"].map(number);
for (const id of ["x0", "x1", "y0", "y1", "z0", "z1"]) bind(id, "input", () => view.setCrop(crop()));
bind("reset-crop", "click", () => {
  const [nx, ny, nz] = view.state.cubeDimensions ?? [1, 1, 1];
  view.setCrop([0, nx, 0, ny, 0, nz]);
});
bind("stretch", "input", () => view.setStretch(number("stretch")));
bind("show-axes", "change", () => view.setShowAxes(element("show-axes").checked));
bind("spectral", "change", () => view.setSpectral({ kind: element("spectral").value }));
bind("rest-frequency", "input", () => view.setSpectral({ restFrequency: 1e9 * (number("rest-frequency") || 0) }));
bind("load-catalogue", "click", () => {
  view.loadCatalogue(element("catalogue").value.trim()).then(() => {
    element("sources").replaceChildren(...(view.state.catalogue?.list ?? []).map((source) => {
      const item = document.createElement("li");
      const button = document.createElement("button");
      [button.type, button.textContent, button.title] = ["button", source.label, source.title];
      button.addEventListener("click", () => view.centreOnSource(source.line));
      item.append(button);
      return item;
    }));
  }, failed);
});
bind("save-image", "click", () => {
  view.saveFigure({ width: number("figure-width"), height: number("figure-height") }).then((blob) => {
    const link = document.createElement("a");
    link.href = URL.createObjectURL(blob);
    link.download = `${view.state.file?.split("/").pop()?.replace(/\.[^.]*$/, "") ?? "cube"}-view.png`;
    link.click();
    setTimeout(() => URL.revokeObjectURL(link.href), 60_000);
  }, failed);
});
for (const orientation of /** @type {const} */ (["XY", "XZ", "YZ", "PV"])) {
  bind(`slice-${orientation.toLowerCase()}`, "click", () => {
    const dimensions = view.state.cubeDimensions;
    const axis = { XY: 2, XZ: 1, YZ: 0, PV: -1 }[orientation];
    if (dimensions) view.showSlice(orientation, axis < 0 ? 0 : Math.floor((dimensions[axis] - 1) / 2));
  });
}
bind("slice-position", "input", () => view.showSlice(view.state.slice?.orientation ?? "XY", number("slice-position")));
bind("slice-angle", "input", () => view.showSlice("PV", view.state.slice?.orientation === "PV" ? view.state.slice.position : 0, number("slice-angle")));

/** The folder listed (relative to the served root, "" for the root). */
const folder = { path: "" };
async function showFolder(/** @type {string} */ directory) {
  const list = await view.client.listFiles(directory);
  folder.path = list.directory;
  element("path").textContent = folder.path ? `/${folder.path}` : "/";
  const join = (/** @type {string} */ name) => (folder.path ? `${folder.path}/${name}` : name);
  /** @type {[string, () => void, string][]} */
  const items = folder.path ? [["↑ ..", () => showFolder(folder.path.split("/").slice(0, -1).join("/")).catch(failed), ""]] : [];
  for (const entry of list.entries) {
    if (entry.kind === "directory") items.push([`${entry.name}/`, () => showFolder(join(entry.name)).catch(failed), ""]);
    else items.push([entry.name, () => open(join(entry.name)), join(entry.name)]);
  }
  element("entries").replaceChildren(...items.map(([label, action, file]) => {
    const li = document.createElement("li");
    const button = document.createElement("button");
    [button.textContent, button.dataset.file] = [label, file];
    button.classList.toggle("selected", !!file && view.state.file === file);
    button.addEventListener("click", action);
    li.append(button);
    return li;
  }));
}
function open(/** @type {string} */ file, /** @type {import("./cvol/view.js").ViewSettings} */ settings = {}, /** @type {string} */ mask = "") {
  for (const button of element("entries").querySelectorAll("button")) button.classList.toggle("selected", button.dataset.file === file);
  return view.open(mask ? { file, mask } : { file }, { settings }).catch(failed);
}
element("open-mask").addEventListener("click", () => {
  if (view.state.file) open(view.state.file, view.settings, element("mask").value.trim());
});
// Isosurface levels in σ: translucent blues and greens, the last opaque gold.
const ISO_COLOURS = [[0.35, 0.6, 1], [0.45, 0.85, 0.55], [0.9, 0.45, 0.8]];
const ISO_LAST = [1, 0.75, 0.3];
element("iso-levels").addEventListener("change", () => {
  const sigmas = element("iso-levels").value.split(/[\s,]+/).filter(Boolean).map(Number);
  const levels = sigmas.map((sigma, i) => (i === sigmas.length - 1 ? [sigma, ...ISO_LAST, 1] : [sigma, ...ISO_COLOURS[i % ISO_COLOURS.length], 0.35]));
  try {
    view.setIsoLevels(levels);
  } catch (error) {
    failed(error);
  }
});
// The movie: the view turning once, downloaded as <cube>-orbit.mp4.
element("record").addEventListener("click", () => {
  view.recordMovie({ frames: number("movie-frames") }).then((blob) => {
    const link = document.createElement("a");
    link.href = URL.createObjectURL(blob);
    link.download = `${(view.state.file ?? "cube").split("/").pop()?.replace(/\.[^.]*$/, "")}-orbit.mp4`;
    link.click();
    page.movie = blob;
  }, failed);
});
element("mask-style").addEventListener("change", () => view.setMaskView({ style: element("mask-style").value === "inside" ? "inside" : "labels" }));
element("mask-dim").addEventListener("input", () => view.setMaskView({ dim: number("mask-dim") }));
// After a reconnect the folder is listed again (the view reopens its cube itself).
let reconnects = 0;
view.on("state", (state) => {
  if (state.reconnects === reconnects) return;
  reconnects = state.reconnects;
  showFolder(folder.path).catch(failed);
});

await showFolder("");
const wanted = params.get("file");
/** @type {import("./cvol/view.js").ViewSettings} */
let linked = {};
try {
  linked = JSON.parse(new URLSearchParams(location.hash.slice(1)).get("view") ?? "{}");
} catch {
  failed(`the link's view is not readable: ${location.hash}`);
}
if (params.has("mask")) element("mask").value = params.get("mask") ?? "";
if (wanted) await open(wanted, linked, params.get("mask") ?? "");
page.ready = true;
