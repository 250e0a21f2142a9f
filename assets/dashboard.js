// fibernet dashboard: plain JS, no build step, no dependencies.
// Polls GET /v1/jobs (conditional when the server sends an ETag) and GET
// /v1/sweeps, shows the selected job's energies, solver report and pictures
// or the selected sweep's progress and plots (SVG, with PNG links), submits
// scenes from the form and cancels jobs and sweeps.
//
// Query string: ?job=ID selects a job, ?sweep=ID a sweep; ?autosubmit=1 fills the form from
// the other parameters (size, p, seed, kappa_tilde, nodes, force, steps,
// method, ...) and submits it through the same path as the Submit button
// (used by the end-to-end browser test).
"use strict";

const POLL_MS = 1500;
const state = { jobs: [], selected: null, etag: null, lastText: null, results: {}, events: null,
  sweeps: [], sweep: null, sweepText: null };
const $ = (sel) => document.querySelector(sel);

function el(tag, attrs, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k);
  return e;
}

function fmt(x) {
  if (x === null || x === undefined) return "–";
  if (typeof x !== "number") return String(x);
  if (x === 0) return "0";
  const a = Math.abs(x);
  return a >= 1e-3 && a < 1e5 ? x.toPrecision(6).replace(/\.?0+$/, "") : x.toExponential(4);
}

function fraction(job) {
  if (job.status === "succeeded") return 1;
  const p = job.progress;
  if (!p) return 0;
  const solves = Math.max(p.solves || 1, 1), steps = Math.max(p.steps || 1, 1);
  return Math.min(1, Math.max(0, ((p.solve || 0) + Math.max((p.step || 1) - 1, 0) / steps) / solves));
}

// A queued job's or sweep's place in the queue (`queued_ahead`).
function aheadText(x) {
  if (x.status !== "queued" || x.queued_ahead == null) return "";
  return x.queued_ahead === 0 ? "next" : `${x.queued_ahead} ahead`;
}

function progressText(job) {
  const p = job.progress;
  if (job.status === "queued") return aheadText(job);
  if (job.status === "running" && p) {
    const s = p.solves > 1 ? `solve ${p.solve + 1}/${p.solves} ` : "";
    return `${s}step ${p.step}/${p.steps} it ${p.iteration} |F| ${Number(p.max_force).toExponential(1)}`;
  }
  if (job.status !== "succeeded") return "";
  return job.reused_from ? "done (reused)" : "done";
}

function netSummary(spec) {
  const n = (spec && spec.network) || {};
  return `${n.size ?? "?"}, ${fmt(n.p)}, ${n.kappa_tilde === undefined ? "?" : Number(n.kappa_tilde).toExponential(0)}`;
}

// ---- polling the job list ----
async function poll() {
  try {
    const headers = {};
    if (state.etag) headers["If-None-Match"] = state.etag;
    const r = await fetch("/v1/jobs?limit=100", { headers, cache: "no-store" });
    $("#conn").textContent = "live";
    $("#conn").classList.remove("bad");
    if (r.status !== 304) {
      if (!r.ok) throw new Error(`GET /v1/jobs: ${r.status}`);
      state.etag = r.headers.get("ETag");
      const text = await r.text();
      if (text !== state.lastText) {
        state.lastText = text;
        state.jobs = JSON.parse(text).items || [];
        renderJobs();
        const sel = state.jobs.find((j) => j.id === state.selected);
        if (sel) renderDetail(sel);
      }
    }
    await pollSweeps();
  } catch (e) {
    $("#conn").textContent = "offline: " + e.message;
    $("#conn").classList.add("bad");
  } finally {
    setTimeout(poll, POLL_MS);
  }
}

// The service's load in the header (`GET /v1/status`), less often than
// the lists: it counts every job.
const STATUS_MS = 5000;
async function pollStatus() {
  try {
    const r = await fetch("/v1/status", { cache: "no-store" });
    if (!r.ok) throw new Error(`GET /v1/status: ${r.status}`);
    const s = await r.json();
    const w = `${s.workers} worker${s.workers === 1 ? "" : "s"}`;
    const sw = s.sweeps.running + s.sweeps.queued ? `, sweeps ${s.sweeps.running} running ${s.sweeps.queued} queued` : "";
    $("#load").textContent = `${w}: ${s.jobs.running} running, ${s.jobs.queued} queued${sw}`;
  } catch (e) {
    $("#load").textContent = "";
  } finally {
    setTimeout(pollStatus, STATUS_MS);
  }
}

