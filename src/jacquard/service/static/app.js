// The SGT service's page: upload predictions, follow submissions, look at their outcomes.
// Plain browser JavaScript, no build step; every figure comes from /api/v1 (see docs/service.md).
"use strict";

const API = "api/v1";
const TOKEN_KEY = "jacquard.token";
const MAX_DRAWN = 100; // grasps drawn per scene picture (the server's default per-request limit)
const SCENES_PER_STEP = 24; // scene pictures shown at first, and added by "Show more scenes"
const POLL_BUSY_MS = 1000; // while a submission is queued or running
const POLL_IDLE_MS = 5000;
const PICTURE_RETRIES = 5; // a picture the server is too busy to draw now is asked for again
const MAX_RETRY_S = 30;

class AuthNeeded extends Error {}

// --- API ------------------------------------------------------------------------------------------

function token() {
  return localStorage.getItem(TOKEN_KEY) || "";
}

async function api(path, options = {}, retries = 0) {
  // retries: how many times a 429 or 503 (the server pacing expensive work) is tried again, after the
  // Retry-After it gives.
  const headers = new Headers(options.headers || {});
  if (token()) headers.set("Authorization", `Bearer ${token()}`);
  const response = await fetch(`${API}/${path}`, { ...options, headers });
  if ((response.status === 429 || response.status === 503) && retries > 0) {
    const wait = Math.min(MAX_RETRY_S, Number(response.headers.get("Retry-After")) || 1);
    await new Promise((resolve) => setTimeout(resolve, wait * 1000));
    return api(path, options, retries - 1);
  }
  if (response.status === 401) {
    showTokenBox(token() ? "The server refused this token." : "");
    throw new AuthNeeded("token needed");
  }
  if (!response.ok) throw new Error(await errorText(response));
  return response;
}

async function apiJson(path, options) {
  return (await api(path, options)).json();
}

async function errorText(response) {
  try {
    const body = await response.json();
    if (typeof body.detail === "string") return body.detail;
    if (Array.isArray(body.detail)) return body.detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
    return JSON.stringify(body);
  } catch {
    return `${response.status} ${response.statusText}`;
  }
}

// --- small DOM helpers (text always through textContent: file names are the submitter's) -----------

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (key === "class") node.className = value;
    else if (key === "text") node.textContent = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value);
  }
  for (const child of children) node.append(child);
  return node;
}

function $(id) {
  return document.getElementById(id);
}

function percent(value) {
  return value === null || value === undefined ? "—" : `${(100 * value).toFixed(1)} %`;
}

function when(seconds) {
  const date = new Date(seconds * 1000);
  const ago = (Date.now() - date.getTime()) / 1000;
  if (ago < 60) return "just now";
  if (ago < 3600) return `${Math.round(ago / 60)} min ago`;
  if (ago < 86400) return `${Math.round(ago / 3600)} h ago`;
  return date.toLocaleString();
}

function statusBadge(node, status) {
  node.className = `badge ${status}`;
  node.textContent = status;
}

function progressOf(s) {
  return s.predictions ? s.done / s.predictions : 0;
}

function busy(s) {
  return s.status === "queued" || s.status === "running";
}

// --- token box -----------------------------------------------------------------------------------

function showTokenBox(message) {
  $("token-box").hidden = false;
  $("token-message").textContent = message;
  $("token-input").focus();
}

function setupTokenBox() {
  $("token-form").addEventListener("submit", (event) => {
    event.preventDefault();
    localStorage.setItem(TOKEN_KEY, $("token-input").value.trim());
    $("token-input").value = "";
    $("token-box").hidden = true;
    $("forget-token").hidden = false;
    route();
  });
  $("forget-token").hidden = !token();
  $("forget-token").addEventListener("click", (event) => {
    event.preventDefault();
    localStorage.removeItem(TOKEN_KEY);
    $("forget-token").hidden = true;
    route();
  });
}

// --- server line ---------------------------------------------------------------------------------

let scenesByName = null; // name -> {width, height, files}

async function loadServer() {
  try {
    const health = await apiJson("health");
    const parts = [`${health.scenes} scenes`, `${health.workers} worker${health.workers === 1 ? "" : "s"}`];
    $("server-info").replaceChildren(
      ...parts.map((p) => el("span", { text: p })),
      el("span", { class: health.hide_labels ? "pill warn" : "pill", text: health.hide_labels
        ? "benchmark: labels hidden" : "labels open" }),
    );
  } catch (error) {
    if (!(error instanceof AuthNeeded)) $("server-info").textContent = "server unreachable";
  }
}

