//! The trial report a clinician signs and files (issue 19 item 3): one
//! printable HTML document per trial, rendered on the server so clinic
//! software can fetch and archive it (`GET /v1/trials/{id}/report`), A4
//! under `@page`, no script, the figures as inline SVG.
//!
//! Sections (each an `<section id=..>` with an `<h2>`, so a PDF's text holds
//! every heading): the patient (pseudonym, body mass), the trial (side,
//! condition, upload date), the peak pressure map with the ten zones and
//! their table, the vertical force over stance, the arch index, the
//! kinematics (per joint and plane this trial's curve and, with two or
//! more estimated trials of the same side and condition, the patient's
//! mean +- SD band, as the kinematics page draws it; the phase means and
//! ranges of motion), the insole prediction and the recommendation where
//! they exist, the calibration the estimate used, and a footnote with the
//! software version and the method's limits ([`METHOD_LIMITS`]).
//!
//! This module only formats: the API gathers the stored results and the
//! peak image. Every text from the store is HTML-escaped ([`esc`]).

use crate::insoles::SweepResult;
use crate::outcomes::{PerJointPlane, StanceOutcomes, PHASES};
use crate::pressure::{PressureAnalysis, Zone};
use crate::recording::PressureGrid;
use serde_json::Value;
use std::fmt::Write;

/// What the estimates and predictions can and cannot claim (the report's
/// footnote and the FHIR DiagnosticReport's conclusion).
pub const METHOD_LIMITS: &str = "Foot kinematics are estimated from plantar pressure and the PiGe marker set \
against a generic 8-DOF foot model; insole effects are model predictions, not measurements. \
docs/accuracy.md gives the measured accuracy and where it falls short.";

/// Joints in the order the pages show them, with their labels.
const JOINTS: [(&str, &str); 3] =
    [("tibia_calcaneus", "Tibia-calcaneus"), ("calcaneus_midfoot", "Calcaneus-midfoot"), ("midfoot_forefoot", "Midfoot-forefoot")];
/// Planes with their sign convention (docs/conventions.md).
const PLANES: [(&str, &str); 3] = [("sagittal", "plantarflexion +"), ("coronal", "eversion +"), ("transverse", "abduction +")];
/// viridis at 0, 0.1, ..., 1 (matplotlib's map, CC0; static/js/colormap.js).
const VIRIDIS: [[u8; 3]; 11] = [
    [0x44, 0x01, 0x54], [0x48, 0x24, 0x75], [0x41, 0x44, 0x87], [0x35, 0x5f, 0x8d], [0x2a, 0x78, 0x8e], [0x21, 0x91, 0x8c],
    [0x22, 0xa8, 0x84], [0x44, 0xbf, 0x70], [0x7a, 0xd1, 0x51], [0xbd, 0xdf, 0x26], [0xfd, 0xe7, 0x25],
];

/// The kinematics a report shows.
#[derive(Debug, Clone)]
pub struct KinematicsPart<'a> {
    /// This trial's curves and phase means.
    pub outcomes: &'a StanceOutcomes,
    /// Marker set name.
    pub marker_set: &'a str,
    /// The static trial the estimate's calibration came from, and its upload
    /// time (Unix ms); None: uncalibrated.
    pub calibration: Option<(&'a str, Option<i64>)>,
    /// The band: every estimated trial of the patient with this side and
    /// condition (this one included); drawn when there are two or more.
    pub peers: Vec<&'a StanceOutcomes>,
}

/// Everything one report shows.
#[derive(Debug, Clone)]
pub struct ReportInput<'a> {
    /// The clinic's pseudonym of the patient.
    pub patient_ref: &'a str,
    /// Body mass, kg.
    pub body_mass_kg: f64,
    /// podokin's trial id.
    pub trial_id: &'a str,
    /// `L` or `R`.
    pub side: &'a str,
    /// Condition label.
    pub condition: &'a str,
    /// Upload time, Unix ms.
    pub uploaded_ms: i64,
    /// When the report is rendered, Unix ms.
    pub rendered_ms: i64,
    /// The pressure analysis, when computed.
    pub analysis: Option<&'a PressureAnalysis>,
    /// The grid and its peak image (Pa), when the file could be read.
    pub peak: Option<(&'a PressureGrid, &'a [f64])>,
    /// The kinematics, when estimated.
    pub kinematics: Option<KinematicsPart<'a>>,
    /// The trial's latest insole prediction.
    pub predictions: Option<&'a SweepResult>,
    /// The patient's latest insole recommendation (stored result).
    pub recommendation: Option<&'a Value>,
}

