// Drawing by hand: pressure grids on canvas with an SVG overlay (COP path,
// region and zone outlines, zone numbers), SVG line charts, legends.

import { viridis, diverging, rgbCss, gradientCss } from "./colormap.js";

const SVG = "http://www.w3.org/2000/svg";

export function svg(tag, attrs = {}, ...children) {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== undefined && v !== null) el.setAttribute(k, String(v));
  for (const c of children) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

/** The ten zones, in the server's order (pressure::Zone::ALL), numbered 1..10. */
export const ZONES = [
  ["medial_heel", "Medial heel"],
  ["lateral_heel", "Lateral heel"],
  ["midfoot", "Midfoot"],
  ["m1", "1st metatarsal head"],
  ["m2", "2nd metatarsal head"],
  ["m3", "3rd metatarsal head"],
  ["m4", "4th metatarsal head"],
  ["m5", "5th metatarsal head"],
  ["hallux", "Hallux"],
  ["toes2_to5", "Toes 2-5"],
];

export function zoneNumber(name) {
  const i = ZONES.findIndex(([k]) => k === name || k.replace(/_/g, "") === String(name).replace(/_/g, ""));
  return i < 0 ? null : i + 1;
}

export function zoneLabel(name) {
  const n = zoneNumber(name);
  return n ? ZONES[n - 1][1] : String(name);
}

/**
 * A plate-grid heat map: canvas for the cells, SVG on top for outlines and
 * labels. `crop` = [r0, r1, c0, c1] (end-exclusive cell ranges) shows only
 * the part of the plate the foot touched. With `heelAtBottom` the rows are
 * flipped as needed so the heel is at the bottom of the picture (from the
 * footprint's heel-to-toe axis). Cells keep their physical aspect.
 */
export class GridMap {
  constructor({ rows, cols, rowPitch, colPitch, firstCell = [0, 0], maxPa, label, crop, rowsUp = true, maxHeight = 520, maxWidth = 360 }) {
    const [r0, r1, c0, c1] = crop || [0, rows, 0, cols];
    this.fullCols = cols;
    this.r0 = r0;
    this.c0 = c0;
    this.rows = Math.max(1, r1 - r0);
    this.cols = Math.max(1, c1 - c0);
    this.rowPitch = rowPitch;
    this.colPitch = colPitch;
    this.firstCell = firstCell;
    // rowsUp: row index grows up the page; otherwise down the page.
    this.rowsUp = rowsUp;
    this.maxPa = maxPa > 0 ? maxPa : 1;
    const pxPerM = Math.max(1, Math.min(maxHeight / (this.rows * rowPitch), maxWidth / (this.cols * colPitch)));
    this.cw = colPitch * pxPerM;
    this.ch = rowPitch * pxPerM;
    this.width = Math.round(this.cols * this.cw);
    this.height = Math.round(this.rows * this.ch);
    this.el = document.createElement("div");
    this.el.className = "gridmap";
    this.el.style.maxWidth = `${this.width}px`;
    this.canvas = document.createElement("canvas");
    this.canvas.width = this.width;
    this.canvas.height = this.height;
    this.canvas.setAttribute("role", "img");
    this.canvas.setAttribute("aria-label", label || "Pressure map");
    this.overlay = svg("svg", { viewBox: `0 0 ${this.width} ${this.height}`, class: "overlay", "aria-hidden": "true" });
    this.el.append(this.canvas, this.overlay);
    this.cells = document.createElement("canvas");
    this.cells.width = this.cols;
    this.cells.height = this.rows;
  }

  /** Pixel y of a continuous row coordinate (cropped cells, 0..rows). */
  yOf(rowCoord) {
    return (this.rowsUp ? this.rows - rowCoord : rowCoord) * this.ch;
  }

  /** Flat index in the full grid of cropped cell (r, c). */
  index(r, c) {
    return (r + this.r0) * this.fullCols + (c + this.c0);
  }

  /** Draw cell values (Pa, full grid, row-major); zero, negative and NaN are unloaded. */
  draw(valuesPa) {
    const ctx = this.cells.getContext("2d");
    const img = ctx.createImageData(this.cols, this.rows);
    for (let r = 0; r < this.rows; r++) {
      const py = this.rowsUp ? this.rows - 1 - r : r;
      for (let c = 0; c < this.cols; c++) {
        const v = valuesPa[this.index(r, c)];
        const o = (py * this.cols + c) * 4;
        if (!(v > 0)) {
          // Unloaded: a light neutral so the foot stands out.
          img.data[o] = 236; img.data[o + 1] = 236; img.data[o + 2] = 240; img.data[o + 3] = 255;
          continue;
        }
        const [R, G, B] = viridis(v / this.maxPa);
        img.data[o] = R; img.data[o + 1] = G; img.data[o + 2] = B; img.data[o + 3] = 255;
      }
    }
    ctx.putImageData(img, 0, 0);
    const out = this.canvas.getContext("2d");
    out.imageSmoothingEnabled = false;
    out.clearRect(0, 0, this.width, this.height);
    out.drawImage(this.cells, 0, 0, this.width, this.height);
  }

