// The service's clock as this page sees it, so that every message's age can be told: the
// service stamps what it sends with captured_unix_s (when the frame was captured or the
// sample read) and the hello with server_unix_s. A message can only arrive after it was made,
// so (arrival on this clock - its stamp) is the clock offset plus its delay; the smallest of
// those since the connection opened is the offset (a message that sat in a buffer only makes
// its own value larger). Age = now on the service's clock - the stamp.

export class ServerClock {
  constructor() { this.offsetS = null; }

  reset() { this.offsetS = null; }

  /** A stamp (unix s on the service) of something that arrived just now. */
  observe(stampUnixS) {
    if (typeof stampUnixS !== "number" || !Number.isFinite(stampUnixS)) return;
    const offset = Date.now() / 1000 - stampUnixS;
    if (this.offsetS === null || offset < this.offsetS) this.offsetS = offset;
  }

  /** Seconds since the service stamped `stampUnixS` (null when unknown). */
  ageS(stampUnixS) {
    if (this.offsetS === null || typeof stampUnixS !== "number") return null;
    return Math.max(0, Date.now() / 1000 - this.offsetS - stampUnixS);
  }
}
