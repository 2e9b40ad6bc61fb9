//! Agreement of podokin's linear mixed model with statsmodels MixedLM
//! (issue 7, "Done means"): for each fixture in tests/fixtures/lmm and both
//! REML and ML, tests/python/lmm_reference.py fits the same formula with
//! statsmodels and prints its results; this test compares
//! - fixed effects to 1e-6 relative,
//! - random-intercept and residual variances to 1e-4 relative
//!   (statsmodels' optimiser tolerance; at the boundary σ_b² = 0, relative
//!   to the residual variance),
//! - log-likelihood (same constants) to 1e-6 absolute (1e-5 at the
//!   boundary, where statsmodels stops at σ_b² ~ 4e-8 σ² on a slope), never
//!   below statsmodels' (ours is the optimum of the same criterion),
//! - SEs to sqrt(diag((X'V⁻¹X)⁻¹)) evaluated in numpy with statsmodels'
//!   variances, to 1e-4 relative (the variances' tolerance propagates);
//! - df (n - p) exactly, and p-values to scipy's Student t at those SEs.
//!
//! Python: $PODOKIN_PYTHON if set, else the path printed by
//! `bash tests/python/ensure_venv.sh`. PODOKIN_SKIP_PYTHON=1 skips (and says so).

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use podokin::stats::{fit_formula, read_csv, Method};

const FIXTURES: &[(&str, &str)] = &[
    ("balanced_oneway.csv", "y ~ 1 + (1 | Subject)"),
    (
        "thesis_design.csv",
        "forefoot_adduction_p2p3_deg ~ 1 + Condition + Side + (1 | Subject)",
    ),
    ("unbalanced.csv", "y ~ 1 + Condition + Side + (1 | Subject)"),
    (
        "unbalanced_covariate.csv",
        "y ~ 1 + C(Condition, Treatment('shoe')) + speed + (1 | Subject)",
    ),
    ("small_variance.csv", "y ~ 1 + Treatment + (1 | Group)"),
    (
        "stiffness_levels.csv",
        "y ~ 1 + C(stiffness) + Side + (1 | Subject)",
    ),
    ("boundary.csv", "y ~ 1 + Condition + (1 | Subject)"),
    (
        "between_subject.csv",
        "y ~ 1 + C(Arch, Treatment('normal')) + Condition + (1 | Subject)",
    ),
];

