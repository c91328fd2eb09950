//! Host side of `shaders/scan.wgsl`: a multi-level work-efficient exclusive scan of u32 for any
//! length. Level 0 is the input (in place); each level's 512-element block totals form the next
//! level, until a single block remains; then the scanned totals are added back, top down.
//! Bindings: data, level.

use super::layout::ScanLevel;
use super::{groups, GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/scan.wgsl");
pub const ENTRIES: &[&str] = &["scan_block", "scan_add"];
pub const BINDINGS: u32 = 2;
/// Elements per workgroup block (256 threads x 2).
pub const BLOCK: usize = 512;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "scan", SOURCE, ENTRIES, BINDINGS)
}

/// Levels of a scan of `n` elements stored at offset 0 of a data buffer, and the data length
/// the buffer needs (input plus all upper levels plus one slot for the last total).
pub fn plan(n: usize) -> (Vec<ScanLevel>, usize) {
    let mut levels = Vec::new();
    let (mut off, mut len) = (0usize, n.max(1));
    loop {
        let blocks = len.div_ceil(BLOCK);
        let off_next = off + len;
        levels.push(ScanLevel {
            off: off as u32,
            len: len as u32,
            off_next: off_next as u32,
            pad: 0,
        });
        if blocks <= 1 {
            return (levels, off_next + 1);
        }
        off = off_next;
        len = blocks;
    }
}

/// Bound plan: one small level-parameter buffer and bind group per level.
pub struct ScanPass {
    pub levels: Vec<ScanLevel>,
    pub binds: Vec<wgpu::BindGroup>,
    _level_bufs: Vec<wgpu::Buffer>,
}

impl ScanPass {
    pub fn new(ctx: &GpuContext, k: &Kernel, data: &wgpu::Buffer, levels: Vec<ScanLevel>) -> ScanPass {
        let bufs: Vec<wgpu::Buffer> = levels.iter().map(|l| ctx.storage("scan level", std::slice::from_ref(l))).collect();
        let binds = bufs.iter().map(|b| k.bind(ctx, &[data, b])).collect();
        ScanPass {
            levels,
            binds,
            _level_bufs: bufs,
        }
    }

    /// Workgroup counts of each dispatch, in encode order: (is_add, level, groups).
    pub fn dispatches(&self) -> Vec<(bool, usize, u32)> {
        let mut v: Vec<(bool, usize, u32)> = self.levels.iter().enumerate().map(|(k, l)| (false, k, groups(l.len as usize, BLOCK))).collect();
        for k in (0..self.levels.len().saturating_sub(1)).rev() {
            v.push((true, k, groups(self.levels[k].len as usize, 256)));
        }
        v
    }

    /// Encodes the scan. `indirect`: (args buffer, byte offset of the first dispatch's args);
    /// dispatch d then reads its args at offset + 12 d. Without it, direct dispatches.
    pub fn encode(&self, k: &Kernel, pass: &mut wgpu::ComputePass, indirect: Option<(&wgpu::Buffer, u64)>) {
        for (d, (add, level, g)) in self.dispatches().into_iter().enumerate() {
            pass.set_pipeline(k.pipeline(if add { "scan_add" } else { "scan_block" }));
            pass.set_bind_group(0, &self.binds[level], &[]);
            match indirect {
                Some((buf, off)) => pass.dispatch_workgroups_indirect(buf, off + 12 * d as u64),
                None => pass.dispatch_workgroups(g, 1, 1),
            }
        }
    }
}

/// Exclusive scan of `v` on the device (for tests and tools); returns the scanned values.
pub fn exclusive_scan_gpu(ctx: &GpuContext, v: &[u32]) -> Result<Vec<u32>, SolverError> {
    let k = kernel(ctx)?;
    let (levels, len) = plan(v.len());
    let mut data = v.to_vec();
    data.resize(len, 0);
    let buf = ctx.storage("scan data", &data);
    let sp = ScanPass::new(ctx, &k, &buf, levels);
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        sp.encode(&k, &mut pass, None);
    }
    ctx.queue.submit([enc.finish()]);
    ctx.read::<u32>(&buf, v.len())
}
