// Kinematics and insole-prediction views. Their endpoints
// (GET /v1/trials/{id}/kinematics, /insole-predictions) are documented
// shapes that a trial may not have yet: a 404 or 409 shows a clear
// "not available yet" state instead of an error.
//
// kinematics: {joint_angles_deg: {JOINT: {PLANE: [101 numbers]}},
//              phases: {P1: [0, 16], ...}, marker_residuals_mm?: {MARKER: rms}}
// predictions: {insoles: [{bending, torsion,
//              differences: {JOINT: {PLANE: {P1..P4: number | {mean_deg, significant}}}}}],
//              recommendation?: {bending, torsion, target}}
// Signs (CONVENTIONS.md): plantarflexion +, eversion +, abduction +; degrees.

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
const DEFAULT_PHASES = { P1: [0, 16], P2: [16, 42], P3: [42, 66], P4: [66, 100] };

const label = (list, key) => (list.find(([k]) => k === key) || [key, key])[1];
const planeSign = (key) => (PLANES.find(([k]) => k === key) || [])[2] || "";

/** GET a documented-but-optional result; null when the trial has none yet. */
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

/** The server's kinematics result keeps per-frame angles at the top and the
 * 101-point curves under `outcomes`; the charts draw the 101-point curves. */
function stanceCurves(k) {
  if (k && k.outcomes && k.outcomes.joint_angles_deg) {
    return { ...k, joint_angles_deg: k.outcomes.joint_angles_deg, phases: k.outcomes.phases || k.phases };
  }
  return k;
}

function values(x) {
  if (Array.isArray(x)) return { mean: x.map(Number) };
  if (x && Array.isArray(x.mean)) return { mean: x.mean.map(Number), sd: Array.isArray(x.sd) ? x.sd.map(Number) : undefined };
  return null;
}

/** A `.mot` (OpenSim motion) text of the joint angles over % stance. */
function motText(k) {
  const cols = [];
  for (const [joint, planes] of Object.entries(k.joint_angles_deg || {})) {
    for (const [plane, v] of Object.entries(planes)) {
      const s = values(v);
      if (s) cols.push([`${joint}_${plane}`, s.mean]);
    }
  }
  const n = cols.length ? cols[0][1].length : 0;
  const lines = ["podokin_kinematics", "version=1", `nRows=${n}`, `nColumns=${cols.length + 1}`, "inDegrees=yes", "endheader",
    ["percent_stance", ...cols.map(([c]) => c)].join("\t")];
  for (let i = 0; i < n; i++) lines.push([((100 * i) / Math.max(1, n - 1)).toFixed(2), ...cols.map(([, v]) => (Number.isFinite(v[i]) ? v[i].toFixed(4) : "nan"))].join("\t"));
  return lines.join("\n") + "\n";
}

