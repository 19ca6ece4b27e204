// Node's worker_threads behind the WorkerLike interface the pool uses in browsers.
import { Worker } from "node:worker_threads";

export function nodeWorkerFactory(scriptUrl) {
  return () => {
    const worker = new Worker(scriptUrl);
    const adapter = {
      postMessage: (message, transfer) => worker.postMessage(message, transfer),
      onmessage: null,
      onerror: null,
      terminate: () => worker.terminate(),
    };
    worker.on("message", (data) => adapter.onmessage?.({ data }));
    worker.on("error", (error) => adapter.onerror?.(error));
    return adapter;
  };
}
