//! Parameter sweeps (`tabletdem sweep`, issue 20): one config run once per value, or per
//! combination of values, of a few keys; one table of every run's summary numbers and
//! overlay plots of the main series.
//!
//! A sweep is a plan (`sweep.json`: the base config's text, the keys, the combinations),
//! one run directory per combination under `runs/`, and what [`collect`] makes of the
//! finished ones (`sweep.csv`, `sweep.md`, `plots/`). Run locally, the combinations run in
//! parallel on the CPU engine (each deterministic whatever the thread count, so a sweep's
//! run is bitwise the run made alone) and one after the other on a GPU; on a cluster,
//! [`slurm_script`] writes a job array whose task i runs combination i ([`run_task`]), and
//! [`collect`] builds the same table from whatever has finished.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Config, Setup};
use crate::engine::Backend;
use crate::error::{Error, Result};
use crate::io::svg::{Corner, Plot};
use crate::io::table::Table;
use crate::io::{prepare_output_dir, read_text, write_atomic, write_json};
use crate::protocol::run::{run_compaction, RunOptions, Stages};

/// The plan's file in a sweep directory.
pub const PLAN_FILE: &str = "sweep.json";
/// A run's record of its sweep values and wall time, beside its outputs.
pub const RUN_RECORD_FILE: &str = "sweep_run.json";
/// Process times at which the table reports the swelling (s; SPEC §9.1's study).
pub const SWELLING_TIMES_S: [f64; 3] = [3.0, 10.0, 20.0];

/// A sweep: the base config, the keys set and every combination of their values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPlan {
    /// The base config's TOML text, as given.
    pub config_toml: String,
    /// Where the base config came from (for messages).
    pub origin: String,
    /// Disintegration of this ejected tablet only (`swell --from`), else the whole run.
    pub from: Option<PathBuf>,
    /// The keys set, in the order given (dotted TOML paths such as `numerics.time_scaling`).
    pub keys: Vec<String>,
    pub runs: Vec<PlannedRun>,
}

/// One combination of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedRun {
    /// Its directory's name under `runs/`.
    pub name: String,
    /// One value per key, as given (TOML value syntax; a bare word is a string).
    pub values: Vec<String>,
}

/// What a finished run records beside its outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub values: Vec<String>,
    pub wall_s: f64,
}

impl SweepPlan {
    /// Plans the sweep of `config_toml` over `sets` (a key and its values each): every
    /// combination is made and validated now, so a bad key or value is refused, naming
    /// the key, before anything runs.
    pub fn new(
        config_toml: &str,
        origin: &str,
        sets: &[(String, Vec<String>)],
        from: Option<PathBuf>,
    ) -> Result<SweepPlan> {
        if sets.is_empty() {
            return Err(Error::invalid(
                "sweep keys",
                "none",
                "at least one KEY=V1,V2,… to sweep",
            ));
        }
        for (k, (key, values)) in sets.iter().enumerate() {
            if values.is_empty() || values.iter().any(|v| v.trim().is_empty()) {
                return Err(Error::invalid(
                    format!("sweep key {key}"),
                    format!("{values:?}"),
                    "one or more values, comma-separated, none empty",
                ));
            }
            if sets[..k].iter().any(|(other, _)| other == key) {
                return Err(Error::invalid(
                    format!("sweep key {key}"),
                    "given twice",
                    "each key once, with all its values",
                ));
            }
        }
        // Every combination, the last key varying fastest.
        let mut combos: Vec<Vec<String>> = vec![vec![]];
        for (_, values) in sets {
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    values.iter().map(move |v| {
                        let mut c = c.clone();
                        c.push(v.trim().to_string());
                        c
                    })
                })
                .collect();
        }
        let keys: Vec<String> = sets.iter().map(|(k, _)| k.clone()).collect();
        let runs = combos
            .into_iter()
            .enumerate()
            .map(|(i, values)| PlannedRun {
                name: run_name(i, &keys, &values),
                values,
            })
            .collect();
        let plan = SweepPlan {
            config_toml: config_toml.to_string(),
            origin: origin.to_string(),
            from,
            keys,
            runs,
        };
        for i in 0..plan.runs.len() {
            plan.setup(i)?;
        }
        Ok(plan)
    }

    /// The validated setup of combination `i`.
    pub fn setup(&self, i: usize) -> Result<Setup> {
        let run = self.runs.get(i).ok_or_else(|| {
            Error::invalid(
                "sweep task",
                i,
                format!("0 to {} (the plan's combinations)", self.runs.len() - 1),
            )
        })?;
        let mut doc: toml::Table = toml::from_str(&self.config_toml)
            .map_err(|e| Error::invalid(&self.origin, "TOML", e.message().to_string()))?;
        for (key, value) in self.keys.iter().zip(&run.values) {
            set_key(&mut doc, key, parse_value(value))
                .map_err(|why| Error::invalid(format!("sweep key {key}"), value, why))?;
        }
        let text = toml::to_string(&doc).map_err(|e| Error::Run(e.to_string()))?;
        let describe = |e: Error| {
            Error::invalid(
                format!("sweep key {}", self.keys.join(", ")),
                run.values.join(", "),
                format!("this combination is not a valid config: {e}"),
            )
        };
        Config::from_toml(&text, &format!("{} with {}", self.origin, run.name))
            .and_then(|c| c.validate())
            .map_err(describe)
    }

    /// The stages each run makes.
    pub fn stages(&self) -> Stages {
        if self.from.is_some() {
            Stages::SwellOnly
        } else {
            Stages::Whole
        }
    }

    /// Writes the plan into `dir` (created; an existing non-empty one only with `force`).
    pub fn write(&self, dir: &Path, force: bool) -> Result<()> {
        prepare_output_dir(dir, force)?;
        write_json(&dir.join(PLAN_FILE), self)
    }

    /// Reads the plan of sweep directory `dir`.
    pub fn read(dir: &Path) -> Result<SweepPlan> {
        let path = dir.join(PLAN_FILE);
        let text = read_text(&path, "read")?;
        serde_json::from_str(&text).map_err(|e| {
            Error::invalid(
                path.display().to_string(),
                "not a sweep plan",
                e.to_string(),
            )
        })
    }
}

