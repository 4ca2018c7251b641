// cgahand-client: streams a WebXR hand to a cgahand session and hands back each result.
//
//   import { CgahandClient } from "/static/cgahand-client.js";
//   const client = await CgahandClient.connect("http://127.0.0.1:8000", {
//     session: { objects: [...] }, onResult: (result) => console.log(result.hand_state),
//   });
//   // in the XRSession's requestAnimationFrame callback:
//   client.sendHand(frame, referenceSpace, inputSource.hand, inputSource.handedness);
//
// Backpressure: at most `maxInFlight` frames wait for their result; a frame that comes
// while the stream is that far behind replaces the one waiting to be sent (the newest
// pose wins, stale ones are dropped and counted), so nothing queues up behind a slow
// network or server.

/** The 25 joints of an XRHand, in the WebXR Hand Input order. */
export const JOINTS = [
  "wrist",
  "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
  ...["index", "middle", "ring", "pinky"].flatMap((f) => [
    `${f}-finger-metacarpal`, `${f}-finger-phalanx-proximal`,
    `${f}-finger-phalanx-intermediate`, `${f}-finger-phalanx-distal`, `${f}-finger-tip`,
  ]),
];

/**
 * The service's frame for `hand` in `frame`, relative to `referenceSpace`: every
 * joint's 4x4 matrix (column-major, as XRRigidTransform.matrix) and radius, or null
 * when the runtime has no pose for the hand this frame (it is not tracked).
 */
export function readHand(frame, referenceSpace, hand, handedness, timestampMs) {
  const spaces = JOINTS.map((name) => hand.get(name));
  if (spaces.some((space) => !space)) return null;
  const matrices = new Float32Array(16 * spaces.length);
  const radii = new Float32Array(spaces.length);
  if (!frame.fillPoses(spaces, referenceSpace, matrices)) return null;
  const haveRadii = frame.fillJointRadii(spaces, radii);
  const joints = {};
  JOINTS.forEach((name, i) => {
    const joint = { matrix: Array.from(matrices.subarray(16 * i, 16 * i + 16)) };
    if (haveRadii) joint.radius = radii[i];
    joints[name] = joint;
  });
  const timestamp = timestampMs ?? frame.predictedDisplayTime ?? performance.now();
  return { timestamp_ms: timestamp, hand: { handedness, joints } };
}

function httpToWs(base) {
  return base.replace(/^http/, "ws").replace(/\/$/, "");
}

export class CgahandClient {
  /**
   * Create a session (`POST /v1/sessions` with `options.session`) unless
   * `options.sessionId` names one, and open its stream.
   * Options: session, sessionId, apiKey, onResult(result), onError(error),
   * maxInFlight (default 1).
   */
  static async connect(baseUrl, options = {}) {
    const base = baseUrl.replace(/\/$/, "");
    let sessionId = options.sessionId;
    if (!sessionId) {
      const headers = { "content-type": "application/json" };
      if (options.apiKey) headers["x-api-key"] = options.apiKey;
      const reply = await fetch(`${base}/v1/sessions`, {
        method: "POST", headers, body: JSON.stringify(options.session ?? {}),
      });
      const body = await reply.json();
      if (!reply.ok) throw new Error(`cgahand: session not created: ${body.detail ?? reply.status}`);
      sessionId = body.session_id;
    }
    const client = new CgahandClient(base, sessionId, options);
    await client.opened;
    return client;
  }

  constructor(baseUrl, sessionId, options = {}) {
    this.sessionId = sessionId;
    this.onResult = options.onResult ?? (() => {});
    this.onError = options.onError ?? ((error) => console.error("cgahand:", error));
    this.maxInFlight = options.maxInFlight ?? 1;
    this.stats = { sent: 0, dropped: 0, results: 0, errors: 0 };
    this.inFlight = 0;
    this.pending = null; // the newest frame waiting for room
    let url = `${httpToWs(baseUrl)}/v1/sessions/${encodeURIComponent(sessionId)}/stream`;
    if (options.apiKey) url += `?api_key=${encodeURIComponent(options.apiKey)}`;
    this.socket = new WebSocket(url);
    this.opened = new Promise((resolve, reject) => {
      this.socket.addEventListener("open", () => resolve(this), { once: true });
      this.socket.addEventListener("error", () => reject(new Error(`cgahand: cannot open ${url}`)), { once: true });
    });
    this.socket.addEventListener("message", (event) => this.#receive(event.data));
    this.socket.addEventListener("close", (event) => {
      this.inFlight = 0;
      this.pending = null;
      if (event.code !== 1000) this.onError({ type: "closed", code: event.code, detail: event.reason });
    });
  }

  /** Read `hand` from `frame` and stream it; false when the hand has no pose. */
  sendHand(frame, referenceSpace, hand, handedness, timestampMs) {
    const body = readHand(frame, referenceSpace, hand, handedness, timestampMs);
    if (body === null) return false;
    this.send(body);
    return true;
  }

  /** Stream one frame of the service (JSON-able object), or keep it as the newest. */
  send(body) {
    if (this.socket.readyState !== WebSocket.OPEN) {
      this.stats.dropped += 1;
      return;
    }
    if (this.inFlight >= this.maxInFlight) {
      if (this.pending !== null) this.stats.dropped += 1;
      this.pending = body;
      return;
    }
    this.#transmit(body);
  }

  close() {
    this.pending = null;
    this.socket.close(1000);
  }

  #transmit(body) {
    this.inFlight += 1;
    this.stats.sent += 1;
    this.socket.send(JSON.stringify(body));
  }

  #receive(data) {
    this.inFlight = Math.max(0, this.inFlight - 1);
    let message;
    try {
      message = JSON.parse(data);
    } catch {
      message = { type: "error", detail: String(data) };
    }
    if (message.type === "error") {
      this.stats.errors += 1;
      this.onError(message);
    } else {
      this.stats.results += 1;
      this.onResult(message);
    }
    if (this.pending !== null && this.inFlight < this.maxInFlight) {
      const body = this.pending;
      this.pending = null;
      this.#transmit(body);
    }
  }
}
