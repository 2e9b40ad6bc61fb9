//! No patient fields and no file contents in logs: a full upload, ingest,
//! read and error flow runs with every log line captured (debug level), and
//! the capture is searched for the patient's pseudonym, the client's file
//! name and identifying text inside the uploaded file.
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, Backend, TestApp};
use reqwest::multipart::{Form, Part};
use serde_json::json;
use std::io::Write;
use std::sync::{Arc, Mutex};

#[derive(Clone, Default)]
struct Capture(Arc<Mutex<Vec<u8>>>);

impl Write for Capture {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn logs_hold_no_patient_data() {
    let capture = Capture::default();
    let writer = capture.clone();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new("debug"))
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .init();
    for backend in [Backend::Sqlite, Backend::Postgres] {
        let app = TestApp::spawn(backend).await;
        let pid = app.patient(&app.admin_key, "SECRET-REF-4711").await;
        // A pressure file with a [Customer] section naming the patient.
        let apd = String::from_utf8(footscan_walk()).unwrap();
        let with_customer = apd.replacen("[General]", "[Customer]\nName=Marguerite Yourcenar-Secret\nBirthdate=01.02.1903\n\n[General]", 1);
        assert_ne!(with_customer, apd);
        let form = Form::new()
            .part("pressure", Part::bytes(with_customer.into_bytes()).file_name("Marguerite_Yourcenar_CadCam_R1.apd"))
            .text("metadata", json!({"side": "R", "condition": "barefoot"}).to_string());
        let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(form).send().await.unwrap();
        assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
        let v: serde_json::Value = r.json().await.unwrap();
        let tid = v["trial"]["id"].as_str().unwrap().to_string();
        app.drain().await;
        for path in [format!("/v1/patients/{pid}"), format!("/v1/trials/{tid}"), format!("/v1/trials/{tid}/pressure-analysis")] {
            assert_eq!(app.client.get(app.url(&path)).bearer_auth(&app.admin_key).send().await.unwrap().status(), 200);
        }
        // Errors too: a broken file whose text holds a name.
        let form = Form::new()
            .part("pressure", Part::bytes(b"[General]\nName=Marguerite Yourcenar-Secret\n[Data]\nx\n".to_vec()).file_name("Marguerite.apd"))
            .text("metadata", json!({"side": "R"}).to_string());
        let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(form).send().await.unwrap();
        assert_eq!(r.status(), 422);
        let body = r.text().await.unwrap();
        assert!(!body.contains("Marguerite"), "problem bodies must not echo file contents: {body}");
        // footscan's Excel export (its sheet name and cells carry a person's
        // name) and the emed list (its File: line a dated path), whole and
        // cut short.
        let xls = std::fs::read(common::test_data("footscan-xls/footscan_test.xls")).unwrap();
        let emed = std::fs::read(common::test_data("novel-emed/emed_test.lst")).unwrap();
        for (bytes, status) in [(xls.clone(), 202), (emed.clone(), 202), (xls[..xls.len() / 2].to_vec(), 422), (emed[..emed.len() / 3].to_vec(), 422)] {
            let form = Form::new().part("pressure", Part::bytes(bytes)).text("metadata", json!({"side": "R"}).to_string());
            let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(form).send().await.unwrap();
            assert_eq!(r.status(), status, "{}", r.text().await.unwrap());
        }
        app.drain().await;
        // The stored file lost its [Customer] section.
        let stored: Vec<(Vec<u8>,)> = sqlx::query_as("SELECT content FROM trial_file").fetch_all(&app.db.pool).await.unwrap();
        assert_eq!(stored.len(), 3, "the APD, the workbook's recording and the emed list");
        for (content,) in stored {
            assert!(!String::from_utf8_lossy(&content).contains("Marguerite"));
        }
        app.stop().await;
    }
    let logs = String::from_utf8_lossy(&capture.0.lock().unwrap()).to_string();
    assert!(logs.contains("trial accepted"), "the capture holds the service's logs");
    // the whole birth date: "1903" alone also turns up in ports, ids and
    // durations (it failed CI once that way)
    for secret in ["SECRET-REF-4711", "Marguerite", "Yourcenar", "01.02.1903"] {
        assert!(!logs.contains(secret), "log lines contain `{secret}`");
    }
    // The workbook's person, read from its sheet name at run time
    // (`<Surname>_<Name> - <measurement> - <date>`), and the dates of both files.
    use calamine::Reader;
    let xls = std::fs::read(common::test_data("footscan-xls/footscan_test.xls")).unwrap();
    let sheet = calamine::Xls::new(std::io::Cursor::new(xls)).unwrap().sheet_names()[0].clone();
    let person: Vec<&str> = sheet.split(" - ").next().unwrap().split('_').filter(|w| w.len() >= 3).collect();
    assert!(!person.is_empty());
    for w in person {
        assert!(!logs.contains(w), "log lines contain a word of the workbook's person name");
    }
    assert!(!logs.contains("07-07-2011") && !logs.contains("20150225"), "log lines contain a measurement date");
}
