//! The subcommands that run a tablet: `run`, `swell`, `compact`, `resume` and `pack`.

use std::path::Path;

use tabletdem::engine::{Backend, Device};
use tabletdem::io::packing::write_packing;
use tabletdem::protocol::packing::{generate_packing, to_packed};
use tabletdem::protocol::run::{resume_run, run_compaction, RunOptions, RunSummary, Stages};
use tabletdem::{Error, Result};

use super::args::{CompactCmd, GpuLoss, PackCmd, ResumeCmd, RunArgs, RunCmd, SwellCmd};
use super::{default_output, load, threads};

/// `tabletdem run`: the whole pipeline.
pub fn run(a: RunCmd) -> Result<()> {
    run_stages(a.config.as_deref(), a.run, Stages::Whole)
}

/// `tabletdem compact`: packing, compaction, unloading and ejection.
pub fn compact(a: CompactCmd) -> Result<()> {
    run_stages(Some(&a.config), a.run, Stages::Compaction)
}

/// `tabletdem swell`: the disintegration of a tablet file (`--from`) or of the tablet the
/// config compacts.
pub fn swell(a: SwellCmd) -> Result<()> {
    let mut run = a.run;
    let stages = match a.from {
        Some(f) => {
            if run.packing.is_some() {
                return Err(Error::option(
                    "packing",
                    "set",
                    "swell takes its tablet from --from; leave --packing out",
                ));
            }
            run.packing = Some(f);
            Stages::SwellOnly
        }
        None => Stages::Whole,
    };
    run_stages(Some(&a.config), run, stages)
}

/// `tabletdem resume`: a run goes on from its checkpoint.
pub fn resume(a: ResumeCmd) -> Result<()> {
    let common = a.common;
    if let Some(seed) = common.seed {
        return Err(Error::option(
            "seed",
            seed,
            "not with resume: the run goes on with its checkpoint's seed",
        ));
    }
    threads(common.threads)?;
    let (summary, dir) = resume_run(&a.checkpoint, common.backend.into(), !common.quiet)?;
    print_summary(&summary, &dir);
    Ok(())
}

/// `tabletdem pack`: the loose packing alone, written as a packing file.
pub fn pack(a: PackCmd) -> Result<()> {
    let common = a.common;
    threads(common.threads)?;
    let setup = load(Some(&a.config), common.seed)?;
    if a.output.exists() && !a.force {
        return Err(Error::OutputFileExists(a.output));
    }
    let device = Device::open(common.backend.into())?;
    if !common.quiet {
        eprintln!("engine: {}", device.describe());
    }
    let (particles, report) = generate_packing(&setup, &device, !common.quiet)?;
    write_packing(&a.output, &to_packed(&particles, &setup))?;
    println!(
        "{} spheres, fill height {:.3} mm, solid fraction {:.3} → {}",
        report.particles,
        report.fill_height_m * 1e3,
        report.solid_fraction,
        a.output.display()
    );
    Ok(())
}

/// Runs `stages` of the config at `config` with the options of `run`, then prints the
/// summary.
fn run_stages(config: Option<&Path>, run: RunArgs, stages: Stages) -> Result<()> {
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

/// Prints what a run did, stage by stage, and where its outputs are.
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
