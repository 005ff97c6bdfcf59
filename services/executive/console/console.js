// The operator console: the executive's REST API and its event stream, drawn. No framework, no build.
// Every call carries the token from the field (kept in localStorage); the event stream is read with fetch,
// as EventSource cannot send a header, and a token must not go into a URL (URLs end up in logs).
"use strict";

const TOKEN_KEY = "sonrt.apiToken";
const ACTIVE = new Set(["queued", "running", "needs_help"]);
const SCAN_PHASES = new Set(["scanning", "verifying_place", "final_verification"]);
const LOG_LINES = 200;
const $ = (id) => document.getElementById(id);

const view = { layout: null, target: [], jobId: null, record: null, frameUrls: {}, framesDone: null, following: null };

class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

function token() { return localStorage.getItem(TOKEN_KEY) || ""; }

async function api(path, options = {}) {
  const headers = { ...(options.headers || {}) };
  if (token()) headers.Authorization = `Bearer ${token()}`;
  if (options.json !== undefined) { headers["Content-Type"] = "application/json"; options.body = JSON.stringify(options.json); }
  const response = await fetch(path, { ...options, headers });
  if (!response.ok) {
    let message = response.statusText;
    try { message = (await response.json()).error || message; } catch (_) { /* not the API's JSON */ }
    throw new ApiError(response.status, message);
  }
  return response;
}
const getJson = async (path) => (await api(path)).json();

function notice(text) { $("notice").textContent = text || ""; }

function explain(error, what) {
  const why = {
    401: "the token is missing or wrong: enter the cell's operator or viewer token above",
    403: "the viewer token may only look: this needs the operator token",
    409: "the cell is busy",
    422: "not possible",
    503: "a service the cell needs is not answering",
  }[error.status];
  return why ? `${what}: ${why}: ${error.message}` : `${what}: ${error.message}`;
}

// the shelf ------------------------------------------------------------------------------------------
function slotBox(k) {
  const box = document.createElement("div");
  box.className = "slot";
  box.dataset.slot = k;
  return box;
}

function paint(box, token) {
  const colour = view.layout.classes[token];
  box.style.background = colour || "";
  box.classList.toggle("book", Boolean(colour));
}

function buildGrids() {
  const { rows, slots_per_row: columns } = view.layout;
  for (const id of ["perceived-grid", "target-grid"]) {
    $(id).style.gridTemplateColumns = `repeat(${columns}, 1fr)`;
    $(id).replaceChildren();
  }
  for (let k = 0; k < rows * columns; k++) {
    $("perceived-grid").append(slotBox(k));
    const box = slotBox(k), select = document.createElement("select");
    select.dataset.slot = k;
    select.setAttribute("aria-label", `target of slot ${k}`);
    for (const [value, label] of [...Object.keys(view.layout.classes).map((c) => [c, c]), ["", "empty"], ["*", "don't care"]]) {
      select.append(new Option(label, value));
    }
    select.addEventListener("change", () => { view.target[k] = select.value === "" ? null : select.value; showTarget(); });
    box.append(select);
    $("target-grid").append(box);
  }
  const frames = $("frames");
  frames.replaceChildren();
  for (let row = 0; row < rows; row++) {
    const figure = document.createElement("figure");
    figure.id = `frame-${row}`;
    figure.innerHTML = `<img alt="row ${row} as the wrist camera saw it"><figcaption>row ${row}: not seen yet</figcaption>`;
    frames.append(figure);
  }
}

function showTarget() {
  document.querySelectorAll("#target-grid .slot").forEach((box) => {
    const token = view.target[box.dataset.slot];
    box.querySelector("select").value = token === null ? "" : token;
    paint(box, token);
    box.classList.toggle("any", token === "*");
  });
}

// ShelfView.problems read "<kind> at slot <k>: <detail>" (the executive's scan summary)
const PROBLEM = /^(\w+) at slot (\d+): (.*)$/;

function showShelf(shelf) {
  const anomalies = {};
  for (const problem of shelf.problems) {
    const match = PROBLEM.exec(problem);
    if (match) anomalies[match[2]] = { kind: match[1], detail: match[3] };
  }
  document.querySelectorAll("#perceived-grid .slot").forEach((box) => {
    const k = box.dataset.slot, token = shelf.slots ? shelf.slots[k] : undefined;
    const anomaly = anomalies[k] || (token === view.layout.unknown_object ? { kind: "unknown_colour", detail: "something of no known colour" } : null);
    box.dataset.token = token === undefined ? "unknown" : token === null ? "empty" : token;
    box.textContent = token === undefined ? "?" : token === null ? "" : token;
    paint(box, token);
    box.classList.toggle("unseen", token === undefined);
    box.classList.toggle("anomaly", Boolean(anomaly));
    box.dataset.anomaly = anomaly ? anomaly.kind : "";
    box.title = anomaly ? `${anomaly.kind.replaceAll("_", " ")}: ${anomaly.detail}` : `slot ${k}`;
    if (anomaly) box.append(Object.assign(document.createElement("span"), { className: "mark", textContent: "!" }));
  });
  $("problems").replaceChildren(...shelf.problems.map((p) => Object.assign(document.createElement("li"), { textContent: p })));
  $("perceived-at").textContent = shelf.perceived_at ? `at ${new Date(shelf.perceived_at * 1000).toLocaleTimeString()}` : "(no scan yet)";
  return shelf;
}