async function pollSweeps() {
  const r = await fetch("/v1/sweeps?limit=50", { cache: "no-store" });
  if (!r.ok) throw new Error(`GET /v1/sweeps: ${r.status}`);
  const text = await r.text();
  if (text === state.sweepText) return;
  state.sweepText = text;
  state.sweeps = JSON.parse(text).items || [];
  renderSweeps();
  const sel = state.sweeps.find((s) => s.id === state.sweep);
  if (sel) renderSweep(sel);
}

function renderJobs() {
  const tbody = $("#jobs tbody");
  tbody.replaceChildren();
  $("#job-count").textContent = `(${state.jobs.length})`;
  for (const job of state.jobs) {
    const f = fraction(job);
    const bar = el("span", { class: "bar" + (job.status === "succeeded" ? " done" : "") },
      el("span", { style: `width:${(100 * f).toFixed(1)}%` }));
    const actions = el("td");
    if (job.status === "queued" || job.status === "running") {
      actions.append(el("button", {
        class: "secondary cancel", type: "button", "data-job": job.id, text: "Cancel",
        onclick: (ev) => { ev.stopPropagation(); cancel(job.id); },
      }));
    }
    const tr = el("tr", {
      id: "job-" + job.id, "data-status": job.status,
      class: job.id === state.selected ? "selected" : "",
      onclick: () => select(job.id),
    },
      el("td", { class: "id", title: job.id, text: job.id.slice(-8) }),
      el("td", { text: netSummary(job.spec) }),
      el("td", {}, el("span", { class: "badge " + job.status, text: job.status })),
      el("td", {}, bar, el("span", { class: "ptext", text: progressText(job) })),
      actions);
    tbody.append(tr);
  }
}

// ---- sweeps ----
function sweepText(s) {
  if (s.status === "queued") return `${s.points} points, ${aheadText(s)}`;
  if (s.status === "running") return `${s.points_done}/${s.points} points`;
  if (s.status !== "succeeded") return "";
  return s.reused_from ? "done (reused)" : "done";
}

function renderSweeps() {
  const tbody = $("#sweeps tbody");
  tbody.replaceChildren();
  $("#sweep-count").textContent = `(${state.sweeps.length})`;
  for (const s of state.sweeps) {
    const bar = el("span", { class: "bar" + (s.status === "succeeded" ? " done" : "") },
      el("span", { style: `width:${(100 * (s.progress || 0)).toFixed(1)}%` }));
    const actions = el("td");
    if (s.status === "queued" || s.status === "running") {
      actions.append(el("button", {
        class: "secondary cancel", type: "button", text: "Cancel",
        onclick: (ev) => { ev.stopPropagation(); cancelSweep(s.id); },
      }));
    }
    tbody.append(el("tr", {
      id: "sweep-" + s.id, "data-status": s.status,
      class: s.id === state.sweep ? "selected" : "",
      onclick: () => selectSweep(s.id),
    },
      el("td", { class: "id", title: s.id, text: s.id.slice(-8) }),
      el("td", { text: String(s.points) }),
      el("td", {}, el("span", { class: "badge " + s.status, text: s.status })),
      el("td", {}, bar, el("span", { class: "ptext", text: sweepText(s) })),
      actions));
  }
}

function selectSweep(id) {
  if (state.events && state.events.id !== id) unfollow();
  state.sweep = id;
  state.selected = null;
  detailKey = null;
  const u = new URL(location.href);
  u.searchParams.set("sweep", id);
  u.searchParams.delete("job");
  u.searchParams.delete("autosubmit");
  history.replaceState(null, "", u);
  for (const tr of document.querySelectorAll("#jobs tbody tr, #sweeps tbody tr")) {
    tr.classList.toggle("selected", tr.id === "sweep-" + id);
  }
  const s = state.sweeps.find((x) => x.id === id);
  if (s) renderSweep(s);
  else fetch(`/v1/sweeps/${id}`, { cache: "no-store" }).then((r) => r.ok ? r.json() : null).then((x) => x && renderSweep(x));
}

