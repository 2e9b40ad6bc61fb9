// podokin clinician pages: a small hash router over the HTTP API v1.
// No inline scripts (the server's CSP forbids them), no network but the API.

import { api, ApiError, getKey, setKey, clearKey, decodePressureBinary } from "./api.js";
import { GridMap, footView, pressureLegend, ZONES, zoneLabel, zoneNumber } from "./draw.js";
import { renderKinematics, renderInsoles } from "./kinematics.js";

const main = document.getElementById("main");
const statusEl = document.getElementById("status");
let cleanup = [];
// Bumped on every navigation: a slow view that finishes after the user has
// moved on must not overwrite the newer page.
let navToken = 0;

function show(token, ...nodes) {
  if (token === navToken) main.replaceChildren(...nodes);
  return token === navToken;
}

/** Build an element: h("a", {href, class, onclick}, ...children). */
export function h(tag, props = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(props || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "class") el.className = v;
    else if (k === "text") el.textContent = v;
    else if (k in el && typeof v !== "string") el[k] = v;
    else el.setAttribute(k, v === true ? "" : String(v));
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

export function announce(text) {
  statusEl.textContent = "";
  setTimeout(() => (statusEl.textContent = text), 30);
}

function onCleanup(fn) {
  cleanup.push(fn);
}

function setTitle(text) {
  document.title = `${text} · podokin`;
}

const fmtDate = (ms) => (ms ? new Date(ms).toLocaleString() : "");
const fmt = (v, d = 1) => (Number.isFinite(v) ? v.toFixed(d) : "–");

function problemText(e) {
  if (!(e instanceof ApiError)) return String(e?.message || e);
  const p = e.problem || {};
  let s = p.detail || e.message;
  if (p.line) s += ` (line ${p.line})`;
  if (p.location) s += ` (at ${p.location})`;
  if (p.frame !== undefined && p.frame !== null) s += ` (frame ${p.frame})`;
  return s;
}

function errorBox(e) {
  return h("p", { class: "error", role: "alert" }, problemText(e));
}

// ---------------------------------------------------------------- routing

const routes = [
  [/^#\/signin$/, viewSignIn],
  [/^#\/patients$/, viewPatients],
  [/^#\/patients\/([^/]+)$/, viewPatient],
  [/^#\/patients\/([^/]+)\/upload$/, viewUpload],
  [/^#\/patients\/([^/]+)\/report$/, viewReport],
  [/^#\/trials\/([^/]+)$/, viewTrial],
];

async function route() {
  for (const fn of cleanup.splice(0)) {
    try { fn(); } catch { /* a view's cleanup must not stop the next view */ }
  }
  const token = ++navToken;
  const hash = location.hash || "#/patients";
  document.getElementById("signout").hidden = !getKey();
  if (!getKey() && hash !== "#/signin") {
    sessionStorage.setItem("podokin.after", hash);
    location.hash = "#/signin";
    return;
  }
  for (const [re, view] of routes) {
    const m = hash.match(re);
    if (m) {
      show(token, h("p", { class: "muted" }, "Loading…"));
      try {
        await view(...m.slice(1).map(decodeURIComponent));
      } catch (e) {
        show(token, h("h1", {}, "Something went wrong"), errorBox(e));
      }
      return;
    }
  }
  location.hash = "#/patients";
}

window.addEventListener("hashchange", route);
window.addEventListener("podokin:signed-out", () => {
  location.hash = "#/signin";
});
document.getElementById("signout").addEventListener("click", () => {
  clearKey();
  location.hash = "#/signin";
});
// The skip link must not change the hash (that is the router's).
document.querySelector(".skip").addEventListener("click", (e) => {
  e.preventDefault();
  main.focus();
});
route();

function focusHeading() {
  const h1 = main.querySelector("h1");
  if (h1) {
    h1.tabIndex = -1;
    h1.focus({ preventScroll: true });
  }
}

// ---------------------------------------------------------------- sign in

async function viewSignIn() {
  const token = navToken;
  setTitle("Sign in");
  const input = h("input", { type: "password", id: "api-key", name: "api-key", autocomplete: "off", required: true, "aria-describedby": "api-key-help api-key-error", spellcheck: "false" });
  const err = h("p", { class: "error", id: "api-key-error", role: "alert" });
  const button = h("button", { type: "submit" }, "Sign in");
  const form = h("form", { class: "panel", novalidate: true },
    h("div", { class: "field" },
      h("label", { for: "api-key" }, "Clinic API key"),
      input,
      h("p", { class: "muted", id: "api-key-help" }, "The key is kept in this browser tab only and is forgotten when the tab closes."),
      err),
    button);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    err.textContent = "";
    input.removeAttribute("aria-invalid");
    const key = input.value.trim();
    if (!key) {
      err.textContent = "Enter the clinic's API key.";
      input.setAttribute("aria-invalid", "true");
      input.focus();
      return;
    }
    button.disabled = true;
    try {
      await api("/v1/patients?limit=1", { key });
      setKey(key);
      const after = sessionStorage.getItem("podokin.after");
      sessionStorage.removeItem("podokin.after");
      location.hash = after && after !== "#/signin" ? after : "#/patients";
    } catch (e) {
      err.textContent = e.status === 401 ? "That key was not accepted. Check it and try again." : problemText(e);
      input.setAttribute("aria-invalid", "true");
      input.focus();
    } finally {
      button.disabled = false;
    }
  });
  show(token, h("h1", {}, "Sign in"), form);
  input.focus();
}

// ---------------------------------------------------------------- patients

function fieldBlock(id, label, control, help) {
  control.id = id;
  control.name = id;
  const errId = `${id}-error`;
  control.setAttribute("aria-describedby", [help ? `${id}-help` : null, errId].filter(Boolean).join(" "));
  return h("div", { class: "field" },
    h("label", { for: id }, label),
    control,
    help ? h("p", { class: "muted", id: `${id}-help` }, help) : null,
    h("p", { class: "error", id: errId }));
}

function clearErrors(form) {
  form.querySelectorAll(".error").forEach((e) => (e.textContent = ""));
  form.querySelectorAll("[aria-invalid]").forEach((e) => e.removeAttribute("aria-invalid"));
  form.querySelectorAll(".drop.invalid").forEach((e) => e.classList.remove("invalid"));
}

/** Show a problem at the field it names (`#<prefix><field>-error`), else at the form. */
function showFieldError(form, e, fieldIds, formErr) {
  const p = e instanceof ApiError ? e.problem : {};
  const target = fieldIds(p);
  const errEl = target && form.querySelector(`#${CSS.escape(target)}-error`);
  if (errEl) {
    errEl.textContent = problemText(e);
    const control = form.querySelector(`#${CSS.escape(target)}`);
    if (control) {
      control.setAttribute("aria-invalid", "true");
      control.closest(".drop")?.classList.add("invalid");
      control.focus();
    }
  } else {
    formErr.textContent = problemText(e);
  }
  announce(problemText(e));
}

async function viewPatients() {
  const token = navToken;
  setTitle("Patients");
  const list = await api("/v1/patients?limit=1000");
  const table = list.length
    ? h("div", { class: "table-wrap" }, h("table", {},
        h("caption", { class: "visually-hidden" }, "Patients of this clinic"),
        h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Pseudonym"), h("th", { scope: "col", class: "num" }, "Body mass, kg"), h("th", { scope: "col", class: "num" }, "Height, m"), h("th", { scope: "col" }, "Created"))),
        h("tbody", {}, list.map((p) => h("tr", {},
          h("td", {}, h("a", { href: `#/patients/${encodeURIComponent(p.id)}` }, p.external_ref)),
          h("td", { class: "num" }, fmt(p.body_mass_kg, 1)),
          h("td", { class: "num" }, p.height_m ? fmt(p.height_m, 2) : "–"),
          h("td", {}, fmtDate(p.created_ms)))))))
    : h("p", { class: "muted" }, "No patients yet.");

  const ref = h("input", { type: "text", required: true, maxlength: "100", autocomplete: "off" });
  const mass = h("input", { type: "number", required: true, min: "1", max: "499", step: "0.1", inputmode: "decimal" });
  const height = h("input", { type: "number", min: "0.3", max: "2.8", step: "0.01", inputmode: "decimal" });
  const sex = h("select", {}, h("option", { value: "" }, "not given"), h("option", { value: "female" }, "female"), h("option", { value: "male" }, "male"), h("option", { value: "other" }, "other"));
  const year = h("input", { type: "number", min: "1900", max: "2100", step: "1", inputmode: "numeric" });
  const formErr = h("p", { class: "error", role: "alert" });
  const button = h("button", { type: "submit" }, "Create patient");
  const form = h("form", { class: "panel", novalidate: true, "aria-labelledby": "new-patient" },
    h("h2", { id: "new-patient" }, "New patient"),
    h("div", { class: "grid2" },
      fieldBlock("external_ref", "Pseudonym (external reference)", ref, "No names or dates of birth: a code such as P-001."),
      fieldBlock("body_mass_kg", "Body mass, kg", mass),
      fieldBlock("height_m", "Height, m (optional)", height),
      fieldBlock("sex", "Sex (optional)", sex),
      fieldBlock("birth_year", "Birth year (optional)", year)),
    formErr, button);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearErrors(form);
    const body = { external_ref: ref.value.trim(), body_mass_kg: mass.value === "" ? NaN : Number(mass.value) };
    if (height.value !== "") body.height_m = Number(height.value);
    if (sex.value) body.sex = sex.value;
    if (year.value !== "") body.birth_year = Number(year.value);
    if (!Number.isFinite(body.body_mass_kg)) body.body_mass_kg = null;
    button.disabled = true;
    try {
      const p = await api("/v1/patients", { method: "POST", json: body });
      announce(`Patient ${p.external_ref} created.`);
      location.hash = `#/patients/${encodeURIComponent(p.id)}`;
    } catch (e) {
      showFieldError(form, e, (p) => (["external_ref", "body_mass_kg", "height_m", "sex", "birth_year"].includes(p.field) ? p.field : null), formErr);
    } finally {
      button.disabled = false;
    }
  });
  show(token, h("h1", {}, "Patients"), table, form);
  focusHeading();
}

async function viewPatient(id) {
  const token = navToken;
  const p = await api(`/v1/patients/${encodeURIComponent(id)}`);
  setTitle(p.external_ref);
  const trials = [...p.trials].sort((a, b) => b.created_ms - a.created_ms);
  show(token,
    h("p", {}, h("a", { href: "#/patients" }, "← Patients")),
    h("h1", {}, `Patient ${p.external_ref}`),
    h("dl", { class: "kv panel" },
      h("dt", {}, "Body mass"), h("dd", {}, `${fmt(p.body_mass_kg, 1)} kg`),
      h("dt", {}, "Height"), h("dd", {}, p.height_m ? `${fmt(p.height_m, 2)} m` : "not given"),
      h("dt", {}, "Sex"), h("dd", {}, p.sex || "not given"),
      h("dt", {}, "Birth year"), h("dd", {}, p.birth_year ?? "not given"),
      h("dt", {}, "Created"), h("dd", {}, fmtDate(p.created_ms))),
    h("div", { class: "actions" },
      h("a", { class: "button", href: `#/patients/${encodeURIComponent(id)}/upload` }, "Upload a trial"),
      h("a", { class: "button secondary", href: `#/patients/${encodeURIComponent(id)}/report` }, "Printable report")),
    h("h2", {}, "Trials"),
    trials.length
      ? h("div", { class: "table-wrap" }, h("table", { id: "trials" },
          h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Trial"), h("th", { scope: "col" }, "Side"), h("th", { scope: "col" }, "Condition"), h("th", { scope: "col" }, "Pressure file"), h("th", { scope: "col" }, "Created"))),
          h("tbody", {}, trials.map((t) => h("tr", {},
            h("td", {}, h("a", { href: `#/trials/${encodeURIComponent(t.id)}` }, `Trial ${t.id.slice(0, 8)}`)),
            h("td", {}, t.side === "L" ? "left" : "right"),
            h("td", {}, t.condition),
            h("td", {}, t.parse_summary?.pressure?.format || ""),
            h("td", {}, fmtDate(t.created_ms)))))))
      : h("p", { class: "muted" }, "No trials yet."));
  focusHeading();
}

// ---------------------------------------------------------------- upload

const FILE_PARTS = [
  ["pressure", "Pressure file", "footscan APD or Excel export (.xls), pedcad/Zebris APD, Tekscan ASF, Novel emed list (.lst), podokin CSV/JSON. Required.", true],
  ["markers", "Marker file", "TRC or C3D. Optional.", false],
  ["grf", "Ground reaction force file", "OpenSim .mot/.sto or C3D. Optional.", false],
];

function dropZone(part, label, help, required) {
  const id = `file-${part}`;
  const input = h("input", { type: "file", id, name: part, required, "aria-describedby": `${id}-help ${id}-error` });
  const name = h("p", { class: "file-name", id: `${id}-name`, "aria-live": "polite" }, "No file chosen.");
  const zone = h("div", { class: "drop", "data-part": part },
    h("label", { for: id }, label),
    h("p", { class: "muted", id: `${id}-help` }, `${help} Drop the file here or choose it.`),
    input, name,
    h("p", { class: "error", id: `${id}-error`, role: "alert" }));
  const show = () => {
    const f = input.files && input.files[0];
    name.textContent = f ? `${f.name} (${(f.size / 1024).toFixed(1)} kB)` : "No file chosen.";
  };
  input.addEventListener("change", show);
  zone.addEventListener("dragover", (e) => {
    e.preventDefault();
    zone.classList.add("over");
  });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (e) => {
    e.preventDefault();
    zone.classList.remove("over");
    if (e.dataTransfer && e.dataTransfer.files.length) {
      const dt = new DataTransfer();
      dt.items.add(e.dataTransfer.files[0]);
      input.files = dt.files;
      show();
    }
  });
  return zone;
}

async function viewUpload(patientId) {
  const token = navToken;
  const p = await api(`/v1/patients/${encodeURIComponent(patientId)}`);
  setTitle(`Upload · ${p.external_ref}`);
  const zones = FILE_PARTS.map(([part, label, help, req]) => dropZone(part, label, help, req));
  const sideL = h("input", { type: "radio", name: "side", value: "L", id: "side-L" });
  const sideR = h("input", { type: "radio", name: "side", value: "R", id: "side-R" });
  const sideSet = h("fieldset", { id: "side", "aria-describedby": "side-error" },
    h("legend", {}, "Side"),
    h("label", { class: "radio", for: "side-L" }, sideL, "Left"),
    h("label", { class: "radio", for: "side-R" }, sideR, "Right"),
    h("p", { class: "error", id: "side-error", role: "alert" }));
  const condition = h("input", { type: "text", value: "barefoot", maxlength: "100" });
  const markerSet = h("select", {}, ["pige", "mo", "amp", "pig", "2m", "1m", "none"].map((v) => h("option", { value: v }, v === "pige" ? "pige (thesis reduced set, default)" : v === "none" ? "none (store markers only)" : v)));
  const formErr = h("p", { class: "error", id: "form-error", role: "alert" });
  const button = h("button", { type: "submit" }, "Upload trial");
  const idempotencyKey = crypto.randomUUID();
  const form = h("form", { class: "panel", id: "upload-form", novalidate: true },
    h("div", { class: "grid2" }, zones),
    h("div", { class: "grid2" },
      h("div", {}, sideSet),
      fieldBlock("condition", "Condition", condition, "For example barefoot, shoe, or the insole's name."),
      fieldBlock("marker_set", "Marker set", markerSet)),
    formErr, button);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    clearErrors(form);
    const file = (part) => form.querySelector(`#file-${part}`).files[0];
    if (!file("pressure")) {
      showFieldError(form, new ApiError(0, { detail: "Choose the pressure file." }), () => "file-pressure", formErr);
      return;
    }
    const side = sideL.checked ? "L" : sideR.checked ? "R" : null;
    if (!side) {
      showFieldError(form, new ApiError(0, { detail: "Choose the side of the foot on the plate." }), () => "side", formErr);
      sideL.focus();
      return;
    }
    const meta = { side, marker_set: markerSet.value };
    if (condition.value.trim()) meta.condition = condition.value.trim();
    const fd = new FormData();
    for (const [part] of FILE_PARTS) if (file(part)) fd.append(part, file(part), file(part).name);
    fd.append("metadata", JSON.stringify(meta));
    button.disabled = true;
    button.textContent = "Uploading…";
    try {
      const r = await api(`/v1/patients/${encodeURIComponent(patientId)}/trials`, { method: "POST", form: fd, headers: { "Idempotency-Key": idempotencyKey } });
      announce("Trial uploaded; its analysis is queued.");
      location.hash = `#/trials/${encodeURIComponent(r.trial.id)}`;
    } catch (e) {
      showFieldError(form, e, (pr) => {
        if (["pressure", "markers", "grf"].includes(pr.part)) return `file-${pr.part}`;
        const f = String(pr.field || "").split(".")[0];
        if (["side", "condition", "marker_set"].includes(f)) return f;
        return null;
      }, formErr);
      if (e.problem?.part === "metadata" && e.problem?.field === "side") sideL.focus();
    } finally {
      button.disabled = false;
      button.textContent = "Upload trial";
    }
  });
  show(token,
    h("p", {}, h("a", { href: `#/patients/${encodeURIComponent(patientId)}` }, `← Patient ${p.external_ref}`)),
    h("h1", {}, `Upload a trial for ${p.external_ref}`),
    h("p", { class: "muted" }, "Files are checked before anything is stored; a problem is shown next to the file or field at fault."),
    form);
  focusHeading();
}

