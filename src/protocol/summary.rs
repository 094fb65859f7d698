//! What a run is and what it reports: the stages a command runs and `summary.json`.

use serde::Serialize;

use crate::analysis::study::PoreStudy;
use crate::config::Material;
use crate::protocol::compaction::CompactionSummary;
use crate::protocol::disintegration::SwellSummary;
use crate::protocol::packing::PackingReport;

/// The stages a command runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
pub enum Stages {
    /// Packing, compaction, ejection (`tabletdem compact`).
    Compaction,
    /// Then disintegration, unless `swelling.enabled = false` (`tabletdem run`).
    Whole,
    /// Disintegration of the packing named by `--packing`/`--from` as an ejected tablet
    /// (`tabletdem swell --from`).
    SwellOnly,
}

/// `summary.json` of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub name: String,
    pub tabletdem_version: &'static str,
    pub backend: &'static str,
    pub materials: Vec<Material>,
    pub counts: Vec<u64>,
    pub critical_time_step_s: f64,
    pub dt_over_tc: f64,
    pub packing: PackingReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compaction: Option<CompactionSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub swelling: Option<SwellSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pores: Option<PoreSummary>,
}

/// The pore study in `summary.json`: pore-unit counts and mean pore diameters (µm) at t = 0
/// and at the last analysed output.
#[derive(Debug, Clone, Serialize)]
pub struct PoreSummary {
    pub analysed_outputs: usize,
    pub units_t0: usize,
    pub open_units_t0: usize,
    pub mean_diameter_um_t0: f64,
    pub final_time_s: f64,
    pub mean_diameter_um_final: f64,
    pub mean_diameter_wetted_um_final: f64,
    pub mean_diameter_dry_um_final: f64,
    pub profiles: usize,
    pub map_times_s: Vec<f64>,
    /// PS/PS0 behind the front at the last analysed output with pores there, and its
    /// smallest value over the run (1 − it is the largest closure; SPEC §13).
    pub ps_ratio_behind_front_final: f64,
    pub ps_ratio_behind_front_min: f64,
}

impl PoreSummary {
    pub(crate) fn of(study: &PoreStudy) -> PoreSummary {
        let first = study.records.first();
        let last = study.records.last();
        let behind = study
            .records
            .iter()
            .map(|r| r.ps_ratio_behind_front)
            .filter(|v| v.is_finite());
        let f =
            |r: Option<&crate::analysis::study::PoreRecord>,
             g: fn(&crate::analysis::study::PoreRecord) -> f64| r.map_or(f64::NAN, g);
        PoreSummary {
            analysed_outputs: study.records.len(),
            units_t0: first.map_or(0, |r| r.units),
            open_units_t0: first.map_or(0, |r| r.open),
            mean_diameter_um_t0: f(first, |r| r.mean_diameter_um),
            final_time_s: f(last, |r| r.time_s),
            mean_diameter_um_final: f(last, |r| r.mean_diameter_um),
            mean_diameter_wetted_um_final: f(last, |r| r.mean_diameter_wetted_um),
            mean_diameter_dry_um_final: f(last, |r| r.mean_diameter_dry_um),
            profiles: study.profiles.len(),
            map_times_s: study.maps.iter().map(|m| m.1).collect(),
            ps_ratio_behind_front_final: behind.clone().next_back().unwrap_or(f64::NAN),
            ps_ratio_behind_front_min: behind.fold(f64::NAN, f64::min),
        }
    }
}