let sweepKey = null;
async function renderSweep(s) {
  const key = s.id + ":" + s.status + ":" + s.points_done;
  if (key === sweepKey && state.sweep === s.id) return;
  const d = $("#detail");
  const c = s.counts || {}, k = s.cache || {};
  const info = el("table", { id: "sweep-info" }, el("caption", { text: "sweep" }), el("tbody", {},
    ...[["points", `${s.points_done}/${s.points}`],
      ["points by state", ["queued", "running", "succeeded", "failed", "cancelled"].filter((x) => c[x]).map((x) => `${x} ${c[x]}`).join(", ")],
      ["sub-solves", `${k.solves_done || 0} solved, ${k.cache_hits || 0} reused`],
      ["error", s.error]].filter((r) => r[1]).map(([a, b]) => el("tr", {}, el("th", { text: a }), el("td", { text: b })))));
  // A running sweep's next point: its table and bar only (see setProgress).
  const old = $("#sweep-info");
  if ((s.status === "queued" || s.status === "running") && old && sweepKey &&
      sweepKey.startsWith(s.id + ":" + s.status + ":") && setProgress(d, s.progress || 0, " " + sweepText(s))) {
    old.replaceWith(info);
    sweepKey = key;
    return;
  }
  sweepKey = key;
  const head = el("h2", {}, `sweep ${s.id} `, el("span", { class: "badge " + s.status, text: s.status }));
  const links = el("p", {},
    el("a", { href: s.links.results, target: "_blank", text: "results (JSON)" }), " · ",
    el("a", { href: s.links.results_csv, target: "_blank", text: "rows (CSV)" }), " · ",
    el("a", { href: s.links.results_csv + "&table=ensembles", target: "_blank", text: "ensembles (CSV)" }));
  const kids = [head, info];
  if (s.status === "queued" || s.status === "running") {
    kids.push(el("p", {}, el("span", { class: "bar" }, el("span", { style: `width:${(100 * (s.progress || 0)).toFixed(1)}%` })),
      el("span", { class: "ptext", text: " " + sweepText(s) })));
    kids.push(el("button", { class: "secondary", type: "button", text: "Cancel", onclick: () => cancelSweep(s.id) }));
    d.replaceChildren(...kids);
    follow("sweep", s.id);
    return;
  }
  if (s.status === "failed") { d.replaceChildren(...kids, deleteButton("sweep", s.id)); return; }
  kids.push(links);
  const pics = el("div", { class: "pictures", id: "sweep-pictures" });
  try {
    const r = await fetch(`/v1/sweeps/${s.id}/pictures`);
    if (r.ok) {
      const list = (await r.json()).pictures;
      if (!list.length) pics.append(el("p", { class: "hint", text: "This sweep has no plots (no E_int rows, force axis or map)." }));
      for (const p of list) {
        const name = p.map === undefined ? p.name : `${p.name} ${p.map}`;
        const kinds = p.name === "clusters" ? ["tensile", "compressive"] : [null];
        for (const kind of kinds) {
          const q = kind ? (p.href.includes("?") ? "&" : "?") + "kind=" + kind : "";
          pics.append(el("figure", {},
            el("a", { href: p.href + q, target: "_blank" },
              el("img", { id: `sweep-${p.name}${p.map === undefined ? "" : "-" + p.map}${kind ? "-" + kind : ""}`,
                class: "plot", src: p.href + q, alt: `${name} plot of sweep ${s.id}` })),
            el("figcaption", {}, `${name}${kind ? " (" + kind + ")" : ""} `, el("a", { href: p.png + q, target: "_blank", text: "PNG" }))));
        }
      }
    }
  } catch (e) { /* no pictures */ }
  if (state.sweep !== s.id) return;
  d.replaceChildren(kids[0], el("p", {}, deleteButton("sweep", s.id)), ...kids.slice(1), pics);
}

