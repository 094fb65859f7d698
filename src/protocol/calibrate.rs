//! Calibration of the two unknown Luding stiffnesses (SPEC §8): k1 from the shape of the
//! scaled loading curve of a measured compaction profile, then kp from the final porosity;
//! or, without a measured profile, the final porosity at given peak pressures
//! (`--target PRESSURE:POROSITY`): one target fits one parameter, several fit k1 and kp
//! together (a damped Gauss–Newton search, [`fit_targets`]).
//!
//! Every candidate is a whole compaction (packing, loading to the target, unloading,
//! ejection) of the *same* packing — generated once from the seed — so candidates differ by
//! their parameters only. The candidates of one search round run together
//! ([`Calibrator::round`], `compact_batch`): in parallel on the CPU engine, as one batch
//! of tablets in one engine on a GPU.
//!
//! What is fitted is the `[contact]` k1 and kp, which every material without its own
//! override uses.

use serde::Serialize;

use crate::config::{Config, Setup};
use crate::engine::state::Particles;
use crate::engine::Device;
use crate::error::{Error, Result};
use crate::io::profile::{MeasuredProfile, ProfileAxis};
use crate::io::series::Series;
use crate::physics::timestep::{check_time_step, StepCheck};
use crate::protocol::compaction::{compact_batch, CompactionOutcome};

/// The k1 search range of SPEC §8 (N/m).
pub const K1_RANGE_N_PER_M: (f64, f64) = (500.0, 20_000.0);
/// k1 values of the first, logarithmic grid.
pub const K1_GRID: usize = 8;
/// k1 values of the refinement between the best grid point's neighbours.
pub const K1_REFINE: usize = 5;
/// A search stops when every final porosity is within this of its target.
pub const POROSITY_TOLERANCE: f64 = 0.002;
/// Time step of a candidate too stiff for the config's dt, as a fraction of its critical
/// step (the recommended bound of SPEC §5).
pub const STIFF_DT_OVER_TC: f64 = 0.2;
/// kp/k1 at least (the Luding law needs kp > k1).
pub const KP_OVER_K1_MIN: f64 = 1.05;
/// Bisection steps of a bracketing search at most.
pub const MAX_BISECTIONS: usize = 12;
/// A bracketing search also stops when its bracket is narrower than this factor (1%): the
/// final porosity changes by less than 0.002 over it (its slope is 0.04–0.15 per unit of
/// ln kp, docs/calibration.md), so a miss left then is the compaction's chaotic noise,
/// which more bisections only chase (a 300-sphere tablet's final porosity scatters by
/// ±0.017 over a 3% bracket).
pub const MIN_BRACKET_RATIO: f64 = 1.01;
/// Finite-difference step of the several-target search, in ln k1 and ln kp (a factor
/// e^0.2 ≈ 1.22): a tablet's final porosity moves by only about 0.04 per unit of ln kp
/// (docs/calibration.md), so a smaller step would drown in the compaction's chaotic noise
/// (about 0.005 for 300 spheres).
pub const JOINT_STEP_LN: f64 = 0.2;
/// Rounds of the several-target search at most (each runs 3 candidates per target).
pub const MAX_JOINT_ROUNDS: usize = 8;
/// Largest change of ln k1 or ln kp in one step of the several-target search (a factor 2).
pub const MAX_JOINT_STEP_LN: f64 = std::f64::consts::LN_2;
/// Above this cosine between the sensitivities to k1 and to kp over the targets, the
/// several-target result says that the targets hardly tell the two apart: an error in
/// porosity then becomes 1/sin(angle) > 7 times as large an error in the parameters as
/// with perpendicular sensitivities (two 300-sphere targets, 60 and 100 MPa, gave 0.991).
pub const PARALLEL_COSINE: f64 = 0.99;
/// The several-target search stops when its next step would change ln k1 and ln kp by
/// less than this (0.1%): the least-squares point is reached, or a bound holds it.
pub const MIN_JOINT_STEP_LN: f64 = 1e-3;

/// One simulated candidate.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Which search made it: `k1_grid`, `k1_refine`, `k1_fit`, `kp`, `scale`, or, with
    /// several targets, `joint` (the search's point) and `joint_dk1`, `joint_dkp` (its
    /// finite-difference neighbours).
    pub stage: &'static str,
    /// The search round that ran it: candidates of one round run together.
    pub round: usize,
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    /// The peak pressure it was compacted to (MPa).
    pub target_pressure_mpa: f64,
    /// The final porosity the search aimed at with it (none for a k1 candidate).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_porosity: Option<f64>,
    /// RMSE of the scaled loading curves (NaN without a measured profile).
    pub rmse: f64,
    /// Porosity after ejection (the tablet's final porosity) and the peak pressure.
    pub final_porosity: f64,
    pub peak_pressure_mpa: f64,
    /// Its time step (the config's unless too stiff for it).
    pub dt_s: f64,
    /// Why a candidate has no result (a compaction that could not reach its target): it
    /// counts as infinitely bad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

/// What a calibration fits without a measured profile, with one target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OneTargetFit {
    /// A common factor of k1 and kp (their ratio kept).
    Scale,
    /// kp at the config's k1.
    Kp,
}

/// A final porosity to reach at a peak pressure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Target {
    pub pressure_mpa: f64,
    pub porosity: f64,
}

/// What to calibrate against.
#[derive(Debug, Clone)]
pub enum Goal {
    /// k1 from the profile's scaled loading curve, then kp to `final_porosity` (default:
    /// the profile's last porosity).
    Profile {
        profile: MeasuredProfile,
        final_porosity: f64,
    },
    /// Final porosities at peak pressures.
    Targets {
        targets: Vec<Target>,
        one: OneTargetFit,
    },
}

/// How well one target is met by the chosen stiffnesses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TargetFit {
    /// The peak pressure (MPa) of the compaction the target refers to.
    pub pressure_mpa: f64,
    /// The wanted final porosity and the chosen stiffnesses' final porosity.
    pub target_porosity: f64,
    pub final_porosity: f64,
}

/// The result of a calibration.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub candidates: Vec<Candidate>,
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    /// The chosen candidate's RMSE of the scaled loading curve (NaN without a profile).
    pub rmse: f64,
    /// Every target (the profile's final porosity, or each `--target`) and how well the
    /// chosen stiffnesses meet it.
    pub targets: Vec<TargetFit>,
    /// Whether every target's final porosity is within [`POROSITY_TOLERANCE`].
    pub converged: bool,
    /// How the search ended, in words.
    pub note: String,
    /// With several targets: ∂(final porosity)/∂ln k1 and ∂/∂ln kp at each target, the
    /// finite differences at the chosen point (how well the targets tell k1 from kp).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sensitivities: Vec<[f64; 2]>,
    /// Scaled loading curves of the measurement and of the chosen candidate.
    #[serde(skip)]
    pub measured_scaled: Vec<(f64, f64)>,
    #[serde(skip)]
    pub simulated_scaled: Vec<(f64, f64)>,
    pub backend: &'static str,
}

impl Calibration {
    /// One line: the chosen values and how well each target is met.
    pub fn describe(&self) -> String {
        let targets: Vec<String> = self
            .targets
            .iter()
            .map(|t| {
                format!(
                    "final porosity {:.4} at {} MPa, target {:.4}",
                    t.final_porosity, t.pressure_mpa, t.target_porosity
                )
            })
            .collect();
        let rmse = if self.rmse.is_finite() {
            format!(", scaled-profile RMSE {:.4}", self.rmse)
        } else {
            String::new()
        };
        format!(
            "k1 = {:.0} N/m, kp = {:.0} N/m ({}{rmse}); {}",
            self.k1_n_per_m,
            self.kp_n_per_m,
            targets.join("; "),
            self.note
        )
    }
}

/// The config with `[contact]` k1 and kp set ([`Config::with_contact`]), as a compaction
/// candidate, validated.
pub fn with_stiffness(config: &Config, k1: f64, kp: f64) -> Result<Setup> {
    let mut c = config.with_contact(k1, kp)?;
    // Candidates are compactions only.
    c.swelling.enabled = false;
    // A stiffer candidate needs a shorter step: the config's dt where stable, else
    // STIFF_DT_OVER_TC of the candidate's critical step (recorded with the candidate).
    let dt = c.numerics.dt_s;
    c.numerics.dt_s = f64::MIN_POSITIVE;
    let tc = c.validate()?.tc_s;
    c.numerics.dt_s = match check_time_step(dt, tc) {
        StepCheck::Refuse { .. } => STIFF_DT_OVER_TC * tc,
        _ => dt,
    };
    c.validate()
}