/// A run directory's name: its index and its values, in characters safe in any path.
fn run_name(i: usize, keys: &[String], values: &[String]) -> String {
    let safe = |s: &str| -> String {
        s.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "._-".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .collect()
    };
    let parts: Vec<String> = keys
        .iter()
        .zip(values)
        .map(|(k, v)| format!("{}={}", safe(k.rsplit('.').next().unwrap_or(k)), safe(v)))
        .collect();
    format!("{i:03}_{}", parts.join("_")).replace('=', "-")
}

/// A value as TOML reads it (`1e-3`, `true`, `"text"`); a bare word is a string.
fn parse_value(text: &str) -> toml::Value {
    let doc = format!("v = {text}");
    toml::from_str::<toml::Table>(&doc)
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

/// Sets the dotted `key` of `doc` to `value`, creating tables on the way; refuses to go
/// through a value that is not a table.
fn set_key(
    doc: &mut toml::Table,
    key: &str,
    value: toml::Value,
) -> std::result::Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err("a dotted path of config keys, such as numerics.time_scaling".into());
    }
    let mut table = doc;
    for (depth, part) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = table
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = entry.as_table_mut().ok_or_else(|| {
            format!(
                "{} is a value, not a table of keys",
                parts[..=depth].join(".")
            )
        })?;
    }
    table.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

/// Runs combination `index` of the plan in `dir` into `dir/runs/NAME` (replacing an
/// earlier attempt), and records its values and wall time there.
pub fn run_task(dir: &Path, plan: &SweepPlan, index: usize, backend: Backend) -> Result<PathBuf> {
    let setup = plan.setup(index)?;
    let run = &plan.runs[index];
    let output = dir.join("runs").join(&run.name);
    let opts = RunOptions {
        output: output.clone(),
        force: true,
        progress: false,
        packing_file: plan.from.clone(),
        backend,
        stages: plan.stages(),
    };
    let start = Instant::now();
    run_compaction(&setup, &opts)?;
    write_json(
        &output.join(RUN_RECORD_FILE),
        &RunRecord {
            values: run.values.clone(),
            wall_s: start.elapsed().as_secs_f64(),
        },
    )?;
    Ok(output)
}

/// Runs every combination of the plan in `dir`: in parallel on the CPU engine, one after
/// the other otherwise. A run that fails is reported with its reason and the others go on;
/// once a stop is asked for (a signal), no further run starts and the running ones stop.
pub fn run_all(dir: &Path, plan: &SweepPlan, backend: Backend) -> Vec<(String, Result<()>)> {
    let one = |i: usize| {
        let result = match crate::stop::stop_requested() {
            Some(signal) => Err(Error::Stopped {
                signal,
                checkpoint: None,
            }),
            None => run_task(dir, plan, i, backend).map(|_| ()),
        };
        (plan.runs[i].name.clone(), result)
    };
    if backend == Backend::Cpu {
        (0..plan.runs.len()).into_par_iter().map(one).collect()
    } else {
        (0..plan.runs.len()).map(one).collect()
    }
}