// ---------------------------------------------------------------- jobs

const TERMINAL = (s) => !["queued", "running"].includes(s);

function jobPanel(job, history) {
  const title = h("h3", {}, `Job ${job.kind}`);
  const badge = h("span", { class: "badge" });
  const bar = h("progress", { max: "100", value: "0", "aria-label": `Progress of the ${job.kind} job` });
  const text = h("p", { class: "job-text" });
  const el = h("div", { class: "panel job", "data-job": job.id, "aria-live": "polite" }, title, h("p", {}, badge), bar, text);
  const update = (j) => {
    el.dataset.state = j.state;
    badge.className = `badge state-${j.state}`;
    badge.textContent = j.state;
    if (j.state === "queued") {
      bar.removeAttribute("value");
      const ahead = j.queue_position ?? 0;
      const durations = history.filter((x) => x.started_ms && x.finished_ms).map((x) => x.finished_ms - x.started_ms);
      const mean = durations.length ? durations.reduce((a, b) => a + b, 0) / durations.length : null;
      const wait = mean !== null ? ` Estimated wait about ${Math.max(1, Math.round(((ahead + 1) * mean) / 1000))} s (from this trial's finished jobs).` : " No estimate of the wait yet.";
      text.textContent = `Queued: ${ahead === 0 ? "next in line" : `${ahead} job${ahead === 1 ? "" : "s"} ahead`}.${wait}`;
    } else if (j.state === "running") {
      const pct = Math.round((j.progress || 0) * 100);
      bar.value = pct;
      text.textContent = `Running: ${pct} % (attempt ${j.attempts} of ${j.max_attempts}).`;
    } else if (j.state === "succeeded") {
      bar.value = 100;
      const secs = j.started_ms && j.finished_ms ? ` in ${((j.finished_ms - j.started_ms) / 1000).toFixed(1)} s` : "";
      text.textContent = `Finished${secs}.`;
    } else {
      bar.value = 0;
      text.textContent = j.error ? `${j.state === "failed" ? "Failed" : j.state}: ${j.error.message}` : `The job ${j.state}.`;
      text.className = "job-text error";
    }
  };
  update(job);
  return { el, update };
}