async function cancelSweep(id) {
  const r = await fetch(`/v1/sweeps/${id}/cancel`, { method: "POST" });
  if (!r.ok) alert(`cancel: ${r.status} ${await r.text()}`);
  state.sweepText = null;
}

// ---- the selected job ----
function select(id) {
  if (state.events && state.events.id !== id) unfollow();
  state.selected = id;
  state.sweep = null;
  sweepKey = null;
  const u = new URL(location.href);
  u.searchParams.delete("sweep");
  u.searchParams.set("job", id);
  u.searchParams.delete("autosubmit");
  history.replaceState(null, "", u);
  for (const tr of document.querySelectorAll("#jobs tbody tr, #sweeps tbody tr")) {
    tr.classList.toggle("selected", tr.id === "job-" + id);
  }
  const job = state.jobs.find((j) => j.id === id);
  if (job) renderDetail(job);
  else fetchJob(id).then((j) => j && renderDetail(j));
}

async function fetchJob(id) {
  const r = await fetch(`/v1/jobs/${id}`, { cache: "no-store" });
  return r.ok ? r.json() : null;
}

// Follows the selected job's or sweep's server-sent events
// (`/v1/jobs/{id}/events`, `/v1/sweeps/{id}/events`), so its progress,
// its place in the queue and, once it ends, its results appear as they
// happen rather than at the next list poll. One stream at a time; the
// browser reconnects it if the service restarts.
function follow(kind, id) {
  if (state.events && state.events.kind === kind && state.events.id === id) return;
  unfollow();
  const es = new EventSource(`/v1/${kind}s/${id}/events`);
  state.events = { kind, id, es };
  const stop = () => {
    es.close();
    if (state.events && state.events.es === es) state.events = null;
  };
  es.addEventListener(kind, (e) => {
    if ((kind === "job" ? state.selected : state.sweep) !== id) { stop(); return; }
    const x = JSON.parse(e.data);
    const list = kind === "job" ? state.jobs : state.sweeps;
    const i = list.findIndex((j) => j.id === id);
    if (i >= 0) list[i] = x; else list.unshift(x);
    if (!updateRow(kind, x)) (kind === "job" ? renderJobs : renderSweeps)();
    (kind === "job" ? renderDetail : renderSweep)(x);
    if (!["queued", "running"].includes(x.status)) stop();
  });
  es.addEventListener("deleted", stop);
}

function unfollow() {
  if (state.events) state.events.es.close();
  state.events = null;
}

// Sets a progress bar and its text (a row's or the detail's) in place, so
// that the buttons beside them are not replaced while a click lands.
function setProgress(parent, f, text) {
  const bar = parent.querySelector(".bar > span");
  const t = parent.querySelector(".ptext");
  if (!bar || !t) return false;
  bar.style.width = `${(100 * f).toFixed(1)}%`;
  t.textContent = text;
  return true;
}

// A job's or sweep's row of its list, its progress updated in place while
// its state is the one drawn; false if the list must be drawn again.
function updateRow(kind, x) {
  const tr = document.getElementById(`${kind}-${x.id}`);
  if (!tr || tr.dataset.status !== x.status) return false;
  return kind === "job" ? setProgress(tr, fraction(x), progressText(x)) : setProgress(tr, x.progress || 0, sweepText(x));
}