  /** Plate metres [along rows, along columns] to overlay pixels. */
  toPx([rowM, colM]) {
    const r = rowM / this.rowPitch - this.firstCell[0] - this.r0;
    const c = colM / this.colPitch - this.firstCell[1] - this.c0;
    return [c * this.cw, this.yOf(r)];
  }

  layer(cls) {
    let g = this.overlay.querySelector(`g.${cls}`);
    if (g) g.replaceChildren();
    else {
      g = svg("g", { class: cls });
      this.overlay.append(g);
    }
    return g;
  }

  /** Outlines between cells of different labels (per-cell array over the full grid). */
  outlines(labels, cls) {
    const g = this.layer(cls);
    let d = "";
    const at = (r, c) => (r < 0 || c < 0 || r >= this.rows || c >= this.cols ? null : labels[this.index(r, c)] ?? null);
    const f = (v) => v.toFixed(1);
    for (let r = 0; r < this.rows; r++) {
      for (let c = 0; c < this.cols; c++) {
        const l = at(r, c);
        if (l === null) continue;
        const x0 = c * this.cw, x1 = (c + 1) * this.cw;
        const yLo = this.yOf(r), yHi = this.yOf(r + 1);
        // Each shared edge once (towards r+1 and c+1); outer edges always.
        if (at(r + 1, c) !== l) d += `M${f(x0)} ${f(yHi)}H${f(x1)}`;
        if (at(r - 1, c) === null) d += `M${f(x0)} ${f(yLo)}H${f(x1)}`;
        if (at(r, c - 1) === null) d += `M${f(x0)} ${f(yLo)}V${f(yHi)}`;
        if (at(r, c + 1) !== l) d += `M${f(x1)} ${f(yLo)}V${f(yHi)}`;
      }
    }
    if (d) g.append(svg("path", { d, class: "halo" }), svg("path", { d, class: "line" }));
    return g;
  }

  /** Number labels at the centroid of each zone's cells. */
  zoneLabels(zones) {
    const g = this.layer("zone-labels");
    const sums = new Map();
    for (let r = 0; r < this.rows; r++) {
      for (let c = 0; c < this.cols; c++) {
        const z = zones[this.index(r, c)];
        if (z === null || z === undefined) continue;
        const s = sums.get(z) || [0, 0, 0];
        s[0] += c + 0.5; s[1] += r + 0.5; s[2] += 1;
        sums.set(z, s);
      }
    }
    for (const [z, [cs, rs, n]] of sums) {
      const num = zoneNumber(z);
      if (!num) continue;
      const x = (cs / n) * this.cw, y = this.yOf(rs / n);
      g.append(svg("g", { class: "zone-label", "data-zone": z },
        svg("title", {}, `${num}: ${zoneLabel(z)}`),
        svg("circle", { cx: x.toFixed(1), cy: y.toFixed(1), r: 9 }),
        svg("text", { x: x.toFixed(1), y: (y + 4).toFixed(1), "text-anchor": "middle" }, num)));
    }
    return g;
  }

  /** The centre-of-pressure path and a marker at index `current`. */
  copPath(points, current) {
    const g = this.layer("cop");
    const pts = points.filter(Boolean).map((p) => this.toPx(p));
    if (pts.length > 1) {
      const d = "M" + pts.map(([x, y]) => `${x.toFixed(1)} ${y.toFixed(1)}`).join("L");
      g.append(svg("path", { d, class: "halo" }), svg("path", { d, class: "line" }));
    }
    const p = current !== undefined ? points[current] : null;
    if (p) {
      const [x, y] = this.toPx(p);
      g.append(svg("circle", { cx: x.toFixed(1), cy: y.toFixed(1), r: 5, class: "cop-now" }));
    }
    return g;
  }
}

/**
 * The part of the plate to show: the loaded cells' bounding box (from a
 * peak image) plus one cell, and which way the rows should run so the heel
 * is at the bottom (footprint axis `heel_to_toe`, [rows, cols] components).
 */