/** Poll a job until it ends; resolves with its last state. */
function pollJob(job, panel) {
  return new Promise((resolve) => {
    if (TERMINAL(job.state)) return resolve(job);
    let stopped = false;
    let timer = null;
    onCleanup(() => {
      stopped = true;
      clearTimeout(timer);
    });
    const tick = async () => {
      if (stopped) return;
      try {
        const j = await api(`/v1/jobs/${encodeURIComponent(job.id)}`);
        panel.update(j);
        if (TERMINAL(j.state)) return resolve(j);
      } catch (e) {
        if (e.status === 401) return;
      }
      timer = setTimeout(tick, 600);
    };
    timer = setTimeout(tick, 300);
  });
}

// ---------------------------------------------------------------- trial

/** Opens the server's report of the trial (GET /v1/trials/{id}/report, one
 * printable HTML document) in a new tab. The API wants the Bearer header,
 * so a plain link would be a 401: the tab opens at once (inside the click,
 * so no popup blocker stops it), then shows the fetched document. */
function reportButton(t) {
  const status = h("span", { class: "muted", role: "status" });
  const button = h("button", {
    type: "button", class: "secondary", id: "open-report",
    onclick: async () => {
      const tab = window.open("", "_blank");
      status.textContent = "Preparing the report…";
      try {
        const html = await api(`/v1/trials/${encodeURIComponent(t.id)}/report`, { as: "text" });
        const url = URL.createObjectURL(new Blob([html], { type: "text/html" }));
        if (tab) tab.location.href = url;
        else window.location.href = url;
        setTimeout(() => URL.revokeObjectURL(url), 60_000);
        status.textContent = "";
      } catch (e) {
        if (tab) tab.close();
        status.textContent = problemText(e);
      }
    },
  }, "Open the report (print or file)");
  return h("span", {}, button, " ", status);
}

