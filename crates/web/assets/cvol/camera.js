// @ts-check
/**
 * The orbit camera every page of the 3-D view uses: angles around the crop's centre, a pan in
 * the screen's plane and a distance, turned into the Image request's `camera` object; and the
 * pointer gestures that move it (one pointer orbits, shift or the middle button or two fingers
 * pan, a pinch or the wheel zooms). It knows nothing of the cube's data or the server.
 * @module
 */

/** @typedef {[number, number, number, number, number, number]} Crop */
/** @typedef {[number, number, number]} Vector */

/**
 * @typedef {object} Orbit
 * @property {number} azimuth radians about +z, from +x
 * @property {number} elevation radians above the xy plane (kept within ±1.5)
 * @property {number} distance world units from the focal point
 * @property {[number, number]} pan the focal point's offset from the crop's centre, in world
 *   units along the screen's right and up
 */

/**
 * @typedef {object} ImageCamera the Image request's camera (docs/protocol.md)
 * @property {number[]} position
 * @property {number[]} focal_point
 * @property {number[]} view_up
 * @property {number} view_angle degrees, vertical
 * @property {boolean} [parallel]
 */

/** The view's vertical angle (degrees): what `fit` frames the box in. */
export const VIEW_ANGLE = 30;

const dot = (/** @type {number[]} */ a, /** @type {number[]} */ b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];

/** The default orbit before a cube is fitted: from the front left, a little above. */
export const defaultOrbit = () => /** @type {Orbit} */ ({ azimuth: -0.6, elevation: 0.45, distance: 0, pan: [0, 0] });

export class OrbitCamera {
  /** @param {Partial<Orbit>} [orbit] */
  constructor(orbit = {}) {
    /** @private @type {Orbit} */
    this.orbit = { ...defaultOrbit(), ...orbit };
  }

  /** @returns {Orbit} a copy */
  get value() {
    const { azimuth, elevation, distance, pan } = this.orbit;
    return { azimuth, elevation, distance, pan: [pan[0], pan[1]] };
  }

  /**
   * Replaces any of the orbit's fields (elevation clamped, distance kept positive).
   * @param {Partial<Orbit>} orbit
   */
  set(orbit) {
    const next = { ...this.orbit, ...orbit };
    if (![next.azimuth, next.elevation, next.distance, ...next.pan].every(Number.isFinite)) throw new RangeError(`orbit ${JSON.stringify(orbit)}: every field must be a finite number`);
    next.elevation = Math.max(-1.5, Math.min(1.5, next.elevation));
    next.distance = Math.max(1e-6, next.distance);
    next.pan = [next.pan[0], next.pan[1]];
    this.orbit = next;
  }

  /** The direction from the focal point to the camera, and the screen's right and up (world). */
  basis() {
    const { azimuth, elevation } = this.orbit;
    const back = [Math.cos(elevation) * Math.cos(azimuth), Math.cos(elevation) * Math.sin(azimuth), Math.sin(elevation)];
    // right = forward × z and up = right × forward, with forward = −back.
    const norm = Math.hypot(back[0], back[1]) || 1;
    const right = [-back[1] / norm, back[0] / norm, 0];
    const up = [-right[1] * back[2], right[0] * back[2], right[1] * back[0] - right[0] * back[1]];
    return { back, right, up };
  }

  /** The crop's centre in world units (voxel centres at integers, z scaled by `spacing`). */
  static centre(/** @type {Crop} */ crop, /** @type {number[]} */ spacing) {
    return [0, 1, 2].map((k) => ((crop[2 * k] + crop[2 * k + 1] - 1) / 2) * spacing[k]);
  }

  /** The Image request's camera for a view of `crop` with voxels `spacing` apart. @returns {ImageCamera} */
  camera(/** @type {Crop} */ crop, /** @type {number[]} */ spacing) {
    const { back, right, up } = this.basis();
    const { pan, distance } = this.orbit;
    const focal = OrbitCamera.centre(crop, spacing).map((c, i) => c + pan[0] * right[i] + pan[1] * up[i]);
    const position = focal.map((c, i) => c + distance * back[i]);
    return { position, focal_point: focal, view_up: [0, 0, 1], view_angle: VIEW_ANGLE };
  }

  /**
   * Takes an Image request's camera: the orbit whose camera looks from `position` at
   * `focal_point`. The orbit keeps +z up; a `view_up` with a roll about the line of sight is
   * not kept (the orbit cannot express it).
   * @param {ImageCamera} camera @param {Crop} crop @param {number[]} spacing
   */
  look(camera, crop, spacing) {
    const { position, focal_point: focal } = camera;
    if (![...position, ...focal].every(Number.isFinite) || position.length !== 3 || focal.length !== 3) throw new RangeError(`camera ${JSON.stringify(camera)}: position and focal_point must be three finite numbers each`);
    const back = position.map((p, i) => p - focal[i]);
    const distance = Math.hypot(...back);
    if (!(distance > 0)) throw new RangeError(`camera ${JSON.stringify(camera)}: position and focal_point are the same point`);
    const elevation = Math.asin(Math.max(-1, Math.min(1, back[2] / distance)));
    const azimuth = Math.atan2(back[1], back[0]);
    this.set({ azimuth, elevation, distance, pan: [0, 0] });
    const { right, up } = this.basis();
    const offset = focal.map((f, i) => f - OrbitCamera.centre(crop, spacing)[i]);
    this.set({ pan: [dot(offset, right), dot(offset, up)] });
  }