function downloadText(h, name, type, text) {
  const url = URL.createObjectURL(new Blob([text], { type }));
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

export async function renderKinematics(box, trial, deps) {
  const { h } = deps;
  const r = await optional(deps, `/v1/trials/${encodeURIComponent(trial.id)}/kinematics`);
  if (!r.value) {
    box.append(unavailable(deps, "Kinematics", r.why));
    return;
  }
  const k = stanceCurves(r.value);
  const phases = k.phases || DEFAULT_PHASES;
  // Several trials of the same side and condition: mean ± SD band.
  let peers = [];
  try {
    const p = await deps.api(`/v1/patients/${encodeURIComponent(trial.patient_id)}`);
    const others = p.trials.filter((t) => t.id !== trial.id && t.side === trial.side && t.condition === trial.condition);
    for (const t of others.slice(0, 20)) {
      const o = await optional(deps, `/v1/trials/${encodeURIComponent(t.id)}/kinematics`);
      if (o.value) peers.push(stanceCurves(o.value));
    }
  } catch {
    peers = [];
  }
  const charts = h("div", { class: "charts", id: "kinematics-charts" });
  for (const [joint, planes] of Object.entries(k.joint_angles_deg || {})) {
    for (const [plane, v] of Object.entries(planes)) {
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
  }
  box.append(h("p", { class: "muted" }, `Joint angles over stance in degrees; dashed lines mark the phases ${Object.entries(phases).map(([n, [a, b]]) => `${n} ${a}–${b} %`).join(", ")}.${peers.length ? " The band is the mean ± SD over this patient's trials of the same side and condition; the dashed orange line is this trial." : ""}`), charts);
  if (k.marker_residuals_mm && typeof k.marker_residuals_mm === "object") {
    box.append(h("h3", {}, "Marker residuals"), h("div", { class: "table-wrap" }, h("table", {},
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Marker"), h("th", { scope: "col", class: "num" }, "RMS residual, mm"))),
      h("tbody", {}, Object.entries(k.marker_residuals_mm).map(([m, v]) => h("tr", {}, h("td", {}, m), h("td", { class: "num" }, Number(v).toFixed(2))))))));
  }
  box.append(h("div", { class: "actions" },
    h("button", { type: "button", class: "secondary", onclick: () => downloadText(h, `trial-${trial.id}-kinematics.json`, "application/json", JSON.stringify(k, null, 2)) }, "Download kinematics (JSON)"),
    h("button", { type: "button", class: "secondary", onclick: () => downloadText(h, `trial-${trial.id}-kinematics.mot`, "text/plain", motText(k)) }, "Download kinematics (.mot)")));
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

export async function renderInsoles(box, trial, deps) {
  const { h } = deps;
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
  const barefoot = withCurves.length ? (await optional(deps, `/v1/trials/${encodeURIComponent(trial.id)}/kinematics`)).value : null;
  const drawCurves = () => {
    if (!withCurves.length) {
      curveBox.replaceChildren(h("p", { class: "muted" }, "This prediction holds no joint-angle curves per insole."));
      return;
    }
    const ins = withCurves[Number(curveSel.value) || 0];
    const joint = jointSel.value, plane = planeSel.value;
    const series = [];
    const bare = values(barefoot?.joint_angles_deg?.[joint]?.[plane]);
    if (bare) series.push({ label: "barefoot", values: bare.mean });
    const pred = values(ins.joint_angles_deg?.[joint]?.[plane]);
    if (pred) series.push({ label: `insole k_B ${ins.bending}, k_T ${ins.torsion}`, values: pred.mean, cls: "alt" });
    curveBox.replaceChildren(series.length
      ? h("figure", {}, lineChart({ title: `${label(JOINTS, joint)}, ${plane} (${planeSign(plane)})`, series, phases: r.value.phases || DEFAULT_PHASES, yLabel: "angle, °" }),
          h("figcaption", { class: "muted" }, `Blue: barefoot (this trial); orange, dashed: predicted with the insole k_B ${ins.bending}, k_T ${ins.torsion}.`))
      : h("p", { class: "muted" }, "No curve for this joint and plane."));
  };
  curveSel.addEventListener("change", drawCurves);
  jointSel.addEventListener("change", draw);
  planeSel.addEventListener("change", draw);
  box.append(
    h("div", { class: "row" },
      h("div", { class: "field" }, h("label", { for: "insole-joint" }, "Joint"), jointSel),
      h("div", { class: "field" }, h("label", { for: "insole-plane" }, "Plane"), planeSel)),
    h("p", { class: "muted" }, "Mean difference from barefoot per phase over bending (k_B) and torsional (k_T) stiffness; a struck-through cell is not significant."),
    heading, maps, legendBox,
    withCurves.length ? h("div", { class: "field" }, h("label", { for: "insole-curve" }, "Insole for the curves"), curveSel) : null,
    curveBox);
  const rec = r.value.recommendation;
  if (rec) box.append(h("p", { class: "panel", id: "recommendation" }, `Recommended insole: k_B ${rec.bending}, k_T ${rec.torsion}${rec.target ? ` (target: ${typeof rec.target === "string" ? rec.target : JSON.stringify(rec.target)})` : ""}.`));
  draw();
}
