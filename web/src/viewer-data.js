// The viewer's side of the HTTP contract: the hand's skin and the objects' meshes,
// recordings replayed by the service, a live session's watch stream, and the decoding
// of a result's skinned `mesh`.

/** A result's `mesh` as vertex positions (x, y, z triples), or null without one. */
export function meshVertices(mesh) {
  if (!mesh) return null;
  if (mesh.encoding !== "float32-le-base64") {
    throw new Error(`expected a float32-le-base64 mesh, got ${mesh.encoding}`);
  }
  const text = atob(mesh.vertices);
  const bytes = new Uint8Array(text.length);
  for (let i = 0; i < text.length; i += 1) bytes[i] = text.charCodeAt(i);
  const view = new DataView(bytes.buffer);
  const out = new Float32Array(3 * mesh.vertex_count);
  for (let i = 0; i < out.length; i += 1) out[i] = view.getFloat32(4 * i, true);
  return out;
}

/** The segment a contact is on, as the hand's skin labels it (`thumb-DP`, `palm`). */
export function contactLabel(contact) {
  return contact.segment == null ? "palm" : `${contact.finger}-${contact.segment}`;
}

/** The service at `origin`, with the API key when it needs one. */
export class Api {
  constructor(origin, apiKey = null) {
    this.origin = origin.replace(/\/$/, "");
    this.apiKey = apiKey;
  }

  async request(method, path, body = undefined, contentType = "application/json") {
    const headers = {};
    if (this.apiKey) headers["X-API-Key"] = this.apiKey;
    if (body !== undefined) headers["Content-Type"] = contentType;
    const reply = await fetch(this.origin + path, { method, headers, body });
    const data = await reply.json().catch(() => null);
    if (!reply.ok) {
      const detail = data && (data.detail || data.title);
      throw new Error(`${method} ${path}: ${reply.status} ${detail || reply.statusText}`);
    }
    return data;
  }

  get(path) {
    return this.request("GET", path);
  }

  post(path, value) {
    return this.request("POST", path, JSON.stringify(value));
  }

  /** The WebSocket URL of `path` (the key as `api_key`: browsers send no headers). */
  socketUrl(path) {
    const url = new URL(this.origin + path);
    url.protocol = url.protocol === "https:" ? "wss:" : "ws:";
    if (this.apiKey) url.searchParams.set("api_key", this.apiKey);
    return url.toString();
  }

  /** The hand's skin (`GET /v1/hands/{id}?include_mesh=true`). */
  async handSkin(handId) {
    const hand = await this.get(`/v1/hands/${encodeURIComponent(handId)}?include_mesh=true`);
    return hand.mesh;
  }

  /** Each object by id, with its mesh (`GET /v1/objects/{id}?include_mesh=true`). */
  async objects(ids) {
    const out = {};
    for (const id of new Set(ids)) {
      out[id] = await this.get(`/v1/objects/${encodeURIComponent(id)}?include_mesh=true`);
    }
    return out;
  }
}

/**
 * A recording's header (settings, or null) and frames, from the text of a file: a JSON
 * array of frames, a JSON object with `frames`, or JSON Lines (an optional header line,
 * an object without `hand`, then one frame a line), as `POST /v1/replay` takes them.
 */
export function parseRecording(text) {
  const trimmed = text.trim();
  let whole;
  try {
    whole = JSON.parse(trimmed);
  } catch {
    whole = undefined;  // JSON Lines
  }
  if (Array.isArray(whole)) return { header: null, frames: whole };
  if (whole && Array.isArray(whole.frames)) {
    const { frames, ...header } = whole;
    return { header, frames };
  }
  const lines = trimmed.split(/\r?\n/).filter((line) => line.trim());
  const items = lines.map((line, i) => {
    try {
      return JSON.parse(line);
    } catch (error) {
      throw new Error(`line ${i + 1} is not JSON: ${error.message}`);
    }
  });
  const first = items[0] || {};
  const hasHeader = !("hand" in first) && !("timestamp_ms" in first);
  return { header: hasHeader ? first : null, frames: hasHeader ? items.slice(1) : items };
}

/**
 * The header as the service takes it: objects a recording defines inline (`scene:
 * {objects: [{name, friction, primitive | mesh, pose}]}`, as `cgahand replay` reads
 * them) are uploaded first (`POST /v1/objects`) and placed by their new ids; the
 * recording's own notes (`recording`) are left out.
 */
export async function serviceHeader(api, header) {
  if (!header) return {};
  const { scene, recording, ...settings } = header;
  const inline = (scene && scene.objects) || [];
  if (inline.length) {
    const placed = [...(settings.objects || [])];
    for (const spec of inline) {
      const { object_id: _id, pose, ...definition } = spec;
      const made = await api.post("/v1/objects", { name: spec.name || "object", ...definition });
      placed.push({ object_id: made.id, pose: pose || undefined });
    }
    settings.objects = placed;
  }
  return settings;
}

/** Replay a recording's text through the service: `{settings, results, summary}`. */
export async function replayRecording(api, text) {
  const { header, frames } = parseRecording(text);
  if (!frames.length) throw new Error("the recording has no frames");
  const settings = await serviceHeader(api, header);
  const body = [JSON.stringify(settings), ...frames.map((f) => JSON.stringify(f))].join("\n");
  const reply = await api.request("POST", "/v1/replay?include=mesh", body + "\n",
    "application/x-ndjson");
  return { settings: reply, results: reply.frames, summary: reply.summary };
}

/**
 * Watch a live session (`WS /v1/sessions/{id}/watch`): `onSession(session)` once, then
 * `onResult(result)` for each frame it accepts; `onClose(reason)` when it ends.
 */
export function watchSession(api, sessionId, { onSession, onResult, onClose }) {
  const socket = new WebSocket(api.socketUrl(`/v1/sessions/${encodeURIComponent(sessionId)}/watch`));
  socket.onmessage = (event) => {
    const message = JSON.parse(event.data);
    if (message.type === "session") onSession(message);
    else onResult(message);
  };
  socket.onclose = (event) => onClose(event.reason || `closed (${event.code})`);
  return socket;
}
