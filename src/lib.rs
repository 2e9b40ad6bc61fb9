//! podokin: plantar pressure plus a few markers to multi-segment foot
//! kinematics, and predictions of what an insole's stiffness does to the foot.
//!
//! The science modules (no axum, sqlx or tokio; each a stage of docs/method.md):
//! - [`recording`]: the in-memory trial (pressure grid and frames, markers, forces).
//! - [`formats`]: readers and writers of every accepted file format.
//! - [`pressure`]: stance, centre of pressure, masks and zones, arch index (docs/method.md 2, 7).
//! - [`model`]: the multibody foot model, kinematics, Jacobians, OpenSim interchange (docs/method.md 3).
//! - [`contact`]: the ellipsoid contact model and elastic-foundation pressure (docs/method.md 4).
//! - [`estimator`]: the PiGe kinematics estimator (docs/method.md 5).
//! - [`dynamics`]: rigid-body dynamics, ligaments, bushing, integrator (docs/method.md 6).
//! - [`insoles`]: reference torques, stance simulations, sweeps (docs/method.md 6).
//! - [`moments`]: joint moments from the GRF split over the pressure regions and inverse dynamics, Nm/kg (docs/method.md 7, chapter 4).
//! - [`outcomes`]: stance phases P1-P4, 101-point curves, phase means, insole - barefoot differences (docs/method.md 7).
//! - [`ligaments`]: each ligament's elongation over stance from its neutral length, the 8 % rupture flag (docs/method.md 7, thesis chapter 3).
//! - [`recommend`]: the insole recommendation: a stiffness meeting a target on the predicted effects (issue 7).
//! - [`stats`]: the linear mixed model (docs/method.md 7).
//! - [`report`]: the printable trial report (HTML, A4) a clinician signs and files (docs/report.md).
//! - [`fhir`]: a trial's or a patient's results as an HL7 FHIR R4 Bundle (docs/fhir.md).
//! - [`linalg`]: the dense factorisations (Cholesky, LU) every module above solves with, on faer.
//! - [`synth`]: synthetic trials with known truth (markers, pressure, motion) for accuracy tests.
//! - [`upload_metadata`]: a trial's upload metadata schema, plate pose and marker sets (docs/conventions.md).
//! - [`analysis`]: per-trial glue: parse summaries, marker checks, the pressure analysis with the trial's options,
//!   the upload metadata as the estimator's [`estimator::RecordingSetup`].
//! - [`trial_folder`]: synthetic trials written as folders of files (the generator's files on disk).
//! - [`accuracy`]: the estimator's accuracy study on synthetic trials against OpenSim IK (a harness over
//!   synth, the pipeline and OpenSim, which it runs through files; docs/accuracy.md).
//!
//! The service (feature `service`, on by default) calls them:
//! [`config`], [`telemetry`], [`memory`], [`store`], [`jobs`], [`api`], [`cli`].

pub mod accuracy;
pub mod analysis;
pub mod contact;
pub mod dynamics;
pub mod estimator;
pub mod fhir;
pub mod formats;
pub mod insoles;
pub mod ligaments;
pub mod linalg;
pub mod model;
pub mod moments;
pub mod outcomes;
pub mod pressure;
pub mod recommend;
pub mod recording;
pub mod report;
pub mod stats;
pub mod synth;
pub mod upload_metadata;
pub mod trial_folder;

#[cfg(feature = "service")]
pub mod api;
#[cfg(feature = "service")]
pub mod cli;
#[cfg(feature = "service")]
pub mod config;
#[cfg(feature = "service")]
pub mod isolate;
#[cfg(feature = "service")]
pub mod jobs;
#[cfg(feature = "service")]
pub mod memory;
#[cfg(feature = "service")]
pub mod store;
#[cfg(feature = "service")]
pub mod telemetry;