async function refreshShelf() {
  const shelf = showShelf(await getJson("/shelf"));
  if (shelf.slots) await refreshFrames();
}

// one refresh at a time: a later one waits for the one in flight, so images never arrive out of order
function refreshFrames() {
  view.framesDone = (view.framesDone || Promise.resolve()).then(loadFrames);
  return view.framesDone;
}

async function loadFrames() {
  for (let row = 0; row < view.layout.rows; row++) {
    const figure = $(`frame-${row}`), caption = figure.querySelector("figcaption"), img = figure.querySelector("img");
    try {
      const response = await api(`/shelf/frames/${row}`);
      const frameId = response.headers.get("X-Frame-Id");
      if (frameId === figure.dataset.frameId) continue;  // the image shown is that frame already
      const url = URL.createObjectURL(await response.blob());
      await new Promise((resolve, reject) => { img.onload = resolve; img.onerror = () => reject(new Error("not an image")); img.src = url; });
      if (view.frameUrls[row]) URL.revokeObjectURL(view.frameUrls[row]);
      view.frameUrls[row] = url;
      figure.dataset.frameId = frameId;
      caption.textContent = `row ${row}: frame ${frameId} (sim time ${response.headers.get("X-Sim-Time")} s)`;
    } catch (error) {
      caption.textContent = error.status === 404 ? `row ${row}: not seen yet` : explain(error, `row ${row}`);
    }
  }
}

// the job --------------------------------------------------------------------------------------------
function showJob(record) {
  view.record = record;
  $("job-id").textContent = record.job_id;
  $("job-state").textContent = record.state;
  $("job-state").dataset.state = record.state;
  $("job-phase").textContent = record.phase === record.state ? "" : record.phase.replaceAll("_", " ");
  $("job-moves").textContent = record.kind === "sort" ? `${record.moves_done} of ${record.moves_planned} done` : "-";
  const move = record.move_in_progress;
  $("job-move").textContent = move ? `${move.item}: slot ${move.src} to ${move.dst}` : ACTIVE.has(record.state) ? record.phase.replaceAll("_", " ") : "-";
  $("job-replans").textContent = record.replans;
  $("job-retries").textContent = `${record.grasp_retries} grasp, ${record.place_retries} place`;
  $("job-error").textContent = record.help_needed || record.error || "-";
  $("cancel").disabled = !ACTIVE.has(record.state);
  $("resume").hidden = !(record.state === "needs_help" || record.state === "interrupted");
}

function logEvent(event) {
  const line = document.createElement("li");
  const when = new Date(event.time * 1000).toLocaleTimeString();
  const what = event.kind === "move" ? `move ${event.move.index + 1}: ${event.move.item} ${event.move.src} to ${event.move.dst}`
    : event.from_phase === event.to_phase ? event.kind : `${event.from_phase} to ${event.to_phase}`;
  line.textContent = `${when}  ${what}  ${event.reason}`;
  line.dataset.kind = event.kind;
  const log = $("event-log");
  log.prepend(line);
  while (log.children.length > LOG_LINES) log.lastChild.remove();
}

// Server-sent events over fetch: blocks separated by a blank line, fields "name: value", ":" a comment.
async function* serverSentEvents(response) {
  const reader = response.body.getReader(), decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer = (buffer + decoder.decode(value, { stream: true })).replace(/\r\n?/g, "\n");
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      const fields = { data: [] };
      for (const line of block.split("\n")) {
        if (!line || line.startsWith(":")) continue;
        const colon = line.indexOf(":"), name = colon < 0 ? line : line.slice(0, colon);
        const value = colon < 0 ? "" : line.slice(colon + 1).replace(/^ /, "");
        if (name === "data") fields.data.push(value); else fields[name] = value;
      }
      if (fields.data.length) yield { event: fields.event || "message", id: fields.id, data: fields.data.join("\n") };
    }
  }
}

