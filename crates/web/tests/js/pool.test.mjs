import { test } from "node:test";
import assert from "node:assert/strict";
import { cases, module, assetUrl, wasmBytes, payload, expected, bytesOf } from "./fixtures.mjs";
import { nodeWorkerFactory } from "./node-workers.mjs";

const { DecoderPool } = await module("cvol/pool.js");
const { PayloadError } = await module("cvol/decoder.js");
const createWorker = nodeWorkerFactory(assetUrl("cvol/decode-worker.js"));
const valid = cases.filter((c) => c.valid);

test("the pool returns every brick once, each its own", async () => {
  const pool = await DecoderPool.create({ size: 2, decoder: wasmBytes(), createWorker });
  try {
    assert.equal(pool.size, 2);
    const names = [...valid, ...valid].map((c) => c.name);
    let settled = 0;
    const results = await Promise.all(names.map((name) => pool.decode(payload(name)).then((brick) => {
      settled++;
      return brick;
    })));
    assert.equal(settled, names.length);
    results.forEach((brick, i) => {
      assert.ok(bytesOf(brick.values).equals(expected(names[i])), names[i]);
      assert.ok(brick.decodeMs >= 0);
    });
  } finally {
    pool.close();
  }
});

test("payloads are transferred, not copied", async () => {
  const pool = await DecoderPool.create({ size: 1, decoder: wasmBytes(), createWorker });
  try {
    const bytes = payload(valid[0].name);
    const pending = pool.decode(bytes);
    assert.equal(bytes.buffer.byteLength, 0, "the buffer went to the worker");
    await pending;
  } finally {
    pool.close();
  }
});

test("a refused payload rejects its own promise only", async () => {
  const pool = await DecoderPool.create({ size: 2, decoder: wasmBytes(), createWorker });
  try {
    const bad = cases.find((c) => !c.valid).name;
    const outcomes = await Promise.allSettled([valid[0].name, bad, valid[1].name].map((n) => pool.decode(payload(n))));
    assert.equal(outcomes[0].status, "fulfilled");
    assert.equal(outcomes[1].status, "rejected");
    assert.ok(outcomes[1].reason instanceof PayloadError);
    assert.equal(outcomes[2].status, "fulfilled");
  } finally {
    pool.close();
  }
});

test("a queued decode is dropped when its signal aborts", async () => {
  const pool = await DecoderPool.create({ size: 1, inFlight: 1, decoder: wasmBytes(), createWorker });
  try {
    const big = valid.find((c) => c.name.startsWith("64x64x64")).name;
    const controller = new AbortController();
    const first = pool.decode(payload(big));
    const queued = pool.decode(payload(big), { signal: controller.signal });
    controller.abort();
    await assert.rejects(queued, { name: "AbortError" });
    await first;
  } finally {
    pool.close();
  }
});