async function viewTrial(id) {
  const token = navToken;
  const t = await api(`/v1/trials/${encodeURIComponent(id)}`);
  setTitle(`Trial ${t.id.slice(0, 8)}`);
  const ps = t.parse_summary?.pressure || {};
  const jobsBox = h("section", { "aria-labelledby": "jobs-h" }, h("h2", { id: "jobs-h" }, "Processing"));
  const pressureBox = h("section", { id: "pressure", "aria-labelledby": "pressure-h" }, h("h2", { id: "pressure-h" }, "Pressure"));
  const kinBox = h("section", { id: "kinematics", "aria-labelledby": "kin-h" }, h("h2", { id: "kin-h" }, "Kinematics"));
  const insoleBox = h("section", { id: "insoles", "aria-labelledby": "ins-h" }, h("h2", { id: "ins-h" }, "Insole predictions"));
  if (!show(token,
    h("p", {}, h("a", { href: `#/patients/${encodeURIComponent(t.patient_id)}` }, "← Patient")),
    h("h1", {}, `Trial ${t.id.slice(0, 8)}: ${t.side === "L" ? "left" : "right"} foot, ${t.condition}`),
    h("dl", { class: "kv panel" },
      h("dt", {}, "Pressure file"), h("dd", {}, `${ps.format || "?"}, ${ps.rows ?? "?"} x ${ps.cols ?? "?"} cells, ${ps.frames ?? "?"} frames${ps.rate_hz ? ` at ${fmt(ps.rate_hz, 1)} Hz` : ""}`),
      h("dt", {}, "Files"), h("dd", {}, t.files.map((f) => `${f.part} (${f.format}, ${(f.size_original / 1024).toFixed(1)} kB)`).join("; ") || "none"),
      h("dt", {}, "Marker set"), h("dd", {}, t.metadata?.marker_set ?? ""),
      h("dt", {}, "Uploaded"), h("dd", {}, fmtDate(t.created_ms))),
    h("div", { class: "actions" }, reportButton(t)),
    jobsBox, pressureBox, kinBox, insoleBox)) return;
  focusHeading();

  const panels = t.jobs.map((j) => {
    const panel = jobPanel(j, t.jobs);
    jobsBox.append(panel.el);
    return [j, panel];
  });
  if (!panels.length) jobsBox.append(h("p", { class: "muted" }, "No jobs for this trial."));
  const ingest = panels.find(([j]) => j.kind === "ingest");
  const waiting = h("p", { class: "muted" }, "The pressure analysis appears when the job has finished.");
  pressureBox.append(waiting);
  const polls = new Map();
  const watch = ([j, p]) => { if (!polls.has(j.id)) polls.set(j.id, pollJob(j, p)); return polls.get(j.id); };
  const done = ingest ? await watch(ingest) : null;
  if (token !== navToken) return;
  // A finished ingest queues its follow-ups (the estimate, when the trial has
  // markers): fetch the trial again to show and watch them.
  if (done && done.state === "succeeded" && !t.jobs.some((j) => j.kind === "estimate")) {
    const again = await api(`/v1/trials/${encodeURIComponent(id)}`).catch(() => null);
    if (token !== navToken) return;
    for (const j of again?.jobs || []) {
      if (panels.some(([x]) => x.id === j.id)) continue;
      const panel = jobPanel(j, again.jobs);
      jobsBox.append(panel.el);
      panels.push([j, panel]);
    }
  }
  // Other jobs keep polling on their own.
  panels.filter(([j]) => j !== ingest?.[0]).forEach(watch);
  waiting.remove();
  if (done && done.state !== "succeeded") {
    pressureBox.append(h("p", { class: "unavailable" }, `No pressure analysis: the job ${done.state}${done.error ? ` (${done.error.message})` : ""}.`));
  } else {
    await renderPressure(pressureBox, t).catch((e) => pressureBox.append(errorBox(e)));
  }
  // The latest prediction job, when it has not finished: the insole view
  // waits for it (its panel is in "Processing" too).
  const predict = [...panels].reverse().find(([j]) => j.kind === "predict");
  const deps = {
    api, h, ApiError, problemText, announce, fieldBlock, clearErrors, showFieldError, jobPanel, pollJob,
    history: t.jobs, isCurrent: () => token === navToken,
    pendingPredict: predict && !TERMINAL(predict[0].state) && polls.has(predict[0].id) ? { job: predict[0], done: polls.get(predict[0].id) } : null,
  };
  // The kinematics come from the latest estimate job: while it runs, say so
  // and draw them when it has finished.
  const estimate = [...panels].reverse().find(([j]) => j.kind === "estimate");
  const kinHeading = kinBox.firstChild;
  const drawKinematics = () => {
    kinBox.replaceChildren(kinHeading);
    return renderKinematics(kinBox, t, deps).catch((e) => kinBox.append(errorBox(e)));
  };
  if (estimate && !TERMINAL(estimate[0].state) && polls.has(estimate[0].id)) {
    kinBox.append(h("p", { class: "muted", "data-pending": "Kinematics" }, "The estimate job has not finished yet; the joint angles appear here when it has."));
    polls.get(estimate[0].id).then((j) => {
      if (token !== navToken) return;
      if (j.state === "succeeded") drawKinematics();
      else {
        kinBox.replaceChildren(kinHeading, h("p", { class: "unavailable", "data-unavailable": "Kinematics" }, `No kinematics: the estimate job ${j.state}${j.error ? ` (${j.error.message})` : ""}.`));
      }
    });
  } else {
    drawKinematics();
  }
  renderInsoles(insoleBox, t, deps).catch((e) => insoleBox.append(errorBox(e)));
}

