//! The `podokin` command line. Other tools drive these commands: keep their
//! names and flags stable.

use crate::config::Config;
use crate::store::Db;
use clap::{Args, Parser, Subcommand};
use std::time::Duration;

pub mod accuracy;
mod estimate;
pub mod moments;
pub mod family;
pub mod landmarks;
pub mod ligaments;
pub mod segments;
pub mod predict;
pub mod study;
pub use estimate::{CalibrateArgs, EstimateArgs};

/// podokin: plantar pressure + four markers to foot kinematics and insole predictions.
#[derive(Debug, Parser)]
#[command(name = "podokin", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the HTTP API with an in-process worker pool.
    Serve(ServeArgs),
    /// Run workers only (for other machines sharing one Postgres).
    Worker(WorkerArgs),
    /// Apply database migrations.
    Migrate(DbArgs),
    /// Manage clinics and their admin keys.
    Clinic {
        /// What to do.
        #[command(subcommand)]
        action: ClinicAction,
    },
    /// Print the OpenAPI document.
    Openapi,
    /// The foot model: show it, export it as .osim, write marker positions for a motion.
    Model {
        /// What to do.
        #[command(subcommand)]
        action: ModelAction,
    },
    /// Write synthetic trials with known truth: pressure (footscan APD),
    /// markers (TRC), true motion (.mot), metadata and truth JSON.
    Synth(SynthArgs),
    /// Estimate the 14 coordinates over a trial's stance from pressure and markers.
    Estimate(EstimateArgs),
    /// Calibrate a patient's sole from a static standing trial (pressure + every marker).
    Calibrate(CalibrateArgs),
    /// Predict insole effects: barefoot plus each (k_B, k_T) as forward simulations over stance.
    Predict(PredictArgs),
    /// Joint moments (Nm/kg) of a trial directory (pressure.apd, grf.mot, kinematics.mot or truth.mot).
    Moments(MomentsArgs),
    /// Each ligament's elongation over stance (% of its neutral length) of a trial directory (kinematics.mot or truth.mot).
    Ligaments(ligaments::LigamentsArgs),
    /// Benchmarks that print figures.
    Bench {
        /// Which.
        #[command(subcommand)]
        which: BenchWhich,
    },
    /// Fit a linear mixed model `y ~ 1 + A + B + (1 | G)` to a CSV file.
    Lmm(LmmArgs),
    /// Studies over generated cohorts.
    Study {
        /// Which.
        #[command(subcommand)]
        which: StudyWhich,
    },
    /// Internal: parse an Excel workbook from stdin for the API, in a
    /// process of its own with memory and CPU limits (`crate::isolate`).
    #[command(hide = true)]
    ReadPressureIsolated,
}

/// `podokin study` subcommands.
#[derive(Debug, Subcommand)]
pub enum StudyWhich {
    /// The insole study (thesis chapter 6): generated subjects with a static
    /// trial each, their walking trials estimated (PiGe, calibrated) and
    /// simulated with every insole, a mixed model per joint x plane x phase
    /// (P1-P3); writes study.json, study.csv and study.html.
    Insoles(study::StudyInsolesArgs),
}

