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
//! override uses.//!
//! The files: [`types`] (what a calibration is asked and answers), [`curve`] (the scaled
//! loading curve and its RMSE), [`bracket`] and [`joint`] (the search numerics: a bracketing
//! search on one factor, a damped Gauss–Newton search on k1 and kp; each takes the
//! simulation as a closure and knows nothing of tablets), [`candidates`] (the candidates'
//! simulations, run a round at a time) and [`run`] (the whole calibration and its outputs).

pub mod bracket;
pub mod candidates;
pub mod curve;
pub mod joint;
pub mod run;
pub mod types;

pub use bracket::*;
pub use candidates::*;
pub use curve::*;
pub use joint::*;
pub use run::*;
pub use types::*;