function download(name, type, text) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = h("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 5000);
}

function zonesCsv(a) {
  const lines = ["zone_number,zone,cells,peak_pressure_kpa,contact_time_s,pressure_time_integral_kpa_s,max_force_n"];
  for (const z of a.zones) {
    lines.push([zoneNumber(z.zone), z.zone, z.cells, (z.peak_pressure_pa / 1000).toFixed(1), z.contact_time_s ?? "",
      z.pressure_time_integral_pa_s != null ? (z.pressure_time_integral_pa_s / 1000).toFixed(2) : "", z.max_force_n != null ? z.max_force_n.toFixed(1) : ""].join(","));
  }
  return lines.join("\n") + "\n";
}

function seriesCsv(a) {
  const s = a.series;
  const lines = ["frame,time_s,percent_stance,force_n,cop_row_m,cop_col_m"];
  s.frames.forEach((f, i) => {
    const c = s.cop_m[i];
    lines.push([f, s.times_s[i], s.percent_stance[i].toFixed(2), s.force_n[i].toFixed(2), c ? c[0].toFixed(5) : "", c ? c[1].toFixed(5) : ""].join(","));
  });
  return lines.join("\n") + "\n";
}

const FOOT_TYPES = { high_arch: "high arch (AI ≤ 0.21)", normal: "normal (0.21 < AI < 0.26)", flat: "flat (AI ≥ 0.26)" };

