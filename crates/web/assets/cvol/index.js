// @ts-check
/**
 * The carta-volume browser client: `VolumeView` is the 3-D view as one component (the proxy,
 * the server's stills, axes, markers, transfer function, slices, figures); `CvolClient`
 * speaks the protocol (`docs/protocol.md`), `DecoderPool` decodes bricks in Web Workers,
 * `BrickDecoder` on the calling thread; the controllers the view is made of are exported for
 * widgets that compose their own. `docs/client.md` is the guide.
 * @module
 */
/** @typedef {import("./view.js").ViewState} ViewState */
/** @typedef {import("./view.js").ViewSettings} ViewSettings */
/** @typedef {import("./view.js").VolumeViewOptions} VolumeViewOptions */
/** @typedef {import("./view.js").StillEvent} StillEvent */
/** @typedef {import("./camera.js").ImageCamera} ImageCamera */
/** @typedef {import("./camera.js").Orbit} Orbit */
/** @typedef {import("./transfer.js").TransferFunction} TransferFunction */
export { VolumeView, Disposed, defaultStretch } from "./view.js";
export { CvolClient, CvolError, Superseded, VolumeStream, imageParts, hostAddress } from "./client.js";
export { BrickDecoder, PayloadError, compileDecoder, payloadFromJson, DECODER_URL } from "./decoder.js";
export { DecoderPool, browserWorker } from "./pool.js";
export { HybridStills } from "./hybrid.js";
export { LevelLoader } from "./loader.js";
export { ProxyRenderer, placeBrick } from "./proxy.js";
export { OrbitCamera, orbitGestures, defaultOrbit } from "./camera.js";
export { COLOUR_MAPS, HistogramEditor, paintColourBar, rampTransferFunction, rampOf, transferFunctionProblem } from "./transfer.js";
export { CatalogueMarkers, markerNear } from "./markers.js";
export { SOURCE_PALETTE, labelColour, labelCss, rankLabels, entryTable, labelAt } from "./sources.js";
export { Emitter, Store } from "./store.js";
export { SlicePanel, planeOf, colourOf } from "./slices.js";
export { WorldAxes, projector, spectralChoices, defaultSpectral, SPECTRAL_NAMES, ticksBetween, formatRa, formatDec } from "./axes.js";
export { isPluginFrame, parseBinaryFrame, parseTextFrame, FrameError } from "./frames.js";
export { cartaMessage, openFileMessage, registerViewerMessage, readOpenFileAck, CARTA_EVENTS } from "./carta-icd.js";