/// HTML-escapes text for element content and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// The report as one HTML document.
pub fn render(r: &ReportInput<'_>) -> String {
    let date = |ms: i64| crate::fhir::instant_of_unix_ms(ms)[..10].to_string();
    let side = if r.side == "L" { "left" } else { "right" };
    let mut h = String::with_capacity(64 * 1024);
    let _ = write!(
        h,
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>podokin report {}</title><style>{CSS}</style></head><body>\
<header><h1>Foot assessment: {}</h1><p>Trial {} &middot; {side} foot &middot; {} &middot; uploaded {} &middot; report of {}</p></header>",
        esc(r.patient_ref),
        esc(r.patient_ref),
        esc(r.trial_id),
        esc(r.condition),
        date(r.uploaded_ms),
        date(r.rendered_ms)
    );
    section(&mut h, "patient", "Patient and trial", &patient_table(r));
    section(&mut h, "pressure", "Peak pressure and zones", &pressure_part(r));
    section(&mut h, "force", "Vertical force over stance", &force_part(r));
    section(&mut h, "arch", "Arch index", &arch_part(r.analysis));
    section(&mut h, "kinematics", "Foot kinematics", &kinematics_part(r.kinematics.as_ref()));
    section(&mut h, "insoles", "Insole prediction and recommendation", &insoles_part(r.predictions, r.recommendation));
    section(&mut h, "calibration", "Calibration", &calibration_part(r.kinematics.as_ref(), &date));
    let _ = write!(
        h,
        "<footer id=\"footnote\"><p>podokin {} &middot; {} &middot; Signs: plantarflexion, eversion and abduction positive; \
phases P1 0-16 %, P2 17-42 %, P3 43-66 %, P4 67-100 % of stance.</p></footer></body></html>",
        env!("CARGO_PKG_VERSION"),
        esc(METHOD_LIMITS)
    );
    h
}

const CSS: &str = "@page{size:A4;margin:14mm}*{box-sizing:border-box}\
body{font:9.5pt/1.35 system-ui,sans-serif;color:#111;margin:0;max-width:182mm}\
h1{font-size:15pt;margin:0 0 1mm}h2{font-size:11.5pt;margin:4mm 0 1.5mm;border-bottom:0.3mm solid #999}\
h3{font-size:9.5pt;margin:1mm 0}p{margin:1mm 0}\
section{break-inside:auto}figure,.chart,tr,svg{break-inside:avoid}figure{margin:0}\
table{border-collapse:collapse;width:100%;table-layout:fixed;font-size:8.5pt}\
th,td{border-bottom:0.2mm solid #ccc;padding:0.6mm 1mm;text-align:left;overflow-wrap:anywhere}\
td.n,th.n{text-align:right}.row{display:flex;gap:4mm;align-items:flex-start}.row>*{min-width:0}\
.charts{display:grid;grid-template-columns:repeat(3,minmax(0,1fr));gap:2mm}\
svg{display:block;max-width:100%;height:auto}.muted{color:#555;font-size:8.5pt}\
footer{margin-top:4mm;border-top:0.3mm solid #999;font-size:8pt;color:#333}";

fn section(h: &mut String, id: &str, title: &str, body: &str) {
    let _ = write!(h, "<section id=\"{id}\"><h2>{title}</h2>{body}</section>");
}

fn unavailable(what: &str) -> String {
    format!("<p class=\"muted\">{what}</p>")
}

fn num(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "-".into()
    }
}

fn patient_table(r: &ReportInput<'_>) -> String {
    format!(
        "<table><tbody><tr><th>Patient (pseudonym)</th><td>{}</td><th>Body mass</th><td>{} kg</td></tr>\
<tr><th>Side</th><td>{}</td><th>Condition</th><td>{}</td></tr></tbody></table>",
        esc(r.patient_ref),
        num(r.body_mass_kg, 1),
        if r.side == "L" { "left" } else { "right" },
        esc(r.condition)
    )
}

fn zone_label(z: Zone) -> &'static str {
    ["medial heel", "lateral heel", "midfoot", "MTH 1", "MTH 2", "MTH 3", "MTH 4", "MTH 5", "hallux", "toes 2-5"][z.index()]
}

