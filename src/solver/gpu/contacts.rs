//! Host side of `shaders/contacts.wgsl`: unbonded contact candidates (rebuild steps: save,
//! find with shear carry-over by partner id, link incoming references, sort them) and the
//! per-step unbonded contact forces. Bindings: params, members, pstate, pprop, cells, cell_of,
//! sorted, bond_off, bond_partner, slots (current then previous), pcount, in_ref, slot_out, ctl.

use super::{GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/contacts.wgsl");
pub const ENTRIES: &[&str] = &["save_contacts", "find_contacts", "link_incoming", "sort_incoming", "contact_forces"];
pub const BINDINGS: u32 = 14;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "contacts", SOURCE, ENTRIES, BINDINGS)
}
