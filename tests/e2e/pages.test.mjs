// End-to-end tests of the clinician pages (static/) in headless Chromium,
// driven by playwright-core against a running `podokin serve`.
//
// Environment: PODOKIN_BASE (http://127.0.0.1:PORT), PODOKIN_KEY (a clinic
// admin key), PODOKIN_ARTIFACTS (screenshot folder, default
// tests/artifacts), PODOKIN_SHARED_DATA (default ../../../shared/data).
// Run through tests/e2e/run.sh, which builds and starts the server.

import { chromium } from "playwright-core";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";
import { syntheticStep, truncatedStep, unloadedStep } from "./apd.mjs";

const here = path.dirname(fileURLToPath(import.meta.url));
const BASE = process.env.PODOKIN_BASE || "http://127.0.0.1:8080";
const KEY = process.env.PODOKIN_KEY;
const ART = process.env.PODOKIN_ARTIFACTS || path.join(here, "..", "artifacts");
const SHARED = process.env.PODOKIN_SHARED_DATA || path.join(here, "..", "..", "..", "shared", "data");
const STEP_MS = 20_000;

if (!KEY) {
  console.error("PODOKIN_KEY is not set");
  process.exit(2);
}
fs.mkdirSync(ART, { recursive: true });

const results = [];
function assert(cond, msg) {
  if (!cond) throw new Error(`assertion failed: ${msg}`);
}

async function step(name, fn) {
  const t0 = Date.now();
  let timer;
  try {
    await Promise.race([fn(), new Promise((_, rej) => (timer = setTimeout(() => rej(new Error(`timed out after ${STEP_MS} ms`)), STEP_MS)))]);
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

await step("kinematics and insole views draw the documented shapes (endpoints mocked in the browser)", async () => {
  // These endpoints do not exist on the server yet; the browser answers them
  // with the documented shapes so the drawing code is checked now.
  const curve = (a, f) => Array.from({ length: 101 }, (_, i) => a * Math.sin((Math.PI * f * i) / 100));
  const joints = ["tibia_calcaneus", "calcaneus_midfoot", "midfoot_forefoot"];
  const planes = ["sagittal", "coronal", "transverse"];
  const kin = { joint_angles_deg: {}, phases: { P1: [0, 16], P2: [16, 42], P3: [42, 66], P4: [66, 100] }, marker_residuals_mm: { LMAL: 1.2, MH1: 2.1 } };
  joints.forEach((j, a) => { kin.joint_angles_deg[j] = {}; planes.forEach((p, b) => (kin.joint_angles_deg[j][p] = curve(5 + a * 3 + b, 1 + b / 2))); });
  const insoles = [];
  for (const bending of [0.5, 1, 2, 4]) for (const torsion of [0.25, 0.5, 1]) {
    const differences = {};
    joints.forEach((j) => { differences[j] = {}; planes.forEach((p) => { differences[j][p] = { P1: bending - 2, P2: torsion - 0.5, P3: { mean_deg: bending * torsion - 1, significant: bending > 1 }, P4: -bending / 2 }; }); });
    const ins = { bending, torsion, differences };
    if (bending === 2 && torsion === 0.5) {
      ins.joint_angles_deg = {};
      joints.forEach((j) => { ins.joint_angles_deg[j] = {}; planes.forEach((p) => (ins.joint_angles_deg[j][p] = kin.joint_angles_deg[j][p].map((v) => v * 0.8 - 1))); });
    }
    insoles.push(ins);
  }
  // The patient has two right-foot barefoot trials (this one and the failed
  // one): the other answers a shifted curve, so the view draws mean +- SD.
  const trialId = trialUrl.split("/").pop();
  const shifted = JSON.parse(JSON.stringify(kin));
  for (const j of joints) for (const p of planes) shifted.joint_angles_deg[j][p] = shifted.joint_angles_deg[j][p].map((v) => v * 1.3 + 1);
  await page.route("**/v1/trials/*/kinematics", (r) => r.fulfill({ status: 200, contentType: "application/json", body: JSON.stringify(r.request().url().includes(trialId) ? kin : shifted) }));
  await page.route("**/v1/trials/*/insole-predictions", (r) => r.fulfill({ status: 200, contentType: "application/json", body: JSON.stringify({ insoles, recommendation: { bending: 2, torsion: 0.5, target: "less midfoot eversion in P3" } }) }));
  await page.goto(trialUrl);
  await page.reload();
  await page.locator("#kinematics-charts svg.chart").first().waitFor();
  assert((await page.locator("#kinematics-charts svg.chart").count()) === 9, "nine joint-angle charts");
  assert((await page.locator("#kinematics-charts svg.chart").first().locator(".phase-line").count()) === 4, "phase boundaries");
  assert((await page.locator("#kinematics-charts path.series").count()) === 18, "mean and this trial's curve in each chart");
  assert((await page.locator("#kinematics-charts path.band").count()) === 9, "a mean +- SD band in each chart");
  await page.locator("#insole-maps svg.sweep").first().waitFor();
  assert((await page.locator("#insole-maps svg.sweep").count()) === 4, "four phase heat maps");
  assert((await page.locator("#insole-maps svg.sweep").first().locator("rect.sweep-cell").count()) === 12, "4 x 3 cells");
  assert((await page.locator("#insole-maps .ns-mark").count()) === 6, "non-significant cells marked");
  await page.getByLabel("Plane").selectOption("coronal");
  await page.locator("#insole-heading").filter({ hasText: "coronal" }).waitFor();
  await page.locator("#recommendation").filter({ hasText: "k_B 2" }).waitFor();
  assert((await page.locator("#insole-curves svg.chart path.series").count()) === 2, "insole and barefoot curves");
  assert((await page.locator("#insole-maps text.cell-value").count()) === 48, "cell values printed");
  await page.locator("#kinematics").screenshot({ path: path.join(ART, "05-kinematics-mocked.png") });
  await page.locator("#insoles").screenshot({ path: path.join(ART, "06-insoles-mocked.png") });
  await page.unroute("**/v1/trials/*/kinematics");
  await page.unroute("**/v1/trials/*/insole-predictions");
});

await step("tablet layout (768x1024): no horizontal overflow on each page", async () => {
  await page.setViewportSize({ width: 768, height: 1024 });
  for (const [url, name] of [[`${BASE}/#/patients`, "patients"], [patientUrl, "patient"], [patientUrl + "/upload", "upload"], [trialUrl, "trial"], [patientUrl + "/report", "report"]]) {
    await page.goto(url);
    await page.locator("h1").first().waitFor();
    if (name === "trial") await page.locator("#peak-map canvas").waitFor();
    if (name === "report") await page.locator("#report .gridmap").first().waitFor();
    await noHorizontalOverflow(`${name} 768x1024`);
    if (name === "upload" || name === "report") await shot(`07-${name}-768x1024`);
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