export function archBlock(a) {
  const ar = a.arch || {};
  return h("dl", { class: "kv", id: "arch" },
    h("dt", {}, "Arch index"), h("dd", { id: "arch-index" }, ar.arch_index != null ? ar.arch_index.toFixed(3) : "not computable"),
    h("dt", {}, "Foot type"), h("dd", { id: "foot-type" }, ar.foot_type ? `${FOOT_TYPES[ar.foot_type] || ar.foot_type} (Cavanagh & Rodgers)` : "–"),
    h("dt", {}, "Seven-step scale"), h("dd", {}, ar.seven_step ?? "–"),
    h("dt", {}, "Areas, cm²"), h("dd", {}, `heel ${fmt(ar.calcaneus_area_m2 * 1e4)}, midfoot ${fmt(ar.midfoot_area_m2 * 1e4)}, forefoot ${fmt(ar.forefoot_area_m2 * 1e4)}, toes ${fmt(ar.toes_area_m2 * 1e4)}`));
}

const SHORT = ["Medial heel", "Lateral heel", "Midfoot", "MTH 1", "MTH 2", "MTH 3", "MTH 4", "MTH 5", "Hallux", "Toes 2–5"];

export function zonesTable(a, compact = false) {
  return h("div", { class: "table-wrap" }, h("table", { class: "zones" },
    h("caption", { class: "visually-hidden" }, "The ten zones"),
    h("thead", {}, h("tr", {}, h("th", { scope: "col", class: "num" }, "No."), h("th", { scope: "col" }, "Zone"), h("th", { scope: "col", class: "num" }, "Peak, kPa"),
      compact ? null : h("th", { scope: "col", class: "num" }, "Contact, s"),
      compact ? null : h("th", { scope: "col", class: "num" }, "PTI, kPa·s"),
      h("th", { scope: "col", class: "num" }, "Max force, N"))),
    h("tbody", {}, a.zones.map((z) => h("tr", {},
      h("td", { class: "num" }, zoneNumber(z.zone) ?? ""),
      h("td", {}, compact ? SHORT[zoneNumber(z.zone) - 1] || zoneLabel(z.zone) : zoneLabel(z.zone)),
      h("td", { class: "num" }, fmt(z.peak_pressure_pa / 1000, 0)),
      compact ? null : h("td", { class: "num" }, z.contact_time_s != null ? fmt(z.contact_time_s, 2) : "–"),
      compact ? null : h("td", { class: "num" }, z.pressure_time_integral_pa_s != null ? fmt(z.pressure_time_integral_pa_s / 1000, 1) : "–"),
      h("td", { class: "num" }, z.max_force_n != null ? fmt(z.max_force_n, 0) : "–"))))));
}