fn pressure_part(r: &ReportInput<'_>) -> String {
    let Some(a) = r.analysis else { return unavailable("The pressure analysis is not computed yet.") };
    let map = r.peak.map(|(g, p)| peak_map_svg(g, p, a)).unwrap_or_else(|| unavailable("The peak image could not be read."));
    let mut rows = String::new();
    for z in &a.zones {
        let _ = write!(
            rows,
            "<tr><td>{} {}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>",
            z.zone.index() + 1,
            zone_label(z.zone),
            num(z.peak_pressure_pa / 1000.0, 0),
            z.max_force_n.map_or("-".into(), |f| num(f, 0)),
            z.contact_time_s.map_or("-".into(), |t| num(t * 1000.0, 0)),
            num(z.contact_area_m2 * 1e4, 1)
        );
    }
    format!(
        "<div class=\"row\"><figure style=\"flex:0 0 62mm\">{map}</figure><div style=\"flex:1\"><table><thead><tr><th>Zone</th>\
<th class=\"n\">Peak, kPa</th><th class=\"n\">Max force, N</th><th class=\"n\">Contact, ms</th><th class=\"n\">Area, cm&sup2;</th></tr></thead>\
<tbody>{rows}</tbody></table><p class=\"muted\">Peak pressure per cell over the trial, heel at the bottom; numbers mark the zones \
(1 medial heel, 2 lateral heel, 3 midfoot, 4-8 metatarsal heads 1-5, 9 hallux, 10 toes 2-5).</p></div></div>"
    )
}

