import { test } from "node:test";
import assert from "node:assert/strict";
import { module, cvolFrame as frame } from "./fixtures.mjs";

const { parseBinaryFrame, parseTextFrame, FrameError } = await module("cvol/frames.js");


test("a binary frame splits into its header and a view of its payload", () => {
  const buffer = frame({ type: "Volume", request_id: 3, brick: 7 }, [1, 2, 3, 4, 5]);
  const { header, payload } = parseBinaryFrame(buffer);
  assert.equal(header.type, "Volume");
  assert.equal(header.brick, 7);
  assert.deepEqual([...payload], [1, 2, 3, 4, 5]);
  assert.equal(payload.buffer, buffer, "no copy");
});

test("an empty payload is a frame too", () => {
  assert.equal(parseBinaryFrame(frame({ type: "Image" }, [])).payload.length, 0);
});

test("broken binary frames are refused", () => {
  const good = new Uint8Array(frame({ type: "Volume" }, [9]));
  const cases = {
    short: good.slice(0, 6),
    magic: Uint8Array.from(good, (b, i) => (i === 0 ? 0x58 : b)),
    "length past the end": (() => {
      const copy = good.slice();
      new DataView(copy.buffer).setUint32(4, 1000, true);
      return copy;
    })(),
    "not JSON": new Uint8Array(frame({}, []).byteLength).fill(0x7b).map((b, i) => (i < 4 ? good[i] : i < 8 ? [2, 0, 0, 0][i - 4] : b)),
    "no type": new Uint8Array(frame({ request_id: 1 }, [])),
  };
  for (const [name, bytes] of Object.entries(cases)) {
    assert.throws(() => parseBinaryFrame(bytes.buffer), FrameError, name);
  }
});

test("text frames: JSON objects, PONG, nothing else", () => {
  assert.equal(parseTextFrame("PONG"), null);
  assert.equal(parseTextFrame('{"type": "FileList", "entries": []}').header.type, "FileList");
  for (const text of ["[1]", "42", "{", '"Error"', "PING"]) {
    assert.throws(() => parseTextFrame(text), FrameError, text);
  }
});