/// The shell commands a Slurm array script runs: the caller's command line, which this
/// library does not know (the binary composes them from its own flags).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArrayCommands {
    /// Runs one combination of the plan, its index from `SLURM_ARRAY_TASK_ID` (the
    /// script `exec`s it).
    pub task: String,
    /// Builds the table from the finished runs (named in the script's header for the user).
    pub collect: String,
}

/// `p` quoted for a POSIX shell (single quotes; a single quote inside closes, escapes and
/// reopens them).
pub fn shell_quote(p: &Path) -> String {
    format!("'{}'", p.display().to_string().replace('\'', "'\\''"))
}

/// A job-array script for Slurm: task i runs combination i of the plan in `dir`
/// (`commands.task`, the index from `SLURM_ARRAY_TASK_ID`).
pub fn slurm_script(dir: &Path, plan: &SweepPlan, commands: &ArrayCommands) -> String {
    format!(
        "#!/bin/bash\n\
         # tabletdem sweep of {origin}: {n} runs, one array task each (sweep.json lists them).\n\
         # Submit with `sbatch {script}`; afterwards `{collect}` builds\n\
         # the table and plots from the runs that have finished.\n\
         #SBATCH --job-name=tabletdem-sweep\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --output={dir_raw}/slurm-%A_%a.out\n\
         #SBATCH --cpus-per-task=2\n\
         set -euo pipefail\n\
         exec {task}\n",
        origin = plan.origin,
        n = plan.runs.len(),
        script = shell_quote(&dir.join("sweep.sbatch")),
        collect = commands.collect,
        dir_raw = dir.display(),
        last = plan.runs.len() - 1,
        task = commands.task,
    )
}

/// Writes the Slurm script into `dir/sweep.sbatch` (executable) and returns its path.
pub fn write_slurm_script(
    dir: &Path,
    plan: &SweepPlan,
    commands: &ArrayCommands,
) -> Result<PathBuf> {
    let path = dir.join("sweep.sbatch");
    write_atomic(&path, slurm_script(dir, plan, commands).as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))
            .map_err(|e| Error::io("chmod", &path, e))?;
    }
    Ok(path)
}

/// The table of a sweep: one row per finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepTable {
    pub table: Table,
    /// Runs of the plan without a finished run directory.
    pub missing: Vec<String>,
}

/// Columns of the table after the run's name and its keys' values.
pub const METRIC_COLUMNS: [&str; 21] = [
    "peak_pressure_mpa",
    "porosity_peak",
    "porosity_unloaded",
    "porosity_ejected",
    "swelling_3s",
    "swelling_10s",
    "swelling_20s",
    "swelling_hd_3s",
    "swelling_hd_10s",
    "swelling_hd_20s",
    "max_swelling",
    "time_to_90_percent_swelling_s",
    "wetted_porosity_final",
    "wetted_porosity_hd_final",
    "mean_pore_diameter_um_final",
    "eroded_fraction_final",
    "carried_off_count",
    "steps",
    "capped_updates",
    "process_time_s",
    "wall_s",
];

/// Builds the table and overlay plots of sweep directory `dir` from the runs that have
/// finished (a `summary.json` and the sweep's record), writing `sweep.csv`, `sweep.md` and
/// `plots/*.svg` there.
pub fn collect(dir: &Path) -> Result<SweepTable> {
    let plan = SweepPlan::read(dir)?;
    let mut header = vec!["run".to_string()];
    header.extend(plan.keys.iter().cloned());
    header.extend(METRIC_COLUMNS.iter().map(|c| c.to_string()));
    let mut rows = Vec::new();
    let mut missing = Vec::new();
    let mut finished = Vec::new();
    for run in &plan.runs {
        let rd = dir.join("runs").join(&run.name);
        if !(rd.join("summary.json").is_file() && rd.join(RUN_RECORD_FILE).is_file()) {
            missing.push(run.name.clone());
            continue;
        }
        let metrics = run_metrics(&rd)?;
        let mut row = vec![run.name.clone()];
        row.extend(run.values.iter().cloned());
        row.extend(metrics.iter().map(|v| number(*v)));
        rows.push(row);
        finished.push((run, rd));
    }
    let table = Table { header, rows };
    write_atomic(&dir.join("sweep.csv"), table.to_csv()?.as_bytes())?;
    let mut md = format!(
        "# Sweep of {} ({} of {} runs finished)\n\n",
        plan.origin,
        table.rows.len(),
        plan.runs.len()
    );
    md.push_str(&table.to_markdown());
    if !missing.is_empty() {
        md.push_str(&format!("\nNot finished: {}\n", missing.join(", ")));
    }
    write_atomic(&dir.join("sweep.md"), md.as_bytes())?;
    overlay_plots(dir, &plan, &finished)?;
    Ok(SweepTable { table, missing })
}

