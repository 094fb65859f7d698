//! The one stage list of SPEC §11. Both engines follow [`STEP`], in its order:
//! [`crate::engine::Simulation::step`] runs the CPU twins of its stages (the control stage
//! right after it, in [`crate::engine::Engine::advance`], since it needs the punch's control
//! state), and the GPU host records the dispatches of the same stages in the same order
//! (`engine::gpu::simulation`, `step_dispatches`). [`STAGES`] says of every stage what it
//! does, when it runs, its WGSL file and entry points, its CPU twin and its GPU driver;
//! `lib.rs`, `engine/mod.rs`, `shaders/README.md` and `docs/architecture.md` point here.

/// A stage of the engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageId {
    Bin,
    Neighbours,
    Forces,
    Integrate,
    Reduce,
    Control,
    Swell,
}

/// When a stage runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Runs {
    /// In a step whose particles moved (or grew) by more than half the skin since the last
    /// neighbour list: a rebuild.
    AtRebuild,
    /// In every step.
    EveryStep,
    /// Once per swelling update, between steps (the disintegration protocol).
    EveryUpdate,
}

/// One stage: what it is and where each engine has it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stage {
    pub id: StageId,
    /// Its name: the CPU twin's function, the WGSL file's stem, the GPU profile's label.
    pub name: &'static str,
    pub runs: Runs,
    /// What it does, in one line.
    pub does: &'static str,
    /// The WGSL file of its kernels (in `shaders/`), then the shared files it also
    /// dispatches kernels of.
    pub wgsl: &'static [&'static str],
    /// The WGSL entry points it dispatches.
    pub entry_points: &'static [&'static str],
    /// The CPU twin (a function of the stage's name).
    pub cpu_twin: &'static str,
    /// The GPU host function that drives it.
    pub gpu_driver: &'static str,
}

/// The stages of one time step, in the order both engines run them.
pub const STEP: [StageId; 6] = [
    StageId::Bin,
    StageId::Neighbours,
    StageId::Forces,
    StageId::Integrate,
    StageId::Reduce,
    StageId::Control,
];

/// Every stage, the step's first (in [`STEP`]'s order), then the swelling update's.
pub const STAGES: [Stage; 7] = [
    Stage {
        id: StageId::Bin,
        name: "bin",
        runs: Runs::AtRebuild,
        does: "cell index per particle, counting sort of the particles by cell",
        wgsl: &["bin.wgsl", "scan.wgsl"],
        entry_points: &[
            "bin_clear",
            "bin_count",
            "scan_blocks",
            "scan_sums",
            "scan_add",
            "bin_scatter",
        ],
        cpu_twin: "engine::cpu::bin",
        gpu_driver: "GpuSimulation::step_dispatches (rebuild passes)",
    },
    Stage {
        id: StageId::Neighbours,
        name: "neighbours",
        runs: Runs::AtRebuild,
        does: "CSR neighbour list within the skin, contact history carried over by partner id",
        wgsl: &["neighbours.wgsl", "scan.wgsl"],
        entry_points: &[
            "neighbours_count",
            "scan_blocks",
            "scan_sums",
            "scan_add",
            "neighbours_check",
            "neighbours_fill",
            "neighbours_commit",
        ],
        cpu_twin: "engine::cpu::neighbours",
        gpu_driver: "GpuSimulation::step_dispatches (rebuild passes)",
    },
    Stage {
        id: StageId::Forces,
        name: "forces",
        runs: Runs::EveryStep,
        does: "pair and wall contact forces and torques (Luding normal law, friction)",
        wgsl: &["forces.wgsl"],
        entry_points: &["forces"],
        cpu_twin: "engine::cpu::forces",
        gpu_driver: "GpuSimulation::step_dispatches",
    },
    Stage {
        id: StageId::Integrate,
        name: "integrate",
        runs: Runs::EveryStep,
        does: "leapfrog with rotation, local damping and drag; the walls move",
        wgsl: &["integrate.wgsl"],
        entry_points: &["integrate"],
        cpu_twin: "engine::cpu::integrate",
        gpu_driver: "GpuSimulation::step_dispatches",
    },
    Stage {
        id: StageId::Reduce,
        name: "reduce",
        runs: Runs::EveryStep,
        does: "wall forces and the force balance summed from the forces stage's output",
        wgsl: &["reduce.wgsl"],
        entry_points: &["reduce_partials", "reduce_final"],
        cpu_twin: "engine::cpu::reduce",
        gpu_driver: "GpuSimulation::step_dispatches",
    },
    Stage {
        id: StageId::Control,
        name: "control",
        runs: Runs::EveryStep,
        does: "the upper punch's force control and its events; the next step's dispatches",
        wgsl: &["control.wgsl"],
        entry_points: &["control"],
        cpu_twin: "engine::cpu::control",
        gpu_driver: "GpuSimulation::step_dispatches",
    },
    Stage {
        id: StageId::Swell,
        name: "swell",
        runs: Runs::EveryUpdate,
        does: "wetting behind the liquid front and one swelling update of every radius",
        wgsl: &["swell.wgsl"],
        entry_points: &["swell_rate", "swell_apply"],
        cpu_twin: "engine::cpu::swell",
        gpu_driver: "GpuSimulation::swell",
    },
];

impl StageId {
    /// Its entry in [`STAGES`].
    pub fn stage(self) -> &'static Stage {
        STAGES
            .iter()
            .find(|s| s.id == self)
            .expect("every stage is in STAGES")
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        self.stage().name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shader(file: &str) -> String {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("shaders")
            .join(file);
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    #[test]
    fn the_step_is_the_list_s_head_in_order_and_every_stage_is_listed_once() {
        let names: Vec<&str> = STAGES.iter().map(|s| s.name).collect();
        for (i, s) in STAGES.iter().enumerate() {
            assert!(!names[..i].contains(&s.name), "{} twice", s.name);
            assert_eq!(s.id.stage(), s);
        }
        assert_eq!(
            STEP.to_vec(),
            STAGES[..STEP.len()]
                .iter()
                .map(|s| s.id)
                .collect::<Vec<_>>()
        );
        // Rebuild stages come first, and only the step's stages run in a step.
        assert!(STEP.iter().all(|id| id.stage().runs != Runs::EveryUpdate));
        let first_every = STEP
            .iter()
            .position(|id| id.stage().runs == Runs::EveryStep)
            .unwrap();
        assert!(STEP[..first_every]
            .iter()
            .all(|id| id.stage().runs == Runs::AtRebuild));
        assert!(STAGES[STEP.len()..]
            .iter()
            .all(|s| s.runs == Runs::EveryUpdate));
    }

    #[test]
    fn every_stage_s_file_is_named_after_it_and_holds_its_entry_points() {
        for s in &STAGES {
            assert_eq!(s.wgsl[0], format!("{}.wgsl", s.name));
            assert_eq!(s.cpu_twin, format!("engine::cpu::{}", s.name));
            let text: String = s.wgsl.iter().map(|f| shader(f)).collect();
            for e in s.entry_points {
                assert!(
                    text.contains(&format!("fn {e}(")),
                    "{}: no entry point {e} in {:?}",
                    s.name,
                    s.wgsl
                );
            }
        }
        // The README of shaders/ points here rather than restating the list.
        assert!(shader("README.md").contains("engine::stages::STAGES"));
    }
}
