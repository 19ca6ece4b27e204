// The client on a socket it does not own (CARTA's one connection): it sends through the
// frontend's function, claims only its own frames (JSON text, CVOL binary), never CARTA's
// (binary with an 8-byte ICD header, PONG), and ends its requests when told the socket closed.
import { test } from "node:test";
import assert from "node:assert/strict";
import { module, cvolFrame } from "./fixtures.mjs";

const { CvolClient, Superseded, isPluginFrame, imageParts } = await module("cvol/index.js");

/** A frontend's socket: what the client sent, and whether it is open. */
function sharedSocket() {
  const sent = [];
  return { sent, open: true, send: (text) => sent.push(text), isOpen() { return this.open; } };
}

/** CARTA's binary message: {u16 event type, u16 ICD version, u32 request id} + a body. */
function cartaFrame(eventType, requestId, body = [8, 1]) {
  const bytes = new Uint8Array(8 + body.length);
  const view = new DataView(bytes.buffer);
  view.setUint16(0, eventType, true);
  view.setUint16(2, 28, true);
  view.setUint32(4, requestId, true);
  bytes.set(body, 8);
  return bytes.buffer;
}

const noDecoder = { decode: async () => { throw new Error("no bricks in these tests"); } };

test("the plugin's frames are claimed and CARTA's are not", () => {
  assert.equal(isPluginFrame('{"type": "FileList"}'), true);
  assert.equal(isPluginFrame(cvolFrame({ type: "Image" })), true);
  assert.equal(isPluginFrame(new Uint8Array(cvolFrame({ type: "Image" }))), true);
  // REGISTER_VIEWER_ACK (18), OPEN_FILE_ACK (21), RASTER_TILE_DATA (32), an empty body, PONG.
  for (const frame of [cartaFrame(18, 1), cartaFrame(21, 2), cartaFrame(32, 0, [1, 2, 3, 4, 5, 6]), cartaFrame(21, 3, [])]) {
    assert.equal(isPluginFrame(frame), false);
  }
  assert.equal(isPluginFrame("PONG"), false);
  assert.equal(isPluginFrame(new ArrayBuffer(3)), false);
});

test("a client on a shared socket sends through it and takes only its replies", async () => {
  const socket = sharedSocket();
  const client = await CvolClient.attach(socket, { decoder: noDecoder });
  const listing = client.listFiles("");
  assert.equal(socket.sent.length, 1, "one request sent, no PING: the frontend keeps the socket alive");
  const request = JSON.parse(socket.sent[0]);
  assert.equal(request.type, "FileList");
  // CARTA's traffic on the same socket is left to the frontend's decoder.
  assert.equal(client.offer(cartaFrame(21, request.request_id)), false);
  assert.equal(client.offer("PONG"), false);
  const reply = { type: "FileList", request_id: request.request_id, directory: "", entries: [] };
  assert.equal(client.offer(JSON.stringify(reply)), true);
  assert.deepEqual((await listing).entries, []);
  // A still by file id, answered in a CVOL binary frame.
  const still = client.requestImage({ file_id: 3, width: 2, height: 2, format: "png" });
  const image = JSON.parse(socket.sent[1]);
  assert.equal(image.file_id, 3);
  assert.equal(client.offer(cvolFrame({ type: "Image", request_id: image.request_id, format: "png", width: 2, height: 2 })), true);
  assert.equal((await still).width, 2);
  // Coordinates: the request as the protocol has it, the reply's points as they came.
  const converted = client.coordinates({ pixels: [[0, 0, 0], [1e7, 0, 0]], fileId: 3 });
  const coordinates = JSON.parse(socket.sent[2]);
  assert.deepEqual(coordinates, { type: "Coordinates", pixels: [[0, 0, 0], [1e7, 0, 0]], file_id: 3, request_id: coordinates.request_id });
  const failures = [{ index: 1, reason: "wcslib: One or more of the pixel coordinates were invalid" }];
  assert.equal(client.offer(JSON.stringify({ type: "Coordinates", request_id: coordinates.request_id, file: "x", axes: [], world: [[1, 2, 3], null], failures })), true);
  assert.deepEqual((await converted).failures, failures);
  // A reply to nothing pending is still the plugin's: claimed, and dropped.
  assert.equal(client.offer(JSON.stringify({ type: "VolumeDone", request_id: 99 })), true);
});

test("the socket closing ends the requests in flight; a detached client claims nothing", async () => {
  const socket = sharedSocket();
  const client = await CvolClient.attach(socket, { decoder: noDecoder });
  const closed = new Promise((resolve) => client.addEventListener("close", (event) => resolve(event.detail)));
  const pending = client.selectFile("cube.fits");
  client.transportClosed(1006, "lost");
  await assert.rejects(pending, Superseded);
  assert.deepEqual(await closed, { code: 1006, reason: "lost" });
  await assert.rejects(client.listFiles(), Superseded);
  assert.equal(socket.sent.length, 1, "nothing sent after the close");

  const other = await CvolClient.attach(socket, { decoder: noDecoder });
  const inFlight = other.listFiles();
  other.close();
  await assert.rejects(inFlight, Superseded);
  assert.equal(other.offer(JSON.stringify({ type: "FileList", request_id: 1 })), false);
  await assert.rejects(other.listFiles(), Superseded);
  socket.open = false;
  const third = await CvolClient.attach(socket, { decoder: noDecoder });
  await assert.rejects(third.listFiles(), Superseded, "a closed frontend socket fails requests at once");
});

