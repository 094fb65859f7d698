//! The command line's own types: the value enums of its flags (the library's `Backend`,
//! `Scale`, `Order` and `OneTargetFit` carry no clap derive) and the parsers of its argument
//! syntaxes (`KEY=V1,V2,…`, `K1:KP`, `PRESSURE_MPA:POROSITY`). Nothing here is physics: each
//! turns what the user typed into the library's value, or says in one line why it cannot;
//! [`describe`] turns a library error back into the flags that caused it.

use clap::ValueEnum;
use tabletdem::engine::Backend;
use tabletdem::protocol::bench::Order;
use tabletdem::protocol::calibrate::{OneTargetFit, Target};
use tabletdem::protocol::reproduce::Scale;
use tabletdem::Error;

/// `--backend`: which engine to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// The best hardware GPU adapter if there is one, else the CPU engine (a software
    /// adapter such as lavapipe is slower than the CPU engine on the same cores).
    Auto,
    /// The best GPU adapter, software ones included; an error when there is none.
    Gpu,
    /// The CPU reference engine.
    Cpu,
}

impl From<BackendArg> for Backend {
    fn from(b: BackendArg) -> Backend {
        match b {
            BackendArg::Auto => Backend::Auto,
            BackendArg::Gpu => Backend::Gpu,
            BackendArg::Cpu => Backend::Cpu,
        }
    }
}

/// `reproduce --scale`: the size of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScaleArg {
    /// 400 spheres per tablet, 2 s of swelling: a smoke test of the whole study (minutes).
    Tiny,
    /// 2,000 spheres per tablet in a die of the article's aspect, the quick-start's
    /// scalings, 20 s of swelling: within an hour on 2 CPU cores.
    Reduced,
    /// The article's DEM tablet as published (about 10⁴ spheres, dt = 1e-8 s, 0.026 m/s):
    /// a GPU job.
    Full,
}

impl From<ScaleArg> for Scale {
    fn from(s: ScaleArg) -> Scale {
        match s {
            ScaleArg::Tiny => Scale::Tiny,
            ScaleArg::Reduced => Scale::Reduced,
            ScaleArg::Full => Scale::Full,
        }
    }
}

/// `bench --order`: the particles' order in memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OrderArg {
    /// Random: a packing's insertion order, or a packing file's order when it is random.
    Shuffled,
    /// Shuffled, then in spatial order (Z order of cells): what the packing stage stores.
    Spatial,
    /// Lattice order, layer by layer (row-major: x, then y, then z).
    Lattice,
}

impl From<OrderArg> for Order {
    fn from(o: OrderArg) -> Order {
        match o {
            OrderArg::Shuffled => Order::Shuffled,
            OrderArg::Spatial => Order::Spatial,
            OrderArg::Lattice => Order::Lattice,
        }
    }
}

/// `calibrate --fit`: what one target fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FitArg {
    /// A common factor of k1 and kp (their ratio kept).
    Scale,
    /// kp at the config's k1.
    Kp,
}

impl From<FitArg> for OneTargetFit {
    fn from(f: FitArg) -> OneTargetFit {
        match f {
            FitArg::Scale => OneTargetFit::Scale,
            FitArg::Kp => OneTargetFit::Kp,
        }
    }
}

/// `PRESSURE_MPA:POROSITY` (`calibrate --target`).
pub fn parse_target(s: &str) -> Result<Target, String> {
    let bad = || format!("{s:?}: expected PRESSURE_MPA:POROSITY, e.g. 170:0.146");
    let (p, e) = s.split_once(':').ok_or_else(bad)?;
    let (p, e): (f64, f64) = (
        p.trim().parse().map_err(|_| bad())?,
        e.trim().parse().map_err(|_| bad())?,
    );
    if !(p.is_finite() && p > 0.0) {
        return Err(format!("{s:?}: the pressure must be positive (MPa)"));
    }
    if !(0.0..1.0).contains(&e) {
        return Err(format!("{s:?}: the porosity must be a fraction in [0, 1)"));
    }
    Ok(Target {
        pressure_mpa: p,
        porosity: e,
    })
}

