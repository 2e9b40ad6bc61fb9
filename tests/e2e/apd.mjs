// A small writer of RSscan footscan "CadCam" APD files (the layout in
// tests/data/README.md and src/formats/apd.rs): [General] with
// MinIdx/MaxIdx/TimeDiff (ms) and FootSide, [Technical] with the sensor
// counts and pitches in mm, [Data] the peak image and [Data<k>] one frame
// each; values in N/cm2, rows tab-separated, CRLF.
//
// `syntheticStep` makes a plausible right-foot step: heel, a lateral
// midfoot band, forefoot and toes, loaded heel to toe over the stance, with
// unloaded frames before and after so stance detection finds edges.

export function writeApd({ rows, cols, rowPitchMm, colPitchMm, dtMs, side, frames }) {
  const lines = [];
  const n = frames.length;
  lines.push("[General]", "Description=footscan CadCam export (podokin e2e writer)", "UnitDistance=mm", "UnitPressure=N/cm2",
    "UnitTime=ms", "MinIdx=1", `MaxIdx=${n}`, `TimeDiff=${dtMs}`, `FootSide=${side}`, "");
  lines.push("[Technical]", `MaxSensorsX=${rows}`, `MaxSensorsY=${cols}`, "StartSensX=0", "StartSensY=0",
    `SensCountX=${rows}`, `SensCountY=${cols}`, `LDistX=${rowPitchMm}`, `LDistY=${colPitchMm}`);
  const peak = new Float64Array(rows * cols);
  for (const f of frames) for (let i = 0; i < f.length; i++) peak[i] = Math.max(peak[i], f[i]);
  const block = (name, values) => {
    lines.push("", `[${name}]`);
    for (let r = 0; r < rows; r++) {
      const row = [];
      for (let c = 0; c < cols; c++) {
        const v = values[r * cols + c] / 1e4;
        row.push(v === 0 ? "0" : v.toFixed(2));
      }
      lines.push(row.join("\t"));
    }
  };
  block("Data", peak);
  frames.forEach((f, k) => block(`Data${k + 1}`, f));
  return lines.join("\r\n") + "\r\n";
}

function bump(s, a, b) {
  if (s <= a || s >= b) return 0;
  return Math.sin((Math.PI * (s - a)) / (b - a));
}

/** A right-foot step on a 48 x 24 footscan grid (7.62 x 5.08 mm), 100 Hz. */
export function syntheticStep() {
  const rows = 48, cols = 24, rowPitch = 7.62e-3, colPitch = 5.08e-3;
  const before = 8, stance = 70, after = 8;
  const heelRow = 6, lengthM = 0.26, centreCol = 11.5;
  const frames = [];
  for (let k = 0; k < before + stance + after; k++) {
    const f = new Float64Array(rows * cols);
    const s = (k - before + 0.5) / stance; // 0..1 in stance
    if (s > 0 && s < 1) {
      for (let r = 0; r < rows; r++) {
        for (let c = 0; c < cols; c++) {
          const u = ((r + 0.5 - heelRow) * rowPitch) / lengthM; // 0 heel .. 1 toe
          const x = (c + 0.5 - centreCol) * colPitch; // m, + lateral (right foot, medial at low columns)
          let p = 0;
          if (u >= 0 && u < 0.3) {
            const e = ((u - 0.15) / 0.15) ** 2 + (x / 0.03) ** 2;
            if (e < 1) p += 320e3 * (1 - 0.6 * e) * bump(s, -0.05, 0.62);
          }
          if (u >= 0.28 && u < 0.62 && x > 0.002 && x < 0.036) p += 90e3 * bump(s, 0.12, 0.75);
          if (u >= 0.58 && u < 0.86) {
            const e = ((u - 0.72) / 0.14) ** 2 + ((x + 0.004) / 0.046) ** 2;
            if (e < 1) p += (200e3 + 180e3 * Math.exp(-(((x + 0.012) / 0.012) ** 2))) * (1 - 0.5 * e) * bump(s, 0.3, 0.97);
          }
          if (u >= 0.87 && u < 1.0) {
            const hallux = ((u - 0.935) / 0.06) ** 2 + ((x + 0.03) / 0.014) ** 2;
            const lesser = ((u - 0.925) / 0.05) ** 2 + ((x - 0.008) / 0.024) ** 2;
            if (hallux < 1) p += 260e3 * (1 - 0.5 * hallux) * bump(s, 0.55, 1.02);
            else if (lesser < 1) p += 120e3 * (1 - 0.5 * lesser) * bump(s, 0.55, 1.0);
          }
          f[r * cols + c] = p > 2e3 ? p : 0;
        }
      }
    }
    frames.push(f);
  }
  return writeApd({ rows, cols, rowPitchMm: rowPitch * 1e3, colPitchMm: colPitch * 1e3, dtMs: 10, side: "R", frames });
}

/** The same file cut in the middle of a frame: the parser must refuse it. */
export function truncatedStep() {
  const text = syntheticStep();
  const cut = text.indexOf("[Data40]") + 200;
  return text.slice(0, cut);
}

/** A valid file whose plate is never loaded past the stance threshold: the job fails. */
export function unloadedStep() {
  const rows = 6, cols = 4;
  const frames = Array.from({ length: 10 }, (_, k) => new Float64Array(rows * cols).fill(k === 5 ? 1e3 : 0));
  return writeApd({ rows, cols, rowPitchMm: 7.62, colPitchMm: 5.08, dtMs: 10, side: "R", frames });
}