async function sceneSizes() {
  if (scenesByName === null) {
    const listing = await apiJson("scenes");
    scenesByName = Object.fromEntries(listing.scenes.map((s) => [s.name, s]));
  }
  return scenesByName;
}

// --- polling: one timer, the current view decides what it fetches --------------------------------

let pollTimer = null;
let viewToken = 0; // bumped on every navigation: stale fetches of an old view are dropped

function schedule(refresh, isBusy) {
  clearTimeout(pollTimer);
  pollTimer = setTimeout(refresh, isBusy ? POLL_BUSY_MS : POLL_IDLE_MS);
}

// --- home: upload + submissions --------------------------------------------------------------------

function renderHome() {
  const view = $("view");
  view.replaceChildren($("home-template").content.cloneNode(true));
  const fileInput = $("upload-file");
  fileInput.addEventListener("change", () => {
    $("upload-file-name").textContent = fileInput.files.length ? fileInput.files[0].name : "no file chosen";
  });
  $("upload-form").addEventListener("submit", upload);
  const mine = viewToken;
  const refresh = async () => {
    if (mine !== viewToken) return;
    try {
      const { submissions } = await apiJson("submissions");
      if (mine !== viewToken) return;
      fillSubmissions(submissions);
      $("list-updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
      schedule(refresh, submissions.some(busy));
    } catch (error) {
      if (!(error instanceof AuthNeeded)) {
        $("list-updated").textContent = `cannot update: ${error.message}`;
        schedule(refresh, false);
      }
    }
  };
  refresh();
}

function fillSubmissions(submissions) {
  $("submissions-empty").hidden = submissions.length > 0;
  $("submissions").hidden = submissions.length === 0;
  const rows = submissions.map((s) => {
    const open = () => { location.hash = `#/submissions/${encodeURIComponent(s.id)}`; };
    const status = el("span");
    statusBadge(status, s.status);
    const bar = el("div", { class: "progress" }, el("div", { class: "progress-fill" }));
    bar.firstChild.style.width = `${(100 * progressOf(s)).toFixed(1)}%`;
    return el("tr", { class: "clickable", "data-id": s.id, onclick: open },
      el("td", { class: "muted", text: when(s.created), title: new Date(s.created * 1000).toLocaleString() }),
      el("td", {}, el("a", { href: `#/submissions/${encodeURIComponent(s.id)}`, text: s.filename || s.id })),
      el("td", {}, status),
      el("td", {}, bar, el("span", { class: "muted small", text: ` ${s.done} / ${s.predictions}` })),
      el("td", { class: "num", text: percent(s.success_rate) }),
      el("td", { class: "num", text: percent(s.rect_accuracy) }),
      el("td", { class: "num", text: String(s.predictions) }),
    );
  });
  $("submissions-body").replaceChildren(...rows);
}

async function upload(event) {
  event.preventDefault();
  const file = $("upload-file").files[0];
  const message = $("upload-message");
  if (!file) return;
  const form = new FormData();
  form.append("file", file);
  if ($("upload-format").value) form.append("format", $("upload-format").value);
  if ($("upload-resolution").value) form.append("resolution", $("upload-resolution").value);
  $("upload-button").disabled = true;
  message.className = "message";
  message.textContent = `Uploading ${file.name}…`;
  try {
    const created = await apiJson("submissions", { method: "POST", body: form });
    location.hash = `#/submissions/${encodeURIComponent(created.id)}`;
  } catch (error) {
    message.className = "message error";
    message.textContent = error instanceof AuthNeeded ? "Give a token, then submit again." : error.message;
  } finally {
    $("upload-button").disabled = false;
  }
}

// --- one submission --------------------------------------------------------------------------------

function renderSubmission(id) {
  $("view").replaceChildren($("submission-template").content.cloneNode(true));
  $("sub-title").textContent = id;
  const mine = viewToken;
  const drawnAt = {}; // scene -> number of outcomes its picture shows
  const shown = { count: SCENES_PER_STEP };
  $("more-scenes").addEventListener("click", () => {
    shown.count += SCENES_PER_STEP;
    refresh();
  });
  const refresh = async () => {
    if (mine !== viewToken) return;
    try {
      const s = await apiJson(`submissions/${encodeURIComponent(id)}`);
      if (mine !== viewToken) return;
      fillSummary(s);
      await fillScenes(s, drawnAt, shown.count, mine);
      schedule(refresh, busy(s));
    } catch (error) {
      if (error instanceof AuthNeeded || mine !== viewToken) return;
      $("sub-error").hidden = false;
      $("sub-error").textContent = error.message;
      schedule(refresh, false);
    }
  };
  refresh();
}

function fillSummary(s) {
  $("sub-title").textContent = s.filename || s.id;
  $("sub-file").textContent = s.filename || s.id;
  statusBadge($("sub-status"), s.status);
  $("sub-error").hidden = !s.error;
  $("sub-error").textContent = s.error || "";
  $("sub-progress").style.width = `${(100 * progressOf(s)).toFixed(1)}%`;
  $("sub-progress").classList.toggle("done", s.status === "done");
  $("sub-progress-text").textContent = `${s.done} of ${s.predictions} grasps tried` +
    (busy(s) ? " · updating live" : "") + queueText(s.queue);
  const rate = $("success-rate");
  rate.textContent = percent(s.success_rate);
  rate.dataset.value = s.success_rate === null ? "" : String(s.success_rate);
  $("success-note").textContent = s.trials ? `${s.successes} of ${s.trials} trials succeeded` : "no trials yet";
  const rect = $("rect-accuracy");
  rect.textContent = percent(s.rect_accuracy);
  rect.dataset.value = s.rect_accuracy === null ? "" : String(s.rect_accuracy);
  $("rect-note").textContent = s.rect_accuracy === null ? "no labels to compare with"
    : `top-1 over ${s.rect_images} scene${s.rect_images === 1 ? "" : "s"}`;
  $("sub-predictions").textContent = String(s.predictions);
  $("sub-unjudged").textContent = s.unjudged ? `${s.unjudged} not judged (scene unknown or not rebuildable)` : "";
  $("sub-created").textContent = new Date(s.created * 1000).toLocaleString();
  $("sub-id").textContent = s.id;
}

function queueText(queue) {
  // Where a waiting submission stands: the trials the workers run before its last one, and when.
  if (!queue) return "";
  const eta = queue.eta_s === null ? "" : `, about ${duration(queue.eta_s)} left`;
  const behind = queue.position ? ` · behind ${queue.position} of your submissions` : "";
  return `${behind} · ${queue.trials_ahead} trials to go${eta}`;
}

function duration(seconds) {
  if (seconds < 90) return `${Math.max(1, Math.round(seconds))} s`;
  if (seconds < 5400) return `${Math.round(seconds / 60)} min`;
  return `${(seconds / 3600).toFixed(1)} h`;
}

function sceneCard(scene) {
  const card = el("figure", { class: "scene-card", "data-scene": scene.scene },
    el("div", { class: "scene-image loading" }, el("img", { alt: `scene ${scene.scene}` })),
    el("figcaption", {},
      el("div", { class: "scene-name mono", text: scene.scene }),
      el("div", { class: "scene-stats" }),
      el("details", { class: "scene-grasps" }, el("summary", { text: "grasps" }),
        el("div", { class: "table-scroll" }, el("table", { class: "table compact" },
          el("thead", {}, el("tr", {}, ...["#", "x", "y", "θ", "open", "jaw", "outcome"]
            .map((h) => el("th", { text: h })))),
          el("tbody"))))));
  return card;
}

async function fillScenes(s, drawnAt, count, mine) {
  const grid = $("scenes");
  const sizes = await sceneSizes();
  const scenes = s.scenes || [];
  $("more-scenes").hidden = scenes.length <= count;
  $("scenes-count").textContent = scenes.length > count ? `${count} of ${scenes.length} shown` : "";
  for (const scene of scenes.slice(0, count)) {
    let card = grid.querySelector(`[data-scene="${CSS.escape(scene.scene)}"]`);
    if (!card) {
      card = sceneCard(scene);
      grid.append(card);
    }
    const rect = scene.rect_correct === null ? "" : scene.rect_correct ? " · rect ✓" : " · rect ✗";
    card.querySelector(".scene-stats").textContent = !sizes[scene.scene]
      ? `${scene.predictions} not judged`
      : `${scene.successes} / ${scene.done} succeeded` + (scene.done < scene.predictions
        ? ` · ${scene.predictions - scene.done} pending` : "") + rect;
    if (drawnAt[scene.scene] === scene.done) continue;
    drawnAt[scene.scene] = scene.done;
    await drawScene(card, s, scene, sizes[scene.scene], mine);
  }
}

function outcomeWord(o) {
  if (o.judged === true) return o.success ? "ok" : "fail";
  return o.reason === "pending" ? "pending" : "unjudged";
}

function scaled(grasp, factor) {
  // The rectangle in an image resized by factor (pixel centres at integers), as jacquard.grasp does.
  const [x, y, theta, opening, jaw] = grasp;
  return [(x + 0.5) * factor - 0.5, (y + 0.5) * factor - 0.5, theta, opening * factor, jaw * factor];
}

async function drawScene(card, s, scene, size, mine) {
  const holder = card.querySelector(".scene-image");
  const img = holder.querySelector("img");
  const page = await apiJson(`submissions/${encodeURIComponent(s.id)}/outcomes?` +
    new URLSearchParams({ scene: scene.scene, offset: 0, limit: MAX_DRAWN }));
  if (mine !== viewToken) return;
  fillGraspTable(card, page);
  card.querySelector(".scene-grasps summary").textContent = `grasps (${page.total})`;
  if (!size) {
    holder.classList.remove("loading");
    holder.replaceChildren(el("div", { class: "no-image", text: "not a scene of this dataset" }));
    return;
  }
  const factor = s.resolution ? size.width / s.resolution : 1;
  const shown = page.outcomes.map((o) => [scaled(o.grasp, factor), outcomeWord(o)])
    .filter(([g]) => drawable(g, size));
  const params = new URLSearchParams(shown.length ? {
    grasps: shown.map(([g]) => g.map((v) => +v.toFixed(3)).join(",")).join(";"),
    colours: shown.map(([, word]) => word).join(","),
  } : {});
  try {
    const url = `scenes/${encodeURIComponent(scene.scene)}/image?${params}`;
    const blob = await (await api(url, {}, PICTURE_RETRIES)).blob();
    if (mine !== viewToken) return;
    if (img.src) URL.revokeObjectURL(img.src);
    img.src = URL.createObjectURL(blob);
    img.onload = () => img.classList.toggle("pixelated", img.naturalWidth < 400);
    img.dataset.drawn = String(shown.length);
    holder.classList.remove("loading");
  } catch (error) {
    if (!(error instanceof AuthNeeded)) holder.replaceChildren(el("div", { class: "no-image", text: error.message }));
  }
  const offImage = page.outcomes.length - shown.length;
  card.querySelector(".scene-grasps summary").textContent = (page.total > page.outcomes.length
    ? `grasps (first ${page.outcomes.length} of ${page.total} drawn)` : `grasps (${page.total})`) +
    (offImage ? ` · ${offImage} far off the image, not drawn` : "");
}

function drawable([x, y, theta, opening, jaw], size) {
  // What the image endpoint accepts: a centre near the image, sides under twice its size.
  const { width: w, height: h } = size;
  const most = 2 * Math.max(w, h);
  return x >= -w && x <= 2 * w && y >= -h && y <= 2 * h && Math.abs(theta) <= 3600 && opening >= 0 &&
    opening <= most && jaw >= 0 && jaw <= most;
}

function fillGraspTable(card, page) {
  const rows = page.outcomes.map((o) => {
    const word = outcomeWord(o);
    return el("tr", {},
      el("td", { text: String(o.index) }),
      ...o.grasp.map((v) => el("td", { class: "num", text: (+v).toFixed(1) })),
      el("td", { title: o.lift === null || o.lift === undefined ? "" : `lift ${(+o.lift).toFixed(3)} m` },
        el("span", { class: `dot ${word}` }), el("span", { text: ` ${o.reason}` })));
  });
  card.querySelector("tbody").replaceChildren(...rows);
}

// --- routing -----------------------------------------------------------------------------------

function route() {
  viewToken += 1;
  clearTimeout(pollTimer);
  loadServer();
  const match = location.hash.match(/^#\/submissions\/(.+)$/);
  if (match) renderSubmission(decodeURIComponent(match[1]));
  else renderHome();
}

window.addEventListener("hashchange", route);
window.addEventListener("DOMContentLoaded", () => {
  setupTokenBox();
  route();
});