/** The peak-pressure map with zone outlines and numbers. */
export function peakMap(peak, a, label, size = {}) {
  const values = peak.pressure_pa.flat();
  const maxPa = values.reduce((m, v) => (v > m ? v : m), 1);
  const view = footView(values, peak.rows, peak.cols, a);
  const map = new GridMap({ rows: peak.rows, cols: peak.cols, rowPitch: peak.row_pitch_m, colPitch: peak.col_pitch_m, firstCell: peak.first_cell, maxPa, label, ...view, ...size });
  map.draw(values);
  if (a?.masks?.zones) {
    map.outlines(a.masks.zones, "zones");
    map.zoneLabels(a.masks.zones);
  }
  map.el.id = "peak-map";
  return { map, maxPa };
}

async function renderPressure(box, t) {
  const tid = encodeURIComponent(t.id);
  let a;
  try {
    a = await api(`/v1/trials/${tid}/pressure-analysis`);
  } catch (e) {
    if (e.status === 409) {
      box.append(h("p", { class: "unavailable" }, problemText(e)));
      return;
    }
    throw e;
  }
  const [buf, peak] = await Promise.all([api(`/v1/trials/${tid}/pressure?format=binary`, { as: "binary" }), api(`/v1/trials/${tid}/pressure`)]);
  const rec = decodePressureBinary(buf);
  const cells = rec.rows * rec.cols;

  if (a.warnings?.length) box.append(h("ul", { class: "warnings" }, a.warnings.map((w) => h("li", {}, w))));

  // Playback over the chosen stance.
  const s = a.series;
  const play = h("div", { class: "map-col", id: "playback" }, h("h3", {}, "Playback over stance"));
  if (s && s.frames.length) {
    let maxPa = 1;
    for (const f of s.frames) for (let i = f * cells; i < (f + 1) * cells; i++) maxPa = Math.max(maxPa, rec.values[i] || 0);
    const view = footView(peak.pressure_pa.flat(), peak.rows, peak.cols, a);
    const map = new GridMap({ rows: rec.rows, cols: rec.cols, rowPitch: rec.rowPitch, colPitch: rec.colPitch, firstCell: peak.first_cell, maxPa, label: "Pressure during stance", ...view });
    map.el.id = "playback-map";
    const slider = h("input", { type: "range", id: "stance-frame", min: "0", max: String(s.frames.length - 1), value: "0", step: "1" });
    const out = h("output", { for: "stance-frame", id: "stance-readout" });
    const playBtn = h("button", { type: "button", class: "secondary", "aria-pressed": "false" }, "Play");
    const showCop = h("input", { type: "checkbox", id: "show-cop", checked: true });
    const showRegions = h("input", { type: "checkbox", id: "show-regions", checked: true });
    const drawAt = (i) => {
      const f = s.frames[i];
      map.draw(rec.values.subarray(f * cells, (f + 1) * cells));
      if (showCop.checked) map.copPath(s.cop_m, i); else map.layer("cop");
      if (showRegions.checked && a.masks?.regions) map.outlines(a.masks.regions, "regions"); else map.layer("regions");
      out.textContent = `${fmt(s.percent_stance[i], 0)} % stance · t = ${fmt(s.times_s[i], 3)} s · force ${fmt(s.force_n[i], 0)} N`;
      slider.setAttribute("aria-valuetext", out.textContent);
    };
    slider.addEventListener("input", () => drawAt(Number(slider.value)));
    showCop.addEventListener("change", () => drawAt(Number(slider.value)));
    showRegions.addEventListener("change", () => drawAt(Number(slider.value)));
    let timer = null;
    const stop = () => {
      clearInterval(timer);
      timer = null;
      playBtn.textContent = "Play";
      playBtn.setAttribute("aria-pressed", "false");
    };
    onCleanup(stop);
    playBtn.addEventListener("click", () => {
      if (timer) return stop();
      playBtn.textContent = "Pause";
      playBtn.setAttribute("aria-pressed", "true");
      // A quarter of real speed: stance lasts well under a second.
      const dt = Math.max(16, ((s.times_s[1] - s.times_s[0]) || 0.01) * 4000);
      timer = setInterval(() => {
        let i = Number(slider.value) + 1;
        if (i >= s.frames.length) i = 0;
        slider.value = String(i);
        drawAt(i);
      }, dt);
    });
    play.append(map.el,
      h("div", { class: "playback" }, playBtn, h("label", { for: "stance-frame", class: "visually-hidden" }, "Stance frame"), slider),
      h("p", {}, out),
      h("div", { class: "row" },
        h("label", { class: "radio", for: "show-cop" }, showCop, "Centre-of-pressure path"),
        h("label", { class: "radio", for: "show-regions" }, showRegions, "Region outlines (heel, midfoot, forefoot, toes)")),
      pressureLegend(maxPa),
      h("p", { class: "muted" }, `Heel at the bottom (plate rows run ${view.rowsUp ? "up" : "down"} the page); the pink line is the centre of pressure, the dot its position now.`));
    drawAt(0);
  } else {
    play.append(h("p", { class: "unavailable" }, "This recording has no time frames (peak image only): nothing to play back."));
  }

  const { map: pm, maxPa: peakMax } = peakMap(peak, a, "Peak pressure with the ten zones");
  const peakCol = h("div", { class: "map-col" }, h("h3", {}, "Peak pressure and the ten zones"), pm.el, pressureLegend(peakMax),
    h("p", { class: "muted" }, "Numbers mark the zones; the table lists them."));
  const info = h("div", { class: "info-col" }, h("h3", {}, "Zones"), zonesTable(a),
    h("h3", {}, "Arch index and foot type"), archBlock(a),
    h("p", { class: "muted" }, `Foot length ${fmt(a.footprint.length_m * 100)} cm, width ${fmt(a.footprint.width_m * 100)} cm; stance ${fmt(a.chosen_stance?.start_s, 2)}–${fmt(a.chosen_stance?.end_s, 2)} s.`));
  box.append(h("div", { class: "maps3" }, play, peakCol, info));
  box.append(h("div", { class: "actions" },
    h("button", { type: "button", class: "secondary", onclick: () => download(`trial-${t.id}-pressure-analysis.json`, "application/json", JSON.stringify(a, null, 2)) }, "Download analysis (JSON)"),
    h("button", { type: "button", class: "secondary", onclick: () => download(`trial-${t.id}-zones.csv`, "text/csv", zonesCsv(a)) }, "Download zones (CSV)"),
    s ? h("button", { type: "button", class: "secondary", onclick: () => download(`trial-${t.id}-stance.csv`, "text/csv", seriesCsv(a)) }, "Download stance series (CSV)") : null));
}

