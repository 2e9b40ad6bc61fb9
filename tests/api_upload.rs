//! Trial uploads over HTTP on SQLite and Postgres: upload -> ingest ->
//! result, every broken variant a 4xx problem body with nothing stored,
//! idempotent re-posts.
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, problem, test_data, Backend, TestApp};
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};

fn form(pressure: Option<Vec<u8>>, markers: Option<Vec<u8>>, metadata: Option<Value>) -> Form {
    let mut f = Form::new();
    if let Some(p) = pressure {
        // A client file name holding a patient's name: never stored or echoed.
        f = f.part("pressure", Part::bytes(p).file_name("Jane_Doe_-_Session_1_-_CadCam_R1.apd"));
    }
    if let Some(m) = markers {
        f = f.part("markers", Part::bytes(m).file_name("Jane_Doe.trc"));
    }
    if let Some(m) = metadata {
        f = f.text("metadata", m.to_string());
    }
    f
}

async fn post_trial(app: &TestApp, pid: &str, f: Form) -> reqwest::Response {
    app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(f).send().await.unwrap()
}

async fn assert_nothing_stored(app: &TestApp) {
    for t in ["trial", "trial_file", "job", "result"] {
        assert_eq!(app.count(t).await, 0, "table {t} must stay empty");
    }
}