/// viridis at `t` in [0, 1] as `#rrggbb`, linear between the stops.
fn viridis(t: f64) -> String {
    let x = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * 10.0;
    let i = (x.floor() as usize).min(9);
    let f = x - i as f64;
    let c: Vec<u8> = (0..3).map(|k| (VIRIDIS[i][k] as f64 + (VIRIDIS[i + 1][k] as f64 - VIRIDIS[i][k] as f64) * f).round() as u8).collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// The loaded cells' bounding box `[r0, r1, c0, c1]` (inclusive), one cell
/// of margin; None for an empty image.
fn loaded_box(g: &PressureGrid, peak: &[f64]) -> Option<[usize; 4]> {
    let mut b: Option<[usize; 4]> = None;
    for (i, _) in peak.iter().enumerate().filter(|(_, p)| **p > 0.0) {
        let (r, c) = (i / g.cols, i % g.cols);
        b = Some(match b {
            None => [r, r, c, c],
            Some([r0, r1, c0, c1]) => [r0.min(r), r1.max(r), c0.min(c), c1.max(c)],
        });
    }
    b.map(|[r0, r1, c0, c1]| [r0.saturating_sub(1), (r1 + 1).min(g.rows - 1), c0.saturating_sub(1), (c1 + 1).min(g.cols - 1)])
}

/// The peak image with the zones' borders and numbers; toes up: the grid
/// axis closer to the footprint's heel-to-toe axis runs up the page.
fn peak_map_svg(g: &PressureGrid, peak: &[f64], a: &PressureAnalysis) -> String {
    if peak.len() != g.cell_count() || g.cols == 0 {
        return unavailable("The peak image does not match the grid.");
    }
    let Some([r0, r1, c0, c1]) = loaded_box(g, peak) else { return unavailable("No loaded cell.") };
    let [along_r, along_c] = a.footprint.axis.heel_to_toe;
    let rows_up = along_r.abs() >= along_c.abs();
    let toes_at_high = if rows_up { along_r > 0.0 } else { along_c > 0.0 };
    let (pitch_v, pitch_h) = if rows_up { (g.row_pitch_m, g.col_pitch_m) } else { (g.col_pitch_m, g.row_pitch_m) };
    let (nv, nh) = if rows_up { (r1 - r0 + 1, c1 - c0 + 1) } else { (c1 - c0 + 1, r1 - r0 + 1) };
    // display position (x, y) of cell (r, c), in cells; y grows down the page
    let place = |r: usize, c: usize| -> (usize, usize) {
        let (v, hpos) = if rows_up { (r - r0, c - c0) } else { (c - c0, r - r0) };
        (hpos, if toes_at_high { nv - 1 - v } else { v })
    };
    let (w_mm, h_mm) = (nh as f64 * pitch_h * 1000.0, nv as f64 * pitch_v * 1000.0);
    let max_pa = peak.iter().copied().fold(0.0, f64::max);
    let (sx, sy) = (pitch_h * 1000.0, pitch_v * 1000.0);
    let mut s = String::new();
    // viewBox units (foot mm) per printed mm: the map prints at most 62 mm
    // wide and 110 mm tall, 7 printed mm of which are the legend
    let u = (w_mm / 62.0).max(h_mm / 103.0);
    let _ = write!(s, "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {w_mm:.2} {:.2}\" style=\"width:100%;max-height:110mm\" role=\"img\" aria-label=\"Peak pressure map\">", h_mm + 7.0 * u);
    let zone_at = |r: usize, c: usize| a.masks.zones.get(r * g.cols + c).copied().flatten();
    let mut centroid = [[0.0f64; 3]; 10];
    for r in r0..=r1 {
        for c in c0..=c1 {
            let p = peak[r * g.cols + c];
            let (x, y) = place(r, c);
            let fill = if p > 0.0 { viridis(p / max_pa) } else { "#f4f4f4".into() };
            let _ = write!(s, "<rect x=\"{:.2}\" y=\"{:.2}\" width=\"{sx:.2}\" height=\"{sy:.2}\" fill=\"{fill}\"/>", x as f64 * sx, y as f64 * sy);
            if let Some(z) = zone_at(r, c) {
                let cz = &mut centroid[z.index()];
                cz[0] += (x as f64 + 0.5) * sx;
                cz[1] += (y as f64 + 0.5) * sy;
                cz[2] += 1.0;
            }
        }
    }
    zone_borders(&mut s, [r0, r1, c0, c1], &zone_at, &place, [sx, sy], 0.35 * u);
    for (i, [x, y, n]) in centroid.iter().enumerate().filter(|(_, c)| c[2] > 0.0) {
        let _ = write!(s, "<text x=\"{:.2}\" y=\"{:.2}\" font-size=\"{:.2}\" text-anchor=\"middle\" fill=\"#fff\" stroke=\"#000\" stroke-width=\"{:.2}\" font-weight=\"bold\">{}</text>", x / n, y / n + 1.1 * u, 3.2 * u, 0.25 * u, i + 1);
    }
    legend(&mut s, w_mm, h_mm + 1.0 * u, u, max_pa / 1000.0);
    s.push_str("</svg>");
    s
}

/// White lines between cells of different zones (or a zone and none).
fn zone_borders(
    s: &mut String,
    [r0, r1, c0, c1]: [usize; 4],
    zone_at: &dyn Fn(usize, usize) -> Option<Zone>,
    place: &dyn Fn(usize, usize) -> (usize, usize),
    [sx, sy]: [f64; 2],
    width: f64,
) {
    let mut d = String::new();
    for r in r0..=r1 {
        for c in c0..=c1 {
            let here = zone_at(r, c);
            for (nr, nc) in [(r + 1, c), (r, c + 1)] {
                if nr > r1 || nc > c1 || here == zone_at(nr, nc) {
                    continue;
                }
                let (x, y) = place(r, c);
                let (xn, yn) = place(nr, nc);
                // the shared edge: perpendicular to the step from (x, y) to (xn, yn)
                let (ex, ey) = ((x.max(xn)) as f64 * sx, (y.max(yn)) as f64 * sy);
                if x != xn {
                    let _ = write!(d, "M{ex:.2} {:.2}v{sy:.2}", y as f64 * sy);
                } else {
                    let _ = write!(d, "M{:.2} {ey:.2}h{sx:.2}", x as f64 * sx);
                }
            }
        }
    }
    let _ = write!(s, "<path d=\"{d}\" stroke=\"#fff\" stroke-width=\"{width:.2}\" fill=\"none\"/>");
}

/// A viridis bar from 0 to `max_kpa` at `y`, `width` wide; `u` viewBox
/// units per printed mm.
fn legend(s: &mut String, width: f64, y: f64, u: f64, max_kpa: f64) {
    let n = 20;
    for i in 0..n {
        let _ = write!(s, "<rect x=\"{:.2}\" y=\"{y:.2}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"{}\"/>", width * i as f64 / n as f64, width / n as f64 + 0.05, 2.0 * u, viridis(i as f64 / (n - 1) as f64));
    }
    let _ = write!(
        s,
        "<text x=\"0\" y=\"{:.2}\" font-size=\"{:.2}\">0</text><text x=\"{width:.2}\" y=\"{:.2}\" font-size=\"{:.2}\" text-anchor=\"end\">{} kPa</text>",
        y + 5.0 * u,
        2.6 * u,
        y + 5.0 * u,
        2.6 * u,
        num(max_kpa, 0)
    );
}

/// A line chart's axes in a `width` x `height` mm SVG box, and the maps
/// from data to box coordinates.
struct Chart<'a> {
    x_range: [f64; 2],
    y_range: [f64; 2],
    height: f64,
    width: f64,
    x_label: &'a str,
    y_label: &'a str,
}

