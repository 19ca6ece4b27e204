// The widget component, as CARTA's are: a static WIDGET_CONFIG, its store from the props, and
// VolumeView mounted into its own element (made in componentDidMount, ended in
// componentWillUnmount).
import * as React from "react";
import { observer } from "mobx-react";
import { CvolClient, VolumeView } from "@carta-volume/client";
import { Render3DWidgetStore } from "./Render3DWidgetStore";

interface Render3DProps {
    widgetStore: Render3DWidgetStore;
    client: CvolClient;
}

export const Render3DComponent = observer(
    class Render3DComponent extends React.Component<Render3DProps> {
        static get WIDGET_CONFIG() {
            return {
                id: "render-3d",
                type: "render-3d",
                title: "3D View",
                isCloseable: true,
                defaultWidth: 640,
                defaultHeight: 480,
                minWidth: 320,
                minHeight: 240,
                helpType: "RENDER_3D"
            };
        }

        private readonly container = React.createRef<HTMLDivElement>();
        private view: VolumeView | null = null;

        componentDidMount() {
            const element = this.container.current;
            if (!element) {
                return;
            }
            const store = this.props.widgetStore;
            const view = new VolumeView(element, { client: this.props.client });
            this.view = view;
            view.on("state", state => store.mirror(state, view.camera));
            view.on("proxy", () => store.countProxyFrame());
            view.on("error", error => store.addError(error.message));
            view.open({ fileId: store.fileId }).catch((error: Error) => store.addError(error.message));
        }

        componentWillUnmount() {
            this.view?.dispose();
            this.view = null;
        }

        render() {
            const store = this.props.widgetStore;
            return (
                <div>
                    <div ref={this.container} style={{ width: 640, height: 480, position: "relative" }} />
                    <div className="render-3d-status">{store.ready ? `level ${store.level}, ${store.stillsShown} stills` : "loading…"}</div>
                </div>
            );
        }
    }
);