let detailKey = null;
async function renderDetail(job) {
  const key = job.id + ":" + job.status + ":" + (job.status === "running" ? JSON.stringify(job.progress) : "") +
    ":" + job.queued_ahead;
  if (key === detailKey) return;
  const d = $("#detail");
  // Progress of the job drawn: the bar and its text only.
  const live = job.status === "queued" || job.status === "running";
  if (live && detailKey && detailKey.startsWith(job.id + ":" + job.status + ":") &&
      setProgress(d, fraction(job), " " + progressText(job))) {
    detailKey = key;
    return;
  }
  detailKey = key;
  const head = el("h2", {}, `job ${job.id} `, el("span", { class: "badge " + job.status, text: job.status }),
    job.user ? el("span", { class: "sub", id: "job-user", text: ` by ${job.user}` }) : "");
  if (job.status !== "succeeded") {
    const kids = [head];
    if (job.status === "failed") kids.push(el("p", { class: "status-line error", text: job.error || "failed" }));
    if (job.status === "queued" || job.status === "running") {
      kids.push(el("p", {}, el("span", { class: "bar" }, el("span", { style: `width:${(100 * fraction(job)).toFixed(1)}%` })),
        el("span", { class: "ptext", text: " " + progressText(job) })));
      kids.push(el("button", { class: "secondary", type: "button", text: "Cancel", onclick: () => cancel(job.id) }));
      follow("job", job.id);
    }
    if (job.status === "failed" || job.status === "cancelled") kids.push(deleteButton("job", job.id));
    kids.push(el("pre", { text: JSON.stringify(job.spec, null, 1) }));
    d.replaceChildren(...kids);
    return;
  }
  let result = state.results[job.id];
  if (!result) {
    const r = await fetch(`/v1/jobs/${job.id}/result`);
    if (!r.ok) { d.replaceChildren(head, el("p", { class: "status-line error", text: `result: ${r.status}` })); return; }
    result = state.results[job.id] = await r.json();
  }
  if (state.selected !== job.id) return;
  const rows = (obj, keys) => el("tbody", {}, ...keys.filter((k) => obj && obj[k] !== undefined)
    .map((k) => el("tr", {}, el("th", { text: k }), el("td", { text: fmt(obj[k]) }))));
  const energy = el("table", { id: "energies" }, el("caption", { text: "energy" }),
    rows(result.energy, ["stretch", "bend", "elastic", "dipole", "total"]));
  const solver = el("table", { id: "solver" }, el("caption", { text: "solver" }),
    rows(result.solver, ["method", "converged", "max_force", "rms_force", "iterations", "wall_ms", "reason"]));
  const c = result.clusters || {};
  const clusters = el("table", { id: "cluster-stats" }, el("caption", { text: "clusters" }),
    el("tbody", {}, ...["tensile", "compressive"].filter((k) => c[k]).map((k) =>
      el("tr", {}, el("th", { text: k }), el("td", { text: `N ${fmt(c[k].n)}  Rg ${fmt(c[k].rg)}  shape ${fmt(c[k].shape)}` })))));
  const extra = [];
  if (job.reused_from) {
    extra.push(el("p", { class: "status-line", id: "reused-from" }, "served from the solve of job ",
      el("a", { href: "#", text: job.reused_from, onclick: (ev) => { ev.preventDefault(); select(job.reused_from); } }),
      " (same spec, same build: the same numbers)"));
  }
  if (result.decay && result.decay.slope !== undefined) extra.push(el("p", { text: `decay slope ${fmt(result.decay.slope)} (theory −4)` }));
  if (result.interaction) extra.push(el("p", { text: `E_int ${fmt(result.interaction.energy)}` }));
  const pics = el("div", { class: "pictures" });
  let names = ["strain", "clusters"];
  try {
    const r = await fetch(`/v1/jobs/${job.id}/pictures`);
    if (r.ok) names = (await r.json()).pictures.map((p) => p.name);
  } catch (e) { /* keep the defaults */ }
  for (const name of names) {
    const map = ["strain", "clusters", "interaction"].includes(name);
    const src = `/v1/jobs/${job.id}/${name}.svg`;
    pics.append(el("figure", {},
      el("a", { href: src, target: "_blank" },
        el("img", { id: `${name}-map-${job.id}`, class: map ? "map" : "plot", src, alt: `${name} picture of job ${job.id}` })),
      el("figcaption", {}, name + " ", ...(name === "strain" ? [el("a", { href: src + "?zoom=12", target: "_blank", text: "zoom" }), " "] : []),
        el("a", { href: `/v1/jobs/${job.id}/${name}.png`, target: "_blank", text: "PNG" }))));
  }
  if (state.selected !== job.id) return;
  d.replaceChildren(head, el("p", {}, deleteButton("job", job.id)), energy, solver, clusters, ...extra, pics);
}