async function follow(jobId) {
  if (view.following === jobId) return;
  view.following = jobId;
  view.jobId = jobId;
  $("event-log").replaceChildren();
  let lastSeq = "";
  try {
    showJob(await getJson(`/jobs/${jobId}`));
    // the stream of an ended job is its whole history; a dropped one is picked up after the last event seen
    do {
      const response = await api(`/jobs/${jobId}/events`, { headers: { Accept: "text/event-stream", "Last-Event-ID": lastSeq } });
      for await (const message of serverSentEvents(response)) {
        if (view.following !== jobId) return;  // another job is followed now
        const event = JSON.parse(message.data);
        lastSeq = message.id || String(event.seq);
        logEvent(event);
        showJob(await getJson(`/jobs/${jobId}`));
        if (event.kind === "move" || SCAN_PHASES.has(event.from_phase)) await refreshShelf();
      }
      showJob(await getJson(`/jobs/${jobId}`));
    } while (view.following === jobId && ACTIVE.has(view.record.state));
  } catch (error) {
    notice(explain(error, `following job ${jobId}`));
  } finally {
    if (view.following === jobId) view.following = null;
  }
  await Promise.all([refreshShelf(), refreshHistory()]).catch((error) => notice(explain(error, "refreshing")));
}

// jobs -----------------------------------------------------------------------------------------------
const clock = (t) => (t ? new Date(t * 1000).toLocaleString() : "-");
const took = (r) => (r.started_at && r.finished_at ? `${(r.finished_at - r.started_at).toFixed(1)} s` : "-");

async function refreshHistory() {
  const { jobs } = await getJson("/jobs?limit=50");
  $("history").tBodies[0].replaceChildren(...jobs.map((record) => {
    const row = document.createElement("tr");
    row.dataset.jobId = record.job_id;
    const cells = [record.job_id, record.kind, record.error ? `${record.state}: ${record.error}` : record.state,
      clock(record.started_at || record.created_at), took(record), record.kind === "sort" ? `${record.moves_done}/${record.moves_planned}` : "-"];
    for (const text of cells) row.insertCell().textContent = text;
    row.cells[2].dataset.state = record.state;
    const download = Object.assign(document.createElement("button"), { type: "button", className: "link", textContent: `${record.job_id}.rrd` });
    download.addEventListener("click", () => downloadRecording(record.job_id, download));
    row.insertCell().append(download);
    return row;
  }));
}

async function downloadRecording(jobId, button) {
  try {
    const blob = await (await api(`/jobs/${jobId}/recording`)).blob();
    const link = Object.assign(document.createElement("a"), { href: URL.createObjectURL(blob), download: `${jobId}.rrd` });
    link.click();
    setTimeout(() => URL.revokeObjectURL(link.href), 60_000);
  } catch (error) {
    button.title = explain(error, "recording");
    notice(explain(error, `job ${jobId}'s recording`));
  }
}

async function submit(path, body, what) {
  const message = $("action-message");
  message.textContent = "";
  message.dataset.status = "";
  try {
    const accepted = await (await api(path, { method: "POST", json: body })).json();
    message.classList.remove("refused");
    message.textContent = `${what} started: job ${accepted.job_id}`;
    refreshHistory().catch(() => {});
    follow(accepted.job_id);
  } catch (error) {
    message.classList.add("refused");
    message.textContent = explain(error, `${what} refused`);
    message.dataset.status = error.status || "";
  }
}

async function act(path, what) {
  try { showJob(await (await api(path, { method: "POST" })).json()); }
  catch (error) { notice(explain(error, what)); }
}

// start ----------------------------------------------------------------------------------------------
async function refreshHealth() {
  const health = await (await fetch("/health")).json();
  $("health").replaceChildren(...Object.entries(health.alive).map(([name, alive]) =>
    Object.assign(document.createElement("span"), { className: alive ? "alive" : "gone", textContent: name, title: alive ? "alive" : "not on the bus" })));
  return health;
}

async function load() {
  notice("");
  try {
    const health = await refreshHealth();
    if (!token()) { notice("Enter the cell's API token (operator to sort, viewer to look) to begin."); return; }
    view.layout = await getJson("/cell");
    view.target = [...view.layout.default_target];
    buildGrids();
    showTarget();
    $("calibrate").hidden = !view.layout.can_calibrate;
    await Promise.all([refreshShelf(), refreshHistory()]);
    const current = health.active_job || (await getJson("/jobs?limit=1")).jobs.map((r) => r.job_id)[0];
    if (current) follow(current);
  } catch (error) {
    notice(explain(error, "loading"));
  }
}

document.addEventListener("DOMContentLoaded", () => {
  $("token").value = token();
  $("token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    localStorage.setItem(TOKEN_KEY, $("token").value.trim());
    load();
  });
  $("sort").addEventListener("click", () => submit("/sort", { target: view.target }, "sort"));
  $("calibrate").addEventListener("click", () => submit("/calibrate", {}, "calibration"));
  $("reset-target").addEventListener("click", () => { view.target = [...view.layout.default_target]; showTarget(); });
  $("cancel").addEventListener("click", () => view.jobId && act(`/jobs/${view.jobId}/cancel`, "cancel"));
  $("resume").addEventListener("click", async () => { if (view.jobId) { await act(`/jobs/${view.jobId}/resume`, "resume"); view.following = null; follow(view.jobId); } });
  setInterval(() => refreshHealth().catch(() => {}), 5000);
  load();
});
