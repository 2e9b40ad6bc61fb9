//! `podokin predict`: the insole sweep over a trial directory that
//! `podokin estimate --out DIR` wrote (file I/O here; the simulations are
//! [`crate::insoles`]'s).

use crate::insoles::{ControllerMode, PredictError};

/// `--controller`: `passive` (k_p 0.01, k_v 0.2) or `adapting` (k_p 100, k_v 20).
pub fn parse_controller(s: &str) -> Result<ControllerMode, String> {
    match s {
        "passive" => Ok(ControllerMode::Passive),
        "adapting" => Ok(ControllerMode::Adapting),
        o => Err(format!("--controller {o}: expected passive or adapting")),
    }
}

/// `podokin predict --trial DIR --insoles SPEC [--controller passive|adapting] --out FILE`:
/// reads the stance from `DIR/summary.json` (what `podokin estimate --out DIR`
/// writes) or `DIR/predict_input.json`, the model from `DIR/model.osim` if
/// present (`podokin estimate --model FILE.osim` copies it there), runs
/// barefoot plus the insoles of `insoles_spec` (`thesis-69` or `B:T[,B:T...]`)
/// on all cores, writes the [`crate::insoles::SweepResult`] JSON to `out`, and returns it.
pub fn run_predict_cli(
    trial_dir: &std::path::Path,
    insoles_spec: &str,
    controller: ControllerMode,
    out: &std::path::Path,
) -> Result<crate::insoles::SweepResult, PredictError> {
    let insoles = crate::insoles::parse_insoles(insoles_spec)?;
    let read = |name: &str| {
        let p = trial_dir.join(name);
        std::fs::read_to_string(&p).map_err(|e| PredictError::Io(format!("{}: {e}", p.display())))
    };
    let osim = trial_dir.join("model.osim");
    let model_for = |side: crate::recording::Side| -> Result<crate::model::Model, PredictError> {
        if osim.exists() {
            let xml =
                std::fs::read_to_string(&osim).map_err(|e| PredictError::Io(e.to_string()))?;
            Ok(crate::model::import_osim(&xml)
                .map_err(|e| PredictError::Model(e.to_string()))?
                .0)
        } else {
            Ok(crate::model::builtin_for_side(side))
        }
    };
    // `podokin estimate --out DIR` writes summary.json; predict_input.json
    // (a test's or another tool's stance) takes precedence when present.
    let trial = if trial_dir.join("predict_input.json").exists() {
        let input: crate::insoles::PredictInput = serde_json::from_str(&read("predict_input.json")?)
            .map_err(|e| PredictError::Trial(format!("predict_input.json: {e}")))?;
        input.to_trial(model_for(input.side)?)?
    } else {
        let k: crate::estimator::TrialKinematics =
            serde_json::from_str(&read("summary.json")?)
                .map_err(|e| PredictError::Trial(format!("summary.json: {e}")))?;
        crate::insoles::StanceTrial::from_kinematics(&k, model_for(k.side)?)?
    };
    let prediction = crate::insoles::Prediction::new(&trial, crate::dynamics::LigamentParameters::default())?;
    let result = crate::insoles::run_sweep(&prediction, &insoles, controller, crate::insoles::default_threads())?;
    let json =
        serde_json::to_string_pretty(&result).map_err(|e| PredictError::Io(e.to_string()))?;
    std::fs::write(out, json).map_err(|e| PredictError::Io(format!("{}: {e}", out.display())))?;
    Ok(result)
}

pub(super) fn run_predict(a: super::PredictArgs) -> Result<(), String> {
    let controller = parse_controller(&a.controller)?;
    let sweep = run_predict_cli(&a.trial, &a.insoles, controller, &a.out).map_err(|e| e.to_string())?;
    println!("wrote {} ({} insoles)", a.out.display(), sweep.insoles.len());
    // The mechanism (docs/insoles.md): what the insoles resist, barefoot.
    if let Some(first) = sweep.insoles.first() {
        let d = &first.forefoot_to_calcaneus_deflection_deg;
        let f = |p: &crate::insoles::PhaseMeans| p.as_array().map(|v| format!("{v:+.2}")).join(" ");
        println!(
            "barefoot forefoot-to-calcaneus deflection, deg, P1 P2 P3 P4: bending (plantarflexion +) {}; torsion (eversion +) {}",
            f(&d.bending),
            f(&d.torsion)
        );
    }
    Ok(())
}