// ---- actions ----
// A finished job's or sweep's Delete button (`DELETE /v1/jobs/{id}`,
// `/v1/sweeps/{id}`), asked once more before it acts: results are the
// lab's, and a deletion cannot be undone.
function deleteButton(what, id) {
  return el("button", {
    class: "secondary delete", type: "button", id: `delete-${what}`, text: `Delete this ${what}`,
    onclick: async () => {
      if (!confirm(`Delete ${what} ${id} and its results? This cannot be undone.`)) return;
      const r = await fetch(`/v1/${what}s/${id}`, { method: "DELETE" });
      if (!r.ok) { alert(`delete: ${r.status} ${await r.text()}`); return; }
      unfollow();
      state.selected = null;
      state.sweep = null;
      detailKey = sweepKey = null;
      state.lastText = state.sweepText = null;
      delete state.results[id];
      $("#detail").replaceChildren(el("p", { class: "status-line", id: "deleted", text: `${what} ${id} deleted` }));
      const u = new URL(location.href);
      u.searchParams.delete("job");
      u.searchParams.delete("sweep");
      history.replaceState(null, "", u);
    },
  });
}

async function cancel(id) {
  const r = await fetch(`/v1/jobs/${id}/cancel`, { method: "POST" });
  if (!r.ok) alert(`cancel: ${r.status} ${await r.text()}`);
  state.lastText = null;
}

function specFromForm(form) {
  const f = new FormData(form);
  const num = (k) => Number(String(f.get(k)).trim());
  const nodes = String(f.get("nodes")).split(/[\s,]+/).filter((s) => s !== "").map(Number);
  const analysis = { strain_threshold: num("strain_threshold") || 0.003 };
  if (f.get("decay")) analysis.decay = true;
  if (f.get("histogram")) analysis.histogram = true;
  if (f.get("fields")) analysis.fields = true;
  return {
    network: { size: num("size"), p: num("p"), seed: num("seed"), kappa_tilde: num("kappa_tilde") },
    dipoles: [{ nodes, force: num("force"), kind: f.get("kind") }],
    loading: { steps: num("steps") },
    solver: { method: f.get("method") },
    analysis,
  };
}

async function onSubmit(ev) {
  ev.preventDefault();
  const form = ev.target;
  const status = $("#submit-status");
  const button = $("#submit-button");
  button.disabled = true;
  status.className = "status-line";
  status.textContent = "submitting…";
  try {
    // Who submits (`X-Fibernet-User`: the service shares its workers out
    // among users), remembered for the next visit.
    const user = String(new FormData(form).get("user") || "").trim();
    localStorage.setItem("fibernet-user", user);
    const headers = { "Content-Type": "application/json" };
    if (user) headers["X-Fibernet-User"] = user;
    const r = await fetch("/v1/jobs", {
      method: "POST",
      headers,
      body: JSON.stringify(specFromForm(form)),
    });
    const body = await r.json();
    if (r.status !== 202) {
      const e = body.error || {};
      throw new Error((e.field ? `${e.field}: ` : "") + (e.message || r.status));
    }
    status.textContent = `submitted job ${body.id}`;
    status.dataset.job = body.id;
    state.jobs.unshift(body);
    state.lastText = null;
    renderJobs();
    select(body.id);
  } catch (e) {
    status.className = "status-line error";
    status.textContent = "error: " + e.message;
  } finally {
    button.disabled = false;
  }
}

function init() {
  const form = $("#submit-form");
  form.addEventListener("submit", onSubmit);
  form.elements.namedItem("user").value = localStorage.getItem("fibernet-user") || "";
  const q = new URLSearchParams(location.search);
  for (const [k, v] of q) {
    const input = form.elements.namedItem(k);
    if (!input || k === "autosubmit" || k === "job" || k === "sweep") continue;
    if (input.type === "checkbox") input.checked = !["0", "false", "no"].includes(v);
    else input.value = v;
  }
  if (q.get("job")) select(q.get("job"));
  else if (q.get("sweep")) selectSweep(q.get("sweep"));
  poll();
  pollStatus();
  if (q.get("autosubmit") === "1") form.requestSubmit($("#submit-button"));
}

init();
