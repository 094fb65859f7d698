//! `tabletdem` command line: parse, call the library, print.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

mod cli;
use cli::{parse_set, parse_stiffnesses, parse_target, BackendArg, FitArg, OrderArg, ScaleArg};

use tabletdem::config::{Config, Setup, MAX_PARTICLES};
use tabletdem::engine::gpu::Gpu;
use tabletdem::engine::{Backend, Device};
use tabletdem::io::packing::write_packing;
use tabletdem::io::profile::read_profile;
use tabletdem::protocol::analyze::{analyze, AnalyzeOptions};
use tabletdem::protocol::calibrate::{run_calibration, CalibrateOptions, Goal};
use tabletdem::protocol::packing::{generate_packing, to_packed};
use tabletdem::protocol::reproduce;
use tabletdem::protocol::run::{
    dt_warning, resume_run, run_compaction, RunOptions, RunSummary, Stages,
};
use tabletdem::{Error, Result};

/// GPU-accelerated DEM of pharmaceutical tablet compaction and disintegration.
#[derive(Parser)]
#[command(name = "tabletdem", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the whole pipeline (with no CONFIG: the embedded quick-start).
    Run {
        /// Configuration file (TOML).
        config: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Disintegration of a tablet: from a packing file (`--from`, an ejected tablet) or,
    /// without one, after packing and compaction (as `run`).
    Swell {
        /// Configuration file (TOML).
        config: PathBuf,
        /// The tablet to start from: a packing CSV (id,x,y,z,r,material) on z ≥ 0.
        #[arg(long)]
        from: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Continue a run from its checkpoint: a checkpoint file, a run directory or its
    /// checkpoints/ directory (then the newest checkpoint that reads back). The run goes on
    /// in its own directory and ends with the outputs it would have had uninterrupted.
    Resume {
        /// Checkpoint file, run directory or checkpoints/ directory.
        checkpoint: PathBuf,
        /// `--backend` may differ from the run's (e.g. `cpu` after a lost GPU); `--seed`
        /// is refused: the seed is the checkpoint's.
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Run a config once per value (or per combination of values) of some keys, in
    /// parallel on the CPU (one after the other on a GPU), and write one table (sweep.csv,
    /// sweep.md) of every run's summary numbers with overlay plots. `--slurm` writes a job
    /// array instead; `--task DIR` runs one of its combinations, `--collect DIR` builds the
    /// table from the runs that have finished.
    Sweep(SweepArgs),
    /// Pack, compact, unload and eject a tablet.
    Compact {
        /// Configuration file (TOML).
        config: PathBuf,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Generate the loose packing only and write it as CSV (id,x,y,z,r,material).
    Pack {
        /// Configuration file (TOML).
        config: PathBuf,
        /// Packing file to write.
        #[arg(long)]
        output: PathBuf,
        /// Overwrite an existing file.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Pore-structure analysis (pore units, size distributions, PS/PS0, porosity maps) of a
    /// run directory's snapshots or of one snapshot or packing CSV.
    Analyze {
        /// A run directory (with snapshots/) or a snapshot/packing CSV file.
        target: PathBuf,
        /// Output directory (default: RUN_DIR/analysis, or FILE_STEM-analysis beside the file).
        #[arg(long)]
        output: Option<PathBuf>,
        /// Write into an existing, non-empty output directory.
        #[arg(long)]
        force: bool,
        /// Take the [analysis] settings from this config (default: the run's config.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Engine for the porosity maps: `auto`, `gpu` or `cpu` (same maps, bit for bit).
        #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
        backend: BackendArg,
    },
    /// Run the article's study: the six formulations with the published and with
    /// tabletdem-calibrated k1/kp, compared with Table 8 and Fig. 6 in reproduction.md
    /// and reproduction.json.
    Reproduce {
        /// Size of the tablets: tiny (a smoke test), reduced (2,000 spheres; with converged
        /// disintegrations about 7 h on 2 CPU cores, extrapolated: a GPU job) or full (the
        /// article's tablet, a GPU job).
        #[arg(long, value_enum, default_value_t = ScaleArg::Reduced)]
        scale: ScaleArg,
        /// Formulations to run, comma-separated (default: all six); the calibration always
        /// runs on ph101_eps15.
        #[arg(long, value_delimiter = ',')]
        formulations: Vec<String>,
        /// K1:KP (N/m) from an earlier calibration, used instead of calibrating.
        #[arg(long, value_parser = parse_stiffnesses)]
        calibrated: Option<(f64, f64)>,
        /// Run the published set only (no calibration, no calibrated runs).
        #[arg(long, conflicts_with = "calibrated")]
        published_only: bool,
        /// Output directory (default: runs/reproduce-SCALE).
        #[arg(long)]
        output: Option<PathBuf>,
        /// Write into an existing, non-empty output directory.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Calibrate [contact] k1 and kp (SPEC §8): k1 from a measured profile's scaled loading
    /// curve, then kp to the final porosity; or the final porosity at a peak pressure.
    Calibrate {
        /// Configuration file (TOML).
        config: PathBuf,
        /// Measured loading profile: CSV `t_s,porosity` or `displacement_m,porosity`.
        #[arg(long, conflicts_with = "target")]
        profile: Option<PathBuf>,
        /// With --profile: the final porosity (after ejection) kp is fitted to.
        #[arg(long, requires = "profile")]
        final_porosity: Option<f64>,
        /// PRESSURE_MPA:POROSITY — the final porosity to reach at that peak pressure.
        #[arg(long, value_parser = parse_target)]
        target: Vec<tabletdem::protocol::calibrate::Target>,
        /// With one --target: fit a common scale of k1 and kp (their ratio kept) or kp alone;
        /// several --target fit both k1 and kp.
        #[arg(long, value_enum, default_value_t = FitArg::Scale)]
        fit: FitArg,
        /// Output directory (default: runs/NAME-calibration-UNIXTIME).
        #[arg(long)]
        output: Option<PathBuf>,
        /// Write into an existing, non-empty output directory.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// List the GPU adapters wgpu can see, best first, with their limits.
    Devices,
    /// Engine throughput (particle-steps per second) against the particle count, on a
    /// dense lattice tablet (12 loaded contacts a sphere, shuffled order by default): the CPU engine
    /// and the best GPU adapter, with each GPU stage's time per step (`--stages`, timestamp
    /// queries). Writes bench.json, bench.csv and bench.svg with --output.
    Bench {
        /// Configuration whose first material, contact law and step it uses (default: the
        /// quick-start's).
        config: Option<PathBuf>,
        /// Particle counts, comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = vec![1_000usize, 10_000, 100_000])]
        particles: Vec<usize>,
        /// Particle-steps timed at each size (steps = this / particles, 3 to 1000).
        #[arg(long, default_value_t = 1e7)]
        budget: f64,
        /// Which engines: cpu, gpu (any adapter, software ones included) or both (the CPU
        /// engine and the best GPU adapter, if there is one).
        #[arg(long, value_enum, default_value_t = BenchEngines::Both)]
        engines: BenchEngines,
        /// Per-stage GPU times from timestamp queries (when the adapter has them).
        #[arg(long)]
        stages: bool,
        /// Particle orders in memory, comma-separated: shuffled (random, as insertion makes
        /// them), spatial (Z order of cells, as the packing stage stores them) and/or
        /// lattice (layer by layer).
        #[arg(long, value_enum, value_delimiter = ',', default_values_t = vec![OrderArg::Shuffled])]
        order: Vec<OrderArg>,
        /// Directory for bench.json, bench.csv and bench.svg.
        #[arg(long)]
        output: Option<PathBuf>,
    },
    /// Check a configuration and print what it resolves to.
    Validate {
        /// Configuration file (TOML).
        config: PathBuf,
    },
}

#[derive(Args)]
struct CommonArgs {
    /// Override numerics.seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Engine: `auto` (a hardware GPU if there is one, else the CPU engine), `gpu` (any
    /// adapter, software ones such as lavapipe included) or `cpu`.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    backend: BackendArg,
}

#[derive(Args)]
struct RunArgs {
    /// Output directory (default: runs/NAME-UNIXTIME).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Write into an existing, non-empty output directory.
    #[arg(long)]
    force: bool,
    /// Import this packing CSV instead of generating one.
    #[arg(long)]
    packing: Option<PathBuf>,
    /// What a lost GPU does: `stop` (the run stops, its checkpoints kept) or `cpu` (the
    /// run goes on from its last checkpoint on the CPU engine).
    #[arg(long, value_enum, default_value_t = GpuLoss::Stop)]
    gpu_loss: GpuLoss,
    #[command(flatten)]
    common: CommonArgs,
}

/// The arguments of `tabletdem sweep`.
#[derive(Args)]
struct SweepArgs {
    /// Configuration file (TOML; default: the embedded quick-start).
    #[arg(required_unless_present_any = ["task", "collect"])]
    config: Option<PathBuf>,
    /// KEY=V1,V2,…: a dotted config key (e.g. swelling.relax_unbalanced_force) and its
    /// values in TOML syntax; repeat for more keys (every combination runs).
    #[arg(long = "set", value_name = "KEY=V1,V2,…", value_parser = parse_set)]
    sets: Vec<(String, Vec<String>)>,
    /// Disintegration of this ejected tablet (a packing CSV) only, as `swell --from`.
    #[arg(long)]
    from: Option<PathBuf>,
    /// Sweep directory (default: runs/sweep-NAME-UNIXTIME).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Write into an existing, non-empty sweep directory.
    #[arg(long)]
    force: bool,
    /// Write the plan and a Slurm job-array script (sweep.sbatch) instead of running.
    #[arg(long)]
    slurm: bool,
    /// Run one combination of the sweep planned in DIR (an array task).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "collect", "slurm"])]
    task: Option<PathBuf>,
    /// With --task: the combination (default: $SLURM_ARRAY_TASK_ID).
    #[arg(long, requires = "task")]
    index: Option<usize>,
    /// Build the table and plots of sweep directory DIR from its finished runs.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "slurm"])]
    collect: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Engine for the runs: `auto`, `gpu` or `cpu` (CPU runs go in parallel).
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    backend: BackendArg,
}

/// Engines of `tabletdem bench`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum BenchEngines {
    Cpu,
    Gpu,
    Both,
}

/// `--gpu-loss`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum GpuLoss {
    Stop,
    Cpu,
}

/// Goes on from the last checkpoint of `dir` on the CPU after `e`, a lost GPU, when
/// `gpu_loss` says so; otherwise returns `e`.
fn after_gpu_loss(e: Error, dir: &Path, gpu_loss: GpuLoss, progress: bool) -> Result<RunSummary> {
    match e {
        Error::Device(why) if gpu_loss == GpuLoss::Cpu => {
            eprintln!("GPU device failed ({why}): going on from the last checkpoint on the CPU");
            resume_run(dir, Backend::Cpu, progress)
                .map(|(summary, _)| summary)
                .map_err(|r| {
                    Error::Run(format!(
                        "GPU device failed ({why}), and the CPU could not go on: {r}"
                    ))
                })
        }
        e => Err(e),
    }
}

fn load(config: Option<&Path>, seed: Option<u64>) -> Result<Setup> {
    let mut cfg = match config {
        Some(p) => Config::from_file(p)?,
        None => Config::quickstart(),
    };
    if let Some(s) = seed {
        cfg.numerics.seed = s;
    }
    let setup = cfg.validate()?;
    if let Some(w) = dt_warning(&setup) {
        eprintln!("{w}");
    }
    Ok(setup)
}

fn threads(n: Option<usize>) -> Result<()> {
    if let Some(n) = n {
        if n == 0 {
            return Err(Error::invalid("--threads", 0, "must be at least 1"));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| Error::Run(e.to_string()))?;
    }
    Ok(())
}

fn default_output(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("{name}-{secs}"))
}

fn print_summary(s: &RunSummary, dir: &Path) {
    println!("tablet {:?}: {} spheres", s.name, s.packing.particles);
    println!(
        "  loose packing: fill height {:.3} mm, solid fraction {:.3} (bulk), {:.3} (fill)",
        s.packing.fill_height_m * 1e3,
        s.packing.solid_fraction,
        s.packing.fill_solid_fraction
    );
    if let Some(c) = &s.compaction {
        println!(
            "  peak pressure {:.1} MPa (target {:.1})",
            c.peak_pressure_mpa, c.target_pressure_mpa
        );
        for (label, p) in [
            ("at peak", &c.at_peak),
            ("after unloading", &c.after_unloading),
            ("after ejection", &c.after_ejection),
        ] {
            println!(
                "  porosity {label:>16}: {:5.1}% (core {:5.1}%), H {:.3} mm, R {:.3} mm [{}]{}",
                100.0 * p.porosity,
                100.0 * p.core_porosity,
                p.height_m * 1e3,
                p.radius_m * 1e3,
                p.volume,
                p.half_density.map_or(String::new(), |e| format!(
                    "; {:.1}% in the half-density envelope",
                    100.0 * e.porosity
                ))
            );
        }
        println!("  engine: {}", c.device);
    }
    if let Some(w) = &s.swelling {
        println!(
            "  disintegration: H0 {:.3} mm, largest swelling ΔH/H0 = {:.3} at t = {:.2} s \
             (T* = {:.3}); break-up {}; {} ({} wetted at t = {:.2} s)",
            w.initial_height_m * 1e3,
            w.max_swelling,
            w.time_to_max_swelling_s,
            w.t_star_at_max_swelling,
            w.breakup_time_s
                .map_or("not reached".to_string(), |t| format!("at t = {t:.2} s")),
            w.end_reason,
            w.final_wetted,
            w.process_time_s
        );
        if w.lowered_onto_punch_m > 0.0 {
            println!(
                "  the tablet hovered {:.2} µm above its punch and was lowered onto it",
                w.lowered_onto_punch_m * 1e6
            );
        }
        if s.compaction.is_none() {
            println!("  engine: {}", w.device);
        }
    }
    println!("  outputs in {}", dir.display());
}

fn execute(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sweep(args) => {
            threads(args.threads)?;
            sweep_command(args)
        }
        Command::Bench {
            config,
            particles,
            budget,
            engines,
            stages,
            order,
            output,
        } => {
            use tabletdem::protocol::bench::{
                bench_cpu, bench_gpu, line, steps_for, table, write_outputs,
            };
            if !(budget.is_finite() && budget >= 1.0) {
                return Err(Error::invalid(
                    "--budget",
                    budget,
                    "a number of particle-steps ≥ 1",
                ));
            }
            if let Some(&n) = particles
                .iter()
                .find(|&&n| n == 0 || n as u64 > MAX_PARTICLES)
            {
                return Err(Error::invalid(
                    "--particles",
                    n,
                    format!("counts 1..={MAX_PARTICLES}"),
                ));
            }
            let setup = load(config.as_deref(), None)?;
            let gpu = match engines {
                BenchEngines::Cpu => None,
                BenchEngines::Gpu => Some(Gpu::new()?.ok_or_else(|| {
                    Error::invalid(
                        "--engines",
                        "gpu",
                        "no GPU adapter found (try --engines cpu)",
                    )
                })?),
                BenchEngines::Both => Gpu::new()?,
            };
            let mut rows = Vec::new();
            for &n in &particles {
                let steps = steps_for(n, budget);
                for &order in &order {
                    if engines != BenchEngines::Gpu {
                        rows.push(bench_cpu(&setup, n, steps, order.into())?);
                        eprintln!("{}", line(&rows[rows.len() - 1]));
                    }
                    if let Some(g) = &gpu {
                        rows.push(bench_gpu(g, &setup, n, steps, stages, order.into())?);
                        eprintln!("{}", line(&rows[rows.len() - 1]));
                    }
                }
            }
            print!("{}", table(&rows));
            if let Some(dir) = output {
                write_outputs(&dir, &rows)?;
                println!("written to {}", dir.display());
            }
            Ok(())
        }
        Command::Devices => {
            let adapters = tabletdem::engine::gpu::list_adapters();
            if adapters.is_empty() {
                println!("no GPU adapter found (the CPU engine is always available)");
            }
            for (i, a) in adapters.iter().enumerate() {
                println!(
                    "{i}: {} [{} {}] driver {}\n   storage buffers/stage {}, storage binding {} MiB, \
                     buffer {} MiB, invocations/workgroup {}, workgroups/dim {}, \
                     timestamp queries {}",
                    a.name,
                    a.backend,
                    a.device_type,
                    a.driver,
                    a.max_storage_buffers_per_shader_stage,
                    a.max_storage_buffer_binding_size_bytes >> 20,
                    a.max_buffer_size_bytes >> 20,
                    a.max_compute_invocations_per_workgroup,
                    a.max_compute_workgroups_per_dimension,
                    if a.timestamp_queries { "yes" } else { "no" }
                );
            }
            Ok(())
        }
        Command::Validate { config } => {
            let setup = load(Some(&config), None)?;
            println!("{}: valid", config.display());
            for (m, n) in setup.materials.iter().zip(&setup.counts) {
                println!(
                    "  {} × {n}: D10/D50/D90 = {:.0}/{:.0}/{:.0} µm, ρ = {} kg/m³, k1 = {} N/m, kp = {} N/m, G0 = {:.3e} N·s/m",
                    m.name,
                    m.d10_m * 1e6,
                    m.d50_m * 1e6,
                    m.d90_m * 1e6,
                    m.density_kg_per_m3,
                    m.contact.k1,
                    m.contact.kp,
                    m.contact.g0
                );
            }
            println!(
                "  dt = {:e} s = {:.3}·tc (tc = {:.3e} s), mass scaling {}",
                setup.config.numerics.dt_s,
                setup.config.numerics.dt_s / setup.tc_s,
                setup.tc_s,
                setup.config.numerics.mass_scaling
            );
            match &setup.swelling {
                Ok(w) => println!(
                    "  swelling: front y = {}·t^{} mm, dt = {:e} s = {:.3}·tc, mass scaling {}, \
                     update every {} s, {}",
                    w.front.a_mm,
                    w.front.b,
                    w.dt_s,
                    w.dt_s / w.tc_s,
                    w.mass_scaling,
                    w.update_interval_s,
                    match w.coupling {
                        tabletdem::config::Coupling::Equilibrium(r) => format!(
                            "equilibrium coupling: relaxed to Σ|F_net|/Σ|F_contact| ≤ {} \
                             (checked every {} steps, at most {} steps an update)",
                            r.unbalanced_force, r.check_steps, r.max_steps
                        ),
                        tabletdem::config::Coupling::TimeScaled { steps_per_update } => format!(
                            "time scaling {}: {steps_per_update} steps an update",
                            w.time_scaling
                        ),
                    }
                ),
                Err(why) => println!("  swelling: not runnable ({why})"),
            }
            Ok(())
        }
        Command::Calibrate {
            config,
            profile,
            final_porosity,
            target,
            fit,
            output,
            force,
            common,
        } => {
            threads(common.threads)?;
            let setup = load(Some(&config), common.seed)?;
            let goal = match profile {
                Some(path) => {
                    let Some(final_porosity) = final_porosity else {
                        return Err(Error::invalid(
                            "--final-porosity",
                            "unset",
                            "--profile needs the measured final porosity (after ejection) \
                             that kp is fitted to",
                        ));
                    };
                    let profile = read_profile(&path)?;
                    if !(0.0..1.0).contains(&final_porosity) {
                        return Err(Error::invalid(
                            "--final-porosity",
                            final_porosity,
                            "must be a fraction in [0, 1)",
                        ));
                    }
                    Goal::Profile {
                        profile,
                        final_porosity,
                    }
                }
                None if target.is_empty() => {
                    return Err(Error::invalid(
                        "--profile/--target",
                        "neither",
                        "give a measured profile or at least one PRESSURE_MPA:POROSITY target",
                    ))
                }
                None => Goal::Targets {
                    targets: target,
                    one: fit.into(),
                },
            };
            let output = output
                .unwrap_or_else(|| default_output(&format!("{}-calibration", setup.config.name)));
            let opts = CalibrateOptions {
                output: output.clone(),
                force,
                progress: !common.quiet,
                backend: common.backend.into(),
            };
            let cal = run_calibration(&setup, &goal, &opts)?;
            println!(
                "calibrated: {}; {} candidates; outputs in {}",
                cal.describe(),
                cal.candidates.len(),
                output.display()
            );
            Ok(())
        }
        Command::Reproduce {
            scale,
            formulations,
            calibrated,
            published_only,
            output,
            force,
            common,
        } => {
            threads(common.threads)?;
            let output = output.unwrap_or_else(|| reproduce::default_output(scale.into()));
            let r = reproduce::reproduce(&reproduce::ReproduceOptions {
                output: output.clone(),
                force,
                progress: !common.quiet,
                backend: common.backend.into(),
                scale: scale.into(),
                formulations,
                calibrated,
                published_only,
            })?;
            let calibrated = match &r.calibrated {
                Ok(c) => format!(
                    "calibrated k1 = {:.0} N/m, kp = {:.0} N/m",
                    c.k1_n_per_m, c.kp_n_per_m
                ),
                Err(why) if why.starts_with("not run") => format!("calibration {why}"),
                Err(why) => format!("calibration failed ({why})"),
            };
            println!(
                "reproduced {} formulation(s) at scale {scale:?}; {calibrated}; report in {}",
                r.rows.iter().filter(|row| row.published.is_some()).count(),
                output.join("reproduction.md").display()
            );
            Ok(())
        }
        Command::Analyze {
            target,
            output,
            force,
            config,
            backend,
        } => {
            let opts = AnalyzeOptions {
                target,
                output,
                force,
                config,
                backend: backend.into(),
            };
            let s = analyze(&opts)?;
            println!(
                "{} snapshot(s) at t = {:?} s: {} pore units at the first ({} open), mean pore \
                 diameter {:.2} µm → {:.2} µm",
                s.snapshots.len(),
                s.times_s,
                s.units_at_first,
                s.open_at_first,
                s.mean_diameter_um_at_first,
                s.mean_diameter_um_at_last
            );
            Ok(())
        }
        Command::Run { config, run } => run_command(config.as_deref(), run, Stages::Whole),
        Command::Resume { checkpoint, common } => {
            if let Some(seed) = common.seed {
                return Err(Error::invalid(
                    "--seed",
                    seed,
                    "not with resume: the run goes on with its checkpoint's seed",
                ));
            }
            threads(common.threads)?;
            let (summary, dir) = resume_run(&checkpoint, common.backend.into(), !common.quiet)?;
            print_summary(&summary, &dir);
            Ok(())
        }
        Command::Compact { config, run } => run_command(Some(&config), run, Stages::Compaction),
        Command::Swell {
            config,
            from,
            mut run,
        } => {
            let stages = match from {
                Some(f) => {
                    if run.packing.is_some() {
                        return Err(Error::invalid(
                            "--packing",
                            "set",
                            "swell takes its tablet from --from; leave --packing out",
                        ));
                    }
                    run.packing = Some(f);
                    Stages::SwellOnly
                }
                None => Stages::Whole,
            };
            run_command(Some(&config), run, stages)
        }
        Command::Pack {
            config,
            output,
            force,
            common,
        } => {
            threads(common.threads)?;
            let setup = load(Some(&config), common.seed)?;
            if output.exists() && !force {
                return Err(Error::OutputExists(output));
            }
            let device = Device::open(common.backend.into())?;
            if !common.quiet {
                eprintln!("engine: {}", device.describe());
            }
            let (particles, report) = generate_packing(&setup, &device, !common.quiet)?;
            write_packing(&output, &to_packed(&particles, &setup))?;
            println!(
                "{} spheres, fill height {:.3} mm, solid fraction {:.3} → {}",
                report.particles,
                report.fill_height_m * 1e3,
                report.solid_fraction,
                output.display()
            );
            Ok(())
        }
    }
}

fn run_command(config: Option<&Path>, run: RunArgs, stages: Stages) -> Result<()> {
    threads(run.common.threads)?;
    let setup = load(config, run.common.seed)?;
    let output = run
        .output
        .unwrap_or_else(|| default_output(&setup.config.name));
    let opts = RunOptions {
        output: output.clone(),
        force: run.force,
        progress: !run.common.quiet,
        packing_file: run.packing,
        backend: run.common.backend.into(),
        stages,
    };
    let summary = match run_compaction(&setup, &opts) {
        Ok(s) => s,
        Err(e) => after_gpu_loss(e, &output, run.gpu_loss, opts.progress)?,
    };
    print_summary(&summary, &output);
    Ok(())
}

/// Exit status of a run stopped by a signal (128 + SIGTERM, the shells' convention for a
/// terminated process).
const EXIT_INTERRUPTED: u8 = 143;

/// SIGINT and SIGTERM ask a checkpointing run to write a checkpoint and stop at its next
/// output; anything else, or a second signal, ends the process at once.
fn install_signal_handler() {
    // ctrlc reports SIGINT, SIGTERM and SIGHUP alike.
    let _ = ctrlc::set_handler(|| {
        if !tabletdem::protocol::checkpoint::request_stop(1) {
            eprintln!("stopped without a checkpoint");
            std::process::exit(i32::from(EXIT_INTERRUPTED));
        }
        eprintln!("signal received: checkpointing at the next output (again to stop at once)");
    });
}

fn main() -> ExitCode {
    install_signal_handler();
    match execute(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ Error::Interrupted { .. }) => {
            eprintln!("{e}");
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Err(e) => {
            eprintln!("error: {}", cli::describe(&e));
            ExitCode::from(2)
        }
    }
}

fn sweep_command(a: SweepArgs) -> Result<()> {
    use tabletdem::protocol::sweep::{self, SweepPlan};
    if let Some(dir) = a.collect {
        let t = sweep::collect(&dir)?;
        print_sweep(&dir, &t);
        return Ok(());
    }
    if let Some(dir) = a.task {
        let index = match a.index {
            Some(i) => i,
            None => {
                let v = std::env::var("SLURM_ARRAY_TASK_ID").map_err(|_| {
                    Error::invalid(
                        "--index",
                        "unset",
                        "a combination index, or SLURM_ARRAY_TASK_ID set by an array job",
                    )
                })?;
                v.trim()
                    .parse()
                    .map_err(|_| Error::invalid("SLURM_ARRAY_TASK_ID", &v, "a whole number"))?
            }
        };
        let plan = SweepPlan::read(&dir)?;
        let out = sweep::run_task(&dir, &plan, index, a.backend.into())?;
        println!("sweep run {index} → {}", out.display());
        return Ok(());
    }
    let (text, origin) = match &a.config {
        Some(p) => (
            tabletdem::io::read_text(p, "read")?,
            p.display().to_string(),
        ),
        None => (
            tabletdem::config::QUICKSTART_TOML.to_string(),
            "quickstart.toml".to_string(),
        ),
    };
    if a.sets.is_empty() {
        return Err(Error::invalid(
            "--set",
            "missing",
            "at least one KEY=V1,V2,… to sweep",
        ));
    }
    let from = match a.from {
        Some(f) => Some(std::fs::canonicalize(&f).map_err(|e| Error::io("open", &f, e))?),
        None => None,
    };
    let plan = SweepPlan::new(&text, &origin, &a.sets, from)?;
    let name = plan.setup(0)?.config.name;
    let dir = a
        .output
        .unwrap_or_else(|| default_output(&format!("sweep-{name}")));
    plan.write(&dir, a.force)?;
    if a.slurm {
        let dir = std::fs::canonicalize(&dir).map_err(|e| Error::io("open", &dir, e))?;
        let exe =
            std::env::current_exe().map_err(|e| Error::io("find", Path::new("tabletdem"), e))?;
        let script = sweep::write_slurm_script(&dir, &plan, &exe, a.backend.into())?;
        println!(
            "{} runs planned in {}: submit with `sbatch {}`, then `tabletdem sweep --collect {}`",
            plan.runs.len(),
            dir.display(),
            script.display(),
            dir.display()
        );
        return Ok(());
    }
    eprintln!("sweep: {} runs into {}", plan.runs.len(), dir.display());
    let results = sweep::run_all(&dir, &plan, a.backend.into());
    let t = sweep::collect(&dir)?;
    print_sweep(&dir, &t);
    let failed: Vec<String> = results
        .into_iter()
        .filter_map(|(name, r)| r.err().map(|e| format!("{name}: {}", cli::describe(&e))))
        .collect();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Error::Run(format!(
            "{} of {} sweep runs failed (the table holds the others):\n  {}",
            failed.len(),
            plan.runs.len(),
            failed.join("\n  ")
        )))
    }
}

fn print_sweep(dir: &Path, t: &tabletdem::protocol::sweep::SweepTable) {
    println!(
        "sweep: {} runs in the table → {}, {}",
        t.table.rows.len(),
        dir.join("sweep.csv").display(),
        dir.join("sweep.md").display()
    );
    if !t.missing.is_empty() {
        println!("  not finished: {}", t.missing.join(", "));
    }
}
