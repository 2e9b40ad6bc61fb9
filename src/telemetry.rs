//! Logs and metrics. Logs carry request ids and job ids, never patient
//! fields or file contents (handlers log ids and error codes only).
//! Metrics are kept in-process and rendered as Prometheus text at `/metrics`.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::Duration;

/// Install the tracing subscriber: `RUST_LOG` filter (default `info`),
/// JSON lines when `PODOKIN_LOG_JSON=1`.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,sqlx=warn"));
    let json = std::env::var("PODOKIN_LOG_JSON").is_ok_and(|v| v == "1");
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    let _ = if json { builder.json().try_init() } else { builder.try_init() };
}

/// Upper bounds of the latency histogram buckets, seconds.
const BUCKETS_S: [f64; 12] = [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 5.0, 30.0];

#[derive(Default, Clone)]
struct Histogram {
    counts: [u64; BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

impl Histogram {
    fn observe(&mut self, seconds: f64) {
        for (c, &b) in self.counts.iter_mut().zip(BUCKETS_S.iter()) {
            if seconds <= b {
                *c += 1;
            }
        }
        self.count += 1;
        self.sum_s += seconds;
    }
}

#[derive(Default)]
struct Registry {
    requests: BTreeMap<(String, String, u16), Histogram>,
    jobs: BTreeMap<(String, String), Histogram>,
}

static REGISTRY: Mutex<Option<Registry>> = Mutex::new(None);

fn with_registry(f: impl FnOnce(&mut Registry)) {
    if let Ok(mut guard) = REGISTRY.lock() {
        f(guard.get_or_insert_with(Registry::default));
    }
}

/// Record one HTTP request: method, matched route template, status, duration.
pub fn observe_request(method: &str, route: &str, status: u16, elapsed: Duration) {
    with_registry(|r| {
        r.requests.entry((method.to_string(), route.to_string(), status)).or_default().observe(elapsed.as_secs_f64())
    });
}

/// Record one finished job attempt: kind, outcome, duration.
pub fn observe_job(kind: &str, outcome: &str, elapsed: Duration) {
    with_registry(|r| r.jobs.entry((kind.to_string(), outcome.to_string())).or_default().observe(elapsed.as_secs_f64()));
}

fn render_histogram(out: &mut String, name: &str, labels: &str, h: &Histogram) {
    for (c, b) in h.counts.iter().zip(BUCKETS_S.iter()) {
        out.push_str(&format!("{name}_bucket{{{labels},le=\"{b}\"}} {c}\n"));
    }
    out.push_str(&format!("{name}_bucket{{{labels},le=\"+Inf\"}} {}\n", h.count));
    out.push_str(&format!("{name}_sum{{{labels}}} {}\n", h.sum_s));
    out.push_str(&format!("{name}_count{{{labels}}} {}\n", h.count));
}

/// Prometheus text exposition of everything recorded, plus the queue depth.
pub fn render(queued: i64, running: i64) -> String {
    let mut out = String::new();
    out.push_str("# HELP podokin_http_request_duration_seconds HTTP requests by method, route and status.\n");
    out.push_str("# TYPE podokin_http_request_duration_seconds histogram\n");
    let mut jobs_text = String::new();
    with_registry(|r| {
        for ((m, route, s), h) in &r.requests {
            render_histogram(&mut out, "podokin_http_request_duration_seconds", &format!("method=\"{m}\",route=\"{route}\",status=\"{s}\""), h);
        }
        for ((kind, outcome), h) in &r.jobs {
            render_histogram(&mut jobs_text, "podokin_job_duration_seconds", &format!("kind=\"{kind}\",outcome=\"{outcome}\""), h);
        }
    });
    out.push_str("# HELP podokin_job_duration_seconds Job attempts by kind and outcome.\n");
    out.push_str("# TYPE podokin_job_duration_seconds histogram\n");
    out.push_str(&jobs_text);
    out.push_str("# HELP podokin_queue_depth Jobs waiting or running.\n# TYPE podokin_queue_depth gauge\n");
    out.push_str(&format!("podokin_queue_depth{{state=\"queued\"}} {queued}\npodokin_queue_depth{{state=\"running\"}} {running}\n"));
    out
}
