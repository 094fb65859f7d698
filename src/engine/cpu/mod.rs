//! CPU reference stages (f64, rayon, deterministic for any thread count): one file per
//! stage of SPEC §11, each a function of the stage's name.

pub mod bin;
pub mod control;
pub mod forces;
pub mod integrate;
pub mod neighbours;
pub mod reduce;
pub mod swell;

pub use bin::{bin, CellGrid};
pub use control::control;
pub use forces::forces;
pub use integrate::integrate;
pub use neighbours::neighbours;
pub use reduce::{diagnostics, force_balance, max_displacement, reduce, Diagnostics};
pub use swell::swell;