impl Chart<'_> {
    const LEFT: f64 = 9.0;
    const BOTTOM: f64 = 6.0;

    fn px(&self, x: f64) -> f64 {
        Self::LEFT + (x - self.x_range[0]) / (self.x_range[1] - self.x_range[0]).max(1e-12) * (self.width - Self::LEFT - 1.0)
    }

    fn py(&self, y: f64) -> f64 {
        1.0 + (self.y_range[1] - y) / (self.y_range[1] - self.y_range[0]).max(1e-12) * (self.height - Self::BOTTOM - 1.0)
    }

    fn path(&self, pts: impl Iterator<Item = (f64, f64)>) -> String {
        let mut d = String::new();
        for (i, (x, y)) in pts.filter(|(x, y)| x.is_finite() && y.is_finite()).enumerate() {
            let _ = write!(d, "{}{:.2} {:.2}", if i == 0 { "M" } else { "L" }, self.px(x), self.py(y));
        }
        d
    }

    fn open(&self, s: &mut String, label: &str) {
        let _ = write!(s, "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {} {}\" role=\"img\" aria-label=\"{}\">", self.width, self.height, esc(label));
        let (x0, x1, y0, y1) = (self.px(self.x_range[0]), self.px(self.x_range[1]), self.py(self.y_range[0]), self.py(self.y_range[1]));
        let _ = write!(s, "<path d=\"M{x0:.2} {y1:.2}V{y0:.2}H{x1:.2}\" stroke=\"#444\" stroke-width=\"0.25\" fill=\"none\"/>");
        let fs = 2.4;
        let _ = write!(
            s,
            "<text x=\"{x0:.2}\" y=\"{:.2}\" font-size=\"{fs}\">{}</text><text x=\"{x1:.2}\" y=\"{:.2}\" font-size=\"{fs}\" text-anchor=\"end\">{}</text>\
<text x=\"{:.2}\" y=\"{:.2}\" font-size=\"{fs}\" text-anchor=\"middle\">{}</text>\
<text x=\"{:.2}\" y=\"{:.2}\" font-size=\"{fs}\" text-anchor=\"end\">{}</text><text x=\"{:.2}\" y=\"{:.2}\" font-size=\"{fs}\" text-anchor=\"end\">{}</text>\
<text x=\"2.4\" y=\"{:.2}\" font-size=\"{fs}\" transform=\"rotate(-90 2.4 {:.2})\" text-anchor=\"middle\">{}</text>",
            y0 + 2.8, num(self.x_range[0], 0), y0 + 2.8, num(self.x_range[1], 0),
            (x0 + x1) / 2.0, y0 + 5.2, esc(self.x_label),
            x0 - 0.6, y1 + 2.0, num(self.y_range[1], 0), x0 - 0.6, y0, num(self.y_range[0], 0),
            (y0 + y1) / 2.0, (y0 + y1) / 2.0, esc(self.y_label)
        );
    }

    fn marks(&self, s: &mut String, xs: &[f64]) {
        for &x in xs {
            let _ = write!(s, "<path d=\"M{:.2} {:.2}V{:.2}\" stroke=\"#999\" stroke-width=\"0.2\" stroke-dasharray=\"0.8 0.8\"/>", self.px(x), self.py(self.y_range[1]), self.py(self.y_range[0]));
        }
    }
}

/// The range `[lo, hi]` of finite values, widened by 5 % (1 unit when flat).
fn padded_range(values: impl Iterator<Item = f64>) -> [f64; 2] {
    let (lo, hi) = values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return [0.0, 1.0];
    }
    let pad = ((hi - lo) * 0.05).max(if hi - lo < 1e-9 { 1.0 } else { 0.0 });
    [(lo - pad).floor(), (hi + pad).ceil()]
}

