// The page of `GET /viewer`: a live session (`?session=<id>`, through its watch
// stream) or a replayed recording (a file chosen or dropped on the page), drawn frame
// by frame with the service's verdicts beside it; a timeline to scrub through the
// frames received, and play for recordings. `?api_key=` when the service needs one.

import { Api, replayRecording, watchSession } from "./viewer-data.js";
import { showEvents, showResult, showStatus } from "./viewer-panel.js";
import { HandView } from "./viewer-scene.js";

const KEEP = 5400; // frames of a live session kept for the timeline (a minute at 90 Hz)

const params = new URLSearchParams(location.search);
const api = new Api(location.origin, params.get("api_key"));
const view = new HandView(document.getElementById("view"));
const timeline = document.getElementById("timeline");
const playButton = document.getElementById("play");
const page = { results: [], earlier: [], names: {}, shown: -1, scene: false, playing: null };

// for scripts driving the page (and the tests): what it shows, and a way to move
window.cgahandViewer = {
  ready: false,
  error: null,
  get frames() { return page.results.length; },
  get shown() { return page.shown; },
  show: (i) => show(i),
  project: (point) => view.project(point),
  get result() { return page.results[page.shown] || null; },
};

function fail(error) {
  window.cgahandViewer.error = String(error.message || error);
  showStatus(window.cgahandViewer.error, true);
  document.body.classList.remove("busy");
}

function events() {
  const upTo = page.results[page.shown];
  const seen = page.results.flatMap((r) => r.events || []);
  const all = [...page.earlier, ...seen];
  return upTo ? all.filter((e) => e.frame <= upTo.frame) : all;
}

function show(i) {
  if (!page.results.length || !page.scene) return;
  page.shown = Math.max(0, Math.min(page.results.length - 1, i));
  timeline.value = String(page.shown);
  const result = page.results[page.shown];
  view.show(result);
  showResult(result, page.names);
  showEvents(events(), page.names);
  window.cgahandViewer.ready = true;
}

function markEvents() {
  const marks = document.getElementById("marks");
  const last = Math.max(1, page.results.length - 1);
  marks.replaceChildren(...page.results.flatMap((r, i) => (r.events || []).map((e) => {
    const mark = document.createElement("span");
    mark.className = `mark ${e.event}`;
    mark.style.left = `${(100 * i) / last}%`;
    mark.title = `frame ${e.frame}: ${e.event}`;
    return mark;
  })));
}

function setResults(results) {
  page.results = results;
  timeline.max = String(Math.max(0, results.length - 1));
  timeline.disabled = results.length === 0;
  markEvents();
}

async function loadScene(handId, objectIds) {
  view.setHand(await api.handSkin(handId));
  const objects = await api.objects(objectIds);
  view.setObjects(Object.fromEntries(Object.entries(objects).map(([id, o]) => [id, o.mesh])));
  page.names = Object.fromEntries(Object.entries(objects).map(([id, o]) => [id, o.name]));
  view.framed = false;
  page.scene = true;
}

async function replayFile(file) {
  stop();
  page.scene = false;
  document.body.classList.add("busy");
  showStatus(`replaying ${file.name} through the service…`);
  try {
    const { settings, results, summary } = await replayRecording(api, await file.text());
    await loadScene(settings.model, (results[0] && results[0].objects || []).map((o) => o.object_id));
    page.earlier = [];
    setResults(results);
    const grasps = summary.events.filter((e) => e.event === "grasp_start").length;
    showStatus(`${file.name}: ${results.length} frames, ${summary.frames_valid} valid, `
      + `${grasps} grasp${grasps === 1 ? "" : "s"} (${settings.skinning} skinning)`);
    document.body.classList.remove("busy");
    show(0);
  } catch (error) {
    fail(error);
  }
}

async function watch(sessionId) {
  showStatus(`watching session ${sessionId}: waiting for frames…`);
  try {
    const session = await api.get(`/v1/sessions/${encodeURIComponent(sessionId)}`);
    page.earlier = session.summary.events || [];
  } catch (error) {
    fail(error);
    return;
  }
  watchSession(api, sessionId, {
    onSession: (s) => {
      loadScene(s.model, s.objects.map((o) => o.object_id)).then(() => {
        showStatus(`watching session ${sessionId} (${s.skinning} skinning)`);
        show(page.results.length - 1);
      }, fail);
    },
    onResult: (result) => {
      const following = page.shown >= page.results.length - 1;
      const kept = [...page.results, result];
      setResults(kept.length > KEEP ? kept.slice(kept.length - KEEP) : kept);
      if (following && !page.playing) show(page.results.length - 1);
    },
    onClose: (reason) => fail(`the watch ended: ${reason}`),
  });
}

function stop() {
  if (page.playing) cancelAnimationFrame(page.playing);
  page.playing = null;
  playButton.textContent = "play";
}

function play() {
  if (page.playing) return stop();
  if (page.shown >= page.results.length - 1) show(0);
  const time = (i) => page.results[i].timestamp_ms ?? (1000 * i) / 90;
  const start = performance.now() - time(page.shown);
  playButton.textContent = "pause";
  const step = () => {
    const now = performance.now() - start;
    let i = page.shown;
    while (i + 1 < page.results.length && time(i + 1) <= now) i += 1;
    if (i !== page.shown) show(i);
    page.playing = i < page.results.length - 1 ? requestAnimationFrame(step) : null;
    if (!page.playing) playButton.textContent = "play";
  };
  page.playing = requestAnimationFrame(step);
}

timeline.addEventListener("input", () => {
  stop();
  show(Number(timeline.value));
});
playButton.addEventListener("click", play);
document.getElementById("recording").addEventListener("change", (event) => {
  const [file] = event.target.files;
  if (file) replayFile(file);
});
document.body.addEventListener("dragover", (event) => event.preventDefault());
document.body.addEventListener("drop", (event) => {
  event.preventDefault();
  const [file] = event.dataTransfer.files;
  if (file) replayFile(file);
});

if (params.get("session")) watch(params.get("session"));
else showStatus("choose a recording (JSON or JSON Lines, as POST /v1/replay takes it), "
  + "or open /viewer?session=<id> to watch a live session");