/// The loading part of a compaction series as (abscissa, porosity): from the first contact
/// of the upper punch to the turn, the abscissa time or the punch's travel since contact.
pub fn loading_curve(series: &Series, axis: ProfileAxis) -> Vec<(f64, f64)> {
    let col = |name: &str| {
        crate::protocol::compaction::COLUMNS
            .iter()
            .position(|&c| c == name)
            .expect("a compaction column")
    };
    let (t, phase, z, eps, contacts) = (
        col("t_s"),
        col("phase"),
        col("upper_punch_z_m"),
        col("porosity"),
        col("upper_punch_contacts"),
    );
    let rows: Vec<&Vec<f64>> = series
        .rows
        .iter()
        .take_while(|r| r[phase] == 0.0)
        .skip_while(|r| r[contacts] == 0.0)
        .collect();
    let Some(first) = rows.first() else {
        return Vec::new();
    };
    let (t0, z0) = (first[t], first[z]);
    rows.iter()
        .map(|r| {
            let x = match axis {
                ProfileAxis::Time => r[t] - t0,
                ProfileAxis::Displacement => z0 - r[z],
            };
            (x, r[eps])
        })
        .collect()
}

/// A curve with abscissa and ordinate each scaled to [0, 1] by its own minimum and maximum
/// (SPEC §8: removes the initial-packing offset; the abscissa too, since a reduced run's
/// punch is faster than the press's).
pub fn scaled(curve: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let range = |v: &mut dyn Iterator<Item = f64>| {
        v.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
    };
    let (x0, x1) = range(&mut curve.iter().map(|p| p.0));
    let (y0, y1) = range(&mut curve.iter().map(|p| p.1));
    let s = |v: f64, lo: f64, hi: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
    curve
        .iter()
        .map(|&(x, y)| (s(x, x0, x1), s(y, y0, y1)))
        .collect()
}

/// Linear interpolation of a curve with increasing abscissa at `x` (clamped to its ends).
fn interpolate(curve: &[(f64, f64)], x: f64) -> f64 {
    match curve.iter().position(|p| p.0 >= x) {
        None => curve.last().map_or(f64::NAN, |p| p.1),
        Some(0) => curve[0].1,
        Some(k) => {
            let ((xa, ya), (xb, yb)) = (curve[k - 1], curve[k]);
            if xb > xa {
                ya + (yb - ya) * (x - xa) / (xb - xa)
            } else {
                yb
            }
        }
    }
}

/// RMSE between two scaled curves, at the measured abscissae.
pub fn scaled_rmse(measured: &[(f64, f64)], simulated: &[(f64, f64)]) -> f64 {
    if measured.is_empty() || simulated.len() < 2 {
        return f64::NAN;
    }
    let sum: f64 = measured
        .iter()
        .map(|&(x, y)| (interpolate(simulated, x) - y).powi(2))
        .sum();
    (sum / measured.len() as f64).sqrt()
}

/// A candidate with its scaled loading curve.
type Simulated = (Candidate, Vec<(f64, f64)>);

/// A compaction a search asks for: the stiffnesses, the peak pressure, and what it is for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// Which search step asks for it (the candidate's stage).
    pub stage: &'static str,
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    pub pressure_mpa: f64,
    /// The final porosity the search aims at with it.
    pub target_porosity: Option<f64>,
}

/// What a search calls to run a list of trials together: the final porosity of each, in
/// order, or `None` for a trial whose compaction failed (it could not reach its pressure).
pub type Evaluate<'e> = dyn FnMut(&[Trial]) -> Result<Vec<Option<f64>>> + 'e;

/// A calibration run: the packing and the device it runs on.
pub struct Calibrator<'a> {
    pub config: &'a Config,
    pub packing: &'a Particles,
    pub device: &'a Device,
    pub candidates: Vec<Candidate>,
    /// Rounds run so far.
    pub rounds: usize,
}