// ---------------------------------------------------------------- report

async function viewReport(patientId) {
  const token = navToken;
  const pid = encodeURIComponent(patientId);
  const p = await api(`/v1/patients/${pid}`);
  setTitle(`Report · ${p.external_ref}`);
  const report = h("article", { class: "report", id: "report" },
    h("h1", {}, `Plantar pressure report: ${p.external_ref}`),
    h("p", {}, `Body mass ${fmt(p.body_mass_kg, 1)} kg${p.height_m ? `, height ${fmt(p.height_m, 2)} m` : ""}. Printed ${new Date().toLocaleDateString()}.`));
  if (!show(token,
    h("p", { class: "no-print" }, h("a", { href: `#/patients/${pid}` }, `← Patient ${p.external_ref}`)),
    h("div", { class: "actions" }, h("button", { type: "button", onclick: () => window.print() }, "Print or save as PDF")),
    report)) return;
  focusHeading();
  // The most recent analysed trial per side keeps the report to one page.
  const trials = [...p.trials].sort((a, b) => b.created_ms - a.created_ms);
  const trialsBox = h("div", { class: "report-trials" });
  report.append(trialsBox);
  let shown = 0;
  for (const side of ["L", "R"]) {
    for (const t of trials.filter((x) => x.side === side)) {
      const tid = encodeURIComponent(t.id);
      let a;
      try {
        a = await api(`/v1/trials/${tid}/pressure-analysis`);
      } catch {
        continue;
      }
      const peak = await api(`/v1/trials/${tid}/pressure`);
      const { map, maxPa } = peakMap(peak, a, `Peak pressure, ${side === "L" ? "left" : "right"} foot`);
      map.el.removeAttribute("id");
      trialsBox.append(h("section", { class: "report-trial" },
        h("h2", {}, `${side === "L" ? "Left" : "Right"} foot: ${t.condition} (${fmtDate(t.created_ms)})`),
        h("div", { class: "maps" },
          h("div", { class: "map-col" }, map.el, pressureLegend(maxPa)),
          h("div", {}, zonesTable(a, true), archBlock(a)))));
      shown++;
      break;
    }
  }
  if (!shown) report.append(h("p", { class: "unavailable" }, "No analysed trial yet for this patient."));
  report.append(h("p", { class: "muted" }, "Zones: 1 medial heel, 2 lateral heel, 3 midfoot, 4–8 metatarsal heads (MTH) 1–5, 9 hallux, 10 toes 2–5. Pressure in kPa; heel at the bottom of each map. Arch index after Cavanagh & Rodgers."));
}

export { ZONES };