fn force_part(r: &ReportInput<'_>) -> String {
    let Some(series) = r.analysis.and_then(|a| a.series.as_ref()).filter(|s| s.times_s.len() >= 2) else {
        return unavailable("No stance with time frames: no force curve.");
    };
    let t0 = series.times_s[0];
    let t_end = series.times_s[series.times_s.len() - 1] - t0;
    let weight = r.body_mass_kg * 9.81;
    let max = series.force_n.iter().copied().fold(weight, f64::max);
    let chart = Chart { x_range: [0.0, (t_end * 1000.0).max(1.0)], y_range: [0.0, (max * 1.05 / 100.0).ceil() * 100.0], height: 45.0, width: 180.0, x_label: "time from initial contact, ms", y_label: "force, N" };
    let mut s = String::from("<figure>");
    chart.open(&mut s, "Vertical force over stance");
    let _ = write!(s, "<path d=\"{}\" stroke=\"#c2410c\" stroke-width=\"0.3\" stroke-dasharray=\"1.5 1\" fill=\"none\"/>", chart.path([(0.0, weight), (t_end * 1000.0, weight)].into_iter()));
    let line = chart.path(series.times_s.iter().zip(&series.force_n).map(|(t, f)| ((t - t0) * 1000.0, *f)));
    let _ = write!(s, "<path d=\"{line}\" stroke=\"#1d4ed8\" stroke-width=\"0.45\" fill=\"none\"/></svg>");
    let peak = series.force_n.iter().copied().fold(0.0, f64::max);
    let _ = write!(
        s,
        "<p class=\"muted\">Peak {} N ({} body weight); stance {} ms. The dashed line is body weight ({} N).</p></figure>",
        num(peak, 0),
        num(peak / weight, 2),
        num(t_end * 1000.0, 0),
        num(weight, 0)
    );
    s
}

fn arch_part(a: Option<&PressureAnalysis>) -> String {
    let Some(a) = a else { return unavailable("The pressure analysis is not computed yet.") };
    match a.arch.arch_index {
        Some(ai) => {
            let kind = a.arch.foot_type.map(|t| match t {
                crate::pressure::FootType::HighArch => "high arch (AI &le; 0.21)",
                crate::pressure::FootType::Normal => "normal arch (0.21 &lt; AI &lt; 0.26)",
                crate::pressure::FootType::Flat => "flat foot (AI &ge; 0.26)",
            });
            format!(
                "<p>Arch index {} : {}. Midfoot area {} cm&sup2; of {} cm&sup2; without the toes (Cavanagh and Rodgers 1987).</p>",
                num(ai, 3),
                kind.unwrap_or("no foot type"),
                num(a.arch.midfoot_area_m2 * 1e4, 1),
                num((a.arch.calcaneus_area_m2 + a.arch.midfoot_area_m2 + a.arch.forefoot_area_m2) * 1e4, 1)
            )
        }
        None => unavailable("The arch index could not be computed (no complete footprint)."),
    }
}

/// Mean and SD per point of one joint and plane over the peers' curves.
fn band(peers: &[&StanceOutcomes], joint: &str, plane: &str) -> Option<(Vec<f64>, Vec<f64>)> {
    let curves: Vec<&Vec<f64>> = peers.iter().filter_map(|o| o.joint_angles_deg.get(joint)?.get(plane)).collect();
    if curves.len() < 2 {
        return None;
    }
    let n = curves.iter().map(|c| c.len()).min()?;
    let (mut mean, mut sd) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut at = Vec::with_capacity(curves.len());
    for i in 0..n {
        at.clear();
        at.extend(curves.iter().map(|c| c[i]));
        let [m, s] = crate::stats::mean_sd(&at);
        mean.push(m);
        sd.push(s);
    }
    Some((mean, sd))
}

fn angle_chart(own: &[f64], band: Option<&(Vec<f64>, Vec<f64>)>, title: &str) -> String {
    let x_of = |i: usize| i as f64 * 100.0 / (own.len().max(2) - 1) as f64;
    let band_values = band.into_iter().flat_map(|(m, s)| m.iter().zip(s).flat_map(|(m, s)| [m - s, m + s]));
    let chart = Chart { x_range: [0.0, 100.0], y_range: padded_range(own.iter().copied().chain(band_values)), height: 36.0, width: 58.0, x_label: "% stance", y_label: "deg" };
    let mut s = format!("<div class=\"chart\"><h3>{}</h3>", esc(title));
    chart.open(&mut s, title);
    chart.marks(&mut s, &PHASES[1..].iter().map(|(_, a, _)| *a as f64 - 0.5).collect::<Vec<_>>());
    if let Some((mean, sd)) = band {
        let up = chart.path(mean.iter().zip(sd).enumerate().map(|(i, (m, s))| (x_of(i), m + s)));
        let down = chart.path(mean.iter().zip(sd).enumerate().rev().map(|(i, (m, s))| (x_of(i), m - s)));
        let _ = write!(s, "<path d=\"{up}L{}Z\" fill=\"#93c5fd\" fill-opacity=\"0.6\" stroke=\"none\"/>", &down[1..]);
        let _ = write!(s, "<path d=\"{}\" stroke=\"#1d4ed8\" stroke-width=\"0.35\" fill=\"none\"/>", chart.path(mean.iter().enumerate().map(|(i, m)| (x_of(i), *m))));
    }
    let dash = if band.is_some() { " stroke-dasharray=\"1.2 0.8\"" } else { "" };
    let _ = write!(s, "<path d=\"{}\" stroke=\"#c2410c\" stroke-width=\"0.45\" fill=\"none\"{dash}/></svg></div>", chart.path(own.iter().enumerate().map(|(i, v)| (x_of(i), *v))));
    s
}

