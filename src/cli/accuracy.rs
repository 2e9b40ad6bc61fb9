//! `podokin bench accuracy`'s study flags: what an accuracy study may vary
//! from the product's estimator, parsed by clap into
//! [`AccuracyStudyOptions`] (the library reads no environment).

use crate::accuracy::AccuracyStudyOptions;
use crate::estimator::{ContactBuildOptions, MarkerScale, MarkerSet};

/// Flags of `bench accuracy` beyond trials and seed; each left out keeps
/// the product's default.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct AccuracyStudyArgs {
    /// Estimate only these marker sets (comma-separated: pige,amp,mo,...).
    #[arg(long, value_delimiter = ',')]
    pub sets: Vec<String>,
    /// Progress lines also give each trial's point clouds, contact model and per-trial RMS.
    #[arg(long)]
    pub verbose: bool,
    /// Give the estimator the generator's own sole (an inverse crime: diagnosis only).
    #[arg(long)]
    pub oracle: bool,
    /// The contact fit's smallest region share of summed pressure (`FitOptions::min_region_pp_fraction`).
    #[arg(long)]
    pub min_region_fraction: Option<f64>,
    /// Normalise each region's virtual-point depth to its own peak.
    #[arg(long)]
    pub per_region_depth: bool,
    /// Rounds of the sole refinement.
    #[arg(long)]
    pub refine_rounds: Option<usize>,
    /// Refine the ellipsoids' axes in their body frames (true/false).
    #[arg(long)]
    pub refine_axes: Option<bool>,
    /// Re-solve the marker poses between refinement rounds (true/false).
    #[arg(long)]
    pub refine_markers: Option<bool>,
    /// Iterations per refinement round.
    #[arg(long)]
    pub refine_iterations: Option<usize>,
    /// Relative cost tolerance of the refinement.
    #[arg(long)]
    pub refine_tolerance: Option<f64>,
    /// Largest semi-axis the refinement may give, m.
    #[arg(long)]
    pub refine_max_semi_axis: Option<f64>,
    /// Rescale the stiffness from the measured force after the refinement (true/false).
    #[arg(long)]
    pub refine_force: Option<bool>,
    /// Contact pads per region: `off`, `default`, or four counts heel,midfoot,forefoot,toes (e.g. 1,2,3,2).
    #[arg(long)]
    pub pads: Option<String>,
    /// The standing-sole prior's spread, m (0: no such prior).
    #[arg(long)]
    pub sole_plane_sd: Option<f64>,
    /// Stance fractions of the placement frames (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub placement: Vec<f64>,
    /// A fixed s_M, 1/m^2, instead of balancing it per trial.
    #[arg(long)]
    pub marker_scale: Option<f64>,
}

impl AccuracyStudyArgs {
    /// The study's options; an unknown marker set or a malformed pad list
    /// is an error naming the flag.
    pub fn options(&self) -> Result<AccuracyStudyOptions, String> {
        let sets = if self.sets.is_empty() {
            None
        } else {
            let mut out = Vec::new();
            for name in &self.sets {
                out.push(MarkerSet::parse(name.trim()).ok_or_else(|| format!("--sets: unknown marker set `{name}`"))?);
            }
            Some(out)
        };
        let mut contact = ContactBuildOptions::default();
        if let Some(f) = self.min_region_fraction {
            contact.fit.min_region_pp_fraction = f;
        }
        if self.per_region_depth {
            contact.virtual_points.per_region_depth = true;
        }
        if let Some(r) = self.refine_rounds {
            contact.refine_rounds = r;
        }
        if let Some(b) = self.refine_axes {
            contact.refine_body_axes = b;
        }
        if let Some(b) = self.refine_markers {
            contact.refine_marker_poses = b;
        }
        if let Some(n) = self.refine_iterations {
            contact.refine.max_iterations = n;
        }
        if let Some(t) = self.refine_tolerance {
            contact.refine.cost_tolerance = t;
        }
        if let Some(a) = self.refine_max_semi_axis {
            contact.refine.max_semi_axis_m = a;
        }
        if let Some(b) = self.refine_force {
            contact.stiffness_from_force_after_refine = b;
        }
        if let Some(spec) = &self.pads {
            contact.pads = parse_pads(spec)?;
        }
        if let Some(sd) = self.sole_plane_sd {
            contact.sole_plane_sd_m = (sd > 0.0).then_some(sd);
        }
        if !self.placement.is_empty() {
            contact.placement_fractions = self.placement.clone();
        }
        Ok(AccuracyStudyOptions {
            sets,
            verbose: self.verbose,
            oracle: self.oracle,
            contact,
            marker_scale: self.marker_scale.map_or(MarkerScale::Balanced, MarkerScale::Fixed),
        })
    }
}

/// `off`, `default`, or four pad counts (heel, midfoot, forefoot, toes).
fn parse_pads(spec: &str) -> Result<Option<crate::contact::PadOptions>, String> {
    match spec.trim() {
        "off" => Ok(None),
        "default" => Ok(Some(crate::contact::PadOptions::default())),
        list => {
            let counts: Result<Vec<usize>, _> = list.split(',').map(|x| x.trim().parse::<usize>()).collect();
            match counts.ok().as_deref() {
                Some(&[heel, midfoot, forefoot, toes]) => Ok(Some(crate::contact::PadOptions {
                    max_pads: [heel, midfoot, forefoot, toes],
                    ..Default::default()
                })),
                _ => Err(format!("--pads: expected off, default or four counts such as 1,2,3,2; got `{spec}`")),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_flags_is_the_product_default() {
        let o = AccuracyStudyArgs::default().options().unwrap();
        assert!(o.sets.is_none() && !o.verbose && !o.oracle);
        assert_eq!(o.marker_scale, MarkerScale::Balanced);
        assert_eq!(format!("{:?}", o.contact), format!("{:?}", ContactBuildOptions::default()));
    }

    #[test]
    fn flags_reach_their_options_and_bad_ones_name_the_flag() {
        let a = AccuracyStudyArgs {
            sets: vec!["PiGe".into()],
            pads: Some("1,2,3,2".into()),
            sole_plane_sd: Some(0.0),
            marker_scale: Some(2e5),
            ..Default::default()
        };
        let o = a.options().unwrap();
        assert_eq!(o.sets, Some(vec![MarkerSet::Pige]));
        assert_eq!(o.contact.pads.map(|p| p.max_pads), Some([1, 2, 3, 2]));
        assert_eq!(o.contact.sole_plane_sd_m, None);
        assert_eq!(o.marker_scale, MarkerScale::Fixed(2e5));
        let bad = AccuracyStudyArgs { sets: vec!["nope".into()], ..Default::default() };
        assert!(bad.options().unwrap_err().contains("--sets"));
        let bad = AccuracyStudyArgs { pads: Some("1,2".into()), ..Default::default() };
        assert!(bad.options().unwrap_err().contains("--pads"));
    }
}