/// A number for the table: shortest round-trip text, NaN as `NaN`.
fn number(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else {
        format!("{v}")
    }
}

/// The value of `series` at `t` by linear interpolation (NaN outside its range).
fn at_time(t: &[f64], v: &[f64], at: f64) -> f64 {
    let tol = 1e-9 * at.abs().max(1.0);
    for k in 0..t.len() {
        if (t[k] - at).abs() <= tol {
            return v[k];
        }
        if k > 0 && t[k - 1] < at && t[k] > at {
            let f = (at - t[k - 1]) / (t[k] - t[k - 1]);
            return v[k - 1] + f * (v[k] - v[k - 1]);
        }
    }
    f64::NAN
}

/// The metrics of one finished run directory, in [`METRIC_COLUMNS`] order.
fn run_metrics(rd: &Path) -> Result<Vec<f64>> {
    let summary: serde_json::Value = {
        let path = rd.join("summary.json");
        serde_json::from_str(&read_text(&path, "read")?)
            .map_err(|e| Error::invalid(path.display().to_string(), "JSON", e.to_string()))?
    };
    let record: RunRecord = {
        let path = rd.join(RUN_RECORD_FILE);
        serde_json::from_str(&read_text(&path, "read")?)
            .map_err(|e| Error::invalid(path.display().to_string(), "JSON", e.to_string()))?
    };
    let get = |path: &[&str]| -> f64 {
        let mut v = &summary;
        for p in path {
            match v.get(p) {
                Some(x) => v = x,
                None => return f64::NAN,
            }
        }
        v.as_f64().unwrap_or(f64::NAN)
    };
    let swelling = rd.join("swelling.csv");
    let sw = if swelling.is_file() {
        Some(Table::read(&swelling)?)
    } else {
        None
    };
    let col = |name: &str| sw.as_ref().and_then(|t| t.numbers(name));
    let t = col("t_s").unwrap_or_default();
    let at = |name: &str, time: f64| col(name).map_or(f64::NAN, |v| at_time(&t, &v, time));
    let last = |name: &str| {
        col(name)
            .and_then(|v| v.last().copied())
            .unwrap_or(f64::NAN)
    };
    let mut m = vec![
        get(&["compaction", "peak_pressure_mpa"]),
        get(&["compaction", "at_peak", "porosity"]),
        get(&["compaction", "after_unloading", "porosity"]),
        get(&["compaction", "after_ejection", "porosity"]),
    ];
    m.extend(SWELLING_TIMES_S.iter().map(|&s| at("swelling", s)));
    m.extend(SWELLING_TIMES_S.iter().map(|&s| at("swelling_hd", s)));
    m.extend([
        get(&["swelling", "max_swelling"]),
        get(&["swelling", "time_to_90_percent_swelling_s"]),
        last("wetted_porosity"),
        last("wetted_porosity_hd"),
        get(&["pores", "mean_diameter_um_final"]),
        get(&["swelling", "final_eroded_fraction"]),
        get(&["swelling", "carried_off_count"]),
        get(&["swelling", "steps"]),
        get(&["swelling", "capped_updates"]),
        get(&["swelling", "process_time_s"]),
        record.wall_s,
    ]);
    debug_assert_eq!(m.len(), METRIC_COLUMNS.len());
    Ok(m)
}