/// `model` actions.
#[derive(Debug, Subcommand)]
pub enum ModelAction {
    /// Print the model's bodies, joints, coordinates and markers.
    Show {
        /// `builtin`, `builtin15` (the 15-DOF variant) or an OpenSim `.osim` file.
        #[arg(long, default_value = "builtin")]
        model: String,
    },
    /// Write the model as an OpenSim 4 `.osim` file.
    Export {
        /// `builtin`, `builtin15` (the 15-DOF variant) or an OpenSim `.osim` file.
        #[arg(long, default_value = "builtin")]
        model: String,
        /// Output path.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Write the model's marker positions (m) for every row of an OpenSim motion file as TRC.
    Markers {
        /// OpenSim `.mot` (columns named after the coordinates; `inDegrees=yes` for degrees).
        #[arg(long)]
        motion: std::path::PathBuf,
        /// `builtin`, `builtin15` (the 15-DOF variant) or an OpenSim `.osim` file.
        #[arg(long, default_value = "builtin")]
        model: String,
        /// Output TRC path.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Write a model's anatomical landmarks (mm, lab frame at zero
    /// coordinates) in the builder's schema (docs/model-building.md).
    Landmarks {
        /// `builtin`, `builtin15` (the 15-DOF variant) or an OpenSim `.osim` file.
        #[arg(long, default_value = "builtin")]
        model: String,
        /// Output JSON path.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Build a patient's model from landmarks (body frames and joint axes
    /// from the landmarks, markers, ligaments and ranges carried over from
    /// the reference model) and write it as `.osim`.
    Build {
        /// Landmark JSON (`podokin model landmarks` writes the schema).
        #[arg(long)]
        landmarks: std::path::PathBuf,
        /// The reference model: `builtin` or an OpenSim `.osim` file.
        #[arg(long, default_value = "builtin")]
        model: String,
        /// Foot degrees of freedom: 8 (the thesis' Hicks axes) or 15 (three rotations per joint).
        #[arg(long, default_value_t = 8)]
        dof: u32,
        /// Segment mass properties as `podokin model inertia` writes them (scan frame = the landmarks' frame).
        #[arg(long)]
        masses: Option<std::path::PathBuf>,
        /// Or a folder of meshes to compute them from (as `model inertia --meshes`).
        #[arg(long)]
        meshes: Option<std::path::PathBuf>,
        /// The meshes' length unit: `mm` or `m`.
        #[arg(long, default_value = "mm")]
        mesh_units: String,
        /// Output `.osim` path.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Segment mass, centre of mass and inertia from tetrahedral meshes
    /// (VTK, CT greyscale per bone element; thesis eq. 3.1-3.2).
    Inertia {
        /// Folder of `BODY.vtk` bone meshes and optional `BODY_soft.vtk` soft tissue.
        #[arg(long)]
        meshes: std::path::PathBuf,
        /// The meshes' length unit: `mm` (CT exports) or `m`.
        #[arg(long, default_value = "mm")]
        units: String,
        /// Floor on principal moments, kg m^2 (the thesis: 0.001); off by default.
        #[arg(long)]
        floor: Option<f64>,
        /// Equally spaced greyscale levels per segment (the thesis: 10); continuous by default.
        #[arg(long)]
        hu_levels: Option<usize>,
        /// Output JSON.
        #[arg(long)]
        out: std::path::PathBuf,
    },
}

/// `synth` flags.
#[derive(Debug, Clone, Args)]
pub struct SynthArgs {
    /// Output directory (one trial), or the cohort's parent (`trial_000`, ...).
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Seed: the same seed writes the same bytes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of trials.
    #[arg(long, default_value_t = 1)]
    pub trials: usize,
    /// Foot side `L` or `R` (default: from the seed).
    #[arg(long)]
    pub side: Option<String>,
    /// `normal` or `flat` (default: from the seed).
    #[arg(long)]
    pub foot: Option<String>,
    /// Marker rate, Hz (default 200; fewer frames, a quicker estimate).
    #[arg(long)]
    pub marker_rate_hz: Option<f64>,
    /// Also write the subject's static standing trial (patient calibration):
    /// `out/static/` beside `out/trial_000/`, ... (with `--trials 1` too:
    /// then `out/trial_000/` holds the trial written into `out` without it).
    #[arg(long = "static")]
    pub with_static: bool,
}

fn run_synth(args: SynthArgs) -> Result<(), String> {
    let side = parse_side(args.side.as_deref())?;
    let foot = match args.foot.as_deref() {
        None => None,
        Some("normal") => Some(crate::synth::FootType::Normal),
        Some("flat") => Some(crate::synth::FootType::Flat),
        Some(o) => return Err(format!("--foot {o}: expected normal or flat")),
    };
    if args.trials == 0 || args.trials > 10_000 {
        return Err("--trials: expected 1 to 10000".into());
    }
    let summary = crate::trial_folder::run_cli_with(&args.out, args.seed, args.trials, side, foot, args.marker_rate_hz, args.with_static).map_err(|e| e.to_string())?;
    print!("{summary}");
    Ok(())
}

/// `predict` flags.
#[derive(Debug, Clone, Args)]
pub struct PredictArgs {
    /// Trial directory (the output of `podokin estimate` with its predict_input.json).
    #[arg(long)]
    pub trial: std::path::PathBuf,
    /// `thesis-69` or `B:T[,B:T...]` (N m/rad).
    #[arg(long, default_value = "thesis-69")]
    pub insoles: String,
    /// `passive` (k_p 0.01, k_v 0.2) or `adapting` (k_p 100, k_v 20).
    #[arg(long, default_value = "passive")]
    pub controller: String,
    /// Output sweep.json.
    #[arg(long)]
    pub out: std::path::PathBuf,
}


/// `moments` flags.
#[derive(Debug, Clone, Args)]
pub struct MomentsArgs {
    /// Trial directory.
    #[arg(long)]
    pub trial: std::path::PathBuf,
    /// Body mass, kg.
    #[arg(long)]
    pub body_mass: f64,
    /// Output JSON.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

pub(crate) fn parse_side(s: Option<&str>) -> Result<Option<crate::recording::Side>, String> {
    use crate::recording::Side;
    match s {
        None => Ok(None),
        Some("L") | Some("l") => Ok(Some(Side::L)),
        Some("R") | Some("r") => Ok(Some(Side::R)),
        Some(o) => Err(format!("--side {o}: expected L or R")),
    }
}

fn run_moments(a: MomentsArgs) -> Result<(), String> {
    let summary = moments::run_moments_cli(&a.trial, a.body_mass, &a.out)?;
    println!("{summary}");
    Ok(())
}

/// `bench` targets (the HTTP and queue figures are `cargo bench --bench api`).
#[derive(Debug, Subcommand)]
pub enum BenchWhich {
    /// The accuracy table (thesis table 5.1 style) on synthetic trials, every marker set,
    /// with OpenSim 4.6 IK as a column when the reference python is found.
    Accuracy {
        /// Synthetic trials.
        #[arg(long, default_value_t = 20)]
        trials: usize,
        /// First seed.
        #[arg(long, default_value_t = 1000)]
        seed: u64,
        /// What the study varies from the product's estimator.
        #[command(flatten)]
        study: accuracy::AccuracyStudyArgs,
    },
    /// Estimation time per stance (120 frames, 64 x 64 plate), the whole pipeline (estimate_trial) per stage on a synthetic trial, and OpenSim IK's time on the same frames.
    Estimate {
        /// Marker frames.
        #[arg(long, default_value_t = 120)]
        frames: usize,
    },
    /// The accuracy table of a family of trial directories (static + walking trials per
    /// subject), calibrated and uncalibrated, with OpenSim IK on all markers (`ik_all.mot`).
    Family(family::FamilyArgs),
}

/// The reference python (OpenSim): `PODOKIN_PYTHON`, else tests/python/ensure_venv.sh's.
fn reference_python() -> Option<std::path::PathBuf> {
    if let Ok(p) = std::env::var("PODOKIN_PYTHON") {
        return Some(p.into());
    }
    let out = std::process::Command::new("bash").arg("tests/python/ensure_venv.sh").output().ok()?;
    let p = String::from_utf8_lossy(&out.stdout).trim().lines().last()?.to_string();
    (out.status.success() && !p.is_empty()).then(|| p.into())
}

fn run_bench(which: BenchWhich) -> Result<(), String> {
    if let BenchWhich::Family(a) = which {
        return family::run_family(a);
    }
    let python = reference_python();
    match which {
        BenchWhich::Family(_) => {}
        BenchWhich::Accuracy { trials, seed, study } => {
            let options = study.options()?;
            let report = crate::accuracy::accuracy_table_with_progress(trials, seed, python.as_deref(), &options, &mut |line| eprintln!("{line}"));
            println!("{report}");
        }
        BenchWhich::Estimate { frames } => {
            println!("{}", crate::accuracy::speed_benchmark(frames, python.as_deref())?);
        }
    }
    Ok(())
}

/// `lmm` flags.
#[derive(Debug, Clone, Args)]
pub struct LmmArgs {
    /// CSV with a header row.
    #[arg(long)]
    pub data: std::path::PathBuf,
    /// e.g. `y ~ 1 + Condition + Side + (1 | Subject)`.
    #[arg(long)]
    pub formula: String,
    /// `reml` (default) or `ml`.
    #[arg(long, default_value = "reml")]
    pub method: String,
    /// Output JSON path.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Load `builtin`, `builtin15` or an `.osim` file; warnings go to stderr.
pub fn load_model(spec: &str) -> Result<crate::model::Model, String> {
    if spec == "builtin" {
        return Ok(crate::model::builtin());
    }
    if spec == "builtin15" {
        return Ok(crate::model::builtin_15dof());
    }
    let xml = std::fs::read_to_string(spec).map_err(|e| format!("cannot read model {spec}: {e}"))?;
    let (model, warnings) = crate::model::import_osim(&xml).map_err(|e| format!("model {spec}: {e}"))?;
    for w in warnings {
        eprintln!("warning: {}: {}", w.element, w.message);
    }
    Ok(model)
}

fn run_model(action: ModelAction) -> Result<(), String> {
    match action {
        ModelAction::Show { model } => {
            println!("{}", load_model(&model)?.summary());
        }
        ModelAction::Export { model, out } => {
            let m = load_model(&model)?;
            std::fs::write(&out, crate::model::export_osim(&m)).map_err(|e| format!("cannot write {}: {e}", out.display()))?;
            println!("wrote {} ({} coordinates, {} markers)", out.display(), m.coordinate_count(), m.markers().len());
        }
        ModelAction::Inertia { meshes, units, floor, hu_levels, out } => {
            let opts = crate::model::segments::DensityOptions { principal_floor_kg_m2: floor, hu_levels, ..Default::default() };
            println!("{}", segments::run_inertia(&meshes, &units, opts, &out)?);
        }
        ModelAction::Landmarks { model, out } => println!("{}", landmarks::run_landmarks(&model, &out)?),
        ModelAction::Build { landmarks: l, model, dof, masses, meshes, mesh_units, out } => {
            let args = landmarks::BuildArgs { landmarks: &l, model: &model, dof, masses: masses.as_deref(), meshes: meshes.as_deref(), mesh_units: &mesh_units, out: &out };
            println!("{}", landmarks::run_build(args)?);
        }
        ModelAction::Markers { motion, model, out } => {
            let m = load_model(&model)?;
            let mot = std::fs::read_to_string(&motion).map_err(|e| format!("cannot read {}: {e}", motion.display()))?;
            let trc = crate::model::markers_for_motion(&m, &mot).map_err(|e| format!("{}: {e}", motion.display()))?;
            std::fs::write(&out, trc).map_err(|e| format!("cannot write {}: {e}", out.display()))?;
            println!("wrote {}", out.display());
        }
    }
    Ok(())
}

fn run_lmm(args: LmmArgs) -> Result<(), String> {
    let method = match args.method.to_ascii_lowercase().as_str() {
        "reml" => crate::stats::Method::Reml,
        "ml" => crate::stats::Method::Ml,
        other => return Err(format!("--method {other}: expected reml or ml")),
    };
    let text = std::fs::read_to_string(&args.data).map_err(|e| format!("cannot read {}: {e}", args.data.display()))?;
    let v = crate::stats::run_cli(&text, &args.formula, method).map_err(|e| e.to_string())?;
    let json = serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?;
    std::fs::write(&args.out, json + "\n").map_err(|e| format!("cannot write {}: {e}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}

/// `--database-url`.
#[derive(Debug, Clone, Args)]
pub struct DbArgs {
    /// `sqlite://podokin.db` (created if missing) or `postgres://user@host/db`.
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://podokin.db")]
    pub database_url: String,
}

/// Worker settings.
#[derive(Debug, Clone, Args)]
pub struct PoolArgs {
    /// Compute threads (default: number of cores; 0 = no workers).
    #[arg(long, env = "PODOKIN_WORKERS")]
    pub workers: Option<usize>,
    /// Lease length, seconds: a job whose worker misses heartbeats this long is re-claimed.
    #[arg(long, env = "PODOKIN_LEASE_SECONDS", default_value_t = 30.0)]
    pub lease_seconds: f64,
    /// Heartbeat interval, seconds (well under the lease).
    #[arg(long, env = "PODOKIN_HEARTBEAT_SECONDS", default_value_t = 5.0)]
    pub heartbeat_seconds: f64,
    /// Idle poll interval, milliseconds.
    #[arg(long, env = "PODOKIN_POLL_MS", default_value_t = 500)]
    pub poll_ms: u64,
    /// Nice value (0-19) of the compute threads; above 0 the API gets the cores first when both want them (default 0: measured no gain on 2 cores, docs/reliability.md).
    #[arg(long, env = "PODOKIN_COMPUTE_NICE", default_value_t = crate::config::DEFAULT_COMPUTE_NICE)]
    pub compute_nice: i32,
    /// glibc malloc arenas the process may use (default 2; 0 = glibc's 8 per core). Fewer arenas keep memory flat over weeks (docs/reliability.md, soak).
    #[arg(long, env = "PODOKIN_MALLOC_ARENAS", default_value_t = crate::memory::DEFAULT_MALLOC_ARENAS)]
    pub malloc_arenas: usize,
    /// Attempts for jobs failing with retryable errors.
    #[arg(long, env = "PODOKIN_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: i64,
    /// First retry delay, seconds (doubles per attempt).
    #[arg(long, env = "PODOKIN_RETRY_BACKOFF_SECONDS", default_value_t = 2.0)]
    pub retry_backoff_seconds: f64,
}

/// `serve` flags.
#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Database.
    #[command(flatten)]
    pub db: DbArgs,
    /// Address to listen on.
    #[arg(long, env = "PODOKIN_BIND", default_value = "127.0.0.1:8080")]
    pub bind: String,
    /// Workers.
    #[command(flatten)]
    pub pool: PoolArgs,
    /// Largest upload, bytes (default 50 MB).
    #[arg(long, env = "PODOKIN_MAX_UPLOAD_BYTES", default_value_t = 50 * 1024 * 1024)]
    pub max_upload_bytes: usize,
    /// Uploads read and parsed at once (default 4 per core, at least 4); one more is answered 503 `upload.busy` with Retry-After.
    #[arg(long, env = "PODOKIN_MAX_CONCURRENT_UPLOADS", default_value_t = crate::config::default_max_concurrent_uploads(), value_parser = clap::value_parser!(usize))]
    pub max_concurrent_uploads: usize,
    /// Requests per minute per clinic (0 = unlimited); over it, 429 with Retry-After.
    #[arg(long, env = "PODOKIN_RATE_LIMIT_PER_MINUTE", default_value_t = 0)]
    pub rate_limit_per_minute: u32,
    /// Per-clinic storage quota: bytes of stored trial files (0 = unlimited); over it, 403 `quota.storage`.
    #[arg(long, env = "PODOKIN_QUOTA_STORED_BYTES", default_value_t = 0)]
    pub quota_stored_bytes: u64,
    /// Per-clinic upload quota: trials accepted in any 24 h (0 = unlimited); over it, 429 `quota.uploads_per_day`.
    #[arg(long, env = "PODOKIN_QUOTA_UPLOADS_PER_DAY", default_value_t = 0)]
    pub quota_uploads_per_day: u32,
    /// Allowed CORS origin (repeatable); none = CORS closed.
    #[arg(long = "cors-origin", env = "PODOKIN_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
}

/// `worker` flags.
#[derive(Debug, Clone, Args)]
pub struct WorkerArgs {
    /// Database.
    #[command(flatten)]
    pub db: DbArgs,
    /// Workers.
    #[command(flatten)]
    pub pool: PoolArgs,
}

/// `clinic` actions.
#[derive(Debug, Subcommand)]
pub enum ClinicAction {
    /// Create a clinic; prints its first admin key once, as the last line.
    Create {
        /// The clinic's name.
        name: String,
        /// Database.
        #[command(flatten)]
        db: DbArgs,
    },
    /// Revoke a clinic's admin keys and print a new one, as the last line.
    RotateKey {
        /// The clinic's id or name.
        clinic: String,
        /// Database.
        #[command(flatten)]
        db: DbArgs,
    },
}

impl PoolArgs {
    fn apply(&self, cfg: &mut Config) {
        if let Some(w) = self.workers {
            cfg.jobs.workers = w;
        }
        cfg.jobs.lease = Duration::from_secs_f64(self.lease_seconds.max(0.1));
        cfg.jobs.heartbeat = Duration::from_secs_f64(self.heartbeat_seconds.max(0.05));
        cfg.jobs.poll = Duration::from_millis(self.poll_ms.max(10));
        cfg.jobs.max_attempts = self.max_attempts.max(1);
        cfg.jobs.compute_nice = self.compute_nice.clamp(0, 19);
        cfg.jobs.retry_backoff = Duration::from_secs_f64(self.retry_backoff_seconds.max(0.0));
    }
}

async fn open_db(url: &str, cfg: &Config) -> Result<Db, String> {
    let db = Db::connect(url, (cfg.jobs.workers as u32 * 2 + 8).max(10)).await.map_err(|e| format!("database: {e}"))?;
    db.migrate().await.map_err(|e| format!("migrations: {e}"))?;
    Ok(db)
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => {
                let _ = ctrl_c.await;
                return;
            }
        };
        tokio::select! { _ = ctrl_c => {}, _ = term.recv() => {} }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

impl Cli {
    /// The `--malloc-arenas` of a long-running command (`serve`, `worker`),
    /// which `main` applies before the runtime starts its threads.
    pub fn malloc_arenas(&self) -> Option<usize> {
        match &self.command {
            Command::Serve(a) => Some(a.pool.malloc_arenas),
            Command::Worker(a) => Some(a.pool.malloc_arenas),
            _ => None,
        }
    }
}

/// Run the command line; returns the process exit code.
pub async fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::ReadPressureIsolated => std::process::exit(crate::isolate::child_main()),
        Command::Serve(args) => {
            let mut cfg = Config { database_url: args.db.database_url.clone(), ..Config::default() };
            args.pool.apply(&mut cfg);
            cfg.uploads.max_bytes = args.max_upload_bytes;
            cfg.uploads.max_concurrent = args.max_concurrent_uploads.max(1);
            cfg.quotas.rate_limit_per_minute = args.rate_limit_per_minute;
            cfg.quotas.stored_bytes = args.quota_stored_bytes;
            cfg.quotas.uploads_per_day = args.quota_uploads_per_day;
            cfg.http.cors_origins = args.cors_origins.clone();
            let db = open_db(&cfg.database_url, &cfg).await?;
            let listener = tokio::net::TcpListener::bind(&args.bind).await.map_err(|e| format!("bind {}: {e}", args.bind))?;
            let addr = listener.local_addr().map_err(|e| e.to_string())?;
            let (tx, rx) = tokio::sync::watch::channel(false);
            let wakeup = crate::jobs::Wakeup::default();
            let workers = crate::jobs::spawn_pool(db.clone(), cfg.clone(), wakeup.clone(), rx);
            tracing::info!(%addr, workers = cfg.jobs.workers, "podokin listening");
            println!("podokin listening on http://{addr}");
            let state = crate::api::AppState::new(db, cfg, wakeup);
            crate::api::serve(listener, state, shutdown_signal()).await.map_err(|e| e.to_string())?;
            let _ = tx.send(true);
            for w in workers {
                let _ = w.await;
            }
            Ok(())
        }
        Command::Worker(args) => {
            let mut cfg = Config { database_url: args.db.database_url.clone(), ..Config::default() };
            args.pool.apply(&mut cfg);
            let db = open_db(&cfg.database_url, &cfg).await?;
            let (tx, rx) = tokio::sync::watch::channel(false);
            let workers = crate::jobs::spawn_pool(db, cfg.clone(), crate::jobs::Wakeup::default(), rx);
            tracing::info!(workers = cfg.jobs.workers, name = %cfg.jobs.worker_name, "podokin worker started");
            println!("podokin worker {} started with {} threads", cfg.jobs.worker_name, cfg.jobs.workers);
            shutdown_signal().await;
            let _ = tx.send(true);
            for w in workers {
                let _ = w.await;
            }
            Ok(())
        }
        Command::Migrate(db) => {
            open_db(&db.database_url, &Config::default()).await?;
            println!("migrations applied");
            Ok(())
        }
        Command::Clinic { action: ClinicAction::Create { name, db } } => {
            if name.trim().is_empty() {
                return Err("clinic name must not be empty".into());
            }
            let db = open_db(&db.database_url, &Config::default()).await?;
            let (id, key) = db.create_clinic(name.trim()).await.map_err(|e| e.to_string())?;
            println!("clinic {id} created; its admin key (shown once):");
            println!("{key}");
            Ok(())
        }
        Command::Clinic { action: ClinicAction::RotateKey { clinic, db } } => {
            let db = open_db(&db.database_url, &Config::default()).await?;
            match db.rotate_admin_key(&clinic).await.map_err(|e| e.to_string())? {
                Some(key) => {
                    println!("admin keys of {clinic} revoked; the new admin key (shown once):");
                    println!("{key}");
                    Ok(())
                }
                None => Err(format!("no clinic with id or name {clinic}")),
            }
        }
        Command::Model { action } => run_model(action),
        Command::Lmm(args) => run_lmm(args),
        Command::Synth(args) => run_synth(args),
        Command::Estimate(args) => estimate::run_estimate(args),
        Command::Calibrate(args) => estimate::run_calibrate(args),
        Command::Moments(args) => run_moments(args),
        Command::Ligaments(args) => ligaments::run_ligaments(&args).map(|s| println!("{s}")),
        Command::Predict(args) => predict::run_predict(args),
        Command::Study { which: StudyWhich::Insoles(args) } => study::run_study_cli(args),
        Command::Bench { which } => run_bench(which),
        Command::Openapi => {
            let doc = crate::api::openapi_document_pretty();
            println!("{doc}");
            Ok(())
        }
    }
}
