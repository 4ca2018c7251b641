// The viewer's panel: what the service decided about the frame shown, and why — the
// hand state, the gesture and its template mismatches, the four rules, the reasons,
// the contacts, the per-stage timings and the session's events. Text only
// (textContent): nothing the service sends is read as HTML.

import { contactLabel } from "./viewer-data.js";

const RULES = {
  gesture_recognized: "gesture recognized",
  enough_contacts: "enough contacts",
  thumb_distal_contact: "thumb's distal segment touches",
  friction_cone: "inside the friction cone",
};

function element(tag, text, className) {
  const e = document.createElement(tag);
  if (text !== undefined) e.textContent = text;
  if (className) e.className = className;
  return e;
}

function fill(id, items) {
  const root = document.getElementById(id);
  root.replaceChildren(...items);
  return root;
}

function row(cells) {
  const tr = element("tr");
  for (const c of cells) tr.append(element("td", String(c)));
  return tr;
}

/** Show `result` (one frame's result) in the panel; `names`: object names by id. */
export function showResult(result, names = {}) {
  const state = document.getElementById("state");
  state.textContent = result.hand_state;
  state.className = `state ${result.hand_state}`;
  const ts = result.timestamp_ms == null ? "" : ` · ${result.timestamp_ms.toFixed(1)} ms`;
  document.getElementById("frame").textContent = `frame ${result.frame}${ts}`;
  const gesture = result.gesture || { label: "none", mismatches: {} };
  document.getElementById("gesture").textContent = gesture.label;
  fill("mismatches", Object.entries(gesture.mismatches || {}).map(([k, n]) => row([k, n])));
  fill("rules", Object.entries(RULES).map(([key, label]) => {
    const ok = Boolean(result.rules && result.rules[key]);
    return element("li", `${ok ? "✓" : "✗"} ${label}`, ok ? "ok" : "failed");
  }));
  const reasons = [...(result.reasons || []), ...(gesture.reasons || [])];
  fill("reasons", [...new Set(reasons)].map((r) => element("li", r)));
  fill("contacts", (result.contacts || []).map((c) => element("li",
    `${contactLabel(c)} on ${names[c.object_id] || c.object_id}, `
    + `${(1000 * c.depth).toFixed(1)} mm deep`)));
  fill("timings", Object.entries(result.timing_ms || {}).map(([k, v]) => row([k, v.toFixed(2)])));
}

/** Show the session's events (`[{event, frame, ...}]`) so far; `names` as above. */
export function showEvents(events, names = {}) {
  fill("events", events.map((e) => {
    const object = e.object_id && (names[e.object_id] || e.object_id);
    const what = [e.event, object, e.reason && `(${e.reason})`].filter(Boolean).join(" ");
    return element("li", `frame ${e.frame}: ${what}`);
  }));
}

/** A line of status (what the page is doing, or what went wrong). */
export function showStatus(text, failed = false) {
  const status = document.getElementById("status");
  status.textContent = text;
  status.className = failed ? "failed" : "";
}