/// `KEY=V1,V2,…` (`sweep --set`).
pub fn parse_set(s: &str) -> Result<(String, Vec<String>), String> {
    let (key, values) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?} is not KEY=V1,V2,… (a config key and its values)"))?;
    let key = key.trim();
    if key.is_empty() {
        return Err(format!("{s:?} has no key before '='"));
    }
    let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
    if values.iter().any(String::is_empty) {
        return Err(format!("{s:?}: a value is empty (KEY=V1,V2,…)"));
    }
    Ok((key.to_string(), values))
}

/// `K1:KP` in N/m (`reproduce --calibrated`).
pub fn parse_stiffnesses(s: &str) -> Result<(f64, f64), String> {
    let (k1, kp) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?} is not K1:KP (two stiffnesses in N/m)"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<f64>()
            .map_err(|_| format!("{v:?} is not a number (K1:KP in N/m)"))
    };
    Ok((parse(k1)?, parse(kp)?))
}

/// The line the command prints for an error. The library names a run option by its bare
/// name (`backend = gpu`) and gives no command-line advice; here an option becomes the flag
/// that sets it (the flag is the option's name with dashes), and the errors a command-line
/// user can act on get the flags that act on them.
pub fn describe(e: &Error) -> String {
    match e {
        Error::Option {
            option,
            value,
            allowed,
        } => format!(
            "option error: --{} = {value}: {allowed}",
            option.replace('_', "-")
        ),
        Error::OutputExists(_) | Error::OutputFileExists(_) => {
            format!("{e}: choose another --output or pass --force")
        }
        Error::Device(_) => {
            format!("{e} (`tabletdem resume RUN --backend cpu` goes on on the CPU)")
        }
        _ => e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_parse_and_bad_ones_say_why() {
        let t = parse_target("170:0.146").unwrap();
        assert_eq!((t.pressure_mpa, t.porosity), (170.0, 0.146));
        for (bad, why) in [
            ("170", "expected PRESSURE_MPA:POROSITY"),
            ("x:0.1", "expected"),
            ("-5:0.1", "pressure must be positive"),
            ("170:1.5", "porosity must be a fraction"),
        ] {
            let e = parse_target(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn library_errors_are_told_in_flags() {
        let e = Error::option("particles", 0, "at least 1 particle");
        assert_eq!(
            e.to_string(),
            "option error: particles = 0: at least 1 particle"
        );
        assert_eq!(
            describe(&e),
            "option error: --particles = 0: at least 1 particle"
        );
        let e = Error::OutputExists("runs/x".into());
        assert!(!e.to_string().contains("--"), "{e}");
        assert!(describe(&e).ends_with("choose another --output or pass --force"));
        let e = Error::Device("device lost".into());
        assert!(!e.to_string().contains("--"), "{e}");
        assert!(describe(&e).contains("--backend cpu"));
        // Everything else is the library's own line.
        let e = Error::invalid("numerics.dt_s", 0, "positive");
        assert_eq!(describe(&e), e.to_string());
    }

    #[test]
    fn every_flag_value_maps_to_the_librarys_own() {
        // The names the user types are the library's serialised names.
        for b in BackendArg::value_variants() {
            let name = b.to_possible_value().unwrap().get_name().to_string();
            let lib = serde_json::to_string(&Backend::from(*b)).unwrap();
            assert_eq!(lib, format!("{name:?}"));
        }
        for s in ScaleArg::value_variants() {
            let name = s.to_possible_value().unwrap().get_name().to_string();
            assert_eq!(
                serde_json::to_string(&Scale::from(*s)).unwrap(),
                format!("{name:?}")
            );
        }
        for o in OrderArg::value_variants() {
            let name = o.to_possible_value().unwrap().get_name().to_string();
            assert_eq!(
                serde_json::to_string(&Order::from(*o)).unwrap(),
                format!("{name:?}")
            );
        }
        for f in FitArg::value_variants() {
            let name = f.to_possible_value().unwrap().get_name().to_string();
            let lib = serde_json::to_string(&OneTargetFit::from(*f)).unwrap();
            assert_eq!(lib, format!("{name:?}"));
        }
    }
}