test("an Image reply's depth image is read from both framings, and a wrong one refused", () => {
  const depths = [1.5, Infinity, 42.25, 7];
  const bytes = new Uint8Array(16);
  const view = new DataView(bytes.buffer);
  depths.forEach((d, i) => view.setFloat32(4 * i, d, true));
  const file = Uint8Array.from([0x89, 0x50, 0x4e, 0x47, 1, 2, 3]); // 7 bytes: an odd offset
  const header = { type: "Image", request_id: 5, width: 2, height: 2, depth: { encoding: "float32_le", image_bytes: 7 } };
  const binary = new Uint8Array(7 + 16);
  binary.set(file);
  binary.set(bytes, 7);
  const fromBinary = imageParts(header, binary);
  assert.deepEqual([...fromBinary.data], [...file]);
  assert.deepEqual([...(fromBinary.depth ?? [])], depths);
  const base64 = (/** @type {Uint8Array} */ b) => btoa(String.fromCharCode(...b));
  const fromText = imageParts({ ...header, data: base64(file), depth_data: base64(bytes) }, null);
  assert.deepEqual([...(fromText.depth ?? [])], depths);
  assert.deepEqual([...fromText.data], [...file]);
  // Without `depth`, the whole payload is the image.
  assert.equal(imageParts({ ...header, depth: undefined }, binary).depth, undefined);
  assert.equal(imageParts({ ...header, depth: undefined }, binary).data.length, 23);
  assert.throws(() => imageParts(header, binary.subarray(0, 22)), /15 bytes of depth for 4 pixels/);
  assert.throws(() => imageParts({ ...header, depth: { encoding: "float16", image_bytes: 7 } }, binary), /float16/);
});

test("a slice resolves with its header and float32 values, a spectrum with its reply", async () => {
  const socket = sharedSocket();
  const client = await CvolClient.attach(socket, { decoder: noDecoder });
  const plane = client.slice({ origin: [0, 3, 0], u: [1, 0, 0], v: [0, 0, 1], width: 3, height: 2, fileId: 4 });
  const request = JSON.parse(socket.sent[0]);
  assert.deepEqual(
    { type: request.type, origin: request.origin, u: request.u, v: request.v, width: request.width, height: request.height, file_id: request.file_id, binary: request.binary },
    { type: "Slice", origin: [0, 3, 0], u: [1, 0, 0], v: [0, 0, 1], width: 3, height: 2, file_id: 4, binary: true },
  );
  // Six values; a header of odd length puts them off a float's alignment.
  const values = new Float32Array([1.5, NaN, -2, 0, 1e30, 7]);
  const header = { type: "Slice", request_id: request.request_id, width: 3, height: 2, finite: 5, pad: "x" };
  assert.equal(client.offer(cvolFrame(header, new Uint8Array(values.buffer))), true);
  const got = await plane;
  assert.equal(got.header.finite, 5);
  assert.deepEqual(Array.from(got.values), Array.from(values));

  const spectrum = client.spectrum({ region: { box: [0, 4, 0, 4] }, statistic: "sum", channels: [2, 5] });
  const asked = JSON.parse(socket.sent[1]);
  assert.deepEqual({ type: asked.type, region: asked.region, statistic: asked.statistic, channels: asked.channels },
                   { type: "Spectrum", region: { box: [0, 4, 0, 4] }, statistic: "sum", channels: [2, 5] });
  client.offer(JSON.stringify({ type: "Spectrum", request_id: asked.request_id, values: [1, null, 3], world: [1, 2, 3] }));
  assert.deepEqual((await spectrum).values, [1, null, 3]);

  // Refused: the promise rejects with the server's code.
  const refused = client.spectrum({ x: 1.5, y: 2 });
  const bad = JSON.parse(socket.sent[2]);
  client.offer(JSON.stringify({ type: "Error", request_id: bad.request_id, code: "bad_field", message: "Spectrum: x 1.5 …" }));
  await assert.rejects(refused, (error) => error.code === "bad_field");
});

test("a Volume stream the socket's close ends is told through its iterator, with no unhandled rejection", async () => {
  const unhandled = [];
  const record = (reason) => unhandled.push(String(reason));
  process.on("unhandledRejection", record);
  try {
    const socket = sharedSocket();
    const client = await CvolClient.attach(socket, { decoder: noDecoder });
    const stream = client.streamVolume({ level: { xy: 1, z: 1 } });
    // The consumer is busy elsewhere when the socket closes: nothing pulls the stream yet.
    client.transportClosed(1001, "the server is shutting down");
    await new Promise((resolve) => setTimeout(resolve, 20));
    assert.deepEqual(unhandled, [], "a rejection no one had asked for yet was reported unhandled");
    const iterator = stream[Symbol.asyncIterator]();
    await assert.rejects(iterator.next(), Superseded, "the consumer's next pull hears of the close");
    await assert.rejects(stream.done, Superseded);
  } finally {
    process.off("unhandledRejection", record);
  }
});
