//! Host side of `shaders/laws.wgsl` (prepended to every kernel): a probe kernel
//! (`shaders/laws_probe.wgsl`) that evaluates one law per case, so tests can compare each WGSL
//! law with its Rust original in `src/physics`. Bindings: inputs, outputs.

use super::{groups, GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/laws_probe.wgsl");
pub const ENTRIES: &[&str] = &["probe"];
pub const BINDINGS: u32 = 2;
/// Inputs per case ([0] = function id) and outputs per case.
pub const IN: usize = 40;
pub const OUT: usize = 16;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "laws", SOURCE, ENTRIES, BINDINGS)
}

/// Function ids of the probe (`laws_probe.wgsl`).
pub mod fid {
    pub const PAIR_KINEMATICS: u32 = 0;
    pub const PAIR_RESULTANT: u32 = 1;
    pub const SERIES_STIFFNESS: u32 = 2;
    pub const LINEAR_NORMAL_FORCE: u32 = 3;
    pub const SHEAR_FORCE_COULOMB: u32 = 4;
    pub const CONTACT_BOND_CHECK: u32 = 5;
    pub const AFTER_CONTACT_BOND_BREAK: u32 = 6;
    pub const PARALLEL_BOND_GEOMETRY: u32 = 7;
    pub const PARALLEL_BOND_INCREMENT: u32 = 8;
    pub const PARALLEL_BOND_STRESSES: u32 = 9;
    pub const PARALLEL_BOND_CHECK: u32 = 10;
    pub const LOCAL_DAMPING: u32 = 11;
    pub const WALL_CONTACT_STEP: u32 = 12;
    pub const UNBONDED_CONTACT_STEP: u32 = 13;
    pub const STRENGTH_FORCE: u32 = 14;
    pub const BONDED_PAIR_STEP: u32 = 15;
    pub const MISC: u32 = 16;
    pub const ROLLING_MOMENT: u32 = 17;
}

/// Evaluates the cases on the device: each case is (function id, up to 39 inputs).
pub fn eval(ctx: &GpuContext, cases: &[(u32, Vec<f32>)]) -> Result<Vec<[f32; OUT]>, SolverError> {
    let k = kernel(ctx)?;
    let mut inp = vec![0f32; cases.len() * IN];
    for (c, (f, xs)) in cases.iter().enumerate() {
        assert!(xs.len() < IN, "too many inputs");
        inp[c * IN] = *f as f32;
        inp[c * IN + 1..c * IN + 1 + xs.len()].copy_from_slice(xs);
    }
    let ib = ctx.storage("law inputs", &inp);
    let ob = ctx.storage_zeroed("law outputs", (cases.len() * OUT * 4) as u64);
    let bg = k.bind(ctx, &[&ib, &ob]);
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(k.pipeline("probe"));
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(groups(cases.len(), 64), 1, 1);
    }
    ctx.queue.submit([enc.finish()]);
    let v: Vec<f32> = ctx.read(&ob, cases.len() * OUT)?;
    Ok(v.chunks(OUT).map(|c| c.try_into().unwrap()).collect())
}
