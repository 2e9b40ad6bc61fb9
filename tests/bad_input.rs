//! Bad input at scale: a seeded generator of corrupted pressure, marker,
//! force and metadata parts (truncations, byte flips, line deletions and
//! duplications, huge numbers, garbage) plus malformed API calls, sent over
//! HTTP. Every answer must be a 2xx or a documented 4xx problem body: zero
//! 5xx, zero panics, nothing stored for a rejected upload.
//! `PODOKIN_BAD_INPUT_CASES` sets the count (default 2000).
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, test_data, Backend, TestApp};
use rand::{Rng, SeedableRng};
use reqwest::multipart::{Form, Part};
use serde_json::json;

fn mutate(rng: &mut rand::rngs::StdRng, mut bytes: Vec<u8>) -> Vec<u8> {
    match rng.random_range(0..7) {
        0 => {
            let n = rng.random_range(0..=bytes.len());
            bytes.truncate(n);
        }
        1 => {
            for _ in 0..rng.random_range(1..20) {
                if !bytes.is_empty() {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] = rng.random();
                }
            }
        }
        2 | 3 => {
            let text = String::from_utf8_lossy(&bytes).to_string();
            let mut lines: Vec<&str> = text.lines().collect();
            if !lines.is_empty() {
                let i = rng.random_range(0..lines.len());
                if rng.random_bool(0.5) {
                    lines.remove(i);
                } else {
                    let l = lines[i];
                    lines.insert(i, l);
                }
            }
            bytes = lines.join("\n").into_bytes();
        }
        4 => {
            let text = String::from_utf8_lossy(&bytes).to_string();
            let huge = ["99999999999", "-1e308", "NaN", "inf", "1e400", "-0", "4294967297"][rng.random_range(0..7)];
            let digits: Vec<usize> = text.char_indices().filter(|(_, c)| c.is_ascii_digit()).map(|(i, _)| i).collect();
            if let Some(&i) = digits.get(rng.random_range(0..digits.len().max(1))) {
                let mut t = text.clone();
                t.replace_range(i..i + 1, huge);
                bytes = t.into_bytes();
            }
        }
        5 => bytes = (0..rng.random_range(0..4000)).map(|_| rng.random()).collect(),
        _ => {
            let i = rng.random_range(0..=bytes.len());
            let junk: Vec<u8> = (0..rng.random_range(1..200)).map(|_| rng.random()).collect();
            bytes.splice(i..i, junk);
        }
    }
    bytes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corrupted_uploads_and_calls_never_5xx() {
    let cases: usize = std::env::var("PODOKIN_BAD_INPUT_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(2000);
    let app = TestApp::spawn_with(Backend::Sqlite, |c| c.uploads.max_bytes = 5_000_000).await;
    let pid = app.patient(&app.admin_key, "fuzz").await;
    let sources: Vec<(&str, Vec<u8>)> = vec![
        ("pressure", footscan_walk()),
        ("pressure", std::fs::read(test_data("tekscan-asf/FrasP01L.asf")).unwrap()),
        ("pressure", std::fs::read(test_data("zebris-apd/MDwalk2_1.apd")).unwrap()),
        ("pressure", std::fs::read(test_data("novel-emed/emed_test.lst")).unwrap()),
        ("pressure", std::fs::read(test_data("footscan-xls/footscan_test.xls")).unwrap()),
        ("markers", std::fs::read(test_data("multisegment-running/S46_trial02.trc")).unwrap()),
        ("markers", std::fs::read(test_data("c3d/Eb015pi.c3d")).unwrap()),
        ("grf", std::fs::read(test_data("multisegment-running/S46_trial02_grf.mot")).unwrap()),
        ("metadata", json!({"side": "R", "condition": "barefoot", "marker_set": "none", "plate_pose": {"origin": [0, 0, 0], "row_axis": [1, 0, 0], "col_axis": [0, 0, 1]}, "stance": 0}).to_string().into_bytes()),
    ];
    let mut rng = rand::rngs::StdRng::seed_from_u64(20261213);
    let client = &app.client;
    let mut statuses = std::collections::BTreeMap::<u16, usize>::new();
    let mut accepted = 0;
    let mut pending = Vec::new();
    for case in 0..cases {
        let kind = rng.random_range(0..10);
        let key = app.admin_key.clone();
        let req = if kind < 7 {
            // An upload with one corrupted part.
            let (target, base) = &sources[rng.random_range(0..sources.len())];
            let corrupted = mutate(&mut rng, base.clone());
            let mut form = Form::new();
            let mut have_meta = false;
            if *target == "metadata" {
                form = form.part("metadata", Part::bytes(corrupted));
                have_meta = true;
                form = form.part("pressure", Part::bytes(footscan_walk()));
            } else {
                form = form.part(target.to_string(), Part::bytes(corrupted));
                if *target != "pressure" {
                    form = form.part("pressure", Part::bytes(footscan_walk()));
                }
            }
            if !have_meta {
                form = form.text("metadata", json!({"side": "R", "marker_set": "none"}).to_string());
            }
            client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&key).multipart(form)
        } else if kind == 7 {
            // Junk JSON bodies.
            let body = mutate(&mut rng, json!({"external_ref": format!("r{case}"), "body_mass_kg": 70.5, "height_m": 1.7}).to_string().into_bytes());
            client.post(app.url("/v1/patients")).bearer_auth(&key).header("content-type", "application/json").body(body)
        } else if kind == 8 {
            // Junk paths and queries.
            let junk: String = (0..rng.random_range(1..40)).map(|_| (b'!' + rng.random_range(0..90u8)) as char).filter(|c| *c != '#' && *c != '?').collect();
            let path = ["/v1/trials/", "/v1/jobs/", "/v1/patients/", "/v1/trials/x/pressure?frame=", "/v1/audit?after="][rng.random_range(0..5)];
            client.get(format!("{}{}{}", app.base, path, urlencode(&junk))).bearer_auth(&key)
        } else {
            // Broken multipart framing.
            let body = mutate(&mut rng, b"--B\r\nContent-Disposition: form-data; name=\"metadata\"\r\n\r\n{\"side\":\"R\"}\r\n--B--\r\n".to_vec());
            client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&key).header("content-type", "multipart/form-data; boundary=B").body(body)
        };
        pending.push(tokio::spawn(async move {
            let r = req.send().await.expect("server answered");
            let status = r.status().as_u16();
            let ct = r.headers().get("content-type").and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
            let body = r.text().await.unwrap_or_default();
            (status, ct, body)
        }));
        if pending.len() >= 8 || case + 1 == cases {
            for p in pending.drain(..) {
                let (status, ct, body) = p.await.unwrap();
                *statuses.entry(status).or_default() += 1;
                assert!(status < 500, "5xx: {status} {body}");
                if status >= 400 {
                    assert_eq!(ct, "application/problem+json", "{status}: {body}");
                    let v: serde_json::Value = serde_json::from_str(&body).expect("problem json");
                    assert!(v["code"].is_string() && v["detail"].is_string(), "{v}");
                } else if status == 202 {
                    accepted += 1;
                }
            }
        }
    }
    println!("bad input: {cases} requests, statuses {statuses:?}");
    // Rejected uploads stored nothing: trials equal accepted uploads.
    assert_eq!(app.count("trial").await, accepted);
    assert!(app.client.get(app.url("/healthz")).send().await.unwrap().status().is_success());
    // Ingest every accepted (mutated but parseable) trial: no job panics.
    app.drain().await;
    let (panics,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE error LIKE '%internal.panic%'").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(panics, 0);
    app.stop().await;
}

fn urlencode(s: &str) -> String {
    s.bytes().map(|b| if b.is_ascii_alphanumeric() { (b as char).to_string() } else { format!("%{b:02X}") }).collect()
}