fn kinematics_part(k: Option<&KinematicsPart<'_>>) -> String {
    let Some(k) = k else { return unavailable("No kinematics for this trial (no markers uploaded, or the estimate has not finished).") };
    let n = k.peers.len();
    let mut charts = String::new();
    let mut table = String::new();
    for (joint, joint_label) in JOINTS {
        for (plane, sign) in PLANES {
            let Some(own) = k.outcomes.joint_angles_deg.get(joint).and_then(|p| p.get(plane)) else { continue };
            let b = band(&k.peers, joint, plane);
            charts.push_str(&angle_chart(own, b.as_ref(), &format!("{joint_label}, {plane} ({sign})")));
            table.push_str(&phase_row(&k.outcomes.phase_means_deg, own, joint, joint_label, plane));
        }
    }
    let caption = if n >= 2 {
        format!("The blue band is the mean &plusmn; SD over this patient's {n} estimated trials of this side and condition; the dashed orange line is this trial.")
    } else {
        "One estimated trial of this side and condition: no mean &plusmn; SD band yet; the orange line is this trial.".into()
    };
    format!(
        "<p class=\"muted\">Joint angles over stance, degrees (marker set {}); dashed lines mark the phases. {caption}</p>\
<div class=\"charts\">{charts}</div><table><thead><tr><th style=\"width:32%\">Joint, plane</th><th class=\"n\">P1</th><th class=\"n\">P2</th>\
<th class=\"n\">P3</th><th class=\"n\">P4</th><th class=\"n\">Range</th></tr></thead><tbody>{table}</tbody></table>\
<p class=\"muted\">Phase means and range of motion over stance of this trial, degrees.</p>",
        esc(k.marker_set)
    )
}

fn phase_row(means: &PerJointPlane<std::collections::BTreeMap<String, f64>>, own: &[f64], joint: &str, joint_label: &str, plane: &str) -> String {
    let m = means.get(joint).and_then(|p| p.get(plane));
    let cell = |ph: &str| m.and_then(|m| m.get(ph)).map_or("-".into(), |v| num(*v, 1));
    let range = own.iter().copied().fold(f64::NEG_INFINITY, f64::max) - own.iter().copied().fold(f64::INFINITY, f64::min);
    format!(
        "<tr><td>{joint_label}, {plane}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>",
        cell("P1"),
        cell("P2"),
        cell("P3"),
        cell("P4"),
        num(range, 1)
    )
}

/// Mean of the P1-P3 differences of one joint and plane (the thesis
/// analyses P1-P3; P4, toe-off, excluded: docs/method.md 7).
fn p1_p3(differences: &Value, joint: &str, plane: &str) -> f64 {
    let d = &differences[joint][plane];
    let v: Vec<f64> = ["P1", "P2", "P3"].iter().filter_map(|p| d[*p].as_f64()).collect();
    if v.len() == 3 {
        v.iter().sum::<f64>() / 3.0
    } else {
        f64::NAN
    }
}

