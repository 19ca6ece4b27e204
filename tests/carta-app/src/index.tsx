// The test app's frontend, shaped as CARTA's: one socket to the backend, whose message handler
// (BackendService.messageHandler) offers every frame to the plugin's client before its own ICD
// decoder; REGISTER_VIEWER, then OPEN_FILE under a file id; the 3-D widget for that file id.
// `?backend=ws://…` is the CARTA-shaped host, `file` the image, `fileId` its id.
import * as React from "react";
import * as ReactDOM from "react-dom";
import { CvolClient, isPluginFrame, registerViewerMessage, openFileMessage, readOpenFileAck, CARTA_EVENTS } from "@carta-volume/client";
import { Render3DComponent } from "./Render3DComponent";
import { Render3DWidgetStore } from "./Render3DWidgetStore";

const params = new URLSearchParams(location.search);
const backend = params.get("backend") ?? `ws://${location.hostname}:3002/`;
const file = params.get("file") ?? "radio.image";
const fileId = Number(params.get("fileId") ?? 7);

/** What the test reads: CARTA's side of the socket. */
const app = {
    cartaEvents: [] as number[],
    noDecoder: 0,
    pluginFramesInCartaDecoder: 0,
    store: null as Render3DWidgetStore | null,
    errors: [] as string[]
};
Object.assign(window, { cartaApp: app });

class BackendService {
    readonly socket: WebSocket;
    plugin: CvolClient | null = null;
    private readonly waiting = new Map<number, (body: Uint8Array) => void>();
    // CARTA's decoderMap: the events this frontend decodes.
    private readonly decoderMap = new Set<number>([CARTA_EVENTS.REGISTER_VIEWER_ACK, CARTA_EVENTS.OPEN_FILE_ACK, 23]);

    constructor(url: string) {
        this.socket = new WebSocket(url);
        this.socket.binaryType = "arraybuffer";
        this.socket.onmessage = event => this.messageHandler(event);
        this.socket.onclose = event => this.plugin?.transportClosed(event.code, event.reason);
    }

    opened() {
        return new Promise((resolve, reject) => {
            this.socket.onopen = resolve;
            this.socket.onerror = () => reject(new Error(`cannot connect to ${backend}`));
        });
    }

    next(type: number) {
        return new Promise<Uint8Array>(resolve => this.waiting.set(type, resolve));
    }

    private messageHandler(event: MessageEvent) {
        // The hook: the plugin's client claims its own frames, never CARTA's.
        if (this.plugin?.offer(event.data)) {
            return;
        }
        if (isPluginFrame(event.data)) {
            app.pluginFramesInCartaDecoder++;
        }
        if (event.data === "PONG" || !(event.data instanceof ArrayBuffer)) {
            return;
        }
        if (event.data.byteLength < 8) {
            console.warn("Unknown event format");
            return;
        }
        const type = new DataView(event.data).getUint16(0, true);
        if (!this.decoderMap.has(type)) {
            app.noDecoder++;
            return;
        }
        app.cartaEvents.push(type);
        this.waiting.get(type)?.(new Uint8Array(event.data, 8));
        this.waiting.delete(type);
    }
}

async function main() {
    const backendService = new BackendService(backend);
    await backendService.opened();
    const registered = backendService.next(CARTA_EVENTS.REGISTER_VIEWER_ACK);
    backendService.socket.send(registerViewerMessage());
    await registered;
    const socket = backendService.socket;
    backendService.plugin = await CvolClient.attach({ send: text => socket.send(text), isOpen: () => socket.readyState === WebSocket.OPEN });
    const acknowledged = backendService.next(CARTA_EVENTS.OPEN_FILE_ACK);
    socket.send(openFileMessage({ file, fileId }));
    const ack = readOpenFileAck(await acknowledged);
    if (!ack.success) {
        throw new Error(`OPEN_FILE ${file}: ${ack.message}`);
    }
    // CARTA's WidgetsStore would make this store when the widget is added, keyed by widget id.
    const store = new Render3DWidgetStore(fileId);
    app.store = store;
    ReactDOM.render(<Render3DComponent widgetStore={store} client={backendService.plugin} />, document.getElementById("root"));
}

main().catch((error: Error) => app.errors.push(`${error.name}: ${error.message}`));
