// Kinematics and insole-prediction views.
//
// Kinematics: GET /v1/trials/{id}/kinematics answers the stored estimate
// (src/estimator/trial.rs `TrialKinematics`), of which this view uses
//   outcomes.joint_angles_deg: {JOINT: {PLANE: [101 numbers, deg]}} (0..100 % stance),
//   outcomes.phases: {P1: [0, 16], P2: [17, 42], ...} (% stance, inclusive),
//   frames: [{time_s, converged, marker_residuals_m: {MARKER: m}}] (one per stance frame),
//   marker_set, non_converged_frames, warnings.
// (The top-level `joint_angles_deg` is per marker frame, not on 101 points.)
// 404/409 (no markers, or the estimate job not finished or failed) shows a
// clear "not available yet" state instead of an error. The downloads are the
// server's own (?format=json, csv, mot).
//
// Insole predictions: a form POSTs /v1/trials/{id}/insole-predictions with
// {grid: "thesis-69"} or {insoles: [{bending, torsion}]} (N m/rad) and
// {controller: "passive" | "adapting"}; the 202 job is shown with the job
// panel of app.js and polled. GET /v1/trials/{id}/insole-predictions answers
//   {controller, phases: {P1: [0, 16], ...}, barefoot: {JOINT: {PLANE: [101]}},
//    insoles: [{bending, torsion, joint_angles_deg: {JOINT: {PLANE: [101]}},
//      differences: {JOINT: {PLANE: {P1..P4: deg}}},
//      forefoot_to_calcaneus_deflection_deg: {bending: {P1..P4}, torsion: {P1..P4}},
//      bushing_moment_nm: {bending: {P1..P4}, torsion: {P1..P4}}}],
//    simulations, elapsed_s, residual_rms}
// (the mechanism, issue 17: the barefoot rotation of the forefoot relative to
// the calcaneus from heel strike, which the insole resists, and the insole's
// moment on the forefoot in its own simulation; bending plantarflexion +,
// torsion eversion +; drawn as a table for the insole chosen for the curves)
// (a cell may also be {mean_deg, significant}; an optional
// recommendation {bending, torsion, target} is printed), 409 while nothing
// was requested or the job runs: "not available yet".
// Signs (docs/conventions.md): plantarflexion +, eversion +, abduction +; degrees.

import { lineChart, sweepHeatmap, differenceLegend } from "./draw.js";

export const JOINTS = [
  ["tibia_calcaneus", "Tibia–calcaneus"],
  ["calcaneus_midfoot", "Calcaneus–midfoot"],
  ["midfoot_forefoot", "Midfoot–forefoot"],
];
export const PLANES = [
  ["sagittal", "sagittal", "plantarflexion +"],
  ["coronal", "coronal", "eversion +"],
  ["transverse", "transverse", "abduction +"],
];
const DEFAULT_PHASES = { P1: [0, 16], P2: [17, 42], P3: [43, 66], P4: [67, 100] };

const label = (list, key) => (list.find(([k]) => k === key) || [key, key])[1];
const planeSign = (key) => (PLANES.find(([k]) => k === key) || [])[2] || "";

/** GET an optional result; null (with the reason) when the trial has none yet. */
async function optional(deps, path) {
  try {
    return { value: await deps.api(path) };
  } catch (e) {
    if (e instanceof deps.ApiError && (e.status === 404 || e.status === 409)) return { value: null, why: e };
    throw e;
  }
}

function unavailable(deps, what, why) {
  const { h } = deps;
  const reason = why?.status === 409 ? ` The server says: ${deps.problemText(why)}` : "";
  return h("p", { class: "unavailable", "data-unavailable": what }, `${what} not available yet for this trial.${reason}`);
}

/** The 101-point curves and phases of the server's kinematics result
 * (`outcomes`); null when the result has none. */
export function stanceCurves(k) {
  const o = k && k.outcomes;
  if (!o || !o.joint_angles_deg || typeof o.joint_angles_deg !== "object") return null;
  return { joint_angles_deg: o.joint_angles_deg, phases: o.phases || DEFAULT_PHASES };
}