export function footView(peakValues, rows, cols, analysis) {
  let r0 = rows, r1 = -1, c0 = cols, c1 = -1;
  for (let r = 0; r < rows; r++) for (let c = 0; c < cols; c++) {
    if (peakValues[r * cols + c] > 0) {
      r0 = Math.min(r0, r); r1 = Math.max(r1, r); c0 = Math.min(c0, c); c1 = Math.max(c1, c);
    }
  }
  const crop = r1 < 0 ? [0, rows, 0, cols] : [Math.max(0, r0 - 1), Math.min(rows, r1 + 2), Math.max(0, c0 - 1), Math.min(cols, c1 + 2)];
  const along = analysis?.footprint?.axis?.heel_to_toe?.[0];
  return { crop, rowsUp: !(typeof along === "number" && along < 0) };
}

/** A horizontal viridis legend in kPa. */
export function pressureLegend(maxPa) {
  const kpa = maxPa / 1000;
  const el = document.createElement("figure");
  el.className = "legend";
  const bar = document.createElement("div");
  bar.className = "legend-bar";
  bar.style.background = gradientCss(viridis, 0, 1);
  const ticks = document.createElement("div");
  ticks.className = "legend-ticks";
  for (let i = 0; i <= 4; i++) {
    const s = document.createElement("span");
    s.textContent = `${Math.round((kpa * i) / 4)}`;
    ticks.append(s);
  }
  const cap = document.createElement("figcaption");
  cap.textContent = "Pressure, kPa (viridis; grey = unloaded)";
  el.append(bar, ticks, cap);
  return el;
}

/** A diverging legend, symmetric about zero. */
export function differenceLegend(maxAbs, unit = "degrees") {
  const el = document.createElement("figure");
  el.className = "legend";
  const bar = document.createElement("div");
  bar.className = "legend-bar";
  bar.style.background = gradientCss(diverging, -1, 1);
  const ticks = document.createElement("div");
  ticks.className = "legend-ticks";
  for (const f of [-1, -0.5, 0, 0.5, 1]) {
    const s = document.createElement("span");
    s.textContent = fmtNum(f * maxAbs, 1);
    ticks.append(s);
  }
  const cap = document.createElement("figcaption");
  cap.textContent = `Difference from barefoot, ${unit} (blue negative, orange positive)`;
  el.append(bar, ticks, cap);
  return el;
}

/**
 * An SVG line chart over 0..100 % stance. `series`: [{label, values, sd?,
 * cls}]; `phases`: {P1: [0, 16], ...} drawn as boundaries.
 */
export function lineChart({ title, series, phases, yLabel, width = 360, height = 200 }) {
  const m = { l: 44, r: 10, t: 22, b: 30 };
  const W = width - m.l - m.r, H = height - m.t - m.b;
  let lo = Infinity, hi = -Infinity;
  for (const s of series) {
    s.values.forEach((v, i) => {
      const sd = s.sd ? s.sd[i] || 0 : 0;
      if (Number.isFinite(v)) { lo = Math.min(lo, v - sd); hi = Math.max(hi, v + sd); }
    });
  }
  if (!Number.isFinite(lo)) { lo = -1; hi = 1; }
  if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
  const pad = (hi - lo) * 0.08;
  lo -= pad; hi += pad;
  const x = (p) => m.l + (p / 100) * W;
  const y = (v) => m.t + (1 - (v - lo) / (hi - lo)) * H;
  const root = svg("svg", { viewBox: `0 0 ${width} ${height}`, class: "chart", role: "img", "aria-label": title });
  root.append(svg("title", {}, title));
  root.append(svg("text", { x: m.l, y: 14, class: "chart-title" }, title));
  // Phase boundaries and names.
  if (phases) {
    const entries = Object.entries(phases);
    for (const [name, [a, b]] of entries) {
      root.append(svg("line", { x1: x(b), x2: x(b), y1: m.t, y2: m.t + H, class: "phase-line" }));
      root.append(svg("text", { x: x((a + b) / 2), y: m.t + 10, "text-anchor": "middle", class: "phase-name" }, name));
    }
  }
  // Axes and ticks.
  root.append(svg("rect", { x: m.l, y: m.t, width: W, height: H, class: "plot-frame" }));
  for (let i = 0; i <= 4; i++) {
    const v = lo + ((hi - lo) * i) / 4;
    root.append(svg("text", { x: m.l - 4, y: y(v) + 3, "text-anchor": "end", class: "tick" }, fmtNum(v, 1)));
  }
  for (const p of [0, 25, 50, 75, 100]) {
    root.append(svg("text", { x: x(p), y: m.t + H + 12, "text-anchor": "middle", class: "tick" }, p));
  }
  root.append(svg("text", { x: m.l + W / 2, y: height - 4, "text-anchor": "middle", class: "axis-label" }, "% stance"));
  if (yLabel) root.append(svg("text", { x: 10, y: m.t + H / 2, transform: `rotate(-90 10 ${m.t + H / 2})`, "text-anchor": "middle", class: "axis-label" }, yLabel));
  if (lo < 0 && hi > 0) root.append(svg("line", { x1: m.l, x2: m.l + W, y1: y(0), y2: y(0), class: "zero-line" }));
  const n = (s) => Math.max(1, s.values.length - 1);
  for (const s of series) {
    if (s.sd) {
      const up = s.values.map((v, i) => `${x((i / n(s)) * 100).toFixed(1)} ${y(v + (s.sd[i] || 0)).toFixed(1)}`);
      const dn = s.values.map((v, i) => `${x((i / n(s)) * 100).toFixed(1)} ${y(v - (s.sd[i] || 0)).toFixed(1)}`).reverse();
      root.append(svg("path", { d: `M${up.join("L")}L${dn.join("L")}Z`, class: `band ${s.cls || ""}` }));
    }
    const d = "M" + s.values.map((v, i) => `${x((i / n(s)) * 100).toFixed(1)} ${y(v).toFixed(1)}`).join("L");
    root.append(svg("path", { d, class: `series ${s.cls || ""}` }, svg("title", {}, s.label)));
  }
  return root;
}

