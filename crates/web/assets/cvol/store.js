// @ts-check
/**
 * One state object that changes only through its owner's methods and announces each change,
 * so that a framework's store (MobX, Redux, React state) can mirror it; and the events a
 * component sends. Each state is a new frozen object: a reader keeps the one it read.
 * @module
 */

/**
 * Named events, each listener told in the order it subscribed; a listener that throws is
 * reported on the console and the others still run (the host page's bug is not the view's).
 * @template {Record<string, any>} Events
 */
export class Emitter {
  constructor() {
    /** @private @type {Map<keyof Events, Set<(value: any) => void>>} */
    this.listeners = new Map();
    /** @private */ this.closed = false;
  }

  /**
   * @template {keyof Events} K
   * @param {K} name @param {(value: Events[K]) => void} listener
   * @returns {() => void} unsubscribes it
   */
  on(name, listener) {
    if (typeof listener !== "function") throw new TypeError(`on(${String(name)}): the listener must be a function`);
    if (this.closed) return () => {};
    let set = this.listeners.get(name);
    if (!set) this.listeners.set(name, (set = new Set()));
    set.add(listener);
    return () => set?.delete(listener);
  }

  /** @template {keyof Events} K @param {K} name @param {Events[K]} value */
  emit(name, value) {
    if (this.closed) return;
    for (const listener of [...(this.listeners.get(name) ?? [])]) {
      try {
        listener(value);
      } catch (error) {
        console.error(`a listener of "${String(name)}" threw`, error);
      }
    }
  }

  /** No listener runs after this. */
  close() {
    this.closed = true;
    this.listeners.clear();
  }
}

/**
 * A state object replaced by `update`, which announces the new one to `changed` when a field
 * differs (by identity) from the one before.
 * @template {object} State
 */
export class Store {
  /** @param {State} initial @param {(state: Readonly<State>) => void} changed */
  constructor(initial, changed) {
    /** @private */ this.current = Object.freeze({ ...initial });
    /** @private */ this.changed = changed;
  }

  /** @returns {Readonly<State>} */
  get state() {
    return this.current;
  }

  /** @param {Partial<State>} patch */
  update(patch) {
    const before = /** @type {Record<string, unknown>} */ (/** @type {unknown} */ (this.current));
    const differs = Object.entries(patch).some(([key, value]) => before[key] !== value);
    if (!differs) return;
    this.current = Object.freeze({ ...this.current, ...patch });
    this.changed(this.current);
  }
}