/** Per marker: RMS and largest model-to-measured distance over the stance
 * frames, mm (from `frames[].marker_residuals_m`), in the markers' order. */
export function markerResiduals(k) {
  const acc = new Map();
  for (const f of Array.isArray(k?.frames) ? k.frames : []) {
    for (const [m, d] of Object.entries(f.marker_residuals_m || {})) {
      if (!Number.isFinite(d)) continue;
      const a = acc.get(m) || { sum2: 0, max: 0, n: 0 };
      a.sum2 += d * d;
      a.max = Math.max(a.max, d);
      a.n++;
      acc.set(m, a);
    }
  }
  return [...acc.entries()].map(([marker, a]) => ({ marker, rms_mm: 1000 * Math.sqrt(a.sum2 / a.n), max_mm: 1000 * a.max, frames: a.n }));
}

function values(x) {
  if (Array.isArray(x)) return { mean: x.map(Number) };
  if (x && Array.isArray(x.mean)) return { mean: x.mean.map(Number), sd: Array.isArray(x.sd) ? x.sd.map(Number) : undefined };
  return null;
}

/** Save a server download (the API key goes in the header, so a plain link cannot). */
async function saveDownload(deps, path, name) {
  const { h } = deps;
  const buf = await deps.api(path, { as: "binary" });
  const url = URL.createObjectURL(new Blob([buf]));
  const a = h("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 5000);
}

/** Mean and SD per point over several trials' curves. */
function meanSd(curves) {
  const n = Math.min(...curves.map((c) => c.length));
  const mean = [], sd = [];
  for (let i = 0; i < n; i++) {
    const xs = curves.map((c) => c[i]);
    const m = xs.reduce((a, b) => a + b, 0) / xs.length;
    mean.push(m);
    sd.push(Math.sqrt(xs.reduce((a, b) => a + (b - m) ** 2, 0) / Math.max(1, xs.length - 1)));
  }
  return { mean, sd };
}

/** Joints and planes of a curves object, in the documented order first. */
function jointPlanes(curves) {
  const out = [];
  const joints = [...JOINTS.map(([j]) => j), ...Object.keys(curves).filter((j) => !JOINTS.some(([k]) => k === j))];
  for (const j of joints) {
    const planes = curves[j];
    if (!planes) continue;
    for (const p of [...PLANES.map(([q]) => q), ...Object.keys(planes).filter((q) => !PLANES.some(([k]) => k === q))]) {
      if (planes[p] !== undefined) out.push([j, p, planes[p]]);
    }
  }
  return out;
}

export async function renderKinematics(box, trial, deps) {
  const { h } = deps;
  const tid = encodeURIComponent(trial.id);
  const r = await optional(deps, `/v1/trials/${tid}/kinematics`);
  if (!r.value) {
    box.append(unavailable(deps, "Kinematics", r.why));
    return;
  }
  const k = stanceCurves(r.value);
  if (!k) {
    box.append(h("p", { class: "unavailable", "data-unavailable": "Kinematics" }, "The kinematics result holds no joint-angle curves over stance."));
    return;
  }
  const phases = k.phases;
  // Several trials of the same side and condition: mean ± SD band.
  let peers = [];
  try {
    const p = await deps.api(`/v1/patients/${encodeURIComponent(trial.patient_id)}`);
    const others = p.trials.filter((t) => t.id !== trial.id && t.side === trial.side && t.condition === trial.condition);
    for (const t of others.slice(0, 20)) {
      const o = await optional(deps, `/v1/trials/${encodeURIComponent(t.id)}/kinematics`);
      const c = o.value && stanceCurves(o.value);
      if (c) peers.push(c);
    }
  } catch {
    peers = [];
  }
  const charts = h("div", { class: "charts", id: "kinematics-charts" });
  for (const [joint, plane, v] of jointPlanes(k.joint_angles_deg)) {
    const own = values(v);
    if (!own) continue;
    const series = [];
    const curves = [own.mean, ...peers.map((p) => values(p.joint_angles_deg?.[joint]?.[plane])?.mean).filter(Boolean)];
    if (curves.length >= 2) {
      const ms = meanSd(curves);
      series.push({ label: `mean ± SD over ${curves.length} trials`, values: ms.mean, sd: ms.sd });
      series.push({ label: "this trial", values: own.mean, cls: "alt" });
    } else {
      series.push({ label: "this trial", values: own.mean, sd: own.sd });
    }
    charts.append(lineChart({ title: `${label(JOINTS, joint)}, ${label(PLANES, plane)} (${planeSign(plane)})`, series, phases, yLabel: "angle, °" }));
  }
  const n = peers.length + 1;
  box.append(h("p", { class: "muted", id: "kinematics-caption" },
    `Joint angles over stance in degrees (marker set ${r.value.marker_set ?? "?"}); dashed lines mark the phases ${Object.entries(phases).map(([p, [a, b]]) => `${p} ${a}–${b} %`).join(", ")}.`,
    n >= 2 ? ` The band is the mean ± SD over this patient's ${n} estimated trials of the same side and condition; the dashed orange line is this trial.` : " One estimated trial of this side and condition: no mean ± SD band yet."), charts);
  const warnings = Array.isArray(r.value.warnings) ? r.value.warnings : [];
  if (warnings.length) box.append(h("ul", { class: "warnings", id: "kinematics-warnings" }, warnings.map((w) => h("li", {}, w))));
  const res = markerResiduals(r.value);
  if (res.length) {
    box.append(h("h3", {}, "Marker residuals"), h("div", { class: "table-wrap" }, h("table", { id: "marker-residuals" },
      h("caption", { class: "visually-hidden" }, "Distance of each measured marker from the model's marker"),
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Marker"), h("th", { scope: "col", class: "num" }, "RMS, mm"), h("th", { scope: "col", class: "num" }, "Largest, mm"), h("th", { scope: "col", class: "num" }, "Frames"))),
      h("tbody", {}, res.map((m) => h("tr", {}, h("td", {}, m.marker), h("td", { class: "num" }, m.rms_mm.toFixed(2)), h("td", { class: "num" }, m.max_mm.toFixed(2)), h("td", { class: "num" }, m.frames)))))),
      h("p", { class: "muted" }, "Distance between each measured marker and the model's marker at the estimated pose, over the stance frames. Markers that the marker set does not use are not fitted: their distances show how well the estimated pose predicts them."));
  }
  box.append(...ligamentSection(h, r.value));
  const link = (format, text) => h("a", {
    class: "button secondary", href: `/v1/trials/${tid}/kinematics?format=${format}`, "data-format": format,
    onclick: (ev) => {
      ev.preventDefault();
      saveDownload(deps, `/v1/trials/${tid}/kinematics?format=${format}`, `trial-${trial.id}-kinematics.${format}`).catch((e) => box.append(h("p", { class: "error", role: "alert" }, deps.problemText(e))));
    },
  }, text);
  box.append(h("div", { class: "actions", id: "kinematics-downloads" },
    link("json", "Download kinematics (JSON)"),
    link("csv", "Download kinematics (CSV)"),
    link("mot", "Download kinematics (OpenSim .mot)")));
}

/** The ligaments' elongation over stance (the result's `ligaments`,
 * crate::ligaments): per ligament its neutral length, largest and smallest
 * elongation in % of the neutral length and where in stance it peaked,
 * those above the rupture threshold (8 %, thesis chapter 3) marked. */
export function ligamentSection(h, k) {
  const lig = k.ligaments;
  const head = h("h3", {}, "Ligament elongation");
  if (!lig || !Array.isArray(lig.ligaments) || !lig.ligaments.length) {
    return [head, h("p", { class: "unavailable", "data-unavailable": "Ligaments", id: "ligaments-missing" },
      "This result holds no ligament elongation (estimated before podokin computed it); estimate the trial again to see it.")];
  }
  const thr = lig.rupture_threshold_pct;
  const at = (l) => (lig.frames > 1 ? (100 * l.peak_frame) / (lig.frames - 1) : 0);
  const rows = [...lig.ligaments].sort((a, b) => b.peak_pct - a.peak_pct).map((l) => h("tr", { class: l.above_rupture_threshold ? "flagged" : "", "data-ligament": l.name },
    h("td", {}, l.name.replaceAll("_", " ")),
    h("td", { class: "num" }, (1000 * l.neutral_length_m).toFixed(1)),
    h("td", { class: "num" }, l.peak_pct.toFixed(1)),
    h("td", { class: "num" }, at(l).toFixed(0)),
    h("td", { class: "num" }, l.min_pct.toFixed(1)),
    h("td", {}, l.above_rupture_threshold ? `above ${thr} %` : "")));
  const flagged = lig.flagged.length
    ? `${lig.flagged.length} above the ${thr} % rupture threshold: ${lig.flagged.map((n) => n.replaceAll("_", " ")).join(", ")}.`
    : `None above the ${thr} % rupture threshold.`;
  return [head,
    h("p", { id: "ligaments-summary" }, flagged),
    h("div", { class: "table-wrap" }, h("table", { id: "ligament-elongation" },
      h("caption", { class: "visually-hidden" }, "Each ligament's elongation over stance, % of its length in the neutral pose"),
      h("thead", {}, h("tr", {}, ...["Ligament", "Neutral length, mm", "Largest, %", "at % stance", "Smallest, %", "Flag"].map((c, i) => h("th", { scope: "col", class: i && i < 5 ? "num" : "" }, c)))),
      h("tbody", {}, rows))),
    h("p", { class: "muted" }, `Path length (straight segments between the model's attachment points) in every estimated frame as a change from its length in the ${lig.reference}, as the thesis' figure 3.3C compares it; largest first. Attachments are placed to about 5 mm, and a few degrees of joint error move a short ligament (under ~15 mm, across the tarsometatarsal and midtarsal joints) by up to ~17 % on synthetic trials (docs/method.md): treat a flag on a short ligament as a prompt to look, not a finding. The thesis treats more than ${thr} % as the rupture range; on healthy synthetic walking several short midfoot ligaments exceed it too (their geometry needs refinement, as the thesis says of its own), so the flag speaks for the ankle ligaments.`)];
}

/** A cell's value and significance from the documented shapes. */
function cellOf(x) {
  if (typeof x === "number") return { value: x };
  if (x && typeof x === "object") {
    const v = [x.mean_deg, x.mean, x.value, x.difference_deg].find((y) => typeof y === "number");
    const sig = typeof x.significant === "boolean" ? x.significant : typeof x.p === "number" ? x.p < 0.05 : undefined;
    return v === undefined ? null : { value: v, significant: sig };
  }
  return null;
}

/** Parse "B:T, B:T, ..." (N m/rad) into insoles; throws with the position
 * of the first pair that is not two numbers. Ranges are the server's to check. */
export function parseInsoleList(text) {
  const parts = String(text).split(/[,;\n]/).map((x) => x.trim()).filter(Boolean);
  if (!parts.length) throw new Error("Enter at least one insole as bending:torsion, e.g. 10:1, 90:6.");
  return parts.map((pair, n) => {
    const m = pair.match(/^([^:\s]+)\s*:\s*([^:\s]+)$/);
    const b = m ? Number(m[1]) : NaN, t = m ? Number(m[2]) : NaN;
    if (!Number.isFinite(b) || !Number.isFinite(t)) throw new Error(`Insole ${n + 1} ("${pair}") is not bending:torsion, two numbers in N m/rad.`);
    return { bending: b, torsion: t };
  });
}

/** The form that requests a prediction (POST /v1/trials/{id}/insole-predictions),
 * the job's live progress, and the drawn result. */
export async function renderInsoles(box, trial, deps) {
  const { h } = deps;
  const tid = encodeURIComponent(trial.id);
  const results = h("div", { id: "insole-results" });
  const progress = h("div", { id: "insole-job" });
  const gridRadio = h("input", { type: "radio", name: "insole-source", id: "insole-source-grid", value: "grid" });
  const listRadio = h("input", { type: "radio", name: "insole-source", id: "insole-source-list", value: "list", checked: true });
  const list = h("input", { type: "text", inputmode: "decimal", autocomplete: "off", placeholder: "10:1, 10:6, 90:1, 90:6" });
  const controller = h("select", {},
    h("option", { value: "passive" }, "passive (k_p 0.01 N m/rad, k_v 0.2 N m s/rad)"),
    h("option", { value: "adapting" }, "adapting (k_p 100 N m/rad, k_v 20 N m s/rad)"));
  const button = h("button", { type: "submit" }, "Request prediction");
  const formErr = h("p", { class: "error", id: "insole-form-error", role: "alert" });
  const sourceErr = h("p", { class: "error", id: "insole-source-grid-error" });
  const form = h("form", { id: "insole-form", novalidate: true, "aria-labelledby": "insole-form-h" },
    h("h3", { id: "insole-form-h" }, "Request a prediction"),
    h("fieldset", { "aria-describedby": "insole-source-grid-error" },
      h("legend", {}, "Insoles"),
      h("div", { class: "radio" }, gridRadio, h("label", { for: "insole-source-grid" }, "the thesis grid: 69 insoles (T 1–6 alone, B 10–90 alone and all 54 pairs); about 70 simulations")),
      h("div", { class: "radio" }, listRadio, h("label", { for: "insole-source-list" }, "a list of insoles (below)")),
      sourceErr),
    deps.fieldBlock("insole-list", "Insoles: bending:torsion pairs, N m/rad", list,
      "Comma-separated pairs of bending (k_B) and torsional (k_T) stiffness from 0 to 1000 N m/rad, e.g. 10:1, 10:6, 90:1, 90:6. One simulation per insole plus one barefoot."),
    deps.fieldBlock("insole-controller", "Correction controller", controller,
      "Passive: the foot follows the insole; adapting: stronger gains that pull the joints towards the barefoot pattern (thesis 6.3.8 and 6.5)."),
    formErr,
    h("div", { class: "actions" }, button));
  const syncSource = () => { list.disabled = gridRadio.checked; };
  gridRadio.addEventListener("change", syncSource);
  listRadio.addEventListener("change", syncSource);
  let insolesSent = [];
  const watch = (job, done) => {
    const panel = deps.jobPanel(job, deps.history || []);
    progress.replaceChildren(panel.el);
    button.disabled = true;
    results.replaceChildren(h("p", { class: "muted", "data-pending": "Insole predictions" }, "The prediction job has not finished yet; the heat maps appear here when it has."));
    (done || deps.pollJob(job, panel)).then((j) => {
      if (deps.isCurrent && !deps.isCurrent()) return;
      panel.update(j);
      button.disabled = false;
      if (j.state === "succeeded") {
        deps.announce?.("The insole prediction has finished.");
        drawPrediction(results, trial, deps).catch((e) => results.replaceChildren(h("p", { class: "error", role: "alert" }, deps.problemText(e))));
      } else {
        results.replaceChildren(h("p", { class: "unavailable", "data-unavailable": "Insole predictions" }, `No prediction: the job ${j.state}${j.error ? ` (${j.error.message})` : ""}.`));
      }
    });
  };
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    deps.clearErrors(form);
    const body = { controller: controller.value };
    if (gridRadio.checked) body.grid = "thesis-69";
    else {
      try {
        insolesSent = parseInsoleList(list.value);
      } catch (e) {
        deps.showFieldError(form, new deps.ApiError(0, { detail: e.message }), () => "insole-list", formErr);
        return;
      }
      body.insoles = insolesSent;
    }
    button.disabled = true;
    try {
      const job = await deps.api(`/v1/trials/${tid}/insole-predictions`, { method: "POST", json: body });
      deps.announce?.("Prediction requested; its job is queued.");
      watch(job);
    } catch (e) {
      button.disabled = false;
      const f = String(e.problem?.field || "");
      const at = f.match(/^insoles\[(\d+)\]/);
      deps.showFieldError(form, e, () => (f === "grid" ? "insole-source-grid" : f.startsWith("insoles") ? "insole-list" : f === "controller" ? "insole-controller" : null), formErr);
      if (at && insolesSent[Number(at[1])]) {
        const n = Number(at[1]);
        const el = form.querySelector("#insole-list-error");
        el.textContent = `Insole ${n + 1} (${insolesSent[n].bending}:${insolesSent[n].torsion}), ${f.split(".").pop() || "value"}: ${el.textContent}`;
      }
    }
  });
  box.append(form, progress, results);
  if (deps.pendingPredict) watch(deps.pendingPredict.job, deps.pendingPredict.done);
  else await drawPrediction(results, trial, deps);
}