/** A k_B x k_T grid of differences (diverging), with non-significant cells hatched. */
export function sweepHeatmap({ title, bendings, torsions, cell, maxAbs, unit = "°" }) {
  const cw = 34, chh = 26, m = { l: 56, t: 22, b: 34, r: 6 };
  // At least 190 wide so the title and the axis label fit a small sweep (2 x 2).
  const width = Math.max(190, m.l + cw * bendings.length + m.r), height = m.t + chh * torsions.length + m.b;
  const root = svg("svg", { viewBox: `0 0 ${width} ${height}`, class: "sweep", role: "img", "aria-label": title });
  root.append(svg("title", {}, title));
  root.append(svg("text", { x: m.l, y: 14, class: "chart-title" }, title));
  torsions.forEach((kt, j) => {
    const yy = m.t + chh * (torsions.length - 1 - j);
    root.append(svg("text", { x: m.l - 4, y: yy + chh / 2 + 3, "text-anchor": "end", class: "tick" }, fmtStiff(kt)));
    bendings.forEach((kb, i) => {
      const c = cell(kb, kt);
      const xx = m.l + cw * i;
      if (!c || !Number.isFinite(c.value)) {
        root.append(svg("rect", { x: xx, y: yy, width: cw, height: chh, class: "sweep-missing" }));
        return;
      }
      const t = maxAbs > 0 ? c.value / maxAbs : 0;
      const fill = rgbCss(diverging(t));
      root.append(svg("rect", { x: xx, y: yy, width: cw, height: chh, fill, class: "sweep-cell" },
        svg("title", {}, `k_B ${fmtStiff(kb)}, k_T ${fmtStiff(kt)}: ${c.value.toFixed(2)}${unit}${c.significant === false ? " (not significant)" : ""}`)));
      if (c.significant === false) root.append(svg("path", { d: `M${xx + 3} ${yy + chh - 3}L${xx + cw - 3} ${yy + 3}`, class: "ns-mark" }));
      root.append(svg("text", { x: xx + cw / 2, y: yy + chh / 2 + 3, "text-anchor": "middle", class: `cell-value${Math.abs(t) > 0.65 ? " on-dark" : ""}` }, fmtNum(c.value, 1)));
    });
  });
  bendings.forEach((kb, i) => {
    root.append(svg("text", { x: m.l + cw * i + cw / 2, y: m.t + chh * torsions.length + 12, "text-anchor": "middle", class: "tick" }, fmtStiff(kb)));
  });
  root.append(svg("text", { x: m.l + (cw * bendings.length) / 2, y: height - 4, "text-anchor": "middle", class: "axis-label" }, "bending stiffness k_B"));
  root.append(svg("text", { x: 10, y: m.t + (chh * torsions.length) / 2, transform: `rotate(-90 10 ${m.t + (chh * torsions.length) / 2})`, "text-anchor": "middle", class: "axis-label" }, "k_T"));
  return root;
}

/** Fixed decimals without a "-0.0". */
export function fmtNum(v, d) {
  const s = Number(v).toFixed(d);
  return /^-0\.?0*$/.test(s) ? s.slice(1) : s;
}

function fmtStiff(v) {
  return Math.abs(v) >= 100 ? v.toFixed(0) : Number(v).toPrecision(2);
}