fn insoles_part(predictions: Option<&SweepResult>, recommendation: Option<&Value>) -> String {
    let mut s = String::new();
    match recommendation {
        Some(r) => {
            let st = &r["stiffness"];
            let verdict = if r["verdict"] == "achieved" { "meets the target" } else { "no stiffness in range meets the target; the closest is" };
            let _ = write!(
                s,
                "<p><b>Recommendation</b> ({verdict}): bending k<sub>B</sub> {} N m/rad, torsion k<sub>T</sub> {} N m/rad, over {} trial(s). {}</p>",
                num(st["bending"].as_f64().unwrap_or(f64::NAN), 1),
                num(st["torsion"].as_f64().unwrap_or(f64::NAN), 2),
                r["trials"].as_u64().unwrap_or(0),
                esc(r["message"].as_str().unwrap_or(""))
            );
        }
        None => s.push_str(&unavailable("No insole recommendation was requested for this patient.")),
    }
    let Some(p) = predictions else {
        s.push_str(&unavailable("No insole prediction for this trial."));
        return s;
    };
    let mut rows = String::new();
    for ins in &p.insoles {
        let _ = write!(rows, "<tr><td class=\"n\">{}</td><td class=\"n\">{}</td>", num(ins.bending, 0), num(ins.torsion, 1));
        for (joint, _) in &JOINTS[1..] {
            for (plane, _) in PLANES {
                let _ = write!(rows, "<td class=\"n\">{}</td>", num(p1_p3(&ins.differences, joint, plane), 2));
            }
        }
        rows.push_str("</tr>");
    }
    let _ = write!(
        s,
        "<table><thead><tr><th class=\"n\">k<sub>B</sub></th><th class=\"n\">k<sub>T</sub></th><th class=\"n\">CM sag.</th><th class=\"n\">CM cor.</th>\
<th class=\"n\">CM tra.</th><th class=\"n\">MF sag.</th><th class=\"n\">MF cor.</th><th class=\"n\">MF tra.</th></tr></thead><tbody>{rows}</tbody></table>\
<p class=\"muted\">Predicted insole &minus; barefoot, degrees, the mean of phases P1-P3 (P4, toe-off, excluded as in the thesis): \
CM calcaneus-midfoot, MF midfoot-forefoot; sagittal, coronal, transverse. Stiffness k<sub>B</sub> and k<sub>T</sub> in N m/rad. \
Simulated stances, not measurements.</p>"
    );
    s
}

fn calibration_part(k: Option<&KinematicsPart<'_>>, date: &dyn Fn(i64) -> String) -> String {
    match k.map(|k| k.calibration) {
        None => unavailable("No estimate: no calibration applies."),
        Some(None) => "<p>Uncalibrated: the estimate fitted the sole to this trial itself (docs/accuracy.md gives the accuracy either way).</p>".into(),
        Some(Some((id, when))) => format!(
            "<p>Calibrated with the patient's static trial {}{}: the sole fitted to that standing trial's pressure at its marker poses.</p>",
            esc(id),
            when.map_or(String::new(), |ms| format!(", uploaded {}", date(ms)))
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup() {
        assert_eq!(esc("<b a=\"x\">&'"), "&lt;b a=&quot;x&quot;&gt;&amp;&#39;");
    }

    #[test]
    fn viridis_ends_and_middle() {
        assert_eq!(viridis(0.0), "#440154");
        assert_eq!(viridis(1.0), "#fde725");
        assert_eq!(viridis(0.5), "#21918c");
        assert_eq!(viridis(f64::NAN), "#440154");
    }

    #[test]
    fn a_report_without_results_has_every_section() {
        let r = ReportInput {
            patient_ref: "<script>x</script>",
            body_mass_kg: 70.0,
            trial_id: "t1",
            side: "L",
            condition: "barefoot",
            uploaded_ms: 0,
            rendered_ms: 0,
            analysis: None,
            peak: None,
            kinematics: None,
            predictions: None,
            recommendation: None,
        };
        let html = render(&r);
        for id in ["patient", "pressure", "force", "arch", "kinematics", "insoles", "calibration"] {
            assert!(html.contains(&format!("<section id=\"{id}\">")), "{id}");
        }
        assert!(!html.contains("<script>"), "the pseudonym is escaped");
        assert!(html.contains("1970-01-01"));
    }

    #[test]
    fn the_band_is_mean_and_sample_sd() {
        let mut a = StanceOutcomes::from_frames(&PerJointPlane::new());
        let mut b = a.clone();
        a.joint_angles_deg.entry("j".into()).or_default().insert("p".into(), vec![1.0, 2.0]);
        b.joint_angles_deg.entry("j".into()).or_default().insert("p".into(), vec![3.0, 2.0]);
        let (m, s) = band(&[&a, &b], "j", "p").unwrap();
        assert_eq!(m, vec![2.0, 2.0]);
        assert!((s[0] - 2f64.sqrt()).abs() < 1e-12 && s[1] == 0.0);
        assert!(band(&[&a], "j", "p").is_none());
    }
}
