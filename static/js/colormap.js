// Colour maps readable by colour-blind viewers.
//
// viridis: the perceptually uniform map of matplotlib (Stéfan van der Walt
// and Nathaniel Smith, CC0); the eleven stops below are its values at
// 0, 0.1, ..., 1, interpolated linearly in sRGB.
// Diverging blue-orange: ColorBrewer "PuOr"-like ends shifted to blue
// (#2166ac) and orange (#e66101) around a light grey centre, so the sign of
// a difference never rests on red versus green.

const VIRIDIS = [
  "#440154", "#482475", "#414487", "#355f8d", "#2a788e", "#21918c",
  "#22a884", "#44bf70", "#7ad151", "#bddf26", "#fde725",
].map(hexToRgb);

const DIVERGING = ["#2166ac", "#4393c3", "#92c5de", "#d1e5f0", "#f2f2f2", "#fee0b6", "#fdb863", "#f08a2c", "#e66101"].map(hexToRgb);

function hexToRgb(h) {
  return [parseInt(h.slice(1, 3), 16), parseInt(h.slice(3, 5), 16), parseInt(h.slice(5, 7), 16)];
}

function interp(stops, t) {
  if (!Number.isFinite(t)) t = 0;
  const x = Math.min(1, Math.max(0, t)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  const f = x - i;
  const a = stops[i], b = stops[i + 1];
  return [0, 1, 2].map((k) => Math.round(a[k] + (b[k] - a[k]) * f));
}

/** viridis at t in [0, 1] as [r, g, b]. */
export function viridis(t) {
  return interp(VIRIDIS, t);
}

/** Diverging map at t in [-1, 1] (blue negative, orange positive). */
export function diverging(t) {
  return interp(DIVERGING, (t + 1) / 2);
}

export function rgbCss([r, g, b]) {
  return `rgb(${r},${g},${b})`;
}

/** A CSS linear-gradient of a map, for legends. */
export function gradientCss(map, from, to, direction = "to right") {
  const n = 16;
  const parts = [];
  for (let i = 0; i <= n; i++) parts.push(rgbCss(map(from + ((to - from) * i) / n)));
  return `linear-gradient(${direction}, ${parts.join(", ")})`;
}
