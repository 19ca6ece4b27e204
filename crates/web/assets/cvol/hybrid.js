// @ts-check
/**
 * The hybrid policy between the local proxy and the server's stills, as a piece a 3-D widget
 * embeds (the dev server's viewer and a CARTA widget alike): any change of the view hides the
 * still and restarts a pause timer; once the user has paused (200 ms, or the end of a drag) the
 * still of exactly that view is asked for, progressively (a coarse preview, then the frame);
 * a still of a view the user has left is never shown, and a request the server superseded is
 * dropped. It knows nothing of the page: the widget says what the view is and where a still
 * goes.
 * @module
 */
import { Superseded } from "./client.js";

/** @typedef {import("./client.js").ImageReply} ImageReply */

/**
 * @typedef {object} StillShown
 * @property {ImageReply} image the reply (its `data` is the JPEG or PNG)
 * @property {boolean} final false for a progressive request's preview
 * @property {number} requestedAt performance.now() when it was asked for
 * @property {number} serverMs the server's time for it (render, readback, encode; preview
 *   included for the final frame)
 * @property {() => boolean} current whether the view is still the one it shows (check it
 *   again when an image element has decoded it, before showing it)
 */

/**
 * @typedef {object} HybridOptions
 * @property {{requestImage: (request: Record<string, any>, options?: {onPreview?: (image: ImageReply) => void}) => Promise<ImageReply>}} client
 *   a CvolClient
 * @property {() => Record<string, any> | null} view the Image request of the current view
 *   (camera, size, transfer function, crop, file or file_id); null when there is none yet
 * @property {(shown: StillShown) => void} show puts a still on screen
 * @property {() => void} hide takes it off (the proxy shows)
 * @property {() => void} [settled] called with each pause, after the still is asked for (a
 *   widget refines its proxy then)
 * @property {() => void} [dropped] a still was dropped (of a view left behind, or superseded)
 * @property {(error: unknown) => void} [failed] a still that failed other than by being superseded
 * @property {number} [idleMs] the pause (default 200 ms)
 * @property {Record<string, any>} [imageOptions] merged into each request (default JPEG,
 *   quality 92, progressive)
 */

export class HybridStills {
  /** @param {HybridOptions} options */
  constructor(options) {
    /** @private */ this.options = options;
    /** @private */ this.idleMs = options.idleMs ?? 200;
    /** @private @type {ReturnType<typeof setTimeout> | undefined} */ this.timer = undefined;
    /** Counts changes of the view: a still is shown only while this is what it was asked at. */
    this.version = 0;
    /** Whether a drag is in progress: the still waits for its end, however slow the events. */
    this.dragging = false;
    /** Stills asked for, shown (final frames) and dropped (stale or superseded). */
    this.counts = { asked: 0, shown: 0, dropped: 0 };
  }

  /** The view changed (any input): the still hides, and a new one waits for the pause. */
  changed() {
    this.version++;
    this.options.hide();
    clearTimeout(this.timer);
    if (!this.dragging) this.timer = setTimeout(() => this.settle(), this.idleMs);
  }

  /** A drag began: no still until it ends. */
  dragStarted() {
    this.dragging = true;
    clearTimeout(this.timer);
  }

  /** The drag ended: the pause starts now. */
  dragEnded() {
    this.dragging = false;
    this.changed();
  }

  /** Stops the timer (the widget goes away, or another cube opens). */
  stop() {
    clearTimeout(this.timer);
    this.version++;
  }

  /** The user paused: the still of this view now (and the widget's own refinement). */
  settle() {
    clearTimeout(this.timer);
    this.ask().catch((error) => this.options.failed?.(error));
    this.options.settled?.();
  }

  /**
   * Asks for the still of the current view; resolves when it was shown, dropped or failed.
   * @returns {Promise<void>}
   */
  async ask() {
    const view = this.options.view();
    if (!view) return;
    const version = this.version;
    const current = () => version === this.version;
    const requestedAt = performance.now();
    let serverMs = 0;
    this.counts.asked++;
    const shown = (/** @type {ImageReply} */ image, /** @type {boolean} */ final) => {
      const t = image.timings ?? {};
      serverMs += (t.render_ms ?? 0) + (t.readback_ms ?? 0) + (t.encode_ms ?? 0);
      this.options.show({ image, final, requestedAt, serverMs, current });
    };
    try {
      const request = { ...view, format: "jpeg", quality: 92, progressive: true, ...this.options.imageOptions };
      const image = await this.options.client.requestImage(request, {
        onPreview: (preview) => {
          if (current()) shown(preview, false);
        },
      });
      if (!current()) {
        this.counts.dropped++; // the user moved on: never show a still of a view left behind
        this.options.dropped?.();
        return;
      }
      this.counts.shown++;
      shown(image, true);
    } catch (error) {
      // Superseded: the server drew a newer request instead; never shown either way.
      if (!(error instanceof Superseded)) throw error;
      this.counts.dropped++;
      this.options.dropped?.();
    }
  }
}
