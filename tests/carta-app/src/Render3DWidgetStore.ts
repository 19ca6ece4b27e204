// The widget's MobX store, as CARTA keeps one per widget in its WidgetsStore: it mirrors what
// the view announces (never writes the view's state itself) and says what the widget shows.
import { action, makeObservable, observable } from "mobx";
import type { ImageCamera, ViewState } from "@carta-volume/client";

export class Render3DWidgetStore {
    readonly fileId: number;
    camera: ImageCamera | null = null;
    level: string | null = null;
    ready = false;
    stillsShown = 0;
    proxyFrames = 0;
    errors: string[] = [];

    constructor(fileId: number) {
        this.fileId = fileId;
        makeObservable(this, {
            camera: observable.ref,
            level: observable,
            ready: observable,
            stillsShown: observable,
            proxyFrames: observable,
            errors: observable,
            mirror: action,
            countProxyFrame: action,
            addError: action
        });
    }

    mirror(state: Readonly<ViewState>, camera: ImageCamera) {
        this.camera = camera;
        this.level = state.level;
        this.ready = state.ready;
        this.stillsShown = state.stillsShown;
    }

    countProxyFrame() {
        this.proxyFrames++;
    }

    addError(message: string) {
        this.errors.push(message);
    }
}