/// Overlay plots of the finished runs: pressure and porosity during compaction; ΔH/H0,
/// porosity and mean pore diameter during disintegration.
fn overlay_plots(dir: &Path, plan: &SweepPlan, runs: &[(&PlannedRun, PathBuf)]) -> Result<()> {
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots).map_err(|e| Error::io("create", &plots, e))?;
    let label = |run: &PlannedRun| -> String {
        plan.keys
            .iter()
            .zip(&run.values)
            .map(|(k, v)| format!("{} = {v}", k.rsplit('.').next().unwrap_or(k)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    // (file, table, x column, y column, y factor, title, x label, y label)
    type Overlay = (
        &'static str,
        &'static str,
        &'static str,
        &'static str,
        f64,
        &'static str,
        &'static str,
        &'static str,
    );
    let overlays: [Overlay; 5] = [
        (
            "compaction_pressure.svg",
            "compaction.csv",
            "t_s",
            "pressure_mpa",
            1.0,
            "Punch pressure during compaction",
            "time (s)",
            "pressure (MPa)",
        ),
        (
            "compaction_porosity.svg",
            "compaction.csv",
            "t_s",
            "porosity",
            1.0,
            "Porosity during compaction",
            "time (s)",
            "porosity",
        ),
        (
            "swelling.svg",
            "swelling.csv",
            "t_s",
            "swelling",
            1.0,
            "Swelling ΔH/H0 during disintegration",
            "process time (s)",
            "ΔH/H0",
        ),
        (
            "swelling_porosity.svg",
            "swelling.csv",
            "t_s",
            "porosity",
            1.0,
            "Tablet porosity during disintegration",
            "process time (s)",
            "porosity",
        ),
        (
            "mean_pore_size.svg",
            "pores/pore_series.csv",
            "time_s",
            "mean_diameter_um",
            1.0,
            "Mean pore-body diameter during disintegration",
            "process time (s)",
            "diameter (µm)",
        ),
    ];
    for (file, csv, x, y, factor, title, xl, yl) in overlays {
        let mut plot = Plot::new(title, xl, yl).legend_at(Corner::TopLeft);
        let mut any = false;
        for (run, rd) in runs {
            let path = rd.join(csv);
            if !path.is_file() {
                continue;
            }
            let t = Table::read(&path)?;
            let (Some(xs), Some(ys)) = (t.numbers(x), t.numbers(y)) else {
                continue;
            };
            let points: Vec<(f64, f64)> = xs
                .into_iter()
                .zip(ys)
                .filter(|(a, b)| a.is_finite() && b.is_finite())
                .map(|(a, b)| (a, b * factor))
                .collect();
            if points.is_empty() {
                continue;
            }
            plot = plot.line(label(run), points);
            any = true;
        }
        if any {
            plot.write(&plots.join(file))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "name = \"quickstart\"\n[formulation]\ncomponents = [{ material = \"PH101\", count = 100 }]\n[die]\nradius_m = 0.3e-3\n[compaction]\ntarget_pressure_mpa = 50\n";

    #[test]
    fn every_combination_is_planned_last_key_fastest() {
        let sets = vec![
            ("numerics.seed".to_string(), vec!["1".into(), "2".into()]),
            (
                "compaction.profile".to_string(),
                vec!["constant".into(), "\"sinusoidal\"".into()],
            ),
        ];
        let plan = SweepPlan::new(BASE, "base.toml", &sets, None).unwrap();
        let values: Vec<Vec<String>> = plan.runs.iter().map(|r| r.values.clone()).collect();
        assert_eq!(
            values,
            [
                ["1", "constant"],
                ["1", "\"sinusoidal\""],
                ["2", "constant"],
                ["2", "\"sinusoidal\""]
            ]
        );
        assert_eq!(plan.runs[1].name, "001_seed-1_profile-_sinusoidal_");
        let s = plan.setup(2).unwrap();
        assert_eq!(s.config.numerics.seed, 2);
    }

    #[test]
    fn bad_keys_and_values_are_refused_naming_the_key() {
        let bad = |key: &str, values: &[&str]| {
            let sets = vec![(
                key.to_string(),
                values.iter().map(|v| v.to_string()).collect(),
            )];
            SweepPlan::new(BASE, "base.toml", &sets, None)
                .unwrap_err()
                .to_string()
        };
        let e = bad("numerics.no_such_key", &["1"]);
        assert!(
            e.contains("numerics.no_such_key") && e.contains("no_such_key"),
            "{e}"
        );
        let e = bad("numerics.dt_s", &["1e-9", "-1"]);
        assert!(e.contains("numerics.dt_s") && e.contains("-1"), "{e}");
        let e = bad("name.x", &["1"]);
        assert!(
            e.contains("sweep key name.x") && e.contains("not a table"),
            "{e}"
        );
        let e = bad("numerics.seed", &[]);
        assert!(e.contains("numerics.seed"), "{e}");
        let e = bad("numerics..seed", &["1"]);
        assert!(e.contains("dotted path"), "{e}");
        assert!(SweepPlan::new(BASE, "b", &[], None).is_err());
    }

    #[test]
    fn values_interpolate_at_the_table_times() {
        let t = [0.0, 2.0, 4.0];
        let v = [0.0, 1.0, 3.0];
        assert_eq!(at_time(&t, &v, 2.0), 1.0);
        assert_eq!(at_time(&t, &v, 3.0), 2.0);
        assert!(at_time(&t, &v, 5.0).is_nan());
        assert_eq!(number(0.25), "0.25");
        assert_eq!(number(f64::NAN), "NaN");
    }
}
