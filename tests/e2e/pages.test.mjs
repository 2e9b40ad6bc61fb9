// End-to-end tests of the clinician pages (static/) in headless Chromium,
// driven by playwright-core against a running `podokin serve`.
//
// Environment: PODOKIN_BASE (http://127.0.0.1:PORT), PODOKIN_KEY (a clinic
// admin key), PODOKIN_ARTIFACTS (screenshot folder, default
// tests/artifacts), PODOKIN_SHARED_DATA (default tests/data).
// Run through tests/e2e/run.sh, which builds and starts the server.

import { chromium } from "playwright-core";
import { execFileSync } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";
import { syntheticStep, truncatedStep, unloadedStep } from "./apd.mjs";

const here = path.dirname(fileURLToPath(import.meta.url));
const BASE = process.env.PODOKIN_BASE || "http://127.0.0.1:8080";
const KEY = process.env.PODOKIN_KEY;
const ART = process.env.PODOKIN_ARTIFACTS || path.join(here, "..", "artifacts");
const SHARED = process.env.PODOKIN_SHARED_DATA || path.join(here, "..", "data");
const STEP_MS = 20_000;
// Synthetic trials with pressure, markers and GRF written by `podokin synth`
// (run.sh): SYNTH/trial_000, SYNTH/trial_001, one subject, right foot.
const SYNTH = process.env.PODOKIN_SYNTH;
// The estimate of one trial takes ~10 s in the release build run.sh serves
// (tens of seconds in a debug build).
const ESTIMATE_MS = Number(process.env.PODOKIN_ESTIMATE_MS || 300_000);

if (!KEY) {
  console.error("PODOKIN_KEY is not set");
  process.exit(2);
}
if (!SYNTH || !fs.existsSync(path.join(SYNTH, "trial_001", "markers.trc"))) {
  console.error("PODOKIN_SYNTH is not a `podokin synth --trials 2` directory");
  process.exit(2);
}
fs.mkdirSync(ART, { recursive: true });

const results = [];
function assert(cond, msg) {
  if (!cond) throw new Error(`assertion failed: ${msg}`);
}

async function step(name, fn, ms = STEP_MS) {
  const t0 = Date.now();
  let timer;
  try {
    await Promise.race([fn(), new Promise((_, rej) => (timer = setTimeout(() => rej(new Error(`timed out after ${ms} ms`)), ms)))]);
    results.push([name, true]);
    console.log(`ok   ${name} (${Date.now() - t0} ms)`);
  } catch (e) {
    results.push([name, false]);
    console.log(`FAIL ${name}: ${e.stack || e}`);
  } finally {
    clearTimeout(timer);
  }
}

const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), "podokin-e2e-chromium-"));
const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync"],
  viewport: { width: 1280, height: 800 },
  timeout: 30_000,
});
context.setDefaultTimeout(10_000);
const page = context.pages()[0] || (await context.newPage());
const consoleErrors = [];
page.on("pageerror", (e) => consoleErrors.push(String(e)));
page.on("console", (m) => {
  // Failed API answers (401, 404, 409, 422) are expected in these tests; the
  // pages show them. Anything else logged as an error is a failure.
  if (m.type() === "error" && !/^Failed to load resource: the server responded with a status of 4\d\d/.test(m.text())) consoleErrors.push(m.text());
});
const shot = (name) => page.screenshot({ path: path.join(ART, `${name}.png`), fullPage: true });

/** Non-background pixels of a canvas (unloaded cells are rgb(236,236,240)). */
async function drawnPixels(selector) {
  return page.$eval(selector, (c) => {
    const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (d[i + 3] > 0 && !(d[i] === 236 && d[i + 1] === 236 && d[i + 2] === 240)) n++;
    }
    return { n, total: d.length / 4 };
  });
}

async function noHorizontalOverflow(label) {
  const { sw, cw } = await page.evaluate(() => ({ sw: document.documentElement.scrollWidth, cw: document.documentElement.clientWidth }));
  assert(sw <= cw, `${label}: horizontal overflow (scrollWidth ${sw} > clientWidth ${cw})`);
}

const ref = `E2E-${Date.now().toString(36)}`;
let patientUrl = null;
let trialUrl = null;
let asfTrialUrl = null;