  /** Turns the orbit by a drag of (`dx`, `dy`) CSS pixels. */
  rotate(/** @type {number} */ dx, /** @type {number} */ dy) {
    this.set({ azimuth: this.orbit.azimuth - dx * 0.01, elevation: this.orbit.elevation + dy * 0.01 });
  }

  /** Moves the focal point with the screen, on a view `height` CSS pixels tall: a pointer moving right drags the cube right. */
  panBy(/** @type {number} */ dx, /** @type {number} */ dy, /** @type {number} */ height) {
    const perPixel = (2 * this.orbit.distance * Math.tan((VIEW_ANGLE * Math.PI) / 360)) / Math.max(1, height);
    const [u, v] = this.orbit.pan;
    this.set({ pan: [u - dx * perPixel, v + dy * perPixel] });
  }

  /** Moves closer (`factor` < 1) or away. */
  zoom(/** @type {number} */ factor) {
    if (Number.isFinite(factor) && factor > 0) this.set({ distance: this.orbit.distance * factor });
  }

  /** Pans so that the world point `target` is at the frame's centre. */
  centreOn(/** @type {number[]} */ target, /** @type {Crop} */ crop, /** @type {number[]} */ spacing) {
    const { right, up } = this.basis();
    const offset = target.map((t, k) => t - OrbitCamera.centre(crop, spacing)[k]);
    this.set({ pan: [dot(offset, right), dot(offset, up)] });
  }

  /**
   * The default view of a box of `extent` world units: the orbit's angles reset, no pan, and
   * the least distance at which every corner projects inside 85 % of the view (so that the
   * axes of the default view are on screen), on a frame `aspect` wide for one tall.
   * @param {number[]} extent @param {number} aspect
   */
  fit(extent, aspect) {
    this.set({ ...defaultOrbit(), distance: 1 });
    const { back, right, up } = this.basis();
    const half = extent.map((e) => e / 2);
    const tan = 0.85 * Math.tan((VIEW_ANGLE * Math.PI) / 360);
    const wide = Number.isFinite(aspect) && aspect > 0 ? aspect : 4 / 3;
    let distance = 0;
    for (let corner = 0; corner < 8; corner++) {
      const c = half.map((h, k) => ((corner >> k) & 1 ? h : -h));
      distance = Math.max(distance, dot(c, back) + Math.abs(dot(c, up)) / tan, dot(c, back) + Math.abs(dot(c, right)) / (tan * wide));
    }
    this.set({ distance });
  }
}

/**
 * @typedef {object} GestureHandlers
 * @property {() => void} changed the orbit moved
 * @property {() => void} dragStarted a pointer went down
 * @property {() => void} dragEnded the last pointer went up
 * @property {(dx: number) => void} [turn] an alt-drag of `dx` CSS pixels (the slice's cut)
 */

/**
 * The pointer gestures on `element` that move `camera`; `dispose()` (or the signal) removes them.
 * @param {HTMLElement} element @param {OrbitCamera} camera @param {GestureHandlers} handlers
 * @param {AbortSignal} signal
 */
export function orbitGestures(element, camera, handlers, signal) {
  /** The pointers down, by id: where each was last. */
  const pointers = new Map();
  const pair = () => /** @type {{x: number, y: number}[]} */ ([...pointers.values()]);
  const spread = () => {
    const [a, b] = pair();
    return Math.hypot(a.x - b.x, a.y - b.y);
  };
  const middle = () => {
    const [a, b] = pair();
    return { x: (a.x + b.x) / 2, y: (a.y + b.y) / 2 };
  };
  let pinch = 0;
  /** @type {{x: number, y: number} | null} */
  let lastMiddle = null;
  const options = { signal };
  element.addEventListener("pointerdown", (event) => {
    pointers.set(event.pointerId, { x: event.clientX, y: event.clientY });
    element.setPointerCapture?.(event.pointerId);
    handlers.dragStarted();
    pinch = pointers.size === 2 ? spread() : 0;
    lastMiddle = pointers.size === 2 ? middle() : null;
  }, options);
  element.addEventListener("pointermove", (event) => {
    const last = pointers.get(event.pointerId);
    if (!last) return;
    const [dx, dy] = [event.clientX - last.x, event.clientY - last.y];
    pointers.set(event.pointerId, { x: event.clientX, y: event.clientY });
    if (pointers.size === 1 && event.altKey && handlers.turn) {
      handlers.turn(dx);
      return;
    }
    if (pointers.size === 1 && (event.shiftKey || event.buttons === 4)) camera.panBy(dx, dy, element.clientHeight);
    else if (pointers.size === 1) camera.rotate(dx, dy);
    else if (pointers.size === 2 && pinch > 0) {
      const now = spread();
      if (now > 0) camera.zoom(pinch / now); // fingers apart: closer
      pinch = now;
      const centre = middle();
      if (lastMiddle) camera.panBy(centre.x - lastMiddle.x, centre.y - lastMiddle.y, element.clientHeight);
      lastMiddle = centre;
    }
    handlers.changed();
  }, options);
  const lifted = (/** @type {PointerEvent} */ event) => {
    if (!pointers.delete(event.pointerId)) return;
    pinch = 0;
    lastMiddle = null;
    if (pointers.size === 0) handlers.dragEnded();
  };
  element.addEventListener("pointerup", lifted, options);
  element.addEventListener("pointercancel", lifted, options);
  element.addEventListener("wheel", (event) => {
    event.preventDefault();
    camera.zoom(Math.exp(event.deltaY * 0.001));
    handlers.changed();
  }, { passive: false, signal });
}