async fn upload_ingest_result(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "P-7").await;
    let apd = footscan_walk();
    let r = post_trial(&app, &pid, form(Some(apd.clone()), None, Some(json!({"side": "R", "condition": "barefoot"})))).await;
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.unwrap();
    assert!(!v.to_string().contains("Jane"), "client file names are never echoed");
    let trial_id = v["trial"]["id"].as_str().unwrap().to_string();
    let job_id = v["job"]["id"].as_str().unwrap().to_string();
    assert_eq!(v["job"]["kind"], "ingest");
    assert_eq!(v["job"]["state"], "queued");
    assert_eq!(v["job"]["queue_position"], 0);
    assert_eq!(v["trial"]["parse_summary"]["pressure"]["rows"], 40);
    assert_eq!(v["trial"]["parse_summary"]["pressure"]["frames"], 100);
    // Not computed yet.
    let r = app.client.get(app.url(&format!("/v1/trials/{trial_id}/pressure-analysis"))).bearer_auth(&app.admin_key).send().await.unwrap();
    problem(r, 409, "result.pending").await;
    assert_eq!(app.drain().await, 1);
    let job: Value = app.client.get(app.url(&format!("/v1/jobs/{job_id}"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    assert_eq!(job["state"], "succeeded", "{job}");
    assert_eq!(job["progress"], 1.0);
    let a: Value = app.client.get(app.url(&format!("/v1/trials/{trial_id}/pressure-analysis"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    let text = a.to_string();
    assert!(text.contains("arch"), "analysis has an arch index: {}", &text[..text.len().min(400)]);
    // The stored file: SHA-256 of the original, no client name.
    let t: Value = app.client.get(app.url(&format!("/v1/trials/{trial_id}"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    let sha = podokin::store::hex(&<sha2::Sha256 as sha2::Digest>::digest(&apd));
    assert_eq!(t["files"][0]["sha256_original"], sha.as_str());
    assert_eq!(t["files"][0]["part"], "pressure");
    // Frames on request.
    let f: Value = app.client.get(app.url(&format!("/v1/trials/{trial_id}/pressure?frame=40"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    assert_eq!(f["pressure_pa"].as_array().unwrap().len(), 40);
    let r = app.client.get(app.url(&format!("/v1/trials/{trial_id}/pressure?frame=999"))).bearer_auth(&app.admin_key).send().await.unwrap();
    let p = problem(r, 422, "query.invalid").await;
    assert_eq!(p["frame"], 999);
    let bin = app.client.get(app.url(&format!("/v1/trials/{trial_id}/pressure?format=binary"))).bearer_auth(&app.admin_key).send().await.unwrap().bytes().await.unwrap();
    assert_eq!(bin.len(), 20 + 4 * 100 + 4 * 100 * 40 * 20);
    app.stop().await;
}

async fn real_files_upload_and_ingest(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "P-8").await;
    for (file, side) in [("tekscan-asf/FrasP01L.asf", "L"), ("zebris-apd/MDwalk2_1.apd", "R"), ("novel-emed/emed_test.lst", "R"), ("footscan-xls/footscan_test.xls", "R")] {
        let bytes = std::fs::read(test_data(file)).unwrap();
        let r = post_trial(&app, &pid, form(Some(bytes), None, Some(json!({"side": side, "condition": "shoe"})))).await;
        assert_eq!(r.status(), 202, "{file}: {}", r.text().await.unwrap());
    }
    let trc = std::fs::read(test_data("trc/walk.trc")).unwrap();
    let r = post_trial(&app, &pid, form(Some(footscan_walk()), Some(trc), Some(json!({"side": "R", "marker_set": "none"})))).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    app.drain().await;
    let (ok,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE state = 'succeeded'").fetch_one(&app.db.pool).await.unwrap();
    let errors: Vec<(Option<String>,)> = sqlx::query_as("SELECT error FROM job WHERE state <> 'succeeded'").fetch_all(&app.db.pool).await.unwrap();
    assert_eq!(ok, 5, "{errors:?}");
    // The Tekscan file's FILENAME field (a source path) was removed before storage.
    let (content,): (Vec<u8>,) = sqlx::query_as("SELECT content FROM trial_file WHERE format = 'tekscan_asf'").fetch_one(&app.db.pool).await.unwrap();
    assert!(!String::from_utf8_lossy(&content).contains("FILENAME"));
    // The emed file's File: path (it names the measurement's date) likewise.
    let (content,): (Vec<u8>,) = sqlx::query_as("SELECT content FROM trial_file WHERE format = 'novel_emed'").fetch_one(&app.db.pool).await.unwrap();
    let text = String::from_utf8_lossy(&content);
    assert!(!text.contains("File:") && !text.contains("20150225") && text.contains("Pict-No."));
    // The footscan workbook is stored as an APD written from its recording
    // (parsed in a child process): no name, no date, no workbook.
    let (content,): (Vec<u8>,) = sqlx::query_as("SELECT content FROM trial_file WHERE format = 'footscan_xls'").fetch_one(&app.db.pool).await.unwrap();
    let text = String::from_utf8_lossy(&content);
    assert!(text.starts_with("[General]") && !text.contains("Patient") && !text.contains("07-07-2011") && !text.contains("Barefoot"));
    app.stop().await;
}

async fn broken_uploads_store_nothing(b: Backend) {
    let app = TestApp::spawn_with(b, |c| c.uploads.max_bytes = 2_000_000).await;
    let pid = app.patient(&app.admin_key, "P-9").await;
    let meta = json!({"side": "R"});
    // Malformed multipart.
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key)
        .header("content-type", "multipart/form-data; boundary=XYZ").body("--XYZ\r\nContent-Disposition: form-data; name=\"pressure\"\r\n\r\nabc").send().await.unwrap();
    problem(r, 400, "upload.malformed").await;
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).body("not multipart").send().await.unwrap();
    problem(r, 400, "upload.malformed").await;
    // Missing parts.
    let v = problem(post_trial(&app, &pid, form(Some(footscan_walk()), None, None)).await, 422, "upload.missing_part").await;
    assert_eq!(v["part"], "metadata");
    let v = problem(post_trial(&app, &pid, form(None, None, Some(meta.clone()))).await, 422, "upload.missing_part").await;
    assert_eq!(v["part"], "pressure");
    // Wrong JSON fields.
    let v = problem(post_trial(&app, &pid, form(Some(footscan_walk()), None, Some(json!({"side": "left"})))).await, 422, "metadata.invalid").await;
    assert_eq!(v["field"], "side");
    let v = problem(post_trial(&app, &pid, form(Some(footscan_walk()), None, Some(json!({"side": "R", "plate_pose": {"origin": [0, 0, 0], "row_axis": [2, 0, 0], "col_axis": [0, 0, 1]}})))).await, 422, "metadata.invalid").await;
    assert_eq!(v["field"], "plate_pose.row_axis");
    let v = problem(post_trial(&app, &pid, form(Some(footscan_walk()), None, Some(json!({"side": "R", "patient_name": "x"})))).await, 422, "metadata.invalid").await;
    assert_eq!(v["field"], "patient_name");
    // A pressure file that does not parse: part and line named.
    let mut bad = footscan_walk();
    let text = String::from_utf8(bad.clone()).unwrap();
    let cut = text.find("[Data1]").unwrap_or(text.len() / 2) + 20;
    bad.truncate(cut);
    bad.extend_from_slice(b"\tnot-a-number\n");
    let v = problem(post_trial(&app, &pid, form(Some(bad), None, Some(meta.clone()))).await, 422, "pressure.parse").await;
    assert_eq!(v["part"], "pressure");
    assert!(v["line"].as_u64().unwrap() > 1, "{v}");
    assert!(!v.to_string().contains("Jane"));
    let v = problem(post_trial(&app, &pid, form(Some(b"\x00\x01garbage".to_vec()), None, Some(meta.clone()))).await, 422, "pressure.parse").await;
    assert_eq!(v["part"], "pressure");
    // Markers: unparsable, or missing the PiGe markers.
    let v = problem(post_trial(&app, &pid, form(Some(footscan_walk()), Some(b"PathFileType\t4\n".to_vec()), Some(meta.clone()))).await, 422, "markers.parse").await;
    assert_eq!(v["part"], "markers");
    let trc = std::fs::read(test_data("trc/walk.trc")).unwrap();
    let v = problem(post_trial(&app, &pid, form(Some(footscan_walk()), Some(trc), Some(json!({"side": "R", "marker_set": "pige"})))).await, 422, "markers.missing").await;
    assert!(v["detail"].as_str().unwrap().contains("CMTII"), "{v}");
    // Markers in the wrong units: millimetre values declared as metres.
    let trc = String::from_utf8(std::fs::read(test_data("multisegment-running/S46_trial02.trc")).unwrap()).unwrap();
    let wrong = trc.replacen("\t80\t41\tmm\t", "\t80\t41\tm\t", 1);
    assert_ne!(wrong, trc);
    let v = problem(post_trial(&app, &pid, form(Some(footscan_walk()), Some(wrong.into_bytes()), Some(json!({"side": "R", "marker_set": "none"})))).await, 422, "markers.units").await;
    assert_eq!(v["part"], "markers");
    assert_eq!(v["frame"], 0);
    // Unknown part.
    let f = form(Some(footscan_walk()), None, Some(meta.clone())).part("photo", Part::bytes(vec![1, 2, 3]));
    let v = problem(post_trial(&app, &pid, f).await, 422, "upload.unknown_part").await;
    assert_eq!(v["part"], "photo");
    // Oversize.
    let big = vec![b'x'; 2_500_000];
    let r = post_trial(&app, &pid, form(Some(big), None, Some(meta.clone()))).await;
    problem(r, 413, "upload.too_large").await;
    // Unknown patient / other clinic.
    let r = post_trial(&app, "no-such-patient", form(Some(footscan_walk()), None, Some(meta.clone()))).await;
    problem(r, 404, "not_found").await;
    assert_nothing_stored(&app).await;
    app.stop().await;
}

async fn idempotent_repost(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "P-10").await;
    let mut ids = Vec::new();
    for _ in 0..3 {
        let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key)
            .header("Idempotency-Key", "upload-2026-12-13-001")
            .multipart(form(Some(footscan_walk()), None, Some(json!({"side": "L"})))).send().await.unwrap();
        assert_eq!(r.status(), 202);
        let v: Value = r.json().await.unwrap();
        ids.push((v["trial"]["id"].as_str().unwrap().to_string(), v["job"]["id"].as_str().unwrap().to_string()));
    }
    assert!(ids.windows(2).all(|w| w[0] == w[1]), "{ids:?}");
    assert_eq!(app.count("trial").await, 1);
    assert_eq!(app.count("job").await, 1);
    app.stop().await;
}

/// The synthetic walk in podokin's CSV and JSON layouts (src/formats/plain.rs).
fn plain_layouts() -> (Vec<u8>, Vec<u8>) {
    let apd = footscan_walk();
    let rec = podokin::formats::read_pressure(&apd, None).unwrap().recording;
    let g = &rec.grid;
    let mut csv = format!("podokin-pressure-csv,1\nunits,kPa\nrows,{}\ncols,{}\nrow_pitch_m,{}\ncol_pitch_m,{}\n# free text is removed\nframes\n", g.rows, g.cols, g.row_pitch_m, g.col_pitch_m);
    let mut frames = Vec::new();
    for k in 0..rec.frame_count() {
        let kpa: Vec<f64> = rec.frame(k).iter().map(|p| p / 1000.0).collect();
        csv.push_str(&format!("{},{}\n", rec.times_s[k], kpa.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")));
        frames.push(kpa);
    }
    let json = json!({"podokin_pressure": 1, "units": "kPa", "rows": g.rows, "cols": g.cols, "row_pitch_m": g.row_pitch_m,
        "col_pitch_m": g.col_pitch_m, "times_s": rec.times_s, "frames": frames});
    (csv.into_bytes(), json.to_string().into_bytes())
}

/// Every accepted format uploads and ingests: podokin CSV and JSON pressure,
/// C3D markers, an OpenSim GRF with its TRC.
async fn every_format_uploads_and_ingests(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "P-11").await;
    let (csv, js) = plain_layouts();
    for p in [csv, js] {
        let r = post_trial(&app, &pid, form(Some(p), None, Some(json!({"side": "R"})))).await;
        assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    }
    let c3d = std::fs::read(test_data("c3d/Gait.c3d")).unwrap();
    let r = post_trial(&app, &pid, form(Some(footscan_walk()), Some(c3d), Some(json!({"side": "R", "marker_set": "none"})))).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    // C3D force plates as the grf part (Eb015pi.c3d: two type-2 plates).
    let c3d_plates = std::fs::read(test_data("c3d/Eb015pi.c3d")).unwrap();
    let f = form(Some(footscan_walk()), None, Some(json!({"side": "R", "marker_set": "none"}))).part("grf", Part::bytes(c3d_plates));
    let r = post_trial(&app, &pid, f).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["trial"]["parse_summary"]["grf"]["plates"], 2);
    let trc = std::fs::read(test_data("multisegment-running/S46_trial02.trc")).unwrap();
    let grf = std::fs::read(test_data("multisegment-running/S46_trial02_grf.mot")).unwrap();
    let f = form(Some(footscan_walk()), Some(trc), Some(json!({"side": "R", "marker_set": "none"})))
        .part("grf", Part::bytes(grf).file_name("S46.mot"));
    let r = post_trial(&app, &pid, f).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    let v: Value = r.json().await.unwrap();
    assert!(v["trial"]["parse_summary"]["grf"]["samples"].as_u64().unwrap() > 100);
    app.drain().await;
    let (ok,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE state = 'succeeded'").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(ok, 5);
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial_file").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(n, 2 + 2 + 2 + 3);
    // The CSV's comment line was removed before storage.
    let (content,): (Vec<u8>,) = sqlx::query_as("SELECT content FROM trial_file WHERE format = 'podokin_csv'").fetch_one(&app.db.pool).await.unwrap();
    assert!(!String::from_utf8_lossy(&content).contains("free text"));
    app.stop().await;
}

/// issue 19's real files over HTTP: the footscan workbook's pressure
/// analysis gives the force its values sum to (735.3 N at frame 70, within
/// 1 %), 500 Hz, 329 frames, and the person named in its sheet appears in no
/// response and no database row (the name is read from the sheet at run
/// time); the emed list gives its own per-picture total (818.63 N at
/// picture 62, within 0.5 %), 10 ms per picture.
async fn footscan_workbook_and_emed_over_http(b: Backend) {
    use calamine::Reader;
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "XLS-3").await;
    let xls = std::fs::read(test_data("footscan-xls/footscan_test.xls")).unwrap();
    let sheet = calamine::Xls::new(std::io::Cursor::new(xls.clone())).unwrap().sheet_names()[0].clone();
    // the sheet's name is `<Surname>_<Name> - <measurement> - <date>`
    let person: Vec<String> = sheet.split(" - ").next().unwrap().split('_').filter(|w| w.len() >= 3).map(String::from).collect();
    assert!(!person.is_empty());
    let mut seen = String::new();
    for (bytes, peak_n, tol, rate_hz, frames, name) in [
        (xls, 735.3, 0.01, 500.0, 329, "footscan xls"),
        (std::fs::read(test_data("novel-emed/emed_test.lst")).unwrap(), 818.63, 0.005, 100.0, 106, "emed"),
    ] {
        let r = post_trial(&app, &pid, form(Some(bytes), None, Some(json!({"side": "R"})))).await;
        let text = r.text().await.unwrap();
        seen.push_str(&text);
        let v: Value = serde_json::from_str(&text).unwrap();
        let tid = v["trial"]["id"].as_str().unwrap().to_string();
        let summary = &v["trial"]["parse_summary"]["pressure"];
        assert_eq!(summary["frames"], frames, "{name}: {summary}");
        assert!((summary["rate_hz"].as_f64().unwrap() - rate_hz).abs() < 1e-6, "{name}: {summary}");
        app.drain().await;
        for path in [format!("/v1/trials/{tid}"), format!("/v1/trials/{tid}/pressure-analysis"), format!("/v1/patients/{pid}")] {
            let text = app.client.get(app.url(&path)).bearer_auth(&app.admin_key).send().await.unwrap().text().await.unwrap();
            seen.push_str(&text);
        }
        let a: Value = app.client.get(app.url(&format!("/v1/trials/{tid}/pressure-analysis"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
        let peak = a["chosen_stance"]["peak_force_n"].as_f64().unwrap_or_else(|| panic!("{name}: {a}"));
        assert!((peak - peak_n).abs() <= tol * peak_n, "{name}: peak {peak} N against {peak_n}");
    }
    let rows: Vec<(String, String)> = sqlx::query_as("SELECT CAST(metadata AS TEXT), CAST(parse_summary AS TEXT) FROM trial").fetch_all(&app.db.pool).await.unwrap();
    let files: Vec<(String, Vec<u8>)> = sqlx::query_as("SELECT CAST(removed_fields AS TEXT), content FROM trial_file").fetch_all(&app.db.pool).await.unwrap();
    let jobs: Vec<(String, Option<String>)> = sqlx::query_as("SELECT CAST(params AS TEXT), CAST(error AS TEXT) FROM job").fetch_all(&app.db.pool).await.unwrap();
    let results: Vec<(String,)> = sqlx::query_as("SELECT CAST(content AS TEXT) FROM result").fetch_all(&app.db.pool).await.unwrap();
    for (a, b) in rows {
        seen.push_str(&a);
        seen.push_str(&b);
    }
    for (a, c) in files {
        seen.push_str(&a);
        seen.push_str(&String::from_utf8_lossy(&c));
    }
    for (a, e) in jobs {
        seen.push_str(&a);
        seen.push_str(&e.unwrap_or_default());
    }
    for (c,) in results {
        seen.push_str(&c);
    }
    assert!(seen.len() > 100_000, "the responses and rows were read");
    for w in &person {
        assert!(!seen.contains(w.as_str()), "a word of the sheet's name appears in a response or a row");
    }
    assert!(!seen.contains("07-07-2011") && !seen.contains("20150225"), "a measurement date appears");
    app.stop().await;
}

/// A damaged workbook, and one whose isolated reader dies, are 422s naming
/// the pressure part; nothing is stored.
async fn broken_workbooks_store_nothing(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "XLS-1").await;
    let real = std::fs::read(test_data("footscan-xls/footscan_test.xls")).unwrap();
    let meta = json!({"side": "R"});
    let v = problem(post_trial(&app, &pid, form(Some(real[..real.len() / 2].to_vec()), None, Some(meta.clone()))).await, 422, "pressure.parse").await;
    assert_eq!(v["part"], "pressure");
    assert!(v["line"].is_null(), "the file as a whole: {v}");
    assert!(v["detail"].as_str().unwrap().contains(".xls"), "{v}");
    // the emed list truncated, garbled, header only, and an empty part
    let emed = std::fs::read(test_data("novel-emed/emed_test.lst")).unwrap();
    let mut garbled = emed.clone();
    garbled[emed.len() / 2..emed.len() / 2 + 40].fill(b'#');
    let header_only: Vec<u8> = emed.split(|&b| b == b'\n').take(11).collect::<Vec<_>>().join(&b'\n');
    for (name, bytes) in [("truncated", emed[..emed.len() / 3].to_vec()), ("garbled", garbled), ("header only", header_only), ("empty", Vec::new())] {
        let r = post_trial(&app, &pid, form(Some(bytes), None, Some(meta.clone()))).await;
        let status = r.status().as_u16();
        let v: Value = r.json().await.unwrap();
        assert!(status == 422 && v["part"] == "pressure", "emed {name}: {status} {v}");
    }
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(n, 0, "nothing stored");
    app.stop().await;
    // the reader process dies (as a limit would kill it): a 422, not a 5xx
    let app = TestApp::spawn_with(b, |c| c.uploads.pressure_reader_exe = Some("/bin/false".into())).await;
    let pid = app.patient(&app.admin_key, "XLS-2").await;
    let v = problem(post_trial(&app, &pid, form(Some(real), None, Some(meta))).await, 422, "pressure.parse").await;
    assert!(v["detail"].as_str().unwrap().contains("stopped"), "{v}");
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(n, 0, "nothing stored");
    app.stop().await;
}

/// What `podokin synth` writes is accepted and ingested unchanged.
async fn synth_trial_ingests_unchanged(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "SYN-1").await;
    let dir = common::TempDir::new("synth");
    podokin::trial_folder::run_cli(&dir.0, 7, 1, None, None).expect("synth");
    let read = |name: &str| std::fs::read(dir.0.join(name)).unwrap();
    let f = Form::new()
        .part("pressure", Part::bytes(read("pressure.apd")))
        .part("markers", Part::bytes(read("markers.trc")))
        .part("grf", Part::bytes(read("grf.mot")))
        .text("metadata", String::from_utf8(read("metadata.json")).unwrap());
    let r = post_trial(&app, &pid, f).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["trial"]["parse_summary"]["markers"]["markers"], 16);
    app.drain().await;
    let tid = v["trial"]["id"].as_str().unwrap();
    let jobs: Vec<(String, String)> = sqlx::query_as("SELECT kind, state FROM job WHERE trial_id = $1 ORDER BY created_ms").bind(tid).fetch_all(&app.db.pool).await.unwrap();
    assert_eq!(jobs[0], ("ingest".to_string(), "succeeded".to_string()), "{jobs:?}");
    let a: Value = app.client.get(app.url(&format!("/v1/trials/{tid}/pressure-analysis"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    assert!(a["chosen_stance"].is_object(), "one stance found");
    app.stop().await;
}

both_backends!(synth_trial_ingests_unchanged, upload_ingest_result, real_files_upload_and_ingest, broken_uploads_store_nothing, broken_workbooks_store_nothing, footscan_workbook_and_emed_over_http, idempotent_repost, every_format_uploads_and_ingests);