await step("sign-in refuses a wrong key and accepts the clinic key", async () => {
  await page.goto(`${BASE}/`);
  await page.waitForURL(/#\/signin$/);
  await page.getByLabel("Clinic API key").fill("pdk_wrong");
  await page.getByRole("button", { name: "Sign in" }).click();
  await page.locator("#api-key-error").filter({ hasText: "not accepted" }).waitFor();
  assert((await page.getAttribute("#api-key", "aria-invalid")) === "true", "key field marked invalid");
  await page.getByLabel("Clinic API key").fill(KEY);
  await page.keyboard.press("Enter");
  await page.waitForURL(/#\/patients$/);
  await page.getByRole("heading", { name: "Patients", level: 1 }).waitFor();
  const stored = await page.evaluate(() => ({ s: sessionStorage.getItem("podokin.apiKey"), l: Object.keys(localStorage).length }));
  assert(stored.s === KEY && stored.l === 0, "key in sessionStorage only");
  await shot("01-patients-empty");
});

await step("create a patient; a bad field shows the server's message at the field", async () => {
  await page.getByLabel("Pseudonym (external reference)").fill(ref);
  await page.getByLabel("Body mass, kg").fill("900");
  await page.getByRole("button", { name: "Create patient" }).click();
  const err = page.locator("#body_mass_kg-error");
  await err.filter({ hasText: "body mass" }).waitFor();
  assert((await page.getAttribute("#body_mass_kg", "aria-invalid")) === "true", "mass marked invalid");
  await page.getByLabel("Body mass, kg").fill("71.5");
  await page.getByLabel("Height, m (optional)").fill("1.74");
  await page.getByRole("button", { name: "Create patient" }).click();
  await page.waitForURL(/#\/patients\/[^/]+$/);
  await page.getByRole("heading", { name: `Patient ${ref}` }).waitFor();
  patientUrl = page.url();
});

await step("a truncated pressure file shows the server's message next to the pressure field", async () => {
  await page.getByRole("link", { name: "Upload a trial" }).click();
  await page.waitForURL(/\/upload$/);
  await page.setInputFiles("#file-pressure", { name: "truncated.apd", mimeType: "application/octet-stream", buffer: Buffer.from(truncatedStep()) });
  await page.getByLabel("Right").check();
  await page.getByRole("button", { name: "Upload trial" }).click();
  const err = page.locator('.drop[data-part="pressure"] #file-pressure-error');
  await err.filter({ hasText: "could not be read" }).waitFor();
  const text = await err.textContent();
  assert(/line \d+/.test(text), `message names the line: ${text}`);
  assert((await page.getAttribute("#file-pressure", "aria-invalid")) === "true", "pressure input marked invalid");
  assert((await page.locator("#form-error").textContent()) === "", "the message is at the field, not the form");
  assert(/\/upload$/.test(page.url()), "stays on the form");
  await shot("02-upload-error");
});

await step("a metadata field the server refuses is shown at that field", async () => {
  await page.goto(patientUrl + "/upload");
  await page.setInputFiles("#file-pressure", { name: "step.apd", mimeType: "application/octet-stream", buffer: Buffer.from(syntheticStep()) });
  await page.getByLabel("Left").check();
  // Past the input's maxlength, as a pasted label could be: the server decides.
  await page.$eval("#condition", (el) => { el.removeAttribute("maxlength"); el.value = "x".repeat(101); });
  await page.getByRole("button", { name: "Upload trial" }).click();
  await page.locator("#condition-error").filter({ hasText: "metadata.condition" }).waitFor();
  assert((await page.getAttribute("#condition", "aria-invalid")) === "true", "condition marked invalid");
  assert((await page.locator("#file-pressure-error").textContent()) === "", "not at the pressure field");
});

await step("drag and drop a synthetic footscan file, upload it and watch its job finish", async () => {
  await page.goto(patientUrl.replace(/$/, "/upload"));
  await page.locator("#file-pressure").waitFor();
  // Drop: a DataTransfer built in the page, as a desktop drag delivers it.
  const text = syntheticStep();
  const dt = await page.evaluateHandle((t) => {
    const d = new DataTransfer();
    d.items.add(new File([t], "step_R1.apd", { type: "application/octet-stream" }));
    return d;
  }, text);
  await page.dispatchEvent('.drop[data-part="pressure"]', "dragover", { dataTransfer: dt });
  await page.dispatchEvent('.drop[data-part="pressure"]', "drop", { dataTransfer: dt });
  await page.locator("#file-pressure-name").filter({ hasText: "step_R1.apd" }).waitFor();
  await page.getByLabel("Right").check();
  await page.getByLabel("Condition").fill("barefoot");
  await page.getByLabel("Marker set").selectOption("none");
  await page.getByRole("button", { name: "Upload trial" }).click();
  await page.waitForURL(/#\/trials\/[^/]+$/);
  trialUrl = page.url();
  const job = page.locator(".job").first();
  await job.waitFor();
  await page.waitForFunction(() => document.querySelector(".job")?.dataset.state === "succeeded", null, { timeout: 15_000 });
  assert(/Finished/.test(await job.locator(".job-text").textContent()), "finished text");
});

await step("the trial view draws the pressure playback, the COP path and the peak map with ten numbered zones", async () => {
  await page.locator("#playback-map canvas").waitFor();
  await page.locator("#peak-map canvas").waitFor();
  const play = await drawnPixels("#playback-map canvas");
  const peak = await drawnPixels("#peak-map canvas");
  assert(play.n > 0.03 * play.total, `playback canvas drawn (${play.n}/${play.total})`);
  assert(peak.n > 0.15 * peak.total, `peak canvas drawn (${peak.n}/${peak.total})`);
  const labels = await page.$$eval("#peak-map .zone-label text", (ts) => ts.map((t) => Number(t.textContent)).sort((a, b) => a - b));
  assert(JSON.stringify(labels) === JSON.stringify([1, 2, 3, 4, 5, 6, 7, 8, 9, 10]), `ten zone labels: ${labels}`);
  assert((await page.locator("#peak-map .zones path.line").count()) === 1, "zone outlines drawn");
  assert((await page.locator("#playback-map .cop path.line").count()) === 1, "COP path drawn");
  assert((await page.locator("#playback-map .regions path.line").count()) === 1, "region outlines drawn");
  assert((await page.locator("table.zones tbody tr").count()) === 10, "ten zone rows");
  assert(/^0\.\d{3}$/.test((await page.locator("#arch-index").textContent()).trim()), "arch index shown");
  assert(/high arch|normal|flat/.test(await page.locator("#foot-type").textContent()), "foot type shown");
  await page.getByText("Pressure, kPa").first().waitFor();
  // Keyboard playback: the slider moves the frame and redraws.
  const before = await page.locator("#stance-readout").textContent();
  const firstPixels = play.n;
  await page.focus("#stance-frame");
  for (let i = 0; i < 30; i++) await page.keyboard.press("ArrowRight");
  const after = await page.locator("#stance-readout").textContent();
  assert(before !== after && /% stance/.test(after), `readout moves: ${before} -> ${after}`);
  const later = await drawnPixels("#playback-map canvas");
  assert(later.n !== firstPixels, "the frame redrew");
  await page.getByRole("button", { name: "Play" }).click();
  await page.waitForTimeout(400);
  await page.getByRole("button", { name: "Pause" }).click();
  // Optional endpoints that this server does not have yet.
  await page.locator('[data-unavailable="Kinematics"]').filter({ hasText: "not available yet for this trial" }).waitFor();
  await page.locator('[data-unavailable="Insole predictions"]').filter({ hasText: "not available yet for this trial" }).waitFor();
  await shot("03-trial-1280x800");
  await noHorizontalOverflow("trial 1280x800");
});

await step("a real Tekscan ASF recording (FrasP01L.asf) uploads and is drawn", async () => {
  const file = path.join(SHARED, "tekscan-asf", "FrasP01L.asf");
  await page.goto(patientUrl + "/upload");
  await page.setInputFiles("#file-pressure", file);
  await page.getByLabel("Left").check();
  await page.getByLabel("Condition").fill("shoe");
  await page.getByRole("button", { name: "Upload trial" }).click();
  await page.waitForURL(/#\/trials\/[^/]+$/);
  asfTrialUrl = page.url();
  await page.waitForFunction(() => document.querySelector(".job")?.dataset.state === "succeeded", null, { timeout: 15_000 });
  await page.locator("#peak-map canvas").waitFor();
  const peak = await drawnPixels("#peak-map canvas");
  assert(peak.n > 0.2 * peak.total, `ASF peak canvas drawn (${peak.n}/${peak.total})`);
  assert((await page.locator("#peak-map .zone-label").count()) >= 8, "zone labels on the ASF map");
  await shot("04-trial-asf");
});

await step("a trial whose analysis fails shows the job's failure message", async () => {
  await page.goto(patientUrl + "/upload");
  await page.setInputFiles("#file-pressure", { name: "unloaded.apd", mimeType: "application/octet-stream", buffer: Buffer.from(unloadedStep()) });
  await page.getByLabel("Right").check();
  await page.getByRole("button", { name: "Upload trial" }).click();
  await page.waitForURL(/#\/trials\/[^/]+$/);
  await page.waitForFunction(() => document.querySelector(".job")?.dataset.state === "failed", null, { timeout: 15_000 });
  const text = await page.locator(".job .job-text").textContent();
  assert(/^Failed: .*no stance/.test(text), `failure message shown: ${text}`);
  await page.locator("#pressure .unavailable").filter({ hasText: "No pressure analysis" }).waitFor();
  await shot("10-job-failed");
});

await step("job progress shows queue position, then running percentage (job answers mocked in the browser)", async () => {
  // With idle workers a real job finishes before the first poll, so the
  // browser answers GET /v1/jobs/{id} with queued -> running -> succeeded.
  const trialId = trialUrl.split("/").pop();
  const real = await page.evaluate(async ([id, key]) => (await fetch(`/v1/trials/${id}`, { headers: { Authorization: `Bearer ${key}` } })).json(), [trialId, KEY]);
  const job = real.jobs[0];
  const states = [
    { ...job, state: "queued", progress: 0, queue_position: 2, started_ms: null, finished_ms: null },
    { ...job, state: "queued", progress: 0, queue_position: 0, started_ms: null, finished_ms: null },
    { ...job, state: "running", progress: 0.4, queue_position: null, finished_ms: null },
    { ...job, state: "running", progress: 0.8, queue_position: null, finished_ms: null },
    job,
  ];
  let n = 0;
  await page.route(`**/v1/trials/${trialId}`, (r) => r.fulfill({ status: 200, contentType: "application/json", body: JSON.stringify({ ...real, jobs: [states[0]] }) }));
  await page.route("**/v1/jobs/*", (r) => r.fulfill({ status: 200, contentType: "application/json", body: JSON.stringify(states[Math.min(++n, states.length - 1)]) }));
  const seen = [];
  await page.exposeFunction("podokinSeen", (t) => seen.push(t));
  await page.goto(trialUrl);
  await page.evaluate(() => {
    const watch = () => {
      const el = document.querySelector(".job .job-text");
      if (!el) return setTimeout(watch, 20);
      window.podokinSeen(el.textContent);
      new MutationObserver(() => window.podokinSeen(el.textContent)).observe(el, { childList: true, characterData: true, subtree: true });
    };
    watch();
  });
  await page.waitForFunction(() => document.querySelector(".job")?.dataset.state === "succeeded", null, { timeout: 15_000 });
  await page.unroute(`**/v1/trials/${trialId}`);
  await page.unroute("**/v1/jobs/*");
  const all = seen.join(" | ");
  assert(/Queued: 2 jobs ahead/.test(all), `queue position shown: ${all}`);
  assert(/Queued: next in line/.test(all), `next in line shown: ${all}`);
  assert(/Running: 40 %/.test(all) && /Running: 80 %/.test(all), `percentages shown: ${all}`);
  assert(/Finished/.test(all), `finish shown: ${all}`);
  await page.locator("#peak-map canvas").waitFor();
});

let kinPatientUrl = null;
const kinTrialUrls = [];

/** Upload SYNTH/<dir> (pressure, markers, GRF; its metadata's side; marker set pige) through the form. */
async function uploadSynthetic(dir) {
  const meta = JSON.parse(fs.readFileSync(path.join(SYNTH, dir, "metadata.json"), "utf8"));
  await page.goto(kinPatientUrl + "/upload");
  await page.locator("#file-pressure").waitFor();
  await page.setInputFiles("#file-pressure", path.join(SYNTH, dir, "pressure.apd"));
  await page.setInputFiles("#file-markers", path.join(SYNTH, dir, "markers.trc"));
  await page.setInputFiles("#file-grf", path.join(SYNTH, dir, "grf.mot"));
  await page.getByLabel(meta.side === "L" ? "Left" : "Right").check();
  await page.getByLabel("Condition").fill(meta.condition);
  await page.getByLabel("Marker set").selectOption(meta.marker_set);
  await page.getByRole("button", { name: "Upload trial" }).click();
  await page.waitForURL(/#\/trials\/[^/]+$/);
  kinTrialUrls.push(page.url());
  // The ingest, then the estimate it queues, shown as a second job panel.
  await page.waitForFunction(() => document.querySelector(".job")?.dataset.state === "succeeded", null, { timeout: 20_000 });
  await page.locator('.job:has(h3:text-is("Job estimate"))').waitFor({ timeout: 10_000 });
}


await step("two synthetic trials with pressure, markers and GRF upload through the form; the ingest and estimate jobs finish", async () => {
  const truth = JSON.parse(fs.readFileSync(path.join(SYNTH, "trial_000", "truth.json"), "utf8"));
  await page.goto(`${BASE}/#/patients`);
  await page.getByLabel("Pseudonym (external reference)").fill(`${ref}-K`);
  await page.getByLabel("Body mass, kg").fill(String(truth.options.subject.body_mass_kg.toFixed(1)));
  await page.getByRole("button", { name: "Create patient" }).click();
  await page.waitForURL(/#\/patients\/[^/]+$/);
  kinPatientUrl = page.url();
  // Both estimates run at once on the server's two workers.
  await uploadSynthetic("trial_000");
  await uploadSynthetic("trial_001");
  // The second trial's view: the estimate job's live state, then its end.
  const seen = new Set();
  const percents = new Set();
  // polls that showed the running state without its percentage
  const runningWithoutPercent = [];
  const t0 = Date.now();
  let state;
  while (Date.now() - t0 < ESTIMATE_MS - 20_000) {
    // the panel's state and text read together, so they belong to one update
    const panel = await page.evaluate(() => {
      const job = [...document.querySelectorAll(".job")].find((e) => e.querySelector("h3")?.textContent === "Job estimate");
      return { state: job?.dataset.state, text: job?.querySelector(".job-text")?.textContent || "" };
    });
    const text = panel.text;
    const pct = text.match(/^Running: (\d+) %/);
    if (pct) percents.add(Number(pct[1]));
    seen.add(text.replace(/\d+ %/, "N %").replace(/about \d+ s/, "about N s"));
    state = panel.state;
    if (state === "running" && !pct) runningWithoutPercent.push(text);
    if (state === "running" && !seen.has("shot")) {
      seen.add("shot");
      await page.locator("#jobs-h").locator("..").screenshot({ path: path.join(ART, "05-estimate-running.png") });
    }
    if (state && !["queued", "running"].includes(state)) break;
    if (!seen.has("pending")) {
      await page.locator('#kinematics [data-pending="Kinematics"]').waitFor({ timeout: 5_000 });
      seen.add("pending");
    }
    await page.waitForTimeout(150);
  }
  assert(state === "succeeded", `estimate job ended ${state}: ${[...seen].join(" | ")}`);
  // Whenever the page showed the real job running, it showed its
  // percentage. Whether a poll catches it running at all depends on the
  // machine: in the release build an estimate takes 0.2-1 s, less than the
  // page's 600 ms poll interval can be sure to see, so that is not asserted
  // here (a timed check); the percentage display is checked with mocked job
  // answers above and the live, rising percentage on the longer predict job
  // below.
  assert(runningWithoutPercent.length === 0, `running without a percentage: ${runningWithoutPercent.join(" | ")}`);
  if (percents.size === 0) console.log(`     (the estimate finished between two polls: ${[...seen].join(" | ")})`);
  // The charts replace the pending note without a reload.
  await page.locator("#kinematics-charts svg.chart").first().waitFor({ timeout: 20_000 });
  // The first trial's estimate has finished too (it started first).
  await page.goto(kinTrialUrls[0]);
  await page.waitForFunction(() => [...document.querySelectorAll(".job")].some((e) => e.querySelector("h3")?.textContent === "Job estimate" && e.dataset.state === "succeeded"), null, { timeout: 60_000 });
}, ESTIMATE_MS);

await step("the trial view draws the real kinematics: joint-angle charts with phases, mean +- SD over the two trials, marker residuals, ligament elongation", async () => {
  const trialId = kinTrialUrls[1].split("/").pop();
  const real = await page.evaluate(async ([id, key]) => (await fetch(`/v1/trials/${id}/kinematics`, { headers: { Authorization: `Bearer ${key}` } })).json(), [trialId, KEY]);
  const curves = real.outcomes.joint_angles_deg;
  const pairs = Object.values(curves).reduce((n, planes) => n + Object.keys(planes).length, 0);
  assert(pairs === 9, `the server's result has 3 joints x 3 planes (${pairs})`);
  await page.goto(kinTrialUrls[1]);
  await page.locator("#kinematics-charts svg.chart").first().waitFor({ timeout: 20_000 });
  const charts = page.locator("#kinematics-charts svg.chart");
  assert((await charts.count()) === pairs, "one chart per joint and plane");
  const titles = await charts.evaluateAll((cs) => cs.map((c) => c.getAttribute("aria-label")));
  assert(/^Tibia–calcaneus, sagittal \(plantarflexion \+\)$/.test(titles[0]) && /^Midfoot–forefoot, transverse/.test(titles[8]), `charts in joint and plane order: ${titles}`);
  const phases = Object.keys(real.outcomes.phases).length;
  assert(phases === 4, `four phases in the result (${phases})`);
  for (let i = 0; i < pairs; i++) assert((await charts.nth(i).locator(".phase-line").count()) === phases, `phase boundaries in chart ${i}`);
  assert((await page.locator("#kinematics-charts .phase-name").first().textContent()) === "P1", "phase names");
  // Two estimated trials of the same side and condition: the mean with its
  // band and this trial's own curve, both on the 101 points of stance.
  assert((await page.locator("#kinematics-charts path.series").count()) === 2 * pairs, "mean and this trial's curve in each chart");
  assert((await page.locator("#kinematics-charts path.band").count()) === pairs, "a mean +- SD band in each chart");
  const points = await page.locator("#kinematics-charts path.series.alt").evaluateAll((ps) => ps.map((p) => p.getAttribute("d").split("L").length));
  assert(points.every((n) => n === 101), `101 points per curve: ${points}`);
  await page.locator("#kinematics-caption").filter({ hasText: "2 estimated trials" }).waitFor();
  // This trial's curve is the server's: its highest point is the sagittal
  // tibia-calcaneus maximum (the y axis runs down the page).
  const own = curves.tibia_calcaneus.sagittal;
  const iMax = own.indexOf(Math.max(...own));
  const iTop = await charts.first().locator("path.series.alt").evaluate((p) => {
    const ys = p.getAttribute("d").slice(1).split("L").map((xy) => Number(xy.split(" ")[1]));
    return ys.indexOf(Math.min(...ys));
  });
  assert(iTop === iMax, `drawn maximum at ${iTop} %, the result's at ${iMax} %`);
  // Marker residuals: one row per measured marker, RMS over the stance frames.
  const markers = Object.keys(real.frames[0].marker_residuals_m);
  const rows = page.locator("#marker-residuals tbody tr");
  assert((await rows.count()) === markers.length && markers.length >= 8, `a row per marker (${markers.length})`);
  const lm = real.frames.map((f) => f.marker_residuals_m.LM).filter(Number.isFinite);
  const lmRms = 1000 * Math.sqrt(lm.reduce((a, d) => a + d * d, 0) / lm.length);
  const lmRow = rows.filter({ has: page.locator("td:first-child", { hasText: /^LM$/ }) });
  assert(Math.abs(Number(await lmRow.locator("td").nth(1).textContent()) - lmRms) < 0.006, `LM RMS ${lmRms.toFixed(2)} mm shown`);
  const rms = await rows.evaluateAll((rs) => rs.map((r) => Number(r.children[1].textContent)));
  assert(rms.every((v) => v > 0 && v < 20), `residuals in mm: ${rms}`);
  // Ligament elongation: a row per ligament of the result, largest first,
  // the first row's value the result's largest peak.
  const ligs = real.ligaments.ligaments;
  const ligRows = page.locator("#ligament-elongation tbody tr");
  assert(ligs.length === 36 && (await ligRows.count()) === ligs.length, `a row per ligament (${ligs.length})`);
  const top = Math.max(...ligs.map((l) => l.peak_pct));
  assert(Math.abs(Number(await ligRows.first().locator("td").nth(2).textContent()) - top) < 0.051, `largest elongation ${top.toFixed(1)} % first`);
  assert((await page.locator("#ligament-elongation tr.flagged").count()) === real.ligaments.flagged.length, "the flagged ligaments marked");
  await page.locator("#kinematics").screenshot({ path: path.join(ART, "05-kinematics.png") });
});

await step("the kinematics downloads (JSON, CSV, .mot) answer 200 and save a file", async () => {
  const links = page.locator("#kinematics-downloads a");
  assert((await links.count()) === 3, "three downloads");
  const hrefs = await links.evaluateAll((as) => as.map((a) => a.getAttribute("href")));
  const got = await page.evaluate(async ([hs, key]) => Promise.all(hs.map(async (h) => {
    const r = await fetch(h, { headers: { Authorization: `Bearer ${key}` } });
    return { h, status: r.status, type: r.headers.get("content-type"), text: await r.text() };
  })), [hrefs, KEY]);
  for (const g of got) assert(g.status === 200 && g.text.length > 100, `${g.h}: ${g.status}`);
  const [json, csv, mot] = got;
  assert(/json/.test(json.type) && JSON.parse(json.text).outcomes, "JSON is the result");
  assert(/text\/csv/.test(csv.type) && csv.text.split("\n").length > 10, "CSV has rows");
  assert(/endheader/.test(mot.text) && /inDegrees=yes/.test(mot.text), ".mot has an OpenSim header");
  // The page's own click saves the file (the key goes in the header).
  for (const [i, ext] of [[1, "csv"], [2, "mot"]]) {
    const [dl] = await Promise.all([page.waitForEvent("download"), links.nth(i).click()]);
    assert(dl.suggestedFilename().endsWith(`-kinematics.${ext}`), `download name ${dl.suggestedFilename()}`);
    const file = path.join(ART, `kinematics.${ext}`);
    await dl.saveAs(file);
    assert(fs.readFileSync(file, "utf8") === (ext === "csv" ? csv.text : mot.text), `the saved ${ext} is the server's`);
  }
});

// Three insoles over two bending x two torsional stiffnesses (N m/rad): a
// 2 x 2 heat map per phase with one empty cell (10:6 not asked), 4 stance
// simulations (barefoot + 3) on the server's two worker threads. Each takes
// seconds in the release build run.sh serves, but minutes on a loaded
// 2-core machine (206 s for 5 simulations in one run), hence the budget.
const SWEEP = [[10, 1], [90, 1], [90, 6]];
const PREDICT_MS = Number(process.env.PODOKIN_PREDICT_MS || 360_000);

await step("insole form on the real estimated trial: a malformed list shows the server's message at the field; 3 insoles run as a real predict job with live progress; the 2 x 2 heat maps and the curves are the server's", async () => {
  const trialId = kinTrialUrls[1].split("/").pop();
  await page.goto(kinTrialUrls[1]);
  await page.locator("#kinematics-charts svg.chart").first().waitFor({ timeout: 20_000 });
  // Nothing requested yet: the form, and "not available yet".
  await page.locator('#insoles [data-unavailable="Insole predictions"]').waitFor();
  const list = page.getByLabel("Insoles: bending:torsion pairs, N m/rad");
  // A negative bending stiffness: the server's 422 names insoles[0].bending;
  // its message is shown at the list field, which is marked invalid.
  const bad = await page.evaluate(async ([id, key]) => {
    const r = await fetch(`/v1/trials/${id}/insole-predictions`, { method: "POST", headers: { Authorization: `Bearer ${key}`, "Content-Type": "application/json" }, body: JSON.stringify({ insoles: [{ bending: -5, torsion: 1 }, { bending: 90, torsion: 6 }] }) });
    return { status: r.status, body: await r.json() };
  }, [trialId, KEY]);
  assert(bad.status === 422 && bad.body.field === "insoles[0].bending" && bad.body.detail, `the server rejects bending -5: ${JSON.stringify(bad)}`);
  await list.fill("-5:1, 90:6");
  await page.getByRole("button", { name: "Request prediction" }).click();
  await page.locator("#insole-list-error").filter({ hasText: bad.body.detail }).waitFor();
  assert(/^Insole 1 \(-5:1\), bending: /.test(await page.locator("#insole-list-error").textContent()), "the error names the insole");
  assert((await list.getAttribute("aria-invalid")) === "true", "the list field is marked invalid");
  assert((await page.locator("#insole-job .job").count()) === 0, "no job for a rejected request");
  // Not two numbers: said at the field before anything is sent.
  await list.fill("10:1, 10");
  await page.getByRole("button", { name: "Request prediction" }).click();
  await page.locator("#insole-list-error").filter({ hasText: 'Insole 2 ("10")' }).waitFor();
  // The real request.
  await list.fill(SWEEP.map(([b, t]) => `${b}:${t}`).join(", "));
  await page.getByLabel("Correction controller").selectOption("passive");
  await page.getByRole("button", { name: "Request prediction" }).click();
  await page.locator("#insole-job .job h3", { hasText: "Job predict" }).waitFor();
  assert((await page.locator("#insole-list-error").textContent()) === "", "the old error is cleared");
  assert(await page.getByRole("button", { name: "Request prediction" }).isDisabled(), "no second request while the job runs");
  const seen = new Set();
  const percents = new Set();
  const t0 = Date.now();
  let state;
  while (Date.now() - t0 < PREDICT_MS - 30_000) {
    state = await page.locator("#insole-job .job").getAttribute("data-state");
    const text = (await page.locator("#insole-job .job-text").textContent()) || "";
    const pct = text.match(/^Running: (\d+) %/);
    if (pct) percents.add(Number(pct[1]));
    seen.add(`${state}: ${text.replace(/[\d.]+/g, "N")}`);
    if (state === "running" && !seen.has("shot")) {
      seen.add("shot");
      await page.locator("#insoles").screenshot({ path: path.join(ART, "06-insoles-running.png") });
    }
    if (state && !["queued", "running"].includes(state)) break;
    await page.waitForTimeout(300);
  }
  assert(state === "succeeded", `predict job ended ${state}: ${[...seen].join(" | ")}`);
  // The live percentage of the real job rises while it runs.
  assert([...percents].some((p) => p > 0 && p < 100) && percents.size >= 2, `rising running percentage shown: ${[...percents].join(", ")} (${[...seen].join(" | ")})`);
  // The heat maps replace the pending note without a reload.
  await page.locator("#insole-maps svg.sweep").first().waitFor({ timeout: 20_000 });
  const real = await page.evaluate(async ([id, key]) => (await fetch(`/v1/trials/${id}/insole-predictions`, { headers: { Authorization: `Bearer ${key}` } })).json(), [trialId, KEY]);
  assert(real.insoles.length === SWEEP.length && real.simulations === SWEEP.length + 1, `the server ran barefoot + ${SWEEP.length} (${real.simulations})`);
  const maps = page.locator("#insole-maps svg.sweep");
  assert((await maps.count()) === 4, "four phase heat maps");
  const bendings = new Set(SWEEP.map(([b]) => b)).size, torsions = new Set(SWEEP.map(([, t]) => t)).size;
  for (let m = 0; m < 4; m++) {
    const drawn = await maps.nth(m).locator("rect.sweep-cell").count(), empty = await maps.nth(m).locator("rect.sweep-missing").count();
    assert(drawn + empty === bendings * torsions && drawn === SWEEP.length, `map ${m}: ${bendings} x ${torsions} cells, ${SWEEP.length} drawn (${drawn} + ${empty} empty)`);
  }
  // Each P1 cell is the server's P1 difference (tibia-calcaneus, sagittal).
  const titles = await maps.first().locator("rect.sweep-cell title").allTextContents();
  for (const [b, t] of SWEEP) {
    const want = real.insoles.find((x) => x.bending === b && x.torsion === t).differences.tibia_calcaneus.sagittal.P1;
    const cell = titles.map((x) => x.match(/^k_B ([\d.]+), k_T ([\d.]+): (-?[\d.]+)/)).find((m) => m && Number(m[1]) === b && Number(m[2]) === t);
    assert(cell && cell[3] === want.toFixed(2), `cell ${b}:${t} shows ${want.toFixed(2)}: ${titles}`);
  }
  assert((await page.locator("#insole-maps text.cell-value").count()) === 4 * SWEEP.length, "cell values printed");
  // The curves: one option per insole; the chosen insole against barefoot, 101 points each.
  const curveSel = page.getByLabel("Insole for the curves");
  assert((await curveSel.locator("option").count()) === SWEEP.length, "an option per insole");
  await curveSel.selectOption({ label: "k_B 90, k_T 6" });
  await page.locator("#insole-curves figcaption").filter({ hasText: "k_B 90, k_T 6" }).waitFor();
  const paths = page.locator("#insole-curves svg.chart path.series");
  assert((await paths.count()) === 2, "insole and barefoot curves");
  const pts = await paths.evaluateAll((ps) => ps.map((p) => p.getAttribute("d").split("L").length));
  assert(pts.every((n) => n === 101), `101 points per curve: ${pts}`);
  // The mechanism of the chosen insole: the server's barefoot deflection and bushing moment per phase.
  await page.locator("#insole-mechanism caption").filter({ hasText: "k_B 90, k_T 6" }).waitFor();
  const chosen = real.insoles.find((x) => x.bending === 90 && x.torsion === 6);
  for (const [row, tree, comp] of [["deflection-bending", chosen.forefoot_to_calcaneus_deflection_deg, "bending"], ["moment-torsion", chosen.bushing_moment_nm, "torsion"]]) {
    for (const ph of ["P1", "P2", "P3", "P4"]) {
      const shown = await page.locator(`#insole-mechanism tr[data-row="${row}"] td[data-phase="${ph}"]`).textContent();
      assert(shown === tree[comp][ph].toFixed(2), `mechanism ${row} ${ph}: ${shown} vs ${tree[comp][ph]}`);
    }
  }
  await page.getByLabel("Plane").selectOption("coronal");
  await page.locator("#insole-heading").filter({ hasText: "coronal" }).waitFor();
  await page.locator("#insoles").screenshot({ path: path.join(ART, "06-insoles.png") });
  // A reload draws the stored prediction straight away.
  await page.reload();
  await page.locator("#insole-maps svg.sweep").first().waitFor({ timeout: 20_000 });
  assert((await page.locator("#insole-maps svg.sweep").first().locator("rect.sweep-cell").count()) === SWEEP.length, "the stored prediction after a reload");
}, PREDICT_MS);

await step("tablet layout (768x1024): no horizontal overflow on each page", async () => {
  await page.setViewportSize({ width: 768, height: 1024 });
  for (const [url, name] of [[`${BASE}/#/patients`, "patients"], [patientUrl, "patient"], [patientUrl + "/upload", "upload"], [trialUrl, "trial"], [patientUrl + "/report", "report"], [kinTrialUrls[1], "kinematics"]]) {
    await page.goto(url);
    await page.locator("h1").first().waitFor();
    if (name === "trial") await page.locator("#peak-map canvas").waitFor();
    if (name === "kinematics") await page.locator("#kinematics-charts svg.chart").first().waitFor();
    if (name === "report") await page.locator("#report .gridmap").first().waitFor();
    await noHorizontalOverflow(`${name} 768x1024`);
    if (name === "upload" || name === "report" || name === "kinematics") await shot(`07-${name}-768x1024`);
  }
  await page.goto(trialUrl);
  await page.locator("#peak-map canvas").waitFor();
  await shot("07-trial-768x1024");
  await page.setViewportSize({ width: 1280, height: 800 });
  for (const [url, name] of [[`${BASE}/#/patients`, "patients"], [patientUrl + "/upload", "upload"], [patientUrl + "/report", "report"]]) {
    await page.goto(url);
    await page.locator("h1").first().waitFor();
    await noHorizontalOverflow(`${name} 1280x800`);
  }
  await page.goto(patientUrl);
  await page.locator("#trials").waitFor();
  await shot("08-patient-1280x800");
});

await step("the printable report fits one A4 page", async () => {
  await page.goto(patientUrl + "/report");
  await page.locator("#report .gridmap").nth(1).waitFor();
  assert((await page.locator("#report .report-trial").count()) === 2, "left and right trial");
  await page.emulateMedia({ media: "print" });
  await shot("09-report-print");
  const pdf = await page.pdf({ format: "A4", printBackground: true });
  fs.writeFileSync(path.join(ART, "report.pdf"), pdf);
  const pages = (pdf.toString("latin1").match(/\/Type\s*\/Page[^s]/g) || []).length;
  assert(pages === 1, `report is one page (got ${pages})`);
  await page.emulateMedia({ media: "screen" });
});

// The server's trial report (GET /v1/trials/{id}/report), opened from the
// trial page, printed at A4: nothing cut off, every section in the PDF's text.
const REPORT_SECTIONS = ["Patient and trial", "Peak pressure and zones", "Vertical force over stance", "Arch index", "Foot kinematics",
  "Insole prediction and recommendation", "Calibration"];
await step("the trial report opens from the trial page and prints to A4 with nothing cut off", async () => {
  await page.goto(kinTrialUrls[1]);
  await page.locator("#open-report").waitFor();
  const [tab] = await Promise.all([context.waitForEvent("page"), page.click("#open-report")]);
  await tab.waitForURL(/^blob:/, { timeout: 20_000 });
  await tab.locator("section#calibration").waitFor();
  const text = await tab.locator("body").innerText();
  for (const s of [...REPORT_SECTIONS, ref, "podokin "]) assert(text.includes(s), `the report shows "${s}"`);
  assert((await tab.locator("section#kinematics .chart svg").count()) === 9, "nine kinematics charts");
  assert(text.includes("mean ± SD over this patient's 2 estimated trials"), "the band over the patient's two trials");
  assert((await tab.locator("section#insoles tbody tr").count()) === SWEEP.length, "one row per predicted insole");
  // A4 less the @page margins (14 mm each side): 182 x 269 mm at 96 px per inch.
  const mm = 96 / 25.4;
  const box = { w: 182 * mm, h: 269 * mm };
  await tab.setViewportSize({ width: Math.floor(box.w), height: Math.floor(box.h) });
  await tab.emulateMedia({ media: "print" });
  const check = await tab.evaluate(({ w, h }) => {
    const out = [];
    for (const el of document.body.querySelectorAll("*")) {
      const r = el.getBoundingClientRect();
      if (r.width === 0 && r.height === 0) continue;
      const name = `${el.tagName.toLowerCase()}${el.id ? "#" + el.id : ""} in ${el.closest("section")?.id || "page"}`;
      if (r.left < -0.5 || r.right > w + 0.5) out.push(`${name} spans x ${r.left.toFixed(1)}..${r.right.toFixed(1)} px`);
      // Blocks that must not break across pages must fit on one.
      if (el.matches("svg, figure, tr, .chart, h1, h2, h3") && r.height > h) out.push(`${name} is ${r.height.toFixed(0)} px tall`);
    }
    return { out, sw: document.documentElement.scrollWidth, cw: document.documentElement.clientWidth };
  }, box);
  assert(check.out.length === 0, `outside the A4 content box: ${check.out.slice(0, 8).join("; ")}`);
  assert(check.sw <= check.cw, `horizontal overflow in print (${check.sw} > ${check.cw})`);
  const pdfPath = path.join(ART, "trial-report.pdf");
  fs.writeFileSync(pdfPath, await tab.pdf({ preferCSSPageSize: true, printBackground: true }));
  const info = execFileSync("pdfinfo", [pdfPath]).toString();
  assert(/Page size:.*\(A4\)/.test(info), `A4 pages: ${info}`);
  const pdfText = execFileSync("pdftotext", ["-layout", pdfPath, "-"]).toString();
  for (const s of [...REPORT_SECTIONS, ref]) assert(pdfText.includes(s), `the PDF's text holds "${s}"`);
  await tab.screenshot({ path: path.join(ART, "10-trial-report-print.png"), fullPage: true });
  await tab.close();
}, 60_000);

await step("keyboard: the skip link and the main controls are reachable with Tab", async () => {
  await page.goto(`${BASE}/#/patients`);
  await page.locator("h1").waitFor();
  // The skip link is the first tab stop: Shift+Tab from the first header link reaches it.
  await page.focus(".brand");
  await page.keyboard.press("Shift+Tab");
  assert(await page.evaluate(() => document.activeElement.classList.contains("skip")), "the skip link is the first tab stop");
  await page.keyboard.press("Enter");
  assert(await page.evaluate(() => document.activeElement.id === "main"), "the skip link moves the focus to the content");
  await page.keyboard.press("Tab");
  const tags = [];
  for (let i = 0; i < 12; i++) {
    tags.push(await page.evaluate(() => `${document.activeElement.tagName}:${document.activeElement.id || document.activeElement.textContent.trim().slice(0, 20)}`));
    await page.keyboard.press("Tab");
  }
  assert(tags.some((t) => t.startsWith("INPUT:external_ref")), `pseudonym field reachable: ${tags}`);
  assert(tags.some((t) => t.startsWith("A:")), "links reachable");
});

await step("no script errors in the pages", async () => {
  assert(consoleErrors.length === 0, `console errors: ${consoleErrors.join(" | ")}`);
});

await context.close();
fs.rmSync(userDataDir, { recursive: true, force: true });
const failed = results.filter(([, ok]) => !ok);
console.log(`\n${results.length - failed.length} passed, ${failed.length} failed; screenshots in ${ART}`);
process.exit(failed.length ? 1 : 0);
