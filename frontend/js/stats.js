// window.lumenforce: the page's live statistics, read by the browser tests (keep the shape):
// {connected, role, framesPainted, frameToPaintMs[], serverLatencyMs[], lastFrame,
//  lastFrameAgeMs}.

const KEEP = 300;

export const stats = {
  connected: false,
  role: null,
  framesPainted: 0,
  frameToPaintMs: [],   // performance.now() at paint minus the frame message's arrival (ms)
  serverLatencyMs: [],  // the frame's latency_ms as the server reported it (capture -> send)
  lastFrame: null,      // the newest frame message
  lastFrameAgeMs: null, // its age on the service's clock (capture -> now), as shown
};
window.lumenforce = stats;

function keep(array, value) {
  array.push(value);
  if (array.length > KEEP) array.splice(0, array.length - KEEP);
}

/** A frame that arrived at `arrivedMs` (performance.now()) was painted now. */
export function recordPaint(frame, arrivedMs) {
  stats.framesPainted += 1;
  keep(stats.frameToPaintMs, performance.now() - arrivedMs);
  if (frame && Number.isFinite(frame.latency_ms)) keep(stats.serverLatencyMs, frame.latency_ms);
}