impl<'a> Calibrator<'a> {
    /// Compacts the packing with each (k1, kp, peak pressure) — in parallel on the CPU —
    /// and records the candidates of `stage`, in order.
    fn round(
        &mut self,
        stage: &'static str,
        params: &[(f64, f64, f64)],
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<Vec<Simulated>> {
        let round = self.rounds;
        let setups: Vec<Setup> = params
            .iter()
            .map(|&(k1, kp, pressure)| {
                let mut cfg = self.config.clone();
                cfg.compaction.target_pressure_mpa = pressure;
                with_stiffness(&cfg, k1, kp)
            })
            .collect::<Result<_>>()?;
        // The round runs as batches (SPEC §11): in parallel on the CPU engine, as one
        // batch of tablets in one engine on a GPU. A batch shares dt, so candidates stiff
        // enough to need their own step form their own batch.
        let mut outcomes: Vec<Option<Result<CompactionOutcome>>> =
            (0..setups.len()).map(|_| None).collect();
        let mut dts: Vec<u64> = setups
            .iter()
            .map(|s| s.config.numerics.dt_s.to_bits())
            .collect();
        dts.sort_unstable();
        dts.dedup();
        for dt in dts {
            let members: Vec<usize> = (0..setups.len())
                .filter(|&i| setups[i].config.numerics.dt_s.to_bits() == dt)
                .collect();
            let batch: Vec<&Setup> = members.iter().map(|&i| &setups[i]).collect();
            let packings = vec![self.packing.clone(); batch.len()];
            for (&i, out) in members
                .iter()
                .zip(compact_batch(&batch, packings, self.device)?)
            {
                outcomes[i] = Some(out);
            }
        }
        let results: Vec<Simulated> = params
            .iter()
            .zip(&setups)
            .zip(outcomes)
            .map(|((&(k1, kp, pressure), setup), out)| {
                let candidate = Candidate {
                    stage,
                    round,
                    k1_n_per_m: k1,
                    kp_n_per_m: kp,
                    target_pressure_mpa: pressure,
                    target_porosity: None,
                    rmse: f64::INFINITY,
                    final_porosity: f64::NAN,
                    peak_pressure_mpa: f64::NAN,
                    dt_s: setup.config.numerics.dt_s,
                    failed: None,
                };
                match out.expect("every candidate ran") {
                    Ok(out) => {
                        let curve = scaled(&loading_curve(&out.series, axis));
                        let rmse = measured.map_or(f64::NAN, |m| scaled_rmse(m, &curve));
                        Ok((
                            Candidate {
                                rmse,
                                final_porosity: out.summary.after_ejection.porosity,
                                peak_pressure_mpa: out.summary.peak_pressure_mpa,
                                ..candidate
                            },
                            curve,
                        ))
                    }
                    Err(Error::Run(why)) => Ok((
                        Candidate {
                            failed: Some(why),
                            ..candidate
                        },
                        Vec::new(),
                    )),
                    Err(e) => Err(e),
                }
            })
            .collect::<Result<_>>()?;
        self.rounds += 1;
        self.candidates.extend(results.iter().map(|r| r.0.clone()));
        Ok(results)
    }

    /// Runs `trials` as one round and records each candidate with its trial's stage and
    /// target porosity.
    fn trials(
        &mut self,
        trials: &[Trial],
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<Vec<Simulated>> {
        let params: Vec<_> = trials
            .iter()
            .map(|t| (t.k1_n_per_m, t.kp_n_per_m, t.pressure_mpa))
            .collect();
        let first = self.candidates.len();
        let stage = trials.first().map_or("", |t| t.stage);
        let mut out = self.round(stage, &params, measured, axis)?;
        for ((recorded, sim), t) in self.candidates[first..]
            .iter_mut()
            .zip(out.iter_mut())
            .zip(trials)
        {
            (recorded.stage, recorded.target_porosity) = (t.stage, t.target_porosity);
            (sim.0.stage, sim.0.target_porosity) = (t.stage, t.target_porosity);
        }
        Ok(out)
    }

    /// Bracketing search ([`bracket_factor`]) for the factor s with final porosity
    /// `target`, where a candidate is `make(s)`, starting from [lo, hi]. Candidates are
    /// scored against `measured` when given; the one nearest the target comes back with
    /// its scaled loading curve and, when it misses the tolerance, why the search stopped.
    #[allow(clippy::too_many_arguments)]
    fn bracket(
        &mut self,
        stage: &'static str,
        target: f64,
        pressure: f64,
        bracket: (f64, f64),
        make: &dyn Fn(f64) -> (f64, f64),
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<(Simulated, String)> {
        let mut runs: Vec<(f64, Simulated)> = Vec::new();
        let found = bracket_factor(target, bracket, &mut |factors: &[f64]| {
            let trials: Vec<Trial> = factors
                .iter()
                .map(|&s| {
                    let (k1, kp) = make(s);
                    Trial {
                        stage,
                        k1_n_per_m: k1,
                        kp_n_per_m: kp,
                        pressure_mpa: pressure,
                        target_porosity: Some(target),
                    }
                })
                .collect();
            let out = self.trials(&trials, measured, axis)?;
            let porosities = out.iter().map(|(c, _)| usable_porosity(c)).collect();
            runs.extend(factors.iter().copied().zip(out));
            Ok(porosities)
        })?;
        let (_, sim) = runs
            .into_iter()
            .find(|(s, _)| s.to_bits() == found.factor.to_bits())
            .expect("the search returns a factor it ran");
        Ok((sim, found.stop))
    }
}

/// A candidate's final porosity, or `None` where it failed (it could not reach its
/// pressure) or left no measurable tablet.
fn usable_porosity(c: &Candidate) -> Option<f64> {
    c.failed
        .is_none()
        .then_some(c.final_porosity)
        .filter(|e| e.is_finite())
}

/// Runs candidates of the given factors together: the final porosity of each, `None` where
/// one failed.
pub type EvaluateFactors<'e> = dyn FnMut(&[f64]) -> Result<Vec<Option<f64>>> + 'e;

/// What [`bracket_factor`] found: the factor of the candidate nearest the target, its final
/// porosity, and, when it misses the tolerance, why the search stopped ("" when within it).
#[derive(Debug, Clone, PartialEq)]
pub struct Bracketed {
    pub factor: f64,
    pub porosity: f64,
    pub stop: String,
}

/// Steps of a bracketing search spent on finding a bracket at most: widening it ×4, or
/// moving a failed end towards the other.
pub const MAX_BRACKET_STEPS: usize = 8;

/// Bracketing search on log(s) for a factor s whose candidate's final porosity is
/// `target`, from [lo, hi] (run together as the first round).
///
/// - **A failed end** (a soft tablet the punch cannot drive to its pressure; a stiff one
///   that blows up) is a limit, not a result: the end moves to the geometric midpoint
///   towards the other, working end, and the search never steps past a failed factor
///   again.
/// - **A target outside the bracket**: the bracket moves (×4, or halfway to a known
///   failed factor) to the side whose end is nearer the target — for a monotonic porosity
///   the side the target lies on — keeping the nearer end as its other end.
/// - **Bracketed**: regula falsi in log s, kept inside the bracket, until a candidate is
///   within [`POROSITY_TOLERANCE`], for [`MAX_BISECTIONS`] steps at most, or until the
///   bracket is narrower than [`MIN_BRACKET_RATIO`].
///
/// A target the tablet does not reach — beyond every working factor, or in a porosity
/// range the failed factors cut off — is not an error: the candidate nearest it comes back
/// with a `stop` that says what range the candidates covered. Only a search whose every
/// candidate failed is.
pub fn bracket_factor(
    target: f64,
    (lo, hi): (f64, f64),
    eval: &mut EvaluateFactors,
) -> Result<Bracketed> {
    let mut tried: Vec<(f64, Option<f64>)> = Vec::new();
    let mut run = |factors: &[f64], tried: &mut Vec<(f64, Option<f64>)>| -> Result<()> {
        let out = eval(factors)?;
        tried.extend(factors.iter().copied().zip(out));
        Ok(())
    };
    let miss = |e: f64| (e - target).abs();
    let within = |tried: &[(f64, Option<f64>)]| {
        tried
            .iter()
            .any(|(_, e)| e.is_some_and(|e| miss(e) <= POROSITY_TOLERANCE))
    };
    run(&[lo, hi], &mut tried)?;
    let mut bracket: Option<[(f64, f64); 2]> = None;
    let mut stop = String::new();
    for _ in 0..MAX_BRACKET_STEPS {
        if within(&tried) {
            break;
        }
        // The working candidates in order of s, and the failed factors nearest them.
        let mut pts: Vec<(f64, f64)> = tried
            .iter()
            .filter_map(|&(s, e)| e.map(|e| (s, e)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let Some(&(first, _)) = pts.first() else {
            // Nothing ran: their midpoint once, then the search gives up.
            if tried.len() > 2 {
                break;
            }
            run(&[(lo * hi).sqrt()], &mut tried)?;
            continue;
        };
        let last = pts[pts.len() - 1].0;
        let failed = tried.iter().filter(|(_, e)| e.is_none()).map(|&(s, _)| s);
        let fail_below = failed.clone().filter(|&s| s < first).reduce(f64::max);
        let fail_above = failed.filter(|&s| s > last).reduce(f64::min);
        if let Some(pair) = pts
            .windows(2)
            .find(|w| (w[0].1 - target) * (w[1].1 - target) <= 0.0)
        {
            bracket = Some([pair[0], pair[1]]);
            break;
        }
        let b = (0..pts.len())
            .min_by(|&i, &j| miss(pts[i].1).total_cmp(&miss(pts[j].1)))
            .expect("a working candidate");
        let s_b = pts[b].0;
        let next = if b == 0 || b == pts.len() - 1 {
            // The target lies beyond an end (for a monotonic porosity): go on past it, ×4,
            // or halfway to the failed factor there.
            let down = b == 0 && (pts.len() == 1 || pts[0].0 < pts[1].0);
            let limit = if down { fail_below } else { fail_above };
            match limit {
                Some(f) if (s_b / f).max(f / s_b) < MIN_BRACKET_RATIO => {
                    stop = format!(
                        "with the target beyond the working factors: factors {}{:.4} fail \
                         (see the candidates)",
                        if down { "≤ " } else { "≥ " },
                        f
                    );
                    break;
                }
                Some(f) => (s_b * f).sqrt(),
                None if down => s_b / 4.0,
                None => s_b * 4.0,
            }
        } else {
            // The nearest candidate lies between farther ones on the same side of the
            // target: the porosity has an extremum there. Golden-section step into the
            // wider side, until its neighbours are within the bracket ratio.
            let (l, r) = (pts[b - 1].0, pts[b + 1].0);
            if r / l < MIN_BRACKET_RATIO {
                stop = format!(
                    "with the target beyond the porosity's extremum (s = {s_b:.4}, final \
                     porosity {:.4})",
                    pts[b].1
                );
                break;
            }
            let side = if (s_b / l).ln() > (r / s_b).ln() {
                l
            } else {
                r
            };
            s_b * (side / s_b).powf(0.382)
        };
        run(&[next], &mut tried)?;
    }
    let fails = |below: bool| {
        let working: Vec<f64> = tried
            .iter()
            .filter(|(_, e)| e.is_some())
            .map(|&(s, _)| s)
            .collect();
        let (min, max) = working
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &s| {
                (a.min(s), b.max(s))
            });
        tried
            .iter()
            .filter(|(_, e)| e.is_none())
            .map(|&(s, _)| s)
            .filter(|&s| if below { s < min } else { s > max })
            .reduce(if below { f64::max } else { f64::min })
    };
    if let Some([(mut lo, mut e_a), (mut hi, mut e_b)]) = bracket {
        stop = format!("after {MAX_BISECTIONS} bisections");
        for _ in 0..MAX_BISECTIONS {
            if within(&tried) {
                break;
            }
            if hi / lo < MIN_BRACKET_RATIO {
                stop = format!(
                    "with the bracket closed to {:.0}% of the stiffness: the compaction's \
                     noise is larger than the tolerance",
                    100.0 * (MIN_BRACKET_RATIO - 1.0)
                );
                break;
            }
            // Interpolate in log s on the porosity (regula falsi), kept inside the bracket.
            let (a, b) = (lo.ln(), hi.ln());
            let (fa, fb) = (e_a - target, e_b - target);
            let t = if fb != fa { -fa / (fb - fa) } else { 0.5 };
            let mid = (a + t.clamp(0.1, 0.9) * (b - a)).exp();
            run(&[mid], &mut tried)?;
            let Some(e) = tried[tried.len() - 1].1 else {
                stop = format!("with a failed candidate inside the bracket (factor {mid:.4})");
                break;
            };
            if (e - target) * fa > 0.0 {
                (lo, e_a) = (mid, e);
            } else {
                (hi, e_b) = (mid, e);
            }
        }
    } else if stop.is_empty() && !within(&tried) {
        let range = tried.iter().filter_map(|(_, e)| *e);
        let (min, max) = range.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), e| {
            (a.min(e), b.max(e))
        });
        stop = if min <= max {
            let mut note = format!(
                "with the target outside the final porosities the candidates reached \
                 ({min:.4}–{max:.4}) after {MAX_BRACKET_STEPS} steps"
            );
            if let Some(f) = fails(true) {
                note += &format!("; factors ≤ {f:.4} fail");
            }
            if let Some(f) = fails(false) {
                note += &format!("; factors ≥ {f:.4} fail");
            }
            note
        } else {
            String::new()
        };
    }
    let Some((factor, porosity)) = tried
        .iter()
        .filter_map(|&(s, e)| e.map(|e| (s, e)))
        .min_by(|x, y| miss(x.1).total_cmp(&miss(y.1)))
    else {
        return Err(Error::Run(format!(
            "every candidate of the search failed (factors {})",
            tried
                .iter()
                .map(|(s, _)| format!("{s:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    };
    if miss(porosity) <= POROSITY_TOLERANCE {
        stop.clear();
    }
    Ok(Bracketed {
        factor,
        porosity,
        stop,
    })
}

/// The vertex of the least-squares parabola through `points` (x, y), when the parabola
/// opens upwards and its vertex lies within the points' x range.
pub fn least_squares_vertex(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    if points.len() < 3 {
        return None;
    }
    // Centred and scaled abscissa u = (x − mean)/spread keeps the normal equations well
    // conditioned; y = c0 + c1·u + c2·u².
    let mean = points.iter().map(|p| p.0).sum::<f64>() / n;
    let spread = points
        .iter()
        .map(|p| (p.0 - mean).abs())
        .fold(0.0, f64::max);
    if spread.is_nan() || spread <= 0.0 {
        return None;
    }
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for &(x, y) in points {
        let u = (x - mean) / spread;
        let basis = [1.0, u, u * u];
        for i in 0..3 {
            b[i] += basis[i] * y;
            for j in 0..3 {
                a[i][j] += basis[i] * basis[j];
            }
        }
    }
    let c = solve3(a, b)?;
    if c[2].is_nan() || c[2] <= 0.0 {
        return None;
    }
    let vertex = mean - spread * c[1] / (2.0 * c[2]);
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.0), hi.max(p.0))
        });
    (lo..=hi).contains(&vertex).then_some(vertex)
}

/// Solves a 3×3 linear system by Gaussian elimination with partial pivoting; `None` when
/// it is singular.
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    let scale = a.iter().flatten().fold(0.0_f64, |m, v| m.max(v.abs()));
    for col in 0..3 {
        let pivot = (col..3).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        let size = a[pivot][col].abs();
        if size.is_nan() || size <= 1e-12 * scale {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..3 {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (v, p) in a[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *v -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let rest: f64 = (row + 1..3).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - rest) / a[row][row];
    }
    Some(x)
}

/// The k1 at the vertex of the least-squares parabola (in ln k1) through the mean square
/// errors of every k1 candidate in `[lo, hi]`: the profile's RMSE is chaotic at the level
/// of the differences near its minimum (docs/calibration.md), so every candidate near the
/// minimum is used instead of the best three.
fn k1_vertex(candidates: &[Candidate], (lo, hi): (f64, f64)) -> Option<f64> {
    let points: Vec<(f64, f64)> = candidates
        .iter()
        .filter(|c| c.stage.starts_with("k1") && c.rmse.is_finite())
        .filter(|c| (lo..=hi).contains(&c.k1_n_per_m))
        .map(|c| (c.k1_n_per_m.ln(), c.rmse * c.rmse))
        .collect();
    least_squares_vertex(&points).map(f64::exp)
}

/// The result of the several-target search.
#[derive(Debug, Clone, PartialEq)]
pub struct JointFit {
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    /// The final porosity at each target's pressure with (k1, kp), in the targets' order.
    pub porosities: Vec<f64>,
    /// ∂(final porosity)/∂ln k1 and ∂/∂ln kp at each target (empty when a
    /// finite-difference candidate failed).
    pub sensitivities: Vec<[f64; 2]>,
    /// Whether every target is within [`POROSITY_TOLERANCE`].
    pub converged: bool,
    pub rounds: usize,
    /// How the search ended, in words.
    pub note: String,
}

/// A point of the several-target search: (k1, kp), the residuals (final porosity −
/// target) at every target, and the finite-difference sensitivities (columns ∂/∂ln k1,
/// ∂/∂ln kp), each `None` where a compaction failed.
#[derive(Debug, Clone)]
struct JointPoint {
    k: [f64; 2],
    residuals: Option<Vec<f64>>,
    jacobian: Option<[Vec<f64>; 2]>,
}

impl JointPoint {
    fn cost(&self) -> f64 {
        self.residuals
            .as_ref()
            .map_or(f64::INFINITY, |r| r.iter().map(|e| e * e).sum())
    }
    fn largest_miss(&self) -> f64 {
        self.residuals
            .as_ref()
            .map_or(f64::INFINITY, |r| r.iter().fold(0.0, |m, e| m.max(e.abs())))
    }
}

/// (k1, kp) kept in the search's bounds: k1 within SPEC §8's range, kp at least
/// [`KP_OVER_K1_MIN`] × k1 (unchanged, to the bit, inside them).
fn joint_bounds([k1, kp]: [f64; 2]) -> [f64; 2] {
    let (lo, hi) = K1_RANGE_N_PER_M;
    let k1 = k1.clamp(lo, hi);
    [k1, kp.max(KP_OVER_K1_MIN * k1)]
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The cosine between the two sensitivity columns (∂/∂ln k1 and ∂/∂ln kp over the
/// targets): ±1 when the targets cannot tell k1 from kp.
fn column_cosine(jac: &[Vec<f64>; 2]) -> f64 {
    dot(&jac[0], &jac[1]) / (dot(&jac[0], &jac[0]) * dot(&jac[1], &jac[1])).sqrt()
}

/// The damped Gauss–Newton (Levenberg–Marquardt) step for residuals `r` with sensitivity
/// columns `jac`: (JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr, shortened to [`MAX_JOINT_STEP_LN`].
/// `None` when the system is singular (the targets do not tell k1 from kp).
fn damped_step(jac: &[Vec<f64>; 2], r: &[f64], lambda: f64) -> Option<[f64; 2]> {
    let (a11, a12, a22) = (
        dot(&jac[0], &jac[0]),
        dot(&jac[0], &jac[1]),
        dot(&jac[1], &jac[1]),
    );
    let (g1, g2) = (dot(&jac[0], r), dot(&jac[1], r));
    let (d11, d22) = (a11 * (1.0 + lambda), a22 * (1.0 + lambda));
    let det = d11 * d22 - a12 * a12;
    if det.is_nan() || det <= 1e-12 * d11 * d22 {
        return None;
    }
    let step = [-(d22 * g1 - a12 * g2) / det, -(d11 * g2 - a12 * g1) / det];
    let longest = step[0].abs().max(step[1].abs());
    let shorten = (MAX_JOINT_STEP_LN / longest).min(1.0);
    Some([step[0] * shorten, step[1] * shorten])
}

/// Fits k1 and kp together to several targets (final porosity at a peak pressure) from
/// `start` (k1, kp), by a damped Gauss–Newton search in (ln k1, ln kp) on the residuals
/// final porosity − target of every target.
///
/// Each round is one call of `eval` with 3 trials per target: the point (stage `joint`),
/// then the point with k1 changed by [`JOINT_STEP_LN`] (`joint_dk1`; upwards unless a
/// bound is in the way), then with kp changed so (`joint_dkp`), each for every target in
/// order. A step that lowers the sum of squared residuals is taken and the damping λ
/// lowered; otherwise the best point stays and λ rises (a shorter step, closer to steepest
/// descent). It stops when every residual is within [`POROSITY_TOLERANCE`], after
/// [`MAX_JOINT_ROUNDS`] rounds, when the step falls below [`MIN_JOINT_STEP_LN`] (the
/// targets cannot all be met by one k1 and kp, or a bound holds), when a
/// finite-difference candidate failed, or when the final porosity depends on neither k1
/// nor kp; the best point comes back with `converged` and a note saying which.
pub fn fit_targets(targets: &[Target], start: (f64, f64), eval: &mut Evaluate) -> Result<JointFit> {
    let m = targets.len();
    let mut probe = |k: [f64; 2]| -> Result<JointPoint> {
        let up = [k[0] * JOINT_STEP_LN.exp(), k[1]];
        let h_k1 = if joint_bounds(up) == up {
            JOINT_STEP_LN
        } else {
            -JOINT_STEP_LN
        };
        let h_kp = JOINT_STEP_LN;
        let mut trials = Vec::with_capacity(3 * m);
        for (stage, dx) in [
            ("joint", [0.0, 0.0]),
            ("joint_dk1", [h_k1, 0.0]),
            ("joint_dkp", [0.0, h_kp]),
        ] {
            trials.extend(targets.iter().map(|t| Trial {
                stage,
                k1_n_per_m: k[0] * dx[0].exp(),
                kp_n_per_m: k[1] * dx[1].exp(),
                pressure_mpa: t.pressure_mpa,
                target_porosity: Some(t.porosity),
            }));
        }
        // A non-finite porosity (no measurable tablet) is a failed candidate, not a value:
        // NaN residuals would read as a miss of 0 (f64::max skips NaN).
        let out: Vec<Option<f64>> = eval(&trials)?
            .into_iter()
            .map(|e| e.filter(|e| e.is_finite()))
            .collect();
        assert_eq!(out.len(), trials.len(), "one result per trial");
        let residuals: Option<Vec<f64>> = (0..m)
            .map(|j| out[j].map(|e| e - targets[j].porosity))
            .collect();
        let column = |block: usize, h: f64| -> Option<Vec<f64>> {
            (0..m)
                .map(|j| Some((out[block * m + j]? - out[j]?) / h))
                .collect()
        };
        let jacobian = match (column(1, h_k1), column(2, h_kp)) {
            (Some(a), Some(b)) => Some([a, b]),
            _ => None,
        };
        Ok(JointPoint {
            k,
            residuals,
            jacobian,
        })
    };
    let k0 = joint_bounds([start.0, start.1]);
    let mut best = probe(k0)?;
    if best.residuals.is_none() {
        return Err(Error::Run(format!(
            "the compaction with the start point k1 = {:.0} N/m, kp = {:.0} N/m fails at a \
             target (a pressure it cannot reach within the stroke, or an unstable run): \
             start from other [contact] values",
            k0[0], k0[1]
        )));
    }
    let mut rounds = 1;
    let mut lambda = 0.0;
    let stop = loop {
        if best.largest_miss() <= POROSITY_TOLERANCE {
            break String::new();
        }
        if rounds >= MAX_JOINT_ROUNDS {
            break format!("the round limit ({MAX_JOINT_ROUNDS}) is reached");
        }
        let (Some(jac), Some(r)) = (&best.jacobian, &best.residuals) else {
            break "a finite-difference candidate failed".to_string();
        };
        // Marquardt's damping makes a rank-deficient system (targets that do not tell k1
        // from kp) solvable: it then moves along what the targets do tell.
        if damped_step(jac, r, lambda).is_none() {
            lambda = lambda.max(0.01);
        }
        let Some(step) = damped_step(jac, r, lambda) else {
            break "the final porosity depends on neither k1 nor kp here".to_string();
        };
        let next = joint_bounds([best.k[0] * step[0].exp(), best.k[1] * step[1].exp()]);
        let moved = |i: usize| (next[i] / best.k[i]).ln().abs();
        if moved(0).max(moved(1)) < MIN_JOINT_STEP_LN {
            break "the step vanished: this is the least-squares point (the targets cannot \
                   all be met by one k1 and kp), or a bound holds it"
                .to_string();
        }
        let point = probe(next)?;
        rounds += 1;
        if point.cost() < best.cost() {
            let jacobian = point.jacobian.clone().or(best.jacobian.take());
            best = JointPoint { jacobian, ..point };
            lambda = if lambda > 1e-3 { lambda / 4.0 } else { 0.0 };
        } else {
            lambda = (lambda * 4.0).max(0.25);
        }
    };
    let residuals = best
        .residuals
        .clone()
        .expect("the best point has residuals");
    let converged = stop.is_empty();
    let (worst, miss) = residuals
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .map(|(j, e)| (targets[j].pressure_mpa, *e))
        .expect("targets");
    let note = if converged {
        format!(
            "every target within {POROSITY_TOLERANCE} after {rounds} round(s) of {} candidates",
            3 * m
        )
    } else {
        format!(
            "NOT converged after {rounds} round(s): {stop}; largest miss {miss:+.4} at \
             {worst} MPa (tolerance {POROSITY_TOLERANCE})"
        )
    };
    let sensitivities = best.jacobian.as_ref().map_or(Vec::new(), |[a, b]| {
        a.iter().zip(b).map(|(&d1, &dp)| [d1, dp]).collect()
    });
    let mut note = note;
    if let Some(cosine) = best.jacobian.as_ref().map(column_cosine) {
        if cosine.abs() > PARALLEL_COSINE {
            note.push_str(&format!(
                "; the targets hardly tell k1 from kp (their sensitivities are parallel to \
                 {:.4}): many (k1, kp) meet them about as well",
                cosine.abs()
            ));
        }
    }
    Ok(JointFit {
        k1_n_per_m: best.k[0],
        kp_n_per_m: best.k[1],
        porosities: residuals
            .iter()
            .zip(targets)
            .map(|(e, t)| e + t.porosity)
            .collect(),
        sensitivities,
        converged,
        rounds,
        note,
    })
}

/// Refuses goals the calibration cannot pursue (before any packing is made).
pub fn check_goal(goal: &Goal) -> Result<()> {
    match goal {
        Goal::Targets { targets, .. } if targets.is_empty() => {
            Err(Error::option("target", "none", "give at least one"))
        }
        _ => Ok(()),
    }
}

/// Runs a calibration of `config` on `packing` (generated once by the caller).
pub fn calibrate(
    config: &Config,
    packing: &Particles,
    device: &Device,
    goal: &Goal,
) -> Result<Calibration> {
    check_goal(goal)?;
    let mut cal = Calibrator {
        config,
        packing,
        device,
        candidates: Vec::new(),
        rounds: 0,
    };
    let pressure = config.compaction.target_pressure_mpa;
    let (k1_0, kp_0) = (config.contact.k1_n_per_m, config.contact.kp_n_per_m);
    let bracket_note = |miss: f64, stop: &str| {
        if miss.abs() <= POROSITY_TOLERANCE {
            format!("final porosity within {POROSITY_TOLERANCE} of the target")
        } else {
            format!(
                "NOT converged: final porosity {miss:+.4} off the target (tolerance \
                 {POROSITY_TOLERANCE}) {stop}"
            )
        }
    };
    match goal {
        Goal::Profile {
            profile,
            final_porosity,
        } => {
            let measured = scaled(
                &profile
                    .x
                    .iter()
                    .zip(&profile.porosity)
                    .map(|(&x, &e)| (x, e))
                    .collect::<Vec<_>>(),
            );
            let ratio = kp_0 / k1_0;
            let (lo, hi) = K1_RANGE_N_PER_M;
            let grid: Vec<f64> = (0..K1_GRID)
                .map(|i| lo * (hi / lo).powf(i as f64 / (K1_GRID - 1) as f64))
                .collect();
            let params: Vec<_> = grid.iter().map(|&k1| (k1, ratio * k1, pressure)).collect();
            let first = cal.round("k1_grid", &params, Some(&measured), profile.axis)?;
            let best = (0..first.len())
                .min_by(|&a, &b| first[a].0.rmse.total_cmp(&first[b].0.rmse))
                .expect("a grid");
            let (a, b) = (
                grid[best.saturating_sub(1)],
                grid[(best + 1).min(grid.len() - 1)],
            );
            let refine: Vec<f64> = (1..=K1_REFINE)
                .map(|i| a * (b / a).powf(i as f64 / (K1_REFINE + 1) as f64))
                .collect();
            let params: Vec<_> = refine
                .iter()
                .map(|&k1| (k1, ratio * k1, pressure))
                .collect();
            cal.round("k1_refine", &params, Some(&measured), profile.axis)?;
            // k1 is the vertex of the least-squares parabola through every candidate
            // between the best grid point's neighbours (the grid's spacing, ~19%, would
            // otherwise bound its accuracy), run once more for its RMSE; the least RMSE
            // where the errors have no such minimum.
            let vertex = k1_vertex(&cal.candidates, (a, b));
            let fitted = match vertex {
                Some(k1) => cal
                    .round(
                        "k1_fit",
                        &[(k1, ratio * k1, pressure)],
                        Some(&measured),
                        profile.axis,
                    )?
                    .remove(0)
                    .0
                    .failed
                    .is_none()
                    .then_some(k1),
                None => None,
            };
            let k1 = fitted.unwrap_or_else(|| {
                cal.candidates
                    .iter()
                    .min_by(|x, y| x.rmse.total_cmp(&y.rmse))
                    .expect("candidates")
                    .k1_n_per_m
            });
            // kp at that k1, bracketing the target final porosity (kp > k1 always).
            let ((fit, curve), stop) = cal.bracket(
                "kp",
                *final_porosity,
                pressure,
                ((ratio * 0.5).max(1.5), ratio * 2.0),
                &|s| (k1, s.max(KP_OVER_K1_MIN) * k1),
                Some(&measured),
                profile.axis,
            )?;
            let miss = fit.final_porosity - final_porosity;
            let how = if fitted.is_some() {
                "k1 from the least-squares parabola of the profile's errors"
            } else {
                "k1 the least-RMSE candidate (the errors have no parabolic minimum)"
            };
            Ok(Calibration {
                k1_n_per_m: k1,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: fit.rmse,
                targets: vec![TargetFit {
                    pressure_mpa: pressure,
                    target_porosity: *final_porosity,
                    final_porosity: fit.final_porosity,
                }],
                converged: miss.abs() <= POROSITY_TOLERANCE,
                note: format!("{how}; {}", bracket_note(miss, &stop)),
                sensitivities: Vec::new(),
                measured_scaled: measured,
                simulated_scaled: curve,
                candidates: cal.candidates,
                backend: device.kind(),
            })
        }
        Goal::Targets { targets, one } if targets.len() == 1 => {
            let first = targets[0];
            let ((fit, _), stop) = match one {
                OneTargetFit::Scale => cal.bracket(
                    "scale",
                    first.porosity,
                    first.pressure_mpa,
                    (0.5, 2.0),
                    &|s| (s * k1_0, s * kp_0),
                    None,
                    ProfileAxis::Time,
                )?,
                OneTargetFit::Kp => cal.bracket(
                    "kp",
                    first.porosity,
                    first.pressure_mpa,
                    (((kp_0 / k1_0) * 0.5).max(1.5), (kp_0 / k1_0) * 2.0),
                    &|s| (k1_0, s.max(KP_OVER_K1_MIN) * k1_0),
                    None,
                    ProfileAxis::Time,
                )?,
            };
            let miss = fit.final_porosity - first.porosity;
            Ok(Calibration {
                k1_n_per_m: fit.k1_n_per_m,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: f64::NAN,
                targets: vec![TargetFit {
                    pressure_mpa: first.pressure_mpa,
                    target_porosity: first.porosity,
                    final_porosity: fit.final_porosity,
                }],
                converged: miss.abs() <= POROSITY_TOLERANCE,
                note: bracket_note(miss, &stop),
                sensitivities: Vec::new(),
                measured_scaled: Vec::new(),
                simulated_scaled: Vec::new(),
                candidates: cal.candidates,
                backend: device.kind(),
            })
        }
        Goal::Targets { targets, .. } => {
            let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
                Ok(cal
                    .trials(trials, None, ProfileAxis::Time)?
                    .iter()
                    .map(|(c, _)| usable_porosity(c))
                    .collect())
            };
            let fit = fit_targets(targets, (k1_0, kp_0), &mut eval)?;
            Ok(Calibration {
                k1_n_per_m: fit.k1_n_per_m,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: f64::NAN,
                targets: targets
                    .iter()
                    .zip(&fit.porosities)
                    .map(|(t, &e)| TargetFit {
                        pressure_mpa: t.pressure_mpa,
                        target_porosity: t.porosity,
                        final_porosity: e,
                    })
                    .collect(),
                converged: fit.converged,
                note: fit.note,
                sensitivities: fit.sensitivities,
                measured_scaled: Vec::new(),
                simulated_scaled: Vec::new(),
                candidates: cal.candidates,
                backend: device.kind(),
            })
        }
    }
}

/// Options of `tabletdem calibrate`.
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    pub output: std::path::PathBuf,
    pub force: bool,
    pub progress: bool,
    pub backend: crate::engine::Backend,
}

/// Calibrates `setup`'s config against `goal` and writes `candidates.csv`,
/// `calibration.json`, `calibrated.toml` (the config with the fitted values) and the plots
/// into `opts.output`. The packing is generated once, from the config's seed.
pub fn run_calibration(setup: &Setup, goal: &Goal, opts: &CalibrateOptions) -> Result<Calibration> {
    use crate::io::svg::Plot;
    use crate::io::{check_output_dir, prepare_output_dir, write_atomic, write_json};
    check_goal(goal)?;
    check_output_dir(&opts.output, opts.force)?;
    let device = Device::open(opts.backend)?;
    if opts.progress {
        eprintln!("engine: {}", device.describe());
    }
    let (packing, _) = crate::protocol::packing::generate_packing(setup, &device, opts.progress)?;
    let cal = calibrate(&setup.config, &packing, &device, goal)?;
    prepare_output_dir(&opts.output, opts.force)?;
    let mut series = Series::new(&[
        "round",
        "k1_n_per_m",
        "kp_n_per_m",
        "target_pressure_mpa",
        "target_porosity",
        "rmse",
        "final_porosity",
        "peak_pressure_mpa",
        "dt_s",
    ]);
    for c in &cal.candidates {
        series.push(vec![
            c.round as f64,
            c.k1_n_per_m,
            c.kp_n_per_m,
            c.target_pressure_mpa,
            c.target_porosity.unwrap_or(f64::NAN),
            c.rmse,
            c.final_porosity,
            c.peak_pressure_mpa,
            c.dt_s,
        ]);
    }
    let stages: Vec<String> = cal
        .candidates
        .iter()
        .enumerate()
        .map(|(i, c)| match &c.failed {
            Some(why) => format!("candidate {i}: {} — failed: {why}", c.stage),
            None => format!("candidate {i}: {}", c.stage),
        })
        .collect();
    let mut header = vec![
        format!(
            "tabletdem {} calibration of {:?}: chosen k1 = {} N/m, kp = {} N/m",
            env!("CARGO_PKG_VERSION"),
            setup.config.name,
            cal.k1_n_per_m,
            cal.kp_n_per_m
        ),
        cal.note.clone(),
        "candidates of one round ran together; target_porosity NaN: a k1 candidate".into(),
    ];
    header.extend(stages);
    series.write(&opts.output.join("candidates.csv"), &header)?;
    write_json(&opts.output.join("calibration.json"), &cal)?;
    let mut fitted = setup.config.clone();
    fitted.contact.k1_n_per_m = cal.k1_n_per_m;
    fitted.contact.kp_n_per_m = cal.kp_n_per_m;
    let toml = toml::to_string(&fitted).map_err(|e| Error::Run(e.to_string()))?;
    write_atomic(&opts.output.join("calibrated.toml"), toml.as_bytes())?;
    if !cal.measured_scaled.is_empty() {
        Plot::new(
            "Scaled loading curves: measured and calibrated",
            "scaled abscissa (–)",
            "scaled porosity (–)",
        )
        .line_with_markers("measured", cal.measured_scaled.clone())
        .line(
            format!(
                "simulated, k1 = {:.0} N/m, kp = {:.0} N/m",
                cal.k1_n_per_m, cal.kp_n_per_m
            ),
            cal.simulated_scaled.clone(),
        )
        .write(&opts.output.join("profile_fit.svg"))?;
        let mut k1_points: Vec<(f64, f64)> = cal
            .candidates
            .iter()
            .filter(|c| c.rmse.is_finite() && c.stage.starts_with("k1"))
            .map(|c| (c.k1_n_per_m, c.rmse))
            .collect();
        k1_points.sort_by(|a, b| a.0.total_cmp(&b.0));
        Plot::new(
            "RMSE of the scaled loading curve against k1",
            "k1 (N/m)",
            "RMSE (–)",
        )
        .line_with_markers("candidates", k1_points)
        .write(&opts.output.join("rmse_vs_k1.svg"))?;
    }
    if let [only] = cal.targets[..] {
        let porosity_points: Vec<(f64, f64)> = cal
            .candidates
            .iter()
            .filter(|c| c.target_porosity.is_some() && c.final_porosity.is_finite())
            .map(|c| (c.kp_n_per_m, c.final_porosity))
            .collect();
        Plot::new(
            "Final porosity of the candidates",
            "kp (N/m)",
            "porosity after ejection (–)",
        )
        .scatter("candidates", porosity_points)
        .line(
            "target",
            [
                (cal.kp_n_per_m * 0.5, only.target_porosity),
                (cal.kp_n_per_m * 2.0, only.target_porosity),
            ],
        )
        .write(&opts.output.join("final_porosity.svg"))?;
    } else {
        let mut fitted: Vec<(f64, f64)> = cal
            .targets
            .iter()
            .map(|t| (t.pressure_mpa, t.final_porosity))
            .collect();
        fitted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let searched: Vec<(f64, f64)> = cal
            .candidates
            .iter()
            .filter(|c| c.stage == "joint" && c.final_porosity.is_finite())
            .map(|c| (c.target_pressure_mpa, c.final_porosity))
            .collect();
        Plot::new(
            "Final porosity against peak pressure: targets and calibrated",
            "peak pressure (MPa)",
            "porosity after ejection (–)",
        )
        .scatter("search points", searched)
        .scatter(
            "targets",
            cal.targets
                .iter()
                .map(|t| (t.pressure_mpa, t.target_porosity)),
        )
        .line_with_markers(
            format!(
                "calibrated, k1 = {:.0} N/m, kp = {:.0} N/m",
                cal.k1_n_per_m, cal.kp_n_per_m
            ),
            fitted,
        )
        .write(&opts.output.join("porosity_vs_pressure.svg"))?;
    }
    Ok(cal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::compaction::COLUMNS;

    #[test]
    fn scaling_removes_offsets_and_the_rmse_compares_shapes() {
        // The same curve with another offset, amplitude and duration scales to itself.
        let a: Vec<(f64, f64)> = (0..=20)
            .map(|i| (i as f64, 0.5 - 0.02 * i as f64))
            .collect();
        let b: Vec<(f64, f64)> = (0..=40)
            .map(|i| (0.1 * i as f64, 0.9 - 0.03 * i as f64))
            .collect();
        let (sa, sb) = (scaled(&a), scaled(&b));
        assert_eq!(sa.first(), Some(&(0.0, 1.0)));
        assert_eq!(sa.last(), Some(&(1.0, 0.0)));
        assert!(scaled_rmse(&sa, &sb) < 1e-12);
        // A curve bent the other way differs by a known amount: y = x² against y = x on
        // [0, 1] at 11 points: RMSE of x − x².
        let line: Vec<(f64, f64)> = (0..=10)
            .map(|i| (i as f64 / 10.0, i as f64 / 10.0))
            .collect();
        let bent: Vec<(f64, f64)> = (0..=100)
            .map(|i| (i as f64 / 100.0, (i as f64 / 100.0).powi(2)))
            .collect();
        let want = ((0..=10)
            .map(|i| {
                let x = i as f64 / 10.0;
                (x - x * x).powi(2)
            })
            .sum::<f64>()
            / 11.0)
            .sqrt();
        assert!((scaled_rmse(&line, &bent) - want).abs() < 1e-12);
        assert!(scaled_rmse(&[], &bent).is_nan());
    }

    #[test]
    fn the_loading_curve_starts_at_the_first_punch_contact_and_ends_at_the_turn() {
        let mut s = Series::new(&COLUMNS);
        let col = |n: &str| COLUMNS.iter().position(|&c| c == n).unwrap();
        for k in 0..10 {
            let mut row = vec![0.0; COLUMNS.len()];
            row[col("t_s")] = k as f64 * 1e-4;
            row[col("phase")] = if k < 7 { 0.0 } else { 1.0 };
            row[col("upper_punch_z_m")] = 1e-3 - k as f64 * 1e-5;
            row[col("porosity")] = 0.5 - 0.01 * k as f64;
            row[col("upper_punch_contacts")] = if k >= 2 { 5.0 } else { 0.0 };
            s.push(row);
        }
        let t = loading_curve(&s, ProfileAxis::Time);
        assert_eq!(t.len(), 5);
        assert_eq!(t[0], (0.0, 0.48));
        assert!((t[4].0 - 4e-4).abs() < 1e-15 && (t[4].1 - 0.44).abs() < 1e-15);
        let d = loading_curve(&s, ProfileAxis::Displacement);
        assert!((d[4].0 - 4e-5).abs() < 1e-15);
    }

    #[test]
    fn the_least_squares_parabola_finds_the_minimum_and_averages_noise() {
        // RMSE = |ln(k1/8000)| (MSE a parabola in ln k1 with its vertex at 8000) on 8
        // points 8% apart: the vertex is exact.
        let k1s: Vec<f64> = (0..8).map(|i| 6000.0 * 1.08f64.powi(i)).collect();
        let candidates = |noise: &dyn Fn(usize) -> f64| -> Vec<Candidate> {
            k1s.iter()
                .enumerate()
                .map(|(i, &k1)| Candidate {
                    stage: "k1_refine",
                    round: 1,
                    k1_n_per_m: k1,
                    kp_n_per_m: 14.0 * k1,
                    target_pressure_mpa: 100.0,
                    target_porosity: None,
                    rmse: (k1 / 8000.0).ln().abs() + noise(i),
                    final_porosity: 0.2,
                    peak_pressure_mpa: 100.0,
                    dt_s: 1e-7,
                    failed: None,
                })
                .collect()
        };
        let window = (k1s[0], k1s[7]);
        let exact = k1_vertex(&candidates(&|_| 0.0), window).unwrap();
        assert!((exact / 8000.0 - 1.0).abs() < 1e-9, "{exact}");
        // With an error of up to ±0.01 in each RMSE (200 draws of a fixed generator), the
        // parabola through all 8 is closer on average than the one through the best and
        // its two neighbours.
        let mut state = 12345u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let (mut all, mut three) = (0.0, 0.0);
        for _ in 0..200 {
            let noise: Vec<f64> = (0..8).map(|_| 0.01 * uniform()).collect();
            let c = candidates(&|i| noise[i]);
            all += (k1_vertex(&c, window).unwrap() / 8000.0 - 1.0).abs();
            let best = (0..8)
                .min_by(|&a, &b| c[a].rmse.total_cmp(&c[b].rmse))
                .unwrap();
            three += match best {
                1..=6 => {
                    (k1_vertex(&c, (k1s[best - 1], k1s[best + 1])).unwrap() / 8000.0 - 1.0).abs()
                }
                _ => 1.0,
            };
        }
        assert!(
            all < 0.8 * three,
            "mean error {} against {}",
            all / 200.0,
            three / 200.0
        );
        // Candidates outside the window do not count; a minimum at the window's edge and a
        // parabola opening downwards give no vertex, nor do fewer than 3 points.
        assert!(k1_vertex(&candidates(&|_| 0.0), (k1s[5], k1s[7])).is_none());
        let down: Vec<(f64, f64)> = (0..5)
            .map(|i| (i as f64, -(i as f64 - 2.0).powi(2)))
            .collect();
        assert!(least_squares_vertex(&down).is_none());
        let up: Vec<(f64, f64)> = down.iter().map(|&(x, y)| (x, -y)).collect();
        assert_eq!(least_squares_vertex(&up), Some(2.0));
        assert!(least_squares_vertex(&up[..2]).is_none());
    }

    /// A stand-in for the simulation with a known root: the final porosity rises with k1
    /// (more so at a higher pressure) and falls with kp, through a smooth monotone
    /// function, so every pair of pressures has the one root k1 = 8,000, kp = 110,000 N/m.
    fn model(k1: f64, kp: f64, pressure_mpa: f64) -> f64 {
        let z = -(pressure_mpa / 100.0).ln()
            + 0.6 * (1.0 + pressure_mpa / 100.0) * (k1 / 8_000.0).ln()
            - 0.5 * (kp / 110_000.0).ln();
        0.05 + 0.4 / (1.0 + (-z).exp())
    }

    fn targets_of(pressures: &[f64]) -> Vec<Target> {
        pressures
            .iter()
            .map(|&p| Target {
                pressure_mpa: p,
                porosity: model(8_000.0, 110_000.0, p),
            })
            .collect()
    }

    fn exact(trials: &[Trial]) -> Vec<Option<f64>> {
        trials
            .iter()
            .map(|t| Some(model(t.k1_n_per_m, t.kp_n_per_m, t.pressure_mpa)))
            .collect()
    }

    #[test]
    fn several_targets_give_back_the_stiffnesses_they_were_made_with() {
        let targets = targets_of(&[50.0, 150.0]);
        let mut calls = Vec::new();
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            calls.push(trials.to_vec());
            Ok(exact(trials))
        };
        let fit = fit_targets(&targets, (10_000.0, 140_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        for (e, t) in fit.porosities.iter().zip(&targets) {
            assert!((e - t.porosity).abs() <= POROSITY_TOLERANCE);
        }
        // Porosities within 0.002 allow k1 and kp a few per cent off in this model.
        assert!((fit.k1_n_per_m / 8_000.0 - 1.0).abs() < 0.05, "{fit:?}");
        assert!((fit.kp_n_per_m / 110_000.0 - 1.0).abs() < 0.10, "{fit:?}");
        // One call per round, each with the point and its two neighbours for every target,
        // in that order.
        assert_eq!(calls.len(), fit.rounds);
        for call in &calls {
            let stages: Vec<_> = call.iter().map(|t| t.stage).collect();
            assert_eq!(
                stages,
                [
                    "joint",
                    "joint",
                    "joint_dk1",
                    "joint_dk1",
                    "joint_dkp",
                    "joint_dkp"
                ]
            );
            let pressures: Vec<_> = call.iter().map(|t| t.pressure_mpa).collect();
            assert_eq!(pressures, [50.0, 150.0, 50.0, 150.0, 50.0, 150.0]);
            assert_eq!(call[3].target_porosity, Some(targets[1].porosity));
            let step = |a: f64, b: f64| (a / b).ln() - JOINT_STEP_LN;
            assert!(step(call[2].k1_n_per_m, call[0].k1_n_per_m).abs() < 1e-12);
            assert_eq!(call[2].kp_n_per_m, call[0].kp_n_per_m);
            assert!(step(call[4].kp_n_per_m, call[0].kp_n_per_m).abs() < 1e-12);
            assert_eq!(call[4].k1_n_per_m, call[0].k1_n_per_m);
        }
        // The sensitivities are the model's: porosity rises with k1, falls with kp.
        assert!(fit
            .sensitivities
            .iter()
            .all(|[d1, dp]| *d1 > 0.0 && *dp < 0.0));
    }

    #[test]
    fn three_targets_with_noise_are_met_from_far_away() {
        // A chaotic-looking error of up to ±0.0005 on top of the model, a function of the
        // exact parameters like the DEM's; the start is a factor 2–3 off in both.
        let targets = targets_of(&[40.0, 100.0, 200.0]);
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            Ok(exact(trials)
                .into_iter()
                .zip(trials)
                .map(|(e, t)| {
                    let noise = 0.0005 * (t.k1_n_per_m * 7.3 + t.kp_n_per_m * 0.11).sin();
                    e.map(|e| e + noise)
                })
                .collect())
        };
        let fit = fit_targets(&targets, (3_000.0, 300_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        assert!((fit.k1_n_per_m / 8_000.0 - 1.0).abs() < 0.05, "{fit:?}");
        assert!((fit.kp_n_per_m / 110_000.0 - 1.0).abs() < 0.15, "{fit:?}");
    }

    #[test]
    fn targets_no_stiffness_can_meet_are_reported_not_converged() {
        // Two targets at the same pressure with different porosities: the search ends at
        // the least-squares point between them and says it did not converge, how far off
        // it is, and that the targets cannot tell k1 from kp.
        let targets = [0.20, 0.26].map(|porosity| Target {
            pressure_mpa: 100.0,
            porosity,
        });
        let mut rounds = 0;
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            rounds += 1;
            Ok(exact(trials))
        };
        let fit = fit_targets(&targets, (8_000.0, 110_000.0), &mut eval).unwrap();
        assert!(!fit.converged);
        assert!(fit.note.starts_with("NOT converged"), "{}", fit.note);
        assert!(fit.note.contains("largest miss"), "{}", fit.note);
        assert!(fit.note.contains("hardly tell k1 from kp"), "{}", fit.note);
        assert!(fit.rounds <= MAX_JOINT_ROUNDS && rounds == fit.rounds);
        assert!((fit.porosities[0] - 0.23).abs() < 0.001, "{fit:?}");
    }

    #[test]
    fn a_failed_compaction_is_not_taken_and_a_failed_start_is_refused() {
        let targets = targets_of(&[50.0, 150.0]);
        // The second round's point "cannot reach its pressure".
        let mut calls = 0;
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            calls += 1;
            let mut out = exact(trials);
            if calls == 2 {
                out[0] = None;
            }
            Ok(out)
        };
        let fit = fit_targets(&targets, (10_000.0, 140_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        assert!(fit.rounds > 2);
        let mut soft = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            Ok(exact(trials)
                .into_iter()
                .zip(trials)
                .map(|(e, t)| e.filter(|_| t.k1_n_per_m >= 3_000.0))
                .collect())
        };
        let e = fit_targets(&targets, (2_000.0, 30_000.0), &mut soft).unwrap_err();
        assert!(
            e.to_string().contains("start from other [contact] values"),
            "{e}"
        );
    }

    #[test]
    fn a_tablet_with_no_measurable_porosity_is_a_failed_candidate_not_a_fit() {
        let targets = targets_of(&[50.0, 150.0]);
        // Every start tablet falls apart (porosity NaN): refused, not "converged".
        let mut apart = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            Ok(trials.iter().map(|_| Some(f64::NAN)).collect())
        };
        let e = fit_targets(&targets, (10_000.0, 140_000.0), &mut apart).unwrap_err();
        assert!(e.to_string().contains("fails at a target"), "{e}");
        // A NaN in a later round is passed over like a failed compaction.
        let mut calls = 0;
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            calls += 1;
            let mut out = exact(trials);
            if calls == 2 {
                out[0] = Some(f64::NAN);
            }
            Ok(out)
        };
        let fit = fit_targets(&targets, (10_000.0, 140_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        assert!(fit.porosities.iter().all(|e| e.is_finite()));
    }

    /// Runs `bracket_factor` on a model of the final porosity against the factor s
    /// (`None`: a failed candidate) and returns what it found and the factors it ran.
    fn search(target: f64, model: &dyn Fn(f64) -> Option<f64>) -> (Result<Bracketed>, Vec<f64>) {
        let mut ran = Vec::new();
        let found = bracket_factor(target, (0.5, 2.0), &mut |factors: &[f64]| {
            ran.extend_from_slice(factors);
            Ok(factors.iter().map(|&s| model(s)).collect())
        });
        (found, ran)
    }

    #[test]
    fn the_bracketing_search_meets_a_target_inside_and_outside_its_first_bracket() {
        // Stiffer is more porous, 0.05 per unit of ln s (the scale fit's slope, roughly).
        let rising = |s: f64| Some(0.2 + 0.05 * s.ln());
        for target in [0.19, 0.17, 0.25, 0.12] {
            let (found, ran) = search(target, &rising);
            let found = found.unwrap();
            assert!(
                (found.porosity - target).abs() <= POROSITY_TOLERANCE,
                "{found:?}"
            );
            assert_eq!(found.stop, "");
            assert_eq!(rising(found.factor), Some(found.porosity));
            assert!(
                ran.len() <= 2 + MAX_BRACKET_STEPS + MAX_BISECTIONS,
                "{ran:?}"
            );
        }
        // kp at fixed k1: stiffer is less porous; the search needs no sign.
        let falling = |s: f64| Some(0.2 - 0.04 * s.ln());
        let (found, _) = search(0.25, &falling);
        assert_eq!(found.unwrap().stop, "");
    }

    #[test]
    fn a_failed_soft_end_is_a_limit_the_search_moves_away_from() {
        // Below s = 0.62 the punch cannot reach the pressure (the reduced PH101 tablet at
        // 170 MPa); the target needs s = exp(-0.6) ≈ 0.55 there: out of reach.
        let cut = |s: f64| (s >= 0.62).then(|| 0.2 + 0.05 * s.ln());
        let (found, ran) = search(0.17, &cut);
        let found = found.unwrap();
        assert!(found.porosity - 0.17 > POROSITY_TOLERANCE, "{found:?}");
        assert!(found.stop.contains("≤ 0.6"), "{found:?}");
        // It comes back with the working factor nearest the failures, within 2%.
        assert!(
            (found.factor / 0.62 - 1.0).abs() < 0.02,
            "{found:?} after {ran:?}"
        );
        assert!(ran.len() <= 2 + MAX_BRACKET_STEPS, "{ran:?}");
        // A target the working factors do reach is met.
        let (found, _) = search(0.185, &cut);
        let found = found.unwrap();
        assert!(
            (found.porosity - 0.185).abs() <= POROSITY_TOLERANCE,
            "{found:?}"
        );
        // So is one behind a failed stiff end.
        let stiff = |s: f64| (s <= 1.5).then(|| 0.2 + 0.05 * s.ln());
        let (found, _) = search(0.215, &stiff);
        assert!((found.unwrap().porosity - 0.215).abs() <= POROSITY_TOLERANCE);
    }

    #[test]
    fn a_target_below_the_porosity_s_minimum_gives_the_nearest_candidate_and_says_so() {
        // The reduced tablets' ejected porosity is lowest at an intermediate pressure (the
        // spring-back grows with it): a minimum of 0.150 at s = 0.65.
        let valley = |s: f64| Some(0.15 + 0.1 * (s / 0.65).ln().powi(2));
        let (found, ran) = search(0.146, &valley);
        let found = found.unwrap();
        assert!(found.stop.contains("outside"), "{found:?}");
        assert!(found.porosity < 0.155, "{found:?} after {ran:?}");
        // Every candidate failed: an error that lists them.
        let (found, ran) = search(0.15, &|_| None);
        let e = found.unwrap_err().to_string();
        assert!(e.contains("every candidate"), "{e}");
        assert_eq!(ran.len(), 3, "{ran:?}");
    }

    #[test]
    fn stiff_candidates_get_a_stable_step_and_overrides_are_refused() {
        let mut cfg = Config::quickstart();
        cfg.numerics.dt_s = 1e-6;
        cfg.numerics.mass_scaling = 1e4;
        let soft = with_stiffness(&cfg, 500.0, 7_000.0).unwrap();
        assert_eq!(soft.config.numerics.dt_s, 1e-6);
        let stiff = with_stiffness(&cfg, 1e6, 1.4e7).unwrap();
        let dt = stiff.config.numerics.dt_s;
        assert!(dt < 1e-6 && (dt - STIFF_DT_OVER_TC * stiff.tc_s).abs() < 1e-18);
        assert!(!stiff.config.swelling.enabled, "candidates do not swell");
        let mut over = cfg.clone();
        over.materials.push(crate::config::MaterialSpec {
            name: "PH101".into(),
            preset: None,
            d10_um: None,
            d50_um: None,
            d90_um: None,
            density_kg_per_m3: None,
            q_max: None,
            diffusion_um2_per_s: None,
            friction_angle_rad: None,
            contact: Some(crate::config::ContactOverride {
                k1_n_per_m: Some(9000.0),
                kp_n_per_m: None,
                kc_over_k1: None,
                phi_f: None,
                ks_over_k1: None,
                damping_ratio: None,
                g0_ns_per_m: None,
            }),
        });
        let e = with_stiffness(&over, 8000.0, 110_000.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("materials.PH101.contact"), "{e}");
    }
}