/** Draw the stored prediction (GET /v1/trials/{id}/insole-predictions) into `box`. */
async function drawPrediction(box, trial, deps) {
  const { h } = deps;
  box.replaceChildren();
  const r = await optional(deps, `/v1/trials/${encodeURIComponent(trial.id)}/insole-predictions`);
  if (!r.value) {
    box.append(unavailable(deps, "Insole predictions", r.why));
    return;
  }
  const insoles = Array.isArray(r.value.insoles) ? r.value.insoles : [];
  if (!insoles.length) {
    box.append(h("p", { class: "unavailable" }, "The prediction holds no insoles."));
    return;
  }
  const bendings = [...new Set(insoles.map((i) => Number(i.bending)))].sort((a, b) => a - b);
  const torsions = [...new Set(insoles.map((i) => Number(i.torsion)))].sort((a, b) => a - b);
  const jointSel = h("select", { id: "insole-joint" }, JOINTS.map(([k, l]) => h("option", { value: k }, l)));
  const planeSel = h("select", { id: "insole-plane" }, PLANES.map(([k, l, s]) => h("option", { value: k }, `${l} (${s})`)));
  const maps = h("div", { class: "sweep-grid", id: "insole-maps" });
  const legendBox = h("div");
  const draw = () => {
    const joint = jointSel.value, plane = planeSel.value;
    const phaseNames = ["P1", "P2", "P3", "P4"];
    let maxAbs = 0;
    const find = (kb, kt, ph) => {
      const ins = insoles.find((i) => Number(i.bending) === kb && Number(i.torsion) === kt);
      return ins ? cellOf(ins.differences?.[joint]?.[plane]?.[ph]) : null;
    };
    for (const kb of bendings) for (const kt of torsions) for (const ph of phaseNames) {
      const c = find(kb, kt, ph);
      if (c && Number.isFinite(c.value)) maxAbs = Math.max(maxAbs, Math.abs(c.value));
    }
    maxAbs = maxAbs || 1;
    const phases = r.value.phases || DEFAULT_PHASES;
    heading.textContent = `${label(JOINTS, joint)}, ${plane} plane (${planeSign(plane)}): difference from barefoot, degrees`;
    maps.replaceChildren(...phaseNames.map((ph) => sweepHeatmap({
      title: `${ph}${phases[ph] ? ` (${phases[ph][0]}–${phases[ph][1]} %)` : ""}`, bendings, torsions, maxAbs, cell: (kb, kt) => find(kb, kt, ph),
    })));
    drawCurves();
    legendBox.replaceChildren(differenceLegend(maxAbs, "degrees"));
  };
  const heading = h("h3", { id: "insole-heading" });
  // Curves of a chosen insole against barefoot, when the prediction has them.
  const withCurves = insoles.filter((i) => i.joint_angles_deg);
  const curveSel = h("select", { id: "insole-curve" }, withCurves.map((i, n) => h("option", { value: String(n) }, `k_B ${i.bending}, k_T ${i.torsion}`)));
  const curveBox = h("div", { id: "insole-curves", class: "curve-box" });
  // The reference of the differences is the simulated barefoot stance
  // (`barefoot`); without it, this trial's estimate from the markers.
  const simulated = r.value.barefoot && typeof r.value.barefoot === "object";
  const bareResult = withCurves.length && !simulated ? (await optional(deps, `/v1/trials/${encodeURIComponent(trial.id)}/kinematics`)).value : null;
  const barefoot = simulated ? { joint_angles_deg: r.value.barefoot } : bareResult ? stanceCurves(bareResult) : null;
  const bareName = simulated ? "barefoot, simulated" : "barefoot (this trial's estimate)";
  const drawCurves = () => {
    if (!withCurves.length) {
      curveBox.replaceChildren(h("p", { class: "muted" }, "This prediction holds no joint-angle curves per insole."));
      return;
    }
    const ins = withCurves[Number(curveSel.value) || 0];
    const joint = jointSel.value, plane = planeSel.value;
    const series = [];
    const bare = values(barefoot?.joint_angles_deg?.[joint]?.[plane]);
    if (bare) series.push({ label: bareName, values: bare.mean });
    const pred = values(ins.joint_angles_deg?.[joint]?.[plane]);
    if (pred) series.push({ label: `insole k_B ${ins.bending}, k_T ${ins.torsion}`, values: pred.mean, cls: "alt" });
    curveBox.replaceChildren(series.length
      ? h("figure", {}, lineChart({ title: `${label(JOINTS, joint)}, ${plane} (${planeSign(plane)})`, series, phases: r.value.phases || DEFAULT_PHASES, yLabel: "angle, °" }),
          h("figcaption", { class: "muted" }, `Blue: ${bareName}; orange, dashed: predicted with the insole k_B ${ins.bending}, k_T ${ins.torsion} (N m/rad).`))
      : h("p", { class: "muted" }, "No curve for this joint and plane."));
  };
  // The mechanism beside the effect: what the insole resists (barefoot) and
  // the moment it puts on the forefoot, per phase.
  const mechBox = h("div", { id: "insole-mechanism" });
  const drawMechanism = () => {
    const ins = withCurves.length ? withCurves[Number(curveSel.value) || 0] : insoles[0];
    const d = ins?.forefoot_to_calcaneus_deflection_deg, m = ins?.bushing_moment_nm;
    if (!d || !m) {
      mechBox.replaceChildren(h("p", { class: "muted" }, "This prediction was stored before the mechanism was reported."));
      return;
    }
    const phaseNames = ["P1", "P2", "P3", "P4"];
    const fmt = (v) => (Number.isFinite(Number(v)) ? Number(v).toFixed(2) : "–");
    const row = (name, unit, tree, comp) => h("tr", { "data-row": `${name}-${comp}` }, h("th", { scope: "row" }, `${comp === "bending" ? "Bending (plantarflexion +)" : "Torsion (eversion +)"}: ${name}, ${unit}`),
      ...phaseNames.map((ph) => h("td", { "data-phase": ph }, fmt(tree?.[comp]?.[ph]))));
    mechBox.replaceChildren(h("table", { class: "mechanism" },
      h("caption", {}, `Mechanism for k_B ${ins.bending}, k_T ${ins.torsion}: the barefoot forefoot-to-calcaneus rotation from heel strike (what the insole resists) and the insole's moment on the forefoot, phase means`),
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, ""), ...phaseNames.map((ph) => h("th", { scope: "col" }, ph)))),
      h("tbody", {},
        row("deflection", "deg", d, "bending"), row("deflection", "deg", d, "torsion"),
        row("moment", "N m", m, "bending"), row("moment", "N m", m, "torsion"))));
  };
  curveSel.addEventListener("change", drawCurves);
  curveSel.addEventListener("change", drawMechanism);
  jointSel.addEventListener("change", draw);
  planeSel.addEventListener("change", draw);
  box.append(
    h("div", { class: "row" },
      h("div", { class: "field" }, h("label", { for: "insole-joint" }, "Joint"), jointSel),
      h("div", { class: "field" }, h("label", { for: "insole-plane" }, "Plane"), planeSel)),
    h("p", { class: "muted" }, "Mean difference from barefoot per phase over bending (k_B) and torsional (k_T) stiffness; a struck-through cell is not significant."),
    heading, maps, legendBox,
    withCurves.length ? h("div", { class: "field" }, h("label", { for: "insole-curve" }, "Insole for the curves"), curveSel) : null,
    curveBox, mechBox);
  drawMechanism();
  const rec = r.value.recommendation;
  if (rec) box.append(h("p", { class: "panel", id: "recommendation" }, `Recommended insole: k_B ${rec.bending}, k_T ${rec.torsion}${rec.target ? ` (target: ${typeof rec.target === "string" ? rec.target : JSON.stringify(rec.target)})` : ""}.`));
  draw();
}
