// @ts-check
/**
 * The carta-volume browser client: `CvolClient` speaks the protocol (`docs/protocol.md`),
 * `DecoderPool` decodes bricks in Web Workers, `BrickDecoder` decodes on the calling thread.
 * `docs/client.md` is the guide.
 * @module
 */
export { CvolClient, CvolError, Superseded, VolumeStream, imageParts } from "./client.js";
export { BrickDecoder, PayloadError, compileDecoder, payloadFromJson, DECODER_URL } from "./decoder.js";
export { DecoderPool, browserWorker } from "./pool.js";
export { HybridStills } from "./hybrid.js";
export { LevelLoader } from "./loader.js";
export { ProxyRenderer, placeBrick } from "./proxy.js";
export { SlicePanel, planeOf, colourOf } from "./slices.js";
export { WorldAxes, projector, spectralChoices, ticksBetween, formatRa, formatDec } from "./axes.js";
export { isPluginFrame, parseBinaryFrame, parseTextFrame, FrameError } from "./frames.js";