/// Fixtures whose random-intercept variance estimate is exactly 0: ours
/// reports 0 with `boundary`, statsmodels' optimiser stops near 0 (~4e-8
/// of the residual variance), so that variance is compared absolutely.
const BOUNDARY_FIXTURES: &[&str] = &["boundary.csv"];

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn python() -> String {
    if let Ok(p) = std::env::var("PODOKIN_PYTHON") {
        if !p.trim().is_empty() {
            return p;
        }
    }
    let script = manifest().join("tests/python/ensure_venv.sh");
    let out = Command::new("bash")
        .arg(&script)
        .current_dir(manifest())
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", script.display()));
    assert!(
        out.status.success(),
        "{} failed (set PODOKIN_PYTHON or PODOKIN_SKIP_PYTHON=1): {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map(|l| l.trim().to_string())
        .expect("ensure_venv.sh printed no python path")
}

const METHODS: [(Method, &str); 2] = [(Method::Reml, "reml"), (Method::Ml, "ml")];

fn fixture_path(file: &str) -> PathBuf {
    manifest().join("tests/fixtures/lmm").join(file)
}

/// statsmodels' results for every fixture x method, in that order, from
/// one Python process.
fn references(python: &str) -> Vec<serde_json::Value> {
    let jobs: Vec<serde_json::Value> = FIXTURES
        .iter()
        .flat_map(|(file, formula)| {
            METHODS.iter().map(move |(_, name)| {
                serde_json::json!({"path": fixture_path(file), "formula": formula, "method": name})
            })
        })
        .collect();
    let mut child = Command::new(python)
        .arg(manifest().join("tests/python/lmm_reference.py"))
        .arg("batch")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e}"));
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(serde_json::to_string(&jobs).expect("jobs").as_bytes())
        .expect("write jobs");
    let out = child.wait_with_output().expect("lmm_reference.py");
    assert!(
        out.status.success(),
        "lmm_reference.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let results: Vec<serde_json::Value> =
        serde_json::from_slice(&out.stdout).expect("reference JSON");
    assert_eq!(results.len(), jobs.len());
    results
}

fn numbers(v: &serde_json::Value, key: &str) -> Vec<f64> {
    v[key]
        .as_array()
        .expect(key)
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn agrees_with_statsmodels_mixedlm() {
    if std::env::var("PODOKIN_SKIP_PYTHON").as_deref() == Ok("1") {
        println!("PODOKIN_SKIP_PYTHON=1: skipped the statsmodels comparison");
        return;
    }
    let python = python();
    let mut sm_results = references(&python).into_iter();
    let mut worst = [0.0_f64; 5];
    for &(file, formula) in FIXTURES {
        let path = fixture_path(file);
        let text = std::fs::read_to_string(&path).expect("fixture");
        let data = read_csv(&text).expect("csv");
        for (method, name) in METHODS {
            let ours = fit_formula(&data, formula, method).expect("fit");
            let sm = sm_results.next().expect("one result per job");
            let terms: Vec<String> = sm["terms"]
                .as_array()
                .unwrap()
                .iter()
                .map(|t| t.as_str().unwrap().to_string())
                .collect();
            let our_terms: Vec<String> = ours.fixed.iter().map(|f| f.term.clone()).collect();
            assert_eq!(our_terms, terms, "{file} {name}: term names");
            assert_eq!(ours.n_obs as i64, sm["n_obs"].as_i64().unwrap());
            assert_eq!(ours.n_groups as i64, sm["n_groups"].as_i64().unwrap());

            let fe = numbers(&sm, "fe_params");
            let se = numbers(&sm, "se_fitlme");
            let cov_re = sm["cov_re"].as_f64().unwrap();
            let scale = sm["scale"].as_f64().unwrap();
            let llf = sm["llf"].as_f64().unwrap();
            // p-values: scipy's t with df n - p at statsmodels' t; the t
            // statistics differ by ~1e-8, so 1e-5 relative (absolute for
            // p below 1e-300, where scipy underflows).
            let p_ref = numbers(&sm, "p_fitlme");
            let df_ref = sm["df_residual"].as_f64().unwrap();
            for (f, p) in ours.fixed.iter().zip(&p_ref) {
                assert_eq!(f.df, df_ref, "{file} {name}: df");
                let ok = if *p > 1e-300 {
                    rel(f.p, *p) < 1e-5
                } else {
                    f.p < 1e-290
                };
                assert!(ok, "{file} {name} {}: p {} vs scipy {p}", f.term, f.p);
            }
            let d_fe = ours
                .fixed
                .iter()
                .zip(&fe)
                .map(|(f, b)| rel(f.estimate, *b))
                .fold(0.0, f64::max);
            let d_se = ours
                .fixed
                .iter()
                .zip(&se)
                .map(|(f, b)| rel(f.se, *b))
                .fold(0.0, f64::max);
            let at_boundary = BOUNDARY_FIXTURES.contains(&file);
            assert_eq!(ours.boundary, at_boundary, "{file} {name}: boundary flag");
            let d_re = if at_boundary {
                assert_eq!(ours.random_intercept_variance, 0.0);
                (ours.random_intercept_variance - cov_re).abs() / scale
            } else {
                rel(ours.random_intercept_variance, cov_re)
            };
            let d_scale = rel(ours.residual_variance, scale);
            let d_llf = ours.log_likelihood - llf;
            println!(
                "{file:26} {name:4}: fe {d_fe:.1e}  se {d_se:.1e}  var_re {d_re:.1e}  var_res {d_scale:.1e}  \
                 llf ours-sm {d_llf:+.1e}  (sigma_b2 {:.6}, sigma2 {:.6}, llf {:.6})",
                ours.random_intercept_variance, ours.residual_variance, ours.log_likelihood
            );
            assert!(
                d_fe < 1e-6,
                "{file} {name}: fixed effects differ by {d_fe:e} relative"
            );
            assert!(
                d_re < 1e-4,
                "{file} {name}: random-intercept variance differs by {d_re:e}"
            );
            assert!(
                d_scale < 1e-4,
                "{file} {name}: residual variance differs by {d_scale:e}"
            );
            assert!(d_se < 1e-4, "{file} {name}: SE differs by {d_se:e}");
            assert!(
                d_llf.abs() < if at_boundary { 1e-5 } else { 1e-6 },
                "{file} {name}: log-likelihood differs by {d_llf:e}"
            );
            assert!(
                d_llf > -1e-9,
                "{file} {name}: statsmodels found a higher likelihood"
            );
            for (k, d) in [d_fe, d_se, d_re, d_scale, d_llf.abs()]
                .into_iter()
                .enumerate()
            {
                worst[k] = worst[k].max(d);
            }
        }
    }
    println!(
        "worst over {} fixtures x 2 methods: fe {:.1e}, se {:.1e}, var_re {:.1e}, var_res {:.1e}, |llf| {:.1e}",
        FIXTURES.len(),
        worst[0],
        worst[1],
        worst[2],
        worst[3],
        worst[4]
    );
}
